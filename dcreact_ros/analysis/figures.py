"""Figures in the style of the paper's Figs. 2–9: stacked panels over time, strategies overlaid by line style.

Every plot function takes one or more :class:`~dcreact_ros.analysis.metrics.RunAnalysis`
(and optionally the time range (t0, t1) [s] to show) and returns a
:class:`matplotlib.figure.Figure`, built without pyplot and rendered by Agg, so that no
display and no global state is involved. The plotted arrays are the analysis' own,
unsampled, so that a test can read them back from the figure's ``Line2D`` objects:
data lines have the gid ``"data"`` and the run's label, the trigger and detection
markers the gids ``"trigger"`` and ``"detection"``.

Line styles follow the paper: dashed = ``projected`` (6), solid = ``unprojected`` (9),
dotted = ``reflex`` (10); dash-dot = ``projected_exact``, dash-dot-dot =
``zero_gravity``, long dashes = ``stop``; solid for a run without a reaction. Each run
also has its own colour.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from dcreact_ros.analysis.metrics import RunAnalysis

__all__ = [
    "FIGURE_FILES",
    "STRATEGY_STYLES",
    "plot_acceleration",
    "plot_angular_acceleration",
    "plot_position",
    "plot_residual",
    "plot_torque",
    "save_figures",
]

#: Line style per strategy (matplotlib dash patterns).
STRATEGY_STYLES: dict[str | None, object] = {
    "projected": "--",
    "unprojected": "-",
    "reflex": ":",
    "projected_exact": "-.",
    "zero_gravity": (0, (6, 2, 1.5, 2, 1.5, 2)),
    "stop": (0, (12, 4)),
    None: "-",
}
_TRIGGER_STYLE = {"color": "0.35", "linestyle": (0, (1, 1)), "linewidth": 0.9}
_DETECTION_STYLE = {"color": "tab:red", "linestyle": (0, (4, 1, 1, 1)), "linewidth": 0.9}
_LIMIT_STYLE = {"color": "tab:red", "linestyle": "--", "linewidth": 0.8}
_DPI = 120


def _labels(analyses: Sequence[RunAnalysis]) -> list[str]:
    """Legend labels: the strategy, with the run's name when two runs share one."""
    base = [a.label for a in analyses]
    return [f"{b} ({a.run.name})" if base.count(b) > 1 else b for a, b in zip(analyses, base, strict=True)]


def _style(analysis: RunAnalysis) -> object:
    return STRATEGY_STYLES.get(analysis.strategy, "-")


