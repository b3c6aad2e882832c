"""The parameter schema of ``collision_monitor`` and the core configuration built from it (ROS-free)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dcreact_ros.core.detection import PAPER_THRESHOLDS, DetectorConfig
from dcreact_ros.schema import (
    Param,
    Schema,
    built_config_check,
    diagnostics_rate_param,
    robot_description_params,
    robot_model_params,
)

__all__ = ["SCHEMA", "detector_config"]


def detector_config(values: Mapping[str, Any]) -> DetectorConfig:
    """The core's configuration from validated parameter values (raises ValueError naming the problem)."""
    return DetectorConfig(
        thresholds=tuple(values["thresholds"]),
        debounce_samples=values["debounce_samples"],
        proposal_factor=values["proposal_factor"],
        proposal_minimum=values["proposal_minimum"],
    )


SCHEMA = Schema(
    "collision_monitor",
    [
        Param(
            "thresholds",
            PAPER_THRESHOLDS.tolist(),
            "per-joint limits r_limit,j on |r_j| (the paper's 9, 9, 4, 4, 1.5, 1.5, 1.5)",
            unit="Nm",
            length=7,
            min=0.0,
            exclusive_min=True,
            max=1.0e4,
        ),
        Param(
            "debounce_samples",
            1,
            "consecutive samples a joint must stay over its limit before a collision is declared",
            min=1,
            max=1000,
        ),
        Param(
            "proposal_factor",
            3.0,
            "~/propose_thresholds: factor × max |r_j| of the collision-free run",
            unit="1",
            min=1.0,
            max=1000.0,
        ),
        Param("proposal_minimum", 0.1, "smallest threshold the proposal gives", unit="Nm", min=0.0, max=1.0e4),
        # The joints of the residuals are the URDF's (the monitor loads the model for their names only).
        *robot_model_params(),
        *robot_description_params(),
        diagnostics_rate_param(2.0),
    ],
    built_config_check("collision_monitor", detector_config),
    title="Collision monitor: |r_j| > r_limit,j → latched /collision/detected and one /collision/event.",
)
