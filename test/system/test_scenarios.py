"""`dcreact run`: the paper's scenarios through the whole suite, shortened, with their metrics checked.

Each test runs some of a scenario's runs (every node a subprocess from its installed executable,
each run in a ROS domain of its own), then reads the metrics.json the runner wrote. The full
runs (all variants, full durations) are `make demo` and the reports of the README.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers.ros import BIN

from dcreact_ros.robot_models import renamed_urdf_text
from dcreact_ros.scenarios.report import run_and_report
from dcreact_ros.scenarios.runner import RunError, RunOptions, plan_runs


def _run(name: str, out: Path, labels: list[str] | None = None, **options: object) -> dict[str, dict]:
    planned = plan_runs(name, out, RunOptions(**options))
    if labels is not None:
        planned = [run for run in planned if run.label in labels]
        assert [run.label for run in planned] == labels
    run_and_report(planned, out, progress=lambda line: None)
    document = json.loads((out / "metrics.json").read_text())
    assert document["scenario"] == name
    assert (out / "report.md").is_file()
    for figure in ("acceleration.png", "position.png"):
        assert (out / figure).stat().st_size > 10_000
    for run in planned:
        assert (run.bag_dir / "metadata.yaml").is_file()
    for row in document["runs"]:
        # Not even at the end, when lwr_sim has paused and repeats its last state (a residual not taken
        # on a repeated state once faulted every run 0.5 s after its pause).
        assert "FAULT" not in row["extra"]["controller_states"], row["extra"]["label"]
    return {row["extra"]["label"]: row for row in document["runs"]}


def test_sim_sec4_shortened(tmp_path: Path) -> None:
    """Both readings of the direction (x of the flange; the base's x at the flange), each with the three laws.

    Per reading: the scheduled switch at 0.1 s, no detection, no late cycle, at least 0.15 m of travel in 0.9 s;
    unprojected's a_des0 calibrated to projected's initial acceleration (peaks within 2 %); projected_exact
    under 1 mm off-axis, unprojected more than 10 × that. The study runs without speed limits (the report gives
    every run's peak joint speed instead): no speed stop, no speed guard.
    """
    runs = _run("sim_sec4", tmp_path, duration_s=1.0)
    assert len(runs) == 6
    for reading in ("flange", "base"):
        projected, unprojected, exact = (
            runs[f"{reading}_{s}"] for s in ("projected", "unprojected", "projected_exact")
        )
        for row in (projected, unprojected, exact):
            assert row["trigger_time_s"] == pytest.approx(0.1, abs=1e-9)
            assert row["detection_time_s"] is None
            assert row["travel_m"] >= 0.15
            assert row["late_cycles"] == 0
            assert row["max_contact_force_N"] is None
            assert row["extra"]["safety_stop_s"] is None and row["extra"]["speed_guard_stop_s"] is None
            assert row["extra"]["peak_joint_speed_ratio"] > 0
            assert row["extra"]["frame"] == ("lwr_flange" if reading == "flange" else "lwr_link_0")
        assert projected["a_des0"] == 30.0
        assert unprojected["peak_accel_mps2"] == pytest.approx(projected["peak_accel_mps2"], rel=0.02)
        assert max(exact["off_axis_max_m"]) < 1e-3
        assert max(unprojected["off_axis_max_m"]) > 10 * max(exact["off_axis_max_m"])
    report = (tmp_path / "report.md").read_text()
    assert "without the controller's speed guard and lwr_sim's joint-speed stop" in report
    # Every number says which reading, profile and model it belongs to.
    assert (
        "- `flange_projected`: direction [1.0, 0.0, 0.0] in `lwr_flange` axes, profile `retreat`, model `gaz`" in report
    )
    assert (
        "- `base_unprojected`: direction [1.0, 0.0, 0.0] in `lwr_link_0` axes, profile `retreat`, model `gaz`" in report
    )


def test_exp1_shortened(tmp_path: Path) -> None:
    runs = _run("exp1", tmp_path, ["projected", "unprojected"], duration_s=1.2)
    projected, unprojected = runs["projected"], runs["unprojected"]
    assert projected["a_des0"] == 30.0 and unprojected["a_des0"] == 25.8
    for row in runs.values():
        # The manual trigger on /reaction/trigger, lwr_sim held at 0.099 s until the controller took it.
        assert row["trigger_time_s"] == pytest.approx(0.1, abs=1e-9)
        assert row["travel_m"] >= 0.15
        assert row["direction_base"] == pytest.approx([0.0, 0.0, 1.0])
    # On the ideal model the projection couples less into x and y (Exp. 1's claim).
    assert all(p < u for p, u in zip(projected["off_axis_max_m"], unprojected["off_axis_max_m"], strict=True))


def test_exp1_with_friction_compensation_against_a_friction_error(tmp_path: Path) -> None:
    """The hardware-like exp1 run of projected_exact with the controller's friction compensation (0.04 of the
    Jubien values) on an arm whose friction is 0.05 ± 20 % per joint (seed 7), through the executables and
    their parameter files. Pass: the run is named for its compensation, reacts along +z for at least 0.15 m
    without FAULT, and stays under 1 mm off-axis (0.3 mm in the full run), like without compensation."""
    runs = _run(
        "exp1",
        tmp_path,
        ["projected_exact_imperfect_friction"],
        duration_s=1.2,
        friction_compensation=0.04,
        friction_error=0.2,
        seed=7,
    )
    row = runs["projected_exact_imperfect_friction"]
    params = yaml.safe_load((tmp_path / "projected_exact_imperfect_friction" / "params.yaml").read_text())
    controller = params["reaction_controller"]["ros__parameters"]
    assert controller["friction_compensation"] is True and controller["friction_compensation_scale"] == 0.04
    assert params["lwr_sim"]["ros__parameters"]["friction_error"] == 0.2
    assert row["travel_m"] >= 0.15 and row["direction_base"] == pytest.approx([0.0, 0.0, 1.0])
    assert max(row["off_axis_max_m"]) < 1e-3


def test_exp2_shortened(tmp_path: Path) -> None:
    runs = _run("exp2", tmp_path, ["reflex_k4", "projected"], duration_s=1.6)
    for row in runs.values():
        assert row["detection_time_s"] is not None  # the observer and the monitor saw the box
        assert row["max_contact_force_N"] is not None
        assert row["extra"]["detection_delay_s"] is not None and row["extra"]["detection_delay_s"] < 0.2
    projected = runs["projected"]
    assert projected["strategy"] == "projected" and projected["a_des0"] == 5.0
    assert projected["direction_base"] == pytest.approx([0.0, 0.0, 1.0])
    assert projected["travel_m"] > 0.1  # away from the box, upwards
    assert projected["max_contact_force_N"] < 140.0  # ISO/TS 15066 quasi-static limit for hand/chest
    assert runs["reflex_k4"]["strategy"] == "reflex"
    # The reflex has no direction of its own; it is measured along the scenario's (+z, away from the box)
    # and moves away too, before it has to be stopped.
    assert runs["reflex_k4"]["direction_base"] == pytest.approx([0.0, 0.0, 1.0])
    assert runs["reflex_k4"]["travel_m"] > 0.002 and runs["reflex_k4"]["extra"]["max_speed_mps"] > 0.05
    # On our light-wristed link-side model the reflex (eq. 10, K = 4) is unstable: the controller's speed
    # guard ends it, or lwr_sim's joint-speed monitoring stops the arm (the paper's operator pressed the
    # emergency stop); projected trips neither.
    reflex = runs["reflex_k4"]["extra"]
    stops = [float(t) for t in (reflex["speed_guard_stop_s"], reflex["safety_stop_s"]) if t is not None]
    assert stops, reflex
    assert min(stops) > runs["reflex_k4"]["trigger_time_s"]
    assert runs["projected"]["extra"]["safety_stop_s"] is None
    assert runs["projected"]["extra"]["speed_guard_stop_s"] is None
    report = (tmp_path / "report.md").read_text()
    assert "`reflex_k4`: detection" in report and "unstable: the speed guard ended it" in report
    assert "`projected`: detection" in report and "stable: at rest" in report


def test_exp3_shortened(tmp_path: Path) -> None:
    runs = _run("exp3", tmp_path, ["projected", "projected_exact_imperfect"], duration_s=1.6)
    for row in runs.values():
        assert row["detection_time_s"] is not None
        assert row["trigger_time_s"] >= row["detection_time_s"]
        assert row["travel_m"] > 0.1
    # Moving at the switch, with model error, friction and noise: our extension stops the off-axis drift too.
    assert max(runs["projected_exact_imperfect"]["off_axis_max_m"]) < 1e-3


def test_hold_has_no_false_detection(tmp_path: Path) -> None:
    runs = _run("hold", tmp_path, duration_s=2.0)
    row = runs["hold"]
    assert row["detection_time_s"] is None  # 2 s of noisy hold (hardware-like noise on): no alarm
    assert row["trigger_time_s"] is None
    assert row["extra"]["max_residual_ratio"] < 1.0
    assert row["cycles"] >= 2000


def test_sim_sec4_on_a_renamed_arm_with_a_tool(tmp_path: Path) -> None:
    """The sim_sec4 reaction (x of the end effector) on a copy of the LWR whose joints, links and flange are renamed
    (arm_*) and which carries a 0.1 m, 0.1 kg tool: lwr_sim and every node load that URDF with ee_frame = the tool
    tip. The sim_sec4 criteria hold at the tip: the scheduled switch at 0.1 s, no detection, no late cycle, no
    speed stop, at least 0.15 m of travel in 0.9 s; projected_exact under 1 mm off-axis, unprojected more than
    10 × that. The observer and the monitor take the renamed joints (they reject nothing)."""
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(renamed_urdf_text(), encoding="utf-8")
    out = tmp_path / "out"
    runs = _run(
        "sim_sec4",
        out,
        strategies=["projected_exact", "unprojected"],
        direction=[1.0, 0.0, 0.0],
        frame="arm_tool_tip",
        urdf=str(urdf),
        ee_frame="arm_tool_tip",
        duration_s=1.0,
    )
    for label, row in runs.items():
        params = yaml.safe_load((out / label / "params.yaml").read_text())
        for node in ("lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller"):
            block = params[node]["ros__parameters"]
            assert (block["urdf_path"], block["ee_frame"]) == (str(urdf), "arm_tool_tip")
        for node in ("momentum_observer", "collision_monitor"):
            assert "rejected" not in (out / label / "logs" / f"{node}.log").read_text(), (label, node)
        assert row["trigger_time_s"] == pytest.approx(0.1, abs=1e-9)
        assert row["detection_time_s"] is None
        assert row["late_cycles"] == 0
        assert row["max_contact_force_N"] is None
        assert row["extra"]["safety_stop_s"] is None and row["extra"]["speed_guard_stop_s"] is None
        assert row["extra"]["frame"] == "arm_tool_tip"
        assert row["travel_m"] >= 0.15
    exact, unprojected = runs["projected_exact"], runs["unprojected"]
    assert max(exact["off_axis_max_m"]) < 1e-3
    assert max(unprojected["off_axis_max_m"]) > 10 * max(exact["off_axis_max_m"])


@pytest.mark.parametrize(
    ("q0", "direction", "frame"),
    [
        ([0.3, 0.6, -0.4, -1.4, 0.5, 0.9, -0.5], [0.0, 1.0, 0.0], "lwr_link_0"),
        ([-0.8, 1.1, 0.3, -0.9, -0.4, -0.7, 0.8], [0.6, 0.0, -0.8], "lwr_flange"),
    ],
)
def test_projected_exact_from_a_configuration_of_our_own(
    tmp_path: Path, q0: list[float], direction: list[float], frame: str
) -> None:
    runs = _run(
        "sim_sec4",
        tmp_path,
        strategies=["projected_exact"],
        q0=q0,
        direction=direction,
        frame=frame,
        a_des0=10.0,
        duration_s=1.2,
    )
    row = runs["projected_exact"]
    assert row["travel_m"] >= 0.15
    assert max(row["off_axis_max_m"]) < 1e-3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "nowhere"], "invalid choice"),
        (["run", "sim_sec4", "--q0", "0,0,0"], "--q0 needs 7"),
        (["run", "sim_sec4", "--q0", "0,0,0,0,0,0,9"], "outside the joint limits"),
        (["run", "sim_sec4", "--direction", "0,0,0"], "not all zero"),
        (["run", "sim_sec4", "--direction", "1,0,0", "--frame", "tool0"], "not a frame"),
        (["run", "sim_sec4", "--a-des0", "-3"], "--a-des0 must be positive"),
        (["run", "sim_sec4", "--duration", "0"], "--duration must be positive"),
        (["run", "sim_sec4", "--strategy", "fly"], "invalid choice"),
        (["run", "exp1", "--seed", "-1"], "--seed must be in 0.."),
        (["run", "sim_sec4", "--cpu-latency-us", "-2"], "--cpu-latency-us must be in -1.."),
        (["run", "sim_sec4", "--realtime", "--recorder-nice", "20"], "--recorder-nice must be in 0..19"),
    ],
)
def test_bad_options_fail_before_anything_starts(tmp_path: Path, args: list[str], message: str) -> None:
    out = subprocess.run(
        [str(BIN / "dcreact"), *args, "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2, out.stdout + out.stderr
    assert message in out.stderr
    assert not (tmp_path / "out").exists()


def test_seed_reaches_the_imperfect_runs_only(tmp_path: Path) -> None:
    planned = {run.label: run for run in plan_runs("exp1", tmp_path, RunOptions(seed=123))}
    assert planned["projected_imperfect"].params["lwr_sim"]["seed"] == 123
    assert planned["unprojected_imperfect"].params["lwr_sim"]["seed"] == 123
    assert planned["projected"].params["lwr_sim"]["seed"] == 0  # the ideal runs keep the shipped default
    default = {run.label: run for run in plan_runs("exp1", tmp_path)}
    assert default["projected_imperfect"].params["lwr_sim"]["seed"] == 7


def test_planning_errors_are_run_errors(tmp_path: Path) -> None:
    with pytest.raises(RunError, match="unknown scenario"):
        plan_runs("nowhere", tmp_path)
    planned = plan_runs("sim_sec4", tmp_path)
    gains = [run.a_des0 for run in planned]
    assert gains[0] == 30.0 and np.isclose(gains[1], gains[2])


@pytest.mark.parametrize(
    ("extra", "metrics", "verdict"),
    [
        ({"speed_guard_stop_s": "0.570"}, {"trigger_time_s": 0.526}, "unstable: the speed guard ended it 44 ms"),
        ({"safety_stop_s": "0.6"}, {}, "unstable: lwr_sim's joint-speed monitoring stopped the arm at t = 0.600 s"),
        (
            {"retreat_distance_m": 0.2, "time_to_rest_s": 1.0},
            {"travel_m": 0.81, "off_axis_max_m": [0.5, 0.1], "rotation_max_rad": 1.8},
            "unstable: ran away (810.0 mm along, 500.0 mm across, 1.80 rad)",
        ),
        (
            {"retreat_distance_m": 0.2, "time_to_rest_s": 1.0},
            {"travel_m": 0.1, "off_axis_max_m": [0.45, 0.1]},
            "unstable: ran away",
        ),
        (
            {"retreat_distance_m": 0.2, "time_to_rest_s": None},
            {"travel_m": 0.2, "off_axis_max_m": [0.01, 0.0]},
            "still",
        ),
        (
            {"retreat_distance_m": 0.2, "time_to_rest_s": 0.75},
            {"travel_m": 0.2, "off_axis_max_m": [0.01, 0.0]},
            "stable",
        ),
    ],
)
def test_stability_verdict(extra: dict, metrics: dict, verdict: str) -> None:
    from dcreact_ros.scenarios.report import stability_verdict

    assert stability_verdict({"extra": extra, "metrics": metrics}).startswith(verdict)


def test_a_controller_fault_ends_the_run_and_the_report_says_so(tmp_path: Path) -> None:
    # lwr_sim stalls for 3 s at t = 0.3 s: the controller sees no state for longer than its 0.5 s timeout.
    planned = [
        run for run in plan_runs("sim_sec4", tmp_path, RunOptions(duration_s=1.0)) if run.label == "flange_projected"
    ]
    planned[0].params["lwr_sim"].update({"fault_stall_at_s": 0.3, "fault_stall_ms": 3000.0})
    planned[0].params["reaction_controller"]["state_timeout_s"] = 0.5  # the node's default; runs have 5 s
    document = run_and_report(planned, tmp_path, progress=lambda line: None)
    extra = document["runs"][0]["extra"]
    # Dated by the bag: the last state before the FAULT, one 1 ms step of the stall's start at most.
    assert extra["controller_fault_s"] == pytest.approx(0.3, abs=0.0015)
    assert "FAULT" in extra["controller_states"]
    report = (tmp_path / "report.md").read_text()
    assert "`flange_projected`: the controller went to FAULT at about t = " in report


def test_a_run_whose_nodes_cannot_start_in_the_reused_processes_ends_the_study(tmp_path: Path) -> None:
    """The second run's controller refuses its parameters when the reused process builds it: a RunError that names
    the node and the parameter, the first run's results intact, and no process of the suite left running."""
    from dcreact_ros.scenarios.runner import execute_runs

    planned = plan_runs("sim_sec4", tmp_path, RunOptions(strategies=["projected_exact", "unprojected"], duration_s=0.2))
    planned[1].params["reaction_controller"]["a_des0"] = -5.0
    with pytest.raises(RunError, match=r"reaction_controller could not start the run's node: .*a_des0"):
        execute_runs(planned, progress=lambda line: None)
    assert (planned[0].bag_dir / "metadata.yaml").is_file()  # the first run's bag, closed
    left = subprocess.run(["pgrep", "-f", str(planned[0].out_dir / "params.yaml")], capture_output=True, text=True)
    assert left.stdout == "", left.stdout


@pytest.mark.parametrize("when", ["after_its_stop", "before_its_stop"])
def test_a_process_that_stops_answering_is_replaced(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, when: str) -> None:
    """lwr_sim's process hangs (frozen with SIGSTOP) after answering its stop, or before it: the runner gives up on
    it (at the next start, or at the stop itself: exit code 1 for that run), kills it, starts a new lwr_sim process
    for the second run, and the run completes like one in a suite of its own."""
    import os
    import signal

    from dcreact_ros.scenarios import runner

    monkeypatch.setattr(runner, "SUITE_START_TIMEOUT_S", 3.0)
    monkeypatch.setattr(runner, "SUITE_COMMAND_TIMEOUT_S", 3.0)
    frozen: list[int] = []
    end_run = runner._Suite.end_run

    def freezing_end_run(self: runner._Suite, codes: dict[str, int]) -> None:
        if frozen:  # the second run's stop (end_run stops the last run's nodes too): as it is
            end_run(self, codes)
            return
        pid = self.processes["lwr_sim"].proc.pid
        if when == "before_its_stop":
            os.kill(pid, signal.SIGSTOP)
        end_run(self, codes)
        if when == "after_its_stop":
            os.kill(pid, signal.SIGSTOP)
        frozen.append(pid)

    monkeypatch.setattr(runner._Suite, "end_run", freezing_end_run)
    options = RunOptions(strategies=["projected_exact", "unprojected"], duration_s=0.2)
    planned = plan_runs("sim_sec4", tmp_path / "reused", options)
    lines: list[str] = []
    facts = runner.execute_runs(planned, progress=lines.append)
    assert len(frozen) == 1, frozen
    replaced = "lwr_sim's process did not answer the runner; a new process replaces it"
    assert any(replaced in line for line in lines), (lines, [(f["reused"], f["exit_codes"]) for f in facts])
    left = subprocess.run(["ps", "-o", "stat=", "-p", str(frozen[0])], capture_output=True, text=True)
    assert left.stdout.strip() in ("", "Z"), left.stdout  # killed (at most not yet reaped)
    assert facts[0]["exit_codes"]["lwr_sim"] == (1 if when == "before_its_stop" else 0), facts[0]["exit_codes"]
    assert facts[1]["reused"] and facts[1]["exit_codes"].get("lwr_sim") == 0, facts[1]["exit_codes"]
    monkeypatch.setattr(runner._Suite, "end_run", end_run)
    alone = runner.execute_runs(plan_runs("sim_sec4", tmp_path / "alone", options)[1:], progress=lambda line: None)
    assert facts[1]["diagnostics"]["lwr_sim"]["steps"] == alone[0]["diagnostics"]["lwr_sim"]["steps"] == "200"


@pytest.mark.parametrize("processes", [[], ["--new-processes"]], ids=["reused", "new_processes"])
def test_the_suite_ends_when_its_runner_is_killed(tmp_path: Path, processes: list[str]) -> None:
    """``dcreact run`` killed with SIGKILL mid-study (no clean-up of its own): its node processes see their control
    pipe close and stop, instead of staying on a ROS domain that the next run on the machine may claim. Processes
    of their own for every run (``--new-processes``) too."""
    import signal
    import time

    command = ["run", "sim_sec4", "--strategy", "projected", "unprojected", "--out", str(tmp_path), *processes]
    runner = subprocess.Popen(
        [str(BIN / "dcreact"), *command],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    first = tmp_path / "projected" / "logs" / "lwr_sim.log"
    end = time.monotonic() + 60.0
    while time.monotonic() < end and "paused at" not in (first.read_text() if first.is_file() else ""):
        time.sleep(0.1)
    assert first.is_file(), "the suite never started"
    runner.send_signal(signal.SIGKILL)
    runner.wait()

    def left() -> str:
        found = subprocess.run(["pgrep", "-af", str(tmp_path)], capture_output=True, text=True).stdout
        return "\n".join(line for line in found.splitlines() if "pgrep" not in line)

    end = time.monotonic() + 20.0
    while left() and time.monotonic() < end:
        time.sleep(0.2)
    assert left() == "", left()


#: The namespace of Fast DDS's XML profiles.
_PROFILES_NS = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"


def write_udp_only_profile(path: Path) -> None:
    """The package's loopback-only Fast DDS profile without its shared-memory transport: UDP on 127.0.0.1 only,
    with the package's announcements."""
    import xml.etree.ElementTree as ET

    from dcreact_ros.resources import share_dir

    ET.register_namespace("", _PROFILES_NS)
    tree = ET.parse(share_dir() / "config" / "fastdds_loopback_only.xml")
    ns = {"p": _PROFILES_NS}
    descriptors = tree.getroot().find("p:transport_descriptors", ns)
    shm = [d for d in descriptors.findall("p:transport_descriptor", ns) if d.findtext("p:type", "", ns) == "SHM"]
    used = tree.getroot().find("p:participant/p:rtps/p:userTransports", ns)
    for descriptor in shm:
        descriptors.remove(descriptor)
        for entry in used.findall("p:transport_id", ns):
            if entry.text == descriptor.findtext("p:transport_id", "", ns):
                used.remove(entry)
    kinds = [d.findtext("p:type", "", ns) for d in descriptors.findall("p:transport_descriptor", ns)]
    assert shm and kinds == ["UDPv4"] and len(used.findall("p:transport_id", ns)) == 1, kinds
    tree.write(path, xml_declaration=True, encoding="UTF-8")


def test_a_lockstep_run_whose_bag_misses_its_end_fails(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The recorder frozen (SIGSTOP) 0.5 s before the run's end: the bag cannot hold the last state, and the
    lockstep run ends with a RunError that says so, instead of a result from a shorter record. The recorder is let
    go once the runner has asked it to stop (SIGINT pending), so that the suite closes without waiting for the kill.

    Not earlier: with the recorder frozen for seconds, the loop stopped 1.6 to 1.8 s after the freeze, until the
    controller faulted on the monitor's liveliness or lwr_sim lost its commander (other RunErrors; BENCHMARKS.md,
    "A reader that stops acknowledging"). And the recorder runs on UDP only: with shared memory the loop once
    stopped 36 ms after the freeze (writers waiting on the frozen process's port, we think; not proven)."""
    import os
    import signal
    import threading
    import time

    from dcreact_ros.scenarios import runner

    monkeypatch.setattr(runner, "RECORDER_DRAIN_S", 1.0)
    suites: list[runner._Suite] = []
    make_suite = runner._Suite.__init__

    def keep_suite(self: runner._Suite, *args: object, **kwargs: object) -> None:
        make_suite(self, *args, **kwargs)
        suites.append(self)

    monkeypatch.setattr(runner._Suite, "__init__", keep_suite)
    udp_only = tmp_path / "udp_only.xml"
    write_udp_only_profile(udp_only)
    make_process = runner._Process.__init__

    def recorder_on_udp(self: runner._Process, name: str, *args: object, **kwargs: object) -> None:
        with pytest.MonkeyPatch.context() as patch:
            if name == "bag_recorder":
                patch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", str(udp_only))
            make_process(self, name, *args, **kwargs)

    monkeypatch.setattr(runner._Process, "__init__", recorder_on_udp)
    run = plan_runs("sim_sec4", tmp_path, RunOptions(strategies=["projected"], duration_s=2.0))[0]
    done = threading.Event()
    frozen_at_s: list[float] = []

    def freeze_the_recorder() -> None:
        # Once the run is 1.5 s in (of 2 s), by the runner's own view of the simulated time.
        while not done.is_set() and not (suites and suites[0].follower and suites[0].follower.sim_time >= 1.5):
            time.sleep(0.01)
        if done.is_set():
            return
        process = suites[0].processes["bag_recorder"].proc
        os.kill(process.pid, signal.SIGSTOP)
        frozen_at_s.append(suites[0].follower.sim_time)
        status = Path(f"/proc/{process.pid}/status")
        # Until SIGINT (signal 2, bit 1 of ShdPnd) is pending for it: the runner's stop.
        while not done.is_set() and process.poll() is None:
            pending = [line for line in status.read_text().splitlines() if line.startswith("ShdPnd:")]
            if pending and int(pending[0].split()[1], 16) & 0b10:
                break
            time.sleep(0.02)
        os.kill(process.pid, signal.SIGCONT)

    helper = threading.Thread(target=freeze_the_recorder, daemon=True)
    helper.start()
    error = ""
    try:
        runner.execute_run(run, progress=lambda line: None)
    except RunError as exc:
        error = str(exc)
    finally:
        done.set()
        helper.join(timeout=30.0)
    assert frozen_at_s and frozen_at_s[0] < 2.0, f"the recorder was not frozen mid-run: {frozen_at_s}"
    assert "the bag would miss the run's end" in error, error or "no RunError"


def test_statuses_of_an_earlier_run_cannot_open_the_next_runs_start(tmp_path: Path) -> None:
    """The runner starts a run only on statuses of that run: lwr_sim holding at t = 0 (not paused at an earlier
    run's end) and the recorder reporting this run's bag; a reused suite's follower may still hold late ones."""
    from dcreact_ros.ros.domains import claim_domain
    from dcreact_ros.scenarios.runner import RECORDER_MATCHES, _Follower

    with claim_domain() as domain:
        follower = _Follower(domain, follow_clock=False)
        try:
            follower.bag_output = str(tmp_path / "run2" / "bag")
            recorder = {"unmatched_topics": "", "output": str(tmp_path / "run1" / "bag")}
            sim = {"started": "true", "paused": "true", "sim_time_s": "1.500000"}
            follower.diagnostics = {"bag_recorder": dict(recorder), "lwr_sim": dict(sim)}
            assert follower.sim_paused() and not follower.held_at_start() and not follower.recorder_matched()
            follower.diagnostics["lwr_sim"]["sim_time_s"] = "0.000000"
            follower.diagnostics["bag_recorder"]["output"] = follower.bag_output
            assert follower.held_at_start() and follower.recorder_matched()
            follower.diagnostics["bag_recorder"]["unmatched_topics"] = sorted(RECORDER_MATCHES)[0]
            assert not follower.recorder_matched()
        finally:
            follower.close()


def test_a_run_starts_on_a_status_of_every_node_and_ends_with_its_last_state_and_command_in_the_bag(
    tmp_path: Path,
) -> None:
    """The follower must have a status of every node before a run starts (its reader matched each writer), and
    the recorder must report both the last state's stamp and its command's before the nodes stop."""
    from dcreact_ros.ros.domains import claim_domain
    from dcreact_ros.scenarios.runner import STATUS_NODES, _Follower

    with claim_domain() as domain:
        follower = _Follower(domain, follow_clock=False)
        try:
            follower.diagnostics = {name: {} for name in STATUS_NODES[:-1]}
            assert not follower.statuses_seen()
            follower.diagnostics[STATUS_NODES[-1]] = {}
            assert follower.statuses_seen()
            last, slack = 400_000_000, 50_000
            recorder = {"newest_state_stamp_ns": str(last - 15_000_000), "newest_command_stamp_ns": str(last)}
            follower.diagnostics["bag_recorder"] = recorder
            assert not follower.recorded_up_to(last, slack)  # every command, but the last 15 states on their way
            recorder.update(newest_state_stamp_ns=str(last), newest_command_stamp_ns=str(last - 100_000))
            assert not follower.recorded_up_to(last, slack)  # one state's command short at 10 kHz
            recorder["newest_command_stamp_ns"] = str(last)
            assert follower.recorded_up_to(last, slack) and follower.recorded_up_to(last + slack, slack)
            assert follower.bag_end_streams() == ("state", "command")  # what the wait's error names
            # A controller in FAULT commands nothing more: its last state must be there, its command cannot.
            follower.states = ["HOLD", "FAULT"]
            assert follower.bag_end_streams() == ("state",)
            recorder.update(newest_state_stamp_ns=str(last), newest_command_stamp_ns=str(last - 5_000_000))
            assert follower.recorded_up_to(last, slack)
            recorder["newest_state_stamp_ns"] = str(last - 100_000)
            assert not follower.recorded_up_to(last, slack)
        finally:
            follower.close()


def test_a_status_sent_before_the_follower_forgot_the_last_run_is_not_taken_for_the_next_runs() -> None:
    """A reused suite's follower drops a status stamped (system clock) before it forgot the last run, late through
    DDS, so that it cannot open the next run's start; one stamped after it, or on simulated time, it takes."""
    import time

    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from dcreact_ros.ros.domains import claim_domain
    from dcreact_ros.scenarios.runner import _Follower

    def status(stamp_ns: int) -> DiagnosticArray:
        msg = DiagnosticArray(status=[DiagnosticStatus(name="collision_monitor")])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        return msg

    with claim_domain() as domain:
        follower = _Follower(domain, follow_clock=False)
        try:
            before = time.time_ns()
            follower.forget()
            follower._on_diagnostics(status(before))
            assert "collision_monitor" not in follower.diagnostics
            follower._on_diagnostics(status(2_000_000))  # a node on simulated time: t = 2 ms
            assert "collision_monitor" in follower.diagnostics
            follower.forget()
            follower._on_diagnostics(status(time.time_ns()))
            assert "collision_monitor" in follower.diagnostics
        finally:
            follower.close()


def test_a_state_published_before_the_follower_forgot_the_last_run_does_not_set_the_next_runs_time() -> None:
    """With a manual trigger the follower takes the simulated time from /joint_states: a state the last run's lwr_sim
    published (system clock) before the follower forgot that run, late through DDS, is dropped. A state of the new
    run, sent over DDS, sets the time."""
    import time

    from sensor_msgs.msg import JointState

    from dcreact_ros.joint_state import header_stamp_ns
    from dcreact_ros.ros.domains import claim_domain
    from dcreact_ros.ros.io import CONTROL_QOS, JointStateWriter
    from dcreact_ros.scenarios.runner import _Follower

    writer = JointStateWriter([f"lwr_joint_{i}" for i in range(1, 8)])
    late = writer.serialize(1_500_000_000, effort=np.zeros(7))  # the last run's end, t = 1.5 s
    with claim_domain() as domain:
        follower = _Follower(domain, follow_clock=True)
        try:
            before = time.time_ns()
            follower.forget()
            follower._on_state_bytes(late, {"source_timestamp": before})
            assert follower.sim_time == -1.0
            follower._on_state_bytes(late, {"source_timestamp": time.time_ns()})
            assert follower.sim_time == pytest.approx(1.5)
            follower.forget()
            publisher = follower.node.create_publisher(JointState, "/joint_states", CONTROL_QOS)
            end = time.monotonic() + 30.0
            fresh = writer.serialize(2_000_000, effort=np.zeros(7))  # the new run, t = 2 ms
            assert header_stamp_ns(fresh) == 2_000_000
            while follower.sim_time < 0.0 and time.monotonic() < end:
                publisher.publish(fresh)
                follower.spin(0.05)
            assert follower.sim_time == pytest.approx(0.002)
        finally:
            follower.close()
