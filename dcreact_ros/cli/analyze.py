"""``dcreact analyze BAG_DIR [BAG_DIR ...]``: metrics.json, figures and report.md from recorded bags.

Runs without ROS (:mod:`dcreact_ros.analysis`). With one bag the output goes to
``BAG_DIR/analysis`` by default; with several, their runs are overlaid and the output
goes to ``analysis/`` in their common parent directory (``dcreact run``'s
``DIR/<strategy>/bag`` layout gives ``DIR/analysis``). The scenario name defaults to
the bag directory's name (several bags: the common parent's).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from dcreact_ros.analysis.data import AnalysisError, parse_thresholds
from dcreact_ros.analysis.kinematics import DEFAULT_WINDOW


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "analyze",
        help="metrics, figures and a report from recorded bags (no ROS needed)",
        description="Metrics (metrics.json), paper-style figures and report.md from bags that hold /joint_states.",
    )
    parser.add_argument("bag_dirs", nargs="+", metavar="BAG_DIR", help="bag directory (several: overlaid)")
    parser.add_argument("--out", help="output directory (default: BAG_DIR/analysis; several bags: PARENT/analysis)")
    parser.add_argument("--scenario", help="scenario name in metrics.json (default: the bag directory's name)")
    parser.add_argument(
        "--direction",
        help="analyse along this direction X,Y,Z (in --frame axes, taken at the switch or, without a reaction, "
        "at the first sample) instead of the one of /reaction/active",
    )
    parser.add_argument("--frame", help="URDF frame of --direction (default the model's end effector)")
    parser.add_argument("--thresholds", help="collision thresholds T1,...,T7 [Nm] (default 9,9,4,4,1.5,1.5,1.5)")
    parser.add_argument(
        "--reaction", type=int, default=0, help="which reaction of a bag to analyse (0 = the first, -1 = the last)"
    )
    parser.add_argument("--time-range", help="time axis of the figures T0,T1 [s] (default: the whole record)")
    parser.add_argument(
        "--accel-window",
        type=int,
        default=DEFAULT_WINDOW,
        help=f"samples averaged in the q̈ estimate, odd (default {DEFAULT_WINDOW})",
    )
    parser.set_defaults(func=run)


def _vector(text: str, option: str, length: int) -> list[float]:
    from dcreact_ros.cli.main import CliError

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError as exc:
        raise CliError(f"{option} must be {length} comma-separated numbers, got {text!r}") from exc
    if len(values) != length or not all(math.isfinite(v) for v in values):
        raise CliError(f"{option} must be {length} finite comma-separated numbers, got {text!r}")
    return values


def _default_out(bags: list[Path]) -> Path:
    from dcreact_ros.cli.main import CliError

    if len(bags) == 1:
        return bags[0] / "analysis"
    parent = Path(os.path.commonpath([str(b.resolve()) for b in bags]))
    if parent == Path(parent.anchor):
        raise CliError("the bags have no common parent directory; give --out")
    return parent / "analysis"


def _default_scenario(bags: list[Path]) -> str:
    if len(bags) == 1:
        return bags[0].resolve().name
    return Path(os.path.commonpath([str(b.resolve()) for b in bags])).name or "analysis"


def run(args: argparse.Namespace) -> int:
    """Analyse the bags, write the outputs and print one summary line per run."""
    from dcreact_ros.cli.main import CliError

    bags = [Path(b) for b in args.bag_dirs]
    for bag in bags:
        if not bag.exists():
            raise CliError(f"{bag} does not exist")
        if not bag.is_dir():
            raise CliError(f"{bag} is not a bag directory")
        if not (bag / "metadata.yaml").is_file():
            raise CliError(f"{bag} is not a rosbag2 bag (no metadata.yaml)")
    direction = None if args.direction is None else _vector(args.direction, "--direction", 3)
    if direction is not None and not any(direction):
        raise CliError("--direction must not be zero")
    if args.frame is not None and direction is None:
        raise CliError("--frame needs --direction")
    thresholds = None
    if args.thresholds is not None:
        try:
            thresholds = parse_thresholds(args.thresholds).tolist()
        except AnalysisError as exc:
            raise CliError(f"--thresholds: {exc}") from exc
    if args.accel_window < 1 or args.accel_window % 2 == 0:
        raise CliError(f"--accel-window must be a positive odd number, got {args.accel_window}")
    time_range = None
    if args.time_range is not None:
        t0, t1 = _vector(args.time_range, "--time-range", 2)
        if not t0 < t1:
            raise CliError(f"--time-range needs T0 < T1, got {args.time_range!r}")
        time_range = (t0, t1)
    out = Path(args.out) if args.out else _default_out(bags)
    scenario = args.scenario or _default_scenario(bags)

    from dcreact_ros.analysis.report import analyze_bags, format_summary

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    try:
        result = analyze_bags(
            bags,
            out,
            scenario=scenario,
            direction=direction,
            frame=args.frame,
            thresholds=thresholds,
            reaction_index=args.reaction,
            window=args.accel_window,
            time_range=time_range,
            progress=progress,
        )
    except AnalysisError as exc:
        raise CliError(str(exc)) from exc
    except OSError as exc:
        raise CliError(f"cannot write to {out}: {exc}") from exc
    for analysis in result.analyses:
        print(format_summary(analysis))
    print(f"wrote {result.metrics_path}, {result.report_path.name}, {len(result.figures)} figures to {result.out_dir}")
    return 0
