"""The state gate, ROS-free: what every node does with an incoming JointState before its core sees it.

One :class:`StateGate` per input stream decodes the message (CDR bytes or a message object),
validates it (every joint named once, lengths, finite values: :class:`~dcreact_ros.joint_state.
JointStateReader`), optionally checks that it is plausible for the robot (:class:`PlausibleBounds`),
and orders it by stamp:

* a stamp newer than the last accepted one is **new**: the core gets it;
* the same stamp again is a **repeat** (lwr_sim re-publishes a state while it waits to start or while
  paused; the observer re-publishes its residual then): the source is alive, nothing is new;
* an older stamp is **out of order**: rejected and counted (``stamp_not_increasing``).

It also keeps what a supervisor needs to judge the stream's **staleness**: the wall time of the last
accepted sample, and whether the source has *started* (a second, newer stamp has arrived; until then
a simulator waiting for its readers re-publishes one state, and under load its copies may come far
apart).

Used by the observer, the collision monitor, the reaction controller and lwr_sim (its commands).

A :class:`SourceFollower` in front of a gate keeps a stream to **one publisher** (by its GID): the
controller's states and lwr_sim's commands (FRI accepts one remote; ros2_control claims a command
interface exclusively).

A :class:`NewestOutputs` holds back what a node computed from a batch of inputs taken at once (the executor
drains a stream's queue on each wake-up) and lets the newest few of it out at the batch's end: a node that
fell behind its input then catches up, instead of staying behind by as long as its queue is deep.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dcreact_ros.joint_state import JointStateReader, RejectCounter

__all__ = [
    "MAX_REFUSED_SOURCES",
    "Admitted",
    "NewestOutputs",
    "PlausibleBounds",
    "SourceFollower",
    "StateGate",
    "StreamSupervisor",
    "SupervisionConfig",
]


@dataclass(frozen=True, eq=False)
class PlausibleBounds:
    """Joint positions and speeds beyond which a finite state is still not believable (a sensor glitch).

    Attributes
    ----------
    position_lower, position_upper : (n,) arrays
        Lowest and highest plausible joint position [rad].
    speed : (n,) array
        Largest plausible |q̇| [rad/s].
    """

    position_lower: np.ndarray
    position_upper: np.ndarray
    speed: np.ndarray

    @classmethod
    def from_limits(
        cls,
        position_lower: np.ndarray,
        position_upper: np.ndarray,
        velocity_limit: np.ndarray,
        position_margin: float,
        speed_factor: float,
    ) -> PlausibleBounds:
        """``position_margin`` [rad] outside the joint limits, ``speed_factor`` × the speed limits."""
        return cls(
            np.asarray(position_lower, float) - position_margin,
            np.asarray(position_upper, float) + position_margin,
            np.asarray(velocity_limit, float) * speed_factor,
        )

    def admits(self, position: np.ndarray, velocity: np.ndarray) -> bool:
        # The arrays' own all() (np.all dispatches through Python first: a few µs per call at 1 kHz).
        return bool(
            (position >= self.position_lower).all()
            and (position <= self.position_upper).all()
            and (np.abs(velocity) <= self.speed).all()
        )


@dataclass
class Admitted:
    """A sample the gate let through.

    Attributes
    ----------
    stamp_ns : int or None
        Its header stamp [ns]; None for a command format without one
        (:class:`~dcreact_ros.commands.ArrayCommandGate`).
    fields : dict of str to (n,) array
        The fields read, in model joint order.
    repeat : bool
        The same stamp as the last accepted sample (nothing new; the source is alive).
    """

    stamp_ns: int | None
    fields: dict[str, np.ndarray]
    repeat: bool


class StateGate:
    """Decode, validate, check plausibility and order one stream of JointStates (see the module docstring).

    Parameters
    ----------
    joint_names : sequence of str
        The robot's joints in model order.
    required, optional : sequences of {"position", "velocity", "effort"}
        Fields that must be present, and fields read when present (see JointStateReader).
    allow_extra : bool
        Accept messages that name more joints than the robot's.
    bounds : PlausibleBounds, optional
        Reject states outside them (``implausible_state``); needs position and velocity.
    ordered : bool
        Judge stamps (new / repeat / out of order). Without it every valid sample is new, and the
        caller judges its stamp (lwr_sim matches commands to the state it waits for).

    Attributes
    ----------
    rejects : RejectCounter
        Rejected samples by reason.
    repeats : int
        Repeated samples let through as repeats.
    last_stamp_ns : int or None
        Stamp of the newest accepted sample.
    last_accept_s : float or None
        Wall time [s] at which the last sample (new or repeat) was accepted, as given to :meth:`admit`.
    started : bool
        A second, newer stamp has arrived.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        required: Sequence[str],
        *,
        optional: Sequence[str] = (),
        allow_extra: bool = True,
        bounds: PlausibleBounds | None = None,
        ordered: bool = True,
    ) -> None:
        self.reader = JointStateReader(joint_names, required=required, allow_extra=allow_extra, optional=optional)
        if bounds is not None and not {"position", "velocity"} <= set(self.reader.required):
            raise ValueError("plausibility bounds need position and velocity")
        self.bounds = bounds
        self.ordered = ordered
        self.repeats = 0
        self.last_stamp_ns: int | None = None
        self.last_accept_s: float | None = None
        self.started = False
        self.last_reason = ""

    @property
    def rejects(self) -> RejectCounter:
        return self.reader.rejects

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.reader.joint_names

    @property
    def last_names(self) -> tuple[str, ...]:
        """Joint names of the last message decoded (for logs)."""
        return self.reader.last_names

    def admit(self, data: bytes, now_s: float | None = None) -> Admitted | None:
        """Gate one serialized JointState; ``None`` when it is rejected (counted, reason in :attr:`last_reason`).

        ``now_s`` (wall time [s], e.g. ``time.monotonic()``) dates the acceptance for staleness checks.
        """
        decoded = self.reader.read_raw(data)
        if decoded is None:
            self.last_reason = self.reader.last_reason
            return None
        return self._judge(decoded[0], decoded[1], now_s)

    def admit_message(self, msg: object, stamp_ns: int, now_s: float | None = None) -> Admitted | None:
        """Gate one message object (``name``, ``position``, ... attributes) stamped ``stamp_ns``."""
        fields = self.reader.read(msg)
        if fields is None:
            self.last_reason = self.reader.last_reason
            return None
        return self._judge(stamp_ns, fields, now_s)

    def _judge(self, stamp_ns: int, fields: dict[str, np.ndarray], now_s: float | None) -> Admitted | None:
        if self.bounds is not None and not self.bounds.admits(fields["position"], fields["velocity"]):
            return self._reject("implausible_state")
        last = self.last_stamp_ns
        repeat = False
        if self.ordered and last is not None:
            if stamp_ns < last:
                return self._reject("stamp_not_increasing")
            repeat = stamp_ns == last
        if repeat:
            self.repeats += 1
        else:
            self.started = self.started or last is not None
            self.last_stamp_ns = stamp_ns
        self.last_accept_s = now_s
        return Admitted(stamp_ns, fields, repeat)

    def _reject(self, reason: str) -> None:
        self.reader.rejects[reason] += 1
        self.last_reason = reason
        return None

    def forget_stamp(self) -> None:
        """Take the next sample as new whatever its stamp (after a reset of the source or of the reader)."""
        self.last_stamp_ns = None

    def age_s(self, now_s: float) -> float | None:
        """Wall time [s] since the last accepted sample, or None before the first."""
        return None if self.last_accept_s is None else now_s - self.last_accept_s


