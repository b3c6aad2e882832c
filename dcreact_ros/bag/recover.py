"""Recover a rosbag2 MCAP bag whose recorder was killed (``dcreact bag recover BAG_DIR``).

A recorder killed with SIGKILL (or by a crash or power cut) leaves MCAP files without
summary, index and footer, the last one usually ending in a half-written chunk, and a
``metadata.yaml`` without the final counts. Recovery scans every storage file record by
record (never trusting an index), keeps every complete record (schemas, channels and
the messages of every chunk whose length, decompression and CRC check out), drops the
truncated tail, and writes a complete MCAP file (chunks, message indexes, summary,
statistics, footer, ``rosbag2`` metadata record) in its place. ``metadata.yaml`` is then
rewritten with the true per-topic and per-file counts.

Nothing is destroyed: a damaged file is first rewritten to a temporary file, the
original is kept as ``<name>.mcap.orig`` (a hard link, else a copy), and the new file
replaces the old name atomically. Files that are already complete are only read, so
running recovery again changes nothing.
"""

from __future__ import annotations

import os
import re
import shutil
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Metadata, Schema
from mcap.stream_reader import get_chunk_data_stream
from mcap.writer import CompressionType, IndexType, Writer

from dcreact_ros.bag.metadata import (
    ROS_DISTRO,
    FileRecord,
    MetadataError,
    TopicRecord,
    bag_metadata,
    dump_metadata,
    parse_qos_profiles,
    read_metadata,
    write_metadata,
)
from dcreact_ros.bag.writer import DEFAULT_CHUNK_SIZE, LIBRARY

__all__ = [
    "FileRecovery",
    "RecoveryError",
    "RecoveryReport",
    "TopicRecovery",
    "is_complete_mcap",
    "recover_bag",
    "storage_files",
]

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_SIZE = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_RECORD_HEAD = struct.Struct("<BQ")
_INDEX = re.compile(r"_(\d+)\.mcap$")


class RecoveryError(Exception):
    """The directory is not a bag, or a file is not MCAP at all."""


@dataclass
class TopicRecovery:
    """Messages of one topic found in the bag.

    Attributes
    ----------
    topic, type : str
        Topic name and ``pkg/msg/Type``.
    message_count : int
        Messages kept.
    first_log_time_ns, last_log_time_ns : int or None
        Their receive-time range [ns since the epoch].
    """

    topic: str
    type: str
    message_count: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None


@dataclass
class FileRecovery:
    """What recovery did with one storage file.

    Attributes
    ----------
    path : str
        File name in the bag directory.
    status : {"intact", "recovered", "missing"}
        ``intact``: complete, left untouched; ``recovered``: rewritten; ``missing``:
        listed in metadata.yaml but absent (dropped from the bag).
    message_count : int
        Messages in the file now.
    chunks : int
        Complete chunks read.
    dropped_tail_bytes : int
        Bytes of the truncated last record that were discarded.
    corrupt_chunks : int
        Complete chunks that failed decompression or their CRC (discarded).
    orphan_messages : int
        Messages of a channel never declared in the file (discarded).
    backup : str or None
        Name of the kept original (``<name>.mcap.orig``) when the file was rewritten.
    """

    path: str
    status: str
    message_count: int = 0
    chunks: int = 0
    dropped_tail_bytes: int = 0
    corrupt_chunks: int = 0
    orphan_messages: int = 0
    backup: str | None = None


