"""Lockstep is deterministic whatever the machine's load (issue 15).

The same ``dcreact run`` twice, once alone and once beside a CPU-bound process at normal priority
taking a core of the two: the metrics must be equal in every key but the wall-clock ones, and the
bags' ``/joint_states`` and ``/torque_command`` identical in content and stamps once consecutive
exact repeats are collapsed (lwr_sim re-publishes a state while it waits for its readers and while
paused, and the controller answers each copy: how many copies there are depends on wall time, what
they hold does not). Before issue 15 a loaded run stepped without a command on a 0.1 s wall-clock
timeout and held one command more (1504 against 1503): this comparison fails on that.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.ros import BIN

from dcreact_ros.analysis.data import load_run
from dcreact_ros.bag.reader import iter_messages
from dcreact_ros.joint_state import header_stamp_ns

#: Keys of a run's metrics that measure wall time or the run's own set-up and end, not the simulation, or that name
#: its processes (which the layout decides). (The exit codes are checked on their own, by _assert_clean_exits.)
WALL_KEYS = {
    "wall_time_s",
    "phases_s",
    "cpu_s",
    "niceness",
    "exit_codes",
    "rtf",
    "domain_id",
    "bag",
    "triggers_sent",
    "dropped_states",
    "reused",
}
#: Diagnostics that count wall-time things (re-published states and their answers, rates, latencies), and the
#: publisher GIDs each node follows (``commander``, ``state_source``): they name the run's processes, new every run.
WALL_DIAGNOSTICS = (
    "commands",
    "realtime_factor",
    "latency",
    "rejected",
    "self_stalls",
    "late_checks",
    "refused",
    "commander",
    "state_source",
    "residual_delay",
)
STREAMS = ("/joint_states", "/torque_command")
#: exp2's runs are cut to this [s]: the arm reaches the box and the monitor starts the reaction at about 0.525 s.
EXP2_DURATION = "0.8"
#: The node processes of each layout (``dcreact run --layout``).
PROCESSES = {
    "separate": {"lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller", "bag_recorder"},
    "composed": {"lwr_sim", "reaction_stack", "bag_recorder"},
}


def _run(
    out: Path,
    strategies: tuple[str, ...] = ("projected_exact",),
    *options: str,
    scenario: str = "sim_sec4",
    duration: str = "0.4",
) -> dict:
    result = subprocess.run(
        [
            str(BIN / "dcreact"),
            "run",
            scenario,
            "--strategy",
            *strategies,
            "--duration",
            duration,
            "--out",
            str(out),
            *options,
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    metrics = json.loads((out / "metrics.json").read_text())
    for run in metrics["runs"]:
        _assert_clean_exits(out / run["extra"]["label"] / "logs", run["extra"]["exit_codes"])
    return metrics


def _assert_clean_exits(logs: Path, codes: dict[str, int]) -> None:
    """Every node process of a run ended by itself: code 0, or 1 from run_node's bound on a teardown that Fast DDS
    deadlocked (its stacks in the log, after the node's work). Killed or crashed processes fail the test."""
    assert set(codes) in PROCESSES.values()
    for name, code in codes.items():
        log = (logs / f"{name}.log").read_text()
        assert code == 0 or (code == 1 and "Timeout (0:00:" in log), (name, code, log[-2000:])


def _streams(bag: Path) -> dict[str, list[bytes]]:
    """Each stream's messages (CDR bytes, stamps included) in order, consecutive exact repeats collapsed."""
    out: dict[str, list[bytes]] = {topic: [] for topic in STREAMS}
    for message in iter_messages(bag, list(STREAMS)):
        stream = out[message.topic]
        if not stream or stream[-1] != message.data:
            stream.append(bytes(message.data))
    return out


def _residuals(bag: Path) -> list[bytes]:
    out: list[bytes] = []
    for message in iter_messages(bag, ["/observer/external_torque"]):
        if not out or out[-1] != message.data:
            out.append(bytes(message.data))
    return out


def _without_wall(metrics: dict) -> dict:
    runs = []
    for run in metrics["runs"]:
        extra = {k: v for k, v in run["extra"].items() if k not in WALL_KEYS}
        extra["diagnostics"] = {
            node: {k: v for k, v in values.items() if not k.startswith(WALL_DIAGNOSTICS)}
            for node, values in extra["diagnostics"].items()
        }
        runs.append({**run, "extra": extra})
    return {**metrics, "runs": runs}


def test_a_run_beside_a_cpu_hog_equals_the_run_alone(tmp_path: Path) -> None:
    quiet = _run(tmp_path / "quiet")
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        loaded = _run(tmp_path / "loaded")
    finally:
        hog.kill()
        hog.wait()
    assert _without_wall(loaded) == _without_wall(quiet)
    a = _streams(tmp_path / "quiet" / "projected_exact" / "bag")
    b = _streams(tmp_path / "loaded" / "projected_exact" / "bag")
    for topic in STREAMS:
        assert len(a[topic]) == len(b[topic]), topic
        assert a[topic] == b[topic], topic
    # The observer's residuals too: it reads every state, however far the load holds it back.
    residuals = [_residuals(tmp_path / name / "projected_exact" / "bag") for name in ("quiet", "loaded")]
    assert residuals[0] == residuals[1]
    assert len(a["/joint_states"]) == 401  # state 0 and 400 steps: 0.4 s at 1 kHz
    assert len(a["/torque_command"]) == 401
    (run,) = quiet["runs"]
    assert run["late_cycles"] == 0 and "FAULT" not in run["extra"]["controller_states"]
    assert pytest.approx(run["trigger_time_s"]) == 0.1


def test_exp1_s_manual_trigger_beside_a_cpu_hog_equals_the_run_alone(tmp_path: Path) -> None:
    """exp1's trigger on /reaction/trigger: lwr_sim holds at the state before 0.1 s until the controller has taken
    the trigger, so the reaction starts at the state of 0.1 s, alone and beside a CPU hog, bag for bag. (Sent when
    the runner saw 0.1 s go by, it landed between 0.104 and 0.134 s, by however far lockstep had run on.)"""
    quiet = _run(tmp_path / "quiet", ("projected",), scenario="exp1", duration="0.3")
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        loaded = _run(tmp_path / "loaded", ("projected",), scenario="exp1", duration="0.3")
    finally:
        hog.kill()
        hog.wait()
    # A trigger sent again (no status had shown the first taken within PAUSED_TRIGGER_RETRY_S) is one the
    # controller ignores, or one DDS has not delivered yet: how many there are is wall time's.
    ignored = []
    for run in (*quiet["runs"], *loaded["runs"]):
        controller = run["extra"]["diagnostics"]["reaction_controller"]
        ignored.append((int(controller.pop("ignored_triggers")), run["extra"]["triggers_sent"]))
    assert all(0 <= count < sent for count, sent in ignored), ignored
    assert _without_wall(loaded) == _without_wall(quiet)
    a, b = (_streams(tmp_path / name / "projected" / "bag") for name in ("quiet", "loaded"))
    for topic in STREAMS:
        assert a[topic] == b[topic], topic
    assert _stamps(a["/joint_states"]) == [k * 1_000_000 for k in range(301)]  # held at 0.099 s, no step lost
    for run in (*quiet["runs"], *loaded["runs"]):
        assert run["trigger_time_s"] == pytest.approx(0.1, abs=1e-9)
        assert run["late_cycles"] == 0 and run["travel_m"] > 0.05


def _stamps(stream: list[bytes]) -> list[int]:
    return [header_stamp_ns(data) for data in stream]


def test_runs_in_one_reused_suite_equal_runs_in_processes_of_their_own(tmp_path: Path) -> None:
    """``dcreact run`` builds every run's nodes afresh in one set of processes: same results, separate bags."""
    strategies = ("projected_exact", "unprojected")
    reused = _run(tmp_path / "reused", strategies)
    fresh = _run(tmp_path / "fresh", strategies, "--new-processes")
    assert [run["extra"]["reused"] for run in reused["runs"]] == [False, True]
    assert [run["extra"]["reused"] for run in fresh["runs"]] == [False, False]
    assert _without_wall(reused) == _without_wall(fresh)
    for strategy in strategies:
        a = _streams(tmp_path / "reused" / strategy / "bag")
        b = _streams(tmp_path / "fresh" / strategy / "bag")
        for topic in STREAMS:
            assert a[topic] == b[topic], (strategy, topic)
            # Each bag holds its own run alone: from t = 0 to its end, never back to an earlier run's time or on
            # to a later one's start.
            stamps = _stamps(a[topic])
            assert stamps == sorted(set(stamps)), (strategy, topic)
            assert stamps[0] == 0 and len(stamps) == 401, (strategy, topic)
    # The second run's parameters took effect (its own strategy), and its nodes logged into its own folder.
    assert [run["strategy"] for run in reused["runs"]] == list(strategies)
    for name in ("lwr_sim", "reaction_controller", "bag_recorder"):
        log = (tmp_path / "reused" / "unprojected" / "logs" / f"{name}.log").read_text()
        assert str(tmp_path / "reused" / "projected_exact") not in log, name
    assert (
        "strategy unprojected" in (tmp_path / "reused" / "unprojected" / "logs" / "reaction_controller.log").read_text()
    )


def _same_record(a: Path, b: Path) -> None:
    """Two runs' bags hold the same states, commands and residuals (CDR bytes, stamps included)."""
    streams = _streams(a), _streams(b)
    for topic in STREAMS:
        assert streams[0][topic] == streams[1][topic], topic
    assert _residuals(a) == _residuals(b)


def test_the_composed_layout_gives_the_results_of_separate_processes(tmp_path: Path) -> None:
    """``--layout composed``: the observer, the monitor and the controller in one process (``reaction_stack``),
    the state and the residual handed over inside it. With a scheduled trigger nothing of the run changes."""
    separate = _run(tmp_path / "separate")
    composed = _run(tmp_path / "composed", ("projected_exact",), "--layout", "composed")
    assert set(composed["runs"][0]["extra"]["exit_codes"]) == PROCESSES["composed"]
    assert set(separate["runs"][0]["extra"]["exit_codes"]) == PROCESSES["separate"]
    assert _without_wall(composed) == _without_wall(separate)
    _same_record(tmp_path / "separate" / "projected_exact" / "bag", tmp_path / "composed" / "projected_exact" / "bag")
    assert len(_streams(tmp_path / "composed" / "projected_exact" / "bag")["/torque_command"]) == 401


def test_a_detection_and_the_reflex_in_the_composed_layout_beside_a_cpu_hog_equal_the_run_alone(
    tmp_path: Path,
) -> None:
    """Separate processes leave two things of lockstep to DDS's timing (README): when the monitor's verdict
    reaches the controller, and which residual ``reflex`` (eq. 10) uses. The composed layout hands both over in
    the process, so exp2's reflex, started by the monitor as the arm meets the box, is the same run beside a CPU
    hog as alone. (With separate processes the commands of two such runs differed by up to 49 Nm, measured.)"""
    quiet = _run(tmp_path / "quiet", ("reflex",), "--layout", "composed", scenario="exp2", duration=EXP2_DURATION)
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        loaded = _run(tmp_path / "loaded", ("reflex",), "--layout", "composed", scenario="exp2", duration=EXP2_DURATION)
    finally:
        hog.kill()
        hog.wait()
    for metrics in (quiet, loaded):
        # The runner sees /controller/state from its reader's match on (latched: the last value then). HOLD, which
        # the controller leaves for IMPEDANCE at its first state, milliseconds after activating, may be gone by
        # then: a race of the runner's own, before t = 0 (seen in one of three runs).
        extra = metrics["runs"][0]["extra"]
        extra["controller_states"] = extra["controller_states"][extra["controller_states"].index("IMPEDANCE") :]
    (run,) = quiet["runs"]
    assert run["extra"]["controller_states"][:2] == ["IMPEDANCE", "REACTION"], run["extra"]["controller_states"]
    # The reaction starts at the state after the detection's (in separate processes: that one or a later one).
    assert 0.4 < run["detection_time_s"] < float(EXP2_DURATION)
    assert run["trigger_time_s"] == pytest.approx(run["detection_time_s"] + 0.001, abs=1e-6)
    assert _without_wall(loaded) == _without_wall(quiet)
    _same_record(tmp_path / "quiet" / "reflex" / "bag", tmp_path / "loaded" / "reflex" / "bag")
    for name in ("quiet", "loaded"):
        # Each change of the controller is dated by the state it was made at, however the recorder received it.
        changes = {c.state: c.time_s for c in load_run(tmp_path / name / "reflex" / "bag").controller_states}
        assert changes["REACTION"] == pytest.approx(run["trigger_time_s"], abs=1e-9), (name, changes)
