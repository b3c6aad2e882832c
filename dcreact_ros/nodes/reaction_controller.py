"""``reaction_controller``: PD+ hold or Cartesian impedance, then a reaction on a collision or a trigger.

A thin node over :class:`dcreact_ros.core.controller.SwitchingController` (its schema and the
core configuration built from it are in :mod:`dcreact_ros.nodes.reaction_controller_params`):

* subscribes ``/joint_states`` (one command per valid state), ``/observer/external_torque``
  (the latest r: for ``reflex`` and the automatic direction), ``/collision/detected`` (a rising
  edge starts a reaction when ``trigger_on_collision``), ``/reaction/trigger`` (std_msgs/Empty:
  start now), ``/reaction/direction`` (Vector3Stamped in a URDF frame; replaces the
  ``direction`` parameter) and ``/impedance/target`` (PoseStamped in ``lwr_link_0``);
* publishes ``/torque_command`` (JointState: joint names + ``effort``, stamped with the state
  it was computed from; or, with ``command_format: float64_multiarray``, a Float64MultiArray of the
  torques in ``command_joints`` order on ``command_topic``, as a ros2_control effort controller takes
  it), ``/controller/state`` (latched, on change) and ``/reaction/active``
  (latched std_msgs/String with JSON: strategy, a_des0, direction and its basis in base axes,
  cause, time), plus ``/diagnostics``;
* ``~/reset`` (std_srvs/Trigger) returns to HOLD (or IMPEDANCE) at the current configuration.

Every state takes one straight path: the state gate (decode, validate, plausibility, stamp order),
the core (which owns every decision: triggers, the direction, the law, faults of the law), then
the outputs. Parameter changes are validated as a batch and applied between two states with
``SwitchingController.reconfigure``.

FAULT (no command is published, so the hardware watchdog holds the arm; in ``float64_multiarray``
one zero-torque command first, since a forward command controller applies the last one for ever; leave
it with ``~/reset``): no valid state for ``state_timeout_s`` (``startup_state_timeout_s`` until the states'
stamps first advance); residuals that lag the states without progress for ``observer_timeout_s``
once the observer was seen; or the collision monitor's liveliness lost once it was seen (judged
from the moment the states' stamps advance).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Empty, Float64MultiArray, String
from std_srvs.srv import Trigger

from dcreact_ros.commands import CommandEncoder
from dcreact_ros.core.controller import ControllerState, SwitchingController
from dcreact_ros.gate import StateGate, StreamSupervisor
from dcreact_ros.joint_state import RejectCounter
from dcreact_ros.nodes.reaction_controller_params import (
    SCHEMA,
    SUPERVISION_PERIOD_S,
    controller_config,
    plausible_bounds,
    supervision_config,
)
from dcreact_ros.ros.diagnostics import DiagnosticsPublisher
from dcreact_ros.ros.executor import take_polled
from dcreact_ros.ros.io import (
    CONTROL_QOS,
    HEARTBEAT_LEASE_S,
    LATCHED_QOS,
    heartbeat_qos,
)
from dcreact_ros.ros.node_runner import run_node
from dcreact_ros.ros.params import ParameterSet, destroyed_if_init_fails, model_from_parameter

__all__ = ["NODE_NAME", "ReactionControllerNode", "main"]

NODE_NAME = "reaction_controller"


class ReactionControllerNode(Node):
    """The switching controller as a ROS 2 node."""

    @destroyed_if_init_fails
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.params = ParameterSet(self, SCHEMA)
        P = self.params
        self.model = model_from_parameter(P["urdf_path"])
        self.params.attach_model(self.model)
        self.controller = SwitchingController(self.model, controller_config(P.as_dict()))
        self.states = StateGate(
            self.model.joint_names, ("position", "velocity"), bounds=plausible_bounds(P, self.model)
        )
        # Residuals are read by joint name too (in any order), like the monitor reads them.
        self.residuals = StateGate(self.model.joint_names, ("effort",))
        self.supervisor = StreamSupervisor(self.states, self.residuals, supervision_config(P))
        self.params.on_change(self._on_params)
        #: Inputs other than the states refused, by reason (the states' own are in ``self.states.rejects``).
        self.input_rejects = RejectCounter()
        #: Commands published (re-sends for repeated states and the zero torque on FAULT included), cycles run.
        self.commands = 0
        self.cycles = 0
        self._monitor_seen = False
        self._monitor_lost = False
        self._published_state: ControllerState | None = None
        self._published_reactions = 0
        self._encoder = CommandEncoder(P["command_format"], self.model.joint_names, P["command_joints"])
        self._last_command: bytes | None = None

        command_type = JointState if self._encoder.stamped else Float64MultiArray
        self._pub_command = self.create_publisher(command_type, P["command_topic"], CONTROL_QOS)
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
        self.create_timer(SUPERVISION_PERIOD_S, self._supervise, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diagnostics = DiagnosticsPublisher(self, self._status, P["diagnostics_rate_hz"])
        self._publish_state()
        self.get_logger().info(
            f"{P['initial_mode']} until a reaction; strategy {P['strategy']}, a_des0 {P['a_des0']} m/s²"
        )

    @property
    def rejects(self) -> RejectCounter:
        """Every refused input by reason: the states' (gate), the others', and the states the law could not use."""
        total = RejectCounter(self.states.rejects)
        total.update(self.input_rejects)
        if self.controller.unusable_states:
            total["state_not_usable"] = self.controller.unusable_states
        return total

    # ------------------------------------------------------------------ parameters
    def _on_params(self, changes: dict[str, Any], values: dict[str, Any]) -> None:
        # Validated as a whole batch, with the model, before this post-set callback: cannot fail here.
        self.controller.reconfigure(controller_config(values))
        self.states.bounds = plausible_bounds(values, self.model)
        self.supervisor.config = supervision_config(values)
        self.get_logger().info(f"parameters changed: {sorted(changes)} (reaction settings apply to the next reaction)")

    # ------------------------------------------------------------------ the control cycle
    def _on_state(self, data: bytes) -> None:
        now = time.monotonic()
        sample = self.states.admit(data, now)
        if sample is None:
            self.get_logger().warning(
                f"rejected /joint_states ({self.states.last_reason}); rejected so far: {self.states.rejects.summary()}",
                throttle_duration_sec=1.0,
            )
            return
        # The residuals' news, at every state, a repeated one too: a paused simulator repeats its last state,
        # and the residual of that state must still reach the supervisor (else it counts as lagging).
        take_polled(self._residual_sub)
        if sample.repeat:
            # The same state again (the simulator re-publishes it while it waits to start or is paused): the
            # source is alive, and it gets the same answer, so that a lost command cannot deadlock it. After a
            # reset there is no answer to repeat: the state gets a fresh one below (the same stamp gives the
            # limiter no time, so the command holds the last torque); in FAULT nothing is published.
            if self._last_command is not None:
                self._pub_command.publish(self._last_command)
                self.commands += 1  # messages published, re-sends included
                return
            if self.controller.state is ControllerState.FAULT:
                return
        else:
            self.supervisor.after_state(now)
        fields = sample.fields
        tau = self.controller.update(sample.stamp_ns * 1e-9, fields["position"], fields["velocity"], check=False)
        if tau is None:
            self._last_command = None
            self._publish_fault_command()  # (float64_multiarray) before FAULT is announced
        self._publish_state()
        self._publish_reaction()
        if tau is None:
            return
        command = self._encoder.encode(sample.stamp_ns, tau)  # a JointState echoes the state's stamp
        self._pub_command.publish(command)
        self._last_command = command
        self.commands += 1
        self.cycles += 1

    # ------------------------------------------------------------------ other inputs
    def _on_residual(self, data: bytes) -> None:
        sample = self.residuals.admit(data, time.monotonic())
        if sample is None:
            self.input_rejects["residual_invalid"] += 1
            self.get_logger().warning(f"rejected a residual ({self.residuals.last_reason})", throttle_duration_sec=1.0)
            return
        if not sample.repeat:
            self.controller.observe_residual(sample.fields["effort"])
            self.supervisor.after_residual(time.monotonic())

    def _on_collision(self, msg: Bool) -> None:
        self._monitor_seen = True
        self.controller.observe_collision(bool(msg.data))

    def _on_monitor_liveliness(self, event: Any) -> None:
        if event.alive_count > 0:
            self._monitor_seen = True
            self._monitor_lost = False
        elif self._monitor_seen:
            self._monitor_lost = True
            self._supervise_monitor()

    def _supervise_monitor(self) -> None:
        # Judged once the states have started: before that there is nothing to command, and the start-up of
        # a whole suite on a loaded machine can hold a monitor back past its lease for nothing.
        if self._monitor_lost and self.params["require_monitor"] and self.states.started:
            self._fault("collision monitor lost (liveliness)")

    def _on_trigger(self, msg: Empty) -> None:
        if not self.controller.request_reaction("trigger"):
            self._log_ignored("trigger")

    def _log_ignored(self, cause: str) -> None:
        self.get_logger().info(f"{cause} ignored in {self.controller.state.value}", throttle_duration_sec=1.0)

    def _on_direction(self, msg: Vector3Stamped) -> None:
        vector = np.array([msg.vector.x, msg.vector.y, msg.vector.z])
        frame = msg.header.frame_id or self.model.base_frame
        try:
            self.controller.set_direction(vector, frame)
        except ValueError as exc:
            reason = "direction_frame_unknown" if "frame" in str(exc) else "direction_invalid"
            self.input_rejects[reason] += 1
            self.get_logger().warning(f"refused /reaction/direction: {exc}", throttle_duration_sec=1.0)

    def _on_target(self, msg: PoseStamped) -> None:
        frame = msg.header.frame_id or self.model.base_frame
        p, o = msg.pose.position, msg.pose.orientation
        position = np.array([p.x, p.y, p.z])
        quat = np.array([o.x, o.y, o.z, o.w])
        norm = float(np.linalg.norm(quat))
        if frame != self.model.base_frame or not np.isfinite(quat).all() or not 1e-6 < norm < 1e150:
            self.input_rejects["impedance_target_invalid"] += 1
            self.get_logger().warning(
                f"refused /impedance/target (frame must be {self.model.base_frame}, values finite)",
                throttle_duration_sec=1.0,
            )
            return
        rotation = pin.Quaternion(*(quat / norm)[[3, 0, 1, 2]]).toRotationMatrix()
        try:
            self.controller.set_impedance_target(position, rotation)
        except ValueError as exc:
            self.input_rejects["impedance_target_invalid"] += 1
            self.get_logger().warning(f"refused /impedance/target: {exc}", throttle_duration_sec=1.0)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        previous = self.controller.state
        last = self.states.last_stamp_ns
        self.controller.reset(0.0 if last is None else last * 1e-9)
        self.supervisor.forget_lag()
        # A state repeated after the reset must not get the command computed before it (re-sent, it would
        # undo the reset, and the next command would jump from it past the restarted rate limiter).
        self._last_command = None
        self._publish_state()
        response.success = True
        response.message = f"{previous.value} -> {self.controller.state.value}"
        self.get_logger().info(f"reset: {response.message}")
        return response

    # ------------------------------------------------------------------ supervision and outputs
    def _fault(self, reason: str) -> None:
        self._last_command = None  # nothing is published in FAULT, not even a re-send
        last = self.states.last_stamp_ns
        self.controller.fault(reason, 0.0 if last is None else last * 1e-9)
        self._publish_fault_command()
        self._publish_state()

    def _publish_fault_command(self) -> None:
        # float64_multiarray only, once per FAULT (the core decides): a forward command controller applies the
        # last command for ever, so the last word is zero torque, which the hardware's gravity compensation
        # turns into a float, instead of a reaction's torque driving the arm on.
        tau = self.controller.take_fault_command()
        if tau is not None:
            self._pub_command.publish(self._encoder.encode(self.states.last_stamp_ns or 0, tau))
            self.commands += 1

    def _supervise(self) -> None:
        reason = self.supervisor.check(time.monotonic())
        if reason is not None:
            self._fault(reason)
        self._supervise_monitor()

    def _publish_state(self) -> None:
        state = self.controller.state
        if state is not self._published_state:
            if state is ControllerState.FAULT:
                zero = "one zero-torque command, then " if self.controller.config.zero_torque_on_fault else ""
                self.get_logger().error(f"FAULT: {self.controller.fault_reason}; {zero}no commands until ~/reset")
            self._published_state = state
            self._pub_state.publish(String(data=state.value))

    def _publish_reaction(self) -> None:
        controller = self.controller
        # Every reaction that started, also one that ended in its first cycle (the speed guard: the arm was
        # already too fast), which /controller/state never shows as REACTION.
        if controller.reactions != self._published_reactions and controller.session is not None:
            self._published_reactions = controller.reactions
            info = json.dumps(controller.session.describe(self.model.base_frame))
            self._pub_active.publish(String(data=info))
            self.get_logger().info(f"REACTION: {info}")

    def _status(self) -> tuple[bytes, str, dict[str, object]]:
        controller = self.controller
        state = controller.state
        guard_time = controller.speed_guard_stop_time
        rejects = self.rejects
        level = DiagnosticStatus.ERROR if state is ControllerState.FAULT else DiagnosticStatus.OK
        return (
            level,
            state.value if state is not ControllerState.FAULT else f"FAULT: {controller.fault_reason}",
            {
                "commands": self.commands,
                "cycles": self.cycles,
                "rejected": rejects.total,
                "rejected_by_reason": rejects.summary(),
                "ignored_triggers": controller.ignored_requests,
                "safe_commands": controller.safe_commands,
                "self_stalls": self.supervisor.self_stalls,
                "saturated": controller.limiter.saturated_count,
                "speed_guard_stops": controller.speed_guard_stops,
                "speed_guard_stop_s": "" if guard_time is None else f"{guard_time:.6f}",
                "rate_limited": controller.limiter.rate_limited_count,
            },
        )


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ReactionControllerNode, NODE_NAME, args)
