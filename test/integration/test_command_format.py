"""ros2_control's command format over real DDS: lwr_sim and the controller on ``/effort_controller/commands``.

With ``command_format: float64_multiarray`` the controller publishes std_msgs/Float64MultiArray (the torques
in ``command_joints`` order, no stamp), as an effort ``forward_command_controller`` takes them, and lwr_sim
(real time) applies the newest at each tick and, like ros2_control, the last one for ever when they stop.
Both sides get the joints in reversed order. The nodes run in the test process, spun by the production
executor, each test on a ROS domain of its own.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from helpers.model import JOINTS
from helpers.ros import RECORD_QOS, RosHarness, add_node, unsupervised_controller
from numpy.testing import assert_array_equal
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from dcreact_ros.commands import decode_float64_array
from dcreact_ros.core.controller import ControllerState, SwitchingController
from dcreact_ros.core.model import RobotModel
from dcreact_ros.joint_state import JointStateCodec, decode_joint_state
from dcreact_ros.nodes.reaction_controller import ReactionControllerNode
from dcreact_ros.nodes.reaction_controller_params import controller_config
from dcreact_ros.ros.io import CONTROL_QOS
from sim_bridge.defaults import DEFAULT_Q0
from sim_bridge.node import LwrSimNode

TOPIC = "/effort_controller/commands"
REVERSED = list(JOINTS[::-1])
Q0 = np.array(DEFAULT_Q0)
#: A constant 20 N push on the flange's link from t = 0: the hold must push back, so its torques are not zero
#: and a joint order that is not honoured puts them on the wrong joints.
PUSH = "[{start_s: 0.0, end_s: 1000.0, link: lwr_link_7, force: [20.0, 0.0, 0.0]}]"
FLOAT64 = {"command_format": "float64_multiarray", "command_topic": TOPIC}


def _controller(ros: RosHarness, **params: Any) -> ReactionControllerNode:
    return unsupervised_controller(ros, **params)


def _sim(ros: RosHarness, **params: Any) -> LwrSimNode:
    return add_node(ros, LwrSimNode, **params)


class CommandLog:
    """Every message on the command topic (serialized), with the controller's state when it arrived."""

    def __init__(self, ros: RosHarness, msg_type: Any, controller: ReactionControllerNode) -> None:
        self.controller = controller
        self.received: list[tuple[ControllerState, bytes]] = []
        self.node = ros.node("command_log")
        self.subscription = self.node.create_subscription(msg_type, TOPIC, self._on, RECORD_QOS, raw=True)

    def _on(self, data: bytes) -> None:
        self.received.append((self.controller.controller.state, bytes(data)))

    def in_fault(self) -> list[bytes]:
        return [data for state, data in self.received if state is ControllerState.FAULT]


def _hold_against_the_push(
    ros: RosHarness, model: RobotModel, sim: LwrSimNode, sim_seconds: float
) -> tuple[float, np.ndarray]:
    """Spin until ``sim_seconds`` of simulated time (or a safety stop); the flange's largest displacement [m]
    and the last joint velocity."""
    start = model.frame_pose(Q0, "lwr_flange")[1]
    worst = [0.0]

    def done() -> bool:
        state = sim.world.state
        worst[0] = max(worst[0], float(np.linalg.norm(model.frame_pose(state.q_true, "lwr_flange")[1] - start)))
        return sim.world.t >= sim_seconds or sim.stepper.safety_stops > 0

    # 60 s of wall time for 1 s of simulated time: real time at 1 kHz needs 1 s, a machine at half speed 2 s.
    ros.spin_until(done, 60.0, f"{sim_seconds} s of simulated time")
    return worst[0], sim.world.state.dq_true


def test_lwr_sim_and_the_controller_hold_the_arm_on_ros2_control_commands(ros: RosHarness, model: RobotModel) -> None:
    """Pass: with the joints reversed on both sides the PD+ hold holds the pushed arm (flange within 20 mm of
    its start and pushed by more than 1 mm, at rest after 1 s: 3.7 mm here), with no watchdog hold, no safety
    stop, no refused command and no latency recorded (the commands carry no stamp). Then lwr_sim stops (it is
    taken out of the executor, as if it died): the controller faults after state_timeout_s and its last
    message on the topic is all zeros, exactly one, while the hold's commands before it were not.

    Wall-clock bounds: only generous timeouts (60 s for 1 s of simulated real time, 10 s for a FAULT due after
    1 s); the criteria are in simulated time and physics, so a machine at half speed (lwr_sim then steps
    more slowly and the commands come a tick or two later) meets them.
    """
    sim = _sim(ros, mode="realtime", push_schedule=PUSH, command_joints=REVERSED, **FLOAT64)
    # 1 s: real time beside a CPU hog can hold a state back for a few 0.1 s; the FAULT is waited for 10 s below.
    controller = _controller(ros, command_joints=REVERSED, state_timeout_s=1.0, **FLOAT64)
    log = CommandLog(ros, Float64MultiArray, controller)
    displacement, dq = _hold_against_the_push(ros, model, sim, 1.0)
    assert sim.stepper.safety_stops == 0 and sim.stepper.watchdog_trips == 0 and not sim.world.braked
    assert 0.001 < displacement < 0.02, displacement  # pushed, and held
    assert np.abs(dq).max() < 0.01, dq
    assert sim.stepper.steps >= 1000 and sim.rejects.total == 0 and sim.stepper.latency.count == 0
    assert controller.controller.state is ControllerState.HOLD and controller.cycles > 0
    assert sim.diagnostics_values()["latency_samples"] == "0"
    # lwr_sim stops: the controller faults, publishes one zero command and falls silent.
    ros.executor.remove_node(sim)
    ros.spin_until(lambda: controller.controller.state is ControllerState.FAULT, 10.0, "FAULT")
    ros.spin_for(0.3)
    assert "no valid joint state" in controller.controller.fault_reason
    assert_array_equal(decode_float64_array(log.received[-1][1]), np.zeros(7))
    assert [decode_float64_array(data).tolist() for data in log.in_fault()] == [[0.0] * 7]
    before = decode_float64_array(log.received[-2][1])
    assert np.abs(before).max() > 0.1, before  # the hold was pushing back until the states stopped
    assert controller.controller.safe_commands == 1 and controller._status()[2]["safe_commands"] == 1


