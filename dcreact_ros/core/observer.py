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

import numpy as np
import pinocchio as pin

from dcreact_ros.core.model import RobotModel

__all__ = ["MomentumObserver"]


class MomentumObserver:
    """Momentum-based external-torque observer with per-joint gains.

    Parameters
    ----------
    model : RobotModel
        Model of the arm (M, C, g).
    gains : float or (n,) array
        Observer gains K_o [1/s], all > 0.
    dt : float
        Nominal sample period [s]; ``update`` uses it when no ``dt`` is given.

    Raises
    ------
    ValueError
        If a gain is not positive and finite, ``dt`` is not positive, or K_o·dt ≥ 1.
    """

    def __init__(self, model: RobotModel, gains: float | np.ndarray, dt: float) -> None:
        n = model.n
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

    def _momentum_and_n(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        model, data = self._pin_model, self._data
        M = pin.crba(model, data, q)
        p = M @ dq
        C = pin.computeCoriolisMatrix(model, data, q, dq)
        g = pin.computeGeneralizedGravity(model, data, q)
        n_term = g - C.T @ dq  # eq. (2): n(q, q̇) = g(q) − C(q, q̇)ᵀ q̇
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
