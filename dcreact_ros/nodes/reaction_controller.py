"""``reaction_controller``: PD+ hold or Cartesian impedance, then a reaction on a collision or a trigger.

A thin node over :class:`dcreact_ros.core.controller.SwitchingController`:

* subscribes ``/joint_states`` (one command per valid state), ``/observer/external_torque``
  (the latest r: for ``reflex`` and the automatic direction), ``/collision/detected`` (a rising
  edge starts a reaction when ``trigger_on_collision``), ``/reaction/trigger`` (std_msgs/Empty:
  start now), ``/reaction/direction`` (Vector3Stamped in a URDF frame; replaces the
  ``direction`` parameter) and ``/impedance/target`` (PoseStamped in ``lwr_link_0``);
* publishes ``/torque_command`` (JointState: joint names + ``effort``, stamped with the state
  it was computed from), ``/controller/state`` (latched, on change) and ``/reaction/active``
  (latched std_msgs/String with JSON: strategy, a_des0, direction and its basis in base axes,
  cause, time), plus ``/diagnostics``;
* ``~/reset`` (std_srvs/Trigger) returns to HOLD (or IMPEDANCE) at the current configuration.

The direction of a reaction is, in this order: the last valid ``/reaction/direction``, the
``direction`` parameter (in ``direction_frame``; [0, 0, 0] = not set), else away from the
contact force estimated from r (said in the log). A direction given in a moving frame
(``lwr_flange``) is taken at the switch.

FAULT (no command is published, so the hardware watchdog holds the arm; leave it with
``~/reset``): no valid state for ``state_timeout_s`` (``startup_state_timeout_s`` until the states'
stamps first advance); residuals that lag the states without
progress for ``observer_timeout_s`` once the observer was seen; or the collision monitor's
liveliness lost once it was seen.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Empty, String
from std_srvs.srv import Trigger

from dcreact_ros.core.controller import (
    ControllerConfig,
    ControllerState,
    ReactionConfig,
    SwitchingController,
    resolve_direction,
)
from dcreact_ros.core.impedance import CartesianImpedance, TargetRamp
from dcreact_ros.core.reaction import STRATEGIES, TASK_STRATEGIES, basis_axis_names, unit_direction
from dcreact_ros.diagnostics import DiagnosticsPublisher
from dcreact_ros.executor import take_polled
from dcreact_ros.node_runner import run_node
from dcreact_ros.params import (
    REALTIME_PRIORITY,
    Param,
    ParameterError,
    ParameterSet,
    destroyed_if_init_fails,
    model_from_parameter,
)
from dcreact_ros.ros_io import (
    CONTROL_QOS,
    HEARTBEAT_LEASE_S,
    LATCHED_QOS,
    JointStateReader,
    JointStateWriter,
    RejectCounter,
    heartbeat_qos,
)

__all__ = ["PARAMETERS", "ReactionControllerNode", "main"]

NODE_NAME = "reaction_controller"
BASE_FRAME = "lwr_link_0"
SUPERVISION_PERIOD_S = 0.02
#: A gap this long between two supervision ticks means this process was not running [s].
SELF_STALL_S = 5 * SUPERVISION_PERIOD_S

PARAMETERS = [
    Param("urdf_path", "", "URDF of the robot; '' = the package's urdf/lwr4plus.urdf", read_only=True),
    # Reaction.
    Param("strategy", "projected", "reaction law (takes effect at the next reaction)", choices=STRATEGIES),
    Param(
        "a_des0",
        30.0,
        "initial (largest) desired acceleration a_des,0 along the direction [m/s²]",
        min=0.0,
        exclusive_min=True,
        max=1000.0,
    ),
    Param(
        "direction",
        [0.0, 0.0, 0.0],
        "reaction direction in direction_frame axes; [0, 0, 0] = not set (then away from the estimated contact force)",
        length=3,
    ),
    Param(
        "direction_frame",
        "lwr_flange",
        "URDF frame of the direction parameter ('lwr_flange' = x at the end effector, 'lwr_link_0' = base)",
    ),
    Param(
        "retreat_distance",
        0.2,
        "distance to retreat along the direction before coming to rest [m]",
        min=0.0,
        exclusive_min=True,
        max=2.0,
    ),
    Param("max_speed", 0.4, "speed cap of the retreat along the direction [m/s]", min=0.0, exclusive_min=True, max=5.0),
    Param(
        "braking", 5.0, "deceleration of the retreat's braking curve [m/s²]", min=0.0, exclusive_min=True, max=1000.0
    ),
    Param(
        "torque_fraction",
        0.0,
        "if > 0: scale a_des0 at the switch so the largest |τ_j|/τ_max,j reaches this "
        "fraction (paper Sec. III); 0 = use a_des0",
        min=0.0,
        max=1.0,
    ),
    Param(
        "k_reflex",
        [4.0] * 7,
        "reflex gains K_reflex per joint (eq. 10, τ = K_reflex r) [1]",
        length=7,
        min=0.0,
        max=100.0,
    ),
    Param(
        "reaction_timeout_s",
        3.0,
        "longest reaction; the length of a reflex, stop or zero_gravity reaction [s of the state stamps]",
        min=0.0,
        exclusive_min=True,
    ),
    Param(
        "post_reaction",
        "hold",
        "after the reaction: 'hold' the final pose or 'zero_gravity'",
        choices=("hold", "zero_gravity"),
    ),
    Param(
        "drift_frequency_hz",
        15.0,
        "projected_exact: frequency of the feedback on the drift of the five constrained directions [Hz]",
        min=0.0,
        exclusive_min=True,
        max=100.0,
    ),
    Param(
        "drift_damping_ratio",
        1.0,
        "projected_exact: damping ratio of that feedback",
        min=0.0,
        exclusive_min=True,
        max=10.0,
    ),
    Param(
        "nullspace_damping", 20.0, "projected_exact: damping rate of the null-space motion [1/s]", min=0.0, max=500.0
    ),
    Param(
        "stop_frequency_hz", 8.0, "stop: closed-loop frequency of the hold [Hz]", min=0.0, exclusive_min=True, max=50.0
    ),
    Param("trigger_on_collision", True, "start a reaction on a rising edge of /collision/detected"),
    Param(
        "trigger_at_s",
        -1.0,
        "scripted trigger: start a reaction at the first state stamped at or after this time (once; the paper's "
        "'triggered automatically at t = 0.1 s') [s]; negative = off",
    ),
    # Before the reaction.
    Param(
        "initial_mode",
        "hold",
        "before a reaction: 'hold' (PD+ at the configuration) or 'impedance' "
        "(Cartesian impedance of the flange); applies at start and after ~/reset",
        choices=("hold", "impedance"),
    ),
    Param(
        "hold_frequency_hz",
        5.0,
        "PD+ hold: closed-loop frequency, gains scaled by M(q) [Hz]",
        min=0.0,
        exclusive_min=True,
        max=50.0,
    ),
    Param("hold_damping_ratio", 1.0, "PD+ hold: damping ratio", min=0.0, exclusive_min=True, max=10.0),
    Param(
        "impedance_translational_stiffness",
        [800.0] * 3,
        "Cartesian stiffness along x, y, z [N/m]",
        length=3,
        min=0.0,
        exclusive_min=True,
        max=20000.0,
    ),
    Param(
        "impedance_rotational_stiffness",
        [10.0] * 3,
        "rotational stiffness about x, y, z [Nm/rad]",
        length=3,
        min=0.0,
        exclusive_min=True,
        max=300.0,
    ),
    Param(
        "impedance_damping_ratio",
        0.9,
        "Cartesian damping ratio (factorisation design)",
        min=0.0,
        exclusive_min=True,
        max=10.0,
    ),
    Param(
        "impedance_nullspace_frequency_hz", 2.0, "null-space hold frequency [Hz]", min=0.0, exclusive_min=True, max=20.0
    ),
    Param(
        "trajectory_velocity",
        [0.0, 0.0, 0.0],
        "scripted motion: velocity of the impedance set-point, base axes [m/s]",
        length=3,
        min=-2.0,
        max=2.0,
    ),
    Param("trajectory_start_s", 0.0, "scripted motion: start [s of the state stamps]", min=0.0),
    Param("trajectory_duration_s", 0.0, "scripted motion: duration [s]; 0 = no scripted motion", min=0.0),
    # Limits and supervision.
    Param("rate_limit", 5.0e4, "largest torque change [Nm/s]", min=0.0, exclusive_min=True),
    Param(
        "limit_fraction",
        1.0,
        "commands stay within this fraction of the URDF effort limits",
        min=0.0,
        exclusive_min=True,
        max=1.0,
    ),
    Param(
        "speed_guard_fraction",
        1.1,
        "a reaction ends, and the arm is held, when a joint speed exceeds this fraction of its URDF limit (before "
        "the hardware's own speed monitoring stops it); 0 = off",
        min=0.0,
        max=10.0,
    ),
    Param(
        "plausible_position_margin",
        0.2,
        "a joint state more than this far outside the URDF position limits is implausible: rejected, counted [rad]",
        min=0.0,
        max=10.0,
    ),
    Param(
        "plausible_speed_factor",
        3.0,
        "a joint state faster than this factor × the URDF speed limits is implausible: rejected, counted [1]",
        min=1.0,
        max=100.0,
    ),
    Param(
        "state_timeout_s",
        0.5,
        "FAULT after this long without a valid joint state, once the states' stamps have advanced [s, wall time]",
        min=0.001,
    ),
    Param(
        "startup_state_timeout_s",
        3.0,
        "FAULT after this long without a valid joint state while the source has not started (every state so far "
        "has one stamp, e.g. lwr_sim re-publishing its first state while it waits for its readers); the larger "
        "of this and state_timeout_s applies [s, wall time]",
        min=0.001,
    ),
    Param(
        "observer_timeout_s",
        0.5,
        "FAULT when, once the observer was seen, its residuals lag the states without progress for this long "
        "[s, wall time]",
        min=0.001,
    ),
    Param("require_observer", True, "FAULT when the observer's residuals stop"),
    Param("require_monitor", True, "FAULT when the collision monitor's liveliness is lost"),
    REALTIME_PRIORITY,
    Param("diagnostics_rate_hz", 2.0, "rate of the /diagnostics status [Hz, wall time]", min=0.1, max=100.0),
]


def _reaction_config(P: Mapping[str, Any]) -> ReactionConfig:
    return ReactionConfig(
        strategy=P["strategy"],
        a_des0=P["a_des0"],
        retreat_distance=P["retreat_distance"],
        max_speed=P["max_speed"],
        braking=P["braking"],
        torque_fraction=P["torque_fraction"],
        k_reflex=np.array(P["k_reflex"]),
        reaction_timeout_s=P["reaction_timeout_s"],
        drift_frequency_hz=P["drift_frequency_hz"],
        drift_damping_ratio=P["drift_damping_ratio"],
        nullspace_damping=P["nullspace_damping"],
        stop_frequency_hz=P["stop_frequency_hz"],
        post_reaction=P["post_reaction"],
    )


def _impedance(P: Mapping[str, Any]) -> CartesianImpedance:
    return CartesianImpedance(
        translational_stiffness=np.array(P["impedance_translational_stiffness"]),
        rotational_stiffness=np.array(P["impedance_rotational_stiffness"]),
        damping_ratio=P["impedance_damping_ratio"],
        nullspace_frequency_hz=P["impedance_nullspace_frequency_hz"],
    )


def _controller_config(P: Mapping[str, Any]) -> ControllerConfig:
    ramp = TargetRamp(np.array(P["trajectory_velocity"]), P["trajectory_start_s"], P["trajectory_duration_s"])
    return ControllerConfig(
        initial_mode=P["initial_mode"],
        hold_frequency_hz=P["hold_frequency_hz"],
        hold_damping_ratio=P["hold_damping_ratio"],
        impedance=_impedance(P),
        ramp=ramp if ramp.active else None,
        reaction=_reaction_config(P),
        rate_limit=P["rate_limit"],
        limit_fraction=P["limit_fraction"],
        speed_guard=P["speed_guard_fraction"],
    )


def _cross_check(P: Mapping[str, Any]) -> None:
    # Builds every core object once, so that their own checks name the parameter at fault.
    try:
        _controller_config(P)
    except ValueError as exc:
        raise ParameterError(f"reaction_controller parameters: {exc}") from exc
    direction = np.asarray(P["direction"])
    if np.any(direction) and np.linalg.norm(direction) < 1e-9:
        raise ParameterError("parameter 'direction' is too short to normalise")


class ReactionControllerNode(Node):
    """The switching controller as a ROS 2 node."""

    @destroyed_if_init_fails
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.params = ParameterSet(self, PARAMETERS, _cross_check)
        P = self.params
        self.model = model_from_parameter(P["urdf_path"])
        if P["direction_frame"] not in self.model.frame_names():
            raise ParameterError(f"parameter 'direction_frame': no frame {P['direction_frame']!r} in the URDF")
        self.controller = SwitchingController(self.model, _controller_config(P))
        self.params.on_change(self._on_params)
        self._plausible_bounds = self._plausibility_bounds()
        self.reader = JointStateReader(self.model.joint_names, required=("position", "velocity"))
        self.rejects: RejectCounter = self.reader.rejects
        # Residuals are read by joint name too (in any order), like the monitor reads them.
        self._residual_reader = JointStateReader(self.model.joint_names, required=("effort",))
        self.commands = 0
        self.ignored_triggers = 0
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_state_wall: float | None = None
        self._last_stamp_ns: int | None = None
        # Whether a second, later stamp has arrived: until then the source waits to start, and
        # under load its re-publications of one state can come further apart than state_timeout_s.
        self._source_started = False
        self._residual: np.ndarray | None = None
        self._residual_stamp_ns: int | None = None
        # Wall time since which the residual stream has lagged the states without progress.
        self._residual_waiting_since: float | None = None
        self._monitor_seen = False
        self._collision_state = False
        self._pending_cause: str | None = None
        self._scheduled_done = False
        self._direction_topic: tuple[np.ndarray, str] | None = None
        self._published_state: ControllerState | None = None
        self._reported_session: object | None = None
        self._writer = JointStateWriter(self.model.joint_names)
        self._last_command: bytes | None = None
        self._reaction_frame = BASE_FRAME
        self._reaction_axes: tuple[str, str, str] = ("x", "y", "z")
        self.repeated_states = 0

        self._pub_command = self.create_publisher(JointState, "torque_command", CONTROL_QOS)
        self._pub_state = self.create_publisher(String, "controller/state", LATCHED_QOS)
        self._pub_active = self.create_publisher(String, "reaction/active", LATCHED_QOS)
        self.create_subscription(JointState, "joint_states", self._on_state, CONTROL_QOS, raw=True)
        self._residual_sub = self.create_subscription(
            JointState,
            "observer/external_torque",
            self._on_residual,
            heartbeat_qos(CONTROL_QOS, 2 * HEARTBEAT_LEASE_S),
            raw=True,
        )
        # The residual is read once per control cycle, at the state (not a wake-up per message).
        self._residual_sub.dcreact_polled = True
        self.create_subscription(
            Bool,
            "collision/detected",
            self._on_collision,
            heartbeat_qos(LATCHED_QOS, 2 * HEARTBEAT_LEASE_S),
            event_callbacks=SubscriptionEventCallbacks(liveliness=self._on_monitor_liveliness),
        )
        self.create_subscription(Empty, "reaction/trigger", self._on_trigger, CONTROL_QOS)
        self.create_subscription(Vector3Stamped, "reaction/direction", self._on_direction, CONTROL_QOS)
        self.create_subscription(PoseStamped, "impedance/target", self._on_target, CONTROL_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._last_supervise = time.monotonic()
        self.self_stalls = 0
        self.create_timer(SUPERVISION_PERIOD_S, self._supervise, clock=self._wall)
        self._diagnostics = DiagnosticsPublisher(self, self._status, P["diagnostics_rate_hz"])
        self._publish_state()
        self.get_logger().info(
            f"{P['initial_mode']} until a reaction; strategy {P['strategy']}, a_des0 {P['a_des0']} m/s²"
        )

    # ------------------------------------------------------------------ parameters
    def _on_params(self, changes: dict[str, Any]) -> None:
        P = self.params
        config = self.controller.config
        config.reaction = _reaction_config(P)
        config.impedance = (
            _impedance(P) if not any(k.startswith("impedance_") for k in changes) else self._keep_target(P)
        )
        config.initial_mode = P["initial_mode"]
        config.hold_frequency_hz = P["hold_frequency_hz"]
        config.hold_damping_ratio = P["hold_damping_ratio"]
        config.speed_guard = P["speed_guard_fraction"]
        self._plausible_bounds = self._plausibility_bounds()
        limiter = self.controller.limiter
        limiter.rate_limit = np.full(self.model.n, P["rate_limit"])
        limiter.limit = self.model.effort_limit * P["limit_fraction"]
        if "direction_frame" in changes and changes["direction_frame"] not in self.model.frame_names():
            self.get_logger().error(f"direction_frame {changes['direction_frame']!r} is not a URDF frame")
        self.get_logger().info(f"parameters changed: {sorted(changes)} (reaction settings apply to the next reaction)")

    def _keep_target(self, P: Mapping[str, Any]) -> CartesianImpedance:
        old = self.controller.config.impedance
        new = _impedance(P)
        new.set_target(old.position_desired, old.rotation_desired, old.velocity_desired)
        new.set_nullspace_target(old.q_null)
        return new

    # ------------------------------------------------------------------ inputs
    def _on_state(self, data: bytes) -> None:
        # A raw subscription: the bytes are decoded by dcreact_ros.cdr, not into a Python message.
        decoded = self.reader.read_raw(data)
        if decoded is None:
            self.get_logger().warning(
                f"rejected /joint_states ({self.reader.last_reason}); rejected so far: {self.rejects.summary()}",
                throttle_duration_sec=1.0,
            )
            return
        stamp_ns, arrays = decoded
        if not self._plausible(arrays["position"], arrays["velocity"]):
            self.rejects["implausible_state"] += 1
            self.get_logger().warning(
                "rejected an implausible /joint_states (far outside the joint limits or the speed limits)",
                throttle_duration_sec=1.0,
            )
            return
        take_polled(self._residual_sub)
        if self._last_stamp_ns is not None and stamp_ns <= self._last_stamp_ns:
            if stamp_ns == self._last_stamp_ns:
                # The same state again (the simulator re-publishes it while it waits to start): the
                # source is alive, and it gets the same answer, so that a lost command cannot deadlock it.
                self.repeated_states += 1
                self._last_state_wall = time.monotonic()
                if self._last_command is not None:
                    self._pub_command.publish(self._last_command)
                    self.commands += 1  # messages published, re-sends included
            else:
                self.rejects["stamp_not_increasing"] += 1
            return
        self._source_started = self._source_started or self._last_stamp_ns is not None
        self._last_stamp_ns = stamp_ns
        self._last_state_wall = time.monotonic()
        if (
            self._residual_stamp_ns is not None
            and stamp_ns > self._residual_stamp_ns
            and self._residual_waiting_since is None
        ):
            self._residual_waiting_since = self._last_state_wall
        q, dq = arrays["position"], arrays["velocity"]
        t = stamp_ns * 1e-9
        trigger_at = self.params["trigger_at_s"]
        if not self._scheduled_done and 0.0 <= trigger_at <= t + 1e-12:
            self._scheduled_done = True
            self._request("scheduled")
        try:
            if self._pending_cause is not None:
                cause, self._pending_cause = self._pending_cause, None
                self._start_reaction(q, cause)
            tau = self.controller.update(t, q, dq, self._residual, check=False)  # the reader validated them
        except ValueError as exc:
            # A state the reader accepts (finite) may still be one the law cannot handle (e.g. |q̇| ~ 1e308
            # overflows it): no torque can be trusted, so go to the safe state instead of letting it escape.
            self.rejects["state_not_usable"] += 1
            self._fault(f"control law failed at the state stamped {stamp_ns} ns: {exc}")
            tau = None
        self._after_update(t)
        if tau is None:
            self._last_command = None
            return
        command = self._writer.serialize(stamp_ns, effort=tau)  # echoes the state's stamp
        self._pub_command.publish(command)
        self._last_command = command
        self.commands += 1

    def _plausibility_bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lowest q, highest q, largest |q̇|) of a plausible state, from the parameters (kept per change)."""
        margin = self.params["plausible_position_margin"]
        model = self.model
        speed = self.params["plausible_speed_factor"] * model.velocity_limit
        return model.position_lower - margin, model.position_upper + margin, speed

    def _plausible(self, q: np.ndarray, dq: np.ndarray) -> bool:
        """Finite is not enough: a sensor glitch far outside the limits must not become a hold target."""
        lower, upper, speed = self._plausible_bounds
        return bool(np.all(q >= lower) and np.all(q <= upper) and np.all(np.abs(dq) <= speed))

    def _start_reaction(self, q: np.ndarray, cause: str) -> None:
        strategy = self.controller.config.reaction.strategy
        direction = basis = None
        self._reaction_frame = BASE_FRAME
        if strategy in TASK_STRATEGIES:
            given = self._given_direction()
            if given is not None:
                direction, basis = resolve_direction(self.model, q, *given)
                self._reaction_frame = given[1]
                self._reaction_axes = basis_axis_names(given[0])
            else:
                self.get_logger().info("no reaction direction set: moving away from the estimated contact force")
        if not self.controller.request_reaction(direction, basis, cause):
            self.ignored_triggers += 1

    def _given_direction(self) -> tuple[np.ndarray, str] | None:
        if self._direction_topic is not None:
            return self._direction_topic
        vector = np.asarray(self.params["direction"])
        if np.any(vector):
            return vector / np.max(np.abs(vector)), self.params["direction_frame"]  # (see _on_direction)
        return None

    def _after_update(self, t: float) -> None:
        self._publish_state()
        session = self.controller.session
        if (
            session is not None
            and session is not self._reported_session
            and self.controller.state is (ControllerState.REACTION)
        ):
            self._reported_session = session
            info = {
                "strategy": session.strategy,
                "a_des0": session.a_des0 if session.strategy in TASK_STRATEGIES else None,
                "direction_base": None if session.direction is None else session.direction.tolist(),
                "basis_base": None if session.basis is None else session.basis.tolist(),
                "direction_source": session.direction_source,
                "cause": session.cause,
                "time_s": t,
                "retreat_distance": session.config.retreat_distance,
                # The basis rows are these axes of this frame (at the switch), e.g. x, y, z of lwr_flange.
                "frame": self._reaction_frame,
                "axes": list(
                    self._reaction_axes
                    if session.direction_source == "given"
                    else (basis_axis_names(session.direction) if session.direction is not None else "xyz")
                ),
            }
            self._pub_active.publish(String(data=json.dumps(info)))
            self.get_logger().info(f"REACTION: {json.dumps(info)}")

    def _on_residual(self, data: bytes) -> None:
        decoded = self._residual_reader.read_raw(data)
        if decoded is None:
            self.rejects["residual_invalid"] += 1
            self.get_logger().warning(
                f"rejected a residual ({self._residual_reader.last_reason})", throttle_duration_sec=1.0
            )
            return
        stamp_ns, arrays = decoded
        if self._residual_stamp_ns is not None and stamp_ns <= self._residual_stamp_ns:
            return
        self._residual = np.array(arrays["effort"], dtype=float)
        self._residual_stamp_ns = stamp_ns
        # Progress: caught up with the states, or still behind but moving (restart the clock).
        caught_up = self._last_stamp_ns is None or stamp_ns >= self._last_stamp_ns
        self._residual_waiting_since = None if caught_up else time.monotonic()

    def _on_collision(self, msg: Bool) -> None:
        self._monitor_seen = True
        rising = msg.data and not self._collision_state
        self._collision_state = bool(msg.data)
        if rising and self.params["trigger_on_collision"]:
            self._request("collision")

    def _on_monitor_liveliness(self, event: Any) -> None:
        if event.alive_count > 0:
            self._monitor_seen = True
        elif self._monitor_seen and self.params["require_monitor"]:
            self._fault("collision monitor lost (liveliness)")

    def _on_trigger(self, msg: Empty) -> None:
        self._request("trigger")

    def _request(self, cause: str) -> None:
        if self.controller.state in (ControllerState.HOLD, ControllerState.IMPEDANCE) and self._pending_cause is None:
            self._pending_cause = cause
        else:
            self.ignored_triggers += 1
            self.get_logger().info(f"{cause} ignored in {self.controller.state.value}", throttle_duration_sec=1.0)

    def _on_direction(self, msg: Vector3Stamped) -> None:
        vector = np.array([msg.vector.x, msg.vector.y, msg.vector.z])
        frame = msg.header.frame_id or BASE_FRAME
        try:
            unit_direction(vector)
        except ValueError as exc:
            self.rejects["direction_invalid"] += 1
            self.get_logger().warning(f"refused /reaction/direction: {exc}", throttle_duration_sec=1.0)
            return
        if frame not in self.model.frame_names():
            self.rejects["direction_frame_unknown"] += 1
            self.get_logger().warning(
                f"refused /reaction/direction: unknown frame {frame!r}", throttle_duration_sec=1.0
            )
            return
        # Scaled by its largest entry before normalising: |v|² of a finite v near 1e308 overflows to inf,
        # and v / inf would be the zero vector, which the reaction then cannot use.
        self._direction_topic = (unit_direction(vector / np.max(np.abs(vector))), frame)

    def _on_target(self, msg: PoseStamped) -> None:
        frame = msg.header.frame_id or BASE_FRAME
        p, o = msg.pose.position, msg.pose.orientation
        position = np.array([p.x, p.y, p.z])
        quat = np.array([o.x, o.y, o.z, o.w])
        norm = float(np.linalg.norm(quat))
        if frame != BASE_FRAME or not np.isfinite(position).all() or not np.isfinite(quat).all() or norm < 1e-6:
            self.rejects["impedance_target_invalid"] += 1
            self.get_logger().warning(
                "refused /impedance/target (frame must be lwr_link_0, values finite)", throttle_duration_sec=1.0
            )
            return
        rotation = pin.Quaternion(*(quat / norm)[[3, 0, 1, 2]]).toRotationMatrix()
        self.controller.set_impedance_target(position, rotation)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        previous = self.controller.state
        self.controller.reset(0.0 if self._last_stamp_ns is None else self._last_stamp_ns * 1e-9)
        self._pending_cause = None
        self._reported_session = None
        # A state repeated after the reset must not get the command computed before it (re-sent, it would
        # undo the reset, and the next command would jump from it past the restarted rate limiter).
        self._last_command = None
        self._publish_state()
        response.success = True
        response.message = f"{previous.value} -> {self.controller.state.value}"
        self.get_logger().info(f"reset: {response.message}")
        return response

    # ------------------------------------------------------------------ supervision
    def _fault(self, reason: str) -> None:
        if self.controller.state is not ControllerState.FAULT:
            self.get_logger().error(f"FAULT: {reason}; no commands until ~/reset")
        self.controller.fault(reason, 0.0 if self._last_stamp_ns is None else self._last_stamp_ns * 1e-9)
        self._publish_state()

    def _supervise(self) -> None:
        now = time.monotonic()
        gap, self._last_supervise = now - self._last_supervise, now
        if gap > SELF_STALL_S:
            # This process itself was not scheduled for a while: inputs may be waiting in its queues,
            # so judge their age only once they had a chance to be taken.
            self.self_stalls += 1
            return
        timeout = self.params["state_timeout_s"]
        if not self._source_started:
            timeout = max(timeout, self.params["startup_state_timeout_s"])
        if self._last_state_wall is not None and now - self._last_state_wall > timeout:
            started = "" if self._source_started else " (the source had not started)"
            self._fault(f"no valid joint state for {now - self._last_state_wall:.3f} s{started}")
        waiting = self._residual_waiting_since
        if (
            self.params["require_observer"]
            and waiting is not None
            and now - waiting > self.params["observer_timeout_s"]
        ):
            self._fault(f"the observer's residuals lag the states by {now - waiting:.3f} s without progress")

    def _publish_state(self) -> None:
        state = self.controller.state
        if state is not self._published_state:
            self._published_state = state
            self._pub_state.publish(String(data=state.value))

    def _status(self) -> tuple[bytes, str, dict[str, object]]:
        state = self.controller.state
        guard_time = self.controller.speed_guard_stop_time
        level = DiagnosticStatus.ERROR if state is ControllerState.FAULT else DiagnosticStatus.OK
        return (
            level,
            state.value if state is not ControllerState.FAULT else f"FAULT: {self.controller.fault_reason}",
            {
                "commands": self.commands,
                "rejected": self.rejects.total,
                "rejected_by_reason": self.rejects.summary(),
                "ignored_triggers": self.ignored_triggers,
                "self_stalls": self.self_stalls,
                "saturated": self.controller.limiter.saturated_count,
                "speed_guard_stops": self.controller.speed_guard_stops,
                "speed_guard_stop_s": "" if guard_time is None else f"{guard_time:.6f}",
                "rate_limited": self.controller.limiter.rate_limited_count,
            },
        )


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ReactionControllerNode, NODE_NAME, args)
