"""ROS test plumbing: one ROS domain per test, in-process executors, service calls and node subprocesses.

Every test that touches DDS gets its own ``ROS_DOMAIN_ID`` (:func:`dcreact_ros.ros.domains.claim_domain`:
a file lock, so that concurrent pytest runs on one machine never share a domain), and discovery
is limited to this host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``). In-process nodes are spun
with the executor the suite's executables use (:class:`dcreact_ros.ros.executor.WaitSetExecutor`),
so that the polled path that runs in production is the one the tests exercise.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_srvs.srv import Trigger

from dcreact_ros.ros.domains import claim_domain, use_discovery_profile
from dcreact_ros.ros.executor import WaitSetExecutor

__all__ = ["BIN", "CONFIG", "RECORD_QOS", "ROOT", "NodeProcess", "RosHarness", "call_service", "claim_domain"]

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "dcreact.yaml"

#: For a test's reader of a 1 kHz stream that it must record whole: reliable and volatile like the
#: suite's CONTROL_QOS writers, but with 1 s of backlog, since lockstep does not wait for a recorder
#: that a loaded machine makes fall behind (at depth 10 it would lose samples).
RECORD_QOS = QoSProfile(depth=1000)

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
use_discovery_profile()  # before any participant of this process


class RosHarness:
    """An rclpy context of its own, on a given domain, with one executor for the nodes of a test.

    The executor is the suite's own :class:`~dcreact_ros.ros.executor.WaitSetExecutor` (what
    ``run_node`` spins the executables with), so in-process nodes run their production path:
    cached wait set, drained subscriptions, ``dcreact_polled`` subscriptions taken only by their
    node, services, clients and QoS events polled every ``EVENT_POLL_S``.
    """

    def __init__(self, domain_id: int) -> None:
        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = WaitSetExecutor(context=self.context)
        self.nodes: list[Node] = []
        #: The plain helper nodes made with :meth:`node` (the first one makes the service calls).
        self.helpers: list[Node] = []

    def node(self, name: str, **kwargs: Any) -> Node:
        """A plain helper node in this context."""
        node = self.add(Node(name, context=self.context, **kwargs))
        self.helpers.append(node)
        return node

    def add(self, node: Node) -> Node:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float, what: str = "condition") -> None:
        """Spin until ``predicate()`` holds; fail the test with ``what`` after ``timeout_s`` of wall time."""
        end = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def shutdown(self) -> None:
        for node in reversed(self.nodes):
            close = getattr(node, "close", None)
            if callable(close):
                close()
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=self.context)


def add_node(ros: RosHarness, node_class: Any, **params: Any) -> Any:
    """Build ``node_class`` in the harness's context with ``params`` as its parameter overrides, and spin it."""
    overrides = [Parameter(name, value=value) for name, value in params.items()]
    return ros.add(node_class(context=ros.context, parameter_overrides=overrides))


def publish_robot_description(ros: RosHarness, text: str, topic: str = "/robot_description") -> None:
    """Publish a URDF once, latched with robot_state_publisher's QoS, from a node of the test."""
    from std_msgs.msg import String

    from dcreact_ros.ros.description import DESCRIPTION_QOS

    publisher = ros.node("robot_state_publisher").create_publisher(String, topic, DESCRIPTION_QOS)
    publisher.publish(String(data=text))


def unsupervised_controller(ros: RosHarness, **params: Any) -> Any:
    """The reaction controller with no observer and no monitor required: only its states are supervised."""
    from dcreact_ros.nodes.reaction_controller import ReactionControllerNode

    return add_node(ros, ReactionControllerNode, require_observer=False, require_monitor=False, **params)


def call_service(
    ros: RosHarness,
    node_name: str,
    service: str,
    srv_type: Any = Trigger,
    request: Any = None,
    timeout_s: float = 10.0,
) -> Any:
    """Call ``/node_name/service`` and wait (spinning the harness) for its response.

    ``srv_type`` is the service type (std_srvs/Trigger by default), ``request`` its request (default: an
    empty one). The client lives on the harness's first helper node (one is made if the test has none)
    and is destroyed after the call. Fails the test after ``timeout_s`` of wall time without the service
    or without its response.
    """
    node = ros.helpers[0] if ros.helpers else ros.node("service_caller")
    client = node.create_client(srv_type, f"/{node_name}/{service}")
    try:
        ros.spin_until(client.service_is_ready, timeout_s, f"service /{node_name}/{service}")
        future = client.call_async(request if request is not None else srv_type.Request())
        ros.spin_until(future.done, timeout_s, f"response of /{node_name}/{service}")
        return future.result()
    finally:
        node.destroy_client(client)


#: The executables that run the 1 kHz loop's nodes, with the prefix their ``-p`` overrides of the loop's options
#: need (reaction_stack hosts the controller beside other nodes: the option is the controller's).
LOOP_EXECUTABLES = (("lwr_sim", ""), ("reaction_controller", ""), ("reaction_stack", "reaction_controller:"))


class LoggedProcess:
    """A subprocess whose output goes to a log file; stopped by a signal, then SIGKILL."""

    def __init__(
        self, cmd: Sequence[str], log_path: Path, env: Mapping[str, str] | None = None, cwd: Path | None = None
    ) -> None:
        self.log_path = log_path
        self._log: IO[str] = open(log_path, "w")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            list(cmd), stdout=self._log, stderr=subprocess.STDOUT, env=dict(env or os.environ), text=True, cwd=cwd
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def send_signal(self, sig: int) -> None:
        if self.alive():
            self.proc.send_signal(sig)

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 10.0) -> int:
        """Stop with ``sig`` (then SIGKILL after ``timeout_s``); returns the exit code."""
        if self.alive():
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        if not self._log.closed:
            self._log.close()
        return self.proc.returncode

    def wait(self, timeout_s: float) -> int:
        return self.proc.wait(timeout=timeout_s)


class NodeProcess(LoggedProcess):
    """A node started from its installed executable, the way ``ros2 run`` starts it."""

    def __init__(
        self,
        executable: str,
        ros_args: Sequence[str] = (),
        log_dir: Path | None = None,
        env: dict[str, str] | None = None,
        args: Sequence[str] = (),
        executable_dir: Path = BIN,
        cwd: Path | None = None,
    ) -> None:
        self.executable = executable
        log_dir = log_dir or Path(tempfile.mkdtemp(prefix="dcreact_logs_"))
        log_dir.mkdir(parents=True, exist_ok=True)
        cmd = [str(executable_dir / executable), *args]
        if ros_args:
            cmd += ["--ros-args", *ros_args]
        super().__init__(cmd, log_dir / f"{executable}.log", env, cwd)
