"""The controller as a lifecycle node, over real DDS: its standard services, and deactivate / activate on lwr_sim.

lwr_sim runs in real time in the test process, as a robot does; the controller is driven through its
``~/change_state``, ``~/get_state`` and ``~/get_available_transitions`` services (lifecycle_msgs), as a lifecycle
manager would. Each test runs on a ROS domain of its own, its nodes spun by the production executor.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
from helpers.ros import RECORD_QOS, RosHarness, add_node, call_service, unsupervised_controller
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from dcreact_ros.commands import decode_float64_array
from dcreact_ros.core.controller import ControllerState
from dcreact_ros.core.model import RobotModel
from dcreact_ros.joint_state import decode_joint_state
from dcreact_ros.nodes.reaction_controller import NODE_NAME, ReactionControllerNode
from dcreact_ros.ros.io import LATCHED_LOG_QOS
from dcreact_ros.ros.params import ParameterError
from sim_bridge.node import LwrSimNode

TOPIC = "/effort_controller/commands"


def _controller(ros: RosHarness, **params: Any) -> ReactionControllerNode:
    # 1 s: a loaded machine can hold a real-time state back for a few 0.1 s; these tests are not about the timeout.
    return unsupervised_controller(ros, **{"state_timeout_s": 1.0, **params})


def _sim(ros: RosHarness, **params: Any) -> LwrSimNode:
    return add_node(ros, LwrSimNode, **params)


def _transition(ros: RosHarness, transition_id: int) -> bool:
    request = ChangeState.Request()
    request.transition.id = transition_id
    return call_service(ros, NODE_NAME, "change_state", ChangeState, request).success


def _lifecycle_state(ros: RosHarness) -> str:
    return call_service(ros, NODE_NAME, "get_state", GetState).current_state.label


class Commands:
    """The torques on the command topic (either format), as they arrive."""

    def __init__(self, ros: RosHarness, topic: str, float64: bool) -> None:
        self.torques: list[np.ndarray] = []
        self._float64 = float64
        msg_type = Float64MultiArray if float64 else JointState
        ros.node("command_log").create_subscription(msg_type, topic, self._on, RECORD_QOS, raw=True)

    def _on(self, data: bytes) -> None:
        self.torques.append(decode_float64_array(data) if self._float64 else decode_joint_state(data).effort)


def _spin_sim(ros: RosHarness, sim: LwrSimNode, seconds: float, what: str) -> None:
    end = sim.world.t + seconds
    # 60 s of wall time for < 1 s of simulated real time: a machine at half speed needs 2 s.
    ros.spin_until(lambda: sim.world.t >= end or sim.stepper.safety_stops > 0, 60.0, what)


def test_autostart_false_waits_unconfigured_and_the_standard_services_drive_it(ros: RosHarness) -> None:
    """Pass: with ``autostart: false`` the node is ``unconfigured`` (no command topic yet) and offers exactly the
    configure and shutdown transitions; configure makes it ``inactive`` with its topics, activate ``active`` and
    HOLD; an impossible transition (activate twice) is refused and counted, and the node goes on (rclpy's own
    handler would raise out of the executor); deactivate and cleanup bring it back to
    ``unconfigured``, its command topic gone."""
    controller = _controller(ros, autostart=False)
    assert _lifecycle_state(ros) == "unconfigured" and controller.controller is None
    assert ros.helpers[0].count_subscribers("/joint_states") == 0
    available = call_service(ros, NODE_NAME, "get_available_transitions", GetAvailableTransitions)
    labels = sorted(t.transition.label for t in available.available_transitions)
    assert labels == ["configure", "shutdown"], labels
    assert _transition(ros, Transition.TRANSITION_CONFIGURE)
    assert _lifecycle_state(ros) == "inactive" and not controller.active
    ros.spin_until(lambda: ros.helpers[0].count_subscribers("/joint_states") == 1, 10.0, "the state subscription")
    assert _transition(ros, Transition.TRANSITION_ACTIVATE)
    assert _lifecycle_state(ros) == "active" and controller.active
    assert controller.controller.state is ControllerState.HOLD
    assert not _transition(ros, Transition.TRANSITION_ACTIVATE)  # refused and counted; the node goes on
    assert controller.refused_transitions == 1 and _lifecycle_state(ros) == "active"
    assert _transition(ros, Transition.TRANSITION_DEACTIVATE)
    assert _transition(ros, Transition.TRANSITION_CLEANUP)
    assert _lifecycle_state(ros) == "unconfigured" and controller.controller is None
    ros.spin_until(lambda: ros.helpers[0].count_subscribers("/joint_states") == 0, 10.0, "the topics removed")


def test_a_configure_that_fails_names_the_reason_and_stays_unconfigured(ros: RosHarness, tmp_path: Any) -> None:
    """Pass: a URDF that cannot be loaded fails configure (success false, state ``unconfigured``, the reason in
    ``/diagnostics``' message at ERROR); with autostart the same raises ParameterError naming ``urdf_path``."""
    missing = str(tmp_path / "missing.urdf")
    controller = _controller(ros, autostart=False, urdf_path=missing)
    assert not _transition(ros, Transition.TRANSITION_CONFIGURE)
    assert _lifecycle_state(ros) == "unconfigured"
    level, message, _ = controller._status()
    assert level == b"\x02" and "urdf_path" in message, message
    with pytest.raises(ParameterError, match="urdf_path"):
        ReactionControllerNode(
            context=ros.context, parameter_overrides=[Parameter("urdf_path", value=missing)]
        ).destroy_node()


@pytest.mark.parametrize("command_format", ["joint_state", "float64_multiarray"])
def test_deactivate_in_hold_stops_commands_and_activate_resumes_without_a_jump(
    ros: RosHarness, model: RobotModel, command_format: str
) -> None:
    """lwr_sim (real time) and the controller hold the arm at q0 for 0.3 s; then the controller is deactivated for
    0.5 s of simulated time and activated again for 0.5 s.

    * ``joint_state``: lwr_sim expects stamped commands; deactivated, the controller publishes nothing, so lwr_sim's
      watchdog trips and holds the arm.
    * ``float64_multiarray`` with neither side compensating gravity (lwr_sim ``gravity_compensation: false``, the
      controller ``hardware_gravity_compensation: false``): lwr_sim keeps the last command for ever, as
      ros2_control does. Deactivated, the controller's last word is one safe command, g(q) of the last state, so
      the arm stays where it is instead of falling (the last hold torque would do about the same here; what
      shows the safe command is its value, g(q), checked exactly).

    Pass: nothing is published while inactive, after that one safe command (float64 only); the flange stays within
    1 mm of where it was at the deactivation throughout, and within 1 mm of where it was at the activation for the
    0.5 s after it (no jump); commands resume after activate (more than 300 of them in 0.5 s at 1 kHz), the first
    one equal to the last torque before the pause (nothing elapsed), none more than 0.5 Nm from the one before;
    no safety stop, and the controller in HOLD.
    """
    float64 = command_format == "float64_multiarray"
    if float64:
        sim = _sim(ros, mode="realtime", gravity_compensation=False, command_format=command_format, command_topic=TOPIC)
        controller = _controller(
            ros, command_format=command_format, command_topic=TOPIC, hardware_gravity_compensation=False
        )
    else:
        sim = _sim(ros, mode="realtime")
        controller = _controller(ros)
    commands = Commands(ros, TOPIC if float64 else "/torque_command", float64)

    def flange() -> np.ndarray:
        return model.frame_pose(sim.world.state.q_true, "lwr_flange")[1]

    _spin_sim(ros, sim, 0.3, "0.3 s of hold")
    assert controller.cycles > 0 and sim.stepper.watchdog_trips == 0
    ros.spin_for(0.05)  # the commands in flight reach the log
    assert _transition(ros, Transition.TRANSITION_DEACTIVATE)
    at_deactivation, sent_at_deactivation = flange(), controller.commands  # the safe command included
    worst = [0.0]

    def spin_watching(seconds: float, anchor: np.ndarray, what: str) -> None:
        end = sim.world.t + seconds

        def done() -> bool:
            worst[0] = max(worst[0], float(np.linalg.norm(flange() - anchor)))
            return sim.world.t >= end or sim.stepper.safety_stops > 0

        ros.spin_until(done, 60.0, what)

    spin_watching(0.5, at_deactivation, "0.5 s inactive")
    assert worst[0] < 1e-3, worst[0]
    assert controller.commands == sent_at_deactivation  # nothing while inactive
    if float64:
        assert controller.controller.safe_commands == 1
        # The last command on the topic is the safe one, g(q) of the last state.
        np.testing.assert_array_equal(commands.torques[-1], controller.controller.last_torque)
        np.testing.assert_allclose(controller.controller.last_torque, model.gravity(controller.controller.terms.q))
        assert sim.stepper.watchdog_trips == 0  # it keeps the last command, as ros2_control does
    else:
        assert controller.controller.safe_commands == 0 and sim.stepper.watchdog_trips >= 1
    paused_torque = commands.torques[-1] if float64 else np.zeros(7)
    received_inactive = len(commands.torques)

    assert _transition(ros, Transition.TRANSITION_ACTIVATE)
    at_activation = flange()
    worst[0] = 0.0
    spin_watching(0.5, at_activation, "0.5 s active again")
    assert worst[0] < 1e-3, worst[0]
    assert sim.stepper.safety_stops == 0 and controller.controller.state is ControllerState.HOLD
    resumed = commands.torques[received_inactive:]
    assert len(resumed) > 300, len(resumed)
    np.testing.assert_array_equal(resumed[0], paused_torque)
    # At rest the hold's torque changes by far less than 0.5 Nm from one command to the next; a hold that
    # restarted from the wrong torque (zero instead of g(q), say) would step by 10 Nm or more.
    assert max(float(np.abs(b - a).max()) for a, b in itertools.pairwise(resumed)) < 0.5


def test_stopping_the_executable_leaves_the_safe_command_on_a_ros2_control_robot(
    ros: RosHarness, model: RobotModel
) -> None:
    """The executable's SIGINT/SIGTERM ends in ``close()`` (``run_node``), which shuts the lifecycle node down.

    lwr_sim keeps the last float64_multiarray command for ever, as ros2_control does, and compensates no gravity.
    Pass: after ``close()`` the node is ``finalized``, one safe command was sent and the last command on the topic
    is exactly it, g(q) of the core's last state; with the controller gone (out of the executor) the arm stays
    within 1 mm for 0.5 s of simulated time, with no safety stop. (A controller that fell silent with its last hold
    torque would also hold here; the exact value of the last command, and the count, tell them apart.)
    """
    sim = _sim(
        ros, mode="realtime", gravity_compensation=False, command_format="float64_multiarray", command_topic=TOPIC
    )
    controller = _controller(
        ros, command_format="float64_multiarray", command_topic=TOPIC, hardware_gravity_compensation=False
    )
    commands = Commands(ros, TOPIC, float64=True)
    _spin_sim(ros, sim, 0.3, "0.3 s of hold")
    core = controller.controller
    controller.close()
    ros.executor.remove_node(controller)
    assert controller._state_machine.current_state[1] == "finalized"
    q_last = sim.world.state.q_true.copy()
    start = model.frame_pose(q_last, "lwr_flange")[1]
    _spin_sim(ros, sim, 0.5, "0.5 s after the stop")
    moved = float(np.linalg.norm(model.frame_pose(sim.world.state.q_true, "lwr_flange")[1] - start))
    assert moved < 1e-3 and sim.stepper.safety_stops == 0, moved
    assert controller.controller is None and core.safe_commands == 1
    # The last command is the safe one, exactly: g(q) of the core's last state.
    np.testing.assert_array_equal(commands.torques[-1], core.last_torque)
    np.testing.assert_array_equal(core.last_torque, model.gravity(core.terms.q))
    np.testing.assert_allclose(core.last_torque, model.gravity(q_last), atol=0.05)  # that state was ~1 ms before


def test_cleanup_while_the_states_flow_then_configure_and_activate_again(ros: RosHarness, model: RobotModel) -> None:
    """lwr_sim (real time) and the controller hold the arm; deactivate, then cleanup while lwr_sim goes on
    publishing states at 1 kHz (its watchdog holds the arm), 0.2 s of that, then configure and activate again.

    Pass: no callback fails during or after the cleanup (an exception would end the spin and the test); after it
    the node has no subscription to /joint_states; /controller/state says INACTIVE from the deactivation on; after
    the new configure and activate, lwr_sim follows the same command publisher (kept across the cleanup: no command
    refused), commands resume (over 300 in 0.5 s), the controller is in HOLD, and the flange stays within 1 mm of
    where it was at the activation."""
    sim = _sim(ros, mode="realtime")
    controller = _controller(ros)
    states: list[str] = []
    ros.node("state_log").create_subscription(
        String, "/controller/state", lambda m: states.append(m.data), LATCHED_LOG_QOS
    )
    _spin_sim(ros, sim, 0.2, "0.2 s of hold")
    followed = sim.commander.follower.followed
    assert followed is not None
    assert _transition(ros, Transition.TRANSITION_DEACTIVATE)
    assert _transition(ros, Transition.TRANSITION_CLEANUP)
    _spin_sim(ros, sim, 0.2, "0.2 s cleaned up")
    assert controller.controller is None and ros.helpers[0].count_subscribers("/joint_states") == 0
    assert states[-1] == "INACTIVE", states
    assert _transition(ros, Transition.TRANSITION_CONFIGURE) and _transition(ros, Transition.TRANSITION_ACTIVATE)
    start, cycles, end = model.frame_pose(sim.world.state.q_true, "lwr_flange")[1], controller.cycles, sim.world.t + 0.5
    worst = [0.0]

    def done() -> bool:
        flange = model.frame_pose(sim.world.state.q_true, "lwr_flange")[1]
        worst[0] = max(worst[0], float(np.linalg.norm(flange - start)))
        return sim.world.t >= end or sim.stepper.safety_stops > 0

    ros.spin_until(done, 60.0, "0.5 s active again")
    assert worst[0] < 1e-3 and sim.stepper.safety_stops == 0, worst[0]
    assert sim.commander.follower.followed == followed and sim.commander.follower.refused_total == 0
    assert controller.cycles - cycles > 300 and controller.controller.state is ControllerState.HOLD
    ros.spin_until(lambda: states[-1] == "HOLD", 10.0, "HOLD announced again")
