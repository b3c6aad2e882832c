"""``dcreact bench``: how fast the core is, and how the whole suite keeps a 1 kHz loop, against its floor.

Figures (all measured on the machine the command runs on, in one run; see BENCHMARKS.md for the method):

* ``control_law_us``: per task strategy, the median and p99 of one control cycle in REACTION
  (validation, dynamics terms, law, profile, limiter) next to ``floor_us``, the bare
  Pinocchio calls the law needs, and their ratio; ``observer_us``: one observer update;
* ``floor.pingpong_us``: a raw 7-joint JointState round trip between two processes with the suite's
  executor, codec and QoS and nothing else (:mod:`dcreact_ros.ros.pingpong`), the floor of every loop
  figure; ``floor.pingpong_priority_us`` the same with the echo under SCHED_FIFO;
  ``floor.simulated_pingpong_us`` the same with one step of lwr_sim's physics (``LwrWorld.step``) in the echo
  before each answer: the least a lockstep step of this simulator costs, its node aside;
  ``floor.realtime_pingpong`` {``default``, ``priority``} the same round trip on a wall clock at the floor rate
  (below), both ends processes under either scheduling, with the figures of a real-time run: the least late
  fraction and latency that two processes doing nothing else reach at that rate;
  ``floor.graph``: the suite's message graph in lockstep with every node's own work taken out
  (:mod:`dcreact_ros.ros.graph_floor`: five stand-ins that send and take what the suite's processes do, the
  simulator's with its physics), with its ``steps_per_s``, ``rtf`` and ``cpu_us_per_step`` per process: the most
  any code of the nodes could reach with these processes and messages; ``floor.realtime_graph`` {``default``,
  ``priority``} the same graph on a wall clock at the floor rate, the sim's and the controller's loops under either
  scheduling, with the figures of a real-time run (main section only);
* ``lockstep_trivial_controller_steps_per_s``: lwr_sim answered by a bare zero-torque node;
* ``lockstep_rtf_default_scheduling`` and ``lockstep_rtf`` (with the priority option): simulated
  seconds per wall second of the full suite (lwr_sim, observer, monitor, controller, recorder as
  processes) in lockstep at 1 kHz; ``lockstep_rtf_by_placement`` and ``lockstep_rtf_by_executor``
  the same with lwr_sim and the controller pinned to one core or two, and with each executor;
* ``layouts``: the same Sec. IV run with the observer, the monitor and the controller in one process
  (``--layout composed``) against separate processes: ``lockstep`` {``separate`` (the run of
  ``lockstep_rtf_default_scheduling``), ``composed``, ``composed_two_cores``} (RTF and CPU per step, default
  scheduling, each as long as that run) and ``realtime_default_scheduling``
  {``composed``} (as ``realtime_default_scheduling``, to set beside it; the priority option is for separate
  processes only);
* ``lockstep_cpu_us_per_step``: the CPU time (user and system, every thread) each process of the
  default-scheduling lockstep run used per step while it ran, and their ``total``: where the two cores go;
* ``realtime`` (priority option) and ``realtime_default_scheduling``: the full suite on a 1 kHz wall
  clock: late fraction, latency of every step (late ones included) with its histogram, the CPU time
  per step of each process (``cpu_us_per_step``), and its ``incidents``: the time of a controller FAULT, which
  ends the run (``controller_fault_s``, null without), lwr_sim's watchdog holds and safety stops, the
  observer's re-seeds after gaps between states, and the residuals' largest delay at the controller
  (``residual_delay_max_ms``);
* ``realtime_floor_rate`` {``default``, ``priority``}: the same at the largest multiple of 100 Hz the
  floor allows (≤ 1e6 / (3 × the pingpong median)), with the priority run's effect on a normal process;
* ``bag_dropped`` / ``rss_growth_mb``: messages missing from the bag, and memory growth, of a long
  real-time run at the floor rate (with that run's ``incidents`` in ``bag_counts``);
* ``run_overhead``: ``dcreact run sim_sec4``'s wall time outside the simulation (start-up, closing);
* ``cpus``: the CPUs the bench and its runs may use;
* ``ratios``: the targets' ratios to the floor, and ``suite_cpu_bound_over_trivial_rtf`` (``…_composed``): the
  largest suite / trivial RTF that ``cpus`` CPUs allow the lockstep suite at its CPU per step, each CPU busy with it
  all the time (below 0.75, the target cannot be met without cutting that CPU time), and
  ``graph_floor_over_trivial_rtf``: ``floor.graph``'s RTF over the trivial pair's (below 0.75 no code of the
  nodes could meet that target in these processes; above it, the nodes' own work is what misses it);
* ``cpu_latency_limit``: the floors, the trivial pair, the lockstep suite and ``realtime_floor_rate`` again under
  Linux's CPU latency limit (``BenchConfig.cpu_latency_us``, 0 µs: idle CPUs poll; :mod:`dcreact_ros.cpu_latency`),
  the latter with a third run, ``priority_controller_own_core`` (the priority option and ``--placement
  controller-own-core``: every option that helps the real-time loop at once), with their ``ratios`` to the
  section's own floor; without write access to the device only ``limit_us`` and ``held`` (why not);
* ``idle_poll``: the real-time floor and ``realtime_floor_rate`` again with a SCHED_IDLE busy process on each CPU
  (``BenchConfig.idle_poll``; :mod:`dcreact_ros.idle_poll`): what the CPU latency limit buys, without root;
* ``failed``, only in the document of a run that did not finish (:class:`BenchError`): the section that failed or
  was interrupted, the error, and the work directory with its runs' logs; the figures before it are there.
"""

