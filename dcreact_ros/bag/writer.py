"""rosbag2 (MCAP storage) writer on top of the ``mcap`` library, without ROS.

A bag is a directory ``<dir>/`` holding ``metadata.yaml`` and ``<dir name>_0.mcap``
(``_1``, ``_2``, ... after splits). Each MCAP file uses the ``ros2`` profile: one
schema per message type (encoding ``ros2msg``, the complete definition), one channel per
topic (message encoding ``cdr``; metadata ``offered_qos_profiles`` and
``topic_type_hash``), messages with ``log_time`` = receive time and ``publish_time`` =
the header stamp (or the receive time), and at close a ``rosbag2`` metadata record
holding the serialised bag metadata, as rosbag2's MCAP plugin writes it.

Crash safety: messages are grouped in chunks, and every chunk is handed to the
operating system as soon as it is closed. A chunk closes when it reaches
``chunk_size_bytes`` or, at the latest, ``max_chunk_interval_s`` of wall time after its
first message (checked on every write and by :meth:`BagWriter.poll`), so a process that
is killed loses at most the open chunk. ``metadata.yaml`` is written (atomically) when the
bag opens and at every split, so a killed recording is still a recognisable bag, and
:func:`dcreact_ros.bag.recover.recover_bag` rebuilds the index and the counts.

:class:`BagWriter` is synchronous and single-threaded. :class:`BackgroundWriter` runs one
in a thread of its own, so that the caller (a subscription callback) only appends to a
queue; it also finishes the bag if the main thread dies.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from dcreact_ros.bag.metadata import (
    ROS_DISTRO,
    FileRecord,
    TopicRecord,
    bag_metadata,
    dump_metadata,
    dump_qos_profiles,
    parse_qos_profiles,
    write_metadata,
)
from dcreact_ros.bag.schemas import MessageDefinition, UnknownMessageTypeError, message_definition, normalize_type_name
from dcreact_ros.bag.schemas import type_description_hash as lookup_type_hash

__all__ = [
    "COMPRESSIONS",
    "DEFAULT_CHUNK_SIZE",
    "MIN_SPLIT_SIZE",
    "BackgroundWriter",
    "BagClosedError",
    "BagError",
    "BagExistsError",
    "BagSummary",
    "BagWriteError",
    "BagWriter",
    "storage_file_name",
]

#: mcap's and rosbag2's default chunk size [bytes].
DEFAULT_CHUNK_SIZE = 768 * 1024
#: Smallest split size accepted [bytes]; below it every file would be a handful of chunks.
MIN_SPLIT_SIZE = 16 * 1024
COMPRESSIONS = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}
# A Message record's bytes besides its data: opcode 1, length 8, channel 2, sequence 4, two times 16.
_MESSAGE_RECORD_OVERHEAD = 31
# Chunk boundaries are ours (size, time, split), so mcap's own size trigger is switched off.
_NEVER = 2**62
LIBRARY = f"dcreact_ros bag writer; {LIBRARY_IDENTIFIER}"


class BagError(Exception):
    """A bag cannot be created, written or read."""


class BagExistsError(BagError, FileExistsError):
    """The output directory exists and is not empty (bags are never overwritten)."""


class BagClosedError(BagError):
    """Write after close."""


class BagWriteError(BagError):
    """Writing to the storage failed (disk full, file removed, ...); the writer stops accepting data."""


def storage_file_name(bag_dir: Path, index: int) -> str:
    """rosbag2's name of the ``index``-th storage file of ``bag_dir``: ``<dir name>_<index>.mcap``."""
    return f"{Path(bag_dir).resolve().name}_{index}.mcap"


@dataclass
class BagSummary:
    """What a closed bag holds.

    Attributes
    ----------
    path : Path
        The bag directory.
    topics : list of TopicRecord
        Topics with their message counts.
    files : list of FileRecord
        Storage files with their counts and time ranges.
    notes : list of str
        Non-fatal problems (e.g. a type without a definition).
    """

    path: Path
    topics: list[TopicRecord]
    files: list[FileRecord]
    notes: list[str] = field(default_factory=list)

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.files)

    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        return {t.name: t.message_count for t in self.topics}


@dataclass
class _Topic:
    record: TopicRecord
    definition: MessageDefinition
    channel_metadata: dict[str, str]


