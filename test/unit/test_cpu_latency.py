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
    hold.hold(50)  # another limit: a new request, the old one dropped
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
    with pytest.raises(ValueError, match="at most"):
        hold.hold(NO_LIMIT_US + 1)
