"""The real-time targets judged on a bench document: each verdict follows its figure against the same run's floor."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from dcreact_ros.bench_report import RESPONSIVE_WAKEUP_RATIO, comparison, markdown_report, targets
from dcreact_ros.cli.main import main


def _run(late: float, p99: float, steps: int, wakeup_ms: float) -> dict[str, Any]:
    return {
        "rate_hz": 1000,
        "steps": steps,
        "late_fraction": late,
        "latency_us": {"median": 500.0, "p99": p99},
        "latency_histogram_us": {"<=500": steps // 2, ">10000": steps - steps // 2},
        "responsiveness": {"wakeup_delay_ms_max": wakeup_ms},
    }


def _doc() -> dict[str, Any]:
    """Every target met: per step 1.4 × the pingpong, suite 0.8 × the trivial RTF, late 0.5 %, p99 2 × floor p99."""
    return {
        "floor": {"pingpong_us": {"median": 200.0, "p99": 400.0}, "simulated_pingpong_us": {"median": 260.0}},
        "lockstep_trivial_controller_steps_per_s": 1e6 / 280.0,
        "lockstep_rtf_default_scheduling": 0.8 * (1e6 / 280.0) / 1000.0,
        "ratios": {
            "trivial_step_over_pingpong": 1.4,
            "simulated_pingpong_over_pingpong": 1.3,
            "suite_over_trivial_rtf": 0.8,
            "suite_over_trivial_rtf_composed": 0.8,
        },
        "layouts": {
            "lockstep": {
                "separate": {"rtf": 2.9, "cpu_us_per_step": 1200.0},
                "composed": {"rtf": 2.8, "cpu_us_per_step": 1000.0},
                "composed_two_cores": {"rtf": 2.86, "cpu_us_per_step": 990.0},
            },
            "realtime_default_scheduling": {
                "composed": {**_run(0.02, 900.0, 30000, 10.0), "cpu_us_per_step": {"total": 1500.0}}
            },
        },
        "realtime": _run(0.005, 800.0, 30000, 10.0),
        "realtime_default_scheduling": _run(0.3, 5000.0, 30000, 10.0),
        "realtime_floor_rate": {
            "default": _run(0.005, 800.0, 30000, 10.0),
            "priority": _run(0.005, 800.0, 30000, 10.0),
        },
        "config": {"memory_s": 300.0},
        "bag_counts": {"missing_states": 0, "missing_commands": 0, "rate_hz": 1000},
        "rss_growth_mb": {"lwr_sim": 1.0, "bag_recorder": 4.0},
        "run_overhead": {
            "overhead_fraction": 0.2,
            "startup_s": 1.0,
            "closing_s": 1.0,
            "running_s": 8.0,
            "wall_s": 10.0,
        },
    }


def _verdicts(doc: dict[str, Any]) -> dict[str, bool | None]:
    return {figure: met for figure, _, _, met in targets(doc)}


def test_every_target_met_on_a_document_within_them() -> None:
    verdicts = _verdicts(_doc())
    judged = {figure: met for figure, met in verdicts.items() if met is not None}
    assert len(judged) == 8 and all(judged.values()), verdicts
    assert "**not met**" not in markdown_report(_doc())


@pytest.mark.parametrize(
    ("path", "value", "figure_start"),
    [
        (("ratios", "trivial_step_over_pingpong"), 1.6, "lwr_sim + trivial"),
        (("ratios", "suite_over_trivial_rtf"), 0.7, "full suite lockstep"),
        (("ratios", "suite_over_trivial_rtf_composed"), 0.7, "the same, observer, monitor and controller"),
        (("realtime_floor_rate", "default", "late_fraction"), 0.011, "real time at the floor rate (1000 Hz), default"),
        (
            ("realtime_floor_rate", "priority", "latency_us", "p99"),
            1001.0,
            "real time at the floor rate (1000 Hz), pri",
        ),
        (("realtime_floor_rate", "priority", "steps"), 29999, "the priority option"),
        (("bag_counts", "missing_commands"), 1, "bag of a"),
        (("rss_growth_mb", "bag_recorder"), 10.5, "bag of a"),
        (("run_overhead", "overhead_fraction"), 0.26, "dcreact run sim_sec4"),
    ],
)
def test_each_target_fails_just_past_its_bound(path: tuple[str, ...], value: float, figure_start: str) -> None:
    doc = copy.deepcopy(_doc())
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    failed = [figure for figure, met in _verdicts(doc).items() if met is False]
    assert len(failed) == 1 and failed[0].startswith(figure_start), failed


def test_the_cpu_bound_says_what_cpu_per_step_the_suite_target_needs() -> None:
    """2 CPUs, a trivial pair at 1e6 / 280 steps/s (RTF 3.57): 0.75 of it leaves a step of 373 µs, so 747 µs of CPU."""
    doc = copy.deepcopy(_doc())
    doc["cpus"] = 2
    doc["lockstep_cpu_us_per_step"] = {"total": 1000.0}
    doc["ratios"]["suite_cpu_bound_over_trivial_rtf"] = 0.56
    rows = {figure: (target, measured, met) for figure, target, measured, met in targets(doc)}
    target, measured, met = rows[
        "the most the CPUs allow the full suite above: every CPU busy with it, over the trivial pair's RTF"
    ]
    assert met is None and target.startswith("reported: below 0.75")
    assert measured == "0.56 (2 CPUs, 1000 µs of CPU per 1-ms step; 0.75 needs ≤ 747 µs)", measured
    composed = rows["the most the CPUs allow the row above: every CPU busy with it, over the trivial pair's RTF"]
    assert composed[1] == "– (2 CPUs, 990 µs of CPU per 1-ms step; 0.75 needs ≤ 747 µs)", composed
    del doc["cpus"]
    assert "(– CPUs, 1000 µs of CPU per 1-ms step; 0.75 needs ≤ – µs)" in markdown_report(doc)


@pytest.mark.parametrize(
    ("incident", "value", "words"),
    [
        ("controller_fault_s", 9.456, "the controller went to FAULT at t = 9.46 s, which ended the run"),
        ("watchdog_trips", 2, "2 watchdog holds"),
        ("safety_stops", 1, "1 safety stops"),
        ("observer_reseeds", 27, "27 re-seeds of the observer"),
        ("residual_delay_max_ms", 501, "residuals up to 501 ms after their states"),
    ],
)
def test_a_floor_rate_run_within_its_bounds_fails_on_an_incident(incident: str, value: float, words: str) -> None:
    """Late 0.5 % and p99 800 µs (within 1 % and 1000 µs), but the run faulted, braked or blinded its observer."""
    doc = copy.deepcopy(_doc())
    quiet = {
        "controller_fault_s": None,
        "watchdog_trips": 0,
        "safety_stops": 0,
        "observer_reseeds": 0,
        "residual_delay_max_ms": 500,  # as late as may be
    }
    for run in doc["realtime_floor_rate"].values():
        run["incidents"] = dict(quiet)
    doc["realtime"]["incidents"] = dict(quiet)
    figure = "real time at the floor rate (1000 Hz), priority scheduling"
    rows = {row[0]: row for row in targets(doc)}
    assert rows[figure][3] is True and rows[figure][2] == "late 0.50 %, p99 800 µs (30000 steps)"
    doc["realtime_floor_rate"]["priority"]["incidents"][incident] = value
    doc["realtime"]["incidents"][incident] = value
    rows = {row[0]: row for row in targets(doc)}
    assert rows[figure][3] is False
    assert rows[figure][2] == f"late 0.50 %, p99 800 µs (30000 steps; {words})", rows[figure][2]
    assert rows["real time at 1 kHz, full suite (priority option)"][2].endswith(f"; {words}")
    assert rows["real time at the floor rate (1000 Hz), default scheduling"][3] is True


def test_skipped_residuals_are_named_but_are_no_incident() -> None:
    """The observer catching up by publishing the newest residual of its batches: reported, not failed."""
    doc = copy.deepcopy(_doc())
    figure = "real time at the floor rate (1000 Hz), priority scheduling"
    doc["realtime_floor_rate"]["priority"]["residuals"] = {"published": 7500, "skipped": 22500}
    rows = {row[0]: row for row in targets(doc)}
    assert rows[figure][2] == "late 0.50 %, p99 800 µs (30000 steps; residuals of 25 % of the states published)"
    assert rows[figure][3] is True
    doc["realtime_floor_rate"]["priority"]["residuals"] = {"published": 30000, "skipped": 0}
    assert {row[0]: row for row in targets(doc)}[figure][2] == "late 0.50 %, p99 800 µs (30000 steps)"
    doc["bag_counts"]["residuals"] = {"published": 60000, "skipped": 240000}
    bag = next(row for row in targets(doc) if row[0].startswith("bag of a"))
    assert bag[2].endswith("; residuals of 20 % of the states published"), bag[2]


def test_responsiveness_is_judged_against_default_scheduling_in_the_same_run() -> None:
    doc = copy.deepcopy(_doc())
    doc["realtime_floor_rate"]["default"]["responsiveness"]["wakeup_delay_ms_max"] = 100.0
    doc["realtime_floor_rate"]["priority"]["responsiveness"]["wakeup_delay_ms_max"] = 100.0 * RESPONSIVE_WAKEUP_RATIO
    assert _verdicts(doc)["the priority option: steps against default scheduling, responsiveness"] is True
    doc["realtime_floor_rate"]["priority"]["responsiveness"]["wakeup_delay_ms_max"] = (
        100.0 * RESPONSIVE_WAKEUP_RATIO + 1
    )
    assert _verdicts(doc)["the priority option: steps against default scheduling, responsiveness"] is False


def test_histograms_give_every_step_a_share() -> None:
    text = markdown_report(_doc())
    assert text.count("Latency of every step") == 4
    assert "| 50.0 % | 50.0 % |" in text


def test_the_layouts_table_sets_each_layout_beside_the_other() -> None:
    text = markdown_report(_doc())
    assert "| composed, pinned apart from lwr_sim (two-cores) | 2.86 | 990 |" in text
    assert "| composed | 2.0 % | 500 | 900 | 1500 |" in text
    doc = copy.deepcopy(_doc())
    del doc["layouts"]
    assert "Process layouts" not in markdown_report(doc)


def test_the_physics_floor_is_reported_beside_the_trivial_step_and_judged_by_nobody() -> None:
    rows = {figure: (measured, met) for figure, _, measured, met in targets(_doc())}
    measured, met = rows["the physics' floor: a round trip whose echo steps lwr_sim's physics once / pingpong median"]
    assert met is None and measured == "1.30 (260 µs)"


def test_the_realtime_floor_is_reported_beside_the_suite_at_its_rate_and_judged_by_nobody() -> None:
    """A document with the real-time floor gets one reported row per scheduling, just above the suite's run at the
    same rate; the judged rows and their verdicts stay as they were, and a document without the floor has none."""
    plain = targets(_doc())
    doc = copy.deepcopy(_doc())
    doc["floor"]["realtime_pingpong"] = {
        "default": _run(0.0123, 1234.0, 29990, 0.0),
        "priority": _run(0.0045, 678.0, 29995, 0.0),
    }
    rows = targets(doc)
    assert len(rows) == len(plain) + 2
    assert [row for row in rows if row[3] is not None] == [row for row in plain if row[3] is not None]
    figures = [figure for figure, *_ in rows]
    for kind, measured in (
        ("default", "late 1.23 %, p99 1234 µs (29990 steps)"),
        ("priority", "late 0.45 %, p99 678 µs (29995 steps)"),
    ):
        figure = (
            f"the real-time floor: the round trip on a wall clock at 1000 Hz, {kind} scheduling, "
            "two processes that do nothing else"
        )
        row = rows[figures.index(figure)]
        assert row[2:] == (measured, None)
        assert rows[figures.index(figure) + 1][0] == f"real time at the floor rate (1000 Hz), {kind} scheduling"
    doc["cpu_latency_limit"] = {
        "floor": {
            "realtime_pingpong": {"default": _run(0.003, 500.0, 29999, 0.0), "priority": _run(0.0, 300.0, 30000, 0.0)}
        }
    }
    compared = _rows(comparison([("with", doc), ("without", _doc())]))
    assert compared["the real-time floor at the floor rate, priority / default: late"] == ["0.45 % / 1.23 %", "– / –"]
    assert compared["CPU latency limit: the real-time floor, priority / default: late"] == ["0.00 % / 0.30 %", "– / –"]


def test_the_cpu_latency_section_is_judged_against_its_own_floor() -> None:
    """The section measured under the CPU latency limit gets its own rows, each against the section's floor: a
    p99 that passes against the main run's floor (2.5 × 400 µs) fails against the section's (2.5 × 100 µs)."""
    doc = _doc()
    # The main run's lockstep and floor-rate figures, set against a floor four times lower.
    section = copy.deepcopy(
        {key: doc[key] for key in ("lockstep_trivial_controller_steps_per_s", "lockstep_rtf_default_scheduling")}
        | {"realtime_floor_rate": doc["realtime_floor_rate"], "ratios": doc["ratios"]}
    )
    section["limit_us"], section["held"] = 0, "CPU latency limit 0 µs held (idle CPUs poll)"
    section["floor"] = {"pingpong_us": {"median": 50.0, "p99": 100.0}, "simulated_pingpong_us": {"median": 65.0}}
    section["ratios"].update(trivial_step_over_pingpong=5.6, suite_over_trivial_rtf=0.5)
    section["realtime_floor_rate"]["priority"]["latency_us"]["p99"] = 200.0
    plain = targets(doc)
    rows = {figure: met for figure, _, _, met in targets({**doc, "cpu_latency_limit": section})}
    suffix = ", CPU latency limit 0 µs (`--cpu-latency-us`)"
    assert len(rows) == len(plain) + 7  # the step rows (the CPU bound among them) and the floor-rate rows
    assert rows[f"lwr_sim + trivial controller, per step / pingpong median{suffix}"] is False
    assert rows[f"full suite lockstep RTF (default scheduling) / trivial pair's RTF{suffix}"] is False
    assert rows[f"real time at the floor rate (1000 Hz), default scheduling{suffix}"] is False  # 800 > 250 µs
    assert rows[f"real time at the floor rate (1000 Hz), priority scheduling{suffix}"] is True  # 200 ≤ 250 µs
    assert rows["real time at the floor rate (1000 Hz), default scheduling"] is True  # 800 ≤ 1000 µs
    report = markdown_report({**doc, "cpu_latency_limit": section})
    assert "Latency of every step, floor rate, priority option, CPU latency limit" in report
    # With the run of every option at once (the controller on a core of its own): one judged row more, its
    # histogram and its CPU column; without it (above) none of them.
    own_core = "real time at the floor rate (1000 Hz), priority scheduling, the controller on a core of its own"
    assert not any(figure.startswith(own_core) for figure in rows) and "on a core of its own" not in report
    section["realtime_floor_rate"]["priority_controller_own_core"] = {
        **_run(0.009, 240.0, 30000, 10.0),
        "cpu_us_per_step": {"reaction_controller": 250.0, "total": 1250.0},
    }
    section["lockstep_cpu_us_per_step"] = {"reaction_controller": 480.0, "total": 1700.0}
    rows = {figure: met for figure, _, _, met in targets({**doc, "cpu_latency_limit": section})}
    assert len(rows) == len(plain) + 8
    assert rows[f"{own_core} (`--placement controller-own-core`){suffix}"] is True  # 0.9 % late, 240 ≤ 250 µs
    report = markdown_report({**doc, "cpu_latency_limit": section})
    assert "floor rate, priority option, the controller on a core of its own, CPU latency limit" in report
    assert "| the same, the controller on a core of its own |" in report and "| 250 |" in report
    # Refused (not root): no rows of its own.
    refused = {"limit_us": 0, "held": "CPU latency limit 0 µs refused (Permission denied: /dev/cpu_dma_latency)"}
    assert len(targets({**doc, "cpu_latency_limit": refused})) == len(plain)


def test_the_idle_poll_section_is_judged_against_the_runs_round_trip_floor_and_its_own_realtime_floor() -> None:
    """Idle polling's floor-rate runs get rows of their own, judged against the main run's round-trip floor (2.5 ×
    400 µs), each beside the real-time floor measured with the pollers; histograms, a CPU column and a compared
    row come with them. Without pollers (refused) the section adds nothing."""
    doc = _doc()
    plain = targets(doc)
    section = {
        "held": "idle polling held on CPU 0, 1 (a SCHED_IDLE busy process on each)",
        "rate_hz": 1000,
        "floor": {
            "realtime_pingpong": {"default": _run(0.002, 450.0, 29990, 0.0), "priority": _run(0.001, 350.0, 29995, 0.0)}
        },
        "realtime_floor_rate": {
            "default": _run(0.004, 1100.0, 30000, 10.0),  # p99 over 2.5 × 400 µs: not met
            "priority": {**_run(0.007, 900.0, 30000, 12.0), "cpu_us_per_step": {"lwr_sim": 612.0, "total": 1500.0}},
        },
    }
    full = {**doc, "idle_poll": section}
    rows = targets(full)
    verdicts = {figure: met for figure, _, _, met in rows}
    suffix = ", idle CPUs kept busy (`--idle-poll`)"
    assert len(rows) == len(plain) + 5  # two real-time floors, two floor-rate runs, the priority option's row
    assert verdicts[f"real time at the floor rate (1000 Hz), default scheduling{suffix}"] is False
    assert verdicts[f"real time at the floor rate (1000 Hz), priority scheduling{suffix}"] is True
    assert verdicts[f"the priority option: steps against default scheduling, responsiveness{suffix}"] is True
    floor_row = next(row for row in rows if row[0].startswith("the real-time floor") and row[0].endswith(suffix))
    assert floor_row[2:] == ("late 0.20 %, p99 450 µs (29990 steps)", None)
    report = markdown_report(full)
    assert "Latency of every step, floor rate, priority option, idle CPUs kept busy (1000 Hz" in report
    assert "| real time, priority option, idle CPUs kept busy |" in report and "| 612 |" in report
    compared = _rows(comparison([("with", full), ("without", doc)]))
    assert compared["idle CPUs kept busy: floor-rate late, priority / default"] == ["0.70 % / 0.40 %", "– / –"]
    refused = {"held": "idle polling refused (CPU 0: Invalid argument); idle CPUs as they were", "rate_hz": 1000}
    assert targets({**doc, "idle_poll": refused}) == plain


def _rows(table: str) -> dict[str, list[str]]:
    lines = table.strip().split("\n")
    assert lines[1].count("---") == len(lines[0].split("|")) - 2  # a Markdown table: its rule under its header
    return {cells[0]: cells[1:] for cells in ([c.strip() for c in line.split("|")[1:-1]] for line in lines)}


def test_the_comparison_writes_each_document_in_a_column_of_its_own() -> None:
    """Two documents side by side: each column holds its own figures; what a document lacks is a dash."""
    fast, slow = _doc(), _doc()
    slow["floor"]["pingpong_us"] = {"median": 400.0, "p99": 1000.0}
    slow["realtime_floor_rate"]["priority"]["late_fraction"] = 0.25
    slow["realtime_floor_rate"]["priority"]["latency_us"]["p99"] = 3000.0
    del slow["rss_growth_mb"], slow["run_overhead"]
    rows = _rows(comparison([("fast", fast), ("slow", slow), ("empty", {})]))
    assert rows["figure"] == ["fast", "slow", "empty"]
    assert rows["pingpong median / p99 [µs]"] == ["200 / 400", "400 / 1000", "– / –"]
    assert rows["trivial pair per step [µs] (/ pingpong median; target ≤ 1.5)"] == ["280 (1.40)", "280 (1.40)", "– (–)"]
    floor_rate = rows["floor rate, priority option: late (≤ 1 %), p99 [µs] (/ pingpong p99: ≤ 2.5)"]
    assert floor_rate == ["0.5 %, 800 (2.00)", "25.0 %, 3000 (3.00)", "–, – (–)"]
    assert rows["bag of the memory run: states, commands lost; largest memory growth [MB]"] == [
        "0, 0; 4.00",
        "0, 0; –",
        "–, –; –",
    ]
    assert rows["dcreact run sim_sec4: start-up and closing / wall (≤ 25 %)"] == ["20.0 %", "–", "–"]


def test_the_command_compares_finished_runs_and_refuses_what_is_not_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--compare LABEL=FILE FILE``: the label heads its column, else the file's name, and a document without some
    figures gets dashes for them. A failed run and a file that is not a JSON object end ``--compare`` and
    ``--markdown`` with a clear error, and so does a document without the figures the targets need ``--markdown``."""
    good, partial = tmp_path / "bench_a.json", tmp_path / "partial.json"
    good.write_text(json.dumps(_doc()))
    partial.write_text(json.dumps({"rss_growth_mb": 5, "floor": 3}))
    assert main(["bench", "--compare", f"first={good}", str(good), str(partial)]) == 0
    rows = _rows(capsys.readouterr().out)
    assert rows["figure"] == ["first", "bench_a", "partial"]
    assert rows["pingpong median / p99 [µs]"] == ["200 / 400", "200 / 400", "– / –"]
    assert main(["bench", "--markdown", str(partial)]) == 2
    assert "is not a complete bench document (KeyError" in capsys.readouterr().err
    for name, content, message in (
        ("failed.json", {"failed": {"section": "floor"}}, "is of a bench run that failed in 'floor'"),
        ("list.json", [1, 2], "is not a bench document"),
    ):
        bad = tmp_path / name
        bad.write_text(json.dumps(content))
        for args in (["--compare", str(good), str(bad)], ["--markdown", str(bad)]):
            assert main(["bench", *args]) == 2, (name, args)
            assert message in capsys.readouterr().err, (name, args)


