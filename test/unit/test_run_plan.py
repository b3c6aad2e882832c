"""`dcreact run`'s plan: the options become the nodes' parameters, checked before anything starts."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from dcreact_ros.scenarios.runner import (
    LAYOUTS,
    PAUSED_TRIGGER_RETRY_S,
    PAUSED_TRIGGER_WAIT_S,
    REALTIME_RECORDER_NICENESS,
    REALTIME_RESIDUALS_PER_BATCH,
    REALTIME_RUN_STATUS_RATE_HZ,
    RESIDUAL_READER_NODES,
    RUN_STATUS_RATE_HZ,
    STATE_READER_NODES,
    STATUS_NODES,
    RunError,
    RunOptions,
    _HeldTrigger,
    _shareable,
    dds_readers,
    nice_command,
    plan_runs,
    recorder_niceness,
    thread_niceness,
    trigger_pause_s,
)


def test_profile_rate_and_placement_reach_the_nodes(tmp_path: Path) -> None:
    runs = plan_runs(
        "sim_sec4", tmp_path, RunOptions(strategies=["projected"], profile="linear", rate_hz=500.0, placement="none")
    )
    (run,) = runs
    assert run.params["reaction_controller"]["profile"] == "linear"
    assert run.params["lwr_sim"]["rate_hz"] == 500.0
    assert run.params["momentum_observer"]["nominal_dt_s"] == pytest.approx(0.002)
    assert run.cpus == {}
    default = plan_runs("sim_sec4", tmp_path / "d", RunOptions(strategies=["projected"]))[0]
    assert default.params["reaction_controller"]["profile"] == "retreat"


def test_an_observer_in_real_time_publishes_the_newest_residual_of_each_batch(tmp_path: Path) -> None:
    """In real time an observer behind its states catches up (``max_residuals_per_batch``); a lockstep run's bag
    keeps every residual, whatever the machine's load."""
    (realtime,) = plan_runs("sim_sec4", tmp_path / "r", RunOptions(strategies=["projected"], realtime=True))
    (lockstep,) = plan_runs("sim_sec4", tmp_path / "l", RunOptions(strategies=["projected"]))
    assert realtime.params["momentum_observer"]["max_residuals_per_batch"] == REALTIME_RESIDUALS_PER_BATCH == 1
    assert lockstep.params["momentum_observer"]["max_residuals_per_batch"] == 0


def test_the_nodes_send_their_statuses_less_often_in_real_time(tmp_path: Path) -> None:
    """Every node's status at RUN_STATUS_RATE_HZ in lockstep (the run's start and end wait for them), at
    REALTIME_RUN_STATUS_RATE_HZ on a wall clock, where the statuses cost the loop its deadlines."""
    (realtime,) = plan_runs("sim_sec4", tmp_path / "r", RunOptions(strategies=["projected"], realtime=True))
    (lockstep,) = plan_runs("sim_sec4", tmp_path / "l", RunOptions(strategies=["projected"]))
    assert REALTIME_RUN_STATUS_RATE_HZ < RUN_STATUS_RATE_HZ
    for node in ("bag_recorder", *STATUS_NODES):
        assert realtime.params[node]["diagnostics_rate_hz"] == REALTIME_RUN_STATUS_RATE_HZ
        assert lockstep.params[node]["diagnostics_rate_hz"] == RUN_STATUS_RATE_HZ


def test_the_cpu_latency_limit_reaches_the_loops_nodes_and_keeps_their_processes_apart(tmp_path: Path) -> None:
    """``--cpu-latency-us``: lwr_sim's and the controller's ``cpu_latency_us``; the nodes' default (-1, the shipped
    value) otherwise. A process holds its limit for its life, so runs with another limit need processes of their
    own."""
    (held,) = plan_runs("sim_sec4", tmp_path / "h", RunOptions(strategies=["projected"], cpu_latency_us=0))
    (plain,) = plan_runs("sim_sec4", tmp_path / "p", RunOptions(strategies=["projected"]))
    assert held.params["lwr_sim"]["cpu_latency_us"] == 0 and held.params["reaction_controller"]["cpu_latency_us"] == 0
    assert (
        plain.params["lwr_sim"]["cpu_latency_us"] == -1 and plain.params["reaction_controller"]["cpu_latency_us"] == -1
    )
    for node in ("momentum_observer", "collision_monitor", "bag_recorder"):
        assert "cpu_latency_us" not in held.params[node], node
    assert _shareable(plain, plain) and not _shareable(plain, held) and not _shareable(held, plain)


