"""Reliability matrix, faults (issue 9): lost and reordered states, dead nodes, a stalled simulator.

Every run here is the whole suite, closed loop over DDS, with lwr_sim's hardware-like imperfections
(5 % model error, friction, sensor noise; ``HARDWARE_LIKE``) and the arm moving under Cartesian
impedance at the paper's Exp. 3 speed (0.2 m/s in x and in −z), so that a fault hits a moving arm and
an observer whose residual carries real model error and noise. Each test states its pass criterion;
all of them also apply :func:`helpers.reliability.check_commands` (finite, within the limits, within
the rate limit) to every command published.

The faults come from lwr_sim's seeded fault injection (reordering, stall) or, where an exact count
is needed (N consecutive states lost), from a fault injector of the test's, in the in-process lwr_sim,
that drops exactly those states: lwr_sim knows them lost and steps on at once without a command, as
its lockstep does for every state it could not deliver, so the run does not depend on the machine's
load. Killed nodes are installed executables (``NodeProcess``), killed with SIGKILL.
"""

from __future__ import annotations

import collections
import itertools
import signal
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from helpers.reliability import SUITE, ReliabilityProbe, check_commands
from helpers.ros import NodeProcess, RosHarness, call_service
from helpers.suite import ros_args_for, start_inprocess
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from dcreact_ros.core.controller import ControllerState
from dcreact_ros.core.detection import PAPER_THRESHOLDS
from dcreact_ros.core.model import RobotModel
from dcreact_ros.joint_state import header_stamp_ns
from dcreact_ros.nodes.momentum_observer import MomentumObserverNode
from dcreact_ros.ros.io import CONTROL_QOS, JointStateWriter, heartbeat_qos
from dcreact_ros.scenarios.catalog import HARDWARE_LIKE, Q0_EXP
from sim_bridge.faults import FaultConfig, FaultInjector, Sample

MS = 1_000_000
#: Exp. 3's motion (0.2 m/s in x and −z) under the Cartesian impedance, from t = 0.1 s for 1.5 s.
MOTION = {
    "initial_mode": "impedance",
    "trajectory_velocity": [0.2, 0.0, -0.2],
    "trajectory_start_s": 0.1,
    "trajectory_duration_s": 1.5,
}
#: Residuals must stay below this fraction of the paper's thresholds after a fault: with the imperfections
#: the collision-free residual peaks at ~0.15 of a threshold (joint 2: ~1.4 of 9 Nm), so a fault that
#: winds the observer up, or a false re-seed transient, shows as a multiple of that.
RESIDUAL_MARGIN = 0.5
#: Wall time allowed past a lost node's 0.5 s timeout for the controller's FAULT [s]. It checks every 20 ms
#: and skips a check after a stall of its own (100 ms), but never two in a row; 1 s covers several such stalls
#: of a machine at half speed running four nodes in the test process. It still fails for a loss that is not detected, or
#: detected only by a later, unrelated timeout (the start-up grace is 3 s).
FAULT_SLACK_S = 1.0


def _sim_params(**extra) -> dict:
    return {"q0": list(Q0_EXP), **HARDWARE_LIKE, **extra}


class WindowDrops(FaultInjector):
    """lwr_sim's fault injection, dropping exactly the states stamped in the given windows (nothing else)."""

    def __init__(self, windows: list[tuple[int, int]]) -> None:
        super().__init__(FaultConfig())
        self.windows = windows  # (first stamp [ns], number of consecutive states)
        self.dropped: list[int] = []

    @property
    def enabled(self) -> bool:
        return True

    def process(self, sample: Sample) -> list[Sample]:
        if any(start <= sample.t_ns < start + n * MS for start, n in self.windows):
            self.dropped.append(sample.t_ns)
            self.counts["dropped"] += 1
            return []
        return [sample]


