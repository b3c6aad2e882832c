"""Idle CPUs kept from halting without root: a busy process under SCHED_IDLE on each CPU, held while a loop runs.

ROS-free. What the CPU latency limit at 0 µs (:mod:`dcreact_ros.cpu_latency`) does with root, a poller does with
none: an idle CPU that halts makes the next wake-up of the loop pay for it (on this project's VM, the host may
run other work on a halted virtual CPU). A process under SCHED_IDLE runs only when nothing else on its CPU wants
to; any other process, of any priority, pre-empts it at once. So each CPU always has work and never halts, and
the loop's processes lose nothing to the pollers but that pre-emption (measured in BENCHMARKS.md, "Idle CPUs
kept busy"). The cost: every CPU shows 100 % busy and draws the power of a busy CPU while held.

A poller ends when :meth:`IdlePollers.release` kills it, and by itself once its parent is gone (it checks every
millisecond or so of its own run time), so a holder that is killed leaves none behind.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys

__all__ = ["POLLER_CODE", "IdlePollers"]

#: A poller, put on its CPU and under SCHED_IDLE by its holder: busy until its parent (the argument) is gone.
#: ``-S``: no site imports, for a start-up of milliseconds. Lowering a process's policy to SCHED_IDLE needs no
#: privilege (sched(7)); it says it is polling only once it runs under it.
POLLER_CODE = """
import os, sys
parent = int(sys.argv[1])
while os.sched_getscheduler(0) != os.SCHED_IDLE:
    os.sched_yield()
print("polling", flush=True)
while os.getppid() == parent:
    for _ in range(20000):
        pass
"""
#: How long :meth:`IdlePollers.release` waits for a killed poller to end [s].
END_TIMEOUT_S = 10.0


class IdlePollers:
    """One poller per CPU from :meth:`hold` until :meth:`release` (idempotent); also a context manager.

    Parameters
    ----------
    cpus : tuple of int, optional
        The CPUs to keep busy; default every CPU of the machine (``os.cpu_count()``), whatever this process's own
        affinity; one the machine's cpuset does not allow is left out.

    Attributes
    ----------
    cpus : tuple of int
        The CPUs polled now; empty while nothing is held.
    """

    def __init__(self, cpus: tuple[int, ...] | None = None) -> None:
        # Every CPU of the machine, not this process's affinity: a holder pinned to one core keeps all from halting.
        self._wanted = tuple(sorted(range(os.cpu_count() or 1) if cpus is None else cpus))
        self._processes: list[subprocess.Popen[bytes]] = []
        self.cpus: tuple[int, ...] = ()

    def hold(self) -> str:
        """Start a poller on each CPU it may use, and return once each is polling. Never raises for the machine: if
        no poller can start, none is held.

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
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                )
            except OSError as exc:
                refused.append(f"CPU {cpu}: {exc}")
                continue
            self._processes.append(process)
            try:
                # Set from here at once: a holder under SCHED_FIFO (the priority option) passes that on to its child.
                os.sched_setscheduler(process.pid, os.SCHED_IDLE, os.sched_param(0))
                os.sched_setaffinity(process.pid, {cpu})
            except OSError as exc:  # a CPU outside this process's cpuset, or the child already gone
                refused.append(f"CPU {cpu}: {exc.strerror}")
                self._end(process)
                self._processes.pop()
                continue
            polled.append(cpu)
        ended = []
        for cpu, process in zip(polled, self._processes, strict=True):
            if process.stdout is None or process.stdout.readline() != b"polling\n":
                error = process.stderr.read().decode(errors="replace").strip() if process.stderr else ""
                ended.append(f"CPU {cpu}: the poller ended ({(error.splitlines() or ['no output'])[-1]})")
        if ended or not polled:
            self.release()
            return f"idle polling refused ({'; '.join(ended + refused) or 'no CPU'}); idle CPUs as they were"
        self.cpus = tuple(polled)
        return self.describe() + (f"; not on {'; '.join(refused)}" if refused else "")

    def describe(self) -> str:
        """What is held now, for the log."""
        if not self.cpus:
            return "no idle polling held"
        return f"idle polling held on CPU {', '.join(map(str, self.cpus))} (a SCHED_IDLE busy process on each)"

    def release(self) -> None:
        """End every poller and wait for it."""
        processes, self._processes, self.cpus = self._processes, [], ()
        for process in processes:
            self._end(process)

    @staticmethod
    def _end(process: subprocess.Popen[bytes]) -> None:
        if process.poll() is None:
            # A process ends only once it runs again; under SCHED_IDLE on a busy CPU that can take seconds.
            with contextlib.suppress(OSError):
                os.sched_setscheduler(process.pid, os.SCHED_OTHER, os.sched_param(0))
            process.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout=END_TIMEOUT_S)
        for stream in (process.stdout, process.stderr):
            if stream is not None:
                stream.close()

    def __enter__(self) -> IdlePollers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