def test_the_cpu_bound_ratios_follow_the_cpu_per_step_and_are_unknown_without_it() -> None:
    """bench's ratios: 2 CPUs at 1000 µs per 1-ms step allow RTF 2.0, over a trivial pair at RTF 2.5 that is 0.8;
    a run whose CPU time is unknown (a layout run that failed) has no bound, where it used to raise."""
    from dcreact_ros.bench import _ratios

    result = {
        "cpus": 2,
        "floor": {"pingpong_us": {"median": 200.0, "p99": 400.0}, "simulated_pingpong_us": {"median": 300.0}},
        "lockstep_trivial_controller_steps_per_s": 2500.0,
        "lockstep_rtf_default_scheduling": 1.0,
        "lockstep_cpu_us_per_step": {"total": 1000.0},
        "layouts": {"lockstep": {"composed_two_cores": {"rtf": 1.5, "cpu_us_per_step": 800.0}}},
        "realtime": {"latency_us": {"p99": 1000.0}},
    }
    ratios = _ratios(result)
    assert ratios["suite_over_trivial_rtf"] == pytest.approx(0.4)
    assert ratios["suite_cpu_bound_over_trivial_rtf"] == pytest.approx(0.8)
    assert ratios["suite_over_trivial_rtf_composed"] == pytest.approx(0.6)
    assert ratios["suite_cpu_bound_over_trivial_rtf_composed"] == pytest.approx(1.0)
    result["layouts"]["lockstep"]["composed_two_cores"]["cpu_us_per_step"] = None
    result["lockstep_cpu_us_per_step"]["total"] = 0.0
    ratios = _ratios(result)
    assert ratios["suite_cpu_bound_over_trivial_rtf"] is None
    assert ratios["suite_cpu_bound_over_trivial_rtf_composed"] is None
    assert ratios["suite_over_trivial_rtf"] == pytest.approx(0.4)  # the measured ratio is not touched


