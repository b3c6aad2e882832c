"""Torque limits: finiteness, saturation at the effort limits and a rate limit.

Every torque the suite commands passes through :class:`TorqueLimiter`, so that
no command is non-finite, above the URDF effort limits or changing faster than
the rate limit, whatever the law upstream computed.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["NonFiniteError", "TorqueLimiter", "check_finite", "saturate"]


class NonFiniteError(ValueError):
    """A vector that must be finite holds NaN or Inf."""


def check_finite(x: np.ndarray, name: str = "torque") -> np.ndarray:
    """Return ``x`` unchanged if every entry is finite, else raise :class:`NonFiniteError` naming it."""
    if not np.isfinite(x).all():
        raise NonFiniteError(f"{name} is not finite: {np.asarray(x).tolist()}")
    return x


def saturate(tau: np.ndarray, limit: np.ndarray, preserve_direction: bool = False) -> np.ndarray:
    """Clip a joint torque to ±limit.

    Parameters
    ----------
    tau : (n,) array
        Torque [Nm]; must be finite.
    limit : (n,) array
        Positive limits [Nm].
    preserve_direction : bool
        Scale the whole vector by one factor instead of clipping joint by joint,
        so that the torque keeps its direction in joint space (and with it the
        task-space direction of a reaction law).

    Returns
    -------
    (n,) array
        A new array with |τ_j| ≤ limit_j.
    """
    if preserve_direction:
        ratio = np.max(np.abs(tau) / limit)
        return tau / ratio if ratio > 1.0 else tau.copy()
    return np.clip(tau, -limit, limit)


class TorqueLimiter:
    """Saturation plus a rate limit on torque changes, applied cycle by cycle.

    Parameters
    ----------
    effort_limit : (n,) array
        Joint torque limits [Nm] (the URDF's).
    rate_limit : float or (n,) array, optional
        Largest torque change per second [Nm/s]; ``None`` or ``inf`` disables it.
    limit_fraction : float
        Commands are kept within ``limit_fraction × effort_limit`` (0 < f ≤ 1).
    preserve_direction : bool
        Saturate and rate-limit by scaling whole vectors (see :func:`saturate`).

    Attributes
    ----------
    saturated_count, rate_limited_count : int
        Cycles in which the saturation or the rate limit changed the command.
    """

    def __init__(
        self,
        effort_limit: np.ndarray,
        rate_limit: float | np.ndarray | None = None,
        limit_fraction: float = 1.0,
        preserve_direction: bool = False,
    ) -> None:
        effort_limit = np.asarray(effort_limit, dtype=float)
        if effort_limit.ndim != 1 or not np.all(effort_limit > 0) or not np.isfinite(effort_limit).all():
            raise ValueError(f"effort_limit must be a vector of positive finite values, got {effort_limit}")
        if not 0.0 < limit_fraction <= 1.0:
            raise ValueError(f"limit_fraction must be in (0, 1], got {limit_fraction}")
        self.limit = effort_limit * limit_fraction
        n = self.limit.size
        if rate_limit is None:
            rate = np.full(n, np.inf)
        else:
            rate = np.broadcast_to(np.asarray(rate_limit, dtype=float), (n,)).copy()
            if np.any(np.isnan(rate)) or np.any(rate <= 0):
                raise ValueError(f"rate_limit must be positive, got {rate_limit}")
        self.rate_limit = rate  # the setter below also derives what apply() needs from it
        self.preserve_direction = preserve_direction
        self._previous: np.ndarray | None = None
        self.saturated_count = 0
        self.rate_limited_count = 0

    @property
    def rate_limit(self) -> np.ndarray:
        """Largest torque change per joint [Nm/s] (``inf`` = none); may be reassigned."""
        return self._rate

    @rate_limit.setter
    def rate_limit(self, rate: np.ndarray) -> None:
        rate = np.array(rate, dtype=float)
        self._rate = rate
        self._finite_rate = np.isfinite(rate)
        self._rate_limited = bool(self._finite_rate.any())
        # The allowed step when no time has passed (or dt is unusable): none, except where unlimited.
        self._no_step = np.where(self._finite_rate, 0.0, np.inf)

    def reset(self, previous: np.ndarray | None = None) -> None:
        """Forget the previous command (the next one is only saturated), or start from ``previous``."""
        self._previous = None if previous is None else saturate(np.asarray(previous, float), self.limit)

    def apply(self, tau: np.ndarray, dt: float) -> np.ndarray:
        """Limit one command.

        Parameters
        ----------
        tau : (n,) array
            Desired torque [Nm].
        dt : float
            Time since the previous command [s] (sets the allowed change).

        Returns
        -------
        (n,) array
            The command to send: finite, within the limits, within the rate limit (except when the
            limits were lowered below the last command: then the limit wins, and it drops to them).

        Raises
        ------
        NonFiniteError
            If ``tau`` is not finite (the caller decides the safe reaction).
        """
        check_finite(tau, "torque command")
        limit = self.limit
        ratio = float((np.abs(tau) / limit).max())
        if ratio > 1.0:
            self.saturated_count += 1
            out = tau / ratio if self.preserve_direction else np.clip(tau, -limit, limit)
        else:
            out = tau.copy()
        previous = self._previous
        if previous is not None and self._rate_limited:
            # A zero, negative or non-finite interval allows no change at all (rather than an unlimited one).
            dt = float(dt)
            dt_usable = math.isfinite(dt) and dt > 0.0
            max_step = self._rate * dt if dt_usable else self._no_step
            step = out - previous
            if self.preserve_direction:
                if dt_usable:
                    excess = float((np.abs(step) / max_step).max())  # max_step > 0 (inf where unlimited)
                else:
                    excess = math.inf if step[self._finite_rate].any() else 0.0
                if excess > 1.0:
                    out = previous + step / excess if np.isfinite(excess) else previous.copy()
                    self.rate_limited_count += 1
            elif (np.abs(step) > max_step).any():
                out = previous + np.clip(step, -max_step, max_step)
                self.rate_limited_count += 1
            if (np.abs(out) > limit).any():
                # The limits were lowered below the last command: the limit wins over the rate limit.
                out = saturate(out, limit, self.preserve_direction)
        self._previous = out
        return out
