"""Analysis of recorded runs (rosbag2 MCAP bags), without ROS: arrays, flange kinematics, metrics, figures, report.

Typical use (what ``dcreact analyze`` does)::

    from dcreact_ros.analysis import analyze_run, load_run, plot_position
    from dcreact_ros.core.model import RobotModel
    from dcreact_ros.resources import urdf_path

    model = RobotModel.from_urdf(urdf_path())
    analysis = analyze_run(load_run("out/sim_sec4/projected/bag"), model)
    analysis.metrics                       # one run of metrics.json (interfaces.md)
    plot_position([analysis]).savefig("position.png")

- :mod:`~dcreact_ros.analysis.data`: :func:`load_run` → :class:`RunData` (header stamps, joint order of the URDF).
- :mod:`~dcreact_ros.analysis.kinematics`: the q̈ estimate and J q̈ + J̇q̇ of the flange.
- :mod:`~dcreact_ros.analysis.metrics`: :func:`compute_metrics`, :func:`analyze_run`, :func:`compute_extras`.
- :mod:`~dcreact_ros.analysis.figures`: the paper-style figures (matplotlib Figures, Agg).
- :mod:`~dcreact_ros.analysis.report`: :func:`analyze_bags` writes metrics.json, extras.json, PNGs, report.md.

Importing it never imports rclpy or ROS message packages. The names below are loaded on
first use, so that importing one submodule (e.g. by the ``dcreact`` CLI) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "data": (
        "ANALYSIS_TOPICS",
        "JOINT_NAMES",
        "AnalysisError",
        "CollisionEvent",
        "RunData",
        "StateChange",
        "load_run",
        "parse_thresholds",
        "stamps_to_seconds",
    ),
    "figures": (
        "FIGURE_FILES",
        "STRATEGY_STYLES",
        "plot_acceleration",
        "plot_angular_acceleration",
        "plot_position",
        "plot_residual",
        "plot_torque",
        "save_figures",
    ),
    "kinematics": ("DEFAULT_WINDOW", "FlangeKinematics", "flange_kinematics", "joint_acceleration", "rotation_angle"),
    "metrics": (
        "METRIC_KEYS",
        "ReactionBasis",
        "RunAnalysis",
        "analyze_run",
        "compute_extras",
        "compute_metrics",
        "metrics_document",
    ),
    "report": ("AnalysisResult", "analyze_bags", "format_summary", "write_report"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_MODULE_OF)


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
