"""Loading bags into arrays and the metrics of interfaces.md: bag vs in-memory, meaning, fallbacks, errors.

The synthetic run (integrated on the model, written into a bag with the project's BagWriter) is
helpers.bags'.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from helpers.bags import (
    A_DES0,
    PULSE_S,
    SWITCH_NS,
    WALL_NS,
    SyntheticRun,
    assert_metrics_equal,
    joint_state,
    write_synthetic_bag,
)
from helpers.model import JOINTS, Q0_SIM
from rclpy.serialization import serialize_message
from std_msgs.msg import String

import dcreact_ros.analysis.data as data_module
from dcreact_ros.analysis.data import AnalysisError, RunData, load_run
from dcreact_ros.analysis.metrics import METRIC_KEYS, analyze_run, compute_metrics, metrics_document
from dcreact_ros.bag import BagWriter
from dcreact_ros.core.model import RobotModel


def flange_positions(model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    poses = [model.frame_pose(qk) for qk in q]
    return np.array([p for _r, p in poses]), np.array([r for r, _p in poses])


# ---------------------------------------------------------------------------------------- tests


def test_bag_gives_the_arrays_and_metrics_of_the_in_memory_run(
    tmp_path: Path, model: RobotModel, synthetic: SyntheticRun
) -> None:
    # Joints in another order, state 0 re-published twice, a clock topic the analysis ignores.
    shuffled = [JOINTS[i] for i in (3, 0, 6, 1, 5, 2, 4)]
    write_synthetic_bag(tmp_path / "bag", synthetic, joint_order=shuffled, repeat_first_state=2)
    loaded = load_run(tmp_path / "bag")
    memory = synthetic.run_data()
    for name in ("t", "q", "dq", "tau_applied", "command_t", "command", "residual_t", "residual"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(memory, name), err_msg=name)
    np.testing.assert_array_equal(loaded.contact_force, memory.contact_force)
    assert loaded.reactions == memory.reactions and loaded.diagnostics == memory.diagnostics
    assert [(e.time_s, e.joints) for e in loaded.events] == [(e.time_s, e.joints) for e in memory.events]
    assert loaded.controller_states == memory.controller_states
    assert loaded.dropped_states == 2 and not loaded.rejects
    assert loaded.name == "bag" and loaded.path == tmp_path / "bag"
    assert "/clock" not in loaded.topic_counts and loaded.topic_counts["/joint_states"] == synthetic.q.shape[0] + 2
    assert_metrics_equal(compute_metrics(loaded, model), compute_metrics(memory, model))


def test_metrics_mean_what_interfaces_md_says(model: RobotModel, synthetic: SyntheticRun) -> None:
    run = synthetic.run_data()
    metrics = compute_metrics(run, model)
    assert tuple(metrics) == METRIC_KEYS
    json.dumps(metrics, allow_nan=False)  # plain JSON
    reaction = synthetic.reactions[0]
    basis = np.array(reaction["basis_base"])
    assert metrics["strategy"] == "projected_exact" and metrics["a_des0"] == A_DES0
    assert metrics["direction_base"] == reaction["direction_base"]
    assert metrics["trigger_time_s"] == pytest.approx(0.1) and metrics["detection_time_s"] == pytest.approx(0.095)
    # Displacements and rotation: an independent evaluation of the forward kinematics.
    positions, rotations = flange_positions(model, synthetic.q)
    s = int(np.flatnonzero(synthetic.stamps_ns == SWITCH_NS)[0])
    moved = (positions[s:] - positions[s]) @ basis.T
    assert metrics["travel_m"] == pytest.approx(moved[:, 0].max(), rel=1e-12)
    assert metrics["off_axis_max_m"] == pytest.approx(np.abs(moved[:, 1:]).max(axis=0), rel=1e-9, abs=1e-15)
    angles = [np.linalg.norm(__import__("pinocchio").log3(rotations[s].T @ r)) for r in rotations[s:]]
    assert metrics["rotation_max_rad"] == pytest.approx(max(angles), rel=1e-6, abs=1e-12)
    # The exact law: 10 ms at 30 m/s² (longer than the filter window: the peak is kept), then coasting.
    v_end = A_DES0 * PULSE_S
    assert metrics["travel_m"] == pytest.approx(0.5 * A_DES0 * PULSE_S**2 + v_end * (0.349 - 0.11), rel=0.02)
    assert max(metrics["off_axis_max_m"]) < 2e-4 and metrics["rotation_max_rad"] < 5e-3
    assert metrics["peak_accel_mps2"] == pytest.approx(A_DES0, rel=3e-3)
    assert max(metrics["off_axis_peak_accel_mps2"]) < 0.05 * A_DES0
    assert metrics["max_torque_ratio"] == pytest.approx((np.abs(synthetic.command) / model.effort_limit).max())
    assert metrics["max_contact_force_N"] == pytest.approx(13.0)  # |(3, −4, 12)|
    assert metrics["cycles"] == synthetic.q.shape[0]
    assert metrics["late_cycles"] == 2  # lwr_sim's counter on its last /diagnostics status


def test_extras_for_the_paper_comparison(model: RobotModel, synthetic: SyntheticRun) -> None:
    analysis = analyze_run(synthetic.run_data(), model)
    x = analysis.extras
    assert x["reference_time_s"] == pytest.approx(0.1) and x["window_end_s"] == pytest.approx(0.349)
    assert x["max_speed_mps"] == pytest.approx(A_DES0 * PULSE_S, rel=0.01)
    assert x["time_to_rest_s"] is None  # still coasting at the end
    assert x["contact_onset_s"] == pytest.approx(0.090)
    assert x["detection_delay_s"] == pytest.approx(0.005) and x["reaction_delay_s"] == pytest.approx(0.005)
    assert x["max_residual_ratio"] == pytest.approx(12.0 / 9.0)
    assert x["thresholds_source"] == "default" and x["late_cycles_source"] == "diagnostics"
    assert x["basis_source"] == "reaction" and x["axes"] == ["x", "y", "z"] and x["frame"] == "lwr_flange"
    json.dumps(x, allow_nan=False)
    assert set(x).isdisjoint(METRIC_KEYS)  # extras stay out of the metrics


def test_high_frequency_measure_sees_an_oscillation(model: RobotModel) -> None:
    """A 40 Hz ripple of ε on joint 1 appears with the RMS that J and the filter's gain predict."""
    t = np.arange(3000) * 1e-3
    eps, omega = 2e-4, 2 * np.pi * 40.0
    slow = 0.2 * np.sin(2 * np.pi * 0.5 * t)[:, None] * np.array([0, 1, 0, 1, 0, 0, 0])
    slow_dq = 0.2 * np.pi * np.cos(2 * np.pi * 0.5 * t)[:, None] * np.array([0, 1, 0, 1, 0, 0, 0])
    ripple = np.zeros((t.size, 7))
    ripple[:, 0] = eps * np.sin(omega * t)
    ripple_dq = np.zeros((t.size, 7))
    ripple_dq[:, 0] = eps * omega * np.cos(omega * t)
    base = dict(name="r", t=t, tau_applied=np.zeros((t.size, 7)))
    smooth = analyze_run(RunData(q=Q0_SIM + slow, dq=slow_dq, **base), model, direction=[0, 0, 1], frame="lwr_link_0")
    rippled = analyze_run(
        RunData(q=Q0_SIM + slow + ripple, dq=slow_dq + ripple_dq, **base),
        model,
        direction=[0, 0, 1],
        frame="lwr_link_0",
    )
    J = model.jacobian(Q0_SIM)[:3, 0]
    half = omega * 5e-3 / 2
    expected = np.abs(np.array([J[2], J[0], J[1]])) * eps * omega**2 * (np.sin(half) / half) / np.sqrt(2)
    measured = np.array(rippled.extras["hf_accel_rms_mps2"])
    np.testing.assert_allclose(measured, expected, rtol=0.1, atol=0.02 * expected.max())
    assert max(smooth.extras["hf_accel_rms_mps2"]) < 0.01 * expected.max()


