"""Live reconfiguration through the nodes, with real SetParameters calls, in lockstep (issue 13).

The core-level invariant (``test/unit/test_reconfigure.py``) proves, parameter by parameter, that a
change never makes a command jump. Here the same changes go through the ROS parameter service of
the running suite (lwr_sim in lockstep, the observer, the monitor, the controller), so that the whole
path is covered: the schema's validation of the batch, the post-set application between two states,
``SwitchingController.reconfigure``. What would have caught the defect of issue 13 (a ``strategy``
change in IMPEDANCE threw the arm until lwr_sim's speed stop braked it): the flange's motion at rest
and lwr_sim's safety-stop count.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.params import changed_value
from helpers.reliability import SUITE, check_commands
from helpers.ros import BIN, CONFIG, NodeProcess, RosHarness, call_service
from helpers.suite import Probe, ros_args_for, start_inprocess
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

from dcreact_ros.core.model import RobotModel
from dcreact_ros.nodes.collision_monitor_params import SCHEMA as MONITOR_SCHEMA
from dcreact_ros.nodes.momentum_observer_params import SCHEMA as OBSERVER_SCHEMA
from dcreact_ros.nodes.reaction_controller_params import SCHEMA as CONTROLLER_SCHEMA
from sim_bridge.params import SCHEMA as SIM_SCHEMA

#: Simulated time between two parameter changes, and after the last one [s].
BETWEEN_S = 0.02
AFTER_S = 0.5
#: The controller states and the parameters that bring the suite into them.
SETUPS = {
    "HOLD": {},
    "IMPEDANCE": {"initial_mode": "impedance"},
    # A slow retreat (0.02 m/s along base z, 25 s long, no timeout): still under way when the last change has
    # been made, however fast the machine (lockstep runs on while a SetParameters call is served: some 0.1 to
    # 0.3 s of simulated time per call).
    "REACTION": {
        "strategy": "projected_exact",
        "a_des0": 5.0,
        "max_speed": 0.02,
        "retreat_distance": 0.5,
        "reaction_timeout_s": 1000.0,
        "direction": [0.0, 0.0, 1.0],
        "direction_frame": "lwr_link_0",
        "trigger_at_s": 0.05,
    },
    "POST_REACTION": {"strategy": "stop", "reaction_timeout_s": 0.05, "trigger_at_s": 0.05},
}


def set_parameter(ros: RosHarness, node: str, name: str, value) -> SetParametersResult:
    """One SetParameters call to ``/node/set_parameters`` (the service ``ros2 param set`` uses)."""
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return call_service(ros, node, "set_parameters", SetParameters, request).results[0]


def flange_motion(model: RobotModel, probe: Probe, after_ns: int) -> float:
    """Largest displacement of the flange from its position at ``after_ns`` [m]."""
    rows = [s.position for s in probe.states if s.stamp_ns >= after_ns]
    start = model.frame_pose(rows[0])[1]
    return max(float(np.linalg.norm(model.frame_pose(q)[1] - start)) for q in rows)


def _wait_sim(ros: RosHarness, probe: Probe, seconds: float, what: str) -> None:
    end = probe.sim_time + seconds
    ros.spin_until(lambda: probe.sim_time >= end, 60.0, what)


@pytest.mark.parametrize("state", list(SETUPS))
def test_every_settable_controller_parameter_in_every_state(ros: RosHarness, model: RobotModel, state: str) -> None:
    """Every settable parameter of reaction_controller changed, one SetParameters call after another, in each state.

    Pass: every call succeeds; the controller stays in its state; every command is finite, within the
    limits and the (largest) rate limit; lwr_sim's speed stop never trips; at rest (every state but
    REACTION) the flange moves at most 1 mm from the first change to 0.5 s after the last. The defect of
    issue 13 (the impedance set-point reset to the base origin) moved it by decimetres and tripped the stop.
    """
    nodes = start_inprocess(
        ros,
        {"lwr_sim": {"min_subscribers": 3}, "reaction_controller": {"trigger_on_collision": False, **SETUPS[state]}},
        SUITE,
    )
    probe = Probe(ros.node("probe"))
    ros.spin_until(lambda: probe.controller_states[-1:] == [state] and probe.sim_time > 0.15, 60.0, state)
    mark = probe.states[-1].stamp_ns
    changed = [p for p in CONTROLLER_SCHEMA.settable() if p.name not in SETUPS[state]]
    for spec in changed:
        result = set_parameter(ros, "reaction_controller", spec.name, changed_value(spec))
        assert result.successful, f"{spec.name}: {result.reason}"
        _wait_sim(ros, probe, BETWEEN_S, f"after {spec.name}")
    _wait_sim(ros, probe, AFTER_S, "after the last change")
    after = probe.controller_states[probe.controller_states.index(state) :]
    session = nodes["reaction_controller"].controller.session
    ending = None if session is None else (session.end_reason, round(session.travel, 4), session.start_time)
    assert set(after) == {state}, (after, ending, probe.sim_time)
    sim = nodes["lwr_sim"]
    assert sim.stepper.safety_stops == 0 and sim.stepper.late == 0
    check_commands({k: v for k, v in probe.commands.items() if k >= mark}, model, rate_limit=7.5e4)
    if state != "REACTION":
        moved = flange_motion(model, probe, mark)
        assert moved <= 1e-3, f"the flange moved {moved * 1e3:.2f} mm at rest"
    print(f"{state}: {len(changed)} parameters changed; flange moved {flange_motion(model, probe, mark) * 1e3:.3f} mm")


def test_hold_frequency_changes_the_deflection_under_a_push(ros: RosHarness, model: RobotModel) -> None:
    """hold_frequency_hz 5 → 2.5 Hz at run time: the steady deflection under a constant 10 N push grows ~4×.

    K = ω² M(q_d) so the deflection scales with 1/ω²; lwr_sim's contact-free push at the flange origin is
    the constant external force. 4 ± 10 %: the hold's damping settles within 0.3 s at 2.5 Hz (ζ = 1), and
    the simulated arm (PyBullet) differs from the model only by round-off.
    """
    start_inprocess(
        ros, {"lwr_sim": {"min_subscribers": 3}, "reaction_controller": {"trigger_on_collision": False}}, SUITE
    )
    probe = Probe(ros.node("probe"))
    ros.spin_until(lambda: probe.sim_time > 0.05, 60.0, "the suite to run")
    rest = model.frame_pose(probe.states[-1].position)[1]
    probe.push("lwr_flange", (0.0, 10.0, 0.0))
    _wait_sim(ros, probe, 1.5, "the deflection at 5 Hz")
    first = np.linalg.norm(model.frame_pose(probe.states[-1].position)[1] - rest)
    assert set_parameter(ros, "reaction_controller", "hold_frequency_hz", 2.5).successful
    _wait_sim(ros, probe, 2.0, "the deflection at 2.5 Hz")
    second = np.linalg.norm(model.frame_pose(probe.states[-1].position)[1] - rest)
    print(f"deflection {first * 1e3:.3f} mm at 5 Hz, {second * 1e3:.3f} mm at 2.5 Hz: × {second / first:.3f}")
    assert first > 1e-4
    assert second / first == pytest.approx(4.0, rel=0.1)


def test_an_unknown_direction_frame_is_refused_and_the_last_valid_one_is_used(ros: RosHarness) -> None:
    """A run-time direction_frame that is not a URDF frame: refused with the reason, the state kept, and the
    next reaction along the last valid frame."""
    start_inprocess(
        ros,
        {
            "lwr_sim": {"min_subscribers": 3},
            "reaction_controller": {"trigger_on_collision": False, "strategy": "projected_exact"},
        },
        SUITE,
    )
    probe = Probe(ros.node("probe"))
    ros.spin_until(lambda: probe.sim_time > 0.05, 60.0, "the suite to run")
    assert set_parameter(ros, "reaction_controller", "direction", [0.0, 0.0, 1.0]).successful
    assert set_parameter(ros, "reaction_controller", "direction_frame", "lwr_link_0").successful
    refused = set_parameter(ros, "reaction_controller", "direction_frame", "no_such_frame")
    assert not refused.successful
    assert "'no_such_frame' is not a frame of the URDF" in refused.reason
    assert probe.controller_states[-1] == "HOLD"
    probe.trigger()
    ros.spin_until(lambda: probe.active, 30.0, "the reaction")
    assert probe.active[0]["frame"] == "lwr_link_0"
    np.testing.assert_allclose(probe.active[0]["direction_base"], [0.0, 0.0, 1.0], atol=1e-12)


def test_the_readme_strategy_example_through_the_executables(ros: RosHarness, model: RobotModel, tmp_path) -> None:
    """The README's `ros2 param set /reaction_controller strategy unprojected`, in IMPEDANCE at rest, with the
    installed executables: the flange stays within 1 mm and lwr_sim's speed stop never trips."""
    params = {
        "lwr_sim": {"min_subscribers": 3},
        "reaction_controller": {"initial_mode": "impedance", "trigger_on_collision": False},
    }
    processes = {
        name: NodeProcess(name, ros_args_for(params.get(name, {}), CONFIG), log_dir=tmp_path)
        for name in ("momentum_observer", "collision_monitor", "reaction_controller")
    }
    probe = Probe(ros.node("probe"))
    sim = NodeProcess("lwr_sim", ros_args_for(params["lwr_sim"], CONFIG), log_dir=tmp_path)
    try:
        ros.spin_until(lambda: probe.controller_states[-1:] == ["IMPEDANCE"] and probe.sim_time > 0.1, 60.0, "run")
        mark = probe.states[-1].stamp_ns
        for strategy in ("unprojected", "reflex", "projected"):
            assert set_parameter(ros, "reaction_controller", "strategy", strategy).successful
            _wait_sim(ros, probe, 0.1, f"after strategy {strategy}")
        _wait_sim(ros, probe, AFTER_S, "0.5 s after the last change")
        moved = flange_motion(model, probe, mark)
        assert moved <= 1e-3, f"the flange moved {moved * 1e3:.2f} mm"
        assert probe.controller_states[-1] == "IMPEDANCE"
    finally:
        for process in (sim, *processes.values()):
            process.stop()
    assert "safety stop" not in sim.log(), sim.log()[-2000:]
    assert BIN.exists()


