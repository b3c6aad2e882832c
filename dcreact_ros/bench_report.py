"""The targets of the real-time issue judged on a ``dcreact bench`` document, as Markdown (ROS-free).

``dcreact bench --markdown BENCH_JSON`` prints the tables that BENCHMARKS.md holds: every target as a
ratio to the floor measured in the same run, met or not, and the latency histograms. ``dcreact bench
--compare`` sets the headline figures of several runs side by side (:func:`comparison`).
"""

from __future__ import annotations

import math
from typing import Any

from dcreact_ros.nodes.reaction_controller_params import SCHEMA as CONTROLLER_SCHEMA

__all__ = [
    "LATE_RESIDUAL_MS",
    "RESPONSIVE_WAKEUP_RATIO",
    "SUITE_RTF_TARGET",
    "comparison",
    "markdown_report",
    "targets",
]

#: The priority option keeps the machine responsive while a normal-priority 10 ms sleep beside it wakes at
#: worst this many times later than beside the same run under default scheduling (the floor of the same run:
#: the start-up of five processes alone delays it by up to ~0.1 s on 2 cores, whatever the scheduling).
RESPONSIVE_WAKEUP_RATIO = 1.5
#: The lockstep suite's RTF (separate processes, or composed) at least this fraction of the trivial pair's.
SUITE_RTF_TARGET = 0.75
#: A residual this late at the controller [ms] counts as an incident: collision detection was that late. The
#: controller's own default for residuals that stop (``observer_timeout_s``).
LATE_RESIDUAL_MS = round(1000 * CONTROLLER_SCHEMA["observer_timeout_s"].default)


def _get(doc: dict[str, Any], *keys: str) -> Any:
    value: Any = doc
    for key in keys:
        if not isinstance(value, dict) or key not in value:
            return None
        value = value[key]
    return value


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return "inf" if math.isinf(value) else f"{value:.{digits}f}"
    return str(value)


def _percent(fraction: Any, digits: int = 1) -> str:
    """A fraction as a percentage, ``–`` when unknown."""
    return "–" if fraction is None else f"{_fmt(100 * fraction, digits)} %"


def targets(doc: dict[str, Any]) -> list[tuple[str, str, str, bool | None]]:
    """(figure, target, measured, met) for every target; met is None where the figure is only reported."""
    rows = _step_rows(doc, "")
    ratios = doc.get("ratios", {})
    composed = ratios.get("suite_over_trivial_rtf_composed")
    two_cores = _get(doc, "layouts", "lockstep", "composed_two_cores") or {}
    rows.append(
        (
            "the same, observer, monitor and controller in one process (`--layout composed --placement two-cores`)",
            f"≥ {SUITE_RTF_TARGET:g}",
            f"{_fmt(composed)} ({_fmt(two_cores.get('rtf'))} against "
            f"{_fmt(doc['lockstep_trivial_controller_steps_per_s'] / 1000.0)}; "
            f"{_fmt(two_cores.get('cpu_us_per_step'), 0)} µs of CPU per step)",
            None if composed is None else composed >= SUITE_RTF_TARGET,
        )
    )
    rows.append(_cpu_bound_row(doc, "the row above", "_composed", two_cores.get("cpu_us_per_step"), ""))
    realtime = doc.get("realtime", {})
    rows.append(
        (
            "real time at 1 kHz, full suite (priority option)",
            "reported",
            f"late {_percent(realtime.get('late_fraction', math.nan))}, latency median "
            f"{_fmt(_get(realtime, 'latency_us', 'median'), 0)} µs, "
            f"p99 {_fmt(_get(realtime, 'latency_us', 'p99'), 0)} µs{_incidents(realtime)}{_skipped(realtime)}",
            None,
        )
    )
    rows += _floor_rate_rows(doc, "")
    counts = doc.get("bag_counts", {})
    growth = doc.get("rss_growth_mb", {})
    largest = max(growth.values()) if growth else None
    lost = (counts.get("missing_states"), counts.get("missing_commands"))
    rows.append(
        (
            f"bag of a {_fmt(_get(doc, 'config', 'memory_s'), 0)} s real-time run at {counts.get('rate_hz')} Hz",
            "0 states and 0 commands lost; memory growth ≤ 10 MB per process",
            f"{lost[0]} states and {lost[1]} commands lost; largest growth {_fmt(largest, 2)} MB"
            f"{_incidents(counts)}{_skipped(counts)}",
            None if None in lost or largest is None else lost == (0, 0) and largest <= 10.0,
        )
    )
    overhead = doc.get("run_overhead", {})
    fraction = overhead.get("overhead_fraction")
    rows.append(
        (
            "dcreact run sim_sec4: start-up and closing / wall time",
            "≤ 25 %",
            f"{_percent(fraction, 0)} "
            f"(start-up {_fmt(overhead.get('startup_s'), 1)} s, closing {_fmt(overhead.get('closing_s'), 1)} s, "
            f"running {_fmt(overhead.get('running_s'), 1)} s, report {_fmt(overhead.get('report_s'), 1)} s "
            f"of {_fmt(overhead.get('wall_s'), 1)} s)",
            None if fraction is None else fraction <= 0.25,
        )
    )
    section = doc.get("cpu_latency_limit") or {}
    if "floor" in section:
        suffix = f", CPU latency limit {section['limit_us']} µs (`--cpu-latency-us`)"
        rows += _step_rows(section, suffix) + _floor_rate_rows(section, suffix)
    idle = doc.get("idle_poll") or {}
    if "realtime_floor_rate" in idle:
        # Against the bench's own round-trip floor, and the floors measured with the pollers (not the main section's
        # real-time floors, which were measured without them).
        view = {
            "floor": {"pingpong_us": _get(doc, "floor", "pingpong_us"), **idle.get("floor", {})},
            "realtime_floor_rate": idle["realtime_floor_rate"],
        }
        rows += _floor_rate_rows(view, IDLE_POLL_SUFFIX)
    return rows


