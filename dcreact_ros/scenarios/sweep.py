"""``dcreact run sim_sec4 --sweep``: the paper's Sec. IV under every choice it leaves open.

Reading of "the Cartesian x-direction at the end-effector" (x of the flange frame, or the base's x at
the flange) × a_des profile (retreat, linear, pulse) × inertia set (Gaz, Piaggio, ISIR) = 18 set-ups,
each with projected, unprojected (its initial acceleration matched to projected's on that model) and
projected_exact: 54 runs of the whole suite. Every set-up keeps its own folder (bags, report, figures);
the sweep writes one ``metrics.json`` (the interface's format, every run named by its set-up), one
``report.md`` with the table, and ``drift_vs_travel.png``: the off-axis drift against the travel of
projected and unprojected in every set-up.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from dcreact_ros.analysis.metrics import RunAnalysis
from dcreact_ros.core.profiles import PROFILES
from dcreact_ros.robot_models import MODELS
from dcreact_ros.scenarios.report import report_runs
from dcreact_ros.scenarios.runner import RunOptions, execute_runs, plan_runs

__all__ = ["PAPER_MM", "run_sweep"]

#: The paper's Sec. IV off-axis drift [mm]: projected (eq. 6) and unprojected (eq. 9).
PAPER_MM = {"projected": (2.0, 4.0), "unprojected": (28.0, 60.0)}
READINGS = ("flange", "base")


def run_sweep(out_dir: Path, options: RunOptions, progress: Callable[[str], None] = print) -> dict[str, Any]:
    """Run every set-up (see the module docstring); returns the combined metrics document."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    rows: list[dict[str, Any]] = []
    analyses: list[tuple[dict[str, Any], RunAnalysis]] = []
    setups = [(model, profile) for model in MODELS for profile in PROFILES]
    for i, (model, profile) in enumerate(setups, 1):
        prefix = f"{model}_{profile}_"
        progress(f"[{i}/{len(setups)}] model {model}, profile {profile} ...")
        setup_options = replace(options, model=model, profile=profile, label_prefix=prefix)
        setup_dir = out_dir / f"{model}_{profile}"
        planned = plan_runs("sim_sec4", setup_dir, setup_options)
        facts = execute_runs(planned, progress=lambda line: None, reuse=options.reuse_processes)
        found: list[RunAnalysis] = []
        document = report_runs(planned, facts, setup_dir, progress=lambda line: None, analyses_out=found)
        for run, row, analysis in zip(planned, document["runs"], found, strict=True):
            reading, strategy = run.spec.label.split("_", 1)
            entry = {"model": model, "profile": profile, "reading": reading, "strategy": strategy, "row": row}
            rows.append(entry)
            analyses.append((entry, analysis))
    document = {"scenario": "sim_sec4", "runs": [entry["row"] for entry in rows]}
    (out_dir / "metrics.json").write_text(json.dumps(document, indent=2, default=str) + "\n", encoding="utf-8")
    _drift_figure(analyses, out_dir / "drift_vs_travel.png")
    (out_dir / "report.md").write_text(_report(rows, time.monotonic() - started), encoding="utf-8")
    progress(f"wrote {out_dir / 'metrics.json'}, {out_dir / 'report.md'}, {out_dir / 'drift_vs_travel.png'}")
    return document


def _mm(value: float | None) -> str:
    return "–" if value is None else f"{1e3 * value:.1f}"


def _off(values: list[float] | None) -> str:
    return "–" if not values else " / ".join(_mm(abs(v)) for v in values)


def _faulted(extra: dict[str, Any]) -> bool:
    return "FAULT" in (extra.get("controller_states") or [])


def _ended(extra: dict[str, Any]) -> str:
    """The controller's last state in the run (FAULT: the run's figures stop there)."""
    states = extra.get("controller_states") or []
    return states[-1] if states else "–"


