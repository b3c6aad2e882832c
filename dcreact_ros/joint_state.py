"""``sensor_msgs/JointState`` without ROS: a fast CDR codec, and the reader that validates and orders it.

Every 1 kHz stream of the suite is a JointState (states, commands, residuals), and the analysis reads
the same messages back from bags, so the codec and the validation live here once, ROS-free.

Codec
-----

rclpy turns each received message into Python objects (a list of strings, three arrays, a
header) and back, which costs more than the control law. The suite's nodes instead take and
publish the serialized bytes (raw subscriptions, ``publish(bytes)``) and convert them here
with ``struct`` and ``numpy`` directly: ROS 2's XCDR1 little-endian layout, alignment
relative to the payload after the 4-byte encapsulation header.

Layout of a JointState::

    encapsulation  00 01 00 00          (CDR, little endian)
    header.stamp   int32 sec, uint32 nanosec
    header.frame_id  uint32 length (with NUL), bytes, NUL
    name           uint32 count, then per string: uint32 length (with NUL), bytes, NUL (4-aligned)
    position, velocity, effort   uint32 count, then doubles (8-aligned)

The other two messages of the 1 kHz paths have a fixed layout and are only encoded here
(:class:`WrenchStampedCodec`, :func:`encode_clock`): ``geometry_msgs/WrenchStamped`` (lwr_sim's contact
force, the observer's wrench) and ``rosgraph_msgs/Clock``::

    WrenchStamped  stamp (int32, uint32), frame_id (uint32 length, bytes, NUL), pad to 8, 6 doubles
    Clock          int32 sec, uint32 nanosec

So is every node's status (:func:`encode_diagnostic_array`): built as rclpy message objects it cost a node's
loop 300 to 500 µs per status, at 20 Hz during a run::

    DiagnosticArray  stamp, frame_id "", uint32 count 1, then one DiagnosticStatus: level (1 byte), name,
                     message, hardware_id (strings, 4-aligned), uint32 count, then per KeyValue: key, value
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "CdrError",
    "DecodedJointState",
    "JointStateCodec",
    "JointStateReader",
    "RejectCounter",
    "WrenchStampedCodec",
    "decode_joint_state",
    "encode_clock",
    "encode_diagnostic_array",
    "header_stamp_ns",
]

_ENCAPSULATION = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_STAMP_LE = struct.Struct("<iI").unpack_from
_STAMP_BE = struct.Struct(">iI").unpack_from


def header_stamp_ns(data: bytes) -> int | None:
    """The stamp at the start of a CDR message whose first field is a Header or a Time [ns].

    Both begin with ``int32 sec, uint32 nanosec`` right after the 4-byte encapsulation
    header; its second byte's low bit gives the byte order. ``None`` for a negative or
    malformed stamp.
    """
    if len(data) < 12:
        return None
    sec, nanosec = (_STAMP_LE if data[1] & 1 else _STAMP_BE)(data, 4)
    if sec < 0 or nanosec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nanosec


#: Longest string or sequence accepted (a corrupted length must not make us allocate gigabytes).
_MAX_COUNT = 1 << 16


class CdrError(ValueError):
    """The bytes are not a well-formed serialized JointState."""


@dataclass
class DecodedJointState:
    """A JointState as arrays (views into the received bytes where possible).

    Attributes
    ----------
    stamp_ns : int
        header.stamp in nanoseconds.
    names : tuple of str
        The joint names.
    position, velocity, effort : (k,) float64 arrays
        The three sequences (possibly empty).
    name_block : bytes
        The serialized ``name`` field, to recognise a repeated name list without decoding it.
    array_spans : tuple of three (offset, count)
        Where the doubles of position, velocity and effort lie in the bytes (offset from the start of the
        message [bytes], number of doubles; offset 0 for an empty sequence).
    """

    stamp_ns: int
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    name_block: bytes
    array_spans: tuple[tuple[int, int], ...] = ()


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) & ~(size - 1)


def _cdr_payload(data: bytes | memoryview, min_size: int) -> memoryview:
    """The serialized message as a view, checked to be little-endian CDR of at least ``min_size`` bytes
    (its payload starts at offset 4, after the encapsulation header)."""
    buf = memoryview(data)
    if len(buf) < min_size or bytes(buf[:4]) != _ENCAPSULATION:
        raise CdrError("not a little-endian CDR message")
    return buf


def _read_u32(buf: memoryview, pos: int) -> int:
    if pos + 4 > len(buf):
        raise CdrError("truncated")
    return _U32.unpack_from(buf, pos)[0]


def _read_string(buf: memoryview, pos: int, base: int) -> tuple[str, int]:
    pos = base + _align(pos - base, 4)
    length = _read_u32(buf, pos)
    pos += 4
    if length == 0 or length > _MAX_COUNT or pos + length > len(buf):
        raise CdrError("bad string length")
    raw = bytes(buf[pos : pos + length - 1])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CdrError("string is not UTF-8") from exc
    return text, pos + length


_EMPTY = np.empty(0)
_EMPTY.flags.writeable = False


def _read_doubles(buf: memoryview, pos: int, base: int) -> tuple[np.ndarray, int]:
    pos = base + _align(pos - base, 4)
    count = _read_u32(buf, pos)
    pos += 4
    if count > _MAX_COUNT:
        raise CdrError("bad sequence length")
    if count == 0:
        return _EMPTY, pos
    pos = base + _align(pos - base, 8)
    end = pos + 8 * count
    if end > len(buf):
        raise CdrError("truncated")
    return np.frombuffer(buf, dtype="<f8", count=count, offset=pos), end


def decode_joint_state(
    data: bytes | memoryview, known_names: tuple[bytes, tuple[str, ...]] | None = None
) -> DecodedJointState:
    """Decode a serialized JointState.

    Parameters
    ----------
    data : bytes
        The serialized message (with its encapsulation header).
    known_names : (bytes, tuple of str), optional
        A name block and its decoded names from an earlier message: when the new message
        carries the same block, its names are not decoded again.

    Raises
    ------
    CdrError
        On anything but a well-formed little-endian CDR JointState.
    """
    buf = _cdr_payload(data, 24)
    base = 4
    sec, nanosec = _STAMP.unpack_from(buf, base)
    if nanosec >= 1_000_000_000:
        raise CdrError("nanosec out of range")
    _, pos = _read_string(buf, base + 8, base)  # frame_id
    pos = base + _align(pos - base, 4)
    count = _read_u32(buf, pos)
    if count > _MAX_COUNT:
        raise CdrError("bad name count")
    start = pos
    pos += 4
    names: tuple[str, ...] | None = None
    if known_names is not None:
        block, decoded = known_names
        if bytes(buf[start : start + len(block)]) == block:
            names, pos = decoded, start + len(block)
    if names is None:
        out = []
        for _ in range(count):
            text, pos = _read_string(buf, pos, base)
            out.append(text)
        names = tuple(out)
    name_block = bytes(buf[start:pos])
    arrays = []
    spans = []
    for _ in range(3):  # position, velocity, effort
        values, pos = _read_doubles(buf, pos, base)
        arrays.append(values)
        spans.append((pos - 8 * len(values) if len(values) else 0, len(values)))
    return DecodedJointState(sec * 1_000_000_000 + nanosec, names, *arrays, name_block, tuple(spans))


#: Bytes between a layout's arrays that read as doubles at least this large would fail its one check every time.
_SMALL_GAP = 1e100


class _Layout:
    """The byte layout of one well-formed serialized JointState, to read the next ones of the same layout fast.

    A message of the same length whose bytes other than the stamp and the doubles are the same (the
    encapsulation, frame_id, names, counts and padding: everything the decoder reads to find its way) has its
    doubles at the same offsets, so they are read there without parsing. Anything else is parsed in full.

    The arrays are views of one run of doubles from the first array's start to the last one's end. The bytes
    between the arrays (a count and its padding) are fixed; when they read as small doubles, the run's squared
    norm is finite only if every array's is (JointStateReader's rule for its values): one check for the whole
    message, and the arrays one by one only when it fails.
    """

    def __init__(self, data: bytes | memoryview, decoded: DecodedJointState) -> None:
        self.size = len(data)
        self.spans = decoded.array_spans
        #: A message of this layout passed the reader's every check but its values' finiteness (set by the reader).
        self.checked = False
        cuts = [(4, 12), *((offset, offset + 8 * count) for offset, count in self.spans if count)]
        fixed = []
        pos = 0
        for start, end in cuts:
            if start > pos:
                fixed.append((pos, start, bytes(data[pos:start])))
            pos = end
        if pos < self.size:
            fixed.append((pos, self.size, bytes(data[pos:])))
        self.fixed = tuple(fixed)
        filled = [(offset, count) for offset, count in self.spans if count]
        self.run: tuple[int, int] | None = None  # (offset, count) of the run of doubles
        self.slices: tuple[slice | None, ...] = ()
        if filled:
            first = filled[0][0]
            count = (filled[-1][0] + 8 * filled[-1][1] - first) // 8
            if all((offset - first) % 8 == 0 for offset, _ in filled):
                run = np.frombuffer(data, dtype="<f8", count=count, offset=first).copy()
                gaps = np.ones(count, dtype=bool)
                for offset, n in filled:
                    gaps[(offset - first) // 8 : (offset - first) // 8 + n] = False
                if (np.abs(run[gaps]) < _SMALL_GAP).all():
                    self.run = (first, count)
                    self.slices = tuple(
                        slice((offset - first) // 8, (offset - first) // 8 + n) if n else None
                        for offset, n in self.spans
                    )

    def read(self, data: bytes | memoryview) -> tuple[int, tuple[np.ndarray, ...], bool] | None:
        """(stamp_ns, (position, velocity, effort), all finite) of a message of this layout, or None for any
        other. ``all finite``: every value of the three arrays is known finite (False: not known)."""
        if len(data) != self.size:
            return None
        for start, end, chunk in self.fixed:
            if data[start:end] != chunk:
                return None
        sec, nanosec = _STAMP.unpack_from(data, 4)
        if nanosec >= 1_000_000_000:
            return None
        if self.run is not None:
            run = np.frombuffer(data, dtype="<f8", count=self.run[1], offset=self.run[0])
            arrays = tuple(_EMPTY if part is None else run[part] for part in self.slices)
            return sec * 1_000_000_000 + nanosec, arrays, math.isfinite(float(run @ run))
        arrays = tuple(
            np.frombuffer(data, dtype="<f8", count=count, offset=offset) if count else _EMPTY
            for offset, count in self.spans
        )
        return sec * 1_000_000_000 + nanosec, arrays, False


class JointStateCodec:
    """Encodes JointStates with a fixed frame_id and name list (the prefix is serialized once).

    Parameters
    ----------
    names : sequence of str
        Joint names of every message.
    frame_id : str
        header.frame_id.
    """

    def __init__(self, names: Sequence[str], frame_id: str = "") -> None:
        self.names = tuple(names)
        body = bytearray()

        def put_string(text: str) -> None:
            body.extend(b"\x00" * (_align(len(body), 4) - len(body)))
            body.extend(_cdr_string(text))

        # Payload offsets start after the encapsulation; the stamp occupies payload bytes 0-7.
        body.extend(b"\x00" * 8)
        put_string(frame_id)
        body.extend(b"\x00" * (_align(len(body), 4) - len(body)))
        name_start = len(body)
        body.extend(_U32.pack(len(self.names)))
        for name in self.names:
            put_string(name)
        self.name_block = bytes(body[name_start:])
        self._prefix = bytes(body[8:])  # frame_id and names, after the stamp
        self._prefix_end = len(body)

    def encode(
        self,
        stamp_ns: int,
        position: np.ndarray | None = None,
        velocity: np.ndarray | None = None,
        effort: np.ndarray | None = None,
    ) -> bytes:
        """Serialized JointState with these arrays (``None`` = empty sequence)."""
        parts = [_cdr_stamp(stamp_ns), self._prefix]
        offset = self._prefix_end
        for values in (position, velocity, effort):
            pad = _align(offset, 4) - offset
            if pad:
                parts.append(b"\x00" * pad)
                offset += pad
            count = 0 if values is None else len(values)
            parts.append(_U32.pack(count))
            offset += 4
            if count:
                pad = _align(offset, 8) - offset
                if pad:
                    parts.append(b"\x00" * pad)
                    offset += pad
                parts.append(np.ascontiguousarray(values, dtype="<f8").tobytes())
                offset += 8 * count
        return b"".join(parts)


class WrenchStampedCodec:
    """Encodes ``geometry_msgs/WrenchStamped`` with a fixed frame_id (the part after the stamp is laid out once)."""

    def __init__(self, frame_id: str = "") -> None:
        frame = _cdr_string(frame_id)
        end = 8 + len(frame)  # payload offset after the stamp and the string
        self._frame = frame + b"\x00" * (_align(end, 8) - end)

    def encode(self, stamp_ns: int, force: Sequence[float], torque: Sequence[float]) -> bytes:
        """Serialized WrenchStamped: ``force`` (3,) [N] and ``torque`` (3,) [Nm] in the frame given at construction."""
        return b"".join((_cdr_stamp(stamp_ns), self._frame, _WRENCH.pack(*force, *torque)))


def encode_clock(stamp_ns: int) -> bytes:
    """Serialized ``rosgraph_msgs/Clock`` at ``stamp_ns`` [ns]: the stamp alone."""
    return _cdr_stamp(stamp_ns)


# After the stamp: an empty frame_id (its length 1 and its NUL, payload bytes 8 to 12), padding to 16, and a count of
# one status, whose level byte is at payload offset 20.
_DIAGNOSTIC_ARRAY_HEAD = _U32.pack(1) + b"\x00" * 4 + _U32.pack(1)


def encode_diagnostic_array(
    stamp_ns: int,
    level: bytes | int,
    name: str,
    message: str,
    hardware_id: str,
    values: Iterable[tuple[str, str]],
) -> bytes:
    """Serialized ``diagnostic_msgs/DiagnosticArray`` of one status, stamped ``stamp_ns`` [ns], frame_id empty.

    Parameters
    ----------
    level : bytes or int
        The status level: a DiagnosticStatus constant (``OK`` = ``b"\\x00"``, ...) or its value.
    name, message, hardware_id : str
        The status's strings (each cut at a NUL, as rclpy cuts them).
    values : iterable of (str, str)
        Its key/value pairs, in order.
    """
    level_byte = level if isinstance(level, bytes) else bytes((int(level),))
    if len(level_byte) != 1:
        raise ValueError(f"a status level is one byte, got {level!r}")
    pairs = list(values)
    out = bytearray(_cdr_stamp(stamp_ns) + _DIAGNOSTIC_ARRAY_HEAD + level_byte)
    for text in (name, message, hardware_id):
        _append_4_aligned(out, _cdr_string(text))
    _append_4_aligned(out, _U32.pack(len(pairs)))
    for key, value in pairs:
        _append_4_aligned(out, _cdr_string(key))
        _append_4_aligned(out, _cdr_string(value))
    return bytes(out)


def _append_4_aligned(out: bytearray, field: bytes) -> None:
    """Append a field that starts 4-aligned in the payload (after the 4-byte encapsulation), padding before it."""
    out += b"\x00" * (-(len(out) - 4) & 3)
    out += field


def _cdr_stamp(stamp_ns: int) -> bytes:
    """The encapsulation and a ``builtin_interfaces/Time`` at ``stamp_ns`` [ns]: how every stamped message starts."""
    return _ENCAPSULATION + _STAMP.pack(*divmod(int(stamp_ns), 1_000_000_000))


def _cdr_string(text: str) -> bytes:
    """A CDR string at a 4-aligned offset: uint32 length (with the NUL), UTF-8 bytes, NUL. A string ends at its first
    NUL, as rclpy's own serialization cuts it."""
    raw = text.encode("utf-8").split(b"\x00", 1)[0] + b"\x00"
    return _U32.pack(len(raw)) + raw