#: How a row of the ``idle_poll`` section names it.
IDLE_POLL_SUFFIX = ", idle CPUs kept busy (`--idle-poll`)"


def _step_rows(doc: dict[str, Any], suffix: str) -> list[tuple[str, str, str, bool | None]]:
    """The trivial pair, the physics' floor and the lockstep suite against ``doc``'s own floor."""
    rows: list[tuple[str, str, str, bool | None]] = []
    floor = _get(doc, "floor", "pingpong_us") or {}
    ratios = doc.get("ratios", {})
    trivial = ratios.get("trivial_step_over_pingpong")
    rows.append(
        (
            f"lwr_sim + trivial controller, per step / pingpong median{suffix}",
            "≤ 1.5",
            f"{_fmt(trivial)} ({_fmt(1e6 / doc['lockstep_trivial_controller_steps_per_s'], 0)} µs per step, "
            f"pingpong {_fmt(floor.get('median'), 0)} µs)",
            None if trivial is None else trivial <= 1.5,
        )
    )
    simulated = ratios.get("simulated_pingpong_over_pingpong")
    rows.append(
        (
            f"the physics' floor: a round trip whose echo steps lwr_sim's physics once / pingpong median{suffix}",
            "reported: the physics' share of the 1.5 above",
            f"{_fmt(simulated)} ({_fmt(_get(doc, 'floor', 'simulated_pingpong_us', 'median'), 0)} µs)",
            None,
        )
    )
    suite = ratios.get("suite_over_trivial_rtf")
    rows.append(
        (
            f"full suite lockstep RTF (default scheduling) / trivial pair's RTF{suffix}",
            f"≥ {SUITE_RTF_TARGET:g}",
            f"{_fmt(suite)} ({_fmt(doc.get('lockstep_rtf_default_scheduling'))} against "
            f"{_fmt(doc['lockstep_trivial_controller_steps_per_s'] / 1000.0)})",
            None if suite is None else suite >= SUITE_RTF_TARGET,
        )
    )
    cpu = _get(doc, "lockstep_cpu_us_per_step", "total")
    rows.append(_cpu_bound_row(doc, "the full suite above", "", cpu, suffix))
    if "graph_floor_over_trivial_rtf" in ratios:  # since the graph floor was measured
        graph = _get(doc, "floor", "graph") or {}
        rows.append(
            (
                "the message graph's floor: the suite's five processes in lockstep with their nodes' work taken out "
                f"(stand-ins that send and take the same messages, the simulator's stepping the physics), over the "
                f"trivial pair's RTF{suffix}",
                f"reported: below {SUITE_RTF_TARGET:g} no code of the nodes could meet the suite's target in these "
                "processes",
                f"{_fmt(ratios['graph_floor_over_trivial_rtf'])} ({_fmt(graph.get('rtf'))} against "
                f"{_fmt(doc['lockstep_trivial_controller_steps_per_s'] / 1000.0)}; "
                f"{_fmt(_get(graph, 'cpu_us_per_step', 'total'), 0)} µs of CPU per step, the suite {_fmt(cpu, 0)})",
                None,
            )
        )
    return rows


