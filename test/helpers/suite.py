"""Running the node suite in a test: in-process nodes or installed executables, and a probe node."""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Empty, String

from dcreact_ros.nodes.collision_monitor import CollisionMonitorNode
from dcreact_ros.nodes.momentum_observer import MomentumObserverNode
from dcreact_ros.nodes.reaction_controller import ReactionControllerNode
from dcreact_ros.ros.io import CONTROL_QOS, LATCHED_LOG_QOS, stamp_to_ns
from helpers.ros import RECORD_QOS, NodeProcess, RosHarness
from sim_bridge.node import LwrSimNode

NODE_CLASSES = {
    "lwr_sim": LwrSimNode,
    "momentum_observer": MomentumObserverNode,
    "collision_monitor": CollisionMonitorNode,
    "reaction_controller": ReactionControllerNode,
}


@dataclass
class Sample:
    stamp_ns: int
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def publish_when_matched(publisher: Any, msg: Any, match_timeout_s: float = 20.0) -> None:
    """Publish ``msg`` once ``publisher`` has matched a reader.

    A one-shot command (trigger, push, direction) on a volatile topic, published before the match, reaches
    nobody: under load a publisher created a moment ago can still be in discovery, and the test would wait
    in vain for its effect (seen: about 1 run in 7 of the two-domain isolation test).
    """
    deadline = time.monotonic() + match_timeout_s
    while publisher.get_subscription_count() == 0:
        assert time.monotonic() < deadline, f"no reader of {publisher.topic_name} after {match_timeout_s} s"
        time.sleep(0.01)
    publisher.publish(msg)


@dataclass
class Probe:
    """Records the suite's topics and publishes the user inputs (trigger, direction, push)."""

    node: Node
    states: list[Sample] = field(default_factory=list)
    commands: dict[int, np.ndarray] = field(default_factory=dict)
    residuals: dict[int, np.ndarray] = field(default_factory=dict)
    controller_states: list[str] = field(default_factory=list)
    active: list[dict[str, Any]] = field(default_factory=list)
    events: list[tuple[int, list[str], np.ndarray]] = field(default_factory=list)
    detected: list[bool] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = self.node
        n.create_subscription(JointState, "/joint_states", self._on_state, RECORD_QOS)
        n.create_subscription(JointState, "/torque_command", self._on_command, RECORD_QOS)
        n.create_subscription(JointState, "/observer/external_torque", self._on_residual, RECORD_QOS)
        n.create_subscription(
            String, "/controller/state", lambda m: self.controller_states.append(m.data), LATCHED_LOG_QOS
        )
        n.create_subscription(
            String, "/reaction/active", lambda m: self.active.append(json.loads(m.data)), LATCHED_LOG_QOS
        )
        n.create_subscription(JointState, "/collision/event", self._on_event, RECORD_QOS)
        n.create_subscription(Bool, "/collision/detected", lambda m: self.detected.append(m.data), LATCHED_LOG_QOS)
        self.trigger_pub = n.create_publisher(Empty, "/reaction/trigger", CONTROL_QOS)
        self.direction_pub = n.create_publisher(Vector3Stamped, "/reaction/direction", CONTROL_QOS)
        self.wrench_pub = n.create_publisher(WrenchStamped, "/sim/apply_wrench", CONTROL_QOS)
        self.states_pub = n.create_publisher(JointState, "/joint_states", CONTROL_QOS)

    def _on_state(self, m: JointState) -> None:
        self.states.append(
            Sample(stamp_to_ns(m.header.stamp), np.array(m.position), np.array(m.velocity), np.array(m.effort))
        )

    def _on_command(self, m: JointState) -> None:
        self.commands[stamp_to_ns(m.header.stamp)] = np.array(m.effort)

    def _on_residual(self, m: JointState) -> None:
        self.residuals[stamp_to_ns(m.header.stamp)] = np.array(m.effort)

    def _on_event(self, m: JointState) -> None:
        self.events.append((stamp_to_ns(m.header.stamp), list(m.name), np.array(m.effort)))

    @property
    def sim_time(self) -> float:
        return self.states[-1].stamp_ns * 1e-9 if self.states else 0.0

    def trigger(self) -> None:
        publish_when_matched(self.trigger_pub, Empty())

    def push(self, link: str, force: Iterable[float], torque: Iterable[float] = (0.0, 0.0, 0.0)) -> None:
        msg = WrenchStamped()
        msg.header.frame_id = link
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(v) for v in force)
        msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = (float(v) for v in torque)
        publish_when_matched(self.wrench_pub, msg)

    def state_at(self, stamp_ns: int) -> Sample:
        return next(s for s in self.states if s.stamp_ns == stamp_ns)

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Stamps [s] and positions (T, 7) of every recorded state."""
        return np.array([s.stamp_ns for s in self.states]) * 1e-9, np.array([s.position for s in self.states])


def sec4_projected_exact(min_subscribers: int) -> dict[str, dict[str, Any]]:
    """Parameters of the Sec. IV reaction (projected_exact along x of the flange, triggered at 0.1 s).

    ``min_subscribers``: the readers of /joint_states lwr_sim waits for before its first step.
    """
    return {
        "lwr_sim": {"min_subscribers": min_subscribers},
        "reaction_controller": {
            "strategy": "projected_exact",
            "a_des0": 30.0,
            "direction": [1.0, 0.0, 0.0],
            "direction_frame": "lwr_flange",
            "trigger_at_s": 0.1,
        },
    }


def overrides(values: Mapping[str, Any]) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def start_inprocess(ros: RosHarness, params: Mapping[str, Mapping[str, Any]], names: Iterable[str]) -> dict[str, Node]:
    """Start suite nodes in the test's executor with parameter overrides per node."""
    nodes = {}
    for name in names:
        nodes[name] = ros.add(
            NODE_CLASSES[name](context=ros.context, parameter_overrides=overrides(params.get(name, {})))
        )
    return nodes


def ros_args_for(values: Mapping[str, Any], params_file: Path | None = None) -> list[str]:
    args: list[str] = []
    if params_file is not None:
        args += ["--params-file", str(params_file)]
    for key, value in values.items():
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, (list, tuple)):
            text = "[" + ",".join(repr(float(v)) if isinstance(v, float) else str(v) for v in value) + "]"
        else:
            text = str(value) if value != "" else "''"  # rcl refuses an empty override ("name:=")
        args += ["-p", f"{key}:={text}"]
    return args


def start_processes(
    params: Mapping[str, Mapping[str, Any]], names: Iterable[str], log_dir: Path, params_file: Path | None = None
) -> dict[str, NodeProcess]:
    """Start suite nodes from their installed executables, as `ros2 run` would."""
    return {name: NodeProcess(name, ros_args_for(params.get(name, {}), params_file), log_dir=log_dir) for name in names}
