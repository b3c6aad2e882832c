"""The parameter schema of ``bag_recorder`` (ROS-free), and the suite's topics it records by default."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from dcreact_ros.bag.writer import MIN_SPLIT_SIZE
from dcreact_ros.schema import Param, ParameterError, Schema, diagnostics_rate_param

__all__ = ["LATCHED_TOPICS", "SCHEMA", "SUITE_TOPICS"]

#: Every topic of the suite (../shared/interfaces.md) and its type.
SUITE_TOPICS: dict[str, str] = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/torque_command": "sensor_msgs/msg/JointState",
    "/observer/external_torque": "sensor_msgs/msg/JointState",
    "/observer/external_wrench": "geometry_msgs/msg/WrenchStamped",
    "/collision/detected": "std_msgs/msg/Bool",
    "/collision/event": "sensor_msgs/msg/JointState",
    "/reaction/trigger": "std_msgs/msg/Empty",
    "/reaction/direction": "geometry_msgs/msg/Vector3Stamped",
    "/reaction/active": "std_msgs/msg/String",
    "/impedance/target": "geometry_msgs/msg/PoseStamped",
    "/controller/state": "std_msgs/msg/String",
    "/sim/apply_wrench": "geometry_msgs/msg/WrenchStamped",
    "/sim/external_torque": "sensor_msgs/msg/JointState",
    "/sim/contact_force": "geometry_msgs/msg/WrenchStamped",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
#: Shortest take_period_s other than 0 [s]: one take per step of a 1 kHz loop.
MIN_TAKE_PERIOD_S = 0.001
#: Topics published RELIABLE + TRANSIENT_LOCAL (depth 1) by the suite.
LATCHED_TOPICS = frozenset({"/collision/detected", "/controller/state", "/reaction/active"})


def _check(values: Mapping[str, Any], model: Any) -> None:
    size = values["max_bag_size_bytes"]
    if size != 0 and size < MIN_SPLIT_SIZE:
        raise ParameterError(f"parameter 'max_bag_size_bytes' must be 0 or >= {MIN_SPLIT_SIZE}, got {size}")
    if not math.isfinite(values["max_bag_duration_s"]):
        raise ParameterError("parameter 'max_bag_duration_s' must be finite")
    period = values["take_period_s"]
    if 0.0 < period < MIN_TAKE_PERIOD_S:
        # A timer that fires faster than messages come would spin the process for nothing.
        raise ParameterError(f"parameter 'take_period_s' must be 0 or >= {MIN_TAKE_PERIOD_S} s, got {period}")


SCHEMA = Schema(
    "bag_recorder",
    [
        Param(
            "output",
            "",
            "bag directory to create (relative to the working directory); empty = bags/dcreact_<UTC time>. "
            "Must not exist or be empty: bags are never overwritten",
            read_only=True,
        ),
        Param("topics", list(SUITE_TOPICS), "topics to record (names before remapping)", min_length=1, read_only=True),
        Param(
            "types",
            [""],
            "message types of requested topics outside the suite, as 'TOPIC=pkg/msg/Type' (empty entries ignored); "
            "topics without one take their type from the ROS graph",
            read_only=True,
        ),
        Param(
            "discover_topics", False, "also record every topic that appears later (type from the graph)", read_only=True
        ),
        Param(
            "exclude_topics",
            ["/rosout", "/parameter_events"],
            "topics that discover_topics never records",
            read_only=True,
        ),
        Param(
            "discovery_period_s",
            0.5,
            "period of the graph scan: topics still without a type, discovered topics, QoS re-matching",
            unit="s",
            min=0.05,
            max=60.0,
            read_only=True,
        ),
        Param(
            "queue_depth",
            2000,
            "KEEP_LAST depth of every subscription: what DDS buffers while the recorder is busy",
            unit="messages",
            min=1,
            max=1_000_000,
            read_only=True,
        ),
        Param(
            "take_period_s",
            0.005,
            "0 = take each message when it arrives (a wake-up of the process per message); >= 0.001 = take everything "
            "queued on every subscription once per period (one wake-up for all topics: half the recorder's CPU in the "
            "suite at 1 kHz, measured). The subscriptions' history (queue_depth) must hold a period of the busiest "
            "topic; the receive times in the bag are DDS's, unchanged",
            unit="s",
            min=0.0,
            max=0.1,
            read_only=True,
        ),
        Param(
            "chunk_size_bytes",
            786432,
            "MCAP chunk size, uncompressed",
            unit="bytes",
            min=1024,
            max=2**31 - 1,
            read_only=True,
        ),
        Param(
            "max_chunk_interval_s",
            0.5,
            "a chunk is written at the latest this long after its first message: the most a SIGKILL loses",
            unit="s",
            min=0.01,
            max=3600.0,
            read_only=True,
        ),
        Param(
            "max_bag_size_bytes",
            0,
            f"start a new MCAP file at this size; 0 = never split, else >= {MIN_SPLIT_SIZE}",
            unit="bytes",
            min=0,
            read_only=True,
        ),
        Param(
            "max_bag_duration_s",
            0.0,
            "start a new MCAP file after this much receive time per file; 0 = never split",
            unit="s",
            min=0.0,
            read_only=True,
        ),
        Param("compression", "zstd", "MCAP chunk compression", choices=("zstd", "lz4", "none"), read_only=True),
        diagnostics_rate_param(2.0),
    ],
    _check,
    title="rosbag2 recorder (MCAP storage, raw serialized subscriptions).",
)
