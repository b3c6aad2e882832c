"""The parameter schema of ``momentum_observer`` and the core configuration built from it (ROS-free)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dcreact_ros.core.observer import ObserverConfig
from dcreact_ros.nodes.friction_params import friction_length_check, friction_model, friction_params
from dcreact_ros.schema import (
    Param,
    Schema,
    built_config_check,
    diagnostics_rate_param,
    robot_description_params,
    robot_model_params,
)

__all__ = ["BATCH_SPAN_STATES", "SCHEMA", "observer_config"]


def observer_config(values: Mapping[str, Any]) -> ObserverConfig:
    """The core's configuration from validated parameter values (raises ValueError naming the problem)."""
    return ObserverConfig(
        gains=tuple(values["gains"]),
        nominal_dt_s=values["nominal_dt_s"],
        reseed_gap_s=values["reseed_gap_s"],
        wrench_damping=values["wrench_damping"],
        friction=friction_model(values),
    )


def _one_gain_per_joint(model: Any, config: ObserverConfig) -> None:
    if len(config.gains) != model.n:
        raise ValueError(f"'gains' must have {model.n} values, one per joint, got {len(config.gains)}")
    friction_length_check(model, config.friction)


#: With ``max_residuals_per_batch``, a long batch publishes its newest residuals every this many states: at 1 kHz an
#: observer starved to a few per cent of a CPU then still publishes a residual every few tens of ms, well within
#: the controller's ``observer_timeout_s`` (0.5 s), while it catches up.
BATCH_SPAN_STATES = 20

SCHEMA = Schema(
    "momentum_observer",
    [
        Param(
            "gains",
            [50.0] * 7,
            "observer gains K_o per joint: r follows τ_ext with time constant 1/K_o (20 ms at 50)",
            unit="1/s",
            length=7,
            min=0.0,
            exclusive_min=True,
            max=1.0e5,
        ),
        Param(
            "nominal_dt_s",
            0.001,
            "nominal sample period; K_o·dt must be < 1 (the actual dt comes from the stamps)",
            unit="s",
            min=1e-5,
            max=0.1,
            read_only=True,
        ),
        Param(
            "reseed_gap_s",
            0.005,
            "a gap between states longer than this re-seeds the observer: keep it at most the hardware's command "
            "watchdog (lwr_sim watchdog_timeout_s, 5 ms), since in a longer gap the arm may have been braked and the "
            "torque applied in the gap is unknown (integrating it as the last sample's torque gives a false residual)",
            unit="s",
            min=0.0,
            exclusive_min=True,
            max=10.0,
        ),
        Param(
            "wrench_damping",
            0.01,
            "damping λ of the pseudo-inverse of Jᵀ for the flange wrench",
            unit="m or rad, as J",
            min=0.0,
            exclusive_min=True,
            max=1.0,
        ),
        Param(
            "max_residuals_per_batch",
            0,
            "when the observer takes several states at once (it was behind them), it integrates every one but "
            f"publishes the residuals and wrenches of only the newest this many of each run of {BATCH_SPAN_STATES} "
            "states, counting the others as skipped, so that it catches up instead of staying behind by its queue's "
            "depth (1 s at 1 kHz); only under the suite's own executor (WaitSetExecutor: it tells the observer where "
            "a batch ends), with any other every residual is published; 0 = publish every residual (lockstep "
            "studies, whose bags must not depend on the machine's load)",
            unit="states",
            min=0,
            max=BATCH_SPAN_STATES - 1,
            read_only=True,
        ),
        *friction_params(),
        *robot_model_params(),
        *robot_description_params(),
        diagnostics_rate_param(2.0),
    ],
    built_config_check("momentum_observer", observer_config, _one_gain_per_joint),
    title="Momentum observer (paper eq. 2): r ≈ τ_ext, and the flange wrench.",
)
