"""Pre-collision controllers: a PD+ joint hold (paper Sec. IV) and a Cartesian impedance (ref. [28]).

Both output torques to add on top of the hardware's gravity compensation.

Stability at 1 kHz
------------------
The LWR's wrist is very light (M₇₇ ≈ 1e-4 kg·m²), so fixed joint gains that are
right for the shoulder make the wrist's closed loop ω = √(k/m) far too fast for
a 1 ms step. Both controllers therefore shape their gains with the inertia:

* the joint hold uses K = ω² M(q_d) and D = 2ζω M(q_d), which gives every joint
  the same closed-loop frequency ω (constant SPD matrices, hence a stable PD);
* the impedance chooses its damping from the task inertia (the factorisation
  design of Albu-Schäffer et al., the paper's ref. [28]) and its null-space gains
  from the joint inertia, and :func:`max_discrete_frequency` lets callers check
  ω_max·dt before they switch it on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from dcreact_ros.core.model import DynamicsTerms
from dcreact_ros.core.reaction import SINGULARITY_EPSILON, damped_inverse_spd

__all__ = [
    "CartesianImpedance",
    "ImpedanceGains",
    "JointHold",
    "TargetRamp",
    "max_discrete_frequency",
    "orientation_error",
]


def max_discrete_frequency(M: np.ndarray, K: np.ndarray) -> float:
    """Largest closed-loop natural frequency √λ_max(M⁻¹ K) [rad/s] of a joint stiffness K."""
    L = np.linalg.cholesky(M)
    Linv = np.linalg.inv(L)
    return float(np.sqrt(max(np.linalg.eigvalsh(Linv @ K @ Linv.T).max(), 0.0)))


class JointHold:
    """PD+ hold of a joint configuration, with inertia-scaled gains.

    For a set-point (q̇_d = q̈_d = 0) PD+ reduces to τ = −K (q − q_d) − D q̇ with
    gravity compensated by the hardware; K = ω² M(q_d), D = 2ζω M(q_d).

    Parameters
    ----------
    frequency_hz : float
        Closed-loop natural frequency ω/2π [Hz].
    damping_ratio : float
        ζ (1 = critical).
    """

    def __init__(self, frequency_hz: float = 5.0, damping_ratio: float = 1.0) -> None:
        self.q_desired: np.ndarray | None = None
        self.M_desired: np.ndarray | None = None
        self.K: np.ndarray | None = None
        self.D: np.ndarray | None = None
        self.set_gains(frequency_hz, damping_ratio)

    def set_gains(self, frequency_hz: float, damping_ratio: float) -> None:
        """New closed-loop frequency [Hz] and damping ratio; a running hold keeps its set-point and M(q_d)."""
        if not (np.isfinite(frequency_hz) and frequency_hz > 0):
            raise ValueError(f"hold frequency must be positive, got {frequency_hz}")
        if not (np.isfinite(damping_ratio) and damping_ratio > 0):
            raise ValueError(f"hold damping ratio must be positive, got {damping_ratio}")
        self.omega = 2.0 * np.pi * frequency_hz
        self.damping_ratio = damping_ratio
        if self.M_desired is not None:
            self._derive_gains()

    def start(self, q_desired: np.ndarray, M_desired: np.ndarray) -> None:
        """Hold ``q_desired`` [rad], with gains from the inertia ``M_desired`` = M(q_desired)."""
        self.q_desired = np.array(q_desired, dtype=float)
        self.M_desired = np.array(M_desired, dtype=float)
        self._derive_gains()

    def _derive_gains(self) -> None:
        self.K = self.omega**2 * self.M_desired
        self.D = 2.0 * self.damping_ratio * self.omega * self.M_desired

    def torque(self, terms: DynamicsTerms) -> np.ndarray:
        """τ = −K (q − q_d) − D q̇ [Nm]."""
        if self.q_desired is None:
            raise RuntimeError("JointHold.start() was not called")
        return -self.K @ (terms.q - self.q_desired) - self.D @ terms.dq


def orientation_error(R_desired: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotation vector (base axes) that takes R to R_desired: log(R_d Rᵀ) [rad]."""
    return pin.log3(R_desired @ R.T)


