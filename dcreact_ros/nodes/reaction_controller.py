"""``reaction_controller``: PD+ hold or Cartesian impedance, then a reaction on a collision or a trigger.

A thin lifecycle node over :class:`dcreact_ros.core.controller.SwitchingController` (schema and configuration:
:mod:`dcreact_ros.nodes.reaction_controller_params`; topics, services, parameters: README, ``shared/interfaces.md``).
Every state takes one straight path: the source follower (one publisher of ``/joint_states``), the state gate
(decode, validate, plausibility, stamp order), the core (every decision: triggers, the direction, the law, its
faults), the outputs. Parameter changes are validated as a batch, applied between two states (``reconfigure``).

Lifecycle: *configure* loads and checks the model and the parameters and creates the topics; *activate* starts
commanding from HOLD (or IMPEDANCE) at the current configuration; *deactivate* stops commanding (in
``float64_multiarray`` after one safe command: zero, or g(q) without the hardware's gravity compensation);
*cleanup* removes the topics; *shutdown* (also SIGINT/SIGTERM) deactivates first. ``autostart`` (default)
configures and activates at start.

FAULT (nothing is published, so the hardware's watchdog holds the arm; in ``float64_multiarray`` one safe command
first, since a forward command controller applies the last one for ever; leave it with ``~/reset``): no valid
state for ``state_timeout_s`` (``startup_state_timeout_s`` until the states' stamps first advance); residuals
lagging the states for ``observer_timeout_s`` once the observer was seen, or (if set) coming more than
``observer_max_delay_s`` after their state; the monitor's liveliness lost once it was seen (``monitor`` in the
status: a monitor never heard from cannot be lost), for 0.15 s of supervision checks that were not stalls of this
process (a lease can run out while this process itself does not run).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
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
from dcreact_ros.ros import io as ros_io
from dcreact_ros.ros.diagnostics import DiagnosticsPublisher
from dcreact_ros.ros.executor import take_polled
from dcreact_ros.ros.io import CONTROL_QOS, HEARTBEAT_LEASE_S, LATCHED_QOS, heartbeat_qos, log_throttled, pose_in_frame
from dcreact_ros.ros.lifecycle import ManagedNode
from dcreact_ros.ros.node_runner import run_node
from dcreact_ros.ros.params import ParameterSet, destroyed_if_init_fails, model_from_parameters
from dcreact_ros.ros.publisher_gid import FollowedStream

__all__ = ["NODE_NAME", "ReactionControllerNode", "main"]

NODE_NAME = "reaction_controller"
#: ``/controller/state`` while the lifecycle node is not active (configured and deactivated, or cleaned up).
INACTIVE = "INACTIVE"


class ReactionControllerNode(ManagedNode):
    """The switching controller as a ROS 2 lifecycle node.

    Raises
    ------
    ParameterError
        At construction, if a start-up parameter is invalid, or (with ``autostart``) if configuring fails.

    Parameters
    ----------
    state_subscription, subscribe_residuals
        For :mod:`dcreact_ros.nodes.reaction_stack`: the raw ``/joint_states`` subscription of another node in the
        process, which calls :meth:`on_state`, instead of one of its own; no residual subscription (False): the
        residuals come through :meth:`on_residual`.
    """

    @destroyed_if_init_fails
    def __init__(self, *, state_subscription: Any = None, subscribe_residuals: bool = True, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._state_subscription, self._subscribe_residuals = state_subscription, subscribe_residuals
        self.params = ParameterSet(self, SCHEMA)
        self.params.on_change(self._on_params)
        #: Commands published (re-sends for repeated states and the safe commands included), cycles run.
        self.commands = 0
        self.cycles = 0
        self.controller: SwitchingController | None = None
        self._pub_command: Any = None
        self._diagnostics = DiagnosticsPublisher(self, self._status, self.params["diagnostics_rate_hz"])
        self.keep_entities()  # the diagnostics and the lifecycle services outlive a cleanup
        self.start(self.params["autostart"])

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        P = self.params
        model = model_from_parameters(P, self)
        P.attach_model(model)
        controller = SwitchingController(model, controller_config(P.as_dict()))
        encoder = CommandEncoder(P["command_format"], model.joint_names, P["command_joints"])
        bounds = plausible_bounds(P, model)
        self.model = model
        self.controller = controller
        self._encoder = encoder
        self.states = StateGate(model.joint_names, ("position", "velocity"), bounds=bounds)
        # Residuals are read by joint name too (in any order), like the monitor reads them.
        self.residuals = StateGate(model.joint_names, ("effort",))
        self.supervisor = StreamSupervisor(self.states, self.residuals, supervision_config(P))
        #: Inputs other than the states refused, by reason (the states' own are in ``self.states.rejects``).
        self.input_rejects = RejectCounter()
        #: The collision monitor as this node knows it: "never seen" (nothing to lose yet), "alive" or "lost".
        self.monitor = "never seen"
        self._published_state: ControllerState | None = None
        self._published_reactions = 0
        self._last_command: bytes | None = None
        self._commanded = False  # activated before (a fresh controller starts as configured, its ramp included)
        self._newest_position: np.ndarray | None = None  # of the newest state taken while inactive
        if self._pub_command is None:
            # Kept across a cleanup: the hardware follows this publisher's GID, and the state stays announced.
            command_type = JointState if encoder.stamped else Float64MultiArray
            self._pub_command = self.create_publisher(command_type, P["command_topic"], CONTROL_QOS)
            self._pub_state = self.create_publisher(String, "controller/state", LATCHED_QOS)
            self.keep(self._pub_command, self._pub_state)
        self._pub_active = self.create_publisher(String, "reaction/active", LATCHED_QOS)
        self._residual_sub = None
        if self._subscribe_residuals:  # read once per control cycle, at the state (not a wake-up per message)
            qos, topic = heartbeat_qos(CONTROL_QOS, 2 * HEARTBEAT_LEASE_S), "observer/external_torque"
            self._residual_sub = self.create_subscription(JointState, topic, self.on_residual, qos, raw=True)
            self._residual_sub.dcreact_polled = True
        state_sub = self._state_subscription or self.create_subscription(
            JointState, "joint_states", ros_io.with_message_info(self.on_state), CONTROL_QOS, raw=True
        )
        # One source of states, by its publisher's GID: a second one is refused, never used.
        report = self._diagnostics.publish
        self.sources = FollowedStream(self, state_sub, "states", self.input_rejects, "other_source", report)
        self.create_subscription(
            Bool,
            "collision/detected",
            self.on_collision,
            heartbeat_qos(LATCHED_QOS, 2 * HEARTBEAT_LEASE_S),
            event_callbacks=SubscriptionEventCallbacks(liveliness=self._on_monitor_liveliness),
        )
        self.create_subscription(Empty, "reaction/trigger", self._on_trigger, CONTROL_QOS)
        self.create_subscription(Vector3Stamped, "reaction/direction", self._on_direction, CONTROL_QOS)
        self.create_subscription(PoseStamped, "impedance/target", self._on_target, CONTROL_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_timer(SUPERVISION_PERIOD_S, self._supervise, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._publish_state()
        self.get_logger().info(
            f"configured: {P['initial_mode']} until a reaction; strategy {P['strategy']}, a_des0 {P['a_des0']} m/s²"
        )

    def activate(self) -> None:
        self.supervisor.resume()
        if self._commanded:
            self._restart()  # after a deactivate: from HOLD at the current configuration, no scripted ramp
        self._commanded = True
        self.get_logger().info(f"activated: {self.controller.state.value} at the current configuration")

    def deactivate(self) -> None:
        # g(q) (without the hardware's gravity compensation) of the newest state, the core's own if it computed it.
        tau = self.controller.pause(self._last_state_time(), self._newest_position)
        self._last_command = None
        if tau is not None:
            self._pub_command.publish(self._encoder.encode(self.states.last_stamp_ns or 0, tau))
            self.commands += 1
        self._pub_state.publish(String(data=INACTIVE))
        self._published_state = None  # activate announces the controller's state again
        self.get_logger().info("deactivated: no commands until activate (the hardware's watchdog holds the arm)")

    def destroy_configured(self) -> None:
        super().destroy_configured()
        self.controller = None

    def _restart(self) -> None:
        # HOLD (or IMPEDANCE) at the configuration of the next state, a FAULT cleared; the first command holds
        # the last (or safe) torque and the law joins it within the rate limit. A state repeated after this must
        # not get the command computed before it (re-sent, it would undo the restart). The next publisher of a
        # valid state is followed.
        self.controller.reset(self._last_state_time())
        self.sources.release()
        self._last_command = None
        self._publish_state()

    def _last_state_time(self) -> float:
        last = self.states.last_stamp_ns
        return 0.0 if last is None else last * 1e-9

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
        # Unconfigured, the values are only stored: configure builds from them.
        if self.controller is None:
            return
        self.controller.reconfigure(controller_config(values))
        self.states.bounds = plausible_bounds(values, self.model)
        self.supervisor.config = supervision_config(values)
        self.get_logger().info(f"parameters changed: {sorted(changes)} (reaction settings apply to the next reaction)")

    # ------------------------------------------------------------------ the control cycle
    def on_state(self, data: bytes, info: dict[str, Any]) -> None:
        now = time.monotonic()
        if not self.sources.admits(info):
            return  # never used, and never a reason to stop commanding: the followed source goes on
        sample = self.states.admit(data, now)
        if sample is None:
            text = f"rejected /joint_states ({self.states.last_reason}); so far: {self.states.rejects.summary()}"
            log_throttled(self.get_logger(), "warning", "rejected_state", text)
            return
        self.sources.adopt()
        # The residuals' news, at every state, a repeated one too: a paused simulator repeats its last state,
        # and the residual of that state must still reach the supervisor (else it counts as lagging).
        if self._residual_sub is not None:
            take_polled(self._residual_sub)
        if not self.active:  # the states keep the gate current (stamp order, age) but get no command
            self._newest_position = sample.fields["position"].copy()
            return
        self._newest_position = None
        if sample.repeat:
            # The same state again (a simulator waiting to start, or paused): the source is alive and gets the same
            # answer, so that a lost command cannot deadlock it. After a reset there is none to repeat: it gets a
            # fresh one below (the same stamp gives the limiter no time: the last torque); in FAULT nothing.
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
        self._publish_state()  # before this cycle's command: the analysis dates a change by the command's stamp
        self._publish_reaction()
        if tau is None:
            return
        command = self._encoder.encode(sample.stamp_ns, tau)  # a JointState echoes the state's stamp
        self._pub_command.publish(command)
        self._last_command = command
        self.commands += 1
        self.cycles += 1

    # ------------------------------------------------------------------ other inputs
    def on_residual(self, data: bytes) -> None:
        sample = self.residuals.admit(data, time.monotonic())
        if sample is None:
            self.input_rejects["residual_invalid"] += 1
            text = f"rejected a residual ({self.residuals.last_reason})"
            log_throttled(self.get_logger(), "warning", "rejected_residual", text)
            return
        if not sample.repeat:
            self.controller.observe_residual(sample.fields["effort"])
            self.supervisor.after_residual(time.monotonic())

    def on_collision(self, msg: Bool) -> None:
        self.monitor = "alive" if self.monitor == "never seen" else self.monitor  # only liveliness says "lost"
        self.controller.observe_collision(bool(msg.data))

    def _on_monitor_liveliness(self, event: Any) -> None:
        # Judged by the supervision checks (StreamSupervisor.check): a lease that ran out while this process
        # itself stalled is not the monitor's loss.
        if event.alive_count > 0 or self.monitor != "never seen":
            self.monitor = "alive" if event.alive_count > 0 else "lost"

    def _on_trigger(self, msg: Empty) -> None:
        if not self.controller.request_reaction("trigger"):
            log_throttled(self.get_logger(), "info", "trigger", f"trigger ignored in {self.controller.state.value}")

    def _on_direction(self, msg: Vector3Stamped) -> None:
        vector = np.array([msg.vector.x, msg.vector.y, msg.vector.z])
        frame = msg.header.frame_id or self.model.base_frame
        try:
            self.controller.set_direction(vector, frame)
        except ValueError as exc:
            reason = "direction_frame_unknown" if "frame" in str(exc) else "direction_invalid"
            self.input_rejects[reason] += 1
            log_throttled(self.get_logger(), "warning", "direction", f"refused /reaction/direction: {exc}")

    def _on_target(self, msg: PoseStamped) -> None:
        try:
            position, rotation = pose_in_frame(msg, self.model.base_frame)
            self.controller.set_impedance_target(position, rotation)
        except ValueError as exc:
            self.input_rejects["impedance_target_invalid"] += 1
            log_throttled(self.get_logger(), "warning", "target", f"refused /impedance/target: {exc}")

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.active:
            response.success = False
            response.message = "inactive: activate starts from HOLD at the current configuration"
            return response
        previous = self.controller.state
        self.supervisor.forget_lag()
        self._restart()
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
        # float64_multiarray only, once per FAULT (the core decides): a forward command controller applies the last
        # command for ever, so the last word is zero torque (the hardware's gravity compensation floats the arm).
        tau = self.controller.take_fault_command()
        if tau is not None:
            self._pub_command.publish(self._encoder.encode(self.states.last_stamp_ns or 0, tau))
            self.commands += 1

    def _supervise(self) -> None:
        if not self.active:
            return  # nothing is commanded, so nothing to fault; activate starts judging afresh
        reason = self.supervisor.check(time.monotonic(), monitor_lost=self.monitor == "lost")
        if reason is not None:
            self._fault(reason)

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
        lifecycle = self.lifecycle_state
        if controller is None:
            level = DiagnosticStatus.ERROR if self.configure_error else DiagnosticStatus.WARN
            reason = f": configure failed: {self.configure_error}" if self.configure_error else ""
            return level, f"{lifecycle}{reason}", {"lifecycle": lifecycle, "commands": self.commands}
        state = controller.state
        rejects = self.rejects
        if state is ControllerState.FAULT:
            level, message = DiagnosticStatus.ERROR, f"FAULT: {controller.fault_reason}"
        elif not self.active:
            level, message = DiagnosticStatus.WARN, f"{lifecycle}: not commanding"
        else:
            level, message = DiagnosticStatus.OK, state.value
        level, message = self.sources.status(level, message)
        return (
            level,
            message,
            {
                "lifecycle": lifecycle,
                "refused_transitions": self.refused_transitions,
                "commands": self.commands,
                "cycles": self.cycles,
                "pending_reaction": controller.pending_cause or "",
                "monitor": self.monitor,
                **self.sources.values("state_source"),
                "rejected": rejects.total,
                "rejected_by_reason": rejects.summary(),
                **self.supervisor.counters(),
                **controller.counters(),
            },
        )


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ReactionControllerNode, NODE_NAME, args)
