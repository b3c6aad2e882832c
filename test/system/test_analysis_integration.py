"""A real recording of the paper's scenario (10 s of simulated time) through bag_recorder, then ``dcreact analyze``.

The suite runs in-process (lockstep at 1 kHz) with the recorder and a probe; lwr_sim waits for
its four readers of /joint_states (observer, controller, probe, recorder), so nothing moves
before everyone listens. Checks that the bag is complete and readable by two independent
readers, and that the analysis of the bag equals the analysis of what the probe received.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from helpers.bags import TYPESTORE, assert_metrics_equal
from helpers.ros import RECORD_QOS, RosHarness
from helpers.suite import sec4_projected_exact, start_inprocess
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dcreact_ros.analysis.data import ANALYSIS_TOPICS, CollisionEvent, RunData, stamps_to_seconds
from dcreact_ros.analysis.metrics import compute_metrics
from dcreact_ros.bag.metadata import read_metadata
from dcreact_ros.cli.main import main
from dcreact_ros.core.model import RobotModel
from dcreact_ros.nodes.bag_recorder import BagRecorder
from dcreact_ros.ros.io import CONTROL_QOS, LATCHED_LOG_QOS, stamp_to_ns

SIM_TIME_S = 10.0
SUITE = ("momentum_observer", "collision_monitor", "reaction_controller", "lwr_sim")  # the simulator last
# Its readers of /joint_states: observer, controller, probe and recorder.
PARAMS = sec4_projected_exact(4)


@dataclass
class LeanProbe:
    """What the analysis needs, received over DDS like the recorder (kept lean: the run is long)."""

    node: Node
    states: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    commands: dict[int, np.ndarray] = field(default_factory=dict)
    active: list[dict[str, Any]] = field(default_factory=list)
    events: list[CollisionEvent] = field(default_factory=list)
    diagnostics: dict[str, dict[str, str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.node
        n.create_subscription(JointState, "/joint_states", self._on_state, RECORD_QOS)
        n.create_subscription(JointState, "/torque_command", self._on_command, RECORD_QOS)
        n.create_subscription(
            String, "/reaction/active", lambda m: self.active.append(json.loads(m.data)), LATCHED_LOG_QOS
        )
        n.create_subscription(JointState, "/collision/event", self._on_event, RECORD_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, CONTROL_QOS)

    def _on_state(self, m: JointState) -> None:
        self.states.append(
            (stamp_to_ns(m.header.stamp), np.array(m.position), np.array(m.velocity), np.array(m.effort))
        )

    def _on_command(self, m: JointState) -> None:
        self.commands[stamp_to_ns(m.header.stamp)] = np.array(m.effort)

    def _on_event(self, m: JointState) -> None:
        self.events.append(CollisionEvent(stamp_to_ns(m.header.stamp) * 1e-9, tuple(m.name), np.array(m.effort)))

    def _on_diagnostics(self, m: DiagnosticArray) -> None:
        for status in m.status:
            self.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}

    @property
    def sim_time(self) -> float:
        return self.states[-1][0] * 1e-9 if self.states else 0.0

    def run_data(self) -> RunData:
        """The probe's arrays as a RunData, one sample per stamp like the loader (the first of repeats)."""
        seen: set[int] = set()
        unique = [s for s in self.states if not (s[0] in seen or seen.add(s[0]))]  # type: ignore[func-returns-value]
        stamps = sorted(self.commands)
        return RunData(
            name="probe",
            t=stamps_to_seconds([s[0] for s in unique]),
            q=np.array([s[1] for s in unique]),
            dq=np.array([s[2] for s in unique]),
            tau_applied=np.array([s[3] for s in unique]),
            command_t=stamps_to_seconds(stamps),
            command=np.array([self.commands[k] for k in stamps]),
            events=list(self.events),
            reactions=list(self.active),
            diagnostics=dict(self.diagnostics),
        )