def _cpu_bound_row(
    doc: dict[str, Any], what: str, key_suffix: str, cpu_us_per_step: Any, suffix: str
) -> tuple[str, str, str, bool | None]:
    """The largest suite / trivial RTF that ``doc``'s CPUs allow ``what`` at its CPU per step [µs]."""
    cpus = doc.get("cpus")
    trivial_rtf = doc["lockstep_trivial_controller_steps_per_s"] / 1000.0
    needed = None if cpus is None else cpus * 1000.0 / (SUITE_RTF_TARGET * trivial_rtf)
    return (
        f"the most the CPUs allow {what}: every CPU busy with it, over the trivial pair's RTF{suffix}",
        f"reported: below {SUITE_RTF_TARGET:g} that target cannot be met at this CPU per step",
        f"{_fmt(_get(doc, 'ratios', 'suite_cpu_bound_over_trivial_rtf' + key_suffix))} ({_fmt(cpus, 0)} CPUs, "
        f"{_fmt(cpu_us_per_step, 0)} µs of CPU per 1-ms step; {SUITE_RTF_TARGET:g} needs ≤ {_fmt(needed, 0)} µs)",
        None,
    )


#: The suite's real-time runs at the floor rate (``realtime_floor_rate``): their key, how a row names them, and
#: whether every document has them (a row of dashes where one lacks it) or only some sections (no row then).
_FLOOR_RATE_RUNS = (
    ("default", "default scheduling", True),
    ("priority", "priority scheduling", True),
    (
        "priority_controller_own_core",
        "priority scheduling, the controller on a core of its own (`--placement controller-own-core`)",
        False,
    ),
)