@dataclass(frozen=True)
class ImpedanceGains:
    """Gains of :class:`CartesianImpedance`.

    Attributes
    ----------
    translational_stiffness : (3,) tuple
        Stiffness along x, y, z of the base [N/m].
    rotational_stiffness : (3,) tuple
        Stiffness about x, y, z [Nm/rad]. The default 10 keeps the flange roll (joint 7, ≈ 1e-4 kg·m²)
        at ω ≈ 290 rad/s, ω·dt ≈ 0.3 at 1 kHz; 30 would reach 0.5.
    damping_ratio : float
        ζ of the Cartesian axes.
    nullspace_frequency_hz : float
        ω_n/2π of the null-space hold [Hz].
    nullspace_damping_ratio : float
        ζ_n.
    """

    translational_stiffness: tuple[float, float, float] = (800.0, 800.0, 800.0)
    rotational_stiffness: tuple[float, float, float] = (10.0, 10.0, 10.0)
    damping_ratio: float = 0.9
    nullspace_frequency_hz: float = 2.0
    nullspace_damping_ratio: float = 1.0

    def __post_init__(self) -> None:
        stiffness = np.concatenate(
            [np.broadcast_to(self.translational_stiffness, (3,)), np.broadcast_to(self.rotational_stiffness, (3,))]
        ).astype(float)
        if not np.isfinite(stiffness).all() or np.any(stiffness <= 0):
            raise ValueError(f"impedance stiffness must be positive, got {stiffness.tolist()}")
        for name in ("damping_ratio", "nullspace_frequency_hz", "nullspace_damping_ratio"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"impedance {name} must be positive, got {value}")

    @property
    def stiffness(self) -> np.ndarray:
        """K = diag of [translational; rotational] (6,)."""
        return np.concatenate(
            [np.broadcast_to(self.translational_stiffness, (3,)), np.broadcast_to(self.rotational_stiffness, (3,))]
        ).astype(float)