_WRENCH = struct.Struct("<6d")


# ---------------------------------------------------------------------------------------------- validation
class RejectCounter(Counter):
    """Counts rejected inputs by reason; ``total`` is their sum."""

    @property
    def total(self) -> int:
        return sum(self.values())

    def summary(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in sorted(self.items())) or "none"


class JointStateReader:
    """Validates a JointState and returns its arrays in model joint order.

    A message is accepted when it names every robot joint exactly once (in any order, extra
    joints ignored unless ``allow_extra`` is False), its ``required`` arrays have one entry per
    name and every used value is finite. An ``optional`` array may also be empty (it is then
    NaN-filled). Anything else is rejected with a reason, counted in :attr:`rejects`.

    Parameters
    ----------
    joint_names : sequence of str
        The robot's joints, in model order.
    required : iterable of {"position", "velocity", "effort"}
        Fields that must be present.
    optional : iterable of {"position", "velocity", "effort"}
        Fields read when present (one entry per name, finite), NaN when empty.
    allow_extra : bool
        Accept (and ignore) joints that are not the robot's; when False, a message must
        name exactly the robot's joints (a command to the hardware must).
    """

    FIELDS = ("position", "velocity", "effort")

    def __init__(
        self,
        joint_names: Sequence[str],
        required: Sequence[str] = FIELDS,
        allow_extra: bool = True,
        optional: Sequence[str] = (),
    ) -> None:
        self.joint_names = tuple(joint_names)
        self.allow_extra = allow_extra
        self.n = len(self.joint_names)
        unknown = (set(required) | set(optional)) - set(self.FIELDS)
        if unknown:
            raise ValueError(f"unknown JointState fields {sorted(unknown)}")
        self.required = tuple(f for f in self.FIELDS if f in required)
        self.optional = tuple(f for f in self.FIELDS if f in optional and f not in required)
        # (name, index in FIELDS, optional) of each field read, worked out once instead of at every message.
        self._read_fields = tuple(
            (name, self.FIELDS.index(name), name in self.optional) for name in self.required + self.optional
        )
        self.rejects = RejectCounter()
        self.last_reason = ""
        self._cached_names: tuple[str, ...] | None = None
        self._known_names: tuple[bytes, tuple[str, ...]] | None = None
        self._cached_order: np.ndarray | object | None = _INVALID
        self._layout: _Layout | None = None  # of the last well-formed message

    def _order(self, names: Sequence[str]) -> np.ndarray | object | None:
        """Message index of each model joint; ``None`` when already in model order; ``_INVALID``."""
        key = tuple(names)
        if key != self._cached_names:
            self._cached_names = key
            self._cached_order = _message_order(key, self.joint_names)
        return self._cached_order

    def read(self, msg: object) -> dict[str, np.ndarray] | None:
        """The fields of a message object (``name``, ``position``, ... attributes: an rclpy or a rosbags
        JointState) as float arrays in model order, or ``None`` (counted) if invalid."""
        arrays = [_EMPTY] * len(self.FIELDS)  # the fields not read stay empty: never converted, never checked
        for name, index, _ in self._read_fields:
            arrays[index] = np.asarray(getattr(msg, name), dtype=float)
        return self._validate(msg.name, arrays)

    @property
    def last_names(self) -> tuple[str, ...]:
        """Joint names of the last serialized message decoded by :meth:`read_raw` (for logs)."""
        return self._known_names[1] if self._known_names else ()

    def read_raw(self, data: bytes) -> tuple[int, dict[str, np.ndarray]] | None:
        """Like :meth:`read`, for a serialized JointState (a raw subscription's bytes, a bag's record).

        Returns
        -------
        (stamp_ns, fields) or None
            The header stamp [ns] and the fields in model order; ``None`` (counted) when the
            bytes are malformed or the message invalid.
        """
        fast = self._layout.read(data) if self._layout is not None else None
        if fast is not None:  # the layout of the last message: same names, arrays at the same offsets
            stamp_ns, arrays, finite = fast
            if finite and self._layout.checked:
                # The names and lengths are the layout's, which passed the checks in model order: only the
                # values' finiteness was left to check.
                return stamp_ns, {name: arrays[index] for name, index, _ in self._read_fields}
            names = self._known_names[1]
        else:
            try:
                msg = decode_joint_state(data, self._known_names)
            except CdrError:
                return self._reject("malformed")
            if self._known_names is None or msg.name_block != self._known_names[0]:
                self._known_names = (msg.name_block, msg.names)
            self._layout = _Layout(data, msg)
            stamp_ns, arrays, names = msg.stamp_ns, (msg.position, msg.velocity, msg.effort), msg.names
        fields = self._validate(names, arrays)
        if fields is None:
            return None
        if not self._layout.checked:
            # Whether the layout alone passes the checks: its fields in model order, none of them empty.
            self._layout.checked = self._cached_order is None and all(
                len(arrays[index]) == self.n for _, index, _ in self._read_fields
            )
        return stamp_ns, fields

    def _validate(self, names: Sequence[str], arrays: Sequence[np.ndarray]) -> dict[str, np.ndarray] | None:
        """The checks both readers share: names, lengths, finiteness; the fields in model order.

        ``arrays``: position, velocity and effort as the message has them (message order, possibly empty).
        """
        if len(names) < self.n:
            return self._reject("missing_joints")
        if not self.allow_extra and len(names) > self.n:
            return self._reject("extra_joints")
        order = self._order(names)
        if order is _INVALID:
            return self._reject("unknown_or_duplicate_names")
        out: dict[str, np.ndarray] = {}
        for name, index, optional in self._read_fields:
            values = arrays[index]
            if optional and len(values) == 0:
                out[name] = np.full(self.n, np.nan)
                continue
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
