"""``dcreact run SCENARIO``: the paper's studies through the whole node suite, with a report."""

from __future__ import annotations

import argparse
from pathlib import Path

from dcreact_ros.cli.main import CliError
from dcreact_ros.core.profiles import PROFILES
from dcreact_ros.core.reaction import STRATEGIES
from dcreact_ros.robot_models import DEFAULT_MODEL, MODELS
from dcreact_ros.scenarios.catalog import SCENARIOS
from dcreact_ros.scenarios.runner import LAYOUTS, PLACEMENTS


def _floats(text: str, count: int, option: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise CliError(f"{option} needs {count} comma-separated numbers, got {text!r}") from None
    if len(values) != count:
        raise CliError(f"{option} needs {count} comma-separated numbers, got {len(values)}")
    return values


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run",
        help="run a scenario of the paper through the node suite, record a bag per run, analyse and report",
        description="Scenarios: " + "; ".join(f"{k}: {v.title}" for k, v in SCENARIOS.items()),
    )
    parser.add_argument("scenario", choices=list(SCENARIOS), help="which study")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default out/<scenario>)")
    parser.add_argument(
        "--strategy", nargs="+", choices=STRATEGIES, default=None, help="run these strategies instead of the scenario's"
    )
    parser.add_argument("--q0", help="start configuration Q1,...,Q7 [rad]")
    parser.add_argument("--direction", help="reaction direction X,Y,Z in --frame axes")
    parser.add_argument("--frame", help="URDF frame of --direction (e.g. lwr_flange, lwr_link_0)")
    parser.add_argument("--a-des0", type=float, default=None, help="a_des0 of every run [m/s²]")
    parser.add_argument("--duration", type=float, default=None, help="simulated time of every run [s]")
    parser.add_argument("--realtime", action="store_true", help="run lwr_sim in realtime mode instead of lockstep")
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority of lwr_sim and the controller (1-99, needs root); 0 = default scheduling",
    )
    parser.add_argument(
        "--cpu-latency-us",
        type=int,
        default=-1,
        help="hold Linux's CPU latency limit (/dev/cpu_dma_latency) at this many µs while the loop runs: 0 keeps "
        "idle CPUs polling, so that the loop wakes on warm CPUs (machine-wide while held; needs root); "
        "-1 = leave it (the default)",
    )
    parser.add_argument(
        "--idle-poll",
        action="store_true",
        help="while the loop runs, keep a SCHED_IDLE busy process on each CPU, so that idle CPUs never halt "
        "(no root needed; every CPU shows 100 %% busy while held)",
    )
    parser.add_argument(
        "--recorder-nice",
        type=int,
        default=None,
        metavar="N",
        help="niceness of the bag recorder's process (0-19, no root needed); default: 10 with --realtime and no "
        "--rt-priority, where at nice 0 its bursts of work delay the loop (BENCHMARKS.md), else 0",
    )
    parser.add_argument(
        "--profile",
        choices=PROFILES,
        default=None,
        help="the reactions' a_des profile: retreat (ours, the default), linear (falls with the travel to 0 at "
        "the retreat distance), pulse (a_des0 for the controller's pulse_duration_s)",
    )
    parser.add_argument(
        "--model",
        choices=MODELS,
        default=DEFAULT_MODEL,
        help="the arm's inertia set, for lwr_sim and every node: gaz (Gaz 2016, Table L-B, the default), piaggio "
        "(CentroEPiaggio, L-A) or isir (ISIR, L-C) of the fact sheet",
    )
    parser.add_argument(
        "--friction-compensation",
        type=float,
        default=None,
        metavar="SCALE",
        help="in the runs with lwr_sim's joint friction (the hardware-like ones): the controller compensates, and "
        "the observer expects, the Jubien friction × SCALE (0-1; the runs' friction is 0.05)",
    )
    parser.add_argument(
        "--friction-error",
        type=float,
        default=None,
        metavar="E",
        help="in the runs with lwr_sim's joint friction: each joint's friction is off the Jubien values by up to "
        "± E (0-0.5, seeded by --seed), so a compensation from those values is not exact",
    )
    parser.add_argument(
        "--placement",
        choices=tuple(PLACEMENTS),
        default="none",
        help="CPUs of the 1 kHz loop: lwr_sim and the controller on CPU 0 (same-core), on CPUs 0 and 1 "
        "(two-cores), the controller alone on CPU 1 and every other process on CPU 0 (controller-own-core), or "
        "wherever the scheduler puts them (none, the default)",
    )
    parser.add_argument(
        "--layout",
        choices=tuple(LAYOUTS),
        default="separate",
        help="node processes: one per node (separate, the default), or the observer, the monitor and the "
        "controller in one process (composed: the reaction_stack executable, which hands the state and the residual "
        "over inside the process; the same results, less CPU per step)",
    )
    parser.add_argument(
        "--new-processes",
        action="store_true",
        help="start new node processes for every run (default: one set of processes serves every run of the "
        "study, each run's nodes built afresh in them from its own parameters, with the same results)",
    )
    parser.add_argument(
        "--sweep",
        action="store_true",
        help="sim_sec4 only: every reading of its direction × a_des profile × inertia set (54 runs), one table "
        "and a figure of the off-axis drift against travel",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of lwr_sim's hardware-like imperfections (model error, friction, noise) in the runs that have them",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dcreact_ros.scenarios.report import run_and_report
    from dcreact_ros.scenarios.runner import RunError, RunOptions, plan_runs

    options = RunOptions(
        strategies=args.strategy,
        q0=_floats(args.q0, 7, "--q0") if args.q0 else None,
        direction=_floats(args.direction, 3, "--direction") if args.direction else None,
        frame=args.frame,
        a_des0=args.a_des0,
        duration_s=args.duration,
        realtime=args.realtime,
        realtime_priority=args.rt_priority,
        cpu_latency_us=args.cpu_latency_us,
        idle_poll=args.idle_poll,
        recorder_niceness=args.recorder_nice,
        seed=args.seed,
        placement=args.placement,
        layout=args.layout,
        profile=args.profile,
        model=args.model,
        friction_compensation=args.friction_compensation,
        friction_error=args.friction_error,
        reuse_processes=not args.new_processes,
    )
    if not 0 <= args.rt_priority <= 99:
        raise CliError(f"--rt-priority must be in 0..99, got {args.rt_priority}")
    out = args.out or Path("out") / args.scenario
    if args.sweep:
        if args.scenario != "sim_sec4":
            raise CliError("--sweep is for sim_sec4 (the paper's Sec. IV)")
        if args.model != "gaz" or args.profile is not None or args.strategy:
            raise CliError("--sweep runs every model, profile and strategy itself: drop --model, --profile, --strategy")
        from dcreact_ros.scenarios.sweep import run_sweep

        try:
            run_sweep(out, options)
        except RunError as exc:
            raise CliError(str(exc)) from exc
        return 0
    try:
        planned = plan_runs(args.scenario, out, options)
        run_and_report(planned, out, reuse=options.reuse_processes)
    except RunError as exc:
        raise CliError(str(exc)) from exc
    return 0