@dataclass
class RecoveryReport:
    """Outcome of :func:`recover_bag`."""

    bag_dir: Path
    files: list[FileRecovery] = field(default_factory=list)
    topics: list[TopicRecovery] = field(default_factory=list)

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics)

    @property
    def recovered(self) -> bool:
        """Whether any file had to be rewritten."""
        return any(f.status == "recovered" for f in self.files)

    def counts(self) -> dict[str, int]:
        return {t.topic: t.message_count for t in self.topics}

    def to_dict(self) -> dict[str, Any]:
        return {
            "bag_dir": str(self.bag_dir),
            "message_count": self.message_count,
            "recovered": self.recovered,
            "files": [vars(f).copy() for f in self.files],
            "topics": [vars(t).copy() for t in self.topics],
        }

    def format(self) -> str:
        """Human-readable summary: one line per file and per topic (times in s since the epoch)."""
        lines = [f"bag {self.bag_dir}: {self.message_count} messages"]
        for f in self.files:
            extra = []
            if f.dropped_tail_bytes:
                extra.append(f"dropped {f.dropped_tail_bytes} bytes of truncated tail")
            if f.corrupt_chunks:
                extra.append(f"{f.corrupt_chunks} corrupt chunks discarded")
            if f.orphan_messages:
                extra.append(f"{f.orphan_messages} orphan messages discarded")
            if f.backup:
                extra.append(f"original kept as {f.backup}")
            note = f" ({'; '.join(extra)})" if extra else ""
            lines.append(f"  file {f.path}: {f.status}, {f.message_count} messages{note}")
        for t in self.topics:
            if t.first_log_time_ns is None or t.last_log_time_ns is None:
                span = "no messages"
            else:
                span = (
                    f"{t.first_log_time_ns / 1e9:.6f} .. {t.last_log_time_ns / 1e9:.6f} s "
                    f"({(t.last_log_time_ns - t.first_log_time_ns) / 1e9:.3f} s)"
                )
            lines.append(f"  {t.topic} [{t.type}]: {t.message_count} messages, {span}")
        return "\n".join(lines)


# --------------------------------------------------------------------------- scanning


@dataclass
class _ChannelInfo:
    channel: Channel
    schema: Schema | None
    count: int = 0
    first: int | None = None
    last: int | None = None


@dataclass
class _ScanResult:
    complete: bool = False
    profile: str = "ros2"
    library: str = ""
    tail_bytes: int = 0
    corrupt_chunks: int = 0
    orphans: int = 0
    chunks: int = 0
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, _ChannelInfo] = field(default_factory=dict)
    file: FileRecord = field(default_factory=lambda: FileRecord(""))

    @property
    def clean(self) -> bool:
        return self.complete and not (self.tail_bytes or self.corrupt_chunks or self.orphans)


class _Sink:
    """Receives the records of a scan; the base class only counts."""

    def schema(self, schema: Schema) -> None:
        pass

    def channel(self, channel: Channel) -> None:
        pass

    def message(self, channel_id: int, sequence: int, log_time: int, publish_time: int, data: bytes) -> None:
        pass

    def metadata(self, record: Metadata) -> None:
        pass

    def attachment(self, record: Attachment) -> None:
        pass


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


def _inner_records(data: bytes) -> Iterator[tuple[int, memoryview]]:
    """(opcode, body) of the records of a decompressed chunk; stops at a malformed one."""
    view = memoryview(data)
    pos, end = 0, len(data)
    while pos + 9 <= end:
        opcode, length = _RECORD_HEAD.unpack_from(view, pos)
        if length > end - pos - 9:
            return
        yield opcode, view[pos + 9 : pos + 9 + length]
        pos += 9 + length


