"""Collision reaction laws: the paper's eq. (6)–(10), our ``projected_exact``, and the simple reactions.

Notation (paper Sec. III)
-------------------------
The 6×n flange Jacobian J (linear rows at the flange point, angular rows, base-aligned
axes) is re-expressed in a task basis whose first axis is the reaction direction d̂
and whose two other linear axes u, w complete it orthonormally::

    J_task = [ d̂ᵀ J_v ; uᵀ J_v ; wᵀ J_v ; J_ω ]  =  [ J_c ; J_R ]

with J_c (1×n) the row along the direction and J_R (5×n) the five rows that should
see no acceleration. With M the joint inertia::

    Ω_c   = (J_c M⁻¹ J_cᵀ)⁻¹                                 (4)
    Ω_R   = (J_R M⁻¹ J_Rᵀ)⁻¹                                 (8)
    N_dyn = I − J_Rᵀ Ω_R J_R M⁻¹                             (7)
    projected:    τ = N_dyn J_cᵀ Ω_c a_des                   (6)
    unprojected:  τ = J_cᵀ Ω_c a_des                         (9)
    reflex:       τ = K_reflex r                             (10)

Every torque here is *added to the hardware's gravity compensation* (FRI
joint-torque mode), so g(q) never appears.

``projected_exact`` (our extension)
-----------------------------------
Eq. (6) makes J_R q̈ = 0 at rest, but its acceleration along d̂ is
J_c M⁻¹ N_dyn J_cᵀ Ω_c a_des, which is smaller than a_des, and once the arm moves
the velocity terms C q̇ and J̇q̇ accelerate the five constrained directions.
``projected_exact`` asks for all six task accelerations at once::

    J_task q̈ + J̇_task q̇ = ẍ_des = [a_des; a_R],   a_R = 0 (or the controller's drift feedback)

With gravity compensated, M q̈ + C q̇ = τ. Among all torques meeting these six
constraints, the one of least acceleration energy ½ (τ − C q̇)ᵀ M⁻¹ (τ − C q̇)
(Gauss' principle, the paper's eq. (3) with six constraints) is, by Lagrange
multipliers,

    τ = C q̇ + J_taskᵀ Λ (ẍ_des − J̇_task q̇),   Λ = (J_task M⁻¹ J_taskᵀ)⁻¹.

Substituting back gives J_task q̈ + J̇_task q̇ = ẍ_des exactly. At q̇ = 0 and
a_R = 0 it reduces to N_dyn J_cᵀ (J_c M⁻¹ N_dyn J_cᵀ)⁻¹ a_des: eq. (6) with the
gain that makes the acceleration along d̂ equal to a_des (both are the unique
solution in the range of J_taskᵀ). The one remaining (null-space) DoF is left
free here; damping it and feedback on drift belong to the caller
(:class:`dcreact_ros.core.controller.ReactionSession`).

Singular configurations
-----------------------
The inverses in (4), (8) and Λ are taken by :func:`damped_inverse_spd`: exact
for eigenvalues ≥ ε, and λ/ε² below, so they stay finite and bounded by 1/ε
as the arm approaches a singularity. ε = :data:`SINGULARITY_EPSILON` = 1e-2
(in the units of J M⁻¹ Jᵀ, 1/kg and 1/(kg·m²)); on the LWR away from
singularities the smallest eigenvalue is about 0.1, so the laws are exact there.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import eigenpy  # Pinocchio's own Eigen bindings: small decompositions ~5× faster than numpy.linalg
import numpy as np

from dcreact_ros.core.model import DynamicsTerms, RobotModel

__all__ = [
    "SINGULARITY_EPSILON",
    "STRATEGIES",
    "TASK_STRATEGIES",
    "TaskSplit",
    "basis_axis_names",
    "damped_inverse_spd",
    "direction_basis",
    "reaction_torque",
    "reaction_torque_from_terms",
    "split_task",
    "unit_direction",
]

#: All reaction strategies, by their public names.
STRATEGIES = ("projected", "unprojected", "projected_exact", "reflex", "zero_gravity", "stop")
#: Strategies that drive the flange along a direction with an a_des profile.
TASK_STRATEGIES = ("projected", "unprojected", "projected_exact")
#: Damping threshold of the inverses near singularities (units of J M⁻¹ Jᵀ).
SINGULARITY_EPSILON = 1e-3


def unit_direction(direction: np.ndarray) -> np.ndarray:
    """Normalise a 3-vector; raise ValueError if it is malformed, zero or not finite."""
    try:
        d = np.asarray(direction, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"direction is not a numeric 3-vector: {exc}") from exc
    if d.shape != (3,):
        raise ValueError(f"direction must have shape (3,), got {d.shape}")
    if not np.isfinite(d).all():
        raise ValueError(f"direction is not finite: {d.tolist()}")
    scale = float(np.abs(d).max())
    if scale < 1e-9:
        raise ValueError(f"direction is zero: {d.tolist()}")
    d = d / scale  # first to the unit box, so that even a vector near 1e308 has a finite norm
    return d / float(np.sqrt(d @ d))


def direction_basis(direction: np.ndarray) -> np.ndarray:
    """Orthonormal basis whose first row is the reaction direction.

    The two other rows are the coordinate axes that follow the direction's
    dominant axis cyclically, made orthogonal to it (x → y, z; y → z, x;
    z → x, y). For a direction along a coordinate axis they are exactly the two
    other axes, as in the paper's figures.

    Parameters
    ----------
    direction : (3,) array
        Reaction direction (any length > 0), in some frame's axes.

    Returns
    -------
    (3, 3) array
        Rows [d̂, u, w], right-handed (w = d̂ × u), in the same axes.
    """
    d = unit_direction(direction)
    k = int(np.argmax(np.abs(d)))
    axis = np.zeros(3)
    axis[(k + 1) % 3] = 1.0
    u = axis - (axis @ d) * d
    u /= np.sqrt(u @ u)
    basis = np.empty((3, 3))
    basis[0] = d
    basis[1] = u
    basis[2] = (d[1] * u[2] - d[2] * u[1], d[2] * u[0] - d[0] * u[2], d[0] * u[1] - d[1] * u[0])  # d̂ × u
    return basis


def basis_axis_names(direction: np.ndarray) -> tuple[str, str, str]:
    """Names of the frame axes that :func:`direction_basis` puts first, second and third.

    A direction along x gives ("x", "y", "z"), along z ("z", "x", "y"); in general the
    dominant axis of the direction and the two that follow it cyclically.
    """
    k = int(np.argmax(np.abs(unit_direction(direction))))
    return tuple("xyz"[(k + i) % 3] for i in range(3))  # type: ignore[return-value]


def damped_inverse_spd(A: np.ndarray, epsilon: float = SINGULARITY_EPSILON) -> tuple[np.ndarray, float]:
    """Inverse of a symmetric positive semi-definite matrix, damped near singularity.

    Each eigenvalue λ is inverted as 1/λ when λ ≥ ε and as λ/ε² below (variable
    damping μ² = ε² − λ²), which is continuous at ε and bounded by 1/ε.

    Parameters
    ----------
    A : (m, m) array
        Symmetric positive semi-definite matrix.
    epsilon : float
        Damping threshold (> 0).

    Returns
    -------
    inverse : (m, m) array
    min_eigenvalue : float
        Smallest eigenvalue of A (conditioning report; < ε means damped).
    """
    solver = eigenpy.SelfAdjointEigenSolver(A)
    eigenvalues, vectors = solver.eigenvalues(), solver.eigenvectors()
    if eigenvalues[0] >= epsilon:
        inv_values = 1.0 / eigenvalues
    else:
        clipped = np.maximum(eigenvalues, 0.0)
        inv_values = np.where(clipped >= epsilon, 1.0 / np.maximum(clipped, epsilon), clipped / epsilon**2)
    return (vectors * inv_values) @ vectors.T, float(eigenvalues[0])


def _damped_reciprocal(value: float, epsilon: float) -> float:
    return 1.0 / value if value >= epsilon else max(value, 0.0) / epsilon**2


@dataclass
class TaskSplit:
    """The paper's task split at one state, for one reaction direction.

    Attributes
    ----------
    basis : (3, 3) array
        Rows [d̂, u, w] in base axes.
    J : (6, n) array
        Task Jacobian [J_c; J_R].
    Jdot_qdot : (6,) array
        J̇q̇ in the same task axes.
    JMinv : (6, n) array
        J M⁻¹.
    A : (6, 6) array
        J M⁻¹ Jᵀ (the inverse task-space inertia).
    Omega_c : float
        Collision inertia Ω_c (4) [kg].
    Omega_R : (5, 5) array
        Ω_R (8).
    min_eigenvalue_R : float
        Smallest eigenvalue of J_R M⁻¹ J_Rᵀ (conditioning; below ε it was damped).
    epsilon : float
        Damping threshold used.
    """

    basis: np.ndarray
    J: np.ndarray
    Jdot_qdot: np.ndarray
    JMinv: np.ndarray
    A: np.ndarray
    Omega_c: float
    Omega_R: np.ndarray
    min_eigenvalue_R: float
    epsilon: float = SINGULARITY_EPSILON
    _n_dyn: np.ndarray | None = field(default=None, repr=False)
    _lambda: tuple[np.ndarray, float] | None = field(default=None, repr=False)

    @property
    def J_c(self) -> np.ndarray:
        return self.J[0]

    @property
    def J_R(self) -> np.ndarray:
        return self.J[1:]

    @property
    def N_dyn(self) -> np.ndarray:
        """Dynamically-consistent null-space projector of J_R (7), (n, n), computed on first use."""
        if self._n_dyn is None:
            n = self.J.shape[1]
            self._n_dyn = np.eye(n) - self.J[1:].T @ self.Omega_R @ self.JMinv[1:]  # (7): I − J_Rᵀ Ω_R J_R M⁻¹
        return self._n_dyn

    @property
    def Lambda(self) -> np.ndarray:
        """Λ = (J M⁻¹ Jᵀ)⁻¹ of the whole six-row task, damped near singularity; computed on first use."""
        if self._lambda is None:
            self._lambda = damped_inverse_spd(self.A, self.epsilon)
        return self._lambda[0]

    @property
    def min_eigenvalue(self) -> float:
        """Smallest eigenvalue of J M⁻¹ Jᵀ (the whole task)."""
        self.Lambda  # noqa: B018 - computes and caches it
        return self._lambda[1]


def split_task(
    terms: DynamicsTerms,
    direction: np.ndarray,
    basis: np.ndarray | None = None,
    epsilon: float = SINGULARITY_EPSILON,
) -> TaskSplit:
    """Split the flange Jacobian along a reaction direction (paper Sec. III).

    Parameters
    ----------
    terms : DynamicsTerms
        Dynamics at the current state (from :meth:`RobotModel.compute`).
    direction : (3,) array
        Reaction direction in base (``lwr_link_0``) axes.
    basis : (3, 3) array, optional
        Rows [d̂, u, w] to use (e.g. the flange axes at the switch); default
        :func:`direction_basis`. Its first row must be the direction.
    epsilon : float
        Damping threshold of the inverses.
    """
    if basis is None:
        basis = direction_basis(direction)
    J = np.empty_like(terms.J)
    J[:3] = basis @ terms.J[:3]
    J[3:] = terms.J[3:]
    jdqd = np.empty(6)
    jdqd[:3] = basis @ terms.Jdot_qdot[:3]
    jdqd[3:] = terms.Jdot_qdot[3:]
    JMinv = J @ terms.M_inv
    A = JMinv @ J.T
    Omega_c = _damped_reciprocal(float(A[0, 0]), epsilon)  # (4)
    Omega_R, min_eig = damped_inverse_spd(A[1:, 1:], epsilon)  # (8)
    return TaskSplit(basis, J, jdqd, JMinv, A, Omega_c, Omega_R, min_eig, epsilon)


def projected_torque(split: TaskSplit, a_des: float) -> np.ndarray:
    """Eq. (6): τ = N_dyn J_cᵀ Ω_c a_des.

    With (7), N_dyn J_cᵀ = J_cᵀ − J_Rᵀ Ω_R (J_R M⁻¹ J_cᵀ), and J_R M⁻¹ J_cᵀ is a column of A
    already at hand: the same product without forming the n×n projector.
    """
    n_dyn_jc = split.J[0] - split.J[1:].T @ (split.Omega_R @ split.A[1:, 0])  # N_dyn J_cᵀ, (6)–(7)
    return n_dyn_jc * (split.Omega_c * a_des)


def unprojected_torque(split: TaskSplit, a_des: float) -> np.ndarray:
    """Eq. (9): τ = J_cᵀ Ω_c a_des."""
    return split.J_c * (split.Omega_c * a_des)


def projected_exact_torque(
    split: TaskSplit,
    velocity_torque: np.ndarray,
    a_des: float,
    constrained_accel: np.ndarray | None = None,
) -> np.ndarray:
    """Our extension: τ = C q̇ + J_taskᵀ Λ (ẍ_des − J̇_task q̇), ẍ_des = [a_des; a_R].

    Parameters
    ----------
    split : TaskSplit
        Task split at the state.
    velocity_torque : (n,) array
        C(q, q̇) q̇ [Nm].
    a_des : float
        Acceleration along the direction [m/s²].
    constrained_accel : (5,) array, optional
        a_R, the accelerations wanted in the five other directions (two linear
        [m/s²], three angular [rad/s²]); zero by default.
    """
    x_des = np.zeros(6)
    x_des[0] = a_des
    if constrained_accel is not None:
        x_des[1:] = constrained_accel
    return velocity_torque + split.J.T @ (split.Lambda @ (x_des - split.Jdot_qdot))


def stop_torque(
    terms: DynamicsTerms, q_hold: np.ndarray, frequency_hz: float = 8.0, damping_ratio: float = 1.0
) -> np.ndarray:
    """``stop``: a stiff, critically damped hold of ``q_hold``.

    τ = M(q) (−ω² (q − q_hold) − 2ζω q̇): the gains scale with the inertia, so
    every joint (the light wrist included) gets the same closed-loop frequency ω,
    and ω·dt = 0.05 at 8 Hz and 1 kHz keeps it far inside the discrete stability limit.
    """
    omega = 2.0 * np.pi * frequency_hz
    return terms.M @ (-(omega**2) * (terms.q - q_hold) - 2.0 * damping_ratio * omega * terms.dq)


def reaction_torque_from_terms(
    terms: DynamicsTerms,
    direction: np.ndarray | None,
    a_des: float,
    strategy: str = "projected",
    *,
    basis: np.ndarray | None = None,
    residual: np.ndarray | None = None,
    k_reflex: float | np.ndarray = 4.0,
    q_hold: np.ndarray | None = None,
    constrained_accel: np.ndarray | None = None,
    epsilon: float = SINGULARITY_EPSILON,
) -> np.ndarray:
    """Reaction torque from precomputed dynamics terms (the 1 kHz path).

    See :func:`reaction_torque` for the parameters; ``terms`` replaces (model, q, dq)
    and must have been computed at the current state.
    """
    if strategy in TASK_STRATEGIES:
        try:
            a_des = float(a_des)
        except (TypeError, ValueError):
            raise ValueError(f"a_des must be a finite number, got {a_des!r}") from None
        if not np.isfinite(a_des):
            raise ValueError(f"a_des must be finite, got {a_des}")
        split = split_task(terms, unit_direction(direction), basis, epsilon)
        if strategy == "projected":
            return projected_torque(split, a_des)
        if strategy == "unprojected":
            return unprojected_torque(split, a_des)
        return projected_exact_torque(split, terms.c, a_des, constrained_accel)
    if strategy == "reflex":
        if residual is None:
            raise ValueError("strategy 'reflex' needs the observer residual r")
        r = np.asarray(residual, dtype=float)
        if r.shape != (terms.n,) or not np.isfinite(r).all():
            raise ValueError(f"residual must be a finite vector of {terms.n} values")
        return np.asarray(k_reflex, dtype=float) * r  # (10): τ = K_reflex r
    if strategy == "zero_gravity":
        return np.zeros(terms.n)  # the hardware compensates gravity; nothing to add
    if strategy == "stop":
        return stop_torque(terms, terms.q if q_hold is None else np.asarray(q_hold, dtype=float))
    raise ValueError(f"unknown strategy {strategy!r}; choose one of {', '.join(STRATEGIES)}")


def reaction_torque(
    model: RobotModel,
    q: np.ndarray,
    dq: np.ndarray,
    direction: np.ndarray | None,
    a_des: float,
    strategy: str = "projected",
    **options: object,
) -> np.ndarray:
    """Joint torque of a reaction law, to add on top of gravity compensation.

    Parameters
    ----------
    model : RobotModel
        The arm (its ``ee_frame`` is the flange).
    q, dq : (n,) arrays
        Joint positions [rad] and velocities [rad/s].
    direction : (3,) array or None
        Reaction direction in ``lwr_link_0`` (base) axes; any length > 0. Only the
        task strategies use it (``None`` is fine for the others).
    a_des : float
        Desired acceleration along the direction [m/s²].
    strategy : str
        ``projected`` (6), ``unprojected`` (9), ``projected_exact`` (ours),
        ``reflex`` (10; needs ``residual=r``), ``zero_gravity`` or ``stop``.
    **options
        ``basis`` (3×3 rows [d̂, u, w]), ``residual`` (r for reflex),
        ``k_reflex`` (default 4), ``q_hold`` (for stop; default q),
        ``constrained_accel`` (a_R for projected_exact), ``epsilon``.

    Returns
    -------
    (n,) array
        Joint torque [Nm]. The call is stateless.

    Raises
    ------
    ValueError
        On a malformed, zero or non-finite direction, a non-finite a_des, arrays of
        the wrong shape, or an unknown strategy.
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {strategy!r}; choose one of {', '.join(STRATEGIES)}")
    terms = model.compute(q, dq, out=None)
    return reaction_torque_from_terms(terms, direction, a_des, strategy, **options)  # type: ignore[arg-type]
