"""CpuLatencyHold on a file of its own instead of /dev/cpu_dma_latency: what it writes, keeps open and releases."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import pytest

from dcreact_ros.cpu_latency import NO_LIMIT_US, CpuLatencyHold, current_limit_us


def _open_fds_on(path: Path) -> int:
    return sum(os.path.realpath(f"/proc/self/fd/{fd}") == str(path) for fd in os.listdir("/proc/self/fd"))


def test_a_limit_is_written_as_the_kernel_reads_it_and_kept_open_until_released(tmp_path: Path) -> None:
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    hold = CpuLatencyHold(device)
    assert hold.hold(0) == "CPU latency limit 0 µs held (idle CPUs poll)"
    assert device.read_bytes() == struct.pack("=i", 0) and current_limit_us(device) == 0
    assert hold.limit_us == 0 and _open_fds_on(device) == 1
    assert hold.hold(0) == hold.describe() and _open_fds_on(device) == 1  # the same limit: the same request
    hold.hold(50)  # another limit: the same request, its new value
    assert hold.limit_us == 50 and _open_fds_on(device) == 1
    hold.hold(-1)
    assert hold.limit_us is None and _open_fds_on(device) == 0
    with CpuLatencyHold(device) as scoped:
        scoped.hold(7)
        assert _open_fds_on(device) == 1
    assert _open_fds_on(device) == 0 and scoped.limit_us is None


def test_a_refused_device_holds_nothing_and_says_why(tmp_path: Path) -> None:
    hold = CpuLatencyHold(tmp_path / "missing")
    text = hold.hold(0)
    assert "refused" in text and "No such file" in text and hold.limit_us is None
    assert current_limit_us(tmp_path / "missing") is None
    for bad in (NO_LIMIT_US + 1, -2, 1.5, True, "0"):
        with pytest.raises(ValueError, match="is an int in"):
            hold.hold(bad)  # type: ignore[arg-type]
    # A device that takes no write: refused, and its file closed again.
    full = CpuLatencyHold(Path("/dev/full"))
    assert "refused" in full.hold(0) and full.limit_us is None and _open_fds_on(Path("/dev/full")) == 0


def test_a_new_limit_replaces_the_request_on_the_same_file(tmp_path: Path) -> None:
    """The kernel reads each write on the open file as the request's new value: the limit never falls back."""
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with CpuLatencyHold(device) as hold:
        hold.hold(0)
        fd = hold._fd
        hold.hold(50)
        assert hold._fd == fd and hold.limit_us == 50
        assert device.read_bytes() == struct.pack("=i", 0) + struct.pack("=i", 50)
