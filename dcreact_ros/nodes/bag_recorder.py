"""``bag_recorder``: records the suite's topics into a rosbag2 bag (MCAP storage).

Every topic gets a *raw* subscription: the callback receives the CDR bytes and the
DDS message info, and only queues ``(topic, bytes, receive time, header stamp,
sequence)`` for the :class:`~dcreact_ros.bag.writer.BackgroundWriter`, whose thread does
all file I/O. After the first message the callback also takes whatever else is already
waiting on that subscription, so that one executor wake-up serves a burst (the
executor's per-wake-up cost, not the writer, limits a Python recorder).

QoS, so that nothing published is missed: RELIABLE with a deep KEEP_LAST queue for the
streams, RELIABLE + TRANSIENT_LOCAL for the latched states (``/collision/detected``,
``/controller/state``, ``/reaction/active``), so that their current value arrives even
when the recorder starts after it was published. When a publisher with incompatible QoS
appears (e.g. a BEST_EFFORT one), the subscription is re-created with the QoS adapted to
all offers, as rosbag2 does. Each topic's MCAP channel stores the publishers' offered QoS
(for ``ros2 bag play``), read from the graph when its first message arrives.

The suite's topics have fixed types (:data:`SUITE_TOPICS`); other requested topics, and
with ``discover_topics`` every topic that appears, take their type from the graph.
A clean stop (SIGINT, SIGTERM, or the end of the process) finishes the bag; after a
SIGKILL run ``dcreact bag recover BAG_DIR``.
"""

from __future__ import annotations

import importlib
import sys
import time
from array import array
from collections.abc import Mapping, Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from datetime import datetime, timezone
from functools import partial
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.event_handler import QoSMessageLostInfo, QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle, InvalidTopicNameException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

from dcreact_ros.bag.metadata import MetadataError, qos_profile
from dcreact_ros.bag.schemas import normalize_type_name
from dcreact_ros.bag.writer import BackgroundWriter, BagError, BagSummary, BagWriter
from dcreact_ros.joint_state import RejectCounter, header_stamp_ns
from dcreact_ros.nodes.bag_recorder_params import LATCHED_TOPICS, SCHEMA, SUITE_TOPICS
from dcreact_ros.ros.diagnostics import DiagnosticsPublisher
from dcreact_ros.ros.executor import take_polled
from dcreact_ros.ros.io import log_at, log_throttled, with_message_info
from dcreact_ros.ros.node_runner import run_node
from dcreact_ros.ros.params import ParameterError, ParameterSet, destroyed_if_init_fails

__all__ = ["LATCHED_TOPICS", "SUITE_TOPICS", "BagRecorder", "main"]


# Messages taken per callback on top of the one the executor delivered (a burst, bounded
# so that one busy topic cannot starve the others).
DRAIN_LIMIT = 256
# Per-message cost samples kept for the statistics (the rest only enter mean and max).
_COST_SAMPLES = 200_000


def parse_type_overrides(entries: Sequence[str]) -> dict[str, str]:
    """``["TOPIC=pkg/msg/Type", ...]`` → ``{TOPIC: pkg/msg/Type}``; empty entries are ignored.

    Raises
    ------
    ParameterError
        On an entry without ``=`` or with an invalid type name.
    """
    out: dict[str, str] = {}
    for entry in entries:
        if not entry.strip():
            continue
        topic, sep, msgtype = entry.partition("=")
        if not sep or not topic.strip():
            raise ParameterError(f"parameter 'types': {entry!r} is not 'TOPIC=pkg/msg/Type'")
        try:
            out[topic.strip()] = normalize_type_name(msgtype)
        except ValueError as exc:
            raise ParameterError(f"parameter 'types': {exc}") from exc
    return out


def import_message_type(msgtype: str) -> type:
    """The Python class of ``pkg/msg/Type``.

    Raises
    ------
    LookupError
        If the package is not installed or does not define the type.
    """
    package, namespace, name = normalize_type_name(msgtype).split("/")
    try:
        module = importlib.import_module(f"{package}.{namespace}")
        cls = getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise LookupError(f"message type {msgtype} is not installed ({exc})") from exc
    return cls


