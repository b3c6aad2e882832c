"""Property-based fuzzing (issue 9, hypothesis) of every message handler and of the core laws.

Property, everywhere: whatever the shapes and values, the call returns (no exception escapes) and its
outputs are finite and within the limits, or the input is cleanly rejected (counted by the nodes, a
ValueError from the core).

* Message handlers: the callbacks of momentum_observer (``/joint_states``), collision_monitor
  (``/observer/external_torque``), reaction_controller (``/joint_states``, ``/observer/external_torque``,
  ``/collision/detected``, ``/reaction/trigger``, ``/reaction/direction``, ``/impedance/target``,
  ``~/reset``) and lwr_sim (``/torque_command``, ``/sim/apply_wrench``), called directly with generated
  messages (their publishers record instead of sending), so that thousands of cases run in seconds. A
  generated JointState is usually well formed with plausible values, with one fault drawn in (names
  missing, unknown, duplicated, extra or permuted; arrays of other lengths; NaN, ±Inf, ±1e308, subnormals;
  stamps repeated or going back), so that the handlers get past their first checks.
* Core laws: ``reaction_torque`` (every strategy), ``SwitchingController`` (sequences of states and
  events), ``MomentumObserver``, ``CollisionDetector``, ``TorqueLimiter``.

The default run is derandomised (the same examples every time, for CI); ``pytest -m soak`` runs the
soak versions with ten times the examples, randomised.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from helpers.reliability import JOINTS, soak_test
from helpers.ros import RosHarness, claim_domain
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Empty
from std_srvs.srv import Trigger

from dcreact_ros.core.controller import ControllerConfig, ControllerState, ReactionConfig, SwitchingController
from dcreact_ros.core.detection import PAPER_THRESHOLDS, CollisionDetector
from dcreact_ros.core.limits import NonFiniteError, TorqueLimiter
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.observer import MomentumObserver
from dcreact_ros.core.reaction import STRATEGIES, reaction_torque
from dcreact_ros.nodes.collision_monitor import CollisionMonitorNode
from dcreact_ros.nodes.momentum_observer import MomentumObserverNode
from dcreact_ros.nodes.reaction_controller import ReactionControllerNode
from dcreact_ros.ros.io import ns_to_stamp
from sim_bridge.node import LwrSimNode
from sim_bridge.scenario import MAX_PUSH_FORCE_N, MAX_PUSH_TORQUE_NM

N = 7
EXAMPLES = 150
FAST = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
SOAK = settings(max_examples=10 * EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))

WILD = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 1e200, -1e150]
plausible = st.floats(-3.0, 3.0, allow_nan=False)
wild = st.one_of(st.sampled_from(WILD), st.floats(allow_nan=True, allow_infinity=True))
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
    """The oracle, written independently of ros_io: is this state acceptable to a reader of ``required``?"""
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
            subscription.callback(serialize_message(msg) if subscription.raw else msg)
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
    stamp = node._last_stamp_ns or 0
    for spec in specs:
        stamp += spec["step_ns"]
        before_rejects, before_out = node.rejects.total, len(pubs["_pub_torque"].messages)
        last = node._last_stamp_ns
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
    for k, spec in enumerate(specs):
        before = node.rejects.total
        events_before = len(pubs["_pub_event"].messages)
        deliver(node, "observer/external_torque", _message(spec, (k + 1) * 1_000_000))
        events = pubs["_pub_event"].messages[events_before:]
        if not _valid(spec, ("effort",)):
            assert node.rejects.total == before + 1 and not events, spec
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
    params = {"state_timeout_s": 1e6, "observer_timeout_s": 1e6, "direction": [1.0, 0.0, 0.0]}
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
    stamp = node._last_stamp_ns or 0
    restart_at = len(commands)  # a limiter restart (reset) between examples: compare from here on
    for kind, value in events:
        before = len(commands)
        if kind == "state":
            stamp += value["step_ns"]
            rejects = node.rejects.total
            last = node._last_stamp_ns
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
    return node, _recording(node, "_pub_state", "_pub_ext", "_pub_wrench", "_pub_clock", "_pub_diag")


@given(st.lists(joint_states(), min_size=1, max_size=20), st.lists(st.booleans(), min_size=20, max_size=20))
@FAST
def test_sim_command_handler(sim_node, model: RobotModel, specs, on_time) -> None:
    node, pubs = sim_node
    for spec, timely in zip(specs, on_time, strict=False):
        # As a command: effort only; usually stamped for the state lwr_sim waits for.
        msg = _message(spec, 0)
        expected = node._expected_ns
        ns_to_stamp(expected if (timely and expected is not None) else 123_456_789_000, msg.header.stamp)
        rejects = node.rejects.total
        steps = node.steps
        deliver(node, "torque_command", msg)
        if not _valid(spec, ("effort",), allow_extra=False):
            assert node.rejects.total == rejects + 1 and node.steps == steps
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


# ---------------------------------------------------------------------------------------------- core laws
vectors = st.lists(
    st.one_of(st.floats(-4.0, 4.0), st.sampled_from([0.0, math.pi / 2, -math.pi])), min_size=N, max_size=N
)
#: Physically meaningful magnitudes for the stateless laws (their contract; the nodes guard the rest).
velocities = st.lists(st.floats(-20.0, 20.0), min_size=N, max_size=N)


@given(
    vectors,
    velocities,
    st.one_of(st.lists(st.one_of(plausible, wild), min_size=3, max_size=3), st.lists(plausible, max_size=5)),
    st.one_of(st.floats(-100.0, 100.0), st.sampled_from([math.nan, math.inf])),
    st.sampled_from(STRATEGIES),
    st.lists(st.floats(-50.0, 50.0), min_size=N, max_size=N),
)
@FAST
def test_reaction_laws(model: RobotModel, q, dq, direction, a_des, strategy, residual) -> None:
    try:
        tau = reaction_torque(model, q, dq, direction, a_des, strategy, residual=residual)
    except ValueError:
        return  # a clean rejection (zero, short, non-finite direction; non-finite a_des)
    assert tau.shape == (N,) and np.isfinite(tau).all()


@st.composite
def cycles(draw: st.DrawFn) -> list[tuple[str, Any]]:
    out = []
    for _ in range(draw(st.integers(1, 40))):
        kind = draw(st.sampled_from(["update"] * 8 + ["react", "fault", "reset", "config"]))
        if kind == "update":
            q = draw(st.one_of(vectors, st.lists(st.one_of(plausible, wild), min_size=N, max_size=N)))
            dq = draw(st.one_of(velocities, st.lists(st.one_of(plausible, wild), min_size=N, max_size=N)))
            residual = draw(st.one_of(st.none(), st.lists(st.floats(-30, 30), min_size=N, max_size=N)))
            # Time strictly increasing, as the nodes guarantee (stamps must increase); dt = 0: see the known bugs.
            out.append((kind, (draw(st.sampled_from([0.001, 0.001, 0.002, 1e-6, 0.05])), q, dq, residual)))
        elif kind == "react":
            out.append((kind, draw(st.one_of(st.none(), st.lists(plausible, min_size=3, max_size=3)))))
        elif kind == "config":
            out.append((kind, (draw(st.sampled_from(STRATEGIES)), draw(st.floats(0.1, 200.0)))))
        else:
            out.append((kind, None))
    return out


@given(cycles(), st.sampled_from(["hold", "impedance"]), st.floats(10.0, 1e5), st.floats(0.05, 1.0))
@FAST
def test_switching_controller(model: RobotModel, sequence, mode, rate_limit, fraction) -> None:
    controller = SwitchingController(
        model, ControllerConfig(initial_mode=mode, rate_limit=rate_limit, limit_fraction=fraction)
    )
    t = 0.0
    previous: tuple[float, np.ndarray] | None = None
    for kind, value in sequence:
        if kind == "update":
            dt, q, dq, residual = value
            t += dt
            try:
                tau = controller.update(t, q, dq, residual)
            except ValueError:
                continue  # a clean rejection (non-finite input, or a law that cannot be evaluated there)
            if tau is None:
                assert controller.state is ControllerState.FAULT
                continue
            assert np.isfinite(tau).all()
            assert np.all(np.abs(tau) <= model.effort_limit * fraction * (1 + 1e-9))
            if previous is not None:
                assert np.all(np.abs(tau - previous[1]) <= rate_limit * (t - previous[0]) * (1 + 1e-9) + 1e-9)
            previous = (t, tau)
        elif kind == "react":
            with contextlib.suppress(ValueError):  # a zero direction is refused
                controller.request_reaction(None if value is None else np.array(value))
        elif kind == "fault":
            controller.fault("fuzz", t)
        elif kind == "reset":
            controller.reset(t)
            previous = None  # the limiter restarts
        else:
            strategy, a_des0 = value
            controller.set_reaction_config(ReactionConfig(strategy=strategy, a_des0=a_des0))


@given(
    st.lists(st.tuples(vectors, velocities, st.lists(st.floats(-200, 200), min_size=N, max_size=N)), max_size=30),
    st.lists(st.sampled_from([1e-3, 1e-3, 2e-3, 1e-4, 0.05, 0.0, -1e-3, math.nan]), min_size=30, max_size=30),
)
@FAST
def test_momentum_observer(model: RobotModel, samples, dts) -> None:
    observer = MomentumObserver(model, 50.0, 1e-3)
    for (q, dq, tau), dt in zip(samples, dts, strict=False):
        try:
            r = observer.update(q, dq, tau, dt)
        except ValueError:
            assert not (math.isfinite(dt) and dt > 0)
            continue
        assert np.isfinite(r).all()


@given(st.lists(st.one_of(st.floats(-20, 20), wild), min_size=0, max_size=9), st.floats(-1e9, 1e9), st.integers(1, 5))
@FAST
def test_collision_detector(r, time, debounce) -> None:
    detector = CollisionDetector(PAPER_THRESHOLDS, debounce)
    try:
        event = detector.update(np.array(r), time)
    except ValueError:
        assert len(r) != N or not np.isfinite(r).all()
        return
    assert len(r) == N and np.isfinite(r).all()
    over = np.abs(r) > PAPER_THRESHOLDS
    assert (event is not None) == (debounce == 1 and bool(over.any()))


@given(
    # dt > 0 (dt = 0 and NaN: see the known bugs below).
    st.lists(st.tuples(st.lists(st.one_of(st.floats(-1e4, 1e4), wild), min_size=N, max_size=N), st.floats(1e-6, 0.1))),
    st.floats(1.0, 1e5),
    st.booleans(),
)
@FAST
def test_torque_limiter(model: RobotModel, commands, rate_limit, preserve_direction) -> None:
    limiter = TorqueLimiter(model.effort_limit, rate_limit, 1.0, preserve_direction)
    previous = None
    for tau, dt in commands:
        try:
            out = limiter.apply(np.array(tau), dt)
        except NonFiniteError:
            assert not np.isfinite(tau).all()
            continue
        assert np.isfinite(out).all() and np.all(np.abs(out) <= model.effort_limit * (1 + 1e-9))
        if previous is not None:
            assert np.all(np.abs(out - previous) <= rate_limit * dt * (1 + 1e-9) + 1e-9)
        previous = out


# ---------------------------------------------------------------------------------------------- core edge cases
# Found by this fuzzing in the core, and fixed there: a NaN or zero interval must not open the rate limit, and a
# finite direction near 1e308 must still normalise.
@pytest.mark.parametrize(("dt", "preserve_direction"), [(math.nan, True), (math.nan, False), (0.0, True)])
def test_rate_limit_with_a_nan_or_zero_dt(model: RobotModel, dt: float, preserve_direction: bool) -> None:
    limiter = TorqueLimiter(model.effort_limit, 10.0, 1.0, preserve_direction=preserve_direction)
    limiter.reset(np.zeros(N))
    try:
        out = limiter.apply(np.array([0.0, 20.0, 0.0, 20.0, 0.0, 20.0, 0.0]), dt)
    except ValueError:
        return  # a clean rejection would do
    assert np.abs(out).max() <= 10.0 * 0.001  # held (dt = 0), or at most one nominal cycle's worth


def test_unit_direction_of_a_huge_vector() -> None:
    from dcreact_ros.core.reaction import unit_direction

    np.testing.assert_allclose(unit_direction([1e308, 0.0, 0.0]), [1.0, 0.0, 0.0])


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


@soak_test
@given(cycles(), st.sampled_from(["hold", "impedance"]), st.floats(10.0, 1e5), st.floats(0.05, 1.0))
@SOAK
def test_switching_controller_soak(model: RobotModel, sequence, mode, rate_limit, fraction) -> None:
    test_switching_controller.hypothesis.inner_test(model, sequence, mode, rate_limit, fraction)
