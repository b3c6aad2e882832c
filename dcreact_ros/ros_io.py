"""Message plumbing shared by the nodes: QoS, stamps, and JointState <-> arrays.

Nodes stay thin: they turn messages into numpy arrays here, call the core and
publish. Every rejection of an input message is counted by reason so that nodes
can report it (log, diagnostics) instead of crashing.
"""

from __future__ import annotations

import array
import math
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from dcreact_ros.cdr import CdrError, JointStateCodec, decode_joint_state

__all__ = [
    "CONTROL_QOS",
    "HEARTBEAT_LEASE_S",
    "LATCHED_LOG_QOS",
    "LATCHED_QOS",
    "JointStateReader",
    "JointStateWriter",
    "RejectCounter",
    "heartbeat_qos",
    "ns_to_stamp",
    "stamp_to_ns",
    "to_double_array",
]

#: Control streams (states, commands, residuals): the newest sample matters; reliable so
#: that lockstep never loses the one command it waits for.
CONTROL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Latched states (collision state, controller state): a late joiner gets the current value.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

#: For a reader that must see every change of a latched topic, not only the newest (a monitor, a test
#: probe): offered LATCHED_QOS matches it, and a busy reader keeps up to 100 unread changes instead of
#: one (with depth 1 a REACTION that ended before the reader took it was replaced by POST_REACTION).
LATCHED_LOG_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


#: Liveliness lease that a suite node offers on its heartbeat topic [s]. DDS declares the
#: writer dead this long after its process stops (even after SIGKILL).
HEARTBEAT_LEASE_S = 0.25


def heartbeat_qos(base: QoSProfile, lease_s: float = HEARTBEAT_LEASE_S) -> QoSProfile:
    """``base`` with AUTOMATIC liveliness and a finite lease, so that a subscriber notices a dead writer.

    A subscriber asking for a lease must ask for one at least as long as the writer offers
    (DDS QoS matching); the suite's readers ask for twice :data:`HEARTBEAT_LEASE_S`.
    """
    return QoSProfile(
        history=base.history,
        depth=base.depth,
        reliability=base.reliability,
        durability=base.durability,
        liveliness=LivelinessPolicy.AUTOMATIC,
        liveliness_lease_duration=Duration(seconds=lease_s),
    )


