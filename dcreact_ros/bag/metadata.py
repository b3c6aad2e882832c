"""rosbag2 ``metadata.yaml`` (format version 9, ROS 2 Jazzy) and QoS profiles, without ROS.

A QoS profile is a plain dict in rosbag2's version-9 form (enum values as lower-case
strings, durations as ``{sec, nsec}``)::

    {"history": "keep_last", "depth": 10, "reliability": "reliable", "durability": "volatile",
     "deadline": {"sec": 9223372036, "nsec": 854775807}, "lifespan": {...}, "liveliness": "automatic",
     "liveliness_lease_duration": {...}, "avoid_ros_namespace_conventions": False}

The same list of profiles appears twice in a bag and must match: as YAML text in the
MCAP channel's ``offered_qos_profiles`` metadata (what ``ros2 bag play`` uses to re-create
the publisher) and as a YAML list in ``metadata.yaml``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "EMPTY_STARTING_TIME_NS",
    "INFINITE_DURATION_NS",
    "METADATA_FILE",
    "ROSBAG2_VERSION",
    "ROS_DISTRO",
    "FileRecord",
    "MetadataError",
    "TopicRecord",
    "bag_metadata",
    "dump_qos_profiles",
    "parse_qos_profiles",
    "qos_profile",
    "read_metadata",
    "write_metadata",
]

ROSBAG2_VERSION = 9
ROS_DISTRO = "jazzy"
METADATA_FILE = "metadata.yaml"
STORAGE_IDENTIFIER = "mcap"
#: rmw's "infinite" duration (RMW_DURATION_INFINITE) [ns].
INFINITE_DURATION_NS = 2**63 - 1
#: rosbag2's starting time of a bag without messages (time_point::max()) [ns].
EMPTY_STARTING_TIME_NS = 2**63 - 1

_HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
_RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
_DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
_LIVELINESS = ("system_default", "automatic", "manual_by_topic", "unknown", "best_available")


class MetadataError(ValueError):
    """``metadata.yaml`` (or a QoS profile) is missing, unreadable or malformed."""


def _duration(ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def qos_profile(
    history: str = "keep_last",
    depth: int = 10,
    reliability: str = "reliable",
    durability: str = "volatile",
    deadline_ns: int = INFINITE_DURATION_NS,
    lifespan_ns: int = INFINITE_DURATION_NS,
    liveliness: str = "automatic",
    liveliness_lease_duration_ns: int = INFINITE_DURATION_NS,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """One QoS profile as rosbag2 (v9) serialises it.

    Parameters
    ----------
    history, reliability, durability, liveliness : str
        rmw policy names in lower case (``keep_last``, ``best_effort``, ``transient_local``, ...).
    depth : int
        History depth [messages].
    deadline_ns, lifespan_ns, liveliness_lease_duration_ns : int
        Durations [ns]; ``INFINITE_DURATION_NS`` means unset.
    avoid_ros_namespace_conventions : bool
        The rmw flag of that name.

    Raises
    ------
    MetadataError
        On an unknown policy name or a negative depth or duration.
    """
    for value, allowed, what in (
        (history, _HISTORY, "history"),
        (reliability, _RELIABILITY, "reliability"),
        (durability, _DURABILITY, "durability"),
        (liveliness, _LIVELINESS, "liveliness"),
    ):
        if value not in allowed:
            raise MetadataError(f"QoS {what} {value!r} is not one of {list(allowed)}")
    if depth < 0 or min(deadline_ns, lifespan_ns, liveliness_lease_duration_ns) < 0:
        raise MetadataError("QoS depth and durations must not be negative")
    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": _duration(deadline_ns),
        "lifespan": _duration(lifespan_ns),
        "liveliness": liveliness,
        "liveliness_lease_duration": _duration(liveliness_lease_duration_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def _check_profile(profile: Mapping[str, Any]) -> dict[str, Any]:
    try:

        def ns(key: str) -> int:
            return int(profile[key]["sec"]) * 1_000_000_000 + int(profile[key]["nsec"])

        history = profile["history"]
        if isinstance(history, int):  # version <= 8 wrote the enum values as integers
            history = _HISTORY[history]
        reliability = profile["reliability"]
        if isinstance(reliability, int):
            reliability = _RELIABILITY[reliability]
        durability = profile["durability"]
        if isinstance(durability, int):
            durability = _DURABILITY[durability]
        liveliness = profile["liveliness"]
        if isinstance(liveliness, int):
            liveliness = _LIVELINESS[liveliness]
        return qos_profile(
            history=str(history),
            depth=int(profile["depth"]),
            reliability=str(reliability),
            durability=str(durability),
            deadline_ns=ns("deadline"),
            lifespan_ns=ns("lifespan"),
            liveliness=str(liveliness),
            liveliness_lease_duration_ns=ns("liveliness_lease_duration"),
            avoid_ros_namespace_conventions=bool(profile["avoid_ros_namespace_conventions"]),
        )
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise MetadataError(f"malformed QoS profile {dict(profile)!r}: {exc}") from exc


def dump_qos_profiles(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The channel-metadata form: the profiles as one YAML text (a block sequence)."""
    return yaml.safe_dump([_check_profile(p) for p in profiles], sort_keys=False, default_flow_style=False)


