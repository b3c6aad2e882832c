"""The fast JointState CDR codec agrees with rclpy's serialization, and the raw reader with the object reader."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from helpers.model import JOINTS
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from dcreact_ros.joint_state import (
    CdrError,
    JointStateCodec,
    JointStateReader,
    decode_joint_state,
    encode_diagnostic_array,
)

NAMES = list(JOINTS)


def _message(names, position, velocity, effort, stamp_ns=1_234_567_890_123, frame_id="") -> JointState:
    msg = JointState(name=list(names), position=list(position), velocity=list(velocity), effort=list(effort))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = frame_id
    return msg


@pytest.mark.parametrize("frame_id", ["", "x", "lwr_link_0", "abcd"])
@pytest.mark.parametrize(("n_pos", "n_vel", "n_eff"), [(7, 7, 7), (0, 0, 7), (7, 0, 0), (3, 5, 1)])
def test_encode_is_read_back_by_rclpy(frame_id: str, n_pos: int, n_vel: int, n_eff: int) -> None:
    rng = np.random.default_rng(n_pos * 100 + n_vel * 10 + n_eff)
    codec = JointStateCodec(NAMES, frame_id)
    arrays = [rng.normal(size=k) for k in (n_pos, n_vel, n_eff)]
    data = codec.encode(98_765_432_101, *[a if a.size else None for a in arrays])
    msg = deserialize_message(data, JointState)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (98, 765_432_101)
    assert msg.header.frame_id == frame_id and list(msg.name) == NAMES
    for field, expected in zip(("position", "velocity", "effort"), arrays, strict=True):
        assert_array_equal(np.array(getattr(msg, field)), expected)


@pytest.mark.parametrize("frame_id", ["", "frame", "ab"])
def test_decode_reads_rclpy_serialization(frame_id: str) -> None:
    rng = np.random.default_rng(3)
    names = ["a", "bb", "ccc", "dddd", "e" * 9]
    arrays = [rng.normal(size=5), rng.normal(size=2), rng.normal(size=0)]
    data = serialize_message(_message(names, *arrays, stamp_ns=7_000_000_001, frame_id=frame_id))
    decoded = decode_joint_state(data)
    assert decoded.stamp_ns == 7_000_000_001 and decoded.names == tuple(names)
    for got, expected in zip((decoded.position, decoded.velocity, decoded.effort), arrays, strict=True):
        assert_array_equal(got, expected)
    # A known name block is recognised and gives the same result.
    again = decode_joint_state(data, (decoded.name_block, decoded.names))
    assert again.names == decoded.names
    assert_array_equal(again.velocity, decoded.velocity)


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\x00\x01\x00\x00",
        b"\x01\x00\x00\x00" + b"\x00" * 40,  # big-endian encapsulation: refused
        b"\x00\x01\x00\x00" + b"\x00" * 8 + b"\xff\xff\xff\x7f" + b"\x00" * 30,  # absurd frame_id length
    ],
)
def test_malformed_bytes_are_refused(data: bytes) -> None:
    with pytest.raises(CdrError):
        decode_joint_state(data)


def test_truncated_messages_are_refused() -> None:
    data = JointStateCodec(NAMES).encode(1, np.ones(7), np.ones(7), np.ones(7))
    for cut in range(4, len(data) - 1, 7):
        with pytest.raises(CdrError):
            decode_joint_state(data[:cut])


def _cases() -> list[JointState]:
    good = np.linspace(-0.5, 0.5, 7)
    permuted = [NAMES[i] for i in (3, 0, 6, 1, 5, 2, 4)]
    return [
        _message(NAMES, good, good, good),
        _message(permuted, good, good, good),
        _message([*NAMES, "gripper"], np.r_[good, 1.0], np.r_[good, 0.0], np.r_[good, 0.0]),
        _message(NAMES, np.r_[good[:6], np.nan], good, good),
        _message(NAMES, good, np.r_[good[:6], np.inf], good),
        _message(NAMES, good[:6], good, good),
        _message(NAMES[:6], good[:6], good[:6], good[:6]),
        _message([*NAMES[:6], "elbow"], good, good, good),
        _message([*NAMES[:6], NAMES[0]], good, good, good),
    ]


def test_raw_reader_agrees_with_the_object_reader() -> None:
    for msg in _cases():
        a, b = JointStateReader(NAMES), JointStateReader(NAMES)
        from_object = a.read(msg)
        from_raw = b.read_raw(serialize_message(msg))
        assert (from_object is None) == (from_raw is None)
        if from_object is None:
            assert a.last_reason == b.last_reason
            continue
        stamp, fields = from_raw
        assert stamp == 1_234_567_890_123
        for key in from_object:
            assert_array_equal(fields[key], from_object[key])


def test_raw_reader_counts_malformed_bytes() -> None:
    reader = JointStateReader(NAMES)
    assert reader.read_raw(b"\x00\x01\x00\x00garbage") is None
    assert reader.rejects["malformed"] == 1


def test_optional_fields_are_nan_when_empty_and_checked_when_present() -> None:
    good = np.linspace(-0.5, 0.5, 7)
    permuted = [NAMES[i] for i in (3, 0, 6, 1, 5, 2, 4)]
    order = [NAMES.index(name) for name in permuted]  # message entry i is model joint order[i]

    def both(msg: JointState) -> tuple[JointStateReader, dict | None, JointStateReader, tuple | None]:
        a = JointStateReader(NAMES, required=("position", "velocity"), optional=("effort",))
        b = JointStateReader(NAMES, required=("position", "velocity"), optional=("effort",))
        return a, a.read(msg), b, b.read_raw(serialize_message(msg))

    _, empty, _, raw = both(_message(NAMES, good, good, []))
    for fields in (empty, raw[1]):
        assert_array_equal(fields["position"], good)
        assert fields["effort"].shape == (7,) and np.isnan(fields["effort"]).all()
    _, present, _, raw = both(_message(permuted, good[order], good[order], 2 * good[order]))
    for fields in (present, raw[1]):
        assert_array_equal(fields["effort"], 2 * good)  # in model order, like the required ones
    for effort, reason in ((np.r_[good[:6], np.nan], "effort_not_finite"), (good[:6], "effort_length")):
        a, from_object, b, from_raw = both(_message(NAMES, good, good, effort))
        assert from_object is None and from_raw is None
        assert a.last_reason == b.last_reason == reason and a.rejects[reason] == 1
    # A required field may not be empty.
    a, from_object, _, _ = both(_message(NAMES, good, [], good))
    assert from_object is None and a.last_reason == "velocity_length"
    with pytest.raises(ValueError, match="torque"):
        JointStateReader(NAMES, optional=("torque",))


@pytest.mark.parametrize("frame_id", ["", "w", "base", "lwr_base_link", "ümlaut_frame"])
def test_wrench_stamped_and_clock_encode_as_rclpy_reads_them(frame_id: str) -> None:
    """The fixed-layout codecs of the 1 kHz paths: every padding after the frame_id (lengths 0 to 13 bytes, UTF-8
    too), stamps at both ends of the nanoseconds, and the values bit for bit."""
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock

    from dcreact_ros.joint_state import WrenchStampedCodec, encode_clock

    rng = np.random.default_rng(len(frame_id))
    codec = WrenchStampedCodec(frame_id)
    for stamp_ns in (0, 1, 999_999_999, 1_750_000_000_123_456_789):
        force, torque = rng.normal(0.0, 100.0, 3), rng.normal(0.0, 10.0, 3)
        msg = deserialize_message(codec.encode(stamp_ns, force, torque), WrenchStamped)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp_ns, 1_000_000_000)
        assert msg.header.frame_id == frame_id
        w = msg.wrench
        assert_array_equal([w.force.x, w.force.y, w.force.z], force)
        assert_array_equal([w.torque.x, w.torque.y, w.torque.z], torque)
        clock = deserialize_message(encode_clock(stamp_ns), Clock).clock
        assert (clock.sec, clock.nanosec) == divmod(stamp_ns, 1_000_000_000)
    # The same length as rclpy's own serialization (whose padding bytes are not zeroed, so only the length compares).
    reference = WrenchStamped()
    reference.header.frame_id = frame_id
    assert len(codec.encode(5, np.zeros(3), np.zeros(3))) == len(serialize_message(reference))


_NAME_LISTS = (NAMES, [NAMES[i] for i in (3, 0, 6, 1, 5, 2, 4)], [*NAMES, "gripper"], NAMES[:6])
_VALUES = st.one_of(st.floats(-1e3, 1e3), st.sampled_from([np.nan, np.inf, -np.inf]))


@st.composite
def _layouts(draw: st.DrawFn) -> tuple[list[str], list[int], str]:
    names = draw(st.sampled_from(_NAME_LISTS))
    lengths = [draw(st.sampled_from([0, len(names), len(names) - 1])) for _ in range(3)]
    return names, lengths, draw(st.sampled_from(["", "w"]))


@st.composite
def _sequences(draw: st.DrawFn) -> list[bytes]:
    """JointStates mostly of one layout, some of others, their values anything; some with one byte changed anywhere."""
    base = draw(_layouts())
    out = []
    for _ in range(draw(st.integers(1, 12))):
        names, lengths, frame_id = base if draw(st.integers(0, 3)) else draw(_layouts())
        arrays = [draw(st.lists(_VALUES, min_size=k, max_size=k)) for k in lengths]
        stamp = draw(st.integers(0, 2**40))
        data = bytearray(serialize_message(_message(names, *arrays, stamp_ns=stamp, frame_id=frame_id)))
        if not draw(st.integers(0, 3)):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        out.append(bytes(data))
    return out


# The suite's readers: the controller's states (and a reader of all three), the monitor's residuals, lwr_sim's
# commands. A field not read may hold anything, and must not matter.
_READERS = ({"required": ("position", "velocity"), "optional": ("effort",)}, {"required": ("effort",)})


@settings(max_examples=300, deadline=None)
@given(_sequences(), st.sampled_from(_READERS))
def test_a_reader_that_saw_earlier_messages_reads_each_as_a_fresh_reader_does(
    messages: list[bytes], reads: dict[str, tuple[str, ...]]
) -> None:
    """The layout of the last message is reused only where it is that message's layout: same result, same reason."""
    warm = JointStateReader(NAMES, **reads)
    for data in messages:
        fresh = JointStateReader(NAMES, **reads)
        expected, got = fresh.read_raw(data), warm.read_raw(data)
        assert (got is None) == (expected is None)
        if expected is None:
            assert warm.last_reason == fresh.last_reason
            continue
        assert got[0] == expected[0] and got[1].keys() == expected[1].keys()
        for key, values in expected[1].items():
            assert_array_equal(got[1][key], values)


