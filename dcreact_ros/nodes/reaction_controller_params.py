"""The parameter schema of ``reaction_controller`` and the core configuration built from it (ROS-free)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dcreact_ros.commands import check_command_joints, command_params
from dcreact_ros.core.controller import ControllerConfig, ReactionConfig, check_config
from dcreact_ros.core.impedance import ImpedanceGains, TargetRamp
from dcreact_ros.core.profiles import PROFILES
from dcreact_ros.core.reaction import STRATEGIES
from dcreact_ros.gate import PlausibleBounds, SupervisionConfig
from dcreact_ros.nodes.friction_params import friction_model, friction_params
from dcreact_ros.schema import (
    Param,
    Schema,
    built_config_check,
    cpu_latency_param,
    diagnostics_rate_param,
    idle_poll_param,
    realtime_priority_param,
    robot_description_params,
    robot_model_params,
)

__all__ = ["SCHEMA", "SUPERVISION_PERIOD_S", "controller_config", "plausible_bounds", "supervision_config"]

#: Period of the checks of the input streams [s, wall time].
SUPERVISION_PERIOD_S = 0.02

_COMMAND = command_params(
    "format of the torque command: 'joint_state' (sensor_msgs/JointState, names and effort, stamped with the "
    "state it answers; in FAULT nothing is published, so the hardware's watchdog holds the arm) or "
    "'float64_multiarray' (std_msgs/Float64MultiArray, data = the torques in command_joints order, no stamp: the "
    "commands of a ros2_control effort forward_command_controller, which applies the last one for ever; so on "
    "entering FAULT one zero-torque command, a float in the hardware's gravity compensation, is published before "
    "falling silent)",
    "order of the joints in the command, a permutation of the URDF's actuated joints; [] = the URDF's order",
)
_GRAVITY = Param(
    "hardware_gravity_compensation",
    True,
    "whether the hardware adds g(q) to the command itself (the LWR's FRI, Franka); false: the controller adds "
    "it (a Gazebo or MuJoCo ros2_control robot), and its safe command on FAULT in float64_multiarray is g(q) "
    "of the last state instead of zero. The observer needs no such setting: it reads the total joint torque",
    read_only=True,
)

_AUTOSTART = Param(
    "autostart",
    True,
    "configure and activate the lifecycle node at start (as a plain node); false: it waits unconfigured for "
    "~/change_state (configure, then activate)",
    read_only=True,
)

_REACTION = [
    Param("strategy", "projected", "reaction law (takes effect at the next reaction)", choices=STRATEGIES),
    Param(
        "a_des0",
        30.0,
        "initial (largest) desired acceleration a_des,0 along the direction",
        unit="m/s²",
        min=0.0,
        exclusive_min=True,
        max=1000.0,
    ),
    Param(
        "direction",
        [0.0, 0.0, 0.0],
        "reaction direction in direction_frame axes; [0, 0, 0] = not set (then away from the estimated contact force)",
        length=3,
    ),
    Param(
        "direction_frame",
        "",
        "URDF frame of the direction parameter, taken at the switch ('' = ee_frame: x at the end effector; the "
        "base_frame: the base's axes); must be a frame of the URDF",
    ),
    Param(
        "retreat_distance",
        0.2,
        "distance to retreat along the direction before coming to rest",
        unit="m",
        min=0.0,
        exclusive_min=True,
        max=2.0,
    ),
    Param(
        "profile",
        "retreat",
        "a_des profile: 'retreat' (a_des0 first, then a braking curve to rest at retreat_distance under the "
        "speed cap max_speed), 'linear' (a_des falls linearly with the travel from a_des0 to 0 at "
        "retreat_distance), 'pulse' (a_des0 for pulse_duration_s, then 0); after linear and pulse the arm is "
        "brought to rest as after any reaction",
        choices=PROFILES,
    ),
    Param(
        "pulse_duration_s",
        0.05,
        "length of the 'pulse' profile (time of the state stamps)",
        unit="s",
        min=0.0,
        exclusive_min=True,
        max=100.0,
    ),
    Param(
        "max_speed",
        0.4,
        "speed cap of the retreat along the direction",
        unit="m/s",
        min=0.0,
        exclusive_min=True,
        max=5.0,
    ),
    Param(
        "braking",
        5.0,
        "deceleration of the retreat's braking curve",
        unit="m/s²",
        min=0.0,
        exclusive_min=True,
        max=1000.0,
    ),
    Param(
        "torque_fraction",
        0.0,
        "if > 0: scale a_des0 at the switch so the largest |τ_j|/τ_max,j reaches this fraction (paper Sec. III); "
        "0 = use a_des0",
        unit="1",
        min=0.0,
        max=1.0,
    ),
    Param(
        "k_reflex",
        [4.0] * 7,
        "reflex gains K_reflex per joint (eq. 10, τ = K_reflex r)",
        unit="1",
        length=7,
        min=0.0,
        max=100.0,
    ),
    Param(
        "reaction_timeout_s",
        3.0,
        "longest reaction; the length of a reflex, stop or zero_gravity reaction (time of the state stamps)",
        unit="s",
        min=0.0,
        exclusive_min=True,
        max=1.0e6,
    ),
    Param(
        "post_reaction",
        "hold",
        "after the reaction: 'hold' the final pose or 'zero_gravity'",
        choices=("hold", "zero_gravity"),
    ),
    Param(
        "drift_frequency_hz",
        15.0,
        "projected_exact: frequency of the feedback on the drift of the five constrained directions",
        unit="Hz",
        min=0.0,
        exclusive_min=True,
        max=100.0,
    ),
    Param(
        "drift_damping_ratio",
        1.0,
        "projected_exact: damping ratio of that feedback",
        unit="1",
        min=0.0,
        exclusive_min=True,
        max=10.0,
    ),
    Param(
        "nullspace_damping",
        20.0,
        "projected_exact: damping rate of the null-space motion",
        unit="1/s",
        min=0.0,
        max=500.0,
    ),
    Param(
        "stop_frequency_hz",
        8.0,
        "stop: closed-loop frequency of the hold",
        unit="Hz",
        min=0.0,
        exclusive_min=True,
        max=50.0,
    ),
    Param("trigger_on_collision", True, "start a reaction on a rising edge of /collision/detected"),
    Param(
        "trigger_at_s",
        -1.0,
        "scripted trigger: start a reaction at the first state stamped at or after this time (once; the paper's "
        "'triggered automatically at t = 0.1 s'); negative = off",
        unit="s",
        min=-1.0e6,
        max=1.0e6,
    ),
]

_BEFORE = [
    Param(
        "initial_mode",
        "hold",
        "before a reaction: 'hold' (PD+ at the configuration) or 'impedance' (Cartesian impedance of the "
        "flange); applies at start and after ~/reset",
        choices=("hold", "impedance"),
    ),
    Param(
        "hold_frequency_hz",
        5.0,
        "PD+ hold (before and after a reaction): closed-loop frequency, gains scaled by M(q)",
        unit="Hz",
        min=0.0,
        exclusive_min=True,
        max=50.0,
    ),
    Param("hold_damping_ratio", 1.0, "PD+ hold: damping ratio", unit="1", min=0.0, exclusive_min=True, max=10.0),
    Param(
        "impedance_translational_stiffness",
        [800.0] * 3,
        "Cartesian stiffness along x, y, z",
        unit="N/m",
        length=3,
        min=0.0,
        exclusive_min=True,
        max=20000.0,
    ),
    Param(
        "impedance_rotational_stiffness",
        [10.0] * 3,
        "rotational stiffness about x, y, z",
        unit="Nm/rad",
        length=3,
        min=0.0,
        exclusive_min=True,
        max=300.0,
    ),
    Param(
        "impedance_damping_ratio",
        0.9,
        "Cartesian damping ratio (factorisation design)",
        unit="1",
        min=0.0,
        exclusive_min=True,
        max=10.0,
    ),
    Param(
        "impedance_nullspace_frequency_hz",
        2.0,
        "null-space hold frequency",
        unit="Hz",
        min=0.0,
        exclusive_min=True,
        max=20.0,
    ),
    Param(
        "trajectory_velocity",
        [0.0, 0.0, 0.0],
        "scripted motion: velocity of the impedance set-point from the start pose, base axes (the run's start: "
        "not a run-time setting)",
        unit="m/s",
        length=3,
        min=-2.0,
        max=2.0,
        read_only=True,
    ),
    Param(
        "trajectory_start_s",
        0.0,
        "scripted motion: start (time of the state stamps)",
        unit="s",
        min=0.0,
        max=1.0e6,
        read_only=True,
    ),
    Param(
        "trajectory_duration_s",
        0.0,
        "scripted motion: duration; 0 = no scripted motion",
        unit="s",
        min=0.0,
        max=1.0e6,
        read_only=True,
    ),
]

_SUPERVISION = [
    Param("rate_limit", 5.0e4, "largest torque change", unit="Nm/s", min=0.0, exclusive_min=True, max=1.0e9),
    Param(
        "limit_fraction",
        1.0,
        "commands stay within this fraction of the URDF effort limits",
        unit="1",
        min=0.0,
        exclusive_min=True,
        max=1.0,
    ),
    Param(
        "speed_guard_fraction",
        1.1,
        "a reaction ends, and the arm is held, when a joint speed exceeds this fraction of its URDF limit "
        "(before the hardware's own speed monitoring stops it); 0 = off",
        unit="1",
        min=0.0,
        max=10.0,
    ),
    Param(
        "plausible_position_margin",
        0.2,
        "a joint state more than this far outside the URDF position limits is implausible: rejected, counted",
        unit="rad",
        min=0.0,
        max=10.0,
    ),
    Param(
        "plausible_speed_factor",
        3.0,
        "a joint state faster than this factor × the URDF speed limits is implausible: rejected, counted",
        unit="1",
        min=1.0,
        max=100.0,
    ),
    Param(
        "state_timeout_s",
        0.5,
        "FAULT after this long without a valid joint state, once the states' stamps have advanced (wall time)",
        unit="s",
        min=0.001,
        max=1.0e4,
    ),
    Param(
        "startup_state_timeout_s",
        3.0,
        "FAULT after this long without a valid joint state while the source has not started (every state so far "
        "has one stamp, e.g. lwr_sim re-publishing its first state while it waits for its readers); the larger "
        "of this and state_timeout_s applies (wall time)",
        unit="s",
        min=0.001,
        max=1.0e4,
    ),
    Param(
        "observer_timeout_s",
        0.5,
        "FAULT when, once the observer was seen, its residuals lag the states without progress for this long "
        "(wall time)",
        unit="s",
        min=0.001,
        max=1.0e4,
    ),
    Param(
        "observer_max_delay_s",
        0.0,
        "FAULT when a residual comes more than this long after its state, although the residuals progress (wall "
        "time, both as this node took them; 0 = off: with the priority option a normal-priority observer fell 0.5 s "
        "behind within the first second of a real-time run on a 2-core machine, and its delay is in the status)",
        unit="s",
        min=0.0,
        max=1.0e4,
    ),
    Param("require_observer", True, "FAULT when the observer's residuals stop"),
    Param(
        "require_monitor",
        True,
        "FAULT when the collision monitor's liveliness is lost, once it has stayed lost for 0.15 s of supervision "
        "checks that were not stalls of this process",
    ),
    realtime_priority_param(),
    cpu_latency_param(),
    idle_poll_param(),
    diagnostics_rate_param(2.0),
]


def controller_config(values: Mapping[str, Any]) -> ControllerConfig:
    """The core's configuration from validated parameter values (raises ValueError naming the problem)."""
    v = values
    ramp = TargetRamp(np.array(v["trajectory_velocity"]), v["trajectory_start_s"], v["trajectory_duration_s"])
    return ControllerConfig(
        initial_mode=v["initial_mode"],
        hold_frequency_hz=v["hold_frequency_hz"],
        hold_damping_ratio=v["hold_damping_ratio"],
        impedance=ImpedanceGains(
            translational_stiffness=tuple(v["impedance_translational_stiffness"]),
            rotational_stiffness=tuple(v["impedance_rotational_stiffness"]),
            damping_ratio=v["impedance_damping_ratio"],
            nullspace_frequency_hz=v["impedance_nullspace_frequency_hz"],
        ),
        ramp=ramp if ramp.active else None,
        reaction=ReactionConfig(
            strategy=v["strategy"],
            a_des0=v["a_des0"],
            retreat_distance=v["retreat_distance"],
            max_speed=v["max_speed"],
            braking=v["braking"],
            torque_fraction=v["torque_fraction"],
            k_reflex=tuple(v["k_reflex"]),
            reaction_timeout_s=v["reaction_timeout_s"],
            drift_frequency_hz=v["drift_frequency_hz"],
            drift_damping_ratio=v["drift_damping_ratio"],
            nullspace_damping=v["nullspace_damping"],
            stop_frequency_hz=v["stop_frequency_hz"],
            post_reaction=v["post_reaction"],
            profile=v["profile"],
            pulse_duration_s=v["pulse_duration_s"],
            direction=tuple(v["direction"]),
            direction_frame=v["direction_frame"],
        ),
        rate_limit=v["rate_limit"],
        limit_fraction=v["limit_fraction"],
        speed_guard=v["speed_guard_fraction"],
        trigger_on_collision=v["trigger_on_collision"],
        trigger_at_s=v["trigger_at_s"],
        # A forward command controller applies the last command for ever: the core hands out one zero torque.
        zero_torque_on_fault=v["command_format"] == "float64_multiarray",
        add_gravity=not v["hardware_gravity_compensation"],
        friction=friction_model(v),
    )


