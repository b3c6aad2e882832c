"""The floor of a 1 kHz loop over DDS: a raw 7-joint JointState round trip between two processes.

Both ends use what the suite's nodes use and nothing else: the WaitSetExecutor, raw subscriptions,
the CDR codec of :mod:`dcreact_ros.joint_state`, ``CONTROL_QOS``. ``python -m dcreact_ros.ros.pingpong
PRIORITY [simulate] PARENT`` is the echo end (it answers every ``/ping`` with the same bytes on ``/pong``, and ends
with process PARENT, :func:`parent_alive`);
:func:`round_trips` is the measuring end. Every figure of ``dcreact bench`` about the loop is set
against this floor, measured in the same run, so that a slower machine or a busier day moves the
floor and the figure together.

With ``simulate`` the echo also steps lwr_sim's physics once per ping: the floor of a lockstep
simulator's step, which no node around the same physics can go below.

:func:`realtime_round_trips` is the same round trip on a wall clock: a ticking process pings at a fixed rate,
on a timer as lwr_sim's real-time tick, and a tick that comes before the answer to the ping before it is late,
as lwr_sim counts a step without its command. It is the floor of the real-time figures: what two processes
that do nothing but answer each other reach on this machine at that rate.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

__all__ = [
    "end_processes",
    "first_answer",
    "loop_node",
    "parent_alive",
    "realtime_round_trips",
    "round_trips",
    "serve",
]

#: The echo's argument that makes it step the physics before each answer.
SIMULATE = "simulate"
#: The first argument that makes this module the ticking end of :func:`realtime_round_trips`.
TICK = "tick"
#: This module as a process: the echo end, or with TICK the ticking end.
_MODULE = (sys.executable, "-m", "dcreact_ros.ros.pingpong")
PING = "dcreact_ping"
PONG = "dcreact_pong"
#: How long the ticking end waits, after its last tick, for the answers still to come [s].
DRAIN_S = 2.0
#: How long the measuring end waits for the first answer before it pings again [s].
HANDSHAKE_RESEND_S = 0.1


def _simulating_answer(publish: Callable[[bytes], None]) -> Callable[[bytes], None]:
    """Each ping answered after one step of lwr_sim's physics with zero torque.

    The physics is :class:`sim_bridge.world.LwrWorld` with its defaults (the LWR IV+ at q0 under gravity
    compensation): the round trip a lockstep simulator cannot go below, whatever its node does around it.
    """
    from sim_bridge.world import LwrWorld, SimConfig

    world = LwrWorld(SimConfig())
    zeros = np.zeros(world.n)

    def answer(data: bytes) -> None:
        world.step(zeros)
        publish(data)

    return answer


def first_answer(
    send: Callable[[int], None],
    spin: Callable[[float], None],
    newest_answered: Callable[[], int],
    deadline: float,
    clock: Callable[[], float] = time.monotonic,
    resend_s: float = HANDSHAKE_RESEND_S,
) -> int:
    """Ping (stamps 1, 2, ...) every ``resend_s`` [s] until an answer comes back; the last stamp sent.

    Seeing the other end in the graph does not mean that both writers have matched their readers: a ping or
    a pong written before that is lost for good (volatile durability; measured: the first ping went
    unanswered in 2 of 25 round-trip runs under the CPU latency limit). So the first answer is waited for
    with pings sent again, and only then does every ping count.

    Raises
    ------
    RuntimeError
        When no answer has come by ``deadline`` (on ``clock``).
    """
    stamp, sent_at = 0, -math.inf
    while newest_answered() == 0:
        now = clock()
        if now > deadline:
            raise RuntimeError(f"the echo process did not answer any of {stamp} pings")
        if now - sent_at >= resend_s:
            stamp, sent_at = stamp + 1, now
            send(stamp)
        spin(resend_s)
    return stamp


@contextlib.contextmanager
def loop_node(name: str, priority: int) -> Iterator[tuple[Any, Any, Any]]:
    """This process's node and executor (node, executor, :class:`LoopThreads`), its loop's threads as the suite's
    nodes have them under the priority option; torn down at the block's end."""
    import rclpy
    from rclpy.node import Node

    from dcreact_ros.ros.executor import WaitSetExecutor
    from dcreact_ros.ros.node_runner import LoopThreads

    loop = LoopThreads(priority)
    loop.before_threads()
    rclpy.init()
    node = Node(name)
    loop.after_threads()
    executor = WaitSetExecutor()
    executor.add_node(node)
    try:
        yield node, executor, loop
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()


def parent_alive(parent: int) -> bool:
    """Whether process ``parent``, which started this one and named itself on its command line, is still its parent.

    Named, not read from ``os.getppid()`` at start-up: a parent that ends while its child imports would leave the
    child taking init for its parent, and running on for good.
    """
    return os.getppid() == parent


