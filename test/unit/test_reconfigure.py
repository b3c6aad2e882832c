"""Live reconfiguration of the switching controller never moves the arm unasked (issue 13).

Every run-time settable parameter of ``reaction_controller`` that the core uses is changed, through
the schema and :meth:`SwitchingController.reconfigure`, in each controller state (HOLD, IMPEDANCE,
REACTION, POST_REACTION), on a closed loop with the rigid-body model (Pinocchio ABA). The run
without the change, from the same state, is the reference:

* a parameter that does not govern the current mode leaves every command of the next 0.5 s
  bit-identical to the reference (the defect this is for: a ``strategy`` change in IMPEDANCE reset
  the set-point to the base origin and threw the arm; a jump of any size fails the equality);
* a parameter that governs the current mode (the hold gains in HOLD and POST_REACTION, the impedance
  gains in IMPEDANCE, the limits everywhere, the speed guard in REACTION) stays bumpless: every
  command within the rate limit of its predecessor, and at rest the flange moves at most 1 mm in
  the next 0.5 s (a set-point reset moves it by decimetres), with no joint above the hardware's
  speed stop (1.2 × the limits).

The parameters that the core does not use (supervision, plausibility, the monitor liveliness) are
the node's: their effect is tested in ``test/integration/test_live_reconfiguration.py``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin
import pytest
from helpers.model import Q0_SIM
from helpers.params import changed_value

from dcreact_ros.core.controller import ControllerConfig, ControllerState, ReactionConfig, SwitchingController
from dcreact_ros.core.model import RobotModel
from dcreact_ros.nodes.reaction_controller_params import SCHEMA, controller_config
from dcreact_ros.schema import Param

DT = 1e-3
#: Steps observed after a change (0.5 s).
AFTER_STEPS = 500
#: Parameters of the node's schema that the core does not use: the node applies them (supervision, gate).
NODE_ONLY = {
    "plausible_position_margin",
    "plausible_speed_factor",
    "state_timeout_s",
    "startup_state_timeout_s",
    "observer_timeout_s",
    "observer_max_delay_s",
    "require_observer",
    "require_monitor",
}
#: Which parameters govern the command in each state (all others must leave it bit-identical).
LIMITS = {"rate_limit", "limit_fraction"}
HOLD_GAINS = {"hold_frequency_hz", "hold_damping_ratio"}
IMPEDANCE_GAINS = {
    "impedance_translational_stiffness",
    "impedance_rotational_stiffness",
    "impedance_damping_ratio",
    "impedance_nullspace_frequency_hz",
}
GOVERNS = {
    ControllerState.HOLD: LIMITS | HOLD_GAINS,
    ControllerState.IMPEDANCE: LIMITS | IMPEDANCE_GAINS,
    ControllerState.REACTION: LIMITS | {"speed_guard_fraction"},
    ControllerState.POST_REACTION: LIMITS | HOLD_GAINS,
}


SETTABLE = [p for p in SCHEMA.settable() if p.name not in NODE_ONLY]


REACTION_SETUP = {
    "strategy": "projected_exact",
    "direction": [0.0, 0.0, 1.0],
    "direction_frame": "lwr_link_0",
    "a_des0": 5.0,
    "max_speed": 0.1,
}


def config_with(**changes) -> ControllerConfig:
    return controller_config(SCHEMA.validate(changes))


@dataclass
class Loop:
    """The controller on the rigid-body model: semi-implicit Euler, 2 substeps per 1 ms control step."""

    model: RobotModel
    controller: SwitchingController
    q: np.ndarray
    dq: np.ndarray
    t: float = 0.0
    external_force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    commands: list[np.ndarray] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    speeds: list[np.ndarray] = field(default_factory=list)

    def step(self) -> None:
        tau = self.controller.update(self.t, self.q, self.dq)
        assert tau is not None, self.controller.fault_reason
        pm = self.model.pinocchio_model
        data = pm.createData() if not hasattr(self, "_data") else self._data
        self._data = data
        tau_ext = self.model.jacobian(self.q)[:3].T @ self.external_force
        h = DT / 2
        for _ in range(2):  # gravity is compensated by the hardware: only the command and the push act
            ddq = pin.aba(pm, data, self.q, self.dq, tau + tau_ext + pin.computeGeneralizedGravity(pm, data, self.q))
            self.dq = self.dq + h * ddq
            self.q = self.q + h * self.dq
        self.t += DT
        self.commands.append(tau)
        self.positions.append(self.model.frame_pose(self.q)[1])
        self.speeds.append(np.abs(self.dq))

    def run(self, steps: int) -> None:
        for _ in range(steps):
            self.step()

    def fork(self) -> Loop:
        memo = {id(self.model): self.model}
        twin = copy.deepcopy(self, memo)
        twin.commands, twin.positions, twin.speeds = [], [], []
        return twin


def _loop_in(state: ControllerState, model: RobotModel) -> Loop:
    """A loop that has just settled into ``state``."""
    if state is ControllerState.IMPEDANCE:
        config = config_with(initial_mode="impedance")
    elif state is ControllerState.REACTION:
        # A slow retreat (0.1 m/s): it is still under way 0.5 s after the change, far from any speed limit.
        config = config_with(**REACTION_SETUP)
    elif state is ControllerState.POST_REACTION:
        config = config_with(strategy="stop", reaction_timeout_s=0.05)
    else:
        config = config_with()
    loop = Loop(model, SwitchingController(model, config), Q0_SIM.copy(), np.zeros(model.n))
    loop.run(100)
    if state in (ControllerState.REACTION, ControllerState.POST_REACTION):
        assert loop.controller.request_reaction("trigger")
        loop.run(120 if state is ControllerState.POST_REACTION else 60)
    assert loop.controller.state is state
    loop.commands, loop.positions, loop.speeds = [], [], []
    return loop


@pytest.fixture(scope="module")
def settled(model: RobotModel) -> dict[ControllerState, tuple[Loop, Loop]]:
    """Per state: the loop at the moment of the change, and its reference continuation without a change."""
    out = {}
    for state in GOVERNS:
        loop = _loop_in(state, model)
        reference = loop.fork()
        reference.run(AFTER_STEPS)
        out[state] = (loop, reference)
    return out


def _apply(loop: Loop, name: str, value) -> None:
    values = SCHEMA.validate({**_state_values(loop.controller.config), name: value})
    loop.controller.reconfigure(controller_config(values))


def _state_values(config: ControllerConfig) -> dict[str, object]:
    """The schema values a loop was built with (so that only the one parameter changes)."""
    reaction = config.reaction
    return {
        "initial_mode": config.initial_mode,
        "strategy": reaction.strategy,
        "direction": list(reaction.direction),
        "direction_frame": reaction.direction_frame,
        "reaction_timeout_s": reaction.reaction_timeout_s,
        "a_des0": reaction.a_des0,
        "max_speed": reaction.max_speed,
    }


def _check_bumpless(loop: Loop, state: ControllerState, model: RobotModel, rate_limit: float) -> None:
    commands = np.array(loop.commands)
    steps = np.abs(np.diff(commands, axis=0))
    assert steps.max() <= rate_limit * DT * (1 + 1e-9), f"rate limit exceeded: {steps.max() / DT:.1f} Nm/s"
    assert (np.array(loop.speeds) <= 1.2 * model.velocity_limit).all(), "a joint reached the hardware's speed stop"
    if state is not ControllerState.REACTION:
        moved = np.linalg.norm(np.array(loop.positions) - loop.positions[0], axis=1).max()
        assert moved <= 1e-3, f"the flange moved {moved * 1e3:.2f} mm at rest"


@pytest.mark.parametrize("spec", SETTABLE, ids=lambda p: p.name)
@pytest.mark.parametrize("state", list(GOVERNS), ids=lambda s: s.value)
def test_a_change_never_moves_the_arm_unasked(spec: Param, state: ControllerState, settled, model: RobotModel) -> None:
    """Non-governing: the next 0.5 s of commands bit-identical to the run without the change.
    Governing: within the rate limit, the flange still within 1 mm at rest, no speed stop."""
    loop, reference = settled[state]
    changed = loop.fork()
    value = changed_value(spec)
    if spec.name in _state_values(loop.controller.config):
        # The loop's own set-up values: change them to another valid value than the loop's.
        current = _state_values(loop.controller.config)[spec.name]
        if value == current or (isinstance(current, list) and list(value) == current):
            value = spec.default if spec.default != current else changed_value(spec)
    _apply(changed, spec.name, value)
    assert changed.controller.state is state, "a parameter change must not change the state"
    changed.run(AFTER_STEPS)
    if spec.name in GOVERNS[state]:
        rate = changed.controller.config.rate_limit
        _check_bumpless(changed, state, model, min(rate, reference.controller.config.rate_limit))
    else:
        np.testing.assert_array_equal(np.array(changed.commands), np.array(reference.commands))


def test_the_invariant_sees_a_set_point_reset(settled) -> None:
    """The check can fail: an impedance set-point moved to the base origin (the defect of issue 13) is caught."""
    loop, reference = settled[ControllerState.IMPEDANCE]
    broken = loop.fork()
    broken.controller.impedance.set_target(np.zeros(3), np.eye(3))
    broken.run(20)
    assert not np.array_equal(np.array(broken.commands), np.array(reference.commands[:20]))


REACTION_FIELDS = [p for p in SETTABLE if p.name in ReactionConfig.__dataclass_fields__]


@pytest.mark.parametrize("spec", REACTION_FIELDS, ids=lambda p: p.name)
def test_reaction_settings_apply_to_the_next_reaction(spec: Param, model: RobotModel) -> None:
    """A reaction setting changed in HOLD is the setting of the next reaction (and only of the next one)."""
    loop = _loop_in(ControllerState.HOLD, model)
    value = changed_value(spec)
    _apply(loop, spec.name, value)
    loop.controller.observe_residual(np.linspace(-2.0, 2.0, 7))  # for the automatic direction and the reflex
    assert loop.controller.request_reaction("trigger")
    loop.run(1)
    session = loop.controller.session
    assert loop.controller.state is ControllerState.REACTION
    expected = tuple(value) if isinstance(value, list) else value
    assert getattr(session.config, spec.name) == expected


def test_every_settable_core_parameter_is_covered() -> None:
    """Each settable parameter the core uses either governs a state's command or is a reaction or trigger setting."""
    governing = set().union(*GOVERNS.values())
    covered = governing | {p.name for p in REACTION_FIELDS} | {"trigger_on_collision", "trigger_at_s", "initial_mode"}
    assert {p.name for p in SETTABLE} == covered