def test_the_message_graphs_floor_is_reported_beside_the_suite_and_judged_by_nobody() -> None:
    """A document with the graph's floor gets one reported row after the suite's CPU bound, a column of the CPU table
    and a cell of the comparison; the judged rows keep their verdicts, and a document without it has none of them."""
    plain = _doc()
    doc = copy.deepcopy(plain)
    doc["ratios"]["graph_floor_over_trivial_rtf"] = 0.9
    cpu = {"lwr_sim": 300.0, "momentum_observer": 200.0, "total": 500.0}
    doc["floor"]["graph"] = {"rtf": 3.21, "cpu_us_per_step": cpu}
    doc["lockstep_cpu_us_per_step"] = {"lwr_sim": 400.0, "momentum_observer": 350.0, "total": 750.0}
    rows = targets(doc)
    figures = [figure for figure, _, _, _ in rows]
    graph = next(i for i, figure in enumerate(figures) if figure.startswith("the message graph's floor: "))
    assert figures[graph - 1].startswith("the most the CPUs allow the full suite above")
    _, target, measured, met = rows[graph]
    assert met is None and target.startswith("reported: below 0.75")
    assert measured == "0.90 (3.21 against 3.57; 500 µs of CPU per step, the suite 750)"
    assert [(f, m) for f, _, _, m in rows if not f.startswith("the message graph's")] == [
        (f, m) for f, _, _, m in targets({**plain, "lockstep_cpu_us_per_step": doc["lockstep_cpu_us_per_step"]})
    ]
    assert not any(f.startswith("the message graph's") for f, _, _, _ in targets(plain))
    table = _rows(markdown_report(doc).split("CPU time per step of each process")[1].split("\n\n")[1])
    assert table["lwr_sim"][:2] == ["400", "300"] and table["total"][:2] == ["750", "500"]
    compared = _rows(comparison([("a", doc), ("b", plain)]))
    assert compared["the message graph's floor / trivial RTF; its CPU per step [µs]"] == ["0.90; 500", "–; –"]


