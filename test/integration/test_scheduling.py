"""The priority option's scheduling (run_node): the loop and DDS's threads under SCHED_FIFO, the rest not.

Creating the DDS participant, building a node, serving the runner's stop and start and the process's end are
work of a hundred ms and more; under SCHED_FIFO on 2 cores they shut the machine's other processes out of a core
(BENCHMARKS.md). So the participant's threads are made under the default scheduling and put under SCHED_FIFO only
while the loop spins (LoopThreads).
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
from pathlib import Path
from typing import IO

from dcreact_ros.ros.domains import SUITE_CONTROL_VARIABLE, claim_domain

PRIORITY = 10

# A node whose constructor, spin loop and close report the scheduling they run under. Alone, it stops
# itself (SIGINT) at its first timer tick. Under a runner's control pipe (argv[2] == "control") it says
# "spinning" at its first tick and waits for the runner's stop and start, then stops itself at the new
# node's first tick. ``priority`` is asked for on the command line, as the suite's executables are.
SCRIPT = """
import json, os, signal, sys
from rclpy.node import Node
from dcreact_ros.ros import node_runner

POLICY = {os.SCHED_OTHER: "other", os.SCHED_FIFO: "fifo"}
controlled = len(sys.argv) > 2 and sys.argv[2] == "control"
# Per phase, for each node: the policy of this (the spinning) thread, and of each of Fast DDS's threads by name.
seen = {"build": [], "spin": [], "close": []}


def policies():
    dds = {}
    for tid in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{tid}/comm") as f:
            name = f.read().strip()
        if name.startswith("dds."):
            dds[name] = POLICY.get(os.sched_getscheduler(int(tid)), "?")
    return {"thread": POLICY[os.sched_getscheduler(0)], "dds": dds}


class Probe(Node):
    def __init__(self, **kwargs):
        seen["build"].append(policies())
        super().__init__("scheduling_probe", **kwargs)
        self.ticked = False
        self.create_timer(0.05, self.tick)

    def tick(self):
        if self.ticked:
            return
        self.ticked = True
        seen["spin"].append(policies())
        if controlled and len(seen["build"]) == 1:
            print("spinning", flush=True)
        else:
            os.kill(os.getpid(), signal.SIGINT)

    def close(self):
        seen["close"].append(policies())


argv = ["scheduling_probe", "--ros-args", "-p", f"realtime_priority:={sys.argv[1]}"]
code = node_runner.run_node(Probe, "scheduling_probe", argv)
seen["after"] = policies()
print(json.dumps(seen), flush=True)
sys.exit(code)
"""


def _run(priority: int) -> dict:
    with claim_domain() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        result = subprocess.run(
            [sys.executable, "-c", SCRIPT, str(priority)], env=env, capture_output=True, text=True, timeout=60
        )
    assert result.returncode == 0, result.stdout + result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def _line(stream: IO[str], timeout_s: float = 60.0) -> str:
    """The next line of a child's pipe, or a failure after ``timeout_s`` (a hung child must not hang the test)."""
    assert select.select([stream], [], [], timeout_s)[0], f"no line within {timeout_s:g} s"
    return stream.readline()


def _fifo_allowed(priority: int) -> bool:
    """Whether this process may use SCHED_FIFO at ``priority`` (its own scheduling is restored)."""
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return False
    os.sched_setscheduler(0, policy, param)
    return True


def _phase(seen: dict, phase: str, thread: str, dds: str) -> None:
    """Every node of ``seen`` in ``phase``: this thread under ``thread``, and Fast DDS's threads (there: the anchor
    node made them before the first node) all under ``dds``."""
    for record in seen[phase]:
        assert record["thread"] == thread and record["dds"], (phase, seen)
        assert set(record["dds"].values()) == {dds}, (phase, seen)


