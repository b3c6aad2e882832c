"""The sweep's report: every run a row, FAULT runs marked and never compared, the paper's ordering judged."""

from __future__ import annotations

from typing import Any

from dcreact_ros.scenarios.sweep import _report


def _entry(strategy: str, off_mm: tuple[float, float], states: list[str]) -> dict[str, Any]:
    off = [1e-3 * v for v in off_mm]
    return {
        "model": "gaz",
        "profile": "linear",
        "reading": "base",
        "strategy": strategy,
        "row": {
            "a_des0": 30.0,
            "travel_m": 0.2,
            "off_axis_max_m": off,
            "extra": {
                "off_axis_at_reaction_end_m": off,
                "final_off_axis_m": off,
                "peak_joint_speed_ratio": 0.8,
                "controller_states": states,
            },
        },
    }


ENDED = ["HOLD", "REACTION", "POST_REACTION"]


def test_the_paper_ordering_is_judged_on_both_axes() -> None:
    rows = [_entry("projected", (2.0, 4.0), ENDED), _entry("unprojected", (28.0, 60.0), ENDED)]
    text = _report(rows, 60.0)
    assert "| gaz | linear | base | projected | 30.00 | 0.200 | 2.0 / 4.0 |" in text
    assert "projected / unprojected 0.07 and 0.07, ≤ ½ in both (the paper's ordering)" in text
    rows[0] = _entry("projected", (2.0, 31.0), ENDED)
    assert "not ≤ ½ in both" in _report(rows, 60.0)


def test_a_run_that_faulted_is_marked_and_not_compared() -> None:
    rows = [_entry("projected", (2.0, 4.0), ENDED), _entry("unprojected", (1.0, 1.0), ["HOLD", "REACTION", "FAULT"])]
    text = _report(rows, 60.0)
    assert text.count("| FAULT |") == 1 and text.count("| POST_REACTION |") == 1
    assert "gaz, linear, base: not compared, unprojected ended in FAULT." in text
    assert "the paper's ordering" not in text
