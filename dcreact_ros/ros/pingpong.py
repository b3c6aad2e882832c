"""The floor of a 1 kHz loop over DDS: a raw 7-joint JointState round trip between two processes.

Both ends use what the suite's nodes use and nothing else: the WaitSetExecutor, raw subscriptions,
the CDR codec of :mod:`dcreact_ros.joint_state`, ``CONTROL_QOS``. ``python -m dcreact_ros.ros.pingpong``
is the echo end (it answers every ``/ping`` with the same bytes on ``/pong``);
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

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

__all__ = ["first_answer", "realtime_round_trips", "round_trips"]

#: The echo's argument that makes it step the physics before each answer.
SIMULATE = "simulate"
#: The first argument that makes this module the ticking end of :func:`realtime_round_trips`.
TICK = "tick"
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


def _echo() -> int:
    parent = os.getppid()  # before the slow start (imports, PyBullet): the measuring end may die meanwhile
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from dcreact_ros.ros.executor import WaitSetExecutor
    from dcreact_ros.ros.io import CONTROL_QOS
    from dcreact_ros.ros.node_runner import LoopThreads

    priority = int(sys.argv[1]) if len(sys.argv) > 1 else 0
    simulate = len(sys.argv) > 2 and sys.argv[2] == SIMULATE
    loop = LoopThreads(priority)  # as the suite's nodes do: DDS's threads and the spin loop under SCHED_FIFO
    loop.before_threads()
    rclpy.init()
    node = Node("dcreact_pingpong_echo")
    loop.after_threads()
    publisher = node.create_publisher(JointState, PONG, CONTROL_QOS)
    answer = _simulating_answer(publisher.publish) if simulate else publisher.publish
    node.create_subscription(JointState, PING, answer, CONTROL_QOS, raw=True)
    executor = WaitSetExecutor()
    executor.add_node(node)
    try:
        with loop.spinning():
            while rclpy.ok() and os.getppid() == parent:  # not beyond the measuring end, however that ends
                executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):  # SIGINT, or SIGTERM through rclpy's handler
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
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
    from sensor_msgs.msg import JointState

    from dcreact_ros.joint_state import JointStateCodec, header_stamp_ns
    from dcreact_ros.ros.domains import claim_domain
    from dcreact_ros.ros.executor import WaitSetExecutor
    from dcreact_ros.ros.io import CONTROL_QOS

    codec = JointStateCodec([f"joint_{i}" for i in range(1, 8)])
    values = np.linspace(-1.0, 1.0, 7)
    with claim_domain() as domain:
        echo = subprocess.Popen(
            [sys.executable, "-m", "dcreact_ros.ros.pingpong", str(priority), *([SIMULATE] if simulate else [])],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            node = Node("dcreact_pingpong", context=context)
            publisher = node.create_publisher(JointState, PING, CONTROL_QOS)
            newest = [0]  # the newest stamp answered

            def on_pong(data: bytes) -> None:
                stamp = header_stamp_ns(data)
                if stamp is not None and stamp > newest[0]:
                    newest[0] = stamp

            node.create_subscription(JointState, PONG, on_pong, CONTROL_QOS, raw=True)
            executor = WaitSetExecutor(context=context)
            executor.add_node(node)
            deadline = time.monotonic() + 60.0
            while publisher.get_subscription_count() == 0 or node.count_publishers(PONG) == 0:
                if time.monotonic() > deadline:
                    raise RuntimeError("the echo process did not come up within 60 s")
                executor.spin_once(timeout_sec=0.05)
            first = 1 + first_answer(
                lambda stamp: publisher.publish(codec.encode(stamp, values, values, values)),
                lambda timeout_s: executor.spin_once(timeout_sec=timeout_s),
                lambda: newest[0],
                deadline,
            )
            samples = np.empty(count)
            clock = time.perf_counter_ns
            for k in range(-warmup, count):
                stamp = first + k + warmup
                start = clock()
                publisher.publish(codec.encode(stamp, values, values, values))
                while newest[0] < stamp:
                    executor.spin_once(timeout_sec=1.0)
                    if clock() - start > 5e9:
                        raise RuntimeError(f"no answer to ping {stamp} within 5 s")
                if k >= 0:
                    samples[k] = clock() - start
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
            echo.terminate()
            echo.wait(timeout=20)
    return samples * 1e-3


def _tick(rate_hz: float, duration_s: float, priority: int) -> int:
    """The ticking end of :func:`realtime_round_trips`: pings on a wall-clock timer, prints its figures as JSON."""
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from dcreact_ros.joint_state import JointStateCodec, header_stamp_ns
    from dcreact_ros.ros.executor import WaitSetExecutor
    from dcreact_ros.ros.io import CONTROL_QOS
    from dcreact_ros.ros.node_runner import LoopThreads
    from sim_bridge.stepper import LatencyRecord

    loop = LoopThreads(priority)  # the loop's threads as lwr_sim's and the controller's under the option
    loop.before_threads()
    rclpy.init()
    node = Node("dcreact_pingpong_tick")
    loop.after_threads()
    codec = JointStateCodec([f"joint_{i}" for i in range(1, 8)])
    values = np.linspace(-1.0, 1.0, 7)
    publisher = node.create_publisher(JointState, PING, CONTROL_QOS)
    record = LatencyRecord()
    clock = time.monotonic_ns
    newest = {"answered": 0, "sent": 0}  # the newest stamp answered, and sent by the timer
    counts = {"ticks": 0, "late": 0}

    def on_pong(data: bytes) -> None:
        stamp = header_stamp_ns(data)
        if stamp is not None:
            record.arrived(stamp, clock())
            newest["answered"] = max(newest["answered"], stamp)

    def send(stamp: int) -> None:
        publisher.publish(codec.encode(stamp, values, values, values))

    def on_tick() -> None:
        if newest["sent"]:
            counts["ticks"] += 1
            counts["late"] += newest["answered"] < newest["sent"]
        newest["sent"] = stamp = max(newest["sent"], newest["answered"]) + 1
        record.published(stamp, clock())
        send(stamp)

    node.create_subscription(JointState, PONG, on_pong, CONTROL_QOS, raw=True)
    executor = WaitSetExecutor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 60.0
        while publisher.get_subscription_count() == 0 or node.count_publishers(PONG) == 0:
            if time.monotonic() > deadline:
                raise RuntimeError("the echo process did not come up within 60 s")
            executor.spin_once(timeout_sec=0.05)
        newest["sent"] = first_answer(
            send, lambda s: executor.spin_once(timeout_sec=s), lambda: newest["answered"], deadline
        )
        newest["answered"] = newest["sent"]  # the handshake's pings are not the loop's
        newest["sent"] = 0
        timer = node.create_timer(1.0 / rate_hz, on_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        end = time.monotonic() + duration_s
        with loop.spinning():
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.1)
        timer.cancel()
        end = time.monotonic() + DRAIN_S  # the last pings' answers, so that every ping has its latency
        while newest["answered"] < newest["sent"] and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    summary = record.summary(1.0 / rate_hz)
    steps = max(counts["ticks"], 1)
    print(
        json.dumps(
            {
                "rate_hz": rate_hz,
                "duration_s": duration_s,
                "realtime_priority": loop.priority,  # as it took effect (0 without the right to SCHED_FIFO)
                "scheduling": loop.description,
                "steps": counts["ticks"],
                "late_fraction": counts["late"] / steps,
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
    first ping),
    ``late_fraction`` (ticks before the answer to the ping before them), ``latency_us`` {``median``, ``p99``,
    ``samples``, ``over_period_fraction``, ``never_fraction``} of every ping, one never answered counting as
    more than a period, and ``latency_histogram_us`` over lwr_sim's bins.

    Raises
    ------
    RuntimeError
        When the ticking end fails or gives no figures.
    """
    from dcreact_ros.ros.domains import claim_domain

    module = [sys.executable, "-m", "dcreact_ros.ros.pingpong"]
    with claim_domain():
        echo = subprocess.Popen([*module, str(priority)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            ticking = subprocess.run(
                [*module, TICK, repr(float(rate_hz)), repr(float(duration_s)), str(priority)],
                capture_output=True,
                text=True,
                timeout=duration_s + 120.0,
            )
        finally:
            echo.terminate()
            echo.wait(timeout=20)
    lines = ticking.stdout.strip().splitlines()
    if ticking.returncode != 0 or not lines:
        raise RuntimeError(f"the ticking end failed (exit code {ticking.returncode}): {ticking.stderr.strip()[-2000:]}")
    return json.loads(lines[-1])


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == TICK:
        raise SystemExit(_tick(float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])))
    raise SystemExit(_echo())