def _floor_rate_rows(doc: dict[str, Any], suffix: str) -> list[tuple[str, str, str, bool | None]]:
    """Real time at the floor rate, both schedulings, against ``doc``'s own floor; the priority option's row."""
    rows: list[tuple[str, str, str, bool | None]] = []
    floor = _get(doc, "floor", "pingpong_us") or {}
    for kind, scheduling, everywhere in _FLOOR_RATE_RUNS:
        if not everywhere and _get(doc, "realtime_floor_rate", kind) is None:
            continue
        bare = _get(doc, "floor", "realtime_pingpong", kind)
        if bare:  # documents before it have none
            rows.append(
                (
                    f"the real-time floor: the round trip on a wall clock at {_fmt(bare.get('rate_hz'), 0)} Hz, "
                    f"{scheduling}, two processes that do nothing else{suffix}",
                    "reported: the least the row below can reach",
                    f"{_late_p99(bare)} ({bare.get('steps')} steps)",
                    None,
                )
            )
        graph = _get(doc, "floor", "realtime_graph", kind)
        if graph:  # since the message graph's floor was measured in real time
            rows.append(
                (
                    f"the message graph's real-time floor: the suite's five processes as stand-ins that only send and "
                    f"take its messages, at {_fmt(graph.get('rate_hz'), 0)} Hz, {scheduling}{suffix}",
                    "reported: the least any code of the nodes can reach in these processes",
                    f"{_late_p99(graph)} ({graph.get('steps')} steps; "
                    f"{_fmt(_get(graph, 'cpu_us_per_step', 'total'), 0)} µs of CPU per step)",
                    None,
                )
            )
        run = _get(doc, "realtime_floor_rate", kind) or {}
        late = run.get("late_fraction")
        p99 = _get(run, "latency_us", "p99")
        bound = 2.5 * floor.get("p99", math.nan)
        incidents = _incidents(run)
        met = late is not None and p99 is not None and late <= 0.01 and p99 <= bound and not incidents
        rows.append(
            (
                f"real time at the floor rate ({_fmt(run.get('rate_hz'), 0)} Hz), {scheduling}{suffix}",
                f"late ≤ 1 %, p99 ≤ 2.5 × pingpong p99 = {_fmt(bound, 0)} µs; no FAULT, watchdog hold, safety stop "
                f"or re-seed of the observer, no residual over {LATE_RESIDUAL_MS} ms late",
                f"{_late_p99(run)} ({run.get('steps')} steps{incidents}{_skipped(run)})",
                met,
            )
        )
    default_steps = _get(doc, "realtime_floor_rate", "default", "steps")
    priority_steps = _get(doc, "realtime_floor_rate", "priority", "steps")
    wakeup = _get(doc, "realtime_floor_rate", "priority", "responsiveness", "wakeup_delay_ms_max")
    wakeup_default = _get(doc, "realtime_floor_rate", "default", "responsiveness", "wakeup_delay_ms_max")
    known = None not in (priority_steps, default_steps, wakeup, wakeup_default)
    rows.append(
        (
            f"the priority option: steps against default scheduling, responsiveness{suffix}",
            f"≥ default's steps; a normal 10 ms sleep wakes at worst ≤ {RESPONSIVE_WAKEUP_RATIO:g} × as late as "
            "under default scheduling",
            f"{priority_steps} against {default_steps} steps; wake-up up to {_fmt(wakeup, 1)} ms late "
            f"(default scheduling: {_fmt(wakeup_default, 1)} ms)",
            None
            if not known
            else priority_steps >= default_steps and wakeup <= RESPONSIVE_WAKEUP_RATIO * wakeup_default,
        )
    )
    return rows


def _late_p99(run: dict[str, Any]) -> str:
    """A real-time run's late fraction and latency p99, as a row writes them."""
    return f"late {_percent(run.get('late_fraction'), 2)}, p99 {_fmt(_get(run, 'latency_us', 'p99'), 0)} µs"


def _incidents(run: dict[str, Any]) -> str:
    """What went wrong in a real-time run besides its late steps, as the end of its figures ('' if nothing did or
    the document predates ``incidents``)."""
    incidents = run.get("incidents") or {}
    words = []
    if incidents.get("controller_fault_s") is not None:
        words.append(
            f"the controller went to FAULT at t = {incidents['controller_fault_s']:.2f} s, which ended the run"
        )
    for key, name in (
        ("watchdog_trips", "watchdog holds"),
        ("safety_stops", "safety stops"),
        ("observer_reseeds", "re-seeds of the observer"),
    ):
        if incidents.get(key):
            words.append(f"{incidents[key]} {name}")
    if (incidents.get("residual_delay_max_ms") or 0) > LATE_RESIDUAL_MS:
        words.append(f"residuals up to {incidents['residual_delay_max_ms']} ms after their states")
    return "".join(f"; {word}" for word in words)


def _skipped(run: dict[str, Any]) -> str:
    """The residuals the observer skipped to catch up (the older ones of its batches), as the end of a real-time
    run's figures: no incident ('' if none were skipped)."""
    residuals = run.get("residuals") or {}
    if not residuals.get("skipped"):
        return ""
    shown = residuals["published"] / (residuals["published"] + residuals["skipped"])
    return f"; residuals of {_percent(shown, 0)} of the states published"


def _histogram(run: dict[str, Any]) -> str:
    histogram = run.get("latency_histogram_us") or {}
    total = sum(histogram.values()) or 1
    cells = " | ".join(f"{key} µs" for key in histogram)
    values = " | ".join(f"{100 * count / total:.1f} %" for count in histogram.values())
    return f"| {cells} |\n|{'---|' * len(histogram)}\n| {values} |\n"