def test_late_cycles_without_diagnostics_counts_states_without_a_command(
    tmp_path: Path, model: RobotModel, synthetic: SyntheticRun
) -> None:
    missing = [5, 6, 200, synthetic.q.shape[0] - 1]  # the last one does not count: its command may come later
    keep = np.ones(synthetic.command_ns.size, bool)
    keep[missing] = False
    run = replace(synthetic, command_ns=synthetic.command_ns[keep], command=synthetic.command[keep], diagnostics={})
    write_synthetic_bag(tmp_path / "bag", run)
    loaded = load_run(tmp_path / "bag")
    assert loaded.sim_diagnostics is None
    assert compute_metrics(loaded, model)["late_cycles"] == 3
    assert analyze_run(loaded, model).extras["late_cycles_source"] == "commands"


def test_run_without_reaction_has_null_direction_metrics_unless_a_direction_is_given(
    model: RobotModel, synthetic: SyntheticRun
) -> None:
    run = synthetic.run_data(reactions=[], events=[])
    metrics = compute_metrics(run, model)
    for key in ("strategy", "a_des0", "direction_base", "trigger_time_s", "detection_time_s"):
        assert metrics[key] is None, key
    for key in ("travel_m", "off_axis_max_m", "peak_accel_mps2", "off_axis_peak_accel_mps2"):
        assert metrics[key] is None, key
    positions, _rotations = flange_positions(model, synthetic.q)
    # Rotation from the first sample, over the whole bag.
    assert metrics["rotation_max_rad"] > 0 and metrics["cycles"] == synthetic.q.shape[0]
    # A direction given in the base frame is used from the first sample.
    given = compute_metrics(run, model, direction=[0.0, 0.0, -2.0], frame="lwr_link_0")
    assert given["direction_base"] == pytest.approx([0.0, 0.0, -1.0])
    dz = positions[:, 2] - positions[0, 2]
    assert given["travel_m"] == pytest.approx((-dz).max(), rel=1e-12)
    # basis_axis_names of −z: z first, then x and y.
    assert given["off_axis_max_m"] == pytest.approx(
        [np.abs(positions[:, 0] - positions[0, 0]).max(), np.abs(positions[:, 1] - positions[0, 1]).max()], rel=1e-9
    )
    # x of the flange, resolved at the first sample, is the direction of the synthetic reaction.
    flange = compute_metrics(run, model, direction=[1.0, 0.0, 0.0])
    np.testing.assert_allclose(flange["direction_base"], synthetic.reactions[0]["direction_base"], atol=1e-12)


