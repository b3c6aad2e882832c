"""Generalised-momentum observer (paper eq. 2): the residual r ≈ τ_ext.

Continuous form (De Luca et al., the paper's ref. [16])::

    r(t) = K_o ( p(t) − ∫₀ᵗ (τ − n(q, q̇) + r) dt − p(0) ),   p = M(q) q̇,   n = g − Cᵀ q̇      (2)

Differentiating and using Ṁ = C + Cᵀ gives ṗ = τ + τ_ext − n, hence the residual
dynamics ṙ = K_o (τ_ext − r): a first-order low-pass of the external torque with
time constant 1/K_o per joint, needing neither q̈ nor M⁻¹.

Discretisation
--------------
Samples k arrive at t_k with h_k = t_k − t_{k−1} (any h_k > 0). Over one step

* the momentum change is exact from the samples: Δp = p_k − p_{k−1};
* τ is the torque applied over the step (zero-order hold, as the hardware reports it);
* n is integrated with the trapezoidal rule: ½ h (n_{k−1} + n_k);

which gives the external impulse over the step, and its mean torque

    τ̄_ext,k = (Δp − h τ_k + ½ h (n_{k−1} + n_k)) / h.

The residual dynamics are then discretised exactly for a τ_ext held over the step:

    r_k = e^{−K_o h} r_{k−1} + (1 − e^{−K_o h}) τ̄_ext,k.

This is eq. (2) with the integral taken over the same samples (forward-Euler
integration of eq. (2) gives the same law with K_o h in place of 1 − e^{−K_o h}),
but it is unconditionally stable and keeps the exact time constant 1/K_o for
any h, so an irregular or long step (a stall, a dropped sample) cannot make it
ring or wind up. The nominal step must still satisfy K_o·dt < 1, the bandwidth
the sampling can support.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from dcreact_ros.core.friction import FrictionModel
from dcreact_ros.core.model import RobotModel

__all__ = ["MomentumObserver", "ObserverConfig", "flange_wrench"]


def flange_wrench(J: np.ndarray, residual: np.ndarray, damping: float = 1e-2) -> np.ndarray:
    """Flange wrench from the residual: F = (J Jᵀ + λ² I)⁻¹ J r, the damped pseudo-inverse of Jᵀ.

    Parameters
    ----------
    J : (6, n) array
        Flange Jacobian [v; ω], base-aligned axes.
    residual : (n,) array
        Observer residual r ≈ τ_ext [Nm].
    damping : float
        λ [m or rad, as J]; keeps F bounded near singularities.

    Returns
    -------
    (6,) array
        [force (N); torque (Nm)] at the flange, base axes.
    """
    normal = J @ J.T
    normal.flat[:: normal.shape[0] + 1] += damping**2  # + λ² I, without building I at 1 kHz
    return np.linalg.solve(normal, J @ residual)


@dataclass(frozen=True)
class ObserverConfig:
    """Parameters of the observer run on a stamped stream (:meth:`MomentumObserver.observe`).

    Attributes
    ----------
    gains : (n,) tuple
        K_o per joint [1/s]; r follows τ_ext with time constant 1/K_o.
    nominal_dt_s : float
        Nominal sample period [s]; K_o·dt must be < 1.
    reseed_gap_s : float
        A gap between samples longer than this re-seeds the observer [s]: the torque applied in the gap
        is unknown (the hardware's watchdog may have braked the arm), so integrating the last sample's
        torque over it would give a false residual. Keep it at most the hardware's command watchdog.
    wrench_damping : float
        λ of :func:`flange_wrench` [m or rad].
    friction : FrictionModel or None
        The joint friction the observer expects, for a ``tau_applied`` taken before the friction (a drive's
        command, a simulator's applied effort): its torque is part of the model's n(q, q̇), so
        r ≈ τ_ext − (τ_f − τ̂_f) rather than τ_ext − τ_f. None (right for link-side joint torque sensors,
        which measure after the friction, as the LWR's do): none.
    """

    gains: tuple[float, ...]
    nominal_dt_s: float = 0.001
    reseed_gap_s: float = 0.005
    wrench_damping: float = 0.01
    friction: FrictionModel | None = None

    def __post_init__(self) -> None:
        gains = np.asarray(self.gains, dtype=float)
        if not np.isfinite(gains).all() or np.any(gains <= 0):
            raise ValueError(f"observer gains K_o must be positive and finite, got {gains.tolist()}")
        for name in ("nominal_dt_s", "reseed_gap_s", "wrench_damping"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"observer {name} must be positive, got {value}")
        if np.any(gains * self.nominal_dt_s >= 1.0):
            raise ValueError(
                f"observer gains too high for dt = {self.nominal_dt_s} s: K_o·dt must be < 1, "
                f"got max {np.max(gains * self.nominal_dt_s):.3g}"
            )
        object.__setattr__(self, "gains", tuple(gains.ravel().tolist()))


class MomentumObserver:
    """Momentum-based external-torque observer with per-joint gains.

    Parameters
    ----------
    model : RobotModel
        Model of the arm (M, C, g).
    gains : float, (n,) array or ObserverConfig
        Observer gains K_o [1/s], all > 0; or the whole configuration (then ``dt`` is its nominal one).
    dt : float
        Nominal sample period [s]; ``update`` uses it when no ``dt`` is given.

    Attributes
    ----------
    reseeds : int
        Re-seeds of :meth:`observe` after gaps and unusable samples.

    Raises
    ------
    ValueError
        If a gain is not positive and finite, ``dt`` is not positive, or K_o·dt ≥ 1.
    """

    def __init__(self, model: RobotModel, gains: float | np.ndarray | ObserverConfig, dt: float | None = None) -> None:
        n = model.n
        if isinstance(gains, ObserverConfig):
            config = gains
            gains, dt = np.array(config.gains), config.nominal_dt_s
        else:
            config = None
        if dt is None:
            raise ValueError("observer dt must be given")
        gains = np.asarray(gains, dtype=float)
        if gains.ndim == 0:
            gains = np.full(n, float(gains))
        if gains.shape != (n,):
            raise ValueError(f"observer gains must have {n} values, got shape {gains.shape}")
        if not np.isfinite(gains).all() or np.any(gains <= 0):
            raise ValueError(f"observer gains K_o must be positive and finite, got {gains.tolist()}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"observer dt must be positive, got {dt}")
        if np.any(gains * dt >= 1.0):
            raise ValueError(
                f"observer gains too high for dt = {dt} s: K_o·dt must be < 1, got max {np.max(gains * dt):.3g}"
            )
        self.model = model
        self.dt = float(dt)
        self._gains = gains
        self._pin_model = model.pinocchio_model
        self._data = self._pin_model.createData()
        self._r = np.zeros(n)
        self._p_prev = np.zeros(n)
        self._n_prev = np.zeros(n)
        self._seeded = False
        self.updates = 0
        self._decay_dt = self.dt
        self._nominal_decay = np.exp(-self.gains * self.dt)
        self.config = config or ObserverConfig(tuple(gains.tolist()), self.dt)
        if self.config.friction is not None and len(self.config.friction.coulomb_nm) != n:
            raise ValueError(f"observer friction must have {n} values")
        self.reseeds = 0
        self._last_stamp_ns: int | None = None

    def reconfigure(self, config: ObserverConfig) -> None:
        """New gains, re-seed gap and wrench damping from the next sample on; p(0) and r are kept.

        The nominal period cannot change (it is what the gains were checked against).
        """
        if config.nominal_dt_s != self.dt:
            raise ValueError("the observer's nominal_dt_s cannot change at run time")
        if len(config.gains) != self.model.n:
            raise ValueError(f"observer gains must have {self.model.n} values")
        if config.friction is not None and len(config.friction.coulomb_nm) != self.model.n:
            raise ValueError(f"observer friction must have {self.model.n} values")
        self.config = config
        self.gains = np.array(config.gains)

    def _decay(self, h: float) -> np.ndarray:
        return np.exp(-self.gains * h)

    @property
    def gains(self) -> np.ndarray:
        """Observer gains K_o per joint [1/s]."""
        return self._gains

    @gains.setter
    def gains(self, value: np.ndarray) -> None:
        self._gains = np.array(value, dtype=float)
        self._nominal_decay = np.exp(-self._gains * self.dt)

    @property
    def residual(self) -> np.ndarray:
        """The latest residual r [Nm] (a copy)."""
        return self._r.copy()

    @property
    def seeded(self) -> bool:
        """Whether p(0) has been taken from a first sample."""
        return self._seeded

    def reset(self) -> None:
        """Forget the history: the next sample re-seeds p(0) and r restarts at 0."""
        self._seeded = False
        self._r[:] = 0.0
        self._last_stamp_ns = None

    def observe(self, stamp_ns: int, q: np.ndarray, dq: np.ndarray, tau_applied: np.ndarray) -> np.ndarray:
        """One sample of a stamped stream (stamps increasing; the gate drops the others).

        The step length comes from the stamps. A gap longer than ``reseed_gap_s`` re-seeds the observer
        (the torque applied in it is unknown). A finite state that the model cannot use (|q̇| ~ 1e200
        overflows Cᵀq̇) or that makes r non-finite raises ValueError and re-seeds from the next sample,
        so that one absurd sample cannot poison r for good. Both re-seeds are counted in :attr:`reseeds`.

        Returns
        -------
        (n,) array
            The residual r [Nm]; zero on a seeding sample.
        """
        last = self._last_stamp_ns
        dt = None if last is None else (stamp_ns - last) * 1e-9
        if dt is not None and dt > self.config.reseed_gap_s:
            self.reset()
            self.reseeds += 1
            dt = None
        try:
            r = self.update(q, dq, tau_applied, dt, check=False)
            # One sum of squares is non-finite iff an entry is (or beyond 1e154, which no torque or momentum is).
            p, n_term = self._p_prev, self._n_prev
            if not math.isfinite(float(r @ r) + float(p @ p) + float(n_term @ n_term)):
                raise ValueError("the residual is not finite")
        except ValueError:
            self.reset()
            self.reseeds += 1
            raise
        self._last_stamp_ns = stamp_ns
        return r

    def wrench(self, J: np.ndarray, residual: np.ndarray) -> np.ndarray:
        """The flange wrench of a residual (:func:`flange_wrench` with the configured damping)."""
        return flange_wrench(J, residual, self.config.wrench_damping)

    def _momentum_and_n(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        model, data = self._pin_model, self._data
        M = pin.crba(model, data, q)
        p = M @ dq
        C = pin.computeCoriolisMatrix(model, data, q, dq)
        g = pin.computeGeneralizedGravity(model, data, q)
        n_term = g - C.T @ dq  # eq. (2): n(q, q̇) = g(q) − C(q, q̇)ᵀ q̇
        friction = self.config.friction
        if friction is not None:
            # M q̈ = τ − τ_f − n + τ_ext: the friction the joints are expected to lose is not external.
            n_term = n_term + friction.torque(dq)
        return p, n_term

    def update(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        tau_applied: np.ndarray,
        dt: float | None = None,
        *,
        check: bool = True,
    ) -> np.ndarray:
        """Advance the observer by one sample.

        Parameters
        ----------
        q, dq : (n,) arrays
            Joint positions [rad] and velocities [rad/s] at this sample.
        tau_applied : (n,) array
            Total joint torque the actuators applied over the step that ended at
            this sample, gravity compensation included [Nm].
        dt : float, optional
            Time since the previous sample [s]; default the nominal ``dt``.
        check : bool
            Validate the vectors (a caller that already did passes False).

        Returns
        -------
        (n,) array
            The residual r ≈ τ_ext [Nm] (a copy). Zero on the seeding sample.

        Raises
        ------
        ValueError
            On a wrong shape, a non-finite value or a non-positive ``dt``
            (the observer state is left unchanged).
        """
        if check:
            q = self.model.check_vector(q, "q")
            dq = self.model.check_vector(dq, "dq")
            tau = self.model.check_vector(tau_applied, "tau_applied")
        else:
            tau = tau_applied
        h = self.dt if dt is None else float(dt)
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"observer dt must be positive, got {dt}")
        p, n_term = self._momentum_and_n(q, dq)
        if self._seeded:
            # Mean external torque over the step: Δp − ∫τ + ∫n, with n by the trapezoidal rule.
            tau_ext_mean = (p - self._p_prev) / h - tau + 0.5 * (self._n_prev + n_term)
            decay = self._nominal_decay if abs(h - self._decay_dt) < 1e-12 else self._decay(h)
            self._r = decay * self._r + (1.0 - decay) * tau_ext_mean
        else:
            self._r[:] = 0.0  # p(0) is seeded from this sample
            self._seeded = True
        self._p_prev = p
        self._n_prev = n_term
        self.updates += 1
        return self._r.copy()
