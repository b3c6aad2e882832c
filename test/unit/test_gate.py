"""The one state gate (dcreact_ros.gate) that the observer, the monitor, the controller and lwr_sim share."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.model import JOINTS
from hypothesis import given
from hypothesis import strategies as st

from dcreact_ros.gate import (
    MAX_REFUSED_SOURCES,
    NewestOutputs,
    PlausibleBounds,
    SourceFollower,
    StateGate,
    StreamSupervisor,
    SupervisionConfig,
)
from dcreact_ros.joint_state import JointStateCodec

CODEC = JointStateCodec(JOINTS)
ZEROS = np.zeros(7)


def state(stamp_ns: int, q=ZEROS, dq=ZEROS, effort=ZEROS) -> bytes:
    return CODEC.encode(stamp_ns, q, dq, effort)


def test_new_repeat_and_out_of_order() -> None:
    gate = StateGate(JOINTS, ("position", "velocity"))
    first = gate.admit(state(10), now_s=1.0)
    assert first is not None and not first.repeat and not gate.started
    again = gate.admit(state(10), now_s=1.1)
    assert again is not None and again.repeat and gate.repeats == 1 and not gate.started
    assert gate.admit(state(20), now_s=1.2) is not None and gate.started
    assert gate.admit(state(15), now_s=1.3) is None
    assert gate.last_reason == "stamp_not_increasing" and gate.rejects["stamp_not_increasing"] == 1
    assert gate.last_stamp_ns == 20 and gate.last_accept_s == 1.2  # the rejected sample dates nothing
    assert gate.age_s(1.5) == pytest.approx(0.3)


def test_invalid_samples_are_counted_by_reason() -> None:
    gate = StateGate(JOINTS, ("position", "velocity"))
    nan = ZEROS.copy()
    nan[3] = np.nan
    assert gate.admit(state(1, q=nan)) is None and gate.last_reason == "position_not_finite"
    assert gate.admit(b"\x00\x01\x00\x00garbage") is None and gate.last_reason == "malformed"
    short = JointStateCodec(JOINTS[:6]).encode(2, ZEROS[:6], ZEROS[:6])
    assert gate.admit(short) is None and gate.last_reason == "missing_joints"
    assert gate.rejects.total == 3 and gate.last_stamp_ns is None


def test_permuted_names_are_read_by_name() -> None:
    gate = StateGate(JOINTS, ("position",))
    order = list(reversed(JOINTS))
    sample = gate.admit(JointStateCodec(order).encode(5, np.arange(7.0)))
    np.testing.assert_array_equal(sample.fields["position"], np.arange(7.0)[::-1])


def test_plausibility() -> None:
    bounds = PlausibleBounds.from_limits(-np.ones(7), np.ones(7), np.full(7, 2.0), 0.2, 3.0)
    gate = StateGate(JOINTS, ("position", "velocity"), bounds=bounds)
    assert gate.admit(state(1, q=np.full(7, 1.19), dq=np.full(7, 5.9))) is not None
    assert gate.admit(state(2, q=np.full(7, 1.21))) is None and gate.last_reason == "implausible_state"
    assert gate.admit(state(3, dq=np.full(7, -6.1))) is None and gate.last_reason == "implausible_state"
    with pytest.raises(ValueError, match="position and velocity"):
        StateGate(JOINTS, ("effort",), bounds=bounds)


def test_unordered_gate_leaves_the_stamp_to_the_caller() -> None:
    gate = StateGate(JOINTS, ("effort",), allow_extra=False, ordered=False)
    assert not gate.admit(state(10)).repeat
    assert gate.admit(state(5)) is not None  # lwr_sim matches the stamp to the state it waits for
    extra = JointStateCodec((*JOINTS, "gripper")).encode(6, effort=np.zeros(8))
    assert gate.admit(extra) is None and gate.last_reason == "extra_joints"


def _supervised(**config) -> tuple[StateGate, StateGate, StreamSupervisor]:
    states = StateGate(JOINTS, ("position", "velocity"))
    residuals = StateGate(JOINTS, ("effort",))
    return states, residuals, StreamSupervisor(states, residuals, SupervisionConfig(**config))


def test_state_timeout_and_startup_grace() -> None:
    states, _, supervisor = _supervised(state_timeout_s=0.5, startup_state_timeout_s=3.0, self_stall_s=100.0)
    assert supervisor.check(0.0) is None  # nothing seen yet: nothing to time out
    states.admit(state(1), now_s=0.0)
    assert supervisor.check(2.9) is None  # one stamp so far: the source has not started
    assert "had not started" in supervisor.check(3.1)
    states.admit(state(2), now_s=3.2)
    assert supervisor.check(3.6) is None
    assert "no valid joint state for 0.6" in supervisor.check(3.8)


def test_a_lagging_observer_faults_once_seen() -> None:
    states, residuals, supervisor = _supervised(observer_timeout_s=0.5, state_timeout_s=100.0, self_stall_s=100.0)
    states.admit(state(1), now_s=0.0)
    supervisor.after_state(0.0)
    assert supervisor.check(0.6) is None  # never seen: not required yet
    states.admit(state(2), now_s=0.65)
    supervisor.after_state(0.65)
    residuals.admit(state(2), now_s=0.7)  # a late starter's first residual is of a state it got: a recent one
    supervisor.after_residual(0.7)
    states.admit(state(3), now_s=0.8)
    supervisor.after_state(0.8)
    assert supervisor.check(1.2) is None
    assert "lag the states" in supervisor.check(1.31)
    residuals.admit(state(3), now_s=1.4)
    supervisor.after_residual(1.4)
    states.admit(state(4), now_s=1.4)
    supervisor.after_state(1.4)
    supervisor.config = SupervisionConfig(
        observer_timeout_s=0.5, state_timeout_s=100.0, require_observer=False, self_stall_s=100.0
    )
    assert supervisor.check(2.5) is None  # not required: no fault


def test_residuals_that_progress_too_far_behind_their_states_fault() -> None:
    """A residual that comes more than observer_max_delay_s after its state faults, although the stream progresses
    (an observer starved of CPU, its reader's history full: every residual a second late); one within it does not,
    and with the bound at 0 (the default) none does.
    """
    states, residuals, supervisor = _supervised(
        observer_max_delay_s=0.5, observer_timeout_s=0.5, state_timeout_s=100.0, self_stall_s=100.0
    )
    period = 0.001
    for k in range(1, 2001):  # states at 1 kHz; the residual of each comes `delay` later
        now = k * period
        states.admit(state(k), now_s=now)
        supervisor.after_state(now)
        delay = 0.45 if k <= 1000 else 0.55
        if k > delay / period:
            late = k - round(delay / period)
            residuals.admit(state(late), now_s=now)
            supervisor.after_residual(now)
        if k == 1000:
            assert supervisor.check(now) is None  # 0.45 s behind: within the bound
            assert supervisor.residual_delay_s == pytest.approx(0.45)
    supervisor.config = SupervisionConfig(observer_timeout_s=0.5, state_timeout_s=100.0, self_stall_s=100.0)
    assert supervisor.check(2.0) is None  # off
    supervisor.config = SupervisionConfig(
        observer_max_delay_s=0.5, observer_timeout_s=0.5, state_timeout_s=100.0, self_stall_s=100.0
    )
    reason = supervisor.check(2.0)
    assert reason == "the observer's residuals come 0.550 s after their states", reason
    assert supervisor.counters()["residual_delay_max_ms"] == 550
    supervisor.forget_lag()  # a reset: judged afresh
    assert supervisor.check(2.001) is None and supervisor.counters()["residual_delay_max_ms"] == 0
    supervisor.config = SupervisionConfig(
        observer_max_delay_s=0.5,
        observer_timeout_s=0.5,
        state_timeout_s=100.0,
        require_observer=False,
        self_stall_s=100.0,
    )
    supervisor.residual_delay_s = 0.9
    assert supervisor.check(2.002) is None  # not required: no fault


def test_states_without_residuals_are_kept_in_bounded_memory() -> None:
    states, _, supervisor = _supervised()
    for k in range(1, StreamSupervisor.PENDING_STATES + 500):
        states.admit(state(k), now_s=k * 1e-3)
        supervisor.after_state(k * 1e-3)
    assert len(supervisor._pending) == StreamSupervisor.PENDING_STATES


def test_a_self_stall_skips_one_check() -> None:
    """A gap between two checks longer than self_stall_s means this process did not run: judge nothing then."""
    states, _, supervisor = _supervised(state_timeout_s=0.5, self_stall_s=0.1)
    states.admit(state(1), now_s=0.0)
    states.admit(state(2), now_s=0.0)
    assert supervisor.check(0.05) is None
    assert supervisor.check(1.0) is None and supervisor.self_stalls == 1  # stalled: skipped
    assert supervisor.check(1.02) is not None  # the next regular check judges the stream
    assert supervisor.late_checks == 0


def test_a_process_late_for_every_check_judges_every_other_one() -> None:
    """Checks 0.15 s apart (each a self-stall): the one after a skipped check is judged, since the skipped check's
    round took what was queued. A stream that stops is then found within its timeout and two such gaps, where
    skipping every late check would never judge it; while states keep coming, nothing is found."""
    gap_s, timeout_s = 0.15, 0.5
    states, residuals, supervisor = _supervised(state_timeout_s=timeout_s, observer_timeout_s=timeout_s)
    reasons = []
    for k in range(40):  # 6 s, states and residuals arriving between the checks
        now, stamp = k * gap_s, k + 1
        states.admit(state(stamp), now_s=now - 0.01)
        supervisor.after_state(now - 0.01)
        residuals.admit(state(stamp), now_s=now - 0.005)
        supervisor.after_residual(now - 0.005)
        reasons.append(supervisor.check(now))
    assert reasons == [None] * 40
    assert supervisor.counters() == {"self_stalls": 20, "late_checks": 19, "residual_delay_max_ms": 5}
    stopped_s = 39 * gap_s - 0.01  # the last state
    now, reason = stopped_s, None
    while reason is None:
        now += gap_s
        reason = supervisor.check(now)
        assert now - stopped_s < timeout_s + 2 * gap_s + 1e-9, "a stopped stream went unnoticed"
    assert reason.startswith("no valid joint state for") and "this process was late too" in reason, reason


def test_a_skipped_check_is_one_only_after_a_judged_one() -> None:
    """Skip, judge, skip: a long gap after a regular check is skipped again; the first check after resume() judges."""
    states, _, supervisor = _supervised(state_timeout_s=0.5, self_stall_s=0.1)
    states.admit(state(1), now_s=0.0)
    states.admit(state(2), now_s=0.0)
    assert supervisor.check(0.0) is None
    assert supervisor.check(0.2) is None and supervisor.self_stalls == 1  # skipped
    states.admit(state(3), now_s=0.21)
    assert supervisor.check(0.22) is None and supervisor.late_checks == 0  # regular gap: judged, fresh
    assert supervisor.check(0.5) is None and supervisor.self_stalls == 2  # skipped again
    supervisor.resume()
    assert supervisor.check(5.0) is not None  # the first check after resume() judges: the state is 4.8 s old


def test_the_source_follower_keeps_the_first_valid_publisher_until_released() -> None:
    """The first publisher whose message proved valid is followed; an earlier one that only got through to the gate
    (admitted, never adopted: its message was invalid) is not; the others are refused and counted by GID; release
    lets the next valid one in; a message without a GID is let through and counted."""
    follower = SourceFollower()
    a, b = b"a" * 16, b"b" * 16
    assert follower.admits(b)  # nobody followed yet: b's message goes on to the gate ...
    assert follower.followed is None  # ... which refused it: b is not adopted
    assert follower.admits(a) and follower.adopt(a) and follower.followed == a
    assert not follower.adopt(b) and follower.followed == a
    assert not follower.admits(b) and not follower.admits(b) and follower.admits(a)
    assert follower.refused == {b: 2} and follower.refused_total == 2
    assert follower.admits(None) and follower.unidentified == 1 and not follower.adopt(None)
    follower.release()
    assert follower.admits(b) and follower.adopt(b) and follower.followed == b
    assert not follower.admits(a) and follower.refused == {b: 2, a: 1}


def test_the_source_follower_counts_many_other_publishers_in_bounded_memory() -> None:
    follower = SourceFollower()
    follower.adopt(b"f" * 16)
    for k in range(100):
        assert not follower.admits(bytes([k]) * 16)
    assert len(follower.refused) == MAX_REFUSED_SOURCES + 1 and follower.refused_total == 100
    assert follower.refused[b""] == 100 - MAX_REFUSED_SOURCES


@given(limit=st.integers(1, 8), extra=st.integers(0, 8), batches=st.lists(st.integers(0, 40), max_size=10))
def test_a_batch_lets_out_the_newest_outputs_of_each_span_in_order_and_counts_the_rest(
    limit: int, extra: int, batches: list[int]
) -> None:
    span = limit + extra
    outputs = NewestOutputs(limit, span)
    produced = 0
    skipped = 0
    for size in batches:
        batch = list(range(produced, produced + size))
        produced += size
        published = []
        for output in batch:
            published += outputs.add(output)
        published += outputs.take()
        runs = [batch[start : start + span] for start in range(0, size, span)]
        assert published == [output for run in runs for output in run[-limit:]]
        skipped += size - len(published)
        assert outputs.skipped == skipped
    assert outputs.take() == []


def test_a_batch_limit_below_one_or_a_span_below_it_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 1, got 0"):
        NewestOutputs(0, 20)
    with pytest.raises(ValueError, match="at least the limit 3, got 2"):
        NewestOutputs(3, 2)


def _started(**config) -> StreamSupervisor:
    """A supervisor whose states have started and keep coming (no state timeout in these tests)."""
    states, _, supervisor = _supervised(state_timeout_s=100.0, observer_timeout_s=100.0, **config)
    states.admit(state(1), now_s=0.0)
    states.admit(state(2), now_s=0.0)
    return supervisor


#: Regular checks 1/32 s apart and a grace of four of them: binary fractions, so that no sum lands a hair short.
PERIOD_S, GRACE_S = 1 / 32, 4 / 32


def test_the_monitors_grace_covers_the_event_poll_and_the_monitors_assertion_period() -> None:
    from dcreact_ros.nodes.collision_monitor import LIVELINESS_ASSERT_S
    from dcreact_ros.ros.executor import EVENT_POLL_S

    assert SupervisionConfig().monitor_grace_s >= 1.5 * (EVENT_POLL_S + LIVELINESS_ASSERT_S) - 1e-12


def test_a_lost_monitor_faults_after_the_grace_of_judged_checks() -> None:
    """Lost at every regular check: no fault before monitor_grace_s, the fault at the first check past it; regained
    within it, nothing; not required, or before the states started, never."""
    supervisor = _started(monitor_grace_s=GRACE_S, self_stall_s=0.1)
    reasons = [(k, supervisor.check(PERIOD_S * k, monitor_lost=True)) for k in range(1, 8)]
    assert [k for k, reason in reasons if reason] == [5, 6, 7]  # lost since check 1, four periods before check 5
    assert reasons[4][1] == "collision monitor lost (liveliness)"
    supervisor = _started(monitor_grace_s=GRACE_S, self_stall_s=0.1)
    assert all(supervisor.check(PERIOD_S * k, monitor_lost=k < 4) is None for k in range(1, 5))
    assert all(supervisor.check(PERIOD_S * k, monitor_lost=True) is None for k in range(5, 9))  # lost afresh
    supervisor = _started(monitor_grace_s=GRACE_S, self_stall_s=0.1, require_monitor=False)
    assert all(supervisor.check(PERIOD_S * k, monitor_lost=True) is None for k in range(1, 50))
    _, _, supervisor = _supervised(monitor_grace_s=GRACE_S, self_stall_s=0.1)  # no state yet: nothing to command
    assert all(supervisor.check(PERIOD_S * k, monitor_lost=True) is None for k in range(1, 50))


def test_a_lease_lost_in_a_stall_of_this_process_is_not_the_monitors_loss() -> None:
    """The process stalls 0.3 s: the monitor's lease runs out meanwhile, and the loss is what the executor sees
    first after the stall (the monitor, held back too, asserts again at once; that reaches the executor at its
    next poll of the QoS events, 50 ms). The check after the stall is skipped, and the regular ones within the
    grace do not fault before the monitor is alive again. A monitor that stays lost still faults, the grace after
    the first regular check; and a process late for every check judges the monitor at every other one."""
    supervisor = _started(monitor_grace_s=GRACE_S, self_stall_s=0.1)
    assert supervisor.check(0.0) is None and supervisor.check(PERIOD_S) is None
    stalled = PERIOD_S + 0.3
    assert supervisor.check(stalled, monitor_lost=True) is None and supervisor.self_stalls == 1  # skipped
    assert supervisor.check(stalled + PERIOD_S, monitor_lost=True) is None  # the first judged check: grace starts
    assert supervisor.check(stalled + 2 * PERIOD_S, monitor_lost=True) is None
    assert supervisor.check(stalled + 3 * PERIOD_S, monitor_lost=False) is None  # alive again: nothing happened
    reasons = [supervisor.check(stalled + (3 + k) * PERIOD_S, monitor_lost=True) for k in range(1, 7)]
    assert reasons[:4] == [None] * 4 and reasons[4] == "collision monitor lost (liveliness)", reasons
    supervisor = _started(monitor_grace_s=GRACE_S, self_stall_s=0.1)
    reasons = [supervisor.check(0.15 * k, monitor_lost=True) for k in range(1, 5)]  # every check 0.15 s late
    # The first check starts the grace, the second is skipped, the third is judged (late) and faults.
    assert reasons[:2] == [None, None], reasons
    assert reasons[2] == "collision monitor lost (liveliness); this process was late too, its checks 0.150 s apart"


def test_a_monitor_lost_while_the_controller_was_inactive_faults_at_once_when_it_activates() -> None:
    supervisor = _started(monitor_grace_s=GRACE_S, self_stall_s=0.1)
    assert supervisor.check(0.0, monitor_lost=True) is None  # the grace starts
    supervisor.resume()  # deactivated, then activated again 5 s later, the monitor still lost
    assert supervisor.check(5.0, monitor_lost=True) == "collision monitor lost (liveliness)"
