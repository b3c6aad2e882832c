"""The bag_recorder node over real DDS: nothing missed, latched values, clean stops, SIGKILL + recovery."""

from __future__ import annotations

import json
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from helpers.bags import JOINTS, TYPESTORE, stamp
from helpers.ros import NodeProcess, RosHarness
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, String

from dcreact_ros.bag import bag_info, iter_messages, recover_bag
from dcreact_ros.bag.metadata import read_metadata
from dcreact_ros.bag.recover import is_complete_mcap
from dcreact_ros.nodes.bag_recorder import SUITE_TOPICS, BagRecorder, header_stamp_ns
from dcreact_ros.ros.io import CONTROL_QOS, LATCHED_QOS
from dcreact_ros.ros.params import ParameterError

T0_NS = 1_750_000_000_000_000_000
PERIOD_NS = 1_000_000
LATCHED = {
    "/collision/detected": (Bool, Bool(data=True)),
    "/controller/state": (String, String(data="IMPEDANCE")),
    "/reaction/active": (String, String(data=json.dumps({"strategy": "projected", "a_des0": 30.0}))),
}


def recorder(ros: RosHarness, **params: Any) -> BagRecorder:
    node = BagRecorder(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    ros.add(node)
    return node


def publish_latched(node: Node) -> dict[str, Any]:
    """Publish the latched states once (before any recorder exists); keep the publishers alive."""
    publishers = {}
    for topic, (cls, msg) in LATCHED.items():
        publishers[topic] = node.create_publisher(cls, topic, LATCHED_QOS)
        publishers[topic].publish(msg)
    return publishers


def publish_joint_states(ros: RosHarness, publisher: Any, n: int) -> list[float]:
    """n JointStates at ~1 kHz, stamps T0 + k ms, spinning in between; returns each one's monotonic publish time."""
    msg = JointState()
    msg.name = list(JOINTS)
    msg.position = [0.0] * 7
    msg.velocity = [0.0] * 7
    msg.effort = [0.0] * 7
    times = []
    start = time.monotonic()
    for k in range(n):
        target = start + k * PERIOD_NS / 1e9
        while time.monotonic() < target:
            ros.executor.spin_once(timeout_sec=0)
        msg.header.stamp = stamp(T0_NS + k * PERIOD_NS)
        msg.position = [k * 1e-3] * 7
        publisher.publish(msg)
        times.append(time.monotonic())
    return times


def joint_stamps(bag: Path) -> list[int]:
    stamps = []
    for message in iter_messages(bag, ["/joint_states"]):
        assert message.publish_time_ns == header_stamp_ns(message.data)
        stamps.append(message.publish_time_ns)
    return stamps


def latched_values(bag: Path) -> dict[str, list[Any]]:
    values: dict[str, list[Any]] = {}
    for message in iter_messages(bag, list(LATCHED), decode=True):
        values.setdefault(message.topic, []).append(message.message.data)
    return values


def check_counts_consistent(bag: Path) -> dict[str, int]:
    """metadata.yaml's counts are those of the files, as read by rosbags (which deserialises every message)."""
    info = read_metadata(bag)
    listed = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    seen: dict[str, int] = dict.fromkeys(listed, 0)
    with Reader(bag) as reader:
        for connection, _t, raw in reader.messages():
            TYPESTORE.deserialize_cdr(raw, connection.msgtype)
            seen[connection.topic] += 1
    assert seen == listed
    assert info["message_count"] == sum(listed.values())
    return listed


def test_in_process_records_every_message_and_the_latched_values(ros: RosHarness, tmp_path: Path) -> None:
    """5000 states at ~1 kHz and the latched values, all in the bag, in order, with the publishers' QoS.

    The median cost per message (< 500 µs, ten times what the recorder takes here) is met by a machine
    at half speed; a recorder that copied or re-serialised every message through Python objects would
    still be caught by the exact counts and stamps, not by this bound.
    """
    source = ros.node("source")
    latched = publish_latched(source)
    joints = source.create_publisher(JointState, "/joint_states", CONTROL_QOS)
    bag = tmp_path / "bag"
    rec = recorder(ros, output=str(bag))
    ros.spin_until(
        lambda: joints.get_subscription_count() > 0 and all(rec.counts()[t] == 1 for t in LATCHED),
        10.0,
        "the recorder to match /joint_states and receive the latched values",
    )
    n = 5000
    publish_joint_states(ros, joints, n)
    ros.spin_until(lambda: rec.counts()["/joint_states"] == n, 10.0, f"{n} joint states at the recorder")
    stats = rec.stats()
    # What a runner waits for before it stops a run: the newest state and command stamps in the bag.
    status = rec._status()[2]
    assert status["newest_state_stamp_ns"] == T0_NS + (n - 1) * PERIOD_NS and status["newest_command_stamp_ns"] == -1
    summary = rec.close()
    assert rec.close() is summary
    assert summary is not None and summary.counts()["/joint_states"] == n
    print(f"in-process recorder: per-message cost {stats['cost_us']}")
    assert stats["cost_us"]["median"] < 500.0 and stats["dropped"] == 0 and not stats["rejects"]

    assert is_complete_mcap(bag / "bag_0.mcap")
    assert joint_stamps(bag) == [T0_NS + k * PERIOD_NS for k in range(n)]
    assert latched_values(bag) == {t: [m.data] for t, (_c, m) in LATCHED.items()}
    counts = check_counts_consistent(bag)
    assert set(counts) == set(SUITE_TOPICS)  # silent topics are listed too, with 0 messages
    assert counts["/joint_states"] == n and counts["/torque_command"] == 0
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in read_metadata(bag)["topics_with_message_count"]}
    # The publishers' offered QoS, read from the graph, so that ros2 bag play re-creates them.
    detected_qos = topics["/collision/detected"]["offered_qos_profiles"]
    assert [(q["reliability"], q["durability"]) for q in detected_qos] == [("reliable", "transient_local")]
    assert topics["/joint_states"]["offered_qos_profiles"][0]["durability"] == "volatile"
    del latched


