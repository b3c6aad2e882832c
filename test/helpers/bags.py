"""Helpers of the bag and analysis tests (import as ``from helpers.bags import ...``).

* Messages: :data:`TYPESTORE` (rosbags' Jazzy types, to read bags back independently of the project),
  :data:`T0_NS`, :func:`stamp` and :func:`joint_state`, a JointState of the LWR's joints
  (:data:`JOINTS`) at a stamp.
* A synthetic run (:class:`SyntheticRun`, :func:`synthetic_run`): a ``projected_exact`` reaction
  integrated on the model, as the arrays the suite would publish; :func:`write_synthetic_bag` writes
  it into a bag with the project's BagWriter, as the recorder would; :func:`assert_metrics_equal`
  compares two metrics dictionaries of interfaces.md.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dcreact_ros.analysis.data import CollisionEvent, RunData, StateChange, stamps_to_seconds
from dcreact_ros.analysis.metrics import METRIC_KEYS
from dcreact_ros.bag import BagWriter, qos_profile
from dcreact_ros.core.controller import resolve_direction
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.reaction import reaction_torque
from helpers.model import JOINTS, Q0_SIM, rollout

__all__ = [
    "A_DES0",
    "DETECTION_NS",
    "JOINTS",
    "PERIOD_NS",
    "PULSE_S",
    "SWITCH_NS",
    "T0_NS",
    "TYPESTORE",
    "WALL_NS",
    "SyntheticRun",
    "assert_metrics_equal",
    "joint_state",
    "stamp",
    "synthetic_run",
    "write_synthetic_bag",
]

#: rosbags' message types of ROS 2 Jazzy: reads bags back without the project's reader.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: A wall-clock-like stamp [ns] (Nov 2023) for the bag tests' messages.
T0_NS = 1_700_000_000_000_000_000

# The synthetic run: 1 kHz states stamped from 0 (simulated time), received at wall-clock times.
PERIOD_NS = 1_000_000
#: Receive times are wall clock, far from the simulated stamps.
WALL_NS = 1_760_000_000_000_000_000
SWITCH_NS = 100_000_000
DETECTION_NS = 95_000_000
A_DES0 = 30.0
PULSE_S = 0.010
_LATCHED = [qos_profile(depth=1, durability="transient_local")]


def stamp(ns: int) -> TimeMsg:
    """builtin_interfaces/Time of a stamp [ns]."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return TimeMsg(sec=sec, nanosec=nanosec)


def joint_state(ns: int, k: int = 0) -> JointState:
    """A JointState of the LWR's joints stamped ``ns``, with values that depend on ``k``."""
    msg = JointState()
    msg.header.stamp = stamp(ns)
    msg.name = list(JOINTS)
    msg.position = [0.1 * k + j for j in range(7)]
    msg.velocity = [0.01 * k] * 7
    msg.effort = [float(k)] * 7
    return msg


def _joint_msg(ns: int, names: Sequence[str], **fields: np.ndarray) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp(ns)
    msg.name = list(names)
    for key, value in fields.items():
        setattr(msg, key, [float(v) for v in value])
    return msg


@dataclass
class SyntheticRun:
    """A recorded run, as arrays: what the suite would publish, and what a bag of it holds."""

    stamps_ns: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    command_ns: np.ndarray
    command: np.ndarray
    residual: np.ndarray
    contact: np.ndarray
    events: list[tuple[int, list[str], np.ndarray]]
    states: list[tuple[int | None, str]]  # (stamp of the last state before it, value)
    reactions: list[dict[str, Any]]
    diagnostics: dict[str, dict[str, str]] = field(default_factory=dict)

    def run_data(self, name: str = "bag", **overrides: Any) -> RunData:
        """The RunData built by hand from the arrays (no bag involved)."""
        data = RunData(
            name=name,
            t=stamps_to_seconds(self.stamps_ns),
            q=self.q,
            dq=self.dq,
            tau_applied=self.tau,
            command_t=stamps_to_seconds(self.command_ns),
            command=self.command,
            residual_t=stamps_to_seconds(self.stamps_ns),
            residual=self.residual,
            contact_t=stamps_to_seconds(self.stamps_ns),
            contact_force=self.contact,
            events=[CollisionEvent(ns * 1e-9, tuple(j), r) for ns, j, r in self.events],
            controller_states=[StateChange(None if ns is None else ns * 1e-9, s) for ns, s in self.states],
            reactions=[dict(r) for r in self.reactions],
            diagnostics={k: dict(v) for k, v in self.diagnostics.items()},
        )
        return replace(data, **overrides) if overrides else data