@dataclass(frozen=True)
class SupervisionConfig:
    """When the streams a controller depends on count as lost (all wall time).

    Attributes
    ----------
    state_timeout_s : float
        No valid state for this long, once the source has started [s].
    startup_state_timeout_s : float
        The same before the source has started (the larger of the two applies) [s].
    observer_timeout_s : float
        The residuals lag the states without progress for this long, once seen [s].
    observer_max_delay_s : float
        A residual comes this long after its state, although the stream progresses [s]; 0: not judged.
    require_observer : bool
        Whether a lagging observer is a fault.
    require_monitor : bool
        Whether a collision monitor whose liveliness is lost is a fault.
    monitor_grace_s : float
        The monitor's liveliness is judged lost once it has been lost at judged checks (not skipped as self-stalls)
        for this long [s]. A process that stalled may find the lease run out for nothing: the monitor's assertions
        were held back too (in one process they run on the same executor, every 50 ms), and that it is alive
        again reaches the executor only at its next poll of the QoS events (``EVENT_POLL_S``, 50 ms): those two,
        with half as much again of margin.
    self_stall_s : float
        A gap this long between two checks means this process itself was not running: that check
        is skipped, since inputs may be waiting in its queues [s]. The check after a skipped one is
        judged whatever its gap: the executor took what was queued in the round of the skipped check,
        so a process that is late for every check still judges every other one.
    """

    state_timeout_s: float = 0.5
    startup_state_timeout_s: float = 3.0
    observer_timeout_s: float = 0.5
    observer_max_delay_s: float = 0.0
    require_observer: bool = True
    require_monitor: bool = True
    monitor_grace_s: float = 0.15
    self_stall_s: float = 0.1