def _report(rows: list[dict[str, Any]], wall_s: float) -> str:
    lines = [
        "# sim_sec4 sweep: reading × profile × model",
        "",
        f"{len(rows)} runs of the whole suite in {wall_s / 60:.1f} min. Every run: at rest at q0_sim under PD+, "
        "triggered at t = 0.1 s along x, read as x of the flange frame (flange) or the base's x at the flange "
        "(base); without the controller's speed guard and lwr_sim's speed stop (the study's setting: the paper's "
        "Sec. IV is an ideal simulation), so the peak joint speed is given against the URDF limits (a real LWR "
        "stops at 1.2 ×). Off-axis: the largest displacement across the direction after the switch, then at the "
        "end of the reaction (where a_des reached zero, for linear and pulse; at rest for retreat) and at the end "
        "of the run. The paper: projected 2 / 4 mm, unprojected 28 / 60 mm, both about 0.2 m of travel.",
        "",
        "| model | profile | reading | strategy | a_des0 [m/s²] | travel [m] | off-axis max [mm] "
        "| at the reaction's end [mm] | at the end [mm] | max q̇/q̇max | ended in |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for entry in rows:
        row, extra = entry["row"], entry["row"]["extra"]
        lines.append(
            f"| {entry['model']} | {entry['profile']} | {entry['reading']} | {entry['strategy']} "
            f"| {row['a_des0']:.2f} | {row['travel_m']:.3f} | {_off(row['off_axis_max_m'])} "
            f"| {_off(extra.get('off_axis_at_reaction_end_m'))} | {_off(extra.get('final_off_axis_m'))} "
            f"| {extra.get('peak_joint_speed_ratio') or 0.0:.2f} | {_ended(extra)} |"
        )
    lines += ["", "## projected against unprojected, set-up by set-up", ""]
    by_key = {(e["model"], e["profile"], e["reading"], e["strategy"]): e["row"] for e in rows}
    for model in MODELS:
        for profile in PROFILES:
            for reading in READINGS:
                p = by_key.get((model, profile, reading, "projected"))
                u = by_key.get((model, profile, reading, "unprojected"))
                if p is None or u is None:
                    continue
                faulted = [name for name, row in (("projected", p), ("unprojected", u)) if _faulted(row["extra"])]
                if faulted:
                    lines.append(
                        f"- {model}, {profile}, {reading}: not compared, {' and '.join(faulted)} ended in FAULT."
                    )
                    continue
                ratios = [
                    a / b if b else float("inf") for a, b in zip(p["off_axis_max_m"], u["off_axis_max_m"], strict=True)
                ]
                closeness = " / ".join(
                    f"{1e3 * abs(v):.1f} vs {paper:g}"
                    for v, paper in zip(p["off_axis_max_m"], PAPER_MM["projected"], strict=True)
                )
                verdict = "≤ ½ in both (the paper's ordering)" if max(ratios) <= 0.5 else "not ≤ ½ in both"
                lines.append(
                    f"- {model}, {profile}, {reading}: projected / unprojected {ratios[0]:.2f} and {ratios[1]:.2f}, "
                    f"{verdict}; travel {p['travel_m']:.3f} / {u['travel_m']:.3f} m; projected against the paper's "
                    f"2 / 4 mm: {closeness} mm; unprojected {_off(u['off_axis_max_m'])} mm against 28 / 60."
                )
    lines += ["", "![off-axis drift against the travel](drift_vs_travel.png)", ""]
    return "\n".join(lines) + "\n"


def _drift_figure(analyses: list[tuple[dict[str, Any], RunAnalysis]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    fig, axes = plt.subplots(len(READINGS), len(PROFILES), figsize=(15, 8), sharex=True, squeeze=False)
    colours = dict(zip(MODELS, ("tab:blue", "tab:orange", "tab:green"), strict=True))
    for entry, a in analyses:
        if entry["strategy"] not in ("projected", "unprojected"):
            continue
        ax = axes[READINGS.index(entry["reading"])][PROFILES.index(entry["profile"])]
        s, e = a.start, a.stop
        travel = a.displacement[s:e, 0]
        drift = np.linalg.norm(a.displacement[s:e, 1:], axis=1)
        style = "--" if entry["strategy"] == "projected" else "-"
        ax.plot(
            travel, 1e3 * drift, style, color=colours[entry["model"]], label=f"{entry['model']} {entry['strategy']}"
        )
    for i, reading in enumerate(READINGS):
        for j, profile in enumerate(PROFILES):
            ax = axes[i][j]
            ax.set_title(f"{reading} x, {profile}")
            ax.set_ylabel("off-axis drift [mm]")
            ax.grid(True, alpha=0.3)
            if i == len(READINGS) - 1:
                ax.set_xlabel("travel along the direction [m]")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("sim_sec4: off-axis drift against travel, projected (dashed) and unprojected (solid)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