def test_idle_polling_is_the_controllers_alone_and_keeps_its_processes_apart(tmp_path: Path) -> None:
    """``--idle-poll``: the controller's ``idle_poll`` only (one holder polls every CPU of the machine); no node's
    otherwise. Runs with and without it do not share processes."""
    (polled,) = plan_runs("sim_sec4", tmp_path / "i", RunOptions(strategies=["projected"], idle_poll=True))
    (plain,) = plan_runs("sim_sec4", tmp_path / "p", RunOptions(strategies=["projected"]))
    assert polled.params["reaction_controller"]["idle_poll"] is True
    assert [node for node, block in polled.params.items() if block.get("idle_poll", False)] == ["reaction_controller"]
    assert not any(block.get("idle_poll", False) for block in plain.params.values())
    assert _shareable(polled, polled) and not _shareable(plain, polled) and not _shareable(polled, plain)


def test_the_recorder_is_niced_in_real_time_under_default_scheduling_only(tmp_path: Path) -> None:
    """``--recorder-nice``: by default REALTIME_RECORDER_NICENESS for the recorder's process in real time without
    the priority option, nothing in lockstep or with it; an explicit value for any run. A process keeps its
    niceness for life, so runs with another need processes of their own."""

    def niceness(**options: object) -> dict[str, int]:
        return plan_runs("sim_sec4", tmp_path, RunOptions(strategies=["projected"], **options))[0].niceness

    assert REALTIME_RECORDER_NICENESS == 10
    assert niceness(realtime=True) == {"bag_recorder": 10}
    assert niceness(realtime=True, layout="composed") == {"bag_recorder": 10}
    assert niceness() == {} and niceness(realtime=True, realtime_priority=40) == {}
    assert niceness(realtime=True, recorder_niceness=0) == {}
    assert niceness(recorder_niceness=19) == {"bag_recorder": 19}
    assert niceness(realtime=True, realtime_priority=40, recorder_niceness=5) == {"bag_recorder": 5}
    assert recorder_niceness(True, 0) == 10 and recorder_niceness(False, 0) == recorder_niceness(True, 1) == 0
    (niced,) = plan_runs("sim_sec4", tmp_path / "n", RunOptions(strategies=["projected"], realtime=True))
    (plain,) = plan_runs(
        "sim_sec4", tmp_path / "p", RunOptions(strategies=["projected"], realtime=True, recorder_niceness=0)
    )
    assert _shareable(niced, niced) and not _shareable(niced, plain) and not _shareable(plain, niced)
    # Started through nice(1), so that every thread the process makes has it; the others as they are.
    assert nice_command(10) == ["nice", "-n", "10"] and nice_command(0) == []


