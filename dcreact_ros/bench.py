"""``dcreact bench``: how fast the core is, and how the whole suite keeps a 1 kHz loop.

Figures (all measured on the machine the command runs on; see BENCHMARKS.md for the method):

* ``control_law_us``: per task strategy, the median and p99 of one control cycle in REACTION
  (validation, dynamics terms, law, profile, limiter) next to ``floor_us``, the bare
  Pinocchio calls the law needs, and their ratio;
* ``observer_us``: one momentum-observer update;
* ``lockstep_rtf``: simulated seconds per wall second of the full suite (lwr_sim, observer,
  monitor, controller, recorder as processes) in lockstep at 1 kHz;
* ``realtime``: the full suite with lwr_sim stepping on a 1 kHz wall clock: the fraction of
  cycles whose command missed its step, and the loop latency from publishing a state to
  receiving its command (measured inside lwr_sim). lwr_sim and the controller run under
  SCHED_FIFO (``realtime_priority``, as a 1 kHz robot PC would); ``realtime_default_scheduling``
  and ``lockstep_rtf_default_scheduling`` are the same without it;
* ``lockstep_rtf_by_executor``: ``lockstep_rtf`` (default scheduling) with each executor:
  rclpy's SingleThreadedExecutor, its experimental EventsExecutor and our WaitSetExecutor;
* ``bag_dropped``: states and commands published in that run but missing from its bag;
* ``rss_growth_mb``: resident-memory growth of every process over the memory run.
"""

from __future__ import annotations

import os
import platform
import shutil
import signal
import subprocess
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
from dcreact_ros.joint_state import header_stamp_ns
from dcreact_ros.perf import control_law_costs, observer_cost
from dcreact_ros.resources import urdf_path
from dcreact_ros.scenarios.runner import RunOptions, execute_run, plan_runs

__all__ = ["BenchConfig", "machine_description", "run_bench"]


@dataclass
class BenchConfig:
    """Lengths of the benchmark runs."""

    law_calls: int = 20_000
    lockstep_s: float = 10.0
    realtime_s: float = 30.0
    memory_s: float = 300.0
    memory_warmup_s: float = 20.0
    realtime_priority: int = 40
    work_dir: Path | None = None

    @classmethod
    def quick(cls) -> BenchConfig:
        """A smoke run: every figure, measured for seconds instead of minutes (not for BENCHMARKS.md)."""
        return cls(law_calls=2_000, lockstep_s=0.5, realtime_s=2.0, memory_s=6.0, memory_warmup_s=2.0)


def _realtime_figures(facts: dict[str, Any], duration: float) -> dict[str, Any]:
    sim = facts["diagnostics"].get("lwr_sim", {})
    steps = max(_int(sim, "steps"), 1)
    return {
        "rate_hz": 1000,
        "duration_s": duration,
        "steps": steps,
        "late_fraction": _int(sim, "late") / steps,
        "missed_fraction": _int(sim, "missed") / steps,
        "latency_us": {
            "median": float(sim.get("latency_us_median", "nan")),
            "p99": float(sim.get("latency_us_p99", "nan")),
            "samples": _int(sim, "latency_samples"),
        },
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
    label: str, work: Path, duration: float, realtime: bool, priority: int = 0, rss_period_s: float = 0.0
) -> tuple:
    """The Sec. IV projected run of the full suite, for ``duration`` seconds."""
    options = RunOptions(strategies=["projected"], duration_s=duration, realtime=realtime, realtime_priority=priority)
    run = plan_runs("sim_sec4", work / label, options)[0]
    facts = execute_run(run, progress=lambda line: None, rss_period_s=rss_period_s)
    return run, facts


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


