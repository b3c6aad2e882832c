"""Closed-loop runs of the core at 1 kHz on the rigid-body model (Pinocchio ABA, RK4, zero-order hold).

The paper's Sec. IV set-up: at rest at q0_sim under the PD+ hold, triggered at t = 0.1 s along x of the
flange. Each task law runs with the retreat profile; the runs report travel and off-axis drift.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.model import Q0_EXP, Q0_SIM, rollout

from dcreact_ros.core.controller import (
    ControllerConfig,
    ControllerState,
    ReactionConfig,
    SwitchingController,
    resolve_direction,
)
from dcreact_ros.core.impedance import CartesianImpedance, ImpedanceGains, JointHold, max_discrete_frequency
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.profiles import RetreatProfile

TRIGGER_S = 0.1
RETREAT_M = 0.2


def _reaction_run(
    model: RobotModel,
    strategy: str,
    a_des0: float,
    q0=Q0_SIM,
    vector=(1.0, 0, 0),
    frame="lwr_flange",
    max_speed: float = 0.4,
    duration: float = 1.3,
):
    reaction = ReactionConfig(strategy=strategy, a_des0=a_des0, retreat_distance=RETREAT_M, max_speed=max_speed)
    config = ControllerConfig(reaction=reaction)
    controller = SwitchingController(model, config)
    direction, basis = resolve_direction(model, q0, np.array(vector), frame)

    def command(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        if abs(t - TRIGGER_S) < 1e-9:
            # The direction in ``frame`` axes: the controller takes them at the switch.
            assert controller.request_reaction(direction=np.array(vector), frame=frame)
        return controller.update(t, q, dq)

    run = rollout(model, q0, command, duration=duration, substeps=2)
    # The hold kept the arm at q0 until the switch, so the reaction's axes are those at q0.
    np.testing.assert_allclose(controller.session.direction, direction, atol=1e-6)
    np.testing.assert_allclose(controller.session.basis, basis, atol=1e-6)
    positions = np.array([model.frame_pose(q)[1] for q in run["q"]])
    displacement = (positions - model.frame_pose(q0)[1]) @ basis.T  # [along, u, w]
    return run, displacement, controller


@pytest.fixture(scope="module")
def sec4_runs(model: RobotModel) -> dict[str, tuple]:
    # unprojected at the a_des0 that gives the same initial acceleration along x as projected at 30
    # (projected realises κ = 0.56 of a_des at q0_sim; see test_reaction_laws).
    return {
        "projected": _reaction_run(model, "projected", 30.0),
        "unprojected": _reaction_run(model, "unprojected", 16.8),
        "projected_exact": _reaction_run(model, "projected_exact", 16.8),
    }


def test_sec4_travel_and_drift_of_each_law(sec4_runs: dict[str, tuple]) -> None:
    report = {}
    for strategy, (run, displacement, controller) in sec4_runs.items():
        after = run["t"] >= TRIGGER_S
        travel = displacement[after, 0].max()
        drift = np.abs(displacement[after, 1:]).max(axis=0)
        report[strategy] = (travel, *drift)
        print(
            f"{strategy:16s} travel {travel:.4f} m   off-axis y {drift[0] * 1e3:7.3f} mm   z {drift[1] * 1e3:7.3f} mm"
        )
        assert travel >= 0.15
        assert [s for _, s in controller.transitions] == [
            ControllerState.HOLD,
            ControllerState.REACTION,
            ControllerState.POST_REACTION,
        ]
        assert np.abs(displacement[run["t"] < TRIGGER_S]).max() < 1e-6  # the hold keeps the flange still
    # Our extension keeps the five other directions still while the arm moves.
    assert max(report["projected_exact"][1:]) < 1e-3
    # Without the projection the motion couples into the other directions, clearly more.
    assert max(report["unprojected"][1:]) > 20 * max(report["projected_exact"][1:])
    assert max(report["unprojected"][1:]) > 0.01


def test_projected_exact_keeps_orientation(sec4_runs: dict[str, tuple], model: RobotModel) -> None:
    run, _, _ = sec4_runs["projected_exact"]
    R0 = model.frame_pose(Q0_SIM)[0]
    import pinocchio as pin

    angles = [np.linalg.norm(pin.log3(model.frame_pose(q)[0] @ R0.T)) for q in run["q"]]
    assert max(angles) < 1e-3  # rad


@pytest.mark.parametrize("strategy", ["projected", "unprojected", "projected_exact"])
def test_profile_brings_the_flange_to_rest_at_the_retreat_distance(sec4_runs: dict[str, tuple], strategy: str) -> None:
    run, displacement, controller = sec4_runs[strategy]
    end_of_reaction = next(t for t, s in controller.transitions if s is ControllerState.POST_REACTION)
    at_end = np.searchsorted(run["t"], end_of_reaction)
    assert displacement[at_end, 0] == pytest.approx(RETREAT_M, rel=0.05)
    assert displacement[:, 0].max() <= 1.05 * RETREAT_M  # no overshoot beyond 5 %
    speed = np.gradient(displacement[:, 0], run["t"])
    assert abs(speed[at_end]) < 0.02
    assert abs(displacement[-1, 0] - displacement[at_end, 0]) < 0.005  # POST_REACTION holds


def test_profile_starts_at_its_maximum() -> None:
    profile = RetreatProfile(a_des0=30.0, retreat_distance=0.2)
    assert profile.a_des(0.0, 0.0) == 30.0
    s = np.linspace(0, 0.2, 50)
    v = np.linspace(0, 0.4, 50)
    assert all(abs(profile.a_des(si, vi)) <= 30.0 for si in s for vi in v)
    assert profile.a_des(0.25, 0.0) == 0.0  # past the distance at rest: nothing left to do
    assert profile.a_des(0.21, 0.1) < 0.0  # past it and still moving: brake


def test_projected_drift_is_geometric_not_numerical(model: RobotModel) -> None:
    """Why eq. 6 drifts at q0_sim: the velocity terms, not numerics, and not a matter of speed.

    The law zeroes the torque-driven acceleration of the five other directions (tested to 1e-9 in
    test_reaction_laws), but not −J_R M⁻¹ C q̇ + J̇_R q̇. Those grow like q̇², and so does the task
    acceleration of any motion over a given distance, so the drift over a given travel is the same at
    0.1 m/s as at 0.4 m/s: a property of the path, not the "small numerical drift" the paper names.
    """
    drift_at = {}
    for max_speed in (0.1, 0.4):
        _, displacement, _ = _reaction_run(model, "projected", 30.0, max_speed=max_speed, duration=2.6)
        half_way = np.argmax(displacement[:, 0] >= 0.5 * RETREAT_M)
        assert half_way > 0, "the flange did not travel half the retreat distance"
        drift_at[max_speed] = np.abs(displacement[half_way, 1:])
    print(f"projected drift at 0.1 m of travel: {drift_at[0.1] * 1e3} mm (0.1 m/s), {drift_at[0.4] * 1e3} mm (0.4 m/s)")
    # Far above the 1 µm-level drift of projected_exact on the same integrator (test above): not numerical.
    assert drift_at[0.4].max() > 3e-3
    # The same path at a quarter of the speed (1/16 of the velocity terms): within 30 %.
    np.testing.assert_allclose(drift_at[0.1], drift_at[0.4], rtol=0.3)


def test_exp1_configuration_projected_couples_less_than_unprojected(model: RobotModel) -> None:
    """The paper's Exp. 1 set-up (q0_exp, base z) on the ideal model: the projection halves the coupling."""
    _, proj, _ = _reaction_run(model, "projected", 30.0, Q0_EXP, (0, 0, 1.0), "lwr_link_0")
    _, unproj, _ = _reaction_run(model, "unprojected", 25.8, Q0_EXP, (0, 0, 1.0), "lwr_link_0")
    proj_drift = np.abs(proj[:, 1:]).max(axis=0)
    unproj_drift = np.abs(unproj[:, 1:]).max(axis=0)
    print(f"exp1 ideal: projected x/y {proj_drift * 1e3} mm, unprojected {unproj_drift * 1e3} mm")
    assert np.all(proj_drift < 0.7 * unproj_drift)


