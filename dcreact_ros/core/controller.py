"""The switching reaction controller as a ROS-free state machine.

States::

    HOLD ──┐                     ┌──> POST_REACTION ── reset ──> HOLD
           ├── trigger/collision ┤
    IMPEDANCE ┘    REACTION ─────┘      (any) ── fault ──> FAULT ── reset ──> HOLD

* ``HOLD``: PD+ hold of the configuration at start (or at the last reset).
* ``IMPEDANCE``: Cartesian impedance of the flange to a target (which may move).
* ``REACTION``: a :class:`ReactionSession` of the chosen strategy, along the
  chosen direction, with the a_des profile; it ends when the profile has brought
  the flange to rest at the retreat distance, or after ``reaction_timeout_s``.
* ``POST_REACTION``: hold of the final configuration, or zero gravity.
* ``FAULT``: no torque is produced (the caller publishes nothing, so the
  hardware's watchdog holds the arm); only a reset leaves it.

Every torque leaves through one :class:`~dcreact_ros.core.limits.TorqueLimiter`,
so it is finite, within the effort limits and within the rate limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np
import pinocchio as pin

from dcreact_ros.core.impedance import CartesianImpedance, JointHold, TargetRamp
from dcreact_ros.core.limits import TorqueLimiter
from dcreact_ros.core.model import DynamicsTerms, RobotModel
from dcreact_ros.core.profiles import RetreatProfile, scale_a_des0
from dcreact_ros.core.reaction import (
    STRATEGIES,
    TASK_STRATEGIES,
    direction_basis,
    projected_exact_torque,
    projected_torque,
    reaction_torque_from_terms,
    split_task,
    unit_direction,
    unprojected_torque,
)

__all__ = [
    "ControllerConfig",
    "ControllerState",
    "ReactionConfig",
    "ReactionSession",
    "SwitchingController",
    "estimate_wrench",
    "resolve_direction",
]


class ControllerState(str, Enum):
    HOLD = "HOLD"
    IMPEDANCE = "IMPEDANCE"
    REACTION = "REACTION"
    POST_REACTION = "POST_REACTION"
    FAULT = "FAULT"


def estimate_wrench(J: np.ndarray, residual: np.ndarray, damping: float = 1e-2) -> np.ndarray:
    """Flange wrench from the residual: F = (J Jᵀ + λ² I)⁻¹ J r, the damped pseudo-inverse of Jᵀ.

    Parameters
    ----------
    J : (6, n) array
        Flange Jacobian [v; ω], base-aligned axes.
    residual : (n,) array
        Observer residual r ≈ τ_ext [Nm].
    damping : float
        λ; keeps F bounded near singularities.

    Returns
    -------
    (6,) array
        [force (N); torque (Nm)] at the flange, base axes.
    """
    return np.linalg.solve(J @ J.T + damping**2 * np.eye(6), J @ residual)


def resolve_direction(
    model: RobotModel, q: np.ndarray, vector: np.ndarray, frame: str
) -> tuple[np.ndarray, np.ndarray]:
    """Express a direction given in a URDF frame in base axes, with its task basis.

    Parameters
    ----------
    model : RobotModel
        The arm.
    q : (n,) array
        Configuration at which the frame is taken [rad] (the switch).
    vector : (3,) array
        Direction in ``frame`` axes (any length > 0).
    frame : str
        URDF frame name, e.g. ``lwr_flange`` ("x at the end-effector") or ``lwr_link_0``.

    Returns
    -------
    direction : (3,) array
        Unit direction in base axes.
    basis : (3, 3) array
        Rows [d̂, u, w] in base axes: the frame's own completing axes (so x of the
        flange comes with the flange's y and z).
    """
    basis_in_frame = direction_basis(vector)
    rotation, _ = model.frame_pose(q, frame)
    basis = basis_in_frame @ rotation.T
    return basis[0].copy(), basis


@dataclass
class ReactionConfig:
    """Parameters of a reaction.

    Attributes
    ----------
    strategy : str
        One of :data:`~dcreact_ros.core.reaction.STRATEGIES`.
    a_des0 : float
        a_des,0 [m/s²] of the task strategies.
    retreat_distance : float
        Distance to retreat along the direction [m].
    max_speed, braking : float
        Profile speed cap [m/s] and braking deceleration [m/s²].
    torque_fraction : float
        If > 0, a_des,0 is scaled at the switch so that the largest |τ_j|/τ_max,j
        of the first command equals it (paper Sec. III); 0 keeps ``a_des0``.
    k_reflex : float or (n,) array
        K_reflex of eq. (10).
    reaction_timeout_s : float
        Longest reaction; the time a reflex, stop or zero-gravity reaction lasts [s].
    drift_frequency_hz, drift_damping_ratio : float
        Task-space feedback of ``projected_exact`` on the drift of the five
        constrained directions since the switch.
    nullspace_damping : float
        Damping rate of the null-space motion under ``projected_exact`` [1/s].
    stop_frequency_hz : float
        Closed-loop frequency of the ``stop`` hold [Hz].
    post_reaction : str
        ``hold`` (hold the final configuration) or ``zero_gravity``.
    """

    strategy: str = "projected"
    a_des0: float = 30.0
    retreat_distance: float = 0.2
    max_speed: float = 0.4
    braking: float = 5.0
    torque_fraction: float = 0.0
    k_reflex: float | np.ndarray = 4.0
    reaction_timeout_s: float = 3.0
    drift_frequency_hz: float = 15.0
    drift_damping_ratio: float = 1.0
    nullspace_damping: float = 20.0
    stop_frequency_hz: float = 8.0
    post_reaction: str = "hold"

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {self.strategy!r}; choose one of {', '.join(STRATEGIES)}")
        if self.post_reaction not in ("hold", "zero_gravity"):
            raise ValueError(f"post_reaction must be 'hold' or 'zero_gravity', got {self.post_reaction!r}")
        if not 0.0 <= self.torque_fraction <= 1.0:
            raise ValueError(f"torque_fraction must be in [0, 1], got {self.torque_fraction}")
        for name in ("a_des0", "reaction_timeout_s", "drift_frequency_hz", "drift_damping_ratio"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")

    def profile(self, a_des0: float | None = None) -> RetreatProfile:
        return RetreatProfile(
            a_des0=self.a_des0 if a_des0 is None else a_des0,
            retreat_distance=self.retreat_distance,
            max_speed=self.max_speed,
            braking=self.braking,
        )


class ReactionSession:
    """One reaction, from the switch to its end.

    Parameters
    ----------
    config : ReactionConfig
        The reaction's parameters (copied).
    terms : DynamicsTerms
        Dynamics at the switch.
    direction : (3,) array or None
        Unit direction in base axes (task strategies).
    basis : (3, 3) array or None
        Task basis rows [d̂, u, w] in base axes; default :func:`direction_basis`.
    time : float
        Switch time [s].
    effort_limit : (n,) array
        For ``torque_fraction`` scaling.
    """

    def __init__(
        self,
        config: ReactionConfig,
        terms: DynamicsTerms,
        direction: np.ndarray | None,
        basis: np.ndarray | None,
        time: float,
        effort_limit: np.ndarray,
    ) -> None:
        self.config = replace(config)
        self.strategy = config.strategy
        self.start_time = float(time)
        self.q_switch = terms.q.copy()
        self.position_switch = terms.position.copy()
        self.rotation_switch = terms.rotation.copy()
        self.direction = None if direction is None else unit_direction(direction)
        if self.direction is not None and basis is None:
            basis = direction_basis(self.direction)
        self.basis = None if basis is None else np.array(basis, dtype=float)
        self.a_des0 = float(config.a_des0)
        if self.strategy in TASK_STRATEGIES:
            if self.direction is None:
                raise ValueError(f"strategy {self.strategy!r} needs a direction")
            if config.torque_fraction > 0:
                self.a_des0 = self._scaled_a_des0(terms, effort_limit)
            self.profile: RetreatProfile | None = config.profile(self.a_des0)
        else:
            self.profile = None
        self.travel = 0.0
        self.speed = 0.0
        self.a_des = 0.0
        self.min_eigenvalue_R = math.inf
        self.cause = "trigger"
        self.direction_source = "given"
        self.end_reason = ""
        self._hold = JointHold(config.stop_frequency_hz, 1.0)
        self._hold.start(self.q_switch, terms.M)

    def _scaled_a_des0(self, terms: DynamicsTerms, effort_limit: np.ndarray) -> float:
        split = split_task(terms, self.direction, self.basis)
        if self.strategy == "projected":
            tau1, offset = projected_torque(split, 1.0), None
        elif self.strategy == "unprojected":
            tau1, offset = unprojected_torque(split, 1.0), None
        else:
            offset = projected_exact_torque(split, terms.c, 0.0)
            tau1 = projected_exact_torque(split, terms.c, 1.0) - offset
        return scale_a_des0(tau1, effort_limit, self.config.torque_fraction, offset)

    def torque(self, terms: DynamicsTerms, residual: np.ndarray | None, time: float) -> np.ndarray:
        """The reaction torque at the current state [Nm] (before limiting)."""
        strategy = self.strategy
        if strategy not in TASK_STRATEGIES:
            if strategy == "stop":
                return self._hold.torque(terms)
            if strategy == "reflex" and residual is None:
                raise ValueError("reflex needs the observer residual")
            return reaction_torque_from_terms(
                terms, None, 0.0, strategy, residual=residual, k_reflex=self.config.k_reflex
            )
        displacement = terms.position - self.position_switch
        flange_velocity = terms.J[:3] @ terms.dq
        self.travel = float(self.direction @ displacement)
        self.speed = float(self.direction @ flange_velocity)
        self.a_des = self.profile.a_des(self.travel, self.speed)
        split = split_task(terms, self.direction, self.basis)
        self.min_eigenvalue_R = split.min_eigenvalue_R
        if strategy == "projected":
            return projected_torque(split, self.a_des)
        if strategy == "unprojected":
            return unprojected_torque(split, self.a_des)
        return self._projected_exact(terms, split, displacement)

    def _projected_exact(self, terms: DynamicsTerms, split, displacement: np.ndarray) -> np.ndarray:
        # Feedback on the drift of the five constrained directions since the switch
        # (feed-forward alone drifts through discretisation): ë_R = −ω² e_R − 2ζω ė_R.
        omega = 2.0 * np.pi * self.config.drift_frequency_hz
        zeta = self.config.drift_damping_ratio
        drift = np.empty(5)
        drift[:2] = self.basis[1:] @ displacement
        drift[2:] = pin.log3(terms.rotation @ self.rotation_switch.T)
        drift_rate = split.J[1:] @ terms.dq
        constrained_accel = -(omega**2) * drift - 2.0 * zeta * omega * drift_rate
        tau = projected_exact_torque(split, terms.c, self.a_des, constrained_accel)
        # Damp the one redundant DoF through the dynamically-consistent null space of the whole
        # task, N = I − Jᵀ Λ J M⁻¹, which leaves the six task accelerations unchanged:
        # N (−d M q̇) = −d (M q̇ − Jᵀ Λ J q̇).
        damping = self.config.nullspace_damping
        if damping > 0.0:
            tau -= damping * (terms.M @ terms.dq - split.J.T @ (split.Lambda @ (split.J @ terms.dq)))
        return tau

    def timed_out(self, time: float) -> bool:
        """Whether ``reaction_timeout_s`` has passed at ``time`` [s]."""
        return time - self.start_time >= self.config.reaction_timeout_s

    def finished(self, time: float) -> bool:
        """Whether the reaction is over at ``time`` [s]."""
        if self.timed_out(time):
            return True
        return self.profile is not None and self.profile.finished(self.travel, self.speed)


@dataclass
class ControllerConfig:
    """Parameters of the switching controller.

    Attributes
    ----------
    initial_mode : str
        ``hold`` or ``impedance``: the state before a reaction.
    hold_frequency_hz, hold_damping_ratio : float
        PD+ hold gains (inertia-scaled, see :class:`JointHold`).
    impedance : CartesianImpedance
        The pre-collision impedance (its gains).
    ramp : TargetRamp, optional
        In IMPEDANCE, move the set-point from the start pose with this ramp (the paper's moving
        experiments); a target given with :meth:`SwitchingController.set_impedance_target` replaces it.
    reaction : ReactionConfig
        The reaction.
    rate_limit : float
        Largest torque change [Nm/s].
    limit_fraction : float
        Commands stay within this fraction of the effort limits.
    speed_guard : float
        A reaction ends (and the arm is held) when a joint speed exceeds this fraction of its URDF
        limit; 0 disables the guard.
    """

    initial_mode: str = "hold"
    hold_frequency_hz: float = 5.0
    hold_damping_ratio: float = 1.0
    impedance: CartesianImpedance = field(default_factory=CartesianImpedance)
    ramp: TargetRamp | None = None
    reaction: ReactionConfig = field(default_factory=ReactionConfig)
    rate_limit: float = 5.0e4
    limit_fraction: float = 1.0
    speed_guard: float = 1.1

    def __post_init__(self) -> None:
        if self.initial_mode not in ("hold", "impedance"):
            raise ValueError(f"initial_mode must be 'hold' or 'impedance', got {self.initial_mode!r}")


class SwitchingController:
    """HOLD/IMPEDANCE → REACTION → POST_REACTION, with FAULT, as a pure function of its inputs.

    Call :meth:`update` once per state sample; it returns the torque to command
    (on top of gravity compensation), or ``None`` in ``FAULT``.

    Parameters
    ----------
    model : RobotModel
        The arm.
    config : ControllerConfig
        Gains and reaction parameters.
    """

    def __init__(self, model: RobotModel, config: ControllerConfig | None = None) -> None:
        self.model = model
        self.config = config or ControllerConfig()
        self.terms = DynamicsTerms(model.n)
        self.state = ControllerState.HOLD
        self.session: ReactionSession | None = None
        self.fault_reason = ""
        self.transitions: list[tuple[float, ControllerState]] = []
        self.limiter = TorqueLimiter(
            model.effort_limit, self.config.rate_limit, self.config.limit_fraction, preserve_direction=True
        )
        self._hold = JointHold(self.config.hold_frequency_hz, self.config.hold_damping_ratio)
        self._post_hold = JointHold(self.config.hold_frequency_hz, self.config.hold_damping_ratio)
        self._started = False
        self._pending: tuple[np.ndarray | None, np.ndarray | None, str] | None = None
        self._last_time: float | None = None
        self.speed_guard_stops = 0
        self._speed_guard_fraction = math.nan  # ≠ any value: the limit is derived on first use
        self._speed_guard_limit = np.zeros(model.n)
        #: Time [s] at which the speed guard last ended a reaction (None: never).
        self.speed_guard_stop_time: float | None = None
        self._explicit_target = False
        self._anchor_position = np.zeros(3)
        self._anchor_rotation = np.eye(3)
        self.last_torque = np.zeros(model.n)

    # ------------------------------------------------------------------ events
    def request_reaction(
        self, direction: np.ndarray | None = None, basis: np.ndarray | None = None, cause: str = "trigger"
    ) -> bool:
        """Ask for a reaction at the next :meth:`update` (direction in base axes; ``None`` = automatic).

        Returns False (and does nothing) unless the controller is in HOLD or IMPEDANCE.
        """
        if self.state not in (ControllerState.HOLD, ControllerState.IMPEDANCE) or self._pending is not None:
            return False
        self._pending = (
            None if direction is None else unit_direction(direction),
            None if basis is None else np.asarray(basis, float),
            cause,
        )
        return True

    def fault(self, reason: str, time: float) -> None:
        """Enter FAULT (no torque until :meth:`reset`)."""
        if self.state is not ControllerState.FAULT:
            self.fault_reason = reason
            self._set_state(ControllerState.FAULT, time)
        self.session = None
        self._pending = None

    def reset(self, time: float) -> None:
        """Back to the initial mode at the current configuration (clears reactions and faults).

        The impedance set-point restarts at the current pose: neither an earlier target nor the
        scripted ramp (which belongs to the run before the reaction) pulls the arm back.
        """
        self._explicit_target = False
        self.config.ramp = None
        self.session = None
        self._pending = None
        self.fault_reason = ""
        self._started = False
        if self.state is ControllerState.FAULT:
            # Nothing was commanded in FAULT (the hardware held the arm): start from no torque.
            self.limiter.reset(np.zeros(self.model.n))
            self._last_time = None
        else:
            # The commands go on: the new law's first torque joins the last one within the rate limit.
            self.limiter.reset(self.last_torque)
        self._set_state(ControllerState.HOLD, time)

    def set_reaction_config(self, reaction: ReactionConfig) -> None:
        """Use new reaction parameters from the next reaction on (a running one keeps its own)."""
        self.config.reaction = replace(reaction)

    def set_impedance_target(
        self, position: np.ndarray, rotation: np.ndarray, velocity: np.ndarray | None = None
    ) -> None:
        """New impedance set-point (base frame); it replaces any scripted ramp."""
        self.config.impedance.set_target(position, rotation, velocity)
        self._explicit_target = True

    # ------------------------------------------------------------------ cycle
    def update(
        self,
        time: float,
        q: np.ndarray,
        dq: np.ndarray,
        residual: np.ndarray | None = None,
        *,
        check: bool = True,
    ) -> np.ndarray | None:
        """One control cycle.

        Parameters
        ----------
        time : float
            Sample time [s].
        q, dq : (n,) arrays
            Measured joint positions [rad] and velocities [rad/s]. With ``check`` they are
            validated here (invalid input raises ValueError and leaves the state unchanged);
            a caller that already validated them passes ``check=False``.
        residual : (n,) array, optional
            Latest observer residual [Nm] (needed by ``reflex`` and the automatic direction).

        Returns
        -------
        (n,) array or None
            Limited torque command [Nm], or ``None`` in FAULT.
        """
        if self.state is ControllerState.FAULT:
            if check:
                self.model.check_vector(q, "q")
                self.model.check_vector(dq, "dq")
            return None
        mass, velocity_terms = self._terms_needed()
        terms = self.model.compute(q, dq, mass=mass, velocity_terms=velocity_terms, out=self.terms, check=check)
        if not self._started:
            self._start(terms, time)
        if self._pending is not None:
            self._switch_to_reaction(terms, residual, time)
        if self.state is ControllerState.REACTION:
            guard = self.config.speed_guard
            if guard != self._speed_guard_fraction:  # the config may be changed at run time
                self._speed_guard_fraction = guard
                self._speed_guard_limit = guard * self.model.velocity_limit
            if guard > 0.0 and np.any(np.abs(terms.dq) > self._speed_guard_limit):
                # The reaction drives a joint past its speed limit (near a singularity, or an unstable
                # reflex): end it here and hold, before the hardware's own speed monitoring stops the arm.
                self.speed_guard_stops += 1
                self.speed_guard_stop_time = float(time)
                self.session.end_reason = "speed_guard"
                self._enter_post_reaction(terms, time)
            elif self.session.finished(time):
                self.session.end_reason = "timeout" if self.session.timed_out(time) else "at_rest"
                self._enter_post_reaction(terms, time)
        tau = self._law(terms, residual, time)
        dt = 0.0 if self._last_time is None else max(time - self._last_time, 0.0)
        self._last_time = time
        out = self.limiter.apply(tau, dt)
        self.last_torque = out
        return out

    def _terms_needed(self) -> tuple[bool, bool]:
        """Which optional dynamics terms this cycle's law needs: (M, velocity terms)."""
        if not self._started or self._pending is not None:
            return True, True  # a start or a switch builds gains and scales from the full set
        state = self.state
        if state is ControllerState.IMPEDANCE:
            return True, False
        if state is ControllerState.REACTION and self.session.strategy == "projected_exact":
            return True, True
        return False, False

    def _mass(self, terms: DynamicsTerms) -> np.ndarray:
        return terms.M if terms.has_mass_matrix else self.model.mass_matrix(terms.q)

    def _start(self, terms: DynamicsTerms, time: float) -> None:
        self._started = True
        self._hold.start(terms.q, terms.M)
        if self.config.initial_mode == "impedance":
            imp = self.config.impedance
            self._anchor_position = terms.position.copy()
            self._anchor_rotation = terms.rotation.copy()
            if not self._explicit_target:
                imp.set_target(terms.position, terms.rotation)
            imp.set_nullspace_target(terms.q)
            self._set_state(ControllerState.IMPEDANCE, time)
        else:
            self._set_state(ControllerState.HOLD, time)

    def _switch_to_reaction(self, terms: DynamicsTerms, residual: np.ndarray | None, time: float) -> None:
        direction, basis, cause = self._pending
        self._pending = None
        config = self.config.reaction
        source = "given"
        if config.strategy in TASK_STRATEGIES and direction is None:
            try:
                direction = self.automatic_direction(terms, residual)
                source = "contact_force"
            except ValueError:
                # Nothing to move away from: the safe choice is to stop where we are.
                config = replace(config, strategy="stop")
                source = "none_stop"
        self.session = ReactionSession(config, terms, direction, basis, time, self.model.effort_limit)
        self.session.cause = cause
        self.session.direction_source = source
        self._set_state(ControllerState.REACTION, time)

    def automatic_direction(self, terms: DynamicsTerms, residual: np.ndarray | None) -> np.ndarray:
        """Away from the estimated contact force: the force the obstacle exerts on the flange.

        Raises ValueError when there is no usable residual (no force to move away from).
        """
        if residual is None:
            raise ValueError("no reaction direction given and no residual to estimate the contact force from")
        force = estimate_wrench(terms.J, np.asarray(residual, float))[:3]
        return unit_direction(force)

    def _enter_post_reaction(self, terms: DynamicsTerms, time: float) -> None:
        self._post_hold.start(terms.q, self._mass(terms))
        self._set_state(ControllerState.POST_REACTION, time)

    def _law(self, terms: DynamicsTerms, residual: np.ndarray | None, time: float) -> np.ndarray:
        state = self.state
        if state is ControllerState.HOLD:
            return self._hold.torque(terms)
        if state is ControllerState.IMPEDANCE:
            ramp = self.config.ramp
            if ramp is not None and ramp.active and not self._explicit_target:
                position, twist = ramp.target(time, self._anchor_position)
                self.config.impedance.set_target(position, self._anchor_rotation, twist)
            return self.config.impedance.torque(terms)
        if state is ControllerState.REACTION:
            return self.session.torque(terms, residual, time)
        # POST_REACTION
        if self.session is not None and "zero_gravity" in (self.session.strategy, self.session.config.post_reaction):
            return np.zeros(terms.n)
        return self._post_hold.torque(terms)

    def _set_state(self, state: ControllerState, time: float) -> None:
        if state is not self.state or not self.transitions:
            self.transitions.append((float(time), state))
        self.state = state
