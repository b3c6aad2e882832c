"""``reaction_stack``: the observer, the monitor and the controller in one process, with the state, the residual
and the monitor's verdict handed over inside it (the paper scenario through it: ``test_suite.py``)."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from helpers.ros import BIN, RosHarness, add_node, call_service
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.parameter import Parameter

from dcreact_ros.core.model import RobotModel
from dcreact_ros.nodes.reaction_controller import NODE_NAME
from dcreact_ros.nodes.reaction_stack import make_nodes
from dcreact_ros.ros.params import ParameterError
from sim_bridge.node import LwrSimNode


def _stack(ros: RosHarness, **params: object) -> tuple:
    """The three nodes in the test's executor; ``params`` go to each node that has them."""
    overrides = [Parameter(name, value=value) for name, value in params.items()]
    nodes = make_nodes(context=ros.context, parameter_overrides=overrides)
    for node in nodes:
        ros.add(node)
    return nodes


def _transition(ros: RosHarness, transition_id: int) -> None:
    request = ChangeState.Request()
    request.transition.id = transition_id
    assert call_service(ros, NODE_NAME, "change_state", ChangeState, request).success, transition_id


def test_the_observer_and_the_monitor_go_on_while_the_controller_is_unconfigured(
    ros: RosHarness, model: RobotModel
) -> None:
    """The process's one state subscription belongs to the observer: a controller taken down to unconfigured
    (cleanup) leaves the observer's residuals and the monitor running, as separate processes would; configured and
    activated again, the controller takes the states and commands once more, holding the arm where it is (the
    flange within 2 mm over 0.3 s, no speed stop)."""
    sim = add_node(ros, LwrSimNode, mode="realtime")
    # 1 s: a loaded machine can hold a real-time state back for a few 0.1 s; this test is not about the timeout.
    controller, monitor, observer = _stack(ros, state_timeout_s=1.0)

    def run_for(seconds: float, what: str) -> None:
        end = sim.world.t + seconds
        ros.spin_until(lambda: sim.world.t >= end or sim.stepper.safety_stops > 0, 60.0, what)

    run_for(0.3, "0.3 s of hold")
    assert controller.cycles > 100 and monitor.events == 0
    _transition(ros, Transition.TRANSITION_DEACTIVATE)
    _transition(ros, Transition.TRANSITION_CLEANUP)
    assert controller.controller is None
    commands, residuals, judged_ns = controller.commands, observer.published, monitor.gate.last_stamp_ns
    run_for(0.3, "0.3 s with the controller unconfigured")
    assert controller.commands == commands
    assert observer.published > residuals + 100  # at 1 kHz, a loaded machine may drop some states
    assert monitor.gate.last_stamp_ns >= judged_ns + 100_000_000  # the monitor judged residuals 0.1 s on at least
    _transition(ros, Transition.TRANSITION_CONFIGURE)
    _transition(ros, Transition.TRANSITION_ACTIVATE)
    cycles = controller.cycles
    at_activation = model.frame_pose(sim.world.state.q_true, "lwr_flange")[1]
    activated_ns = sim.world.t_ns
    run_for(0.3, "0.3 s after activate")
    assert controller.cycles > cycles + 100
    assert sim.stepper.safety_stops == 0
    # The commands reach the arm again (each accepted one releases the watchdog's hold of the unconfigured time):
    # lwr_sim accepted commands for states after the activation, not only before the cleanup.
    assert sim.stepper.last_valid_ns is not None and sim.stepper.last_valid_ns > activated_ns
    moved = float(np.linalg.norm(model.frame_pose(sim.world.state.q_true, "lwr_flange")[1] - at_activation))
    assert moved < 2e-3, moved


def test_an_invalid_parameter_of_one_node_builds_none_of_them(ros: RosHarness) -> None:
    with pytest.raises(ParameterError, match="strategy"):
        _stack(ros, strategy="sideways")
    names = ros.node("graph").get_node_names
    ros.spin_for(0.5)
    assert not {"momentum_observer", "collision_monitor", "reaction_controller"} & set(names())


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("reaction_controller:strategy:=sideways", "strategy"),
        # One thread runs the three nodes: the controller's priority would reach the observer and the monitor.
        ("reaction_controller:realtime_priority:=40", "realtime_priority"),
    ],
)
def test_the_executable_names_the_invalid_parameter_and_exits_with_2(override: str, named: str) -> None:
    result = subprocess.run(
        [str(BIN / "reaction_stack"), "--ros-args", "-p", override], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 2, result.stdout[-2000:] + result.stderr[-2000:]
    assert "[reaction_stack] invalid parameter" in result.stderr and named in result.stderr
