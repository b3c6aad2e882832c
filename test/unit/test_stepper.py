"""lwr_sim's stepping policy (sim_bridge.stepper), without DDS or PyBullet: a fake world and a fake wall clock.

The policy decides what the simulation does; the clock only decides when. So every test drives the
wall clock by hand, and the lockstep tests check that the course of the run (what is stepped with which
command, the counters) does not depend on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from sim_bridge.faults import FaultConfig, FaultInjector
from sim_bridge.stepper import NEVER, REPUBLISH_S, Stepper, StepperConfig

N = 7
DT_NS = 1_000_000


@dataclass
class FakeState:
    t_ns: int
    q: np.ndarray
    dq: np.ndarray
    tau_measured: np.ndarray
    q_true: np.ndarray
    dq_true: np.ndarray

    @property
    def t(self) -> float:
        return self.t_ns * 1e-9


class FakeModel:
    velocity_limit = np.full(N, 2.0)


class FakeWorld:
    """Steps t by 1 ms; q̇ = the command (so a test chooses the speed); records every command applied."""

    n = N
    step_ns = DT_NS
    model = FakeModel()
    joint_names = tuple(f"j{i}" for i in range(N))

    def __init__(self) -> None:
        self.q0 = np.zeros(N)
        self.braked = False
        self.applied: list[np.ndarray | None] = []
        self.state = self._state(0, np.zeros(N))

    def _state(self, t_ns: int, dq: np.ndarray) -> FakeState:
        return FakeState(t_ns, np.full(N, t_ns * 1e-9), dq, np.zeros(N), np.full(N, t_ns * 1e-9), dq)

    @property
    def t_ns(self) -> int:
        return self.state.t_ns

    @property
    def t(self) -> float:
        return self.state.t

    def brake(self, on: bool) -> None:
        self.braked = on

    def step(self, tau: np.ndarray) -> FakeState:
        self.applied.append(None if self.braked else np.array(tau))
        dq = np.zeros(N) if self.braked else np.array(tau, dtype=float)
        self.state = self._state(self.state.t_ns + DT_NS, dq)
        return self.state

    def reset(self, q0, keep_time: bool = False) -> FakeState:
        self.braked = False
        self.state = self._state(self.state.t_ns + DT_NS if keep_time else 0, np.zeros(N))
        return self.state


class Clock:
    def __init__(self) -> None:
        self.ns = 10**12

    def __call__(self) -> int:
        return self.ns

    def advance(self, seconds: float) -> None:
        self.ns += round(seconds * 1e9)


def make(faults: FaultConfig | None = None, **config) -> tuple[Stepper, FakeWorld, Clock, list[tuple[str, str]]]:
    world, clock, log = FakeWorld(), Clock(), []
    stepper = Stepper(
        world,
        StepperConfig(**config),
        FaultInjector(faults or FaultConfig()),
        log=lambda level, text: log.append((level, text)),
        clock_ns=clock,
    )
    stepper.first_output()
    return stepper, world, clock, log


def command(value: float = 0.0) -> np.ndarray:
    return np.full(N, value)


def answer(stepper: Stepper, clock: Clock, value: float = 0.0, delay_s: float = 2e-4) -> list:
    """The controller's answer to the newest state, ``delay_s`` after it was published."""
    clock.advance(delay_s)
    assert stepper.expected_ns is not None, "nothing answerable was published"
    outputs, refusal = stepper.on_command(stepper.expected_ns, command(value), readers=3)
    assert refusal is None
    return outputs


def test_lockstep_steps_only_on_the_command_for_its_state() -> None:
    stepper, world, clock, _ = make()
    assert stepper.on_command(5 * DT_NS, command(), 3) == ([], "stale")  # not the state it waits for
    assert world.applied == []
    for k in range(10):
        outputs = answer(stepper, clock, value=0.1 * k)
        assert [o.state.t_ns for o in outputs] == [(k + 1) * DT_NS]
        clock.advance(0.3)  # any pause of the controller: lockstep waits (well under the 2 s deadline)
        assert stepper.on_timer() == []
    assert stepper.steps == 10 and stepper.late == 0 and stepper.missed == 0
    np.testing.assert_array_equal(np.array(world.applied)[:, 0], 0.1 * np.arange(10))


