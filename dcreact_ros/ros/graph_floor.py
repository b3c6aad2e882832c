"""The floor of the suite's message graph: its five processes in lockstep with every node's own work taken out.

Each process of the suite is replaced by a stand-in that sends and takes what its node sends and takes at each
step, and does nothing else: the same topics, message types and sizes (raw CDR from
:mod:`dcreact_ros.joint_state`), QoS, executor (:class:`~dcreact_ros.ros.executor.WaitSetExecutor`) and ways
of taking (the controller reads the residuals once per state, the recorder takes what is queued every
``TAKE_PERIOD_S``):

============  ==========================================================================================
stand-in      per step
============  ==========================================================================================
sim           on the command for its state: one step of lwr_sim's physics (``LwrWorld.step``, zero
              torque), then the next state on ``joint_states`` and ``/clock``, ``sim/external_torque``,
              ``sim/contact_force``
observer      on each state: a residual on ``observer/external_torque``, a wrench on
              ``observer/external_wrench``
monitor       takes each residual
controller    on each state: takes the residuals queued, answers with a command on ``torque_command``
recorder      every ``TAKE_PERIOD_S``: takes what is queued on all seven streams
============  ==========================================================================================

What this graph reaches in lockstep (:func:`graph_round`) is the most any code of the suite's nodes could reach
with these processes and these messages on this machine, so a lockstep target above it cannot be met by the
nodes' code alone (``dcreact bench``: ``floor.graph``, ``ratios.graph_floor_over_trivial_rtf``).
``python -m dcreact_ros.ros.graph_floor ROLE …`` runs one stand-in (:func:`main`); :func:`graph_round` runs all of them.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["PROCESSES", "ROLES", "graph_round"]

#: The stand-ins, in the order of the suite's nodes; ``sim`` is the one that measures.
ROLES = ("sim", "observer", "monitor", "controller", "recorder")
#: The suite's process that each stand-in stands for.
PROCESSES = {
    "sim": "lwr_sim",
    "observer": "momentum_observer",
    "monitor": "collision_monitor",
    "controller": "reaction_controller",
    "recorder": "bag_recorder",
}
#: This module as a process.
_MODULE = (sys.executable, "-m", "dcreact_ros.ros.graph_floor")
#: The recorder's period of taking what is queued (bag_recorder's ``take_period_s`` default) [s].
TAKE_PERIOD_S = 0.005
#: Simulated time per lockstep step [ns] (1 kHz).
STEP_NS = 1_000_000
#: How long the sim stand-in waits for the graph, and then for any one command [s].
GRAPH_TIMEOUT_S = 60.0
ANSWER_TIMEOUT_S = 5.0
#: The sim stand-in's lines on stdout when the measured window starts and ends.
WINDOW, WINDOW_END = "window", "window end"
#: How long the sim stand-in waits, in real time, for the commands of the window's last states [s].
DRAIN_S = 2.0

STATES, COMMANDS = "joint_states", "torque_command"
RESIDUALS, WRENCH = "observer/external_torque", "observer/external_wrench"
CLOCK, SIM_TORQUE, SIM_FORCE = "/clock", "sim/external_torque", "sim/contact_force"
#: Readers of each stream in the graph (the suite's: the recorder reads every stream). Literals, since the runner's
#: lists are a heavy import for each stand-in; ``unit/test_graph_floor_topology.py`` holds them to those lists.
READERS = {STATES: 3, COMMANDS: 2, RESIDUALS: 3, WRENCH: 1, CLOCK: 1, SIM_TORQUE: 1, SIM_FORCE: 1}


def _types() -> dict[str, Any]:
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    return {
        STATES: JointState,
        COMMANDS: JointState,
        RESIDUALS: JointState,
        WRENCH: WrenchStamped,
        CLOCK: Clock,
        SIM_TORQUE: JointState,
        SIM_FORCE: WrenchStamped,
    }


def _qos(topic: str, reader: str = "") -> Any:
    """The QoS the suite's process ``reader`` reads ``topic`` with, or its writer's (``reader`` empty)."""
    from dcreact_ros.ros.io import CONTROL_QOS, HEARTBEAT_LEASE_S, heartbeat_qos

    if topic != RESIDUALS or reader == "monitor":
        return CONTROL_QOS
    # The observer offers a liveliness lease on its residuals; the controller asks for twice that.
    return heartbeat_qos(CONTROL_QOS, 2 * HEARTBEAT_LEASE_S if reader == "controller" else HEARTBEAT_LEASE_S)


class _Encoders:
    """The suite's messages at a stamp [ns]: a 7-joint state, a 7-joint effort vector, a wrench."""

    def __init__(self) -> None:
        from dcreact_ros.joint_state import JointStateCodec, WrenchStampedCodec

        self._joints = JointStateCodec([f"lwr_joint_{i}" for i in range(1, 8)])
        self._wrench = WrenchStampedCodec("lwr_flange")
        self._values = np.linspace(-1.0, 1.0, 7)
        self._zero3 = (0.0, 0.0, 0.0)

    def state(self, stamp_ns: int) -> bytes:
        return self._joints.encode(stamp_ns, self._values, self._values, self._values)

    def efforts(self, stamp_ns: int) -> bytes:
        return self._joints.encode(stamp_ns, effort=self._values)

    def wrench(self, stamp_ns: int) -> bytes:
        return self._wrench.encode(stamp_ns, self._zero3, self._zero3)