def test_recorded_paper_run_is_complete_readable_and_analyses(
    ros: RosHarness, model: RobotModel, tmp_path: Path
) -> None:
    """10 s of the paper's run: every state in the bag, readable by rosbags and mcap, analysed like the probe's.

    Lockstep is deterministic: no late cycle, one state per step, whatever the load. The one wall-clock
    bound, the analysis of the 10 s bag in under 30 s, is ~10 × what it takes on the project's machine, so a
    machine at half speed meets it; an analysis that went quadratic in the samples would not.
    """
    bag = tmp_path / "paper_bag"
    recorder = BagRecorder(
        context=ros.context,
        parameter_overrides=[Parameter("output", value=str(bag)), Parameter("topics", value=list(ANALYSIS_TOPICS))],
    )
    ros.add(recorder)
    probe = LeanProbe(ros.node("probe"))
    nodes = start_inprocess(ros, PARAMS, SUITE)
    sim = nodes["lwr_sim"]
    started = time.monotonic()
    ros.spin_until(lambda: probe.sim_time >= SIM_TIME_S, 240.0, f"{SIM_TIME_S} s of simulated time")
    wall = time.monotonic() - started
    # Stop the simulator (no more steps), let the last command and diagnostics arrive, then finish the bag.
    ros.executor.remove_node(sim)
    sim.publish_diagnostics()
    ros.spin_for(0.2)  # well within the controller's 0.5 s state timeout (it faults once states stop)
    summary = recorder.close()
    assert summary is not None
    steps = sim.stepper.steps
    print(f"{steps} steps in {wall:.1f} s of wall time ({steps / wall:.0f} steps/s)")

    # Every state lwr_sim published is in the bag: the probe's, the simulator's own count, 1 ms apart.
    probe_stamps = [s[0] for s in probe.states]
    bag_states = [
        (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m)
        for m in _rosbags_messages(bag, "/joint_states")
    ]
    assert [ns for ns, _m in bag_states] == probe_stamps
    unique = sorted(set(probe_stamps))
    assert unique == [k * 1_000_000 for k in range(steps + 1)]  # state 0, then one per step, no gap
    repeats = len(probe_stamps) - len(unique)
    assert probe_stamps[repeats:] == unique and set(probe_stamps[:repeats]) <= {0}  # only start-up re-publications
    for (_ns, decoded), (_stamp, q, dq, tau) in zip(bag_states, probe.states, strict=True):
        np.testing.assert_array_equal(decoded.position, q)
        np.testing.assert_array_equal(decoded.velocity, dq)
        np.testing.assert_array_equal(decoded.effort, tau)

    # Independently, with mcap + mcap_ros2, and the counts of metadata.yaml against those of the file.
    counts = _mcap_counts_and_check(bag, probe)
    listed = {t["topic_metadata"]["name"]: t["message_count"] for t in read_metadata(bag)["topics_with_message_count"]}
    assert set(counts) <= set(listed) and listed == summary.counts()
    assert listed == {topic: counts.get(topic, 0) for topic in listed}  # silent topics are listed with 0
    assert counts["/joint_states"] == len(probe.states)
    assert counts["/torque_command"] >= steps  # one command per step (and answers to the start-up repeats)

    # The analysis of the bag.
    out = tmp_path / "analysis"
    started = time.perf_counter()
    assert main(["analyze", str(bag), "--out", str(out)]) == 0
    analysis_s = time.perf_counter() - started
    print(f"dcreact analyze of a {SIM_TIME_S:g} s bag ({counts['/joint_states']} states): {analysis_s:.1f} s")
    metrics = json.loads((out / "metrics.json").read_text())["runs"][0]
    print(f"metrics: {metrics}")
    assert metrics["strategy"] == "projected_exact" and metrics["trigger_time_s"] == 0.1
    assert metrics["travel_m"] >= 0.15
    assert max(metrics["off_axis_max_m"]) < 1e-3
    assert metrics["peak_accel_mps2"] > 25.0 and metrics["cycles"] == steps + 1
    assert metrics["late_cycles"] == sim.stepper.late == 0
    assert metrics["max_contact_force_N"] is None  # nothing was touched
    assert analysis_s < 30.0
    # ... equals the analysis of the probe's in-memory arrays.
    assert_metrics_equal(metrics, compute_metrics(probe.run_data(), model))
    extras = json.loads((out / "extras.json").read_text())["runs"][0]
    assert extras["dropped_states"] == repeats and extras["states_without_command"] == 0


def _rosbags_messages(bag: Path, topic: str) -> list[Any]:
    """Messages of one topic read with rosbags (its own reader, strict deserialisation)."""
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [TYPESTORE.deserialize_cdr(raw, c.msgtype) for c, _t, raw in reader.messages(connections=connections)]


def _mcap_counts_and_check(bag: Path, probe: LeanProbe) -> dict[str, int]:
    """Per-topic counts of the MCAP file(s), decoding every message with mcap_ros2; the states match the probe's."""
    counts: dict[str, int] = {}
    positions = []
    for name in read_metadata(bag)["relative_file_paths"]:
        with open(bag / name, "rb") as handle:
            reader = make_reader(handle, decoder_factories=[DecoderFactory()])
            for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                if channel.topic == "/joint_states":
                    stamp = decoded.header.stamp.sec * 1_000_000_000 + decoded.header.stamp.nanosec
                    assert message.publish_time == stamp
                    positions.append(np.array(decoded.position))
    np.testing.assert_array_equal(np.array(positions), np.array([s[1] for s in probe.states]))
    return counts