def _bag_losses(bag_dir: Path, diagnostics: dict[str, dict[str, str]]) -> tuple[int, dict[str, int]]:
    """Messages the suite published that the bag lacks.

    lwr_sim publishes one state per 1 ms step (``steps`` + the initial one, consecutive stamps), the
    controller counts the commands it published (``commands``); both counters are read from their
    last ``/diagnostics`` status, taken after lwr_sim paused at the run's end. A state missing from
    the 1 ms sequence, or fewer commands in the bag than the controller published, is a loss.
    (In real time the controller may skip a state when it falls behind: ``states_not_answered``
    counts those, which are not losses.)
    """
    stamps: dict[str, set[int]] = {"/joint_states": set(), "/torque_command": set()}
    recorded_commands = 0
    for message in iter_messages(bag_dir, topics=list(stamps)):
        stamps[message.topic].add(message.publish_time_ns)
        recorded_commands += message.topic == "/torque_command"
    states = len(stamps["/joint_states"])
    published_states = _int(diagnostics.get("lwr_sim", {}), "steps") + 1
    published_commands = _int(diagnostics.get("reaction_controller", {}), "commands")
    missing_states = max(published_states - states, 0)
    missing_commands = max(published_commands - recorded_commands, 0)
    counts = {
        "states_published": published_states,
        "states": states,
        "commands_published": published_commands,
        "commands": recorded_commands,
        "missing_states": missing_states,
        "missing_commands": missing_commands,
        "states_not_answered": states - len(stamps["/torque_command"] & stamps["/joint_states"]),
    }
    return missing_states + missing_commands, counts


def _int(values: dict[str, str], key: str) -> int:
    return int(float(values.get(key, "0") or 0))


def run_bench(config: BenchConfig | None = None, progress: Callable[[str], None] = print) -> dict[str, Any]:
    """Measure everything; returns the JSON document of ``dcreact bench``."""
    config = config or BenchConfig()
    work = Path(config.work_dir or tempfile.mkdtemp(prefix="dcreact_bench_"))
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    model = RobotModel.from_urdf(urdf_path())
    result: dict[str, Any] = {
        "machine": machine_description(),
        "config": {k: v for k, v in vars(config).items() if k != "work_dir"},
    }
    progress("control laws and observer ...")
    result["control_law_us"] = control_law_costs(model, config.law_calls)
    result["observer_us"] = observer_cost(model, config.law_calls)

    priority = config.realtime_priority
    progress("lwr_sim in lockstep with a trivial controller ...")
    result["lockstep_trivial_controller_steps_per_s"] = trivial_controller_step_rate(
        min(config.lockstep_s, 5.0) + 1.0, priority
    )
    progress(f"full suite in lockstep, {config.lockstep_s:g} s of simulated time ...")
    _, facts = _suite_run("lockstep", work, config.lockstep_s, realtime=False, priority=priority)
    result["lockstep_rtf"] = facts["rtf"]
    _, facts = _suite_run("lockstep_default", work, config.lockstep_s, realtime=False)
    result["lockstep_rtf_default_scheduling"] = facts["rtf"]

    executor_s = min(config.lockstep_s, 3.0)
    progress(f"full suite in lockstep per executor, {executor_s:g} s each ...")
    result["lockstep_rtf_by_executor"] = executor_comparison(work, executor_s)

    progress(f"full suite in real time at 1 kHz, {config.realtime_s:g} s ...")
    run, facts = _suite_run("realtime", work, config.realtime_s, realtime=True, priority=priority)
    result["realtime"] = _realtime_figures(facts, config.realtime_s)
    result["realtime"]["realtime_priority"] = priority
    result["bag_dropped"], result["bag_counts"] = _bag_losses(run.bag_dir, facts["diagnostics"])

    short = min(config.realtime_s, 10.0)
    progress(f"the same with default scheduling, {short:g} s ...")
    _, facts_default = _suite_run("realtime_default", work, short, realtime=True)
    result["realtime_default_scheduling"] = _realtime_figures(facts_default, short)

    progress(f"memory over {config.memory_s:g} s of the full suite at 1 kHz ...")
    period = max(config.memory_s / 60.0, 1.0)
    _, facts = _suite_run("memory", work, config.memory_s, realtime=True, priority=priority, rss_period_s=period)
    growth: dict[str, float] = {}
    for name, samples in facts["rss_mb"].items():
        warm = [mb for t, mb in samples if t >= config.memory_warmup_s]
        if len(warm) >= 2:
            growth[name] = float(warm[-1] - warm[0])
    result["rss_growth_mb"] = growth
    result["rss_mb_final"] = {name: samples[-1][1] for name, samples in facts["rss_mb"].items() if samples}
    result["measured_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    if config.work_dir is None:
        shutil.rmtree(work, ignore_errors=True)
    return _finite(result)


def _finite(value: Any) -> Any:
    """JSON has no NaN: unmeasured figures become null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