def test_thread_niceness_reads_every_thread_of_a_process() -> None:
    code = (
        "import os, threading, time; os.nice(3); threading.Thread(target=time.sleep, args=(60,)).start(); "
        "print(1, flush=True); time.sleep(60)"
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == b"1"
        base = os.nice(0)
        assert thread_niceness(child.pid) == [min(base + 3, 19)]
        # A thread of its own niceness: both values, each once.
        tid = next(int(t) for t in sorted(os.listdir(f"/proc/{child.pid}/task")) if int(t) != child.pid)
        os.setpriority(os.PRIO_PROCESS, tid, min(base + 5, 19))
        assert thread_niceness(child.pid) == sorted({min(base + 3, 19), min(base + 5, 19)})
    finally:
        child.kill()
        child.wait()
    assert thread_niceness(child.pid) == []


def test_a_lockstep_manual_trigger_holds_lwr_sim_at_the_state_before_the_trigger_time(tmp_path: Path) -> None:
    """exp1's trigger at 0.1 s: held at 0.099 s at 1 kHz and at the last step before 0.1 s at other rates (one step
    before it where 0.1 s is a step); no hold in real time, without a manual trigger, or in a run that ends first."""

    def pause(scenario: str = "exp1", **options: object) -> float | None:
        return trigger_pause_s(plan_runs(scenario, tmp_path, RunOptions(**options))[0])  # (a plan writes nothing)

    assert pause() == pytest.approx(0.099, abs=1e-12)
    step_300_ns = round(1e9 / 300.0)
    assert pause(rate_hz=300.0) == pytest.approx(30 * step_300_ns * 1e-9, abs=1e-12)  # 10 ns before 0.1 s
    assert pause(rate_hz=250.0) == pytest.approx(0.096, abs=1e-12)  # 0.1 s is the 25th step
    assert pause(realtime=True) is None
    assert pause(duration_s=0.05) is None
    assert pause("sim_sec4") is None


class _Follower:
    """What _HeldTrigger uses of the runner's follower: the newest statuses, the trigger, lwr_sim's pause_at_s."""

    def __init__(self) -> None:
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.sent_at: list[float] = []
        self.pauses: list[float] = []
        self.now = 0.0

    def trigger(self) -> None:
        self.sent_at.append(self.now)

    def set_parameter(self, node: str, name: str, value: float) -> None:
        assert (node, name) == ("lwr_sim", "pause_at_s")
        self.pauses.append(value)

    def status(self, sim_time_s: float, paused: bool, pending: str = "") -> None:
        self.diagnostics = {
            "lwr_sim": {"paused": str(paused).lower(), "sim_time_s": f"{sim_time_s:.6f}"},
            "reaction_controller": {"pending_reaction": pending},
        }


def _poll(held: _HeldTrigger, follower: _Follower, until_s: float, step_s: float = 0.25) -> list[str]:
    """Poll every ``step_s`` of a fake wall clock (binary fractions: the times are exact) up to ``until_s``."""
    warnings = []
    while follower.now < until_s:
        follower.now += step_s
        warnings.append(held.poll(follower, follower.now))
    return [w for w in warnings if w]


def test_a_held_trigger_goes_out_once_lwr_sim_holds_and_lets_it_go_once_the_controller_has_it() -> None:
    assert PAUSED_TRIGGER_RETRY_S == 1.0  # the times below
    held, follower = _HeldTrigger(0.099, 0.3), _Follower()
    follower.status(0.098, paused=False)  # still stepping towards the hold
    assert _poll(held, follower, 5.0) == [] and follower.sent_at == [] and held.holding  # no time limit before
    follower.status(0.099, paused=True)
    _poll(held, follower, 8.0)  # held, the trigger not taken: sent at once, then every PAUSED_TRIGGER_RETRY_S
    assert follower.sent_at == [5.25, 6.25, 7.25] and held.sent == 3 and follower.pauses == []
    follower.status(0.099, paused=True, pending="trigger")  # at 8.25 s, when another would be due
    assert _poll(held, follower, 9.0) == [] and follower.pauses == [0.3] and not held.holding
    assert len(follower.sent_at) == 3  # nothing more once taken


def test_a_held_trigger_that_is_never_taken_lets_lwr_sim_go_with_a_warning() -> None:
    held, follower = _HeldTrigger(0.099, 0.3), _Follower()
    follower.status(0.099, paused=True)
    warnings = _poll(held, follower, 20.0)
    assert follower.pauses == [0.3] and not held.holding and len(warnings) == 1 and "not taken" in warnings[0]
    # Sent at 0.25 s and every second after it, up to PAUSED_TRIGGER_WAIT_S after the first; let go next.
    assert follower.sent_at == [0.25 + k for k in range(math.floor(PAUSED_TRIGGER_WAIT_S) + 1)]


def test_placement_pins_the_loop(tmp_path: Path) -> None:
    """On the project's 2-core machines; with fewer CPUs the plan refuses it (tested below with CPU sets)."""
    if len(os.sched_getaffinity(0)) >= 2:
        (run,) = plan_runs("sim_sec4", tmp_path, RunOptions(strategies=["projected"], placement="two-cores"))
        assert run.cpus == {"lwr_sim": (0,), "reaction_controller": (1,)}
        options = RunOptions(strategies=["projected"], placement="controller-own-core")
        (run,) = plan_runs("sim_sec4", tmp_path / "own", options)
        assert run.cpus == {
            "reaction_controller": (1,),
            **{process: (0,) for process in ("lwr_sim", "momentum_observer", "collision_monitor", "bag_recorder")},
        }
        # Composed: the process that hosts the controller takes its CPU, whatever else it hosts.
        (run,) = plan_runs("sim_sec4", tmp_path / "stack", replace(options, layout="composed"))
        assert run.cpus == {"reaction_stack": (1,), "lwr_sim": (0,), "bag_recorder": (0,)}
    else:
        with pytest.raises(RunError, match="needs CPUs"):
            plan_runs("sim_sec4", tmp_path, RunOptions(strategies=["projected"], placement="two-cores"))


def test_the_composed_layout_puts_three_nodes_in_one_process_with_the_controllers_cpus(tmp_path: Path) -> None:
    """``--layout composed``: reaction_stack hosts the observer, the monitor and the controller; lwr_sim waits for
    its one subscription and the recorder's; it takes the controller's CPUs; each node keeps its own block."""
    options = RunOptions(strategies=["projected"], layout="composed")
    (run,) = plan_runs("sim_sec4", tmp_path, options)
    (separate,) = plan_runs("sim_sec4", tmp_path / "s", RunOptions(strategies=["projected"]))
    assert run.layout == "composed" and separate.layout == "separate"
    assert set(LAYOUTS[run.layout]) == {"lwr_sim", "reaction_stack", "bag_recorder"}
    assert run.params["lwr_sim"]["min_subscribers"] == 2 and separate.params["lwr_sim"]["min_subscribers"] == 3
    for node in ("momentum_observer", "collision_monitor", "reaction_controller"):
        assert run.params[node] == separate.params[node], node
    if len(os.sched_getaffinity(0)) >= 2:
        (pinned,) = plan_runs("sim_sec4", tmp_path / "p", replace(options, placement="two-cores"))
        assert pinned.cpus == {"lwr_sim": (0,), "reaction_stack": (1,)}


def test_model_selects_the_urdf_of_every_node_and_the_calibration(tmp_path: Path) -> None:
    from dcreact_ros.robot_models import model_urdf_path

    gaz = plan_runs("sim_sec4", tmp_path / "g", RunOptions())
    isir = plan_runs("sim_sec4", tmp_path / "i", RunOptions(model="isir"))
    assert [r.label for r in gaz][:2] == ["flange_projected", "flange_unprojected"]
    assert "urdf_path" not in gaz[0].params["lwr_sim"] or gaz[0].params["lwr_sim"]["urdf_path"] == ""
    for node in ("lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller"):
        assert isir[0].params[node]["urdf_path"] == str(model_urdf_path("isir"))
    # unprojected's a_des0 matches projected's initial acceleration on the run's own model.
    assert isir[1].a_des0 != pytest.approx(gaz[1].a_des0, rel=1e-3)


def test_another_urdf_and_its_end_effector_reach_every_node_that_loads_the_model(tmp_path: Path) -> None:
    from dcreact_ros.robot_models import renamed_urdf_text

    urdf = tmp_path / "arm.urdf"
    urdf.write_text(renamed_urdf_text(), encoding="utf-8")
    options = RunOptions(
        strategies=["projected_exact"],
        urdf=str(urdf),
        ee_frame="arm_tool_tip",
        direction=[1.0, 0, 0],
        frame="arm_tool_tip",
    )
    (run,) = plan_runs("sim_sec4", tmp_path / "out", options)
    for node in ("lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller"):
        assert run.params[node]["urdf_path"] == str(urdf)
        assert run.params[node]["ee_frame"] == "arm_tool_tip"
    assert run.params["reaction_controller"]["direction_frame"] == "arm_tool_tip"
    default = plan_runs("sim_sec4", tmp_path / "d", RunOptions(strategies=["projected"]))[0]
    assert default.params["reaction_controller"]["ee_frame"] == "lwr_flange"
    with pytest.raises(RunError, match="no frame 'lwr_flange'"):
        plan_runs("sim_sec4", tmp_path / "e", RunOptions(urdf=str(urdf)))  # its flange is arm_tool0
    with pytest.raises(RunError, match="inertia set of the package's LWR"):
        plan_runs("sim_sec4", tmp_path / "m", RunOptions(urdf=str(urdf), ee_frame="arm_tool0", model="isir"))


def test_friction_compensation_and_error_reach_only_the_runs_with_friction(tmp_path: Path) -> None:
    options = RunOptions(friction_compensation=0.04, friction_error=0.2, seed=3)
    runs = {run.label: run for run in plan_runs("exp1", tmp_path, options)}
    # The compensated runs say so in their names (and output folders); the ideal ones keep theirs.
    assert set(runs) == {"projected", "unprojected", "projected_exact"} | {
        f"{s}_imperfect_friction" for s in ("projected", "unprojected", "projected_exact")
    }
    imperfect, ideal = runs["projected_imperfect_friction"].params, runs["projected"].params
    assert imperfect["reaction_controller"]["friction_compensation"] is True
    assert imperfect["reaction_controller"]["friction_compensation_scale"] == 0.04
    # The ideal arm has no friction: compensating it would push along every motion.
    assert ideal["reaction_controller"]["friction_compensation"] is False
    # lwr_sim's torque sensors measure after the friction: the observer must not expect it.
    assert not imperfect["momentum_observer"]["friction_compensation"]
    assert imperfect["lwr_sim"]["friction_error"] == 0.2 and imperfect["lwr_sim"]["seed"] == 3
    assert ideal["lwr_sim"]["friction_error"] == 0.0
    plain = plan_runs("exp1", tmp_path / "plain", RunOptions())
    assert all(not run.params["reaction_controller"]["friction_compensation"] for run in plain)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (RunOptions(profile="ramp"), "--profile must be one of"),
        (RunOptions(rate_hz=50.0), "within 100 to 10000 Hz"),
        (RunOptions(placement="everywhere"), "placement must be one of"),
        (RunOptions(layout="one"), "--layout must be one of"),
        (RunOptions(layout="composed", realtime=True, realtime_priority=40), "--rt-priority is for separate"),
        (RunOptions(layout="composed", realtime_priority=40), "--rt-priority is for separate"),
        (RunOptions(cpu_latency_us=-2), "--cpu-latency-us must be in -1.."),
        (RunOptions(cpu_latency_us=2_000_000_001), "--cpu-latency-us must be in -1.."),
        (RunOptions(model="kuka"), "--model must be one of"),
        (RunOptions(friction_compensation=1.5), "--friction-compensation must be within"),
        (RunOptions(friction_error=-0.1), "--friction-error must be within"),
        (RunOptions(recorder_niceness=-1), "--recorder-nice must be in 0..19"),
        (RunOptions(recorder_niceness=20), "--recorder-nice must be in 0..19"),
    ],
)
def test_bad_options_are_refused_before_anything_starts(tmp_path: Path, options: RunOptions, message: str) -> None:
    with pytest.raises(RunError, match=message):
        plan_runs("sim_sec4", tmp_path, options)


