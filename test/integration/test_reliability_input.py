"""Reliability matrix, bad input (issue 9): every kind of bad input at every node that takes it.

Pass criterion of every case, written out in each test: no exception escapes the node (an exception
in a callback would propagate out of the harness executor's ``spin_once`` into the test), every torque
the controller publishes is finite and within the limits (:func:`helpers.reliability.check_commands`),
the bad input is counted under its reason, and the node still answers a valid input afterwards.

The nodes run in the test's executor (their callbacks are the ones the executables run); lwr_sim's own
command and wrench validation is covered by ``test_lwr_sim_node.py``
(``test_invalid_commands_are_rejected_counted_and_never_applied``, ``test_apply_wrench_gives_jt_f``)
and by the fuzz test in ``test_fuzz.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from helpers.model import JOINTS, Q0_SIM
from helpers.reliability import SUITE, ReliabilityProbe, check_commands
from helpers.ros import RosHarness, call_service
from helpers.suite import publish_when_matched, start_inprocess
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from dcreact_ros.core.detection import PAPER_THRESHOLDS
from dcreact_ros.core.model import RobotModel
from dcreact_ros.nodes.bag_recorder import BagRecorder
from dcreact_ros.nodes.collision_monitor import CollisionMonitorNode
from dcreact_ros.nodes.momentum_observer import MomentumObserverNode
from dcreact_ros.nodes.reaction_controller import ReactionControllerNode
from dcreact_ros.ros.io import CONTROL_QOS, heartbeat_qos, ns_to_stamp
from dcreact_ros.ros.params import ParameterError
from sim_bridge.node import LwrSimNode

MS = 1_000_000
#: Supervision timeouts far beyond the test's pace: the cases here arrive one by one, slower than 1 kHz.
RELAXED = {"state_timeout_s": 60.0, "observer_timeout_s": 60.0}


def _state(names, q, dq, tau) -> JointState:
    return JointState(name=list(names), position=list(q), velocity=list(dq), effort=list(tau))


def _state_cases(model: RobotModel) -> list[tuple[str, JointState, dict[str, str | None]]]:
    """(label, message, expected reason per node; None = accepted) for /joint_states."""
    q, dq, tau = Q0_SIM.tolist(), [0.0] * 7, model.gravity(Q0_SIM).tolist()
    nan, inf = math.nan, math.inf
    both = lambda reason: {"momentum_observer": reason, "reaction_controller": reason}  # noqa: E731
    observer_only = lambda reason: {"momentum_observer": reason, "reaction_controller": None}  # noqa: E731
    perm = [3, 0, 6, 1, 5, 2, 4]
    cases = [
        ("NaN in q", _state(JOINTS, [nan, *q[1:]], dq, tau), both("position_not_finite")),
        ("+Inf in q", _state(JOINTS, [*q[:6], inf], dq, tau), both("position_not_finite")),
        ("NaN in q̇", _state(JOINTS, q, [0.0, nan, *dq[2:]], tau), both("velocity_not_finite")),
        ("−Inf in q̇", _state(JOINTS, q, [*dq[:6], -inf], tau), both("velocity_not_finite")),
        # The controller does not use τ (it needs q and q̇ only); the observer does.
        ("NaN in τ", _state(JOINTS, q, dq, [nan, *tau[1:]]), observer_only("effort_not_finite")),
        ("Inf in τ", _state(JOINTS, q, dq, [*tau[:3], inf, *tau[4:]]), observer_only("effort_not_finite")),
        ("q too short", _state(JOINTS, q[:6], dq, tau), both("position_length")),
        ("q̇ too long", _state(JOINTS, q, [*dq, 0.0], tau), both("velocity_length")),
        ("τ empty", _state(JOINTS, q, dq, []), observer_only("effort_length")),
        ("joint missing", _state(JOINTS[:6], q[:6], dq[:6], tau[:6]), both("missing_joints")),
        ("no names", _state([], q, dq, tau), both("missing_joints")),
        ("unknown name", _state([*JOINTS[:6], "elbow"], q, dq, tau), both("unknown_or_duplicate_names")),
        ("duplicate name", _state([*JOINTS[:6], JOINTS[0]], q, dq, tau), both("unknown_or_duplicate_names")),
        # Valid inputs that must be read right, not rejected.
        (
            "permuted names",
            _state([JOINTS[i] for i in perm], [q[i] for i in perm], [dq[i] for i in perm], [tau[i] for i in perm]),
            both(None),
        ),
        ("an extra joint", _state([*JOINTS, "gripper"], [*q, 0.01], [*dq, 0.0], [*tau, 5.0]), both(None)),
    ]
    return cases


def _spin_until_handled(ros: RosHarness, progress: Callable[[], Any], before: Any, what: str) -> None:
    ros.spin_until(lambda: progress() != before, 10.0, what)


def test_bad_joint_states_at_the_observer_and_the_controller(ros: RosHarness, model: RobotModel) -> None:
    """NaN/Inf in q, q̇, τ; wrong lengths; missing, unknown, duplicate, permuted or extra names; old stamps.

    Pass: each bad state is counted once under its reason at each node that takes the field, produces
    no residual and no command; permuted and extra names are accepted and read in model order (a state
    at rest at the hold configuration gives r = 0 and τ = 0 only if read right); every command is finite
    and within the limits; both nodes answer the valid state that follows.
    """
    nodes = start_inprocess(
        ros, {"reaction_controller": RELAXED}, ["momentum_observer", "collision_monitor", "reaction_controller"]
    )
    probe = ReliabilityProbe(ros.node("probe"))
    observer, controller = nodes["momentum_observer"], nodes["reaction_controller"]
    ros.spin_until(lambda: probe.states_pub.get_subscription_count() >= 2, 10.0, "the nodes' subscriptions")

    def progress() -> tuple[int, ...]:
        return (
            observer.rejects.total + observer.published + observer.repeated_states,
            controller.rejects.total + controller.commands + controller.states.repeats,
        )

    stamp = 0
    good = _state(JOINTS, Q0_SIM, [0.0] * 7, model.gravity(Q0_SIM))

    def send(msg: JointState, what: str) -> int:
        nonlocal stamp
        stamp += MS
        ns_to_stamp(stamp, msg.header.stamp)
        before = progress()
        probe.states_pub.publish(msg)
        ros.spin_until(lambda: all(a != b for a, b in zip(progress(), before, strict=True)), 10.0, what)
        return stamp

    send(good, "the first valid state")
    send(good, "a second valid state (the observer's first residual)")
    for label, msg, expected in _state_cases(model):
        before = {
            name: dict(node.rejects)
            for name, node in (("momentum_observer", observer), ("reaction_controller", controller))
        }
        t = send(msg, label)
        for name, node in (("momentum_observer", observer), ("reaction_controller", controller)):
            delta = {k: v - before[name].get(k, 0) for k, v in node.rejects.items() if v != before[name].get(k, 0)}
            reason = expected[name]
            if reason is None:
                assert delta == {}, (label, name, delta)
            else:
                assert delta == {reason: 1}, (label, name, delta)
        if expected["momentum_observer"] is None:
            ros.spin_until(lambda t=t: t in probe.residuals, 5.0, f"the residual of '{label}'")
            # At rest with τ = g(q0), read in model order, the residual stays 0 (misread: tens of Nm).
            assert np.abs(probe.residuals[t]).max() < 1e-6, (label, probe.residuals[t])
        else:
            assert t not in probe.residuals, label
        if expected["reaction_controller"] is None:
            ros.spin_until(lambda t=t: t in probe.commands, 5.0, f"the command of '{label}'")
            assert np.abs(probe.commands[t]).max() < 1e-6, (label, probe.commands[t])  # the hold at q0, at rest
        else:
            assert t not in probe.commands, label
    # Stamps: an older one is dropped and counted; the same one again is answered with the same output.
    last = stamp
    old = _state(JOINTS, Q0_SIM, [0.0] * 7, model.gravity(Q0_SIM))
    ns_to_stamp(last - 5 * MS, old.header.stamp)
    probe.states_pub.publish(old)
    ros.spin_until(lambda: controller.rejects["stamp_not_increasing"] == 1, 5.0, "the old stamp to be dropped")
    ros.spin_until(lambda: observer.rejects["stamp_not_increasing"] == 1, 5.0, "the old stamp at the observer")
    # The nodes are alive and answer a valid state.
    t = send(good, "a valid state after the bad ones")
    ros.spin_until(lambda: t in probe.commands and t in probe.residuals, 5.0, "answers to the valid state")
    stats = check_commands(probe.commands, model)
    print(f"bad states: observer rejects {dict(observer.rejects)}, controller rejects {dict(controller.rejects)}")
    assert stats.count >= 5
    ros.spin_until(lambda: bool(probe.controller_states), 10.0, "the latched controller state")
    assert probe.controller_states == ["HOLD"]  # never faulted


def test_bad_residuals_at_the_monitor_and_the_controller(ros: RosHarness, model: RobotModel) -> None:
    """/observer/external_torque with NaN/Inf, wrong lengths, missing or permuted names.

    Pass: the monitor and the controller count each bad residual under its reason and neither detects
    nor reacts on it; a permuted residual is read in model order by both (the monitor names the right
    joint; the controller's reflex uses it joint by joint); no exception escapes; commands stay finite
    and within the limits. The controller takes the residuals as in production: its subscription is
    ``dcreact_polled`` (not waited on), read once per control cycle, i.e. when a state arrives; so each
    residual is followed by states until the controller has taken it.
    """
    params = {"reaction_controller": {**RELAXED, "strategy": "reflex", "trigger_on_collision": False}}
    nodes = start_inprocess(ros, params, ["collision_monitor", "reaction_controller"])
    probe = ReliabilityProbe(ros.node("probe"))
    monitor, controller = nodes["collision_monitor"], nodes["reaction_controller"]
    # Offered like the observer offers it (a liveliness lease), so that the controller's reader matches.
    residual_pub = probe.node.create_publisher(JointState, "/observer/external_torque", heartbeat_qos(CONTROL_QOS))
    ros.spin_until(lambda: residual_pub.get_subscription_count() >= 2, 10.0, "the residual subscriptions")
    stamp = 0
    good = _state(JOINTS, Q0_SIM, [0.0] * 7, model.gravity(Q0_SIM))
    ros.spin_until(lambda: probe.states_pub.get_subscription_count() >= 1, 10.0, "the controller's subscription")

    def residual(names, effort) -> JointState:
        nonlocal stamp
        stamp += MS
        msg = JointState(name=list(names), effort=list(effort))
        ns_to_stamp(stamp, msg.header.stamp)
        return msg

    def control_cycle() -> None:
        """One valid state (the controller reads its queued residuals then), answered with a command."""
        nonlocal stamp
        stamp += MS
        ns_to_stamp(stamp, good.header.stamp)
        probe.states_pub.publish(good)
        ros.spin_until(lambda s=stamp: s in probe.commands, 5.0, "a command")

    def cycles_until(predicate: Callable[[], bool], what: str, limit: int = 50) -> None:
        for _ in range(limit):
            if predicate():
                return
            control_cycle()
        assert predicate(), f"{what} after {limit} control cycles"

    zero = [0.0] * 7
    cases = [
        ("NaN", residual(JOINTS, [math.nan, *zero[1:]]), "effort_not_finite", "residual_invalid"),
        ("Inf", residual(JOINTS, [*zero[:6], math.inf]), "effort_not_finite", "residual_invalid"),
        ("6 values", residual(JOINTS, zero[:6]), "effort_length", "residual_invalid"),
        ("joint missing", residual(JOINTS[:6], zero[:6]), "missing_joints", "residual_invalid"),
        ("duplicate name", residual([*JOINTS[:6], JOINTS[2]], zero), "unknown_or_duplicate_names", "residual_invalid"),
        ("no names", residual([], zero), "missing_joints", "residual_invalid"),
    ]
    for label, msg, monitor_reason, controller_reason in cases:
        m_before, c_before = monitor.rejects[monitor_reason], controller.rejects[controller_reason]
        residual_pub.publish(msg)
        ros.spin_until(
            lambda mr=monitor_reason, mb=m_before: monitor.rejects[mr] == mb + 1, 5.0, f"'{label}' at the monitor"
        )
        cycles_until(
            lambda cr=controller_reason, cb=c_before: controller.rejects[cr] == cb + 1, f"'{label}' at the controller"
        )
        assert monitor.rejects[monitor_reason] == m_before + 1, label
        assert controller.rejects[controller_reason] == c_before + 1, label
    assert monitor.events == 0 and not probe.events
    # A permuted residual: 3 Nm on lwr_joint_5 (over its 1.5 Nm limit), sent with the names reversed.
    reversed_names = list(reversed(JOINTS))
    effort = [0.0] * 7
    effort[reversed_names.index("lwr_joint_5")] = 3.0
    residual_pub.publish(residual(reversed_names, effort))
    ros.spin_until(lambda: bool(probe.events), 5.0, "the collision event of the permuted residual")
    assert probe.events[0][1] == ["lwr_joint_5"], probe.events
    cycles_until(lambda: controller.controller.residual is not None, "the permuted residual at the controller")
    np.testing.assert_allclose(controller.controller.residual, [0, 0, 0, 0, 3.0, 0, 0])
    # The reflex (τ = K_reflex r) then pushes joint 5, and only joint 5.
    for _ in range(3):
        control_cycle()
    probe.trigger()
    for _ in range(20):
        stamp += MS
        ns_to_stamp(stamp, good.header.stamp)
        probe.states_pub.publish(good)
        ros.spin_until(lambda s=stamp: s in probe.commands, 5.0, "a command")
    last = probe.commands[stamp]
    ros.spin_until(lambda: probe.controller_states[-1:] == ["REACTION"], 10.0, "REACTION")
    assert last[4] > 0.5 and np.abs(np.delete(last, 4)).max() < 1e-9, last
    check_commands(probe.commands, model)


def test_bad_directions_and_targets_at_the_controller(ros: RosHarness, model: RobotModel) -> None:
    """/reaction/direction zero, tiny, NaN, Inf or in an unknown frame; /impedance/target non-finite or malformed.

    Pass: each is refused and counted; the reaction that follows uses the last valid direction
    (here +z of the base), and the impedance keeps its set-point; every command finite, within limits.
    """
    params = {"reaction_controller": {**RELAXED, "initial_mode": "impedance", "strategy": "projected"}}
    nodes = start_inprocess(ros, params, ["lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller"])
    controller = nodes["reaction_controller"]
    probe = ReliabilityProbe(ros.node("probe"))
    target_pub = probe.node.create_publisher(PoseStamped, "/impedance/target", CONTROL_QOS)
    ros.spin_until(lambda: probe.sim_time >= 0.02, 60.0, "the suite to run")

    def direction(x: float, y: float, z: float, frame: str = "lwr_link_0") -> Vector3Stamped:
        msg = Vector3Stamped()
        msg.header.frame_id = frame
        msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
        return msg

    publish_when_matched(probe.direction_pub, direction(0.0, 0.0, 1.0))  # the valid one
    ros.spin_until(lambda: controller.controller._direction_set is not None, 5.0, "the valid direction")
    bad_directions = [
        ("zero", direction(0.0, 0.0, 0.0), "direction_invalid"),
        ("tiny", direction(1e-12, 0.0, 0.0), "direction_invalid"),
        ("NaN", direction(math.nan, 1.0, 0.0), "direction_invalid"),
        ("Inf", direction(0.0, math.inf, 0.0), "direction_invalid"),
        ("unknown frame", direction(1.0, 0.0, 0.0, "tool0"), "direction_frame_unknown"),
    ]
    for label, msg, reason in bad_directions:
        before = controller.rejects[reason]
        probe.direction_pub.publish(msg)
        ros.spin_until(lambda r=reason, b=before: controller.rejects[r] == b + 1, 5.0, f"'{label}' refused")
    target_before = controller.controller.impedance.position_desired.copy()

    def target(position, quat, frame="lwr_link_0") -> PoseStamped:
        msg = PoseStamped()
        msg.header.frame_id = frame
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = position
        msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = quat
        return msg

    bad_targets = [
        ("NaN position", target((math.nan, 0.0, 0.5), (0, 0, 0, 1))),
        ("Inf orientation", target((0.0, 0.0, 0.5), (0, 0, math.inf, 1))),
        ("zero quaternion", target((0.0, 0.0, 0.5), (0, 0, 0, 0))),
        ("wrong frame", target((0.0, 0.0, 0.5), (0, 0, 0, 1), "lwr_flange")),
    ]
    for label, msg in bad_targets:
        before = controller.rejects["impedance_target_invalid"]
        publish_when_matched(target_pub, msg)
        ros.spin_until(
            lambda b=before: controller.rejects["impedance_target_invalid"] == b + 1, 5.0, f"'{label}' refused"
        )
    np.testing.assert_array_equal(controller.controller.impedance.position_desired, target_before)
    probe.trigger()
    ros.spin_until(lambda: bool(probe.active), 30.0, "the reaction")
    np.testing.assert_allclose(probe.active[0]["direction_base"], [0.0, 0.0, 1.0], atol=1e-12)
    end = probe.sim_time + 0.1
    ros.spin_until(lambda: probe.sim_time >= end, 30.0, "0.1 s of reaction")
    stats = check_commands(probe.commands, model)
    print(f"directions/targets: rejects {dict(controller.rejects)}; max τ ratio {stats.max_torque_ratio:.3f}")


# ---------------------------------------------------------------------------------------------- singularities
SINGULAR = {
    # Vertically stretched: axes 1, 3, 5, 7 collinear; the flange Jacobian loses rank 3.
    "stretched": np.zeros(7),
    # Elbow stretched (q4 = 0) and wrist singular (q6 = 0: axes 5 and 7 collinear): rank 1 lost.
    "elbow_and_wrist": np.array([-0.44, 0.9, 0.68, 0.0, 0.2, 0.0, 1.6]),
}


@pytest.mark.parametrize(("config", "initial_mode"), [("stretched", "hold"), ("elbow_and_wrist", "impedance")])
def test_reactions_at_singular_configurations(ros: RosHarness, model: RobotModel, config: str, initial_mode: str):
    """The three task-space laws triggered at a singular configuration, in turn, closed loop on lwr_sim.

    Pass: no exception escapes; the simulated arm never diverges (no numerical reset); every command is
    finite, within the limits and within the rate limit; the controller never faults; setting the strategy
    before each reaction moves the flange by at most 1 mm in the next 50 ms and trips no speed stop. Not a criterion,
    reported: whether lwr_sim's joint-speed monitor stopped the arm (a reaction started exactly at a
    singularity may drive a joint past 1.2 × its speed limit; the monitor is the hardware's answer to that).
    """
    q0 = SINGULAR[config]
    s = np.linalg.svd(model.jacobian(q0), compute_uv=False)
    assert s.min() < 1e-6, s  # truly singular
    params = {
        "lwr_sim": {"q0": q0.tolist(), "min_subscribers": 3},
        "reaction_controller": {
            "initial_mode": initial_mode,
            "direction": [1.0, 0.0, 0.0],
            "direction_frame": "lwr_flange",
            "retreat_distance": 0.05,
            "reaction_timeout_s": 0.25,
            "a_des0": 30.0,
            # Only the test's triggers start reactions: a joint driven into its limit or the brakes
            # after a speed stop give a real residual, which is not what this test is about.
            "trigger_on_collision": False,
        },
    }
    nodes = start_inprocess(ros, params, SUITE)
    sim, controller = nodes["lwr_sim"], nodes["reaction_controller"]
    probe = ReliabilityProbe(ros.node("probe"))
    restarts: list[int] = []
    ros.spin_until(lambda: probe.sim_time >= 0.02, 60.0, "the suite to run")
    for k, strategy in enumerate(("projected", "unprojected", "projected_exact")):
        set_at = probe.states[-1].stamp_ns
        stops = sim.stepper.safety_stops
        assert controller.set_parameters([Parameter("strategy", value=strategy)])[0].successful
        # The change itself moves nothing (issue 13: a strategy change in IMPEDANCE reset the set-point and
        # threw the arm into lwr_sim's speed stop 1 ms later, which the criteria below could not see).
        end = probe.sim_time + 0.05
        ros.spin_until(lambda e=end: probe.sim_time >= e, 30.0, "50 ms after the parameter change")
        flange = [model.frame_pose(x.position)[1] for x in probe.states if x.stamp_ns >= set_at]
        moved = max(np.linalg.norm(p - flange[0]) for p in flange)
        assert moved <= 1e-3, f"setting strategy {strategy} moved the flange {moved * 1e3:.1f} mm"
        assert sim.stepper.safety_stops == stops, f"setting strategy {strategy} tripped the speed stop"
        probe.trigger()
        ros.spin_until(lambda k=k: len(probe.active) > k, 30.0, f"the {strategy} reaction")
        ros.spin_until(lambda: probe.controller_states[-1:] == ["POST_REACTION"], 60.0, f"the end of {strategy}")
        end = probe.sim_time + 0.02
        ros.spin_until(lambda e=end: probe.sim_time >= e, 30.0, "20 ms of post-reaction hold")
        # The whole suite, as a user would: the sim's reset moves the arm back to q0 in one step, a
        # momentum jump that an observer left running would take for a collision.
        for node_name in ("lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller"):
            assert call_service(ros, node_name, "reset").success, node_name
        mark = probe.states[-1].stamp_ns
        ros.spin_until(lambda m=mark: probe.sim_time > m * 1e-9 + 0.01, 30.0, "states after the reset")
        restarts.append(min(s for s in probe.commands if s > mark))
    stats = check_commands(probe.commands, model, restarts=restarts)
    print(
        f"{config}: {stats}; saturated steps {sim.world.saturation_steps}; "
        f"speed-monitor stops {sim.stepper.safety_stops} of 3 reactions; "
        f"controller speed-guard stops {controller.controller.speed_guard_stops}"
    )
    assert "FAULT" not in probe.controller_states
    assert sim.stepper.numerical_resets == 0
    assert [a["strategy"] for a in probe.active] == ["projected", "unprojected", "projected_exact"]


# ---------------------------------------------------------------------------------------------- parameters
BAD_PARAMETERS: dict[str, list[tuple[str, Any]]] = {
    "momentum_observer": [
        ("gains", [50.0] * 6),
        ("gains", [-1.0] * 7),
        ("gains", [2000.0] * 7),  # K_o·dt ≥ 1
        ("gains", [math.nan] * 7),
        ("reseed_gap_s", 0.0),
        ("wrench_damping", 2.0),
        ("nominal_dt_s", 0.002),  # read-only
    ],
    "collision_monitor": [
        ("thresholds", [9.0, 9.0, 4.0]),
        ("thresholds", [0.0] * 7),
        ("thresholds", [math.inf] * 7),
        ("debounce_samples", 0),
        ("debounce_samples", 5000),
    ],
    "reaction_controller": [
        ("a_des0", -1.0),
        ("a_des0", 1e4),
        ("a_des0", "fast"),
        ("direction", [1.0, 0.0]),
        ("direction", [1e-12, 0.0, 0.0]),
        ("direction", [math.nan, 0.0, 1.0]),
        ("k_reflex", [4.0] * 6),
        ("rate_limit", 0.0),
        ("limit_fraction", 1.5),
        ("strategy", "fly"),
        ("impedance_translational_stiffness", [800.0, math.nan, 800.0]),
        ("drift_frequency_hz", 0.0),
    ],
    "lwr_sim": [
        ("q0", [0.0] * 6),
        ("q0", [0.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ("watchdog_timeout_s", 0.0),
        ("noise_q_std", -1.0),
        ("fault_drop_probability", 1.5),
        ("fault_corrupt_kind", "zeros"),
        ("mode", "realtime"),  # read-only
    ],
    "bag_recorder": [
        ("queue_depth", 0),
        ("topics", []),
        ("compression", "gzip"),
    ],
}
NODE_CLASSES = {
    "momentum_observer": MomentumObserverNode,
    "collision_monitor": CollisionMonitorNode,
    "reaction_controller": ReactionControllerNode,
    "lwr_sim": LwrSimNode,
    "bag_recorder": BagRecorder,
}


@pytest.mark.parametrize("node_name", list(BAD_PARAMETERS))
def test_out_of_range_and_wrong_length_parameters(ros: RosHarness, model: RobotModel, node_name: str, tmp_path):
    """Every bad value at start-up and at run time.

    Pass: at start-up the node refuses to build with a ParameterError naming the parameter (the
    executables turn it into exit code 2, see test_suite.py and test_lwr_sim_node.py); at run time
    the change is refused with a reason naming it, counted (reported on /diagnostics as
    refused_parameter_changes) and the value is unchanged; no exception escapes; the observer, monitor
    and controller still answer valid input afterwards with finite, limited output.
    """
    cls = NODE_CLASSES[node_name]
    base = {"output": str(tmp_path / "bag")} if node_name == "bag_recorder" else {}
    for name, value in BAD_PARAMETERS[node_name]:
        if node_name == "bag_recorder" or name not in ("nominal_dt_s", "mode"):
            with pytest.raises(ParameterError, match=name):
                overrides = [Parameter(k, value=v) for k, v in {**base, name: value}.items()]
                cls(context=ros.context, parameter_overrides=overrides)
    node = ros.add(cls(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in base.items()]))
    for name, value in BAD_PARAMETERS[node_name]:
        before = node.get_parameter(name).value
        counted_before = node.params.refused
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, (name, value)
        assert name in result.reason, result.reason
        after = node.get_parameter(name).value
        assert np.array_equal(np.asarray(after, dtype=object), np.asarray(before, dtype=object)), (name, after)
        assert node.params.refused == counted_before + 1, (name, node.params.refused)
    if node_name in ("momentum_observer", "reaction_controller"):
        probe = ReliabilityProbe(ros.node("probe"))
        good = _state(JOINTS, Q0_SIM, [0.0] * 7, model.gravity(Q0_SIM))
        ros.spin_until(lambda: probe.states_pub.get_subscription_count() >= 1, 10.0, "the node's subscription")
        for k in (1, 2):
            ns_to_stamp(k * MS, good.header.stamp)
            probe.states_pub.publish(good)
            ros.spin_for(0.05)
        if node_name == "reaction_controller":
            ros.spin_until(lambda: 2 * MS in probe.commands, 5.0, "a command")
            check_commands(probe.commands, model)
        else:
            ros.spin_until(lambda: 2 * MS in probe.residuals, 5.0, "a residual")
            assert np.isfinite(probe.residuals[2 * MS]).all()
    elif node_name == "collision_monitor":
        np.testing.assert_array_equal(node.detector.thresholds, PAPER_THRESHOLDS)
