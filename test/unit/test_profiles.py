"""The a_des profiles of a reaction: retreat (ours), linear and pulse (the paper's sentence read literally)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.model import Q0_SIM

from dcreact_ros.core.controller import ControllerConfig, ControllerState, ReactionConfig, SwitchingController
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.profiles import LinearProfile, PulseProfile, make_profile


def test_linear_falls_with_the_travel_to_zero_at_the_distance() -> None:
    profile = LinearProfile(a_des0=30.0, retreat_distance=0.2)
    assert profile.a_des(0.0, 0.0) == 30.0
    assert profile.a_des(0.05, 1.0) == pytest.approx(22.5)
    assert profile.a_des(0.2, 2.0) == 0.0 and profile.a_des(0.3, 2.0) == 0.0 and profile.a_des(-0.1, 0.0) == 30.0
    assert not profile.finished(0.199, 2.0) and profile.finished(0.2, 2.0)


def test_pulse_holds_a_des0_for_its_duration() -> None:
    profile = PulseProfile(a_des0=30.0, pulse_duration_s=0.05)
    assert profile.a_des(0.0, 0.0, 0.0) == 30.0 and profile.a_des(0.1, 1.0, 0.049) == 30.0
    assert profile.a_des(0.1, 1.0, 0.05) == 0.0 and profile.finished(0.1, 1.0, 0.05)
    assert not profile.finished(10.0, 0.0, 0.049)  # the travel does not matter
    with pytest.raises(ValueError, match="unknown profile"):
        make_profile("ramp", 30.0, 0.2)
    with pytest.raises(ValueError, match="pulse_duration_s"):
        PulseProfile(a_des0=30.0, pulse_duration_s=0.0)


@pytest.mark.parametrize("profile", ["linear", "pulse"])
def test_a_reaction_ends_where_a_des_reaches_zero_and_the_arm_is_brought_to_rest(
    model: RobotModel, profile: str
) -> None:
    """On the rigid-body model: projected_exact along base x; the reaction ends at s = d (linear) or at
    t = pulse_duration_s (pulse), then the post-reaction hold brings the arm to rest."""
    from helpers.model import rollout

    reaction = ReactionConfig(
        strategy="projected_exact",
        a_des0=5.0,
        retreat_distance=0.05,
        profile=profile,
        pulse_duration_s=0.1,
        direction=(1.0, 0.0, 0.0),
        direction_frame="lwr_link_0",
    )
    controller = SwitchingController(model, ControllerConfig(reaction=reaction, trigger_at_s=0.01, speed_guard=0.0))
    run = rollout(model, Q0_SIM, lambda t, q, dq: controller.update(t, q, dq), duration=1.5, substeps=2)
    switch, end = (
        t for t, s in controller.transitions if s in (ControllerState.REACTION, ControllerState.POST_REACTION)
    )
    session = controller.session
    if profile == "linear":
        assert session.travel == pytest.approx(0.05, abs=0.005)  # a_des reached zero at the retreat distance
    else:
        assert end - switch == pytest.approx(0.1, abs=2e-3)
    assert np.abs(run["dq"][-1]).max() < 0.05  # brought to rest