def _scan(path: Path, sink: _Sink) -> _ScanResult:
    """Read ``path`` record by record, passing every complete data record to ``sink``."""
    result = _ScanResult(file=FileRecord(path.name))
    size = path.stat().st_size
    with open(path, "rb") as handle:
        magic = handle.read(len(MAGIC))
        if magic != MAGIC:
            if MAGIC.startswith(magic):  # killed before even the magic reached the disk
                result.tail_bytes = len(magic)
                return result
            raise RecoveryError(f"{path} is not an MCAP file (bad magic {magic!r})")
        position = len(MAGIC)
        in_data_section = True
        while True:
            head = handle.read(9)
            if len(head) < 9:
                result.tail_bytes = len(head)
                return result
            opcode, length = _RECORD_HEAD.unpack(head)
            if opcode == 0 or length > size - position - 9:
                # A record cut short by the kill (or zero-filled garbage): everything from here is lost.
                result.tail_bytes = size - position
                return result
            body = handle.read(length)
            position += 9 + length
            if opcode == Opcode.FOOTER:
                result.complete = handle.read(len(MAGIC)) == MAGIC
                if not result.complete:
                    result.tail_bytes = size - position
                return result
            if not in_data_section:
                continue  # summary section: repeats of the data section, rebuilt by the writer
            if opcode == Opcode.DATA_END:
                in_data_section = False
            elif opcode == Opcode.HEADER:
                header = Header.read(_stream(body))
                result.profile, result.library = header.profile, header.library
            elif opcode == Opcode.CHUNK:
                _scan_chunk(body, result, sink)
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                _scan_record(opcode, memoryview(body), result, sink)
            elif opcode == Opcode.METADATA:
                record = Metadata.read(_stream(body))
                if record.name != "rosbag2":  # rebuilt with the recovered counts
                    sink.metadata(record)
            elif opcode == Opcode.ATTACHMENT:
                sink.attachment(Attachment.read(_stream(body)))


def _scan_chunk(body: bytes, result: _ScanResult, sink: _Sink) -> None:
    try:
        chunk = Chunk.read(_stream(body))
        stream, _ = get_chunk_data_stream(chunk, validate_crc=True)
        data = stream.read(chunk.uncompressed_size)
        if len(data) != chunk.uncompressed_size:  # the CRC was checked by get_chunk_data_stream
            raise ValueError("chunk size mismatch")
    except Exception:  # a damaged chunk: zstandard, lz4, mcap (CRC, EOF) and struct each raise their own
        result.corrupt_chunks += 1
        return
    result.chunks += 1
    for opcode, record in _inner_records(data):
        if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            _scan_record(opcode, record, result, sink)


def _scan_record(opcode: int, body: memoryview, result: _ScanResult, sink: _Sink) -> None:
    if opcode == Opcode.MESSAGE:
        if len(body) < _MESSAGE_HEAD.size:
            result.orphans += 1
            return
        channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body, 0)
        info = result.channels.get(channel_id)
        if info is None:
            result.orphans += 1
            return
        info.count += 1
        info.first = log_time if info.first is None else min(info.first, log_time)
        info.last = log_time if info.last is None else max(info.last, log_time)
        result.file.add(log_time)
        sink.message(channel_id, sequence, log_time, publish_time, bytes(body[_MESSAGE_HEAD.size :]))
    elif opcode == Opcode.SCHEMA:
        schema = Schema.read(_stream(bytes(body)))
        if schema.id not in result.schemas:
            result.schemas[schema.id] = schema
            sink.schema(schema)
    else:
        channel = Channel.read(_stream(bytes(body)))
        if channel.id not in result.channels:
            result.channels[channel.id] = _ChannelInfo(channel, result.schemas.get(channel.schema_id))
            sink.channel(channel)


