"""lwr_sim's stepping policy, ROS-free: when the simulated robot steps, with which command, and what it publishes.

The node hands every valid ``/torque_command`` and every tick of its timers to a :class:`Stepper`,
and publishes the :class:`Sample` lists it returns on ``/joint_states``. Everything that decides
the simulation's course is here, testable without DDS: lockstep or real-time stepping, the stamp
a lockstep command must carry, the command deadline, the watchdog, the pause, the joint-speed
safety stop, fault injection on the published states, and the loop-latency record.

Lockstep (deterministic, whatever the machine's load)
-----------------------------------------------------
After publishing state k the simulator waits for the command stamped with state k's time and steps
as soon as it arrives. It never steps without that command because a wall-clock timer ran out,
with two exceptions that do not depend on timing:

* a state that no valid controller can answer was not delivered: it was dropped, held back for
  reordering, or corrupted with NaN by the fault injection. The simulator knows it, so it steps on at
  once without a command (a *missed* step: the watchdog counts it in simulated time);
* the commander is lost: no command for ``command_timeout_s`` of wall time (a generous deadline,
  2 s by default, far beyond any scheduling stall). That is an error, logged and counted: from then on
  the simulator runs at ``rate_hz`` of wall time without commands (every such step *late* and
  missed; the watchdog holds the arm, as the hardware's would) until a command for one of its
  recent states arrives, and lockstep resumes. A study whose run shows a late step is not a reproduction.

Real time
---------
A wall-clock tick at ``rate_hz`` publishes the next state. The first valid command for the newest
published state is stepped with as soon as it arrives, and the state that step gives waits for the
tick, so that the tick's publication, which the controller waits for, does not wait behind the physics;
commands that come after it for the same or an older state are superseded. Without such a command the
tick steps with the newest one that came (late: its stamp is not the newest state's), or without one
(missed and late; the last command holds). Between the early step and the tick the world is one step
ahead of the published state: a push, a parameter change or a lowered ``pause_at_s`` that comes in
that window acts one step later than at the tick, and a reset publishes the early step's state first.

Commands without a stamp (``stamped_commands`` False: ros2_control's Float64MultiArray) need real
time: nothing tells which state such a command answers, so a tick with a new command counts as on
time, one without as missed and late, and no latency is recorded. With ``keep_last_command`` (what a
ros2_control forward command controller does) the last command is applied for ever when commands
stop: the watchdog never holds the robot.

Both modes: nothing moves before the first valid command arrives and at least ``min_subscribers``
readers of ``/joint_states`` are matched; until then state 0 is published again every
``REPUBLISH_S``. The watchdog holds the robot (brakes-like) after ``watchdog_timeout_s`` of
simulated time without a valid command; the next valid command releases it. Above
``velocity_stop_factor`` × a joint's speed limit the brakes engage until :meth:`Stepper.reset`.
At ``pause_at_s`` the simulator stops and publishes its last state again every ``REPUBLISH_S``.

Latency
-------
For every published state the wall time until its command arrives is recorded, late arrivals
included. A state whose command never arrives (a missed step in real time, a lost commander) counts
as :data:`NEVER`, i.e. more than any period, in the statistics and the histogram. Unstamped commands
give no latency at all (none names its state).
"""

from __future__ import annotations

import bisect
import math
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sim_bridge.faults import FaultInjector, Sample

if TYPE_CHECKING:  # the world imports PyBullet; the policy only calls it
    from sim_bridge.world import LwrWorld, SimState

__all__ = [
    "LATENCY_BINS_US",
    "NEVER",
    "REPUBLISH_S",
    "LatencyRecord",
    "Output",
    "Stepper",
    "StepperConfig",
]

