"""An observer behind its states (``max_residuals_per_batch``): it integrates every state it takes at once and
publishes the newest residuals of each run of ``BATCH_SPAN_STATES`` only, over real DDS in one process."""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from helpers.model import JOINTS, Q0_SIM
from helpers.ros import RECORD_QOS, RosHarness, add_node
from sensor_msgs.msg import JointState

from dcreact_ros.core.observer import MomentumObserver
from dcreact_ros.nodes.momentum_observer import BATCH_SPAN_STATES, MomentumObserverNode
from dcreact_ros.nodes.momentum_observer_params import observer_config
from dcreact_ros.ros.io import CONTROL_QOS

#: States published while the observer does not spin: one batch when it next wakes (within its queue of 1000), two
#: runs of BATCH_SPAN_STATES.
STATES = 40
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


@pytest.mark.parametrize("limit", [0, 1, 3])
def test_an_observer_given_a_batch_integrates_every_state_and_publishes_the_newest(ros: RosHarness, limit: int) -> None:
    observer = add_node(ros, MomentumObserverNode, max_residuals_per_batch=limit)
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
    stamps = [stamp for stamp, *_ in _states()]
    runs = [stamps[start : start + BATCH_SPAN_STATES] for start in range(0, STATES, BATCH_SPAN_STATES)]
    newest = stamps if limit == 0 else [stamp for run in runs for stamp in run[-limit:]]
    published = len(newest)
    assert STATES > BATCH_SPAN_STATES  # a batch longer than a span: its first run is published before its end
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
