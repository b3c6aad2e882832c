"""``lwr_sim``: the PyBullet fake of the KUKA LWR IV+ as a ROS 2 node.

A thin wrapper around :class:`sim_bridge.world.LwrWorld` (see the interface in
``../shared/interfaces.md``):

* publishes ``/joint_states`` (measured q, q̇ and applied joint torque, stamped
  with the simulated time at the end of the step), ``/clock``,
  ``/sim/external_torque`` (ground-truth τ_ext), ``/sim/contact_force`` (total
  external wrench, world = ``lwr_link_0`` axes, moment about the origin) and
  ``/diagnostics`` (status ``lwr_sim``, at ``diagnostics_rate_hz`` of wall time
  and on every watchdog transition);
* subscribes ``/torque_command`` (torque on top of the hardware's gravity
  compensation, stamped with the state it was computed from) and
  ``/sim/apply_wrench`` (a held push at the origin of link ``header.frame_id``);
* offers ``~/reset`` (std_srvs/Trigger): the robot back at rest at ``q0``.

Stepping
--------
``lockstep`` (default, deterministic): after publishing state k the node waits
for the command stamped with state k's time and steps as soon as it arrives
(inside the subscription callback). If none comes within ``command_timeout_s``
of wall time it steps anyway (counted as late and missed) with the last valid
command, so simulated time always advances. Commands stamped for another state
are stale: counted, never applied.

``realtime``: a wall-clock timer steps at ``rate_hz`` with the newest valid
command; a command whose stamp is not the last published state's is counted as
late, a tick without a new command as missed (and late).

In both modes nothing moves before the first valid command arrives and at least
``min_subscribers`` readers of ``/joint_states`` are matched (so that a recorder
started with the suite misses nothing); until then state 0 is re-published every
0.1 s so that late joiners get it.

Watchdog: after ``watchdog_timeout_s`` of simulated time without a valid
command the robot is held (brakes-like, gravity compensated) and the status
becomes ``WATCHDOG_HOLD``; the next valid command releases it. Until the
watchdog trips, a missing command is replaced by the last valid one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from dcreact_ros.core.model import ModelError
from dcreact_ros.node_runner import run_node
from dcreact_ros.params import REALTIME_PRIORITY, Param, ParameterError, ParameterSet, destroyed_if_init_fails
from dcreact_ros.ros_io import (
    CONTROL_QOS,
    JointStateReader,
    JointStateWriter,
    RejectCounter,
    ns_to_stamp,
)
from sim_bridge.faults import CORRUPT_KINDS, FaultConfig, FaultInjector, Sample
from sim_bridge.scenario import ScenarioError, load_scenario, parse_obstacles, parse_push_schedule
from sim_bridge.world import DEFAULT_Q0, TYPICAL_FRICTION_SCALE, LwrWorld, SimConfig, SimConfigError, SimState

__all__ = ["NODE_NAME", "PARAMETERS", "LwrSimNode", "main"]

#: While paused, the last state is published again this often [s, wall time].
PAUSED_REPUBLISH_S = 0.05

NODE_NAME = "lwr_sim"
#: Frame of /sim/contact_force: the base, which sits at the world origin with world axes.
WRENCH_FRAME = "lwr_link_0"
#: Wall-clock period of the start-up re-publication of state 0 [s].
STARTUP_REPUBLISH_S = 0.1
#: Loop-latency samples kept for the statistics on /diagnostics.
LATENCY_SAMPLES = 1 << 17

PARAMETERS: list[Param] = [
    Param(
        "mode",
        "lockstep",
        "stepping: 'lockstep' = one step per command stamped with the last published state (deterministic); "
        "'realtime' = a wall-clock timer at rate_hz with the newest command",
        choices=("lockstep", "realtime"),
        read_only=True,
    ),
    Param(
        "rate_hz", 1000.0, "simulation rate [Hz]: the time step is 1/rate_hz", min=100.0, max=10000.0, read_only=True
    ),
    Param("q0", list(DEFAULT_Q0), "initial and ~/reset configuration [rad], within the joint limits", length=7),
    Param(
        "gravity_compensation",
        True,
        "add the hardware's gravity compensation g(q) to /torque_command, as the LWR's FRI torque mode does",
    ),
    Param(
        "command_timeout_s",
        0.1,
        "lockstep: wall time to wait for a step's command before stepping without it (counted late) [s]",
        min=0.001,
        max=10.0,
    ),
    Param(
        "velocity_stop_factor",
        1.2,
        "safety stop (brakes, latched until ~/reset) when a joint speed exceeds this factor × its URDF velocity "
        "limit, like the LWR's own speed monitoring; 0 = off",
        min=0.0,
        max=100.0,
    ),
    Param(
        "min_subscribers",
        0,
        "do not start before this many readers of /joint_states are matched (e.g. the suite plus a recorder)",
        min=0,
        max=100,
        read_only=True,
    ),
    Param(
        "watchdog_timeout_s",
        0.005,
        "simulated time without a valid command after which the robot is held, brakes-like [s]",
        min=0.0,
        exclusive_min=True,
        max=10.0,
    ),
    Param("urdf_path", "", "URDF of the simulated robot; '' = the package's urdf/lwr4plus.urdf", read_only=True),
    Param("gui", False, "open the PyBullet GUI instead of running headless", read_only=True),
    Param(
        "obstacles",
        "",
        "YAML list of obstacles in world axes [m, rad, kg]: {type: box, size, position, rpy, mass (0 = fixed), "
        "friction}, {type: table, size: [x, y], height, position: [x, y]}, {type: floor, height}",
        read_only=True,
    ),
    Param(
        "scenario_file",
        "",
        "YAML file with optional 'obstacles' and 'push_schedule' lists (same entries); '' = none",
        read_only=True,
    ),
    Param(
        "push_schedule",
        "",
        "YAML list of scripted pushes {start_s, end_s [s, sim time], link, force [N], torque [Nm]}, world axes, "
        "at the link origin",
        read_only=True,
    ),
    Param(
        "model_error",
        0.0,
        "relative difference of the simulated robot's link masses, inertias and COMs from the URDF (seeded); 0 = exact",
        min=0.0,
        max=0.5,
        read_only=True,
    ),
    Param(
        "friction_scale",
        0.0,
        "residual link-side joint friction as a fraction of the Jubien 2014 Coulomb/viscous values; 0 = none, "
        f"{TYPICAL_FRICTION_SCALE:g} is representative of the LWR's torque loop",
        min=0.0,
        max=1.0,
        read_only=True,
    ),
    Param("noise_q_std", 0.0, "std of Gaussian noise on the measured joint positions [rad]", min=0.0, max=1.0),
    Param("noise_dq_std", 0.0, "std of Gaussian noise on the measured joint velocities [rad/s]", min=0.0, max=10.0),
    Param("noise_tau_std", 0.0, "std of Gaussian noise on the measured joint torques [Nm]", min=0.0, max=100.0),
    Param(
        "command_delay_steps", 0, "steps between a command's arrival and its effect", min=0, max=1000, read_only=True
    ),
    Param("seed", 0, "seed of the model error, the noise and the faults (independent streams)", min=0, read_only=True),
    Param("fault_drop_probability", 0.0, "probability that a /joint_states sample is dropped", min=0.0, max=1.0),
    Param("fault_delay_steps", 0, "/joint_states carries the state of this many steps earlier", min=0, max=1000),
    Param("fault_stall_at_s", -1.0, "simulated time at which the simulator stalls once [s]; negative = never"),
    Param("fault_stall_ms", 0.0, "length of that stall [ms of wall time]", min=0.0, max=60000.0),
    Param(
        "fault_corrupt_probability",
        0.0,
        "probability that a burst of corrupted /joint_states samples starts",
        min=0.0,
        max=1.0,
    ),
    Param(
        "fault_corrupt_kind",
        "nan",
        "corruption: 'nan' = one joint's values NaN, 'noise' = Gaussian noise of fault_corrupt_std",
        choices=CORRUPT_KINDS,
    ),
    Param("fault_corrupt_std", 0.1, "std of the 'noise' corruption [rad, rad/s, Nm]", min=0.0, max=100.0),
    Param("fault_corrupt_burst_steps", 1, "length of a corruption burst [samples]", min=1, max=100000),
    Param(
        "fault_reorder_probability",
        0.0,
        "probability that a sample is held back and published after the next one",
        min=0.0,
        max=1.0,
    ),
    Param(
        "pause_at_s",
        -1.0,
        "simulated time at which the simulator stops stepping and holds its last published state, e.g. the end "
        "of a study, so that stopping the nodes afterwards changes nothing [s]; negative = never",
        max=1.0e6,
    ),
    REALTIME_PRIORITY,
    Param(
        "diagnostics_rate_hz",
        1.0,
        "rate of the /diagnostics status [Hz, wall time]",
        min=0.1,
        max=100.0,
        read_only=True,
    ),
]


def _fault_config(values: Mapping[str, Any]) -> FaultConfig:
    return FaultConfig(
        drop_probability=values["fault_drop_probability"],
        delay_steps=values["fault_delay_steps"],
        stall_at_s=values["fault_stall_at_s"],
        stall_ms=values["fault_stall_ms"],
        corrupt_probability=values["fault_corrupt_probability"],
        corrupt_kind=values["fault_corrupt_kind"],
        corrupt_std=values["fault_corrupt_std"],
        corrupt_burst_steps=values["fault_corrupt_burst_steps"],
        reorder_probability=values["fault_reorder_probability"],
        seed=values["seed"],
    )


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
        self._limits: tuple[np.ndarray, np.ndarray] | None = None
        try:
            self._setup()
        except BaseException:
            self.close()
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ set-up
    def _setup(self) -> None:
        self.params = ParameterSet(self, PARAMETERS, cross_check=self._cross_check)
        P = self.params
        self._lockstep = P["mode"] == "lockstep"
        self.world = self._make_world()
        world = self.world
        self._limits = (np.array(world.model.position_lower), np.array(world.model.position_upper))
        self._dt = world.dt
        self._faults = FaultInjector(_fault_config(P.as_dict()))

        self._reader = JointStateReader(world.joint_names, required=("effort",), allow_extra=False)
        self._state_writer = JointStateWriter(world.joint_names)
        self._ext_writer = JointStateWriter(world.joint_names)
        self._clock_msg = ClockMsg()
        self._wrench_msg = WrenchStamped()
        self._wrench_msg.header.frame_id = WRENCH_FRAME

        # Counters (reported on /diagnostics).
        self.rejects = RejectCounter()  # /torque_command, by reason
        self.wrench_rejects = RejectCounter()  # /sim/apply_wrench, by reason
        self.steps = 0
        self.late = 0
        self.missed = 0
        self.watchdog_trips = 0
        self.safety_stops = 0
        # Loop latency samples (publish of a state → arrival of its command) [ns], the newest LATENCY_SAMPLES.
        self._latencies_ns = np.zeros(LATENCY_SAMPLES, dtype=np.int64)
        self._latency_count = 0
        self._latency_stamp_ns: int | None = None
        self._latency_sent_ns = 0
        self._safety_stop_ns: int | None = None
        self.numerical_resets = 0
        self.paused = False
        self._paused_published = 0.0
        self._paused_at_wall: float | None = None  # the wall clock stops for the real-time factor

        self._started = False
        self._expected_ns: int | None = None  # lockstep: stamp of the state whose command we wait for
        self._last_published_ns = -1
        self._last_cmd = np.zeros(world.n)
        self._last_valid_ns: int | None = None
        self._steps_without_cmd = 0
        self._hold_since_ns: int | None = None
        self._pending: np.ndarray | None = None  # realtime: newest valid command since the last tick
        self._pending_ns = -1
        self._wall_start = time.monotonic()
        self._sim_start_ns = 0

        self._pub_state = self.create_publisher(JointState, "joint_states", CONTROL_QOS)
        self._pub_clock = self.create_publisher(ClockMsg, "/clock", CONTROL_QOS)
        self._pub_ext = self.create_publisher(JointState, "sim/external_torque", CONTROL_QOS)
        self._pub_wrench = self.create_publisher(WrenchStamped, "sim/contact_force", CONTROL_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", CONTROL_QOS)
        self.create_subscription(JointState, "torque_command", self._on_command, CONTROL_QOS, raw=True)
        self.create_subscription(WrenchStamped, "sim/apply_wrench", self._on_wrench, CONTROL_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)

        # Wall-clock timers: the node is the source of simulated time, so they must not follow /clock.
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._startup_timer = self.create_timer(STARTUP_REPUBLISH_S, self._on_startup_timer, clock=self._wall)
        self._diag_timer = self.create_timer(1.0 / P["diagnostics_rate_hz"], self.publish_diagnostics, clock=self._wall)
        self._timeout_timer = None
        self._timeout_armed = False
        self._tick_timer = None
        if self._lockstep:
            self._timeout_timer = self.create_timer(P["command_timeout_s"] / 2, self._on_timeout, clock=self._wall)
        else:
            self._tick_timer = self.create_timer(1.0 / P["rate_hz"], self._on_tick, clock=self._wall)
        self.params.on_change(self._on_params)

        self._publish(world.state)
        self.get_logger().info(
            f"{P['mode']} at {P['rate_hz']:g} Hz, q0={np.round(world.q0, 4).tolist()}, "
            f"gravity compensation {'on' if P['gravity_compensation'] else 'off'}, "
            f"{len(world.obstacle_ids)} obstacle(s); waiting for the first /torque_command"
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
            urdf_path=P["urdf_path"],
            dt=1.0 / P["rate_hz"],
            gui=P["gui"],
            q0=tuple(P["q0"]),
            gravity_compensation=P["gravity_compensation"],
            obstacles=obstacles,
            model_error=P["model_error"],
            friction_scale=P["friction_scale"],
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
        except ModelError as exc:
            raise ParameterError(f"parameter 'urdf_path': {exc}") from exc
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

    def _cross_check(self, values: Mapping[str, Any]) -> None:
        if self._limits is None:
            return  # at start-up the world checks q0 against the URDF it loads
        lo, hi = self._limits
        q0 = np.asarray(values["q0"], dtype=float)
        bad = [i for i in range(len(q0)) if not lo[i] <= q0[i] <= hi[i]]
        if bad:
            raise ParameterError(
                "parameter 'q0' is outside the joint limits: "
                + ", ".join(f"joint {i + 1} = {q0[i]:g} not in [{lo[i]:g}, {hi[i]:g}]" for i in bad)
            )

    def _on_params(self, changes: dict[str, Any]) -> None:
        world = self.world
        cfg = world.config
        for name in ("gravity_compensation", "noise_q_std", "noise_dq_std", "noise_tau_std"):
            if name in changes:
                setattr(cfg, name, changes[name])
        if any(name.startswith("fault_") for name in changes):
            self._faults.configure(_fault_config(self.params.as_dict()))
        if "command_timeout_s" in changes and self._timeout_timer is not None:
            self._timeout_timer.cancel()
            self.destroy_timer(self._timeout_timer)
            self._timeout_timer = self.create_timer(
                changes["command_timeout_s"] / 2, self._on_timeout, clock=self._wall
            )

    # ------------------------------------------------------------------ inputs
    def _read_command(self, data: bytes) -> tuple[int, np.ndarray] | None:
        """(stamp [ns], effort in model order), or None (counted by reason, logged) if the command is invalid.

        The subscription is raw: the bytes are decoded by dcreact_ros.cdr, not into a Python message.
        """
        decoded = self._reader.read_raw(data)
        if decoded is not None:
            stamp, fields = decoded
            return stamp, np.array(fields["effort"], dtype=float)
        self._reject(self._reader.last_reason, f"names={list(self._reader.last_names)[:10]}")
        return None

    def _reject(self, reason: str, detail: str = "") -> None:
        self.rejects[reason] += 1
        self.get_logger().warning(
            f"rejected /torque_command ({reason}; {self.rejects[reason]} so far) {detail}".rstrip(),
            throttle_duration_sec=1.0,
        )

    def _on_command(self, data: bytes) -> None:
        command = self._read_command(data)
        if command is None:
            return
        stamp, tau = command
        if stamp == self._latency_stamp_ns:
            # State published → its command received: the loop latency a 1 kHz link must stay under.
            self._latencies_ns[self._latency_count % self._latencies_ns.size] = time.perf_counter_ns() - (
                self._latency_sent_ns
            )
            self._latency_count += 1
            self._latency_stamp_ns = None
        if self._lockstep:
            if self._expected_ns is None or stamp != self._expected_ns:
                self._reject("stale", f"stamp {stamp * 1e-9:.6f} s, waiting for {self._expected_label()}")
                return
            if self._begin():
                self._advance(tau, stamp)
        else:
            self._pending = tau
            self._pending_ns = stamp
            self._begin()

    def _expected_label(self) -> str:
        return "none (state not published)" if self._expected_ns is None else f"{self._expected_ns * 1e-9:.6f} s"

    def _begin(self) -> bool:
        """Start running on the first valid command, once enough readers of /joint_states are matched."""
        if self._started:
            return True
        wanted = self.params["min_subscribers"]
        if wanted and self._pub_state.get_subscription_count() < wanted:
            self.get_logger().info(
                f"waiting for {wanted} subscribers of /joint_states "
                f"({self._pub_state.get_subscription_count()} so far)",
                throttle_duration_sec=1.0,
            )
            return False
        if not self._started:
            self._started = True
            self._startup_timer.cancel()
            self._wall_start = time.monotonic()
            self._sim_start_ns = self.world.t_ns
            self.get_logger().info("first valid command: running")
        return True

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
            self.get_logger().warning(
                "rejected /sim/apply_wrench: header.frame_id must name a link", throttle_duration_sec=1.0
            )
            return
        try:
            self.world.set_wrench(link, force, torque)
        except ScenarioError as exc:
            self.wrench_rejects["unknown_link" if "cannot push" in str(exc) else "invalid_wrench"] += 1
            self.get_logger().warning(f"rejected /sim/apply_wrench: {exc}", throttle_duration_sec=1.0)

    def _check_speed(self, state: SimState) -> None:
        factor = self.params["velocity_stop_factor"]
        if factor <= 0.0 or self._safety_stop_ns is not None:
            return
        ratio = np.abs(state.dq_true) / self.world.model.velocity_limit
        if ratio.max() > factor:
            joint = int(np.argmax(ratio))
            self._safety_stop_ns = state.t_ns
            self.safety_stops += 1
            self.world.brake(True)
            self.get_logger().error(
                f"safety stop at t = {state.t:.4f} s: {self.world.joint_names[joint]} at {state.dq_true[joint]:+.2f} "
                f"rad/s, {ratio[joint]:.2f} × its limit; brakes on until ~/reset"
            )
            self.publish_diagnostics()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        del request
        self._safety_stop_ns = None
        state = self.world.reset(self.params["q0"], keep_time=self._started)
        self._last_cmd[:] = 0.0
        self._pending = None
        self._steps_without_cmd = 0
        if self._hold_since_ns is not None:
            self._hold_since_ns = None
            self.publish_diagnostics()
        self._publish(state)
        response.success = True
        response.message = f"robot at rest at q0 = {np.round(state.q_true, 4).tolist()}, t = {state.t:.6f} s"
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ stepping
    def _on_timeout(self) -> None:
        # The timer runs at half the timeout and steps on its second expiry: when this process was
        # starved, the executor serves the expired timer before the command already waiting for it,
        # and the first expiry only arms the timeout so that the waiting command is taken first.
        if not self._started or self._hold_paused():
            return
        if not self._timeout_armed:
            self._timeout_armed = True
            return
        self._advance(None, None)

    def _on_tick(self) -> None:
        if not self._started or self._hold_paused():
            return
        if self._pending is not None:
            tau, stamp = self._pending, self._pending_ns
            self._pending = None
            if stamp != self._last_published_ns:
                self.late += 1
            self._advance(tau, stamp, count_late=False)
        else:
            self._advance(None, None)

    def _hold_paused(self) -> bool:
        """While paused, re-publish the last state every PAUSED_REPUBLISH_S, as before the start.

        The same stamp again tells the readers that the source is alive (the controller does not
        fault on stale states) without giving them anything new to integrate.
        """
        if not self.paused:
            return False
        now = time.monotonic()
        state = self.world.state
        if now - self._paused_published >= PAUSED_REPUBLISH_S and state.t_ns == self._last_published_ns:
            self._paused_published = now
            self._pub_state.publish(self._state_writer.fill(state.t_ns, state.q, state.dq, state.tau_measured))
        return True

    def _advance(self, tau: np.ndarray | None, stamp: int | None, count_late: bool = True) -> None:
        """One step with a valid command ``tau`` (stamped ``stamp``), or without one (``None``)."""
        world = self.world
        pause_at_s = self.params["pause_at_s"]
        if pause_at_s >= 0.0 and world.t_ns >= round(pause_at_s * 1e9):
            if not self.paused:
                self.paused = True
                self._paused_at_wall = time.monotonic()
                self.get_logger().info(f"paused at t = {world.t:.4f} s (pause_at_s)")
                self.publish_diagnostics()
            return
        self.paused = False
        self._paused_at_wall = None
        self._expected_ns = None
        if tau is not None:
            self._last_cmd = tau
            self._last_valid_ns = stamp
            self._steps_without_cmd = 0
            if world.braked and self._safety_stop_ns is None:
                world.brake(False)
                held = (world.t_ns - self._hold_since_ns) * 1e-9 if self._hold_since_ns is not None else 0.0
                self._hold_since_ns = None
                self.get_logger().info(f"valid commands are back after {held:.3f} s of hold: torque mode")
                self.publish_diagnostics()
        else:
            if count_late:
                self.late += 1
            self.missed += 1
            self._steps_without_cmd += 1
            if not world.braked and self._steps_without_cmd * self._dt >= self.params["watchdog_timeout_s"] - 1e-12:
                world.brake(True)
                self.watchdog_trips += 1
                self._hold_since_ns = world.t_ns
                self.get_logger().warning(
                    f"watchdog: no valid /torque_command for {self._steps_without_cmd * self._dt:.4f} s of "
                    f"simulated time; holding the robot at t = {world.t:.4f} s"
                )
                self.publish_diagnostics()
        state = world.step(self._last_cmd)
        self.steps += 1
        self._check_speed(state)
        if not (np.isfinite(state.q_true).all() and np.isfinite(state.dq_true).all()):
            # Should never happen; if PyBullet ever diverges, start over instead of publishing garbage.
            self.numerical_resets += 1
            self.get_logger().error("the simulation diverged (non-finite state); resetting the robot to q0")
            state = world.reset(self.params["q0"], keep_time=True)
            self._last_cmd = np.zeros(world.n)
        if self._faults.config.stall_ms > 0.0:
            stall = self._faults.stall_seconds(state.t_ns)
            if stall > 0.0:
                self.get_logger().warning(f"fault injection: stalling {stall * 1e3:.0f} ms at t = {state.t:.4f} s")
                time.sleep(stall)
        self._publish(state)

    # ------------------------------------------------------------------ outputs
    def _publish(self, state: SimState) -> None:
        t_ns = state.t_ns
        # /joint_states first: it is what the controller waits for.
        if self._faults.enabled:
            samples = self._faults.process(Sample(t_ns, state.q, state.dq, state.tau_measured))
        else:
            samples = (Sample(t_ns, state.q, state.dq, state.tau_measured),)
        published = None
        for s in samples:
            self._pub_state.publish(self._state_writer.serialize(s.t_ns, s.position, s.velocity, s.effort))
            published = s.t_ns if published is None else max(published, s.t_ns)
        if published is not None:
            self._last_published_ns = max(self._last_published_ns, published)
            self._expected_ns = published
            self._latency_stamp_ns = published
            self._latency_sent_ns = time.perf_counter_ns()
        if self._timeout_timer is not None:
            self._timeout_timer.reset()
            self._timeout_armed = False
        # The other streams are skipped while nobody listens: a publish costs ~50 µs, a third of a step.
        if self._pub_clock.get_subscription_count():
            ns_to_stamp(t_ns, self._clock_msg.clock)
            self._pub_clock.publish(self._clock_msg)
        if self._pub_ext.get_subscription_count():
            self._pub_ext.publish(self._ext_writer.serialize(t_ns, effort=state.tau_ext_true))
        if self._pub_wrench.get_subscription_count():
            msg = self._wrench_msg
            ns_to_stamp(t_ns, msg.header.stamp)
            force, torque = state.external_force, state.external_torque
            msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(v) for v in force)
            msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = (float(v) for v in torque)
            self._pub_wrench.publish(msg)

    def _on_startup_timer(self) -> None:
        if self._started:
            self._startup_timer.cancel()
            return
        state = self.world.state
        ns_to_stamp(state.t_ns, self._clock_msg.clock)
        self._pub_clock.publish(self._clock_msg)
        self._pub_state.publish(self._state_writer.fill(state.t_ns, state.q, state.dq, state.tau_measured))
        self._pub_ext.publish(self._ext_writer.fill(state.t_ns, effort=state.tau_ext_true))
        self._expected_ns = state.t_ns
        self._last_published_ns = max(self._last_published_ns, state.t_ns)

    def diagnostics_values(self) -> dict[str, str]:
        """The key/values of the status (also published on /diagnostics)."""
        world = self.world
        wall = (self._paused_at_wall or time.monotonic()) - self._wall_start
        sim = (world.t_ns - self._sim_start_ns) * 1e-9
        values = {
            "state": "SAFETY_STOP"
            if self._safety_stop_ns is not None
            else ("WATCHDOG_HOLD" if world.braked else "RUNNING"),
            "safety_stops": str(self.safety_stops),
            "paused": str(self.paused).lower(),
            "safety_stop_s": "" if self._safety_stop_ns is None else f"{self._safety_stop_ns * 1e-9:.6f}",
            "mode": self.params["mode"],
            "started": str(self._started).lower(),
            "sim_time_s": f"{world.t:.6f}",
            "steps": str(self.steps),
            "late": str(self.late),
            "missed": str(self.missed),
            "rejected": str(self.rejects.total),
            "saturations": str(world.saturation_steps),
            "saturations_per_joint": ",".join(str(int(v)) for v in world.saturation_counts),
            "watchdog_trips": str(self.watchdog_trips),
            "hold_since_s": "" if self._hold_since_ns is None else f"{self._hold_since_ns * 1e-9:.6f}",
            "last_valid_command_s": "" if self._last_valid_ns is None else f"{self._last_valid_ns * 1e-9:.6f}",
            "contacts": str(world.state.contact_count),
            "wrench_rejected": str(self.wrench_rejects.total),
            "realtime_factor": f"{sim / wall:.3f}" if self._started and wall > 0 else "0",
            "numerical_resets": str(self.numerical_resets),
            **self._latency_values(),
        }
        for reason, count in sorted(self.rejects.items()):
            values[f"rejected_{reason}"] = str(count)
        for reason, count in sorted(self.wrench_rejects.items()):
            values[f"wrench_rejected_{reason}"] = str(count)
        for kind, count in sorted(self._faults.counts.items()):
            values[f"fault_{kind}"] = str(count)
        return values

    def _latency_values(self) -> dict[str, str]:
        count = min(self._latency_count, self._latencies_ns.size)
        if count == 0:
            return {"latency_samples": "0"}
        samples = self._latencies_ns[:count] * 1e-3
        return {
            "latency_samples": str(self._latency_count),
            "latency_us_median": f"{np.median(samples):.1f}",
            "latency_us_p99": f"{np.percentile(samples, 99):.1f}",
        }

    def publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        status = DiagnosticStatus()
        status.name = NODE_NAME
        status.hardware_id = "lwr4plus_sim"
        held = values["state"] == "WATCHDOG_HOLD"
        status.level = DiagnosticStatus.WARN if held else DiagnosticStatus.OK
        if values["state"] == "SAFETY_STOP":
            status.level = DiagnosticStatus.ERROR
            status.message = f"safety stop (joint speed) at t = {values['safety_stop_s']} s; ~/reset to release"
        elif held:
            status.message = "watchdog hold: no valid /torque_command"
        elif not self._started:
            status.message = "waiting for the first /torque_command"
        else:
            status.message = "running"
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self._pub_diag.publish(array)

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
