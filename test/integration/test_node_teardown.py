"""A node process's end: rcl's and DDS's teardown after the node has finished is bounded (run_node)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from dcreact_ros.ros.domains import claim_domain

# A node that asks for its own stop (SIGINT) once it runs, then blocks in destroy_node as a deadlocked DDS
# teardown would (``block_s``), or not at all; or (``raise``) whose destroy_node raises, caught by the caller,
# which then goes on for longer than the bound.
SCRIPT = """
import os, signal, sys, time
from rclpy.node import Node
from dcreact_ros.ros import node_runner

raises = sys.argv[1] == "raise"
block_s = 0.0 if raises else float(sys.argv[1])
if block_s or raises:  # (a clean teardown keeps the default bound: a loaded machine's can take longer than 1 s)
    node_runner.TEARDOWN_TIMEOUT_S = 1.0


class Stuck(Node):
    def __init__(self, **kwargs):
        super().__init__("teardown_probe", **kwargs)
        self.create_timer(0.1, lambda: os.kill(os.getpid(), signal.SIGINT))

    def close(self):
        print("closed: the node's work is done", flush=True)

    def destroy_node(self):
        time.sleep(block_s)
        super().destroy_node()
        if raises:
            raise RuntimeError("teardown failed")


if raises:
    try:
        node_runner.run_node(Stuck, "teardown_probe", ["teardown_probe"])
    except RuntimeError:
        time.sleep(3.0)  # three times the bound
        print("the caller went on", flush=True)
    sys.exit(0)
sys.exit(node_runner.run_node(Stuck, "teardown_probe", ["teardown_probe"]))
"""


@pytest.mark.parametrize(
    ("block_s", "code"), [("0", 0), ("60", 1), ("raise", 0)], ids=["clean", "stuck_teardown", "raising_teardown"]
)
def test_a_teardown_that_does_not_end_ends_the_process_with_its_stacks_in_the_log(block_s: str, code: int) -> None:
    """The node closes (its work done), then its teardown blocks for 60 s: after TEARDOWN_TIMEOUT_S (1 s here) the
    process ends with code 1 and every thread's stack on stderr, long before the 60 s. A clean end (with the
    default bound) exits 0. A teardown that raises disarms the bound: its caller goes on for 3 s and exits 0."""
    with claim_domain() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        start = time.monotonic()
        result = subprocess.run(
            [sys.executable, "-c", SCRIPT, block_s], env=env, capture_output=True, text=True, timeout=50
        )
        took = time.monotonic() - start
    assert result.returncode == code, result.stdout + result.stderr
    assert "closed: the node's work is done" in result.stdout
    if code:
        assert "Timeout (0:00:01)!" in result.stderr and "destroy_node" in result.stderr, result.stderr
        assert took < 40.0  # not the 60 s of the block
    else:
        assert "Timeout" not in result.stderr
    if block_s == "raise":
        assert "the caller went on" in result.stdout, result.stdout + result.stderr