# ---------------------------------------------------------------------------------------------- other nodes
def _observer_value(node, name):
    config = node.observer.config
    return {"gains": list(config.gains), "reseed_gap_s": config.reseed_gap_s, "wrench_damping": config.wrench_damping}[
        name
    ]


def _monitor_value(node, name):
    config = node.detector.config
    return {
        "thresholds": list(config.thresholds),
        "debounce_samples": config.debounce_samples,
        "proposal_factor": config.proposal_factor,
        "proposal_minimum": config.proposal_minimum,
    }[name]


def _sim_value(node, name):
    stepper, world = node.stepper, node.world
    if name == "q0":
        return stepper.q0.tolist()
    if name in ("gravity_compensation", "noise_q_std", "noise_dq_std", "noise_tau_std"):
        return getattr(world.config, name)
    if name.startswith("fault_"):
        return getattr(stepper.faults.config, name[len("fault_") :])
    return getattr(stepper.config, name)


OTHER_NODES = {
    "momentum_observer": (OBSERVER_SCHEMA, _observer_value),
    "collision_monitor": (MONITOR_SCHEMA, _monitor_value),
    "lwr_sim": (SIM_SCHEMA, _sim_value),
}


@pytest.mark.parametrize("node_name", list(OTHER_NODES))
def test_every_settable_parameter_of_the_other_nodes_reaches_their_core(ros: RosHarness, node_name: str) -> None:
    """Each settable parameter of the observer, the monitor and lwr_sim, changed by SetParameters, is the
    value their core runs with at once (the cores' unit tests show what each value does); the recorder's
    parameters are all read-only, and a read-only one is refused."""
    schema, value_of = OTHER_NODES[node_name]
    node = start_inprocess(ros, {}, [node_name])[node_name]
    for spec in schema.settable():
        value = changed_value(spec)
        result = set_parameter(ros, node_name, spec.name, value)
        assert result.successful, f"{spec.name}: {result.reason}"
        got = value_of(node, spec.name)
        expected = list(value) if isinstance(value, list) else value
        assert got == pytest.approx(expected), spec.name
    read_only = next(p for p in schema if p.read_only)
    assert not set_parameter(ros, node_name, read_only.name, read_only.default).successful