def test_nothing_moves_before_the_readers_are_matched() -> None:
    stepper, _, clock, _ = make(min_subscribers=3)
    outputs, refusal = stepper.on_command(0, command(), readers=2)
    assert (outputs, refusal, stepper.started) == ([], None, False)
    clock.advance(REPUBLISH_S)
    (again,) = stepper.on_timer()
    assert not again.stepped and again.state.t_ns == 0  # state 0 published again for late joiners
    outputs, _ = stepper.on_command(0, command(), readers=3)
    assert stepper.started and [o.state.t_ns for o in outputs] == [DT_NS]


def _drop_run(jitter: np.random.Generator | None) -> tuple:
    """A lockstep run with 30 % of the states dropped; the controller answers what arrives, with jitter."""
    stepper, world, clock, _ = make(FaultConfig(drop_probability=0.3, seed=4))
    published = []
    while stepper.world.t_ns < 300 * DT_NS:
        delay = 1e-4 if jitter is None else float(jitter.uniform(0, 0.5))  # up to 0.5 s of scheduling stall
        outputs = answer(stepper, clock, value=stepper.world.t_ns * 1e-9, delay_s=delay)
        published += [s.t_ns for o in outputs for s in o.samples]
        clock.advance(0.0 if jitter is None else float(jitter.uniform(0, 0.2)))
        for o in stepper.on_timer():
            published += [s.t_ns for s in o.samples]
    counters = (stepper.steps, stepper.late, stepper.missed, stepper.watchdog_trips, stepper.commander_losses)
    return counters, published, [None if a is None else a[0] for a in world.applied]


def test_dropped_states_are_stepped_over_at_once_whatever_the_load() -> None:
    """A dropped state cannot be answered: lockstep steps on without waiting (missed, not late), and the
    run is the same with an idle controller and one that stalls up to 0.5 s per state."""
    quiet = _drop_run(None)
    loaded = _drop_run(np.random.default_rng(1))
    assert quiet == loaded
    (steps, late, missed, _trips, losses), published, _applied = quiet
    assert late == 0 and losses == 0
    assert 0.2 * steps < missed < 0.4 * steps
    assert len(published) == steps - missed  # every state not dropped was published once, and answered


def test_the_watchdog_counts_missed_steps_in_simulated_time() -> None:
    """Five consecutive states lost (5 ms at 1 kHz, the default watchdog_timeout_s) hold the robot; the next
    valid command releases it. Driven from the injected fault, not from a wall-clock timeout."""
    stepper, world, clock, _ = make()
    answer(stepper, clock)
    stepper.faults.configure(FaultConfig(drop_probability=1.0))
    clock.advance(1e-4)
    stepper.on_command(stepper.expected_ns, command(), 3)  # the last answerable state: stepped, then 1 s dropped
    assert stepper.watchdog_trips == 1 and world.braked
    assert stepper.missed == 1000  # at most one second of simulated time per call
    stepper.faults.configure(FaultConfig())
    clock.advance(REPUBLISH_S)
    stepper.on_timer()  # nothing answerable pending: it goes on stepping until a state is published
    answer(stepper, clock)
    assert not world.braked and stepper.watchdog_trips == 1 and stepper.late == 0


def test_nan_corrupted_states_are_not_waited_for() -> None:
    """A state with NaN cannot be answered: stepped over at once (one second of them per call), never late."""
    stepper, world, clock, _ = make(FaultConfig(corrupt_probability=1.0, corrupt_kind="nan"))
    answer(stepper, clock)  # state 0 is published clean; every later one is corrupted
    assert stepper.expected_ns is None
    assert (stepper.steps, stepper.missed, stepper.late) == (1001, 1000, 0)
    assert world.t_ns == 1001 * DT_NS