def test_one_five_and_twenty_consecutive_states_dropped(ros: RosHarness, model: RobotModel) -> None:
    """1, then 5, then 20 consecutive /joint_states lost while the arm moves.

    Pass, for each burst: the controller does not fault and the suite runs on; no collision is
    detected; the observer integrates across the 2 ms gap and re-seeds after the 6 and 21 ms ones (longer
    than reseed_gap_s = 5 ms, lwr_sim's watchdog timeout: the arm may have been braked in them), and
    its residual in the 0.1 s after the gap stays below RESIDUAL_MARGIN of the thresholds (no wind-up of
    its integral); the rate limit holds across the gap (judged on the gap's Δt). lwr_sim's watchdog holds
    the arm in the 5- and 20-state gaps (its 5 ms timeout) and releases it: two trips.
    """
    bursts = {1: 300 * MS, 5: 600 * MS, 20: 900 * MS}
    # The controller's state timeout is raised to 2 s: a stall of a busy machine must not fault it, which
    # is not what this test is about (the lost states themselves cost no wall time: lockstep steps on).
    nodes = start_inprocess(
        ros,
        {"lwr_sim": _sim_params(min_subscribers=3), "reaction_controller": {**MOTION, "state_timeout_s": 2.0}},
        SUITE,
    )
    probe = ReliabilityProbe(ros.node("probe"))
    sim, observer = nodes["lwr_sim"], nodes["momentum_observer"]
    drops = WindowDrops([(start, n) for n, start in bursts.items()])
    sim.stepper.faults = drops  # before the first step: nothing has been published after state 0
    assert not sim.stepper.started
    ros.spin_until(lambda: probe.sim_time >= 1.1, 180.0, "1.1 s of simulated time")
    stamps = sorted(probe.commands)
    stepper = sim.stepper
    print(
        f"dropped {len(drops.dropped)} states; sim missed {stepper.missed}, late {stepper.late}, "
        f"watchdog trips {stepper.watchdog_trips}"
    )
    assert len(drops.dropped) == sum(bursts)
    # Each lost state is one step without a command (missed), at once: none is late, the commander is not lost.
    assert stepper.missed == sum(bursts) and stepper.late == 0 and stepper.commander_losses == 0
    for n, start in bursts.items():
        lost = [t for t in drops.dropped if start <= t < start + n * MS]
        assert lost == [start + k * MS for k in range(n)], (n, lost)
        before, after = start - MS, start + n * MS
        assert before in probe.commands and after in probe.commands, f"no command around the {n}-state gap"
        assert not any(before < s < after for s in stamps)  # nothing was answered in the gap
        step = np.abs(probe.commands[after] - probe.commands[before])
        ratio = probe.residual_ratio(PAPER_THRESHOLDS, after_ns=start, before_ns=after + 100 * MS)
        print(f"{n:2d} lost: |Δτ| across the gap {step.max():.3f} Nm; residual ratio after it {ratio:.3f}")
        assert ratio < RESIDUAL_MARGIN
    assert stepper.watchdog_trips == 2  # the 5- and the 20-state gaps
    # Re-seeded after the 6 and 21 ms gaps (longer than the 5 ms in which the hardware's watchdog may have
    # braked the arm: the torque of the gap is unknown), not after the 2 ms one.
    assert observer.reseeds == 2
    assert not probe.events and not any(probe.detected)
    assert "FAULT" not in probe.controller_states
    stats = check_commands(probe.commands, model)
    print(f"dropped states: {stats}")


