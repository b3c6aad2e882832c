"""Collision detection on the observer residual: |r_j| > r_limit,j (paper Sec. II).

The detector latches: once a collision is declared it stays declared until
:meth:`CollisionDetector.reset`. Optional debouncing requires a joint to stay
over its limit for N consecutive samples, trading N − 1 samples of delay for
immunity to single-sample spikes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "PAPER_THRESHOLDS",
    "PROPOSAL_MIN_SAMPLES",
    "CollisionDetector",
    "CollisionEvent",
    "DetectorConfig",
    "propose_thresholds",
]

#: The paper's limits τ_limit [Nm] (Sec. V, Exp. 2).
PAPER_THRESHOLDS = np.array([9.0, 9.0, 4.0, 4.0, 1.5, 1.5, 1.5])
#: Collision-free samples needed before :meth:`CollisionDetector.propose` answers.
PROPOSAL_MIN_SAMPLES = 100


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of :class:`CollisionDetector`.

    Attributes
    ----------
    thresholds : (n,) tuple
        Limits r_limit,j > 0 [Nm].
    debounce_samples : int
        Consecutive samples a joint must stay over its limit (≥ 1; 1 = no debouncing).
    proposal_factor : float
        A proposed limit is this factor × the collision-free max |r_j| [1].
    proposal_minimum : float
        Smallest proposed limit [Nm].
    """

    thresholds: tuple[float, ...] = tuple(PAPER_THRESHOLDS.tolist())
    debounce_samples: int = 1
    proposal_factor: float = 3.0
    proposal_minimum: float = 0.1

    def __post_init__(self) -> None:
        thresholds = np.asarray(self.thresholds, dtype=float)
        if thresholds.ndim != 1 or thresholds.size == 0:
            raise ValueError(f"thresholds must be a non-empty vector, got shape {thresholds.shape}")
        if not np.isfinite(thresholds).all() or np.any(thresholds <= 0):
            raise ValueError(f"thresholds must be positive and finite, got {thresholds.tolist()}")
        if int(self.debounce_samples) != self.debounce_samples or self.debounce_samples < 1:
            raise ValueError(f"debounce_samples must be an integer >= 1, got {self.debounce_samples}")
        if not (np.isfinite(self.proposal_factor) and self.proposal_factor > 0):
            raise ValueError(f"proposal_factor must be positive, got {self.proposal_factor}")
        if not (np.isfinite(self.proposal_minimum) and self.proposal_minimum >= 0):
            raise ValueError(f"proposal_minimum must be >= 0, got {self.proposal_minimum}")
        object.__setattr__(self, "thresholds", tuple(thresholds.tolist()))
        object.__setattr__(self, "debounce_samples", int(self.debounce_samples))


@dataclass(frozen=True)
class CollisionEvent:
    """One detection.

    Attributes
    ----------
    time : float
        Time of the sample at which the collision was declared [s].
    first_exceed_time : float
        Time of the first sample of the debounce window [s] (= ``time`` without debouncing).
    joints : tuple of int
        Indices of the joints over their limit at ``time``.
    residuals : (k,) array
        Their residuals r_j [Nm].
    thresholds : (k,) array
        Their limits [Nm].
    """

    time: float
    first_exceed_time: float
    joints: tuple[int, ...]
    residuals: np.ndarray
    thresholds: np.ndarray


