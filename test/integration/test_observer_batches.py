"""An observer behind its states (``max_residuals_per_batch``): it integrates every state it takes at once and
publishes the newest residuals of each run of ``BATCH_SPAN_STATES`` only, over real DDS in one process, in its own
node and in the composed layout; under an executor that cannot say where a batch ends it publishes every one."""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from helpers.model import JOINTS, Q0_SIM
from helpers.ros import RECORD_QOS, RosHarness, add_node
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from dcreact_ros.core.observer import MomentumObserver
from dcreact_ros.nodes.momentum_observer import MomentumObserverNode
from dcreact_ros.nodes.momentum_observer_params import BATCH_SPAN_STATES, observer_config
from dcreact_ros.nodes.reaction_stack import make_nodes
from dcreact_ros.ros.io import CONTROL_QOS

#: States published while the observer does not spin: one batch when it next wakes (within its queue of 1000), two
#: runs of BATCH_SPAN_STATES and a shorter one, which only the end of the batch lets out.
STATES = 2 * BATCH_SPAN_STATES + 5
MS = 1_000_000


def _states() -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """(stamp [ns], q, q̇, τ) of a slow sway with a torque that is not the model's: the residual moves."""
    out = []
    for k in range(1, STATES + 1):
        t = k * 1e-3
        q = Q0_SIM + 0.05 * np.sin(2.0 * t) * np.ones(7)
        dq = 0.1 * np.cos(2.0 * t) * np.ones(7)
        tau = np.linspace(-3.0, 3.0, 7) * (1.0 + t)
        out.append((k * MS, q, dq, tau))
    return out


