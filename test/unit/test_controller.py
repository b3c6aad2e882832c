"""The ROS-free switching controller: transitions, faults, reset, reaction parameters and limits."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from helpers.model import Q0_SIM
from numpy.testing import assert_allclose

from dcreact_ros.core.controller import (
    ControllerConfig,
    ControllerState,
    ReactionConfig,
    SwitchingController,
    check_config,
    resolve_direction,
)
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.observer import flange_wrench
from dcreact_ros.core.reaction import reaction_torque

ZERO = np.zeros(7)


def _controller(model: RobotModel, **reaction: object) -> SwitchingController:
    return SwitchingController(model, ControllerConfig(reaction=ReactionConfig(**reaction)))


def test_hold_then_reaction_then_post_reaction_then_reset(model: RobotModel) -> None:
    ctl = _controller(model, strategy="projected", reaction_timeout_s=0.005)
    assert_allclose(ctl.update(0.0, Q0_SIM, ZERO), ZERO, atol=1e-12)  # at rest at the hold point: no torque
    assert ctl.state is ControllerState.HOLD and ctl.pending_cause is None
    assert ctl.request_reaction(direction=np.array([1.0, 0, 0]))
    assert not ctl.request_reaction(direction=np.array([0, 1.0, 0]))  # one pending reaction at a time
    assert ctl.pending_cause == "trigger" and ctl.state is ControllerState.HOLD  # until the next update
    ctl.update(0.001, Q0_SIM, ZERO)
    assert ctl.state is ControllerState.REACTION and ctl.pending_cause is None
    assert not ctl.request_reaction(direction=np.array([0, 1.0, 0]))  # no new reaction during one
    assert ctl.reactions == 1 and ctl.ignored_requests == 2
    for k in range(2, 10):
        ctl.update(k * 1e-3, Q0_SIM, ZERO)
    assert ctl.state is ControllerState.POST_REACTION  # the timeout ended it
    ctl.reset(0.01)
    ctl.update(0.011, Q0_SIM + 0.01, ZERO)
    assert ctl.state is ControllerState.HOLD
    assert_allclose(ctl.update(0.012, Q0_SIM + 0.01, ZERO), ZERO, atol=1e-12)  # holds where it was reset
    assert [s for _, s in ctl.transitions] == [
        ControllerState.HOLD,
        ControllerState.REACTION,
        ControllerState.POST_REACTION,
        ControllerState.HOLD,
    ]


def test_first_reaction_command_equals_the_library_call(model: RobotModel) -> None:
    ctl = _controller(model, strategy="projected", a_des0=30.0)
    dq = np.full(7, 1e-3)
    ctl.update(0.0, Q0_SIM, dq)
    direction = np.array([0.2, -0.5, 0.8])
    ctl.request_reaction(direction=direction)
    tau = ctl.update(0.001, Q0_SIM, dq)
    assert_allclose(tau, reaction_torque(model, Q0_SIM, dq, direction, 30.0, "projected"), rtol=0, atol=1e-9)


def test_fault_outputs_nothing_until_reset(model: RobotModel) -> None:
    ctl = _controller(model)
    ctl.update(0.0, Q0_SIM, ZERO)
    ctl.fault("joint states stale", 0.5)
    assert ctl.state is ControllerState.FAULT and ctl.fault_reason == "joint states stale"
    assert ctl.update(0.6, Q0_SIM, ZERO) is None
    assert not ctl.request_reaction(direction=np.array([1.0, 0, 0]))
    assert ctl.ignored_requests == 1
    ctl.reset(0.7)
    assert ctl.update(0.8, Q0_SIM, ZERO) is not None
    assert ctl.state is ControllerState.HOLD


def test_new_reaction_parameters_apply_to_the_next_reaction(model: RobotModel) -> None:
    ctl = _controller(model, strategy="projected", reaction_timeout_s=0.002)
    ctl.update(0.0, Q0_SIM, ZERO)
    ctl.request_reaction(direction=np.array([1.0, 0, 0]))
    ctl.update(0.001, Q0_SIM, ZERO)
    ctl.reconfigure(replace(ctl.config, reaction=replace(ctl.config.reaction, strategy="unprojected", a_des0=10.0)))
    assert ctl.session.strategy == "projected"  # the running reaction keeps its own
    ctl.reset(0.01)
    ctl.update(0.011, Q0_SIM, ZERO)
    ctl.request_reaction(direction=np.array([1.0, 0, 0]))
    tau = ctl.update(0.012, Q0_SIM, ZERO)
    assert ctl.session.strategy == "unprojected"
    assert_allclose(tau, reaction_torque(model, Q0_SIM, ZERO, np.array([1.0, 0, 0]), 10.0, "unprojected"), atol=1e-9)


def test_automatic_direction_is_away_from_the_contact_force(model: RobotModel) -> None:
    terms = model.compute(Q0_SIM, ZERO)
    force = np.array([-30.0, 10.0, 5.0])  # what the obstacle exerts on the flange
    residual = terms.J[:3].T @ force
    # The damped pseudo-inverse (λ² = 1e-4 against σ²_min(J) ≈ 0.02) is biased by well under 1 %.
    assert_allclose(flange_wrench(terms.J, residual)[:3], force, rtol=1e-2)
    ctl = _controller(model, strategy="projected")
    ctl.update(0.0, Q0_SIM, ZERO, residual)
    ctl.request_reaction(cause="collision")
    ctl.update(0.001, Q0_SIM, ZERO, residual)
    assert ctl.session.direction_source == "contact_force"
    assert_allclose(ctl.session.direction, force / np.linalg.norm(force), atol=5e-3)  # same < 1 % bias


def test_no_direction_and_no_residual_stops(model: RobotModel) -> None:
    ctl = _controller(model, strategy="projected")
    ctl.update(0.0, Q0_SIM, ZERO)
    ctl.request_reaction()
    ctl.update(0.001, Q0_SIM, ZERO)
    assert ctl.session.strategy == "stop" and ctl.session.direction_source == "none_stop"


def test_reflex_uses_the_latest_residual(model: RobotModel) -> None:
    ctl = _controller(model, strategy="reflex", k_reflex=4.0)
    ctl.update(0.0, Q0_SIM, ZERO)
    ctl.request_reaction()
    r = np.array([1.0, 2.0, -1.0, 0.5, 0.1, -0.1, 0.05])
    assert_allclose(ctl.update(0.001, Q0_SIM, ZERO, r), 4.0 * r)
    assert_allclose(ctl.update(0.002, Q0_SIM, ZERO, 2 * r), 8.0 * r)


def test_torque_fraction_scales_a_des0(model: RobotModel) -> None:
    # A rate limit far above any step of one cycle (1e9 Nm in 1 ms): the first command is not limited.
    # (ControllerConfig refuses rate_limit = inf since the refactor; TorqueLimiter itself still takes it.)
    config = ControllerConfig(reaction=ReactionConfig(strategy="projected", torque_fraction=0.5), rate_limit=1e12)
    ctl = SwitchingController(model, config)
    ctl.update(0.0, Q0_SIM, ZERO)
    ctl.request_reaction(direction=np.array([1.0, 0, 0]))
    tau = ctl.update(0.001, Q0_SIM, ZERO)
    assert np.max(np.abs(tau) / model.effort_limit) == pytest.approx(0.5, rel=1e-9)
    assert ctl.session.a_des0 != 30.0
    # With the default rate limit the same jump is spread over more than one cycle.
    limited = _controller(model, strategy="projected", torque_fraction=0.5)
    limited.update(0.0, Q0_SIM, ZERO)
    limited.request_reaction(direction=np.array([1.0, 0, 0]))
    first = limited.update(0.001, Q0_SIM, ZERO)
    assert np.abs(first).max() <= limited.config.rate_limit * 1e-3 + 1e-9
    assert limited.limiter.rate_limited_count == 1


def test_commands_are_always_finite_and_within_limits(model: RobotModel) -> None:
    rng = np.random.default_rng(4)
    for strategy in ("projected", "unprojected", "projected_exact", "reflex", "stop"):
        ctl = _controller(model, strategy=strategy, a_des0=500.0, k_reflex=50.0)
        ctl.update(0.0, Q0_SIM, ZERO)
        ctl.request_reaction(direction=rng.normal(size=3))
        for k in range(1, 50):
            q = Q0_SIM + rng.normal(scale=0.3, size=7)
            tau = ctl.update(k * 1e-3, q, rng.normal(scale=2.0, size=7), rng.normal(scale=50.0, size=7))
            assert np.isfinite(tau).all()
            assert np.all(np.abs(tau) <= model.effort_limit + 1e-9)


def test_invalid_state_raises_and_keeps_the_state(model: RobotModel) -> None:
    ctl = _controller(model)
    ctl.update(0.0, Q0_SIM, ZERO)
    with pytest.raises(ValueError):
        ctl.update(0.001, np.full(7, np.nan), ZERO)
    assert ctl.state is ControllerState.HOLD


def test_a_state_the_law_cannot_handle_faults_instead_of_raising(model: RobotModel) -> None:
    """A finite state that overflows the law (a caller that validated it passes check=False): FAULT, no torque."""
    ctl = _controller(model)
    ctl.update(0.0, Q0_SIM, ZERO)
    huge = np.full(7, 1.7e308)  # finite, but D q̇ overflows
    with np.errstate(over="ignore", invalid="ignore"):
        assert ctl.update(0.001, Q0_SIM, huge, check=False) is None
    assert ctl.state is ControllerState.FAULT and ctl.unusable_states == 1
    assert "control law failed" in ctl.fault_reason
    assert ctl.update(0.002, Q0_SIM, ZERO) is None  # FAULT until a reset
    ctl.reset(0.003)
    assert ctl.update(0.004, Q0_SIM, ZERO) is not None and ctl.state is ControllerState.HOLD


def test_a_direction_in_a_frame_is_taken_at_the_switch(model: RobotModel) -> None:
    """x of the flange, asked for at q0, means x of the flange where the reaction starts; /reaction/active says so."""
    ctl = _controller(model, strategy="projected")
    ctl.update(0.0, Q0_SIM, ZERO)
    assert ctl.request_reaction("trigger", np.array([2.0, 0, 0]), "lwr_flange")
    q_switch = Q0_SIM + np.array([0.0, 0.1, 0.0, -0.1, 0.0, 0.2, 0.0])
    ctl.update(0.001, q_switch, ZERO)
    direction, basis = resolve_direction(model, q_switch, np.array([1.0, 0, 0]), "lwr_flange")
    at_request, _ = resolve_direction(model, Q0_SIM, np.array([1.0, 0, 0]), "lwr_flange")
    assert np.abs(direction - at_request).max() > 0.05  # the two differ: the test can tell them apart
    assert_allclose(ctl.session.direction, direction, atol=1e-12)
    assert_allclose(ctl.session.basis, basis, atol=1e-12)
    active = ctl.session.describe(model.base_frame)
    json.dumps(active, allow_nan=False)
    assert_allclose(active["direction_base"], direction, atol=1e-12)
    assert_allclose(active["basis_base"], basis, atol=1e-12)
    assert (active["frame"], active["axes"]) == ("lwr_flange", ["x", "y", "z"])
    assert (active["cause"], active["direction_source"], active["strategy"]) == ("trigger", "given", "projected")
    assert active["a_des0"] == 30.0 and active["time_s"] == 0.001


def test_direction_order_request_then_set_then_configured(model: RobotModel) -> None:
    ctl = _controller(model, strategy="projected", direction=(0.0, 0.0, 1.0), direction_frame="lwr_link_0")

    def react(t: float, **request: object) -> np.ndarray:
        ctl.update(t, Q0_SIM, ZERO)
        assert ctl.request_reaction(**request)
        ctl.update(t + 1e-3, Q0_SIM, ZERO)
        assert ctl.state is ControllerState.REACTION
        direction = ctl.session.direction.copy()
        ctl.reset(t + 2e-3)
        return direction

    assert_allclose(react(0.0), [0, 0, 1.0], atol=1e-12)  # the configured one
    ctl.set_direction(np.array([0, 3.0, 0]))  # in base axes by default
    assert_allclose(react(0.01), [0, 1.0, 0], atol=1e-12)  # the set one, over the configured one
    assert_allclose(react(0.02, direction=np.array([1.0, 0, 0])), [1.0, 0, 0], atol=1e-12)  # the request's own
    assert_allclose(react(0.03), [0, 1.0, 0], atol=1e-12)  # the set one stays
    with pytest.raises(ValueError, match="zero"):
        ctl.set_direction(np.zeros(3))
    with pytest.raises(ValueError, match="unknown frame"):
        ctl.set_direction(np.array([1.0, 0, 0]), "nowhere")
    assert_allclose(react(0.04), [0, 1.0, 0], atol=1e-12)  # the last valid one stays
    ctl.update(0.05, Q0_SIM, ZERO)
    with pytest.raises(ValueError, match="unknown frame"):
        ctl.request_reaction(direction=np.array([1.0, 0, 0]), frame="nowhere")
    ctl.update(0.051, Q0_SIM, ZERO)
    assert ctl.state is ControllerState.HOLD  # a refused request leaves nothing pending


def test_an_unknown_direction_frame_is_refused(model: RobotModel) -> None:
    config = ControllerConfig(reaction=ReactionConfig(direction=(1.0, 0, 0), direction_frame="tool0"))
    with pytest.raises(ValueError, match="tool0"):
        check_config(model, config)
    with pytest.raises(ValueError, match="tool0"):
        SwitchingController(model, config)
    ctl = _controller(model)
    with pytest.raises(ValueError, match="tool0"):
        ctl.reconfigure(config)
    assert ctl.config.reaction.direction_frame == ""  # nothing changed: the default, the end effector


def test_post_reaction_zero_gravity(model: RobotModel) -> None:
    ctl = _controller(model, strategy="projected", reaction_timeout_s=0.002, post_reaction="zero_gravity")
    ctl.update(0.0, Q0_SIM, ZERO)
    ctl.request_reaction(direction=np.array([1.0, 0, 0]))
    for k in range(1, 5):
        tau = ctl.update(k * 1e-3, Q0_SIM + 0.01, ZERO)
    assert ctl.state is ControllerState.POST_REACTION
    assert_allclose(tau, ZERO)


def test_resolve_direction_in_the_flange_frame(model: RobotModel) -> None:
    rotation, _ = model.frame_pose(Q0_SIM)
    direction, basis = resolve_direction(model, Q0_SIM, np.array([2.0, 0, 0]), "lwr_flange")
    assert_allclose(direction, rotation[:, 0], atol=1e-12)
    assert_allclose(basis, rotation.T, atol=1e-12)  # flange x with the flange's y and z
    direction, basis = resolve_direction(model, Q0_SIM, np.array([0, 0, 1.0]), "lwr_link_0")
    assert_allclose(direction, [0, 0, 1.0])
    with pytest.raises(ValueError, match="unknown frame"):
        resolve_direction(model, Q0_SIM, np.array([0, 0, 1.0]), "nowhere")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"strategy": "bogus"},
        {"post_reaction": "fly"},
        {"torque_fraction": 1.5},
        {"a_des0": 0.0},
        {"a_des0": float("nan")},
        {"reaction_timeout_s": -1.0},
    ],
)
def test_bad_reaction_config(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        ReactionConfig(**kwargs)


def test_speed_guard_ends_a_reaction_that_overspeeds_a_joint(model: RobotModel) -> None:
    ctl = _controller(model, strategy="reflex", k_reflex=4.0)
    ctl.update(0.0, Q0_SIM, ZERO)
    ctl.request_reaction()
    ctl.update(0.001, Q0_SIM, ZERO, np.ones(7))
    assert ctl.state is ControllerState.REACTION
    fast = np.zeros(7)
    fast[6] = 1.2 * model.velocity_limit[6]  # the light wrist spun past its limit (and the 1.1 guard)
    tau = ctl.update(0.002, Q0_SIM, fast, np.ones(7))
    assert ctl.state is ControllerState.POST_REACTION
    assert ctl.session.end_reason == "speed_guard" and ctl.speed_guard_stops == 1
    assert tau[6] * fast[6] < 0  # the post-reaction hold brakes it
    calm = _controller(model, strategy="reflex", k_reflex=4.0)
    calm.update(0.0, Q0_SIM, ZERO)
    calm.request_reaction()
    calm.update(0.001, Q0_SIM, ZERO, np.ones(7))
    calm.update(0.002, Q0_SIM, 0.9 * model.velocity_limit, np.ones(7))
    assert calm.state is ControllerState.REACTION  # within the limits: no guard


def test_reset_keeps_the_command_continuous(model: RobotModel) -> None:
    config = ControllerConfig(reaction=ReactionConfig(strategy="reflex", k_reflex=10.0), rate_limit=1000.0)
    ctl = SwitchingController(model, config)
    ctl.update(0.0, Q0_SIM, ZERO)
    ctl.request_reaction()
    r = np.full(7, 3.0)
    for k in range(1, 40):
        last = ctl.update(k * 1e-3, Q0_SIM, ZERO, r)
    assert np.abs(last).max() > 25.0  # the reflex ramped up to 30 Nm (1 Nm per ms)
    ctl.reset(0.040)
    first = ctl.update(0.041, Q0_SIM, ZERO, r)
    # The new hold wants ~0 Nm, but the command leaves the last one (at t = 39 ms) at most
    # 1000 Nm/s × 2 ms = 2 Nm away.
    assert np.abs(first - last).max() <= 2.0 + 1e-9
    assert np.abs(first).max() > 25.0
    # From FAULT nothing was being commanded: the limiter starts from zero torque.
    ctl.fault("test", 0.05)
    ctl.reset(0.06)
    assert np.abs(ctl.update(0.061, Q0_SIM, ZERO, r)).max() <= 1e-9


def test_a_changed_trigger_time_fires_once_more(model: RobotModel) -> None:
    controller = SwitchingController(model, ControllerConfig(trigger_at_s=0.01))
    zero = np.zeros(model.n)
    for k in range(20):
        controller.update(k * 1e-3, Q0_SIM, zero)
    assert controller.reactions == 1
    controller.reset(0.02)
    controller.reconfigure(replace(controller.config, trigger_at_s=0.03))
    for k in range(20, 40):
        controller.update(k * 1e-3, Q0_SIM, zero)
    assert controller.reactions == 2 and controller.session.start_time == pytest.approx(0.03)
    controller.reset(0.04)
    for k in range(40, 60):
        controller.update(k * 1e-3, Q0_SIM, zero)
    assert controller.reactions == 2  # once per time set