def test_out_of_order_stamps(ros: RosHarness, model: RobotModel) -> None:
    """lwr_sim's reorder fault: a state now and then is published after the next one (seeded, 3 %).

    Pass: the observer and the controller each drop every late (older) state, counted as
    stamp_not_increasing, as many as lwr_sim reordered; no collision is detected, the controller does
    not fault, the residual stays below RESIDUAL_MARGIN of the thresholds; every command is safe.
    """
    params = {
        "lwr_sim": _sim_params(fault_reorder_probability=0.03, min_subscribers=3),
        "reaction_controller": MOTION,
    }
    nodes = start_inprocess(ros, params, SUITE)
    probe = ReliabilityProbe(ros.node("probe"))
    sim, observer, controller = nodes["lwr_sim"], nodes["momentum_observer"], nodes["reaction_controller"]
    ros.spin_until(lambda: probe.sim_time >= 0.8, 180.0, "0.8 s of simulated time")
    sim.set_parameters([Parameter("fault_reorder_probability", value=0.0)])

    # The last late state is published with the next step, then taken by both nodes.
    faults = sim.stepper.faults

    def taken() -> bool:
        return faults._held is None and all(
            n.rejects["stamp_not_increasing"] >= faults.counts["reordered"] for n in (observer, controller)
        )

    ros.spin_until(taken, 10.0, "the nodes to take the last late state")
    reordered = faults.counts["reordered"]
    print(
        f"reordered {reordered}; dropped as old: observer {observer.rejects['stamp_not_increasing']}, "
        f"controller {controller.rejects['stamp_not_increasing']}"
    )
    assert reordered >= 10
    # A state held back is one step on without a command (nothing answerable was published), never late.
    assert sim.stepper.missed == reordered and sim.stepper.late == 0 and sim.stepper.commander_losses == 0
    assert observer.rejects["stamp_not_increasing"] == reordered
    assert controller.rejects["stamp_not_increasing"] == reordered
    assert not probe.events and "FAULT" not in probe.controller_states
    assert probe.residual_ratio(PAPER_THRESHOLDS) < RESIDUAL_MARGIN
    check_commands(probe.commands, model)


