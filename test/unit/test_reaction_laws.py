"""Reaction laws: the mathematical properties of eq. (6)-(10) and of projected_exact."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.model import Q0_SIM, random_configuration, random_velocity
from numpy.testing import assert_allclose

from dcreact_ros.core.model import DynamicsTerms, RobotModel
from dcreact_ros.core.reaction import (
    SINGULARITY_EPSILON,
    STRATEGIES,
    damped_inverse_spd,
    direction_basis,
    reaction_torque,
    reaction_torque_from_terms,
    split_task,
)

N_SAMPLES = 60


def _samples(model: RobotModel, moving: bool, seed: int = 1):
    """Random states and directions away from singularities.

    Kept when the smallest eigenvalues of J_R M⁻¹ J_Rᵀ and of the whole J M⁻¹ Jᵀ are ≥ 10 ε, so
    that no inverse is damped. Even then those matrices have condition numbers up to ~1e6
    (eigenvalues ~1e-2 … 8e3: the wrist is very light), which bounds the attainable relative
    accuracy of the laws at ~1e-10 … 1e-8: the tolerances below are set from that.
    """
    rng = np.random.default_rng(seed)
    count = 0
    while count < N_SAMPLES:
        q = random_configuration(model, rng, margin=0.1)
        dq = random_velocity(model, rng) if moving else np.zeros(7)
        direction = rng.normal(size=3)
        terms = model.compute(q, dq)
        split = split_task(terms, direction)
        if min(split.min_eigenvalue_R, damped_inverse_spd(split.A)[1]) < 10 * SINGULARITY_EPSILON:
            continue
        count += 1
        yield q, dq, direction, terms, split


def _task_acceleration(model: RobotModel, terms: DynamicsTerms, basis: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """ẍ in task axes [d̂, u, w, ω] when τ is added to exact gravity compensation (forward dynamics by ABA)."""
    ddq = model.forward_dynamics(terms.q, terms.dq, tau + terms.g)
    acc = terms.J @ ddq + terms.Jdot_qdot
    return np.concatenate([basis @ acc[:3], acc[3:]])


def test_projected_gives_no_acceleration_in_the_five_other_directions(model: RobotModel) -> None:
    for q, dq, direction, _terms, split in _samples(model, moving=False):
        tau = reaction_torque(model, q, dq, direction, 30.0, "projected")
        acc = split.JMinv @ tau  # J M⁻¹ τ, task axes
        # J_R M⁻¹ τ = 0 to 1e-9 m/s² (rad/s²) for a_des = 30 m/s²; rounding is ~1e-11 here.
        assert np.abs(acc[1:]).max() <= 1e-9
        assert acc[0] > 0  # it does push along the direction


def test_unprojected_does_accelerate_the_other_directions(model: RobotModel) -> None:
    coupled = 0
    for q, dq, direction, _terms, split in _samples(model, moving=False):
        tau = reaction_torque(model, q, dq, direction, 30.0, "unprojected")
        acc = split.JMinv @ tau
        assert acc[0] == pytest.approx(30.0, rel=1e-9)  # Ω_c makes the c-acceleration a_des exactly
        coupled += np.abs(acc[1:]).max() > 0.01 * abs(acc[0])
    assert coupled >= 0.9 * N_SAMPLES


def test_nullspace_projector_is_idempotent_and_dynamically_consistent(model: RobotModel) -> None:
    for *_rest, terms, split in _samples(model, moving=True):
        N = split.N_dyn
        scale = np.abs(N).max()
        assert_allclose(N @ N, N, rtol=0, atol=1e-9 * scale)
        # J_R M⁻¹ N_dyn = 0, relative to the size of J_R M⁻¹.
        assert np.abs(split.JMinv[1:] @ N).max() <= 1e-9 * np.abs(split.JMinv[1:]).max() * scale
        # Dynamic consistency: M⁻¹ N_dyn is symmetric (M⁻¹ N_dyn = N_dynᵀ M⁻¹).
        MN = terms.M_inv @ N
        assert_allclose(MN, MN.T, rtol=0, atol=1e-9 * np.abs(terms.M_inv).max() * scale)


@pytest.mark.parametrize("moving", [False, True])
def test_projected_exact_realises_the_task_acceleration(model: RobotModel, moving: bool) -> None:
    for q, dq, direction, _terms, _split in _samples(model, moving=moving, seed=2):
        tau = reaction_torque(model, q, dq, direction, 12.5, "projected_exact")
        acc = _task_acceleration(model, model.compute(q, dq), direction_basis(direction), tau)
        assert acc[0] == pytest.approx(12.5, abs=1e-8)
        assert_allclose(acc[1:], 0.0, rtol=0, atol=1e-8)


def test_projected_exact_at_rest_is_eq6_with_the_exact_gain(model: RobotModel) -> None:
    for q, dq, direction, _terms, split in _samples(model, moving=False, seed=3):
        tau = reaction_torque(model, q, dq, direction, 7.0, "projected_exact")
        J_c = split.J_c
        exact_gain = 1.0 / float(split.JMinv[0] @ split.N_dyn @ J_c)  # (J_c M⁻¹ N_dyn J_cᵀ)⁻¹
        assert exact_gain > split.Omega_c  # eq. (6) under-accelerates: J_c M⁻¹ N_dyn J_cᵀ < J_c M⁻¹ J_cᵀ
        assert_allclose(tau, split.N_dyn @ J_c * exact_gain * 7.0, rtol=1e-7, atol=1e-9 * np.abs(tau).max())


def test_projected_exact_tracks_requested_constrained_accelerations(model: RobotModel) -> None:
    rng = np.random.default_rng(9)
    for q, dq, direction, _terms, _split in _samples(model, moving=True, seed=4):
        a_R = rng.normal(size=5)
        tau = reaction_torque(model, q, dq, direction, -3.0, "projected_exact", constrained_accel=a_R)
        acc = _task_acceleration(model, model.compute(q, dq), direction_basis(direction), tau)
        assert_allclose(acc, np.concatenate([[-3.0], a_R]), rtol=0, atol=1e-8)


def test_laws_do_not_depend_on_the_choice_of_the_off_axis_basis(model: RobotModel) -> None:
    rng = np.random.default_rng(5)
    for q, dq, direction, *_ in _samples(model, moving=True, seed=6):
        basis = direction_basis(direction)
        angle = rng.uniform(0, 2 * np.pi)
        rotated = basis.copy()
        rotated[1] = np.cos(angle) * basis[1] + np.sin(angle) * basis[2]
        rotated[2] = np.cross(basis[0], rotated[1])
        for strategy in ("projected", "unprojected", "projected_exact"):
            a = reaction_torque(model, q, dq, direction, 10.0, strategy)
            b = reaction_torque(model, q, dq, direction, 10.0, strategy, basis=rotated)
            assert_allclose(a, b, rtol=1e-7, atol=1e-9 * np.abs(a).max())


def test_laws_are_linear_in_a_des_and_direction_length_does_not_matter(model: RobotModel) -> None:
    for q, dq, direction, *_ in _samples(model, moving=False, seed=7):
        for strategy in ("projected", "unprojected"):
            t1 = reaction_torque(model, q, dq, direction, 1.0, strategy)
            t2 = reaction_torque(model, q, dq, 5.0 * direction, 2.5, strategy)
            assert_allclose(t2, 2.5 * t1, rtol=1e-8, atol=1e-10 * np.abs(t1).max())


def test_direction_basis() -> None:
    rng = np.random.default_rng(8)
    for direction in [np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, -2.0, 0]), *rng.normal(size=(20, 3))]:
        basis = direction_basis(direction)
        assert_allclose(basis @ basis.T, np.eye(3), atol=1e-12)
        assert_allclose(basis[0], direction / np.linalg.norm(direction), atol=1e-12)
        assert np.linalg.det(basis) == pytest.approx(1.0)
    assert_allclose(direction_basis([1.0, 0, 0]), np.eye(3), atol=1e-15)  # flange x → y, z (as in the paper)
    assert_allclose(direction_basis([0, 0, 1.0]), [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-15)  # z → x, y


def test_damped_inverse_is_exact_when_well_conditioned_and_bounded_when_singular() -> None:
    rng = np.random.default_rng(10)
    B = rng.normal(size=(5, 5))
    A = B @ B.T + np.eye(5)
    inverse, lam_min = damped_inverse_spd(A)
    assert_allclose(inverse @ A, np.eye(5), atol=1e-10)
    assert lam_min == pytest.approx(np.linalg.eigvalsh(A)[0])
    singular = np.diag([2.0, 1.0, 1e-9, 0.0, 0.0])
    inverse, lam_min = damped_inverse_spd(singular, 1e-3)
    assert np.abs(inverse).max() <= 1.0 / 1e-3 + 1e-9
    assert np.isfinite(inverse).all()
    assert lam_min == pytest.approx(0.0)


@pytest.mark.parametrize(
    "q",
    [
        np.zeros(7),  # stretched arm: J loses three ranks
        np.array([0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0]),
        np.array([0.3, 0.8, 0.2, -1.2, 0.3, 0.0, 0.4]),  # wrist singularity (axes 5 and 7 aligned)
    ],
)
def test_singular_configurations_give_finite_bounded_torques(model: RobotModel, q: np.ndarray) -> None:
    for direction in ([0, 0, 1.0], [1.0, 0, 0], [0.3, -0.5, 0.8]):
        for strategy in ("projected", "unprojected", "projected_exact"):
            tau = reaction_torque(model, q, np.zeros(7), np.array(direction), 30.0, strategy)
            assert np.isfinite(tau).all()
            # Ω_c, Ω_R and Λ are bounded by 1/ε = 1000 kg: |τ| ≤ |J|²·a·(1 + |J|²/ε·…) stays far below 1e7.
            assert np.abs(tau).max() < 1e7


def test_simple_strategies(model: RobotModel) -> None:
    terms = model.compute(Q0_SIM, np.full(7, 0.1))
    r = np.array([1.0, -2.0, 0.5, 0.1, 0.0, 0.2, -0.1])
    assert_allclose(reaction_torque_from_terms(terms, None, 0.0, "reflex", residual=r, k_reflex=4.0), 4.0 * r)
    assert_allclose(reaction_torque_from_terms(terms, None, 0.0, "zero_gravity"), np.zeros(7))
    stop = reaction_torque_from_terms(terms, None, 0.0, "stop", q_hold=Q0_SIM)
    assert np.all(stop * terms.dq <= 1e-12) or np.dot(stop, terms.dq) < 0  # it brakes the motion


@pytest.mark.parametrize(
    ("direction", "a_des", "strategy", "message"),
    [
        (np.zeros(3), 10.0, "projected", "direction is zero"),
        (np.array([np.nan, 0, 1]), 10.0, "projected", "direction is not finite"),
        (np.array([0, 0, np.inf]), 10.0, "unprojected", "direction is not finite"),
        (np.array([1.0, 0]), 10.0, "projected", r"direction must have shape \(3,\)"),
        (np.array([1.0, 0, 0]), np.nan, "projected", "a_des must be finite"),
        (np.array([1.0, 0, 0]), np.inf, "projected_exact", "a_des must be finite"),
        (np.array([1.0, 0, 0]), 10.0, "bogus", "unknown strategy 'bogus'"),
        (np.array([1.0, 0, 0]), 10.0, "reflex", "needs the observer residual"),
    ],
)
def test_bad_input_is_a_clear_error(
    model: RobotModel, direction: np.ndarray, a_des: float, strategy: str, message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        reaction_torque(model, Q0_SIM, np.zeros(7), direction, a_des, strategy)


def test_bad_state_is_a_clear_error(model: RobotModel) -> None:
    with pytest.raises(ValueError, match="q has non-finite"):
        reaction_torque(model, np.full(7, np.nan), np.zeros(7), np.array([1.0, 0, 0]), 1.0)
    with pytest.raises(ValueError, match=r"dq must have shape"):
        reaction_torque(model, Q0_SIM, np.zeros(3), np.array([1.0, 0, 0]), 1.0)


def test_every_strategy_has_a_law(model: RobotModel) -> None:
    terms = model.compute(Q0_SIM, np.zeros(7))
    for strategy in STRATEGIES:
        tau = reaction_torque_from_terms(terms, np.array([0, 0, 1.0]), 5.0, strategy, residual=np.ones(7))
        assert tau.shape == (7,) and np.isfinite(tau).all()