@pytest.mark.parametrize("take_period_s", [0.0, 0.1])
def test_messages_taken_once_per_period_are_all_recorded_in_order(
    ros: RosHarness, tmp_path: Path, take_period_s: float
) -> None:
    """take_period_s > 0: the recorder's subscriptions are left out of the executor's wait set (no wake-up per
    message) and a timer takes what is queued; at the longest period (0.1 s, 100 states at 1 kHz) every state
    is in the bag, in order, with its receive time from DDS. 0: the subscriptions are waited on, as before."""
    source = ros.node("source")
    latched = publish_latched(source)
    joints = source.create_publisher(JointState, "/joint_states", CONTROL_QOS)
    bag = tmp_path / "bag"
    rec = recorder(ros, output=str(bag), take_period_s=take_period_s)
    ros.spin_until(
        lambda: joints.get_subscription_count() > 0 and all(rec.counts()[t] == 1 for t in LATCHED),
        10.0,
        "the recorder to match /joint_states and receive the latched values",
    )
    waited = {id(sub) for sub in ros.executor._entities["subs"]}
    recorded = [record.subscription for record in rec._records.values()]
    assert recorded and all((id(sub) in waited) == (take_period_s == 0.0) for sub in recorded)
    n = 2000
    system_minus_monotonic_s = time.time() - time.monotonic()
    published = publish_joint_states(ros, joints, n)
    ros.spin_until(lambda: rec.counts()["/joint_states"] == n, 10.0, f"{n} joint states at the recorder")
    summary = rec.close()
    assert summary is not None and summary.counts()["/joint_states"] == n
    assert joint_stamps(bag) == [T0_NS + k * PERIOD_NS for k in range(n)]
    assert latched_values(bag) == {t: [m.data] for t, (_c, m) in LATCHED.items()}
    # The receive times are DDS's, not the takes': stamped at the take, a state would wait 50 ms for it at the
    # median (uniformly up to the 0.1 s period). The median from publishing to the stamp in the bag is under
    # 20 ms, whatever a few stalls of a loaded machine add.
    with Reader(bag) as reader:
        received = [t for c, t, _ in reader.messages() if c.topic == "/joint_states"]
    assert received == sorted(received)
    delays_s = [t * 1e-9 - (sent + system_minus_monotonic_s) for t, sent in zip(received, published, strict=True)]
    assert statistics.median(delays_s) < 0.02, statistics.median(delays_s)
    del latched


def run_executable_and_stop(ros: RosHarness, tmp_path: Path, sig: int, n: int) -> tuple[Path, NodeProcess, int]:
    source = ros.node("source")
    latched = publish_latched(source)
    joints = source.create_publisher(JointState, "/joint_states", CONTROL_QOS)
    bag = tmp_path / "bag"
    proc = NodeProcess("bag_recorder", ros_args=["-p", f"output:={bag}"], log_dir=tmp_path)
    try:
        ros.spin_until(lambda: joints.get_subscription_count() > 0, 20.0, "bag_recorder to subscribe")
        # Our side sees the recorder's reader first; give the recorder time to see our writer too, or the
        # first samples fall before its match (DDS then reports them lost, as it did in an early run).
        ros.spin_for(1.0)
        publish_joint_states(ros, joints, n)
        ros.spin_for(1.0)  # let the last samples arrive before the signal
        code = proc.stop(sig, timeout_s=20.0)
    finally:
        if proc.alive():
            proc.stop(signal.SIGKILL)
    del latched
    return bag, proc, code


