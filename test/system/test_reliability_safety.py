"""Reliability matrix, safety (issue 9): the torque rate limit, and the contact force of Exp. 2.

* The rate limit: every command the controller publishes changes by at most rate_limit · Δt from the
  previous one, at start-up values and after a change at run time, through a reaction whose first
  command would jump by far more (so the limit is exercised, not just respected by a gentle law).
* ISO/TS 15066: in the paper's Exp. 2 (the arm moves down at 0.1 m/s under the Cartesian impedance into
  a light box and reacts on detection) the peak contact force, lwr_sim's ground truth
  ``/sim/contact_force``, must stay below the quasi-static limit of 140 N; a failure says by how much.
  The run is ``dcreact run exp2``'s own (installed executables, the shipped parameters plus the
  scenario's): the ``projected`` run by default, every run of the scenario under ``pytest -m soak``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers.reliability import SUITE, ReliabilityProbe, check_commands, soak_test
from helpers.ros import RosHarness, call_service
from helpers.suite import start_inprocess
from rclpy.parameter import Parameter

from dcreact_ros.bag import iter_messages
from dcreact_ros.core.model import RobotModel
from dcreact_ros.scenarios.runner import execute_run, plan_runs

ISO_TS_15066_QUASI_STATIC_N = 140.0


def test_torque_rate_limit_holds(ros: RosHarness, model: RobotModel) -> None:
    """rate_limit = 2000 Nm/s through a projected reaction at a_des0 = 30 m/s², then 500 Nm/s set at run time.

    Pass: every pair of consecutive commands satisfies |Δτ_j| ≤ rate_limit · Δt (Δt from their stamps),
    with the limit in force at the time; the limiter did cut commands in both phases (else the test
    would not have tested it); every command finite and within the effort limits.
    """
    params = {
        "lwr_sim": {"min_subscribers": 3},
        "reaction_controller": {
            "strategy": "projected",
            "direction": [1.0, 0.0, 0.0],
            "rate_limit": 2000.0,
            "reaction_timeout_s": 0.3,
        },
    }
    nodes = start_inprocess(ros, params, SUITE)
    controller = nodes["reaction_controller"]
    probe = ReliabilityProbe(ros.node("probe"))
    ros.spin_until(lambda: probe.sim_time >= 0.05, 60.0, "50 ms of hold")
    probe.trigger()
    ros.spin_until(lambda: len(probe.active) == 1, 30.0, "the first reaction")
    end = probe.sim_time + 0.1
    ros.spin_until(lambda: probe.sim_time >= end, 30.0, "0.1 s of reaction")
    cut_first = controller.controller.limiter.rate_limited_count
    assert controller.set_parameters([Parameter("rate_limit", value=500.0)])[0].successful
    switch = probe.states[-1].stamp_ns
    ros.spin_until(lambda: "POST_REACTION" in probe.controller_states, 60.0, "the end of the first reaction")
    assert call_service(ros, "reaction_controller", "reset").success
    reset_stamp = probe.states[-1].stamp_ns
    ros.spin_until(lambda: probe.sim_time >= reset_stamp * 1e-9 + 0.02, 30.0, "20 ms after the reset")
    probe.trigger()
    ros.spin_until(lambda: len(probe.active) == 2, 30.0, "the second reaction")
    end = probe.sim_time + 0.1
    ros.spin_until(lambda: probe.sim_time >= end, 30.0, "0.1 s of the second reaction")
    cut_second = controller.controller.limiter.rate_limited_count - cut_first
    # Commands up to the change obey 2000 Nm/s; from the first one computed after it, 500 Nm/s.
    # (A command in flight when the parameter changed may be either: it is checked against the looser.)
    first = {s: t for s, t in probe.commands.items() if s <= switch + 1_000_000}
    second = {s: t for s, t in probe.commands.items() if s > switch + 1_000_000}
    restart = min(s for s in probe.commands if s > reset_stamp)
    stats_first = check_commands(first, model, rate_limit=2000.0)
    stats_second = check_commands(second, model, rate_limit=500.0, restarts=[restart])
    print(f"rate limit 2000 Nm/s: {stats_first}, cut {cut_first} times")
    print(f"rate limit 500 Nm/s: {stats_second}, cut {cut_second} times")
    assert cut_first > 0 and cut_second > 0
    assert stats_first.max_rate_ratio > 0.99 and stats_second.max_rate_ratio > 0.99  # the limit was reached


def _exp2_peak_force(tmp_path: Path, label: str) -> tuple[float, dict, list[str]]:
    """Peak contact force [N], the run's facts, and the reactions the bag recorded (/reaction/active)."""
    runs = {run.label: run for run in plan_runs("exp2", tmp_path)}
    run = runs[label]
    facts = execute_run(run, progress=print)
    forces, reactions = [], []
    for m in iter_messages(run.bag_dir, ["/sim/contact_force", "/reaction/active"], decode=True):
        if m.topic == "/reaction/active":
            reactions.append(m.message.data)
        else:
            forces.append([m.message.wrench.force.x, m.message.wrench.force.y, m.message.wrench.force.z])
    assert forces, "no /sim/contact_force in the bag"
    return float(np.linalg.norm(forces, axis=1).max()), facts, reactions


def _check_exp2(tmp_path: Path, label: str) -> None:
    peak, facts, reactions = _exp2_peak_force(tmp_path, label)
    states = facts["controller_states"]
    margin = ISO_TS_15066_QUASI_STATIC_N - peak
    print(f"exp2 {label}: peak contact force {peak:.1f} N, {margin:+.1f} N to the 140 N limit; states {states}")
    # The arm must have touched the box and reacted on the detection, or the check below would be empty.
    # (The reaction's latched record, not the states the runner saw: a late-matched reader can miss one.)
    assert peak > 1.0 and len(reactions) == 1 and json.loads(reactions[0])["cause"] == "collision", reactions
    assert peak < ISO_TS_15066_QUASI_STATIC_N, (
        f"exp2 {label}: the peak contact force {peak:.1f} N exceeds ISO/TS 15066's quasi-static 140 N "
        f"by {-margin:.1f} N"
    )


def test_exp2_contact_force_below_iso_ts_15066(tmp_path: Path) -> None:
    """Exp. 2 with the shipped settings (the scenario's ``projected`` run): peak contact force < 140 N."""
    _check_exp2(tmp_path, "projected")


@soak_test
@pytest.mark.parametrize("label", ["reflex_k4", "reflex_k5", "projected"])
def test_exp2_contact_force_every_run(tmp_path: Path, label: str) -> None:
    """Every run of Exp. 2 (reflex K = 4 and 5 as well): peak contact force < 140 N."""
    _check_exp2(tmp_path, label)
