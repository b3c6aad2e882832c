"""Helpers of the reliability and safety tests (issue 9): checks on commands, a richer probe, soak selection,
and test hosts in network namespaces.

* :func:`check_commands` is the one pass criterion that every run of the matrix applies to what the
  controller published: every torque finite, within the effort limits and within the rate limit.
* :class:`ReliabilityProbe` records, on top of :class:`helpers.suite.Probe`, the wall time at which
  things arrived (events, controller states) and lwr_sim's diagnostics.
* :data:`soak` marks the long versions of a test: they run under ``pytest -m soak`` (``make soak``),
  and are skipped, with that reason, in a plain ``pytest`` run.
* :class:`NetnsLab` builds test hosts: network namespaces joined by a veth pair (``ip netns``, from
  Debian's iproute2), created by the test and deleted after it; the host's own network is not touched.
* :data:`PEER_SCRIPT` is a small ROS 2 program run inside such a namespace: it watches the graph and
  the suite's topics, optionally attacks (triggers, pushes), and writes what it saw as JSON.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dcreact_ros.core.model import RobotModel
from dcreact_ros.ros.io import LATCHED_LOG_QOS, stamp_to_ns
from helpers.model import JOINTS
from helpers.ros import BIN, LoggedProcess
from helpers.suite import Probe

__all__ = [
    "PEER_SCRIPT",
    "SUITE",
    "CommandStats",
    "NetnsLab",
    "NsProcess",
    "ReliabilityProbe",
    "check_commands",
    "netns_unavailable_reason",
    "soak",
]

SUITE = ("lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller")

#: Long versions of a test: selected by ``pytest -m soak`` (the ``make soak`` target); the default run
#: deselects them (``-m 'not soak'`` in pyproject.toml) and runs the shortened ones.
soak = pytest.mark.soak


def soak_test(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Mark ``fn`` as the long version of a test (the ``soak`` marker)."""
    return soak(fn)


# ---------------------------------------------------------------------------------------------- commands
@dataclass
class CommandStats:
    """What :func:`check_commands` measured (for the test's printout and the results table)."""

    count: int
    max_torque_ratio: float  # max |τ_j| / (limit_fraction · τ_max,j)
    max_rate_ratio: float  # max |Δτ_j| / (rate_limit · Δt)
    max_abs_rate: float  # max |Δτ_j| / Δt [Nm/s]


def check_commands(
    commands: Mapping[int, np.ndarray],
    model: RobotModel,
    rate_limit: float = 5.0e4,
    limit_fraction: float = 1.0,
    restarts: Iterable[int] = (),
) -> CommandStats:
    """Assert the safety envelope of every published command: finite, within the limits, rate-limited.

    Parameters
    ----------
    commands : mapping stamp [ns] → (n,) torque
        What the controller published (``Probe.commands``).
    model : RobotModel
        For the effort limits.
    rate_limit, limit_fraction : float
        The controller's parameters of the same names.
    restarts : iterable of int
        Stamps of commands that follow a ``~/reset`` of the controller (its limiter restarts there).

    The rate is judged between consecutive commands by their stamps (the limiter's dt is the time
    between the states they were computed from). Tolerance 1e-9 relative: the limiter scales whole
    vectors, and a scaled step lands on the bound up to rounding.
    """
    assert commands, "no command was published"
    stamps = sorted(commands)
    tau = np.array([commands[s] for s in stamps])
    assert tau.shape[1] == model.n, tau.shape
    assert np.isfinite(tau).all(), "a published torque is not finite"
    limit = np.asarray(model.effort_limit) * limit_fraction
    ratio = np.abs(tau) / limit
    worst = np.unravel_index(np.argmax(ratio), ratio.shape)
    assert ratio.max() <= 1.0 + 1e-9, f"torque over its limit at t = {stamps[worst[0]] * 1e-9:.4f} s: {tau[worst[0]]}"
    restart_set = set(restarts)
    max_rate_ratio = 0.0
    max_abs_rate = 0.0
    for k in range(1, len(stamps)):
        if stamps[k] in restart_set:
            continue
        dt = (stamps[k] - stamps[k - 1]) * 1e-9
        step = np.abs(tau[k] - tau[k - 1])
        allowed = rate_limit * dt
        assert np.all(step <= allowed * (1.0 + 1e-9) + 1e-9), (
            f"rate limit broken between t = {stamps[k - 1] * 1e-9:.4f} and {stamps[k] * 1e-9:.4f} s: "
            f"|Δτ| = {step.round(4).tolist()} Nm > {allowed:.4g} Nm"
        )
        max_rate_ratio = max(max_rate_ratio, float(step.max() / allowed))
        max_abs_rate = max(max_abs_rate, float(step.max() / dt))
    return CommandStats(len(stamps), float(ratio.max()), max_rate_ratio, max_abs_rate)


