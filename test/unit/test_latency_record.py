"""lwr_sim's latency statistics, kept up to date per latency, against numpy over the kept latencies."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_bridge.stepper import _FINE_BINS, _FINE_PER_E, LATENCY_BINS_US, NEVER, LatencyRecord, _fine_bin

#: Latencies [ns]: sub-µs (and 0), typical, around the histogram's edges, seconds and beyond 1000 s, NEVER.
LATENCY_NS = st.one_of(
    st.floats(min_value=0.0, max_value=2e3),
    st.floats(min_value=1e5, max_value=2e7),
    st.sampled_from([edge * 1e3 for edge in LATENCY_BINS_US] + [1e6, 1e3, 1e12, 5e12]),
    st.floats(min_value=1e7, max_value=1e13),
    st.just(NEVER),
)


def reference(samples_us: np.ndarray, period_s: float) -> dict[str, object]:
    """The statistics computed from all the kept latencies at once (numpy's order statistics and histogram)."""
    edges = np.array((*LATENCY_BINS_US, np.inf))
    # The bins their labels name: a latency of exactly 100 µs is "<=100".
    counts = np.bincount(np.searchsorted(LATENCY_BINS_US, samples_us, side="left"), minlength=edges.size)
    return {
        "median_us": float(np.percentile(samples_us, 50, method="nearest")),
        "p99_us": float(np.percentile(samples_us, 99, method="nearest")),
        "over_period_fraction": float(np.mean(samples_us > period_s * 1e6)),
        "never_fraction": float(np.mean(np.isinf(samples_us))),
        "histogram_us": {
            f"<={edge:g}" if np.isfinite(edge) else f">{LATENCY_BINS_US[-1]}": int(c)
            for edge, c in zip(edges, counts, strict=True)
        },
    }


@settings(max_examples=300, deadline=None)
@given(
    latencies=st.lists(LATENCY_NS, min_size=1, max_size=300),
    capacity=st.integers(min_value=1, max_value=64),
    period_s=st.sampled_from([1e-3, 2.5e-3, 1e-2]),
)
def test_the_statistics_equal_numpys_over_the_kept_latencies(
    latencies: list[float], capacity: int, period_s: float
) -> None:
    """Exactly, after every latency: the ring of the newest ``capacity`` overwritten many times, NEVER
    included, values below 1 µs, on the histogram's edges and beyond the fine bins' range."""
    record = LatencyRecord(capacity=capacity)
    for k, value_ns in enumerate(latencies):
        record._add(value_ns)
        summary = record.summary(period_s)
        assert summary.pop("samples") == k + 1
        newest_us = np.array(latencies[: k + 1][-capacity:]) * 1e-3  # the newest, not the record's own ring
        assert summary == reference(newest_us, period_s)


def test_many_latencies_in_few_bins() -> None:
    """Ties and crowded bins: 20000 latencies of a few values, the ring overwritten, against numpy."""
    rng = np.random.default_rng(7)
    record = LatencyRecord(capacity=5000)
    for value_ns in rng.choice([1500.0, 650e3, 650e3, 651e3, 1.2e6, NEVER], size=20000):
        record._add(float(value_ns))
    summary = record.summary(1e-3)
    assert summary.pop("samples") == 20000
    assert summary == reference(record.samples_us(), 1e-3)


def test_the_fine_bins_are_monotone_at_every_edge() -> None:
    """A latency one ulp below a fine bin's lower edge is in a bin below it, one ulp above in the same or above:
    within one bin the order statistics are then those of all the latencies."""
    bins = [_fine_bin(float(v)) for v in np.geomspace(1.0, 1e13, 20001)]
    assert bins == sorted(bins) and bins[0] == 0 and bins[-1] == _FINE_BINS - 2
    for k in range(1, _FINE_BINS - 2):
        edge = 1e3 * math.exp((k - 1) / _FINE_PER_E)
        below, at, above = (_fine_bin(v) for v in (math.nextafter(edge, 0.0), edge, math.nextafter(edge, math.inf)))
        assert below <= at <= above and below < k + 1 and above >= k - 1
    assert _fine_bin(NEVER) == _FINE_BINS - 1 and _fine_bin(0.0) == 0


def test_an_empty_record_has_no_statistics() -> None:
    assert LatencyRecord().summary(1e-3) == {"samples": 0}
    assert math.isinf(NEVER)