from __future__ import annotations

import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from dcreact_ros.bag.reader import iter_messages
from dcreact_ros.core.model import RobotModel
from dcreact_ros.cpu_latency import CpuLatencyHold
from dcreact_ros.idle_poll import IdlePollers
from dcreact_ros.joint_state import header_stamp_ns
from dcreact_ros.perf import control_law_costs, observer_cost
from dcreact_ros.resources import urdf_path
from dcreact_ros.scenarios.runner import PLACEMENTS, PlannedRun, RunOptions, execute_run, execute_runs, plan_runs

__all__ = ["BenchConfig", "BenchError", "machine_description", "run_bench"]

#: The placement that leaves a core to the controller alone (``dcreact run --placement``).
OWN_CORE = "controller-own-core"


@dataclass
class BenchConfig:
    """Lengths of the benchmark runs."""

    law_calls: int = 20_000
    pingpong_count: int = 5_000
    lockstep_s: float = 10.0
    realtime_s: float = 30.0
    memory_s: float = 300.0
    memory_warmup_s: float = 20.0
    realtime_priority: int = 40
    #: The CPU latency limit of the section measured under it (``cpu_latency_limit``) [µs]; -1 = no such section.
    cpu_latency_us: int = 0
    #: Whether to measure the section with a SCHED_IDLE busy process on each CPU (``idle_poll``).
    idle_poll: bool = True
    #: Simulated time of each sim_sec4 run of ``run_overhead``; None = the scenario's own (1.5 s).
    sim_sec4_duration_s: float | None = None
    work_dir: Path | None = None

    @classmethod
    def quick(cls) -> BenchConfig:
        """A smoke run: every figure, measured for seconds instead of minutes (not for BENCHMARKS.md)."""
        return cls(
            law_calls=2_000,
            pingpong_count=200,
            lockstep_s=0.5,
            realtime_s=1.0,
            memory_s=4.0,
            memory_warmup_s=1.0,
            sim_sec4_duration_s=0.2,
        )


def cpu_per_step(facts: dict[str, Any]) -> dict[str, float]:
    """CPU time [µs] per simulated step of each process of a run (``facts["cpu_s"]``), and their ``total``."""
    steps = max(_int(facts["diagnostics"].get("lwr_sim", {}), "steps"), 1)
    per_step = {name: 1e6 * seconds / steps for name, seconds in sorted(facts.get("cpu_s", {}).items())}
    per_step["total"] = sum(per_step.values())
    return per_step


def _realtime_figures(facts: dict[str, Any], duration: float) -> dict[str, Any]:
    sim = facts["diagnostics"].get("lwr_sim", {})
    steps = max(_int(sim, "steps"), 1)
    return {
        "cpu_us_per_step": cpu_per_step(facts),
        "rate_hz": 1000,
        "duration_s": duration,
        "steps": steps,
        "late_fraction": _int(sim, "late") / steps,
        "missed_fraction": _int(sim, "missed") / steps,
        "latency_us": {
            "median": float(sim.get("latency_us_median", "nan")),
            "p99": float(sim.get("latency_us_p99", "nan")),
            "samples": _int(sim, "latency_samples"),
            "over_period_fraction": float(sim.get("latency_over_period_fraction", "nan")),
            "never_fraction": float(sim.get("latency_never_fraction", "nan")),
        },
        "incidents": incidents(facts),
        "residuals": residuals_published(facts),
        # Each process's threads' niceness: the recorder's at REALTIME_RECORDER_NICENESS under default scheduling.
        "niceness": facts.get("niceness", {}),
    }


def residuals_published(facts: dict[str, Any]) -> dict[str, int]:
    """The residuals the observer published, and those it skipped as older ones of a batch of states taken at
    once (``max_residuals_per_batch``, which ``dcreact run`` sets in real time)."""
    observer = facts["diagnostics"].get("momentum_observer", {})
    return {"published": _int(observer, "published"), "skipped": _int(observer, "skipped")}