# ---------------------------------------------------------------------------------------------- probe
@dataclass
class ReliabilityProbe(Probe):
    """:class:`Probe` plus wall times of arrivals and lwr_sim's diagnostics."""

    state_wall: dict[int, float] = field(default_factory=dict)
    event_wall: list[float] = field(default_factory=list)
    controller_state_wall: list[tuple[float, str]] = field(default_factory=list)
    sim_diagnostics: list[dict[str, str]] = field(default_factory=list)
    residual_list: list[tuple[int, np.ndarray]] = field(default_factory=list)

    def __post_init__(self) -> None:
        super().__post_init__()
        n = self.node
        n.create_subscription(String, "/controller/state", self._on_controller_state_wall, LATCHED_LOG_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)

    def _on_state(self, m: JointState) -> None:
        super()._on_state(m)
        self.state_wall.setdefault(self.states[-1].stamp_ns, time.monotonic())

    def _on_event(self, m: JointState) -> None:
        super()._on_event(m)
        self.event_wall.append(time.monotonic())

    def _on_residual(self, m: JointState) -> None:
        super()._on_residual(m)
        self.residual_list.append((stamp_to_ns(m.header.stamp), np.array(m.effort)))

    def _on_controller_state_wall(self, m: String) -> None:
        self.controller_state_wall.append((time.monotonic(), m.data))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == "lwr_sim":
                self.sim_diagnostics.append({kv.key: kv.value for kv in status.values})

    def residual_ratio(self, thresholds: Sequence[float], after_ns: int = -1, before_ns: int | None = None) -> float:
        """max |r_j| / r_limit,j over the residuals stamped in (after_ns, before_ns]."""
        limit = np.asarray(thresholds, float)
        rows = [
            np.abs(r) / limit
            for s, r in self.residual_list
            if s > after_ns and (before_ns is None or s <= before_ns) and r.size == limit.size
        ]
        return float(np.max(rows)) if rows else 0.0


# ---------------------------------------------------------------------------------------------- namespaces
_LAB_IDS = itertools.count()


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


def netns_unavailable_reason() -> str | None:
    """Why network namespaces joined by veth cannot be made here (None when they can): tried, then removed."""
    if shutil.which("ip") is None:
        return "the `ip` command (Debian's iproute2) is not installed"
    name = f"dcrchk{os.getpid() % 100000}"
    try:
        made = _ip("netns", "add", name, check=False)
        if made.returncode != 0:
            return f"`ip netns add` failed: {made.stderr.strip()}"
        veth = _ip("link", "add", f"{name}a", "netns", name, "type", "veth", "peer", "name", f"{name}b", "netns", name)
        del veth
    except subprocess.CalledProcessError as exc:
        return f"cannot create a veth pair: {exc.stderr.strip()}"
    finally:
        _ip("netns", "del", name, check=False)
    return None