class CartesianImpedance:
    """Cartesian impedance of the flange (position and orientation) with a null-space hold.

    τ = Jᵀ (K e − D (ẋ − ẋ_d)) + N (−K_n (q − q_n) − D_n q̇)

    with e = [p_d − p; log(R_d Rᵀ)] in base axes, D = ζ (Λ^½ K^½ + K^½ Λ^½)
    (damping factorisation design, Λ = (J M⁻¹ Jᵀ)⁻¹), N = I − Jᵀ Λ J M⁻¹ the
    dynamically-consistent null-space projector, and K_n = ω_n² diag M,
    D_n = 2 ζ_n ω_n diag M (inertia-scaled, so the light wrist is not over-stiff).

    Parameters
    ----------
    gains : ImpedanceGains, optional
        Its gains (the defaults of :class:`ImpedanceGains`); :attr:`gains` may be reassigned while it
        runs, which keeps the set-point and the null-space target.
    """

    def __init__(self, gains: ImpedanceGains | None = None) -> None:
        self.gains = gains or ImpedanceGains()
        self.position_desired = np.zeros(3)
        self.rotation_desired = np.eye(3)
        self.velocity_desired = np.zeros(6)
        self.q_null = np.zeros(0)

    @property
    def gains(self) -> ImpedanceGains:
        return self._gains

    @gains.setter
    def gains(self, gains: ImpedanceGains) -> None:
        self._gains = gains
        self.stiffness = gains.stiffness
        self._sqrt_k = np.sqrt(self.stiffness)
        self.damping_ratio = float(gains.damping_ratio)
        self.omega_null = 2.0 * np.pi * gains.nullspace_frequency_hz
        self.zeta_null = float(gains.nullspace_damping_ratio)

    def set_target(self, position: np.ndarray, rotation: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """Set the flange set-point: position [m], rotation (3×3), optional twist [v; ω] (base axes)."""
        position = np.asarray(position, dtype=float)
        rotation = np.asarray(rotation, dtype=float)
        if position.shape != (3,) or not np.isfinite(position).all():
            raise ValueError(f"impedance target position must be a finite 3-vector, got {position}")
        if rotation.shape != (3, 3) or not np.isfinite(rotation).all():
            raise ValueError("impedance target rotation must be a finite 3×3 matrix")
        if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
            raise ValueError("impedance target rotation is not a rotation matrix")
        self.position_desired = position.copy()
        self.rotation_desired = rotation.copy()
        self.velocity_desired = np.zeros(6) if velocity is None else np.asarray(velocity, dtype=float).copy()

    def set_nullspace_target(self, q_null: np.ndarray) -> None:
        """Joint configuration [rad] the redundant DoF is pulled towards."""
        self.q_null = np.asarray(q_null, dtype=float).copy()

    def torque(self, terms: DynamicsTerms) -> np.ndarray:
        """Impedance torque [Nm] at the state of ``terms``."""
        J = terms.J
        error = np.empty(6)
        error[:3] = self.position_desired - terms.position
        error[3:] = orientation_error(self.rotation_desired, terms.rotation)
        velocity_error = J @ terms.dq - self.velocity_desired
        A = J @ terms.M_inv @ J.T
        Lambda, _ = damped_inverse_spd(A, SINGULARITY_EPSILON)
        eigenvalues, vectors = np.linalg.eigh(Lambda)
        sqrt_lambda = (vectors * np.sqrt(np.maximum(eigenvalues, 0.0))) @ vectors.T
        scaled = sqrt_lambda * self._sqrt_k  # Λ^½ K^½ (K diagonal)
        D = self.damping_ratio * (scaled + scaled.T)
        wrench = self.stiffness * error - D @ velocity_error
        tau = J.T @ wrench
        if self.q_null.size:
            m_diag = np.diag(terms.M)
            tau_null = -(self.omega_null**2) * m_diag * (terms.q - self.q_null) - (
                2.0 * self.zeta_null * self.omega_null * m_diag * terms.dq
            )
            N = np.eye(terms.n) - J.T @ Lambda @ J @ terms.M_inv
            tau = tau + N @ tau_null
        return tau


@dataclass(frozen=True, eq=False)
class TargetRamp:
    """A flange set-point moving at constant velocity for a while (the paper's moving experiments).

    p_d(t) = p_0 + v · clip(t − t_start, 0, T), with feed-forward velocity v inside the window.

    Attributes
    ----------
    velocity : (3,) array
        Target velocity v in base axes [m/s].
    start_time : float
        Time t_start at which the target starts to move [s].
    duration : float
        How long it moves, T [s]; 0 = it never moves.
    """

    velocity: np.ndarray
    start_time: float
    duration: float

    def __post_init__(self) -> None:
        velocity = np.array(self.velocity, dtype=float)
        if velocity.shape != (3,) or not np.isfinite(velocity).all():
            raise ValueError(f"ramp velocity must be a finite 3-vector, got {velocity}")
        if not (np.isfinite(self.start_time) and np.isfinite(self.duration) and self.duration >= 0):
            raise ValueError(f"ramp start {self.start_time} / duration {self.duration} must be finite, duration >= 0")
        velocity.setflags(write=False)
        object.__setattr__(self, "velocity", velocity)
        object.__setattr__(self, "start_time", float(self.start_time))
        object.__setattr__(self, "duration", float(self.duration))

    def same_as(self, other: TargetRamp | None) -> bool:
        return (
            other is not None
            and np.array_equal(self.velocity, other.velocity)
            and (self.start_time, self.duration) == (other.start_time, other.duration)
        )

    @property
    def active(self) -> bool:
        return self.duration > 0 and bool(np.any(self.velocity))

    def target(self, time: float, anchor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Set-point position [m] and twist [v; ω] at ``time`` [s] for a ramp that started at ``anchor``."""
        elapsed = min(max(time - self.start_time, 0.0), self.duration)
        moving = self.start_time <= time < self.start_time + self.duration
        twist = np.zeros(6)
        if moving:
            twist[:3] = self.velocity
        return anchor + self.velocity * elapsed, twist
