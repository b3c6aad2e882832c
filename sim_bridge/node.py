"""``lwr_sim``: the PyBullet fake of the KUKA LWR IV+ as a ROS 2 node.

A thin node over :class:`sim_bridge.world.LwrWorld` (the physics) and :class:`sim_bridge.stepper.Stepper`
(when it steps: lockstep or real time, the command deadline, watchdog, pause, speed stop, faults). Its schema is
:mod:`sim_bridge.params`; its topics (``/joint_states``, ``/clock``, the ground truth on ``/sim/...``,
``/diagnostics``; the commands on ``command_topic``, pushes on ``/sim/apply_wrench``) and ``~/reset`` are
in ``../shared/interfaces.md``. It follows the commands of one publisher (by its GID, as FRI accepts one
remote): the first whose command is valid, until ``~/reset``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from dcreact_ros.commands import ArrayCommandGate
from dcreact_ros.core.model import ModelError
from dcreact_ros.gate import StateGate
from dcreact_ros.joint_state import RejectCounter, WrenchStampedCodec, encode_clock
from dcreact_ros.ros.diagnostics import DiagnosticsPublisher
from dcreact_ros.ros.executor import take_polled
from dcreact_ros.ros.io import CONTROL_QOS, JointStateWriter, log_at, log_throttled, with_message_info
from dcreact_ros.ros.node_runner import run_node
from dcreact_ros.ros.params import ParameterError, ParameterSet, destroyed_if_init_fails
from dcreact_ros.ros.publisher_gid import FollowedStream
from sim_bridge.faults import FaultInjector
from sim_bridge.params import SCHEMA, fault_config, stepper_config
from sim_bridge.scenario import ScenarioError, load_scenario, parse_obstacles, parse_push_schedule
from sim_bridge.stepper import REPUBLISH_S, Output, Stepper
from sim_bridge.world import LwrWorld, SimConfig, SimConfigError

__all__ = ["NODE_NAME", "LwrSimNode", "main"]

NODE_NAME = "lwr_sim"


class LwrSimNode(Node):
    """The ``lwr_sim`` node; ``kwargs`` go to ``rclpy.node.Node`` (e.g. ``context``, ``parameter_overrides``).

    Raises
    ------
    ParameterError
        On an invalid start-up parameter, naming it.
    """

    @destroyed_if_init_fails
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.world: LwrWorld | None = None
        try:
            self._setup()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ set-up
    def _setup(self) -> None:
        self.params = ParameterSet(self, SCHEMA)
        P = self.params
        self.world = world = self._make_world()
        self.params.attach_model(world.model)
        self.stepper = Stepper(world, stepper_config(P), FaultInjector(fault_config(P)), log=self._log)
        stamped = P["command_format"] == "joint_state"
        if stamped:
            self.gate = StateGate(world.joint_names, ("effort",), allow_extra=False, ordered=False)
        else:  # ros2_control's commands: neither names nor a stamp, data in command_joints order
            self.gate = ArrayCommandGate(world.joint_names, P["command_joints"])
        self.wrench_rejects = RejectCounter()  # /sim/apply_wrench, by reason
        self._state_writer = JointStateWriter(world.joint_names)
        self._ext_writer = JointStateWriter(world.joint_names)
        self._wrench_codec = WrenchStampedCodec(world.model.base_frame)
        self._reported: tuple[object, ...] = ()  # the transitions last reported on /diagnostics

        self._pub_state = self.create_publisher(JointState, "joint_states", CONTROL_QOS)
        self._pub_clock = self.create_publisher(ClockMsg, "/clock", CONTROL_QOS)
        self._pub_ext = self.create_publisher(JointState, "sim/external_torque", CONTROL_QOS)
        self._pub_wrench = self.create_publisher(WrenchStamped, "sim/contact_force", CONTROL_QOS)
        self._command_sub = self.create_subscription(
            JointState if stamped else Float64MultiArray,
            P["command_topic"],
            with_message_info(self._on_command),
            CONTROL_QOS,
            raw=True,
        )
        # One commander (FRI accepts one remote): the first publisher of a valid command, by its GID.
        self.commander = FollowedStream(
            self, self._command_sub, "commands", self.rejects, "other_commander", self.publish_diagnostics
        )
        self.create_subscription(WrenchStamped, "sim/apply_wrench", self._on_wrench, CONTROL_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._count_readers()

        # Wall-clock timers: the node is the source of simulated time, so they must not follow /clock.
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(REPUBLISH_S, self._on_timer, clock=self._wall)
        self._fast_timer = None
        self._diagnostics = DiagnosticsPublisher(self, self._status, P["diagnostics_rate_hz"], "lwr4plus_sim")
        self.params.on_change(self._on_params)

        self._publish([self.stepper.first_output()])
        self.get_logger().info(
            f"{P['mode']} at {P['rate_hz']:g} Hz, q0={np.round(world.q0, 4).tolist()}, "
            f"gravity compensation {'on' if P['gravity_compensation'] else 'off'}, "
            f"{len(world.obstacle_ids)} obstacle(s); waiting for the first command on {self._command_sub.topic_name}"
        )

    def _make_world(self) -> LwrWorld:
        P = self.params
        obstacles = self._parse("obstacles", lambda: parse_obstacles(P["obstacles"]))
        pushes = self._parse("push_schedule", lambda: parse_push_schedule(P["push_schedule"]))
        if P["scenario_file"]:
            scenario = self._parse("scenario_file", lambda: load_scenario(P["scenario_file"]))
            obstacles = (*obstacles, *scenario.obstacles)
            file_pushes = scenario.push_schedule
        else:
            file_pushes = ()
        config = SimConfig(
            **{name: P[name] for name in ("urdf_path", "ee_frame", "base_frame")},  # the robot model's
            dt=1.0 / P["rate_hz"],
            gui=P["gui"],
            q0=tuple(P["q0"]),
            gravity_compensation=P["gravity_compensation"],
            obstacles=obstacles,
            model_error=P["model_error"],
            friction_scale=P["friction_scale"],
            friction_error=P["friction_error"],
            noise_q_std=P["noise_q_std"],
            noise_dq_std=P["noise_dq_std"],
            noise_tau_std=P["noise_tau_std"],
            command_delay_steps=P["command_delay_steps"],
            seed=P["seed"],
        )
        try:
            world = LwrWorld(config)
        except SimConfigError as exc:
            raise ParameterError(f"parameter '{exc.field}': {exc.reason}") from exc
        except ModelError as exc:  # a FrameError names its parameter (ee_frame or base_frame)
            raise ParameterError(f"parameter '{getattr(exc, 'role', 'urdf_path')}': {exc}") from exc
        except RuntimeError as exc:  # no physics server (e.g. gui without a display)
            raise ParameterError(f"parameter 'gui': {exc}") from exc
        try:
            # Push links are checked against the loaded robot.
            for name, entries in (("push_schedule", pushes), ("scenario_file", file_pushes)):
                for push in entries:
                    self._parse(name, lambda push=push: world.add_push(push))
        except BaseException:
            world.close()
            raise
        return world

    @staticmethod
    def _parse(name: str, fn: Any) -> Any:
        try:
            return fn()
        except ScenarioError as exc:
            raise ParameterError(f"parameter '{name}': {exc}") from exc

    def _on_params(self, changes: dict[str, Any], values: dict[str, Any]) -> None:
        cfg = self.world.config
        for name in ("gravity_compensation", "noise_q_std", "noise_dq_std", "noise_tau_std"):
            setattr(cfg, name, values[name])
        self.stepper.q0 = np.array(values["q0"])
        self.stepper.faults.configure(fault_config(values))
        self.stepper.reconfigure(stepper_config(values))
        self._publish(self.stepper.resume())

    # ------------------------------------------------------------------ inputs
    @property
    def rejects(self) -> RejectCounter:
        """Refused /torque_command messages, by reason."""
        return self.gate.rejects

    def _on_command(self, data: bytes, info: dict[str, Any]) -> None:
        if not self.commander.admits(info):
            return
        sample = self.gate.admit(data)
        if sample is None:
            self._log_reject(self.gate.last_reason, f"names={list(self.gate.last_names)[:10]}")
            return
        readers = self._readers[0]
        outputs, refusal = self.stepper.on_command(sample.stamp_ns, sample.fields["effort"].copy(), readers)
        if refusal is not None:
            self.rejects[refusal] += 1
            expected = self.stepper.expected_ns
            waiting = "none (state not published)" if expected is None else f"{expected * 1e-9:.6f} s"
            self._log_reject(refusal, f"stamp {sample.stamp_ns * 1e-9:.6f} s, waiting for {waiting}")
        else:
            self.commander.adopt()
            if not self.stepper.started and self.params["min_subscribers"]:
                text = f"waiting for {self.params['min_subscribers']} subscribers of /joint_states ({readers} so far)"
                log_throttled(self.get_logger(), "info", "readers", text)
        self._publish(outputs)

    def _log_reject(self, reason: str, detail: str) -> None:
        text = f"rejected {self._command_sub.topic_name} ({reason}; {self.rejects[reason]} so far) {detail}"
        log_throttled(self.get_logger(), "warning", "rejected_command", text.rstrip())

    def _count_readers(self) -> None:
        # Matched readers of each output, counted on the timer rather than at every step (4 calls, ~10 µs).
        publishers = (self._pub_state, self._pub_clock, self._pub_ext, self._pub_wrench)
        self._readers = tuple(p.get_subscription_count() for p in publishers)

    def _on_timer(self) -> None:
        self._count_readers()
        # Commands already waiting are taken first: a starved process serves an expired timer before them.
        take_polled(self._command_sub)
        self._publish(self.stepper.on_timer())

    def _on_wrench(self, msg: WrenchStamped) -> None:
        link = msg.header.frame_id.lstrip("/")
        w = msg.wrench
        force = (w.force.x, w.force.y, w.force.z)
        torque = (w.torque.x, w.torque.y, w.torque.z)
        finite = all(math.isfinite(v) for v in (*force, *torque))
        if not link:
            if finite and not any((*force, *torque)):
                self.world.clear_wrenches()  # a zero wrench without a link lifts every push
                return
            self.wrench_rejects["no_link"] += 1
            log_throttled(self.get_logger(), "warning", "wrench", "rejected /sim/apply_wrench: no link in frame_id")
            return
        try:
            self.world.set_wrench(link, force, torque)
        except ScenarioError as exc:
            self.wrench_rejects["unknown_link" if "cannot push" in str(exc) else "invalid_wrench"] += 1
            log_throttled(self.get_logger(), "warning", "wrench", f"rejected /sim/apply_wrench: {exc}")

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        del request
        self.commander.release()  # the next publisher of a valid command is followed
        outputs = self.stepper.reset(np.array(self.params["q0"]))
        self._publish(outputs)
        response.success = True
        state = outputs[-1].state
        response.message = f"robot at rest at q0 = {np.round(state.q_true, 4).tolist()}, t = {state.t:.6f} s"
        self.get_logger().info(response.message)
        return response

    def _log(self, level: str, text: str) -> None:
        log_at(self.get_logger(), level, text)

    # ------------------------------------------------------------------ outputs
    def _publish(self, outputs: list[Output]) -> None:
        for output in outputs:
            # /joint_states first: it is what the controller waits for.
            for s in output.samples:
                self._pub_state.publish(self._state_writer.serialize(s.t_ns, s.position, s.velocity, s.effort))
            self._publish_ground_truth(output)
        self._update_fast_timer()
        values = self._status_key()
        if values != self._reported:
            self._reported = values
            self.publish_diagnostics()

    def _publish_ground_truth(self, output: Output) -> None:
        if not output.stepped and self.stepper.started:
            return  # a paused simulator publishes its last state again, for liveness, and nothing else
        state = output.state
        t_ns = state.t_ns
        # The other streams are skipped while nobody listens: a publish costs ~50 µs, a third of a step.
        _, clock_readers, ext_readers, wrench_readers = self._readers
        if clock_readers:
            self._pub_clock.publish(encode_clock(t_ns))
        if ext_readers:
            self._pub_ext.publish(self._ext_writer.serialize(t_ns, effort=state.tau_ext_true))
        if wrench_readers:
            self._pub_wrench.publish(self._wrench_codec.encode(t_ns, state.external_force, state.external_torque))

    def _update_fast_timer(self) -> None:
        """A timer at rate_hz only while the stepper needs one (real time, or a lockstep without commander)."""
        needed = self.stepper.needs_fast_timer()
        if needed and self._fast_timer is None:
            self._fast_timer = self.create_timer(1.0 / self.params["rate_hz"], self._on_timer, clock=self._wall)
        elif not needed and self._fast_timer is not None:
            self.destroy_timer(self._fast_timer)
            self._fast_timer = None

    def _state_name(self) -> str:
        stepper = self.stepper
        if stepper.safety_stop_ns is not None:
            return "SAFETY_STOP"
        if self.world.braked:
            return "WATCHDOG_HOLD"
        return "RUNNING"

    def _status_key(self) -> tuple[object, ...]:
        stepper = self.stepper
        return (self._state_name(), stepper.watchdog_trips, stepper.safety_stops, stepper.paused, stepper.free_running)

    def diagnostics_values(self) -> dict[str, str]:
        """The key/values of the status (also published on /diagnostics)."""
        world = self.world
        stepper = self.stepper
        values = {
            "state": self._state_name(),
            "safety_stops": str(stepper.safety_stops),
            "paused": str(stepper.paused).lower(),
            "safety_stop_s": "" if stepper.safety_stop_ns is None else f"{stepper.safety_stop_ns * 1e-9:.6f}",
            "mode": self.params["mode"],
            "started": str(stepper.started).lower(),
            "sim_time_s": f"{world.t:.6f}",
            "steps": str(stepper.steps),
            "late": str(stepper.late),
            "missed": str(stepper.missed),
            "commander_losses": str(stepper.commander_losses),
            "rejected": str(self.rejects.total),
            "saturations": str(world.saturation_steps),
            "saturations_per_joint": ",".join(str(int(v)) for v in world.saturation_counts),
            "watchdog_trips": str(stepper.watchdog_trips),
            "hold_since_s": "" if stepper.hold_since_ns is None else f"{stepper.hold_since_ns * 1e-9:.6f}",
            "last_valid_command_s": "" if stepper.last_valid_ns is None else f"{stepper.last_valid_ns * 1e-9:.6f}",
            "contacts": str(world.state.contact_count),
            "wrench_rejected": str(self.wrench_rejects.total),
            "realtime_factor": f"{stepper.realtime_factor():.3f}",
            "numerical_resets": str(stepper.numerical_resets),
            **self.commander.values("commander"),
            **self._latency_values(),
        }
        for reason, count in sorted(self.rejects.items()):
            values[f"rejected_{reason}"] = str(count)
        for reason, count in sorted(self.wrench_rejects.items()):
            values[f"wrench_rejected_{reason}"] = str(count)
        for kind, count in sorted(stepper.faults.counts.items()):
            values[f"fault_{kind}"] = str(count)
        return values

    def _latency_values(self) -> dict[str, str]:
        summary = self.stepper.latency.summary(1.0 / self.params["rate_hz"])
        if not summary["samples"]:
            return {"latency_samples": "0"}
        return {
            "latency_samples": str(summary["samples"]),
            "latency_us_median": f"{summary['median_us']:.1f}",
            "latency_us_p99": f"{summary['p99_us']:.1f}",
            "latency_over_period_fraction": f"{summary['over_period_fraction']:.6f}",
            "latency_never_fraction": f"{summary['never_fraction']:.6f}",
            "latency_histogram_us": ",".join(f"{k}:{v}" for k, v in summary["histogram_us"].items()),
        }

    def publish_diagnostics(self) -> None:
        """The status now: on the timer, and at once on a transition (:meth:`_status_key`) or a refused commander."""
        self._diagnostics.publish()

    def _status(self) -> tuple[bytes, str, dict[str, str]]:
        values = self.diagnostics_values()
        held = values["state"] == "WATCHDOG_HOLD"
        level = DiagnosticStatus.WARN if held else DiagnosticStatus.OK
        if values["state"] == "SAFETY_STOP":
            level = DiagnosticStatus.ERROR
            message = f"safety stop (joint speed) at t = {values['safety_stop_s']} s; ~/reset to release"
        elif self.stepper.free_running:
            level = DiagnosticStatus.ERROR
            message = "lockstep: commander lost; running without commands"
        elif held:
            message = "watchdog hold: no valid /torque_command"
        elif not self.stepper.started:
            message = "waiting for the first /torque_command"
        else:
            message = "running"
        level, message = self.commander.status(level, message)
        return level, message, values

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Release the physics server (idempotent; run_node and the tests call it)."""
        if self.world is not None:
            self.world.close()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point of ``lwr_sim``."""
    return run_node(LwrSimNode, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
