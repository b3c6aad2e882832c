"""The friction-compensation parameters the controller and the observer share (ROS-free).

The controller adds the friction to its command. The observer needs it only where the torque it reads
on /joint_states is the drives' torque before the friction (a simulator's applied effort): joint torque
sensors on the link side (the LWR's, lwr_sim's) measure after the friction, and there the observer must
not expect it. The parameters are read-only: they change at a restart.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dcreact_ros.core.friction import FrictionModel, jubien_friction
from dcreact_ros.schema import Param

__all__ = ["friction_length_check", "friction_model", "friction_params"]


def friction_params() -> list[Param]:
    """``friction_compensation``, its scale and its smoothing speed, with one set of defaults."""
    return [
        Param(
            "friction_compensation",
            False,
            "the joint friction for the measured joint speed. Controller: added to the command, for a robot with "
            "friction only (on a frictionless arm every compensation is an over-estimate that pushes along the "
            "motion). Observer: counted as the arm's own loss, only where /joint_states effort is the drives' "
            "torque before the friction; never with link-side joint torque sensors (the LWR's, lwr_sim's), "
            "which measure after it",
            read_only=True,
        ),
        Param(
            "friction_compensation_scale",
            0.04,
            "the friction expected, as a fraction of the Jubien 2014 Coulomb and viscous values of the LWR (the "
            "share its torque loop leaves on the link side); stay at or below the robot's true friction, since "
            "an over-estimate feeds energy in (lwr_sim's hardware-like runs have 0.05 ± friction_error)",
            unit="1",
            min=0.0,
            max=1.0,
            read_only=True,
        ),
        Param(
            "friction_smoothing_speed",
            0.02,
            "v_s of the Coulomb term Fs·tanh(q̇/v_s): zero at rest, the full Fs beyond a few v_s",
            unit="rad/s",
            min=1e-4,
            max=10.0,
            read_only=True,
        ),
    ]


def friction_model(values: Mapping[str, Any]) -> FrictionModel | None:
    """The friction model of validated values, or None when compensation is off."""
    if not values["friction_compensation"]:
        return None
    return jubien_friction(values["friction_compensation_scale"], values["friction_smoothing_speed"])


def friction_length_check(model: Any, friction: FrictionModel | None) -> None:
    """Raise ValueError when the friction values do not fit the arm (they are the LWR's 7 joints)."""
    if friction is not None and len(friction.coulomb_nm) != model.n:
        raise ValueError(
            f"'friction_compensation' uses the LWR's Jubien values for {len(friction.coulomb_nm)} joints; "
            f"the URDF has {model.n}"
        )
