"""Collision detector: latching, joint naming, debouncing, reset, noise floor and threshold proposals."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dcreact_ros.core.detection import (
    PAPER_THRESHOLDS,
    PROPOSAL_MIN_SAMPLES,
    CollisionDetector,
    DetectorConfig,
    propose_thresholds,
)


def test_paper_thresholds() -> None:
    assert_allclose(PAPER_THRESHOLDS, [9, 9, 4, 4, 1.5, 1.5, 1.5])


def test_latches_names_the_joints_and_resets() -> None:
    det = CollisionDetector(PAPER_THRESHOLDS)
    assert det.update(np.array([8.9, -8.9, 3.9, 3.9, 1.4, 1.4, 1.4]), 0.001) is None
    event = det.update(np.array([0.0, -9.5, 0.0, 4.2, 0.0, 0.0, 1.2]), 0.002)
    assert event is not None
    assert event.joints == (1, 3)
    assert event.time == 0.002
    assert_allclose(event.residuals, [-9.5, 4.2])
    assert_allclose(event.thresholds, [9.0, 4.0])
    assert det.latched
    # Latched: quiet residuals do not clear it, and a second crossing is no new event.
    assert det.update(np.zeros(7), 0.003) is None
    assert det.update(np.full(7, 20.0), 0.004) is None
    assert det.latched and det.event is event
    det.reset()
    assert not det.latched and det.event is None
    assert det.update(np.zeros(7), 0.005) is None
    again = det.update(np.array([0, 0, 0, 0, 0, 0, -1.6]), 0.006)
    assert again is not None and again.joints == (6,)


def test_the_limit_itself_is_not_a_collision() -> None:
    det = CollisionDetector(PAPER_THRESHOLDS)
    assert det.update(PAPER_THRESHOLDS.copy(), 0.0) is None
    assert det.update(-PAPER_THRESHOLDS, 0.001) is None


def test_debouncing_needs_consecutive_samples() -> None:
    det = CollisionDetector(PAPER_THRESHOLDS, debounce_samples=3)
    over = np.array([10.0, 0, 0, 0, 0, 0, 0])
    quiet = np.zeros(7)
    # Two spikes separated by a quiet sample never make three in a row.
    for k, r in enumerate([over, over, quiet, over, over, quiet]):
        assert det.update(r, k * 1e-3) is None
    assert det.update(over, 0.010) is None
    assert det.update(over, 0.011) is None
    event = det.update(over, 0.012)
    assert event is not None
    assert event.time == 0.012 and event.first_exceed_time == 0.010 and event.joints == (0,)


@pytest.mark.parametrize(
    ("thresholds", "debounce"),
    [(np.zeros(7), 1), (np.full(7, -1.0), 1), (np.full(7, np.nan), 1), (np.ones(7), 0), (np.ones(7), 1.5)],
)
def test_bad_configuration_is_refused(thresholds: np.ndarray, debounce: float) -> None:
    with pytest.raises(ValueError):
        CollisionDetector(thresholds, debounce)  # type: ignore[arg-type]


def test_bad_residuals_are_refused() -> None:
    det = CollisionDetector(PAPER_THRESHOLDS)
    with pytest.raises(ValueError, match="shape"):
        det.update(np.zeros(6), 0.0)
    with pytest.raises(ValueError, match="not finite"):
        det.update(np.full(7, np.nan), 0.0)
    assert not det.latched


def test_propose_thresholds_from_noise_floor() -> None:
    rng = np.random.default_rng(5)
    sigma = np.array([0.5, 0.5, 0.2, 0.2, 0.05, 0.05, 0.02])
    residuals = rng.normal(size=(20000, 7)) * sigma
    proposed = propose_thresholds(residuals, factor=2.0, minimum=0.0)
    # The floor is max |r|, about 4 σ for 20000 Gaussian samples; the proposal is twice that.
    assert_allclose(proposed, 2.0 * np.abs(residuals).max(axis=0))
    assert np.all(proposed > 7.0 * sigma) and np.all(proposed < 10.0 * sigma)
    q99 = propose_thresholds(residuals, factor=3.0, minimum=0.0, quantile=0.99)
    assert_allclose(q99, 3.0 * np.quantile(np.abs(residuals), 0.99, axis=0))
    assert_allclose(propose_thresholds(residuals, factor=2.0, minimum=1.0)[4:], 1.0)
    # A detector using the proposal raises no alarm on the recording itself.
    det = CollisionDetector(proposed)
    assert all(det.update(r, k * 1e-3) is None for k, r in enumerate(residuals))


def test_propose_thresholds_bad_input() -> None:
    with pytest.raises(ValueError):
        propose_thresholds(np.zeros(7))
    with pytest.raises(ValueError):
        propose_thresholds(np.full((10, 7), np.nan))
    with pytest.raises(ValueError):
        propose_thresholds(np.zeros((10, 7)), quantile=0.0)


def test_noise_floor_and_proposal_come_from_collision_free_samples() -> None:
    det = CollisionDetector(DetectorConfig(tuple(PAPER_THRESHOLDS.tolist()), proposal_factor=2.0, proposal_minimum=0.5))
    rng = np.random.default_rng(7)
    quiet = rng.normal(size=(PROPOSAL_MIN_SAMPLES, 7)) * np.array([1.0, 1.0, 0.5, 0.5, 0.2, 0.2, 0.2])
    assert np.all(np.abs(quiet) < PAPER_THRESHOLDS)
    for k, r in enumerate(quiet[:-1]):
        assert det.update(r, k * 1e-3) is None
    with pytest.raises(ValueError, match="collision-free"):
        det.propose()  # one sample short
    det.update(quiet[-1], 1.0)
    floor = np.abs(quiet).max(axis=0)
    assert_allclose(det.noise_floor, floor)
    assert det.quiet_samples == PROPOSAL_MIN_SAMPLES
    assert_allclose(det.propose(), np.maximum(2.0 * floor, 0.5))
    assert_allclose(det.propose(), propose_thresholds(quiet, factor=2.0, minimum=0.5))
    # The collision and what follows it while latched are not noise.
    assert det.update(np.full(7, 20.0), 1.001) is not None
    det.update(np.full(7, 1.0), 1.002)
    assert_allclose(det.noise_floor, floor)
    assert det.quiet_samples == PROPOSAL_MIN_SAMPLES
    det.reset()  # clears the floor with the latch
    assert not det.noise_floor.any() and det.quiet_samples == 0
    with pytest.raises(ValueError, match="collision-free"):
        det.propose()


def _oracle(samples: list[np.ndarray], debounce: int) -> tuple[int | None, float | None, np.ndarray, int]:
    """Written apart from the detector: (index of the detection, its first sample's index, noise floor, quiet
    samples) of a sequence of residuals against PAPER_THRESHOLDS."""
    run = np.zeros(7, dtype=int)  # consecutive samples over the limit, per joint
    floor, quiet = np.zeros(7), 0
    for k, r in enumerate(samples):
        over = np.abs(r) > PAPER_THRESHOLDS
        run = np.where(over, run + 1, 0)
        confirmed = run >= debounce
        if confirmed.any():
            return k, k - int(run[confirmed].max()) + 1, floor, quiet
        floor, quiet = np.maximum(floor, np.abs(r)), quiet + 1
    return None, None, floor, quiet


# Mostly quiet samples, some over the limit on some joints: runs that start, break off, or last.
_SAMPLES = st.lists(
    st.lists(st.sampled_from([0.0, 0.5, -1.0, 1.49, 2.0, -5.0, 9.5]), min_size=7, max_size=7).map(np.array),
    min_size=1,
    max_size=30,
)


@settings(max_examples=300, deadline=None)
@given(_SAMPLES, st.integers(1, 4))
def test_detections_noise_floor_and_quiet_samples_follow_the_rule(samples: list[np.ndarray], debounce: int) -> None:
    """|r_j| > r_limit,j for ``debounce`` samples in a row sets the latch, dated by the run's first sample; the
    samples before it make the noise floor."""
    detector = CollisionDetector(PAPER_THRESHOLDS, debounce_samples=debounce)
    events = [(k, detector.update(r, 0.001 * k)) for k, r in enumerate(samples)]
    found = [(k, event) for k, event in events if event is not None]
    at, first, floor, quiet = _oracle(samples, debounce)
    assert len(found) == (0 if at is None else 1)
    if at is not None:
        k, event = found[0]
        assert k == at and event.time == 0.001 * at
        assert event.first_exceed_time == pytest.approx(0.001 * first)
        assert event.joints == tuple(int(j) for j in np.flatnonzero(np.abs(samples[at]) > PAPER_THRESHOLDS))
    assert_allclose(detector.noise_floor, floor)
    assert detector.quiet_samples == quiet
