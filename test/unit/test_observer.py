"""Momentum observer (paper eq. 2): zero residual without contact, first-order convergence at rate K_o."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.model import Q0_SIM, rollout
from numpy.testing import assert_allclose

from dcreact_ros.core.impedance import JointHold
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.observer import MomentumObserver, ObserverConfig

DT = 1e-3
GAINS = np.full(7, 50.0)


def _observe(model: RobotModel, run: dict[str, np.ndarray], gains: np.ndarray = GAINS) -> np.ndarray:
    """Residual at every sample; sample k gets the torque applied over the step that ended at it."""
    obs = MomentumObserver(model, gains, DT)
    r = np.zeros_like(run["q"])
    for k in range(len(run["t"])):
        tau_prev = run["tau_applied"][k - 1] if k > 0 else run["tau_applied"][0]
        r[k] = obs.update(run["q"][k], run["dq"][k], tau_prev)
    return r


def _moving_hold(model: RobotModel) -> JointHold:
    return JointHold(frequency_hz=3.0, damping_ratio=0.3)


def test_residual_is_zero_without_contact_while_moving(model: RobotModel) -> None:
    # An underdamped hold released 0.3 rad away: the arm swings at up to ~1 rad/s, so Coriolis and
    # gravity terms change fast, and no external torque acts.
    hold = _moving_hold(model)
    hold.start(Q0_SIM, model.mass_matrix(Q0_SIM))
    terms = model.compute(Q0_SIM, np.zeros(7))

    def command(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        model.compute(q, dq, out=terms)
        return hold.torque(terms)

    run = rollout(model, Q0_SIM + 0.3, command, duration=1.0)
    assert np.abs(run["dq"]).max() > 0.5  # the test is about motion
    r = _observe(model, run)
    assert np.abs(r).max() < 0.05


@pytest.mark.parametrize("joint", range(7))
def test_step_response_has_time_constant_one_over_ko(model: RobotModel, joint: int) -> None:
    gains = np.array([20.0, 25.0, 30.0, 40.0, 50.0, 60.0, 80.0])
    step = 2.0 if joint < 5 else 0.5  # Nm, small enough that the wrist stays near q0 under the hold
    t_step = 0.05
    hold = JointHold(frequency_hz=2.0)
    hold.start(Q0_SIM, model.mass_matrix(Q0_SIM))
    terms = model.compute(Q0_SIM, np.zeros(7))

    def command(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        model.compute(q, dq, out=terms)
        return hold.torque(terms)

    def tau_ext(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        ext = np.zeros(7)
        if t >= t_step:
            ext[joint] = step
        return ext

    run = rollout(model, Q0_SIM, command, duration=t_step + 5.0 / gains[joint], tau_ext=tau_ext)
    r = _observe(model, run, gains)
    t = run["t"]
    after = t >= t_step
    # r_j follows step·(1 − e^{−K(t − t0)}); the time to 63.2 % is the time constant.
    reached = np.flatnonzero(after & (r[:, joint] >= (1 - np.exp(-1)) * step))[0]
    # τ_ext acts from the step starting at t_step, the observer sees it from the next sample on.
    tau_measured = t[reached] - t_step
    assert tau_measured == pytest.approx(1.0 / gains[joint], rel=0.10)
    assert r[-1, joint] == pytest.approx(step, rel=0.01)
    others = np.delete(r, joint, axis=1)
    assert np.abs(others).max() < 0.05 * step


def test_varying_dt_is_handled(model: RobotModel) -> None:
    """Sub-sampling the same run irregularly (1-3 ms steps) still gives r ≈ τ_ext."""
    hold = _moving_hold(model)
    hold.start(Q0_SIM, model.mass_matrix(Q0_SIM))
    terms = model.compute(Q0_SIM, np.zeros(7))
    run = rollout(
        model,
        Q0_SIM + 0.2,
        lambda t, q, dq: hold.torque(model.compute(q, dq, out=terms)),
        duration=0.6,
        tau_ext=lambda t, q, dq: np.array([3.0, -3.0, 1.0, 1.0, 0.2, 0.2, 0.1]),
    )
    obs = MomentumObserver(model, GAINS, DT)
    rng = np.random.default_rng(3)
    k = 0
    obs.update(run["q"][0], run["dq"][0], run["tau_applied"][0])
    while True:
        stride = int(rng.integers(1, 4))
        if k + stride >= len(run["t"]):
            break
        # The torque over a multi-step interval is the mean of the held torques (what was applied on average).
        tau_mean = run["tau_applied"][k : k + stride].mean(axis=0)
        k += stride
        r = obs.update(run["q"][k], run["dq"][k], tau_mean, dt=stride * DT)
    assert_allclose(r, [3.0, -3.0, 1.0, 1.0, 0.2, 0.2, 0.1], atol=0.05)


def test_reset_reseeds(model: RobotModel) -> None:
    obs = MomentumObserver(model, GAINS, DT)
    g = model.gravity(Q0_SIM)
    obs.update(Q0_SIM, np.zeros(7), g)
    r = obs.update(Q0_SIM, np.zeros(7), g - np.array([5.0, 0, 0, 0, 0, 0, 0]))
    assert r[0] > 0.1  # an unexplained torque difference shows up as a residual
    obs.reset()
    assert not obs.seeded
    assert_allclose(obs.update(Q0_SIM + 0.1, np.ones(7), g), np.zeros(7))
    assert obs.seeded


@pytest.mark.parametrize(
    ("gains", "dt", "message"),
    [
        (np.zeros(7), 1e-3, "positive"),
        (np.full(7, -1.0), 1e-3, "positive"),
        (np.full(7, np.nan), 1e-3, "positive"),
        (np.full(6, 10.0), 1e-3, "7 values"),
        (np.full(7, 1000.0), 1e-3, r"K_o·dt must be < 1"),
        (np.full(7, 10.0), 0.0, "dt must be positive"),
    ],
)
def test_bad_construction_is_refused(model: RobotModel, gains: np.ndarray, dt: float, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        MomentumObserver(model, gains, dt)


def test_bad_samples_are_refused_without_changing_state(model: RobotModel) -> None:
    obs = MomentumObserver(model, GAINS, DT)
    g = model.gravity(Q0_SIM)
    obs.update(Q0_SIM, np.zeros(7), g)
    before = obs.residual
    for q, dq, tau, dt in [
        (np.full(7, np.nan), np.zeros(7), g, None),
        (Q0_SIM, np.zeros(6), g, None),
        (Q0_SIM, np.zeros(7), np.full(7, np.inf), None),
        (Q0_SIM, np.zeros(7), g, -1e-3),
    ]:
        with pytest.raises(ValueError):
            obs.update(q, dq, tau, dt)
    assert_allclose(obs.residual, before)
    assert obs.updates == 1


def test_observe_takes_dt_from_the_stamps_and_reseeds_after_a_gap_or_an_unusable_sample(model: RobotModel) -> None:
    hold = _moving_hold(model)
    hold.start(Q0_SIM, model.mass_matrix(Q0_SIM))
    terms = model.compute(Q0_SIM, np.zeros(7))
    tau_ext = np.array([3.0, -3.0, 1.0, 1.0, 0.2, 0.2, 0.1])
    run = rollout(
        model,
        Q0_SIM + 0.2,
        lambda t, q, dq: hold.torque(model.compute(q, dq, out=terms)),
        duration=0.3,
        tau_ext=lambda t, q, dq: tau_ext,
    )
    stamped = MomentumObserver(model, ObserverConfig(tuple(GAINS.tolist()), nominal_dt_s=DT, reseed_gap_s=0.005))
    plain = MomentumObserver(model, GAINS, DT)

    def sample(k: int, stride: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return run["q"][k], run["dq"][k], run["tau_applied"][k - stride : k].mean(axis=0)

    # 1-3 ms apart (under the gap): the residual of update() with the stamps' dt.
    assert_allclose(stamped.observe(1_000_000, *sample(1, 1)), np.zeros(7))
    plain.update(*sample(1, 1))
    k = 1
    for stride in [1, 2, 3, 1, 3, 2] * 20:
        k += stride
        r = stamped.observe(k * 1_000_000, *sample(k, stride))
        assert_allclose(r, plain.update(*sample(k, stride), dt=stride * DT), rtol=1e-9, atol=1e-12)
    assert_allclose(r, tau_ext, atol=0.05)
    assert stamped.reseeds == 0
    # A 10 ms gap: the torque applied in it is unknown, so the observer starts again.
    k += 10
    assert_allclose(stamped.observe(k * 1_000_000, *sample(k, 1)), np.zeros(7))
    assert stamped.reseeds == 1
    plain.reset()
    plain.update(*sample(k, 1))
    for _ in range(5):
        k += 1
        assert_allclose(stamped.observe(k * 1_000_000, *sample(k, 1)), plain.update(*sample(k, 1)), atol=1e-12)
    # A finite sample the model cannot use (C q̇ overflows) raises, and the next one seeds afresh.
    k += 1
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(ValueError):
        stamped.observe(k * 1_000_000, run["q"][k], np.full(7, 1e200), run["tau_applied"][k - 1])
    assert stamped.reseeds == 2
    k += 1
    assert_allclose(stamped.observe(k * 1_000_000, *sample(k, 1)), np.zeros(7))
    assert stamped.reseeds == 2 and stamped.seeded