def _starts_with_stamp(msg_class: type) -> bool:
    fields = msg_class.get_fields_and_field_types()  # type: ignore[attr-defined]
    first = next(iter(fields.values()), None)
    return first in ("std_msgs/Header", "builtin_interfaces/Time")


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """An rclpy QoS profile in rosbag2's (v9) dict form."""

    def name(value: Any) -> str:
        return str(getattr(value, "name", value)).lower()

    return qos_profile(
        history=name(qos.history),
        depth=int(qos.depth),
        reliability=name(qos.reliability),
        durability=name(qos.durability),
        deadline_ns=qos.deadline.nanoseconds,
        lifespan_ns=qos.lifespan.nanoseconds,
        liveliness=name(qos.liveliness),
        liveliness_lease_duration_ns=qos.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions),
    )


def _stream_qos(depth: int, latched: bool) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def adapt_qos_to_offers(offers: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """rosbag2's rule: RELIABLE/TRANSIENT_LOCAL only when every publisher offers it (else it would not match)."""
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.AUTOMATIC,
    )


@dataclass
class _Recorded:
    """One recorded topic."""

    requested: str
    name: str
    msgtype: str
    msg_class: type
    qos: QoSProfile
    latched: bool
    stamped: bool
    subscription: Subscription | None = None
    topic_id: int | None = None
    count: int = 0
    requeue_qos: bool = False
    incompatible_events: int = 0
    lost: int = 0
    newest_stamp_ns: int = -1


@dataclass
class _Cost:
    """Per-message cost of the subscription path [ns]: callback time / messages handled."""

    samples: array = field(default_factory=lambda: array("d"))
    total_ns: int = 0
    messages: int = 0
    max_ns: float = 0.0

    def add(self, elapsed_ns: int, messages: int) -> None:
        per = elapsed_ns / messages
        self.total_ns += elapsed_ns
        self.messages += messages
        if per > self.max_ns:
            self.max_ns = per
        if len(self.samples) < _COST_SAMPLES:
            self.samples.append(per)

    def summary_us(self) -> dict[str, float]:
        if not self.messages:
            return {"mean": 0.0, "median": 0.0, "p99": 0.0, "max": 0.0, "messages": 0}
        ordered = sorted(self.samples)
        return {
            "mean": self.total_ns / self.messages / 1e3,
            "median": ordered[len(ordered) // 2] / 1e3,
            "p99": ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] / 1e3,
            "max": self.max_ns / 1e3,
            "messages": self.messages,
        }


def default_output(now: datetime | None = None) -> Path:
    """``bags/dcreact_<UTC time>`` (e.g. ``bags/dcreact_20250101T120000Z``)."""
    stamp = (now or datetime.now(timezone.utc)).strftime("%Y%m%dT%H%M%SZ")
    return Path("bags") / f"dcreact_{stamp}"