class StreamSupervisor:
    """Judges, from the gates of the states and of the residuals, whether the inputs are stale.

    Call :meth:`after_state` and :meth:`after_residual` when the gates let a new sample through, and
    :meth:`check` periodically; it returns the reason for a fault, or None.

    Attributes
    ----------
    self_stalls : int
        Checks skipped because this process had not been running (see SupervisionConfig).
    late_checks : int
        Checks judged although they too came after a gap longer than ``self_stall_s`` (the one before was
        skipped).
    residual_delay_s : float or None
        Wall time from the newest residual's state to the residual, both as this process took them [s].
    residual_delay_max_s : float
        The largest of them since the start or the last :meth:`resume` or :meth:`forget_lag` [s].
    """

    #: States whose residual has not come yet, at most (10 s at 1 kHz): without an observer the oldest go.
    PENDING_STATES = 10_000

    def __init__(self, states: StateGate, residuals: StateGate, config: SupervisionConfig) -> None:
        self.states = states
        self.residuals = residuals
        self.config = config
        self.self_stalls = 0
        self.late_checks = 0
        self._last_check_s: float | None = None
        self._skipped_last = False
        # Wall time of the first judged check that found the monitor's liveliness lost, while it stays lost (kept
        # across resume(): a monitor lost while the controller was inactive is still lost when it activates).
        self._monitor_lost_since_s: float | None = None
        # Wall time since which the residual stream has lagged the states without progress.
        self._lag_since_s: float | None = None
        # (stamp [ns], wall time [s]) of the states taken whose residual has not come yet, oldest first.
        self._pending: deque[tuple[int, float]] = deque(maxlen=self.PENDING_STATES)
        self.residual_delay_s: float | None = None
        self.residual_delay_max_s = 0.0

    def after_state(self, now_s: float) -> None:
        state = self.states.last_stamp_ns
        self._pending.append((state, now_s))
        residual = self.residuals.last_stamp_ns
        if residual is not None and self._lag_since_s is None and state > residual:
            self._lag_since_s = now_s

    def after_residual(self, now_s: float) -> None:
        # Progress: caught up with the states, or still behind but moving (restart the clock).
        state = self.states.last_stamp_ns
        residual = self.residuals.last_stamp_ns
        caught_up = state is None or residual >= state
        self._lag_since_s = None if caught_up else now_s
        pending = self._pending
        while pending and pending[0][0] < residual:
            pending.popleft()
        if pending and pending[0][0] == residual:
            self.residual_delay_s = now_s - pending.popleft()[1]
            self.residual_delay_max_s = max(self.residual_delay_max_s, self.residual_delay_s)

    def forget_lag(self) -> None:
        """Start judging the residuals afresh (after a reset)."""
        self._lag_since_s = None
        self._pending.clear()
        self.residual_delay_s = None
        self.residual_delay_max_s = 0.0

    def resume(self) -> None:
        """Start judging afresh after a pause of the checks (a deactivated controller): no lag, no self-stall."""
        self.forget_lag()
        self._last_check_s = None

    def counters(self) -> dict[str, int]:
        """The checks skipped as self-stalls and those judged late, and the residuals' largest delay [ms], for a
        status."""
        return {
            "self_stalls": self.self_stalls,
            "late_checks": self.late_checks,
            "residual_delay_max_ms": round(1e3 * self.residual_delay_max_s),
        }

    def check(self, now_s: float, monitor_lost: bool = False) -> str | None:
        """The reason the inputs count as lost at ``now_s``, or None.

        Parameters
        ----------
        now_s : float
            The check's time [s, wall clock of the ``after_*`` calls].
        monitor_lost : bool
            The collision monitor's liveliness is lost now (it had been seen alive before).

        Returns
        -------
        str or None
            Why the controller must fault, or None (also for a check skipped as a stall of this process).
        """
        last, self._last_check_s = self._last_check_s, now_s
        stalled = last is not None and now_s - last > self.config.self_stall_s
        # Judged once the states have started: nothing is commanded before.
        monitor_lost = monitor_lost and self.config.require_monitor and self.states.started
        if not monitor_lost:
            self._monitor_lost_since_s = None
        if stalled and not self._skipped_last:
            self.self_stalls += 1
            self._skipped_last = True
            return None
        self._skipped_last = False
        late = ""
        if stalled:
            self.late_checks += 1
            late = f"; this process was late too, its checks {now_s - last:.3f} s apart"
        config = self.config
        timeout = config.state_timeout_s
        if not self.states.started:
            timeout = max(timeout, config.startup_state_timeout_s)
        age = self.states.age_s(now_s)
        if age is not None and age > timeout:
            started = "" if self.states.started else " (the source had not started)"
            return f"no valid joint state for {age:.3f} s{started}{late}"
        if monitor_lost:
            if self._monitor_lost_since_s is None:
                self._monitor_lost_since_s = now_s
            if now_s - self._monitor_lost_since_s >= config.monitor_grace_s:
                return f"collision monitor lost (liveliness){late}"
        lag = self._lag_since_s
        if config.require_observer and lag is not None and now_s - lag > config.observer_timeout_s:
            return f"the observer's residuals lag the states by {now_s - lag:.3f} s without progress{late}"
        delay = self.residual_delay_s
        bound = config.observer_max_delay_s
        if config.require_observer and bound > 0 and delay is not None and delay > bound:
            return f"the observer's residuals come {delay:.3f} s after their states{late}"
        return None


