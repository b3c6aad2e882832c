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
  receiving its command (measured inside lwr_sim);
* ``bag_dropped``: states and commands published in that run but missing from its bag;
* ``rss_growth_mb``: resident-memory growth of every process over the memory run.
"""

from __future__ import annotations

import os
import platform
import shutil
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
    work_dir: Path | None = None

    @classmethod
    def quick(cls) -> BenchConfig:
        """A smoke run: every figure, measured for seconds instead of minutes (not for BENCHMARKS.md)."""
        return cls(law_calls=2_000, lockstep_s=0.5, realtime_s=2.0, memory_s=6.0, memory_warmup_s=2.0)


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


def _unique_stamps(bag_dir: Path, topic: str) -> int:
    return len({m.publish_time_ns for m in iter_messages(bag_dir, topics=[topic])})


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

    progress(f"full suite in lockstep, {config.lockstep_s:g} s of simulated time ...")
    _, facts = _suite_run("lockstep", work, config.lockstep_s, realtime=False)
    result["lockstep_rtf"] = facts["rtf"]

    progress(f"full suite in real time at 1 kHz, {config.realtime_s:g} s ...")
    run, facts = _suite_run("realtime", work, config.realtime_s, realtime=True)
    sim = facts["diagnostics"].get("lwr_sim", {})
    steps = max(_int(sim, "steps"), 1)
    result["realtime"] = {
        "rate_hz": 1000,
        "duration_s": config.realtime_s,
        "steps": steps,
        "late_fraction": _int(sim, "late") / steps,
        "missed_fraction": _int(sim, "missed") / steps,
        "latency_us": {
            "median": float(sim.get("latency_us_median", "nan")),
            "p99": float(sim.get("latency_us_p99", "nan")),
            "samples": _int(sim, "latency_samples"),
        },
    }
    # Published vs recorded, by unique stamp: every state lwr_sim stepped to (plus the initial one),
    # and every command the controller computed.
    controller = facts["diagnostics"].get("reaction_controller", {})
    published = {"/joint_states": steps + 1, "/torque_command": _int(controller, "commands")}
    recorded = {topic: _unique_stamps(run.bag_dir, topic) for topic in published}
    result["bag_dropped"] = int(sum(max(published[t] - recorded[t], 0) for t in published))
    result["bag_counts"] = {"published": published, "recorded": recorded}

    progress(f"memory over {config.memory_s:g} s of the full suite at 1 kHz ...")
    period = max(config.memory_s / 60.0, 1.0)
    _, facts = _suite_run("memory", work, config.memory_s, realtime=True, rss_period_s=period)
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
