"""The ``idle_poll`` option of the loop's executables: a SCHED_IDLE busy process on each CPU while the node runs."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers.processes import idle_children, still_running
from helpers.ros import LOOP_EXECUTABLES, NodeProcess, RosHarness, call_service
from rcl_interfaces.srv import GetParameters

from dcreact_ros.idle_poll import machine_cpus
from dcreact_ros.ros.domains import claim_domain

#: The test tree (``test/``), whose helpers the probe script imports.
TEST_TREE = Path(__file__).resolve().parents[1]


# A node that declares ``idle_poll`` as the loop's nodes do, lists its process's SCHED_IDLE children while it is
# built and at its first tick, then stops itself (SIGINT); the process, still alive, lists them once more after
# run_node has returned.
SCRIPT = """
import json, os, signal, sys
sys.path.insert(0, sys.argv[2])  # the test tree, for its helpers
from helpers.processes import idle_children, still_running
from rclpy.node import Node
from dcreact_ros.ros import node_runner

seen = {}


def pollers():
    return idle_children(os.getpid())


class Probe(Node):
    def __init__(self, **kwargs):
        super().__init__("idle_probe", **kwargs)
        self.declare_parameter("idle_poll", False)
        seen["build"] = pollers()
        self.create_timer(0.05, self.tick)

    def tick(self):
        if "spin" not in seen:
            seen["spin"] = pollers()
            os.kill(os.getpid(), signal.SIGINT)


argv = ["idle_probe", "--ros-args", "-p", f"idle_poll:={sys.argv[1]}"]
code = node_runner.run_node(Probe, "idle_probe", argv)
# Waited for: a killed poller without root ends only once it is scheduled. This process lives on, so the pollers'
# own check of their parent cannot end them: only the loop's release can.
seen["after"] = still_running(seen.get("spin", [])) + [pid for pid in pollers() if pid not in seen.get("spin", [])]
print(json.dumps(seen), flush=True)
sys.exit(code)
"""


def test_the_pollers_run_while_the_loop_spins_and_end_with_it() -> None:
    """While the node is built: none; while it spins: one per CPU; once run_node has returned, in the same live
    process: none (its release, not the pollers' own check of their parent, ended them). False: none at all."""
    for value, spinning in (("true", len(machine_cpus())), ("false", 0)):
        with claim_domain():
            result = subprocess.run(
                [sys.executable, "-c", SCRIPT, value, str(TEST_TREE)], capture_output=True, text=True, timeout=120
            )
        assert result.returncode == 0, result.stdout + result.stderr
        seen = json.loads(result.stdout.strip().splitlines()[-1])
        assert seen["build"] == [] and seen["after"] == [], seen
        assert len(seen["spin"]) == spinning or "not on CPU" in result.stderr, (seen, result.stderr[-2000:])


def _idle_poll_answered(domain: int, node_name: str) -> bool:
    """The node's ``idle_poll``, as its parameter service answers it: the answer comes from its spin loop, inside
    which the pollers are held."""
    ros = RosHarness(domain)
    try:
        request = GetParameters.Request(names=["idle_poll"])
        (value,) = call_service(ros, node_name, "get_parameters", GetParameters, request, timeout_s=60.0).values
        return value.bool_value
    finally:
        ros.shutdown()


@pytest.mark.parametrize(
    ("executable", "parameter"), [(executable, f"{prefix}idle_poll:=true") for executable, prefix in LOOP_EXECUTABLES]
)
def test_the_loops_executables_poll_every_cpu_while_they_run(tmp_path: Path, executable: str, parameter: str) -> None:
    """``-p idle_poll:=true`` on the installed executable, as ``ros2 run`` starts it: once its log says so, the
    process has one SCHED_IDLE child on each CPU its log names (every online CPU the machine allows), each pinned
    to its CPU; SIGINT ends the node cleanly and its pollers with it."""
    with claim_domain():
        node = NodeProcess(executable, ros_args=["-p", parameter], log_dir=tmp_path)
        try:
            deadline = time.monotonic() + 60.0
            while "idle poll: idle polling held" not in node.log() and node.alive() and time.monotonic() < deadline:
                time.sleep(0.05)
            held = re.search(r"idle poll: idle polling held on CPU ([0-9, ]+) ", node.log())
            assert held, node.log()[-3000:]
            cpus = sorted(int(cpu) for cpu in held.group(1).split(","))
            assert cpus == list(machine_cpus()) or "not on CPU" in node.log(), node.log()[-3000:]
            pollers = idle_children(node.proc.pid)
            assert sorted(next(iter(os.sched_getaffinity(pid))) for pid in pollers) == cpus, pollers
        finally:
            code = node.stop()
    assert code == 0, node.log()[-3000:]
    assert still_running(pollers) == [], "pollers outlived their node"


def test_without_the_option_a_node_starts_no_poller(tmp_path: Path) -> None:
    """The default, false: no SCHED_IDLE child while the node spins, nothing logged about it."""
    with claim_domain() as domain:
        node = NodeProcess("reaction_controller", log_dir=tmp_path)
        try:
            assert _idle_poll_answered(domain, "reaction_controller") is False
            assert idle_children(node.proc.pid) == []
        finally:
            code = node.stop()
    assert code == 0, node.log()[-3000:]
    assert "idle poll" not in node.log()
