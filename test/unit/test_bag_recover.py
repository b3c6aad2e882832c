"""Recovery of bags whose recorder was killed: truncated tails, corrupt chunks, unlisted split files."""

from __future__ import annotations

import shutil
from io import BytesIO
from pathlib import Path

import pytest
from helpers.bags import T0_NS, TYPESTORE, joint_state
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader, ReaderError
from std_msgs.msg import Bool

from dcreact_ros.bag import BagWriter, RecoveryError, bag_info, iter_messages, recover_bag
from dcreact_ros.bag.metadata import METADATA_FILE, read_metadata, write_metadata
from dcreact_ros.bag.recover import is_complete_mcap


def _write(bag: Path, n: int, **options: object) -> list[int]:
    """n JointStates 1 ms apart; returns their log times [ns]."""
    writer = BagWriter(bag, **options)
    topic = writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    other = writer.add_topic("/collision/detected", "std_msgs/msg/Bool")
    times = []
    for k in range(n):
        t = T0_NS + k * 1_000_000
        writer.write(topic, serialize_message(joint_state(t, k)), t, t)
        times.append(t)
    writer.write(other, serialize_message(Bool(data=True)), times[-1])
    writer.close()
    return times


def _messages_per_chunk(path: Path) -> list[tuple[int, int]]:
    """(end offset of the chunk record, messages in it) for every chunk of a complete file, in file order."""
    with open(path, "rb") as handle:
        summary = make_reader(handle).get_summary()
        assert summary is not None
        out = []
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            handle.seek(index.chunk_start_offset + 9)  # past opcode and length
            chunk = Chunk.read(ReadDataStream(BytesIO(handle.read(index.chunk_length - 9))))
            messages = [r for r in breakup_chunk(chunk) if isinstance(r, Message)]
            out.append((index.chunk_start_offset + index.chunk_length, len(messages)))
    return out


def _killed_copy(source: Path, dest: Path, cut: int, metadata: bytes) -> Path:
    """The bag as a SIGKILL would leave it: the MCAP file cut at ``cut`` bytes, metadata.yaml from the start."""
    dest.mkdir()
    (dest / METADATA_FILE).write_bytes(metadata)
    name = "bag_0.mcap"
    (dest / name).write_bytes((source / name).read_bytes()[:cut])
    return dest


def _joint_stamps(bag: Path) -> list[int]:
    return [m.publish_time_ns for m in iter_messages(bag, ["/joint_states"])]


