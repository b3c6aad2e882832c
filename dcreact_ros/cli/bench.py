"""``dcreact bench``: performance of the core and of the whole suite, as JSON (see BENCHMARKS.md)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "bench",
        help="time the control laws and the observer, and run the full suite in lockstep and at 1 kHz real time",
    )
    parser.add_argument("--out", type=Path, default=None, help="write the JSON here (default: print it)")
    parser.add_argument("--quick", action="store_true", help="a short smoke run (seconds, not minutes)")
    parser.add_argument("--lockstep-s", type=float, default=None, help="simulated seconds of the lockstep run")
    parser.add_argument("--realtime-s", type=float, default=None, help="seconds of the 1 kHz realtime run")
    parser.add_argument("--memory-s", type=float, default=None, help="seconds of the memory-growth run")
    parser.add_argument("--work-dir", type=Path, default=None, help="where the runs' bags and logs go")
    parser.add_argument(
        "--cpu-latency-us",
        type=int,
        default=None,
        help="the CPU latency limit of the section measured under one (cpu_latency_limit; default 0 µs: idle CPUs "
        "poll; held machine-wide for the section, needs root); -1 = no such section",
    )
    parser.add_argument(
        "--no-idle-poll",
        action="store_true",
        help="leave out the section measured with a SCHED_IDLE busy process on each CPU (idle_poll)",
    )
    parser.add_argument(
        "--markdown",
        type=Path,
        default=None,
        metavar="BENCH_JSON",
        help="print the targets (met or not) and the latency histograms of an earlier run's JSON as Markdown, and exit",
    )
    parser.add_argument(
        "--compare",
        nargs="+",
        default=None,
        metavar="[LABEL=]BENCH_JSON",
        help="print the headline figures of earlier runs' JSON side by side as Markdown, one column each "
        "(headed LABEL, or the file's name), and exit",
    )
    parser.set_defaults(func=run)


def _read_finished(path: Path) -> dict:
    """A finished bench run's document, or a CliError saying why not."""
    from dcreact_ros.cli.main import CliError

    try:
        document = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CliError(f"cannot read {path}: {exc}") from exc
    if not isinstance(document, dict):
        raise CliError(f"{path} is not a bench document (a JSON object)")
    failed = document.get("failed")
    if failed:
        raise CliError(f"{path} is of a bench run that failed in '{failed.get('section')}': no report")
    return document


def _report(make: Callable[[], str], what: str) -> int:
    """Print the report ``make`` writes; a document without the figures it needs is a CliError, not a traceback."""
    from dcreact_ros.cli.main import CliError

    try:
        text = make()
    except (KeyError, TypeError, AttributeError, ValueError, ZeroDivisionError) as exc:
        raise CliError(f"{what} is not a complete bench document ({type(exc).__name__}: {exc})") from exc
    print(text, end="")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.markdown is not None:
        from dcreact_ros.bench_report import markdown_report

        document = _read_finished(args.markdown)
        return _report(lambda: markdown_report(document), str(args.markdown))
    if args.compare is not None:
        from dcreact_ros.bench_report import comparison

        columns = []
        for item in args.compare:
            label, _, path = item.rpartition("=")
            columns.append((label or Path(path).stem, _read_finished(Path(path))))
        return _report(lambda: comparison(columns), "one of " + ", ".join(args.compare))
    from dcreact_ros.bench import BenchConfig, BenchError, run_bench

    config = BenchConfig.quick() if args.quick else BenchConfig()
    for name in ("lockstep_s", "realtime_s", "memory_s"):
        value = getattr(args, name)
        if value is not None:
            from dcreact_ros.cli.main import CliError

            if not value > 0:
                raise CliError(f"--{name.replace('_', '-')} must be positive, got {value}")
            setattr(config, name, value)
    if args.work_dir is not None:
        config.work_dir = args.work_dir
    if args.cpu_latency_us is not None:
        from dcreact_ros.cli.main import CliError
        from dcreact_ros.cpu_latency import NO_LIMIT_US, valid_limit_us

        if not valid_limit_us(args.cpu_latency_us):
            raise CliError(f"--cpu-latency-us must be in -1..{NO_LIMIT_US}, got {args.cpu_latency_us}")
        config.cpu_latency_us = args.cpu_latency_us
    if args.no_idle_poll:
        config.idle_poll = False
    try:
        result = run_bench(config, progress=print)
    except BenchError as failed:
        where = _write(failed.partial, args.out)
        print(
            f"dcreact bench: {failed}; the figures measured before it: {where}; the runs' logs: "
            f"{failed.partial['failed']['work_dir']}",
            file=sys.stderr,
        )
        return 1
    where = _write(result, args.out)
    if args.out is not None:
        print(f"wrote {where}")
    return 0


def _write(document: dict, out: Path | None) -> str:
    """The document as JSON into ``out``, or printed when ``out`` is None; where it went, for a message."""
    text = json.dumps(document, indent=2)
    if out is None:
        print(text)
        return "printed above"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")
    return str(out)
