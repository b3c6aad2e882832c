"""The node suite end to end over real DDS, launch-free: in-process executors and installed executables."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.model import Q0_SIM
from helpers.ros import BIN, CONFIG, RosHarness, call_service
from helpers.suite import Probe, ros_args_for, sec4_projected_exact, start_inprocess, start_processes
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from dcreact_ros.core.controller import ControllerState
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.reaction import reaction_torque
from dcreact_ros.nodes.reaction_controller import ReactionControllerNode
from dcreact_ros.ros.io import ns_to_stamp

SUITE = ("lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller")
# The simulator waits for its three readers of /joint_states: the observer, the controller, the probe.
PAPER = sec4_projected_exact(3)


def _flange_motion(model: RobotModel, probe: Probe, basis: np.ndarray, t_switch: float) -> tuple[float, np.ndarray]:
    t, q = probe.trajectory()
    positions = np.array([model.frame_pose(qi)[1] for qi in q])
    after = t >= t_switch
    origin = positions[np.searchsorted(t, t_switch)]
    displacement = (positions[after] - origin) @ basis.T
    return float(displacement[:, 0].max()), np.abs(displacement[:, 1:]).max(axis=0)


def _run_until_post_reaction(ros: RosHarness, probe: Probe, timeout_s: float = 120.0) -> None:
    ros.spin_until(lambda: "POST_REACTION" in probe.controller_states, timeout_s, "POST_REACTION")
    end = probe.sim_time + 0.1
    ros.spin_until(lambda: probe.sim_time >= end, 30.0, "0.1 s after the reaction")


def _check_paper_scenario(model: RobotModel, probe: Probe) -> None:
    assert probe.controller_states[:3] == ["HOLD", "REACTION", "POST_REACTION"], probe.controller_states
    info = probe.active[0]
    assert info["strategy"] == "projected_exact" and info["cause"] == "scheduled"
    assert info["time_s"] == pytest.approx(0.1, abs=1e-9)
    basis = np.array(info["basis_base"])
    flange_x = model.frame_pose(probe.state_at(round(info["time_s"] * 1e9)).position)[0][:, 0]
    np.testing.assert_allclose(basis[0], flange_x, atol=1e-9)  # x of the flange, taken at the switch
    travel, drift = _flange_motion(model, probe, basis, info["time_s"])
    print(f"paper scenario: travel {travel:.4f} m, off-axis {drift * 1e3} mm")
    assert travel >= 0.15
    assert drift.max() < 1e-3


def test_paper_scenario_in_process(ros: RosHarness, model: RobotModel) -> None:
    start_inprocess(ros, PAPER, SUITE)
    probe = Probe(ros.node("probe"))
    _run_until_post_reaction(ros, probe)
    _check_paper_scenario(model, probe)
    # ~/reset returns the controller to HOLD (and it holds where it is).
    response = call_service(ros, "reaction_controller", "reset")
    assert response.success and "POST_REACTION -> HOLD" in response.message
    ros.spin_until(lambda: probe.controller_states[-1] == "HOLD", 10.0, "HOLD after reset")
    before = probe.states[-1].position
    end = probe.sim_time + 0.2
    ros.spin_until(lambda: probe.sim_time >= end, 30.0, "0.2 s of hold")
    assert np.abs(probe.states[-1].position - before).max() < 2e-3


#: The executables of each layout but lwr_sim, and the readers of /joint_states lwr_sim then waits for (the probe
#: is one).
LAYOUTS = {"separate": (SUITE[1:], 3), "composed": (("reaction_stack",), 2)}


@pytest.mark.parametrize("layout", LAYOUTS)
def test_paper_scenario_with_installed_executables(
    ros: RosHarness, model: RobotModel, tmp_path: Path, layout: str
) -> None:
    """The same scenario from the node executables, or from ``reaction_stack`` (the three nodes in one process,
    under their own names: its services and parameters are the nodes' own)."""
    executables, readers = LAYOUTS[layout]
    params = sec4_projected_exact(readers)
    # One command line for the three nodes: each override names its node, as ``-p node:name:=value`` does.
    params["reaction_stack"] = {f"reaction_controller:{k}": v for k, v in params["reaction_controller"].items()}
    probe = Probe(ros.node("probe"))
    processes = start_processes(params, executables, tmp_path, params_file=CONFIG)
    try:
        # The simulator comes last, once the probe has the controller's first state: nothing moves before.
        ros.spin_until(lambda: probe.controller_states == ["HOLD"], 60.0, "the controller's HOLD")
        processes.update(start_processes(params, SUITE[:1], tmp_path, params_file=CONFIG))
        _run_until_post_reaction(ros, probe, timeout_s=180.0)
        _check_paper_scenario(model, probe)
        for node in ("momentum_observer", "collision_monitor"):
            assert call_service(ros, node, "reset").success, node
        response = call_service(ros, "reaction_controller", "reset")
        assert response.success
        ros.spin_until(lambda: probe.controller_states[-1] == "HOLD", 10.0, "HOLD after reset")
        # A parameter set at run time reaches its own node only (the monitor's limits, in its status).
        request = SetParameters.Request(parameters=[Parameter("thresholds", value=[20.0] * 7).to_parameter_msg()])
        assert call_service(ros, "collision_monitor", "set_parameters", SetParameters, request).results[0].successful
        assert list(_get_parameter(ros, "collision_monitor", "thresholds")) == [20.0] * 7
        assert _get_parameter(ros, "momentum_observer", "thresholds") is None  # not one of the observer's
    finally:
        codes = {name: p.stop(signal.SIGINT) for name, p in processes.items()}
    assert all(code == 0 for code in codes.values()), {n: (c, processes[n].log()[-2000:]) for n, c in codes.items()}


def _get_parameter(ros: RosHarness, node: str, name: str) -> object:
    """A node's parameter through ``/node/get_parameters`` (as ``ros2 param get``); None if it has none so named."""
    request = GetParameters.Request(names=[name])
    values = call_service(ros, node, "get_parameters", GetParameters, request).values
    if not values or values[0].type == ParameterType.PARAMETER_NOT_SET:
        return None
    return Parameter.from_parameter_msg(ParameterMsg(name=name, value=values[0])).value


def test_push_is_detected_and_the_reaction_moves_away(ros: RosHarness, model: RobotModel) -> None:
    params = {
        "lwr_sim": {"min_subscribers": 3},
        "reaction_controller": {"strategy": "projected_exact", "a_des0": 10.0, "retreat_distance": 0.1},
    }
    start_inprocess(ros, params, SUITE)
    probe = Probe(ros.node("probe"))
    ros.spin_until(lambda: probe.sim_time >= 0.2, 60.0, "0.2 s of hold")
    force = np.array([0.0, 0.0, -40.0])  # 40 N pressing down on the flange
    probe.push("lwr_flange", force)
    ros.spin_until(lambda: bool(probe.events), 30.0, "a collision event")
    # The push acts from the first step after the wrench arrived: find it in the ground truth of the states.
    push_start = next(
        s.stamp_ns
        for s in probe.states
        if s.stamp_ns * 1e-9 > 0.2 and np.abs(s.effort - probe.states[0].effort).max() > 0
    )
    ros.spin_until(lambda: probe.controller_states[-1] == "REACTION", 10.0, "REACTION")
    # The hand lets go as the arm reacts: a brief collision. (Held on for long, 40 N at the flange
    # would spin the light link-side wrist past its speed limit by itself, and lwr_sim would stop it.)
    probe.push("lwr_flange", (0.0, 0.0, 0.0))
    ros.spin_until(lambda: "POST_REACTION" in probe.controller_states, 60.0, "POST_REACTION")
    detection_ns, joints, _ = probe.events[0]
    delay = (detection_ns - push_start) * 1e-9
    print(f"40 N push detected {delay * 1e3:.1f} ms after it began, on {joints}")
    assert delay <= 0.020 + 1e-9
    info = probe.active[0]
    assert info["cause"] == "collision" and info["direction_source"] == "contact_force"
    direction = np.array(info["direction_base"])
    assert direction @ (force / np.linalg.norm(force)) > 0.9  # away from the push: along the force it exerts
    t, q = probe.trajectory()
    p_switch = model.frame_pose(q[np.searchsorted(t, info["time_s"])])[1]
    assert (model.frame_pose(q[-1])[1] - p_switch) @ direction > 0.05


def test_first_command_after_trigger_equals_the_library(ros: RosHarness, model: RobotModel) -> None:
    params = {
        "lwr_sim": {"min_subscribers": 3},
        "reaction_controller": {"strategy": "projected", "direction": [1.0, 0.0, 0.0]},
    }
    start_inprocess(ros, params, SUITE)
    probe = Probe(ros.node("probe"))
    ros.spin_until(lambda: probe.sim_time >= 0.05, 60.0, "50 ms of hold")
    probe.trigger()
    ros.spin_until(lambda: bool(probe.active), 30.0, "the reaction")
    info = probe.active[0]
    stamp = round(info["time_s"] * 1e9)
    ros.spin_until(lambda: stamp in probe.commands, 10.0, "the first reaction command")
    state = probe.state_at(stamp)
    direction = model.frame_pose(state.position)[0][:, 0]
    expected = reaction_torque(model, state.position, state.velocity, direction, 30.0, "projected")
    np.testing.assert_allclose(probe.commands[stamp], expected, rtol=0, atol=1e-9)
    assert info["cause"] == "trigger"


def test_runtime_strategy_change_applies_to_the_next_reaction(ros: RosHarness) -> None:
    params = {
        "reaction_controller": {
            "strategy": "projected",
            "direction": [0.0, 0.0, 1.0],
            "direction_frame": "lwr_link_0",
            "reaction_timeout_s": 0.05,
        }
    }
    nodes = start_inprocess(ros, params, SUITE)
    probe = Probe(ros.node("probe"))
    ros.spin_until(lambda: probe.sim_time >= 0.02, 60.0, "start")
    request = SetParameters.Request()
    request.parameters = [Parameter("strategy", value="bogus").to_parameter_msg()]
    refused = call_service(ros, "reaction_controller", "set_parameters", SetParameters, request)
    assert not refused.results[0].successful
    assert "strategy" in refused.results[0].reason and "bogus" in refused.results[0].reason
    request.parameters = [Parameter("k_reflex", value=[4.0] * 6).to_parameter_msg()]
    refused = call_service(ros, "reaction_controller", "set_parameters", SetParameters, request)
    assert not refused.results[0].successful and "7 values" in refused.results[0].reason
    request.parameters = [Parameter("strategy", value="unprojected").to_parameter_msg()]
    accepted = call_service(ros, "reaction_controller", "set_parameters", SetParameters, request)
    assert accepted.results[0].successful
    assert nodes["reaction_controller"].get_parameter("strategy").value == "unprojected"
    probe.trigger()
    ros.spin_until(lambda: bool(probe.active), 30.0, "the reaction")
    assert probe.active[0]["strategy"] == "unprojected"


@pytest.mark.parametrize(
    "executable", ["lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller", "bag_recorder"]
)
def test_shipped_yaml_passes_validation(ros_domain: int, executable: str, tmp_path: Path) -> None:
    """Each node starts with config/dcreact.yaml and stops cleanly on SIGINT."""
    from helpers.ros import NodeProcess

    process = NodeProcess(executable, ["--params-file", str(CONFIG)], log_dir=tmp_path, cwd=tmp_path)
    # Up once it has logged its start-up line (a loaded machine can take seconds over the imports, and a
    # SIGINT before the node's handler is installed is Python's KeyboardInterrupt); then 1 s of running.
    deadline = time.monotonic() + 60.0
    while f"] [{executable}]: " not in process.log() and process.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    alive = process.alive()
    code = process.stop(signal.SIGINT)
    assert alive, process.log()
    assert f"] [{executable}]: " in process.log(), "no start-up line"
    assert code == 0, process.log()


def test_wrong_length_thresholds_fail_at_start(ros_domain: int, tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("collision_monitor:\n  ros__parameters:\n    thresholds: [9.0, 9.0, 4.0]\n")
    out = subprocess.run(
        [str(BIN / "collision_monitor"), "--ros-args", "--params-file", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2
    assert "thresholds" in out.stderr and "7 values" in out.stderr


@pytest.mark.parametrize(
    ("executable", "args", "name"),
    [
        ("momentum_observer", ros_args_for({"gains": [2000.0] * 7}), "gains"),
        ("reaction_controller", ros_args_for({"strategy": "fly"}), "strategy"),
        ("reaction_controller", ros_args_for({"direction_frame": "tool0"}), "direction_frame"),
        ("reaction_controller", ros_args_for({"a_des0": -1.0}), "a_des0"),
    ],
)
def test_bad_start_parameters_name_the_parameter(ros_domain: int, executable: str, args: list[str], name: str) -> None:
    out = subprocess.run([str(BIN / executable), "--ros-args", *args], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert name in out.stderr


@pytest.mark.parametrize(
    ("executable", "values", "name", "listed"),
    [
        ("momentum_observer", {"ee_frame": "tool0"}, "ee_frame", "frames are ["),
        ("collision_monitor", {"ee_frame": "tool0"}, "ee_frame", "frames are ["),
        ("reaction_controller", {"ee_frame": "tool0"}, "ee_frame", "frames are ["),
        ("lwr_sim", {"ee_frame": "tool0"}, "ee_frame", "frames are ["),
        ("lwr_sim", {"base_frame": "lwr_link_3"}, "base_frame", "the frames at the root are ["),
        ("momentum_observer", {"base_frame": "world"}, "base_frame", "frames are ["),
    ],
)
def test_a_bad_frame_stops_the_node_naming_the_parameter_and_listing_the_frames(
    ros_domain: int, executable: str, values: dict, name: str, listed: str
) -> None:
    out = subprocess.run(
        [str(BIN / executable), "--ros-args", *ros_args_for(values)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2, out.stdout + out.stderr
    assert f"parameter '{name}'" in out.stderr and listed in out.stderr and "'lwr_link_0'" in out.stderr, out.stderr


def _bad_states(names: list[str]) -> list[tuple[str, JointState]]:
    good_q = Q0_SIM.tolist()
    cases = []
    nan = JointState(name=names, position=[np.nan, *good_q[1:]], velocity=[0.0] * 7, effort=[0.0] * 7)
    cases.append(("position_not_finite", nan))
    inf = JointState(name=names, position=good_q, velocity=[0.0] * 6 + [np.inf], effort=[0.0] * 7)
    cases.append(("velocity_not_finite", inf))
    short = JointState(name=names, position=good_q[:6], velocity=[0.0] * 7, effort=[0.0] * 7)
    cases.append(("position_length", short))
    unknown = JointState(name=[*names[:6], "elbow"], position=good_q, velocity=[0.0] * 7, effort=[0.0] * 7)
    cases.append(("unknown_or_duplicate_names", unknown))
    missing = JointState(name=names[:6], position=good_q[:6], velocity=[0.0] * 6, effort=[0.0] * 6)
    cases.append(("missing_joints", missing))
    return cases


#: Wall time allowed between a stale-state timeout running out and the controller's FAULT [s]. The
#: controller checks every SUPERVISION_PERIOD_S (20 ms) and skips a check after a stall of its own
#: (100 ms); 1 s covers several such stalls on a machine at half speed and the test's own spin. It still
#: catches a timeout that is not applied: the next larger one in play is the start-up grace (3 s by
#: default, 0.8 s + 1 s = 1.8 s in the start-up test), and a controller that never faults fails the wait.
FAULT_SLACK_S = 1.0


def _faulted(node: ReactionControllerNode) -> bool:
    """The controller is in FAULT (read in the spinning thread: no delivery latency in the measurement)."""
    return node.controller.state is ControllerState.FAULT


def test_bad_states_are_rejected_and_stale_states_fault(ros: RosHarness, model: RobotModel) -> None:
    """Five kinds of bad state are counted and get no command or residual; stopped states make FAULT.

    The FAULT comes no earlier than ``state_timeout_s`` after the last state the controller accepted (its
    own clock, ``states.last_accept_s``: exact) and within FAULT_SLACK_S after it (see there why that bound
    still fails for a wrong timeout).
    """
    params = {"reaction_controller": {"state_timeout_s": 0.2}}
    nodes = start_inprocess(ros, params, ["reaction_controller", "momentum_observer"])
    probe = Probe(ros.node("probe"))
    names = list(model.joint_names)
    ros.spin_for(1.0)
    for k, (_reason, msg) in enumerate(_bad_states(names)):
        ns_to_stamp((k + 1) * 1_000_000, msg.header.stamp)
        probe.states_pub.publish(msg)
    takers = [nodes[name] for name in ("reaction_controller", "momentum_observer")]
    # (``rejects`` is a property: the controller merges its counters into a new one on every read.)
    ros.spin_until(lambda: all(n.rejects.total >= 5 for n in takers), 10.0, "both nodes to take the 5 bad states")
    ros.spin_for(0.2)  # time for a command or a residual, if a bad state had made one
    assert probe.commands == {}  # no bad state produced a command
    for node in takers:
        assert node.rejects.total == 5, dict(node.rejects)
    assert set(nodes["reaction_controller"].rejects) == {r for r, _ in _bad_states(names)}
    assert probe.residuals == {}
    # A valid state gets a command; when the states, once advancing, stop, the controller faults within
    # its timeout.
    good = JointState(name=names, position=Q0_SIM.tolist(), velocity=[0.0] * 7, effort=model.gravity(Q0_SIM).tolist())
    for stamp_ns in (10_000_000, 11_000_000):
        ns_to_stamp(stamp_ns, good.header.stamp)
        probe.states_pub.publish(good)
        ros.spin_until(lambda stamp_ns=stamp_ns: stamp_ns in probe.commands, 10.0, "a command for the valid state")
    controller = nodes["reaction_controller"]
    took = controller.states.last_accept_s  # when the controller took the last state (its own clock)
    ros.spin_until(lambda: _faulted(controller), 10.0, "FAULT")
    waited = time.monotonic() - took
    print(f"FAULT {waited:.3f} s after the last state (timeout 0.2 s)")
    # Not before the timeout; after it, within FAULT_SLACK_S.
    assert 0.2 <= waited < 0.2 + FAULT_SLACK_S
    assert "no valid joint state" in controller.controller.fault_reason
    ros.spin_until(lambda: probe.controller_states[-1] == "FAULT", 10.0, "FAULT on /controller/state")
    # In FAULT a valid state gets no command, until ~/reset.
    ns_to_stamp(12_000_000, good.header.stamp)
    probe.states_pub.publish(good)
    ros.spin_for(0.1)
    assert 12_000_000 not in probe.commands


def test_a_source_that_has_not_started_gets_the_startup_grace(ros: RosHarness, model: RobotModel) -> None:
    """One state, then silence: FAULT after ``startup_state_timeout_s`` (0.8 s), not ``state_timeout_s`` (0.2 s).

    Timed from the controller's own clock as above: no earlier than 0.8 s (exact), within FAULT_SLACK_S after.
    """
    # One state, then silence: the source is waiting to start (lwr_sim re-publishes its first state while
    # it waits for its readers, and under load those copies can come further apart than state_timeout_s).
    params = {"reaction_controller": {"state_timeout_s": 0.2, "startup_state_timeout_s": 0.8}}
    nodes = start_inprocess(ros, params, ["reaction_controller", "momentum_observer"])
    probe = Probe(ros.node("probe"))
    good = JointState(
        name=list(model.joint_names),
        position=Q0_SIM.tolist(),
        velocity=[0.0] * 7,
        effort=model.gravity(Q0_SIM).tolist(),
    )
    ns_to_stamp(0, good.header.stamp)
    probe.states_pub.publish(good)
    ros.spin_until(lambda: 0 in probe.commands, 10.0, "a command for the first state")
    controller = nodes["reaction_controller"]
    took = controller.states.last_accept_s  # the controller's clock starts here
    assert not controller.states.started
    ros.spin_until(lambda: _faulted(controller), 10.0, "FAULT")
    waited = time.monotonic() - took
    print(f"FAULT {waited:.3f} s after the only state (start-up timeout 0.8 s)")
    # Not before the startup timeout (0.8 s, well past state_timeout_s); after it, within FAULT_SLACK_S.
    assert 0.8 <= waited < 0.8 + FAULT_SLACK_S
    assert "had not started" in controller.controller.fault_reason


@pytest.mark.parametrize("module", ["reaction_controller", "momentum_observer", "collision_monitor", "lwr_sim"])
def test_a_node_that_fails_to_start_leaves_nothing_in_the_graph(ros: RosHarness, module: str) -> None:
    import importlib

    from rclpy.parameter import Parameter

    from dcreact_ros.ros.params import ParameterError

    node_class = {
        "reaction_controller": "dcreact_ros.nodes.reaction_controller:ReactionControllerNode",
        "momentum_observer": "dcreact_ros.nodes.momentum_observer:MomentumObserverNode",
        "collision_monitor": "dcreact_ros.nodes.collision_monitor:CollisionMonitorNode",
        "lwr_sim": "sim_bridge.node:LwrSimNode",
    }[module]
    path, name = node_class.split(":")
    cls = getattr(importlib.import_module(path), name)
    bad = Parameter("diagnostics_rate_hz", value=-1.0)  # below every node's range
    with pytest.raises(ParameterError, match="diagnostics_rate_hz") as failure:
        cls(context=ros.context, parameter_overrides=[bad])
    # The traceback keeps the half-built node alive (as a caller that logs or re-raises it would).
    assert failure.traceback
    probe = ros.node("probe")
    ros.spin_for(0.5)
    assert module not in probe.get_node_names()
    del failure
