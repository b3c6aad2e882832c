"""End to end: bags → metrics.json, extras.json, figures and report.md (what ``dcreact analyze`` runs).

Output directory
----------------
``metrics.json``
    ``{"scenario": NAME, "runs": [...]}`` exactly as in interfaces.md, one run per bag
    in the order given.
``extras.json``
    The same layout with :func:`~dcreact_ros.analysis.metrics.compute_extras` per run.
``acceleration.png``, ``position.png``, ``angular_acceleration.png``, ``residual.png``, ``torque.png``
    The runs overlaid (:mod:`dcreact_ros.analysis.figures`).
``report.md``
    Tables of both, the figures, and notes on the filter and the time windows.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dcreact_ros.analysis.data import load_run
from dcreact_ros.analysis.figures import FIGURE_FILES, save_figures
from dcreact_ros.analysis.kinematics import DEFAULT_WINDOW
from dcreact_ros.analysis.metrics import HF_CUTOFF_HZ, RunAnalysis, analyze_run, metrics_document
from dcreact_ros.core.model import RobotModel
from dcreact_ros.resources import urdf_path

__all__ = ["AnalysisResult", "analyze_bags", "format_summary", "write_report"]

_FIGURE_TITLES = {
    "acceleration.png": "Linear acceleration of the flange along the reaction basis",
    "position.png": "Position of the flange relative to the switch",
    "angular_acceleration.png": "Angular acceleration of the flange",
    "residual.png": "Observer residuals and collision thresholds",
    "torque.png": "Commanded torque relative to the joint limits",
}


@dataclass
class AnalysisResult:
    """What :func:`analyze_bags` produced.

    Attributes
    ----------
    analyses : list of RunAnalysis
        One per bag, in the order given.
    out_dir : Path
        Output directory.
    metrics_path, extras_path, report_path : Path
        ``metrics.json``, ``extras.json``, ``report.md``.
    figures : dict of str to Path
        PNG per file name.
    timings_s : dict of str to float
        Wall time of loading, analysing and drawing [s].
    """

    analyses: list[RunAnalysis]
    out_dir: Path
    metrics_path: Path
    extras_path: Path
    report_path: Path
    figures: dict[str, Path] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)


def _number(value: float | None, digits: int = 4, scale: float = 1.0) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value * scale:.{digits}g}"


def _pair(values: Sequence[float] | None, digits: int = 3, scale: float = 1.0) -> str:
    if values is None:
        return "–"
    return ", ".join(_number(v, digits, scale) for v in values)


def format_summary(analysis: RunAnalysis) -> str:
    """One line per run: strategy, travel, off-axis drift, rotation, peak acceleration, torque ratio, cycles."""
    m = analysis.metrics
    travel = "travel –" if m["travel_m"] is None else f"travel {m['travel_m']:.4f} m"
    drift = "" if m["off_axis_max_m"] is None else f", off-axis {_pair(m['off_axis_max_m'], 3, 1e3)} mm"
    peak = "" if m["peak_accel_mps2"] is None else f", peak {m['peak_accel_mps2']:.2f} m/s²"
    ratio = "" if m["max_torque_ratio"] is None else f", max |τ|/τmax {m['max_torque_ratio']:.3f}"
    detection = "" if m["detection_time_s"] is None else f", detected at {m['detection_time_s']:.4f} s"
    return (
        f"{analysis.run.name}: {m['strategy'] or 'no reaction'}: {travel}{drift}, "
        f"rotation {m['rotation_max_rad']:.3g} rad{peak}{ratio}{detection}, "
        f"{m['cycles']} cycles, {m['late_cycles']} late"
    )


def _metrics_table(analyses: Sequence[RunAnalysis]) -> list[str]:
    lines = [
        "| run | strategy | a_des,0 [m/s²] | trigger [s] | detection [s] | travel [m] | off-axis max [mm] "
        "| rotation max [rad] | peak accel [m/s²] | off-axis peak accel [m/s²] | max τ/τ_max | max contact [N] "
        "| cycles | late |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for a in analyses:
        m = a.metrics
        lines.append(
            f"| {a.run.name} | {m['strategy'] or '–'} | {_number(m['a_des0'])} | {_number(m['trigger_time_s'], 6)} "
            f"| {_number(m['detection_time_s'], 6)} | {_number(m['travel_m'])} "
            f"| {_pair(m['off_axis_max_m'], 3, 1e3)} | {_number(m['rotation_max_rad'], 3)} "
            f"| {_number(m['peak_accel_mps2'])} | {_pair(m['off_axis_peak_accel_mps2'])} "
            f"| {_number(m['max_torque_ratio'], 3)} | {_number(m['max_contact_force_N'])} "
            f"| {m['cycles']} | {m['late_cycles']} |"
        )
    return lines


def _extras_table(analyses: Sequence[RunAnalysis]) -> list[str]:
    lines = [
        f"| run | max speed [m/s] | final travel [m] | time to rest [s] | detection delay [ms] "
        f"| reaction delay [ms] | accel RMS > {HF_CUTOFF_HZ:g} Hz (d, u, w) [m/s²] | max abs(r)/r_limit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for a in analyses:
        x = a.extras
        lines.append(
            f"| {a.run.name} | {_number(x['max_speed_mps'])} | {_number(x['final_travel_m'])} "
            f"| {_number(x['time_to_rest_s'])} | {_number(x['detection_delay_s'], 4, 1e3)} "
            f"| {_number(x['reaction_delay_s'], 4, 1e3)} | {_pair(x['hf_accel_rms_mps2'])} "
            f"| {_number(x['max_residual_ratio'], 3)} |"
        )
    return lines


def _notes(analyses: Sequence[RunAnalysis]) -> list[str]:
    window = analyses[0].kinematics.window
    m = window // 2
    t = analyses[0].run.t
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1e-3
    gain_50 = abs(math.sin(math.pi * 50.0 * window * dt) / (window * math.sin(math.pi * 50.0 * dt)))
    lines = [
        f"- Acceleration: J q̈ + J̇q̇ of `{analyses[0].kinematics.frame}` through the URDF model, with q̈ the mean "
        f"acceleration over {window} sampling periods, (q̇[k+{m + 1}] − q̇[k−{m}]) / (t[k+{m + 1}] − t[k−{m}]): "
        f"zero-phase about the period each command acts over; a step is smeared over ±{m} samples "
        f"(±{m * dt * 1e3:g} ms), a pulse of ≥ {window} samples keeps its peak, the gain is {gain_50:.2f} at 50 Hz "
        f"and 0 at {1 / (window * dt):g} Hz.",
        "- Positions and rotations are the model's forward kinematics of the measured q (not filtered).",
        '- Metrics "after the switch" use the samples from the first state stamped at or after the reaction\'s '
        "`time_s` to the next reaction or the end of the bag; without a reaction, the whole bag from its first "
        "sample. Displacements are from the flange position at that sample, along the rows [d, u, w] of the "
        "reaction basis.",
        f"- High-frequency measure: the linear acceleration above {HF_CUTOFF_HZ:g} Hz (FFT high-pass of the whole "
        f"record), from {analyses[0].extras['hf_skip_s']:g} s after the switch, past the onset (broadband by itself).",
    ]
    for a in analyses:
        x = a.extras
        basis = {
            "reaction": f"from /reaction/active ({a.basis.frame} axes {', '.join(a.basis.axes)} at the switch)",
            "given": f"given ({a.basis.frame} axes {', '.join(a.basis.axes)} at the reference sample)",
            "base": "none (direction-dependent metrics are null; figures in lwr_link_0 axes)",
        }[a.basis.source]
        details = [
            f"window {x['reference_time_s']:.6g}–{x['window_end_s']:.6g} s",
            f"direction {basis}",
            f"thresholds {x['thresholds_source']} {x['thresholds_nm']} Nm",
            f"late cycles from {x['late_cycles_source']}",
        ]
        if x["dropped_states"]:
            details.append(f"{x['dropped_states']} repeated /joint_states stamps dropped")
        if a.run.rejects:
            details.append("skipped: " + ", ".join(f"{k} ({v})" for k, v in sorted(a.run.rejects.items())))
        if len(a.run.reactions) > 1:
            details.append(f"{len(a.run.reactions)} reactions in the bag")
        lines.append(f"- `{a.run.name}`: " + "; ".join(details) + ".")
    return lines


def write_report(
    analyses: Sequence[RunAnalysis], out_dir: str | Path, scenario: str, figures: Sequence[str] = tuple(FIGURE_FILES)
) -> Path:
    """Write ``report.md`` (metrics table in mm for the off-axis drift, extras, figures, notes)."""
    out = Path(out_dir)
    lines = [f"# Analysis: {scenario}", ""]
    lines += [f"Bags: {', '.join(f'`{a.run.path or a.run.name}`' for a in analyses)}", ""]
    lines += ["## Metrics", "", *_metrics_table(analyses), ""]
    lines += ["## For the comparison with the paper", "", *_extras_table(analyses), ""]
    lines += ["## Figures", ""]
    for name in figures:
        lines += [f"![{_FIGURE_TITLES.get(name, name)}]({name})", ""]
    lines += ["## Notes", "", *_notes(analyses), ""]
    path = out / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _write_json(path: Path, document: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def analyze_bags(
    bag_dirs: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    *,
    scenario: str,
    direction: Sequence[float] | None = None,
    frame: str | None = None,
    thresholds: Sequence[float] | None = None,
    reaction_index: int = 0,
    window: int = DEFAULT_WINDOW,
    time_range: tuple[float, float] | None = None,
    model: RobotModel | None = None,
    progress: Callable[[str], None] | None = None,
) -> AnalysisResult:
    """Analyse bags and write metrics.json, extras.json, the figures and report.md into ``out_dir``.

    Parameters
    ----------
    bag_dirs : sequence of path
        Bag directories; their runs are overlaid in the figures.
    out_dir : path
        Output directory (created; files in it are replaced).
    scenario : str
        The ``scenario`` of metrics.json.
    direction, frame, reaction_index, window
        As for :func:`~dcreact_ros.analysis.metrics.analyze_run`.
    time_range : (float, float), optional
        Time axis shown in the figures [s]; the whole record by default. The metrics
        always use their full window.
    thresholds : sequence of 7 float, optional
        Collision thresholds [Nm] (see :func:`~dcreact_ros.analysis.data.load_run`).
    model : RobotModel, optional
        The arm; the package's URDF by default.
    progress : callable, optional
        Receives progress lines.

    Raises
    ------
    AnalysisError
        On unreadable input (see :func:`load_run`, :func:`analyze_run`).
    """
    if not bag_dirs:
        raise ValueError("no bag given")
    say = progress or (lambda _line: None)
    model = model or RobotModel.from_urdf(urdf_path())
    timings = {"load": 0.0, "analyze": 0.0, "figures": 0.0}
    analyses = []
    for bag in bag_dirs:
        start = time.perf_counter()
        run = load_run(bag, progress, thresholds=thresholds, joint_names=model.joint_names)
        loaded = time.perf_counter()
        analysis = analyze_run(
            run, model, direction=direction, frame=frame, reaction_index=reaction_index, window=window
        )
        done = time.perf_counter()
        timings["load"] += loaded - start
        timings["analyze"] += done - loaded
        say(f"{run.name}: {run.t.size} states loaded in {loaded - start:.2f} s, analysed in {done - loaded:.2f} s")
        analyses.append(analysis)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    figures = save_figures(analyses, out, time_range)
    timings["figures"] = time.perf_counter() - start
    metrics_path = out / "metrics.json"
    extras_path = out / "extras.json"
    _write_json(metrics_path, metrics_document(scenario, analyses))
    _write_json(extras_path, {"scenario": scenario, "runs": [a.extras for a in analyses]})
    report_path = write_report(analyses, out, scenario, list(figures))
    return AnalysisResult(analyses, out, metrics_path, extras_path, report_path, figures, timings)