def _settling(model: RobotModel, controller_torque, q_start: np.ndarray, duration: float = 2.0):
    terms = model.compute(q_start, np.zeros(7))

    def command(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        model.compute(q, dq, out=terms)
        return controller_torque(terms)

    return rollout(model, q_start, command, duration=duration, substeps=2)


def test_pd_hold_converges_without_oscillation(model: RobotModel) -> None:
    hold = JointHold(frequency_hz=5.0, damping_ratio=1.0)
    hold.start(Q0_SIM, model.mass_matrix(Q0_SIM))
    offset = np.array([0.05, -0.05, 0.05, -0.05, 0.1, -0.1, 0.1])
    run = _settling(model, hold.torque, Q0_SIM + offset)
    error = run["q"] - Q0_SIM
    assert np.abs(error[-1]).max() < 1e-4
    # Critically damped: each joint approaches monotonically, overshooting by < 5 % of its offset.
    overshoot = np.max(-error * np.sign(offset), axis=0)
    assert np.all(overshoot < 0.05 * np.abs(offset))
    # Inertia scaling puts every joint at the same 5 Hz, far below the 1 kHz limit (ω·dt ≈ 0.03).
    assert max_discrete_frequency(model.mass_matrix(Q0_SIM), hold.K) == pytest.approx(2 * np.pi * 5.0, rel=1e-6)


def test_cartesian_impedance_converges_without_oscillation(model: RobotModel) -> None:
    impedance = CartesianImpedance(ImpedanceGains(damping_ratio=1.0))
    R_target, p_target = model.frame_pose(Q0_EXP)
    impedance.set_target(p_target, R_target)
    impedance.set_nullspace_target(Q0_EXP)
    q_start = Q0_EXP + np.array([0.05, -0.04, 0.03, 0.05, -0.1, 0.08, 0.2])
    run = _settling(model, impedance.torque, q_start, duration=3.0)
    poses = [model.frame_pose(q) for q in run["q"]]
    position_error = np.array([p - p_target for _, p in poses])
    assert np.linalg.norm(position_error[0]) > 0.02
    assert np.linalg.norm(position_error[-1]) < 1e-3
    import pinocchio as pin

    angle = np.array([np.linalg.norm(pin.log3(R_target @ R.T)) for R, _ in poses])
    assert angle[-1] < 2e-3
    # No oscillation: once the first transient is over the errors only shrink.
    norm = np.linalg.norm(position_error, axis=1)
    late = run["t"] > 0.3
    assert np.diff(norm[late]).max() < 1e-6
    assert np.diff(angle[late]).max() < 1e-6
    assert np.max(np.abs(run["dq"][-200:])) < 1e-2
    assert np.all(np.isfinite(run["dq"]))
    # The light wrist's closed-loop frequency stays well below the 1 kHz limit.
    terms = model.compute(Q0_EXP, np.zeros(7))
    K_q = terms.J.T @ np.diag(impedance.stiffness) @ terms.J
    assert max_discrete_frequency(terms.M, K_q) * 1e-3 < 0.5


def test_stop_brakes_a_moving_arm(model: RobotModel) -> None:
    config = ControllerConfig(reaction=ReactionConfig(strategy="stop"))
    controller = SwitchingController(model, config)
    dq0 = np.array([0.3, -0.3, 0.4, 0.3, -0.5, 0.5, 0.8])

    def command(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        if t == 0.0:
            controller.request_reaction()
        return controller.update(t, q, dq)

    run = rollout(model, Q0_SIM, command, duration=1.0, dq0=dq0)
    assert controller.session.strategy == "stop"
    assert np.abs(run["dq"][-1]).max() < 1e-3
    assert np.abs(run["q"][-1] - Q0_SIM).max() < 0.1  # held near where it was switched


def test_zero_gravity_lets_the_arm_float(model: RobotModel) -> None:
    config = ControllerConfig(reaction=ReactionConfig(strategy="zero_gravity"))
    controller = SwitchingController(model, config)

    def command(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        if t == 0.0:
            controller.request_reaction()
        return controller.update(t, q, dq)

    push = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # a hand turning the base joint
    run = rollout(model, Q0_SIM, command, duration=0.3, tau_ext=lambda t, q, dq: push if t >= 0.1 else 0 * push)
    assert np.abs(run["tau_applied"] - [model.gravity(q) for q in run["q"]]).max() < 1e-12  # nothing added
    still = run["t"] < 0.1
    assert np.abs(run["q"][still] - Q0_SIM).max() < 1e-9  # gravity compensated: it floats in place
    assert run["q"][-1, 0] - Q0_SIM[0] > 0.005  # and gives way to the push
