"""Take a serialized message together with its publisher's GID, which rclpy 7.1 does not hand out.

rcl fills ``rmw_message_info_t.publisher_gid`` on every take, but rclpy (7.1.6, Jazzy) copies only the two
timestamps and the two sequence numbers of it into the message info it returns (measured: the dict has
``source_timestamp``, ``received_timestamp``, ``publication_sequence_number``,
``reception_sequence_number``). Following one commander needs the GID, so :class:`PublisherGidTake` calls
``rcl_take_serialized_message`` itself, through ctypes, on the subscription's own rcl handle (rclpy's
``Subscription.handle.pointer``), and returns what rclpy's raw take returns plus ``publisher_gid``.

It is the only place that reaches under rclpy: the layouts below are those of the rmw and
rcutils headers of ROS 2 Jazzy (``rmw/types.h``: ``RMW_GID_STORAGE_SIZE`` 16; ``rcutils/types/uint8_array.h``).
``test/integration/test_one_commander.py`` checks the GIDs against the graph's ``endpoint_gid`` of each
publisher. :class:`FollowedStream` puts a :class:`~dcreact_ros.gate.SourceFollower` on such a subscription,
with the log and the status of its refusals.

Use :func:`take_with_publisher_gid` on a raw subscription whose callback takes ``(data, info)``; the
production executor (:class:`dcreact_ros.ros.executor.WaitSetExecutor`, through
:func:`~dcreact_ros.ros.executor.take_polled`) then takes with it. Another executor takes with rclpy's own
take: ``info`` then has no ``publisher_gid`` (see :class:`dcreact_ros.gate.SourceFollower`).
"""

from __future__ import annotations

import contextlib
import ctypes
import weakref
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus

from dcreact_ros.gate import SourceFollower
from dcreact_ros.ros.io import log_throttled

__all__ = ["GID_SIZE", "FollowedStream", "PublisherGidTake", "gid_text", "take_with_publisher_gid"]

#: ``RMW_GID_STORAGE_SIZE`` of ROS 2 Jazzy [bytes].
GID_SIZE = 16
#: ``RCL_RET_SUBSCRIPTION_TAKE_FAILED``: nothing to take.
_TAKE_FAILED = 401
#: Initial capacity of a subscription's receive buffer [bytes]; rmw grows it for a larger message.
_INITIAL_CAPACITY = 4096


class _Allocator(ctypes.Structure):
    _fields_ = [
        ("allocate", ctypes.c_void_p),
        ("deallocate", ctypes.c_void_p),
        ("reallocate", ctypes.c_void_p),
        ("zero_allocate", ctypes.c_void_p),
        ("state", ctypes.c_void_p),
    ]


class _Uint8Array(ctypes.Structure):
    _fields_ = [
        ("buffer", ctypes.POINTER(ctypes.c_uint8)),
        ("buffer_length", ctypes.c_size_t),
        ("buffer_capacity", ctypes.c_size_t),
        ("allocator", _Allocator),
    ]


class _Gid(ctypes.Structure):
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):
    _fields_ = [
        ("source_timestamp", ctypes.c_int64),
        ("received_timestamp", ctypes.c_int64),
        ("publication_sequence_number", ctypes.c_uint64),
        ("reception_sequence_number", ctypes.c_uint64),
        ("publisher_gid", _Gid),
        ("from_intra_process", ctypes.c_bool),
    ]


class _Libraries:
    """librcl and librcutils, as rclpy has loaded them (looked up by name in the process)."""

    def __init__(self) -> None:
        import importlib.metadata

        import rclpy.impl.implementation_singleton  # noqa: F401  (loads librcl and librcutils into the process)

        # The layouts are Jazzy's (rclpy 7) and later ones'; Humble's GID has 24 bytes and no sequence numbers.
        version = importlib.metadata.version("rclpy")
        if int(version.split(".")[0]) < 7:
            raise OSError(f"the publisher GID take needs ROS 2 Jazzy or later (rclpy {version})")

        self.rcl = ctypes.CDLL("librcl.so")
        self.rcutils = ctypes.CDLL("librcutils.so")
        self.rcutils.rcutils_get_default_allocator.restype = _Allocator
        self.rcutils.rcutils_uint8_array_init.argtypes = [
            ctypes.POINTER(_Uint8Array),
            ctypes.c_size_t,
            ctypes.POINTER(_Allocator),
        ]
        self.rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        self.rcutils.rcutils_reset_error.argtypes = []
        self.rcl.rcl_take_serialized_message.argtypes = [
            ctypes.c_void_p,
            ctypes.POINTER(_Uint8Array),
            ctypes.POINTER(_MessageInfo),
            ctypes.c_void_p,
        ]


_libraries: _Libraries | None = None


def _libs() -> _Libraries:
    global _libraries
    if _libraries is None:
        _libraries = _Libraries()
    return _libraries


def gid_text(gid: bytes | None) -> str:
    """A GID as the hex text that /diagnostics shows ('' for none; ``others`` for the publishers past
    :data:`dcreact_ros.gate.MAX_REFUSED_SOURCES`)."""
    if gid is None:
        return ""
    return gid.hex() if gid else "others"