def synthetic_run(model: RobotModel, duration: float = 0.35) -> SyntheticRun:
    """A projected_exact reaction along x of the flange, integrated on the model (helpers.model.rollout).

    a_des = 30 m/s² for 10 ms from the switch at 0.1 s, then 0 (the law still cancels the
    velocity terms, so the flange coasts along the direction). A contact force bump, a
    residual over the threshold of joint 2 (detected at 95 ms), and the controller's topics.
    """
    direction, basis = resolve_direction(model, Q0_SIM, np.array([1.0, 0.0, 0.0]), "lwr_flange")
    switch = SWITCH_NS * 1e-9

    def command(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        if t < switch - 1e-12:
            return np.zeros(7)
        a_des = A_DES0 if t < switch + PULSE_S - 1e-12 else 0.0
        return reaction_torque(model, q, dq, direction, a_des, "projected_exact")

    out = rollout(model, Q0_SIM, command, duration=duration)
    n = out["t"].size
    stamps = np.arange(n, dtype=np.int64) * PERIOD_NS
    commands = np.array([command(t, q, dq) for t, q, dq in zip(out["t"], out["q"], out["dq"], strict=True)])
    residual = 0.05 * np.sin(np.outer(out["t"], np.arange(1, 8)) * 20.0)
    near = (stamps >= 90_000_000) & (stamps < 100_000_000)
    residual[near, 1] = 12.0  # joint 2 over its 9 Nm limit from 90 ms on (debounced: detected at 95 ms)
    contact = np.zeros((n, 3))
    contact[near] = [3.0, -4.0, 12.0]
    reaction = {
        "strategy": "projected_exact",
        "a_des0": A_DES0,
        "direction_base": direction.tolist(),
        "basis_base": basis.tolist(),
        "direction_source": "given",
        "cause": "collision",
        "time_s": SWITCH_NS * 1e-9,
        "retreat_distance": 0.2,
        "frame": "lwr_flange",
        "axes": ["x", "y", "z"],
    }
    last = int(stamps[-1])
    return SyntheticRun(
        stamps_ns=stamps,
        q=out["q"],
        dq=out["dq"],
        tau=out["tau_applied"],
        command_ns=stamps.copy(),
        command=commands,
        residual=residual,
        contact=contact,
        events=[(DETECTION_NS, [JOINTS[1]], np.array([12.0]))],
        states=[(None, "HOLD"), (SWITCH_NS, "REACTION"), (last, "POST_REACTION")],
        reactions=[reaction],
        diagnostics={
            "lwr_sim": {"steps": str(n - 1), "late": "2", "missed": "2", "state": "RUNNING"},
            "collision_monitor": {"events": "1"},
        },
    )


def write_synthetic_bag(
    path: Path,
    run: SyntheticRun,
    *,
    joint_order: Sequence[str] = JOINTS,
    repeat_first_state: int = 0,
    bad_states: Sequence[int] = (),
    extra_topics: bool = True,
    close: bool = True,
) -> BagWriter:
    """Write the run as the suite would record it, in receive order; returns the (closed) writer.

    ``joint_order``: the order of the joints in every JointState (the run's arrays are in model
    order); ``repeat_first_state``: how often state 0 is re-published before the start (as lwr_sim
    does); ``bad_states``: indices written with a NaN position (as a corrupted sample).
    """
    order = [JOINTS.index(j) for j in joint_order]
    writer = BagWriter(path)
    ids: dict[str, int] = {}
    log = 0

    def put(topic: str, msgtype: str, msg: Any, stamp_ns: int, latched: bool = False) -> None:
        nonlocal log
        if topic not in ids:
            ids[topic] = writer.add_topic(topic, msgtype, offered_qos_profiles=_LATCHED if latched else [qos_profile()])
        log += 1
        writer.write(ids[topic], serialize_message(msg), WALL_NS + log * 1000, stamp_ns)

    states = list(run.states)
    if states and states[0][0] is None:
        put("/controller/state", "std_msgs/msg/String", String(data=states.pop(0)[1]), 0, True)
    commands = {int(ns): c for ns, c in zip(run.command_ns, run.command, strict=True)}
    events = list(run.events)
    for k, ns in enumerate(run.stamps_ns):
        ns = int(ns)
        q = run.q[k][order].copy()
        if k in bad_states:
            q[3] = math.nan
        msg = _joint_msg(ns, joint_order, position=q, velocity=run.dq[k][order], effort=run.tau[k][order])
        for _ in range(repeat_first_state + 1 if k == 0 else 1):
            put("/joint_states", "sensor_msgs/msg/JointState", msg, ns)
        if extra_topics:
            put("/clock", "rosgraph_msgs/msg/Clock", Clock(clock=stamp(ns)), ns)
        if ns == SWITCH_NS:
            for reaction in run.reactions:
                put("/reaction/active", "std_msgs/msg/String", String(data=json.dumps(reaction)), 0, True)
        while states and states[0][0] == ns:
            put("/controller/state", "std_msgs/msg/String", String(data=states.pop(0)[1]), 0, True)
        if ns in commands:
            cmd = _joint_msg(ns, joint_order, effort=commands[ns][order])
            put("/torque_command", "sensor_msgs/msg/JointState", cmd, ns)
        put(
            "/observer/external_torque",
            "sensor_msgs/msg/JointState",
            _joint_msg(ns, joint_order, effort=run.residual[k][order]),
            ns,
        )
        while events and events[0][0] == ns:
            event_ns, joints, values = events.pop(0)
            put("/collision/event", "sensor_msgs/msg/JointState", _joint_msg(event_ns, joints, effort=values), event_ns)
        wrench = WrenchStamped()
        wrench.header.stamp = stamp(ns)
        wrench.header.frame_id = "lwr_link_0"
        wrench.wrench.force.x, wrench.wrench.force.y, wrench.wrench.force.z = (float(v) for v in run.contact[k])
        put("/sim/contact_force", "geometry_msgs/msg/WrenchStamped", wrench, ns)
    if run.diagnostics:
        array = DiagnosticArray()
        array.header.stamp = stamp(WALL_NS)
        array.status = [
            DiagnosticStatus(name=name, values=[KeyValue(key=k, value=v) for k, v in values.items()])
            for name, values in run.diagnostics.items()
        ]
        put("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", array, WALL_NS)
    if close:
        writer.close()
    return writer


def assert_metrics_equal(a: dict[str, Any], b: dict[str, Any]) -> None:
    """Two metrics dictionaries have the keys of interfaces.md, in order, and the same values (floats to 1e-12)."""
    assert list(a) == list(b) == list(METRIC_KEYS)
    for key in METRIC_KEYS:
        x, y = a[key], b[key]
        if isinstance(x, float) or isinstance(y, float) or isinstance(x, list):
            assert x == pytest.approx(y, rel=1e-12, abs=1e-15), key
        else:
            assert x == y, key