def serve(executor: Any, loop: Any, parent: int) -> None:
    """Spin ``executor`` under ``loop``'s scheduling until SIGINT, SIGTERM or the end of process ``parent``."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        with loop.spinning():
            while rclpy.ok() and parent_alive(parent):
                executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):  # SIGINT, or SIGTERM through rclpy's handler
        pass


def end_processes(processes: Iterable[subprocess.Popen]) -> None:
    """Stop the floors' helper processes (SIGTERM, then SIGKILL to one still running after 20 s) and reap them."""
    processes = list(processes)
    for process in processes:
        if process.poll() is None:
            process.terminate()
    for process in processes:
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@contextlib.contextmanager
def _echo_process(priority: int, simulate: bool = False) -> Iterator[None]:
    """The echo end, a process of its own on this process's domain, for the block."""
    echo = subprocess.Popen(
        [*_MODULE, str(priority), SIMULATE if simulate else "", str(os.getpid())],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        yield
    finally:
        end_processes([echo])


class _PingEnd:
    """The measuring end on ``node``: pings a 7-joint JointState stamped ``stamp`` [ns] on PING, takes the answers
    on PONG; ``newest`` is the newest stamp answered, and ``on_answer(stamp)`` hears of every answer."""

    def __init__(self, node: Any, on_answer: Callable[[int], None] | None = None) -> None:
        from sensor_msgs.msg import JointState

        from dcreact_ros.joint_state import JointStateCodec
        from dcreact_ros.ros.io import CONTROL_QOS

        self._codec = JointStateCodec([f"joint_{i}" for i in range(1, 8)])
        self._values = np.linspace(-1.0, 1.0, 7)
        self._node = node
        self._on_answer = on_answer
        self.newest = 0
        self._publisher = node.create_publisher(JointState, PING, CONTROL_QOS)
        node.create_subscription(JointState, PONG, self._on_pong, CONTROL_QOS, raw=True)

    def _on_pong(self, data: bytes) -> None:
        from dcreact_ros.joint_state import header_stamp_ns

        stamp = header_stamp_ns(data)
        if stamp is not None:
            self.newest = max(self.newest, stamp)
            if self._on_answer is not None:
                self._on_answer(stamp)

    def send(self, stamp: int) -> None:
        self._publisher.publish(self._codec.encode(stamp, self._values, self._values, self._values))

    def connect(self, executor: Any, timeout_s: float = 60.0) -> int:
        """Wait until the echo is matched both ways and has answered (:func:`first_answer`); the last stamp sent.

        Raises
        ------
        RuntimeError
            When the echo does not come up, or does not answer, within ``timeout_s`` [s].
        """
        deadline = time.monotonic() + timeout_s
        while self._publisher.get_subscription_count() == 0 or self._node.count_publishers(PONG) == 0:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the echo process did not come up within {timeout_s:g} s")
            executor.spin_once(timeout_sec=0.05)
        spin = executor.spin_once
        return first_answer(self.send, lambda timeout: spin(timeout_sec=timeout), lambda: self.newest, deadline)


def _echo(priority: int, simulate: bool, parent: int) -> int:
    """The echo end, started by process ``parent``; it ends with it, however that ends."""
    if not parent_alive(parent):
        return 1
    from sensor_msgs.msg import JointState

    from dcreact_ros.ros.io import CONTROL_QOS

    # As the suite's nodes do: DDS's threads and the spin loop under SCHED_FIFO with the option.
    with loop_node("dcreact_pingpong_echo", priority) as (node, executor, loop):
        publisher = node.create_publisher(JointState, PONG, CONTROL_QOS)
        answer = _simulating_answer(publisher.publish) if simulate else publisher.publish
        node.create_subscription(JointState, PING, answer, CONTROL_QOS, raw=True)
        serve(executor, loop, parent)
    return 0


def round_trips(count: int = 5000, warmup: int = 500, priority: int = 0, simulate: bool = False) -> np.ndarray:
    """Wall time [µs] of ``count`` sequential round trips of a 7-joint JointState to an echo process.

    ``priority``: SCHED_FIFO priority of the echo end (0 = default scheduling), set before its rclpy.init;
    the measuring end keeps this process's scheduling.
    ``simulate``: the echo steps lwr_sim's physics once before each answer (``LwrWorld.step``).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from dcreact_ros.ros.domains import claim_domain
    from dcreact_ros.ros.executor import WaitSetExecutor

    with claim_domain() as domain, _echo_process(priority, simulate):
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            node = Node("dcreact_pingpong", context=context)
            end = _PingEnd(node)
            executor = WaitSetExecutor(context=context)
            executor.add_node(node)
            first = 1 + end.connect(executor)
            samples = np.empty(count)
            clock = time.perf_counter_ns
            for k in range(-warmup, count):
                stamp = first + k + warmup
                start = clock()
                end.send(stamp)
                while end.newest < stamp:
                    executor.spin_once(timeout_sec=1.0)
                    if clock() - start > 5e9:
                        raise RuntimeError(f"no answer to ping {stamp} within 5 s")
                if k >= 0:
                    samples[k] = clock() - start
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
    return samples * 1e-3


def _tick(rate_hz: float, duration_s: float, priority: int) -> int:
    """The ticking end of :func:`realtime_round_trips`: pings on a wall-clock timer, prints its figures as JSON."""
    from rclpy.clock import Clock, ClockType

    from sim_bridge.stepper import LatencyRecord

    record = LatencyRecord()
    clock = time.monotonic_ns
    counts = {"late": 0, "sent": 0}  # late ticks, and the newest stamp sent

    with loop_node("dcreact_pingpong_tick", priority) as (node, executor, loop):
        end = _PingEnd(node, on_answer=lambda stamp: record.arrived(stamp, clock()))

        def on_tick() -> None:
            if counts["sent"] > handshake:  # the ping before this tick was the timer's: was it answered in time?
                counts["late"] += end.newest < counts["sent"]
            counts["sent"] += 1
            record.published(counts["sent"], clock())
            end.send(counts["sent"])

        handshake = counts["sent"] = end.connect(executor)  # the handshake's pings are not the loop's
        timer = node.create_timer(1.0 / rate_hz, on_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        stop = time.monotonic() + duration_s
        with loop.spinning():
            while time.monotonic() < stop:
                executor.spin_once(timeout_sec=0.1)
        timer.cancel()
        stop = time.monotonic() + DRAIN_S  # the last pings' answers, so that every ping has its latency
        while end.newest < counts["sent"] and time.monotonic() < stop:
            executor.spin_once(timeout_sec=0.1)
    summary = record.summary(1.0 / rate_hz)
    steps = max(counts["sent"] - handshake - 1, 0)  # ticks that judged the ping before them
    print(
        json.dumps(
            {
                "rate_hz": rate_hz,
                "duration_s": duration_s,
                "realtime_priority": loop.priority,  # as it took effect (0 without the right to SCHED_FIFO)
                "scheduling": loop.description,
                "steps": steps,
                "late_fraction": counts["late"] / max(steps, 1),
                "latency_us": {
                    "median": summary.get("median_us", math.nan),
                    "p99": summary.get("p99_us", math.nan),
                    "samples": summary["samples"],
                    "over_period_fraction": summary.get("over_period_fraction", math.nan),
                    "never_fraction": summary.get("never_fraction", math.nan),
                },
                "latency_histogram_us": summary.get("histogram_us", {}),
            }
        )
    )
    return 0


def realtime_round_trips(rate_hz: float, duration_s: float, priority: int = 0) -> dict[str, object]:
    """The round trip on a wall clock: pings at ``rate_hz`` [Hz] for ``duration_s`` [s] to an echo process.

    Both ends are processes of their own, under SCHED_FIFO at ``priority`` while they spin (0 = default
    scheduling), as lwr_sim and the controller are under the priority option. Returns the figures of a real-time
    run of the suite (``dcreact bench``'s ``realtime``): ``rate_hz``, ``realtime_priority`` and ``scheduling`` (the
    ticking end's, as they took effect: without the right to SCHED_FIFO 0 and why), ``steps`` (ticks after the
    first ping), ``late_fraction`` (ticks before the answer to the ping before them), ``latency_us`` {``median``,
    ``p99``, ``samples``, ``over_period_fraction``, ``never_fraction``} of every ping, one never answered counting
    as more than a period, and ``latency_histogram_us`` over lwr_sim's bins.

    Raises
    ------
    RuntimeError
        When the ticking end fails or gives no figures.
    """
    from dcreact_ros.ros.domains import claim_domain

    with claim_domain(), _echo_process(priority):
        ticking = subprocess.run(
            [*_MODULE, TICK, repr(float(rate_hz)), repr(float(duration_s)), str(priority)],
            capture_output=True,
            text=True,
            timeout=duration_s + 120.0,
        )
    lines = ticking.stdout.strip().splitlines()
    if ticking.returncode != 0 or not lines:
        raise RuntimeError(f"the ticking end failed (exit code {ticking.returncode}): {ticking.stderr.strip()[-2000:]}")
    return json.loads(lines[-1])


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == TICK:
        raise SystemExit(_tick(float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])))
    raise SystemExit(_echo(int(sys.argv[1]), sys.argv[2] == SIMULATE, int(sys.argv[3])))