class BagWriter:
    """Writes one rosbag2 bag (MCAP storage), splitting it into several files on request.

    Parameters
    ----------
    path : str or Path
        Bag directory; created (with parents). Must not exist or be empty.
    chunk_size_bytes : int
        Uncompressed size at which a chunk is closed [bytes] (>= 1024).
    max_chunk_interval_s : float
        Wall time after a chunk's first message at which it is closed at the latest [s];
        bounds what a crash can lose. ``math.inf`` disables it.
    max_bag_size_bytes : int
        Split into a new file when the current one would exceed this size [bytes];
        0 = never (else >= ``MIN_SPLIT_SIZE``).
    max_bag_duration_s : float
        Split when a message's log time is this far past the file's first one [s]; 0 = never.
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    custom_data : mapping of str to str, optional
        ``custom_data`` of metadata.yaml.
    ros_distro : str
        ``ros_distro`` of metadata.yaml.
    fsync : bool
        Also ``fsync`` every closed chunk (survives power loss, costs a disk flush per chunk).
    clock : callable
        Monotonic wall clock [s] for the chunk interval (injectable for tests).

    Raises
    ------
    BagExistsError
        If ``path`` exists and is not an empty directory.
    BagError
        If the directory or the first file cannot be created.
    ValueError
        On an invalid option.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE,
        max_chunk_interval_s: float = 0.5,
        max_bag_size_bytes: int = 0,
        max_bag_duration_s: float = 0.0,
        compression: str = "zstd",
        custom_data: Mapping[str, str] | None = None,
        ros_distro: str = ROS_DISTRO,
        fsync: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if chunk_size_bytes < 1024:
            raise ValueError(f"chunk_size_bytes must be >= 1024, got {chunk_size_bytes}")
        if not max_chunk_interval_s > 0:
            raise ValueError(f"max_chunk_interval_s must be > 0 [s], got {max_chunk_interval_s}")
        if max_bag_size_bytes != 0 and max_bag_size_bytes < MIN_SPLIT_SIZE:
            raise ValueError(f"max_bag_size_bytes must be 0 or >= {MIN_SPLIT_SIZE}, got {max_bag_size_bytes}")
        if not (max_bag_duration_s >= 0 and math.isfinite(max_bag_duration_s)):
            raise ValueError(f"max_bag_duration_s must be finite and >= 0 [s], got {max_bag_duration_s}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
        if custom_data and not all(isinstance(k, str) and isinstance(v, str) for k, v in custom_data.items()):
            raise ValueError("custom_data must map strings to strings")

        self.path = Path(path)
        self._chunk_size = int(chunk_size_bytes)
        self._interval = float(max_chunk_interval_s)
        self._max_size = int(max_bag_size_bytes)
        self._max_duration_ns = round(max_bag_duration_s * 1e9)
        self._compression = COMPRESSIONS[compression]
        self._custom_data = dict(custom_data or {})
        self._ros_distro = ros_distro
        self._fsync = fsync
        self._clock = clock

        self._topics: list[_Topic] = []
        self._topic_ids: dict[str, int] = {}
        self._files: list[FileRecord] = []
        self.notes: list[str] = []
        self._closed = False
        self._failed: BaseException | None = None
        # Per open file / chunk.
        self._stream: Any = None
        self._mcap: Writer | None = None
        self._file: FileRecord | None = None
        self._file_bytes = 0
        self._pending = 0  # uncompressed bytes in the open chunk (estimate)
        self._chunk_messages = 0
        self._chunk_opened = 0.0
        # Bytes on disk per uncompressed byte, learnt from closed chunks; predicts a file's size.
        self._disk_bytes = 0
        self._raw_bytes = 0

        _prepare_directory(self.path)
        try:
            self._open_file()
            self._write_metadata()
        except OSError as exc:
            raise BagError(f"cannot write bag {self.path}: {exc}") from exc

    # ------------------------------------------------------------------ topics

    def add_topic(
        self,
        name: str,
        msgtype: str,
        *,
        offered_qos_profiles: Sequence[Mapping[str, Any]] = (),
        type_description_hash: str | None = None,
        definition: MessageDefinition | None = None,
    ) -> int:
        """Register a topic; returns its id for :meth:`write`.

        Parameters
        ----------
        name : str
            Topic name.
        msgtype : str
            ``pkg/msg/Type``.
        offered_qos_profiles : sequence of dict
            The publishers' QoS, in :func:`~dcreact_ros.bag.metadata.qos_profile` form.
        type_description_hash : str, optional
            ``RIHS01_...``; looked up from the installed type description when omitted.
        definition : MessageDefinition, optional
            Complete message definition; looked up from the installed interfaces when omitted.
            A type without any known definition is recorded with an empty schema (noted).

        Raises
        ------
        ValueError
            If the topic is already registered with another type, or the type name is invalid.
        """
        self._check_open()
        msgtype = normalize_type_name(msgtype)
        existing = self._topic_ids.get(name)
        if existing is not None:
            if self._topics[existing].record.type != msgtype:
                raise ValueError(
                    f"topic {name} is already recorded as {self._topics[existing].record.type}, not {msgtype}"
                )
            return existing
        if definition is None:
            try:
                definition = message_definition(msgtype)
            except UnknownMessageTypeError as exc:
                definition = MessageDefinition(msgtype, "", "")
                self.notes.append(f"{name}: {exc}; recorded without a schema")
        profiles = parse_qos_profiles(list(offered_qos_profiles))
        type_hash = lookup_type_hash(msgtype) if type_description_hash is None else type_description_hash
        record = TopicRecord(name, msgtype, profiles, type_hash)
        topic = _Topic(
            record,
            definition,
            {"offered_qos_profiles": dump_qos_profiles(profiles), "topic_type_hash": type_hash},
        )
        topic_id = len(self._topics)
        self._topics.append(topic)
        self._topic_ids[name] = topic_id
        try:
            self._register(topic)
        except OSError as exc:
            self._fail(exc)
        return topic_id

    def topic_id(self, name: str) -> int | None:
        """The id of a registered topic, or ``None``."""
        return self._topic_ids.get(name)

    def _register(self, topic: _Topic) -> None:
        assert self._mcap is not None
        schema_id = self._schema_ids.get(topic.record.type)
        if schema_id is None:
            schema_id = self._mcap.register_schema(
                topic.record.type, topic.definition.encoding, topic.definition.text.encode("utf-8")
            )
            self._schema_ids[topic.record.type] = schema_id
        channel_id = self._mcap.register_channel(topic.record.name, "cdr", schema_id, topic.channel_metadata)
        # Channels are registered in topic order in every file, so channel id = topic id + 1.
        assert channel_id == self._topic_ids[topic.record.name] + 1

    # ------------------------------------------------------------------ writing

    def write(
        self,
        topic_id: int,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Append one serialised (CDR) message.

        Parameters
        ----------
        topic_id : int
            From :meth:`add_topic`.
        data : bytes
            The serialised message.
        log_time_ns : int
            Receive time [ns since the epoch].
        publish_time_ns : int, optional
            Publish (header) time [ns]; defaults to ``log_time_ns``.
        sequence : int
            Publisher's sequence number (kept modulo 2³²).

        Raises
        ------
        BagClosedError, BagWriteError
            After close, or once the storage has failed.
        """
        if self._closed:
            raise BagClosedError(f"bag {self.path} is closed")
        if self._failed is not None:
            raise BagWriteError(f"bag {self.path} stopped after a write error: {self._failed}")
        file = self._file
        assert file is not None and self._mcap is not None
        try:
            start = file.start_ns
            if self._max_duration_ns and start is not None and log_time_ns - start > self._max_duration_ns:
                self._split()
                file = self._file
                assert file is not None and self._mcap is not None
            topic = self._topics[topic_id]
            self._mcap.add_message(
                topic_id + 1,
                log_time_ns,
                data,
                log_time_ns if publish_time_ns is None else publish_time_ns,
                sequence & 0xFFFFFFFF,
            )
            topic.record.message_count += 1
            file.add(log_time_ns)
            now = self._clock()
            if self._chunk_messages == 0:
                self._chunk_opened = now
            self._chunk_messages += 1
            self._pending += len(data) + _MESSAGE_RECORD_OVERHEAD
            size_due = bool(self._max_size) and self._file_bytes + self._pending * self._ratio() >= self._max_size
            if size_due or self._pending >= self._chunk_size or now - self._chunk_opened >= self._interval:
                self._close_chunk()
                if size_due or (self._max_size and self._file_bytes >= self._max_size):
                    self._split()
        except OSError as exc:
            self._fail(exc)
            raise BagWriteError(f"writing bag {self.path} failed: {exc}") from exc

    def poll(self) -> bool:
        """Close the open chunk if it is older than ``max_chunk_interval_s``; call it periodically.

        Returns
        -------
        bool
            Whether a chunk was closed.
        """
        if self._closed or self._failed is not None or self._chunk_messages == 0:
            return False
        if self._clock() - self._chunk_opened < self._interval:
            return False
        try:
            self._close_chunk()
        except OSError as exc:
            self._fail(exc)
            raise BagWriteError(f"writing bag {self.path} failed: {exc}") from exc
        return True

    def flush(self) -> None:
        """Force a chunk boundary: everything written so far goes to the operating system."""
        self._check_open()
        try:
            self._close_chunk()
        except OSError as exc:
            self._fail(exc)
            raise BagWriteError(f"writing bag {self.path} failed: {exc}") from exc

    def _ratio(self) -> float:
        return self._disk_bytes / self._raw_bytes if self._raw_bytes else 1.0

    def _close_chunk(self) -> None:
        assert self._mcap is not None
        # mcap's flush() finalises the open chunk (with its message index) and flushes the stream.
        self._mcap.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        position = self._stream.tell()
        if self._pending:
            self._disk_bytes += position - self._file_bytes
            self._raw_bytes += self._pending
        self._file_bytes = position
        self._pending = 0
        self._chunk_messages = 0

    # ------------------------------------------------------------------ files

    def _open_file(self) -> None:
        name = storage_file_name(self.path, len(self._files))
        self._stream = open(self.path / name, "xb")  # noqa: SIM115 - closed in _close_file
        self._mcap = Writer(
            self._stream,
            chunk_size=_NEVER,
            compression=self._compression,
            index_types=IndexType.ALL,
            use_chunking=True,
        )
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._file = FileRecord(name)
        self._files.append(self._file)
        self._schema_ids: dict[str, int] = {}
        for topic in self._topics:
            self._register(topic)
        # The header reaches the disk now: a file killed at once is still an MCAP prefix.
        self._stream.flush()
        self._file_bytes = self._stream.tell()
        self._pending = 0
        self._chunk_messages = 0

    def _close_file(self) -> None:
        assert self._mcap is not None
        self._close_chunk()
        serialized = dump_metadata(self.metadata())
        # rosbag2 readers look for ROS_DISTRO; ros_distro mirrors the metadata.yaml key.
        self._mcap.add_metadata(
            "rosbag2",
            {"serialized_metadata": serialized, "ROS_DISTRO": self._ros_distro, "ros_distro": self._ros_distro},
        )
        self._mcap.finish()
        self._stream.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._stream.close()
        self._mcap = None

    def _split(self) -> None:
        self._close_file()
        self._open_file()
        self._write_metadata()

    def metadata(self) -> dict[str, Any]:
        """The current ``rosbag2_bagfile_information`` mapping."""
        return bag_metadata(
            [t.record for t in self._topics], self._files, custom_data=self._custom_data, ros_distro=self._ros_distro
        )

    def _write_metadata(self) -> None:
        write_metadata(self.path, self.metadata())

    # ------------------------------------------------------------------ state

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def failed(self) -> BaseException | None:
        """The storage error that stopped the writer, if any."""
        return self._failed

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self._files)

    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return {t.record.name: t.record.message_count for t in self._topics}

    @property
    def files(self) -> list[Path]:
        """The storage files written so far."""
        return [self.path / f.path for f in self._files]

    def _check_open(self) -> None:
        if self._closed:
            raise BagClosedError(f"bag {self.path} is closed")
        if self._failed is not None:
            raise BagWriteError(f"bag {self.path} stopped after a write error: {self._failed}")

    def _fail(self, exc: BaseException) -> None:
        if self._failed is None:
            self._failed = exc

    def summary(self) -> BagSummary:
        return BagSummary(self.path, [t.record for t in self._topics], list(self._files), list(self.notes))

    def close(self) -> BagSummary:
        """Finish the open file (summary, index, metadata record) and rewrite metadata.yaml.

        Safe to call more than once. After a storage error the file is left as it is on
        disk (run :func:`~dcreact_ros.bag.recover.recover_bag` on it) and ``BagWriteError``
        is raised.
        """
        if self._closed:
            return self.summary()
        self._closed = True
        if self._failed is not None:
            try:
                if self._stream is not None:
                    self._stream.close()
            except OSError:
                pass
            raise BagWriteError(f"bag {self.path} was not finished after a write error: {self._failed}")
        try:
            self._close_file()
            self._write_metadata()
        except OSError as exc:
            self._fail(exc)
            raise BagWriteError(f"finishing bag {self.path} failed: {exc}") from exc
        return self.summary()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _prepare_directory(path: Path) -> None:
    if path.exists():
        if not path.is_dir():
            raise BagExistsError(f"{path} exists and is not a directory")
        if any(path.iterdir()):
            raise BagExistsError(f"{path} exists and is not empty; bags are never overwritten")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BagError(f"cannot create bag directory {path}: {exc}") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise BagError(f"cannot write to bag directory {path}: permission denied")