def supervision_config(values: Mapping[str, Any]) -> SupervisionConfig:
    return SupervisionConfig(
        state_timeout_s=values["state_timeout_s"],
        startup_state_timeout_s=values["startup_state_timeout_s"],
        observer_timeout_s=values["observer_timeout_s"],
        observer_max_delay_s=values["observer_max_delay_s"],
        require_observer=values["require_observer"],
        require_monitor=values["require_monitor"],
        self_stall_s=5 * SUPERVISION_PERIOD_S,
    )


def plausible_bounds(values: Mapping[str, Any], model: Any) -> PlausibleBounds:
    return PlausibleBounds.from_limits(
        model.position_lower,
        model.position_upper,
        model.velocity_limit,
        values["plausible_position_margin"],
        values["plausible_speed_factor"],
    )


_config_check = built_config_check("reaction_controller", controller_config, check_config)


def _check(values: Mapping[str, Any], model: Any) -> None:
    # With the model, the checks that need the robot (the direction's frame, the command's joints) run too.
    _config_check(values, model)
    check_command_joints(values, model)


SCHEMA = Schema(
    "reaction_controller",
    [
        *robot_model_params(),
        *robot_description_params(),
        _AUTOSTART,
        *_COMMAND,
        _GRAVITY,
        *friction_params(),
        *_REACTION,
        *_BEFORE,
        *_SUPERVISION,
    ],
    _check,
    title="Switching reaction controller: hold / impedance → reaction → post-reaction.",
)