def test_a_joint_order_that_only_one_side_honours_does_not_hold(ros: RosHarness, model: RobotModel) -> None:
    """The control experiment of the test above: the controller reverses the joints, lwr_sim reads them in URDF
    order. The hold's torques then land on the wrong joints (M⁻¹ P M has the eigenvalues of the reversal P,
    three of them −1: negative stiffness) and the pushed arm runs away: past 50 mm or into lwr_sim's speed stop
    within 1 s of simulated time (here the light wrist, given the shoulder's torques, trips the speed stop after
    4 ms). (Same wall-clock reasoning as above.)"""
    sim = _sim(ros, mode="realtime", push_schedule=PUSH, **FLOAT64)
    _controller(ros, command_joints=REVERSED, **FLOAT64)
    displacement, _ = _hold_against_the_push(ros, model, sim, 1.0)
    assert sim.stepper.safety_stops > 0 or displacement > 0.05, displacement


@pytest.mark.parametrize("command_format", ["float64_multiarray", "joint_state"])
def test_a_fault_leaves_one_zero_command_or_nothing(ros: RosHarness, model: RobotModel, command_format: str) -> None:
    """The test publishes 50 states (the first at q0, the next 0.02 rad away on joint 1, so the hold commands
    torque), the last one twice (as a paused lwr_sim repeats it), then none: the controller faults after
    state_timeout_s (0.25 s).

    Pass: every message on the command topic is exactly what the core computes for those states, in reversed
    joint order, the repeat answered with the same command again; then, in float64_multiarray, one all-zero
    message and nothing after it (safe_commands 1), and in joint_state nothing at all (the hardware's watchdog
    holds; safe_commands 0).

    Wall clock: the states go out a few ms apart (far inside the 0.25 s timeout even at half speed; a stall of
    the whole process is recognised as one by the supervisor and not taken for lost states), and the FAULT is
    waited for up to 10 s.
    """
    float64 = command_format == "float64_multiarray"
    controller = _controller(
        ros, command_format=command_format, command_topic=TOPIC, command_joints=REVERSED, state_timeout_s=0.25
    )
    log = CommandLog(ros, Float64MultiArray if float64 else JointState, controller)
    source = ros.node("state_source")
    publisher = source.create_publisher(JointState, "joint_states", CONTROL_QOS)
    # Both writers must see their reader before the first message (a reliable, volatile writer drops it otherwise).
    writers = (publisher, controller._pub_command)
    ros.spin_until(lambda: all(w.get_subscription_count() > 0 for w in writers), 20.0, "matching")
    reference = SwitchingController(model, controller_config(controller.params.as_dict()))
    codec = JointStateCodec(JOINTS)
    expected = []
    for k in range(50):
        q = Q0 + (0.0 if k == 0 else np.array([0.02, 0, 0, 0, 0, 0, 0]))
        expected.append(reference.update(k * 1_000_000 * 1e-9, q, np.zeros(7))[::-1])  # the stamp, as the node reads it
        publisher.publish(codec.encode(k * 1_000_000, q, np.zeros(7), np.zeros(7)))
        ros.spin_for(0.002)
    publisher.publish(codec.encode(49 * 1_000_000, q, np.zeros(7), np.zeros(7)))  # a repeat: the same answer
    expected.append(expected[-1])
    stamps = [k * 1_000_000 for k in range(50)] + [49 * 1_000_000]
    assert np.abs(expected[-1]).max() > 1.0
    ros.spin_until(lambda: controller.controller.state is ControllerState.FAULT, 10.0, "FAULT")
    ros.spin_for(0.3)
    assert controller.cycles == 50 and "no valid joint state" in controller.controller.fault_reason
    if float64:
        received = [decode_float64_array(data) for _, data in log.received]
        expected.append(np.zeros(7))
    else:
        decoded = [decode_joint_state(data) for _, data in log.received]
        assert [d.stamp_ns for d in decoded] == stamps and all(d.names == tuple(REVERSED) for d in decoded)
        received = [d.effort for d in decoded]
    assert len(received) == len(expected)
    for got, want in zip(received, expected, strict=True):
        assert_array_equal(got, want)
    assert len(log.in_fault()) == (1 if float64 else 0)
    assert controller.controller.safe_commands == (1 if float64 else 0)
    assert controller.commands == len(expected)