@pytest.mark.parametrize(("sig", "n"), [(signal.SIGINT, 5000), (signal.SIGTERM, 2000)])
def test_executable_clean_stop_finishes_the_bag(ros: RosHarness, tmp_path: Path, sig: int, n: int) -> None:
    bag, proc, code = run_executable_and_stop(ros, tmp_path, sig, n)
    log = proc.log_path.read_text()  # (NodeProcess.log() needs the process running)
    assert code == 0, log
    assert "closed bag" in log and f"/joint_states={n}" in log, log
    assert is_complete_mcap(bag / "bag_0.mcap"), log
    assert bag_info(bag).complete
    assert joint_stamps(bag) == [T0_NS + k * PERIOD_NS for k in range(n)]
    assert latched_values(bag) == {t: [m.data] for t, (_c, m) in LATCHED.items()}
    counts = check_counts_consistent(bag)
    assert counts["/joint_states"] == n


def test_sigkill_loses_at_most_the_open_chunk(ros: RosHarness, tmp_path: Path) -> None:
    """SIGKILL mid-stream: the recovered bag is a gap-free prefix that holds everything published more than
    1 s (twice max_chunk_interval_s) before the kill.

    A wall-clock bound, by nature (the chunk interval is wall time): at half speed the recorder still takes
    a 1 kHz stream with most of its time to spare, so its chunks still close every 0.5 s.
    """
    source = ros.node("source")
    latched = publish_latched(source)
    joints = source.create_publisher(JointState, "/joint_states", CONTROL_QOS)
    bag = tmp_path / "bag"
    interval = 0.5
    # Chunks far bigger than the recording: only the time limit can put data on disk before the kill.
    params = [f"output:={bag}", f"max_chunk_interval_s:={interval}", "chunk_size_bytes:=67108864"]
    proc = NodeProcess("bag_recorder", ros_args=[a for p in params for a in ("-p", p)], log_dir=tmp_path)
    try:
        ros.spin_until(lambda: joints.get_subscription_count() > 0, 20.0, "bag_recorder to subscribe")
        # Our side sees the recorder's reader first; give the recorder time to see our writer too, or the
        # first samples fall before its match (DDS then reports them lost, as it did in an early run).
        ros.spin_for(1.0)
        n = 3000
        published = publish_joint_states(ros, joints, n)
        proc.proc.kill()  # SIGKILL, while the stream is still flowing
        killed_at = time.monotonic()
        proc.wait(10.0)
    finally:
        if proc.alive():
            proc.stop(signal.SIGKILL)
    del latched
    assert proc.proc.returncode == -signal.SIGKILL
    assert not is_complete_mcap(bag / "bag_0.mcap")
    assert read_metadata(bag)["relative_file_paths"] == ["bag_0.mcap"]  # recognisable as a bag

    report = recover_bag(bag)
    print(report.format())
    stamps = joint_stamps(bag)
    kept = len(stamps)
    assert stamps == [T0_NS + k * PERIOD_NS for k in range(kept)]  # a gap-free prefix
    lost = n - kept
    lost_window_s = killed_at - published[kept] if kept < n else 0.0
    print(f"SIGKILL: lost {lost} of {n} joint states, those published in the last {lost_window_s:.3f} s")
    old = sum(1 for t in published if t < killed_at - 1.0)
    assert kept >= old, f"messages published more than 1 s before the kill are missing ({kept} < {old})"
    assert lost_window_s <= 1.0
    assert latched_values(bag) == {t: [m.data] for t, (_c, m) in LATCHED.items()}
    check_counts_consistent(bag)
    assert (bag / "bag_0.mcap.orig").is_file()


def test_bad_parameters_are_refused_before_anything_is_written(ros: RosHarness, tmp_path: Path) -> None:
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep.txt").write_text("precious")
    cases = [
        ({"output": str(taken)}, "not empty"),
        ({"output": str(taken / "keep.txt" / "bag")}, "cannot create"),
        ({"output": str(tmp_path / "a"), "types": ["/x"]}, "TOPIC=pkg/msg/Type"),
        ({"output": str(tmp_path / "b"), "topics": ["/x"], "types": ["/x=no_such_msgs/msg/Foo"]}, "not installed"),
        ({"output": str(tmp_path / "c"), "max_bag_size_bytes": 100}, "max_bag_size_bytes"),
        ({"output": str(tmp_path / "d"), "compression": "gzip"}, "compression"),
        ({"output": str(tmp_path / "e"), "topics": ["bad topic!"]}, "invalid topic name"),
        ({"output": str(tmp_path / "f"), "take_period_s": 1e-6}, "take_period_s"),
        ({"output": str(tmp_path / "g"), "take_period_s": 0.5}, "take_period_s"),
    ]
    for params, message in cases:
        with pytest.raises(ParameterError, match=message):
            recorder(ros, **params)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]
    assert [p.name for p in taken.iterdir()] == ["keep.txt"]
    # The executable turns it into exit code 2 and a one-line message.
    proc = NodeProcess("bag_recorder", ros_args=["-p", f"output:={taken}"], log_dir=tmp_path / "logs")
    code = proc.wait(30.0)
    proc.stop()
    log = proc.log_path.read_text()
    assert code == 2, log
    assert "invalid parameter" in log and "not empty" in log


