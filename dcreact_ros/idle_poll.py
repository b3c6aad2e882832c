"""Idle CPUs kept from halting without root: a busy process under SCHED_IDLE on each CPU, held while a loop runs.

ROS-free. What the CPU latency limit at 0 µs (:mod:`dcreact_ros.cpu_latency`) does with root, a poller does with
none: an idle CPU that halts makes the next wake-up of the loop pay for it (on this project's VM, the host may
run other work on a halted virtual CPU). A process under SCHED_IDLE gets a CPU only when nothing else wants it, but
for a share of weight 3 against a normal process's 1024, and a normal process that wakes pre-empts it. So each CPU
always has work and never halts. What that costs the loop depends on the machine (measured in BENCHMARKS.md,
"Idle CPUs kept busy without root"): a woken process pre-empts a poller instead of waking an idle CPU, and where
two virtual CPUs share a physical core a poller takes from its sibling. Every CPU shows 100 % busy and draws the
power of a busy CPU while held.

A poller ends when :meth:`IdlePollers.release` kills it, and by itself once its parent is gone (it checks every
millisecond or so of its own run time), so a holder that is killed leaves none behind.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["POLLER_CODE", "IdlePollers", "machine_cpus"]

#: A poller, put on its CPU and under SCHED_IDLE by its holder: busy until its parent (the argument) is gone.
#: ``-S``: no site imports, for a start-up of milliseconds.
POLLER_CODE = """
import os, sys
parent = int(sys.argv[1])
while os.getppid() == parent:
    for _ in range(20000):
        pass
"""
#: How long :meth:`IdlePollers.release` waits for its killed pollers to end, all together [s]; one still running
#: then ends once it is scheduled (SIGKILL), and is reaped by subprocess's own clean-up.
END_TIMEOUT_S = 2.0
#: The machine's online CPUs, as the kernel lists them ("0-1", "0,2-5").
ONLINE_CPUS = Path("/sys/devices/system/cpu/online")


def machine_cpus(online: Path = ONLINE_CPUS) -> tuple[int, ...]:
    """The machine's online CPUs (every one, whatever this process's affinity); ``range(os.cpu_count())`` if the
    kernel's list cannot be read."""
    try:
        cpus: list[int] = []
        for part in online.read_text().strip().split(","):
            first, _, last = part.partition("-")
            cpus += range(int(first), int(last or first) + 1)
        return tuple(sorted(set(cpus)))
    except (OSError, ValueError):
        return tuple(range(os.cpu_count() or 1))


class IdlePollers:
    """One poller per CPU from :meth:`hold` until :meth:`release` (idempotent); also a context manager.

    Parameters
    ----------
    cpus : tuple of int, optional
        The CPUs to keep busy; default every online CPU of the machine (:func:`machine_cpus`), whatever this
        process's own affinity; one the machine's cpuset does not allow is left out.

    Attributes
    ----------
    cpus : tuple of int
        The CPUs polled now; empty while nothing is held.
    """

    def __init__(self, cpus: tuple[int, ...] | None = None) -> None:
        # Every CPU of the machine, not this process's affinity: a holder pinned to one core keeps all from halting.
        self._wanted = tuple(sorted(machine_cpus() if cpus is None else cpus))
        self._processes: list[subprocess.Popen[bytes]] = []
        self.cpus: tuple[int, ...] = ()

    def hold(self) -> str:
        """Start a poller on each CPU it may use. Never raises for the machine, and never waits for a poller to run
        (under SCHED_IDLE on a busy CPU its start-up can take seconds): if no poller can start, none is held.

        Returns
        -------
        str
            What is held now, or why not, for the log.
        """
        if self.cpus:
            return self.describe()
        polled: list[int] = []
        refused: list[str] = []
        for cpu in self._wanted:
            try:
                process = subprocess.Popen(
                    [sys.executable, "-S", "-c", POLLER_CODE, str(os.getpid())],
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                )
            except OSError as exc:
                refused.append(f"CPU {cpu}: {exc}")
                continue
            try:
                # At once, from here: the child inherits the holder's policy (its holder calls this with the default
                # scheduling, but a holder of one's own may run under SCHED_FIFO).
                os.sched_setscheduler(process.pid, os.SCHED_IDLE, os.sched_param(0))
                os.sched_setaffinity(process.pid, {cpu})
            except OSError as exc:  # a CPU outside this process's cpuset, or the child already gone
                refused.append(f"CPU {cpu}: {exc.strerror}")
                self._end([process])
                continue
            self._processes.append(process)
            polled.append(cpu)
        if not polled:
            return f"idle polling refused ({'; '.join(refused) or 'no CPU'}); idle CPUs as they were"
        self.cpus = tuple(polled)
        return self.describe() + (f"; not on {'; '.join(refused)}" if refused else "")

    @property
    def pids(self) -> tuple[int, ...]:
        """The pollers' process ids, in the order of :attr:`cpus`."""
        return tuple(process.pid for process in self._processes)

    def describe(self) -> str:
        """What is held now, for the log."""
        if not self.cpus:
            return "no idle polling held"
        return f"idle polling held on CPU {', '.join(map(str, self.cpus))} (a SCHED_IDLE busy process on each)"

    def release(self) -> None:
        """Kill every poller, and wait for them up to END_TIMEOUT_S in all."""
        processes, self._processes, self.cpus = self._processes, [], ()
        self._end(processes)

    @staticmethod
    def _end(processes: list[subprocess.Popen[bytes]]) -> None:
        for process in processes:
            if process.poll() is None:
                # A killed process ends only once it runs again, which under SCHED_IDLE on a busy CPU can take
                # seconds; only root may lift it back to SCHED_OTHER for that.
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(process.pid, os.SCHED_OTHER, os.sched_param(0))
                process.kill()
        deadline = time.monotonic() + END_TIMEOUT_S
        for process in processes:
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=max(0.0, deadline - time.monotonic()))

    def __enter__(self) -> IdlePollers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
