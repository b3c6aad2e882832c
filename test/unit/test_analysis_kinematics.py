"""The analysis' flange kinematics: the q̈ estimate and its documented effect, J q̈ + J̇q̇ through the model."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers.model import Q0_SIM, rollout

from dcreact_ros.analysis.kinematics import flange_kinematics, joint_acceleration, rotation_angle
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.reaction import reaction_torque

DT = 1e-3


def sinusoids(n: int = 2000, seed: int = 3) -> dict[str, np.ndarray]:
    """q(t) = q0 + A sin(ω t + φ) per joint, 0.5–2 Hz, with exact q̇ and q̈."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    A = rng.uniform(0.1, 0.25, 7)
    omega = 2 * np.pi * rng.uniform(0.5, 2.0, 7)
    phi = rng.uniform(0, 2 * np.pi, 7)
    arg = omega * t[:, None] + phi
    return {
        "t": t,
        "A": A,
        "omega": omega,
        "phi": phi,
        "q": Q0_SIM + A * np.sin(arg),
        "dq": A * omega * np.cos(arg),
        "ddq": -A * omega**2 * np.sin(arg),
    }


def exact_flange_acceleration(model: RobotModel, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """J q̈ + J̇q̇ from the model's Jacobian and J̇q̇ calls, sample by sample (6 rows [a; ω̇])."""
    return np.array([model.jacobian(qk) @ ak + model.jdot_qdot(qk, vk) for qk, vk, ak in zip(q, dq, ddq, strict=True)])


def test_step_in_acceleration_is_smeared_over_the_documented_ramp() -> None:
    # q̈ jumps from 0 to c at t_s: q̇ is a ramp from t_s on.
    n, s = 60, 30
    t = np.arange(n) * DT
    c = np.linspace(-3.0, 4.0, 7)
    dq = np.maximum(t - t[s], 0.0)[:, None] * c
    for window in (1, 3, 5, 9):
        m = window // 2
        est = joint_acceleration(t, dq, window)
        for j in range(-m - 3, m + 4):
            expected = np.clip((j + m + 1) / window, 0.0, 1.0) * c
            np.testing.assert_allclose(est[s + j], expected, rtol=0, atol=1e-9, err_msg=f"window {window}, k = s{j:+d}")
    # The default window: 20, 40, 60, 80, 100 % from t_s − 2 ms to t_s + 2 ms, 60 % at the switch.
    est = joint_acceleration(t, dq)
    np.testing.assert_allclose(est[s - 2 : s + 3, 6] / c[6], [0.2, 0.4, 0.6, 0.8, 1.0], atol=1e-9)


def test_pulse_keeps_its_peak_when_longer_than_the_window() -> None:
    t = np.arange(80) * DT
    for width, peak in ((7, 1.0), (5, 1.0), (3, 3 / 5), (1, 1 / 5)):
        ddq = np.zeros((80, 1))
        ddq[40 : 40 + width] = 30.0
        dq = np.vstack([[0.0], np.cumsum(ddq[:-1], axis=0) * DT])  # ZOH: q̇_k+1 = q̇_k + Δt q̈_k
        est = joint_acceleration(t, dq)
        assert est.max() == pytest.approx(30.0 * peak, abs=1e-9), width


def test_sinusoid_gives_the_documented_phase_and_gain() -> None:
    """The estimate of A ω cos(ωt+φ) is −A ω² S sin(ω(t + Δt/2) + φ), S = sinc of the window: exactly."""
    traj = sinusoids()
    t, A, omega, phi = traj["t"], traj["A"], traj["omega"], traj["phi"]
    for window in (1, 5, 11):
        m = window // 2
        est = joint_acceleration(t, traj["dq"], window)
        half = omega * window * DT / 2
        gain = np.sin(half) / half
        predicted = -A * omega**2 * gain * np.sin(omega * (t[:, None] + DT / 2) + phi)
        inner = slice(m, t.size - m - 1)  # where the window is not cut by the ends
        np.testing.assert_allclose(est[inner], predicted[inner], rtol=0, atol=1e-9)
    # The frequency response quoted in the docstring, for the default window of 5 at 1 kHz.
    x = np.pi * np.array([50.0, 200.0, 500.0]) * 5 * DT
    np.testing.assert_allclose(np.abs(np.sin(x) / (5 * np.sin(x / 5))), [0.904, 0.0, 0.2], atol=1e-3)


def test_white_velocity_noise_drops_by_the_window_length(rng: np.random.Generator) -> None:
    sigma = 1e-3
    n = 200_000
    t = np.arange(n) * DT
    dq = rng.normal(0.0, sigma, (n, 1))
    for window in (1, 5):
        std = joint_acceleration(t, dq, window)[10:-10].std()
        assert std == pytest.approx(np.sqrt(2) * sigma / (window * DT), rel=0.02)


def test_estimate_handles_gaps_ends_and_bad_windows() -> None:
    # A missing sample widens the window in time; a constant acceleration stays exact anywhere.
    t = np.delete(np.arange(40) * DT, [17, 18])
    dq = 2.5 * t[:, None]
    np.testing.assert_allclose(joint_acceleration(t, dq), 2.5, atol=1e-9)
    assert np.array_equal(joint_acceleration(t[:1], dq[:1]), np.zeros((1, 1)))
    for bad in (0, 2, -1):
        with pytest.raises(ValueError, match="odd"):
            joint_acceleration(t, dq, bad)


def test_flange_kinematics_equals_the_model_exactly_with_exact_joint_accelerations(model: RobotModel) -> None:
    traj = sinusoids(300)
    kin = flange_kinematics(model, traj["t"], traj["q"], traj["dq"], ddq=traj["ddq"])
    exact = exact_flange_acceleration(model, traj["q"], traj["dq"], traj["ddq"])
    np.testing.assert_allclose(kin.acceleration, exact[:, :3], rtol=0, atol=1e-10)
    np.testing.assert_allclose(kin.angular_acceleration, exact[:, 3:], rtol=0, atol=1e-10)
    for k in (0, 150, 299):
        rotation, position = model.frame_pose(traj["q"][k])
        np.testing.assert_allclose(kin.position[k], position, atol=1e-12)
        np.testing.assert_allclose(kin.rotation[k], rotation, atol=1e-12)
        np.testing.assert_allclose(
            np.r_[kin.velocity[k], kin.angular_velocity[k]],
            model.frame_velocity(traj["q"][k], traj["dq"][k]),
            atol=1e-12,
        )


def test_classical_acceleration_is_the_second_derivative_of_the_flange_position(model: RobotModel) -> None:
    """Independent of Pinocchio's acceleration: central second differences of the forward kinematics."""
    traj = sinusoids(1)
    A, omega, phi = traj["A"], traj["omega"], traj["phi"]
    h = 1e-4

    def q_at(t: float) -> np.ndarray:
        return Q0_SIM + A * np.sin(omega * t + phi)

    for t in (0.1, 0.37, 0.8):
        p = [model.frame_pose(q_at(t + d))[1] for d in (-h, 0.0, h)]
        second = (p[0] - 2 * p[1] + p[2]) / h**2
        q, dq, ddq = q_at(t), A * omega * np.cos(omega * t + phi), -A * omega**2 * np.sin(omega * t + phi)
        kin = flange_kinematics(model, np.array([t]), q[None], dq[None], ddq=ddq[None])
        np.testing.assert_allclose(kin.acceleration[0], second, atol=2e-5)


def test_estimated_flange_acceleration_is_within_the_filter_bound(model: RobotModel) -> None:
    """Estimated vs exact J q̈ + J̇q̇ on the analytic trajectory, within the bound the filter allows.

    Per joint the estimate is q̈ at t + Δt/2 times the window's sinc gain (test above), so
    |q̈_est − q̈| ≤ A ω³ Δt/2 (the half-period shift) + A ω² (ω w Δt)²/24 (the gain), and the
    flange error is at most Σ_j ‖J_v,j‖ times that; J̇q̇ uses the measured q̇ and is exact.
    """
    traj = sinusoids()
    A, omega, window = traj["A"], traj["omega"], 5
    kin = flange_kinematics(model, traj["t"], traj["q"], traj["dq"], window=window)
    exact = exact_flange_acceleration(model, traj["q"], traj["dq"], traj["ddq"])
    joint_bound = A * omega**3 * DT / 2 + A * omega**2 * (omega * window * DT) ** 2 / 24
    inner = range(2, traj["t"].size - 3)
    worst = 0.0
    for k in inner:
        J = model.jacobian(traj["q"][k])
        bound_lin = np.linalg.norm(J[:3], axis=0) @ joint_bound
        bound_ang = np.linalg.norm(J[3:], axis=0) @ joint_bound
        err_lin = np.linalg.norm(kin.acceleration[k] - exact[k, :3])
        err_ang = np.linalg.norm(kin.angular_acceleration[k] - exact[k, 3:])
        assert err_lin <= bound_lin + 1e-9, (k, err_lin, bound_lin)
        assert err_ang <= bound_ang + 1e-9, (k, err_ang, bound_ang)
        worst = max(worst, err_lin / np.linalg.norm(exact[k, :3]))
    assert worst < 0.05  # the bound is meaningful: a few per cent of the signal at 2 Hz


def test_reaction_from_rest_peaks_at_a_des_and_matches_the_dynamics(model: RobotModel) -> None:
    """A projected_exact reaction (a_des = 30 m/s² from t = 0.1 s) integrated on the model."""
    switch, a_des = 0.1, 30.0
    direction = model.frame_pose(Q0_SIM)[0][:, 0]  # x of the flange at rest

    def command(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray | None:
        return reaction_torque(model, q, dq, direction, a_des, "projected_exact") if t >= switch - 1e-12 else None

    out = rollout(model, Q0_SIM, command, duration=0.16)
    t, q, dq = out["t"], out["q"], out["dq"]
    kin = flange_kinematics(model, t, q, dq)
    along = kin.acceleration @ direction
    s = int(np.searchsorted(t, switch - 1e-9))
    # The ramp of the documented step response (the law is exact, so the step is clean).
    np.testing.assert_allclose(along[s - 2 : s + 3], a_des * np.array([0.2, 0.4, 0.6, 0.8, 1.0]), rtol=2e-3)
    # While the arm is still slow (ZOH of a law evaluated at the samples drifts later on), 30 m/s² along d.
    np.testing.assert_allclose(along[s + 2 : s + 20], a_des, rtol=2e-3)
    # Away from the ramp, the estimate equals the model's J q̈ + J̇q̇ with q̈ from the applied torque (ABA),
    # up to how much that changes within the window: the estimate averages the mean accelerations of the
    # steps k−2 … k+2, each between the step's value at its start and at its end (torque held, ZOH).
    pin_model, data = model.pinocchio_model, model.pinocchio_model.createData()

    def accel(qk: np.ndarray, vk: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return model.jacobian(qk)[:3] @ pin.aba(pin_model, data, qk, vk, tau) + model.jdot_qdot(qk, vk)[:3]

    tau = out["tau_applied"]
    start = np.array([accel(q[k], dq[k], tau[k]) for k in range(t.size)])
    end = np.array([accel(q[k + 1], dq[k + 1], tau[k]) for k in range(t.size - 1)])
    checked = list(range(3, s - 3)) + list(range(s + 3, t.size - 4))
    for k in checked:
        steps = range(k - 2, k + 3)
        bound = max(max(np.linalg.norm(start[i] - start[k]), np.linalg.norm(end[i] - start[k])) for i in steps)
        error = np.linalg.norm(kin.acceleration[k] - start[k])
        assert error <= 1.05 * bound + 1e-9, (k, error, bound)
    assert np.abs(kin.acceleration[checked] - start[checked]).max() < 0.1  # < 0.4 % of a_des


def test_rotation_angle_is_accurate_for_small_and_large_angles(rng: np.random.Generator) -> None:
    R_ref = pin.exp3(rng.normal(size=3))
    angles = np.array([0.0, 1e-9, 1e-6, 0.01, 1.0, 3.0, np.pi - 1e-6])
    axes = rng.normal(size=(angles.size, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    R = np.array([R_ref @ pin.exp3(a * w) for a, w in zip(angles, axes, strict=True)])
    np.testing.assert_allclose(rotation_angle(R_ref, R), angles, rtol=1e-7, atol=1e-15)