def test_a_lockstep_bag_must_hold_its_last_state_unless_a_fault_of_lwr_sims_can_keep_it_away(tmp_path: Path) -> None:
    """A lockstep run ends with an error when the bag lacks its last state; a real-time run, or one with any of
    lwr_sim's stream faults switched on, does not. Every fault parameter that switches a fault on is listed
    (the others only shape a fault), and every study runs with them off."""
    from dcreact_ros.scenarios.catalog import SCENARIOS
    from dcreact_ros.scenarios.runner import SIM_STREAM_FAULTS, bag_end_required
    from sim_bridge.params import SCHEMA

    shaping = {"fault_stall_at_s", "fault_corrupt_kind", "fault_corrupt_std", "fault_corrupt_burst_steps"}
    assert set(SIM_STREAM_FAULTS) == {name for name in SCHEMA.names if name.startswith("fault_")} - shaping
    lockstep = plan_runs("sim_sec4", tmp_path / "plain", RunOptions(strategies=["projected"]))[0].params["lwr_sim"]
    assert bag_end_required(lockstep)
    assert not bag_end_required({**lockstep, "mode": "realtime"})
    for key in SIM_STREAM_FAULTS:
        assert not bag_end_required({**lockstep, key: 1}), key
    for name in SCENARIOS:
        for run in plan_runs(name, tmp_path / name, RunOptions()):
            assert bag_end_required(run.params["lwr_sim"]), (name, run.label)