def _message(stamp_ns: int, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> JointState:
    msg = JointState(name=list(JOINTS), position=q.tolist(), velocity=dq.tolist(), effort=tau.tolist())
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


def _stamp_ns(msg: JointState | WrenchStamped) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _observer(ros: RosHarness, layout: str, limit: int) -> MomentumObserverNode:
    """The observer in the test's executor: its own node, or the composed layout's (with the monitor and the
    controller, which takes the same states)."""
    if layout == "separate":
        return add_node(ros, MomentumObserverNode, max_residuals_per_batch=limit)
    nodes = make_nodes(context=ros.context, parameter_overrides=[Parameter("max_residuals_per_batch", value=limit)])
    for node in nodes:
        ros.add(node)
    return next(node for node in nodes if isinstance(node, MomentumObserverNode))


def _newest_of_each_run(stamps: list[int], limit: int) -> list[int]:
    runs = [stamps[start : start + BATCH_SPAN_STATES] for start in range(0, len(stamps), BATCH_SPAN_STATES)]
    return [stamp for run in runs for stamp in run[-limit:]]


@pytest.mark.parametrize(("layout", "limit"), [("separate", 0), ("separate", 1), ("separate", 3), ("composed", 1)])
def test_an_observer_given_a_batch_integrates_every_state_and_publishes_the_newest(
    ros: RosHarness, layout: str, limit: int
) -> None:
    observer = _observer(ros, layout, limit)
    probe = ros.node("probe")
    residuals: list[JointState] = []
    wrenches: list[WrenchStamped] = []
    probe.create_subscription(JointState, "/observer/external_torque", residuals.append, RECORD_QOS)
    probe.create_subscription(WrenchStamped, "/observer/external_wrench", wrenches.append, RECORD_QOS)
    states = probe.create_publisher(JointState, "/joint_states", CONTROL_QOS)
    ros.spin_until(lambda: states.get_subscription_count() >= 1, 10.0, "the observer's state reader")
    ros.spin_for(0.1)  # the wait set holds everything; nothing is pending
    samples = _states()
    for sample in samples:
        states.publish(_message(*sample))
    time.sleep(0.2)  # (delivery within the process is synchronous; this is margin)
    ros.executor.spin_once(timeout_sec=5.0)  # one wake-up: the observer takes the whole batch
    stamps = [stamp for stamp, *_ in samples]
    newest = stamps if limit == 0 else _newest_of_each_run(stamps, limit)
    assert STATES % BATCH_SPAN_STATES  # the last run is let out by the batch's end only
    published = len(newest)
    ros.spin_until(lambda: len(residuals) >= published and len(wrenches) >= published, 10.0, "the residuals")
    ros.spin_for(0.2)

    # The same states through the core alone: the residual after each of them.
    core = MomentumObserver(observer.model, observer_config(observer.params.as_dict()))
    expected = {stamp: core.observe(stamp, q, dq, tau).copy() for stamp, q, dq, tau in samples}
    assert [_stamp_ns(m) for m in residuals] == newest
    assert [_stamp_ns(m) for m in wrenches] == newest
    for msg in residuals:
        np.testing.assert_allclose(msg.effort, expected[_stamp_ns(msg)], rtol=0.0, atol=1e-12)
    assert np.abs(expected[newest[-1]]).max() > 0.1  # the comparison is not of zeros
    status = observer._status()[2]
    assert (status["published"], status["skipped"]) == (published, STATES - published)
    assert status["reseeds"] == 0


def test_under_an_executor_that_cannot_say_where_a_batch_ends_every_residual_is_published(ros: RosHarness) -> None:
    """rclpy's own executors run the callback per message and know no batches: nothing is held back."""
    executor = SingleThreadedExecutor(context=ros.context)
    observer = MomentumObserverNode(
        context=ros.context, parameter_overrides=[Parameter("max_residuals_per_batch", value=1)]
    )
    executor.add_node(observer)
    try:
        probe = ros.node("probe")
        residuals: list[JointState] = []
        probe.create_subscription(JointState, "/observer/external_torque", residuals.append, RECORD_QOS)
        states = probe.create_publisher(JointState, "/joint_states", CONTROL_QOS)
        ros.spin_until(lambda: states.get_subscription_count() >= 1, 10.0, "the observer's state reader")
        for sample in _states():
            states.publish(_message(*sample))
        end = time.monotonic() + 10.0
        while len(residuals) < STATES and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
            ros.executor.spin_once(timeout_sec=0.01)
        assert [_stamp_ns(m) for m in residuals] == [stamp for stamp, *_ in _states()]
        assert observer._status()[2]["skipped"] == 0
    finally:
        executor.remove_node(observer)
        observer.destroy_node()
        executor.shutdown(timeout_sec=1.0)


def test_only_published_states_get_a_wrench_and_an_unusable_one_is_dropped(ros: RosHarness) -> None:
    """max_residuals_per_batch 3, one batch of 45 states; the observer's 6th wrench (counting only those it
    computes) comes out non-finite. If the wrench is computed only for what is published, that is the state at 40
    ms (after 18, 19, 20, 38 and 39 ms); it is dropped, counted, the observer re-seeds, and the runs after it go on.
    A wrench computed for every state would make the 6th the state at 6 ms instead."""
    observer = _observer(ros, "separate", 3)
    wrench = observer.observer.wrench
    calls = []

    def counted_wrench(J: np.ndarray, r: np.ndarray) -> np.ndarray:
        calls.append(len(calls) + 1)
        return np.full(6, np.nan) if len(calls) == 6 else wrench(J, r)

    observer.observer.wrench = counted_wrench
    probe = ros.node("probe")
    residuals: list[JointState] = []
    probe.create_subscription(JointState, "/observer/external_torque", residuals.append, RECORD_QOS)
    states = probe.create_publisher(JointState, "/joint_states", CONTROL_QOS)
    ros.spin_until(lambda: states.get_subscription_count() >= 1, 10.0, "the observer's state reader")
    ros.spin_for(0.1)
    for sample in _states():
        states.publish(_message(*sample))
    time.sleep(0.2)
    ros.executor.spin_once(timeout_sec=5.0)
    expected_ms = [18, 19, 20, 38, 39, 43, 44, 45]
    ros.spin_until(lambda: len(residuals) >= len(expected_ms), 10.0, "the residuals")
    ros.spin_for(0.2)
    assert [_stamp_ns(m) // MS for m in residuals] == expected_ms
    assert observer.rejects["state_not_usable"] == 1
    assert observer._status()[2]["published"] == len(expected_ms)