def parse_qos_profiles(text: str | Sequence[Mapping[str, Any]] | None) -> list[dict[str, Any]]:
    """Profiles from channel metadata text or a metadata.yaml list (``""``/``None`` → ``[]``)."""
    if not text:
        return []
    try:
        loaded = yaml.safe_load(text) if isinstance(text, str) else text
    except yaml.YAMLError as exc:
        raise MetadataError(f"offered_qos_profiles is not YAML: {exc}") from exc
    if loaded is None:
        return []
    if not isinstance(loaded, list) or not all(isinstance(p, dict) for p in loaded):
        raise MetadataError(f"offered_qos_profiles must be a list of mappings, got {loaded!r}")
    return [_check_profile(p) for p in loaded]


@dataclass
class TopicRecord:
    """One topic of a bag, as ``topics_with_message_count`` lists it.

    Attributes
    ----------
    name : str
        Topic name.
    type : str
        ``pkg/msg/Type``.
    offered_qos_profiles : list of dict
        Publishers' QoS (see module docstring).
    type_description_hash : str
        ``RIHS01_...`` or ``""``.
    message_count : int
        Messages in the bag.
    serialization_format : str
        ``cdr``.
    """

    name: str
    type: str
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0
    serialization_format: str = "cdr"


@dataclass
class FileRecord:
    """One storage file of a bag and its messages.

    Attributes
    ----------
    path : str
        File name relative to the bag directory.
    message_count : int
        Messages in the file.
    start_ns, end_ns : int or None
        First and last log time [ns since the epoch]; ``None`` without messages.
    """

    path: str
    message_count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None

    def add(self, log_time_ns: int) -> None:
        self.message_count += 1
        if self.start_ns is None or log_time_ns < self.start_ns:
            self.start_ns = log_time_ns
        if self.end_ns is None or log_time_ns > self.end_ns:
            self.end_ns = log_time_ns


def _time_range(files: Iterable[FileRecord]) -> tuple[int, int]:
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    if not starts or not ends:
        return EMPTY_STARTING_TIME_NS, 0
    return min(starts), max(ends) - min(starts)


def bag_metadata(
    topics: Sequence[TopicRecord],
    files: Sequence[FileRecord],
    custom_data: Mapping[str, str] | None = None,
    ros_distro: str = ROS_DISTRO,
    compression_format: str = "",
    compression_mode: str = "",
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping, keys in rosbag2's order.

    Chunk compression inside MCAP is a storage setting: rosbag2 leaves
    ``compression_format``/``compression_mode`` empty for it, and so do we.
    """
    start, duration = _time_range(files)
    info_files = []
    for f in files:
        f_start, f_duration = _time_range([f])
        info_files.append(
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f_start},
                "duration": {"nanoseconds": f_duration},
                "message_count": f.message_count,
            }
        )
    return {
        "version": ROSBAG2_VERSION,
        "storage_identifier": STORAGE_IDENTIFIER,
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": [_check_profile(p) for p in t.offered_qos_profiles],
                    "type_description_hash": t.type_description_hash,
                },
                "message_count": t.message_count,
            }
            for t in topics
        ],
        "compression_format": compression_format,
        "compression_mode": compression_mode,
        "relative_file_paths": [f.path for f in files],
        "files": info_files,
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ros_distro,
    }


def dump_metadata(info: Mapping[str, Any]) -> str:
    """YAML text of a ``rosbag2_bagfile_information`` mapping (without the top-level key)."""
    return yaml.safe_dump(dict(info), sort_keys=False, default_flow_style=False)


def write_metadata(bag_dir: Path, info: Mapping[str, Any], fsync: bool = True) -> Path:
    """Write ``bag_dir/metadata.yaml`` atomically (temporary file, then rename).

    A crash at any moment leaves either the old or the new file, never half of one.
    """
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_name(METADATA_FILE + ".tmp")
    text = yaml.safe_dump({"rosbag2_bagfile_information": dict(info)}, sort_keys=False, default_flow_style=False)
    with open(tmp, "w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        if fsync:
            os.fsync(handle.fileno())
    os.replace(tmp, path)
    return path


def read_metadata(bag_dir: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of ``bag_dir/metadata.yaml``.

    Raises
    ------
    MetadataError
        If the file is missing, is not YAML or lacks the top-level key.
    """
    path = Path(bag_dir) / METADATA_FILE
    try:
        loaded = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise MetadataError(f"{path} does not exist") from exc
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise MetadataError(f"cannot read {path}: {exc}") from exc
    if not isinstance(loaded, dict) or not isinstance(loaded.get("rosbag2_bagfile_information"), dict):
        raise MetadataError(f"{path} has no rosbag2_bagfile_information mapping")
    return loaded["rosbag2_bagfile_information"]