def test_given_direction_replaces_the_reaction_one_at_the_switch(model: RobotModel, synthetic: SyntheticRun) -> None:
    run = synthetic.run_data()
    opposite = compute_metrics(run, model, direction=[-1.0, 0.0, 0.0], frame="lwr_flange")
    own = compute_metrics(run, model)
    assert opposite["direction_base"] == pytest.approx([-v for v in own["direction_base"]])
    assert opposite["travel_m"] == pytest.approx(0.0, abs=1e-6)  # moving away from −x: nothing gained along it
    assert opposite["trigger_time_s"] == own["trigger_time_s"] and opposite["strategy"] == own["strategy"]


def test_several_reactions_each_get_their_own_window(model: RobotModel, synthetic: SyntheticRun) -> None:
    second = dict(synthetic.reactions[0], time_s=0.2, strategy="stop", basis_base=None, direction_base=None)
    run = synthetic.run_data(reactions=[synthetic.reactions[0], second])
    first = analyze_run(run, model)
    assert first.extras["window_end_s"] == pytest.approx(0.199)
    positions, _ = flange_positions(model, synthetic.q[100:200])
    basis = np.array(synthetic.reactions[0]["basis_base"])
    assert first.metrics["travel_m"] == pytest.approx(((positions - positions[0]) @ basis[0]).max(), rel=1e-12)
    later = compute_metrics(run, model, reaction_index=1)
    assert later["strategy"] == "stop" and later["trigger_time_s"] == 0.2 and later["travel_m"] is None
    with pytest.raises(AnalysisError, match="no index 2"):
        compute_metrics(run, model, reaction_index=2)


