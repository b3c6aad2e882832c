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
  hardware's watchdog holds the arm); only a reset leaves it. For hardware that
  applies its last command for ever instead (ros2_control's forward command
  controller), ``zero_torque_on_fault`` hands out one zero torque on entering it
  (:meth:`SwitchingController.take_fault_command`).

Every torque leaves through one :class:`~dcreact_ros.core.limits.TorqueLimiter`,
so it is finite, within the effort limits and within the rate limit.

Configuration
-------------
:class:`ControllerConfig` (with its :class:`ReactionConfig` and
:class:`~dcreact_ros.core.impedance.ImpedanceGains`) is frozen, built once from the validated
parameters, and checked against the robot by :func:`check_config`.
:meth:`SwitchingController.reconfigure` applies a new one between two cycles, the way
ros2_controllers' ``AdmittanceRule::apply_parameters_update()`` refreshes every derived member in
one place: the holds keep their set-points and get the new gains, the impedance keeps its
set-point and null-space target, the limiter keeps its last command; the state, a running
reaction and a pending request are kept. Reaction settings apply to the next reaction.

Requests
--------
A reaction is asked for once, with its cause (:meth:`SwitchingController.request_reaction`, or a
rising edge of the collision state, :meth:`SwitchingController.observe_collision`, or
``trigger_at_s``), optionally with a direction in a frame of the URDF. The direction is resolved at
the switch, in this order: the request's own, the last one given to
:meth:`SwitchingController.set_direction` (e.g. ``/reaction/direction``), the configured one, else
away from the contact force estimated from the residual. :meth:`ReactionSession.describe` says what
the reaction does (what ``/reaction/active`` publishes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np
import pinocchio as pin

from dcreact_ros.core.friction import FrictionModel
from dcreact_ros.core.impedance import CartesianImpedance, ImpedanceGains, JointHold, TargetRamp
from dcreact_ros.core.limits import TorqueLimiter
from dcreact_ros.core.model import DynamicsTerms, RobotModel
from dcreact_ros.core.observer import flange_wrench
from dcreact_ros.core.profiles import PROFILES, LinearProfile, PulseProfile, RetreatProfile, make_profile, scale_a_des0
from dcreact_ros.core.reaction import (
    STRATEGIES,
    TASK_STRATEGIES,
    basis_axis_names,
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
    "check_config",
    "resolve_direction",
]


class ControllerState(str, Enum):
    HOLD = "HOLD"
    IMPEDANCE = "IMPEDANCE"
    REACTION = "REACTION"
    POST_REACTION = "POST_REACTION"
    FAULT = "FAULT"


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


@dataclass(frozen=True, eq=False)
class ReactionConfig:
    """Parameters of a reaction (frozen; a new one applies to the next reaction).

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
    k_reflex : float or (n,) tuple
        K_reflex of eq. (10) [1].
    reaction_timeout_s : float
        Longest reaction; the time a reflex, stop or zero-gravity reaction lasts [s].
    drift_frequency_hz, drift_damping_ratio : float
        Task-space feedback of ``projected_exact`` on the drift of the five
        constrained directions since the switch [Hz], [1].
    nullspace_damping : float
        Damping rate of the null-space motion under ``projected_exact`` [1/s].
    stop_frequency_hz : float
        Closed-loop frequency of the ``stop`` hold [Hz].
    post_reaction : str
        ``hold`` (hold the final configuration) or ``zero_gravity``.
    profile : str
        The a_des profile (:data:`~dcreact_ros.core.profiles.PROFILES`): ``retreat`` (to rest at
        ``retreat_distance`` under the speed cap), ``linear`` (falling with the travel to 0 at
        ``retreat_distance``) or ``pulse`` (a_des,0 for ``pulse_duration_s``).
    pulse_duration_s : float
        Length of the ``pulse`` profile [s].
    direction : (3,) tuple
        Default direction, in ``direction_frame`` axes; all zero = not set (then the request's, the
        last one set, or away from the estimated contact force).
    direction_frame : str
        URDF frame of ``direction`` (taken at the switch); '' = the model's end effector
        (``ee_frame``). Checked against the robot by :func:`check_config`.
    """

    strategy: str = "projected"
    a_des0: float = 30.0
    retreat_distance: float = 0.2
    max_speed: float = 0.4
    braking: float = 5.0
    torque_fraction: float = 0.0
    k_reflex: float | tuple[float, ...] = 4.0
    reaction_timeout_s: float = 3.0
    drift_frequency_hz: float = 15.0
    drift_damping_ratio: float = 1.0
    nullspace_damping: float = 20.0
    stop_frequency_hz: float = 8.0
    post_reaction: str = "hold"
    profile: str = "retreat"
    pulse_duration_s: float = 0.05
    direction: tuple[float, float, float] = (0.0, 0.0, 0.0)
    direction_frame: str = ""

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {self.strategy!r}; choose one of {', '.join(STRATEGIES)}")
        if self.profile not in PROFILES:
            raise ValueError(f"unknown profile {self.profile!r}; choose one of {', '.join(PROFILES)}")
        if self.post_reaction not in ("hold", "zero_gravity"):
            raise ValueError(f"post_reaction must be 'hold' or 'zero_gravity', got {self.post_reaction!r}")
        if not 0.0 <= self.torque_fraction <= 1.0:
            raise ValueError(f"torque_fraction must be in [0, 1], got {self.torque_fraction}")
        for name in (
            "a_des0",
            "reaction_timeout_s",
            "drift_frequency_hz",
            "drift_damping_ratio",
            "stop_frequency_hz",
            "pulse_duration_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")
        if not (math.isfinite(self.nullspace_damping) and self.nullspace_damping >= 0):
            raise ValueError(f"nullspace_damping must be >= 0, got {self.nullspace_damping}")
        k_reflex = np.asarray(self.k_reflex, dtype=float)
        if not np.isfinite(k_reflex).all() or np.any(k_reflex < 0):
            raise ValueError(f"k_reflex must be finite and >= 0, got {k_reflex.tolist()}")
        object.__setattr__(self, "k_reflex", float(k_reflex) if k_reflex.ndim == 0 else tuple(k_reflex.tolist()))
        direction = np.asarray(self.direction, dtype=float)
        if direction.shape != (3,) or not np.isfinite(direction).all():
            raise ValueError(f"direction must be 3 finite values, got {direction.tolist()}")
        if np.any(direction):
            unit_direction(direction)  # raises when it is too short to normalise
        object.__setattr__(self, "direction", tuple(direction.tolist()))
        # The reaction's a_des profile, built once per configuration.
        object.__setattr__(self, "_profile", self.a_des_profile())

    @property
    def has_direction(self) -> bool:
        return any(self.direction)

    def a_des_profile(self, a_des0: float | None = None) -> RetreatProfile | LinearProfile | PulseProfile:
        """The a_des profile (with a scaled a_des,0 when given)."""
        return make_profile(
            self.profile,
            self.a_des0 if a_des0 is None else a_des0,
            self.retreat_distance,
            self.max_speed,
            self.braking,
            self.pulse_duration_s,
        )


@dataclass(frozen=True)
class ResolvedDirection:
    """A reaction direction in base axes, with its task basis and where it came from.

    Attributes
    ----------
    direction : (3,) array
        Unit direction in base axes.
    basis : (3, 3) array
        Rows [d̂, u, w] in base axes.
    frame : str
        The frame whose axes the basis rows are (at the switch), e.g. ``lwr_flange``.
    axes : (3,) tuple of str
        Which axes of ``frame`` the rows are, e.g. ("x", "y", "z").
    source : str
        ``given`` (request, set or configured) or ``contact_force``.
    """

    direction: np.ndarray
    basis: np.ndarray
    frame: str
    axes: tuple[str, str, str]
    source: str


class ReactionSession:
    """One reaction, from the switch to its end.

    Parameters
    ----------
    config : ReactionConfig
        The reaction's parameters (frozen: kept for the whole reaction).
    terms : DynamicsTerms
        Dynamics at the switch.
    direction : (3,) array, ResolvedDirection or None
        Direction in base axes (task strategies); a bare vector gets :func:`direction_basis`.
    time : float
        Switch time [s].
    effort_limit : (n,) array
        For ``torque_fraction`` scaling.
    cause : str
        Why it started (``trigger``, ``collision``, ``scheduled``, ...).
    """

    def __init__(
        self,
        config: ReactionConfig,
        terms: DynamicsTerms,
        direction: np.ndarray | ResolvedDirection | None,
        time: float,
        effort_limit: np.ndarray,
        cause: str = "trigger",
    ) -> None:
        self.config = config
        self.strategy = config.strategy
        self.start_time = float(time)
        self.q_switch = terms.q.copy()
        self.position_switch = terms.position.copy()
        self.rotation_switch = terms.rotation.copy()
        if direction is not None and not isinstance(direction, ResolvedDirection):
            unit = unit_direction(direction)
            direction = ResolvedDirection(unit, direction_basis(unit), "", basis_axis_names(unit), "given")
        self.resolved = direction
        self.direction = None if direction is None else direction.direction.copy()
        self.basis = None if direction is None else np.array(direction.basis, dtype=float)
        self.a_des0 = float(config.a_des0)
        if self.strategy in TASK_STRATEGIES:
            if self.direction is None:
                raise ValueError(f"strategy {self.strategy!r} needs a direction")
            if config.torque_fraction > 0:
                self.a_des0 = self._scaled_a_des0(terms, effort_limit)
                self.profile: RetreatProfile | LinearProfile | PulseProfile | None = config.a_des_profile(self.a_des0)
            else:
                self.profile = config._profile
        else:
            self.profile = None
        self.travel = 0.0
        self.speed = 0.0
        self.a_des = 0.0
        self.min_eigenvalue_R = math.inf
        self.cause = cause
        self.direction_source = "none" if direction is None else direction.source
        self.end_reason = ""
        self._k_reflex = np.asarray(config.k_reflex, dtype=float)
        self._hold = JointHold(config.stop_frequency_hz, 1.0)
        self._hold.start(self.q_switch, terms.M)

    def describe(self, base_frame: str) -> dict[str, object]:
        """What this reaction does, as ``/reaction/active`` publishes it (JSON-ready).

        Keys: strategy, a_des0 (task strategies), direction_base and basis_base (base axes),
        direction_source, cause, time_s, retreat_distance, and the frame and axes the basis rows are.
        """
        resolved = self.resolved
        task = self.strategy in TASK_STRATEGIES
        return {
            "strategy": self.strategy,
            "a_des0": self.a_des0 if task else None,
            "direction_base": None if resolved is None else resolved.direction.tolist(),
            "basis_base": None if resolved is None else resolved.basis.tolist(),
            "direction_source": self.direction_source,
            "cause": self.cause,
            "time_s": self.start_time,
            "retreat_distance": self.config.retreat_distance,
            "profile": self.config.profile if task else None,
            "frame": (resolved.frame or base_frame) if resolved is not None else base_frame,
            "axes": list(resolved.axes) if resolved is not None else ["x", "y", "z"],
        }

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
            return reaction_torque_from_terms(terms, None, 0.0, strategy, residual=residual, k_reflex=self._k_reflex)
        displacement = terms.position - self.position_switch
        flange_velocity = terms.J[:3] @ terms.dq
        self.travel = float(self.direction @ displacement)
        self.speed = float(self.direction @ flange_velocity)
        self.a_des = self.profile.a_des(self.travel, self.speed, time - self.start_time)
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
        return self.profile is not None and self.profile.finished(self.travel, self.speed, time - self.start_time)


@dataclass(frozen=True, eq=False)
class ControllerConfig:
    """Parameters of the switching controller (frozen; see :meth:`SwitchingController.reconfigure`).

    Attributes
    ----------
    initial_mode : str
        ``hold`` or ``impedance``: the state before a reaction (at start and after a reset).
    hold_frequency_hz, hold_damping_ratio : float
        PD+ hold gains (inertia-scaled, see :class:`JointHold`) [Hz], [1]; also the post-reaction hold.
    impedance : ImpedanceGains
        The pre-collision impedance's gains.
    ramp : TargetRamp, optional
        In IMPEDANCE, move the set-point from the start pose with this ramp (the paper's moving
        experiments); a target given with :meth:`SwitchingController.set_impedance_target` replaces it.
        It belongs to the run's start: it cannot change at run time.
    reaction : ReactionConfig
        The next reaction.
    rate_limit : float
        Largest torque change [Nm/s]; ``inf`` = none.
    limit_fraction : float
        Commands stay within this fraction of the effort limits.
    speed_guard : float
        A reaction ends (and the arm is held) when a joint speed exceeds this fraction of its URDF
        limit; 0 disables the guard.
    trigger_on_collision : bool
        A rising edge of the collision state starts a reaction.
    trigger_at_s : float
        A reaction starts at the first state stamped at or after this time (once) [s]; negative = off.
    zero_torque_on_fault : bool
        On entering FAULT, hand out one zero torque (:meth:`SwitchingController.take_fault_command`) to
        send before falling silent: for hardware that applies its last command until the next one, for
        ever (ros2_control's forward command controller), where silence would leave the last torque
        acting. False: nothing (the hardware's watchdog holds the arm).
    add_gravity : bool
        Add g(q) to every command: for hardware that does not compensate gravity itself (a Gazebo or
        MuJoCo ros2_control robot); the LWR's FRI and Franka's interface do (False, the default).
    friction : FrictionModel or None
        Friction compensation: the model's torque for the measured joint speed is added to every
        command (before the limiter), so the law's torque is what the arm gets past its friction
        (the remedy the paper names for its hardware results, its refs. [25], [26]). None = off.
    """

    initial_mode: str = "hold"
    hold_frequency_hz: float = 5.0
    hold_damping_ratio: float = 1.0
    impedance: ImpedanceGains = field(default_factory=ImpedanceGains)
    ramp: TargetRamp | None = None
    reaction: ReactionConfig = field(default_factory=ReactionConfig)
    rate_limit: float = 5.0e4
    limit_fraction: float = 1.0
    speed_guard: float = 1.1
    trigger_on_collision: bool = True
    trigger_at_s: float = -1.0
    zero_torque_on_fault: bool = False
    add_gravity: bool = False
    friction: FrictionModel | None = None

    def __post_init__(self) -> None:
        if self.initial_mode not in ("hold", "impedance"):
            raise ValueError(f"initial_mode must be 'hold' or 'impedance', got {self.initial_mode!r}")
        for name in ("hold_frequency_hz", "hold_damping_ratio"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")
        if not self.rate_limit > 0:  # inf = no rate limit
            raise ValueError(f"rate_limit must be positive, got {self.rate_limit}")
        if not 0.0 < self.limit_fraction <= 1.0:
            raise ValueError(f"limit_fraction must be in (0, 1], got {self.limit_fraction}")
        if not (math.isfinite(self.speed_guard) and self.speed_guard >= 0):
            raise ValueError(f"speed_guard must be >= 0, got {self.speed_guard}")
        if not math.isfinite(self.trigger_at_s):
            raise ValueError(f"trigger_at_s must be finite, got {self.trigger_at_s}")
        if self.ramp is not None and not self.ramp.active:
            object.__setattr__(self, "ramp", None)


def check_config(model: RobotModel, config: ControllerConfig) -> None:
    """The checks of a configuration that need the robot; raises ValueError with the reason.

    The configured direction's frame must be a frame of the URDF (it is taken at the switch).
    """
    frame = config.reaction.direction_frame
    if frame and frame not in model.frame_names():
        raise ValueError(f"direction_frame {frame!r} is not a frame of the URDF")
    if config.friction is not None and len(config.friction.coulomb_nm) != model.n:
        raise ValueError(
            f"friction compensation has values for {len(config.friction.coulomb_nm)} joints, the URDF has {model.n}"
        )


class SwitchingController:
    """HOLD/IMPEDANCE → REACTION → POST_REACTION, with FAULT, as a pure function of its inputs.

    Call :meth:`update` once per state sample; it returns the torque to command
    (on top of gravity compensation), or ``None`` in ``FAULT``.

    Parameters
    ----------
    model : RobotModel
        The arm.
    config : ControllerConfig
        Gains and reaction parameters (checked with :func:`check_config`).

    Attributes
    ----------
    reactions : int
        Reactions started so far (a new value means a new :attr:`session` to report).
    ignored_requests : int
        Requests refused because a reaction was running, pending or the controller was in FAULT.
    unusable_states : int
        States the law could not handle (e.g. a finite |q̇| ~ 1e308 that overflows it): each ends in FAULT.
    safe_commands : int
        Zero torques handed out on entering FAULT (``zero_torque_on_fault``).
    """

    def __init__(self, model: RobotModel, config: ControllerConfig | None = None) -> None:
        self.model = model
        config = config or ControllerConfig()
        check_config(model, config)
        self.config = config
        self.terms = DynamicsTerms(model.n)
        self.state = ControllerState.HOLD
        self.session: ReactionSession | None = None
        self.fault_reason = ""
        self.transitions: list[tuple[float, ControllerState]] = []
        self.limiter = TorqueLimiter(
            model.effort_limit, config.rate_limit, config.limit_fraction, preserve_direction=True
        )
        self._hold = JointHold(config.hold_frequency_hz, config.hold_damping_ratio)
        self._post_hold = JointHold(config.hold_frequency_hz, config.hold_damping_ratio)
        self.impedance = CartesianImpedance(config.impedance)
        self._speed_guard_limit = config.speed_guard * model.velocity_limit
        self._started = False
        self._pending: tuple[str, ResolvedDirection | None] | None = None
        self._direction_set: tuple[np.ndarray, str] | None = None
        self._last_time: float | None = None
        self._state_seen = False  # terms hold a state's dynamics (from the first cycle on)
        self._scheduled_done = False
        self._collision = False
        self._ramp_enabled = True
        self.residual: np.ndarray | None = None
        self.reactions = 0
        self.ignored_requests = 0
        self.unusable_states = 0
        self.safe_commands = 0
        self._fault_command_due = False
        self.speed_guard_stops = 0
        #: Time [s] at which the speed guard last ended a reaction (None: never).
        self.speed_guard_stop_time: float | None = None
        self._explicit_target = False
        self._anchor_position = np.zeros(3)
        self._anchor_rotation = np.eye(3)
        self.last_torque = np.zeros(model.n)

    # ------------------------------------------------------------------ configuration
    def reconfigure(self, config: ControllerConfig) -> None:
        """Use ``config`` from the next cycle on, keeping the state (call it between two cycles).

        Rebuilt: the gains of the joint holds (at their current set-points and inertia), the
        impedance gains (at its current set-point and null-space target), the limiter's bounds (it
        keeps its last command, so the next one joins it within the rate limit), the speed guard's
        limit. Kept: the state, the set-points, a running reaction (which keeps its own settings), a
        pending request, the collision latch, a direction set with :meth:`set_direction`.
        ``initial_mode`` applies at the next :meth:`reset`; the reaction settings at the next reaction; a
        changed ``trigger_at_s`` fires once more, at its new time.

        Raises
        ------
        ValueError
            If ``config`` is invalid for this robot (:func:`check_config`) or changes the scripted ramp;
            nothing changes then.
        """
        check_config(self.model, config)
        if config.trigger_at_s != self.config.trigger_at_s:
            self._scheduled_done = False  # a new scripted trigger time: it fires once more
        old_ramp = self.config.ramp
        same_ramp = config.ramp.same_as(old_ramp) if config.ramp is not None else old_ramp is None
        if not same_ramp:
            raise ValueError("the scripted impedance ramp (trajectory_*) cannot change at run time")
        self.config = config
        for hold in (self._hold, self._post_hold):
            hold.set_gains(config.hold_frequency_hz, config.hold_damping_ratio)
        self.impedance.gains = config.impedance
        self.limiter.limit = self.model.effort_limit * config.limit_fraction
        self.limiter.rate_limit = np.full(self.model.n, config.rate_limit)
        self._speed_guard_limit = config.speed_guard * self.model.velocity_limit

    # ------------------------------------------------------------------ events
    def request_reaction(
        self, cause: str = "trigger", direction: np.ndarray | None = None, frame: str | None = None
    ) -> bool:
        """Ask for a reaction at the next :meth:`update`.

        Parameters
        ----------
        cause : str
            Why (reported in :meth:`ReactionSession.describe`).
        direction : (3,) array, optional
            Direction of this reaction, in ``frame`` axes (taken at the switch); by default the one
            set with :meth:`set_direction`, else the configured one, else away from the contact force.
        frame : str, optional
            URDF frame of ``direction``; the base by default.

        Returns
        -------
        bool
            False (counted in :attr:`ignored_requests`) unless the controller is in HOLD or IMPEDANCE
            with no request pending.

        Raises
        ------
        ValueError
            If ``direction`` is zero or not finite, or ``frame`` is not a frame of the URDF.
        """
        given = None if direction is None else self._checked_direction(direction, frame or self.model.base_frame)
        if self.state not in (ControllerState.HOLD, ControllerState.IMPEDANCE) or self._pending is not None:
            self.ignored_requests += 1
            return False
        self._pending = (cause, given)
        return True

    def set_direction(self, direction: np.ndarray, frame: str | None = None) -> None:
        """Direction of the next reactions (until set again), in ``frame`` axes, taken at the switch.

        Raises
        ------
        ValueError
            If it is zero or not finite, or ``frame`` is not a frame of the URDF; the last valid one stays.
        """
        self._direction_set = self._checked_direction(direction, frame or self.model.base_frame)

    def _checked_direction(self, direction: np.ndarray, frame: str) -> tuple[np.ndarray, str]:
        unit = unit_direction(direction)
        if frame not in self.model.frame_names():
            raise ValueError(f"unknown frame {frame!r}")
        return unit, frame

    def observe_collision(self, detected: bool) -> bool:
        """The collision state changed; a rising edge asks for a reaction when ``trigger_on_collision``.

        Returns whether a reaction was asked for.
        """
        rising = detected and not self._collision
        self._collision = bool(detected)
        if rising and self.config.trigger_on_collision:
            return self.request_reaction("collision")
        return False

    def observe_residual(self, residual: np.ndarray) -> None:
        """The latest observer residual r [Nm] (for ``reflex`` and the automatic direction)."""
        self.residual = residual

    def fault(self, reason: str, time: float) -> None:
        """Enter FAULT (no torque until :meth:`reset`)."""
        if self.state is not ControllerState.FAULT:
            self.fault_reason = reason
            self._fault_command_due = self._leave_safe_torque() is not None
            self._set_state(ControllerState.FAULT, time)
        self.session = None
        self._pending = None

    @property
    def pending_cause(self) -> str | None:
        """The cause of a reaction asked for and not started yet (it starts at the next :meth:`update`), or None."""
        return None if self._pending is None else self._pending[0]

    def counters(self) -> dict[str, int | str]:
        """What the controller counted, for a status: requests ignored, safe commands, the limiter's and the
        speed guard's interventions (``speed_guard_stop_s``: when it last ended a reaction [s], '' if never)."""
        guard_time = self.speed_guard_stop_time
        return {
            "ignored_triggers": self.ignored_requests,
            "safe_commands": self.safe_commands,
            "saturated": self.limiter.saturated_count,
            "speed_guard_stops": self.speed_guard_stops,
            "speed_guard_stop_s": "" if guard_time is None else f"{guard_time:.6f}",
            "rate_limited": self.limiter.rate_limited_count,
        }

    def take_fault_command(self) -> np.ndarray | None:
        """The one command to send on entering FAULT, then None until the next FAULT.

        With ``zero_torque_on_fault``: zero torque, once per FAULT (counted in :attr:`safe_commands`); on
        top of the hardware's gravity compensation it lets the arm float, where the last command, applied
        for ever by such hardware, could keep driving it. With ``add_gravity`` (no such compensation) it
        is g(q) of the last state instead. Without ``zero_torque_on_fault``: always None.
        """
        if not self._fault_command_due:
            return None
        self._fault_command_due = False
        self.safe_commands += 1
        return self.last_torque.copy()

    def _leave_safe_torque(self, q: np.ndarray | None = None) -> np.ndarray | None:
        # The torque the hardware is left with when the commands stop (reset starts from it): the safe one with
        # zero_torque_on_fault, if it can be computed; else none, which the hardware's watchdog answers (zero).
        safe = self._safe_torque(q) if self.config.zero_torque_on_fault else None
        self.last_torque = np.zeros(self.model.n) if safe is None else safe
        return safe

    def _safe_torque(self, q: np.ndarray | None = None) -> np.ndarray | None:
        # Without the hardware's gravity compensation the safe constant torque is g(q) at the last state (None
        # when there is none yet: g of a made-up configuration would move the arm).
        if not self.config.add_gravity:
            return np.zeros(self.model.n)
        if q is None:
            if not self._state_seen:
                return None
            q = self.terms.q
        g = self.model.gravity(q)
        return g if np.isfinite(g).all() else None

    def pause(self, time: float, q: np.ndarray | None = None) -> np.ndarray | None:
        """Stop commanding until :meth:`reset` (a lifecycle deactivate); the command to send last, if any.

        A running or pending reaction is dropped. With ``zero_torque_on_fault`` (hardware that applies its last
        command for ever) the returned safe torque is that last command: zero, or with ``add_gravity`` g(q) of
        ``q`` (default: the last state this controller computed; None and nothing sent if there is none);
        counted in :attr:`safe_commands`. Otherwise None: the hardware's watchdog holds the arm. Either way the
        next :meth:`reset` restarts the limiter from the torque left on the hardware, with no time elapsed, so
        the first command after it holds that torque and the law joins it within the rate limit.

        Parameters
        ----------
        time : float
            Time of the last state [s].
        q : (n,) array, optional
            Configuration of the newest state [rad], if this controller has not computed it.
        """
        self.session = None
        self._pending = None
        self._last_time = None
        if self.state is ControllerState.FAULT:
            return None  # FAULT left its own command (or none) on the hardware; reset starts from it
        safe = self._leave_safe_torque(q)
        if safe is None:
            return None
        self.safe_commands += 1
        return safe.copy()

    def reset(self, time: float) -> None:
        """Back to the initial mode at the current configuration (clears reactions and faults).

        The impedance set-point restarts at the current pose: neither an earlier target nor the
        scripted ramp (which belongs to the run before the reaction) pulls the arm back.
        """
        self._explicit_target = False
        self._ramp_enabled = False
        self.session = None
        self._pending = None
        self.fault_reason = ""
        self._fault_command_due = False
        self._started = False
        if self.state is ControllerState.FAULT:
            # Nothing was commanded since the FAULT's own safe command (or none, zero torque then): start from
            # it, with no time elapsed.
            self._last_time = None
        # The commands go on: the new law's first torque joins the last one within the rate limit.
        self.limiter.reset(self.last_torque)
        self._set_state(ControllerState.HOLD, time)

    def set_impedance_target(
        self, position: np.ndarray, rotation: np.ndarray, velocity: np.ndarray | None = None
    ) -> None:
        """New impedance set-point (base frame); it replaces any scripted ramp.

        Raises ValueError (and keeps the last set-point) if it is not finite or not a rotation.
        """
        self.impedance.set_target(position, rotation, velocity)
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
            Observer residual [Nm]; by default the last one given to :meth:`observe_residual`.

        Returns
        -------
        (n,) array or None
            Limited torque command [Nm], or ``None`` in FAULT. A state that the law cannot handle
            (its terms overflow) puts the controller in FAULT (counted in :attr:`unusable_states`).
        """
        if check:
            # The checked float arrays (a list or an int array would reach Pinocchio as it came).
            q = self.model.check_vector(q, "q")
            dq = self.model.check_vector(dq, "dq")
        if residual is None:
            residual = self.residual
        trigger_at = self.config.trigger_at_s
        if not self._scheduled_done and 0.0 <= trigger_at <= time + 1e-12:
            self._scheduled_done = True
            self.request_reaction("scheduled")
        if self.state is ControllerState.FAULT:
            return None
        try:
            return self._cycle(time, q, dq, residual)
        except ValueError as exc:
            self.unusable_states += 1
            self.fault(f"control law failed at t = {time:.6f} s: {exc}", time)
            return None

    def _cycle(self, time: float, q: np.ndarray, dq: np.ndarray, residual: np.ndarray | None) -> np.ndarray:
        mass, velocity_terms = self._terms_needed()
        terms = self.model.compute(q, dq, mass=mass, velocity_terms=velocity_terms, out=self.terms, check=False)
        self._state_seen = True
        if not self._started:
            self._start(terms, time)
        if self._pending is not None:
            self._switch_to_reaction(terms, residual, time)
        if self.state is ControllerState.REACTION:
            guard = self.config.speed_guard
            if guard > 0.0 and (np.abs(terms.dq) > self._speed_guard_limit).any():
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
        friction = self.config.friction
        if friction is not None:
            tau = tau + friction.torque(terms.dq)
        if self.config.add_gravity:
            tau = tau + (terms.g if terms.has_velocity_terms else self.model.gravity(terms.q))
        dt = 0.0 if self._last_time is None else max(time - self._last_time, 0.0)
        out = self.limiter.apply(tau, dt)
        self._last_time = time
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
            imp = self.impedance
            self._anchor_position = terms.position.copy()
            self._anchor_rotation = terms.rotation.copy()
            if not self._explicit_target:
                imp.set_target(terms.position, terms.rotation)
            imp.set_nullspace_target(terms.q)
            self._set_state(ControllerState.IMPEDANCE, time)
        else:
            self._set_state(ControllerState.HOLD, time)

    def _resolve(self, terms: DynamicsTerms, given: tuple[np.ndarray, str] | None) -> ResolvedDirection | None:
        """The reaction direction at the switch (see the module docstring), or None if none is set."""
        if given is None:
            given = self._direction_set
        if given is None and self.config.reaction.has_direction:
            given = (
                np.asarray(self.config.reaction.direction),
                self.config.reaction.direction_frame or self.model.ee_frame,
            )
        if given is None:
            return None
        vector, frame = given
        direction, basis = resolve_direction(self.model, terms.q, vector, frame)
        return ResolvedDirection(direction, basis, frame, basis_axis_names(vector), "given")

    def _switch_to_reaction(self, terms: DynamicsTerms, residual: np.ndarray | None, time: float) -> None:
        cause, given = self._pending
        self._pending = None
        config = self.config.reaction
        resolved = None
        stopped = False
        if config.strategy in TASK_STRATEGIES:
            resolved = self._resolve(terms, given)
            if resolved is None:
                try:
                    direction = self.automatic_direction(terms, residual)
                    resolved = ResolvedDirection(
                        direction,
                        direction_basis(direction),
                        self.model.base_frame,
                        basis_axis_names(direction),
                        "contact_force",
                    )
                except ValueError:
                    # Nothing to move away from: the safe choice is to stop where we are.
                    config = replace(config, strategy="stop")
                    stopped = True
        self.session = ReactionSession(config, terms, resolved, time, self.model.effort_limit, cause)
        if stopped:
            self.session.direction_source = "none_stop"
        self.reactions += 1
        self._set_state(ControllerState.REACTION, time)

    def automatic_direction(self, terms: DynamicsTerms, residual: np.ndarray | None) -> np.ndarray:
        """Away from the estimated contact force: the force the obstacle exerts on the flange.

        Raises ValueError when there is no usable residual (no force to move away from).
        """
        if residual is None:
            raise ValueError("no reaction direction given and no residual to estimate the contact force from")
        force = flange_wrench(terms.J, np.asarray(residual, float))[:3]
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
            if ramp is not None and self._ramp_enabled and not self._explicit_target:
                position, twist = ramp.target(time, self._anchor_position)
                self.impedance.set_target(position, self._anchor_rotation, twist)
            return self.impedance.torque(terms)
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