class CollisionDetector:
    """Per-joint threshold detector with latching, optional debouncing and threshold proposals.

    While no collision is latched it also keeps the largest |r_j| seen (the noise floor of a
    collision-free run), from which :meth:`propose` derives limits.

    Parameters
    ----------
    thresholds : (n,) array or DetectorConfig
        Limits r_limit,j > 0 [Nm], or the whole configuration.
    debounce_samples : int
        Consecutive samples a joint must stay over its limit (≥ 1; 1 = no debouncing); ignored when
        ``thresholds`` is a DetectorConfig.

    Attributes
    ----------
    latched : bool
        Whether a collision has been declared since the last reset.
    event : CollisionEvent or None
        The detection that set the latch.
    noise_floor : (n,) array
        Largest |r_j| seen while no collision was latched, since the start or the last reset [Nm].
    quiet_samples : int
        How many samples that floor is taken from.
    """

    def __init__(self, thresholds: np.ndarray | DetectorConfig, debounce_samples: int = 1) -> None:
        config = (
            thresholds
            if isinstance(thresholds, DetectorConfig)
            else DetectorConfig(tuple(np.asarray(thresholds, dtype=float).ravel().tolist()), debounce_samples)
        )
        n = len(config.thresholds)
        self._over_count = np.zeros(n, dtype=int)
        self._first_exceed = np.full(n, np.nan)
        self.noise_floor = np.zeros(n)
        self.quiet_samples = 0
        self.latched = False
        self.event: CollisionEvent | None = None
        self.reconfigure(config)

    def reconfigure(self, config: DetectorConfig) -> None:
        """New limits, debouncing and proposal settings from the next sample on (keeps the latch)."""
        if len(config.thresholds) != self._over_count.size:
            raise ValueError(f"thresholds must have {self._over_count.size} values")
        self.config = config
        self.thresholds = np.array(config.thresholds, dtype=float)
        self.debounce_samples = config.debounce_samples

    def set_thresholds(self, thresholds: np.ndarray) -> None:
        """Replace the limits (keeps the latch)."""
        limits = tuple(np.asarray(thresholds, dtype=float).ravel().tolist())
        self.reconfigure(DetectorConfig(limits, self.config.debounce_samples, *self._proposal_settings()))

    def _proposal_settings(self) -> tuple[float, float]:
        return self.config.proposal_factor, self.config.proposal_minimum

    def reset(self) -> None:
        """Clear the latch, the debounce counters and the noise floor."""
        self.latched = False
        self.event = None
        self._over_count[:] = 0
        self._first_exceed[:] = np.nan
        self.noise_floor[:] = 0.0
        self.quiet_samples = 0

    def propose(self) -> np.ndarray:
        """Limits proposed from the noise floor: ``proposal_factor`` × it, never below ``proposal_minimum`` [Nm].

        Raises
        ------
        ValueError
            With fewer than :data:`PROPOSAL_MIN_SAMPLES` collision-free samples.
        """
        if self.quiet_samples < PROPOSAL_MIN_SAMPLES:
            raise ValueError(
                f"only {self.quiet_samples} collision-free residual samples so far (need {PROPOSAL_MIN_SAMPLES})"
            )
        return np.maximum(self.config.proposal_factor * self.noise_floor, self.config.proposal_minimum)

    def update(self, r: np.ndarray, time: float) -> CollisionEvent | None:
        """Check one residual sample.

        Parameters
        ----------
        r : (n,) array
            Residual [Nm]. A non-finite entry raises ValueError.
        time : float
            Sample time [s].

        Returns
        -------
        CollisionEvent or None
            The new detection, only on the sample that sets the latch.
        """
        r = np.asarray(r, dtype=float)
        if r.shape != self.thresholds.shape:
            raise ValueError(f"residual must have shape {self.thresholds.shape}, got {r.shape}")
        magnitude = np.abs(r)
        if not math.isfinite(magnitude.max()):  # a NaN anywhere makes the max NaN
            raise ValueError(f"residual is not finite: {r.tolist()}")
        over = magnitude > self.thresholds
        if not over.any():
            # The usual sample, no joint over its limit: every count restarts and no first-exceed time is kept
            # (the general path below does the same, in five array operations), and nothing can be confirmed.
            if self._over_count.any():
                self._over_count[:] = 0
                self._first_exceed[:] = np.nan
            if not self.latched:
                np.maximum(self.noise_floor, magnitude, out=self.noise_floor)
                self.quiet_samples += 1
            return None
        newly = over & (self._over_count == 0)
        self._first_exceed[newly] = time
        self._over_count = np.where(over, self._over_count + 1, 0)
        self._first_exceed[~over] = np.nan
        if self.latched:
            return None
        confirmed = self._over_count >= self.debounce_samples
        if not confirmed.any():
            np.maximum(self.noise_floor, magnitude, out=self.noise_floor)  # a collision-free sample
            self.quiet_samples += 1
            return None
        joints = tuple(int(j) for j in np.flatnonzero(over))
        self.latched = True
        self.event = CollisionEvent(
            time=float(time),
            first_exceed_time=float(np.nanmin(self._first_exceed[confirmed])),
            joints=joints,
            residuals=r[list(joints)].copy(),
            thresholds=self.thresholds[list(joints)].copy(),
        )
        return self.event


def propose_thresholds(
    residuals: np.ndarray, factor: float = 3.0, minimum: float | np.ndarray = 0.1, quantile: float = 1.0
) -> np.ndarray:
    """Propose per-joint limits from a collision-free recording of r.

    The noise floor of joint j is the ``quantile`` of |r_j| over the recording
    (1.0 = the largest value seen); the proposal is ``factor`` times that floor,
    and never below ``minimum``.

    Parameters
    ----------
    residuals : (T, n) array
        Residual samples [Nm] from a run without contact.
    factor : float
        Safety factor (> 1 keeps false alarms away).
    minimum : float or (n,) array
        Smallest limit to propose [Nm].
    quantile : float
        Quantile of |r_j| used as the floor, in (0, 1].

    Returns
    -------
    (n,) array
        Proposed limits [Nm].
    """
    residuals = np.asarray(residuals, dtype=float)
    if residuals.ndim != 2 or residuals.shape[0] < 2:
        raise ValueError(f"residuals must be a (T, n) array with T >= 2, got shape {residuals.shape}")
    if not np.isfinite(residuals).all():
        raise ValueError("residuals hold non-finite values")
    if not factor > 0:
        raise ValueError(f"factor must be positive, got {factor}")
    if not 0.0 < quantile <= 1.0:
        raise ValueError(f"quantile must be in (0, 1], got {quantile}")
    floor = np.quantile(np.abs(residuals), quantile, axis=0)
    return np.maximum(factor * floor, minimum)