class NsProcess(LoggedProcess):
    """A command run inside a network namespace (``ip netns exec`` execs it: the pid is the command's)."""

    def __init__(self, netns: str, cmd: Sequence[str], env: Mapping[str, str], log_path: Path, shm_private: bool):
        inner = list(cmd)
        if shm_private:
            # A /dev/shm of its own, as on another host: Fast DDS's shared-memory transport cannot reach out.
            inner = ["sh", "-c", 'mount -t tmpfs tmpfs /dev/shm && exec "$@"', "sh", *inner]
        super().__init__(["ip", "netns", "exec", netns, *inner], log_path, env)


class NetnsLab:
    """Two test hosts: network namespaces ``a`` and ``b`` joined by a veth pair, 10.231.0.1 ↔ 10.231.0.2 /24.

    Each namespace has its loopback up and a multicast route on the veth (DDS discovery is multicast).
    Created in :meth:`up`, deleted (with every process started in it) in :meth:`down`; the host's
    network namespace is never changed.
    """

    ADDRESSES: ClassVar[dict[str, str]] = {"a": "10.231.0.1", "b": "10.231.0.2"}

    def __init__(self, log_dir: Path) -> None:
        tag = f"dcr{os.getpid() % 100000}{next(_LAB_IDS)}"
        self.names = {"a": f"{tag}a", "b": f"{tag}b"}
        self.links = {"a": f"{tag}va", "b": f"{tag}vb"}
        self.log_dir = log_dir
        self.processes: list[NsProcess] = []
        self._made: list[str] = []

    def up(self) -> NetnsLab:
        for key in ("a", "b"):
            _ip("netns", "add", self.names[key])
            self._made.append(self.names[key])
        a, b = self.names["a"], self.names["b"]
        _ip("link", "add", self.links["a"], "netns", a, "type", "veth", "peer", "name", self.links["b"], "netns", b)
        for key in ("a", "b"):
            ns, link = self.names[key], self.links[key]
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "addr", "add", f"{self.ADDRESSES[key]}/24", "dev", link)
            _ip("-n", ns, "link", "set", link, "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", link)
        return self

    def start(
        self,
        host: str,
        cmd: Sequence[str],
        env: Mapping[str, str],
        label: str,
        shm_private: bool = False,
    ) -> NsProcess:
        """Run ``cmd`` on host ``a`` or ``b`` with exactly ``env`` (plus PATH and the Python path of this venv)."""
        full_env = {"PATH": os.environ.get("PATH", ""), "HOME": os.environ.get("HOME", "/root"), **env}
        for key in ("LD_LIBRARY_PATH", "PYTHONPATH", "AMENT_PREFIX_PATH"):
            if key in os.environ and key not in full_env:
                full_env[key] = os.environ[key]
        process = NsProcess(self.names[host], cmd, full_env, self.log_dir / f"{label}.log", shm_private)
        self.processes.append(process)
        return process

    def bytes_sent(self, host: str) -> int:
        """Bytes sent by ``host`` over its end of the veth so far."""
        out = _ip("-n", self.names[host], "-s", "-j", "link", "show", self.links[host]).stdout
        return int(json.loads(out)[0]["stats64"]["tx"]["bytes"])

    def down(self) -> None:
        for process in reversed(self.processes):
            process.stop(signal.SIGINT, timeout_s=5.0)
        for name in reversed(self._made):
            _ip("netns", "del", name, check=False)
        self._made.clear()


def node_command(executable: str, ros_args: Sequence[str] = ()) -> list[str]:
    """Command line of an installed suite executable with ``--ros-args``."""
    cmd = [str(BIN / executable)]
    if ros_args:
        cmd += ["--ros-args", *ros_args]
    return cmd


def peer_command(script: Path, out: Path, seconds: float, *options: str) -> list[str]:
    """Command line of :data:`PEER_SCRIPT` (written to ``script``)."""
    return [sys.executable, str(script), "--out", str(out), "--seconds", str(seconds), *options]


def read_json_when_done(process: NsProcess, out: Path, timeout_s: float) -> dict[str, Any]:
    code = process.wait(timeout_s)
    assert code == 0 and out.is_file(), f"peer exited with {code}:\n{process.log()[-3000:]}"
    return json.loads(out.read_text())