def markdown_report(doc: dict[str, Any]) -> str:
    """The targets table and the latency histograms of one bench document."""
    lines = ["| figure | target | measured | |", "|---|---|---|---|"]
    for figure, target, measured, met in targets(doc):
        verdict = "reported" if met is None else ("met" if met else "**not met**")
        lines.append(f"| {figure} | {target} | {measured} | {verdict} |")
    out = "\n".join(lines) + "\n"
    for title, keys in (
        ("1 kHz, priority option", ("realtime",)),
        ("1 kHz, default scheduling", ("realtime_default_scheduling",)),
        ("floor rate, default scheduling", ("realtime_floor_rate", "default")),
        ("floor rate, priority option", ("realtime_floor_rate", "priority")),
        ("floor rate, default scheduling, CPU latency limit", ("cpu_latency_limit", "realtime_floor_rate", "default")),
        ("floor rate, priority option, CPU latency limit", ("cpu_latency_limit", "realtime_floor_rate", "priority")),
        (
            "floor rate, priority option, the controller on a core of its own, CPU latency limit",
            ("cpu_latency_limit", "realtime_floor_rate", "priority_controller_own_core"),
        ),
        ("floor rate, default scheduling, idle CPUs kept busy", ("idle_poll", "realtime_floor_rate", "default")),
        ("floor rate, priority option, idle CPUs kept busy", ("idle_poll", "realtime_floor_rate", "priority")),
    ):
        run = _get(doc, *keys)
        if run:
            out += f"\nLatency of every step, {title} ({_fmt(run.get('rate_hz'), 0)} Hz, {run.get('steps')} steps):\n\n"
            out += _histogram(run)
    out += _cpu_table(doc)
    out += _layout_table(doc)
    return out


def _layout_table(doc: dict[str, Any]) -> str:
    """Separate processes against the observer, monitor and controller in one (``dcreact run --layout``)."""
    lockstep = _get(doc, "layouts", "lockstep")
    if not lockstep:
        return ""
    out = "\nProcess layouts, lockstep, default scheduling (`dcreact run --layout`, `--placement`):\n\n"
    out += "| layout | RTF | CPU per step [µs] |\n|---|---|---|\n"
    for key, title in (
        ("separate", "separate processes"),
        ("composed", "composed (reaction_stack)"),
        ("composed_two_cores", "composed, pinned apart from lwr_sim (two-cores)"),
    ):
        run = lockstep.get(key, {})
        out += f"| {title} | {_fmt(run.get('rtf'))} | {_fmt(run.get('cpu_us_per_step'), 0)} |\n"
    separate = doc.get("realtime_default_scheduling", {})
    composed = _get(doc, "layouts", "realtime_default_scheduling", "composed") or {}
    out += "\nReal time at 1 kHz, default scheduling, by layout:\n\n"
    out += "| layout | late | latency median [µs] | p99 [µs] | CPU per step [µs] |\n|---|---|---|---|---|\n"
    for title, run in (("separate processes", separate), ("composed", composed)):
        late = run.get("late_fraction")
        out += (
            f"| {title} | {_percent(late)} | "
            f"{_fmt(_get(run, 'latency_us', 'median'), 0)} | {_fmt(_get(run, 'latency_us', 'p99'), 0)} | "
            f"{_fmt(_get(run, 'cpu_us_per_step', 'total'), 0)} |\n"
        )
    return out