class BagRecorder(Node):
    """The ``bag_recorder`` node; parameters in :mod:`dcreact_ros.nodes.bag_recorder_params`.

    Raises
    ------
    ParameterError
        On a bad parameter, an output directory that exists and is not empty or cannot
        be created, or a requested type that is not installed.
    """

    @destroyed_if_init_fails
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("bag_recorder", **kwargs)
        self._closed = False
        self._summary: BagSummary | None = None
        self._writer: BackgroundWriter | None = None
        try:
            self._setup()
        except BaseException:
            if self._writer is not None:
                with suppress(BagError):  # the setup error is the one to report
                    self._writer.close()
            self.destroy_node()
            raise

    def _setup(self) -> None:
        self.params = ParameterSet(self, SCHEMA)
        p = self.params
        self.rejects = RejectCounter()
        self._cost = _Cost()
        self._depth = int(p["queue_depth"])
        self._take_period_s = float(p["take_period_s"])
        self._excluded = {self._resolve(t, "exclude_topics") for t in p["exclude_topics"] if t}
        self._discover_all = bool(p["discover_topics"])
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._unavailable: set[str] = set()
        self._records: dict[str, _Recorded] = {}  # by resolved name
        self._pending: dict[str, str] = {}  # resolved name -> requested name, type unknown yet

        overrides = parse_type_overrides(p["types"])
        plan: list[tuple[str, str, str | None]] = []  # requested, resolved, type
        for topic in dict.fromkeys(p["topics"]):
            resolved = self._resolve(topic, "topics")
            msgtype = overrides.get(topic) or overrides.get(resolved) or SUITE_TOPICS.get(topic)
            if msgtype is not None:
                try:
                    import_message_type(msgtype)
                except LookupError as exc:
                    raise ParameterError(f"parameter 'types': topic {topic}: {exc}") from exc
            plan.append((topic, resolved, msgtype))
        unused = sorted(set(overrides) - {name for entry in plan for name in entry[:2]})
        if unused:
            self.get_logger().warning(f"parameter 'types' names topics that are not recorded: {unused}")

        output = Path(p["output"]).expanduser() if p["output"] else default_output()
        try:
            writer = BagWriter(
                output,
                chunk_size_bytes=int(p["chunk_size_bytes"]),
                max_chunk_interval_s=float(p["max_chunk_interval_s"]),
                max_bag_size_bytes=int(p["max_bag_size_bytes"]),
                max_bag_duration_s=float(p["max_bag_duration_s"]),
                compression=str(p["compression"]),
                custom_data={"recorder": "dcreact_ros bag_recorder"},
            )
        except (BagError, ValueError) as exc:
            raise ParameterError(f"parameter 'output': {exc}") from exc
        self.output = output
        # The writer thread can live a little longer than the executor: it bounds the
        # SIGKILL loss (time-based chunk close) and finishes the bag if main() dies.
        self._writer = BackgroundWriter(writer, idle_period_s=min(0.01, float(p["max_chunk_interval_s"]) / 10))

        for requested, resolved, msgtype in plan:
            if msgtype is None:
                self._pending[resolved] = requested
            else:
                latched = requested in LATCHED_TOPICS or resolved in LATCHED_TOPICS
                self._subscribe(requested, resolved, msgtype, _stream_qos(self._depth, latched), latched)
        self._timer = self.create_timer(float(p["discovery_period_s"]), self._scan_graph)
        self._take_timer = self.create_timer(self._take_period_s, self._take_queued) if self._take_period_s else None
        self._diagnostics = DiagnosticsPublisher(self, self._status, p["diagnostics_rate_hz"])
        waiting = f"; waiting for the type of {sorted(self._pending)}" if self._pending else ""
        self.get_logger().info(
            f"recording {len(self._records)} topics into {output} "
            f"(chunks of {p['chunk_size_bytes']} B, at most {p['max_chunk_interval_s']} s open){waiting}"
        )

    def _status(self) -> tuple[bytes, str, dict[str, object]]:
        # Matched publishers, as DDS matched them: the graph can list a publisher seconds before its
        # writer and our reader match (a lost discovery packet waits for the next heartbeat), and a latched
        # value published before the match arrives only at the match, so a run must not start before it.
        subscriptions = {name: r.subscription for name, r in self._records.items() if r.subscription is not None}
        unmatched = sorted(name for name, sub in subscriptions.items() if not sub.get_publisher_count())
        return (
            DiagnosticStatus.OK,
            "recording",
            {
                "messages": sum(r.count for r in self._records.values()),
                "output": str(self.output),
                "unmatched_topics": ",".join(unmatched),
                # What a runner needs to know that the last state and its command reached the bag (-1: none yet).
                "newest_state_stamp_ns": self._newest_stamp_ns("/joint_states"),
                "newest_command_stamp_ns": self._newest_stamp_ns("/torque_command"),
            },
        )

    def _newest_stamp_ns(self, topic: str) -> int:
        record = self._records.get(topic)
        return -1 if record is None else record.newest_stamp_ns

    def _resolve(self, topic: str, parameter: str) -> str:
        try:
            return self.resolve_topic_name(topic)
        except (InvalidTopicNameException, RuntimeError, ValueError) as exc:
            raise ParameterError(f"parameter '{parameter}': invalid topic name {topic!r}: {exc}") from exc

    # ------------------------------------------------------------------ subscriptions

    def _subscribe(
        self, requested: str, resolved: str, msgtype: str, qos: QoSProfile, latched: bool = False
    ) -> _Recorded | None:
        try:
            msg_class = import_message_type(msgtype)
        except LookupError as exc:
            self._refuse(resolved, "type_unavailable", str(exc))
            return None
        record = _Recorded(
            requested=requested,
            name=resolved,
            msgtype=normalize_type_name(msgtype),
            msg_class=msg_class,
            qos=qos,
            latched=latched,
            stamped=_starts_with_stamp(msg_class),
        )
        self._records[resolved] = record
        self._create_subscription(record)
        return record

    def _create_subscription(self, record: _Recorded) -> None:
        events = SubscriptionEventCallbacks(
            incompatible_qos=partial(self._on_incompatible_qos, record),
            message_lost=partial(self._on_message_lost, record),
        )
        record.subscription = self.create_subscription(
            record.msg_class,
            record.requested,
            with_message_info(partial(self._on_message, record)),
            record.qos,
            raw=True,
            event_callbacks=events,
        )
        # Taken by _take_queued, not waited on (the WaitSetExecutor leaves it out of its wait set; another executor
        # still wakes on it, and whichever takes a message first records it, once).
        record.subscription.dcreact_polled = bool(self._take_period_s)

    def _refuse(self, topic: str, reason: str, detail: str) -> None:
        if topic in self._unavailable:
            return
        self._unavailable.add(topic)
        self.rejects[reason] += 1
        self.get_logger().error(f"not recording {topic}: {detail}")

    # ------------------------------------------------------------------ hot path

    def _on_message(self, record: _Recorded, data: bytes, info: dict[str, Any]) -> None:
        if self._closed:
            return
        start = time.perf_counter_ns()
        if record.topic_id is None:
            self._register(record)
        self._store(record, data, info)
        handled = 1
        subscription = record.subscription
        if subscription is not None:
            # Take the rest of the burst now: one executor wake-up per message is what limits the rate.
            try:
                handle = subscription.handle
                with handle:
                    for _ in range(DRAIN_LIMIT):
                        taken = handle.take_message(record.msg_class, True)
                        if taken is None:
                            break
                        self._store(record, taken[0], taken[1])
                        handled += 1
            except InvalidHandle:
                pass  # destroyed while re-matching QoS
        self._cost.add(time.perf_counter_ns() - start, handled)

    def _take_queued(self) -> None:
        """Every take_period_s: what is queued on every subscription (_on_message takes the rest of each burst)."""
        if self._closed:
            return
        for record in self._records.values():
            if record.subscription is not None:
                try:
                    take_polled(record.subscription, limit=1)
                except InvalidHandle:
                    continue  # destroyed while re-matching QoS

    def _store(self, record: _Recorded, data: bytes, info: Mapping[str, Any]) -> None:
        # rmw's receive time (system clock) is when the sample arrived, not when we got to it.
        received = self.get_clock().now().nanoseconds if self._sim_time else info.get("received_timestamp") or 0
        if received <= 0:
            received = time.time_ns()
        stamp = header_stamp_ns(data) if record.stamped else None
        assert record.topic_id is not None and self._writer is not None
        if self._writer.write(record.topic_id, data, received, stamp, info.get("publication_sequence_number") or 0):
            record.count += 1
            if stamp is not None and stamp > record.newest_stamp_ns:
                record.newest_stamp_ns = stamp  # of what the bag holds: a refused message is not in it
        else:
            self.rejects["queue_full"] += 1

    def _register(self, record: _Recorded) -> None:
        """Create the topic's channel with the QoS its publishers offer (needed by ``ros2 bag play``)."""
        offers: list[TopicEndpointInfo] = []
        # After a signal (close() of a silent topic) the context is shut down: no graph query then,
        # rmw's graph may be half torn down already.
        if self.context.ok():
            try:
                offers = [i for i in self.get_publishers_info_by_topic(record.name) if i.topic_type == record.msgtype]
            except RuntimeError as exc:  # RCLError: the context went down between the check and the query
                self._say("debug", f"no publisher info for {record.name}: {exc}")
        profiles: list[dict[str, Any]] = []
        for offer in offers:
            try:
                profiles.append(qos_to_dict(offer.qos_profile))
            except MetadataError as exc:
                self.get_logger().warning(f"{record.name}: unrecordable offered QoS: {exc}")
        if not profiles:
            # No publisher known (yet): the QoS the suite offers on this topic (interfaces.md).
            profiles = [qos_profile(depth=1, durability="transient_local") if record.latched else qos_profile(depth=10)]
        hashes = [str(o.topic_type_hash) for o in offers if str(o.topic_type_hash).startswith("RIHS01_")]
        assert self._writer is not None
        record.topic_id = self._writer.add_topic(
            record.name,
            record.msgtype,
            offered_qos_profiles=profiles,
            type_description_hash=hashes[0] if hashes else None,
        )

    # ------------------------------------------------------------------ events and graph

    def _on_incompatible_qos(self, record: _Recorded, event: QoSRequestedIncompatibleQoSInfo) -> None:
        record.incompatible_events += 1
        record.requeue_qos = True
        log_throttled(
            self.get_logger(),
            "warning",
            f"incompatible_qos {record.name}",
            f"{record.name}: a publisher offers incompatible QoS (policy {event.last_policy_kind}); re-matching",
            period_s=5.0,
        )

    def _on_message_lost(self, record: _Recorded, event: QoSMessageLostInfo) -> None:
        record.lost += int(event.total_count_change)
        self.rejects["dds_lost"] += int(event.total_count_change)
        log_throttled(
            self.get_logger(),
            "warning",
            f"lost {record.name}",
            f"{record.name}: DDS reports {record.lost} messages lost",
            period_s=5.0,
        )

    def _scan_graph(self) -> None:
        """Subscribe to topics whose type became known, or that appeared (discover_topics); re-match QoS."""
        if self._closed:
            return
        if not (self._pending or self._discover_all or any(r.requeue_qos for r in self._records.values())):
            return  # nothing to look for: spare the graph query
        graph = dict(self.get_topic_names_and_types())
        for resolved, requested in list(self._pending.items()):
            types = graph.get(resolved)
            if types:
                del self._pending[resolved]
                self._subscribe_discovered(requested, resolved, types)
        if self._discover_all:
            for name, types in graph.items():
                if (
                    name in self._records
                    or name in self._excluded
                    or name in self._unavailable
                    or name in self._pending
                    or topic_or_service_is_hidden(name)
                ):
                    continue
                self._subscribe_discovered(name, name, types)
        for record in self._records.values():
            if record.requeue_qos:
                record.requeue_qos = False
                self._rematch_qos(record)

    def _subscribe_discovered(self, requested: str, resolved: str, types: Sequence[str]) -> None:
        if len(types) != 1:
            self._refuse(resolved, "ambiguous_type", f"publishers disagree on its type: {list(types)}")
            return
        offers = [i.qos_profile for i in self.get_publishers_info_by_topic(resolved)]
        qos = adapt_qos_to_offers(offers, self._depth) if offers else _stream_qos(self._depth, False)
        latched = requested in LATCHED_TOPICS or resolved in LATCHED_TOPICS
        if self._subscribe(requested, resolved, types[0], qos, latched) is not None:
            self.get_logger().info(f"recording {resolved} [{types[0]}]")

    def _rematch_qos(self, record: _Recorded) -> None:
        offers = [i.qos_profile for i in self.get_publishers_info_by_topic(record.name)]
        if not offers:
            return
        qos = adapt_qos_to_offers(offers, self._depth)
        if (qos.reliability, qos.durability) == (record.qos.reliability, record.qos.durability):
            return
        self.get_logger().warning(
            f"{record.name}: re-subscribing {qos.reliability.name}/{qos.durability.name} to match every publisher"
        )
        if record.subscription is not None:
            self.destroy_subscription(record.subscription)
        record.qos = qos
        self._create_subscription(record)

    # ------------------------------------------------------------------ reporting and stop

    def counts(self) -> dict[str, int]:
        """Messages handed to the writer per topic."""
        return {r.name: r.count for r in self._records.values()}

    def stats(self) -> dict[str, Any]:
        """Counts, rejections, writer queue and per-message cost of the subscription path [µs]."""
        writer = self._writer
        return {
            "output": str(self.output),
            "counts": self.counts(),
            "rejects": dict(self.rejects),
            "queued": writer.queued if writer else 0,
            "dropped": (writer.dropped + writer.failed) if writer else 0,
            "incompatible_qos_events": {r.name: r.incompatible_events for r in self._records.values()},
            "cost_us": self._cost.summary_us(),
        }

    def close(self) -> BagSummary | None:
        """Finish the bag (once; later calls return the same summary) and log what it holds."""
        if self._closed:
            return self._summary
        self._drain()
        self._closed = True
        self._timer.cancel()
        if self._take_timer is not None:
            self._take_timer.cancel()
        writer = self._writer
        assert writer is not None
        # Topics that stayed silent are still listed (0 messages): "nothing happened" is data too.
        for record in self._records.values():
            if record.topic_id is None:
                self._register(record)
        try:
            self._summary = writer.close()
        except BagError as exc:
            self._say("error", f"bag {self.output} was not finished: {exc}; run `dcreact bag recover {self.output}`")
            return None
        summary = self._summary
        if writer.error is not None:
            self._say("error", f"bag writer reported: {writer.error}")
        cost = self._cost.summary_us()
        per_topic = ", ".join(f"{name}={count}" for name, count in summary.counts().items())
        self._say(
            "info",
            f"closed bag {self.output}: {summary.message_count} messages in {len(summary.files)} file(s); {per_topic}",
        )
        self._say(
            "info",
            f"per-message cost {cost['mean']:.1f} us mean, {cost['median']:.1f} median, {cost['p99']:.1f} p99; "
            f"dropped {writer.dropped + writer.failed}; rejects {self.rejects.summary()}",
        )
        for topic in sorted(self._pending):
            self._say("warning", f"{topic} never appeared in the graph: its type stayed unknown, nothing recorded")
        for note in summary.notes:
            self._say("warning", note)
        return summary

    def _drain(self) -> None:
        """Record what is still queued on the subscriptions: it arrived before the stop."""
        for record in self._records.values():
            subscription = record.subscription
            if subscription is None:
                continue
            try:
                handle = subscription.handle
                with handle:
                    while (taken := handle.take_message(record.msg_class, True)) is not None:
                        if record.topic_id is None:
                            self._register(record)
                        self._store(record, taken[0], taken[1])
            except InvalidHandle:
                continue

    def _say(self, level: str, text: str) -> None:
        if self.context.ok():
            log_at(self.get_logger(), level, text)
        else:
            # After a signal the context is shut down and the logger's /rosout publisher with it
            # (rcl would print an error per line): write the line as the console logger would.
            print(f"[{level.upper()}] [{time.time():.9f}] [{self.get_name()}]: {text}", file=sys.stderr, flush=True)


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of the ``bag_recorder`` executable."""
    return run_node(BagRecorder, "bag_recorder", args)


if __name__ == "__main__":
    sys.exit(main())