@pytest.mark.parametrize("victim", ["momentum_observer", "collision_monitor"])
def test_killed_node_faults_the_controller_and_a_restart_recovers(
    ros: RosHarness, model: RobotModel, tmp_path: Path, victim: str
) -> None:
    """SIGKILL of the observer (heartbeat: residual progress) or of the monitor (DDS liveliness) mid-run.

    Once the controller has heard from the victim (the monitor "alive" in its status, or a residual taken), kill
    it. Pass: the controller enters FAULT, for that victim's reason, within its timeout (observer_timeout_s = 0.5
    s; the monitor's liveliness lease, 0.5 s requested, then 0.15 s of grace) plus FAULT_SLACK_S, judged in the
    controller's own thread; from
    then on no command is published; lwr_sim, whose commander is then lost (command_timeout_s = 20 ms:
    a FAULT publishes nothing, so only that deadline lets lockstep go on), free-runs and its watchdog
    holds the arm (WATCHDOG_HOLD) after 5 ms of simulated time, and it comes to rest. After the node is
    restarted and the controller reset, commands resume (lockstep again: the first command for lwr_sim's
    newest state ends the free run), the restarted node starts afresh (the observer re-seeds: its first
    residual is 0) and no collision is detected (residual below RESIDUAL_MARGIN of the thresholds) for
    0.3 s of motion.
    """
    params = {
        "lwr_sim": _sim_params(command_timeout_s=0.02),
        "reaction_controller": MOTION,
    }
    in_process = [n for n in SUITE if n != victim]
    probe = ReliabilityProbe(ros.node("probe"))
    process = NodeProcess(victim, ros_args_for({}), log_dir=tmp_path / "first")
    try:
        ros.spin_until(
            lambda: probe.node.count_publishers("/collision/detected") >= 1 or victim != "collision_monitor",
            30.0,
            "the monitor",
        )
        if victim == "momentum_observer":
            ros.spin_until(lambda: probe.node.count_publishers("/observer/external_torque") >= 1, 30.0, "the observer")
        nodes = start_inprocess(ros, params, in_process)
        sim, controller = nodes["lwr_sim"], nodes["reaction_controller"]
        ros.spin_until(lambda: probe.sim_time >= 0.3 and len(probe.residuals) > 100, 120.0, "0.3 s of motion")

        # The controller can only lose what it has heard from. The probe's samples say nothing of the controller's
        # own match with the other process: in a CI run on a busy machine the kill came first, and no FAULT.
        def heard() -> bool:
            if victim == "collision_monitor":
                return controller.monitor == "alive"
            return controller.residuals.last_stamp_ns is not None

        ros.spin_until(heard, 30.0, f"the controller to hear from the {victim}")
        process.proc.kill()
        killed = time.monotonic()
        ros.spin_until(lambda: controller.controller.state is ControllerState.FAULT, 10.0, "FAULT")
        delay = time.monotonic() - killed
        process.wait(10.0)
        print(f"{victim} killed: FAULT after {delay:.3f} s ({controller.controller.fault_reason})")
        assert delay <= 0.5 + FAULT_SLACK_S
        assert controller.monitor == ("lost" if victim == "collision_monitor" else "alive")
        expected = "collision monitor lost" if victim == "collision_monitor" else "the observer's residuals lag"
        assert controller.controller.fault_reason.startswith(expected), controller.controller.fault_reason
        ros.spin_until(lambda: "FAULT" in probe.controller_states, 10.0, "FAULT on /controller/state")
        fault_stamp = probe.states[-1].stamp_ns
        # The watchdog holds the arm: 5 ms of simulated time without commands, then brakes.
        ros.spin_until(lambda: sim.world.braked, 30.0, "lwr_sim's watchdog hold")
        hold_from = probe.sim_time
        ros.spin_until(lambda: probe.sim_time >= hold_from + 0.05, 30.0, "50 ms of hold")
        assert sim.diagnostics_values()["state"] == "WATCHDOG_HOLD"
        assert np.abs(probe.states[-1].velocity).max() < 0.05  # at rest (sensor noise is 2e-3 rad/s)
        late_commands = [s for s in probe.commands if s > fault_stamp + 2 * MS]
        assert late_commands == [], f"commands published in FAULT: {late_commands[:5]}"
        # Restart, reset, and run on.
        process = NodeProcess(victim, ros_args_for({}), log_dir=tmp_path / "restart")
        restart_stamp = probe.states[-1].stamp_ns
        if victim == "momentum_observer":
            ros.spin_until(
                lambda: any(s > restart_stamp for s in probe.residuals), 60.0, "residuals from the restarted observer"
            )
            first = min(s for s in probe.residuals if s > restart_stamp)
            # Re-seeded: r starts from 0 (the seeding sample itself can precede the probe's match with the
            # new publisher and never reach it), so the first residuals seen are a small fraction of the
            # thresholds, not the momentum of a stale seed.
            assert np.all(np.abs(probe.residuals[first]) <= 0.15 * PAPER_THRESHOLDS), probe.residuals[first]
        else:
            ros.spin_until(
                lambda: probe.detected[-1:] == [False] and len(probe.detected) >= 2,
                60.0,
                "the restarted monitor's latched state",
            )
            ros.spin_for(0.5)
        ros.spin_until(heard, 30.0, f"the controller to hear from the restarted {victim}")
        assert call_service(ros, "reaction_controller", "reset").success
        reset_stamp = probe.states[-1].stamp_ns
        ros.spin_until(lambda: probe.sim_time >= reset_stamp * 1e-9 + 0.3, 120.0, "0.3 s after the reset")
        ratio = probe.residual_ratio(PAPER_THRESHOLDS, after_ns=reset_stamp)
        print(f"after the restart: residual ratio {ratio:.3f}; controller {probe.controller_states[-3:]}")
        # ~/reset: back to the initial mode (HOLD in between is latched depth 1: a late reader may miss it).
        after_fault = probe.controller_states[probe.controller_states.index("FAULT") :]
        assert after_fault[-1] == "IMPEDANCE" and "REACTION" not in after_fault, after_fault
        assert not sim.world.braked
        assert any(s > reset_stamp for s in probe.commands)
        assert not probe.events and not any(probe.detected)
        assert ratio < RESIDUAL_MARGIN
        restart = min(s for s in probe.commands if s > fault_stamp)
        check_commands(probe.commands, model, restarts=[restart])
    finally:
        process.stop(signal.SIGINT)