def _stand_in(role: str, parent: int, realtime: bool, priority: int) -> int:
    """One stand-in other than ``sim``, serving until its parent ends, for a ``realtime`` run or a lockstep one; the
    controller's loop under SCHED_FIFO at ``priority`` (0 = default scheduling), as the suite's is under the
    priority option."""
    from dcreact_ros.gate import NewestOutputs
    from dcreact_ros.joint_state import header_stamp_ns
    from dcreact_ros.nodes.momentum_observer_params import BATCH_SPAN_STATES
    from dcreact_ros.ros.executor import BatchCallback, take_polled
    from dcreact_ros.ros.pingpong import loop_node, serve
    from dcreact_ros.scenarios.runner import REALTIME_RESIDUALS_PER_BATCH

    types, encode = _types(), _Encoders()
    with loop_node(f"dcreact_graph_{role}", priority if role == "controller" else 0) as (node, executor, loop):

        def publisher(topic: str) -> Any:
            return node.create_publisher(types[topic], topic, _qos(topic))

        def subscription(topic: str, callback: Callable[[bytes], None], polled: bool = False) -> Any:
            sub = node.create_subscription(types[topic], topic, callback, _qos(topic, role), raw=True)
            sub.dcreact_polled = polled
            return sub

        if role == "observer":
            residuals, wrench = publisher(RESIDUALS), publisher(WRENCH)
            # In real time the suite's observer publishes only the newest residual of each batch it takes at once.
            newest = NewestOutputs(REALTIME_RESIDUALS_PER_BATCH, BATCH_SPAN_STATES) if realtime else None

            def publish(stamps: Sequence[int]) -> None:
                for stamp in stamps:
                    residuals.publish(encode.efforts(stamp))
                    wrench.publish(encode.wrench(stamp))

            def on_state(data: bytes) -> None:
                stamp = header_stamp_ns(data) or 0
                publish((stamp,) if newest is None else newest.add(stamp))

            def end_of_batch() -> None:
                if newest is not None:
                    publish(newest.take())

            subscription(STATES, BatchCallback(on_state, end_of_batch))
        elif role == "monitor":
            subscription(RESIDUALS, header_stamp_ns)
        elif role == "controller":
            queued = subscription(RESIDUALS, header_stamp_ns, polled=True)
            commands = publisher(COMMANDS)

            def answer(data: bytes) -> None:
                take_polled(queued)
                commands.publish(encode.efforts(header_stamp_ns(data) or 0))

            subscription(STATES, answer)
        elif role == "recorder":
            taken = [subscription(topic, len, polled=True) for topic in READERS]

            def take_queued() -> None:
                for sub in taken:
                    take_polled(sub)

            node.create_timer(TAKE_PERIOD_S, take_queued)
        else:
            raise ValueError(f"unknown stand-in {role!r}; one of {ROLES}")
        serve(executor, loop, parent)
    return 0


