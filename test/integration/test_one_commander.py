"""One commander over real DDS: the publisher's GID taken with each message, lwr_sim following one command
publisher, and the controller one source of states.

lwr_sim (lockstep), the controller and an intruder run in the test process, spun by the production executor
(which takes the followed streams with their publisher's GID), each test on a ROS domain of its own.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from helpers.model import JOINTS
from helpers.ros import RosHarness, add_node, call_service, unsupervised_controller
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from dcreact_ros.core.controller import ControllerState
from dcreact_ros.core.model import RobotModel
from dcreact_ros.joint_state import decode_joint_state
from dcreact_ros.nodes.reaction_controller import ReactionControllerNode
from dcreact_ros.ros.io import CONTROL_QOS, ns_to_stamp
from dcreact_ros.ros.publisher_gid import PublisherGidTake, take_with_publisher_gid
from sim_bridge.defaults import DEFAULT_Q0
from sim_bridge.node import LwrSimNode

Q0 = np.array(DEFAULT_Q0)


def _graph_gids(node: Any, topic: str) -> dict[str, bytes]:
    """The GID of every publisher of ``topic``, by node name, from the ROS graph."""
    return {info.node_name: bytes(info.endpoint_gid) for info in node.get_publishers_info_by_topic(topic)}


def test_each_message_comes_with_its_publishers_gid(ros: RosHarness) -> None:
    """Two publishers on one topic, 20 messages each, interleaved. Pass: every message taken by the production
    executor carries the GID the graph lists for its publisher (two distinct GIDs, 16 bytes each), its bytes are
    a whole message as published, in order, and each publisher's sequence numbers run 1…20. A non-raw subscription is
    refused with a clear error."""
    received: list[tuple[bytes, dict[str, Any]]] = []
    reader = ros.node("reader")
    sub = reader.create_subscription(
        JointState, "/topic", lambda data, info: received.append((data, info)), 100, raw=True
    )
    take_with_publisher_gid(sub)
    first, second = ros.node("first"), ros.node("second")
    publishers = {"first": first.create_publisher(JointState, "/topic", 100)}
    publishers["second"] = second.create_publisher(JointState, "/topic", 100)
    ros.spin_until(lambda: all(p.get_subscription_count() == 1 for p in publishers.values()), 10.0, "matching")
    for k in range(20):
        for name, pub in publishers.items():
            pub.publish(JointState(name=[name], position=[float(k)]))
    ros.spin_until(lambda: len(received) == 40, 10.0, "40 messages")
    gids = _graph_gids(reader, "/topic")
    assert len(set(gids.values())) == 2 and all(len(g) == 16 for g in gids.values())
    sequences: dict[str, list[int]] = {"first": [], "second": []}
    for data, info in received:
        msg = deserialize_message(data, JointState)  # the bytes are a whole message, as published
        name = msg.name[0]
        assert info["publisher_gid"] == gids[name], name
        assert msg.position[0] == len(sequences[name])  # in the order published
        sequences[name].append(info["publication_sequence_number"])
    assert sequences == {"first": list(range(1, 21)), "second": list(range(1, 21))}
    with pytest.raises(ValueError, match="raw"):
        PublisherGidTake(reader.create_subscription(JointState, "/other", lambda msg: None, 10))


def _controller(ros: RosHarness, **params: Any) -> ReactionControllerNode:
    return unsupervised_controller(ros, **{"state_timeout_s": 5.0, **params})


def _sim(ros: RosHarness, **params: Any) -> LwrSimNode:
    return add_node(ros, LwrSimNode, **params)


class Intruder:
    """A second publisher of commands: answers every state with ``effort`` on every joint, echoing its stamp."""

    def __init__(self, ros: RosHarness, effort: float) -> None:
        self.node = ros.node("intruder")
        self.effort = [effort] * 7
        self.pub = self.node.create_publisher(JointState, "/torque_command", CONTROL_QOS)
        self.node.create_subscription(JointState, "/joint_states", self._on_state, CONTROL_QOS, raw=True)
        self.sent = 0

    def _on_state(self, data: bytes) -> None:
        state = decode_joint_state(data)
        msg = JointState(name=list(JOINTS), effort=self.effort)
        ns_to_stamp(state.stamp_ns, msg.header.stamp)
        self.pub.publish(msg)
        self.sent += 1


class Statuses:
    """Every /diagnostics status of one node."""

    def __init__(self, ros: RosHarness, name: str) -> None:
        self.name = name
        self.received: list[DiagnosticStatus] = []
        ros.node(f"{name}_statuses").create_subscription(DiagnosticArray, "/diagnostics", self._on, 100)

    def _on(self, msg: DiagnosticArray) -> None:
        self.received += [s for s in msg.status if s.name == self.name]

    def errors_naming(self, text: str) -> list[DiagnosticStatus]:
        return [s for s in self.received if s.level == DiagnosticStatus.ERROR and text in s.message]


def _flange(model: RobotModel, sim: LwrSimNode) -> np.ndarray:
    return model.frame_pose(sim.world.state.q_true, "lwr_flange")[1]


def _run_sim(ros: RosHarness, sim: LwrSimNode, until_s: float, watch: Any = None) -> None:
    def done() -> bool:
        if watch is not None:
            watch()
        return sim.world.t >= until_s or sim.stepper.safety_stops > 0

    # Lockstep: simulated time advances only with the commands; 120 s of wall time for 0.5 s is slack for a
    # loaded machine (the criteria are in simulated time).
    ros.spin_until(done, 120.0, f"{until_s} s of simulated time")


def test_lwr_sim_follows_one_commander_and_reports_the_others(ros: RosHarness, model: RobotModel) -> None:
    """The controller holds the arm at q0 in lockstep; after 0.1 s an intruder answers every state with 60 Nm on
    every joint, stamped like the state (valid-looking: lockstep would take it).

    Pass: over the next 0.5 s of simulated time the flange moves less than 1 mm and nothing stops the arm; lwr_sim
    follows the controller's GID (the graph's), refuses and counts the intruder's commands (``other_commander``,
    more than 100 of them, each one counted once), and reports them at ERROR on /diagnostics with the intruder's
    GID. Then the controller goes away: lwr_sim's watchdog holds the arm (its lockstep deadline lapses: a
    commander lost) and the intruder is still refused; after lwr_sim's ``~/reset`` the intruder's valid commands
    are followed.

    Without the follower (tried), 60 Nm on every joint, within every joint's torque limit, drives the light wrist
    into lwr_sim's joint-speed stop within a few ms.
    """
    sim = _sim(ros, diagnostics_rate_hz=10.0)
    controller = _controller(ros)
    statuses = Statuses(ros, "lwr_sim")
    _run_sim(ros, sim, 0.1)
    assert sim.commander.follower.followed == _graph_gids(ros.node("graph"), "/torque_command")["reaction_controller"]
    intruder = Intruder(ros, 60.0)
    start, worst = _flange(model, sim), [0.0]

    def watch() -> None:
        worst[0] = max(worst[0], float(np.linalg.norm(_flange(model, sim) - start)))

    _run_sim(ros, sim, 0.6, watch)
    intruder_gid = _graph_gids(intruder.node, "/torque_command")["intruder"]
    assert worst[0] < 1e-3 and sim.stepper.safety_stops == 0 and sim.stepper.watchdog_trips == 0, worst[0]
    refused = sim.commander.follower.refused[intruder_gid]
    assert refused > 100 and sim.rejects["other_commander"] == sim.commander.follower.refused_total == refused
    ros.spin_until(lambda: statuses.errors_naming(intruder_gid.hex()), 10.0, "an ERROR status naming the intruder")
    assert sim.diagnostics_values()["commander"] == sim.commander.follower.followed.hex()

    ros.executor.remove_node(controller)  # the followed commander is gone
    # Only now a short lockstep deadline (its default is 2 s): earlier, a stall of a loaded machine would have
    # counted as a lost commander.
    sim.set_parameters([Parameter("command_timeout_s", value=0.05)])
    ros.spin_until(lambda: sim.world.braked, 60.0, "the watchdog's hold")
    before = sim.commander.follower.refused_total
    ros.spin_until(lambda: sim.commander.follower.refused_total > before + 5, 30.0, "more refused commands")
    assert sim.world.braked and sim.commander.follower.followed != intruder_gid
    call_service(ros, "lwr_sim", "reset")
    ros.spin_until(lambda: sim.commander.follower.followed == intruder_gid, 30.0, "the intruder followed after ~/reset")


def test_the_controller_follows_one_source_of_states(ros: RosHarness, model: RobotModel) -> None:
    """lwr_sim (lockstep) and the controller hold the arm at q0; after 0.1 s a second publisher sends plausible
    states 0.1 rad away from q0 on every joint, stamped just after each real one (newer: the gate alone would take
    them).

    Pass: the controller refuses and counts each of them (``other_source``), never faults, commands every real
    state (lockstep goes on, no watchdog hold), its commands stay those of the hold at q0 (below 1 Nm: the offset
    states would ask for tens of Nm), the flange stays within 1 mm, and /diagnostics shows the second publisher's
    GID at ERROR.
    """
    sim = _sim(ros, diagnostics_rate_hz=10.0)
    controller = _controller(ros, diagnostics_rate_hz=10.0)
    statuses = Statuses(ros, "reaction_controller")
    _run_sim(ros, sim, 0.1)
    other = ros.node("other_source")
    fake_pub = other.create_publisher(JointState, "/joint_states", CONTROL_QOS)
    sent = [0]

    def on_state(data: bytes) -> None:
        state = decode_joint_state(data)
        if state.stamp_ns % 1_000_000:
            return  # one of its own (lwr_sim's states are on the 1 ms grid): answering those would feed back
        fake = JointState(name=list(JOINTS), position=(Q0 + 0.1).tolist(), velocity=[0.0] * 7, effort=[0.0] * 7)
        ns_to_stamp(state.stamp_ns + 500_000, fake.header.stamp)
        fake_pub.publish(fake)
        sent[0] += 1

    other.create_subscription(JointState, "/joint_states", on_state, CONTROL_QOS, raw=True)
    largest = [0.0]
    commands = []
    controller_commands = controller._pub_command

    class Tap:
        def publish(self, data: bytes) -> None:
            commands.append(decode_joint_state(data).effort)
            controller_commands.publish(data)

    controller._pub_command = Tap()
    start, worst = _flange(model, sim), [0.0]

    def watch() -> None:
        worst[0] = max(worst[0], float(np.linalg.norm(_flange(model, sim) - start)))

    _run_sim(ros, sim, 0.6, watch)
    largest[0] = max(float(np.abs(c).max()) for c in commands)
    gid = _graph_gids(other, "/joint_states")["other_source"]
    assert largest[0] < 1.0 and worst[0] < 1e-3, (largest[0], worst[0])
    assert sim.stepper.watchdog_trips == 0 and sim.stepper.safety_stops == 0
    assert controller.controller.state is ControllerState.HOLD and len(commands) >= 490
    assert sent[0] > 100 and controller.sources.follower.refused[gid] > 100
    assert controller.rejects["other_source"] == controller.sources.follower.refused_total
    ros.spin_until(lambda: statuses.errors_naming(gid.hex()), 10.0, "an ERROR status naming the second source")