def stamp_to_ns(stamp: TimeMsg) -> int:
    """``builtin_interfaces/Time`` → integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, out: TimeMsg | None = None) -> TimeMsg:
    """Integer nanoseconds → ``builtin_interfaces/Time`` (filled in place when ``out`` is given)."""
    msg = TimeMsg() if out is None else out
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    msg.sec = sec
    msg.nanosec = nanosec
    return msg


def to_double_array(values: np.ndarray | Sequence[float]) -> array.array:
    """numpy vector → ``array.array('d')``, the cheapest thing to assign to a message field."""
    return array.array("d", np.ascontiguousarray(values, dtype=float).tobytes())


class RejectCounter(Counter):
    """Counts rejected inputs by reason; ``total`` is their sum."""

    @property
    def total(self) -> int:
        return sum(self.values())

    def summary(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in sorted(self.items())) or "none"


class JointStateReader:
    """Validates ``sensor_msgs/JointState`` and returns arrays in model joint order.

    A message is accepted when it names every robot joint exactly once (in any
    order, extra joints ignored), its ``position``/``velocity``/``effort`` arrays
    have one entry per name (the ones not ``required`` may be empty) and every
    used value is finite. Anything else is rejected with a reason, counted in
    :attr:`rejects`.

    Parameters
    ----------
    joint_names : sequence of str
        The robot's joints, in model order.
    required : iterable of {"position", "velocity", "effort"}
        Fields that must be present.
    allow_extra : bool
        Accept (and ignore) joints that are not the robot's; when False, a message must
        name exactly the robot's joints (a command to the hardware must).
    """

    FIELDS = ("position", "velocity", "effort")

    def __init__(self, joint_names: Sequence[str], required: Sequence[str] = FIELDS, allow_extra: bool = True) -> None:
        self.joint_names = tuple(joint_names)
        self.allow_extra = allow_extra
        self.n = len(self.joint_names)
        unknown = set(required) - set(self.FIELDS)
        if unknown:
            raise ValueError(f"unknown JointState fields {sorted(unknown)}")
        self.required = tuple(f for f in self.FIELDS if f in required)
        self.rejects = RejectCounter()
        self.last_reason = ""
        self._cached_names: tuple[str, ...] | None = None
        self._known_names: tuple[bytes, tuple[str, ...]] | None = None
        self._cached_order: np.ndarray | object | None = _INVALID

    def _order(self, names: Sequence[str]) -> np.ndarray | object | None:
        """Message index of each model joint; ``None`` when already in model order; ``_INVALID``."""
        key = tuple(names)
        if key != self._cached_names:
            self._cached_names = key
            self._cached_order = _message_order(key, self.joint_names)
        return self._cached_order

    def read(self, msg: JointState) -> dict[str, np.ndarray] | None:
        """The required fields as float arrays in model order, or ``None`` (counted) if invalid."""

        def field(name: str) -> np.ndarray:
            raw = getattr(msg, name)
            return np.frombuffer(raw, dtype=float) if isinstance(raw, array.array) else np.asarray(raw, float)

        return self._validate(msg.name, field)

    @property
    def last_names(self) -> tuple[str, ...]:
        """Joint names of the last serialized message decoded by :meth:`read_raw` (for logs)."""
        return self._known_names[1] if self._known_names else ()

    def read_raw(self, data: bytes) -> tuple[int, dict[str, np.ndarray]] | None:
        """Like :meth:`read`, for a serialized JointState (a raw subscription's bytes).

        Returns
        -------
        (stamp_ns, fields) or None
            The header stamp [ns] and the required fields in model order; ``None`` (counted)
            when the bytes are malformed or the message invalid.
        """
        try:
            msg = decode_joint_state(data, self._known_names)
        except CdrError:
            return self._reject("malformed")
        if self._known_names is None or msg.name_block != self._known_names[0]:
            self._known_names = (msg.name_block, msg.names)
        fields = self._validate(msg.names, lambda name: getattr(msg, name))
        return None if fields is None else (msg.stamp_ns, fields)

    def _validate(self, names: Sequence[str], field: Callable[[str], np.ndarray]) -> dict[str, np.ndarray] | None:
        """The checks both readers share: names, lengths, finiteness; the fields in model order."""
        if len(names) < self.n:
            return self._reject("missing_joints")
        if not self.allow_extra and len(names) > self.n:
            return self._reject("extra_joints")
        order = self._order(names)
        if order is _INVALID:
            return self._reject("unknown_or_duplicate_names")
        out: dict[str, np.ndarray] = {}
        for name in self.required:
            values = field(name)
            if len(values) != len(names):
                return self._reject(f"{name}_length")
            if order is not None:
                values = values[order]
            # One dot product is non-finite iff an entry is (or beyond 1e154, which no joint value is).
            if not math.isfinite(float(values @ values)):
                return self._reject(f"{name}_not_finite")
            out[name] = values
        return out

    def _reject(self, reason: str) -> None:
        self.rejects[reason] += 1
        self.last_reason = reason
        return None


_INVALID = object()


def _message_order(names: tuple[str, ...], joint_names: tuple[str, ...]) -> np.ndarray | object | None:
    if len(set(names)) != len(names):
        return _INVALID
    position = {name: i for i, name in enumerate(names)}
    if any(name not in position for name in joint_names):
        return _INVALID
    order = np.array([position[name] for name in joint_names], dtype=np.intp)
    if len(names) == len(joint_names) and np.array_equal(order, np.arange(len(names))):
        return None
    return order


class JointStateWriter:
    """Fills one reusable ``JointState`` with the robot's joint names and arrays, or serializes one.

    :meth:`serialize` gives the CDR bytes directly (for ``publisher.publish(bytes)``), which
    skips building a Python message on the 1 kHz paths.
    """

    def __init__(self, joint_names: Sequence[str], frame_id: str = "") -> None:
        self.msg = JointState()
        self.msg.name = list(joint_names)
        self.msg.header.frame_id = frame_id
        self.codec = JointStateCodec(joint_names, frame_id)

    def serialize(
        self,
        stamp_ns: int,
        position: np.ndarray | None = None,
        velocity: np.ndarray | None = None,
        effort: np.ndarray | None = None,
    ) -> bytes:
        """The serialized JointState [CDR], for a raw publish."""
        return self.codec.encode(stamp_ns, position, velocity, effort)

    def fill(
        self,
        stamp_ns: int,
        position: np.ndarray | None = None,
        velocity: np.ndarray | None = None,
        effort: np.ndarray | None = None,
    ) -> JointState:
        msg = self.msg
        ns_to_stamp(stamp_ns, msg.header.stamp)
        if position is not None:
            msg.position = to_double_array(position)
        if velocity is not None:
            msg.velocity = to_double_array(velocity)
        if effort is not None:
            msg.effort = to_double_array(effort)
        return msg
