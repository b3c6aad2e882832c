"""Property-based fuzzing (issue 9, hypothesis) of every message handler of the nodes.

Property, everywhere: whatever the shapes and values, the call returns (no exception escapes) and its
outputs are finite and within the limits, or the input is cleanly rejected (counted by the nodes). The
core laws are fuzzed without ROS in ``test/unit/test_fuzz_core.py``.

* Message handlers: the callbacks of momentum_observer (``/joint_states``), collision_monitor
  (``/observer/external_torque``), reaction_controller (``/joint_states``, ``/observer/external_torque``,
  ``/collision/detected``, ``/reaction/trigger``, ``/reaction/direction``, ``/impedance/target``,
  ``~/reset``) and lwr_sim (``/torque_command``, ``/sim/apply_wrench``), called directly with generated
  messages (their publishers record instead of sending), so that thousands of cases run in seconds. A
  generated JointState is usually well formed with plausible values, with one fault drawn in (names
  missing, unknown, duplicated, extra or permuted; arrays of other lengths; NaN, ±Inf, ±1e308, subnormals;
  stamps repeated or going back), so that the handlers get past their first checks.

The default run is derandomised (the same examples every time, for CI); ``pytest -m soak`` runs the
soak versions with ten times the examples, randomised.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from helpers.fuzz import FAST, SOAK, N, plausible, wild
from helpers.model import JOINTS
from helpers.reliability import soak_test
from helpers.ros import RosHarness, claim_domain
from hypothesis import given
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Empty
from std_srvs.srv import Trigger

from dcreact_ros.core.controller import ControllerState
from dcreact_ros.core.detection import PAPER_THRESHOLDS
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.reaction import STRATEGIES
from dcreact_ros.nodes.collision_monitor import CollisionMonitorNode
from dcreact_ros.nodes.momentum_observer import MomentumObserverNode
from dcreact_ros.nodes.reaction_controller import ReactionControllerNode
from dcreact_ros.ros.io import ns_to_stamp
from sim_bridge.node import LwrSimNode
from sim_bridge.scenario import MAX_PUSH_FORCE_N, MAX_PUSH_TORQUE_NM

FIELDS = ("position", "velocity", "effort")


# ---------------------------------------------------------------------------------------------- messages
@st.composite
def joint_states(draw: st.DrawFn, allow_extra: bool = True) -> dict[str, Any]:
    """A JointState as a dict (names, fields, stamp step) with at most one fault, and the oracle's verdict."""
    names = list(draw(st.permutations(JOINTS)))
    fields = {f: [draw(plausible) for _ in range(N)] for f in FIELDS}
    fault = draw(
        st.sampled_from(
            ["none", "none", "none", "missing", "unknown", "duplicate", "extra", "length", "value", "no_names"]
        )
    )
    if fault == "missing":
        k = draw(st.integers(0, N - 1))
        names.pop(k)
        for f in FIELDS:
            fields[f].pop(k)
    elif fault == "unknown":
        names[draw(st.integers(0, N - 1))] = draw(st.sampled_from(["elbow", "", "lwr_joint_8", "LWR_JOINT_1"]))
    elif fault == "duplicate":
        k, m = draw(st.integers(0, N - 1)), draw(st.integers(0, N - 1))
        names[k] = names[(m if m != k else (k + 1)) % N]
    elif fault == "extra":
        names.append(draw(st.sampled_from(["gripper", "tool_joint"])))
        for f in FIELDS:
            fields[f].append(draw(st.one_of(plausible, wild)))
    elif fault == "length":
        f = draw(st.sampled_from(FIELDS))
        fields[f] = draw(st.lists(plausible, max_size=12).filter(lambda v: len(v) != len(names)))
    elif fault == "value":
        f = draw(st.sampled_from(FIELDS))
        fields[f][draw(st.integers(0, N - 1))] = draw(wild)
    elif fault == "no_names":
        names = []
    step_ns = draw(st.sampled_from([1_000_000] * 6 + [0, -3_000_000, 2_000_000, 30_000_000, 200_000_000]))
    return {"names": names, "fields": fields, "fault": fault, "step_ns": step_ns}


def _valid(spec: dict[str, Any], required: tuple[str, ...], allow_extra: bool = True) -> bool:
    """The oracle, written independently of joint_state: is this state acceptable to a reader of ``required``?"""
    names = spec["names"]
    if sorted(set(names) & set(JOINTS)) != sorted(JOINTS) or len(set(names)) != len(names):
        return False
    if not allow_extra and len(names) != N:
        return False
    for f in required:
        values = spec["fields"][f]
        if len(values) != len(names):
            return False
        used = np.array([values[names.index(j)] for j in JOINTS])
        # Finite, and so small that its squares are too (|v| < ~1e154): no joint value is larger.
        with np.errstate(over="ignore", invalid="ignore"):
            if not math.isfinite(float(used @ used)):
                return False
    return True


