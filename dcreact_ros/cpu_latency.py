"""Linux's CPU latency limit (PM QoS, ``/dev/cpu_dma_latency``), held while a 1 kHz loop runs. ROS-free.

An idle CPU halts; the next wake-up then runs on cold caches (on this project's VM the host runs other work on
the halted CPU). Measured with the state gate's ``admit`` (11 µs in a tight loop): 91 µs after a 1 ms sleep and
210 µs after 10 ms, against 29 and 21 µs while the limit is held at 0 µs, which keeps idle CPUs polling. A
process asks for a limit by writing it to the device and keeping the file open; the kernel applies the lowest
limit asked for by any process, machine-wide, and drops the request when the file is closed, also when the
process dies. The same is done by cyclictest and by real-time set-ups of robot controllers. It costs power: idle
CPUs spin.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

__all__ = ["DEVICE", "NO_LIMIT_US", "CpuLatencyHold", "current_limit_us", "valid_limit_us"]

#: The PM QoS device of the CPU latency limit.
DEVICE = Path("/dev/cpu_dma_latency")
#: The kernel's value when nobody asks for a limit [µs] (PM_QOS_CPU_LATENCY_DEFAULT_VALUE).
NO_LIMIT_US = 2_000_000_000
_VALUE = struct.Struct("=i")


def valid_limit_us(value: object) -> bool:
    """Whether ``value`` is a limit one may ask for [µs]: an int in -1..NO_LIMIT_US, -1 meaning none."""
    return isinstance(value, int) and not isinstance(value, bool) and -1 <= value <= NO_LIMIT_US


def current_limit_us(device: Path = DEVICE) -> int | None:
    """The limit in effect now [µs] (the lowest asked for), or None if the device cannot be read."""
    try:
        with open(device, "rb") as handle:
            data = handle.read(_VALUE.size)
    except OSError:
        return None
    return _VALUE.unpack(data)[0] if len(data) == _VALUE.size else None


class CpuLatencyHold:
    """Holds the CPU latency limit at ``limit_us`` from :meth:`hold` until :meth:`release` (idempotent).

    Parameters
    ----------
    device : Path
        The PM QoS device (a test gives a file of its own).

    Attributes
    ----------
    limit_us : int or None
        The limit held now [µs]; None while nothing is held.
    """

    def __init__(self, device: Path = DEVICE) -> None:
        self._device = device
        self._fd: int | None = None
        self.limit_us: int | None = None

    def hold(self, limit_us: int) -> str:
        """Ask for ``limit_us`` [µs] (see :func:`valid_limit_us`) instead of what was held; -1 releases. Never raises
        for the device: a refusal (no such device, no permission) holds nothing.

        Returns
        -------
        str
            What is held now, or why not, for the log.

        Raises
        ------
        ValueError
            For a value that is not an int in -1..NO_LIMIT_US.
        """
        if not valid_limit_us(limit_us):
            raise ValueError(f"a CPU latency limit is an int in -1..{NO_LIMIT_US} µs, got {limit_us!r}")
        if limit_us == self.limit_us:
            return self.describe()
        if limit_us < 0:
            self.release()
            return self.describe()
        value = _VALUE.pack(limit_us)
        # A new value on the file already open replaces the request: the limit never falls back in between.
        fd = self._fd
        try:
            if fd is None:
                fd = os.open(self._device, os.O_WRONLY | os.O_CLOEXEC)
            os.write(fd, value)
        except OSError as exc:
            if fd is not None:
                os.close(fd)
            self._fd, self.limit_us = None, None
            return f"CPU latency limit {limit_us} µs refused ({exc.strerror}: {self._device}); idle CPUs as they were"
        self._fd, self.limit_us = fd, limit_us
        return self.describe()

    def describe(self) -> str:
        """What is held now, for the log."""
        if self.limit_us is None:
            return "no CPU latency limit held"
        polling = " (idle CPUs poll)" if self.limit_us == 0 else ""
        return f"CPU latency limit {self.limit_us} µs held{polling}"

    def release(self) -> None:
        """Drop the request (the kernel forgets it when the file closes)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd, self.limit_us = None, None

    def __enter__(self) -> CpuLatencyHold:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