def test_loader_skips_malformed_states_and_reports_progress(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, synthetic: SyntheticRun
) -> None:
    write_synthetic_bag(tmp_path / "bag", synthetic, bad_states=[10, 11])
    monkeypatch.setattr(data_module, "PROGRESS_MIN_MESSAGES", 100)
    lines: list[str] = []
    loaded = load_run(tmp_path / "bag", progress=lines.append)
    assert loaded.t.size == synthetic.q.shape[0] - 2 and loaded.rejects == {"/joint_states: position not finite": 2}
    assert [int(line.split("(")[1].split(" %")[0]) for line in lines] == list(range(10, 101, 10))
    assert all(line.startswith("bag: read ") for line in lines)
    quiet: list[str] = []
    monkeypatch.setattr(data_module, "PROGRESS_MIN_MESSAGES", 10**9)
    load_run(tmp_path / "bag", progress=quiet.append)
    assert quiet == []  # a short bag reads without progress lines


def test_thresholds_given_reported_or_default(tmp_path: Path, synthetic: SyntheticRun) -> None:
    run = replace(synthetic, diagnostics={"collision_monitor": {"thresholds": "[5.0, 5.0, 2.0, 2.0, 1.0, 1.0, 1.0]"}})
    write_synthetic_bag(tmp_path / "bag", run)
    reported = load_run(tmp_path / "bag")
    assert reported.thresholds_source == "diagnostics" and reported.thresholds.tolist() == [5, 5, 2, 2, 1, 1, 1]
    given = load_run(tmp_path / "bag", thresholds=[1.0] * 7)
    assert given.thresholds_source == "given" and given.thresholds.tolist() == [1.0] * 7
    write_synthetic_bag(tmp_path / "plain", synthetic)
    default = load_run(tmp_path / "plain")
    assert default.thresholds_source == "default" and default.thresholds.tolist() == [9, 9, 4, 4, 1.5, 1.5, 1.5]
    for bad in ([1.0] * 6, [1.0] * 6 + [math.nan], [1.0] * 6 + [0.0], "1,2,x"):
        with pytest.raises(AnalysisError, match="thresholds"):
            load_run(tmp_path / "plain", thresholds=bad)  # type: ignore[arg-type]


def test_a_change_is_dated_by_the_command_of_its_cycle_whatever_the_recorders_order(tmp_path: Path) -> None:
    """The controller publishes a change during a state's cycle, before that cycle's command. Beside a CPU hog the
    recorder once logged the change before the state itself (from another process): dated by the last state
    before it, POST_REACTION moved one step earlier. Dated by the command after it, both orders give the state of
    the cycle; a change that no command follows (FAULT) keeps the last state's stamp, one before any state None."""
    ms = 1_000_000
    quiet = ["HOLD", ("s", 1), ("c", 1), ("s", 2), "POST_REACTION", ("c", 2), ("s", 3), ("c", 3), "FAULT"]
    loaded = ["HOLD", ("s", 1), ("c", 1), "POST_REACTION", ("s", 2), ("c", 2), ("s", 3), ("c", 3), "FAULT"]
    dated = []
    for name, order in (("quiet", quiet), ("loaded", loaded)):
        with BagWriter(tmp_path / name) as writer:
            ids = {
                topic: writer.add_topic(topic, kind)
                for topic, kind in (
                    ("/joint_states", "sensor_msgs/msg/JointState"),
                    ("/torque_command", "sensor_msgs/msg/JointState"),
                    ("/controller/state", "std_msgs/msg/String"),
                )
            }
            for log, item in enumerate(order):
                if isinstance(item, str):
                    writer.write(ids["/controller/state"], serialize_message(String(data=item)), WALL_NS + log)
                else:
                    topic = "/joint_states" if item[0] == "s" else "/torque_command"
                    writer.write(ids[topic], serialize_message(joint_state(item[1] * ms, item[1])), WALL_NS + log)
        dated.append([(c.state, c.time_s) for c in load_run(tmp_path / name).controller_states])
    assert dated[0] == dated[1] == [("HOLD", None), ("POST_REACTION", 0.002), ("FAULT", 0.003)]


