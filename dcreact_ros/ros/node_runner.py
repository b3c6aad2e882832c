"""One ``main()`` for every node (or several nodes in one process): init, build, spin, and a clean exit on
SIGINT/SIGTERM.

A bad start-up parameter ends the process with exit code 2 and a one-line error
that names the parameter, instead of a traceback.
"""

from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import json
import os
import queue
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from dcreact_ros.cpu_latency import NO_LIMIT_US, CpuLatencyHold, valid_limit_us
from dcreact_ros.idle_poll import IdlePollers
from dcreact_ros.ros.domains import SUITE_CONTROL_VARIABLE
from dcreact_ros.ros.io import EXECUTOR_VARIABLE
from dcreact_ros.ros.params import ParameterError

__all__ = ["EXIT_BAD_PARAMETER", "LoopThreads", "requested_priority", "run_node"]

EXIT_BAD_PARAMETER = 2

#: Longest wait of a node's executor before it looks for a stop request [s].
STOP_POLL_S = 0.1
#: Longest teardown of rcl and DDS after the node has finished [s] (about 0.3 s; a loaded machine is slower).
TEARDOWN_TIMEOUT_S = 10.0


#: Executors a node can spin in (``DCREACT_EXECUTOR``); see BENCHMARKS.md for their cost.
EXECUTORS = ("waitset", "single", "events")


def make_executor(kind: str | None = None) -> Executor:
    """The executor for a node.

    ``waitset`` (default): :class:`dcreact_ros.ros.executor.WaitSetExecutor`; ``single``: rclpy's
    SingleThreadedExecutor; ``events``: rclpy's experimental EventsExecutor.
    """
    kind = kind or os.environ.get(EXECUTOR_VARIABLE, "waitset")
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


def _thread_ids() -> set[int]:
    """The ids of this process's threads (Linux)."""
    return {int(tid) for tid in os.listdir("/proc/self/task")}


class LoopThreads:
    """The priority option: the 1 kHz loop's threads under SCHED_FIFO at ``priority`` while the loop spins.

    The loop's threads are the spinning thread and the threads that ``rclpy.init`` and the process's DDS
    participant create (Fast DDS's receive, event and watchdog threads, rmw's graph listener): all of them,
    so that the spinning thread never waits at a high priority for data that a normal-priority DDS thread
    must deliver (a priority inversion on 2 cores; measured: 30 to 38 % of the steps late with the DDS threads
    left out). They are found by what is new between :meth:`before_threads` and :meth:`after_threads`, so the
    BLAS worker threads numpy started at import, which spin-wait, stay under the default scheduling, and so
    do threads that building a node starts. Everything but the loop (imports, ``rclpy.init``, the
    participant's creation, building, stopping and tearing down nodes) runs under the default scheduling:
    under SCHED_FIFO on 2 cores that work would shut every other process out of a core meanwhile (measured: a
    normal process's 10 ms sleep woke up at worst 18.6 ms late at the median of 20 runs' start-ups while lwr_sim
    and the controller made their participants under SCHED_FIFO, 5.0 ms with them made under the default
    scheduling; up to 74 ms while they built their nodes under SCHED_FIFO).

    Needs CAP_SYS_NICE (root, or an rtprio limit); without it :attr:`priority` is 0, nothing changes and
    :attr:`description` says why. ``priority`` 0 leaves the scheduling alone.
    """

    def __init__(self, priority: int) -> None:
        self.priority = 0
        self._threads: list[int] = []
        self._before: set[int] = set()
        if priority <= 0:
            self.description = "default scheduling"
            return
        try:  # asked once, at start-up: the loop's entries and exits must not fail
            policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            os.sched_setscheduler(0, policy, param)
        except (PermissionError, OSError, AttributeError) as exc:
            self.description = f"SCHED_FIFO {priority} refused ({exc}); default scheduling"
            return
        self.priority = priority
        self.description = f"SCHED_FIFO priority {priority} for the spinning thread and the DDS threads"

    def before_threads(self) -> None:
        """Just before ``rclpy.init``: the threads that exist now are not the loop's."""
        if self.priority:
            self._before = _thread_ids()

    def after_threads(self) -> None:
        """Once the process's participant exists (:func:`_anchor_node`): the threads made since are the loop's."""
        if self.priority:
            self._threads = sorted(_thread_ids() - self._before)

    @contextlib.contextmanager
    def spinning(self) -> Iterator[None]:
        """The spinning thread and the loop's threads under SCHED_FIFO for the block (the spin loop), then the
        default scheduling again (nothing without the option)."""
        self._set(os.SCHED_FIFO, self.priority)
        try:
            yield
        finally:
            self._set(os.SCHED_OTHER, 0)

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """Inside :meth:`spinning`, the default scheduling for the block (the runner's stop and start), then the
        loop's again."""
        self._set(os.SCHED_OTHER, 0)
        try:
            yield
        finally:
            self._set(os.SCHED_FIFO, self.priority)

    def _set(self, policy: int, priority: int) -> None:
        if not self.priority:
            return
        os.sched_setscheduler(0, policy, os.sched_param(priority))
        for tid in self._threads:
            with contextlib.suppress(ProcessLookupError):  # a thread that has ended
                os.sched_setscheduler(tid, policy, os.sched_param(priority))