def test_a_lost_commander_is_an_error_then_free_run_then_lockstep_again() -> None:
    stepper, world, clock, log = make(command_timeout_s=2.0)
    answer(stepper, clock)
    clock.advance(1.9)
    assert stepper.on_timer() == [] and not stepper.free_running  # a long stall is not a lost commander
    clock.advance(0.2)
    stepper.on_timer()
    assert stepper.free_running and stepper.commander_losses == 1
    assert any(level == "error" and "commander is lost" in text for level, text in log)
    assert stepper.needs_fast_timer()
    clock.advance(0.010)
    outputs = stepper.on_timer()
    assert len(outputs) == 10  # 10 ms of wall time at 1 kHz, without commands
    assert stepper.late == stepper.missed == 11 and world.braked  # the watchdog held the robot
    answer(stepper, clock)
    assert not stepper.free_running and not world.braked and not stepper.needs_fast_timer()


def test_a_commander_that_answers_behind_the_free_run_ends_it() -> None:
    """The free run publishes a state every 1 ms; a returning controller answers each a little later. Its
    answer to a recent (not the newest) state ends the free run; the newest state's command steps again."""
    stepper, world, clock, _ = make(command_timeout_s=2.0)
    answer(stepper, clock)
    clock.advance(2.1)
    stepper.on_timer()
    clock.advance(0.010)
    stepper.on_timer()
    assert stepper.free_running
    behind = stepper.last_published_ns - 3 * DT_NS
    outputs, refusal = stepper.on_command(behind, command(0.5), 3)
    assert (outputs, refusal) == ([], None) and not stepper.free_running and not world.braked
    steps = stepper.steps
    clock.advance(0.010)
    assert stepper.on_timer() == []  # lockstep: no step without the command
    assert stepper.on_command(behind + DT_NS, command(), 3) == ([], "stale")  # its next answer, still behind
    answer(stepper, clock)  # the newest
    assert stepper.steps == steps + 1
    assert stepper.on_command(stepper.last_published_ns - 500 * DT_NS, command(), 3) == ([], "stale")


def test_pause_stops_and_publishes_the_last_state_again() -> None:
    stepper, world, clock, _ = make(pause_at_s=0.005)
    for _ in range(5):
        answer(stepper, clock)
    assert world.t_ns == 5 * DT_NS
    assert answer(stepper, clock) == [] and stepper.paused
    samples = stepper.latency.count
    clock.advance(REPUBLISH_S)
    (again,) = stepper.on_timer()
    assert not again.stepped and again.state.t_ns == 5 * DT_NS
    assert stepper.steps == 5 and stepper.latency.count == samples  # a re-publication is no loop cycle


def test_speed_stop_brakes_until_reset() -> None:
    stepper, world, clock, _ = make(velocity_stop_factor=1.2)
    answer(stepper, clock, value=2.3)  # q̇ = 2.3 rad/s, under 1.2 × 2 rad/s: no stop
    assert stepper.safety_stop_ns is None
    answer(stepper, clock, value=2.5)  # over it
    assert stepper.safety_stop_ns == 2 * DT_NS and world.braked and stepper.safety_stops == 1
    answer(stepper, clock)
    assert world.braked  # a valid command does not release a safety stop
    stepper.reset(np.zeros(N))
    assert stepper.safety_stop_ns is None and not world.braked


def test_realtime_steps_on_its_tick_with_the_newest_command() -> None:
    stepper, world, clock, _ = make(lockstep=False)
    stepper.on_command(0, command(1.0), 3)
    assert stepper.needs_fast_timer()
    clock.advance(1e-3)
    stepper.on_timer()
    assert stepper.steps == 1 and stepper.late == 0
    clock.advance(1e-3)
    stepper.on_timer()  # no new command: missed and late, the last command held
    assert (stepper.steps, stepper.late, stepper.missed) == (2, 1, 1)
    stepper.on_command(DT_NS, command(2.0), 3)  # the answer to state 1 arrives after state 2 was published
    clock.advance(1e-3)
    stepper.on_timer()
    assert stepper.late == 2 and world.applied[-1][0] == 2.0


def _ticked_until_regular(stepper: Stepper, clock: Clock) -> None:
    """Started, and the ticks caught up with the clock: the next tick is 1 ms from now."""
    stepper.on_command(stepper.last_published_ns, command(), 3)
    while stepper.on_timer():
        pass