def incidents(facts: dict[str, Any]) -> dict[str, Any]:
    """What went wrong in a run besides late steps: the time of a controller FAULT [s of simulated time], which
    ends the run (``dcreact run`` does so: nothing after it is part of the study; None without), lwr_sim's watchdog
    holds and safety stops, the observer's re-seeds after gaps between states (its collision detection blind), and
    the longest a residual came after its state at the controller [ms] (its collision detection that late)."""
    diagnostics = facts["diagnostics"]
    sim = diagnostics.get("lwr_sim", {})
    return {
        "controller_fault_s": facts.get("controller_fault_s"),
        "watchdog_trips": _int(sim, "watchdog_trips"),
        "safety_stops": _int(sim, "safety_stops"),
        "observer_reseeds": _int(diagnostics.get("momentum_observer", {}), "reseeds"),
        "residual_delay_max_ms": _int(diagnostics.get("reaction_controller", {}), "residual_delay_max_ms"),
    }


def machine_description() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        versions = f"rclpy {metadata.version('ros-jazzy-rclpy')}, pin {metadata.version('pin')}"
    except metadata.PackageNotFoundError:
        versions = "rclpy and pin versions unknown"
    return (
        f"{platform.node()}: {cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}, {versions}, executor {os.environ.get('DCREACT_EXECUTOR', 'waitset')}"
    )


def _suite_run(
    label: str,
    work: Path,
    duration: float,
    realtime: bool,
    priority: int = 0,
    placement: str = "none",
    layout: str = "separate",
) -> tuple:
    """The Sec. IV projected run of the full suite, for ``duration`` seconds."""
    run = _sec4_plan(
        label,
        work,
        duration_s=duration,
        realtime=realtime,
        realtime_priority=priority,
        placement=placement,
        layout=layout,
    )
    facts = execute_run(run, progress=lambda line: None)
    return run, facts


def _sec4_plan(label: str, work: Path, **options: Any) -> PlannedRun:
    """The Sec. IV projected run, planned in ``work / label`` with these :class:`RunOptions`."""
    return plan_runs("sim_sec4", work / label, RunOptions(strategies=["projected"], **options))[0]


