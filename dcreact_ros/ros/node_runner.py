"""One ``main()`` for every node: init, build, spin, and a clean exit on SIGINT/SIGTERM.

A bad start-up parameter ends the process with exit code 2 and a one-line error
that names the parameter, instead of a traceback.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from dcreact_ros.ros.params import ParameterError

__all__ = ["EXIT_BAD_PARAMETER", "apply_realtime_priority", "requested_priority", "run_node"]

EXIT_BAD_PARAMETER = 2

#: Longest wait of a node's executor before it looks for a stop request [s].
STOP_POLL_S = 0.1


#: Executors a node can spin in (``DCREACT_EXECUTOR``); see BENCHMARKS.md for their cost.
EXECUTORS = ("waitset", "single", "events")


def make_executor(kind: str | None = None) -> Executor:
    """The executor for a node.

    ``waitset`` (default): :class:`dcreact_ros.ros.executor.WaitSetExecutor`; ``single``: rclpy's
    SingleThreadedExecutor; ``events``: rclpy's experimental EventsExecutor.
    """
    kind = kind or os.environ.get("DCREACT_EXECUTOR", "waitset")
    if kind == "waitset":
        from dcreact_ros.ros.executor import WaitSetExecutor

        return WaitSetExecutor()
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        return SingleThreadedExecutor()
    raise ValueError(f"DCREACT_EXECUTOR must be one of {EXECUTORS}, got {kind!r}")


def requested_priority(args: Sequence[str], node_name: str) -> int:
    """The ``realtime_priority`` a node's command line asks for, read before ``rclpy.init``.

    Looks at ``-p``/``--param`` ``[node:]realtime_priority:=N`` and at the ``--params-file`` YAML files
    (the node's block or ``/**``), later ones winning as in rcl. 0 when none asks (or when a value
    cannot be read: the parameter's own validation then reports it).
    """
    import yaml

    priority = 0
    tokens = list(args)
    in_ros_args = False
    for i, token in enumerate(tokens):
        if token == "--ros-args":
            in_ros_args = True
            continue
        if not in_ros_args or i + 1 >= len(tokens):
            continue
        value = tokens[i + 1]
        if token in ("-p", "--param"):
            name, sep, text = value.partition(":=")
            if sep and name.split(":")[-1] == "realtime_priority" and name.split(":")[0] in (name, node_name):
                with contextlib.suppress(ValueError):
                    priority = int(text)
        elif token == "--params-file":
            try:
                with open(value) as handle:
                    document = yaml.safe_load(handle) or {}
            except (OSError, yaml.YAMLError):
                continue
            for key in ("/**", node_name, f"/{node_name}"):
                block = (document.get(key) or {}).get("ros__parameters", {}) if isinstance(document, dict) else {}
                if isinstance(block, dict) and isinstance(block.get("realtime_priority"), int):
                    priority = block["realtime_priority"]
    return priority


def apply_realtime_priority(priority: int) -> str:
    """Put this thread under SCHED_FIFO at ``priority``, before rclpy creates DDS's threads.

    Call it before ``rclpy.init``: the threads created afterwards (Fast DDS's receive and event threads)
    inherit the policy, so the 1 kHz loop's threads pre-empt the rest of the machine together and the
    spinning thread never waits at a high priority for data that a normal-priority DDS thread must
    deliver (a priority inversion on 2 cores). Threads that already exist keep the default scheduling,
    among them the BLAS worker threads numpy started at import, which spin-wait and must not do so at
    a real-time priority. It needs CAP_SYS_NICE (root, or an rtprio limit); without it nothing changes
    and the reason is returned. ``priority`` 0 leaves the scheduling alone.

    Returns
    -------
    str
        What was done, for the log.
    """
    if priority <= 0:
        return "default scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as exc:
        return f"SCHED_FIFO {priority} refused ({exc}); default scheduling"
    return f"SCHED_FIFO priority {priority} for the spinning thread and the DDS threads"


def run_node(factory: Callable[[], Node], name: str, args: Sequence[str] | None = None) -> int:
    """Run one node until shutdown.

    Parameters
    ----------
    factory : callable
        Builds the node (after ``rclpy.init``); may raise ParameterError.
    name : str
        Node name, for the error message.
    args : sequence of str, optional
        Command line (default ``sys.argv``), including ``--ros-args``.

    Returns
    -------
    int
        Process exit code: 0, or 2 for an invalid parameter.
    """
    # A crash in native code (rmw, PyBullet, compression) then leaves a Python traceback in the log.
    faulthandler.enable()
    try:
        # rclpy's own signal handling shuts the context down from a thread of its own while the node
        # is still running; the stop is ours instead: finish the node's work (close the bag), then
        # take ROS down, in that order.
        argv = list(sys.argv if args is None else args)
        # Before rclpy.init, so that the DDS threads it creates inherit the policy (see apply_realtime_priority).
        scheduling = apply_realtime_priority(requested_priority(argv, name))
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl's argument parser raises RCLError/RuntimeError on bad --ros-args
        print(f"[{name}] invalid command line arguments: {exc}", file=sys.stderr, flush=True)
        return EXIT_BAD_PARAMETER
    stop = _StopRequest()
    node: Node | None = None
    try:
        try:
            node = factory()
        except ParameterError as exc:
            print(f"[{name}] invalid parameter: {exc}", file=sys.stderr, flush=True)
            return EXIT_BAD_PARAMETER
        if node.has_parameter("realtime_priority"):
            node.get_logger().info(f"scheduling: {scheduling}")
        executor = make_executor()
        executor.add_node(node)
        profiler = _profiler()
        try:
            # A signal is seen within STOP_POLL_S: every wait of the executor is bounded by it.
            while not stop.requested and rclpy.ok():
                executor.spin_once(timeout_sec=STOP_POLL_S)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if profiler is not None:
                profiler.disable()
                profiler.dump_stats(os.path.join(os.environ[PROFILE_DIR_VARIABLE], f"{node.get_name()}.prof"))
            if node is not None:
                close = getattr(node, "close", None)
                if callable(close):
                    close()
            executor.shutdown(timeout_sec=1.0)
        return 0
    finally:
        stop.restore()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


#: A directory in this variable makes every node profile its spin loop with cProfile and write
#: ``<dir>/<node name>.prof`` when it stops (``python -m pstats``, snakeviz), for BENCHMARKS.md.
PROFILE_DIR_VARIABLE = "DCREACT_PROFILE_DIR"


def _profiler() -> Any:
    directory = os.environ.get(PROFILE_DIR_VARIABLE)
    if not directory:
        return None
    import cProfile

    os.makedirs(directory, exist_ok=True)
    profiler = cProfile.Profile()
    profiler.enable()
    return profiler


class _StopRequest:
    """SIGINT and SIGTERM ask for a stop (a second one interrupts at once); ``restore()`` undoes it."""

    def __init__(self) -> None:
        self.requested = False
        self._previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}

    def _on_signal(self, signum: int, frame: object) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
