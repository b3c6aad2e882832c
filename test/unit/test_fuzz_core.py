"""Property-based fuzzing (issue 9, hypothesis) of the core laws, without ROS.

Property, everywhere: whatever the shapes and values, the call returns and its outputs are finite and
within the limits, or the input is cleanly rejected (a ValueError). Laws: ``reaction_torque`` (every
strategy), ``SwitchingController`` (sequences of states and events), ``MomentumObserver``,
``CollisionDetector``, ``TorqueLimiter``, ``unit_direction``. The nodes' message handlers are fuzzed in
``test/integration/test_fuzz.py``.

The default run is derandomised (the same examples every time, for CI); ``pytest -m soak`` runs the
soak versions with ten times the examples, randomised.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from helpers.fuzz import FAST, SOAK, N, plausible, wild
from hypothesis import given
from hypothesis import strategies as st

from dcreact_ros.core.controller import ControllerConfig, ControllerState, SwitchingController
from dcreact_ros.core.detection import PAPER_THRESHOLDS, CollisionDetector
from dcreact_ros.core.limits import NonFiniteError, TorqueLimiter
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.observer import MomentumObserver
from dcreact_ros.core.reaction import STRATEGIES, reaction_torque, unit_direction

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
                controller.request_reaction(direction=None if value is None else np.array(value))
        elif kind == "fault":
            controller.fault("fuzz", t)
        elif kind == "reset":
            controller.reset(t)
            previous = None  # the limiter restarts
        else:
            strategy, a_des0 = value
            config = controller.config
            controller.reconfigure(replace(config, reaction=replace(config.reaction, strategy=strategy, a_des0=a_des0)))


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
    np.testing.assert_allclose(unit_direction([1e308, 0.0, 0.0]), [1.0, 0.0, 0.0])


# ---------------------------------------------------------------------------------------------- soak
@pytest.mark.soak
@given(cycles(), st.sampled_from(["hold", "impedance"]), st.floats(10.0, 1e5), st.floats(0.05, 1.0))
@SOAK
def test_switching_controller_soak(model: RobotModel, sequence, mode, rate_limit, fraction) -> None:
    test_switching_controller.hypothesis.inner_test(model, sequence, mode, rate_limit, fraction)
