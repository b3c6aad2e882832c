"""Joint friction of the LWR IV+: the Jubien, Gautier and Janot 2014 values and the model the controllers use.

Coulomb Fs [Nm] and viscous Fv [Nm·s/rad] per joint, motor side (fact sheet §3.4). The LWR's
joint-torque loop removes most of it; what is left on the link side is a fraction of these values
(lwr_sim's ``friction_scale``). ROS-free: numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["JUBIEN_COULOMB_NM", "JUBIEN_VISCOUS_NMS", "FrictionModel", "jubien_friction"]

#: Coulomb friction Fs per joint [Nm].
JUBIEN_COULOMB_NM: tuple[float, ...] = (11.9, 11.5, 8.98, 8.35, 8.31, 4.72, 6.04)
#: Viscous friction Fv per joint [Nm·s/rad].
JUBIEN_VISCOUS_NMS: tuple[float, ...] = (14.4, 15.3, 6.55, 11.0, 4.29, 2.26, 1.6)


@dataclass(frozen=True)
class FrictionModel:
    """A controller's estimate of the joint friction: τ_f(q̇) = Fs·tanh(q̇ / v_s) + Fv·q̇ (opposes q̇).

    The Coulomb step is smoothed by tanh over ``smoothing_speed_rad_s``: at rest the estimate is zero,
    so compensating it can never start a motion, and a noisy q̇ near zero does not chatter between ±Fs.
    Compensation stays passive as long as the estimate does not exceed the robot's true friction
    (Fs·tanh(|q̇|/v_s) ≤ Fs, and Fv·q̇ against the true viscous term); an over-estimate feeds energy in.

    Attributes
    ----------
    coulomb_nm : (n,) tuple
        Fs per joint [Nm], ≥ 0.
    viscous_nms : (n,) tuple
        Fv per joint [Nm·s/rad], ≥ 0.
    smoothing_speed_rad_s : float
        v_s [rad/s], > 0.
    """

    coulomb_nm: tuple[float, ...]
    viscous_nms: tuple[float, ...]
    smoothing_speed_rad_s: float = 0.02

    def __post_init__(self) -> None:
        coulomb = np.asarray(self.coulomb_nm, dtype=float)
        viscous = np.asarray(self.viscous_nms, dtype=float)
        if coulomb.shape != viscous.shape or coulomb.ndim != 1:
            raise ValueError(f"friction: Fs and Fv need one value per joint, got {coulomb.shape} and {viscous.shape}")
        for name, values in (("Coulomb Fs", coulomb), ("viscous Fv", viscous)):
            if not np.isfinite(values).all() or np.any(values < 0.0):
                raise ValueError(f"friction: {name} must be finite and >= 0, got {values.tolist()}")
        if not (math.isfinite(self.smoothing_speed_rad_s) and self.smoothing_speed_rad_s > 0.0):
            raise ValueError(f"friction: the smoothing speed must be > 0, got {self.smoothing_speed_rad_s}")
        object.__setattr__(self, "coulomb_nm", tuple(coulomb.tolist()))
        object.__setattr__(self, "viscous_nms", tuple(viscous.tolist()))
        object.__setattr__(self, "_fs", coulomb)
        object.__setattr__(self, "_fv", viscous)
        object.__setattr__(self, "_inv_vs", 1.0 / self.smoothing_speed_rad_s)

    def torque(self, dq: np.ndarray) -> np.ndarray:
        """The friction torque the joints lose at speed ``dq`` [rad/s], (n,) → (n,) [Nm], sign of q̇."""
        return self._fs * np.tanh(dq * self._inv_vs) + self._fv * dq  # type: ignore[attr-defined]


def jubien_friction(scale: float, smoothing_speed_rad_s: float = 0.02) -> FrictionModel:
    """The LWR's Jubien 2014 friction (7 joints) scaled by ``scale``, the fraction its torque loop leaves.

    Raises
    ------
    ValueError
        If ``scale`` is not in [0, 1].
    """
    if not (math.isfinite(scale) and 0.0 <= scale <= 1.0):
        raise ValueError(f"friction: the scale must be within [0, 1], got {scale}")
    return FrictionModel(
        tuple(scale * f for f in JUBIEN_COULOMB_NM), tuple(scale * f for f in JUBIEN_VISCOUS_NMS), smoothing_speed_rad_s
    )