#: How seldom the test process's executor runs in the late test below [s]: above the controller's self_stall_s
#: (0.1 s), so that every supervision check (every 20 ms) comes after a gap it takes for a stall of its own.
LATE_S = 0.15


def _spin_late(ros: RosHarness, predicate, timeout_s: float, what: str) -> None:
    """One round of the executor every LATE_S, until ``predicate()`` holds (a process that seldom gets a core)."""
    end = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < end, f"timed out after {timeout_s} s waiting for {what}"
        time.sleep(LATE_S)
        ros.executor.spin_once(timeout_sec=0.0)


class DelayedObserver:
    """Stands in for the observer: answers every state with a zero residual of its stamp ``delay_s`` of wall time
    later, as an observer starved of CPU does whose reader's history stays full: progressing, but behind."""

    def __init__(self, node: Node, joint_names: Sequence[str], delay_s: float) -> None:
        self.delay_s = delay_s
        self._writer = JointStateWriter(joint_names)
        self._due: collections.deque[tuple[float, int]] = collections.deque()
        self._pub = node.create_publisher(JointState, "/observer/external_torque", heartbeat_qos(CONTROL_QOS))
        node.create_subscription(JointState, "/joint_states", self._on_state, CONTROL_QOS, raw=True)
        node.create_timer(0.002, self._publish_due)

    def _on_state(self, data: bytes) -> None:
        self._due.append((time.monotonic() + self.delay_s, header_stamp_ns(data)))

    def _publish_due(self) -> None:
        now = time.monotonic()
        while self._due and self._due[0][0] <= now:
            self._pub.publish(self._writer.serialize(self._due.popleft()[1], effort=np.zeros(7)))


@pytest.mark.parametrize(("delay_s", "bound_s"), [(0.2, 1.0), (0.8, 0.5), (0.8, 0.0)])
def test_residuals_that_keep_coming_but_too_late_fault_the_controller(
    ros: RosHarness, model: RobotModel, delay_s: float, bound_s: float
) -> None:
    """The residual of every state comes delay_s after it (DelayedObserver): the stream progresses all the time.
    The controller's observer_max_delay_s is bound_s (0: off, the default).

    Pass: 0.2 s behind a bound of 1 s faults nothing for 2 s of wall time (0.8 s of slack for a loaded machine),
    and the controller's status gives the delay (residual_delay_max_ms at least 200 less one 50-ms margin: the stand-in
    may take a state before the controller); 0.8 s behind a bound of 0.5 s faults the controller within the bound +
    FAULT_SLACK_S of its first residual, on the residuals' delay; 0.8 s behind with the bound off faults nothing
    (the residuals progress), and the status gives the delay. (Judging progress only, the controller never
    faulted on such a stream: in a real-time run the observer's residuals came 1 s late for 30 s.)
    """
    params = {"lwr_sim": _sim_params(), "reaction_controller": {**MOTION, "observer_max_delay_s": bound_s}}
    observer = DelayedObserver(ros.node("delayed_observer"), model.joint_names, delay_s)
    nodes = start_inprocess(ros, params, [n for n in SUITE if n != "momentum_observer"])
    controller = nodes["reaction_controller"]
    supervisor = controller.supervisor
    ros.spin_until(lambda: supervisor.residual_delay_s is not None, 30.0, "the first delayed residual")
    first = time.monotonic()
    assert observer.delay_s == delay_s
    if delay_s < bound_s or bound_s == 0:
        ros.spin_for(2.0)
        assert controller.controller.state is not ControllerState.FAULT, controller.controller.fault_reason
        delay_ms = controller._status()[2]["residual_delay_max_ms"]
        assert delay_ms >= 1000 * delay_s - 50, delay_ms
    else:
        ros.spin_until(lambda: controller.controller.state is ControllerState.FAULT, 10.0, "FAULT")
        assert time.monotonic() - first <= bound_s + FAULT_SLACK_S
        reason = controller.controller.fault_reason
        assert reason.startswith("the observer's residuals come 0.") and "after their states" in reason, reason