def _message(spec: dict[str, Any], stamp_ns: int) -> JointState:
    msg = JointState(name=spec["names"], **{f: spec["fields"][f] for f in FIELDS})
    ns_to_stamp(max(stamp_ns, 0), msg.header.stamp)
    return msg


def deliver(node: Any, topic: str, msg: Any) -> None:
    """Call the node's subscription callback for ``topic`` as the executor would (serialized if it is raw)."""
    name = "/" + topic
    for subscription in node.subscriptions:
        if subscription.topic_name == name:
            data = serialize_message(msg) if subscription.raw else msg
            if subscription._callback_type is Subscription.CallbackType.WithMessageInfo:
                subscription.callback(data, {})  # as another executor's take: no publisher GID
            else:
                subscription.callback(data)
            return
    raise AssertionError(f"{node.get_name()} has no subscription to {name}")


class Recorder:
    """Stands in for a publisher: keeps what would have been published (copied), sends nothing."""

    def __init__(self, msg_type: type = JointState) -> None:
        self.msg_type = msg_type
        self.messages: list[Any] = []

    def publish(self, msg: Any) -> None:
        if isinstance(msg, (bytes, bytearray, memoryview)):  # a serialized message (raw publishing)
            msg = deserialize_message(bytes(msg), self.msg_type)
        if isinstance(msg, JointState):
            self.messages.append(
                (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, list(msg.name), np.array(msg.effort))
            )
        else:
            self.messages.append(msg)

    def get_subscription_count(self) -> int:
        return 1


@pytest.fixture(scope="module")
def fuzz_ros() -> Iterator[RosHarness]:
    with claim_domain() as domain:
        harness = RosHarness(domain)
        try:
            yield harness
        finally:
            harness.shutdown()


def _recording(node: Any, *names: str) -> dict[str, Recorder]:
    recorders = {}
    for name in names:
        recorders[name] = Recorder(getattr(node, name).msg_type)
        setattr(node, name, recorders[name])
    return recorders


# ---------------------------------------------------------------------------------------------- handlers
@pytest.fixture(scope="module")
def observer_node(fuzz_ros: RosHarness) -> tuple[MomentumObserverNode, dict[str, Recorder]]:
    node = fuzz_ros.add(MomentumObserverNode(context=fuzz_ros.context))
    return node, _recording(node, "_pub_torque", "_pub_wrench")


def _run_observer(node_and_pubs, specs: list[dict[str, Any]]) -> None:
    node, pubs = node_and_pubs
    stamp = node.gate.last_stamp_ns or 0
    for spec in specs:
        stamp += spec["step_ns"]
        before_rejects, before_out = node.rejects.total, len(pubs["_pub_torque"].messages)
        last = node.gate.last_stamp_ns
        deliver(node, "joint_states", _message(spec, stamp))
        out = pubs["_pub_torque"].messages[before_out:]
        for _, _, effort in out:
            assert np.isfinite(effort).all() and effort.shape == (N,)
        for wrench in pubs["_pub_wrench"].messages:
            f, m = wrench.wrench.force, wrench.wrench.torque
            assert all(math.isfinite(v) for v in (f.x, f.y, f.z, m.x, m.y, m.z))
        pubs["_pub_wrench"].messages.clear()
        if not _valid(spec, FIELDS):
            assert node.rejects.total == before_rejects + 1, spec
            assert not out
        elif last is not None and max(stamp, 0) <= last:
            assert (node.rejects.total == before_rejects + 1) or (max(stamp, 0) == last and len(out) == 1)
        else:
            # Accepted: a finite residual, or the state is dropped as unusable (counted) and the observer re-seeds.
            assert len(out) == 1 or (node.rejects["state_not_usable"] > 0 and node.rejects.total == before_rejects + 1)


@given(st.lists(joint_states(), min_size=1, max_size=25))
@FAST
def test_observer_state_handler(observer_node, specs) -> None:
    _run_observer(observer_node, specs)


@pytest.fixture(scope="module")
def monitor_node(fuzz_ros: RosHarness) -> tuple[CollisionMonitorNode, dict[str, Recorder]]:
    node = fuzz_ros.add(CollisionMonitorNode(context=fuzz_ros.context))
    return node, _recording(node, "_pub_event", "_pub_detected")


