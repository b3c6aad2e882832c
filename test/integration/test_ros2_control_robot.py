"""The suite against a ros2_control robot, with the shipped worked example ``config/ros2_control_effort.yaml``.

lwr_sim stands in for the robot: real time, ``float64_multiarray`` commands on ``/effort_controller/commands``
applied the way an effort forward_command_controller applies them (the newest at each tick, the last one for
ever), and no gravity compensation in the hardware (a Gazebo or MuJoCo ros2_control robot). The test process
plays robot_state_publisher: the URDF, latched, on ``/robot_description``. The observer, the monitor and the
controller take every parameter of the example file, so their model comes from that topic. All run in the test
process, spun by the production executor, on a ROS domain of the test's own.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from helpers.model import Q0_SIM
from helpers.ros import CONFIG, RECORD_QOS, NodeProcess, RosHarness, add_node, publish_robot_description
from helpers.suite import NODE_CLASSES, ros_args_for
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray

from dcreact_ros.commands import decode_float64_array
from dcreact_ros.core.controller import ControllerState
from dcreact_ros.core.model import RobotModel
from dcreact_ros.joint_state import decode_joint_state
from dcreact_ros.resources import urdf_path
from dcreact_ros.ros.io import LATCHED_LOG_QOS
from sim_bridge.node import LwrSimNode

EXAMPLE = CONFIG.parent / "ros2_control_effort.yaml"
TOPIC = "/effort_controller/commands"
NODES = ("momentum_observer", "collision_monitor", "reaction_controller")
#: sim_sec4's reaction (base x at the flange, projected_exact, a_des0 as the study's peak-matched one), scheduled at
#: t = 0.1 s, with the study's limits (no speed guard, a wide plausibility bound): only the reaction is the study's.
REACTION = {
    "strategy": "projected_exact",
    "direction": [1.0, 0.0, 0.0],
    "direction_frame": "lwr_link_0",
    "a_des0": 23.117019132425668,
    "trigger_at_s": 0.1,
    "trigger_on_collision": False,
    "speed_guard_fraction": 0.0,
    "plausible_speed_factor": 100.0,
    # Real time beside a loaded machine can hold a state back for a few 0.1 s; these tests are not about it.
    "state_timeout_s": 2.0,
    "observer_timeout_s": 2.0,
}
ROBOT = {
    "mode": "realtime",
    "command_format": "float64_multiarray",
    "command_topic": TOPIC,
    "gravity_compensation": False,
    "q0": list(Q0_SIM),
    "velocity_stop_factor": 0.0,
    "noise_q_std": 0.0,
    "noise_dq_std": 0.0,
    "noise_tau_std": 0.0,
}


def example_params(node: str) -> dict[str, Any]:
    """The example file's parameters for ``node``: its ``/**`` block, then its own (as rcl merges them)."""
    blocks = yaml.safe_load(EXAMPLE.read_text())
    return {**blocks["/**"]["ros__parameters"], **blocks.get(node, {}).get("ros__parameters", {})}


def _publish_description(ros: RosHarness) -> None:
    publish_robot_description(ros, Path(urdf_path()).read_text())


class Watch:
    """Ground truth, the monitor's state and the commands, read as the run goes."""

    def __init__(self, ros: RosHarness, model: RobotModel, sim: LwrSimNode) -> None:
        self.model, self.sim = model, sim
        self.flange: list[tuple[float, np.ndarray]] = []
        self.detected: list[tuple[float, bool]] = []
        self.commands: list[np.ndarray] = []
        self.positions: list[np.ndarray] = []  # of every /joint_states sample, as the controller read them
        node = ros.node("watch")
        node.create_subscription(JointState, "/joint_states", self._on_state, RECORD_QOS, raw=True)
        node.create_subscription(Bool, "/collision/detected", self._on_detected, LATCHED_LOG_QOS)
        node.create_subscription(Float64MultiArray, TOPIC, self._on_command, RECORD_QOS, raw=True)

    def _on_detected(self, msg: Bool) -> None:
        self.detected.append((self.sim.world.t, bool(msg.data)))

    def _on_state(self, data: bytes) -> None:
        self.positions.append(decode_joint_state(data).position)

    def gravity_gap(self, tau: np.ndarray) -> float:
        """How far ``tau`` is from g(q) of the nearest of the states seen [Nm, max over joints]."""
        return min(float(np.abs(tau - self.model.gravity(q)).max()) for q in self.positions)

    def _on_command(self, data: bytes) -> None:
        self.commands.append(decode_float64_array(data))

    def sample(self) -> None:
        t = self.sim.world.t
        if not self.flange or self.flange[-1][0] != t:
            self.flange.append((t, self.model.frame_pose(self.sim.world.state.q_true, "lwr_flange")[1]))

    def until(self, ros: RosHarness, sim_s: float, what: str) -> None:
        def done() -> bool:
            self.sample()
            return self.sim.world.t >= sim_s or self.sim.stepper.safety_stops > 0

        # Real time: 1 s of simulated time takes 1 s of wall time (2 s at half speed); 60 s is slack.
        ros.spin_until(done, 60.0, what)