def test_the_priority_option_covers_the_loop_and_the_dds_threads_and_nothing_else() -> None:
    """With ``realtime_priority`` 10, the loop and the DDS threads run under SCHED_FIFO while the loop spins, and
    nothing else does.

    The DDS threads exist before the node is built (the anchor node made them), under the default scheduling. The
    constructor runs under the default scheduling; the spin loop and the same DDS threads under SCHED_FIFO; the
    node's close and the process's end under the default scheduling again, the DDS threads too. Without the
    privilege (not root, no rtprio limit) the option is refused and everything runs under the default scheduling;
    as root (CI) the privilege is there.
    """
    allowed = _fifo_allowed(PRIORITY)
    assert allowed or os.geteuid() != 0, "root may use SCHED_FIFO"
    seen = _run(PRIORITY)
    if allowed:
        assert [len(seen[phase]) for phase in ("build", "spin", "close")] == [1, 1, 1], seen
        _phase(seen, "build", "other", "other")
        _phase(seen, "spin", "fifo", "fifo")
        _phase(seen, "close", "other", "other")
        assert seen["spin"][0]["dds"].keys() == seen["build"][0]["dds"].keys(), "the same threads, raised"
        assert seen["after"]["thread"] == "other" and set(seen["after"]["dds"].values()) <= {"other"}, seen
    else:  # refused: no anchor, DDS starts with the node
        assert seen["build"][0]["dds"] == {}, seen
        assert {r["thread"] for phase in ("build", "spin", "close") for r in seen[phase]} == {"other"}, seen
        assert set(seen["spin"][0]["dds"].values()) == {"other"}, seen


def test_the_runners_stop_and_start_run_under_the_default_scheduling(tmp_path: Path) -> None:
    """A runner's process (its control pipe) under the priority option: the node is stopped (closed) and a new
    one built under the default scheduling, the DDS threads too, and the new node's loop spins under SCHED_FIFO
    with them again."""
    allowed = _fifo_allowed(PRIORITY)
    assert allowed or os.geteuid() != 0, "root may use SCHED_FIFO"
    read_fd, write_fd = os.pipe()
    log = tmp_path / "second_node.log"
    with claim_domain() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), **{SUITE_CONTROL_VARIABLE: str(write_fd)})
        proc = subprocess.Popen(
            [sys.executable, "-c", SCRIPT, str(PRIORITY), "control"],
            env=env,
            pass_fds=(write_fd,),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        os.close(write_fd)
        try:
            with os.fdopen(read_fd) as replies:
                assert _line(proc.stdout).strip() == "spinning"
                start = {"op": "start", "args": ["--ros-args", "-p", f"realtime_priority:={PRIORITY}"], "log": str(log)}
                for command in ({"op": "stop"}, start):
                    proc.stdin.write(json.dumps(command) + "\n")
                    proc.stdin.flush()
                    assert json.loads(_line(replies)) == {"ok": True, "error": ""}, command
                assert proc.wait(timeout=60) == 0, log.read_text()
        finally:
            proc.kill()
            proc.wait()
    seen = json.loads(log.read_text().strip().splitlines()[-1])  # the second node logs into ``log``
    if allowed:
        assert [len(seen[phase]) for phase in ("build", "spin", "close")] == [2, 2, 2], seen
        _phase(seen, "build", "other", "other")
        _phase(seen, "spin", "fifo", "fifo")
        _phase(seen, "close", "other", "other")
    else:
        assert {r["thread"] for phase in ("build", "spin", "close") for r in seen[phase]} == {"other"}, seen


def test_without_the_priority_option_nothing_runs_under_sched_fifo() -> None:
    """No anchor node either (a process of ``ros2 run`` has its own nodes only): DDS starts with the node."""
    seen = _run(0)
    assert seen["build"][0]["dds"] == {}, seen
    assert set(seen["spin"][0]["dds"].values()) == {"other"}, seen
    assert {r["thread"] for phase in ("build", "spin", "close") for r in seen[phase]} == {"other"}, seen
    assert seen["after"]["thread"] == "other"
