"""Reading rosbag2 MCAP bags: what a bag holds (``dcreact bag info``) and its messages, without ROS."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from dcreact_ros.bag.metadata import EMPTY_STARTING_TIME_NS, MetadataError, TopicRecord, read_metadata
from dcreact_ros.bag.recover import is_complete_mcap, storage_files
from dcreact_ros.bag.writer import BagError

__all__ = ["BagFileInfo", "BagInfo", "BagMessage", "bag_info", "iter_messages"]


@dataclass
class BagFileInfo:
    """One storage file.

    Attributes
    ----------
    path : str
        Name in the bag directory.
    size_bytes : int
        Size on disk [bytes] (0 when missing).
    complete : bool
        Finished MCAP file (footer present); ``False`` after a killed recording.
    message_count : int
        Messages according to metadata.yaml.
    """

    path: str
    size_bytes: int
    complete: bool
    message_count: int


@dataclass
class BagInfo:
    """What ``metadata.yaml`` says about a bag, and whether its files are finished."""

    path: Path
    version: int
    storage_identifier: str
    ros_distro: str
    message_count: int
    start_ns: int | None
    duration_ns: int
    topics: list[TopicRecord]
    files: list[BagFileInfo]
    custom_data: dict[str, str] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """Every file finished (a killed recording needs ``dcreact bag recover``)."""
        return all(f.complete for f in self.files)

    def counts(self) -> dict[str, int]:
        return {t.name: t.message_count for t in self.topics}

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "version": self.version,
            "storage_identifier": self.storage_identifier,
            "ros_distro": self.ros_distro,
            "message_count": self.message_count,
            "start_ns": self.start_ns,
            "duration_ns": self.duration_ns,
            "complete": self.complete,
            "topics": [vars(t).copy() for t in self.topics],
            "files": [vars(f).copy() for f in self.files],
            "custom_data": dict(self.custom_data),
        }

    def format(self) -> str:
        """Text in the spirit of ``ros2 bag info``."""
        size = sum(f.size_bytes for f in self.files)
        start = "-" if self.start_ns is None else f"{self.start_ns / 1e9:.6f} s since the epoch"
        lines = [
            f"Files:             {', '.join(f.path for f in self.files) or '-'}",
            f"Bag size:          {size / 1024:.1f} KiB",
            f"Storage id:        {self.storage_identifier} (rosbag2 format {self.version}, {self.ros_distro})",
            f"Duration:          {self.duration_ns / 1e9:.3f} s",
            f"Start:             {start}",
            f"Messages:          {self.message_count}",
            "Topic information:",
        ]
        width = max((len(t.name) for t in self.topics), default=0)
        for t in self.topics:
            qos = t.offered_qos_profiles[0] if t.offered_qos_profiles else None
            qos_text = f"{qos['reliability']}, {qos['durability']}" if qos else "no QoS recorded"
            lines.append(f"  {t.name:<{width}}  {t.type}  {t.message_count} messages  ({qos_text})")
        incomplete = [f.path for f in self.files if not f.complete]
        if incomplete:
            lines.append(
                f"INCOMPLETE: {', '.join(incomplete)} not finished (recorder killed?); "
                f"run `dcreact bag recover {self.path}`"
            )
        return "\n".join(lines)


def bag_info(bag_dir: str | os.PathLike[str]) -> BagInfo:
    """Read a bag's ``metadata.yaml`` and check that its storage files are finished.

    Raises
    ------
    BagError
        If ``bag_dir`` is not a rosbag2 directory or its metadata is malformed.
    """
    root = Path(bag_dir)
    try:
        info = read_metadata(root)
    except MetadataError as exc:
        raise BagError(f"{root} is not a rosbag2 bag: {exc}") from exc
    try:
        per_file = {str(f["path"]): int(f.get("message_count", 0)) for f in info.get("files") or []}
        topics = [
            TopicRecord(
                name=str(t["topic_metadata"]["name"]),
                type=str(t["topic_metadata"]["type"]),
                offered_qos_profiles=list(t["topic_metadata"].get("offered_qos_profiles") or []),
                type_description_hash=str(t["topic_metadata"].get("type_description_hash", "")),
                message_count=int(t["message_count"]),
                serialization_format=str(t["topic_metadata"].get("serialization_format", "cdr")),
            )
            for t in info.get("topics_with_message_count") or []
        ]
        start = int(info["starting_time"]["nanoseconds_since_epoch"])
        message_count = int(info["message_count"])
        result = BagInfo(
            path=root,
            version=int(info["version"]),
            storage_identifier=str(info["storage_identifier"]),
            ros_distro=str(info.get("ros_distro", "")),
            message_count=message_count,
            start_ns=None if message_count == 0 or start == EMPTY_STARTING_TIME_NS else start,
            duration_ns=int(info["duration"]["nanoseconds"]),
            topics=topics,
            files=[],
            custom_data=dict(info.get("custom_data") or {}),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise BagError(f"{root}/metadata.yaml is malformed: {exc!r}") from exc
    for path in storage_files(root, info):
        exists = path.is_file()
        result.files.append(
            BagFileInfo(
                path=path.name,
                size_bytes=path.stat().st_size if exists else 0,
                complete=exists and is_complete_mcap(path),
                message_count=per_file.get(path.name, 0),
            )
        )
    return result


@dataclass
class BagMessage:
    """One recorded message.

    Attributes
    ----------
    topic, type : str
        Topic and ``pkg/msg/Type``.
    log_time_ns, publish_time_ns : int
        Receive time and header (publish) time [ns since the epoch].
    sequence : int
        Publisher's sequence number (modulo 2³²).
    data : bytes
        The CDR bytes.
    message : object or None
        The decoded message (mcap_ros2 dynamic object) when ``decode=True``.
    """

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    message: Any = None


def iter_messages(
    bag_dir: str | os.PathLike[str], topics: Iterable[str] | None = None, decode: bool = False
) -> Iterator[BagMessage]:
    """Messages of a bag, file after file, each file in log-time order.

    Parameters
    ----------
    bag_dir : str or Path
        The bag directory.
    topics : iterable of str, optional
        Only these topics.
    decode : bool
        Also decode each message from the definition stored in the bag (mcap_ros2).

    Raises
    ------
    BagError
        If a storage file is missing or unfinished (run ``dcreact bag recover`` first).
    """
    root = Path(bag_dir)
    try:
        info = read_metadata(root)
    except MetadataError as exc:
        raise BagError(f"{root} is not a rosbag2 bag: {exc}") from exc
    wanted = None if topics is None else list(topics)
    for path in storage_files(root, info):
        if not path.is_file():
            raise BagError(f"{path} is listed in metadata.yaml but missing")
        if not is_complete_mcap(path):
            raise BagError(f"{path} is not finished (recorder killed?); run `dcreact bag recover {root}` first")
        with open(path, "rb") as handle:
            factories = []
            if decode:
                # Only decoding needs mcap_ros2; recording and recovery do not.
                from mcap_ros2.decoder import DecoderFactory

                factories.append(DecoderFactory())
            reader = make_reader(handle, decoder_factories=factories)
            if decode:
                for schema, channel, message, decoded in reader.iter_decoded_messages(
                    topics=wanted, log_time_order=True
                ):
                    yield BagMessage(
                        channel.topic,
                        schema.name if schema else "",
                        message.log_time,
                        message.publish_time,
                        message.sequence,
                        message.data,
                        decoded,
                    )
            else:
                for schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=True):
                    yield BagMessage(
                        channel.topic,
                        schema.name if schema else "",
                        message.log_time,
                        message.publish_time,
                        message.sequence,
                        message.data,
                    )