def test_the_graph_floor_ratio_is_its_rtf_over_the_trivial_pairs_and_unknown_without_it() -> None:
    from dcreact_ros.bench import _step_ratios

    result = {
        "cpus": 2,
        "floor": {"pingpong_us": {"median": 200.0}, "simulated_pingpong_us": {"median": 300.0}},
        "lockstep_trivial_controller_steps_per_s": 2500.0,
        "lockstep_rtf_default_scheduling": 1.0,
        "lockstep_cpu_us_per_step": {"total": 1000.0},
    }
    assert _step_ratios(result)["graph_floor_over_trivial_rtf"] is None
    result["floor"]["graph"] = {"rtf": 2.0}
    assert _step_ratios(result)["graph_floor_over_trivial_rtf"] == pytest.approx(0.8)


def test_the_message_graphs_realtime_floor_is_reported_after_the_bare_one_and_judged_by_nobody() -> None:
    doc = copy.deepcopy(_doc())
    for kind in ("default", "priority"):
        doc["floor"].setdefault("realtime_pingpong", {})[kind] = {**_run(0.001, 600.0, 30000, 5.0)}
    doc["floor"]["realtime_graph"] = {
        "default": {**_run(0.25, 4000.0, 29000, 5.0), "cpu_us_per_step": {"total": 1700.0}},
        "priority": {**_run(0.04, 1500.0, 30000, 5.0), "cpu_us_per_step": {"total": 1600.0}},
    }
    rows = targets(doc)
    figures = [figure for figure, _, _, _ in rows]
    for scheduling, measured in (
        ("default scheduling", "late 25.00 %, p99 4000 µs (29000 steps; 1700 µs of CPU per step)"),
        ("priority scheduling", "late 4.00 %, p99 1500 µs (30000 steps; 1600 µs of CPU per step)"),
    ):
        i = next(i for i, f in enumerate(figures) if f.startswith("the message graph's real-time") and scheduling in f)
        assert figures[i - 1].startswith("the real-time floor: ") and scheduling in figures[i - 1]
        assert figures[i + 1].startswith("real time at the floor rate") and scheduling in figures[i + 1]
        assert rows[i][2] == measured and rows[i][3] is None
    assert [(f, m) for f, _, _, m in rows if not f.startswith("the message graph's")] == [
        (f, m)
        for f, _, _, m in targets({**doc, "floor": {k: v for k, v in doc["floor"].items() if k != "realtime_graph"}})
    ]
    compared = _rows(comparison([("a", doc), ("b", _doc())]))
    assert compared["the message graph's real-time floor at the floor rate, priority / default: late"] == [
        "4.00 % / 25.00 %",
        "– / –",
    ]


