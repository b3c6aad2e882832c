"""Figures: the plotted data are the metrics' data, paper-style labels and line styles, valid PNGs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.bags import SyntheticRun
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.image import imread
from matplotlib.lines import Line2D

from dcreact_ros.analysis.figures import (
    FIGURE_FILES,
    STRATEGY_STYLES,
    plot_acceleration,
    plot_angular_acceleration,
    plot_position,
    plot_residual,
    plot_torque,
    save_figures,
)
from dcreact_ros.analysis.metrics import RunAnalysis, analyze_run
from dcreact_ros.core.model import RobotModel


@pytest.fixture(scope="module")
def analysis(model: RobotModel, synthetic: SyntheticRun) -> RunAnalysis:
    return analyze_run(synthetic.run_data(name="exact"), model)


def data_lines(ax: Axes, label: str | None = None) -> list[Line2D]:
    return [ln for ln in ax.get_lines() if ln.get_gid() == "data" and (label is None or ln.get_label() == label)]


def one_line(ax: Axes, label: str) -> tuple[np.ndarray, np.ndarray]:
    (line,) = data_lines(ax, label)
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


def after_switch(x: np.ndarray, y: np.ndarray, t0: float) -> np.ndarray:
    return y[x >= t0 - 5e-7]


def markers(fig: Figure, gid: str) -> list[float]:
    return sorted({float(ln.get_xdata()[0]) for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == gid})


def test_position_figure_plots_the_travel_and_drift_of_the_metrics(analysis: RunAnalysis) -> None:
    fig = plot_position([analysis])
    m, t0 = analysis.metrics, analysis.metrics["trigger_time_s"]
    axes = fig.axes
    assert len(axes) == 3
    x, along = one_line(axes[0], "projected_exact")
    assert after_switch(x, along, t0).max() == m["travel_m"]
    for i in (1, 2):
        x, y = one_line(axes[i], "projected_exact")
        assert np.abs(after_switch(x, y, t0)).max() == m["off_axis_max_m"][i - 1]
    assert [ax.get_ylabel() for ax in axes] == [f"$\\Delta {a}$ (lwr_flange) [m]" for a in "xyz"]
    assert axes[-1].get_xlabel() == "t [s]"
    assert markers(fig, "trigger") == [t0] and markers(fig, "detection") == [m["detection_time_s"]]
    legend = [text.get_text() for text in axes[0].get_legend().get_texts()]
    assert legend == ["projected_exact", "trigger (switch)", "collision detected"]


def test_acceleration_figures_plot_the_peaks_of_the_metrics(analysis: RunAnalysis) -> None:
    m, t0 = analysis.metrics, analysis.metrics["trigger_time_s"]
    fig = plot_acceleration([analysis])
    x, along = one_line(fig.axes[0], "projected_exact")
    assert after_switch(x, along, t0).max() == m["peak_accel_mps2"]
    for i in (1, 2):
        x, y = one_line(fig.axes[i], "projected_exact")
        assert np.abs(after_switch(x, y, t0)).max() == m["off_axis_peak_accel_mps2"][i - 1]
    assert fig.axes[0].get_ylabel() == r"$\ddot{x}$ (lwr_flange) [m/s$^2$]"
    assert fig.axes[2].get_ylabel() == r"$\ddot{z}$ (lwr_flange) [m/s$^2$]"
    angular = plot_angular_acceleration([analysis])
    for i, ax in enumerate(angular.axes):
        _x, y = one_line(ax, "projected_exact")
        np.testing.assert_array_equal(y, analysis.angular_acceleration[:, i])
    assert angular.axes[1].get_ylabel() == r"$\dot{\omega}_{y}$ (lwr_flange) [rad/s$^2$]"


def test_joint_figures_plot_residuals_thresholds_events_and_torque_ratios(analysis: RunAnalysis) -> None:
    residual = plot_residual([analysis])
    assert len(residual.axes) == 7
    for j, ax in enumerate(residual.axes):
        _x, y = one_line(ax, "projected_exact")
        np.testing.assert_array_equal(y, analysis.run.residual[:, j])
        limits = sorted(float(ln.get_ydata()[0]) for ln in ax.get_lines() if ln.get_gid() == "threshold")
        assert limits == [-analysis.run.thresholds[j], analysis.run.thresholds[j]]
        assert ax.get_ylabel() == f"$r_{j + 1}$ [Nm]"
    events = [(ln.get_xdata()[0], ln.get_ydata()[0]) for ln in residual.axes[1].get_lines() if ln.get_gid() == "event"]
    assert events == [(pytest.approx(0.095), 12.0)]  # on joint 2's panel only
    assert not [ln for ax in residual.axes[2:] for ln in ax.get_lines() if ln.get_gid() == "event"]
    torque = plot_torque([analysis])
    peak = max(np.abs(one_line(ax, "projected_exact")[1]).max() for ax in torque.axes)
    assert peak == analysis.metrics["max_torque_ratio"]
    for ax in torque.axes:
        assert sorted(float(ln.get_ydata()[0]) for ln in ax.get_lines() if ln.get_gid() == "limit") == [-1.0, 1.0]


def test_strategies_are_overlaid_with_the_paper_line_styles(model: RobotModel, synthetic: SyntheticRun) -> None:
    analyses = []
    for strategy in STRATEGY_STYLES:
        if strategy is None:
            continue
        reaction = dict(synthetic.reactions[0], strategy=strategy)
        analyses.append(analyze_run(synthetic.run_data(name=f"bag_{strategy}", reactions=[reaction]), model))
    for plot in FIGURE_FILES.values():
        fig = plot(analyses)
        lines = {ln.get_label(): ln for ln in data_lines(fig.axes[0])}
        assert set(lines) == {a.label for a in analyses}
        # The paper's: dashed = projected (6), solid = unprojected (9), dotted = reflex (10).
        assert lines["projected"].get_linestyle() == "--"
        assert lines["unprojected"].get_linestyle() == "-"
        assert lines["reflex"].get_linestyle() == ":"
        # Line2D keeps a custom dash pattern only in this private attribute.
        patterns = {label: line._unscaled_dash_pattern for label, line in lines.items()}
        assert len({repr(p) for p in patterns.values()}) == len(patterns)  # six distinct styles
        assert len({ln.get_color() for ln in lines.values()}) == len(lines)


def test_runs_sharing_a_strategy_are_told_apart_and_mixed_frames_get_generic_axes(
    model: RobotModel, synthetic: SyntheticRun
) -> None:
    first = analyze_run(synthetic.run_data(name="a"), model)
    second = analyze_run(synthetic.run_data(name="b"), model, direction=[0.0, 0.0, 1.0], frame="lwr_link_0")
    fig = plot_position([first, second])
    labels = sorted(ln.get_label() for ln in data_lines(fig.axes[0]))
    assert labels == ["projected_exact (a)", "projected_exact (b)"]
    assert fig.axes[0].get_ylabel() == r"$\Delta d$ (reaction basis) [m]"
    hold = analyze_run(synthetic.run_data(name="hold", reactions=[], events=[]), model)
    fig = plot_acceleration([hold])
    assert fig.axes[0].get_ylabel() == r"$\ddot{x}$ (lwr_link_0) [m/s$^2$]"
    assert one_line(fig.axes[0], "hold")[1].size == synthetic.q.shape[0]
    assert markers(fig, "trigger") == [] and markers(fig, "detection") == []


def test_time_range_limits_the_view_not_the_data(analysis: RunAnalysis) -> None:
    for plot in FIGURE_FILES.values():
        fig = plot([analysis], (0.05, 0.3))
        for ax in fig.axes:
            assert ax.get_xlim() == (0.05, 0.3)
        x, _y = one_line(fig.axes[0], "projected_exact")
        assert x[0] == 0.0 and x[-1] == pytest.approx(0.349)  # the whole record is still plotted


def test_saved_figures_are_valid_non_empty_pngs(tmp_path: Path, analysis: RunAnalysis) -> None:
    written = save_figures([analysis], tmp_path / "out")
    assert sorted(written) == sorted(FIGURE_FILES)
    for name, path in written.items():
        assert path == tmp_path / "out" / name
        raw = path.read_bytes()
        assert raw[:8] == b"\x89PNG\r\n\x1a\n" and len(raw) > 20_000
        image = imread(path)
        assert image.shape[0] > 600 and image.shape[1] > 800
        assert image[..., :3].std() > 0.05  # something is drawn on the white canvas
    with pytest.raises(ValueError, match="nothing to plot"):
        plot_position([])


def test_displacement_is_plotted_from_the_pose_at_each_runs_own_switch(
    model: RobotModel, synthetic: SyntheticRun
) -> None:
    early = analyze_run(synthetic.run_data(name="x"), model)
    late = analyze_run(synthetic.run_data(name="x", reactions=[dict(synthetic.reactions[0], time_s=0.2)]), model)
    y_early = one_line(plot_position([early]).axes[0], "projected_exact")[1]
    y_late = one_line(plot_position([late]).axes[0], "projected_exact")[1]
    assert y_early[100] == 0.0 and y_late[200] == 0.0 and y_early[200] > 0.02
    assert markers(plot_position([early, late]), "trigger") == [0.1, 0.2]