def test_loader_errors_are_clear(tmp_path: Path, synthetic: SyntheticRun) -> None:
    with pytest.raises(AnalysisError, match="does not exist"):
        load_run(tmp_path / "missing")
    (tmp_path / "file").write_text("x")
    with pytest.raises(AnalysisError, match="not a directory"):
        load_run(tmp_path / "file")
    (tmp_path / "empty").mkdir()
    with pytest.raises(AnalysisError, match="not a rosbag2 bag"):
        load_run(tmp_path / "empty")
    with BagWriter(tmp_path / "nostates") as writer:
        topic = writer.add_topic("/controller/state", "std_msgs/msg/String")
        writer.write(topic, serialize_message(String(data="HOLD")), WALL_NS)
    with pytest.raises(AnalysisError, match="no /joint_states topic"):
        load_run(tmp_path / "nostates")
    write_synthetic_bag(
        tmp_path / "allbad", replace(synthetic, stamps_ns=synthetic.stamps_ns[:3]), bad_states=[0, 1, 2]
    )
    with pytest.raises(AnalysisError, match=r"no valid /joint_states sample.*position not finite"):
        load_run(tmp_path / "allbad")
    with BagWriter(tmp_path / "wrongtype") as writer:
        topic = writer.add_topic("/joint_states", "std_msgs/msg/String")
        writer.write(topic, serialize_message(String(data="q")), WALL_NS)
    with pytest.raises(AnalysisError, match="/joint_states has type std_msgs/msg/String"):
        load_run(tmp_path / "wrongtype")
    open_writer = write_synthetic_bag(tmp_path / "unfinished", synthetic, close=False)
    open_writer.flush()
    try:
        with pytest.raises(AnalysisError, match="recover"):
            load_run(tmp_path / "unfinished")
    finally:
        open_writer.close()
    with pytest.raises(AnalysisError, match="shape"):
        RunData(name="x", t=np.arange(3) * 1e-3, q=np.zeros((3, 6)), dq=np.zeros((3, 7)), tau_applied=np.zeros((3, 7)))
    with pytest.raises(AnalysisError, match="strictly increasing"):
        RunData(name="x", t=np.zeros(3), q=np.zeros((3, 7)), dq=np.zeros((3, 7)), tau_applied=np.zeros((3, 7)))


def test_bad_direction_or_frame_is_an_analysis_error(model: RobotModel, synthetic: SyntheticRun) -> None:
    run = synthetic.run_data()
    with pytest.raises(AnalysisError, match="zero"):
        compute_metrics(run, model, direction=[0.0, 0.0, 0.0])
    with pytest.raises(AnalysisError, match="shape"):
        compute_metrics(run, model, direction=[1.0, 0.0])
    with pytest.raises(AnalysisError, match="tool0"):
        compute_metrics(run, model, direction=[1.0, 0.0, 0.0], frame="tool0")


def test_metrics_document_is_the_interface_layout(model: RobotModel, synthetic: SyntheticRun) -> None:
    analyses = [analyze_run(synthetic.run_data(name=f"run{i}"), model) for i in range(2)]
    document = metrics_document("sim_sec4", analyses)
    assert list(document) == ["scenario", "runs"] and document["scenario"] == "sim_sec4"
    assert [list(r) for r in document["runs"]] == [list(METRIC_KEYS)] * 2
    parsed = json.loads(json.dumps(document))
    assert parsed["runs"][0]["off_axis_max_m"] == analyses[0].metrics["off_axis_max_m"]