class _RewriteSink(_Sink):
    """Writes the scanned records into a new, complete MCAP file."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self._writer: Writer | None = None
        self._schema_ids: dict[int, int] = {}
        self._channel_ids: dict[int, int] = {}
        self._held: list[tuple[str, Any]] = []

    def start(self, profile: str, library: str, compression: str) -> None:
        kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}.get(compression, CompressionType.NONE)
        self._writer = Writer(self._stream, chunk_size=DEFAULT_CHUNK_SIZE, compression=kind, index_types=IndexType.ALL)
        self._writer.start(profile=profile, library=library or LIBRARY)

    def schema(self, schema: Schema) -> None:
        assert self._writer is not None
        self._schema_ids[schema.id] = self._writer.register_schema(schema.name, schema.encoding, schema.data)

    def channel(self, channel: Channel) -> None:
        assert self._writer is not None
        schema_id = self._schema_ids.get(channel.schema_id, 0)
        self._channel_ids[channel.id] = self._writer.register_channel(
            channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
        )

    def message(self, channel_id: int, sequence: int, log_time: int, publish_time: int, data: bytes) -> None:
        assert self._writer is not None
        self._writer.add_message(self._channel_ids[channel_id], log_time, data, publish_time, sequence)

    def metadata(self, record: Metadata) -> None:
        self._held.append(("metadata", record))

    def attachment(self, record: Attachment) -> None:
        self._held.append(("attachment", record))

    def finish(self, rosbag2_metadata: dict[str, Any], ros_distro: str) -> None:
        assert self._writer is not None
        for kind, record in self._held:
            if kind == "metadata":
                self._writer.add_metadata(record.name, dict(record.metadata))
            else:
                self._writer.add_attachment(
                    record.create_time, record.log_time, record.name, record.media_type, record.data
                )
        self._writer.add_metadata(
            "rosbag2",
            {
                "serialized_metadata": dump_metadata(rosbag2_metadata),
                "ROS_DISTRO": ros_distro,
                "ros_distro": ros_distro,
            },
        )
        self._writer.finish()


def is_complete_mcap(path: str | os.PathLike[str]) -> bool:
    """Whether the file ends with a footer record and the closing magic (a finished MCAP file)."""
    path = Path(path)
    size = path.stat().st_size
    if size < 2 * len(MAGIC) + _FOOTER_SIZE:
        return False
    with open(path, "rb") as handle:
        handle.seek(size - len(MAGIC) - _FOOTER_SIZE)
        tail = handle.read()
    return tail[-len(MAGIC) :] == MAGIC and tail[0] == Opcode.FOOTER


def _topic_records(result: _ScanResult) -> list[TopicRecord]:
    records = []
    for info in result.channels.values():
        channel = info.channel
        records.append(
            TopicRecord(
                name=channel.topic,
                type=info.schema.name if info.schema is not None else "",
                offered_qos_profiles=_channel_qos(channel),
                type_description_hash=channel.metadata.get("topic_type_hash", ""),
                message_count=info.count,
                serialization_format=channel.message_encoding,
            )
        )
    return records


def _channel_qos(channel: Channel) -> list[dict[str, Any]]:
    try:
        return parse_qos_profiles(channel.metadata.get("offered_qos_profiles", ""))
    except MetadataError:
        return []


def _peek(path: Path) -> tuple[str, str, str]:
    """Profile and library of the header, and the compression of the first chunk ("" if none)."""
    profile, library = "ros2", ""
    size = path.stat().st_size
    with open(path, "rb") as handle:
        if handle.read(len(MAGIC)) != MAGIC:
            return profile, library, ""
        position = len(MAGIC)
        while True:
            head = handle.read(9)
            if len(head) < 9:
                break
            opcode, length = _RECORD_HEAD.unpack(head)
            if opcode == 0 or length > size - position - 9 or opcode in (Opcode.FOOTER, Opcode.DATA_END):
                break
            body = handle.read(length)
            position += 9 + length
            try:
                if opcode == Opcode.HEADER:
                    header = Header.read(_stream(body))
                    profile, library = header.profile, header.library
                elif opcode == Opcode.CHUNK:
                    return profile, library, Chunk.read(_stream(body)).compression
            except (McapError, struct.error, UnicodeDecodeError):
                break
    return profile, library, ""


def _rewrite(path: Path, ros_distro: str, custom_data: dict[str, str] | None) -> tuple[_ScanResult, str]:
    """Rewrite ``path`` from its complete records; returns the scan and the backup's name."""
    tmp = path.with_name(f".{path.name}.recovering")
    profile, library, compression = _peek(path)
    with open(tmp, "wb") as stream:
        sink = _RewriteSink(stream)
        sink.start(profile, library, compression)
        result = _scan(path, sink)
        own = bag_metadata(_topic_records(result), [result.file], custom_data=custom_data, ros_distro=ros_distro)
        sink.finish(own, ros_distro)
        stream.flush()
        os.fsync(stream.fileno())
    backup = path.with_name(path.name + ".orig")
    if not backup.exists():
        # A hard link keeps the original bytes under the new name without copying them.
        try:
            os.link(path, backup)
        except OSError:
            shutil.copy2(path, backup)
    os.replace(tmp, path)
    return result, backup.name