def test_recovery_keeps_every_complete_chunk_whatever_the_cut(tmp_path: Path) -> None:
    source = tmp_path / "bag"
    # metadata.yaml as the recorder wrote it at the start (before any message).
    probe = BagWriter(tmp_path / "probe")
    probe.close()
    times = _write(source, 3000, chunk_size_bytes=16 * 1024)
    start_metadata = (tmp_path / "probe" / METADATA_FILE).read_text().replace("probe_0.mcap", "bag_0.mcap")
    full = (source / "bag_0.mcap").read_bytes()
    chunks = _messages_per_chunk(source / "bag_0.mcap")
    assert len(chunks) >= 5
    cuts = [
        chunks[2][0] - 100,  # inside chunk 3
        chunks[2][0],  # right after chunk 3 (its message index lost)
        chunks[2][0] + 40,  # inside chunk 3's message index
        len(full) - 20,  # inside the footer: summary present, end magic missing
        30,  # inside the header
    ]
    for i, cut in enumerate(cuts):
        bag = _killed_copy(source, tmp_path / f"killed_{i}", cut, start_metadata.encode())
        assert not is_complete_mcap(bag / "bag_0.mcap")
        with pytest.raises(ReaderError):  # rosbags refuses the unfinished file, as ros2 bag would
            Reader(bag).open()
        expected = sum(n for end, n in chunks if end <= cut)
        # Only complete chunks count; the Bool sits in the last chunk.
        report = recover_bag(bag)
        joint = report.counts().get("/joint_states", 0)
        assert joint == min(expected, 3000), (cut, joint, expected)
        (file_report,) = report.files
        assert file_report.status == "recovered" and file_report.backup == "bag_0.mcap.orig"
        assert (bag / "bag_0.mcap.orig").read_bytes() == full[:cut]  # nothing destroyed
        assert is_complete_mcap(bag / "bag_0.mcap")
        assert _joint_stamps(bag) == times[:joint]  # a prefix, in order, without gaps
        info = read_metadata(bag)
        assert info["message_count"] == report.message_count
        counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
        assert counts == report.counts()
        if joint:
            with Reader(bag) as reader:
                assert reader.message_count == report.message_count
                for connection, _t, raw in reader.messages():
                    TYPESTORE.deserialize_cdr(raw, connection.msgtype)
            with open(bag / "bag_0.mcap", "rb") as handle:
                decoded = list(make_reader(handle, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
            assert len(decoded) == report.message_count
            (topic,) = [t for t in report.topics if t.topic == "/joint_states"]
            assert (topic.first_log_time_ns, topic.last_log_time_ns) == (times[0], times[joint - 1])
        # Idempotent: a second run finds complete files and writes the same metadata.
        recovered_bytes = (bag / "bag_0.mcap").read_bytes()
        metadata_text = (bag / METADATA_FILE).read_text()
        again = recover_bag(bag)
        assert [f.status for f in again.files] == ["intact"]
        assert again.counts() == report.counts()
        assert (bag / "bag_0.mcap").read_bytes() == recovered_bytes
        assert (bag / METADATA_FILE).read_text() == metadata_text
        assert (bag / "bag_0.mcap.orig").read_bytes() == full[:cut]


def test_complete_bag_is_left_untouched(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    _write(bag, 500)
    before = (bag / "bag_0.mcap").read_bytes()
    report = recover_bag(bag)
    assert [f.status for f in report.files] == ["intact"] and not report.recovered
    assert report.counts() == {"/joint_states": 500, "/collision/detected": 1}
    assert (bag / "bag_0.mcap").read_bytes() == before
    assert not (bag / "bag_0.mcap.orig").exists()


def test_corrupt_chunk_is_dropped_and_the_rest_kept(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    times = _write(bag, 2000, chunk_size_bytes=16 * 1024, compression="none")
    path = bag / "bag_0.mcap"
    chunks = _messages_per_chunk(path)
    data = bytearray(path.read_bytes())
    # Flip a byte inside the message data of the second chunk: its CRC no longer matches.
    data[chunks[1][0] - 50] ^= 0xFF
    path.write_bytes(bytes(data))
    report = recover_bag(bag)
    (file_report,) = report.files
    assert file_report.status == "recovered" and file_report.corrupt_chunks == 1
    lost = chunks[1][1]
    assert report.counts()["/joint_states"] == 2000 - lost
    stamps = _joint_stamps(bag)
    assert stamps == times[: chunks[0][1]] + times[chunks[0][1] + lost :]


def test_split_file_created_after_the_last_metadata_update_is_found(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    times = _write(bag, 1500, chunk_size_bytes=8192, compression="none", max_bag_size_bytes=64 * 1024)
    info = read_metadata(bag)
    files = info["relative_file_paths"]
    assert len(files) >= 3
    # The recorder died right after opening the last file: metadata.yaml still lists the earlier ones.
    stale = dict(info)
    stale["relative_file_paths"] = files[:-1]
    stale["files"] = info["files"][:-1]
    write_metadata(bag, stale)
    last = bag / files[-1]
    last.write_bytes(last.read_bytes()[: len(last.read_bytes()) // 2])
    report = recover_bag(bag)
    assert [f.path for f in report.files] == files
    assert [f.status for f in report.files] == ["intact"] * (len(files) - 1) + ["recovered"]
    assert read_metadata(bag)["relative_file_paths"] == files
    stamps = _joint_stamps(bag)
    assert stamps == times[: len(stamps)] and len(stamps) >= 1000
    assert bag_info(bag).complete


def test_empty_and_headerless_files(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    writer = BagWriter(bag)
    writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    shutil.copytree(bag, tmp_path / "header_only")  # killed before the first chunk
    (tmp_path / "zero").mkdir()
    shutil.copy(bag / METADATA_FILE, tmp_path / "zero" / METADATA_FILE)
    (tmp_path / "zero" / "bag_0.mcap").write_bytes(b"")  # killed before anything reached the disk
    writer.close()
    for name in ("header_only", "zero"):
        report = recover_bag(tmp_path / name)
        assert report.message_count == 0 and [f.status for f in report.files] == ["recovered"]
        assert is_complete_mcap(tmp_path / name / "bag_0.mcap")
        with Reader(tmp_path / name) as reader:
            assert reader.message_count == 0


def test_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(RecoveryError, match="not a directory"):
        recover_bag(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecoveryError, match="no MCAP file"):
        recover_bag(tmp_path / "empty")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk_0.mcap").write_bytes(b"this is not mcap at all")
    with pytest.raises(RecoveryError, match="not an MCAP file"):
        recover_bag(tmp_path / "junk")
