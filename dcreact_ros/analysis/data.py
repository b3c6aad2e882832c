"""Loading a recorded run (a rosbag2 MCAP bag) into numpy arrays, without ROS.

Messages are read with :func:`dcreact_ros.bag.iter_messages`; the JointState streams are
decoded and validated by the suite's own reader (:mod:`dcreact_ros.joint_state`), the other
types with the rosbags Jazzy typestore (pure Python), so the analysis runs on any machine with
numpy; rclpy is never imported.

Times
-----
Every time is a *header stamp* converted to seconds with :func:`stamps_to_seconds`
(simulated time for the simulator, the robot's clock on hardware), never the
receive time, except for the unstamped ``std_msgs/String`` of ``/controller/state``:
a transition is dated with the stamp of the last ``/joint_states`` sample received
before it (the controller publishes it while handling that state).

States
------
``/joint_states`` samples are kept in the order received, one per stamp: the
simulator re-publishes its initial state while it waits to start, and those repeats
(and any stamp that does not increase) are dropped and counted in
:attr:`RunData.dropped_states`. A message that does not name every joint once, has
arrays of the wrong length or a non-finite value is skipped and counted by reason in
:attr:`RunData.rejects`.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from dcreact_ros.bag.reader import bag_info, iter_messages
from dcreact_ros.bag.writer import BagError
from dcreact_ros.core.detection import PAPER_THRESHOLDS
from dcreact_ros.joint_state import JointStateReader, header_stamp_ns

__all__ = [
    "ANALYSIS_TOPICS",
    "JOINT_NAMES",
    "AnalysisError",
    "CollisionEvent",
    "RunData",
    "StateChange",
    "load_run",
    "parse_thresholds",
    "stamps_to_seconds",
]

#: The robot's joints in model (URDF chain) order.
JOINT_NAMES: tuple[str, ...] = tuple(f"lwr_joint_{i}" for i in range(1, 8))

#: Topics the analysis reads, and the type each must have (record at least these).
ANALYSIS_TOPICS: dict[str, str] = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/torque_command": "sensor_msgs/msg/JointState",
    "/observer/external_torque": "sensor_msgs/msg/JointState",
    "/collision/event": "sensor_msgs/msg/JointState",
    "/controller/state": "std_msgs/msg/String",
    "/reaction/active": "std_msgs/msg/String",
    "/sim/contact_force": "geometry_msgs/msg/WrenchStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}

#: Name of the simulator's status on /diagnostics.
SIM_STATUS = "lwr_sim"
#: Name of the reaction controller's status on /diagnostics.
CONTROLLER_STATUS = "reaction_controller"
#: Name of the collision monitor's status on /diagnostics (read for a 'thresholds' key, if it has one).
MONITOR_STATUS = "collision_monitor"
#: Below this many messages to read, no progress is reported.
PROGRESS_MIN_MESSAGES = 10_000


class AnalysisError(ValueError):
    """The input cannot be analysed (not a bag, no /joint_states, malformed values, ...)."""


def stamps_to_seconds(stamps_ns: Sequence[int] | np.ndarray) -> np.ndarray:
    """Header stamps [ns] → times [s] (float64), the one conversion used everywhere.

    Both the bag loader and hand-built :class:`RunData` must use it, so that times from
    the two paths are bit-identical.
    """
    return np.asarray(stamps_ns, dtype=np.int64).reshape(-1) * 1e-9


def parse_thresholds(values: Sequence[float] | str, n: int = len(JOINT_NAMES)) -> np.ndarray:
    """Per-joint collision thresholds r_limit,j [Nm] from a sequence or ``"T1,...,T7"``.

    Raises
    ------
    AnalysisError
        Unless there are ``n`` finite, positive numbers.
    """
    try:
        items = [float(v) for v in (values.split(",") if isinstance(values, str) else values)]
    except (TypeError, ValueError) as exc:
        raise AnalysisError(f"thresholds must be {n} comma-separated numbers [Nm], got {values!r}") from exc
    if len(items) != n or not all(math.isfinite(v) and v > 0 for v in items):
        raise AnalysisError(f"thresholds must be {n} finite positive numbers [Nm], got {values!r}")
    return np.array(items)


@dataclass(frozen=True)
class CollisionEvent:
    """One ``/collision/event``.

    Attributes
    ----------
    time_s : float
        Detection time (header stamp) [s].
    joints : tuple of str
        Joints whose residual was over its limit.
    residuals : (k,) array
        Their residuals r_j [Nm].
    """

    time_s: float
    joints: tuple[str, ...]
    residuals: np.ndarray


@dataclass(frozen=True)
class StateChange:
    """One ``/controller/state`` value.

    Attributes
    ----------
    time_s : float or None
        Stamp of the state the controller changed at [s]: that of the first ``/torque_command``
        recorded after it (the controller publishes a change during the state's cycle, before that
        cycle's command, which echoes the state's stamp), else (no stamped command follows: a FAULT,
        the run's end) that of the last ``/joint_states`` sample recorded before it; ``None`` when it
        came before any state (e.g. the latched initial ``HOLD``). Not the last state before it in
        every case: the recorder's receive order across two processes follows the machine's load
        (a change at the state of 0.570 s was recorded before that state beside a CPU hog).
    state : str
        ``HOLD``, ``IMPEDANCE``, ``REACTION``, ``POST_REACTION`` or ``FAULT``.
    """

    time_s: float | None
    state: str


def _empty(n: int) -> np.ndarray:
    return np.zeros((0, n))


@dataclass
class RunData:
    """One recorded run as arrays; joint arrays are in :attr:`joint_names` order.

    Build it with :func:`load_run`, or by hand from in-memory arrays (times through
    :func:`stamps_to_seconds`).

    Attributes
    ----------
    name : str
        Label of the run (the bag directory's name).
    t : (N,) array
        ``/joint_states`` stamps [s], strictly increasing.
    q, dq : (N, n) arrays
        Measured joint positions [rad] and velocities [rad/s].
    tau_applied : (N, n) array
        Joint torque applied over the step that ended at the stamp, gravity
        compensation included [Nm] (NaN where a message had no effort).
    command_t, command : (M,), (M, n) arrays
        ``/torque_command``: stamp of the state it was computed from [s] and the torque
        on top of gravity compensation [Nm].
    residual_t, residual : (K,), (K, n) arrays
        ``/observer/external_torque``: stamps [s] and the residual r ≈ τ_ext [Nm].
    contact_t, contact_force : (L,), (L, 3) arrays, or None
        ``/sim/contact_force``: stamps [s] and the total contact force on the robot in
        base (``lwr_link_0``) axes [N]; ``None`` when the bag has no such topic.
    events : list of CollisionEvent
        ``/collision/event`` messages in order.
    controller_states : list of StateChange
        ``/controller/state`` values in order.
    reactions : list of dict
        Every ``/reaction/active`` JSON in order (strategy, a_des0, direction_base,
        basis_base, cause, time_s, frame, axes, ...).
    diagnostics : dict of str to dict
        Last key/values of each ``/diagnostics`` status, by status name.
    thresholds : (n,) array
        Collision thresholds r_limit,j [Nm].
    thresholds_source : str
        ``"given"``, ``"diagnostics"`` (the collision monitor's status) or ``"default"``
        (the collision monitor's default, the paper's 9, 9, 4, 4, 1.5, 1.5, 1.5 Nm).
    joint_names : tuple of str
        Joint order of the arrays.
    path : Path or None
        The bag directory.
    dropped_states : int
        ``/joint_states`` samples dropped because their stamp repeated or went back.
    rejects : Counter
        Messages skipped as malformed, by ``"<topic>: <reason>"``.
    topic_counts : dict of str to int
        Messages read per topic.
    """

    name: str
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau_applied: np.ndarray
    command_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    command: np.ndarray = field(default_factory=lambda: _empty(len(JOINT_NAMES)))
    residual_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    residual: np.ndarray = field(default_factory=lambda: _empty(len(JOINT_NAMES)))
    contact_t: np.ndarray | None = None
    contact_force: np.ndarray | None = None
    events: list[CollisionEvent] = field(default_factory=list)
    controller_states: list[StateChange] = field(default_factory=list)
    reactions: list[dict[str, Any]] = field(default_factory=list)
    diagnostics: dict[str, dict[str, str]] = field(default_factory=dict)
    thresholds: np.ndarray = field(default_factory=lambda: PAPER_THRESHOLDS.copy())
    thresholds_source: str = "default"
    joint_names: tuple[str, ...] = JOINT_NAMES
    path: Path | None = None
    dropped_states: int = 0
    rejects: Counter = field(default_factory=Counter)
    topic_counts: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        self.t = np.asarray(self.t, dtype=float)
        if self.t.ndim != 1 or self.t.size == 0:
            raise AnalysisError(f"run {self.name!r} has no /joint_states samples")
        if self.t.size > 1 and not np.all(np.diff(self.t) > 0):
            raise AnalysisError(f"run {self.name!r}: /joint_states stamps must be strictly increasing")
        for name in ("q", "dq", "tau_applied"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (self.t.size, n):
                raise AnalysisError(f"run {self.name!r}: {name} must have shape {(self.t.size, n)}, got {value.shape}")
            setattr(self, name, value)
        for times, values, width in (("command_t", "command", n), ("residual_t", "residual", n)):
            self._check_series(times, values, width)
        if (self.contact_t is None) != (self.contact_force is None):
            raise AnalysisError(f"run {self.name!r}: contact_t and contact_force go together")
        if self.contact_t is not None:
            self._check_series("contact_t", "contact_force", 3)
        self.thresholds = np.asarray(self.thresholds, dtype=float)
        if self.thresholds.shape != (n,):
            raise AnalysisError(f"run {self.name!r}: thresholds must have {n} values")
        self.joint_names = tuple(self.joint_names)

    def _check_series(self, times: str, values: str, width: int) -> None:
        t = np.asarray(getattr(self, times), dtype=float).reshape(-1)
        v = np.asarray(getattr(self, values), dtype=float).reshape(-1, width)
        if v.shape[0] != t.size:
            raise AnalysisError(f"run {self.name!r}: {times} and {values} differ in length")
        setattr(self, times, t)
        setattr(self, values, v)

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    @property
    def sim_diagnostics(self) -> dict[str, str] | None:
        """Last key/values of the simulator's status (``steps``, ``late``, ``missed``, ...), if recorded."""
        return self.diagnostics.get(SIM_STATUS)

    def reaction(self, index: int = 0) -> dict[str, Any] | None:
        """The ``index``-th reaction's ``/reaction/active`` JSON, or ``None`` if there is none."""
        return self.reactions[index] if -len(self.reactions) <= index < len(self.reactions) else None


# ---------------------------------------------------------------------- decoding


@lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _decode(store: Any, data: bytes, typename: str) -> Any:
    """Deserialise CDR bytes with rosbags, tolerating trailing padding as ROS 2 itself does.

    rmw's serialiser can leave a few bytes of alignment padding after the message (e.g.
    ``rclpy.serialization.serialize_message`` of a JointState), which rosbags' strict size
    check refuses; rclpy and mcap_ros2 ignore them, and so do we.
    """
    from rosbags.serde import SerdeError

    try:
        return store.deserialize_cdr(data, typename)
    except SerdeError as exc:
        if "size mismatch" not in str(exc):
            raise
    msgdef = store.get_msgdef(typename)
    decode = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
    message, _end = decode(memoryview(data)[4:], 0, msgdef.cls, store)
    return message


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class _JointArrays:
    """Collects one JointState topic in the robot's joint order: the suite's reader and validation
    (:class:`dcreact_ros.joint_state.JointStateReader`) on the recorded CDR bytes."""

    def __init__(
        self,
        topic: str,
        joint_names: tuple[str, ...],
        fields: tuple[str, ...],
        rejects: Counter,
        optional: tuple[str, ...] = (),
    ) -> None:
        self.topic = topic
        self.fields = (*fields, *optional)
        self.rejects = rejects
        self.reader = JointStateReader(joint_names, required=fields, optional=optional)
        self.stamps: list[int] = []
        self.values: dict[str, list[np.ndarray]] = {f: [] for f in self.fields}
        self._n = len(joint_names)

    def add(self, data: bytes) -> int | None:
        """Read one message; its stamp, or None when it is rejected (counted by reason)."""
        decoded = self.reader.read_raw(data)
        if decoded is None:
            self.rejects[f"{self.topic}: {self.reader.last_reason.replace('_', ' ')}"] += 1
            return None
        stamp, fields = decoded
        self.stamps.append(stamp)
        for f in self.fields:
            self.values[f].append(np.array(fields[f], dtype=float))
        return stamp

    def array(self, f: str) -> np.ndarray:
        return np.array(self.values[f]) if self.values[f] else _empty(self._n)


def _check_bag(bag_dir: Path) -> Any:
    if not bag_dir.exists():
        raise AnalysisError(f"{bag_dir} does not exist")
    if not bag_dir.is_dir():
        raise AnalysisError(f"{bag_dir} is not a directory (give the bag directory, which holds metadata.yaml)")
    try:
        info = bag_info(bag_dir)
    except BagError as exc:
        raise AnalysisError(str(exc)) from exc
    if not info.complete:
        unfinished = ", ".join(f.path for f in info.files if not f.complete)
        raise AnalysisError(f"{bag_dir}: {unfinished} not finished (recorder killed?); run `dcreact bag recover` first")
    return info


def load_run(
    bag_dir: str | os.PathLike[str],
    progress: Callable[[str], None] | None = None,
    *,
    thresholds: Sequence[float] | None = None,
    joint_names: Sequence[str] = JOINT_NAMES,
    name: str | None = None,
) -> RunData:
    """Read a bag into a :class:`RunData`.

    Parameters
    ----------
    bag_dir : str or PathLike
        The rosbag2 directory (``metadata.yaml`` + MCAP files).
    progress : callable, optional
        Called with a line of text at every 10 % of the messages read, on bags of at
        least :data:`PROGRESS_MIN_MESSAGES` messages of the topics read.
    thresholds : sequence of float, optional
        Collision thresholds [Nm]; else those the collision monitor reports on
        /diagnostics under a ``thresholds`` key, else its default (the paper's).
    joint_names : sequence of str
        Joint order of the arrays (the URDF's by default).
    name : str, optional
        Label of the run; the bag directory's name by default.

    Returns
    -------
    RunData

    Raises
    ------
    AnalysisError
        If ``bag_dir`` is missing or not a finished bag, a topic has an unexpected
        type, or the bag holds no valid ``/joint_states`` sample.
    """
    root = Path(bag_dir)
    info = _check_bag(root)
    types = {t.name: t.type for t in info.topics}
    if "/joint_states" not in types:
        raise AnalysisError(f"{root} has no /joint_states topic (topics: {sorted(types) or 'none'})")
    for topic, expected in ANALYSIS_TOPICS.items():
        if topic in types and types[topic] != expected:
            raise AnalysisError(f"{root}: {topic} has type {types[topic]}, expected {expected}")
    wanted = [t for t in ANALYSIS_TOPICS if t in types]
    counts = info.counts()
    total = sum(counts.get(t, 0) for t in wanted)
    joint_names = tuple(joint_names)
    rejects: Counter = Counter()
    states = _JointArrays("/joint_states", joint_names, ("position", "velocity"), rejects, optional=("effort",))
    commands = _JointArrays("/torque_command", joint_names, ("effort",), rejects)
    residuals = _JointArrays("/observer/external_torque", joint_names, ("effort",), rejects)
    contact_ns: list[int] = []
    contact: list[tuple[float, float, float]] = []
    events: list[CollisionEvent] = []
    changes: list[tuple[int | None, str]] = []
    undated: list[int] = []  # changes after the first state that no command has followed yet
    reactions: list[dict[str, Any]] = []
    diagnostics: dict[str, dict[str, str]] = {}
    read: Counter = Counter()
    last_state_ns: int | None = None
    dropped = 0
    store = _typestore()
    report = progress is not None and total >= PROGRESS_MIN_MESSAGES
    done = 0
    tenths = 1  # the next 10 % mark to report
    try:
        for message in iter_messages(root, wanted):
            done += 1
            if report and tenths <= 10 and done * 10 >= tenths * total:
                assert progress is not None
                progress(f"{root.name}: read {done} of {total} messages ({10 * tenths} %)")
                tenths += 1
            topic = message.topic
            read[topic] += 1
            if topic == "/joint_states":
                stamp = header_stamp_ns(message.data)
                if stamp is not None and last_state_ns is not None and stamp <= last_state_ns:
                    dropped += 1  # the simulator's start-up re-publication, or a stamp going back
                    continue
                added = states.add(message.data)
                if added is not None:
                    last_state_ns = added
                continue
            if topic == "/torque_command":
                command_ns = commands.add(message.data)
                if command_ns is not None:
                    for index in undated:  # the changes this cycle's command follows (StateChange.time_s)
                        changes[index] = (command_ns, changes[index][1])
                    undated.clear()
                continue
            if topic == "/observer/external_torque":
                residuals.add(message.data)
                continue
            try:
                msg = _decode(store, message.data, message.type)
            except Exception as exc:  # rosbags raises several types on corrupt CDR
                rejects[f"{topic}: undecodable ({type(exc).__name__})"] += 1
                continue
            if topic == "/sim/contact_force":
                f = msg.wrench.force
                contact_ns.append(_stamp_ns(msg.header))
                contact.append((float(f.x), float(f.y), float(f.z)))
            elif topic == "/collision/event":
                events.append(
                    CollisionEvent(
                        _stamp_ns(msg.header) * 1e-9, tuple(msg.name), np.asarray(msg.effort, dtype=float).copy()
                    )
                )
            elif topic == "/controller/state":
                if last_state_ns is not None:
                    undated.append(len(changes))
                changes.append((last_state_ns, str(msg.data)))
            elif topic == "/reaction/active":
                try:
                    reactions.append(json.loads(msg.data))
                except ValueError:
                    rejects["/reaction/active: not JSON"] += 1
            elif topic == "/diagnostics":
                for status in msg.status:
                    diagnostics[str(status.name)] = {str(kv.key): str(kv.value) for kv in status.values}
    except BagError as exc:
        raise AnalysisError(str(exc)) from exc
    if not states.stamps:
        reasons = ", ".join(f"{k} ({v})" for k, v in sorted(rejects.items()) if k.startswith("/joint_states"))
        raise AnalysisError(f"{root}: no valid /joint_states sample" + (f"; rejected: {reasons}" if reasons else ""))
    if thresholds is not None:
        limits, source = parse_thresholds(thresholds, len(joint_names)), "given"
    else:
        limits, source = _thresholds_from_diagnostics(diagnostics.get(MONITOR_STATUS), len(joint_names))
    return RunData(
        name=name or root.resolve().name,
        t=stamps_to_seconds(states.stamps),
        q=states.array("position"),
        dq=states.array("velocity"),
        tau_applied=states.array("effort"),
        command_t=stamps_to_seconds(commands.stamps),
        command=commands.array("effort"),
        residual_t=stamps_to_seconds(residuals.stamps),
        residual=residuals.array("effort"),
        contact_t=stamps_to_seconds(contact_ns) if "/sim/contact_force" in types else None,
        contact_force=np.array(contact).reshape(-1, 3) if "/sim/contact_force" in types else None,
        events=events,
        controller_states=[StateChange(None if ns is None else ns * 1e-9, s) for ns, s in changes],
        reactions=reactions,
        diagnostics=diagnostics,
        thresholds=limits,
        thresholds_source=source,
        joint_names=joint_names,
        path=root,
        dropped_states=dropped,
        rejects=rejects,
        topic_counts=dict(read),
    )


def _thresholds_from_diagnostics(values: Mapping[str, str] | None, n: int) -> tuple[np.ndarray, str]:
    """The collision monitor's thresholds if its status lists them (JSON list or comma-separated), else the default."""
    text = (values or {}).get("thresholds")
    if text:
        try:
            parsed = json.loads(text) if text.strip().startswith("[") else text
            return parse_thresholds(parsed, n), "diagnostics"
        except (ValueError, AnalysisError):
            pass
    return PAPER_THRESHOLDS.copy(), "default"