def test_cpu_seconds_counts_a_process_s_own_cpu_time_and_none_once_it_is_gone() -> None:
    """The runner's per-process CPU time (the bench's CPU per step): a child that burns 0.3 s of CPU and then sleeps
    shows at least 0.3 s, and nothing more while it sleeps; a process that has exited has none."""
    import subprocess
    import sys
    import time

    from dcreact_ros.scenarios.runner import cpu_seconds

    burn = "import time\nwhile time.process_time() < 0.3: pass\nprint('done', flush=True)\ntime.sleep(30)"
    child = subprocess.Popen([sys.executable, "-c", burn], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "done"
        burnt = cpu_seconds(child.pid)
        # /proc counts in clock ticks (10 ms here), each of user and system time rounded down.
        tick = 1.0 / os.sysconf("SC_CLK_TCK")
        assert burnt is not None and burnt >= 0.3 - 2 * tick
        time.sleep(0.3)
        slept = cpu_seconds(child.pid)
        assert slept is not None and slept - burnt < 0.05
    finally:
        child.kill()
        child.wait()
    assert cpu_seconds(child.pid) is None


def test_the_dds_readers_of_each_stream_follow_from_the_layout() -> None:
    """A process reads a stream over DDS once, however many of its nodes take it, and not at all when the stream's
    writer is in it (handed over inside): the states 3 and 2 readers, the residuals 3 and 1."""
    assert [dds_readers(layout, "lwr_sim", STATE_READER_NODES) for layout in ("separate", "composed")] == [3, 2]
    residuals = [dds_readers(layout, "momentum_observer", RESIDUAL_READER_NODES) for layout in ("separate", "composed")]
    assert residuals == [3, 1]
