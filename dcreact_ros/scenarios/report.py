"""Run a planned scenario, analyse every bag, and report against the paper.

Writes into the output directory: ``<label>/bag`` (one rosbag2 per run, with its
``params.yaml`` and node logs), ``metrics.json`` (the interface's format; per run an
``extra`` object with the label, the paper comparison figures and the run's facts),
the paper-style figures of all runs overlaid, and ``report.md``.
"""

from __future__ import annotations

import json
import math
import os
import platform
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dcreact_ros.analysis.data import CONTROLLER_STATUS, load_run
from dcreact_ros.analysis.figures import save_figures
from dcreact_ros.analysis.metrics import RunAnalysis, analyze_run
from dcreact_ros.core.detection import propose_thresholds
from dcreact_ros.core.model import DEFAULT_EE_FRAME, RobotModel
from dcreact_ros.resources import urdf_path
from dcreact_ros.scenarios.runner import PlannedRun, execute_runs

__all__ = ["run_and_report", "summary_table", "write_scenario_report"]


def _mm(value: float | None) -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{1e3 * value:.1f}"


def _num(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def summary_table(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Markdown table of the runs: ours next to the paper's numbers where it has them."""
    lines = [
        "| run | strategy | a_des0 [m/s²] | travel [m] | off-axis 1 [mm] | off-axis 2 [mm] | rotation [mrad] "
        "| peak accel [m/s²] | max τ/τmax | max q̇/q̇max | contact [N] | paper travel [m] | paper off-axis [mm] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        m, paper = row["metrics"], row.get("paper") or {}
        off = m.get("off_axis_max_m") or [None, None]
        paper_off = paper.get("off_axis_max_m")
        lines.append(
            f"| {row['label']} | {m.get('strategy') or '–'} | {_num(m.get('a_des0'), 2)} | {_num(m.get('travel_m'))} "
            f"| {_mm(off[0])} | {_mm(off[1])} | {_mm(m.get('rotation_max_rad'))} "
            f"| {_num(m.get('peak_accel_mps2'), 2)} | {_num(m.get('max_torque_ratio'), 2)} "
            f"| {_num(row['extra'].get('peak_joint_speed_ratio'), 2)} "
            f"| {_num(m.get('max_contact_force_N'), 1)} | {_num(paper.get('travel_m'), 2)} "
            f"| {' / '.join(_mm(v) for v in paper_off) if paper_off else '–'} |"
        )
    return lines


def _comparisons(planned: Sequence[PlannedRun], rows: Sequence[dict[str, Any]]) -> list[str]:
    """Sentences that set ours against the paper and say by how much they differ."""
    scenario = planned[0].scenario
    by_label = {row["label"]: row for row in rows}
    lines: list[str] = []

    def drift(label: str) -> list[float] | None:
        row = by_label.get(label)
        return None if row is None else row["metrics"].get("off_axis_max_m")

    # projected against unprojected in each set-up: "projected", "flange_projected", "projected_imperfect", ...
    pairs = [
        (label, label.replace("projected", "unprojected", 1))
        for label in by_label
        if "projected" in label and "exact" not in label and "unprojected" not in label
    ]
    for proj, unproj in pairs:
        a, b = drift(proj), drift(unproj)
        if a is None or b is None:
            continue
        ratios = [x / y if y else math.inf for x, y in zip(a, b, strict=True)]
        if max(ratios) <= 0.5:
            verdict = "the projection at most halves the coupling in both axes (the paper's ordering)"
        elif max(ratios) < 1:
            verdict = "the projection reduces the coupling in both axes, but not to half in both"
        else:
            verdict = "the projection does not reduce the coupling in both axes"
        lines.append(
            f"- `{proj}` / `{unproj}` off-axis drift: {_mm(a[0])} / {_mm(b[0])} mm and {_mm(a[1])} / {_mm(b[1])} mm "
            f"(ratios {ratios[0]:.2f} and {ratios[1]:.2f}: {verdict})."
        )
        for label in (proj, unproj):
            paper = scenario.paper.get(label.removesuffix("_friction"), {}).get("off_axis_max_m")
            ours = drift(label)
            if paper and ours:
                factors = " / ".join(f"{o / p:.2g}×" if p else "–" for o, p in zip(ours, paper, strict=True))
                lines.append(
                    f"  - `{label}`: paper {_mm(paper[0])} / {_mm(paper[1])} mm, "
                    f"ours {_mm(ours[0])} / {_mm(ours[1])} mm ({factors} the paper's)."
                )
    for label in (label for label in by_label if label.startswith("projected_exact")):
        exact = drift(label)
        if exact is not None:
            lines.append(f"- `{label}` (our extension) off-axis drift: {_mm(exact[0])} / {_mm(exact[1])} mm.")
    for row in rows:
        extra = row["extra"]
        if extra.get("safety_stop_s"):
            lines.append(
                f"- `{row['label']}`: the simulated hardware's joint-speed monitoring stopped the arm at "
                f"t = {float(extra['safety_stop_s']):.3f} s (a joint above 1.2 × its speed limit): unstable."
            )
        if extra.get("controller_fault_s") is not None:
            lines.append(
                f"- `{row['label']}`: the controller went to FAULT at about t = "
                f"{float(extra['controller_fault_s']):.3f} s (see its log); the run ended there and its figures "
                "are not a result."
            )
        if extra.get("recovered_bag"):
            lines.append(
                f"- `{row['label']}`: bag_recorder did not exit cleanly; the bag was recovered "
                "(`dcreact bag recover`), which keeps every complete chunk."
            )
        if extra.get("speed_guard_stop_s"):
            lines.append(
                f"- `{row['label']}`: the controller's speed guard ended the reaction at "
                f"t = {float(extra['speed_guard_stop_s']):.3f} s (a joint above `speed_guard_fraction` of its "
                "speed limit) and held the arm."
            )
        if row["metrics"].get("detection_time_s") is not None:
            lines.append(
                f"- `{row['label']}`: detection {_num(extra.get('detection_delay_s'), 4)} s after the first contact, "
                f"peak contact force {_num(row['metrics'].get('max_contact_force_N'), 1)} N, moved "
                f"{_mm(row['metrics'].get('travel_m'))} mm away at up to {_num(extra.get('max_speed_mps'), 3)} m/s, "
                f"high-frequency (> {extra.get('hf_cutoff_hz')} Hz) acceleration RMS {_hf(extra)} m/s²; "
                f"{stability_verdict(row)}."
            )
    return lines


def stability_verdict(row: dict[str, Any]) -> str:
    """How a reaction ended, in words: stopped by a guard, ran away, still moving, or at rest.

    A reaction is judged unstable when a speed guard had to end it, or when the flange went
    further than twice the retreat distance along the direction or sideways (a runaway: the
    reflex feeds the residual's model error back into the torque).
    """
    extra, metrics = row["extra"], row["metrics"]
    if extra.get("safety_stop_s"):
        return (
            f"unstable: lwr_sim's joint-speed monitoring stopped the arm at t = {float(extra['safety_stop_s']):.3f} s"
        )
    if extra.get("speed_guard_stop_s"):
        after = float(extra["speed_guard_stop_s"]) - float(metrics.get("trigger_time_s") or 0.0)
        return f"unstable: the speed guard ended it {after * 1e3:.0f} ms after the switch"
    retreat = extra.get("retreat_distance_m")
    travel, off_axis = metrics.get("travel_m"), metrics.get("off_axis_max_m")
    if retreat and travel is not None and off_axis is not None and max(travel, *off_axis) > 2.0 * float(retreat):
        return (
            f"unstable: ran away ({_mm(travel)} mm along, {_mm(max(off_axis))} mm across, "
            f"{float(metrics.get('rotation_max_rad') or 0.0):.2f} rad), more than twice the "
            f"{_mm(float(retreat))} mm retreat"
        )
    rest = extra.get("time_to_rest_s")
    if rest is None:
        return "still moving at the end of the run"
    return f"stable: at rest {float(rest):.2f} s after the switch"


def _hf(extra: dict[str, Any]) -> str:
    values = extra.get("hf_accel_rms_mps2")
    return "–" if not values else " / ".join(f"{v:.3f}" for v in values)


def _residual_lines(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Noise floor of the residual in runs without a reaction, and the thresholds it suggests."""
    lines = []
    for row in rows:
        extra = row["extra"]
        floor = extra.get("residual_max_nm")
        if row["metrics"].get("trigger_time_s") is None and floor is not None:
            lines += [
                f"- `{row['label']}`: max |r_j| = {[round(v, 3) for v in floor]} Nm over "
                f"{row['metrics'].get('cycles')} cycles; detections: "
                f"{'none' if row['metrics'].get('detection_time_s') is None else 'at least one (false positive)'}; "
                f"thresholds proposed at 3 × the floor: {extra.get('proposed_thresholds_nm')} Nm "
                f"(the paper's: {extra.get('thresholds_nm')} Nm)."
            ]
    return lines


def _inertia_set(urdf: str) -> str:
    """The name of the fact sheet's inertia set a run's URDF carries (or the file itself)."""
    from dcreact_ros.robot_models import DEFAULT_MODEL, MODELS, model_urdf_path

    if not urdf or Path(urdf) == urdf_path():
        return DEFAULT_MODEL
    return next((name for name in MODELS if Path(urdf) == model_urdf_path(name)), urdf)


def _setup_lines(planned: Sequence[PlannedRun]) -> list[str]:
    """Which reading, profile and model every run's numbers belong to."""
    lines = ["Every run's set-up (its direction as the controller took it, the a_des profile, the inertia set):", ""]
    for run in planned:
        controller = run.params.get("reaction_controller", {})
        direction = [float(v) for v in controller.get("direction", ())]
        lines.append(
            f"- `{run.label}`: direction {direction} in `{controller.get('direction_frame')}` axes, profile "
            f"`{controller.get('profile')}`, model `{_inertia_set(controller.get('urdf_path', ''))}`"
        )
    return lines


def _limit_lines(planned: Sequence[PlannedRun], rows: Sequence[dict[str, Any]]) -> list[str]:
    """The study's speed limits, when it turns them off, and every run's peak joint speed against them."""
    params = planned[0].params
    guard = params.get("reaction_controller", {}).get("speed_guard_fraction")
    stop = params.get("lwr_sim", {}).get("velocity_stop_factor")
    if guard != 0.0 and stop != 0.0:
        return []
    lines = [
        "",
        "The study's limits: this scenario runs without the controller's speed guard and lwr_sim's joint-speed "
        "stop (a setting of the study, not of the nodes), as the paper's Sec. IV is an ideal simulation. The "
        "peak joint speed of every run against the URDF's limits (a real LWR stops the arm at 1.2 ×):",
    ]
    for row in rows:
        extra = row["extra"]
        ratio = extra.get("peak_joint_speed_ratio")
        if ratio is None:
            continue
        note = " — more than a real arm could do" if ratio > 1.2 else (" — above the limit" if ratio > 1.0 else "")
        lines.append(f"- `{row['label']}`: {ratio:.2f} × the limit of {extra.get('peak_joint_speed_joint')}{note}")
    return lines


def write_scenario_report(
    planned: Sequence[PlannedRun], rows: Sequence[dict[str, Any]], out_dir: Path, figures: Sequence[str]
) -> Path:
    """``report.md``: the runs against the paper, the differences and why, the figures."""
    scenario = planned[0].scenario
    lines = [f"# {scenario.name}: {scenario.title}", ""]
    lines += [
        f"{len(planned)} runs of the node suite (lwr_sim in lockstep at 1 kHz, momentum_observer, collision_monitor, "
        f"reaction_controller, bag_recorder), {scenario.duration_s:g} s of simulated time each, "
        f"q0 = {list(scenario.q0)}, direction "
        f"{list(scenario.direction) if scenario.direction else 'away from the contact'} "
        f"in `{scenario.frame}` axes, trigger: {scenario.trigger}.",
        "",
        *_setup_lines(planned),
        "",
        "## Results",
        "",
    ]
    lines += [*summary_table(rows), ""]
    lines += [
        "Off-axis 1 and 2 are the two axes orthogonal to the direction (the frame's axes listed per run below).",
        "",
    ]
    lines += ["## Against the paper", "", *_comparisons(planned, rows), ""]
    for label, paper in scenario.paper.items():
        if "note" in paper:
            lines.append(f"- paper, `{label}`: {paper['note']}")
    lines += _residual_lines(rows)
    lines += _limit_lines(planned, rows)
    lines += ["", "## How this differs from the paper, and why", "", scenario.notes, ""]
    lines += ["## Runs", ""]
    for run, row in zip(planned, rows, strict=True):
        extra = row["extra"]
        lines.append(
            f"- `{run.label}`: strategy {run.spec.strategy}, a_des0 {run.a_des0:.3f} m/s², axes "
            f"{extra.get('axes')} of `{extra.get('frame')}`, {row['metrics'].get('cycles')} cycles "
            f"({row['metrics'].get('late_cycles')} late), wall time {extra['wall_time_s']:.1f} s, "
            f"exit codes {extra['exit_codes']}; bag `{run.label}/bag`, parameters `{run.label}/params.yaml`."
        )
    lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in figures] + [""]
    lines += [
        f"Machine: {platform.node()} ({platform.machine()}, {os.cpu_count()} cores), "
        f"Python {platform.python_version()}.",
        "",
    ]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def run_and_report(
    planned: Sequence[PlannedRun], out_dir: Path, progress: Callable[[str], None] = print, reuse: bool = True
) -> dict[str, Any]:
    """Execute every run (in one reused suite, see :func:`execute_runs`), analyse the bags, write metrics.json,
    the figures and report.md; print the table."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scenario = planned[0].scenario
    progress(f"{scenario.name}: {scenario.title}")
    for i, run in enumerate(planned, 1):
        progress(f"  [{i}/{len(planned)}] {run.label}: {run.spec.strategy}, a_des0 = {run.a_des0:.2f} m/s²")
    facts = execute_runs(planned, progress, reuse=reuse)
    return report_runs(planned, facts, out_dir, progress)


def report_runs(
    planned: Sequence[PlannedRun],
    facts: Sequence[dict[str, Any]],
    out_dir: Path,
    progress: Callable[[str], None] = print,
    analyses_out: list[RunAnalysis] | None = None,
) -> dict[str, Any]:
    """Analyse the bags of executed runs (``facts``: what :func:`execute_run` returned for each), then write
    metrics.json, the figures and report.md, and print the table (``analyses_out`` receives the analyses)."""
    out_dir = Path(out_dir)
    scenario = planned[0].scenario
    # Every run of a study loads one URDF (the inertia set of `--model`); the analysis uses the same.
    controller = planned[0].params["reaction_controller"]
    model = RobotModel.from_urdf(
        controller.get("urdf_path") or urdf_path(),
        ee_frame=controller.get("ee_frame") or DEFAULT_EE_FRAME,
        base_frame=controller.get("base_frame") or None,
    )
    analyses: list[RunAnalysis] = []
    rows = []
    for run, fact in zip(planned, facts, strict=True):
        progress(f"analysing {run.label} ...")
        data = load_run(run.bag_dir, progress=None, name=run.label, joint_names=model.joint_names)
        analysis = analyze_run(data, model)
        if not analysis.basis.has_direction and scenario.direction is not None:
            # A reaction without a direction of its own (reflex, stop, zero_gravity) is measured along
            # the scenario's, so that "moves away from the box" is judged alike for every strategy.
            analysis = analyze_run(
                data, model, direction=scenario.direction, frame=scenario.frame, kinematics=analysis.kinematics
            )
        analyses.append(analysis)
        extra = {"label": run.label, **analysis.extras, **fact}
        if fact.get("controller_fault_s") is not None:
            # The bag dates the FAULT by the last state before it; the runner only by its coarse view of
            # the simulated time (lwr_sim's status, about every 0.1 s), which it keeps where the bag has none.
            faults = (c.time_s for c in data.controller_states if c.state == "FAULT" and c.time_s is not None)
            extra["controller_fault_s"] = next(faults, fact["controller_fault_s"])
        extra["safety_stop_s"] = (data.sim_diagnostics or {}).get("safety_stop_s") or None
        extra["speed_guard_stop_s"] = data.diagnostics.get(CONTROLLER_STATUS, {}).get("speed_guard_stop_s") or None
        extra["retreat_distance_m"] = (analysis.reaction or {}).get("retreat_distance")
        if analysis.residual.shape[0] >= 2:
            extra["residual_max_nm"] = np.abs(analysis.residual).max(axis=0).round(4).tolist()
            extra["proposed_thresholds_nm"] = propose_thresholds(analysis.residual, 3.0, 0.1).round(3).tolist()
        rows.append(
            {
                "label": run.label,
                "metrics": analysis.metrics,
                "extra": extra,
                "paper": scenario.paper.get(run.spec.label.removesuffix("_friction")),
            }
        )
    if analyses_out is not None:
        analyses_out.extend(analyses)
    figures = save_figures(analyses, out_dir)
    document = {"scenario": scenario.name, "runs": [dict(row["metrics"], extra=row["extra"]) for row in rows]}
    (out_dir / "metrics.json").write_text(json.dumps(document, indent=2, default=str) + "\n", encoding="utf-8")
    write_scenario_report(planned, rows, out_dir, [Path(p).name for p in figures.values()])
    progress("")
    for line in summary_table(rows):
        progress(line)
    progress(f"\nwrote {out_dir / 'metrics.json'}, {out_dir / 'report.md'} and {len(figures)} figures")
    return document