def _figure(rows: int, height: float) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(7.5, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _mark_times(axes: Sequence[Axes], analyses: Sequence[RunAnalysis]) -> None:
    """Vertical lines at every distinct trigger (switch) and detection time, labelled once."""
    triggers = sorted({t for a in analyses if (t := a.trigger_time_s) is not None})
    detections = sorted({t for a in analyses if (t := a.detection_time_s) is not None})
    for ax_index, ax in enumerate(axes):
        for i, t in enumerate(triggers):
            label = "trigger (switch)" if ax_index == 0 and i == 0 else "_nolegend_"
            ax.axvline(t, label=label, gid="trigger", **_TRIGGER_STYLE)
        for i, t in enumerate(detections):
            label = "collision detected" if ax_index == 0 and i == 0 else "_nolegend_"
            ax.axvline(t, label=label, gid="detection", **_DETECTION_STYLE)


def _axis_names(analyses: Sequence[RunAnalysis]) -> tuple[tuple[str, str, str], str]:
    """Frame axis names and frame of the panels: the runs' own when they agree, else the generic d, u, w."""
    first = analyses[0].basis
    if all(a.basis.axes == first.axes and a.basis.frame == first.frame for a in analyses):
        return first.axes, first.frame
    return ("d", "u", "w"), "reaction basis"


TimeRange = tuple[float, float] | None


def _finish(
    fig: Figure, axes: Sequence[Axes], title: str, analyses: Sequence[RunAnalysis], time_range: TimeRange
) -> Figure:
    _mark_times(axes, analyses)
    if time_range is not None:
        axes[0].set_xlim(*time_range)  # shared by every panel; the lines keep all their data
    for ax in axes:
        ax.grid(True, linewidth=0.4, alpha=0.5)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(loc="best", fontsize="small")
    fig.suptitle(title, fontsize="medium")
    return fig


def _three_panels(
    analyses: Sequence[RunAnalysis], attribute: str, symbol: str, unit: str, title: str, time_range: TimeRange
) -> Figure:
    if not analyses:
        raise ValueError("nothing to plot: no analysis given")
    fig, axes = _figure(3, 7.5)
    names, frame = _axis_names(analyses)
    for a, label in zip(analyses, _labels(analyses), strict=True):
        values = getattr(a, attribute)
        for i, ax in enumerate(axes):
            ax.plot(a.run.t, values[:, i], linestyle=_style(a), linewidth=1.2, label=label, gid="data")
    for ax, name in zip(axes, names, strict=True):
        ax.set_ylabel(symbol.format(name) + f" ({frame}) [{unit}]")
    return _finish(fig, axes, title, analyses, time_range)


def plot_acceleration(analyses: Sequence[RunAnalysis], time_range: TimeRange = None) -> Figure:
    """Linear flange acceleration along the three basis axes (the paper's Figs. 2, 4, 7, 8), [m/s²]."""
    return _three_panels(
        analyses,
        "acceleration",
        r"$\ddot{{{}}}$",
        "m/s$^2$",
        "Linear acceleration of the end effector (J q̈ + J̇q̇)",
        time_range,
    )


def plot_position(analyses: Sequence[RunAnalysis], time_range: TimeRange = None) -> Figure:
    """Flange displacement from its position at the switch along the basis axes (Figs. 3, 5, 6, 9), [m]."""
    return _three_panels(
        analyses,
        "displacement",
        r"$\Delta {}$",
        "m",
        "Position of the end effector relative to the switch",
        time_range,
    )


def plot_angular_acceleration(analyses: Sequence[RunAnalysis], time_range: TimeRange = None) -> Figure:
    """Angular flange acceleration about the basis axes (the lower half of Fig. 2), [rad/s²]."""
    return _three_panels(
        analyses,
        "angular_acceleration",
        r"$\dot{{\omega}}_{{{}}}$",
        "rad/s$^2$",
        "Angular acceleration of the end effector",
        time_range,
    )


def _joint_panels(analyses: Sequence[RunAnalysis], height: float = 11.0) -> tuple[Figure, list[Axes]]:
    if not analyses:
        raise ValueError("nothing to plot: no analysis given")
    return _figure(len(analyses[0].joint_names), height)


def plot_residual(analyses: Sequence[RunAnalysis], time_range: TimeRange = None) -> Figure:
    """Observer residual r_j per joint against ±r_limit,j, with the collision events marked, [Nm]."""
    fig, axes = _joint_panels(analyses)
    first = analyses[0]
    for a, label in zip(analyses, _labels(analyses), strict=True):
        for j, ax in enumerate(axes):
            ax.plot(a.run.residual_t, a.residual[:, j], linestyle=_style(a), linewidth=1.0, label=label, gid="data")
        for event in a.run.events:
            for joint, value in zip(event.joints, event.residuals, strict=False):
                if joint in a.joint_names:
                    axes[a.joint_names.index(joint)].plot(
                        [event.time_s], [value], "x", color="tab:red", markersize=6, gid="event"
                    )
    for j, ax in enumerate(axes):
        limit = float(first.thresholds[j])
        ax.axhline(limit, label="±threshold" if j == 0 else "_nolegend_", gid="threshold", **_LIMIT_STYLE)
        ax.axhline(-limit, label="_nolegend_", gid="threshold", **_LIMIT_STYLE)
        ax.set_ylabel(f"$r_{j + 1}$ [Nm]")
    title = f"Observer residual per joint (thresholds: {first.run.thresholds_source})"
    return _finish(fig, axes, title, analyses, time_range)


def plot_torque(analyses: Sequence[RunAnalysis], time_range: TimeRange = None) -> Figure:
    """Commanded torque (on top of gravity compensation) over the joint's limit, τ_j/τ_max,j, against ±1."""
    fig, axes = _joint_panels(analyses)
    for a, label in zip(analyses, _labels(analyses), strict=True):
        for j, ax in enumerate(axes):
            ax.plot(a.run.command_t, a.torque_ratio[:, j], linestyle=_style(a), linewidth=1.0, label=label, gid="data")
    for j, ax in enumerate(axes):
        ax.axhline(1.0, label="±limit" if j == 0 else "_nolegend_", gid="limit", **_LIMIT_STYLE)
        ax.axhline(-1.0, label="_nolegend_", gid="limit", **_LIMIT_STYLE)
        ax.set_ylabel(rf"$\tau_{j + 1}/\tau_{{\max,{j + 1}}}$ [1]")
    return _finish(fig, axes, "Commanded joint torque relative to the limits", analyses, time_range)


#: File name of each figure in the output directory, and its plot function.
FIGURE_FILES = {
    "acceleration.png": plot_acceleration,
    "position.png": plot_position,
    "angular_acceleration.png": plot_angular_acceleration,
    "residual.png": plot_residual,
    "torque.png": plot_torque,
}


def save_figures(analyses: Sequence[RunAnalysis], out_dir: str | Path, time_range: TimeRange = None) -> dict[str, Path]:
    """Draw every figure of :data:`FIGURE_FILES` for ``analyses`` (overlaid) into ``out_dir``.

    ``time_range`` (t0, t1) [s] limits the time axis shown (the paper's figures show the
    reaction, not the whole record); by default the whole record.

    Returns
    -------
    dict of str to Path
        The PNG written for each file name.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for name, plot in FIGURE_FILES.items():
        fig = plot(analyses, time_range)
        path = out / name
        fig.savefig(path, dpi=_DPI)
        written[name] = path
    return written
