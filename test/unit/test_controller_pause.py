"""``SwitchingController.pause``: what a lifecycle deactivate leaves on the hardware, and how activate resumes."""

from __future__ import annotations

import numpy as np
from helpers.model import Q0_SIM
from numpy.testing import assert_allclose, assert_array_equal

from dcreact_ros.core.controller import ControllerConfig, ControllerState, ReactionConfig, SwitchingController
from dcreact_ros.core.model import RobotModel

ZERO = np.zeros(7)
#: A configuration 0.05 rad off Q0_SIM on joint 2: the hold of Q0_SIM pushes back with tens of Nm.
Q_OFF = Q0_SIM + np.array([0, 0.05, 0, 0, 0, 0, 0])


def _held_off(model: RobotModel, **config: object) -> SwitchingController:
    ctl = SwitchingController(model, ControllerConfig(reaction=ReactionConfig(reaction_timeout_s=1.0), **config))
    ctl.update(0.0, Q0_SIM, ZERO)
    for k in range(1, 20):
        ctl.update(k * 1e-3, Q_OFF, ZERO)
    assert np.abs(ctl.last_torque).max() > 5.0  # the hold works against the offset
    return ctl


def test_pause_on_hardware_that_keeps_the_last_command_returns_the_safe_one(model: RobotModel) -> None:
    """zero_torque_on_fault (ros2_control's forward command controller): the returned command is zero torque, or
    g(q) of the last state with add_gravity, counted once; resumed, the first command holds it exactly."""
    for add_gravity, safe in ((False, ZERO), (True, model.gravity(Q_OFF))):
        ctl = _held_off(model, zero_torque_on_fault=True, add_gravity=add_gravity)
        assert_allclose(ctl.pause(0.019), safe, atol=1e-12)
        assert ctl.safe_commands == 1
        ctl.reset(0.019)
        assert ctl.state is ControllerState.HOLD
        assert_allclose(ctl.update(0.5, Q_OFF, ZERO), safe, atol=1e-12)  # nothing elapsed: the safe torque
        # ... and the hold is now that of the current configuration: no pull back to Q0_SIM.
        for k in range(1, 50):
            tau = ctl.update(0.5 + k * 1e-3, Q_OFF, ZERO)
        assert_allclose(tau, safe, atol=1e-9)


def test_pause_where_the_watchdog_holds_sends_nothing_and_resumes_from_the_safe_torque(model: RobotModel) -> None:
    """Without zero_torque_on_fault nothing is returned and nothing counted; the limiter restarts from the safe
    torque (zero), not from the hold's last torque, which the hardware no longer applies."""
    ctl = _held_off(model)
    assert ctl.pause(0.019) is None and ctl.safe_commands == 0
    ctl.reset(0.019)
    assert_array_equal(ctl.update(0.5, Q_OFF, ZERO), ZERO)


def test_pause_drops_a_reaction_and_a_pending_request(model: RobotModel) -> None:
    ctl = _held_off(model)
    assert ctl.request_reaction(direction=np.array([1.0, 0, 0]))
    ctl.update(0.02, Q_OFF, ZERO)
    assert ctl.state is ControllerState.REACTION and ctl.session is not None
    ctl.pause(0.02)
    assert ctl.session is None
    ctl.request_reaction(direction=np.array([1.0, 0, 0]))  # ignored (not in HOLD) or dropped by the reset
    ctl.reset(0.02)
    ctl.update(0.5, Q_OFF, ZERO)
    assert ctl.state is ControllerState.HOLD and ctl.reactions == 1


def test_pause_in_fault_adds_no_second_safe_command(model: RobotModel) -> None:
    ctl = _held_off(model, zero_torque_on_fault=True)
    ctl.fault("test", 0.019)
    assert_array_equal(ctl.take_fault_command(), ZERO)
    assert ctl.pause(0.019) is None and ctl.safe_commands == 1
    ctl.reset(0.019)
    assert_array_equal(ctl.update(0.5, Q_OFF, ZERO), ZERO)


def test_no_safe_command_without_a_state_to_compute_it_from(model: RobotModel) -> None:
    """With add_gravity, g of a made-up configuration (q = 0 before the first state) would move the arm: nothing
    is sent then, neither on a deactivate nor on a FAULT; given the newest state's q, pause computes g there."""
    config = ControllerConfig(zero_torque_on_fault=True, add_gravity=True)
    ctl = SwitchingController(model, config)
    assert ctl.pause(0.0) is None and ctl.safe_commands == 0
    assert_allclose(ctl.pause(0.0, Q_OFF), model.gravity(Q_OFF), atol=1e-12)
    fresh = SwitchingController(model, config)
    fresh.fault("no state", 0.0)
    assert fresh.take_fault_command() is None and fresh.safe_commands == 0


def test_after_a_fault_on_hardware_without_gravity_compensation_the_first_command_keeps_g(model: RobotModel) -> None:
    """The FAULT left g(q) on such hardware; after the reset the first command holds it (no cycle of zero torque,
    which would drop the arm), and the hold joins it within the rate limit."""
    ctl = _held_off(model, zero_torque_on_fault=True, add_gravity=True)
    ctl.fault("test", 0.019)
    safe = ctl.take_fault_command()
    assert_allclose(safe, model.gravity(Q_OFF), atol=1e-12)
    ctl.reset(0.019)
    assert_array_equal(ctl.update(0.5, Q_OFF, ZERO), safe)