@given(st.lists(joint_states(), min_size=1, max_size=25), st.booleans())
@FAST
def test_monitor_residual_handler(monitor_node, specs, reset) -> None:
    node, pubs = monitor_node
    if reset:
        node._on_reset(Trigger.Request(), Trigger.Response())
    stamp = node.gate.last_stamp_ns or 0
    for spec in specs:
        stamp += spec["step_ns"]
        last = node.gate.last_stamp_ns
        before = node.rejects.total
        events_before = len(pubs["_pub_event"].messages)
        deliver(node, "observer/external_torque", _message(spec, stamp))
        events = pubs["_pub_event"].messages[events_before:]
        if not _valid(spec, ("effort",)):
            assert node.rejects.total == before + 1 and not events, spec
            continue
        if last is not None and max(stamp, 0) <= last:
            # An older stamp is rejected (counted), the same one again dropped as a repeat: no event either way.
            assert node.rejects.total == before + (1 if max(stamp, 0) < last else 0) and not events, spec
            continue
        assert node.rejects.total == before
        r = np.array([spec["fields"]["effort"][spec["names"].index(j)] for j in JOINTS])
        for _, names, effort in events:
            assert np.isfinite(effort).all()
            # The joints named are exactly those over their limits, with their residuals.
            over = [JOINTS[j] for j in range(N) if abs(r[j]) > PAPER_THRESHOLDS[j]]
            assert names == over
            np.testing.assert_array_equal(effort, [r[JOINTS.index(n)] for n in names])


@pytest.fixture(scope="module")
def controller_node(fuzz_ros: RosHarness, model: RobotModel):
    # Supervision timeouts at their largest (10⁴ s): the handlers are called directly, far slower than 1 kHz.
    params = {"state_timeout_s": 1e4, "observer_timeout_s": 1e4, "direction": [1.0, 0.0, 0.0]}
    from rclpy.parameter import Parameter

    node = fuzz_ros.add(
        ReactionControllerNode(
            context=fuzz_ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
        )
    )
    return node, _recording(node, "_pub_command", "_pub_state", "_pub_active")


@st.composite
def controller_events(draw: st.DrawFn) -> tuple[str, Any]:
    kind = draw(
        st.sampled_from(
            ["state"] * 6 + ["residual", "collision", "trigger", "direction", "target", "reset", "strategy"]
        )
    )
    if kind in ("state", "residual"):
        return kind, draw(joint_states())
    if kind == "collision":
        return kind, draw(st.booleans())
    if kind == "direction":
        return kind, (
            [draw(st.one_of(plausible, wild)) for _ in range(3)],
            draw(st.sampled_from(["lwr_link_0", "lwr_flange", "", "tool0"])),
        )
    if kind == "target":
        return kind, (
            [draw(st.one_of(plausible, wild)) for _ in range(3)],
            [draw(st.one_of(plausible, wild)) for _ in range(4)],
            draw(st.sampled_from(["lwr_link_0", "lwr_flange", ""])),
        )
    if kind == "strategy":
        return kind, draw(st.sampled_from(STRATEGIES))
    return kind, None


@given(st.lists(controller_events(), min_size=1, max_size=30))
@FAST
def test_controller_handlers(controller_node, model: RobotModel, events) -> None:
    node, pubs = controller_node
    from rclpy.parameter import Parameter

    commands = pubs["_pub_command"].messages
    stamp = node.states.last_stamp_ns or 0
    restart_at = len(commands)  # a limiter restart (reset) between examples: compare from here on
    for kind, value in events:
        before = len(commands)
        if kind == "state":
            stamp += value["step_ns"]
            rejects = node.rejects.total
            last = node.states.last_stamp_ns
            deliver(node, "joint_states", _message(value, stamp))
            if not _valid(value, ("position", "velocity")):
                assert node.rejects.total == rejects + 1 and len(commands) == before, value
            elif last is not None and max(stamp, 0) < last:
                assert node.rejects.total == rejects + 1
        elif kind == "residual":
            deliver(node, "observer/external_torque", _message(value, stamp))
        elif kind == "collision":
            deliver(node, "collision/detected", Bool(data=value))
        elif kind == "trigger":
            deliver(node, "reaction/trigger", Empty())
        elif kind == "direction":
            (x, y, z), frame = value
            msg = Vector3Stamped()
            msg.header.frame_id = frame
            msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
            rejects = node.rejects.total
            deliver(node, "reaction/direction", msg)
            scale = max(abs(x), abs(y), abs(z))
            finite = all(math.isfinite(v) for v in (x, y, z))
            norm = scale * math.hypot(x / scale, y / scale, z / scale) if finite and scale > 0 else 0.0
            if not (finite and norm >= 1e-9 and (frame or "lwr_link_0") in model.frame_names()):
                assert node.rejects.total == rejects + 1
        elif kind == "target":
            position, quat, frame = value
            msg = PoseStamped()
            msg.header.frame_id = frame
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = position
            (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w) = quat
            deliver(node, "impedance/target", msg)
        elif kind == "reset":
            node._on_reset(Trigger.Request(), Trigger.Response())
            restart_at = len(commands)
        elif kind == "strategy":
            assert node.set_parameters([Parameter("strategy", value=value)])[0].successful
        new = commands[before:]
        for stamp_ns, names, effort in new:
            assert names == list(JOINTS)
            assert np.isfinite(effort).all(), effort
            assert np.all(np.abs(effort) <= model.effort_limit * (1 + 1e-9)), effort
            if len(commands) - 1 > restart_at:
                prev_stamp, _, prev = commands[-2]
                if stamp_ns > prev_stamp:
                    allowed = node.params["rate_limit"] * (stamp_ns - prev_stamp) * 1e-9
                    assert np.all(np.abs(effort - prev) <= allowed * (1 + 1e-9) + 1e-9)
        if node.controller.state is ControllerState.FAULT:
            assert not new or kind != "state"