def storage_files(bag_dir: Path, info: dict[str, Any] | None = None) -> list[Path]:
    """The bag's MCAP files in order: those metadata.yaml lists plus any ``*.mcap`` beside them.

    Files a killed recorder created after its last metadata.yaml update are found too.
    """
    names: list[str] = []
    if info is not None:
        for rel in info.get("relative_file_paths") or []:
            name = Path(str(rel)).name
            if name not in names:
                names.append(name)
    for candidate in sorted(Path(bag_dir).glob("*.mcap")):
        if candidate.is_file() and candidate.name not in names:
            names.append(candidate.name)

    def order(name: str) -> tuple[int, str]:
        match = _INDEX.search(name)
        return (int(match.group(1)) if match else 1 << 30, name)

    return [Path(bag_dir) / name for name in sorted(names, key=order)]


def recover_bag(bag_dir: str | os.PathLike[str]) -> RecoveryReport:
    """Make a bag whose recorder was killed readable again, with true counts.

    Parameters
    ----------
    bag_dir : str or Path
        The bag directory (holding ``metadata.yaml`` and/or ``*.mcap`` files).

    Returns
    -------
    RecoveryReport
        Per file what was done and dropped; per topic the messages kept and their
        receive-time range.

    Raises
    ------
    RecoveryError
        If ``bag_dir`` is not a directory, holds no MCAP file, or a file is not MCAP.
    """
    root = Path(bag_dir)
    if not root.is_dir():
        raise RecoveryError(f"{root} is not a directory")
    try:
        old = read_metadata(root)
    except MetadataError:
        old = None
    custom = old.get("custom_data") if old else None
    custom_data = {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else None
    ros_distro = str(old.get("ros_distro") or ROS_DISTRO) if old else ROS_DISTRO
    paths = storage_files(root, old)
    report = RecoveryReport(root)
    kept: list[FileRecord] = []
    topics: dict[str, TopicRecord] = {}
    ranges: dict[str, TopicRecovery] = {}
    for path in paths:
        if not path.exists():
            report.files.append(FileRecovery(path.name, "missing"))
            continue
        result: _ScanResult | None = None
        backup = None
        if is_complete_mcap(path):
            result = _scan(path, _Sink())
            if not result.clean:
                result = None
        if result is None:
            result, backup = _rewrite(path, ros_distro, custom_data)
            status = "recovered"
        else:
            status = "intact"
        report.files.append(
            FileRecovery(
                path.name,
                status,
                message_count=result.file.message_count,
                chunks=result.chunks,
                dropped_tail_bytes=result.tail_bytes,
                corrupt_chunks=result.corrupt_chunks,
                orphan_messages=result.orphans,
                backup=backup,
            )
        )
        kept.append(result.file)
        for record, info in zip(_topic_records(result), result.channels.values(), strict=True):
            merged = topics.setdefault(record.name, TopicRecord(**{**vars(record), "message_count": 0}))
            merged.message_count += record.message_count
            span = ranges.setdefault(record.name, TopicRecovery(record.name, record.type))
            span.message_count += info.count
            if info.first is not None and (span.first_log_time_ns is None or info.first < span.first_log_time_ns):
                span.first_log_time_ns = info.first
            if info.last is not None and (span.last_log_time_ns is None or info.last > span.last_log_time_ns):
                span.last_log_time_ns = info.last
    if not kept:
        raise RecoveryError(f"{root} holds no MCAP file")
    report.topics = list(ranges.values())
    write_metadata(root, bag_metadata(list(topics.values()), kept, custom_data=custom_data, ros_distro=ros_distro))
    return report
