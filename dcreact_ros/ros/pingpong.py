"""The floor of a 1 kHz loop over DDS: a raw 7-joint JointState round trip between two processes.

Both ends use what the suite's nodes use and nothing else: the WaitSetExecutor, raw subscriptions,
the CDR codec of :mod:`dcreact_ros.joint_state`, ``CONTROL_QOS``. ``python -m dcreact_ros.ros.pingpong``
is the echo end (it answers every ``/ping`` with the same bytes on ``/pong``);
:func:`round_trips` is the measuring end. Every figure of ``dcreact bench`` about the loop is set
against this floor, measured in the same run, so that a slower machine or a busier day moves the
floor and the figure together.

With ``simulate`` the echo also steps lwr_sim's physics once per ping: the floor of a lockstep
simulator's step, which no node around the same physics can go below.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

__all__ = ["first_answer", "round_trips"]

#: The echo's argument that makes it step the physics before each answer.
SIMULATE = "simulate"
PING = "dcreact_ping"
PONG = "dcreact_pong"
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
    except KeyboardInterrupt:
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


if __name__ == "__main__":
    raise SystemExit(_echo())
