"""RobotModel: the URDF's numbers, the dynamics identities and bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers.model import JOINTS, Q0_EXP, Q0_SIM, random_configuration, random_velocity
from numpy.testing import assert_allclose

from dcreact_ros.core.model import FrameError, ModelError, RobotModel

# Fact sheet §4: M(q0_sim) of the regularised Gaz model, printed to 4 decimals.
M_REF_Q0_SIM = np.array(
    [
        [1.8902, -0.1218, 0.6386, -0.3370, 0.0041, 0.0161, 0.0004],
        [-0.1218, 2.0668, -0.3997, -0.5446, 0.0216, 0.0167, -0.0006],
        [0.6386, -0.3997, 0.3624, -0.0050, 0.0017, 0.0025, 0.0004],
        [-0.3370, -0.5446, -0.0050, 0.4451, -0.0116, -0.0160, 0.0002],
        [0.0041, 0.0216, 0.0017, -0.0116, 0.0095, -0.0005, 0.0001],
        [0.0161, 0.0167, 0.0025, -0.0160, -0.0005, 0.0060, -0.0000],
        [0.0004, -0.0006, 0.0004, 0.0002, 0.0001, -0.0000, 0.0001],
    ]
)
# Fact sheet §4, computed independently in DH frames: g(q0_sim), q0_exp and the horizontal arm.
G_REF_Q0_SIM = np.array([0.0, -37.192, 5.611, 11.077, -0.350, -0.214, 0.0085])
G_REF_Q0_EXP = np.array([0.0, -38.20, -2.21, 11.76, -0.37, -0.01, 0.0])
G_REF_HORIZONTAL = np.array([0.0, -47.28, -0.40, 13.37, -0.41, -0.28, -0.01])

DEG = math.pi / 180.0


def test_joint_and_frame_names(model: RobotModel) -> None:
    assert model.joint_names == JOINTS
    frames = model.frame_names()
    for name in [f"lwr_link_{i}" for i in range(8)] + ["lwr_flange"]:
        assert name in frames
    assert model.ee_frame == "lwr_flange"
    # The root link, whose axes "base axes" means (poses and Jacobians are in them).
    assert model.base_frame == "lwr_link_0"
    rotation, position = model.frame_pose(Q0_SIM, model.base_frame)
    assert_allclose(rotation, np.eye(3), atol=1e-12)
    assert_allclose(position, np.zeros(3), atol=1e-12)


def test_limits_equal_fact_sheet(model: RobotModel) -> None:
    pos = np.array([170, 120, 170, 120, 170, 120, 170]) * DEG
    vel = np.array([110, 110, 128, 128, 204, 184, 184]) * DEG
    effort = np.array([176, 176, 100, 100, 100, 38, 38], dtype=float)
    assert_allclose(model.position_upper, pos, rtol=0, atol=1e-12)
    assert_allclose(model.position_lower, -pos, rtol=0, atol=1e-12)
    assert_allclose(model.velocity_limit, vel, rtol=0, atol=1e-12)
    assert_allclose(model.effort_limit, effort, rtol=0, atol=1e-12)


def test_flange_height_at_zero(model: RobotModel) -> None:
    rotation, position = model.frame_pose(np.zeros(7))
    assert_allclose(position, [0.0, 0.0, 1.1785], rtol=0, atol=1e-12)
    assert_allclose(rotation, np.eye(3), rtol=0, atol=1e-12)
    # Pitch axes at the heights of fact sheet §2.1.
    for link, height in [("lwr_link_2", 0.3105), ("lwr_link_4", 0.7105), ("lwr_link_6", 1.1005)]:
        assert_allclose(model.frame_pose(np.zeros(7), link)[1][2], height, rtol=0, atol=1e-12)


def test_flange_poses_of_the_paper_configurations(model: RobotModel) -> None:
    # Fact sheet §2.5, printed to 4 decimals (positions) and 3 (tool axis).
    rotation, position = model.frame_pose(Q0_SIM)
    assert_allclose(position, [-0.7316, 0.0729, 0.4604], rtol=0, atol=6e-5)
    assert_allclose(rotation[:, 2], [-0.996, 0.085, 0.038], rtol=0, atol=1e-3)
    rotation, position = model.frame_pose(Q0_EXP)
    assert_allclose(position, [-0.6375, 0.2020, 0.3249], rtol=0, atol=6e-5)
    assert_allclose(rotation[:, 2], [-0.024, -0.010, -1.000], rtol=0, atol=1e-3)


def test_mass_matrix_matches_reference(model: RobotModel) -> None:
    M = model.mass_matrix(Q0_SIM)
    assert_allclose(M, M_REF_Q0_SIM, rtol=0, atol=2e-3)
    assert_allclose(M, M.T, rtol=0, atol=1e-14)
    assert np.linalg.eigvalsh(M).min() > 0


def test_gravity_matches_reference(model: RobotModel) -> None:
    # The sheet prints about 3 significant digits (-0.34948 appears as -0.350): 1e-3 absolute.
    assert_allclose(model.gravity(Q0_SIM), G_REF_Q0_SIM, rtol=0, atol=1e-3)
    assert_allclose(model.gravity(Q0_EXP), G_REF_Q0_EXP, rtol=0, atol=5e-3)
    horizontal = np.zeros(7)
    horizontal[1] = math.pi / 2
    assert_allclose(model.gravity(horizontal), G_REF_HORIZONTAL, rtol=0, atol=5e-3)


def test_minverse_is_inverse(model: RobotModel, rng: np.random.Generator) -> None:
    for _ in range(10):
        q = random_configuration(model, rng)
        assert_allclose(model.mass_matrix_inverse(q) @ model.mass_matrix(q), np.eye(7), rtol=0, atol=1e-8)


def test_mdot_equals_c_plus_ct(model: RobotModel, rng: np.random.Generator) -> None:
    h = 1e-6
    for _ in range(20):
        q = random_configuration(model, rng)
        dq = random_velocity(model, rng)
        m_dot = (model.mass_matrix(q + h * dq) - model.mass_matrix(q - h * dq)) / (2 * h)
        C = model.coriolis_matrix(q, dq)
        # Central differences: truncation ~h²·|M'''|, rounding ~eps·|M|/h ≈ 1e-9.
        assert_allclose(C + C.T, m_dot, rtol=0, atol=1e-7)


def test_dynamics_terms_are_consistent(model: RobotModel, rng: np.random.Generator) -> None:
    for _ in range(10):
        q = random_configuration(model, rng)
        dq = random_velocity(model, rng)
        ddq = rng.normal(size=7)
        M, C, g = model.mass_matrix(q), model.coriolis_matrix(q, dq), model.gravity(q)
        assert_allclose(model.inverse_dynamics(q, dq, ddq), M @ ddq + C @ dq + g, rtol=0, atol=1e-9)
        assert_allclose(model.nonlinear_effects(q, dq), C @ dq + g, rtol=0, atol=1e-9)
        assert_allclose(model.n_term(q, dq), g - C.T @ dq, rtol=0, atol=1e-12)
        tau = model.inverse_dynamics(q, dq, ddq)
        assert_allclose(model.forward_dynamics(q, dq, tau), ddq, rtol=0, atol=1e-7)


def _pose(model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return model.frame_pose(q)


def test_jacobian_matches_finite_differences(model: RobotModel, rng: np.random.Generator) -> None:
    h = 1e-6
    for _ in range(20):
        q = random_configuration(model, rng)
        J = model.jacobian(q)
        J_fd = np.zeros((6, 7))
        for i in range(7):
            e = np.zeros(7)
            e[i] = h
            R_plus, p_plus = _pose(model, q + e)
            R_minus, p_minus = _pose(model, q - e)
            J_fd[:3, i] = (p_plus - p_minus) / (2 * h)
            # Ṙ = [ω]× R, so R(q+) R(q−)ᵀ = exp([ω]× 2h) in base axes.
            J_fd[3:, i] = pin.log3(R_plus @ R_minus.T) / (2 * h)
        assert_allclose(J, J_fd, rtol=0, atol=1e-8)


def test_jdot_qdot_matches_finite_differences(model: RobotModel, rng: np.random.Generator) -> None:
    h = 1e-4
    for _ in range(20):
        q = random_configuration(model, rng, margin=0.1)
        dq = random_velocity(model, rng)
        jdqd = model.jdot_qdot(q, dq)
        # Along q(t) = q + t·q̇ (q̈ = 0): p̈ = (J̇q̇)_v and ω̇ = (J̇q̇)_ω.
        p = [model.frame_pose(q + s * h * dq)[1] for s in (-1, 0, 1)]
        lin_fd = (p[2] - 2 * p[1] + p[0]) / h**2
        omega = [model.jacobian(q + s * h * dq)[3:] @ dq for s in (-1, 1)]
        ang_fd = (omega[1] - omega[0]) / (2 * h)
        # Truncation ~h²·|p''''| ~ 1e-7; rounding ~eps/h² ~ 2e-8.
        assert_allclose(jdqd[:3], lin_fd, rtol=0, atol=2e-6)
        assert_allclose(jdqd[3:], ang_fd, rtol=0, atol=2e-6)


def test_compute_matches_single_terms(model: RobotModel, rng: np.random.Generator) -> None:
    for _ in range(5):
        q = random_configuration(model, rng)
        dq = random_velocity(model, rng)
        t = model.compute(q, dq, coriolis=True)
        assert_allclose(t.M, model.mass_matrix(q), rtol=0, atol=1e-13)
        assert_allclose(t.M_inv, model.mass_matrix_inverse(q), rtol=0, atol=1e-10)
        assert_allclose(t.g, model.gravity(q), rtol=0, atol=1e-13)
        assert_allclose(t.C, model.coriolis_matrix(q, dq), rtol=0, atol=1e-13)
        assert_allclose(t.c, model.coriolis_matrix(q, dq) @ dq, rtol=0, atol=1e-12)
        assert_allclose(t.J, model.jacobian(q), rtol=0, atol=1e-13)
        assert_allclose(t.Jdot_qdot, model.jdot_qdot(q, dq), rtol=0, atol=1e-12)
        rotation, position = model.frame_pose(q)
        assert_allclose(t.position, position, rtol=0, atol=1e-13)
        assert_allclose(t.rotation, rotation, rtol=0, atol=1e-13)


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not found"):
        RobotModel.from_urdf(tmp_path / "nope.urdf")


def test_unparsable_urdf_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(ModelError, match="cannot parse"):
        RobotModel.from_urdf(bad)


def test_unknown_ee_frame_is_a_clear_error(urdf: str) -> None:
    with pytest.raises(FrameError, match=r"no frame 'tool0'; frames are .*'lwr_flange'") as info:
        RobotModel.from_urdf(urdf, ee_frame="tool0")
    assert info.value.role == "ee_frame"


def test_another_ee_frame_is_the_end_effector(urdf: str, model: RobotModel) -> None:
    link5 = RobotModel.from_urdf(urdf, ee_frame="lwr_link_5")
    assert link5.ee_frame == "lwr_link_5"
    assert_allclose(link5.compute(Q0_SIM, np.zeros(7)).J, model.jacobian(Q0_SIM, "lwr_link_5"), atol=1e-14)
    assert_allclose(link5.frame_pose(Q0_SIM)[1], model.frame_pose(Q0_SIM, "lwr_link_5")[1], atol=1e-14)


def test_base_frame_is_the_root_link_or_a_frame_at_it(urdf: str) -> None:
    assert RobotModel.from_urdf(urdf).base_frame == "lwr_link_0"
    assert RobotModel.from_urdf(urdf, base_frame="").base_frame == "lwr_link_0"
    assert RobotModel.from_urdf(urdf, base_frame="universe").base_frame == "universe"
    with pytest.raises(FrameError, match=r"no frame 'world'; frames are .*'lwr_link_0'") as info:
        RobotModel.from_urdf(urdf, base_frame="world")
    assert info.value.role == "base_frame"
    # A frame that moves with a joint cannot name the axes poses are computed in.
    with pytest.raises(FrameError, match=r"'lwr_link_3' is not the URDF's root.*'lwr_link_0'"):
        RobotModel.from_urdf(urdf, base_frame="lwr_link_3")


def test_from_urdf_text_is_the_same_model(urdf: str, model: RobotModel) -> None:
    from_text = RobotModel.from_urdf_text(Path(urdf).read_text(), source="/robot_description")
    assert from_text.joint_names == model.joint_names
    assert from_text.urdf_path == "/robot_description"
    assert_allclose(from_text.mass_matrix(Q0_SIM), model.mass_matrix(Q0_SIM), rtol=0, atol=1e-14)
    with pytest.raises(ModelError, match="empty URDF text from /robot_description"):
        RobotModel.from_urdf_text("  ", source="/robot_description")
    with pytest.raises(ModelError, match="cannot parse the URDF"):
        RobotModel.from_urdf_text("<robot name='x'><link name='a'>")


@pytest.mark.parametrize(
    ("q", "message"),
    [
        (np.zeros(6), r"q must have shape \(7,\)"),
        (np.zeros((7, 1)), r"q must have shape \(7,\)"),
        (np.array([0, 0, np.nan, 0, 0, 0, 0.0]), "q has non-finite"),
        (np.array([0, 0, 0, np.inf, 0, 0, 0.0]), "q has non-finite"),
        (["a"] * 7, "q is not a numeric vector"),
    ],
)
def test_bad_q_is_a_clear_error(model: RobotModel, q: object, message: str) -> None:
    for call in (model.mass_matrix, model.gravity, model.jacobian, model.frame_pose):
        with pytest.raises(ValueError, match=message):
            call(q)  # type: ignore[arg-type]
    with pytest.raises(ModelError, match=message):
        model.compute(q, np.zeros(7))  # type: ignore[arg-type]


def test_bad_dq_is_named(model: RobotModel) -> None:
    with pytest.raises(ModelError, match="dq has non-finite"):
        model.coriolis_matrix(np.zeros(7), np.full(7, np.nan))


def test_unknown_frame_in_query(model: RobotModel) -> None:
    with pytest.raises(ModelError, match="unknown frame 'nowhere'"):
        model.frame_pose(np.zeros(7), "nowhere")