def test_trigger_on_collision_takes_effect(model: RobotModel) -> None:
    loop = _loop_in(ControllerState.HOLD, model)
    _apply(loop, "trigger_on_collision", False)
    assert not loop.controller.observe_collision(True)
    loop.run(2)
    assert loop.controller.state is ControllerState.HOLD
    _apply(loop, "trigger_on_collision", True)
    loop.controller.observe_collision(False)
    assert loop.controller.observe_collision(True)  # the next rising edge
    loop.run(1)
    assert loop.controller.state is ControllerState.REACTION


def test_trigger_at_s_takes_effect(model: RobotModel) -> None:
    """A scripted trigger set at run time starts the reaction at the first state at or after its time."""
    loop = _loop_in(ControllerState.HOLD, model)
    when = round(loop.t + 0.05, 3)
    _apply(loop, "trigger_at_s", when)
    loop.run(49)
    assert loop.controller.state is ControllerState.HOLD
    loop.run(2)
    assert loop.controller.state is ControllerState.REACTION
    assert loop.controller.session.cause == "scheduled"
    assert loop.controller.session.start_time == pytest.approx(when, abs=DT / 2)


def test_initial_mode_takes_effect_at_the_next_reset(model: RobotModel) -> None:
    loop = _loop_in(ControllerState.HOLD, model)
    _apply(loop, "initial_mode", "impedance")
    loop.run(5)
    assert loop.controller.state is ControllerState.HOLD
    loop.controller.reset(loop.t)
    loop.run(1)
    assert loop.controller.state is ControllerState.IMPEDANCE


