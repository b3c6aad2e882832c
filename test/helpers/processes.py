"""Child processes of a test's process or of a node's: whether they have ended, and the SCHED_IDLE ones (ROS-free;
the idle pollers' tests use it, and so does the probe script they run in a process of its own)."""

from __future__ import annotations

import os
import time
from collections.abc import Iterable
from pathlib import Path

#: Long enough for a poller to end on a saturated machine: under SCHED_IDLE it still gets about 0.3 % of a CPU there
#: (weight 3 against 1024), and it must run to see its parent gone, or to die of SIGKILL without root.
ENDED_WITHIN_S = 30.0


def ended(pid: int) -> bool:
    """The process has ended: reaped, or a zombie waiting for its parent to reap it."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError):
        return True


def still_running(pids: Iterable[int], within_s: float = ENDED_WITHIN_S) -> list[int]:
    """Those of ``pids`` that have not ended within ``within_s`` of wall time (empty once all have)."""
    pids = list(pids)
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline and not all(ended(pid) for pid in pids):
        time.sleep(0.02)
    return [pid for pid in pids if not ended(pid)]


def idle_children(pid: int) -> list[int]:
    """The running children of process ``pid`` under SCHED_IDLE."""
    children: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        children += [int(child) for child in (task / "children").read_text().split()]
    idle = []
    for child in children:
        try:
            if not ended(child) and os.sched_getscheduler(child) == os.SCHED_IDLE:
                idle.append(child)
        except ProcessLookupError:
            pass
    return idle