def test_the_idle_poll_rows_do_not_repeat_the_graphs_realtime_floor_measured_without_the_pollers() -> None:
    doc = copy.deepcopy(_doc())
    doc["floor"]["realtime_graph"] = {
        kind: {**_run(0.04, 1500.0, 30000, 5.0), "cpu_us_per_step": {"total": 1600.0}}
        for kind in ("default", "priority")
    }
    doc["idle_poll"] = {"realtime_floor_rate": copy.deepcopy(doc["realtime_floor_rate"])}
    figures = [figure for figure, _, _, _ in targets(doc)]
    assert sum(f.startswith("the message graph's real-time floor") for f in figures) == 2
    assert sum(f.endswith("idle CPUs kept busy (`--idle-poll`)") for f in figures) == 3


def test_a_graph_floor_that_failed_is_an_error_in_the_document_and_dashes_in_the_report(monkeypatch) -> None:
    """A failed graph floor does not end the bench: its figures are ``{"error": ...}``, and the report still renders
    (the ratio unknown, the row and the comparison with dashes, no CPU column)."""
    import dcreact_ros.ros.graph_floor as graph_floor
    from dcreact_ros.bench import _graph_floor, _step_ratios

    def fail(*args, **kwargs):
        raise RuntimeError("the message graph's floor failed: recorder ended early\nits log")

    monkeypatch.setattr(graph_floor, "graph_round", fail)
    figures = _graph_floor(1.0, rate_hz=700)
    assert figures == {"error": "the message graph's floor failed: recorder ended early"}
    doc = copy.deepcopy(_doc())
    doc["floor"]["graph"] = figures
    doc["floor"]["realtime_graph"] = {"default": figures, "priority": figures}
    doc["cpus"] = 2
    doc["lockstep_cpu_us_per_step"] = {"total": 750.0}
    doc["ratios"]["graph_floor_over_trivial_rtf"] = _step_ratios(doc)["graph_floor_over_trivial_rtf"]
    assert doc["ratios"]["graph_floor_over_trivial_rtf"] is None
    rows = {figure: measured for figure, _, measured, _ in targets(doc)}
    graph = next(measured for figure, measured in rows.items() if figure.startswith("the message graph's floor"))
    assert graph.startswith("– (– against"), graph
    text = markdown_report(doc)
    assert "the message graph's floor, lockstep (stand-ins)" not in text
    compared = _rows(comparison([("a", doc)]))
    assert compared["the message graph's floor / trivial RTF; its CPU per step [µs]"] == ["–; –"]