def trivial_controller_step_rate(duration_s: float, priority: int = 0) -> float:
    """Lockstep steps per wall second of lwr_sim (a process) answering a trivial controller.

    The controller is a bare rclpy node in this process that answers every state with zero torque
    (raw bytes, the WaitSetExecutor): the cost of the simulator and of one DDS round trip, no more.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from dcreact_ros.ros.domains import claim_domain
    from dcreact_ros.ros.executor import WaitSetExecutor
    from dcreact_ros.ros.io import CONTROL_QOS, JointStateWriter
    from dcreact_ros.scenarios.runner import find_executable

    names = [f"lwr_joint_{i}" for i in range(1, 8)]
    writer = JointStateWriter(names)
    zeros = np.zeros(len(names))
    with claim_domain() as domain:
        sim = subprocess.Popen(
            [str(find_executable("lwr_sim")), "--ros-args", "-p", f"realtime_priority:={priority}"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            node = Node("trivial_controller", context=context)
            publisher = node.create_publisher(JointState, "torque_command", CONTROL_QOS)
            seen: list[int] = []

            def on_state(data: bytes) -> None:
                stamp = header_stamp_ns(data)
                if stamp is None:
                    return
                seen.append(stamp)
                publisher.publish(writer.serialize(stamp, effort=zeros))

            node.create_subscription(JointState, "joint_states", on_state, CONTROL_QOS, raw=True)
            executor = WaitSetExecutor(context=context)
            executor.add_node(node)
            end = time.monotonic() + 60.0
            while len(seen) < 100 and time.monotonic() < end:
                executor.spin_once(0.1)
            start_count, start = len(seen), time.monotonic()
            while time.monotonic() - start < duration_s:
                executor.spin_once(0.1)
            rate = (len(seen) - start_count) / (time.monotonic() - start)
            executor.shutdown()
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
            sim.send_signal(signal.SIGINT)
            sim.wait(timeout=20)
    return rate


def executor_comparison(work: Path, duration_s: float) -> dict[str, Any]:
    """``lockstep_rtf`` of the full suite (default scheduling) with each executor the nodes can spin in.

    Every node process takes its executor from ``DCREACT_EXECUTOR`` (see
    :func:`dcreact_ros.ros.node_runner.make_executor`); a run that fails or stalls is reported with its reason.
    """
    from dcreact_ros.ros.node_runner import EXECUTORS
    from dcreact_ros.scenarios.runner import RunError

    figures: dict[str, Any] = {}
    previous = os.environ.get("DCREACT_EXECUTOR")
    try:
        for kind in EXECUTORS:
            os.environ["DCREACT_EXECUTOR"] = kind
            try:
                _, facts = _suite_run(f"executor_{kind}", work, duration_s, realtime=False)
                figures[kind] = {"rtf": facts["rtf"]}
            except RunError as exc:
                figures[kind] = {"rtf": None, "error": str(exc).splitlines()[0]}
    finally:
        if previous is None:
            os.environ.pop("DCREACT_EXECUTOR", None)
        else:
            os.environ["DCREACT_EXECUTOR"] = previous
    return figures


#: The composed lockstep runs of :func:`layout_comparison`: (layout, placement) of each.
LAYOUT_RUNS = {"composed": ("composed", "none"), "composed_two_cores": ("composed", "two-cores")}


def layout_comparison(work: Path, lockstep_s: float, realtime_s: float, separate: dict[str, Any]) -> dict[str, Any]:
    """The Sec. IV run with separate node processes and with the observer, monitor and controller in one.

    ``lockstep``: RTF and the total CPU time per step (default scheduling) of ``separate`` (the facts of the
    headline lockstep run), composed, and composed pinned apart from lwr_sim (``two-cores``), each for
    ``lockstep_s``; ``realtime_default_scheduling``: the composed suite at 1 kHz (figures as
    ``realtime_default_scheduling``). A run that fails is reported with its reason.
    """
    from dcreact_ros.scenarios.runner import RunError

    lockstep: dict[str, Any] = {
        "separate": {"rtf": separate["rtf"], "cpu_us_per_step": cpu_per_step(separate)["total"]}
    }
    for key, (layout, placement) in LAYOUT_RUNS.items():
        try:
            _, facts = _suite_run(f"layout_{key}", work, lockstep_s, False, placement=placement, layout=layout)
            lockstep[key] = {"rtf": facts["rtf"], "cpu_us_per_step": cpu_per_step(facts)["total"]}
        except RunError as exc:
            lockstep[key] = {"rtf": None, "cpu_us_per_step": None, "error": str(exc).splitlines()[0]}
    try:
        realtime = _realtime_run("layout_composed_realtime", work, realtime_s, 0, layout="composed")
    except RunError as exc:
        realtime = {"error": str(exc).splitlines()[0]}
    return {"lockstep": lockstep, "realtime_default_scheduling": {"composed": realtime}}


def _bag_losses(bag_dir: Path, facts: dict[str, Any], rate_hz: float) -> tuple[int, dict]:
    """Messages the suite published that the bag lacks, for a run of ``facts`` (:func:`execute_run`'s).

    lwr_sim publishes one state per step (``steps`` + the initial one, consecutive stamps from t = 0 at
    ``rate_hz``), the controller one command per control cycle (``cycles``; its re-sends for repeated states
    carry a stamp already answered); both counters are read from their last ``/diagnostics`` status, taken
    after lwr_sim paused at the run's end. Where that status came late (a starved machine), the newest state
    the runner or the bag saw still proves every state before it published. A state stamp missing from the
    bag, or fewer distinct command stamps in the bag than the controller's cycles, is a loss. (In real time
    the controller may skip a state when it falls behind: ``states_not_answered`` counts those, which are
    not losses.)
    """
    diagnostics = facts["diagnostics"]
    stamps: dict[str, set[int]] = {"/joint_states": set(), "/torque_command": set()}
    for message in iter_messages(bag_dir, topics=list(stamps)):
        stamps[message.topic].add(message.publish_time_ns)
    states = len(stamps["/joint_states"])
    commands = len(stamps["/torque_command"])
    newest_s = max(facts.get("last_state_s") or 0.0, max(stamps["/joint_states"], default=0) * 1e-9)
    published_states = max(_int(diagnostics.get("lwr_sim", {}), "steps") + 1, round(newest_s * rate_hz) + 1)
    published_commands = _int(diagnostics.get("reaction_controller", {}), "cycles")
    missing_states = max(published_states - states, 0)
    missing_commands = max(published_commands - commands, 0)
    counts = {
        "states_published": published_states,
        "states": states,
        "commands_published": published_commands,
        "commands": commands,
        "missing_states": missing_states,
        "missing_commands": missing_commands,
        "states_not_answered": states - len(stamps["/torque_command"] & stamps["/joint_states"]),
        "statuses_settled": facts.get("statuses_settled"),
    }
    return missing_states + missing_commands, counts


def _int(values: dict[str, str], key: str) -> int:
    return int(float(values.get(key, "0") or 0))


def _latency(facts: dict[str, Any]) -> dict[str, Any]:
    """The latency histogram lwr_sim reports ('<=100:5,<=200:7,...') as a dict [µs bin → steps]."""
    text = facts["diagnostics"].get("lwr_sim", {}).get("latency_histogram_us", "")
    out: dict[str, int] = {}
    for entry in filter(None, text.split(",")):
        key, _, count = entry.rpartition(":")
        out[key] = int(count)
    return out


def floor_rate(pingpong_median_us: float) -> int:
    """The largest multiple of 100 Hz ≤ min(1000, 1e6 / (3 × the round-trip median)) (at least 100)."""
    return int(max(100, min(1000.0, 1e6 / (3.0 * pingpong_median_us)) // 100 * 100))


class _Responsiveness:
    """A process of its own, at normal priority, asks for a 10 ms sleep over and over: how late it wakes [ms].

    What a user's other programs see of the machine while the suite runs (a separate process: a thread
    of this one would measure this process's own GIL).
    """

    # Until its stdin closes: at the run's end, or with this process.
    _PROBE = (
        "import json, select, sys, time\n"
        "delays = []\n"
        "while not select.select([sys.stdin], [], [], 0)[0]:\n"
        "    start = time.perf_counter(); time.sleep(0.01); delays.append((time.perf_counter() - start - 0.01) * 1e3)\n"
        "delays = sorted(delays) or [float('nan')]\n"
        "print(json.dumps({'wakeup_delay_ms_median': delays[len(delays) // 2], 'wakeup_delay_ms_max': delays[-1]}))\n"
    )

    def __init__(self) -> None:
        self._proc = subprocess.Popen(
            [sys.executable, "-c", self._PROBE], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )

    def stop(self) -> dict[str, float]:
        import json

        try:
            out, _ = self._proc.communicate(input="", timeout=600)
            return json.loads(out)
        except (subprocess.TimeoutExpired, ValueError):
            self._proc.kill()
            return {"wakeup_delay_ms_median": float("nan"), "wakeup_delay_ms_max": float("nan")}


def _realtime_run(
    label: str, work: Path, duration: float, priority: int, rate_hz: float = 1000.0, **options: Any
) -> dict[str, Any]:
    """The Sec. IV run in real time at ``rate_hz`` for ``duration`` [s], with these further :class:`RunOptions`."""
    run = _sec4_plan(
        label, work, duration_s=duration, realtime=True, realtime_priority=priority, rate_hz=rate_hz, **options
    )
    watch = _Responsiveness()  # the run, its start-up and its end included
    try:
        facts = execute_run(run, progress=lambda line: None)
    finally:
        responsiveness = watch.stop()
    figures = _realtime_figures(facts, duration)
    figures["rate_hz"] = rate_hz
    figures["latency_histogram_us"] = _latency(facts)
    figures["realtime_priority"] = priority
    figures["responsiveness"] = responsiveness
    return figures


class BenchError(RuntimeError):
    """A section of the bench failed or was interrupted; ``partial`` is the document with every figure measured
    before it and ``failed`` = {``section``: its progress line, ``error``: what went wrong, ``work_dir``: where
    its runs' logs are}."""

    def __init__(self, partial: dict[str, Any]) -> None:
        failed = partial["failed"]
        super().__init__(f"failed in '{failed['section']}': {failed['error']}")
        self.partial = partial


def run_bench(config: BenchConfig | None = None, progress: Callable[[str], None] = print) -> dict[str, Any]:
    """Measure everything; returns the JSON document of ``dcreact bench``.

    Raises
    ------
    BenchError
        When a section fails (an exception of any kind) or is interrupted (Ctrl-C): it holds what was measured
        before, so that a run of many minutes is not lost to its last section.
    """
    config = config or BenchConfig()
    work = Path(config.work_dir or tempfile.mkdtemp(prefix="dcreact_bench_"))
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    result: dict[str, Any] = {
        "machine": machine_description(),
        "config": {k: v for k, v in vars(config).items() if k != "work_dir"},
    }
    section = "start"

    def announce(line: str) -> None:
        nonlocal section
        section = line.removesuffix(" ...")
        progress(line)

    try:
        _measure(config, work, result, announce)
    except (Exception, KeyboardInterrupt) as exc:
        # The work directory stays: its runs' node logs say what went wrong.
        result["failed"] = {"section": section, "error": f"{type(exc).__name__}: {exc}", "work_dir": str(work)}
        result["measured_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        raise BenchError(_finite(result)) from exc
    result["measured_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    if config.work_dir is None:
        shutil.rmtree(work, ignore_errors=True)
    return _finite(result)


def _measure(config: BenchConfig, work: Path, result: dict[str, Any], progress: Callable[[str], None]) -> None:
    """Every section of the bench in turn, each adding its figures to ``result`` as it ends."""
    from dcreact_ros.ros.pingpong import round_trips

    progress("control laws and observer ...")
    model = RobotModel.from_urdf(urdf_path())
    result["control_law_us"] = control_law_costs(model, config.law_calls)
    result["observer_us"] = observer_cost(model, config.law_calls)

    priority = config.realtime_priority
    figures, separate_lockstep = _floors_and_lockstep(config, work, progress)
    result.update(figures)
    rate = floor_rate(result["floor"]["pingpong_us"]["median"])
    progress(f"the message graph's floor in real time at {rate} Hz, {config.realtime_s:g} s, both schedulings ...")
    warmup = _graph_warmup_steps(rate, config.realtime_s)
    result["floor"]["realtime_graph"] = {
        "default": _graph_floor(config.realtime_s, warmup_steps=warmup, rate_hz=rate),
        "priority": _graph_floor(config.realtime_s, warmup_steps=warmup, rate_hz=rate, priority=priority),
    }
    result["floor"]["pingpong_priority_us"] = _stats(round_trips(config.pingpong_count, priority=priority))
    _, facts = _suite_run("lockstep", work, config.lockstep_s, realtime=False, priority=priority)
    result["lockstep_rtf"] = facts["rtf"]

    short = min(config.lockstep_s, 3.0)
    progress(f"full suite in lockstep per CPU placement and per executor, {short:g} s each ...")
    result["lockstep_rtf_by_placement"] = {
        placement: _suite_run(f"placement_{placement}", work, short, realtime=False, placement=placement)[1]["rtf"]
        for placement in PLACEMENTS
    }
    result["lockstep_rtf_by_executor"] = executor_comparison(work, short)
    progress(f"full suite in lockstep composed, {config.lockstep_s:g} s each, and composed in real time ...")
    result["layouts"] = layout_comparison(work, config.lockstep_s, config.realtime_s, separate_lockstep)

    progress(f"full suite in real time at 1 kHz, {config.realtime_s:g} s ...")
    result["realtime"] = _realtime_run("realtime", work, config.realtime_s, priority)
    result["realtime_default_scheduling"] = _realtime_run("realtime_default", work, config.realtime_s, 0)
    progress(f"full suite in real time at the floor rate, {rate} Hz, {config.realtime_s:g} s, both schedulings ...")
    result["realtime_floor_rate"] = _floor_rate_runs(config, work, rate)

    progress(f"bag and memory over {config.memory_s:g} s of the full suite in real time at {rate} Hz ...")
    period = max(config.memory_s / 60.0, 1.0)
    run = _sec4_plan(
        "memory", work, duration_s=config.memory_s, realtime=True, realtime_priority=priority, rate_hz=rate
    )
    facts = execute_run(run, progress=lambda line: None, rss_period_s=period)
    result["bag_dropped"], result["bag_counts"] = _bag_losses(run.bag_dir, facts, rate)
    result["bag_counts"]["rate_hz"] = rate
    result["bag_counts"]["incidents"] = incidents(facts)
    result["bag_counts"]["residuals"] = residuals_published(facts)
    growth: dict[str, float] = {}
    for name, samples in facts["rss_mb"].items():
        warm = [mb for t, mb in samples if t >= config.memory_warmup_s]
        if len(warm) >= 2:
            growth[name] = float(warm[-1] - warm[0])
    result["rss_growth_mb"] = growth
    result["rss_mb_final"] = {name: samples[-1][1] for name, samples in facts["rss_mb"].items() if samples}

    progress("dcreact run sim_sec4: its time outside the simulation ...")
    result["run_overhead"] = run_overhead(work / "sim_sec4", config.sim_sec4_duration_s)
    result["ratios"] = _ratios(result)
    if config.cpu_latency_us >= 0:
        result["cpu_latency_limit"] = cpu_latency_section(config, work / "cpu_latency", progress)
    if config.idle_poll:
        result["idle_poll"] = idle_poll_section(config, work / "idle_poll", rate, progress)


def idle_poll_section(config: BenchConfig, work: Path, rate_hz: int, progress: Callable[[str], None]) -> dict[str, Any]:
    """The real-time floor and real time at the floor rate again, every CPU kept from halting by a SCHED_IDLE busy
    process (:mod:`dcreact_ros.idle_poll`): the floors' pollers held by this process, the runs' by the controller
    (``dcreact run --idle-poll``).

    Parameters
    ----------
    config : BenchConfig
        The lengths of the runs and the priority option's priority.
    work : Path
        Where the section's runs leave their bags and logs.
    rate_hz : int
        The floor rate of the bench's main section, so that the two set side by side.
    progress : callable
        ``progress(line)`` for the user.

    Returns
    -------
    dict
        ``held`` (what the floors' pollers held, or why not), ``rate_hz``, ``floor.realtime_pingpong`` {``default``,
        ``priority``} and ``realtime_floor_rate`` {``default``, ``priority``}; without pollers only ``held``.
    """
    section: dict[str, Any] = {"rate_hz": rate_hz}
    with IdlePollers() as pollers:
        section["held"] = pollers.hold()
        if not pollers.cpus:
            progress(f"no section with idle polling: {section['held']}")
            return section
        progress(f"with idle polling: the real-time floor at {rate_hz} Hz, {config.realtime_s:g} s each ...")
        section["floor"] = {"realtime_pingpong": _realtime_floors(config, rate_hz)}
    progress(f"with idle polling: real time at {rate_hz} Hz, {config.realtime_s:g} s, both schedulings ...")
    section["realtime_floor_rate"] = _floor_rate_runs(config, work, rate_hz, idle_poll=True)
    return section


def cpu_latency_section(config: BenchConfig, work: Path, progress: Callable[[str], None]) -> dict[str, Any]:
    """The floors, the trivial pair, the lockstep suite and real time at the floor rate, again under a CPU latency
    limit, with their ratios to this section's own floor.

    Parameters
    ----------
    config : BenchConfig
        The lengths of the runs, and ``cpu_latency_us`` [µs]: the limit, held by this process for the section
        (machine-wide, as ``--cpu-latency-us`` holds it from the loop's nodes).
    work : Path
        Where the section's runs leave their bags and logs.
    progress : callable
        ``progress(line)`` for the user.

    Returns
    -------
    dict
        The ``cpu_latency_limit`` section of the bench document (see the module docstring).
    """
    section: dict[str, Any] = {"limit_us": config.cpu_latency_us}
    with CpuLatencyHold() as hold:
        section["held"] = hold.hold(config.cpu_latency_us)
        if hold.limit_us is None:
            progress(f"no section under a CPU latency limit: {section['held']}")
            return section

        def limited(line: str) -> None:
            progress(f"under the CPU latency limit of {config.cpu_latency_us} µs: {line}")

        section.update(_floors_and_lockstep(config, work, limited)[0])
        rate = floor_rate(section["floor"]["pingpong_us"]["median"])
        limited(f"real time at the floor rate, {rate} Hz, {config.realtime_s:g} s, both schedulings ...")
        section["realtime_floor_rate"] = _floor_rate_runs(config, work, rate)
        limited(
            f"the same with the priority option and the controller on a core of its own, {config.realtime_s:g} s ..."
        )
        section["realtime_floor_rate"]["priority_controller_own_core"] = _realtime_run(
            "floor_priority_own_core", work, config.realtime_s, config.realtime_priority, rate, placement=OWN_CORE
        )
    p99 = section["realtime_floor_rate"]["priority"]["latency_us"]["p99"]
    section["ratios"] = {
        **_step_ratios(section),
        "floor_rate_p99_over_pingpong_p99": p99 / section["floor"]["pingpong_us"]["p99"] if np.isfinite(p99) else None,
    }
    return section


def _floors_and_lockstep(
    config: BenchConfig, work: Path, progress: Callable[[str], None]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The floors (``floor`` {``pingpong_us``, ``simulated_pingpong_us``, ``realtime_pingpong``, ``graph``}), the
    trivial pair and the full suite in lockstep under default scheduling (its RTF and CPU per step): the figures, and
    that run's facts."""
    from dcreact_ros.ros.pingpong import round_trips

    progress("the floor: JointState round trips between two processes ...")
    figures: dict[str, Any] = {
        "floor": {
            "pingpong_us": _stats(round_trips(config.pingpong_count)),
            "simulated_pingpong_us": _stats(round_trips(config.pingpong_count, simulate=True)),
        }
    }
    rate = floor_rate(figures["floor"]["pingpong_us"]["median"])
    progress(f"the real-time floor: the round trip on a wall clock at {rate} Hz, {config.realtime_s:g} s each ...")
    figures["floor"]["realtime_pingpong"] = _realtime_floors(config, rate)
    figures["cpus"] = len(os.sched_getaffinity(0))
    progress("lwr_sim in lockstep with a trivial controller ...")
    figures["lockstep_trivial_controller_steps_per_s"] = trivial_controller_step_rate(min(config.lockstep_s, 5.0) + 1.0)
    progress("the message graph's floor: the suite's processes in lockstep, their nodes' work taken out ...")
    duration = min(config.lockstep_s, 5.0) + 1.0
    figures["floor"]["graph"] = _graph_floor(duration, warmup_steps=_graph_warmup_steps(1000.0, duration))
    progress(f"full suite in lockstep, {config.lockstep_s:g} s of simulated time ...")
    _, lockstep = _suite_run("lockstep_default", work, config.lockstep_s, realtime=False)
    figures["lockstep_rtf_default_scheduling"] = lockstep["rtf"]
    figures["lockstep_cpu_us_per_step"] = cpu_per_step(lockstep)
    return figures, lockstep


def _realtime_floors(config: BenchConfig, rate_hz: int) -> dict[str, Any]:
    """The bare round trip on a wall clock at ``rate_hz``, with default scheduling and with the priority option."""
    from dcreact_ros.ros.pingpong import realtime_round_trips

    return {
        "default": realtime_round_trips(rate_hz, config.realtime_s),
        "priority": realtime_round_trips(rate_hz, config.realtime_s, config.realtime_priority),
    }


def _floor_rate_runs(config: BenchConfig, work: Path, rate_hz: int, **options: Any) -> dict[str, Any]:
    """The full suite in real time at ``rate_hz``, with default scheduling and with the priority option, with these
    further :class:`RunOptions`."""
    return {
        "default": _realtime_run("floor_default", work, config.realtime_s, 0, rate_hz, **options),
        "priority": _realtime_run(
            "floor_priority", work, config.realtime_s, config.realtime_priority, rate_hz, **options
        ),
    }


def _graph_floor(duration_s: float, **options: Any) -> dict[str, Any]:
    """:func:`dcreact_ros.ros.graph_floor.graph_round`, or ``{"error": ...}`` when it fails: a floor that could not
    be measured leaves the rest of the run to be measured (its rows then show dashes)."""
    from dcreact_ros.ros.graph_floor import graph_round

    try:
        return graph_round(duration_s, **options)
    except RuntimeError as exc:
        return {"error": str(exc).splitlines()[0]}


def _graph_warmup_steps(rate_hz: float, duration_s: float) -> int:
    """The message graph's floor's warm-up before a run of ``duration_s`` [s] at about ``rate_hz`` [Hz]: 1000 steps,
    or a fifth of the run if shorter (the smoke bench's, beside the other tests of ``make test``)."""
    return int(min(1000, round(rate_hz * duration_s / 5)))


def _stats(samples: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(samples)), "p99": float(np.percentile(samples, 99)), "count": int(samples.size)}


def run_overhead(out: Path, duration_s: float | None) -> dict[str, float]:
    """``dcreact run sim_sec4`` (every run, the report too): wall time, and the share outside the simulation."""
    from dcreact_ros.scenarios.report import report_runs

    options = RunOptions(duration_s=duration_s)
    start = time.monotonic()
    planned = plan_runs("sim_sec4", out, options)
    facts = execute_runs(planned, progress=lambda line: None)
    report_runs(planned, facts, out, progress=lambda line: None)
    wall = time.monotonic() - start
    phases = [f["phases_s"] for f in facts]
    running = sum(p["running"] for p in phases)
    startup = sum(p["startup"] for p in phases)
    closing = sum(p["closing"] for p in phases)
    return {
        "runs": len(planned),
        "wall_s": wall,
        "startup_s": startup,
        "running_s": running,
        "closing_s": closing,
        "report_s": wall - startup - running - closing,
        "overhead_fraction": (startup + closing) / wall,
    }


def _ratios(result: dict[str, Any]) -> dict[str, float | None]:
    trivial = result["lockstep_trivial_controller_steps_per_s"]
    composed = result["layouts"]["lockstep"]["composed_two_cores"]
    p99 = result["realtime"]["latency_us"]["p99"]
    return {
        **_step_ratios(result),
        "suite_over_trivial_rtf_composed": _over_trivial(composed["rtf"], trivial),
        "suite_cpu_bound_over_trivial_rtf_composed": _over_trivial(
            _cpu_bound_rtf(result["cpus"], composed["cpu_us_per_step"]), trivial
        ),
        "realtime_p99_over_pingpong_p99": p99 / result["floor"]["pingpong_us"]["p99"] if np.isfinite(p99) else None,
    }


def _step_ratios(result: dict[str, Any]) -> dict[str, float | None]:
    """The ratios of ``result``'s trivial pair, physics' floor and lockstep suite to its own floor."""
    floor = result["floor"]["pingpong_us"]
    trivial = result["lockstep_trivial_controller_steps_per_s"]
    cpu_bound = _cpu_bound_rtf(result["cpus"], result["lockstep_cpu_us_per_step"]["total"])
    return {
        "trivial_step_over_pingpong": (1e6 / trivial) / floor["median"] if trivial else None,
        "simulated_pingpong_over_pingpong": result["floor"]["simulated_pingpong_us"]["median"] / floor["median"],
        "suite_over_trivial_rtf": _over_trivial(result["lockstep_rtf_default_scheduling"], trivial),
        "suite_cpu_bound_over_trivial_rtf": _over_trivial(cpu_bound, trivial),
        "graph_floor_over_trivial_rtf": _over_trivial((result["floor"].get("graph") or {}).get("rtf"), trivial),
    }


def _over_trivial(rtf: float | None, trivial_steps_per_s: float) -> float | None:
    """``rtf`` over the trivial pair's (its steps per second at 1 kHz, a step being 1 ms of simulated time)."""
    return rtf / (trivial_steps_per_s / 1000.0) if rtf is not None and trivial_steps_per_s else None


def _cpu_bound_rtf(cpus: int, cpu_us_per_step: float | None) -> float | None:
    """The most simulated seconds per wall second that ``cpus`` CPUs allow a lockstep run at 1 kHz which needs
    ``cpu_us_per_step`` [µs] of CPU time per 1-ms step: every CPU busy with it all the time, none waiting (None
    when that CPU time is unknown)."""
    return cpus * 1000.0 / cpu_us_per_step if cpu_us_per_step and cpu_us_per_step > 0 else None


def _finite(value: Any) -> Any:
    """JSON has no NaN: unmeasured figures become null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