def _cpu_table(doc: dict[str, Any]) -> str:
    """CPU time per step of each process, in lockstep and in real time at 1 kHz (where both were measured)."""
    columns = [
        (title, _get(doc, *keys))
        for title, keys in (
            ("lockstep, default scheduling", ("lockstep_cpu_us_per_step",)),
            ("the message graph's floor, lockstep (stand-ins)", ("floor", "graph", "cpu_us_per_step")),
            ("real time 1 kHz, priority option", ("realtime", "cpu_us_per_step")),
            ("real time 1 kHz, default scheduling", ("realtime_default_scheduling", "cpu_us_per_step")),
            ("lockstep, CPU latency limit", ("cpu_latency_limit", "lockstep_cpu_us_per_step")),
            (
                "real time, priority option, CPU latency limit",
                ("cpu_latency_limit", "realtime_floor_rate", "priority", "cpu_us_per_step"),
            ),
            (
                "the same, the controller on a core of its own",
                ("cpu_latency_limit", "realtime_floor_rate", "priority_controller_own_core", "cpu_us_per_step"),
            ),
            (
                "real time, priority option, idle CPUs kept busy",
                ("idle_poll", "realtime_floor_rate", "priority", "cpu_us_per_step"),
            ),
        )
    ]
    columns = [(title, values) for title, values in columns if values]
    if not columns:
        return ""
    names = [name for name in columns[0][1] if name != "total"] + ["total"]
    out = "\nCPU time per step of each process [µs] (user and system, every thread, while the run ran):\n\n"
    out += "| process | " + " | ".join(title for title, _ in columns) + " |\n"
    out += "|---|" + "---|" * len(columns) + "\n"
    for name in names:
        out += f"| {name} | " + " | ".join(_fmt(values.get(name), 0) for _, values in columns) + " |\n"
    return out


def _ratio(numerator: Any, denominator: Any) -> Any:
    ok = all(isinstance(v, (int, float)) for v in (numerator, denominator)) and denominator > 0
    return numerator / denominator if ok else None


def _us_per_step(steps_per_s: Any) -> Any:
    return 1e6 / steps_per_s if isinstance(steps_per_s, (int, float)) and steps_per_s > 0 else None


def _largest(values: Any) -> Any:
    return max(values.values(), default=None) if isinstance(values, dict) else None


def _floor_rate(doc: dict[str, Any], scheduling: str, *keys: str) -> Any:
    return _get(doc, "realtime_floor_rate", scheduling, *keys)


def _realtime_floor_lates(doc: dict[str, Any], *section: str) -> str:
    """The real-time floor's late fractions, priority option / default scheduling, of ``doc`` or of its ``section``."""
    return " / ".join(
        _percent(_get(doc, *section, "floor", "realtime_pingpong", kind, "late_fraction"), 2)
        for kind in ("priority", "default")
    )


_OWN_CORE_RUN = ("realtime_floor_rate", "priority_controller_own_core")

