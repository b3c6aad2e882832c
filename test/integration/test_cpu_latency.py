"""The ``cpu_latency_us`` option (run_node): Linux's CPU latency limit held while the loop spins, and only then."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers.ros import LOOP_EXECUTABLES, NodeProcess

from dcreact_ros.cpu_latency import DEVICE, current_limit_us
from dcreact_ros.ros.domains import claim_domain

# A node that declares ``cpu_latency_us`` as the loop's nodes do, reads the limit in effect while it is built and
# at its first tick, then stops itself (SIGINT); the process reads it once more after run_node has returned.
SCRIPT = """
import json, os, signal, sys
from rclpy.node import Node
from dcreact_ros.cpu_latency import current_limit_us
from dcreact_ros.ros import node_runner

seen = {}


def requests():
    # This process's open files on the device: its own requests (another process's limit does not count).
    return sum(os.path.realpath(f"/proc/self/fd/{fd}") == "/dev/cpu_dma_latency" for fd in os.listdir("/proc/self/fd"))


class Probe(Node):
    def __init__(self, **kwargs):
        super().__init__("latency_probe", **kwargs)
        self.declare_parameter("cpu_latency_us", -1)
        seen["build"] = current_limit_us()
        seen["requests_build"] = requests()
        self.create_timer(0.05, self.tick)

    def tick(self):
        if "spin" not in seen:
            seen["spin"] = current_limit_us()
            seen["requests_spin"] = requests()
            os.kill(os.getpid(), signal.SIGINT)


argv = ["latency_probe", "--ros-args", "-p", f"cpu_latency_us:={sys.argv[1]}"]
code = node_runner.run_node(Probe, "latency_probe", argv)
seen["after"] = current_limit_us()
seen["requests_after"] = requests()
print(json.dumps(seen), flush=True)
sys.exit(code)
"""


def _run(limit_us: int) -> tuple[dict, str]:
    with claim_domain() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        result = subprocess.run(
            [sys.executable, "-c", SCRIPT, str(limit_us)], env=env, capture_output=True, text=True, timeout=60
        )
    assert result.returncode == 0, result.stdout + result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1]), result.stderr


def test_the_limit_is_held_while_the_loop_spins_and_released_after() -> None:
    """With ``cpu_latency_us`` 0 the limit in effect is 0 µs while the node spins, and what it was before while the
    node is built and once the loop has ended. Without write access to the device (not root) the option is
    refused with a warning and the limit stays as it was; as root (CI) it is held."""
    before = current_limit_us()  # None where the device cannot be read (not root: it is root's only)
    writable = os.access(DEVICE, os.W_OK)
    assert writable or os.geteuid() != 0 or not DEVICE.exists(), "root may write the PM QoS device"
    seen, log = _run(0)
    assert seen["build"] == before and seen["after"] == before, seen
    # The process's own request, whatever another process holds: none while built, one while spinning, none after.
    assert (seen["requests_build"], seen["requests_after"]) == (0, 0), seen
    if writable:
        assert seen["requests_spin"] == 1 and seen["spin"] == 0, seen
        assert "CPU latency limit 0 µs held (idle CPUs poll)" in log, log
    else:
        assert seen["requests_spin"] == 0 and seen["spin"] == before and "refused" in log, (seen, log)


def test_minus_one_leaves_the_limit_alone() -> None:
    """The default, -1: nothing held, nothing logged about it."""
    before = current_limit_us()
    seen, log = _run(-1)
    assert seen == {
        "build": before,
        "spin": before,
        "after": before,
        "requests_build": 0,
        "requests_spin": 0,
        "requests_after": 0,
    }, seen
    assert "cpu latency" not in log, log


@pytest.mark.parametrize(
    ("executable", "parameter"), [(executable, f"{prefix}cpu_latency_us:=0") for executable, prefix in LOOP_EXECUTABLES]
)
def test_the_loops_executables_hold_the_limit_they_are_given(tmp_path: Path, executable: str, parameter: str) -> None:
    """``-p cpu_latency_us:=0`` on the installed executable, as ``ros2 run`` starts it: while it runs, the process
    holds one request on the device and the limit is 0 µs (its log says so); SIGINT ends it cleanly. Without
    write access the log says it was refused and the process holds nothing."""
    writable = os.access(DEVICE, os.W_OK)
    expected = "cpu latency: CPU latency limit 0 µs held (idle CPUs poll)" if writable else "refused"
    with claim_domain():
        node = NodeProcess(executable, ros_args=["-p", parameter], log_dir=tmp_path)
        try:
            deadline = time.monotonic() + 60.0
            while expected not in node.log() and node.alive() and time.monotonic() < deadline:
                time.sleep(0.05)
            assert expected in node.log(), node.log()[-3000:]
            # The request is the process's own open file on the device (another process's limit does not count).
            fds = Path(f"/proc/{node.proc.pid}/fd")
            requests = sum(os.path.realpath(fd) == str(DEVICE) for fd in fds.iterdir())
            assert requests == (1 if writable else 0)
            if writable:
                assert current_limit_us() == 0
        finally:
            code = node.stop()
    assert code == 0, node.log()[-3000:]
