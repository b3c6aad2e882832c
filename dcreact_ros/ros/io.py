"""Message plumbing shared by the nodes: QoS, stamps, and JointState <-> arrays.

Nodes stay thin: they turn messages into numpy arrays here, call the core and
publish. Every rejection of an input message is counted by reason so that nodes
can report it (log, diagnostics) instead of crashing.
"""

from __future__ import annotations

import array
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from dcreact_ros.joint_state import JointStateCodec

__all__ = [
    "CONTROL_QOS",
    "HEARTBEAT_LEASE_S",
    "LATCHED_LOG_QOS",
    "LATCHED_QOS",
    "JointStateWriter",
    "heartbeat_qos",
    "log_at",
    "ns_to_stamp",
    "pose_in_frame",
    "stamp_to_ns",
    "to_double_array",
]

#: Control streams (states, commands, residuals): reliable so that lockstep never loses the one command
#: it waits for, with 1 s of history at 1 kHz (KEEP_LAST 1000) so that a reader the machine's load holds
#: back (the observer, a recorder: lockstep does not wait for them; in real time nothing does) loses
#: nothing for that long. With 10, a loaded machine made the observer lose a state (a different residual
#: than on an idle one); with 100, a recorder beside a SCHED_FIFO loop lost 158 of 300000 commands in 5 min.
CONTROL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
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


#: The environment variable naming the executor every node spins in (``node_runner.make_executor``).
EXECUTOR_VARIABLE = "DCREACT_EXECUTOR"


def with_message_info(callback: Callable[[Any, dict[str, Any]], None]) -> Callable[..., None]:
    """``callback(message, info)`` in the form the process's executor can call.

    rclpy 7.1.6's EventsExecutor fails on every callback that takes the message info (``SystemError: null
    argument to internal routine``, raw or not; measured), so under it the callback gets an empty ``info``:
    no publisher GID, no receive time, as that executor's messages have none anyway.
    """
    if os.environ.get(EXECUTOR_VARIABLE) == "events":
        return lambda message: callback(message, {})
    return callback


#: Steady time after which each throttled log site may log again [s], by (logger name, site).
_NEXT_LOG_S: dict[tuple[str, str], float] = {}


def log_throttled(logger: Any, level: str, site: str, text: str | Callable[[], str], period_s: float = 1.0) -> bool:
    """Log at most once per ``period_s`` per (logger, ``site``); whether it logged.

    The check comes before anything else: rclpy's own ``throttle_duration_sec`` inspects the caller's
    frame and source file on every call, logged or not (measured: about 60 µs a call, so that a flood of
    refused messages cost a node most of its time in logging). ``text`` may be a callable, formatted only
    when it is logged.
    """
    key = (logger.name, site)
    now = time.monotonic()
    if now < _NEXT_LOG_S.get(key, -math.inf):
        return False
    _NEXT_LOG_S[key] = now + period_s
    log_at(logger, level, text() if callable(text) else text)
    return True


def log_at(logger: Any, level: str, text: str) -> None:
    """Log ``text`` at a level chosen at run time ("debug", "info", "warning", "error").

    One call site per level: rclpy's logger keys its per-call-site state by the calling line and
    refuses ("Logger severity cannot be changed between calls") a second severity from the same one.
    """
    if level == "error":
        logger.error(text)
    elif level == "warning":
        logger.warning(text)
    elif level == "debug":
        logger.debug(text)
    else:
        logger.info(text)


def pose_in_frame(msg: Any, frame: str) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) [m] and rotation matrix (3, 3) of a geometry_msgs/PoseStamped given in ``frame``.

    An empty ``header.frame_id`` means ``frame``.

    Raises
    ------
    ValueError
        If the pose is in another frame, or its values are not finite, or its quaternion is (nearly) zero.
    """
    given = msg.header.frame_id or frame
    p, o = msg.pose.position, msg.pose.orientation
    position = np.array([p.x, p.y, p.z])
    quat = np.array([o.x, o.y, o.z, o.w])
    norm = float(np.linalg.norm(quat))
    if given != frame:
        raise ValueError(f"the frame must be {frame}, got {given!r}")
    if not (np.isfinite(position).all() and np.isfinite(quat).all() and 1e-6 < norm < 1e150):
        raise ValueError("the position and the orientation must be finite, the quaternion not zero")
    x, y, z, w = quat / norm
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return position, rotation