def test_a_message_of_the_last_layout_is_read_without_parsing(monkeypatch: pytest.MonkeyPatch) -> None:
    codec = JointStateCodec(NAMES)
    reader = JointStateReader(NAMES)
    reader.read_raw(codec.encode(1, np.zeros(7), np.zeros(7), np.zeros(7)))

    def no_parse(*args: object) -> None:
        raise AssertionError("parsed")

    monkeypatch.setattr("dcreact_ros.joint_state.decode_joint_state", no_parse)
    values = np.linspace(-1.0, 1.0, 7)
    stamp, fields = reader.read_raw(codec.encode(2_000_000_001, values, 2 * values, 3 * values))
    assert stamp == 2_000_000_001
    for key, scale in (("position", 1), ("velocity", 2), ("effort", 3)):
        assert_array_equal(fields[key], scale * values)
    with pytest.raises(AssertionError, match="parsed"):  # another layout (no effort) is parsed
        reader.read_raw(codec.encode(3, values, values))


_TEXT = st.text(max_size=12)  # any Unicode, the empty string too


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**40),
    st.sampled_from([DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE, 2]),
    _TEXT,
    _TEXT,
    _TEXT,
    st.lists(st.tuples(_TEXT, _TEXT), max_size=6),
)
def test_a_status_encoded_by_hand_is_the_one_rclpy_reads(
    stamp_ns: int, level: bytes | int, name: str, message: str, hardware_id: str, pairs: list[tuple[str, str]]
) -> None:
    data = encode_diagnostic_array(stamp_ns, level, name, message, hardware_id, pairs)
    array = deserialize_message(data, DiagnosticArray)
    assert (array.header.stamp.sec, array.header.stamp.nanosec) == divmod(stamp_ns, 1_000_000_000)
    assert array.header.frame_id == ""
    (status,) = array.status
    assert status.level == (level if isinstance(level, bytes) else bytes((level,)))

    def cut(text: str) -> str:  # a string ends at its first NUL, as rclpy cuts it too
        return text.split("\x00", 1)[0]

    assert (status.name, status.message, status.hardware_id) == (cut(name), cut(message), cut(hardware_id))
    assert [(kv.key, kv.value) for kv in status.values] == [(cut(k), cut(v)) for k, v in pairs]
    # rclpy's own serialization has the same length (its padding bytes are not zeroed, so only the length compares).
    reference = DiagnosticArray(status=[status])
    reference.header.stamp = array.header.stamp
    assert len(serialize_message(reference)) == len(data)


def test_a_status_level_is_one_byte() -> None:
    with pytest.raises(ValueError, match="one byte"):
        encode_diagnostic_array(0, b"\x00\x01", "n", "", "", [])