#: While waiting to start or paused, the last state is published again this often [s, wall time].
REPUBLISH_S = 0.05
#: The latency of a state whose command never arrived.
NEVER = math.inf
#: A free-running lockstep takes a command for one of this many newest states as its commander's return.
RECENT_STEPS = 100
#: Upper edges of the latency histogram's bins [µs]; the last bin holds everything above, NEVER included.
LATENCY_BINS_US = (100, 200, 300, 400, 500, 750, 1000, 2000, 5000, 10000)
#: Fine bins of the latency statistics per factor e (about 1 % wide), and their number: below 1 µs, up to
#: about 1000 s, above, and NEVER (the last, so that its count is the NEVER count).
_FINE_PER_E = 100.0
_FINE_BINS = int(math.log(1e9) * _FINE_PER_E) + 4


@dataclass(frozen=True)
class StepperConfig:
    """How the simulator steps (see the module docstring).

    Attributes
    ----------
    lockstep : bool
        Lockstep (True) or real time.
    rate_hz : float
        Simulation rate [Hz]; the real-time tick, and the free-run rate of a lockstep without commander.
    command_timeout_s : float
        Lockstep: wall time without the command for the newest state after which the commander counts
        as lost [s].
    watchdog_timeout_s : float
        Simulated time without a valid command after which the robot is held [s].
    velocity_stop_factor : float
        Safety stop above this × the joint speed limits; 0 = off.
    pause_at_s : float
        Simulated time at which to stop stepping [s]; negative = never.
    min_subscribers : int
        Readers of /joint_states to wait for before the first step.
    keep_last_command : bool
        Apply the last valid command for ever when commands stop (ros2_control's forward command
        controller): no watchdog hold. A reset still starts from zero torque.
    stamped_commands : bool
        Commands carry the stamp of the state they answer (a JointState). Without (a Float64MultiArray)
        lockstep is impossible, no latency is recorded and a tick with a new command is on time.

    Raises
    ------
    ValueError
        For lockstep without stamped commands.
    """

    lockstep: bool = True
    rate_hz: float = 1000.0
    command_timeout_s: float = 2.0
    watchdog_timeout_s: float = 0.005
    velocity_stop_factor: float = 1.2
    pause_at_s: float = -1.0
    min_subscribers: int = 0
    keep_last_command: bool = False
    stamped_commands: bool = True

    def __post_init__(self) -> None:
        if self.lockstep and not self.stamped_commands:
            raise ValueError("lockstep needs stamped commands: without a stamp no command says which state it answers")


@dataclass
class Output:
    """What the node publishes after a step or a re-publication.

    Attributes
    ----------
    state : SimState
        The robot (ground truth: /sim/external_torque, /sim/contact_force, /clock).
    samples : list of Sample
        The /joint_states to publish, in order (after fault injection; possibly none).
    stepped : bool
        A new step (False: the last state published again while waiting to start or paused).
    """

    state: SimState
    samples: list[Sample]
    stepped: bool