def _start(ros: RosHarness, model: RobotModel, **controller: Any) -> tuple[LwrSimNode, dict[str, Any], Watch]:
    _publish_description(ros)
    nodes = {name: add_node(ros, NODE_CLASSES[name], **example_params(name)) for name in NODES[:2]}
    sim = add_node(ros, LwrSimNode, **ROBOT, command_joints=example_params("reaction_controller")["command_joints"])
    watch = Watch(ros, model, sim)
    nodes["reaction_controller"] = add_node(
        ros, NODE_CLASSES["reaction_controller"], **{**example_params("reaction_controller"), **REACTION, **controller}
    )
    return sim, nodes, watch


def test_the_example_file_drives_the_sim_sec4_reaction_on_a_ros2_control_robot(
    ros: RosHarness, model: RobotModel
) -> None:
    """Pass: the observer and the controller built their model from ``/robot_description`` (the model's source is
    the topic; the monitor takes its joint names from it); the arm is held at q0 until the reaction at t = 0.1 s
    (the flange within 1 mm of its start, and no collision detected while at rest); then the sim_sec4 criteria on
    the ground truth: at least 0.15 m of travel along the base x axis by t = 1 s, less than 1 mm off that axis
    (projected_exact), no safety stop, no collision detected at any time, one reaction, never FAULT.

    The real-time loop may miss a tick on a loaded machine; a missed command is the last one applied once more (as
    ros2_control does), which the 1 mm bound leaves room for; lockstep sim_sec4 stays under 0.01 mm.
    """
    sim, nodes, watch = _start(ros, model)
    for name in ("momentum_observer", "reaction_controller"):
        assert nodes[name].model.urdf_path == "/robot_description", (name, nodes[name].model.urdf_path)
    assert list(nodes["collision_monitor"].joint_names) == list(model.joint_names)
    watch.until(ros, 0.1, "0.1 s of hold")
    start = watch.flange[0][1]
    at_rest = max(float(np.linalg.norm(p - start)) for _, p in watch.flange)
    assert at_rest < 1e-3, at_rest
    assert not any(d for _, d in watch.detected)
    watch.until(ros, 1.0, "the reaction")
    controller = nodes["reaction_controller"].controller
    assert sim.stepper.safety_stops == 0 and controller.reactions == 1
    assert controller.state in (ControllerState.REACTION, ControllerState.POST_REACTION), controller.state
    after = np.array([p for t, p in watch.flange if t >= 0.1]) - watch.flange[0][1]
    travel = float(after[:, 0].max())
    off_axis = float(np.abs(after[:, 1:]).max())
    print(f"ros2_control robot: travel {travel:.4f} m, off-axis {off_axis * 1e3:.3f} mm, late {sim.stepper.late}")
    assert travel >= 0.15 and off_axis < 1e-3, (travel, off_axis)
    assert not any(d for _, d in watch.detected)


def test_stopping_the_controller_executable_mid_reaction_leaves_the_safe_command(
    ros: RosHarness, model: RobotModel, tmp_path: Path
) -> None:
    """The controller runs as its executable with the example file (plus the reaction) against lwr_sim; SIGTERM
    once a command of the reaction (more than 1 Nm from g(q) of every state) has arrived.

    Pass: the process exits 0 and logged its deactivation; the last message on the command topic is the safe one,
    exactly g(q) of one of the states (the controller's last), while the message before it (the reaction's torque)
    is not; lwr_sim goes on applying it, as a forward command controller would, and no safety stop follows.
    """
    _publish_description(ros)
    sim = add_node(ros, LwrSimNode, **ROBOT, command_joints=example_params("reaction_controller")["command_joints"])
    watch = Watch(ros, model, sim)
    values = {**example_params("reaction_controller"), **REACTION, "require_observer": False, "require_monitor": False}
    process = NodeProcess("reaction_controller", ros_args_for(values), log_dir=tmp_path)
    try:
        # Stopped while the reaction's torque is the newest command here. In real time a loaded machine can
        # hold the controller's answers back for several cycles, so the test waits for one rather than for a
        # simulated time; a reaction that never starts fails it at t = 0.5 s (its retreat lasts until about
        # 0.6 s, so the stop still comes mid-reaction with 0.4 s of the controller lagging behind).
        def reacting() -> bool:
            watch.sample()
            late = sim.world.t >= 0.5 or sim.stepper.safety_stops > 0
            return late or bool(watch.commands and watch.gravity_gap(watch.commands[-1]) > 1.0)

        ros.spin_until(reacting, 60.0, "a command of the reaction")
        assert sim.world.t < 0.5 and sim.stepper.safety_stops == 0, (sim.world.t, sim.stepper.safety_stops)
        process.send_signal(signal.SIGTERM)
        assert process.wait(30.0) == 0, process.log()
    finally:
        process.stop(signal.SIGKILL)  # only if still alive
    ros.spin_for(0.3)
    assert sim.stepper.safety_stops == 0 and "deactivated" in process.log(), process.log()
    safe, before = watch.commands[-1], watch.commands[-2]
    # The last command is g(q) of one of the states, exactly (float64 end to end); the one before it, the
    # reaction's, is not.
    assert watch.gravity_gap(safe) < 1e-9, watch.gravity_gap(safe)
    assert watch.gravity_gap(before) > 0.01, watch.gravity_gap(before)
