"""One ``main()`` for every node: init, build, spin, and a clean exit on SIGINT/SIGTERM.

A bad start-up parameter ends the process with exit code 2 and a one-line error
that names the parameter, instead of a traceback.
"""

from __future__ import annotations

import faulthandler
import signal
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from dcreact_ros.ros.params import ParameterError

__all__ = ["EXIT_BAD_PARAMETER", "apply_realtime_priority", "run_node"]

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
    import os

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


def apply_realtime_priority(priority: int) -> str:
    """Put every thread of this process (DDS's included) under SCHED_FIFO at ``priority``.

    This is what a 1 kHz robot link wants on a shared machine: the loop's threads pre-empt the
    rest, so a busy recorder or analysis cannot make the controller miss its step. It needs
    CAP_SYS_NICE (root, or an rtprio limit); without it nothing changes and the reason is
    returned. ``priority`` 0 leaves the scheduling alone.

    Returns
    -------
    str
        What was done, for the log.
    """
    import os

    if priority <= 0:
        return "default scheduling"
    try:
        threads = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        threads = [0]
    try:
        for tid in threads:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as exc:
        return f"SCHED_FIFO {priority} refused ({exc}); default scheduling"
    return f"SCHED_FIFO priority {priority} on {len(threads)} threads"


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
        rclpy.init(args=list(sys.argv if args is None else args), signal_handler_options=SignalHandlerOptions.NO)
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
        priority = node.get_parameter("realtime_priority").value if node.has_parameter("realtime_priority") else 0
        if priority:
            node.get_logger().info(apply_realtime_priority(int(priority)))
        executor = make_executor()
        executor.add_node(node)
        try:
            # A signal is seen within STOP_POLL_S: every wait of the executor is bounded by it.
            while not stop.requested and rclpy.ok():
                executor.spin_once(timeout_sec=STOP_POLL_S)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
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