class LatencyRecord:
    """Wall time from the publication of each state to the arrival of its command, for every state.

    The statistics cover the newest ``capacity`` latencies. Their histogram and fine-bin counts (NEVER has a bin
    of its own) are kept up to date as each latency is recorded, so that :meth:`summary`, which lwr_sim's status
    calls up to 20 times a second in a run, needs a few vectorised passes over the kept latencies in the loop's
    thread instead of two percentiles and a histogram (at the full capacity 0.28 ms in a tight loop, against 3.9
    to 4.9 ms). Its median and p99 are exact order statistics: each latency also carries the index of a fine bin
    (about 1 % wide), the bins' counts say which bin holds the wanted rank, and only that bin's latencies are
    partitioned.
    Latencies are never negative or NaN (both ends of one come from one monotonic clock).

    Parameters
    ----------
    capacity : int
        Latencies kept for the statistics (the newest).
    pending_limit : int
        States awaiting their command (a late command still counts while its state is among them); an
        older one is recorded as :data:`NEVER`.
    """

    def __init__(self, capacity: int = 1 << 17, pending_limit: int = 64) -> None:
        self._values_ns = np.zeros(capacity, dtype=np.float64)
        self._fine_of = np.zeros(capacity, dtype=np.int16)  # each kept latency's fine bin
        self._fine_counts = np.zeros(_FINE_BINS, dtype=np.int64)
        self._histogram = [0] * (len(LATENCY_BINS_US) + 1)
        self.count = 0
        self._pending: OrderedDict[int, int] = OrderedDict()
        self._pending_limit = pending_limit

    def published(self, stamp_ns: int, now_ns: int) -> None:
        if stamp_ns in self._pending:
            return  # a re-publication: the first publication starts the clock
        self._pending[stamp_ns] = now_ns
        while len(self._pending) > self._pending_limit:
            self._pending.popitem(last=False)
            self._add(NEVER)

    def arrived(self, stamp_ns: int, now_ns: int) -> None:
        sent = self._pending.pop(stamp_ns, None)
        if sent is not None:
            self._add(float(now_ns - sent))

    def forget(self) -> None:
        """Drop the pending states without recording them (a reset, a pause)."""
        self._pending.clear()

    def _add(self, value_ns: float) -> None:
        slot = self.count % self._values_ns.size
        fine = _fine_bin(value_ns)
        if self.count >= self._values_ns.size:  # the oldest kept latency leaves the statistics
            self._count(float(self._values_ns[slot]), int(self._fine_of[slot]), -1)
        self._values_ns[slot] = value_ns
        self._fine_of[slot] = fine
        self._count(value_ns, fine, 1)
        self.count += 1

    def _count(self, value_ns: float, fine: int, change: int) -> None:
        self._fine_counts[fine] += change
        # The bins their labels name: (last edge, edge], the last above LATENCY_BINS_US[-1], NEVER included.
        self._histogram[bisect.bisect_left(LATENCY_BINS_US, value_ns * 1e-3)] += change

    def samples_us(self) -> np.ndarray:
        """The recorded latencies [µs] (NEVER as inf)."""
        return self._values_ns[: min(self.count, self._values_ns.size)] * 1e-3

    def _order_statistic_us(self, rank: int, cumulative: np.ndarray, kept: int) -> float:
        """The ``rank``-th smallest kept latency [µs] (0-based): partitions only the fine bin that holds it."""
        fine = int(np.searchsorted(cumulative, rank, side="right"))
        below = int(cumulative[fine - 1]) if fine else 0
        members = self._values_ns[:kept][self._fine_of[:kept] == fine]
        return float(np.partition(members, rank - below)[rank - below]) * 1e-3

    def summary(self, period_s: float) -> dict[str, object]:
        """Statistics: samples, median and p99 [µs] (inf when the command never came), the fraction
        longer than ``period_s``, the fraction that never came, and the histogram over LATENCY_BINS_US."""
        kept = min(self.count, self._values_ns.size)
        if kept == 0:
            return {"samples": 0}
        cumulative = np.cumsum(self._fine_counts)
        edges = (*LATENCY_BINS_US, math.inf)
        return {
            "samples": int(self.count),
            # Order statistics at the ranks of np.percentile(..., method="nearest"), not interpolations: a NEVER
            # (inf) sample must not turn them into NaN.
            "median_us": self._order_statistic_us(round((kept - 1) * 0.5), cumulative, kept),
            "p99_us": self._order_statistic_us(round((kept - 1) * 0.99), cumulative, kept),
            "over_period_fraction": float(np.count_nonzero(self.samples_us() > period_s * 1e6)) / kept,
            "never_fraction": int(self._fine_counts[_FINE_BINS - 1]) / kept,
            "histogram_us": {
                f"<={edge:g}" if math.isfinite(edge) else f">{LATENCY_BINS_US[-1]}": count
                for edge, count in zip(edges, self._histogram, strict=True)
            },
        }


def _fine_bin(value_ns: float) -> int:
    """The fine bin of a latency [ns]: below 1 µs, then about 1 % wide up to about 1000 s, above, and NEVER.

    Monotone in ``value_ns`` (tested at every bin's lower edge), which is all that the order statistics need.
    """
    if value_ns == NEVER:
        return _FINE_BINS - 1
    if not value_ns >= 1e3:
        return 0
    return min(1 + int(math.log(value_ns * 1e-3) * _FINE_PER_E), _FINE_BINS - 2)