class PublisherGidTake:
    """``take(msg_type, raw)`` for one raw subscription: ``(data, info)`` with ``info["publisher_gid"]``, or None.

    Parameters
    ----------
    subscription : rclpy.subscription.Subscription
        A raw subscription (serialized messages).

    Raises
    ------
    ValueError
        If the subscription is not raw.
    OSError
        If librcl or librcutils cannot be found in the process.
    """

    def __init__(self, subscription: Any) -> None:
        if not subscription.raw:
            raise ValueError(f"{subscription.topic_name}: the publisher's GID is taken for raw subscriptions only")
        libs = _libs()
        self._handle = subscription.handle
        self._take = libs.rcl.rcl_take_serialized_message
        self._reset_error = libs.rcutils.rcutils_reset_error
        self._array = _Uint8Array()
        self._info = _MessageInfo()
        allocator = libs.rcutils.rcutils_get_default_allocator()
        if libs.rcutils.rcutils_uint8_array_init(ctypes.byref(self._array), _INITIAL_CAPACITY, ctypes.byref(allocator)):
            raise MemoryError("rcutils_uint8_array_init failed")
        weakref.finalize(self, libs.rcutils.rcutils_uint8_array_fini, ctypes.byref(self._array))

    def __call__(self, msg_type: Any = None, raw: bool = True) -> tuple[bytes, dict[str, Any]] | None:
        info = self._info
        with self._handle:
            rc = self._take(self._handle.pointer, ctypes.byref(self._array), ctypes.byref(info), None)
        if rc != 0:
            self._reset_error()
            if rc == _TAKE_FAILED:
                return None
            raise RuntimeError(f"rcl_take_serialized_message failed on {self._handle.get_topic_name()}: rc {rc}")
        data = ctypes.string_at(self._array.buffer, self._array.buffer_length)
        return data, {
            "source_timestamp": info.source_timestamp,
            "received_timestamp": info.received_timestamp,
            "publication_sequence_number": info.publication_sequence_number,
            "reception_sequence_number": info.reception_sequence_number,
            "publisher_gid": bytes(info.publisher_gid.data),
        }


def take_with_publisher_gid(subscription: Any) -> Any:
    """Make the production executor take ``subscription``'s messages with their publisher's GID; returns it.

    The subscription must be raw and its callback must take ``(data, info)``. Where the take cannot be made
    (another ROS 2 distribution), the messages come without a GID, as under another executor.
    """
    with contextlib.suppress(OSError):  # FollowedStream reports the messages as unidentified then
        subscription.dcreact_take = PublisherGidTake(subscription)
    return subscription


class FollowedStream:
    """One raw subscription kept to one publisher: a :class:`~dcreact_ros.gate.SourceFollower` with its log and status.

    Parameters
    ----------
    node : rclpy.node.Node
        The node (for its logger).
    subscription : rclpy.subscription.Subscription
        A raw subscription whose callback takes ``(data, info)``; it is taken with the publisher's GID.
    what : str
        What the stream carries, for the log ("commands", "states").
    rejects : collections.Counter
        The node's reject counter: each refused message counts once under ``reason``.
    reason : str
        The reject reason of a message from another publisher.
    report : callable
        Publishes the node's status: called at the first refusal (then the status goes at its own rate).
    """

    def __init__(self, node: Any, subscription: Any, what: str, rejects: Any, reason: str, report: Any) -> None:
        take_with_publisher_gid(subscription)
        self.follower = SourceFollower()
        self._node = node
        self._topic = subscription.topic_name
        self._what = what
        self._rejects = rejects
        self._reason = reason
        self._report = report
        self._gid: bytes | None = None
        self._reported = 0

    def admits(self, info: dict[str, Any]) -> bool:
        """Whether the message of ``info`` may go on to the gate; a refusal is counted and logged at ERROR."""
        gid = self._gid = info.get("publisher_gid")
        if self.follower.admits(gid):
            if gid is None and self.follower.unidentified == 1:
                self._node.get_logger().warning(
                    f"{self._topic}: messages come without their publisher's GID (an executor other than the "
                    "WaitSetExecutor): every publisher is let through, counted as unidentified"
                )
            return True
        self._rejects[self._reason] += 1
        log_throttled(
            self._node.get_logger(),
            "error",
            f"refused {self._topic}",
            lambda: (
                f"refused {self._topic} from publisher {gid_text(gid)}: following "
                f"{gid_text(self.follower.followed)} ({self.follower.refused_total} refused; ~/reset follows the next "
                "valid one)"
            ),
        )
        if self.follower.refused_total == 1:
            self._report()
        return False

    def adopt(self) -> None:
        """The last admitted message was valid: follow its publisher if none is followed yet."""
        if self.follower.adopt(self._gid):
            self._node.get_logger().info(
                f"following the {self._what} of publisher {gid_text(self._gid)} on {self._topic}"
            )

    def release(self) -> None:
        """Follow the next publisher of a valid message (a reset)."""
        self.follower.release()

    def status(self, level: bytes, message: str) -> tuple[bytes, str]:
        """A node's status level and message, raised to ERROR with the other publishers' GIDs after new refusals."""
        follower = self.follower
        if follower.refused_total <= self._reported:
            return level, message
        self._reported = follower.refused_total
        others = ", ".join(f"{gid_text(g)} ({n})" for g, n in sorted(follower.refused.items()))
        return DiagnosticStatus.ERROR, f"{message}; {self._what} from another publisher refused: {others}"

    def values(self, followed_key: str) -> dict[str, str]:
        """The follower's key/values for /diagnostics: the followed GID, the refusals, and each by GID."""
        follower = self.follower
        values = {
            followed_key: gid_text(follower.followed),
            f"refused_{self._reason}": str(follower.refused_total),
            f"unidentified_{self._what}": str(follower.unidentified),
        }
        for gid, count in sorted(follower.refused.items()):
            values[f"refused_from_{gid_text(gid)}"] = str(count)
        return values