@dataclass(frozen=True)
class _AddTopic:
    topic_id: int
    name: str
    msgtype: str
    options: dict[str, Any]


class BackgroundWriter:
    """A :class:`BagWriter` driven by a thread of its own.

    :meth:`write` only appends a tuple to a queue (no I/O, no locks), so a subscription
    callback stays cheap and an exception raised in the caller's thread (e.g.
    ``KeyboardInterrupt``) can never interrupt the writer half-way. The thread writes in
    batches, closes chunks on time while idle, and finishes the bag when :meth:`close`
    is called or, failing that, when the main thread ends.

    Parameters
    ----------
    writer : BagWriter
        An open writer; owned by the thread from now on.
    max_queue : int
        Messages allowed to wait [messages]; beyond it :meth:`write` drops and counts them.
    idle_period_s : float
        Sleep of the thread while the queue is empty [s].
    """

    def __init__(self, writer: BagWriter, *, max_queue: int = 1_000_000, idle_period_s: float = 0.005) -> None:
        self.writer = writer
        self.path = writer.path
        self._queue: deque[Any] = deque()
        self._max_queue = int(max_queue)
        self._idle = float(idle_period_s)
        self._topic_ids: dict[str, tuple[int, str]] = {}
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._summary: BagSummary | None = None
        #: Messages refused because the queue was full.
        self.dropped = 0
        #: Messages or topics the storage refused (after a write error).
        self.failed = 0
        #: First error of the writer thread.
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"bag-writer:{writer.path.name}", daemon=False)
        self._thread.start()

    def add_topic(self, name: str, msgtype: str, **options: Any) -> int:
        """Register a topic (see :meth:`BagWriter.add_topic`); returns its id at once."""
        msgtype = normalize_type_name(msgtype)
        known = self._topic_ids.get(name)
        if known is not None:
            if known[1] != msgtype:
                raise ValueError(f"topic {name} is already recorded as {known[1]}, not {msgtype}")
            return known[0]
        topic_id = len(self._topic_ids)
        self._topic_ids[name] = (topic_id, msgtype)
        self._queue.append(_AddTopic(topic_id, name, msgtype, options))
        return topic_id

    def topic_id(self, name: str) -> int | None:
        known = self._topic_ids.get(name)
        return None if known is None else known[0]

    def write(
        self, topic_id: int, data: bytes, log_time_ns: int, publish_time_ns: int | None = None, sequence: int = 0
    ) -> bool:
        """Queue one message (see :meth:`BagWriter.write`); ``False`` if it was dropped."""
        queue = self._queue
        if len(queue) >= self._max_queue or self._stop.is_set():
            self.dropped += 1
            return False
        queue.append((topic_id, data, log_time_ns, publish_time_ns, sequence))
        return True

    @property
    def queued(self) -> int:
        """Messages waiting for the thread."""
        return len(self._queue)

    def _run(self) -> None:
        main = threading.main_thread()
        queue = self._queue
        writer = self.writer
        try:
            while True:
                stopping = self._stop.is_set() or not main.is_alive()
                if queue:
                    while queue:
                        item = queue.popleft()
                        try:
                            if item.__class__ is tuple:
                                writer.write(*item)
                            else:
                                added = writer.add_topic(item.name, item.msgtype, **item.options)
                                assert added == item.topic_id
                        except (BagError, ValueError) as exc:
                            self.failed += 1
                            if self.error is None:
                                self.error = exc
                    self._poll(writer)
                elif stopping:
                    break
                else:
                    self._poll(writer)
                    self._stop.wait(self._idle)
        finally:
            try:
                self._summary = writer.close()
            except BagError as exc:
                if self.error is None:
                    self.error = exc
                self._summary = writer.summary()

    def _poll(self, writer: BagWriter) -> None:
        try:
            writer.poll()
        except BagError as exc:
            if self.error is None:
                self.error = exc

    def close(self, timeout_s: float | None = 60.0) -> BagSummary:
        """Write what is queued, finish the bag and return its summary (safe to call twice).

        Raises
        ------
        BagError
            If the thread does not finish within ``timeout_s`` [s].
        """
        with self._lock:
            self._stop.set()
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise BagError(f"bag writer of {self.path} did not finish within {timeout_s} s")
            assert self._summary is not None
            return self._summary

    @property
    def closed(self) -> bool:
        return self._summary is not None