def test_a_monitor_never_heard_from_cannot_be_lost_and_the_status_says_so(
    ros: RosHarness, model: RobotModel, tmp_path: Path
) -> None:
    """The monitor (a process of its own) is stopped with SIGSTOP once it is in the graph, before the suite starts:
    the controller matches its writer but never hears from it.

    Pass: after 0.3 s of motion the controller's status says ``monitor: never seen`` and it has not faulted; when
    the monitor goes on (SIGCONT) the status turns to ``alive``; killed then, the monitor is ``lost`` and the
    controller faults on it. (Killed while never heard from, it faults nothing: there is no liveliness to lose.)
    """
    params = {"lwr_sim": _sim_params(command_timeout_s=0.02), "reaction_controller": MOTION}
    probe = ReliabilityProbe(ros.node("probe"))
    process = NodeProcess("collision_monitor", ros_args_for({}), log_dir=tmp_path)
    try:
        ros.spin_until(lambda: probe.node.count_publishers("/collision/detected") >= 1, 30.0, "the monitor")
        process.proc.send_signal(signal.SIGSTOP)
        nodes = start_inprocess(ros, params, [n for n in SUITE if n != "collision_monitor"])
        controller = nodes["reaction_controller"]
        ros.spin_until(lambda: probe.sim_time >= 0.3 and len(probe.residuals) > 100, 120.0, "0.3 s of motion")
        ros.spin_for(1.0)  # twice the lease the controller asks for
        assert controller._status()[2]["monitor"] == "never seen"
        assert controller.controller.state is not ControllerState.FAULT, controller.controller.fault_reason
        process.proc.send_signal(signal.SIGCONT)
        ros.spin_until(lambda: controller._status()[2]["monitor"] == "alive", 30.0, "the monitor alive")
        process.proc.kill()
        ros.spin_until(lambda: controller.controller.state is ControllerState.FAULT, 10.0, "FAULT")
        assert controller._status()[2]["monitor"] == "lost"
        assert controller.controller.fault_reason == "collision monitor lost (liveliness)"
        process.wait(10.0)
    finally:
        process.proc.send_signal(signal.SIGCONT)
        process.stop(signal.SIGINT)


def test_a_controller_late_for_every_check_still_faults_on_a_killed_observer(
    ros: RosHarness, model: RobotModel, tmp_path: Path
) -> None:
    """The test process, which hosts lwr_sim, the monitor and the controller, runs its executor only once every
    LATE_S = 0.15 s: every supervision check of the controller comes late. Then the observer (a process of its
    own) is killed with SIGKILL.

    Pass: while the observer lives, 1 s of such late running faults nothing, and the controller both skipped
    checks as stalls of its own and judged late ones (so the test made the condition it is for); after the kill
    the controller enters FAULT on the residuals' lag within observer_timeout_s (0.5 s) + 4 × LATE_S +
    FAULT_SLACK_S, saying it was late too. (Skipping every late check, the controller never judged the stream:
    no FAULT came at all.)
    """
    params = {"lwr_sim": _sim_params(), "reaction_controller": MOTION}
    probe = ReliabilityProbe(ros.node("probe"))
    process = NodeProcess("momentum_observer", ros_args_for({}), log_dir=tmp_path)
    try:
        ros.spin_until(lambda: probe.node.count_publishers("/observer/external_torque") >= 1, 30.0, "the observer")
        nodes = start_inprocess(ros, params, [n for n in SUITE if n != "momentum_observer"])
        controller = nodes["reaction_controller"]
        ros.spin_until(lambda: probe.sim_time >= 0.3 and len(probe.residuals) > 100, 120.0, "0.3 s of motion")
        heard = controller.residuals
        ros.spin_until(lambda: heard.last_stamp_ns is not None, 30.0, "the controller to hear from the observer")
        supervisor = controller.supervisor
        stalls, late = supervisor.self_stalls, supervisor.late_checks
        residuals = len(probe.residuals)
        started = time.monotonic()
        _spin_late(ros, lambda: time.monotonic() - started > 1.0, 5.0, "1 s of late running")
        assert controller.controller.state is not ControllerState.FAULT, controller.controller.fault_reason
        assert len(probe.residuals) > residuals  # the observer went on answering the late-running suite
        assert supervisor.self_stalls > stalls and supervisor.late_checks > late, supervisor.counters()
        process.proc.kill()
        killed = time.monotonic()
        _spin_late(ros, lambda: controller.controller.state is ControllerState.FAULT, 10.0, "FAULT")
        delay = time.monotonic() - killed
        reason = controller.controller.fault_reason
        print(f"late controller, observer killed: FAULT after {delay:.3f} s ({reason}); {supervisor.counters()}")
        assert delay <= 0.5 + 4 * LATE_S + FAULT_SLACK_S
        assert "residuals lag" in reason and "this process was late too" in reason, reason
        process.wait(10.0)
    finally:
        process.stop(signal.SIGINT)