def _sim(duration_s: float, warmup_steps: int, simulate: bool, rate_hz: float, priority: int, parent: int) -> int:
    """The sim stand-in: ``warmup_steps``, then ``duration_s`` [s] measured; prints WINDOW and WINDOW_END around
    the window, then its figures (JSON).

    In lockstep (``rate_hz`` 0) each command for its state makes the next one; in real time a wall-clock timer at
    ``rate_hz`` [Hz] publishes each state, and a tick that comes before the command for the state before it is late,
    as lwr_sim counts a step without its command; as lwr_sim, it steps the physics when that command arrives (at the
    tick when it is late). The loop runs under SCHED_FIFO at ``priority`` (0 = default). It ends with an error when
    ``parent``, the process that started it, has ended.
    """
    from rclpy.clock import Clock, ClockType

    from dcreact_ros.joint_state import encode_clock, header_stamp_ns
    from dcreact_ros.ros.pingpong import first_answer, loop_node, parent_alive
    from sim_bridge.stepper import LatencyRecord

    types, encode = _types(), _Encoders()
    if simulate:
        from sim_bridge.world import LwrWorld, SimConfig

        world = LwrWorld(SimConfig())
        zeros = np.zeros(world.n)

        def physics() -> None:
            world.step(zeros)
    else:

        def physics() -> None:
            pass

    realtime = rate_hz > 0
    record, clock = LatencyRecord(), time.monotonic_ns
    counts = {"newest": 0, "answered": 0, "state": 0, "late": 0, "judged": 0, "prepared": 0}
    with loop_node("dcreact_graph_sim", priority) as (node, executor, loop):
        streams = (STATES, CLOCK, SIM_TORQUE, SIM_FORCE)
        out = {topic: node.create_publisher(types[topic], topic, _qos(topic)) for topic in streams}

        def publish(step: int) -> None:
            stamp = step * STEP_NS
            counts["state"] = step
            if counts["answered"]:
                record.published(step, clock())  # as lwr_sim: the clock starts before the state goes out
            out[STATES].publish(encode.state(stamp))  # first: it is what the controller waits for
            out[CLOCK].publish(encode_clock(stamp))
            out[SIM_TORQUE].publish(encode.efforts(stamp))
            out[SIM_FORCE].publish(encode.wrench(stamp))

        def on_command(data: bytes) -> None:
            step = (header_stamp_ns(data) or 0) // STEP_NS
            counts["newest"] = max(counts["newest"], step)
            if not counts["answered"]:
                return
            record.arrived(step, clock())
            if step != counts["state"]:
                return
            if not realtime:
                physics()
                publish(step + 1)
            elif not counts["prepared"]:
                # As lwr_sim in real time: the command for the newest state is stepped with on arrival, and its
                # tick only publishes.
                physics()
                counts["prepared"] = 1

        def on_tick() -> None:
            if not counts["answered"]:
                return
            counts["judged"] += 1
            counts["late"] += counts["newest"] < counts["state"]
            if not counts["prepared"]:
                physics()  # late: lwr_sim steps with the newest command it has at the tick
            counts["prepared"] = 0
            publish(counts["state"] + 1)

        node.create_subscription(types[COMMANDS], COMMANDS, on_command, _qos(COMMANDS), raw=True)

        def spin(timeout_s: float) -> None:
            # Every wait of this stand-in ends with the process that started it, as the others' serve() does.
            if not parent_alive(parent):
                raise RuntimeError("the process that started the stand-ins has ended")
            executor.spin_once(timeout_sec=timeout_s)

        deadline = time.monotonic() + GRAPH_TIMEOUT_S
        while not all(node.count_subscribers(topic) >= n for topic, n in READERS.items()) or not all(
            node.count_publishers(topic) for topic in READERS
        ):
            if time.monotonic() > deadline:
                raise RuntimeError(f"the stand-ins did not come up within {GRAPH_TIMEOUT_S:g} s")
            spin(0.05)
        first = first_answer(publish, spin, lambda: counts["newest"], deadline)
        counts["answered"] = 1
        if realtime:
            timer = node.create_timer(1.0 / rate_hz, on_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            physics()
            publish(first + 1)

        def run_until(step: int | None, until: float) -> None:
            last, last_at = counts["newest"], time.monotonic()
            while (step is None or counts["state"] < step) and time.monotonic() < until:
                spin(0.1)
                if counts["newest"] != last:
                    last, last_at = counts["newest"], time.monotonic()
                elif time.monotonic() - last_at > ANSWER_TIMEOUT_S:
                    raise RuntimeError(f"no command after the one for state {last} within {ANSWER_TIMEOUT_S:g} s")

        with loop.spinning():
            run_until(counts["state"] + warmup_steps, time.monotonic() + GRAPH_TIMEOUT_S)
            print(WINDOW, flush=True)
            record = LatencyRecord()  # the window's steps only
            start_step, start, counts["late"], counts["judged"] = counts["state"], time.monotonic(), 0, 0
            run_until(None, start + duration_s)
            steps, wall_s = counts["state"] - start_step, time.monotonic() - start
            print(WINDOW_END, flush=True)  # the window's CPU time is read when this line comes
            figures: dict[str, Any] = {"steps": steps, "wall_s": wall_s, "steps_per_s": steps / wall_s}
            if realtime:
                timer.cancel()
                drain_until = time.monotonic() + DRAIN_S  # the last states' commands, so that each has its latency
                while counts["newest"] < counts["state"] and time.monotonic() < drain_until:
                    spin(0.05)
                summary = record.summary(1.0 / rate_hz)
                figures.update(
                    rate_hz=rate_hz,
                    realtime_priority=loop.priority,
                    scheduling=loop.description,
                    late_fraction=counts["late"] / max(counts["judged"], 1),
                    latency_us={
                        "median": summary.get("median_us", math.nan),
                        "p99": summary.get("p99_us", math.nan),
                        "samples": summary["samples"],
                        "never_fraction": summary.get("never_fraction", math.nan),
                    },
                    latency_histogram_us=summary.get("histogram_us", {}),
                )
            print(json.dumps(figures), flush=True)
    return 0


def graph_round(
    duration_s: float = 10.0,
    simulate: bool = True,
    warmup_steps: int = 1000,
    rate_hz: float = 0.0,
    priority: int = 0,
) -> dict[str, Any]:
    """The suite's message graph for ``duration_s`` [s] of wall time, in stand-ins of its own.

    Parameters
    ----------
    duration_s : float
        The measured window [s, wall time], after ``warmup_steps`` steps.
    simulate : bool
        The sim stand-in steps lwr_sim's physics once per step, as the physics' floor does.
    warmup_steps : int
        Steps before the window.
    rate_hz : float
        0 for lockstep, else real time on a wall clock at this rate [Hz].
    priority : int
        SCHED_FIFO priority of the sim's and the controller's loops (0 = default scheduling), as lwr_sim's and the
        controller's under the priority option.

    Returns
    -------
    dict
        ``steps``, ``wall_s``, ``steps_per_s``, ``rtf`` (simulated seconds per wall second, at 1 ms per step),
        ``simulate`` and ``cpu_us_per_step`` {process: µs, ``total``}: each stand-in's CPU time (all its threads,
        from /proc) over the window, per step, under the name of the suite's process it stands for
        (:data:`PROCESSES`). In real time also the figures of a real-time run of the suite: ``rate_hz``,
        ``realtime_priority``, ``scheduling``, ``late_fraction``, ``latency_us`` {``median``, ``p99``,
        ``samples``, ``never_fraction``} of every state of the window, and ``latency_histogram_us``. Always
        ``niceness`` {process: the niceness values of its threads at the window's end}: the recorder's stand-in
        has that of the suite's recorder in such a run (:func:`dcreact_ros.scenarios.runner.recorder_niceness`).

    Raises
    ------
    RuntimeError
        When a stand-in fails or ends early, or the sim stand-in gives no figures in time.
    """
    import selectors
    import tempfile

    from dcreact_ros.ros.domains import claim_domain
    from dcreact_ros.ros.pingpong import end_processes
    from dcreact_ros.scenarios.runner import cpu_seconds, nice_command, recorder_niceness, thread_niceness

    # Start-up and warm-up, the window, the drain, the teardown, with room for a machine at half speed.
    deadline = time.monotonic() + 2 * GRAPH_TIMEOUT_S + duration_s + warmup_steps * 0.01 + DRAIN_S + 60.0
    realtime = str(int(rate_hz > 0))
    with claim_domain(), contextlib.ExitStack() as stack:
        errors = {role: stack.enter_context(tempfile.TemporaryFile("w+")) for role in ROLES}
        # The recorder's stand-in at the niceness the suite's recorder has in such a run.
        niceness = {"recorder": recorder_niceness(rate_hz > 0, priority)}
        processes = {
            role: subprocess.Popen(
                [*nice_command(niceness.get(role, 0)), *_MODULE, role, realtime, str(int(priority)), str(os.getpid())],
                stdout=subprocess.DEVNULL,
                stderr=errors[role],
            )
            for role in ROLES[1:]
        }
        sim_args = [*_MODULE, "sim", repr(float(duration_s)), str(int(warmup_steps)), str(int(simulate))]
        sim_args += [repr(float(rate_hz)), str(int(priority)), str(os.getpid())]
        processes["sim"] = sim = subprocess.Popen(sim_args, stdout=subprocess.PIPE, stderr=errors["sim"])
        stack.callback(end_processes, processes.values())
        assert sim.stdout is not None
        lines: list[str] = []
        before: dict[str, float | None] = {}
        after: dict[str, float | None] = {}
        nice: dict[str, list[int]] = {}
        ended: list[str] = []
        pending = b""
        with selectors.DefaultSelector() as selector:
            selector.register(sim.stdout, selectors.EVENT_READ)
            # Unbuffered reads: each line is seen as it comes (the window's edges time its CPU reading), and the
            # figures end the wait even if the stand-in then hangs in its teardown.
            while not lines and time.monotonic() < deadline:
                if not selector.select(timeout=1.0):
                    continue
                chunk = os.read(sim.stdout.fileno(), 65536)
                if not chunk:
                    break  # the sim stand-in has ended
                *complete, pending = (pending + chunk).split(b"\n")
                for line in (raw.decode().strip() for raw in complete):
                    if line == WINDOW:
                        before = {role: cpu_seconds(p.pid) for role, p in processes.items()}
                    elif line == WINDOW_END:
                        after = {role: cpu_seconds(p.pid) for role, p in processes.items()}
                        nice = {PROCESSES[role]: thread_niceness(p.pid) for role, p in processes.items()}
                        ended = [role for role, p in processes.items() if role != "sim" and p.poll() is not None]
                    elif line:
                        lines.append(line)
        if ended or not (lines and before and after):

            def tail(role: str) -> str:
                errors[role].seek(0)
                return errors[role].read().strip()[-1500:]

            which = ended or ["sim"]
            raise RuntimeError(
                f"the message graph's floor failed: {', '.join(which)} ended early or gave no figures; "
                + "; ".join(f"{role}: {tail(role) or 'no output'}" for role in which)
            )
    figures = json.loads(lines[-1])
    steps = max(int(figures["steps"]), 1)
    cpu = {
        PROCESSES[role]: (after[role] - before[role]) * 1e6 / steps
        for role in ROLES
        if before.get(role) is not None and after.get(role) is not None
    }
    cpu["total"] = sum(cpu.values())
    figures.update(rtf=figures["steps_per_s"] * STEP_NS * 1e-9, cpu_us_per_step=cpu, simulate=bool(simulate))
    figures["niceness"] = nice
    return figures


def main(argv: list[str]) -> int:
    """One stand-in, by its command line: ``sim DURATION WARMUP SIMULATE RATE PRIORITY PARENT`` or ``ROLE REALTIME
    PRIORITY PARENT``, PARENT being the process id of the process that starts it."""
    usage = f"usage: python -m dcreact_ros.ros.graph_floor ROLE REALTIME PRIORITY PARENT (ROLE one of {ROLES})"
    if len(argv) != (7 if argv and argv[0] == "sim" else 4):
        raise SystemExit(usage)
    from dcreact_ros.ros.pingpong import parent_alive

    parent = int(argv[-1])
    if not parent_alive(parent):
        return 1
    if argv[0] == "sim":
        return _sim(float(argv[1]), int(argv[2]), bool(int(argv[3])), float(argv[4]), int(argv[5]), parent)
    return _stand_in(argv[0], parent, bool(int(argv[1])), int(argv[2]))


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
