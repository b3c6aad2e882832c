"""The parameter schema of ``lwr_sim`` and the configurations built from it (ROS-free)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dcreact_ros.commands import check_command_joints, command_params
from dcreact_ros.schema import (
    Param,
    ParameterError,
    Schema,
    cpu_latency_param,
    diagnostics_rate_param,
    idle_poll_param,
    realtime_priority_param,
    robot_model_params,
)
from sim_bridge.defaults import DEFAULT_Q0, TYPICAL_FRICTION_SCALE
from sim_bridge.faults import CORRUPT_KINDS, FaultConfig
from sim_bridge.stepper import StepperConfig

__all__ = ["SCHEMA", "fault_config", "stepper_config"]


def fault_config(values: Mapping[str, Any]) -> FaultConfig:
    return FaultConfig(
        drop_probability=values["fault_drop_probability"],
        delay_steps=values["fault_delay_steps"],
        stall_at_s=values["fault_stall_at_s"],
        stall_ms=values["fault_stall_ms"],
        corrupt_probability=values["fault_corrupt_probability"],
        corrupt_kind=values["fault_corrupt_kind"],
        corrupt_std=values["fault_corrupt_std"],
        corrupt_burst_steps=values["fault_corrupt_burst_steps"],
        reorder_probability=values["fault_reorder_probability"],
        seed=values["seed"],
    )


def stepper_config(values: Mapping[str, Any]) -> StepperConfig:
    return StepperConfig(
        lockstep=values["mode"] == "lockstep",
        rate_hz=values["rate_hz"],
        command_timeout_s=values["command_timeout_s"],
        watchdog_timeout_s=values["watchdog_timeout_s"],
        velocity_stop_factor=values["velocity_stop_factor"],
        pause_at_s=values["pause_at_s"],
        min_subscribers=values["min_subscribers"],
        # ros2_control's commands: no stamp to match, and the last one holds for ever (no watchdog).
        keep_last_command=values["command_format"] == "float64_multiarray",
        stamped_commands=values["command_format"] == "joint_state",
    )


def _check(values: Mapping[str, Any], model: Any) -> None:
    try:
        fault_config(values).check()
    except ValueError as exc:
        name, _, reason = str(exc).partition(": ")
        raise ParameterError(f"parameter 'fault_{name}': {reason}") from exc
    if values["command_format"] == "float64_multiarray" and values["mode"] == "lockstep":
        raise ParameterError(
            "parameter 'command_format': 'float64_multiarray' needs mode 'realtime' (a Float64MultiArray has no "
            "stamp, so lockstep cannot tell which state a command answers)"
        )
    check_command_joints(values, model)
    if model is not None:
        q0 = np.asarray(values["q0"], dtype=float)
        lo, hi = model.position_lower, model.position_upper
        bad = [i for i in range(len(q0)) if not lo[i] <= q0[i] <= hi[i]]
        if bad:
            raise ParameterError(
                "parameter 'q0' is outside the joint limits: "
                + ", ".join(f"joint {i + 1} = {q0[i]:g} not in [{lo[i]:g}, {hi[i]:g}]" for i in bad)
            )


SCHEMA = Schema(
    "lwr_sim",
    [
        Param(
            "mode",
            "lockstep",
            "stepping: 'lockstep' = one step per command stamped with the last published state (deterministic); "
            "'realtime' = a wall-clock timer at rate_hz with the newest command",
            choices=("lockstep", "realtime"),
            read_only=True,
        ),
        Param(
            "rate_hz",
            1000.0,
            "simulation rate: the time step is 1/rate_hz",
            unit="Hz",
            min=100.0,
            max=10000.0,
            read_only=True,
        ),
        Param(
            "q0", list(DEFAULT_Q0), "initial and ~/reset configuration, within the joint limits", unit="rad", length=7
        ),
        Param(
            "gravity_compensation",
            True,
            "add the hardware's gravity compensation g(q) to /torque_command, as the LWR's FRI torque mode does",
        ),
        Param(
            "command_timeout_s",
            2.0,
            "lockstep: wall time without the command for the newest state after which the commander counts as "
            "lost (an error: the simulator then runs at rate_hz without commands, the watchdog holding the arm, "
            "until one arrives); never a reason to step early",
            unit="s",
            min=0.001,
            max=3600.0,
        ),
        Param(
            "velocity_stop_factor",
            1.2,
            "safety stop (brakes, latched until ~/reset) when a joint speed exceeds this factor × its URDF velocity "
            "limit, like the LWR's own speed monitoring; 0 = off",
            unit="1",
            min=0.0,
            max=100.0,
        ),
        Param(
            "min_subscribers",
            0,
            "do not start before this many readers of /joint_states are matched (e.g. the suite plus a recorder)",
            min=0,
            max=100,
            read_only=True,
        ),
        Param(
            "watchdog_timeout_s",
            0.005,
            "simulated time without a valid command after which the robot is held, brakes-like",
            unit="s",
            min=0.0,
            exclusive_min=True,
            max=10.0,
        ),
        *robot_model_params("the simulated robot"),
        *command_params(
            "format of the torque command taken: 'joint_state' (sensor_msgs/JointState, read by name; lockstep "
            "matches its stamp; without a valid one for watchdog_timeout_s the watchdog holds the arm) or "
            "'float64_multiarray' (std_msgs/Float64MultiArray, data in command_joints order, no stamp, as a "
            "ros2_control effort forward_command_controller takes it; needs mode 'realtime': the newest command "
            "at each tick, and like ros2_control the last command is applied for ever when commands stop, no "
            "watchdog hold; a tick without a new command counts as missed and late, no latency is recorded)",
            "float64_multiarray: the joint of each entry of data, a permutation of the URDF's actuated joints; "
            "[] = the URDF's order (a joint_state command is read by name)",
        ),
        Param("gui", False, "open the PyBullet GUI instead of running headless", read_only=True),
        Param(
            "obstacles",
            "",
            "YAML list of obstacles in world axes [m, rad, kg]: {type: box, size, position, rpy, mass (0 = fixed), "
            "friction}, {type: table, size: [x, y], height, position: [x, y]}, {type: floor, height}",
            read_only=True,
        ),
        Param(
            "scenario_file",
            "",
            "YAML file with optional 'obstacles' and 'push_schedule' lists (same entries); '' = none",
            read_only=True,
        ),
        Param(
            "push_schedule",
            "",
            "YAML list of scripted pushes {start_s, end_s [s, sim time], link, force [N], torque [Nm]}, world axes, "
            "at the link origin",
            read_only=True,
        ),
        Param(
            "model_error",
            0.0,
            "relative difference of the simulated robot's link masses, inertias and COMs from the URDF (seeded); "
            "0 = exact",
            unit="1",
            min=0.0,
            max=0.5,
            read_only=True,
        ),
        Param(
            "friction_scale",
            0.0,
            "residual link-side joint friction as a fraction of the Jubien 2014 Coulomb/viscous values; 0 = none, "
            f"{TYPICAL_FRICTION_SCALE:g} is representative of the LWR's torque loop",
            unit="1",
            min=0.0,
            max=1.0,
            read_only=True,
        ),
        Param(
            "friction_error",
            0.0,
            "each joint's friction is the scaled Jubien value × (1 + friction_error·u), u uniform in [−1, 1] per "
            "joint, seeded by 'seed': a controller's friction compensation from the same values is then off by up "
            "to this fraction, as it would be on a real arm; 0 = exactly the scaled values",
            unit="1",
            min=0.0,
            max=0.5,
            read_only=True,
        ),
        Param(
            "noise_q_std", 0.0, "std of Gaussian noise on the measured joint positions", unit="rad", min=0.0, max=1.0
        ),
        Param(
            "noise_dq_std",
            0.0,
            "std of Gaussian noise on the measured joint velocities",
            unit="rad/s",
            min=0.0,
            max=10.0,
        ),
        Param(
            "noise_tau_std", 0.0, "std of Gaussian noise on the measured joint torques", unit="Nm", min=0.0, max=100.0
        ),
        Param(
            "command_delay_steps",
            0,
            "steps between a command's arrival and its effect",
            unit="steps",
            min=0,
            max=1000,
            read_only=True,
        ),
        Param(
            "seed",
            0,
            "seed of the model error, the noise and the faults (independent streams)",
            min=0,
            max=2**31 - 1,
            read_only=True,
        ),
        Param(
            "fault_drop_probability",
            0.0,
            "probability that a /joint_states sample is dropped",
            unit="1",
            min=0.0,
            max=1.0,
        ),
        Param(
            "fault_delay_steps",
            0,
            "/joint_states carries the state of this many steps earlier",
            unit="steps",
            min=0,
            max=1000,
        ),
        Param(
            "fault_stall_at_s",
            -1.0,
            "simulated time at which the simulator stalls once; negative = never",
            unit="s",
            min=-1.0e6,
            max=1.0e6,
        ),
        Param("fault_stall_ms", 0.0, "length of that stall (wall time)", unit="ms", min=0.0, max=60000.0),
        Param(
            "fault_corrupt_probability",
            0.0,
            "probability that a burst of corrupted /joint_states samples starts",
            unit="1",
            min=0.0,
            max=1.0,
        ),
        Param(
            "fault_corrupt_kind",
            "nan",
            "corruption: 'nan' = one joint's values NaN, 'noise' = Gaussian noise of fault_corrupt_std",
            choices=CORRUPT_KINDS,
        ),
        Param(
            "fault_corrupt_std",
            0.1,
            "std of the 'noise' corruption",
            unit="rad, rad/s, Nm",
            min=0.0,
            max=100.0,
        ),
        Param(
            "fault_corrupt_burst_steps",
            1,
            "length of a corruption burst",
            unit="samples",
            min=1,
            max=100000,
        ),
        Param(
            "fault_reorder_probability",
            0.0,
            "probability that a sample is held back and published after the next one",
            unit="1",
            min=0.0,
            max=1.0,
        ),
        Param(
            "pause_at_s",
            -1.0,
            "simulated time at which the simulator stops stepping and holds its last published state, e.g. the end "
            "of a study, so that stopping the nodes afterwards changes nothing; negative = never",
            unit="s",
            min=-1.0e6,
            max=1.0e6,
        ),
        realtime_priority_param(),
        cpu_latency_param(),
        idle_poll_param(),
        diagnostics_rate_param(1.0),
    ],
    _check,
    title="PyBullet fake of the KUKA LWR IV+ in FRI joint-torque mode.",
)