def test_simulator_stall_of_200_ms(ros: RosHarness, model: RobotModel, tmp_path: Path) -> None:
    """lwr_sim freezes for 200 ms of wall time at t = 0.5 s (its stall fault), in a process of its own.

    Pass: the stall happened (one gap of ≥ 0.19 s between two states at the controller's side); the
    controller does not fault (0.2 s < state_timeout_s); the observer does not re-seed (simulated time
    did not jump) and its residual stays below RESIDUAL_MARGIN of the thresholds; no collision is
    detected; no wind-up: the first command after the stall differs from the last one before it by no
    more than the largest change between two commands in the 0.1 s before the stall, plus 0.1 Nm.
    """
    sim = NodeProcess(
        "lwr_sim",
        ros_args_for(_sim_params(fault_stall_at_s=0.5, fault_stall_ms=200.0, min_subscribers=3)),
        log_dir=tmp_path,
    )
    try:
        probe = ReliabilityProbe(ros.node("probe"))
        nodes = start_inprocess(
            ros, {"reaction_controller": MOTION}, ["momentum_observer", "collision_monitor", "reaction_controller"]
        )
        observer: MomentumObserverNode = nodes["momentum_observer"]
        ros.spin_until(lambda: probe.sim_time >= 0.8, 180.0, "0.8 s of simulated time")
        assert sim.alive(), sim.log()
    finally:
        sim.stop(signal.SIGINT)
    # (State 0 is left out: lwr_sim re-publishes it while it waits for its readers.)
    stamps = sorted(t for t in probe.state_wall if t > 0)
    gaps = {t: probe.state_wall[t] - probe.state_wall[p] for p, t in itertools.pairwise(stamps)}
    after = max(gaps, key=gaps.__getitem__)
    others = sorted(g for t, g in gaps.items() if t != after)
    print(f"stall: longest gap {gaps[after]:.3f} s before the state at {after * 1e-9:.3f} s; next {others[-1]:.3f} s")
    # The injected stall is the longest gap (a stall of a busy CI machine may add a shorter one).
    assert abs(after * 1e-9 - 0.5) <= 0.002 and gaps[after] >= 0.19
    before = max(s for s in probe.commands if s < after)
    jump = np.abs(probe.commands[after] - probe.commands[before]).max()
    window = [s for s in sorted(probe.commands) if before - 100 * MS <= s <= before]
    normal = max(np.abs(probe.commands[b] - probe.commands[a]).max() for a, b in itertools.pairwise(window))
    print(f"command change across the stall {jump:.4f} Nm; largest in the 0.1 s before {normal:.4f} Nm")
    assert jump <= normal + 0.1
    assert observer.reseeds == 0
    assert probe.residual_ratio(PAPER_THRESHOLDS, after_ns=after) < RESIDUAL_MARGIN
    assert not probe.events and "FAULT" not in probe.controller_states
    check_commands(probe.commands, model)
