"""The message graph's floor (``dcreact bench``'s ``floor.graph``): the suite's five processes as stand-ins that only
send and take the suite's messages, in lockstep over real DDS."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers.processes import still_running

from dcreact_ros.ros import graph_floor
from dcreact_ros.scenarios.runner import MAX_NICENESS, REALTIME_RECORDER_NICENESS


def _stand_ins_of(pid: int) -> list[int]:
    """The running processes of this module whose parent is ``pid``."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().split(b"\0")
            parent = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        if parent == pid and b"dcreact_ros.ros.graph_floor" in cmdline:
            found.append(int(proc.name))
    return found


def test_the_stand_ins_step_in_lockstep_each_at_a_cost() -> None:
    figures = graph_floor.graph_round(1.5, simulate=False, warmup_steps=200)
    # Each step needs the command for the state before it: 30 steps show the loop goes round. Not a speed (a step of
    # bare messages takes about 1 ms here; 30 in 1.5 s allow 50 ms each, for a machine starved beside a CPU hog).
    assert figures["steps"] >= 30, figures
    assert figures["steps_per_s"] == pytest.approx(figures["steps"] / figures["wall_s"], rel=1e-12)
    assert figures["rtf"] == pytest.approx(figures["steps_per_s"] / 1000.0, rel=1e-12)
    cpu = figures["cpu_us_per_step"]
    assert set(cpu) == {*graph_floor.PROCESSES.values(), "total"}, cpu
    # /proc counts in 10-ms ticks: the sim's stand-in, which publishes four streams per step, always shows some.
    assert cpu["lwr_sim"] > 0 and all(value >= 0 for value in cpu.values()), cpu
    assert cpu["total"] == pytest.approx(sum(v for k, v in cpu.items() if k != "total"), rel=1e-12)
    assert figures["simulate"] is False
    # Lockstep: every stand-in at this process's niceness (which they inherit).
    assert figures["niceness"] == {process: [os.nice(0)] for process in graph_floor.PROCESSES.values()}, figures


@pytest.mark.parametrize("priority", [0, 40])
def test_in_real_time_the_stand_ins_tick_at_the_rate_and_every_state_has_its_latency(priority: int) -> None:
    """On a 200 Hz wall clock for 1.5 s: about 300 states, never more than the clock gives; each state's latency
    recorded (a command that never comes counts as more than a period); SCHED_FIFO where permitted (root)."""
    figures = graph_floor.graph_round(1.5, simulate=False, warmup_steps=50, rate_hz=200.0, priority=priority)
    assert figures["rate_hz"] == 200.0
    # Never more states than the clock's ticks; and the timer ticks (a fifth of its 300 ticks: how many a loaded
    # machine lets through on time is the bench's figure, the late fraction, not this test's).
    assert 60 < figures["steps"] <= 1.5 * 200 + 2, figures
    assert 0.0 <= figures["late_fraction"] <= 1.0
    # The window's last states get their commands in the drain after it: every state of the window has a latency.
    assert figures["latency_us"]["samples"] >= figures["steps"], figures
    assert 0 < figures["latency_us"]["median"] <= figures["latency_us"]["p99"]
    assert sum(figures["latency_histogram_us"].values()) == figures["latency_us"]["samples"]
    granted = priority if os.geteuid() == 0 else 0
    assert figures["realtime_priority"] == granted, figures["scheduling"]
    assert ("SCHED_FIFO" in figures["scheduling"]) == bool(granted), figures["scheduling"]
    assert figures["cpu_us_per_step"]["lwr_sim"] > 0
    # Every thread of the recorder's stand-in at the suite's recorder's niceness (10 under default scheduling only)
    # above this process's, which the others inherit.
    base = os.nice(0)
    recorder = min(base + (REALTIME_RECORDER_NICENESS if priority == 0 else 0), MAX_NICENESS)
    expected = {
        process: [recorder if process == "bag_recorder" else base] for process in graph_floor.PROCESSES.values()
    }
    assert figures["niceness"] == expected, figures["niceness"]


def _in_the_graph(pid: int) -> bool:
    """Whether the process has made its DDS participant: Fast DDS starts its threads with a process's first node."""
    try:
        return len(os.listdir(f"/proc/{pid}/task")) >= DDS_THREADS
    except FileNotFoundError:
        return False


#: Threads a stand-in has once its node exists (the main thread and Fast DDS's; measured: 9 and more).
DDS_THREADS = 6


@pytest.mark.parametrize("when", ["starting", "in the graph"])
def test_the_stand_ins_end_with_the_process_that_started_them(when: str) -> None:
    """The process running graph_round is killed (SIGKILL) while its stand-ins start, or once every one of them has
    its node: none of them outlives it, the simulator's stand-in waiting for the others included."""
    runner = subprocess.Popen(
        [sys.executable, "-c", "from dcreact_ros.ros.graph_floor import graph_round; graph_round(60.0)"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120.0
        while True:
            stand_ins = _stand_ins_of(runner.pid)
            if len(stand_ins) == len(graph_floor.ROLES) and (
                when == "starting" or all(_in_the_graph(pid) for pid in stand_ins)
            ):
                break
            assert time.monotonic() < deadline and runner.poll() is None, f"the stand-ins did not get {when}"
            time.sleep(0.05)
    finally:
        runner.kill()
        runner.wait()
    # Each checks its parent every 0.1 s of its waits; 30 s leaves room for a machine at half speed.
    assert still_running(stand_ins, within_s=30.0) == []


def test_the_pingpong_echo_ends_at_once_when_its_named_parent_is_not_its_parent() -> None:
    """The echo end of the round-trip floor is named its parent on its command line, as the stand-ins are: one whose
    parent is gone by the time it starts (here: named as init, not its parent) ends at once instead of echoing for
    good."""
    echo = subprocess.run(
        [sys.executable, "-m", "dcreact_ros.ros.pingpong", "0", "", "1"],
        capture_output=True,
        timeout=60,
    )
    assert echo.returncode == 1, echo.stderr[-2000:]