def test_realtime_steps_on_an_on_time_command_at_once_and_publishes_the_state_at_the_tick() -> None:
    """The physics runs when the command for the newest state arrives; the state waits for the tick."""
    stepper, world, clock, _ = make(lockstep=False)
    _ticked_until_regular(stepper, clock)
    published, steps, late, missed = stepper.last_published_ns, stepper.steps, stepper.late, stepper.missed
    clock.advance(3e-4)
    assert stepper.on_command(published, command(0.5), 3) == ([], None)
    assert stepper.steps == steps + 1 and world.t_ns == published + DT_NS  # stepped on arrival
    np.testing.assert_array_equal(world.applied[-1], command(0.5))
    assert stepper.on_command(published, command(0.9), 3) == ([], None)  # the same state again: superseded
    assert stepper.steps == steps + 1
    clock.advance(5e-4)
    assert stepper.on_timer() == [] and stepper.last_published_ns == published  # not before the tick
    clock.advance(2e-4)
    (out,) = stepper.on_timer()
    assert out.stepped and out.state is world.state and [s.t_ns for s in out.samples] == [published + DT_NS]
    assert (stepper.steps, stepper.late, len(world.applied)) == (steps + 1, late, steps + 1)  # one step, on time
    clock.advance(1e-3)
    stepper.on_timer()  # nothing answered the new state: missed and late, the first command holds
    np.testing.assert_array_equal(world.applied[-1], command(0.5))
    assert (stepper.late, stepper.missed) == (late + 1, missed + 1)
    clock.advance(3e-4)
    stepper.on_command(stepper.last_published_ns, command(0.2), 3)  # the latency runs from the tick's publication
    assert stepper.latency.samples_us()[-1] == pytest.approx(300.0)


def test_a_reset_after_an_early_step_publishes_that_step_first() -> None:
    """Every step taken is published, in order: the early step's state, then the reset state one step later."""
    stepper, world, clock, _ = make(lockstep=False)
    _ticked_until_regular(stepper, clock)
    published, steps = stepper.last_published_ns, stepper.steps
    stepper.on_command(published, command(0.5), 3)
    outputs = stepper.reset(np.zeros(N))
    assert [[s.t_ns for s in o.samples] for o in outputs] == [[published + DT_NS], [published + 2 * DT_NS]]
    assert stepper.steps == steps + 1 and outputs[-1].state is world.state
    clock.advance(1e-3)
    (out,) = stepper.on_timer()  # from rest, without a command yet: zero torque, not the early step's
    assert out.state.t_ns == published + 3 * DT_NS and not world.applied[-1].any()


def test_a_command_that_comes_during_the_pause_is_applied_after_it() -> None:
    """Held by the pause, a command is not stepped with early (that step would be refused): the resume applies it."""
    stepper, world, clock, _ = make(lockstep=False, pause_at_s=0.01)
    _ticked_until_regular(stepper, clock)
    while not stepper.paused:
        stepper.on_command(stepper.last_published_ns, command(0.1), 3)
        clock.advance(1e-3)
        stepper.on_timer()
    t_paused, steps = world.t_ns, stepper.steps
    stepper.on_command(stepper.last_published_ns, command(0.7), 3)
    clock.advance(1e-3)
    stepper.on_timer()
    assert (world.t_ns, stepper.steps) == (t_paused, steps) and t_paused == 10 * DT_NS
    stepper.reconfigure(StepperConfig(lockstep=False, pause_at_s=0.02))
    stepper.resume()  # the resume's tick steps with the command that came during the pause
    assert stepper.steps == steps + 1 and world.applied[-1][0] == 0.7


def test_unstamped_commands_are_stepped_with_at_the_tick() -> None:
    """Nothing says which state an unstamped command answers: the newest at the tick is used, none earlier."""
    stepper, world, clock, _ = make(lockstep=False, keep_last_command=True, stamped_commands=False)
    stepper.on_command(None, command(0.1), 3)
    while stepper.on_timer():
        pass
    steps = stepper.steps
    stepper.on_command(None, command(0.3), 3)
    stepper.on_command(None, command(0.4), 3)
    assert stepper.steps == steps
    clock.advance(1e-3)
    stepper.on_timer()
    assert stepper.steps == steps + 1 and world.applied[-1][0] == 0.4