def test_types_from_the_graph_discovery_and_qos_rematching(ros: RosHarness, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    rec = recorder(
        ros, output=str(bag), topics=["/custom", "/joint_states"], discover_topics=True, discovery_period_s=0.1
    )
    source = ros.node("source")
    best_effort = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=10,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )
    custom = source.create_publisher(String, "/custom", CONTROL_QOS)  # requested, type unknown until it appears
    extra = source.create_publisher(Float64, "/extra", best_effort)  # not requested: discovery
    joints = source.create_publisher(JointState, "/joint_states", best_effort)  # incompatible with RELIABLE
    msg = JointState()
    msg.name = list(JOINTS)
    msg.position = [0.0] * 7

    def everything_arrives() -> bool:
        custom.publish(String(data="hello"))
        extra.publish(Float64(data=2.5))
        joints.publish(msg)
        counts = rec.counts()
        return all(counts.get(t, 0) >= 3 for t in ("/custom", "/extra", "/joint_states"))

    ros.spin_until(everything_arrives, 20.0, "/custom, /extra and a BEST_EFFORT /joint_states to be recorded")
    stats = rec.stats()
    rec.close()
    assert stats["incompatible_qos_events"]["/joint_states"] >= 1
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in read_metadata(bag)["topics_with_message_count"]}
    assert topics["/custom"]["type"] == "std_msgs/msg/String"
    assert topics["/extra"]["type"] == "std_msgs/msg/Float64"
    assert topics["/extra"]["offered_qos_profiles"][0]["reliability"] == "best_effort"
    assert "/rosout" not in topics and "/parameter_events" not in topics
    counts = check_counts_consistent(bag)
    assert counts["/custom"] >= 3 and counts["/extra"] >= 3 and counts["/joint_states"] >= 3
    values = {m.topic: m.message.data for m in iter_messages(bag, ["/custom", "/extra"], decode=True)}
    assert values == {"/custom": "hello", "/extra": 2.5}


PUBLISHER = """
import sys, time, rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from dcreact_ros.ros.io import CONTROL_QOS
rate, n = float(sys.argv[1]), int(sys.argv[2])
rclpy.init()
node = Node("burst")
pub = node.create_publisher(JointState, "/joint_states", CONTROL_QOS)
deadline = time.monotonic() + 20
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.01)
time.sleep(0.5)
msg = JointState()
msg.name = __JOINTS__
msg.position = [0.0] * 7
msg.velocity = [0.0] * 7
msg.effort = [0.0] * 7
start = time.monotonic()
for k in range(n):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 100_000, 1_000_000_000)
    pub.publish(msg)
    target = start + (k + 1) / rate
    while time.monotonic() < target:
        pass
print(f"published {n} in {time.monotonic() - start:.3f} s", flush=True)
time.sleep(1.0)
""".replace("__JOINTS__", repr(list(JOINTS)))


def test_sustained_rate_from_another_process(ros: RosHarness, tmp_path: Path) -> None:
    """5 kHz of JointState (five times the robot's rate) from a separate process: nothing lost.

    The recorder is spun, like every in-process node, by the executor its executable uses (WaitSetExecutor).
    """
    bag = tmp_path / "bag"
    rec = recorder(ros, output=str(bag), topics=["/joint_states"])
    rate, n = 5000.0, 10000
    publisher = subprocess.Popen(
        [sys.executable, "-c", PUBLISHER, str(rate), str(n)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        ros.spin_until(lambda: rec.counts()["/joint_states"] >= n, 40.0, f"{n} messages at {rate:.0f} Hz")
        out, _ = publisher.communicate(timeout=20)
    finally:
        if publisher.poll() is None:
            publisher.kill()
    stats = rec.stats()
    rec.close()
    print(f"{out.strip()}; recorder cost {stats['cost_us']}")
    stamps = joint_stamps(bag)
    assert stamps == [k * 100_000 for k in range(n)]
