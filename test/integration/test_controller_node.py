"""The controller node's answers to repeated states: in FAULT none, after ~/reset a fresh one.

lwr_sim re-publishes its state while it waits to start and while paused, and the controller answers
each copy (lockstep must never wait for an answer it already got). Two cases the review of issue 13
found: a FAULT must publish nothing, not even a re-send of the last command; and after ~/reset a
repeated state must get an answer (there is no last command to re-send then), else a paused simulator
waits for ever. The node's handlers are called directly with serialized states; its command publisher
records instead of sending.
"""

from __future__ import annotations

import numpy as np
from helpers.model import JOINTS, Q0_SIM
from helpers.ros import RosHarness
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from dcreact_ros.core.controller import ControllerState
from dcreact_ros.joint_state import JointStateCodec, header_stamp_ns
from dcreact_ros.nodes.reaction_controller import ReactionControllerNode

CODEC = JointStateCodec(JOINTS)
MS = 1_000_000


class Sent(list):
    def publish(self, data: bytes) -> None:
        self.append((header_stamp_ns(data), bytes(data)))


def _node(ros: RosHarness) -> tuple[ReactionControllerNode, Sent]:
    overrides = [Parameter("require_observer", value=False), Parameter("require_monitor", value=False)]
    node = ros.add(ReactionControllerNode(context=ros.context, parameter_overrides=overrides))
    sent = Sent()
    node._pub_command = sent
    return node, sent


def _state(node: ReactionControllerNode, stamp_ns: int) -> None:
    node.on_state(CODEC.encode(stamp_ns, Q0_SIM, np.zeros(7), np.zeros(7)), {})  # no GID: not followed


def test_no_command_in_fault_not_even_a_resend(ros: RosHarness) -> None:
    node, sent = _node(ros)
    for k in range(3):
        _state(node, k * MS)
    assert [s for s, _ in sent] == [0, MS, 2 * MS]
    _state(node, 2 * MS)  # a repeat: the same answer again
    assert sent[-1] == sent[-2]
    node._fault("test")
    count = len(sent)
    _state(node, 2 * MS)
    _state(node, 3 * MS)
    assert node.controller.state is ControllerState.FAULT and len(sent) == count


def test_after_a_reset_a_repeated_state_gets_a_fresh_answer(ros: RosHarness) -> None:
    node, sent = _node(ros)
    for k in range(3):
        _state(node, k * MS)
    node._fault("test")
    node._on_reset(Trigger.Request(), Trigger.Response())
    assert node.controller.state is ControllerState.HOLD
    count = len(sent)
    _state(node, 2 * MS)  # the paused simulator's repeat after the reset
    assert len(sent) == count + 1 and sent[-1][0] == 2 * MS
    # From FAULT the commands restart at zero and the same stamp gives the rate limiter no time: no jump.
    np.testing.assert_array_equal(np.frombuffer(sent[-1][1][-56:], "<f8"), np.zeros(7))
    _state(node, 2 * MS)  # and the next repeat re-sends that answer
    assert sent[-1] == sent[-2]
