"""Torque limits: finiteness, saturation (per joint or direction-preserving) and the rate limit."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dcreact_ros.core.limits import NonFiniteError, TorqueLimiter, check_finite, saturate

LIMIT = np.array([176, 176, 100, 100, 100, 38, 38], dtype=float)


def test_check_finite() -> None:
    x = np.ones(7)
    assert check_finite(x) is x
    for bad in (np.nan, np.inf, -np.inf):
        y = x.copy()
        y[3] = bad
        with pytest.raises(NonFiniteError, match="torque is not finite"):
            check_finite(y)


def test_saturate_per_joint_and_direction_preserving() -> None:
    tau = np.array([200.0, -50, 0, 0, 0, 76.0, 0])
    assert_allclose(saturate(tau, LIMIT), [176, -50, 0, 0, 0, 38, 0])
    scaled = saturate(tau, LIMIT, preserve_direction=True)
    assert_allclose(scaled, tau / 2.0)  # joint 6 is the binding one: 76 / 38
    assert np.all(np.abs(scaled) <= LIMIT)
    assert_allclose(np.cross(scaled[:3], tau[:3]), 0.0, atol=1e-12)
    small = np.ones(7)
    assert_allclose(saturate(small, LIMIT, True), small)


@pytest.mark.parametrize("preserve", [False, True])
def test_rate_limit_holds_and_converges(preserve: bool) -> None:
    limiter = TorqueLimiter(LIMIT, rate_limit=1000.0, preserve_direction=preserve)
    target = np.array([50.0, -30, 10, 0, 5, 2, 1])
    out = limiter.apply(np.zeros(7), 1e-3)
    history = [out]
    for _ in range(100):
        out = limiter.apply(target, 1e-3)
        history.append(out)
    steps = np.diff(np.array(history), axis=0)
    assert np.abs(steps).max() <= 1.0 + 1e-12  # 1000 Nm/s × 1 ms
    assert_allclose(history[-1], target)
    assert limiter.rate_limited_count > 0
    if preserve:
        # While limited, the step keeps the direction of the target.
        assert_allclose(steps[0] / np.linalg.norm(steps[0]), target / np.linalg.norm(target), atol=1e-12)


def test_output_is_always_within_limits_and_finite() -> None:
    rng = np.random.default_rng(2)
    limiter = TorqueLimiter(LIMIT, rate_limit=2e4, limit_fraction=0.9)
    for _ in range(500):
        out = limiter.apply(rng.normal(scale=300.0, size=7), 1e-3)
        assert np.all(np.abs(out) <= 0.9 * LIMIT + 1e-12)
        assert np.isfinite(out).all()
    with pytest.raises(NonFiniteError):
        limiter.apply(np.full(7, np.nan), 1e-3)


def test_bad_configuration() -> None:
    with pytest.raises(ValueError):
        TorqueLimiter(np.zeros(7))
    with pytest.raises(ValueError):
        TorqueLimiter(LIMIT, rate_limit=-1.0)
    with pytest.raises(ValueError):
        TorqueLimiter(LIMIT, limit_fraction=1.5)


@pytest.mark.parametrize("preserve", [False, True])
@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), float("inf")])
def test_an_unusable_interval_allows_no_change_where_the_rate_is_limited(preserve: bool, dt: float) -> None:
    # Joint 0 is unlimited (inf), joint 1 limited: inf × 0 must not turn into a NaN step.
    limiter = TorqueLimiter(np.array([100.0, 100.0]), rate_limit=np.array([np.inf, 10.0]), preserve_direction=preserve)
    limiter.reset(np.zeros(2))
    out = limiter.apply(np.array([5.0, 5.0]), dt)
    assert np.isfinite(out).all()
    np.testing.assert_array_equal(out, [0.0, 0.0] if preserve else [5.0, 0.0])
    # A change of the unlimited joint alone is allowed whatever the interval.
    np.testing.assert_array_equal(limiter.apply(np.array([7.0, out[1]]), dt), [7.0, out[1]])


def test_rate_limit_can_be_reassigned() -> None:
    limiter = TorqueLimiter(np.full(2, 100.0), rate_limit=1000.0)
    limiter.reset(np.zeros(2))
    limiter.rate_limit = np.full(2, 10.0)  # what the controller node does on a parameter change
    np.testing.assert_allclose(limiter.apply(np.array([5.0, 0.0]), 0.1), [1.0, 0.0])


def test_lowered_limits_win_over_the_rate_limit() -> None:
    """A limit lowered below the last command (limit_fraction at run time): the next command is within the
    new limit at once, even though that cuts it faster than the rate limit."""
    limiter = TorqueLimiter(np.full(3, 100.0), rate_limit=1000.0, preserve_direction=True)
    limiter.apply(np.array([0.0, 0.0, 0.0]), 1e-3)
    for _ in range(200):
        out = limiter.apply(np.array([90.0, 45.0, 0.0]), 1e-3)
    np.testing.assert_allclose(out, [90.0, 45.0, 0.0])
    limiter.limit = np.full(3, 50.0)
    out = limiter.apply(np.array([90.0, 45.0, 0.0]), 1e-3)
    assert np.abs(out).max() <= 50.0 + 1e-12
    np.testing.assert_allclose(out / np.abs(out).max(), [1.0, 0.5, 0.0])  # the direction kept