def _anchor_node(name: str) -> Node:
    """A hidden node (no services, not spun) that holds this process's DDS participant.

    Fast DDS creates its threads with the participant, at the first node: made by this one, right after
    ``rclpy.init``, they are there for :meth:`LoopThreads.after_threads` before the nodes are built.
    rmw_fastrtps destroys the participant with the last node, so it also lets a process build new nodes
    without a new discovery (the suite's reused runs), and the participant's destruction (it hung once in
    some 40 stops, in ``DomainParticipant::set_listener``) waits for the process's end.
    """
    return Node(
        f"_{name}_process",
        use_global_arguments=False,  # a process-wide -r __node:=... renames the process's own nodes only
        enable_rosout=False,
        start_parameter_services=False,
        parameter_overrides=[Parameter("start_type_description_service", value=False)],
    )


#: What a node factory builds: one node, or the nodes of one process (closed and destroyed in this order).
Built = Node | Sequence[Node]


def _as_nodes(built: Built) -> tuple[Node, ...]:
    return (built,) if isinstance(built, Node) else tuple(built)


def run_node(factory: Callable[..., Built], name: str, args: Sequence[str] | None = None) -> int:
    """Run one node (or the nodes of one process) until shutdown.

    Parameters
    ----------
    factory : callable
        Builds the node, or a sequence of nodes (after ``rclpy.init``), with rclpy Node's keyword arguments;
        may raise ParameterError.
    name : str
        Node name (the executable's, for several), for the error message.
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
        # Read before rclpy.init: the threads it and the participant create are the loop's (LoopThreads).
        loop = LoopThreads(requested_priority(argv, name))
        loop.before_threads()
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl's argument parser raises RCLError/RuntimeError on bad --ros-args
        print(f"[{name}] invalid command line arguments: {exc}", file=sys.stderr, flush=True)
        return EXIT_BAD_PARAMETER
    stop = _StopRequest()
    nodes: tuple[Node, ...] = ()
    control: _SuiteControl | None = None
    anchor: Node | None = None
    try:
        # Under the priority option the DDS threads must be made now; a runner's process keeps its participant.
        anchor = _anchor_node(name) if loop.priority or os.environ.get(SUITE_CONTROL_VARIABLE) else None
        loop.after_threads()
        try:
            nodes = _as_nodes(factory())
        except ParameterError as exc:
            print(f"[{name}] invalid parameter: {exc}", file=sys.stderr, flush=True)
            return EXIT_BAD_PARAMETER
        _log_scheduling(nodes, loop.description)
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        control = _SuiteControl.from_environment(executor, loop)
        profiler = _profiler()
        try:
            # A signal is seen within STOP_POLL_S: every wait of the executor is bounded by it.
            with loop.spinning(), CpuLatencyHold() as latency, IdlePollers() as pollers:
                _hold_loop_options(nodes, loop, latency, pollers)
                while not stop.requested and rclpy.ok():
                    executor.spin_once(timeout_sec=STOP_POLL_S)
                    if control is not None and control.pending():
                        nodes = control.serve(nodes, factory, name, loop.description)
                        _hold_loop_options(nodes, loop, latency, pollers)
                    if control is not None and control.runner_gone:
                        break
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if profiler is not None:
                profiler.disable()
                profiler.dump_stats(os.path.join(os.environ[PROFILE_DIR_VARIABLE], f"{name}.prof"))
            for node in nodes:
                _close(node)
            executor.shutdown(timeout_sec=1.0)
        return 0
    finally:
        # The node's work is done (a recorder's bag is closed); what is left is rcl's and DDS's teardown, in which
        # Fast DDS's participant destruction can deadlock (seen once at the end of a study: the process waited for
        # the runner's SIGKILL). Bounded: after TEARDOWN_TIMEOUT_S the threads' stacks go to the log and the
        # process ends with code 1.
        # Disarmed however the teardown ends: one that raised must not kill, seconds later, a caller that goes on.
        faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT_S, exit=True)
        try:
            stop.restore()
            for node in nodes:
                node.destroy_node()
            if anchor is not None:
                anchor.destroy_node()
            rclpy.try_shutdown()
        finally:
            faulthandler.cancel_dump_traceback_later()


def _log_scheduling(nodes: tuple[Node, ...], scheduling: str) -> None:
    for node in nodes:
        if node.has_parameter("realtime_priority"):
            node.get_logger().info(f"scheduling: {scheduling}")


def _asking(
    nodes: tuple[Node, ...], name: str, valid: Callable[[Any], bool], expected: str, topic: str
) -> list[tuple[Node, Any]]:
    """The nodes that declare the loop option ``name``, with its value, where that value is ``valid``.

    A value that is not (a node of one's own may declare the name without the schema) is ignored with a warning
    naming ``expected``: it must not end the loop.
    """
    asking: list[tuple[Node, Any]] = []
    for node in nodes:
        if not node.has_parameter(name):
            continue
        value = node.get_parameter(name).value
        if valid(value):
            asking.append((node, value))
        else:
            node.get_logger().warning(f"{topic}: {name} must be {expected}, got {value!r}")
    return asking


def _report_hold(nodes: list[Node], topic: str, text: str, held: bool) -> None:
    for node in nodes:
        (node.get_logger().info if held else node.get_logger().warning)(f"{topic}: {text}")


def _hold_loop_options(
    nodes: tuple[Node, ...], loop: LoopThreads, latency: CpuLatencyHold, pollers: IdlePollers
) -> None:
    """The CPU latency limit and the idle pollers as the process's nodes ask for them, at the loop's start and after
    each of the runner's stops and starts."""
    _hold_latency(nodes, latency)
    with loop.paused():  # the pollers start under the default scheduling: a child inherits the loop's SCHED_FIFO
        _hold_idle_poll(nodes, pollers)


def _hold_latency(nodes: tuple[Node, ...], latency: CpuLatencyHold) -> None:
    """Hold the lowest ``cpu_latency_us`` (≥ 0) the process's nodes ask for while the loop spins; none: release."""
    wanted = [
        (node, value)
        for node, value in _asking(
            nodes, "cpu_latency_us", valid_limit_us, f"an int in -1..{NO_LIMIT_US}", "cpu latency"
        )
        if value >= 0
    ]
    text = latency.hold(min(value for _, value in wanted) if wanted else -1)
    _report_hold([node for node, _ in wanted], "cpu latency", text, latency.limit_us is not None)


def _hold_idle_poll(nodes: tuple[Node, ...], pollers: IdlePollers) -> None:
    """Hold the idle pollers while any of the process's nodes has ``idle_poll`` true; release them when the nodes
    built ask for none. Between a reused suite's runs (no nodes) they stay as they are: the runner reuses a process
    only for runs with the same ``idle_poll``."""
    if not nodes:
        return
    asking = [node for node, value in _asking(nodes, "idle_poll", _is_bool, "a bool", "idle poll") if value]
    if not asking:
        pollers.release()
        return
    _report_hold(asking, "idle poll", pollers.hold(), bool(pollers.cpus))


def _is_bool(value: Any) -> bool:
    return isinstance(value, bool)


def _close(node: Node) -> None:
    close = getattr(node, "close", None)
    if callable(close):
        close()


class _SuiteControl:
    """A new node in the same process, on the runner's request: one DDS participant, no imports, for every run.

    Commands come on stdin, one JSON object per line; each is answered on the reply descriptor with
    ``{"ok": bool, "error": str}``:

    * ``{"op": "stop"}``: close the node (as at SIGINT) and destroy it; the process and its participant stay.
    * ``{"op": "start", "args": [...], "log": path}``: log into ``path`` from now on, and build a new node with
      ``args`` (``--ros-args ...``) as its only arguments, exactly as at start-up.

    A node built like this is a fresh one: everything the run depends on is made by its constructor. A process
    of several nodes stops and builds all of them together.
    """

    def __init__(self, executor: Executor, reply_fd: int, loop: LoopThreads | None = None) -> None:
        self._executor = executor
        self._loop = loop or LoopThreads(0)
        self._reply_fd = reply_fd
        self._commands: queue.Queue[dict[str, Any]] = queue.Queue()
        self._pending = threading.Event()
        self.runner_gone = False
        threading.Thread(target=self._read, name="suite_control", daemon=True).start()

    @classmethod
    def from_environment(cls, executor: Executor, loop: LoopThreads | None = None) -> _SuiteControl | None:
        fd = os.environ.get(SUITE_CONTROL_VARIABLE)
        return cls(executor, int(fd), loop) if fd else None

    def _read(self) -> None:
        for line in sys.stdin:
            try:
                command = json.loads(line)
            except ValueError:
                command = {"op": "invalid", "line": line.strip()}
            self._commands.put(command)
            self._pending.set()
            self._executor.wake()
        # End of stdin: the runner is gone (killed, say). The process stops as at SIGINT rather than stay on the
        # ROS domain, which the next run on this machine may claim.
        self.runner_gone = True
        self._executor.wake()

    def pending(self) -> bool:
        # An Event's flag, read without a lock: this is asked after every wake-up of the 1 kHz loop.
        return self._pending.is_set()

    def serve(
        self, nodes: tuple[Node, ...], factory: Callable[..., Built], name: str, scheduling: str
    ) -> tuple[Node, ...]:
        """Carry out the queued commands; the nodes the process runs afterwards (none after a stop)."""
        with self._loop.paused():  # not the loop's work
            return self._serve(nodes, factory, name, scheduling)

    def _serve(
        self, nodes: tuple[Node, ...], factory: Callable[..., Built], name: str, scheduling: str
    ) -> tuple[Node, ...]:
        self._pending.clear()
        while not self._commands.empty():
            command = self._commands.get()
            error = ""
            try:
                if command.get("op") == "stop":
                    for node in nodes:
                        _close(node)
                    for node in nodes:
                        self._executor.remove_node(node)
                        # Answered once it is gone: the next run's nodes must not meet any of its endpoints.
                        node.destroy_node()
                    nodes = ()
                elif command.get("op") == "start" and not nodes:
                    _log_into(str(command["log"]))
                    nodes = _as_nodes(factory(cli_args=list(command["args"]), use_global_arguments=False))
                    _log_scheduling(nodes, scheduling)
                    for node in nodes:
                        self._executor.add_node(node)
                else:
                    error = f"cannot {command.get('op')!r} now (node {'running' if nodes else 'stopped'})"
            except ParameterError as exc:
                error = f"invalid parameter: {exc}"
                print(f"[{name}] {error}", file=sys.stderr, flush=True)
            except Exception as exc:  # the runner reports it and stops the suite; this process stays answerable
                error = f"{type(exc).__name__}: {exc}"
                print(f"[{name}] {error}", file=sys.stderr, flush=True)
            self._answer(error)
        return nodes

    def _answer(self, error: str) -> None:
        os.write(self._reply_fd, (json.dumps({"ok": not error, "error": error}) + "\n").encode())


def _log_into(path: str) -> None:
    """Point this process's stdout and stderr (Python's and rcutils' console output) at ``path``."""
    sys.stdout.flush()
    sys.stderr.flush()
    ctypes.CDLL(None).fflush(None)  # C's buffered stdout too (PyBullet prints there)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        os.dup2(fd, 1)
        os.dup2(fd, 2)
    finally:
        os.close(fd)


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