class Stepper:
    """The stepping policy around one :class:`~sim_bridge.world.LwrWorld` (see the module docstring).

    Parameters
    ----------
    world : LwrWorld
        The simulated robot (stepped, braked and reset here).
    config : StepperConfig
        The policy; may be replaced with :meth:`reconfigure` while it runs.
    faults : FaultInjector
        What happens to the published states.
    log : callable, optional
        ``log(level, text)`` for the events an operator must see (levels "info", "warning", "error").
    clock_ns : callable
        Wall clock [ns] (monotonic).

    Attributes
    ----------
    steps, late, missed, watchdog_trips, safety_stops, numerical_resets, commander_losses : int
        Counters: steps taken; steps without their command for a timing reason (real time, or a lost
        commander in lockstep); steps without a command; watchdog holds; speed stops; restarts after a
        non-finite state; lockstep deadlines passed.
    """

    def __init__(
        self,
        world: LwrWorld,
        config: StepperConfig,
        faults: FaultInjector,
        log: Callable[[str, str], None] | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.world = world
        self.faults = faults
        self._log = log or (lambda level, text: None)
        self._clock_ns = clock_ns
        self.latency = LatencyRecord()
        self.steps = 0
        self.late = 0
        self.missed = 0
        self.watchdog_trips = 0
        self.safety_stops = 0
        self.numerical_resets = 0
        self.commander_losses = 0
        self.started = False
        self.paused = False
        self.free_running = False
        self.safety_stop_ns: int | None = None
        self.hold_since_ns: int | None = None
        self.last_valid_ns: int | None = None
        self.expected_ns: int | None = None
        self.last_published_ns = -1
        self._last_cmd = np.zeros(world.n)
        self._steps_without_cmd = 0
        self._pending: tuple[int | None, np.ndarray] | None = None
        #: Real time: the state stepped to on an on-time command, published at the next tick.
        self._prepared: SimState | None = None
        self._waiting_since_ns = 0
        self._last_republish_ns = 0
        self._next_tick_ns = 0
        self.wall_start_ns = clock_ns()
        self.paused_wall_ns: int | None = None
        self.sim_start_ns = 0
        #: Where a diverged simulation restarts [rad] (the node keeps it at its q0 parameter).
        self.q0 = np.array(world.q0)
        self.reconfigure(config)

    def reconfigure(self, config: StepperConfig) -> None:
        """Use ``config`` from now on (the mode and the kind of commands cannot change while running)."""
        old = getattr(self, "config", None)
        fixed = ("lockstep", "keep_last_command", "stamped_commands")
        if old is not None and any(getattr(config, name) != getattr(old, name) for name in fixed):
            raise ValueError("the stepping mode and the kind of commands cannot change at run time")
        self.config = config
        self._dt_ns = self.world.step_ns  # the states' own step: the ticks and the stamps never part
        self._watchdog_steps = max(1, math.ceil(config.watchdog_timeout_s * config.rate_hz - 1e-9))
        self._speed_limit = config.velocity_stop_factor * np.asarray(self.world.model.velocity_limit)
        self._pause_ns = round(config.pause_at_s * 1e9) if config.pause_at_s >= 0.0 else None

    # ------------------------------------------------------------------ what the node calls
    def first_output(self) -> Output:
        """State 0, to publish once the node is up (not faulted: it is the one every reader must get)."""
        return self._publish(self.world.state, stepped=False)

    def on_command(self, stamp_ns: int | None, tau: np.ndarray, readers: int) -> tuple[list[Output], str | None]:
        """A valid command arrived (``readers``: matched readers of /joint_states).

        ``stamp_ns`` is the stamp of the state it answers, None for an unstamped command (real time only).

        Returns
        -------
        (outputs, refusal)
            What to publish now (possibly nothing), and why the command was not used (``stale``:
            stamped for another state than the one lockstep waits for), else None.
        """
        now = self._clock_ns()
        if stamp_ns is not None:
            self.latency.arrived(stamp_ns, now)
        if self.config.lockstep:
            if self.free_running and self._recent(stamp_ns):
                # The commander is back, answering the free run's states. Lockstep again: a command for the newest
                # state steps at once; one for an older state holds, and lockstep waits for the newest's.
                self.free_running = False
                self._log("info", "commands are back: lockstep again")
                if stamp_ns != self.expected_ns:
                    self._accept(tau, stamp_ns)
                    self._waiting_since_ns = now
                    return [], None
            if self.expected_ns is None or stamp_ns != self.expected_ns:
                return [], "stale"
            if not self._begin(readers, now):
                return [], None
            return self._advance_answering(tau, stamp_ns, now), None
        self._pending = (stamp_ns, tau)
        if self._begin(readers, now) and self._steps_early(stamp_ns):
            self._pending = None
            self._prepared = self._step(tau, stamp_ns, late=False)
        return [], None

    def _steps_early(self, stamp_ns: int | None) -> bool:
        """Real time: whether a command is stepped with on arrival (it answers the newest state, none was yet)."""
        return (
            stamp_ns is not None
            and stamp_ns == self.last_published_ns
            and self._prepared is None
            and not self.paused
            and not self._pause_ns_reached()
        )

    def on_timer(self) -> list[Output]:
        """A tick of the node's timer (at least every REPUBLISH_S, and at rate_hz in real time or free run)."""
        now = self._clock_ns()
        # While waiting to start or held by the pause: the last state again, for late joiners and so that the
        # controller answers it; nothing is waited for meanwhile, so the command deadline starts at the resume.
        if not self.started or self._held_by_pause():
            self._waiting_since_ns = now
            return self._republish(now)
        if not self.config.lockstep:
            return self._realtime_ticks(now)
        if self.free_running:
            return self._free_run(now)
        if self.expected_ns is None:
            return self._advance_answering(None, None, now)  # still nothing answerable published
        out: list[Output] = []
        if self.paused:
            # Resumed, not stepped yet: the held state's command may have come (and been held) before the
            # resume, so the state goes out again, to be answered again.
            out = self._republish(now)
        if now - self._waiting_since_ns > self.config.command_timeout_s * 1e9:
            self.commander_losses += 1
            self.free_running = True
            self._next_tick_ns = now
            self._log(
                "error",
                f"lockstep: no command for the state at t = {self.world.t:.4f} s within "
                f"{self.config.command_timeout_s:g} s of wall time: the commander is lost; running at rate_hz without "
                "commands (the watchdog holds) until one arrives",
            )
            return out + self._free_run(now)
        return out

    def resume(self) -> list[Output]:
        """After a configuration change: if it released the pause, the held state again now, not at the next tick.

        In lockstep the run goes on with the command for that state; without this it would wait up to
        ``REPUBLISH_S`` of wall time for the timer.
        """
        if not (self.started and self.paused and not self._held_by_pause()):
            return []
        self._last_republish_ns = -math.inf
        return self.on_timer()

    def needs_fast_timer(self) -> bool:
        """Whether the node's timer must tick at rate_hz now (real time or a lockstep free run)."""
        return self.started and not self._held_by_pause() and (not self.config.lockstep or self.free_running)

    def _held_by_pause(self) -> bool:
        """Paused, and pause_at_s still says so (a later pause_at_s set at run time resumes the run)."""
        return self.paused and self._pause_ns_reached()

    def reset(self, q0: np.ndarray) -> list[Output]:
        """The robot back at rest at ``q0``; releases holds and the safety stop.

        Returns what to publish: in real time the state of a step taken early and not yet published (so that
        every step taken is published, in order), then the reset state.
        """
        prepared, self._prepared = self._prepared, None
        out = [] if prepared is None else [self._publish(prepared, stepped=True)]
        self.safety_stop_ns = None
        state = self.world.reset(q0, keep_time=self.started)
        self._last_cmd = np.zeros(self.world.n)
        self._pending = None
        self._steps_without_cmd = 0
        self.hold_since_ns = None
        self.latency.forget()
        self._waiting_since_ns = self._clock_ns()
        return [*out, self._publish(state, stepped=True)]

    # ------------------------------------------------------------------ stepping
    def _begin(self, readers: int, now: int) -> bool:
        """Start on the first valid command, once enough readers of /joint_states are matched."""
        if self.started:
            return True
        if readers < self.config.min_subscribers:
            return False
        self.started = True
        self.wall_start_ns = now
        self.sim_start_ns = self.world.t_ns
        self._log("info", "first valid command: running")
        return True

    def _republish(self, now: int) -> list[Output]:
        if now - self._last_republish_ns < REPUBLISH_S * 1e9:
            return []
        self._last_republish_ns = now
        return [self._publish(self.world.state, stepped=False)]

    def _realtime_ticks(self, now: int) -> list[Output]:
        out: list[Output] = []
        if now < self._next_tick_ns:
            return out
        pending, self._pending = self._pending, None
        prepared, self._prepared = self._prepared, None
        if prepared is not None:
            out = [self._publish(prepared, stepped=True)]  # stepped when its command came: on time
        elif pending is None:
            out = self._advance(None, None, late=True)
        else:
            stamp, tau = pending
            # Unstamped: a new command at the tick is all that can be known, so it is on time.
            out = self._advance(tau, stamp, late=stamp is not None and stamp != self.last_published_ns)
        # One step per tick: a starved process catches up in simulated time only as fast as it steps.
        self._next_tick_ns = max(self._next_tick_ns + self._dt_ns, now - self._dt_ns)
        return out

    def _free_run(self, now: int) -> list[Output]:
        out: list[Output] = []
        while now >= self._next_tick_ns and self.free_running and not self.paused:
            out += self._advance(None, None, late=True)
            self._next_tick_ns += self._dt_ns
        return out

    def _advance_answering(self, tau: np.ndarray | None, stamp: int | None, now: int) -> list[Output]:
        """Step with ``tau``, then on without a command while nothing answerable was published.

        At most one second of simulated time per call: with every state dropped the timer goes on from here.
        """
        out = self._advance(tau, stamp, late=False) if tau is not None else []
        for _ in range(round(self.config.rate_hz)):
            if self.expected_ns is not None or self.paused:
                break
            out += self._advance(None, None, late=False)
        self._waiting_since_ns = now
        return out

    def _pause_ns_reached(self) -> bool:
        return self._pause_ns is not None and self.world.t_ns >= self._pause_ns

    def _advance(self, tau: np.ndarray | None, stamp: int | None, late: bool) -> list[Output]:
        """One step with a valid command ``tau`` (stamped ``stamp``), or without one (``None``), and its output."""
        state = self._step(tau, stamp, late)
        return [] if state is None else [self._publish(state, stepped=True)]

    def _step(self, tau: np.ndarray | None, stamp: int | None, late: bool) -> SimState | None:
        """One step of the world, as :meth:`_advance`; None when the pause holds it (nothing stepped)."""
        world = self.world
        if self._pause_ns_reached():
            if not self.paused:
                self.paused = True
                self.paused_wall_ns = self._clock_ns()
                self.latency.forget()
                self._log("info", f"paused at t = {world.t:.4f} s (pause_at_s)")
            return None
        if self.paused:
            # Resumed (pause_at_s moved on): the wall time spent paused is not part of the real-time factor.
            self.paused = False
            self.wall_start_ns += self._clock_ns() - self.paused_wall_ns
            self.paused_wall_ns = None
            self._log("info", f"resumed at t = {world.t:.4f} s")
        if tau is not None:
            self._accept(tau, stamp)
        else:
            self.missed += 1
            self._steps_without_cmd += 1
            # keep_last_command: the last command goes on acting (world.step below), as on ros2_control.
            watchdog = not self.config.keep_last_command
            if watchdog and not world.braked and self._steps_without_cmd >= self._watchdog_steps:
                world.brake(True)
                self.watchdog_trips += 1
                self.hold_since_ns = world.t_ns
                self._log(
                    "warning",
                    f"watchdog: no valid /torque_command for {self._steps_without_cmd * self._dt_ns * 1e-9:.4f} s "
                    f"of simulated time; holding the robot at t = {world.t:.4f} s",
                )
        if late:
            self.late += 1
        state = world.step(self._last_cmd)
        self.steps += 1
        self._check_speed(state)
        if not (np.isfinite(state.q_true).all() and np.isfinite(state.dq_true).all()):
            # Should never happen; if PyBullet ever diverges, start over instead of publishing garbage.
            self.numerical_resets += 1
            self._log("error", "the simulation diverged (non-finite state); resetting the robot to q0")
            state = world.reset(self.q0, keep_time=True)
            self._last_cmd = np.zeros(world.n)
        stall = self.faults.stall_seconds(state.t_ns) if self.faults.config.stall_ms > 0.0 else 0.0
        if stall > 0.0:
            self._log("warning", f"fault injection: stalling {stall * 1e3:.0f} ms at t = {state.t:.4f} s")
            time.sleep(stall)
        return state

    def _accept(self, tau: np.ndarray, stamp: int | None) -> None:
        """A valid command holds from now on; it releases the watchdog's hold (not a safety stop).

        :attr:`last_valid_ns` becomes its stamp, or for an unstamped command the simulated time it starts acting.
        """
        world = self.world
        self._last_cmd = tau
        self.last_valid_ns = stamp if stamp is not None else world.t_ns
        self._steps_without_cmd = 0
        if world.braked and self.safety_stop_ns is None:
            world.brake(False)
            held = (world.t_ns - self.hold_since_ns) * 1e-9 if self.hold_since_ns is not None else 0.0
            self.hold_since_ns = None
            self._log("info", f"valid commands are back after {held:.3f} s of hold: torque mode")

    def _recent(self, stamp_ns: int) -> bool:
        """Whether a stamp is one of the last RECENT_STEPS states published."""
        return self.last_published_ns - RECENT_STEPS * self._dt_ns <= stamp_ns <= self.last_published_ns

    def _check_speed(self, state: SimState) -> None:
        if self.config.velocity_stop_factor <= 0.0 or self.safety_stop_ns is not None:
            return
        if (np.abs(state.dq_true) > self._speed_limit).any():
            ratio = np.abs(state.dq_true) / np.asarray(self.world.model.velocity_limit)
            joint = int(np.argmax(ratio))
            self.safety_stop_ns = state.t_ns
            self.safety_stops += 1
            self.world.brake(True)
            self._log(
                "error",
                f"safety stop at t = {state.t:.4f} s: {self.world.joint_names[joint]} at {state.dq_true[joint]:+.2f} "
                f"rad/s, {ratio[joint]:.2f} × its limit; brakes on until ~/reset",
            )

    def _publish(self, state: SimState, stepped: bool) -> Output:
        """What to publish for ``state``; sets the stamp lockstep waits for (None: nothing answerable)."""
        sample = Sample(state.t_ns, state.q, state.dq, state.tau_measured)
        samples = self.faults.process(sample) if stepped and self.faults.enabled else [sample]
        now = self._clock_ns()
        answerable = None
        for s in samples:
            self.last_published_ns = max(self.last_published_ns, s.t_ns)
            if _answerable(s):
                answerable = s.t_ns if answerable is None else max(answerable, s.t_ns)
        self.expected_ns = answerable
        if answerable is not None and stepped and self.config.stamped_commands:
            # Re-publications are not loop cycles; an unstamped command names no state to time.
            self.latency.published(answerable, now)
        return Output(state, samples, stepped)

    # ------------------------------------------------------------------ reporting
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second since the start (the wall clock stops while paused)."""
        if not self.started:
            return 0.0
        wall = ((self.paused_wall_ns or self._clock_ns()) - self.wall_start_ns) * 1e-9
        sim = (self.world.t_ns - self.sim_start_ns) * 1e-9
        return sim / wall if wall > 0 else 0.0


def _answerable(sample: Sample) -> bool:
    """Whether a valid controller can answer this state (the NaN corruption makes it unreadable)."""
    return bool(np.isfinite(sample.position).all() and np.isfinite(sample.velocity).all())