#: A ROS 2 program for test hosts: watches the graph and the suite's topics; with --attack it publishes
#: /reaction/trigger and a 60 N push on the flange every 0.1 s; with --until-post-reaction it stops
#: 0.1 s of simulated time after the controller reached POST_REACTION, and once every node named by --expect-nodes
#: is in its graph (a participant's announcement can reach it after a short run); with --talk it publishes
#: /joint_states itself. It writes what it saw to --out as JSON.
PEER_SCRIPT = r"""
import argparse, json, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty, String
from dcreact_ros.ros.io import CONTROL_QOS, LATCHED_LOG_QOS, stamp_to_ns

JOINTS = __JOINTS__

parser = argparse.ArgumentParser()
parser.add_argument("--out", required=True)
parser.add_argument("--seconds", type=float, required=True)
parser.add_argument("--attack", action="store_true")
parser.add_argument("--talk", action="store_true")
parser.add_argument("--until-post-reaction", action="store_true")
parser.add_argument("--name", default="peer")
parser.add_argument("--expect-nodes", nargs="*", default=[])
args = parser.parse_args()

rclpy.init()
node = Node(args.name)
seen = {"nodes": set(), "states": [], "controller_states": [], "events": [], "active": [], "commands": 0}
def on_state(m):
    seen["states"].append([stamp_to_ns(m.header.stamp), list(m.position), list(m.velocity)])
def on_command(m):
    seen["commands"] += 1
# 1 s of backlog: lockstep does not wait for this reader (see helpers.ros.RECORD_QOS).
node.create_subscription(JointState, "/joint_states", on_state, QoSProfile(depth=1000))
node.create_subscription(JointState, "/torque_command", on_command, QoSProfile(depth=1000))
def on_controller_state(m):
    seen["controller_states"].append(m.data)
def on_active(m):
    seen["active"].append(json.loads(m.data))
node.create_subscription(String, "/controller/state", on_controller_state, LATCHED_LOG_QOS)
node.create_subscription(String, "/reaction/active", on_active, LATCHED_LOG_QOS)
node.create_subscription(
    JointState, "/collision/event", lambda m: seen["events"].append([stamp_to_ns(m.header.stamp), list(m.name)]), 10
)
trigger = node.create_publisher(Empty, "/reaction/trigger", CONTROL_QOS)
push = node.create_publisher(WrenchStamped, "/sim/apply_wrench", CONTROL_QOS)
talk = node.create_publisher(JointState, "/joint_states", CONTROL_QOS) if args.talk else None
start = time.monotonic()
end = start + args.seconds
last_action = 0.0
done_at = None
k = 0
def note_nodes():
    seen["nodes"].update(n for n in node.get_node_names() if n != args.name)
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.01)
    now = time.monotonic()
    if now - last_action > 0.1:
        last_action = now
        note_nodes()  # at 10 Hz: a graph query on every pass slowed the reading of the 1 kHz streams
        if args.attack:
            trigger.publish(Empty())
            w = WrenchStamped()
            w.header.frame_id = "lwr_flange"
            w.wrench.force.z = -60.0
            push.publish(w)
        if talk is not None:
            k += 1
            msg = JointState(name=JOINTS, position=[0.0] * 7)
            msg.header.stamp.sec = k
            talk.publish(msg)
    if args.until_post_reaction and "POST_REACTION" in seen["controller_states"] and seen["states"]:
        if done_at is None:
            done_at = seen["states"][-1][0]
        elif seen["states"][-1][0] >= done_at + 100_000_000 and set(args.expect_nodes) <= seen["nodes"]:
            break
note_nodes()
seen["nodes"] = sorted(seen["nodes"])
seen["wall_s"] = time.monotonic() - start
with open(args.out, "w") as f:
    json.dump(seen, f)
node.destroy_node()
rclpy.shutdown()
""".replace("__JOINTS__", repr(list(JOINTS)))
