"""The friction model of the compensation: its shape, and the observer that expects it."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.model import Q0_SIM, rollout
from hypothesis import given, settings
from hypothesis import strategies as st

from dcreact_ros.core.friction import JUBIEN_COULOMB_NM, JUBIEN_VISCOUS_NMS, FrictionModel, jubien_friction
from dcreact_ros.core.impedance import JointHold
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.observer import MomentumObserver, ObserverConfig

SCALE = 0.05  # what the hardware-like scenarios leave of the Jubien values


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-10.0, 10.0), min_size=7, max_size=7))
def test_the_estimate_opposes_no_motion_it_could_start(dq_list: list[float]) -> None:
    friction = jubien_friction(SCALE)
    dq = np.array(dq_list)
    tau = friction.torque(dq)
    fs, fv = SCALE * np.array(JUBIEN_COULOMB_NM), SCALE * np.array(JUBIEN_VISCOUS_NMS)
    # Odd, of the sign of q̇ (so adding it to the command pushes along the motion, never against it)...
    np.testing.assert_array_equal(friction.torque(-dq), -tau)
    assert np.all(tau * dq >= 0.0)
    # ... and never more than the Coulomb + viscous friction it estimates (passive against the truth).
    assert np.all(np.abs(tau) <= fs + fv * np.abs(dq) + 1e-12)


def test_zero_at_rest_and_the_full_coulomb_step_beyond_the_smoothing_speed() -> None:
    friction = FrictionModel((1.0,), (0.5,), smoothing_speed_rad_s=0.02)
    assert friction.torque(np.zeros(1))[0] == 0.0
    assert friction.torque(np.array([0.1]))[0] == pytest.approx(1.0 * np.tanh(5.0) + 0.05)
    assert friction.torque(np.array([0.01]))[0] == pytest.approx(np.tanh(0.5) + 0.005)


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: FrictionModel((1.0, -0.1), (0.0, 0.0)), "Coulomb Fs must be finite and >= 0"),
        (lambda: FrictionModel((1.0,), (np.nan,)), "viscous Fv must be finite and >= 0"),
        (lambda: FrictionModel((1.0,), (1.0, 2.0)), "one value per joint"),
        (lambda: FrictionModel((1.0,), (1.0,), 0.0), "smoothing speed must be > 0"),
        (lambda: jubien_friction(1.5), "within \\[0, 1\\]"),
    ],
)
def test_bad_models_are_refused(build: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build()  # type: ignore[operator]


def _swinging_arm_with_friction(model: RobotModel, friction: FrictionModel) -> dict[str, np.ndarray]:
    # An underdamped hold released 0.3 rad away swings at up to ~1 rad/s; the joints lose τ_f(q̇).
    hold = JointHold(frequency_hz=3.0, damping_ratio=0.3)
    hold.start(Q0_SIM, model.mass_matrix(Q0_SIM))
    terms = model.compute(Q0_SIM, np.zeros(7))

    def command(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        model.compute(q, dq, out=terms)
        return hold.torque(terms)

    return rollout(model, Q0_SIM + 0.3, command, duration=1.0, tau_ext=lambda t, q, dq: -friction.torque(dq))


def _residuals(model: RobotModel, run: dict[str, np.ndarray], friction: FrictionModel | None) -> np.ndarray:
    observer = MomentumObserver(model, ObserverConfig((50.0,) * 7, 1e-3, friction=friction))
    r = np.zeros_like(run["q"])
    for k in range(len(run["t"])):
        r[k] = observer.update(run["q"][k], run["dq"][k], run["tau_applied"][k - 1 if k else 0])
    return r


def test_an_observer_that_expects_the_friction_reads_no_collision_in_it(model: RobotModel) -> None:
    friction = jubien_friction(SCALE)
    run = _swinging_arm_with_friction(model, friction)
    assert np.abs(run["dq"]).max() > 0.5  # the test is about motion
    blind = _residuals(model, run, None)
    aware = _residuals(model, run, friction)
    # Without the model the friction reads as an external torque (about 3 Nm on joints 1-3 here); with it,
    # what is left is the zero-order hold of the friction over each 1 ms step, filtered by K_o (< 0.05 Nm).
    assert np.abs(blind).max() > 1.0
    assert np.abs(aware).max() < 0.05 * np.abs(blind).max()


def test_the_controller_adds_the_estimate_to_every_command_and_nothing_at_rest(model: RobotModel) -> None:
    from dcreact_ros.core.controller import ControllerConfig, SwitchingController, check_config

    friction = jubien_friction(SCALE)
    plain = SwitchingController(model, ControllerConfig(rate_limit=float("inf")))
    compensating = SwitchingController(model, ControllerConfig(rate_limit=float("inf"), friction=friction))
    rng = np.random.default_rng(3)
    for k in range(50):
        dq = np.zeros(7) if k == 0 else rng.uniform(-0.5, 0.5, 7)
        q = Q0_SIM + 0.01 * rng.uniform(-1.0, 1.0, 7)
        difference = compensating.update(1e-3 * k, q, dq) - plain.update(1e-3 * k, q, dq)
        np.testing.assert_allclose(difference, friction.torque(dq), atol=1e-12)
    # A model of another arm's joints is refused with the reason, like every check that needs the URDF.
    with pytest.raises(ValueError, match="values for 2 joints, the URDF has 7"):
        check_config(model, ControllerConfig(friction=FrictionModel((1.0, 1.0), (0.0, 0.0))))