def test_an_unknown_direction_frame_is_refused_with_the_reason_and_changes_nothing(model: RobotModel) -> None:
    """At run time as at start-up: the model check names the frame; the controller keeps its configuration."""
    loop = _loop_in(ControllerState.HOLD, model)
    before = loop.controller.config
    with pytest.raises(ValueError, match="no_such_frame"):
        SCHEMA.validate({"direction_frame": "no_such_frame"}, model)
    bad = replace(before, reaction=replace(before.reaction, direction_frame="no_such_frame"))
    with pytest.raises(ValueError, match="no_such_frame"):
        loop.controller.reconfigure(bad)
    assert loop.controller.config is before


@pytest.mark.parametrize("state", [ControllerState.HOLD, ControllerState.POST_REACTION], ids=lambda s: s.value)
def test_hold_frequency_changes_the_stiffness_under_a_constant_push(state: ControllerState, model: RobotModel) -> None:
    """hold_frequency_hz 5 → 2.5 Hz at run time: the steady deflection under a constant 10 N push grows 4×.

    K = ω² M(q_d), so the deflection q − q_d = K⁻¹ Jᵀ F scales with 1/ω² (4× for half the frequency) while
    the push is small; 4 ± 5 % allows for the change of Jᵀ over the deflection (< 0.1 rad).
    """
    loop = _loop_in(state, model)
    start = loop.positions[-1] if loop.positions else model.frame_pose(loop.q)[1]
    start = model.frame_pose(loop.q)[1]
    loop.external_force = np.array([0.0, 10.0, 0.0])
    loop.run(1500)
    first = np.linalg.norm(model.frame_pose(loop.q)[1] - start)
    _apply(loop, "hold_frequency_hz", 2.5)
    loop.run(2000)
    second = np.linalg.norm(model.frame_pose(loop.q)[1] - start)
    assert first > 1e-4, first
    assert second / first == pytest.approx(4.0, rel=0.05)