#: The rows of :func:`comparison`: a figure and how to write it from one bench document.
_COMPARED: tuple[tuple[str, Any], ...] = (
    ("measured at (UTC)", lambda d: _fmt(d.get("measured_at")).replace("T", " ")[:16]),
    (
        "pingpong median / p99 [µs]",
        lambda d: (
            f"{_fmt(_get(d, 'floor', 'pingpong_us', 'median'), 0)} / {_fmt(_get(d, 'floor', 'pingpong_us', 'p99'), 0)}"
        ),
    ),
    (
        "trivial pair per step [µs] (/ pingpong median; target ≤ 1.5)",
        lambda d: (
            f"{_fmt(_us_per_step(d.get('lockstep_trivial_controller_steps_per_s')), 0)} "
            f"({_fmt(_get(d, 'ratios', 'trivial_step_over_pingpong'))})"
        ),
    ),
    (
        "the physics' floor [µs] (/ pingpong median)",
        lambda d: (
            f"{_fmt(_get(d, 'floor', 'simulated_pingpong_us', 'median'), 0)} "
            f"({_fmt(_get(d, 'ratios', 'simulated_pingpong_over_pingpong'))})"
        ),
    ),
    (
        f"suite / trivial RTF (target ≥ {SUITE_RTF_TARGET:g})",
        lambda d: _fmt(_get(d, "ratios", "suite_over_trivial_rtf")),
    ),
    ("composed and pinned / trivial RTF", lambda d: _fmt(_get(d, "ratios", "suite_over_trivial_rtf_composed"))),
    ("lockstep CPU per step [µs]", lambda d: _fmt(_get(d, "lockstep_cpu_us_per_step", "total"), 0)),
    (
        "the message graph's floor / trivial RTF; its CPU per step [µs]",
        lambda d: (
            f"{_fmt(_get(d, 'ratios', 'graph_floor_over_trivial_rtf'))}; "
            f"{_fmt(_get(d, 'floor', 'graph', 'cpu_us_per_step', 'total'), 0)}"
        ),
    ),
    (
        "1 kHz, priority option: late, p99 [µs]",
        lambda d: (
            f"{_percent(_get(d, 'realtime', 'late_fraction'))}, {_fmt(_get(d, 'realtime', 'latency_us', 'p99'), 0)}"
        ),
    ),
    (
        "floor rate, priority option: late (≤ 1 %), p99 [µs] (/ pingpong p99: ≤ 2.5)",
        lambda d: (
            f"{_percent(_floor_rate(d, 'priority', 'late_fraction'))}, "
            f"{_fmt(_floor_rate(d, 'priority', 'latency_us', 'p99'), 0)} "
            f"({_fmt(_ratio(_floor_rate(d, 'priority', 'latency_us', 'p99'), _get(d, 'floor', 'pingpong_us', 'p99')))})"
        ),
    ),
    ("the real-time floor at the floor rate, priority / default: late", lambda d: _realtime_floor_lates(d)),
    (
        "the message graph's real-time floor at the floor rate, priority / default: late",
        lambda d: " / ".join(
            _percent(_get(d, "floor", "realtime_graph", kind, "late_fraction"), 2) for kind in ("priority", "default")
        ),
    ),
    (
        "floor rate, default scheduling: late, p99 [µs]",
        lambda d: (
            f"{_percent(_floor_rate(d, 'default', 'late_fraction'))}, "
            f"{_fmt(_floor_rate(d, 'default', 'latency_us', 'p99'), 0)}"
        ),
    ),
    (
        "worst wake-up beside the floor-rate run, priority / default [ms]",
        lambda d: (
            f"{_fmt(_floor_rate(d, 'priority', 'responsiveness', 'wakeup_delay_ms_max'), 1)} / "
            f"{_fmt(_floor_rate(d, 'default', 'responsiveness', 'wakeup_delay_ms_max'), 1)}"
        ),
    ),
    (
        "CPU latency limit: trivial / pingpong, floor-rate late (priority)",
        lambda d: (
            f"{_fmt(_get(d, 'cpu_latency_limit', 'ratios', 'trivial_step_over_pingpong'))}, "
            f"{_percent(_get(d, 'cpu_latency_limit', 'realtime_floor_rate', 'priority', 'late_fraction'))}"
        ),
    ),
    (
        "CPU latency limit, priority option, the controller on a core of its own: late, p99 [µs]",
        lambda d: (
            f"{_percent(_get(d, 'cpu_latency_limit', *_OWN_CORE_RUN, 'late_fraction'), 2)}, "
            f"{_fmt(_get(d, 'cpu_latency_limit', *_OWN_CORE_RUN, 'latency_us', 'p99'), 0)}"
        ),
    ),
    (
        "CPU latency limit: the real-time floor, priority / default: late",
        lambda d: _realtime_floor_lates(d, "cpu_latency_limit"),
    ),
    (
        "idle CPUs kept busy: floor-rate late, priority / default",
        lambda d: " / ".join(
            _percent(_get(d, "idle_poll", "realtime_floor_rate", kind, "late_fraction"), 2)
            for kind in ("priority", "default")
        ),
    ),
    (
        "bag of the memory run: states, commands lost; largest memory growth [MB]",
        lambda d: (
            f"{_fmt(_get(d, 'bag_counts', 'missing_states'))}, {_fmt(_get(d, 'bag_counts', 'missing_commands'))}; "
            f"{_fmt(_largest(d.get('rss_growth_mb')))}"
        ),
    ),
    (
        "dcreact run sim_sec4: start-up and closing / wall (≤ 25 %)",
        lambda d: _percent(_get(d, "run_overhead", "overhead_fraction")),
    ),
)


def comparison(documents: list[tuple[str, dict[str, Any]]]) -> str:
    """The headline figures of several bench documents side by side, one column per (label, document).

    A figure a document lacks (an older run, a section it did not measure) is written ``–``.
    """
    out = "| figure | " + " | ".join(label for label, _ in documents) + " |\n"
    out += "|---|" + "---|" * len(documents) + "\n"
    for figure, cell in _COMPARED:
        out += f"| {figure} | " + " | ".join(cell(doc) for _, doc in documents) + " |\n"
    return out
