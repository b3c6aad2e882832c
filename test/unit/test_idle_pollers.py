"""IdlePollers (ROS-free): one SCHED_IDLE busy process per CPU while held, none after, none left by a killed holder."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from helpers.processes import ended, still_running

from dcreact_ros.idle_poll import IdlePollers, machine_cpus


def test_a_poller_runs_under_sched_idle_on_each_cpu_while_held_and_ends_on_release() -> None:
    cpus = tuple(sorted(os.sched_getaffinity(0)))
    with IdlePollers(cpus) as pollers:
        text = pollers.hold()
        assert pollers.cpus == cpus, text
        assert text.startswith("idle polling held on CPU"), text
        pids = list(pollers.pids)
        assert len(pids) == len(cpus)
        for pid, cpu in zip(pids, cpus, strict=True):
            assert os.sched_getscheduler(pid) == os.SCHED_IDLE
            assert os.sched_getaffinity(pid) == {cpu}
            assert not ended(pid)
        # Held already: the same pollers, not a second set.
        assert pollers.hold() == text and list(pollers.pids) == pids
    assert pollers.cpus == () and pollers.describe() == "no idle polling held"
    assert still_running(pids) == []
    pollers.release()  # idempotent


def test_a_cpu_it_may_not_use_is_left_out_and_with_none_nothing_is_held() -> None:
    usable = min(os.sched_getaffinity(0))
    missing = (os.cpu_count() or 1) + 7  # no such CPU
    with IdlePollers((usable, missing)) as pollers:
        text = pollers.hold()
        assert pollers.cpus == (usable,), text
        assert f"not on CPU {missing}" in text, text
        assert len(pollers.pids) == 1
    only_missing = IdlePollers((missing,))
    text = only_missing.hold()
    assert only_missing.cpus == () and only_missing.pids == (), text
    assert text.startswith("idle polling refused") and f"CPU {missing}" in text, text


def test_a_killed_holder_leaves_no_poller_behind(tmp_path: Path) -> None:
    """The holder dies by SIGKILL, with no chance to release: each poller sees its parent gone and ends."""
    script = (
        "import json, os, sys, time\n"
        "from dcreact_ros.idle_poll import IdlePollers\n"
        "pollers = IdlePollers()\n"
        "pollers.hold()\n"
        "print(json.dumps([pollers.cpus, list(pollers.pids)]), flush=True)\n"
        "time.sleep(600)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None
        cpus, pids = json.loads(holder.stdout.readline())
        assert cpus and len(pids) == len(cpus)
        assert not any(ended(pid) for pid in pids)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert still_running(pids) == [], "pollers outlived their holder"


def test_the_machines_cpus_are_its_online_list(tmp_path: Path) -> None:
    """Every online CPU, gaps included, whatever this process's affinity; the CPU count if the list is unreadable."""
    online = tmp_path / "online"
    online.write_text("0-1\n")
    assert machine_cpus(online) == (0, 1)
    online.write_text("0,2-4,7\n")
    assert machine_cpus(online) == (0, 2, 3, 4, 7)
    online.write_text("garbage\n")
    assert machine_cpus(online) == tuple(range(os.cpu_count() or 1))
    assert machine_cpus(tmp_path / "missing") == tuple(range(os.cpu_count() or 1))
