"""`dcreact bench` runs from the installed command and writes every figure (a smoke run, no timing asserted)."""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import pytest
from helpers.ros import BIN

from dcreact_ros.bench import floor_rate
from dcreact_ros.cpu_latency import DEVICE, current_limit_us
from dcreact_ros.scenarios.runner import MAX_NICENESS, REALTIME_RECORDER_NICENESS, RunOptions, plan_runs


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def test_bench_quick_writes_every_figure(tmp_path: Path) -> None:
    limit_before = current_limit_us()
    out = tmp_path / "bench.json"
    result = subprocess.run(
        [str(BIN / "dcreact"), "bench", "--quick", "--out", str(out), "--work-dir", str(tmp_path / "work")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    doc = json.loads(out.read_text())
    assert "cores" in doc["machine"]
    for strategy in ("projected", "unprojected", "projected_exact"):
        entry = doc["control_law_us"][strategy]
        assert all(_number(entry[k]) and entry[k] > 0 for k in ("median", "p99", "floor_us", "ratio"))
        assert entry["ratio"] == entry["median"] / entry["floor_us"]
        assert entry["p99"] >= entry["median"]
    assert _number(doc["observer_us"]["median"])
    assert _number(doc["lockstep_rtf"]) and doc["lockstep_rtf"] > 0
    for key in ("pingpong_us", "pingpong_priority_us", "simulated_pingpong_us"):
        floor = doc["floor"][key]
        assert floor["count"] == 200 and 0 < floor["median"] <= floor["p99"]
    rate = doc["realtime_floor_rate"]["default"]["rate_hz"]
    # The real-time floor: the bare round trip on a wall clock at the floor rate, under either scheduling.
    bare = doc["floor"]["realtime_pingpong"]
    assert set(bare) == {"default", "priority"}
    assert bare["default"]["realtime_priority"] == 0 and bare["default"]["scheduling"] == "default scheduling"
    if os.geteuid() == 0:  # CI: root may use SCHED_FIFO
        assert bare["priority"]["realtime_priority"] == 40, bare["priority"]["scheduling"]
        assert bare["priority"]["scheduling"].startswith("SCHED_FIFO priority 40")
    else:
        assert bare["priority"]["realtime_priority"] == 40 or "refused" in bare["priority"]["scheduling"]
    for realtime in bare.values():
        assert realtime["rate_hz"] == rate and realtime["duration_s"] == 1.0
        assert 0.0 <= realtime["late_fraction"] <= 1.0 and realtime["steps"] > 50
        assert realtime["latency_us"]["samples"] == realtime["steps"] + 1  # every ping, the first tick's too
        assert sum(realtime["latency_histogram_us"].values()) == realtime["latency_us"]["samples"]
    for realtime in (doc["realtime"], doc["realtime_default_scheduling"], *doc["realtime_floor_rate"].values()):
        assert realtime["duration_s"] == 1.0
        assert 0.0 <= realtime["late_fraction"] <= 1.0
        assert realtime["steps"] > 50
        latency = realtime["latency_us"]
        assert latency["samples"] > 0 and 0.0 <= latency["never_fraction"] <= 1.0
        # A step whose command never came counts as "never" (infinite): when more than half did (a loaded
        # machine, seen beside a CPU hog and a second test process), the median is "never", written as null.
        median = latency["median"]
        assert (_number(median) and median > 0) or (median is None and latency["never_fraction"] >= 0.5), latency
        # Every step's latency is recorded, the late ones too: the histogram holds them all.
        assert sum(realtime["latency_histogram_us"].values()) == min(latency["samples"], 1 << 17)
        assert _number(realtime["responsiveness"]["wakeup_delay_ms_max"])
    assert doc["realtime"]["rate_hz"] == 1000
    assert rate % 100 == 0 and 100 <= rate <= 1000
    assert rate == doc["realtime_floor_rate"]["priority"]["rate_hz"] == doc["bag_counts"]["rate_hz"]
    assert set(doc["lockstep_rtf_by_placement"]) == {"none", "same-core", "two-cores", "controller-own-core"}
    assert all(_number(v) and v > 0 for v in doc["lockstep_rtf_by_placement"].values())
    layouts = doc["layouts"]
    assert set(layouts["lockstep"]) == {"separate", "composed", "composed_two_cores"}
    assert all(_number(r["rtf"]) and r["rtf"] > 0 and r["cpu_us_per_step"] > 0 for r in layouts["lockstep"].values())
    composed_realtime = layouts["realtime_default_scheduling"]["composed"]
    assert composed_realtime["steps"] > 50 and set(composed_realtime["cpu_us_per_step"]) == {
        "lwr_sim",
        "reaction_stack",
        "bag_recorder",
        "total",
    }
    overhead = doc["run_overhead"]
    assert overhead["runs"] == len(plan_runs("sim_sec4", tmp_path / "plan", RunOptions()))
    assert 0.0 < overhead["overhead_fraction"] < 1.0
    assert overhead["startup_s"] + overhead["running_s"] + overhead["closing_s"] <= overhead["wall_s"]
    assert set(doc["ratios"]) == {
        "trivial_step_over_pingpong",
        "simulated_pingpong_over_pingpong",
        "graph_floor_over_trivial_rtf",
        "suite_over_trivial_rtf",
        "suite_cpu_bound_over_trivial_rtf",
        "suite_over_trivial_rtf_composed",
        "suite_cpu_bound_over_trivial_rtf_composed",
        "realtime_p99_over_pingpong_p99",
    }
    # The most the CPUs allow: the suite's RTF were every CPU busy with it all the time, over the trivial pair's.
    assert doc["cpus"] == len(os.sched_getaffinity(0))
    trivial_rtf = doc["lockstep_trivial_controller_steps_per_s"] / 1000.0
    for key, cpu in (
        ("suite_cpu_bound_over_trivial_rtf", doc["lockstep_cpu_us_per_step"]["total"]),
        ("suite_cpu_bound_over_trivial_rtf_composed", layouts["lockstep"]["composed_two_cores"]["cpu_us_per_step"]),
    ):
        assert doc["ratios"][key] == pytest.approx(doc["cpus"] * 1000.0 / cpu / trivial_rtf, rel=1e-12), key
    assert all(v is None or _number(v) for v in doc["ratios"].values())
    simulated = doc["floor"]["simulated_pingpong_us"]["median"]
    assert doc["ratios"]["simulated_pingpong_over_pingpong"] == simulated / doc["floor"]["pingpong_us"]["median"]
    # The message graph's floor: the five stand-ins in lockstep, the simulator's with the physics.
    graph = doc["floor"]["graph"]
    assert (
        graph["simulate"] is True
        and graph["steps"] > 50
        and set(graph["cpu_us_per_step"]) == {*doc["lockstep_cpu_us_per_step"]}
    ), graph
    assert doc["ratios"]["graph_floor_over_trivial_rtf"] == pytest.approx(graph["rtf"] / trivial_rtf, rel=1e-12)
    # ... and on a wall clock at the floor rate, under either scheduling.
    realtime_graph = doc["floor"]["realtime_graph"]
    assert set(realtime_graph) == {"default", "priority"}
    for kind, run in realtime_graph.items():
        assert run["rate_hz"] == rate and run["steps"] > 50 and 0.0 <= run["late_fraction"] <= 1.0, (kind, run)
    assert realtime_graph["priority"]["realtime_priority"] == (40 if os.geteuid() == 0 else 0)
    # The recorder (and its stand-in) niced in real time under default scheduling only, every thread of its process;
    # every other process at the niceness it inherits from this one.
    base = os.nice(0)
    for key, runs in (
        ("realtime", (doc["realtime"], composed_realtime, doc["realtime_default_scheduling"])),
        ("floor rate", tuple(doc["realtime_floor_rate"].values())),
        ("graph", tuple(realtime_graph.values())),
    ):
        for run, niced in zip(runs, (False, True, True) if key == "realtime" else (True, False), strict=True):
            recorder = min(base + REALTIME_RECORDER_NICENESS, MAX_NICENESS) if niced else base
            others = {name: values for name, values in run["niceness"].items() if name != "bag_recorder"}
            assert run["niceness"]["bag_recorder"] == [recorder], (key, run["niceness"])
            assert others and all(values == [base] for values in others.values()), (key, run["niceness"])
    assert isinstance(doc["bag_dropped"], int) and doc["bag_dropped"] >= 0
    counts = doc["bag_counts"]
    assert counts["states"] > 100 and counts["commands"] > 100, counts
    assert counts["states_published"] >= counts["states"] - 1 and counts["commands_published"] > 100, counts
    assert isinstance(counts["statuses_settled"], bool)
    assert doc["bag_dropped"] == counts["missing_states"] + counts["missing_commands"]
    assert _number(doc["lockstep_rtf_default_scheduling"])
    by_executor = doc["lockstep_rtf_by_executor"]
    assert set(by_executor) == {"waitset", "single", "events"}
    # rclpy's EventsExecutor too, since the callbacks taking the message info are wrapped for it (with_message_info).
    assert all(_number(by_executor[kind]["rtf"]) for kind in ("waitset", "single", "events")), by_executor
    assert all(_number(e["rtf"]) or e["error"] for e in by_executor.values())
    assert (
        _number(doc["lockstep_trivial_controller_steps_per_s"]) and doc["lockstep_trivial_controller_steps_per_s"] > 10
    )
    processes = {"lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller", "bag_recorder"}
    memory_fault_s = doc["bag_counts"]["incidents"]["controller_fault_s"]
    if memory_fault_s is None:
        assert set(doc["rss_growth_mb"]) == processes
    else:
        # On a loaded machine (make test runs a CPU hog beside it) the observer can fall half a second behind the
        # real-time loop, and the controller faults, which ends the run: the growth of a run that short may be
        # unknown, and the report says why (below).
        assert memory_fault_s > 0 and set(doc["rss_growth_mb"]) <= processes, (memory_fault_s, doc["rss_growth_mb"])
    assert all(_number(v) for v in doc["rss_growth_mb"].values())
    # What went wrong besides late steps, counted for every real-time run of the suite (how much of it a quick run
    # has depends on the machine's load, so only the counts' presence and form are asserted here).
    runs = [doc["realtime"], doc["realtime_default_scheduling"], *doc["realtime_floor_rate"].values()]
    for incidents in [run["incidents"] for run in runs] + [doc["bag_counts"]["incidents"]]:
        assert set(incidents) == {
            "controller_fault_s",
            "watchdog_trips",
            "safety_stops",
            "observer_reseeds",
            "residual_delay_max_ms",
        }
        assert incidents["controller_fault_s"] is None or _number(incidents["controller_fault_s"]), incidents
        assert all(isinstance(incidents[k], int) and incidents[k] >= 0 for k in incidents if k != "controller_fault_s")
    # The observer's residuals of every real-time run: published, and skipped as the older ones of a batch.
    for run in [*runs, doc["bag_counts"]]:
        residuals = run["residuals"]
        assert set(residuals) == {"published", "skipped"}, residuals
        assert residuals["published"] > 0 and residuals["skipped"] >= 0, residuals
    # Where the cores go: the CPU time of every process per step, lockstep and real time, with their total.
    for cpu in (doc["lockstep_cpu_us_per_step"], doc["realtime"]["cpu_us_per_step"]):
        assert set(cpu) == {*processes, "total"}, cpu
        assert all(_number(v) and v > 0 for v in cpu.values()), cpu
        assert cpu["total"] == pytest.approx(sum(v for name, v in cpu.items() if name != "total"))
    # The section under the CPU latency limit (0 µs): held as root (CI), refused otherwise, with its own floor.
    section = doc["cpu_latency_limit"]
    writable = os.access(DEVICE, os.W_OK)
    assert writable or os.geteuid() != 0 or not DEVICE.exists(), "root may write the PM QoS device"
    assert section["limit_us"] == 0
    if writable:
        assert section["held"] == "CPU latency limit 0 µs held (idle CPUs poll)", section["held"]
        assert all(section["floor"][key]["count"] == 200 for key in ("pingpong_us", "simulated_pingpong_us"))
        assert all(run["steps"] > 50 for run in section["floor"]["realtime_pingpong"].values())
        assert _number(section["lockstep_rtf_default_scheduling"]) and section["lockstep_rtf_default_scheduling"] > 0
        assert set(section["lockstep_cpu_us_per_step"]) == {*processes, "total"}
        assert set(section["realtime_floor_rate"]) == {"default", "priority", "priority_controller_own_core"}
        for realtime in section["realtime_floor_rate"].values():
            assert realtime["steps"] > 50 and 0.0 <= realtime["late_fraction"] <= 1.0
            assert realtime["rate_hz"] == floor_rate(section["floor"]["pingpong_us"]["median"])
        assert set(section["ratios"]) == {
            "trivial_step_over_pingpong",
            "simulated_pingpong_over_pingpong",
            "graph_floor_over_trivial_rtf",
            "suite_over_trivial_rtf",
            "suite_cpu_bound_over_trivial_rtf",
            "floor_rate_p99_over_pingpong_p99",
        }
        p99 = section["realtime_floor_rate"]["priority"]["latency_us"]["p99"]
        expected = None if p99 is None else p99 / section["floor"]["pingpong_us"]["p99"]
        assert section["ratios"]["floor_rate_p99_over_pingpong_p99"] == expected
    else:
        assert "refused" in section["held"] and "floor" not in section, section
    assert current_limit_us() == limit_before, "the bench's process has ended: its limit with it"
    # The section with a SCHED_IDLE busy process on each CPU (no root needed): at the main section's floor rate.
    idle = doc["idle_poll"]
    assert idle["held"].startswith("idle polling held on CPU"), idle["held"]
    assert idle["rate_hz"] == floor_rate(doc["floor"]["pingpong_us"]["median"])
    assert all(run["steps"] > 50 for run in idle["floor"]["realtime_pingpong"].values())
    assert set(idle["realtime_floor_rate"]) == {"default", "priority"}
    for realtime in idle["realtime_floor_rate"].values():
        assert (
            realtime["steps"] > 50
            and 0.0 <= realtime["late_fraction"] <= 1.0
            and realtime["rate_hz"] == idle["rate_hz"]
        )
    for label in ("floor_default", "floor_priority"):  # the runs' pollers are the controller's
        log = (tmp_path / "work" / "idle_poll" / label / "projected" / "logs" / "reaction_controller.log").read_text()
        assert "idle poll: idle polling held on CPU" in log, log[-2000:]
    report = subprocess.run(
        [str(BIN / "dcreact"), "bench", "--markdown", str(out)], capture_output=True, text=True, timeout=60
    )
    assert report.returncode == 0, report.stderr
    # The physics' and the real-time floors are reported, not judged; idle polling adds its floor-rate runs and the
    # priority option's row.
    judged = 8 + (6 if writable else 0) + 3
    assert report.stdout.count("| met |") + report.stdout.count("| **not met** |") == judged
    assert "| composed, pinned apart from lwr_sim (two-cores) |" in report.stdout
    assert "Latency of every step, floor rate, priority option" in report.stdout
    assert report.stdout.count("| the real-time floor: ") == 2 + (2 if writable else 0) + 2
    assert "Latency of every step, floor rate, priority option, idle CPUs kept busy" in report.stdout
    assert report.stdout.count("| the most the CPUs allow ") == 2 + (1 if writable else 0)
    assert report.stdout.count("| the message graph's floor: ") == 1 + (1 if writable else 0)
    assert report.stdout.count("| the message graph's real-time floor: ") == 2
    bag_row = next(line for line in report.stdout.splitlines() if line.startswith("| bag of a "))
    assert ("the controller went to FAULT at t = " in bag_row) == (memory_fault_s is not None), bag_row
    assert "CPU time per step of each process" in report.stdout and "| bag_recorder |" in report.stdout
    # The runs it measured left their bags and logs where asked.
    assert (tmp_path / "work" / "realtime" / "projected" / "bag" / "metadata.yaml").is_file()


def test_bench_refuses_bad_lengths(tmp_path: Path) -> None:
    result = subprocess.run(
        [str(BIN / "dcreact"), "bench", "--realtime-s", "0"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2
    assert "--realtime-s must be positive" in result.stderr
    result = subprocess.run(
        [str(BIN / "dcreact"), "bench", "--cpu-latency-us", "-2"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2 and "--cpu-latency-us must be in -1.." in result.stderr