@pytest.fixture(scope="module")
def sim_node(fuzz_ros: RosHarness):
    node = fuzz_ros.add(LwrSimNode(context=fuzz_ros.context))
    pubs = _recording(node, "_pub_state", "_pub_ext", "_pub_wrench", "_pub_clock")
    pubs["_pub_diag"] = _recording(node._diagnostics, "_pub")["_pub"]  # its statuses, decoded as they are published
    return node, pubs


@given(st.lists(joint_states(), min_size=1, max_size=20), st.lists(st.booleans(), min_size=20, max_size=20))
@FAST
def test_sim_command_handler(sim_node, model: RobotModel, specs, on_time) -> None:
    node, pubs = sim_node
    for spec, timely in zip(specs, on_time, strict=False):
        # As a command: effort only; usually stamped for the state lwr_sim waits for.
        msg = _message(spec, 0)
        expected = node.stepper.expected_ns
        ns_to_stamp(expected if (timely and expected is not None) else 123_456_789_000, msg.header.stamp)
        rejects = node.rejects.total
        steps = node.stepper.steps
        deliver(node, "torque_command", msg)
        if not _valid(spec, ("effort",), allow_extra=False):
            assert node.rejects.total == rejects + 1 and node.stepper.steps == steps
        for _stamp, _names, effort in pubs["_pub_state"].messages:
            assert np.isfinite(effort).all()
        pubs["_pub_state"].messages.clear()
        assert np.isfinite(node.world.state.q_true).all() and np.isfinite(node.world.state.dq_true).all()
        assert np.all(np.abs(node.world.state.tau_applied) <= model.effort_limit * (1 + 1e-9))


@given(
    st.sampled_from(["lwr_link_7", "lwr_flange", "lwr_link_3", "", "nowhere", "/lwr_link_4"]),
    st.lists(st.one_of(st.floats(-2000, 2000), wild), min_size=6, max_size=6),
)
@FAST
def test_sim_wrench_handler(sim_node, link, values) -> None:
    node, _ = sim_node
    msg = WrenchStamped()
    msg.header.frame_id = link
    w = msg.wrench
    w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z = values
    rejects = node.wrench_rejects.total
    deliver(node, "sim/apply_wrench", msg)
    name = link.lstrip("/")
    finite = bool(np.isfinite(values).all())
    accepted = (
        finite
        and name in node.world.pushable_links
        and math.hypot(*values[:3]) <= MAX_PUSH_FORCE_N
        and math.hypot(*values[3:]) <= MAX_PUSH_TORQUE_NM
    )
    clearing = name == "" and finite and not any(values)
    assert node.wrench_rejects.total == rejects + (0 if accepted or clearing else 1), (link, values)
    for f, m in node.world.held_wrenches.values():
        assert np.isfinite(f).all() and np.linalg.norm(f) <= MAX_PUSH_FORCE_N
        assert np.isfinite(m).all() and np.linalg.norm(m) <= MAX_PUSH_TORQUE_NM
    node.world.clear_wrenches()


# ---------------------------------------------------------------------------------------------- soak
@soak_test
@given(st.lists(controller_events(), min_size=1, max_size=60))
@SOAK
def test_controller_handlers_soak(controller_node, model: RobotModel, events) -> None:
    test_controller_handlers.hypothesis.inner_test(controller_node, model, events)


@soak_test
@given(st.lists(joint_states(), min_size=1, max_size=60))
@SOAK
def test_observer_state_handler_soak(observer_node, specs) -> None:
    _run_observer(observer_node, specs)
