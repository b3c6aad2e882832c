"""The ROS-free simulator world (sim_bridge.world, .faults, .scenario): physics, ground truth, imperfections, faults.

Most checks compare PyBullet against Pinocchio on the same URDF. Both solve the same
rigid-body equations, so where the simulator adds nothing of its own the agreement is
at round-off (~1e-9 relative); the tolerances below leave a margin of 100-1000x over
what was observed and stay far below the effects under test.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from helpers.model import Q0_SIM
from numpy.testing import assert_allclose, assert_array_equal

from dcreact_ros.core.friction import JUBIEN_COULOMB_NM, JUBIEN_VISCOUS_NMS
from dcreact_ros.core.model import ModelError, RobotModel
from sim_bridge.faults import FaultConfig, FaultInjector, Sample
from sim_bridge.scenario import (
    ObstacleSpec,
    PushSpec,
    ScenarioError,
    load_scenario,
    parse_obstacles,
    parse_push_schedule,
)
from sim_bridge.world import LwrWorld, SimConfig, SimConfigError, write_perturbed_urdf

DT = 1e-3
# A fixed box just in front of the flange at q0_sim: the tool z axis points along about -x there,
# and the flange's collision disc ends 2 cm short of the box face.
FRONT_BOX = "[{type: box, size: [0.1, 0.3, 0.3], position: [-0.81, 0.073, 0.46]}]"
# Joint damping used by the test controllers, low on the light wrist joints.
DAMPING = np.array([2.0, 2.0, 2.0, 2.0, 0.2, 0.1, 0.02])


@pytest.fixture
def world() -> Iterator[LwrWorld]:
    w = LwrWorld()
    yield w
    w.close()


def _make(**kwargs: object) -> LwrWorld:
    return LwrWorld(SimConfig(**kwargs))


def _press(world: LwrWorld, force: float, steps: int) -> list:
    """Push the flange along its z axis with ``force`` N (Jᵀ F, damped); returns (state_before, tau, state_after)."""
    z = world.model.frame_pose(world.q0)[0][:, 2]
    out = []
    for _ in range(steps):
        before = world.state
        J = world.model.jacobian(before.q_true)
        tau = J.T @ np.r_[force * z, 0.0, 0.0, 0.0] - DAMPING * before.dq_true
        out.append((before, tau, world.step(tau)))
    return out


def _dynamics_residual(model: RobotModel, before, tau: np.ndarray, after) -> np.ndarray:
    """M(q_k)(q̇_{k+1} − q̇_k)/dt + C q̇_k + g − τ_measured − τ_ext of one step (should be ~0)."""
    q, dq = before.q_true, before.dq_true
    ddq = (after.dq_true - dq) / DT
    return model.inverse_dynamics(q, dq, ddq) - after.tau_measured - after.tau_ext_true


# ---------------------------------------------------------------------------------------------- structure
def test_default_motors_and_damping_are_off(world: LwrWorld) -> None:
    # With gravity compensated and no command, M q̈ + C q̇ = 0 conserves the kinetic energy; PyBullet's
    # default link damping (0.04) would remove ~9 % of it in this second, its default motors all of it.
    dq0 = 0.5 * np.array([0.3, -0.2, 0.4, 0.3, -0.5, 0.4, 0.6])
    world.reset(Q0_SIM, dq0)

    def energy(s) -> float:
        return 0.5 * s.dq_true @ world.model.mass_matrix(s.q_true) @ s.dq_true

    e0 = energy(world.state)
    for _ in range(1000):
        state = world.step()
    # Observed 0.02 % drift (semi-implicit Euler); 0.5 % allowed.
    assert energy(state) == pytest.approx(e0, rel=5e-3)


# ---------------------------------------------------------------------------------------------- gravity
def test_zero_command_holds_q0_with_gravity_compensation(world: LwrWorld) -> None:
    g0 = world.model.gravity(Q0_SIM)
    assert_allclose(world.state.tau_measured, g0, atol=1e-9)
    for _ in range(1000):
        state = world.step(np.zeros(7))
    assert state.t == pytest.approx(1.0)
    assert state.step == 1000
    assert np.abs(state.q - Q0_SIM).max() < 1e-3
    # The sensors report the gravity compensation the drives apply (g(q0) ≈ 37 Nm on joint 2).
    assert_allclose(state.tau_measured, g0, atol=1e-6)
    assert_allclose(state.tau_ext_true, 0.0, atol=0.0)


def test_without_gravity_compensation_the_arm_falls(model: RobotModel) -> None:
    with _make(gravity_compensation=False) as world:
        first = world.step()
        # First step: q̈ = −M⁻¹ g, the free fall of the rigid-body model.
        ddq = (first.dq_true - 0.0) / DT
        expected = model.forward_dynamics(Q0_SIM, np.zeros(7), np.zeros(7))
        assert_allclose(ddq, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
        for _ in range(299):
            state = world.step()
        assert np.abs(state.q - Q0_SIM).max() > 0.05
        assert_allclose(state.tau_measured, 0.0, atol=0.0)


# ---------------------------------------------------------------------------------------------- pushes
@pytest.mark.parametrize(
    ("link", "force", "torque"),
    [
        ("lwr_flange", (0.0, 0.0, -20.0), (0.0, 0.0, 0.0)),
        ("lwr_link_4", (12.0, -5.0, 3.0), (0.0, 0.0, 0.0)),
        ("lwr_link_6", (3.0, 2.0, -4.0), (0.5, -0.3, 0.8)),  # checks PyBullet's external-torque frame
    ],
)
def test_push_gives_jt_f_and_the_matching_acceleration(
    world: LwrWorld, model: RobotModel, link: str, force: tuple, torque: tuple
) -> None:
    tau_cmd = np.array([1.0, -2.0, 0.5, 1.5, 0.1, -0.05, 0.01])
    world.set_wrench(link, force, torque)
    state = world.step(tau_cmd)
    wrench = np.r_[force, torque]
    J = model.jacobian(Q0_SIM, link)
    expected = J.T @ wrench
    assert_allclose(state.tau_ext_true, expected, rtol=1e-2, atol=1e-2 * np.abs(expected).max())
    # Physical check that PyBullet really applied that wrench: q̈ = M⁻¹ (τ_cmd + Jᵀ F) (gravity compensated).
    ddq = state.dq_true / DT
    predicted = np.linalg.solve(model.mass_matrix(Q0_SIM), tau_cmd + expected)
    assert_allclose(ddq, predicted, rtol=1e-2, atol=1e-2 * np.abs(predicted).max())
    origin = model.frame_pose(Q0_SIM, link)[1]
    assert_allclose(state.push_force, force, atol=1e-12)
    assert_allclose(state.push_torque, np.cross(origin, force) + np.array(torque), atol=1e-12)
    # Held until a zero wrench arrives.
    assert np.abs(world.step(tau_cmd).tau_ext_true).max() > 0.0
    world.set_wrench(link, (0.0, 0.0, 0.0))
    assert_allclose(world.step(tau_cmd).tau_ext_true, 0.0, atol=0.0)


def test_bad_pushes_are_refused(world: LwrWorld) -> None:
    with pytest.raises(ScenarioError, match="cannot push"):
        world.set_wrench("lwr_link_0", (1.0, 0.0, 0.0))
    with pytest.raises(ScenarioError, match="cannot push"):
        world.set_wrench("no_such_link", (1.0, 0.0, 0.0))
    with pytest.raises(ScenarioError, match="finite"):
        world.set_wrench("lwr_link_7", (math.nan, 0.0, 0.0))
    with pytest.raises(ScenarioError, match="force"):
        world.set_wrench("lwr_link_7", (1e5, 0.0, 0.0))
    assert world.held_wrenches == {}


def test_scheduled_push_acts_only_in_its_window(model: RobotModel) -> None:
    pushes = parse_push_schedule("[{start_s: 0.010, end_s: 0.020, link: lwr_link_7, force: [0, 5, 0]}]")
    with _make(push_schedule=pushes) as world:
        states = [world.step() for _ in range(30)]
    # Step k acts over [k dt, (k + 1) dt]; the push is on for 0.010 <= t_k < 0.020, i.e. steps 10..19.
    active = [np.abs(s.tau_ext_true).max() > 0 for s in states]
    assert active == [10 <= k < 20 for k in range(30)]
    assert np.abs(states[25].dq_true).max() > 0.0  # and it really moved the arm


# ---------------------------------------------------------------------------------------------- contacts
def test_pressing_into_a_fixed_box(model: RobotModel) -> None:
    with _make(obstacles=parse_obstacles(FRONT_BOX)) as world:
        record = _press(world, 20.0, 800)
        touching = [(b, tau, a) for b, tau, a in record if a.contact_count > 0]
        assert len(touching) > 300
        # τ_ext is consistent with the arm's actual motion in every contact step:
        #   M(q_k) (q̇_{k+1} − q̇_k)/dt + C q̇_k + g = τ_applied + τ_ext.
        # Observed residual ~1e-8 Nm (round-off); 1e-5 Nm allowed, against contact torques of ~1-5 Nm.
        worst = max(np.abs(_dynamics_residual(model, b, tau, a)).max() for b, tau, a in touching)
        assert worst < 1e-5
        assert max(np.abs(a.tau_ext_true).max() for _, _, a in touching) > 1.0
        # At rest against the box the contact force balances the commanded 20 N: the box pushes back
        # along −z_tool (sign convention: force *on the robot*).
        last = record[-1][2]
        z = model.frame_pose(last.q_true)[0][:, 2]
        assert np.abs(last.dq_true).max() < 1e-2
        assert last.contact_force @ z == pytest.approx(-20.0, rel=0.05)
        assert_allclose(last.external_force, last.contact_force)
        # The moment is about the world origin: its line of action passes through the flange's contact disc
        # (radius 4 cm). p⊥ = F × τ / |F|² is the point of that line closest to the origin.
        f, m = last.contact_force, last.contact_torque
        closest = np.cross(f, m) / (f @ f)
        flange = model.frame_pose(last.q_true)[1]
        flange_closest = flange - f * (f @ flange) / (f @ f)
        assert np.linalg.norm(closest - flange_closest) < 0.05


def test_light_box_is_pushed_along_the_table() -> None:
    scene = (
        "[{type: table, size: [0.4, 0.6], height: 0.40, position: [-1.0, 0.07]},"
        " {type: box, name: paper_box, size: [0.1, 0.1, 0.1], position: [-0.83, 0.073, 0.4505], mass: 0.3}]"
    )
    with _make(obstacles=parse_obstacles(scene)) as world:
        box = world.obstacle_ids[1]
        start = np.array(p.getBasePositionAndOrientation(box, physicsClientId=world.client)[0])
        record = _press(world, 10.0, 1000)
        end = np.array(p.getBasePositionAndOrientation(box, physicsClientId=world.client)[0])
        assert end[0] - start[0] < -0.02  # moved away from the robot along −x
        assert max(s.contact_count for _, _, s in record) > 0
        # Reset puts it back where it started.
        world.reset()
        back = np.array(p.getBasePositionAndOrientation(box, physicsClientId=world.client)[0])
        assert_allclose(back, start, atol=1e-12)


def test_same_scenario_twice_gives_identical_trajectories() -> None:
    def run() -> np.ndarray:
        pushes = parse_push_schedule("[{start_s: 0.1, end_s: 0.2, link: lwr_link_5, force: [0, 8, 0]}]")
        cfg = SimConfig(
            obstacles=parse_obstacles(FRONT_BOX), push_schedule=pushes, friction_scale=0.05, noise_q_std=1e-4, seed=3
        )
        with LwrWorld(cfg) as world:
            rows = [np.r_[s.q, s.dq, s.tau_measured, s.tau_ext_true] for _, _, s in _press(world, 15.0, 600)]
        return np.array(rows)

    first, second = run(), run()
    assert_array_equal(first, second)
    assert np.abs(first[:, 21:]).max() > 1.0  # the run did touch the box


# ---------------------------------------------------------------------------------------------- limits
def test_joint_limits_hold(model: RobotModel) -> None:
    with _make() as world:
        push = np.array([0.0, 40.0, 0.0, 30.0, 0.0, -10.0, 0.0])  # drives joints 2, 4 up and 6 down
        free = push == 0.0
        peak = np.full(7, -np.inf)
        speed = 0.0
        s = world.state
        for _ in range(1500):
            # The other joints are held by a PD law so that only the three driven ones travel.
            hold = -np.array([200.0, 0, 50.0, 0, 5.0, 0, 0.5]) * (s.q_true - Q0_SIM) - 2.0 * DAMPING * s.dq_true
            s = world.step(np.where(free, hold, push))
            beyond = np.maximum(s.q_true - model.position_upper, model.position_lower - s.q_true)
            peak = np.maximum(peak, beyond)
            speed = max(speed, np.abs(s.dq_true).max())
        # PyBullet's limit constraint acts once a joint is past its limit: the overshoot is at most one
        # step of motion, |q̇| dt; then the joint is pushed back and held.
        assert (peak <= speed * DT + 1e-9).all()
        for j, side in ((1, model.position_upper), (3, model.position_upper)):
            assert s.q_true[j] == pytest.approx(side[j], abs=1e-4)
        assert s.q_true[5] == pytest.approx(model.position_lower[5], abs=1e-4)
        assert np.abs(s.dq_true[~free]).max() < 1e-3  # resting on their limits


def test_effort_saturation_is_clipped_and_counted(world: LwrWorld, model: RobotModel) -> None:
    cmd = np.array([1000.0, 0.0, -500.0, 0.0, 0.0, 50.0, 0.0])
    state = world.step(cmd)
    limit = model.effort_limit
    assert_array_equal(state.saturated, [True, False, True, False, False, True, False])
    assert state.tau_applied[0] == limit[0]
    assert state.tau_applied[2] == -limit[2]
    assert state.tau_applied[5] == limit[5]
    assert (np.abs(state.tau_measured) <= limit + 1e-12).all()
    assert world.saturation_steps == 1
    assert_array_equal(world.saturation_counts, [1, 0, 1, 0, 0, 1, 0])
    # What was applied, not what was asked, is what moves the arm.
    g = model.gravity(Q0_SIM)
    predicted = np.linalg.solve(model.mass_matrix(Q0_SIM), state.tau_applied - g)
    assert_allclose(state.dq_true / DT, predicted, rtol=1e-6, atol=1e-6 * np.abs(predicted).max())
    world.step(np.zeros(7))
    assert world.saturation_steps == 1


def test_non_finite_or_malformed_commands_raise_and_change_nothing(world: LwrWorld) -> None:
    before = world.state
    for bad in ([math.nan] * 7, [0.0] * 6, [math.inf, 0, 0, 0, 0, 0, 0]):
        with pytest.raises(ModelError):
            world.step(bad)
    assert world.step_count == 0
    assert world.state is before


# ---------------------------------------------------------------------------------------------- imperfections
def test_coulomb_friction_sticks_and_is_seen_by_the_torque_sensors(model: RobotModel) -> None:
    cmd = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # below joint 1's 0.05 × 11.9 = 0.595 Nm
    with _make(friction_scale=0.05) as world:
        assert_allclose(world.coulomb_friction, 0.05 * np.array(JUBIEN_COULOMB_NM))
        assert_allclose(world.viscous_friction, 0.05 * np.array(JUBIEN_VISCOUS_NMS))
        for _ in range(200):
            stuck = world.step(cmd)
        # The velocity-motor friction is solved iteratively: a residual creep of a few µrad remains
        # (observed 4e-6 rad), against 3e-3 rad of free motion below.
        assert abs(stuck.q_true[0] - Q0_SIM[0]) < 2e-5
        # The friction takes the command: the link-side torque on joint 1 is zero.
        assert stuck.tau_friction[0] == pytest.approx(-0.3, abs=1e-6)
        assert stuck.tau_measured[0] == pytest.approx(0.0, abs=1e-6)
    with _make() as world:
        for _ in range(200):
            free = world.step(cmd)
        assert free.q_true[0] - Q0_SIM[0] > 1e-3


def test_friction_slows_the_motion_and_keeps_the_dynamics_consistent(model: RobotModel) -> None:
    cmd = np.array([3.0, -4.0, 1.0, 2.0, 0.5, 0.2, 0.05])

    def run(scale: float) -> tuple[np.ndarray, float]:
        with _make(friction_scale=scale) as world:
            worst = 0.0
            for _ in range(300):
                before = world.state
                after = world.step(cmd)
                worst = max(worst, np.abs(_dynamics_residual(model, before, cmd, after)).max())
            return after.q_true, worst

    q_free, _ = run(0.0)
    q_fric, worst = run(0.05)
    q_fric2, _ = run(0.05)
    assert_array_equal(q_fric, q_fric2)  # reproducible
    travel_free = np.abs(q_free - Q0_SIM)
    travel_fric = np.abs(q_fric - Q0_SIM)
    assert (travel_fric[:4] < 0.98 * travel_free[:4]).all()
    # τ_measured includes the friction, so M q̈ + C q̇ + g = τ_measured holds (observed ~1e-9 Nm).
    assert worst < 1e-5


def test_friction_only_dissipates_even_on_the_light_wrist() -> None:
    # dt · Fv / M on the wrist is ~0.8 at friction_scale 0.05: explicit viscous or stiff Coulomb terms
    # would ring or blow up there and pump energy in. With gravity compensated and no command, the
    # kinetic energy may only go down, step after step.
    with _make(friction_scale=0.05) as world:
        world.reset(Q0_SIM, np.array([1.0, -1.0, 1.5, 1.0, 2.0, 2.0, 3.0]))

        def energy(s) -> float:
            return 0.5 * s.dq_true @ world.model.mass_matrix(s.q_true) @ s.dq_true

        e = [energy(world.state)]
        for _ in range(300):
            e.append(energy(world.step()))
    assert all(np.isfinite(e))
    assert all(b <= a + 1e-12 * e[0] for a, b in itertools.pairwise(e))
    assert e[-1] < 0.8 * e[0]


def test_friction_error_is_seeded_per_joint_and_bounded() -> None:
    nominal = 0.05 * np.array(JUBIEN_COULOMB_NM)

    def coulomb(error: float, seed: int) -> np.ndarray:
        with _make(friction_scale=0.05, friction_error=error, seed=seed) as world:
            return world.coulomb_friction, world.viscous_friction / (0.05 * np.array(JUBIEN_VISCOUS_NMS))

    exact, _ = coulomb(0.0, 7)
    assert_allclose(exact, nominal)
    off, viscous_factor = coulomb(0.2, 7)
    factor = off / nominal
    assert np.all(np.abs(factor - 1.0) <= 0.2) and np.abs(factor - 1.0).max() > 0.05
    assert_allclose(viscous_factor, factor)  # one factor per joint, for both terms
    assert_array_equal(coulomb(0.2, 7)[0], off)  # reproducible
    assert not np.allclose(coulomb(0.2, 8)[0], off)  # another seed, another arm
    with pytest.raises(SimConfigError, match="friction_error"):
        _make(friction_error=0.6)


def test_model_error_perturbs_the_robot_reproducibly(model: RobotModel, urdf: str, tmp_path: Path) -> None:
    def masses(world: LwrWorld) -> np.ndarray:
        return np.array([p.getDynamicsInfo(world.robot, j, physicsClientId=world.client)[0] for j in range(7)])

    nominal = np.array([model.pinocchio_model.inertias[i].mass for i in range(1, 8)])
    with (
        _make(model_error=0.05, seed=1) as a,
        _make(model_error=0.05, seed=1) as b,
        _make(model_error=0.05, seed=2) as c,
    ):
        ratio = masses(a) / nominal
        assert (np.abs(ratio - 1.0) <= 0.05 + 1e-12).all()
        assert np.abs(ratio - 1.0).max() > 0.005
        assert_array_equal(masses(a), masses(b))
        assert not np.array_equal(masses(a), masses(c))
        # The simulated robot's own model (used for its gravity compensation) follows the perturbation.
        # (Pinocchio adds the 1e-6 kg flange frame to link 7.)
        assert_allclose(masses(a), [a.model.pinocchio_model.inertias[i].mass for i in range(1, 8)], atol=2e-6)
        assert np.abs(a.model.gravity(Q0_SIM) - model.gravity(Q0_SIM)).max() > 0.1
        # Gravity is compensated on the true robot, so a zero command still holds q0 ...
        for _ in range(500):
            held = a.step()
        assert np.abs(held.q_true - Q0_SIM).max() < 1e-3
        # ... but the same command moves it differently from the URDF's robot.
        cmd = np.array([2.0, -3.0, 1.0, 2.0, 0.3, 0.1, 0.02])
        with _make() as exact:
            for _ in range(200):
                qb, qc, qe = b.step(cmd).q_true, c.step(cmd).q_true, exact.step(cmd).q_true
        assert np.abs(qb - qe).max() > 1e-3
        assert np.abs(qb - qc).max() > 1e-3
    # The perturbed file stays a valid URDF that both engines load.
    path = write_perturbed_urdf(urdf, 0.1, np.random.default_rng(0))
    try:
        perturbed = RobotModel.from_urdf(path)
        assert perturbed.joint_names == model.joint_names
        assert np.linalg.eigvalsh(perturbed.mass_matrix(Q0_SIM)).min() > 0.0
    finally:
        Path(path).unlink()


def test_sensor_noise_is_seeded_and_leaves_the_truth_alone() -> None:
    def run(seed: int) -> tuple[np.ndarray, np.ndarray]:
        with _make(noise_q_std=1e-3, noise_dq_std=2e-3, noise_tau_std=0.05, seed=seed) as world:
            states = [world.step() for _ in range(2000)]
        measured = np.array([np.r_[s.q - s.q_true, s.dq - s.dq_true] for s in states])
        taus = np.array([s.tau_measured - s.tau_applied for s in states])
        assert np.abs(states[-1].q_true - Q0_SIM).max() < 1e-9  # noise is on the sensors only
        return measured, taus

    m1, t1 = run(5)
    m2, t2 = run(5)
    m3, _ = run(6)
    assert_array_equal(m1, m2)
    assert_array_equal(t1, t2)
    assert not np.array_equal(m1, m3)
    # 14000 samples per std estimate: its relative standard error is ~0.6 %; allow 5 %.
    assert np.std(m1[:, :7]) == pytest.approx(1e-3, rel=0.05)
    assert np.std(m1[:, 7:]) == pytest.approx(2e-3, rel=0.05)
    assert np.std(t1) == pytest.approx(0.05, rel=0.05)


def test_command_delay(model: RobotModel) -> None:
    pulse = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01])
    with _make(command_delay_steps=3) as world:
        states = [world.step(pulse if k == 0 else None) for k in range(6)]
    effective = [s.tau_command[6] for s in states]
    assert effective == [0.0, 0.0, 0.0, 0.01, 0.0, 0.0]
    assert abs(states[2].dq_true[6]) < 1e-12
    assert states[3].dq_true[6] > 0.01


def test_brake_holds_against_a_push_and_releases(model: RobotModel) -> None:
    with _make() as world:
        for _ in range(50):
            moving = world.step(np.array([5.0, -5.0, 2.0, 3.0, 0.2, 0.1, 0.02]))
        assert np.abs(moving.dq_true).max() > 0.05
        world.brake(True)
        assert world.braked
        world.set_wrench("lwr_link_7", (30.0, 0.0, 0.0))
        states = [world.step(np.full(7, 5.0)) for _ in range(500)]  # commands are ignored while held
        hold = states[0].q_true
        assert all(s.braked for s in states)
        assert np.abs(states[50].dq_true).max() < 1e-3  # stopped within 50 ms from ~6 rad/s
        # It stays where it stopped (within 1 mrad) although it is pushed with 30 N and commanded 5 Nm per joint.
        assert max(np.abs(s.q_true - hold).max() for s in states) < 1e-3
        # The torque sensors see gravity compensation plus the brake torque resisting the push.
        last = states[-1]
        assert_allclose(last.tau_measured, last.tau_applied + last.tau_brake, atol=1e-12)
        assert_allclose(last.tau_brake, -last.tau_ext_true, atol=1e-3)
        world.clear_wrenches()
        world.brake(False)
        q_release = world.state.q_true
        for _ in range(200):
            free = world.step(np.zeros(7))
        assert not free.braked
        assert np.abs(free.q_true - q_release).max() < 1e-3  # torque mode with gravity compensation holds


def test_reset_returns_to_q0_and_keeps_time_if_asked(world: LwrWorld) -> None:
    world.set_wrench("lwr_link_7", (0.0, 10.0, 0.0))
    for _ in range(100):
        world.step(np.full(7, 0.5))
    state = world.reset(keep_time=True)
    assert state.step == 101
    assert state.t_ns == 101_000_000
    assert_array_equal(state.q_true, Q0_SIM)
    assert_array_equal(state.dq_true, np.zeros(7))
    assert world.held_wrenches == {}
    assert world.reset().t_ns == 0
    with pytest.raises(SimConfigError, match="q0"):
        world.reset(np.r_[Q0_SIM[:6], 3.5])


def test_bad_configuration_is_refused_naming_the_field() -> None:
    with pytest.raises(SimConfigError, match="q0") as info:
        LwrWorld(SimConfig(q0=(0.0,) * 6))
    assert info.value.field == "q0"
    with pytest.raises(SimConfigError, match="outside the joint limits"):
        LwrWorld(SimConfig(q0=(0.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0)))
    with pytest.raises(SimConfigError) as info:
        LwrWorld(SimConfig(friction_scale=-0.1))
    assert info.value.field == "friction_scale"
    with pytest.raises(ModelError):
        LwrWorld(SimConfig(urdf_path="/nonexistent.urdf"))


# ---------------------------------------------------------------------------------------------- scenario files
def test_obstacle_and_push_parsing(tmp_path: Path) -> None:
    obstacles = parse_obstacles(
        "[{type: box, size: [0.1, 0.2, 0.3], position: [1, 2, 3], mass: 0.3},"
        " {type: table, size: [0.6, 0.8], height: 0.3, position: [-0.7, 0]}, {type: floor}]"
    )
    assert obstacles[0] == ObstacleSpec("box", "box_0", (0.1, 0.2, 0.3), (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), 0.3, 0.5)
    assert obstacles[1].size == (0.6, 0.8, 0.3) and obstacles[1].position == (-0.7, 0.0, 0.15)
    assert obstacles[1].fixed and obstacles[2].kind == "floor"
    assert parse_obstacles("") == ()
    for bad, match in [
        ("[{type: sphere}]", "type"),
        ("[{size: [1, 1], position: [0, 0, 0]}]", "size"),
        ("[{size: [1, 1, -1], position: [0, 0, 0]}]", "size"),
        ("[{size: [1, 1, 1], position: [0, 0, 0], colour: red}]", "unknown key"),
        ("[{size: [1, 1, 1], position: [0, 0, .nan]}]", "finite"),
        ("{a: 1}", "list"),
        ("[{size: [1, 1, 1]", "YAML"),
    ]:
        with pytest.raises(ScenarioError, match=match):
            parse_obstacles(bad)
    pushes = parse_push_schedule("[{start_s: 0.5, end_s: 0.7, link: lwr_link_7, force: [0, 0, -20]}]")
    assert pushes == (PushSpec(0.5, 0.7, "lwr_link_7", (0.0, 0.0, -20.0), (0.0, 0.0, 0.0)),)
    for bad, match in [
        ("[{start_s: 0.5, end_s: 0.4, link: lwr_link_7}]", "start_s < end_s"),
        ("[{start_s: 0.5, end_s: 0.7}]", "link"),
        ("[{start_s: 0.5, end_s: 0.7, link: elbow}]", "unknown link"),
        ("[{start_s: 0, end_s: 1, link: lwr_link_7, force: [1e6, 0, 0]}]", "force"),
    ]:
        with pytest.raises(ScenarioError, match=match):
            parse_push_schedule(bad, links=[f"lwr_link_{i}" for i in range(1, 8)])
    scenario = tmp_path / "scene.yaml"
    scenario.write_text(
        "description: used by other tools too\n"
        "obstacles:\n  - {type: box, size: [0.1, 0.1, 0.1], position: [-0.9, 0, 0.4]}\n"
        "push_schedule:\n  - {start_s: 0.1, end_s: 0.2, link: lwr_link_5, torque: [0, 0, 1]}\n"
    )
    loaded = load_scenario(scenario)
    assert len(loaded.obstacles) == 1 and loaded.push_schedule[0].torque == (0.0, 0.0, 1.0)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n")
    with pytest.raises(ScenarioError, match="mapping"):
        load_scenario(tmp_path / "list.yaml")


# ---------------------------------------------------------------------------------------------- faults
def _samples(n: int) -> list[Sample]:
    return [Sample(k * 1_000_000, np.full(7, float(k)), np.full(7, 0.1 * k), np.full(7, -float(k))) for k in range(n)]


def _run_faults(config: FaultConfig, n: int = 5000) -> tuple[FaultInjector, list[Sample]]:
    injector = FaultInjector(config)
    out: list[Sample] = []
    for s in _samples(n):
        out.extend(injector.process(s))
    return injector, out


def test_no_faults_by_default() -> None:
    assert not FaultConfig().enabled
    injector, out = _run_faults(FaultConfig(), 100)
    assert [s.t_ns for s in out] == [s.t_ns for s in _samples(100)]
    assert not injector.counts


def test_fault_drop_fraction() -> None:
    injector, out = _run_faults(FaultConfig(drop_probability=0.2, seed=1), 10_000)
    # Binomial(10000, 0.2): std 40 samples; allow 5 std.
    assert abs(injector.counts["dropped"] - 2000) < 200
    assert len(out) == 10_000 - injector.counts["dropped"]
    stamps = [s.t_ns for s in out]
    assert stamps == sorted(set(stamps))  # the rest arrive once, in order
    _, again = _run_faults(FaultConfig(drop_probability=0.2, seed=1), 10_000)
    assert [s.t_ns for s in again] == stamps  # seeded


def test_fault_delay() -> None:
    _, out = _run_faults(FaultConfig(delay_steps=4), 50)
    stamps = [s.t_ns // 1_000_000 for s in out]
    assert stamps == [0, 0, 0, 0, 0, *range(1, 46)]
    assert out[10].position[0] == 6.0


def test_fault_stall_happens_once_at_its_time() -> None:
    injector = FaultInjector(FaultConfig(stall_at_s=0.005, stall_ms=30.0))
    stalls = [injector.stall_seconds(k * 1_000_000) for k in range(20)]
    assert stalls == [0.03 if k == 5 else 0.0 for k in range(20)]
    assert injector.counts["stalls"] == 1


@pytest.mark.parametrize("kind", ["nan", "noise"])
def test_fault_corruption_bursts(kind: str) -> None:
    config = FaultConfig(corrupt_probability=0.01, corrupt_kind=kind, corrupt_std=0.5, corrupt_burst_steps=5, seed=2)
    injector, out = _run_faults(config, 5000)
    clean = {s.t_ns: s for s in _samples(5000)}
    bad = [s for s in out if not np.array_equal(s.position, clean[s.t_ns].position)]
    assert len(bad) == injector.counts["corrupted"] > 0
    # Whole bursts of 5 (back-to-back bursts merge; the last one may be cut off by the end of the run).
    steps = sorted(s.t_ns // 1_000_000 for s in bad)
    runs = np.split(np.array(steps), np.where(np.diff(steps) != 1)[0] + 1)
    assert all(len(r) % 5 == 0 for r in runs[:-1])
    if kind == "nan":
        assert all(np.isnan(s.position).sum() == 1 and np.isnan(s.effort).sum() == 1 for s in bad)
    else:
        deviation = np.concatenate([s.position - clean[s.t_ns].position for s in bad])
        assert np.isfinite(deviation).all()
        assert np.std(deviation) == pytest.approx(0.5, rel=0.15)


def test_fault_reorder() -> None:
    injector, out = _run_faults(FaultConfig(reorder_probability=0.05, seed=4), 2000)
    stamps = [s.t_ns for s in out]
    inversions = sum(1 for a, b in itertools.pairwise(stamps) if b < a)
    assert inversions == injector.counts["reordered"] > 50
    # Nothing lost or duplicated (the last one may still be held back).
    assert len(set(stamps)) == len(stamps) >= 1999


def test_fault_config_is_checked() -> None:
    with pytest.raises(ValueError, match="drop_probability"):
        FaultInjector(FaultConfig(drop_probability=1.5))
    with pytest.raises(ValueError, match="corrupt_kind"):
        FaultInjector(FaultConfig(corrupt_kind="zero"))