#: Other publishers a SourceFollower counts each by its GID; past them, together under ``b""``.
MAX_REFUSED_SOURCES = 8


class SourceFollower:
    """Keeps a stream to one publisher: the first whose message proves valid; the others are refused and counted.

    Use: ``admits(gid)`` before the gate (a refused message must not touch the gate's stamp order); once the
    gate (and whatever else decides validity) has accepted the message, ``adopt(gid)``. ``release()`` lets the
    next valid publisher in (a reset). A message without a GID (``None``: an executor that cannot take it) is
    let through and counted in :attr:`unidentified`, so the follower never stops a stream it cannot judge.

    Attributes
    ----------
    followed : bytes or None
        GID of the followed publisher.
    refused : collections.Counter
        Messages refused, by the GID of their publisher.
    unidentified : int
        Messages that came without a GID.
    """

    def __init__(self) -> None:
        self.followed: bytes | None = None
        self.refused: Counter[bytes] = Counter()
        self.unidentified = 0

    def admits(self, gid: bytes | None) -> bool:
        """Whether a message from ``gid`` may go on to the gate (refusals are counted)."""
        if gid is None:
            self.unidentified += 1
            return True
        if self.followed is None or gid == self.followed:
            return True
        # Counted by GID for the first few, then together (b""): a restarting intruder must not grow the status.
        key = gid if gid in self.refused or len(self.refused) < MAX_REFUSED_SOURCES else b""
        self.refused[key] += 1
        return False

    def adopt(self, gid: bytes | None) -> bool:
        """Follow ``gid`` if no publisher is followed yet (its message was valid); whether it now is followed."""
        if gid is not None and self.followed is None:
            self.followed = gid
            return True
        return False

    def release(self) -> None:
        """Follow the next publisher whose message is valid."""
        self.followed = None

    @property
    def refused_total(self) -> int:
        return sum(self.refused.values())


class NewestOutputs:
    """The outputs of one batch of inputs taken at once, of which only the newest ``limit`` of every ``span`` are
    published.

    A node whose input queue holds several samples when it wakes (it was behind: pre-empted, or slower than its
    input) must still process every sample (an integrator such as the observer needs them all), but
    publishing each output costs more than computing it. Publishing only the newest few of a batch lets it
    catch up within a wake-up or two, so that what it publishes is at most about one batch behind its input
    instead of its queue's depth (1 s at 1 kHz with a queue of 1000). A long batch still lets its newest
    outputs out every ``span`` inputs, so that its readers see the stream progress while it catches up (held
    to the batch's end, a batch of 1000 states left 0.6 s without a residual on a starved observer, and the
    controller faulted on the residuals' lag).

    Parameters
    ----------
    limit : int
        The most outputs published per ``span`` inputs of a batch (≥ 1); the older ones are dropped and counted
        in :attr:`skipped`.
    span : int
        Inputs after which :meth:`add` lets the held outputs out (≥ ``limit``).
    """

    def __init__(self, limit: int, span: int) -> None:
        if limit < 1:
            raise ValueError(f"limit must be at least 1, got {limit}")
        if span < limit:
            raise ValueError(f"span must be at least the limit {limit}, got {span}")
        self._held: deque[object] = deque(maxlen=limit)
        self._span = span
        self._added = 0  # inputs since the held outputs were last let out
        self.skipped = 0

    def add(self, output: object) -> Sequence[object]:
        """One output, in input order; returns the outputs to publish now (oldest first; empty until ``span``
        inputs since the last ones)."""
        if len(self._held) == self._held.maxlen:
            self.skipped += 1
        self._held.append(output)
        self._added += 1
        return self.take() if self._added >= self._span else ()

    def take(self) -> list[object]:
        """At the batch's end: the newest held outputs (at most ``limit``), oldest first."""
        held = list(self._held)
        self._held.clear()
        self._added = 0
        return held
