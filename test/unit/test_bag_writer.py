"""The rosbag2 MCAP writer: what rosbags and mcap_ros2 read back, metadata.yaml, splits, chunk boundaries."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from helpers.bags import T0_NS, TYPESTORE, joint_state, stamp
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Empty, String

from dcreact_ros.bag import (
    BackgroundWriter,
    BagError,
    BagExistsError,
    BagWriter,
    message_definition,
    qos_profile,
    recover_bag,
    type_description_hash,
)
from dcreact_ros.bag.metadata import parse_qos_profiles, read_metadata


def make_messages(n: int = 20) -> list[tuple[str, str, Any, int, int | None]]:
    """(topic, type, message, log time, header stamp) for several types, n of each, stamps 1 ms apart."""
    out: list[tuple[str, str, Any, int, int | None]] = []
    for k in range(n):
        ns = T0_NS + k * 1_000_000
        wrench = WrenchStamped()
        wrench.header.stamp = stamp(ns)
        wrench.header.frame_id = "lwr_link_0"
        wrench.wrench.force.x = 1.5 * k
        wrench.wrench.torque.z = -0.25 * k
        diag = DiagnosticArray()
        diag.header.stamp = stamp(ns)
        diag.status = [
            DiagnosticStatus(
                level=b"\x01", name="bag_recorder", message=f"ok {k}", values=[KeyValue(key="k", value=str(k))]
            )
        ]
        received = ns + 150_000  # the receive time trails the stamp
        out += [
            ("/joint_states", "sensor_msgs/msg/JointState", joint_state(ns, k), received, ns),
            ("/observer/external_wrench", "geometry_msgs/msg/WrenchStamped", wrench, received + 1, ns),
            ("/collision/detected", "std_msgs/msg/Bool", Bool(data=k % 2 == 0), received + 2, None),
            ("/controller/state", "std_msgs/msg/String", String(data=f"STATE_{k}"), received + 3, None),
            ("/clock", "rosgraph_msgs/msg/Clock", Clock(clock=stamp(ns)), received + 4, ns),
            ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", diag, received + 5, ns),
            ("/reaction/trigger", "std_msgs/msg/Empty", Empty(), received + 6, None),
        ]
    return out


def _floats(values: Any) -> list[float]:
    return [float(v) for v in values]


def key(topic: str, m: Any) -> Any:
    """The content of a message, comparable whether it came from rclpy, rosbags or mcap_ros2."""
    if topic == "/joint_states":
        return (m.header.stamp.sec, m.header.stamp.nanosec, list(m.name), _floats(m.position), _floats(m.effort))
    if topic == "/observer/external_wrench":
        return (m.header.stamp.nanosec, m.header.frame_id, float(m.wrench.force.x), float(m.wrench.torque.z))
    if topic == "/collision/detected":
        return bool(m.data)
    if topic == "/controller/state":
        return str(m.data)
    if topic == "/clock":
        return (m.clock.sec, m.clock.nanosec)
    if topic == "/diagnostics":
        return (
            m.header.stamp.nanosec,
            [(s.name, s.message, [(v.key, v.value) for v in s.values]) for s in m.status],
        )
    if topic == "/reaction/trigger":
        return ()
    raise AssertionError(topic)


QOS = {
    "/collision/detected": [qos_profile(depth=1, durability="transient_local")],
    "/controller/state": [qos_profile(depth=1, durability="transient_local")],
}


def write_bag(path: Path, messages: list[tuple[str, str, Any, int, int | None]], **options: Any) -> dict[str, int]:
    """Write ``messages`` with a BagWriter; returns the count per topic."""
    counts: dict[str, int] = defaultdict(int)
    with BagWriter(path, **options) as writer:
        ids: dict[str, int] = {}
        for topic, msgtype, msg, received, header in messages:
            if topic not in ids:
                ids[topic] = writer.add_topic(
                    topic, msgtype, offered_qos_profiles=QOS.get(topic, [qos_profile(depth=10)])
                )
            writer.write(ids[topic], serialize_message(msg), received, header)
            counts[topic] += 1
    return dict(counts)


def mcap_files(bag: Path) -> list[Path]:
    return [bag / p for p in read_metadata(bag)["relative_file_paths"]]


def test_roundtrip_is_read_by_rosbags_and_by_mcap_ros2(tmp_path: Path) -> None:
    messages = make_messages(20)
    bag = tmp_path / "bag"
    counts = write_bag(bag, messages)
    expected: dict[str, list[Any]] = defaultdict(list)
    stamps: dict[str, list[tuple[int, int]]] = defaultdict(list)
    for topic, _type, msg, received, header in messages:
        expected[topic].append(key(topic, msg))
        stamps[topic].append((received, received if header is None else header))
    types = {topic: msgtype for topic, msgtype, *_ in messages}

    # rosbags: the directory reader matches metadata.yaml to the MCAP channels and deserialises.
    got: dict[str, list[Any]] = defaultdict(list)
    with Reader(bag) as reader:
        assert reader.message_count == len(messages)
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        for connection in reader.connections:
            assert connection.msgtype == types[connection.topic]
            assert connection.digest == type_description_hash(connection.msgtype)
            assert connection.msgdef.data == message_definition(connection.msgtype).text
        for connection, _timestamp, raw in reader.messages():
            got[connection.topic].append(key(connection.topic, TYPESTORE.deserialize_cdr(raw, connection.msgtype)))
        assert reader.ros_distro == "jazzy"
    assert got == expected

    # mcap + mcap_ros2: decodes every message from the definitions embedded in the file alone.
    decoded: dict[str, list[Any]] = defaultdict(list)
    times: dict[str, list[tuple[int, int]]] = defaultdict(list)
    (path,) = mcap_files(bag)
    with open(path, "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(messages)
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == message_definition(schema.name).text
        for _schema, channel, message, value in reader.iter_decoded_messages(log_time_order=True):
            assert channel.message_encoding == "cdr"
            decoded[channel.topic].append(key(channel.topic, value))
            times[channel.topic].append((message.log_time, message.publish_time))
        (record,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    assert decoded == expected
    assert times == stamps  # log time = receive time, publish time = header stamp (else receive time)
    inner = yaml.safe_load(record.metadata["serialized_metadata"])
    assert inner["message_count"] == len(messages) and inner["version"] == 9
    assert record.metadata["ROS_DISTRO"] == "jazzy"

    # metadata.yaml: counts, times, files, QoS identical to the channels' offered_qos_profiles.
    info = read_metadata(bag)
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["ros_distro"] == "jazzy"
    assert info["message_count"] == len(messages)
    first, last = min(r for *_, r, _h in messages), max(r for *_, r, _h in messages)
    assert info["starting_time"]["nanoseconds_since_epoch"] == first
    assert info["duration"]["nanoseconds"] == last - first
    assert info["files"] == [
        {
            "path": path.name,
            "starting_time": {"nanoseconds_since_epoch": first},
            "duration": {"nanoseconds": last - first},
            "message_count": len(messages),
        }
    ]
    listed = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {name: t["message_count"] for name, t in listed.items()} == counts
    for channel in summary.channels.values():
        meta = listed[channel.topic]["topic_metadata"]
        assert parse_qos_profiles(channel.metadata["offered_qos_profiles"]) == meta["offered_qos_profiles"]
        assert channel.metadata["topic_type_hash"] == meta["type_description_hash"]
    assert listed["/collision/detected"]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"


def test_message_definition_has_rosbag2_layout() -> None:
    text = message_definition("sensor_msgs/msg/JointState").text
    msg_file = (Path(sys.prefix) / "share" / "sensor_msgs" / "msg" / "JointState.msg").read_text()
    assert text.startswith(msg_file)
    blocks = text.split("\n" + "=" * 80 + "\n")
    assert [b.splitlines()[0] for b in blocks[1:]] == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    diag = message_definition("diagnostic_msgs/msg/DiagnosticArray").text
    headers = sorted(line for line in diag.splitlines() if line.startswith("MSG: "))
    assert headers == [
        "MSG: builtin_interfaces/Time",
        "MSG: diagnostic_msgs/DiagnosticStatus",
        "MSG: diagnostic_msgs/KeyValue",
        "MSG: std_msgs/Header",
    ]
    assert type_description_hash("std_msgs/msg/Bool") == TYPESTORE.hash_rihs01("std_msgs/msg/Bool")


def _joint_stream(n: int, period_ns: int = 1_000_000) -> list[tuple[str, str, Any, int, int | None]]:
    return [
        (
            "/joint_states",
            "sensor_msgs/msg/JointState",
            joint_state(T0_NS + k * period_ns, k),
            T0_NS + k * period_ns,
            None,
        )
        for k in range(n)
    ]


def _read_stamps(bag: Path) -> list[int]:
    with Reader(bag) as reader:
        return [
            TYPESTORE.deserialize_cdr(raw, c.msgtype).header.stamp.nanosec
            + 1_000_000_000 * TYPESTORE.deserialize_cdr(raw, c.msgtype).header.stamp.sec
            for c, _t, raw in reader.messages()
        ]


def _data_end(path: Path) -> int:
    """Offset where the last chunk's message index ends [bytes]."""
    with open(path, "rb") as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None
    last = max(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    return last.chunk_start_offset + last.chunk_length + last.message_index_length


def _file_counts(path: Path) -> int:
    with open(path, "rb") as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None and summary.statistics is not None
    return summary.statistics.message_count


def test_split_by_size_gives_files_listed_in_order(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    max_size = 32 * 1024
    write_bag(bag, _joint_stream(2000), chunk_size_bytes=4096, compression="none", max_bag_size_bytes=max_size)
    info = read_metadata(bag)
    files = mcap_files(bag)
    assert len(files) >= 10, [f.name for f in files]
    assert sorted(p.name for p in bag.glob("*.mcap")) == sorted(f.name for f in files)
    assert [f.name for f in files] == [f"bag_{i}.mcap" for i in range(len(files))]
    for path in files[:-1]:
        # As with rosbag2, the data section fills up to the limit; summary and metadata record come on top.
        end = _data_end(path)
        assert 0.75 * max_size <= end <= max_size + 1024, (path.name, end)
        assert path.stat().st_size <= end + 12 * 1024
    assert [f["message_count"] for f in info["files"]] == [_file_counts(p) for p in files]
    assert info["message_count"] == 2000
    assert _read_stamps(bag) == [T0_NS + k * 1_000_000 for k in range(2000)]


def test_split_by_duration(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    write_bag(bag, _joint_stream(550), max_bag_duration_s=0.1)
    info = read_metadata(bag)
    assert len(info["files"]) == 6
    for entry in info["files"]:
        assert entry["duration"]["nanoseconds"] <= 100_000_000
    assert [f["message_count"] for f in info["files"]] == [_file_counts(p) for p in mcap_files(bag)]
    assert sum(f["message_count"] for f in info["files"]) == 550
    assert _read_stamps(bag) == [T0_NS + k * 1_000_000 for k in range(550)]


def _snapshot_count(bag: Path, dest: Path) -> int:
    """Copy the bag as it is on disk now (the writer still open), recover the copy, count its messages."""
    shutil.copytree(bag, dest)
    return recover_bag(dest).message_count


def test_forced_chunk_is_on_disk_while_the_writer_is_open(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    writer = BagWriter(bag, chunk_size_bytes=10_000_000, max_chunk_interval_s=math.inf)
    topic = writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    for k in range(300):
        writer.write(topic, serialize_message(joint_state(T0_NS + k, k)), T0_NS + k)
    assert _snapshot_count(bag, tmp_path / "before_flush") == 0  # all still in the open chunk
    writer.flush()
    assert _snapshot_count(bag, tmp_path / "after_flush") == 300
    for k in range(300, 500):
        writer.write(topic, serialize_message(joint_state(T0_NS + k, k)), T0_NS + k)
    assert _snapshot_count(bag, tmp_path / "open_chunk") == 300
    assert writer.close().message_count == 500
    assert _read_stamps(bag) == [T0_NS + k for k in range(500)]


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_chunk_closes_after_max_interval(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    clock = FakeClock()
    writer = BagWriter(bag, max_chunk_interval_s=0.5, clock=clock)
    topic = writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    for k in range(100):
        writer.write(topic, serialize_message(joint_state(T0_NS + k, k)), T0_NS + k)
    clock.t = 0.49
    assert not writer.poll()
    assert _snapshot_count(bag, tmp_path / "young") == 0
    clock.t = 0.5
    assert writer.poll()  # the idle path (a timer or the writer thread)
    assert _snapshot_count(bag, tmp_path / "polled") == 100
    for k in range(100, 150):
        writer.write(topic, serialize_message(joint_state(T0_NS + k, k)), T0_NS + k)
    clock.t = 1.1
    writer.write(topic, serialize_message(joint_state(T0_NS + 150, 150)), T0_NS + 150)  # the write path
    assert _snapshot_count(bag, tmp_path / "written") == 151
    writer.close()


def test_bag_directory_is_never_overwritten(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    write_bag(bag, _joint_stream(3))
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(BagExistsError, match="not empty"):
        BagWriter(bag)
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before
    (tmp_path / "empty").mkdir()
    BagWriter(tmp_path / "empty").close()  # an empty directory is fine
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(BagError, match="cannot create"):
        BagWriter(blocker / "bag")
    with pytest.raises(BagExistsError):
        BagWriter(blocker)
    with pytest.raises(ValueError, match="max_bag_size_bytes"):
        BagWriter(tmp_path / "tiny", max_bag_size_bytes=100)
    assert not (tmp_path / "tiny").exists()


def test_metadata_yaml_exists_from_the_start_and_is_final_after_close(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    writer = BagWriter(bag)
    start = read_metadata(bag)
    assert start["message_count"] == 0 and start["relative_file_paths"] == ["bag_0.mcap"]
    topic = writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    for k in range(10):
        writer.write(topic, serialize_message(joint_state(T0_NS + k, k)), T0_NS + k)
    writer.close()
    writer.close()  # a second close is harmless
    final = read_metadata(bag)
    assert final["message_count"] == 10
    assert final["topics_with_message_count"][0]["message_count"] == 10
    assert not (bag / "metadata.yaml.tmp").exists()


def test_background_writer_keeps_order_and_counts(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    background = BackgroundWriter(BagWriter(bag, chunk_size_bytes=8192))
    topic = background.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    assert background.add_topic("/joint_states", "sensor_msgs/msg/JointState") == topic
    with pytest.raises(ValueError, match="already recorded"):
        background.add_topic("/joint_states", "std_msgs/msg/Bool")
    for k in range(3000):
        assert background.write(topic, serialize_message(joint_state(T0_NS + k * 1000, k)), T0_NS + k * 1000)
    summary = background.close()
    assert background.close() is summary
    assert summary.counts() == {"/joint_states": 3000}
    assert not background.write(topic, b"late", T0_NS)  # refused (and counted) after close
    assert background.dropped == 1 and background.error is None
    assert _read_stamps(bag) == [T0_NS + k * 1000 for k in range(3000)]


def test_background_writer_finishes_the_bag_when_the_main_thread_ends(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    script = f"""
import sys
from rclpy.serialization import serialize_message
sys.path.insert(0, {str(Path(__file__).parents[1])!r})
from helpers.bags import joint_state, T0_NS
from dcreact_ros.bag import BackgroundWriter, BagWriter
writer = BackgroundWriter(BagWriter({str(bag)!r}))
topic = writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
for k in range(500):
    writer.write(topic, serialize_message(joint_state(T0_NS + k, k)), T0_NS + k)
raise SystemExit(3)  # main ends without close()
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 3, result.stderr
    info = read_metadata(bag)
    assert info["message_count"] == 500
    assert _file_counts(bag / "bag_0.mcap") == 500


def test_writer_cost_per_message(tmp_path: Path) -> None:
    """Writer thread's share of a message: record, index, amortised zstd chunk compression and I/O."""
    data = serialize_message(joint_state(T0_NS, 1))
    writer = BagWriter(tmp_path / "bag", max_chunk_interval_s=0.05)
    topic = writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    n = 20_000
    start = time.perf_counter()
    for k in range(n):
        writer.write(topic, data, T0_NS + k, T0_NS + k)
    elapsed = time.perf_counter() - start
    writer.close()
    per_us = elapsed / n * 1e6
    print(f"BagWriter.write: {per_us:.2f} us per {len(data)}-byte JointState (zstd)")
    assert per_us < 100.0
    assert os.path.getsize(tmp_path / "bag" / "bag_0.mcap") < n * len(data)  # compressed
