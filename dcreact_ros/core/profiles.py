"""The desired-acceleration profile a_des of a reaction (paper Sec. III).

The paper asks for an a_des that is largest at the start (a_des,0) and has run
out once the flange has moved a defined distance away; it does not publish its
profile. Ours is a feedback law on the measured travel s and speed v along the
direction, so that it brings the flange to rest at ``retreat_distance`` whatever
the law's actual gain (the ``projected`` law accelerates by less than a_des):

    v_ref(s) = min(v_max, √(2 b (d − s)), k_end (d − s))      for s < d, else 0
    a_des    = clip( (dv_ref/ds) v + k_v (v_ref − v),  −a_des,0,  a_des,0 )

* at the start v = 0 and k_v v_ref is large, so a_des = a_des,0: the strongest
  reaction comes first;
* the speed then rides the braking curve √(2 b (d − s)) (constant deceleration
  b), ending on the linear tail k_end (d − s), an exponential approach that
  cannot overshoot d;
* |a_des| never exceeds a_des,0, so braking has the same authority as the start
  (the ``projected`` law realises only a fraction of a_des, and needs it).

:func:`scale_a_des0` implements the paper's other suggestion: scale a_des,0 so
that the largest |τ_j| / τ_max,j reaches a chosen fraction.

Two literal readings of the paper's sentence, for its Sec. IV study (``profile`` parameter):

* :class:`LinearProfile` (``linear``): a_des falls linearly with the travel, from a_des,0 at the switch
  to 0 at ``retreat_distance``: a_des = a_des,0 (1 − s/d);
* :class:`PulseProfile` (``pulse``): a_des = a_des,0 for ``pulse_duration_s``, then 0.

Both end the reaction where a_des reaches zero; the controller then brings the arm to rest, as after
any reaction (POST_REACTION). Every profile answers ``a_des(s, v, t)`` and ``finished(s, v, t)`` with the
travel s [m], the speed v [m/s] along the direction and the time since the switch t [s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PROFILES", "LinearProfile", "PulseProfile", "RetreatProfile", "make_profile", "scale_a_des0"]

#: The a_des profiles a reaction can follow (the ``profile`` parameter).
PROFILES = ("retreat", "linear", "pulse")


@dataclass(frozen=True)
class RetreatProfile:
    """Feedback a_des profile that retreats ``retreat_distance`` and stops there.

    Parameters
    ----------
    a_des0 : float
        Initial (and largest) desired acceleration a_des,0 [m/s²], > 0.
    retreat_distance : float
        Distance d to retreat along the direction [m], > 0.
    max_speed : float
        Speed cap v_max along the direction [m/s].
    braking : float
        Deceleration b of the braking curve [m/s²].
    speed_gain : float, optional
        k_v, gain of the speed tracking [1/s]. By default 2 a_des,0 / v_ref(0), so that
        a_des = a_des,0 until the flange reaches half the reference speed (the start is
        the strongest part), clipped to [10, 300] 1/s, well inside the 1 kHz limit.
    end_gain : float
        k_end, slope of the final linear approach [1/s].
    settle_speed : float
        Speed below which the flange counts as at rest [m/s].
    """

    a_des0: float
    retreat_distance: float
    max_speed: float = 0.4
    braking: float = 5.0
    speed_gain: float | None = None
    end_gain: float = 15.0
    settle_speed: float = 0.01

    def __post_init__(self) -> None:
        for name in ("a_des0", "retreat_distance", "max_speed", "braking", "end_gain", "settle_speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"profile {name} must be positive and finite, got {value}")
        if self.speed_gain is None:
            gain = min(max(2.0 * self.a_des0 / self.reference_speed(0.0), 10.0), 300.0)
            object.__setattr__(self, "speed_gain", gain)
        elif not (math.isfinite(self.speed_gain) and self.speed_gain > 0):
            raise ValueError(f"profile speed_gain must be positive and finite, got {self.speed_gain}")

    def reference_speed(self, s: float) -> float:
        """v_ref(s) [m/s] at travel s [m]."""
        remaining = self.retreat_distance - s
        if remaining <= 0.0:
            return 0.0
        return min(self.max_speed, math.sqrt(2.0 * self.braking * remaining), self.end_gain * remaining)

    def _reference_slope(self, s: float) -> float:
        """dv_ref/ds at s [1/s]."""
        remaining = self.retreat_distance - s
        if remaining <= 0.0:
            return 0.0
        brake = math.sqrt(2.0 * self.braking * remaining)
        tail = self.end_gain * remaining
        if self.max_speed <= min(brake, tail):
            return 0.0
        if tail <= brake:
            return -self.end_gain
        return -self.braking / brake

    def a_des(self, s: float, v: float, t: float = 0.0) -> float:
        """Desired acceleration [m/s²] at travel s [m] and speed v [m/s] along the direction."""
        v_ref = self.reference_speed(s)
        feedforward = self._reference_slope(s) * max(v, 0.0)
        command = feedforward + self.speed_gain * (v_ref - v)
        return float(min(max(command, -self.a_des0), self.a_des0))

    def finished(self, s: float, v: float, t: float = 0.0) -> bool:
        """Whether the retreat is over: the flange is at rest near or beyond d."""
        return abs(v) < self.settle_speed and s >= 0.95 * self.retreat_distance


@dataclass(frozen=True)
class LinearProfile:
    """a_des = a_des,0 (1 − s/d) until the travel reaches d = ``retreat_distance`` (then 0, and finished) [m/s²]."""

    a_des0: float
    retreat_distance: float

    def __post_init__(self) -> None:
        for name in ("a_des0", "retreat_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"profile {name} must be positive and finite, got {value}")

    def a_des(self, s: float, v: float, t: float = 0.0) -> float:
        return float(self.a_des0 * min(max(1.0 - s / self.retreat_distance, 0.0), 1.0))

    def finished(self, s: float, v: float, t: float = 0.0) -> bool:
        return s >= self.retreat_distance


@dataclass(frozen=True)
class PulseProfile:
    """a_des = a_des,0 for ``pulse_duration_s`` after the switch, then 0 (and finished) [m/s²]."""

    a_des0: float
    pulse_duration_s: float

    def __post_init__(self) -> None:
        for name in ("a_des0", "pulse_duration_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"profile {name} must be positive and finite, got {value}")

    def a_des(self, s: float, v: float, t: float = 0.0) -> float:
        return self.a_des0 if t < self.pulse_duration_s - 1e-12 else 0.0

    def finished(self, s: float, v: float, t: float = 0.0) -> bool:
        return t >= self.pulse_duration_s - 1e-12


def make_profile(
    kind: str,
    a_des0: float,
    retreat_distance: float,
    max_speed: float = 0.4,
    braking: float = 5.0,
    pulse_duration_s: float = 0.05,
) -> RetreatProfile | LinearProfile | PulseProfile:
    """The profile named ``kind`` (one of :data:`PROFILES`) with these settings."""
    if kind == "retreat":
        return RetreatProfile(a_des0=a_des0, retreat_distance=retreat_distance, max_speed=max_speed, braking=braking)
    if kind == "linear":
        return LinearProfile(a_des0=a_des0, retreat_distance=retreat_distance)
    if kind == "pulse":
        return PulseProfile(a_des0=a_des0, pulse_duration_s=pulse_duration_s)
    raise ValueError(f"unknown profile {kind!r}; choose one of {', '.join(PROFILES)}")


def scale_a_des0(
    tau_per_unit_accel: np.ndarray, effort_limit: np.ndarray, fraction: float, tau_offset: np.ndarray | None = None
) -> float:
    """The a_des,0 at which the largest |τ_j| / τ_max,j equals ``fraction``.

    For a law τ = τ_offset + a τ₁ (τ₁ the torque per unit a_des, τ_offset the
    part that does not scale, e.g. velocity terms), returns the largest a ≥ 0 with
    |τ_offset,j + a τ₁,j| ≤ fraction · τ_max,j for every joint.

    Parameters
    ----------
    tau_per_unit_accel : (n,) array
        τ₁ [Nm per m/s²].
    effort_limit : (n,) array
        τ_max [Nm].
    fraction : float
        Target fraction of the limits, in (0, 1].
    tau_offset : (n,) array, optional
        τ_offset [Nm]; zero by default.

    Returns
    -------
    float
        a_des,0 [m/s²] (0 if the offset alone already exceeds the fraction).
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    tau1 = np.asarray(tau_per_unit_accel, dtype=float)
    limit = fraction * np.asarray(effort_limit, dtype=float)
    offset = np.zeros_like(tau1) if tau_offset is None else np.asarray(tau_offset, dtype=float)
    if np.any(np.abs(offset) > limit):
        return 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        # Joint j allows a up to (limit − offset)/τ₁ when τ₁ > 0 and (limit + offset)/(−τ₁) when τ₁ < 0.
        room = np.where(tau1 > 0, (limit - offset) / tau1, np.where(tau1 < 0, (limit + offset) / -tau1, np.inf))
    a = float(np.min(room))
    if not math.isfinite(a):
        raise ValueError("the law produces no torque per unit acceleration; a_des,0 cannot be scaled")
    return a
