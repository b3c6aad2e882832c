"""The ``lwr_sim`` node over real DDS: lockstep, ground truth, watchdog, command validation, reset, executable.

Each test runs on a ROS domain of its own. The simulator runs either in the test process
(``LwrSimNode`` in the harness executor, next to a test-side controller) or from its installed
executable (``NodeProcess``). The test-side controller answers every ``/joint_states`` sample
with a ``/torque_command`` stamped like it, which is what lockstep waits for.
"""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from helpers.model import JOINTS, Q0_SIM
from helpers.ros import CONFIG, NodeProcess, RosHarness, call_service
from helpers.suite import publish_when_matched
from numpy.testing import assert_allclose, assert_array_equal
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from dcreact_ros.core.model import RobotModel
from dcreact_ros.ros.io import CONTROL_QOS, stamp_to_ns
from sim_bridge.node import LwrSimNode
from sim_bridge.params import SCHEMA

DT_NS = 1_000_000
Law = Callable[[int, np.ndarray, np.ndarray], np.ndarray]


def _zero_law(t_ns: int, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    return np.zeros(7)


class Driver:
    """Test-side controller and recorder.

    Answers every ``joint_states`` sample (unless ``paused``) with ``law(t_ns, q, dq)`` on
    ``torque_command``, stamped like the sample; records states, ground truth and diagnostics
    by stamp.
    """

    def __init__(self, ros: RosHarness, law: Law = _zero_law, namespace: str = "", name: str = "driver") -> None:
        self.node = ros.node(name, namespace=namespace) if namespace else ros.node(name)
        self.law = law
        self.paused = False
        self.states: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.order: list[int] = []
        self.ext: dict[int, np.ndarray] = {}
        self.wrench: dict[int, np.ndarray] = {}
        self.diagnostics: list[dict[str, str]] = []
        self.diagnostics_ns: list[int] = []  # header stamp of each status, node clock
        self.arrival: dict[int, float] = {}  # wall time of the first arrival of each stamp
        self.answered = 0
        self.pub = self.node.create_publisher(JointState, "torque_command", CONTROL_QOS)
        self.wrench_pub = self.node.create_publisher(WrenchStamped, "sim/apply_wrench", CONTROL_QOS)
        self.node.create_subscription(JointState, "joint_states", self._on_state, CONTROL_QOS)
        self.node.create_subscription(JointState, "sim/external_torque", self._on_ext, CONTROL_QOS)
        self.node.create_subscription(WrenchStamped, "sim/contact_force", self._on_wrench, CONTROL_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_state(self, msg: JointState) -> None:
        t = stamp_to_ns(msg.header.stamp)
        q, dq, tau = (np.array(getattr(msg, f), dtype=float) for f in ("position", "velocity", "effort"))
        if t not in self.states:
            self.states[t] = (q, dq, tau)
            self.order.append(t)
            self.arrival[t] = time.monotonic()
        if self.paused:
            return
        cmd = JointState()
        cmd.header.stamp = msg.header.stamp
        cmd.name = list(JOINTS)
        cmd.effort = [float(v) for v in self.law(t, q, dq)]
        self.pub.publish(cmd)
        self.answered += 1

    def _on_ext(self, msg: JointState) -> None:
        self.ext[stamp_to_ns(msg.header.stamp)] = np.array(msg.effort, dtype=float)

    def _on_wrench(self, msg: WrenchStamped) -> None:
        w = msg.wrench
        vals = [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]
        self.wrench[stamp_to_ns(msg.header.stamp)] = np.array(vals)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == "lwr_sim":
                self.diagnostics.append({kv.key: kv.value for kv in status.values})
                self.diagnostics_ns.append(stamp_to_ns(msg.header.stamp))

    @property
    def latest_t(self) -> int:
        return max(self.states) if self.states else -1

    def q(self, t_ns: int) -> np.ndarray:
        return self.states[t_ns][0]

    def push(self, link: str, force: tuple[float, float, float], torque: tuple[float, float, float] = (0, 0, 0)):
        msg = WrenchStamped()
        msg.header.frame_id = link
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(v) for v in force)
        msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = (float(v) for v in torque)
        publish_when_matched(self.wrench_pub, msg)


def _sim(ros: RosHarness, namespace: str = "", **params: Any) -> LwrSimNode:
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    kwargs: dict[str, Any] = {"context": ros.context, "parameter_overrides": overrides}
    if namespace:
        kwargs["namespace"] = namespace
    return ros.add(LwrSimNode(**kwargs))


def _run_until(ros: RosHarness, driver: Driver, t_s: float, timeout_s: float = 60.0) -> None:
    ros.spin_until(lambda: driver.latest_t >= round(t_s * 1e9), timeout_s, f"simulated time {t_s} s")


def _fresh_diagnostics(ros: RosHarness, driver: Driver, sim: LwrSimNode) -> dict[str, str]:
    """Ask the node for a status now and wait until it, or a later one, arrives over DDS.

    A periodic status published just before the request can still be on its way (CI once got
    one); it is told apart by its header stamp, which is older than the request.
    """
    asked_ns = sim.get_clock().now().nanoseconds
    sim.publish_diagnostics()

    def fresh() -> bool:
        return bool(driver.diagnostics_ns) and driver.diagnostics_ns[-1] >= asked_ns

    ros.spin_until(fresh, 10.0, "/diagnostics")
    return driver.diagnostics[-1]


def _quiesce(ros: RosHarness, driver: Driver) -> None:
    """Stop commanding and let the node go idle before it is sent SIGINT (so that the test's last
    state is the node's last one: nothing is in flight when it stops)."""
    driver.paused = True
    ros.spin_for(0.3)


# ---------------------------------------------------------------------------------------------- in-process
def test_zero_command_holds_q0_for_one_second(ros: RosHarness, model: RobotModel) -> None:
    sim = _sim(ros)
    driver = Driver(ros)
    _run_until(ros, driver, 1.0)
    stamps = sorted(driver.states)
    # Lockstep: one state per millisecond of simulated time, none skipped, starting at 0.
    assert stamps[:1001] == [k * DT_NS for k in range(1001)]
    worst = max(np.abs(driver.q(t) - Q0_SIM).max() for t in stamps)
    assert worst < 1e-3
    # effort = the torque the drives applied: the gravity compensation g(q0).
    assert_allclose(driver.states[stamps[-1]][2], model.gravity(Q0_SIM), atol=1e-6)
    assert_allclose(driver.states[stamps[-1]][1], 0.0, atol=1e-6)
    diag = _fresh_diagnostics(ros, driver, sim)
    assert diag["state"] == "RUNNING" and diag["mode"] == "lockstep"
    assert int(diag["steps"]) >= 1000
    assert diag["late"] == "0" and diag["missed"] == "0"


def test_pause_at_holds_the_last_state_without_late_cycles(ros: RosHarness) -> None:
    """Pass: stepping stops at pause_at_s exactly (the last state is stamped then), the controller going
    quiet afterwards costs no late or missed cycle and no lost commander (even with a 10 ms command
    timeout, 30 times over), and raising pause_at_s resumes the stepping, in lockstep: the first step
    after the pause answers the re-published last state, so no cycle of the whole run is late or missed
    (the stepper's new semantics: lockstep never steps on a wall-clock timer, it was one late cycle)."""
    sim = _sim(ros, pause_at_s=0.05)
    driver = Driver(ros)
    _run_until(ros, driver, 0.05)
    # A fast command timeout only once paused: the pause must keep the commander from counting as lost.
    assert sim.set_parameters([Parameter("command_timeout_s", value=0.01)])[0].successful
    ros.spin_for(0.3)  # 30 command timeouts of wall time
    assert driver.latest_t == 50 * DT_NS
    driver.paused = True
    ros.spin_for(0.3)
    diag = _fresh_diagnostics(ros, driver, sim)
    assert diag["paused"] == "true" and diag["late"] == "0" and diag["missed"] == "0", diag
    assert diag["commander_losses"] == "0", diag
    assert diag["sim_time_s"].startswith("0.050")
    # Running again, the default (2 s) deadline: a scheduling hiccup is no lost commander.
    assert sim.set_parameters([Parameter("command_timeout_s", value=2.0)])[0].successful
    driver.paused = False
    assert sim.set_parameters([Parameter("pause_at_s", value=0.08)])[0].successful
    _run_until(ros, driver, 0.08)
    ros.spin_for(0.1)
    assert driver.latest_t == 80 * DT_NS
    diag = _fresh_diagnostics(ros, driver, sim)
    assert diag["paused"] == "true" and diag["sim_time_s"].startswith("0.080"), diag
    assert (diag["late"], diag["missed"], diag["commander_losses"]) == ("0", "0", "0"), diag


def test_apply_wrench_gives_jt_f(ros: RosHarness, model: RobotModel) -> None:
    sim = _sim(ros)
    force = np.array([0.0, 15.0, -10.0])
    torque = np.array([0.4, 0.0, -0.3])
    pushed = {"sent": False}

    def law(t_ns: int, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        if t_ns >= 50 * DT_NS and not pushed["sent"]:
            driver.push("lwr_link_6", force, torque)
            pushed["sent"] = True
        return np.zeros(7)

    driver = Driver(ros, law)
    _run_until(ros, driver, 0.3)
    loaded = [t for t in sorted(driver.ext) if np.abs(driver.ext[t]).max() > 0.0]
    assert len(loaded) > 100
    assert loaded[0] > 50 * DT_NS
    for t in loaded[:200]:
        q_start = driver.q(t - DT_NS)  # the state at the start of the step that ended at t
        expected = model.jacobian(q_start, "lwr_link_6").T @ np.r_[force, torque]
        assert_allclose(driver.ext[t], expected, rtol=1e-2, atol=1e-2 * np.abs(expected).max())
        origin = model.frame_pose(q_start, "lwr_link_6")[1]
        assert_allclose(driver.wrench[t], np.r_[force, np.cross(origin, force) + torque], rtol=1e-9, atol=1e-9)
    # The push moves the arm (gravity is compensated, nothing else acts).
    assert np.abs(driver.q(driver.latest_t) - Q0_SIM).max() > 1e-3
    # A zero wrench lifts it.
    driver.push("lwr_link_6", (0.0, 0.0, 0.0))
    t_zero = driver.latest_t
    ros.spin_until(lambda: any(t > t_zero and not driver.ext[t].any() for t in driver.ext), 30.0, "push lifted")
    # Bad wrenches are refused and counted; nothing is applied.
    driver.push("lwr_link_6", (math.nan, 0.0, 0.0))
    driver.push("no_such_link", (5.0, 0.0, 0.0))
    driver.push("", (5.0, 0.0, 0.0))
    ros.spin_until(lambda: sim.wrench_rejects.total >= 3, 10.0, "three refused wrenches")
    assert dict(sim.wrench_rejects) == {"invalid_wrench": 1, "unknown_link": 1, "no_link": 1}
    t_bad = driver.latest_t
    ros.spin_until(lambda: driver.latest_t >= t_bad + 20 * DT_NS, 10.0, "steps after the refused wrenches")
    assert all(not driver.ext[t].any() for t in driver.ext if t > t_bad)


def test_two_lockstep_runs_are_identical(ros: RosHarness) -> None:
    target = Q0_SIM + np.array([0.3, -0.2, 0.2, 0.3, -0.4, 0.3, 0.5])
    gains = np.array([60.0, 60.0, 30.0, 30.0, 5.0, 3.0, 0.5])
    damping = np.array([8.0, 8.0, 4.0, 4.0, 0.4, 0.2, 0.02])

    def law(t_ns: int, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        return gains * (target - q) - damping * dq

    params = {
        "obstacles": "[{type: box, size: [0.1, 0.3, 0.3], position: [-0.81, 0.073, 0.46]}]",
        "push_schedule": "[{start_s: 0.05, end_s: 0.15, link: lwr_link_4, force: [0, 20, 0]}]",
        "friction_scale": 0.05,
        "noise_q_std": 1e-4,
        "seed": 7,
    }
    _sim(ros, namespace="a", **params)
    _sim(ros, namespace="b", **params)
    first = Driver(ros, law, namespace="a")
    second = Driver(ros, law, namespace="b")
    stamps = [k * DT_NS for k in range(301)]
    ros.spin_until(
        lambda: all(stamps[-1] in d.states and stamps[-1] in d.ext for d in (first, second)), 60.0, "300 steps of both"
    )
    for t in stamps:
        for a, b in zip(first.states[t], second.states[t], strict=True):
            assert_array_equal(a, b)
        assert_array_equal(first.ext[t], second.ext[t])
    assert np.abs(first.q(stamps[-1]) - Q0_SIM).max() > 0.05  # it did move
    assert max(np.abs(first.ext[t]).max() for t in stamps) > 1.0  # and was pushed


def test_watchdog_holds_and_resumes(ros: RosHarness, model: RobotModel) -> None:
    """The controller falls silent (as if killed): lockstep declares the commander lost, free-runs, and the
    watchdog holds the arm after watchdog_timeout_s of *simulated* time; commands coming back release it.

    The hold's timing is judged in simulated time only (hold_since − last valid command ≤ 5 ms, exact);
    the wall-clock command timeout only decides when the free run starts, and is short (10 ms) only
    while the controller is silent.
    """
    # Gravity compensation off: the controller compensates gravity itself, so without commands the arm
    # would fall; the watchdog's hold must keep it up. A fast command timeout (10 ms, set just before
    # the pause, so that a scheduling hiccup before it cannot lose the commander) keeps the test short:
    # lockstep never steps without its command otherwise.
    sim = _sim(ros, gravity_compensation=False, watchdog_timeout_s=0.005)
    swing = np.array([3.0, -3.0, 1.0, 2.0, 0.1, 0.05, 0.01])

    def law(t_ns: int, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        return model.gravity(q) + swing - np.array([2.0, 2.0, 1.0, 1.0, 0.1, 0.05, 0.01]) * dq

    driver = Driver(ros, law)
    _run_until(ros, driver, 0.2)
    assert sim.set_parameters([Parameter("command_timeout_s", value=0.01)])[0].successful
    driver.paused = True
    t_stop = driver.latest_t
    assert sim.stepper.watchdog_trips == 0 and sim.stepper.late == 0 and sim.stepper.missed == 0
    assert np.abs(driver.states[t_stop][1]).max() > 0.1  # the arm is moving when commands stop
    ros.spin_until(lambda: driver.latest_t >= t_stop + 150 * DT_NS, 30.0, "150 steps without commands")
    diag = _fresh_diagnostics(ros, driver, sim)
    assert diag["state"] == "WATCHDOG_HOLD"
    assert diag["watchdog_trips"] == "1"
    assert diag["commander_losses"] == "1"  # the silence is reported as an error, once
    hold_since = float(diag["hold_since_s"])
    last_valid = float(diag["last_valid_command_s"])
    # The last valid command acted over [t_k, t_k + dt]; the hold engaged no later than watchdog_timeout_s after.
    assert 0.003 - 1e-9 <= hold_since - last_valid <= 0.005 + 1e-9
    # (The command for the state at t_stop was already on its way when the controller paused.) Every
    # step of the free run is late and missed, and there were no others.
    assert int(diag["late"]) >= 149 and diag["late"] == diag["missed"]
    # The arm does not fall: 50 ms after the hold engaged it has stopped, and it stays put.
    held = [t for t in sorted(driver.states) if t >= round(hold_since * 1e9) + 50 * DT_NS]
    assert len(held) > 80
    q_hold = driver.q(held[0])
    for t in held:
        assert np.abs(driver.q(t) - q_hold).max() < 1e-3
        assert np.abs(driver.states[t][1]).max() < 1e-2
    # Commands come back: lockstep resumes at the first command for the newest state (the default 2 s
    # deadline again, so that a hiccup later is no second loss), torque mode resumes and the controller
    # moves the arm again.
    assert sim.set_parameters([Parameter("command_timeout_s", value=2.0)])[0].successful
    driver.paused = False
    ros.spin_until(lambda: not sim.stepper.free_running, 30.0, "lockstep again")
    t_resume = driver.latest_t
    ros.spin_until(lambda: driver.latest_t >= t_resume + 200 * DT_NS, 30.0, "200 steps after resuming")
    assert np.abs(driver.q(driver.latest_t) - q_hold).max() > 1e-2
    diag = _fresh_diagnostics(ros, driver, sim)
    assert diag["state"] == "RUNNING"
    assert diag["hold_since_s"] == ""
    assert diag["commander_losses"] == "1"


def test_invalid_commands_are_rejected_counted_and_never_applied(ros: RosHarness, model: RobotModel) -> None:
    sim = _sim(ros)
    bad_commands: list[tuple[str, list[str], list[float]]] = [
        ("effort_not_finite", JOINTS, [0.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ("effort_not_finite", JOINTS, [math.inf, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ("effort_length", JOINTS, [50.0] * 6),
        ("missing_joints", JOINTS[:6], [50.0] * 6),
        ("unknown_or_duplicate_names", [*JOINTS[:6], "lwr_joint_8"], [50.0] * 7),
        ("unknown_or_duplicate_names", [*JOINTS[:6], JOINTS[0]], [50.0] * 7),
        ("extra_joints", [*JOINTS, "gripper"], [50.0] * 8),
    ]

    class Saboteur(Driver):
        """Sends every bad command before the valid zero command for each state."""

        def _on_state(self, msg: JointState) -> None:
            if not self.paused and stamp_to_ns(msg.header.stamp) not in self.states:
                for _, names, effort in bad_commands:
                    bad = JointState()
                    bad.header.stamp = msg.header.stamp
                    bad.name = names
                    bad.effort = effort
                    self.pub.publish(bad)
                stale = JointState()
                stale.header.stamp.sec = 1000  # a stamp the simulator never published
                stale.name = list(JOINTS)
                stale.effort = [50.0] * 7
                self.pub.publish(stale)
            super()._on_state(msg)

    driver = Saboteur(ros)
    _run_until(ros, driver, 0.2)
    stamps = sorted(driver.states)
    # Had any of them been applied (50 Nm on several joints), the arm would have moved by ~0.1 rad or more.
    assert max(np.abs(driver.q(t) - Q0_SIM).max() for t in stamps) < 1e-6
    g0 = model.gravity(Q0_SIM)
    for t in stamps:
        tau = driver.states[t][2]
        assert np.isfinite(tau).all()
        assert_allclose(tau, g0, atol=1e-6)
    diag = _fresh_diagnostics(ros, driver, sim)
    sent = driver.answered  # one round of bad commands per new state; that many states were answered
    rounds = len(stamps)
    assert rounds > 150 and sent >= rounds
    expected: dict[str, int] = {}
    for reason, _, _ in bad_commands:
        expected[reason] = expected.get(reason, 0) + rounds
    for reason, count in expected.items():
        # Rounds sent for the last state or two may still be in flight when the status is taken.
        assert count - 2 * (count // rounds) <= int(diag[f"rejected_{reason}"]) <= count
    assert int(diag["rejected_stale"]) >= rounds - 2
    assert diag["late"] == "0" and diag["missed"] == "0"  # the valid command always came through


def test_command_names_in_any_order_are_reordered(ros: RosHarness) -> None:
    sim = _sim(ros)

    class Reverser(Driver):
        def _on_state(self, msg: JointState) -> None:
            t = stamp_to_ns(msg.header.stamp)
            if t not in self.states:
                fields = ("position", "velocity", "effort")
                self.states[t] = tuple(np.array(getattr(msg, f), dtype=float) for f in fields)
                self.order.append(t)
            cmd = JointState()
            cmd.header.stamp = msg.header.stamp
            cmd.name = list(JOINTS[::-1])
            cmd.effort = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # 0.01 Nm on lwr_joint_7 only
            self.pub.publish(cmd)

    driver = Reverser(ros)
    _run_until(ros, driver, 0.05)
    moved = np.abs(driver.q(driver.latest_t) - Q0_SIM)
    assert moved[6] > 1e-2
    assert moved[:6].max() < 0.1 * moved[6]
    assert sim.rejects.total == 0


def test_reset_service_returns_to_q0(ros: RosHarness) -> None:
    sim = _sim(ros)
    driver = Driver(ros, lambda t, q, dq: np.array([2.0, -2.0, 1.0, 1.0, 0.1, 0.05, 0.01]))
    _run_until(ros, driver, 0.1)
    assert np.abs(driver.q(driver.latest_t) - Q0_SIM).max() > 1e-2
    t_before = driver.latest_t
    assert call_service(ros, "lwr_sim", "reset").success
    ros.spin_until(lambda: driver.latest_t >= t_before + 50 * DT_NS, 10.0, "steps after the reset")
    # Lockstep goes on from the reset state, which is at rest at q0 ...
    at_q0 = [t for t in driver.states if t > t_before and np.array_equal(driver.q(t), Q0_SIM)]
    assert len(at_q0) == 1
    t_reset = at_q0[0]
    assert_array_equal(driver.states[t_reset][1], np.zeros(7))
    assert np.abs(driver.q(driver.latest_t) - Q0_SIM).max() > 0.0  # ... and moves on from there
    # ... and simulated time stays monotonic: the reset state has a fresh stamp, one dt after the last one.
    assert sorted(driver.states) == [k * DT_NS for k in range(len(driver.states))]
    # q0 may be changed at run time (checked against the joint limits) and is where the next reset goes.
    bad = sim.set_parameters([Parameter("q0", value=[0.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0])])[0]
    assert not bad.successful and "q0" in bad.reason
    new_q0 = [0.0, 0.5, 0.0, -1.0, 0.0, 0.5, 0.0]
    assert sim.set_parameters([Parameter("q0", value=new_q0)])[0].successful
    t_second = driver.latest_t
    assert call_service(ros, "lwr_sim", "reset").success
    ros.spin_until(
        lambda: any(np.array_equal(driver.q(t), new_q0) for t in driver.states if t > t_second), 10.0, "new q0"
    )


def test_realtime_mode_steps_on_the_wall_clock(ros: RosHarness, tmp_path: Any) -> None:
    """Real time: simulated time follows the wall clock, the arm holds at q0, late ≥ missed counted.

    The rate bound (0.2 < simulated s per wall s < 1.1) is met by a machine at half speed: a step costs
    a few hundred µs there, well within the 1 ms tick, and the lower bound leaves 5 × of lag for the test
    process sharing the 2 cores; it still fails for a simulator that steps as fast as it can (> 1.1) or
    only on commands or timeouts (far below 0.2).
    """
    # A process of its own, as in use: sharing the test's executor with the controller would make every
    # command late. The watchdog is relaxed so that a loaded CI machine cannot trip it.
    ros_args = ["--params-file", str(CONFIG), "-p", "mode:=realtime", "-p", "watchdog_timeout_s:=0.2"]
    proc = NodeProcess("lwr_sim", ros_args=ros_args, log_dir=tmp_path)
    try:
        driver = Driver(ros)
        ros.spin_until(lambda: driver.latest_t >= 100 * DT_NS, 60.0, "100 realtime steps")
        wall_start, sim_start = time.monotonic(), driver.latest_t
        ros.spin_until(
            lambda: any(d.get("started") == "true" and float(d["sim_time_s"]) > 0.5 for d in driver.diagnostics),
            30.0,
            "a status after 0.5 s of simulated time",
        )
        rate = (driver.latest_t - sim_start) * 1e-9 / (time.monotonic() - wall_start)
        _quiesce(ros, driver)
    finally:
        code = proc.stop(signal.SIGINT)
    assert code == 0, proc.log()
    # Simulated time follows the wall clock (1 s per s at 1 kHz); a shared 2-core machine may lag.
    assert 0.2 < rate < 1.1
    stamps = sorted(driver.states)
    assert all(t % DT_NS == 0 for t in stamps)
    assert max(np.abs(driver.q(t) - Q0_SIM).max() for t in stamps) < 1e-3
    diag = next(d for d in driver.diagnostics if d.get("started") == "true" and float(d["sim_time_s"]) > 0.5)
    assert diag["mode"] == "realtime" and diag["state"] == "RUNNING"
    # A tick without a new command is missed (and late); one whose newest command is for an older state is late.
    assert int(diag["missed"]) <= int(diag["late"]) <= int(diag["steps"])


def test_published_state_faults(ros: RosHarness) -> None:
    """Dropped and NaN-corrupted states: lockstep steps on at once without a command, deterministically.

    Each such state costs exactly one missed step and no late one (no wall-clock timeout is involved:
    the default 2 s command timeout never runs out), whatever the machine's load.
    """
    sim = _sim(
        ros,
        fault_drop_probability=0.05,
        fault_corrupt_probability=0.02,
        fault_corrupt_kind="nan",
        seed=3,
    )
    driver = Driver(ros, lambda t, q, dq: np.zeros(7))
    _run_until(ros, driver, 0.3)
    diag = _fresh_diagnostics(ros, driver, sim)
    dropped = int(diag["fault_dropped"])
    corrupted = int(diag["fault_corrupted"])
    assert dropped > 0 and corrupted > 0
    # A state that cannot be answered (not delivered, or unreadable) is a missed step, never a late one.
    assert int(diag["missed"]) == dropped + corrupted, diag
    assert diag["late"] == "0" and diag["commander_losses"] == "0", diag
    nan_states = [t for t, (q, _, _) in driver.states.items() if np.isnan(q).any()]
    assert len(nan_states) > 0
    # Ground truth is never faulted, and the robot itself is fine.
    assert all(np.isfinite(v).all() for v in driver.ext.values())
    assert np.abs(sim.world.state.q_true - Q0_SIM).max() < 1e-3


def test_delayed_states_still_run_in_lockstep(ros: RosHarness) -> None:
    # The controller sees every state 3 steps late; lockstep waits for the command of the newest state
    # *published*, so it keeps running on time, with a controller that lags the robot by 3 ms.
    sim = _sim(ros, fault_delay_steps=3)
    driver = Driver(ros)
    _run_until(ros, driver, 0.1)
    assert sim.stepper.late == 0 and sim.stepper.missed == 0
    assert sim.world.t_ns - driver.latest_t == 3 * DT_NS
    assert sorted(driver.states) == [k * DT_NS for k in range(len(driver.states))]
    assert int(_fresh_diagnostics(ros, driver, sim)["fault_delayed"]) >= 100


def test_stall_freezes_the_simulator_once(ros: RosHarness) -> None:
    """A 400 ms stall at t = 0.05 s: the longest gap between states, once, and no late or missed step.

    The gap is ≥ 0.38 s whatever the load (the driver shares the simulator's thread: state 49 arrived
    before the step that stalls began). "Once" is judged by the injector's count, and by the next longest
    gap staying under 0.35 s: a machine at half speed makes gaps of milliseconds, not a third of a second.
    """
    sim = _sim(ros, fault_stall_at_s=0.05, fault_stall_ms=400.0)
    driver = Driver(ros)
    _run_until(ros, driver, 0.1)
    gaps = {t: driver.arrival[t + DT_NS] - driver.arrival[t] for t in range(0, 99 * DT_NS, DT_NS)}
    slowest = max(gaps, key=gaps.get)
    assert slowest == 49 * DT_NS  # the state of t = 0.05 s is published after the stall
    assert gaps[slowest] >= 0.38
    # Once: a second injected stall would be another gap of 0.4 s (a busy machine may add shorter ones).
    assert sorted(gaps.values())[-2] < 0.35
    assert sim.stepper.faults.counts["stalls"] == 1
    # A stall of the simulator is not a late command, and shorter than the commander's deadline.
    assert sim.stepper.late == 0 and sim.stepper.missed == 0 and sim.stepper.commander_losses == 0


def test_scenario_file_obstacles_and_pushes(ros: RosHarness, tmp_path: Any) -> None:
    scene = tmp_path / "scene.yaml"
    scene.write_text(
        "obstacles:\n  - {type: box, size: [0.1, 0.1, 0.1], position: [0.6, 0.6, 0.05]}\n"
        "push_schedule:\n  - {start_s: 0.020, end_s: 0.040, link: lwr_link_7, force: [0, 0, -5]}\n"
    )
    sim = _sim(ros, scenario_file=str(scene))
    assert len(sim.world.obstacle_ids) == 1
    driver = Driver(ros)
    _run_until(ros, driver, 0.06)
    ros.spin_until(lambda: 60 * DT_NS in driver.ext, 10.0, "ground truth up to 60 ms")
    # Step k acts over [t_k, t_k + dt] and is reported at t_k + dt: the push shows at 21 … 40 ms.
    pushed = sorted(t // DT_NS for t, e in driver.ext.items() if np.abs(e).max() > 0.0)
    assert pushed == list(range(21, 41))


# ---------------------------------------------------------------------------------------------- executable
def test_installed_executable_with_the_params_file(ros: RosHarness, tmp_path: Any) -> None:
    proc = NodeProcess("lwr_sim", ros_args=["--params-file", str(CONFIG)], log_dir=tmp_path)
    try:
        driver = Driver(ros)
        _run_until(ros, driver, 0.3, timeout_s=60.0)
        assert proc.alive(), proc.log()
        assert max(np.abs(driver.q(t) - Q0_SIM).max() for t in driver.states) < 1e-3
        assert call_service(ros, "lwr_sim", "reset").success
        ros.spin_until(lambda: len(driver.diagnostics) > 0, 15.0, "/diagnostics from the executable")
        assert driver.diagnostics[-1]["state"] == "RUNNING"
        _quiesce(ros, driver)
    finally:
        code = proc.stop(signal.SIGINT)
    assert code == 0, proc.log()


@pytest.mark.parametrize(
    ("override", "name"),
    [
        ("q0:=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "q0"),
        ("q0:=[0.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0]", "q0"),
        ('obstacles:="[{type: sphere, radius: 0.1}]"', "obstacles"),
        ("mode:=fast", "mode"),
        ("scenario_file:=/nonexistent/scene.yaml", "scenario_file"),
        ('push_schedule:="[{start_s: 0.1, end_s: 0.2, link: lwr_link_0, force: [1, 0, 0]}]"', "push_schedule"),
        ("command_format:=float64_multiarray", "command_format"),  # in lockstep: no stamp to lock on
        ("command_joints:=[lwr_joint_1, lwr_joint_1]", "command_joints"),
    ],
)
def test_bad_parameter_exits_with_code_2(ros_domain: int, tmp_path: Any, override: str, name: str) -> None:
    proc = NodeProcess("lwr_sim", ros_args=["--params-file", str(CONFIG), "-p", override], log_dir=tmp_path)
    try:
        code = proc.wait(60.0)
    finally:
        proc.stop()
    log = proc.log_path.read_text()
    assert code == 2, log
    assert f"'{name}'" in log


# ---------------------------------------------------------------------------------------------- parameters
def test_params_file_block_matches_the_declared_parameters() -> None:
    block = yaml.safe_load(CONFIG.read_text())["lwr_sim"]["ros__parameters"]
    declared = {p.name: p for p in SCHEMA.params}
    assert set(block) == set(declared)
    for name, value in block.items():
        default = declared[name].default
        assert value == default or (isinstance(default, float) and float(value) == default), name
    for spec in SCHEMA.params:
        assert spec.description and spec.validate(spec.default) is not None