def test_latency_of_every_step_late_ones_included() -> None:
    """The latency of a state is the arrival of its command, however late; one that never arrives is NEVER."""
    stepper, world, clock, _ = make(lockstep=False)
    stepper.on_command(0, command(), 3)
    for k in range(100):
        clock.advance(1e-3)
        stepper.on_timer()
        if k % 10 == 3:
            continue  # this state is never answered
        clock.advance(0.0)
        stepper.on_command(world.t_ns, command(), 3)
        if k % 10 == 5:
            clock.advance(1.5e-3)  # (a late answer is still recorded: see below)
    latency = stepper.latency
    summary = latency.summary(1e-3)
    for _ in range(100):  # the unanswered states fall out of the window as NEVER
        clock.advance(1e-3)
        stepper.on_timer()
    summary = latency.summary(1e-3)
    assert summary["samples"] >= 100
    assert summary["never_fraction"] > 0
    assert sum(summary["histogram_us"].values()) == min(latency.count, latency.samples_us().size)
    assert np.isinf(latency.samples_us()).sum() >= 10


def test_latency_record_counts_late_arrivals() -> None:
    from sim_bridge.stepper import LatencyRecord

    record = LatencyRecord(pending_limit=4)
    record.published(1, 0)
    record.published(2, 1_000_000)
    record.arrived(1, 1_500_000)  # 1.5 ms: late, recorded as it is
    for stamp in range(3, 9):
        record.published(stamp, stamp * 1_000_000)  # state 2 is never answered and falls out
    values = record.samples_us()
    assert values[0] == pytest.approx(1500.0)
    assert NEVER in values
    assert record.summary(1e-3)["over_period_fraction"] == pytest.approx(1.0)


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
def test_a_later_pause_set_at_run_time_resumes_the_run(lockstep: bool) -> None:
    """Held at t = 0 (pause_at_s = 0, how `dcreact run` starts lwr_sim), then pause_at_s moved on: it runs to it,
    and the wall time spent held is not in the real-time factor."""
    stepper, world, clock, _ = make(lockstep=lockstep, pause_at_s=0.0)
    stepper.on_command(0, command(), 3)
    if lockstep:
        assert stepper.paused
    else:
        clock.advance(1e-3)
        stepper.on_timer()
    assert stepper.paused and stepper.steps == 0 and not stepper.needs_fast_timer()
    clock.advance(5.0)  # held for 5 s of wall time, longer than the command deadline
    stepper.on_timer()
    stepper.reconfigure(StepperConfig(lockstep=lockstep, pause_at_s=0.01))
    clock.advance(0.1)
    again = stepper.on_timer()
    assert not stepper.free_running and stepper.commander_losses == 0  # the deadline starts at the resume
    if lockstep:
        # The command for the held state came while held: the state is published again, to be answered again.
        assert [o.stepped for o in again] == [False] and again[0].state.t_ns == 0
    for _ in range(20):
        clock.advance(1e-3)
        if lockstep:
            stepper.on_command(stepper.expected_ns, command(), 3)
        else:
            stepper.on_timer()
            stepper.on_command(world.t_ns, command(), 3)
    assert stepper.steps == 10 and stepper.paused and world.t_ns == 10 * DT_NS
    assert stepper.realtime_factor() > 0.4  # 10 ms in about 10-20 ms, not in 5 s


def test_a_resume_publishes_the_held_state_at_once_in_lockstep() -> None:
    """``resume()`` after the pause_at_s change: the held state goes out now, not at the timer's next tick, and its
    command steps; before the change (still held) and while running it does nothing."""
    stepper, world, clock, _ = make(pause_at_s=0.0)
    stepper.on_command(0, command(), 3)
    clock.advance(1e-4)
    stepper.on_timer()  # a republication just now: the timer would not publish again for REPUBLISH_S
    assert stepper.resume() == []  # still held by pause_at_s = 0
    stepper.reconfigure(StepperConfig(pause_at_s=0.01))
    clock.advance(1e-4)
    again = stepper.resume()
    assert [(o.stepped, o.state.t_ns) for o in again] == [(False, 0)]
    stepper.on_command(0, command(), 3)
    assert stepper.steps == 1 and world.t_ns == DT_NS and not stepper.paused
    assert stepper.resume() == []  # running: nothing to publish again


def test_a_prompt_commander_steps_at_once_when_it_returns() -> None:
    """Its answer to the newest state of the free run ends the free run and steps (not once per deadline)."""
    stepper, _, clock, _ = make(command_timeout_s=2.0)
    answer(stepper, clock)
    clock.advance(2.1)
    stepper.on_timer()
    clock.advance(0.005)
    stepper.on_timer()
    assert stepper.free_running
    steps = stepper.steps
    for _ in range(5):
        answer(stepper, clock)  # each answer, for the newest state, steps once
    assert not stepper.free_running and stepper.steps == steps + 5 and stepper.commander_losses == 1


def test_after_a_resume_nobody_answering_is_still_a_lost_commander() -> None:
    stepper, _, clock, log = make(pause_at_s=0.0, command_timeout_s=2.0)
    stepper.on_command(0, command(), 3)
    assert stepper.paused
    stepper.reconfigure(StepperConfig(pause_at_s=1.0, command_timeout_s=2.0))
    for _ in range(30):  # 3 s of republishing the held state, unanswered
        clock.advance(0.1)
        stepper.on_timer()
    assert stepper.commander_losses == 1 and stepper.free_running
    assert any("commander is lost" in text for _, text in log)


# ---------------------------------------------------------------------------------------------- ros2_control commands
def _realtime_commands_then_silence(**config) -> tuple[Stepper, FakeWorld, Clock]:
    """Real time: a command at each of 10 ticks (0.3 Nm, then 0.4 Nm), then 100 ticks without one."""
    stepper, world, clock, _ = make(lockstep=False, **config)
    stamped = config.get("stamped_commands", True)
    for k in range(10):
        stepper.on_command(world.t_ns if stamped else None, command(0.3 if k < 9 else 0.4), 3)
        clock.advance(1e-3)
        stepper.on_timer()
    for _ in range(100):
        clock.advance(1e-3)
        stepper.on_timer()
    return stepper, world, clock


def test_keep_last_command_never_trips_the_watchdog_and_applies_the_last_torque() -> None:
    """ros2_control's forward command controller: the last command acts for ever when commands stop.

    Unstamped commands: a tick with a new command is on time, one without missed and late, and no latency
    is recorded (nothing tells which state such a command answers)."""
    stepper, world, _ = _realtime_commands_then_silence(keep_last_command=True, stamped_commands=False)
    assert stepper.steps == 110 and stepper.watchdog_trips == 0 and not world.braked
    assert all(a is not None for a in world.applied)
    np.testing.assert_array_equal(np.array(world.applied[9:]), np.full((101, N), 0.4))  # the last command, for ever
    assert (stepper.late, stepper.missed) == (100, 100)  # the 10 ticks with a new command were on time
    assert stepper.latency.count == 0 and stepper.latency.summary(1e-3) == {"samples": 0}
    assert stepper.last_valid_ns == 9 * DT_NS  # unstamped: the simulated time the last command started acting


def test_without_keep_last_command_the_watchdog_still_trips() -> None:
    """The same run with the interface's stamped commands: the watchdog holds after 5 ms without one."""
    stepper, world, _ = _realtime_commands_then_silence()
    assert stepper.watchdog_trips == 1 and world.braked
    assert world.applied[13] is not None and all(a is None for a in world.applied[14:])  # held from the 5th miss
    assert stepper.latency.count > 0


def test_lockstep_needs_stamped_commands() -> None:
    with pytest.raises(ValueError, match="lockstep needs stamped commands"):
        StepperConfig(lockstep=True, stamped_commands=False)
    stepper, _, _, _ = make(lockstep=False, keep_last_command=True, stamped_commands=False)
    with pytest.raises(ValueError, match="cannot change at run time"):
        stepper.reconfigure(StepperConfig(lockstep=False))
