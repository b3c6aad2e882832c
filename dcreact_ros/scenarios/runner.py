"""``dcreact run``: the whole node suite, launch-free, for the runs of a scenario.

The runner claims a ROS domain of its own, writes each run's parameter file, and starts the recorder,
the observer, the monitor, the controller and ``lwr_sim`` at once from their installed executables,
with lwr_sim holding at t = 0 (``pause_at_s`` 0) until they all see each other; then it sets lwr_sim's
``pause_at_s`` to the run's duration (the bag misses nothing, and no start-up waits for another),
follows the simulated time (publishing ``/reaction/trigger`` for the paper's manual trigger, in lockstep
with lwr_sim held at the state before the trigger time until the controller has it), and stops
the nodes once lwr_sim has paused at the run's end and every node has sent its last status. The same
processes then serve the study's next run (:class:`_Suite`): each builds that run's node afresh from the
run's own parameter file, with its own bag and logs (``--new-processes``: new processes every run).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml

from dcreact_ros.bag.recover import recover_bag
from dcreact_ros.core.controller import resolve_direction
from dcreact_ros.core.model import DEFAULT_EE_FRAME, ModelError, RobotModel
from dcreact_ros.core.profiles import PROFILES
from dcreact_ros.core.reaction import STRATEGIES, split_task
from dcreact_ros.cpu_latency import NO_LIMIT_US, valid_limit_us
from dcreact_ros.joint_state import header_stamp_ns
from dcreact_ros.resources import config_path, urdf_path
from dcreact_ros.robot_models import DEFAULT_MODEL, MODELS, model_urdf_path
from dcreact_ros.ros.domains import SUITE_CONTROL_VARIABLE, claim_domain
from dcreact_ros.scenarios.catalog import SCENARIOS, RunSpec, Scenario
from sim_bridge.defaults import step_ns

__all__ = [
    "PlannedRun",
    "RunError",
    "RunOptions",
    "execute_run",
    "execute_runs",
    "find_executable",
    "plan_runs",
    "run_urdf",
]

#: Nodes started for every run, in start order (lwr_sim comes last, see the module docstring).
SUITE_NODES = ("bag_recorder", "momentum_observer", "collision_monitor", "reaction_controller")
#: The nodes that load the robot model (``urdf_path``, ``ee_frame``, ``base_frame``).
MODEL_NODES = ("lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller")
#: The node processes of each layout (``RunOptions.layout``), each with the nodes it hosts: every node in a process
#: of its own, or the observer, the monitor and the controller in one (``reaction_stack``, the state and the
#: residual handed over in the process).
LAYOUTS: dict[str, dict[str, tuple[str, ...]]] = {
    "separate": {name: (name,) for name in (*SUITE_NODES, "lwr_sim")},
    "composed": {
        "bag_recorder": ("bag_recorder",),
        "reaction_stack": ("momentum_observer", "collision_monitor", "reaction_controller"),
        "lwr_sim": ("lwr_sim",),
    },
}
#: The nodes that read /joint_states and /observer/external_torque.
STATE_READER_NODES = ("momentum_observer", "reaction_controller", "bag_recorder")
RESIDUAL_READER_NODES = ("collision_monitor", "reaction_controller", "bag_recorder")


def dds_readers(layout: str, writer: str, readers: Sequence[str]) -> int:
    """The DDS readers of ``writer``'s stream in ``layout``: one per process that hosts one of ``readers``, except
    the writer's own process, which hands the stream over inside it (``reaction_stack``).

    Separate processes: 3 of the states (the observer, the controller, the recorder) and 3 of the residuals (the
    monitor, the controller, the recorder); composed: 2 (the stack's one subscription, the recorder) and 1.
    """
    return sum(
        1 for hosted in LAYOUTS[layout].values() if writer not in hosted and any(node in hosted for node in readers)
    )


#: Abort a run when simulated time does not advance for this long [s of wall time].
STALL_TIMEOUT_S = 60.0


class RunError(RuntimeError):
    """A run could not be set up or did not complete; the message says why."""


@dataclass(frozen=True)
class RunOptions:
    """User overrides of a scenario (``dcreact run`` options); ``None`` keeps the scenario's value."""

    strategies: Sequence[str] | None = None
    q0: Sequence[float] | None = None
    direction: Sequence[float] | None = None
    frame: str | None = None
    a_des0: float | None = None
    duration_s: float | None = None
    realtime: bool = False
    realtime_priority: int = 0
    #: lwr_sim's and the controller's ``cpu_latency_us``: the CPU latency limit held while the loop runs [µs];
    #: -1 = leave it.
    cpu_latency_us: int = -1
    #: The controller's ``idle_poll``: a SCHED_IDLE busy process on each CPU while the loop runs (no root needed).
    idle_poll: bool = False
    #: Niceness of the bag recorder's process, every thread of it (0-19); None = :func:`recorder_niceness`'s
    #: default: REALTIME_RECORDER_NICENESS in real time under default scheduling, else 0.
    recorder_niceness: int | None = None
    seed: int | None = None
    #: Simulation (and control) rate [Hz]; None = lwr_sim's default, 1 kHz.
    rate_hz: float | None = None
    #: The reactions' a_des profile (the controller's ``profile``); None = the scenario's (``retreat``).
    profile: str | None = None
    #: The inertia set of the arm, for lwr_sim and every node (:data:`dcreact_ros.robot_models.MODELS`).
    model: str = "gaz"
    #: The URDF of another arm, for lwr_sim and every node (instead of the package's LWR and its inertia
    #: sets: ``model`` must then be the default); None = the package's.
    urdf: str | None = None
    #: The end-effector frame (``ee_frame``) of lwr_sim and every node; None = their default (the LWR's flange).
    ee_frame: str | None = None
    #: In the runs with lwr_sim's joint friction: the controller's ``friction_compensation_scale``
    #: (compensation on); None = off, as the scenario has it.
    friction_compensation: float | None = None
    #: In the runs with lwr_sim's joint friction: lwr_sim's ``friction_error``; None = the scenario's (0).
    friction_error: float | None = None
    #: Put before every run's label (and output folder): set-ups of a sweep side by side.
    label_prefix: str = ""
    #: Where the 1 kHz loop runs: ``none`` (the scheduler decides), ``same-core`` (lwr_sim and the
    #: controller on CPU 0), ``two-cores`` (lwr_sim on CPU 0, the controller on CPU 1), ``controller-own-core``
    #: (the controller alone on CPU 1, every other process on CPU 0).
    placement: str = "none"
    #: One set of node processes for every run of the study (each run's nodes built afresh in them), instead of
    #: new processes for every run (``dcreact run --new-processes``).
    reuse_processes: bool = True
    #: The node processes (:data:`LAYOUTS`): ``separate`` (one per node) or ``composed`` (the observer, the
    #: monitor and the controller in one, ``reaction_stack``).
    layout: str = "separate"


#: CPU numbers by node or by process name.
CpuSets = dict[str, tuple[int, ...]]
#: The observer's ``max_residuals_per_batch`` in real-time runs (lockstep runs publish every residual).
REALTIME_RESIDUALS_PER_BATCH = 1

#: CPUs of the nodes' processes for each ``RunOptions.placement`` (a node not named: wherever the scheduler puts it).
#: ``controller-own-core`` leaves CPU 1 to the controller alone, so that the other processes' work does not evict
#: its caches between two states (BENCHMARKS.md: its CPU per step fell by a third in real time).
PLACEMENTS: dict[str, CpuSets] = {
    "none": {},
    "same-core": {"lwr_sim": (0,), "reaction_controller": (0,)},
    "two-cores": {"lwr_sim": (0,), "reaction_controller": (1,)},
    "controller-own-core": {
        "reaction_controller": (1,),
        **{node: (0,) for node in LAYOUTS["separate"] if node != "reaction_controller"},
    },
}


@dataclass
class PlannedRun:
    """A run with every parameter resolved, ready to execute."""

    scenario: Scenario
    spec: RunSpec
    a_des0: float
    out_dir: Path
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: CPUs each node process is pinned to, by process (none: the scheduler decides).
    cpus: CpuSets = field(default_factory=dict)
    #: Niceness each node process starts with (``nice -n``, so every thread has it), by process (none: 0).
    niceness: dict[str, int] = field(default_factory=dict)
    prefix: str = ""
    #: The node processes (:data:`LAYOUTS`).
    layout: str = "separate"

    @property
    def label(self) -> str:
        """The run's name: the scenario's run label, after the sweep's prefix."""
        return self.prefix + self.spec.label

    @property
    def bag_dir(self) -> Path:
        return self.out_dir / "bag"


def find_executable(name: str) -> Path:
    """An installed executable of the suite: next to this Python, on PATH, or in a colcon ``lib/dcreact_ros``."""
    candidates = [Path(sys.executable).parent / name]
    found = shutil.which(name)
    if found:
        candidates.append(Path(found))
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "lib" / "dcreact_ros" / name)
    for path in candidates:
        if path.is_file() and os.access(path, os.X_OK):
            return path
    raise RunError(f"executable {name!r} not found (install the package: pip install -e . or colcon build)")


def initial_acceleration_gain(
    model: RobotModel, q0: np.ndarray, direction: np.ndarray, basis: np.ndarray, strategy: str
) -> float:
    """Initial acceleration along the direction per unit a_des, at rest at q0 [1].

    ``unprojected`` (eq. 9) and ``projected_exact`` realise a_des exactly at rest; ``projected``
    (eq. 6) realises J_c M⁻¹ N_dyn J_cᵀ Ω_c of it.
    """
    if strategy != "projected":
        return 1.0
    split = split_task(model.compute(q0, np.zeros(model.n)), direction, basis)
    return float(split.JMinv[0] @ split.N_dyn @ split.J_c) * split.Omega_c


def _scenario_with_options(scenario: Scenario, options: RunOptions, model: RobotModel) -> Scenario:
    changes: dict[str, Any] = {}
    if options.q0 is not None:
        q0 = np.asarray(options.q0, dtype=float)
        if q0.shape != (model.n,) or not np.isfinite(q0).all():
            raise RunError(f"--q0 needs {model.n} finite values, got {list(options.q0)}")
        outside = (q0 < model.position_lower) | (q0 > model.position_upper)
        if outside.any():
            raise RunError(
                f"--q0 is outside the joint limits at joints {[int(j) + 1 for j in np.flatnonzero(outside)]}"
            )
        changes["q0"] = tuple(float(v) for v in q0)
    if options.frame is not None or options.direction is not None:
        # A direction given on the command line is every run's: the runs' own readings give way.
        changes["runs"] = tuple(replace(r, direction=None, frame=None) for r in scenario.runs)
    if options.frame is not None:
        if options.frame not in model.frame_names():
            raise RunError(f"--frame {options.frame!r} is not a frame of the URDF")
        changes["frame"] = options.frame
    if options.direction is not None:
        d = np.asarray(options.direction, dtype=float)
        if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) < 1e-9:
            raise RunError(f"--direction needs 3 finite values, not all zero, got {list(options.direction)}")
        changes["direction"] = tuple(float(v) for v in d)
    if options.duration_s is not None:
        if not (math.isfinite(options.duration_s) and options.duration_s > 0):
            raise RunError(f"--duration must be positive, got {options.duration_s}")
        changes["duration_s"] = float(options.duration_s)
    if options.rate_hz is not None and not (math.isfinite(options.rate_hz) and 100.0 <= options.rate_hz <= 10000.0):
        raise RunError(f"the rate must be within 100 to 10000 Hz, got {options.rate_hz}")
    if options.profile is not None and options.profile not in PROFILES:
        raise RunError(f"--profile must be one of {', '.join(PROFILES)}, got {options.profile!r}")
    if options.placement not in PLACEMENTS:
        raise RunError(f"placement must be one of {', '.join(PLACEMENTS)}, got {options.placement!r}")
    needed = max((max(c) for c in PLACEMENTS[options.placement].values()), default=-1) + 1
    if needed > len(os.sched_getaffinity(0)):
        raise RunError(
            f"placement {options.placement} needs {needed} CPUs, this process may use {len(os.sched_getaffinity(0))}"
        )
    if options.friction_compensation is not None and not 0.0 <= options.friction_compensation <= 1.0:
        raise RunError(f"--friction-compensation must be within [0, 1], got {options.friction_compensation}")
    if options.friction_error is not None and not 0.0 <= options.friction_error <= 0.5:
        raise RunError(f"--friction-error must be within [0, 0.5], got {options.friction_error}")
    if options.seed is not None and not 0 <= options.seed < 2**31:
        raise RunError(f"--seed must be in 0..{2**31 - 1}, got {options.seed}")
    if options.strategies:
        bad = [s for s in options.strategies if s not in STRATEGIES]
        if bad:
            raise RunError(f"--strategy {bad}: choose from {', '.join(STRATEGIES)}")
        changes["runs"] = tuple(RunSpec(s, s, options.a_des0) for s in options.strategies)
        changes["reference"] = scenario.reference if scenario.reference in options.strategies else ""
    if options.a_des0 is not None:
        if not (math.isfinite(options.a_des0) and options.a_des0 > 0):
            raise RunError(f"--a-des0 must be positive, got {options.a_des0}")
        runs = changes.get("runs", scenario.runs)
        changes["runs"] = tuple(replace(r, a_des0=options.a_des0) for r in runs)
    return scenario.with_overrides(**changes)


def plan_runs(name: str, out_dir: Path, options: RunOptions | None = None) -> list[PlannedRun]:
    """Resolve a scenario and the user's options into runs; every check happens here, before anything starts.

    Raises
    ------
    RunError
        Unknown scenario, or an invalid option (naming it).
    """
    if name not in SCENARIOS:
        raise RunError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    options = options or RunOptions()
    if options.layout not in LAYOUTS:
        raise RunError(f"--layout must be one of {', '.join(LAYOUTS)}, got {options.layout!r}")
    if options.layout == "composed" and options.realtime_priority:
        # Measured in real time at 1 kHz (BENCHMARKS.md, "Process layouts"): more late steps than separate
        # processes with it, and in one of two 30-s runs lwr_sim stopped stepping for good (cause not found).
        raise RunError(
            "--rt-priority is for separate processes: with --layout composed the observer, the monitor and the "
            "controller would all run at that priority in one thread; measured on a 2-core machine, more steps "
            "were late than with separate processes, and one run's loop stalled (BENCHMARKS.md)"
        )
    if options.model not in MODELS:
        raise RunError(f"--model must be one of {', '.join(MODELS)}, got {options.model!r}")
    if not valid_limit_us(options.cpu_latency_us):
        raise RunError(f"--cpu-latency-us must be in -1..{NO_LIMIT_US}, got {options.cpu_latency_us}")
    if options.urdf is not None and options.model != DEFAULT_MODEL:
        raise RunError(f"--model {options.model} is an inertia set of the package's LWR, not of {options.urdf}")
    if options.recorder_niceness is not None and not 0 <= options.recorder_niceness <= MAX_NICENESS:
        raise RunError(f"--recorder-nice must be in 0..{MAX_NICENESS}, got {options.recorder_niceness}")
    try:
        model = RobotModel.from_urdf(run_urdf(options), ee_frame=options.ee_frame or DEFAULT_EE_FRAME)
    except ModelError as exc:
        raise RunError(f"the run's robot model: {exc}") from exc
    scenario = _scenario_with_options(SCENARIOS[name], options, model)
    q0 = np.array(scenario.q0)
    by_label = {r.label: r for r in scenario.runs}
    planned = []
    for spec in scenario.runs:
        a_des0 = spec.a_des0
        vector, frame = _reading(scenario, spec)
        reference = by_label.get(spec.reference or scenario.reference)
        if a_des0 is None:
            if reference is None or reference.a_des0 is None or vector is None:
                a_des0 = 30.0  # no reference to match (e.g. reflex): a_des0 is unused or the default
            else:
                # Same initial acceleration along the direction as the reference run (paper Sec. IV).
                direction, basis = resolve_direction(model, q0, np.array(vector), frame)
                a_ref = reference.a_des0 * initial_acceleration_gain(model, q0, direction, basis, reference.strategy)
                a_des0 = a_ref / initial_acceleration_gain(model, q0, direction, basis, spec.strategy)
        if options.friction_compensation is not None and _has_friction(scenario, spec):
            spec = replace(spec, label=f"{spec.label}_friction")  # the run's name says it is compensated
        run = PlannedRun(
            scenario,
            spec,
            float(a_des0),
            Path(out_dir) / (options.label_prefix + spec.label),
            prefix=options.label_prefix,
            layout=options.layout,
        )
        run.params = _node_parameters(scenario, spec, run.a_des0, options, run)
        run.cpus = _process_cpus(PLACEMENTS[options.placement], LAYOUTS[options.layout])
        niceness = recorder_niceness(options.realtime, options.realtime_priority, options.recorder_niceness)
        run.niceness = {"bag_recorder": niceness} if niceness else {}
        planned.append(run)
    return planned


def recorder_niceness(realtime: bool, realtime_priority: int, requested: int | None = None) -> int:
    """The bag recorder's niceness: ``requested``, or by default REALTIME_RECORDER_NICENESS in real time under
    default scheduling and 0 otherwise (lockstep waits for no deadline; the priority option pre-empts the recorder
    anyway, and beside it a niced recorder gets too little of what CPU the loop leaves: BENCHMARKS.md)."""
    if requested is not None:
        return requested
    return REALTIME_RECORDER_NICENESS if realtime and not realtime_priority else 0


def nice_command(niceness: int) -> list[str]:
    """The prefix that starts a process at ``niceness``, every thread it will have (none for 0)."""
    return ["nice", "-n", str(niceness)] if niceness else []


def _process_cpus(placement: CpuSets, layout: dict[str, tuple[str, ...]]) -> CpuSets:
    """The CPUs of each process of ``layout`` that ``placement`` pins: those of the controller where the process
    hosts it (composed: ``reaction_stack``, the loop's node), else those of its first node."""
    cpus = {}
    for process, nodes in layout.items():
        node = "reaction_controller" if "reaction_controller" in nodes else nodes[0]
        if node in placement:
            cpus[process] = placement[node]
    return cpus


def run_urdf(options: RunOptions) -> str:
    """The URDF every node of a run loads: the one given, the package's default file, or the inertia set's variant."""
    if options.urdf is not None:
        return str(options.urdf)
    return str(urdf_path() if options.model == DEFAULT_MODEL else model_urdf_path(options.model))


def _has_friction(scenario: Scenario, spec: RunSpec) -> bool:
    """Whether lwr_sim's arm has joint friction in this run (the hardware-like runs)."""
    return float({**scenario.sim, **spec.sim}.get("friction_scale", 0.0)) > 0.0


def _reading(scenario: Scenario, spec: RunSpec) -> tuple[tuple[float, float, float] | None, str]:
    """A run's reaction direction and its frame: its own reading, else the scenario's."""
    if spec.direction is not None:
        return spec.direction, spec.frame or scenario.frame
    return scenario.direction, scenario.frame


def _node_parameters(
    scenario: Scenario, spec: RunSpec, a_des0: float, options: RunOptions, run: PlannedRun
) -> dict[str, dict[str, Any]]:
    """Complete parameter blocks of the run (the shipped defaults, then the scenario, then the run)."""
    with open(config_path()) as handle:
        defaults = yaml.safe_load(handle)
    params = {name: dict(block["ros__parameters"]) for name, block in defaults.items()}
    sim = params["lwr_sim"]
    # The runner follows the simulated time on lwr_sim's status: 10 Hz of it.
    # With a manual trigger the runner reads the states too (its clock), and lwr_sim waits for it as well:
    # a late-matching /clock reader once saw the simulated time only from 0.94 s on, too late to trigger.
    readers = dds_readers(options.layout, "lwr_sim", STATE_READER_NODES) + (1 if scenario.trigger == "topic" else 0)
    sim.update({"q0": list(scenario.q0), "min_subscribers": readers})
    # The simulator stops at the run's end by itself: stopping the nodes afterwards cannot leave late
    # cycles or a watchdog hold in the record.
    sim["pause_at_s"] = float(scenario.duration_s)
    if options.realtime:
        sim["mode"] = "realtime"
        # An observer behind its states publishes the newest residual of each batch: detection a batch late,
        # not a queue's depth (measured: up to 1 s late with the priority option; BENCHMARKS.md).
        params["momentum_observer"]["max_residuals_per_batch"] = REALTIME_RESIDUALS_PER_BATCH
    if options.rate_hz is not None:
        sim["rate_hz"] = float(options.rate_hz)
        params["momentum_observer"]["nominal_dt_s"] = 1.0 / float(options.rate_hz)
    if options.realtime_priority:
        # The 1 kHz loop itself: the simulator and the controller pre-empt the observer, monitor, recorder.
        sim["realtime_priority"] = options.realtime_priority
        params["reaction_controller"]["realtime_priority"] = options.realtime_priority
    if options.cpu_latency_us >= 0:
        # Held by the loop's processes (machine-wide: any one would do; the lowest asked for holds).
        sim["cpu_latency_us"] = options.cpu_latency_us
        params["reaction_controller"]["cpu_latency_us"] = options.cpu_latency_us
    if options.idle_poll:
        # One holder polls every CPU of the machine; the controller is the process a real robot has too.
        params["reaction_controller"]["idle_poll"] = True
    for key, value in {**scenario.sim, **spec.sim}.items():
        sim[key] = yaml.safe_dump(value, default_flow_style=True).strip() if key == "obstacles" else value
    if options.seed is not None and "seed" in {**scenario.sim, **spec.sim}:
        sim["seed"] = int(options.seed)
    # Friction is compensated only where lwr_sim has some: on a frictionless arm the compensation would be
    # all over-estimate, a push along every motion.
    has_friction = _has_friction(scenario, spec)
    if has_friction and options.friction_error is not None:
        sim["friction_error"] = float(options.friction_error)
    if has_friction and options.friction_compensation is not None:
        # The controller only: lwr_sim's torque sensors, like the LWR's, measure the link-side torque after the
        # friction, so the observer never sees it (telling it to expect friction would add a false residual).
        controller = params["reaction_controller"]
        controller["friction_compensation"] = True
        controller["friction_compensation_scale"] = float(options.friction_compensation)
    controller = params["reaction_controller"]
    if not options.realtime:
        # Lockstep waits for every command, so a wall-clock timeout can only tell a dead input from a slow one.
        # On a loaded machine DDS may hold a stream back for up to its heartbeat period (3 s) to repair a
        # sample it had to drop, and lockstep waits with it; 5 s still ends a run whose observer or simulator
        # is gone (the scenario or the run may set their own).
        controller.update({"state_timeout_s": LOCKSTEP_INPUT_TIMEOUT_S, "observer_timeout_s": LOCKSTEP_INPUT_TIMEOUT_S})
    controller.update(scenario.controller)
    vector, frame = _reading(scenario, spec)
    controller.update({"strategy": spec.strategy, "a_des0": a_des0, "direction_frame": frame})
    controller["direction"] = list(vector) if vector is not None else [0.0, 0.0, 0.0]
    if scenario.trigger == "scheduled":
        controller["trigger_at_s"] = scenario.trigger_time_s
    if scenario.trigger == "none":
        controller["trigger_on_collision"] = False  # a detection is only counted (a false positive)
    controller.update(spec.controller)
    if options.profile is not None:
        controller["profile"] = options.profile
    for node in MODEL_NODES:
        if options.model != DEFAULT_MODEL or options.urdf is not None:
            params[node]["urdf_path"] = run_urdf(options)
        if options.ee_frame is not None:
            params[node]["ee_frame"] = options.ee_frame
    params["bag_recorder"]["output"] = str(run.bag_dir.resolve())
    # The recorder's matches gate the start (Follower.recorder_matched), and every node's last two statuses
    # its end (Follower.statuses_settled).
    for node in ("bag_recorder", *STATUS_NODES):
        params[node]["diagnostics_rate_hz"] = REALTIME_RUN_STATUS_RATE_HZ if options.realtime else RUN_STATUS_RATE_HZ
    return params


class _QuotedDumper(yaml.SafeDumper):
    """Quotes every string: rcl's YAML parser reads an unquoted ``nan`` or ``1e3`` as a number."""


_QuotedDumper.add_representer(str, lambda dumper, value: dumper.represent_scalar("tag:yaml.org,2002:str", value, "'"))


def params_yaml(params: dict[str, dict[str, Any]]) -> str:
    """A ROS 2 parameter file (``node: {ros__parameters: ...}``) for the given blocks."""
    return yaml.dump(
        {name: {"ros__parameters": block} for name, block in params.items()}, Dumper=_QuotedDumper, sort_keys=False
    )


# ---------------------------------------------------------------------------------------------- execution
class _Process:
    """One node's process, under the runner's control: it builds a new node for a run on request (see _Suite), and
    it ends when its control pipe (stdin) closes, so that none outlives a runner that was killed."""

    def __init__(
        self, name: str, args: Sequence[str], log_path: Path, cpus: Sequence[int] = (), niceness: int = 0
    ) -> None:
        self.name = name
        self.log_path = log_path
        self._log: IO[str] = open(self.log_path, "w")  # noqa: SIM115 - closed in stop()
        cmd = [str(find_executable(name)), *args]
        if cpus:
            # Pinned from its start (taskset execs it), so that every thread it starts, DDS's too, inherits the
            # CPU set (a preexec_fn is unsafe in this process, which runs DDS threads).
            cmd = ["taskset", "-c", ",".join(str(c) for c in cpus), *cmd]
        cmd = [*nice_command(niceness), *cmd]  # from its start too, for the same reason
        read_fd, write_fd = os.pipe()
        env = {**os.environ, SUITE_CONTROL_VARIABLE: str(write_fd)}
        self._replies: IO[bytes] = os.fdopen(read_fd, "rb", buffering=0)
        try:
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=self._log,
                stderr=subprocess.STDOUT,
                env=env,
                pass_fds=(write_fd,),
            )
        finally:
            os.close(write_fd)
        self._interrupted = False
        self._pending = b""

    def alive(self) -> bool:
        return self.proc.poll() is None

    def send(self, command: dict[str, Any]) -> None:
        """A command to the process (answered by :meth:`reply`)."""
        assert self.proc.stdin is not None
        self.proc.stdin.write((json.dumps(command) + "\n").encode())
        self.proc.stdin.flush()

    def reply(self, timeout_s: float) -> dict[str, Any]:
        """The answer to the last command; RunError if none comes within ``timeout_s`` or the process died."""
        end = time.monotonic() + timeout_s
        while b"\n" not in self._pending:
            left = end - time.monotonic()
            if left <= 0 or not self.alive():
                raise RunError(f"{self.name} did not answer the runner within {timeout_s:g} s:\n{self.tail()}")
            ready, _, _ = select.select([self._replies], [], [], min(left, 0.1))
            if ready:
                chunk = self._replies.read(4096)
                if not chunk:
                    raise RunError(f"{self.name} closed its answers to the runner:\n{self.tail()}")
                self._pending += chunk
        line, _, self._pending = self._pending.partition(b"\n")
        return json.loads(line)

    def interrupt(self) -> None:
        """Ask the process to stop (SIGINT, once: a second one interrupts its clean stop)."""
        if self.alive() and not self._interrupted:
            self._interrupted = True
            self.proc.send_signal(signal.SIGINT)

    def stop(self, timeout_s: float = 20.0) -> int:
        """Stop it (SIGINT, then SIGKILL after ``timeout_s``); its exit code."""
        if self.alive():
            self.interrupt()
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._log.close()
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self._replies.close()
        return int(self.proc.returncode)

    def tail(self, lines: int = 15) -> str:
        if not self._log.closed:
            self._log.flush()
        if not self.log_path.is_file():
            return f"(no log at {self.log_path} yet)"
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])


def _node_args(name: str, params_file: Path) -> list[str]:
    # lwr_sim holds at t = 0 (pause_at_s = 0) until every node is up (see execute_runs).
    extra = ["-p", "pause_at_s:=0.0"] if name == "lwr_sim" else []
    return ["--ros-args", "--params-file", str(params_file), *extra]


#: Longest wait for a reused process to close and destroy its node (well under 0.1 s) [s].
SUITE_COMMAND_TIMEOUT_S = 20.0
#: Longest wait for a reused process to build the next run's node (about 0.1 s; a loaded machine is slower) [s].
SUITE_START_TIMEOUT_S = 20.0


def _start_process(name: str, run: PlannedRun, params_file: Path, log_dir: Path) -> _Process:
    """The process of ``name`` for ``run``: its CPUs and niceness from the plan, its log in ``log_dir``."""
    return _Process(
        name, _node_args(name, params_file), log_dir / f"{name}.log", run.cpus.get(name, ()), run.niceness.get(name, 0)
    )


class _Suite:
    """The node processes of one or more runs.

    Started for a run (every node at once, as ``dcreact run`` always has). The same processes can then serve the
    study's next runs (``execute_runs`` decides which may share them): at a run's end each closes and destroys
    its node (the stop it would do at SIGINT: the recorder closes the bag), and for the next run builds a new
    one from that run's parameter file, logging into that run's folder. A node built so is made by the same
    constructor as at start-up, so the runs stay as separate as with new processes, without the imports and
    the DDS discovery.
    """

    def __init__(self, run: PlannedRun, params_file: Path, log_dir: Path) -> None:
        #: The runner's node on the study's domain, one participant for every run (see _Follower.forget).
        self.follower: _Follower | None = None
        #: Nodes whose process did not answer (see end_run): replaced by new ones at the next start.
        self._hung: set[str] = set()
        #: Whether end_run stopped the run's nodes (and begin_run has not built new ones).
        self._nodes_stopped = False
        self.processes: dict[str, _Process] = {}
        try:
            for name in LAYOUTS[run.layout]:
                self.processes[name] = _start_process(name, run, params_file, log_dir)
        except BaseException:
            self.close()
            raise

    def end_run(self, codes: dict[str, int]) -> None:
        """Stop the run's nodes, keeping the processes (each answers once its node is closed and destroyed).

        A process that does not answer within ``SUITE_COMMAND_TIMEOUT_S`` is given up on (code 1): the next run
        starts a new one in its place.
        """
        for group in STOP_GROUPS:
            names = [name for name in group if name in self.processes]
            for name in names:
                self.processes[name].send({"op": "stop"})
            for name in names:
                try:
                    codes[name] = 0 if self.processes[name].reply(SUITE_COMMAND_TIMEOUT_S).get("ok") else 1
                except RunError:
                    if not self.processes[name].alive():
                        raise
                    codes[name] = 1
                    self._hung.add(name)
        self._nodes_stopped = True

    def begin_run(self, run: PlannedRun, params_file: Path, log_dir: Path, progress: Callable[[str], None]) -> None:
        """Build the next run's nodes: in the running processes, and in new ones for those :meth:`end_run` gave up
        on; likewise a process that does not build its node within ``SUITE_START_TIMEOUT_S`` is replaced."""
        self._nodes_stopped = False
        names = [name for name in self.processes if name not in self._hung]
        for name in names:
            process = self.processes[name]
            process.log_path = log_dir / f"{name}.log"
            process.send({"op": "start", "args": _node_args(name, params_file), "log": str(process.log_path)})
        for name in names:
            try:
                answer = self.processes[name].reply(SUITE_START_TIMEOUT_S)
            except RunError:
                if not self.processes[name].alive():
                    raise
                self._hung.add(name)
                continue
            if not answer.get("ok"):
                raise RunError(f"{name} could not start the run's node: {answer.get('error')}")
        for name in sorted(self._hung):
            progress(f"  {run.label}: {name}'s process did not answer the runner; a new process replaces it")
            self.processes[name].proc.kill()
            self.processes[name].stop()
            self.processes[name] = _start_process(name, run, params_file, log_dir)
        self._hung.clear()

    def close(self) -> dict[str, int]:
        """Stop every process (SIGINT), then the follower; the processes' exit codes.

        After :meth:`end_run` the nodes are stopped already (in ``STOP_GROUPS`` order) and the processes end all at
        once; otherwise (a run that failed) they stop group by group, their nodes with them.
        """
        codes: dict[str, int] = {}
        try:
            for names in (tuple(self.processes),) if self._nodes_stopped else STOP_GROUPS:
                _stop_together(self.processes, names, codes)
        finally:
            if self.follower is not None:
                self.follower.close()
                self.follower = None
        return codes


#: The order in which a run's processes stop, by name (a layout has some of them, :data:`LAYOUTS`): the loop first
#: (its last messages still reach the recorder), the recorder last.
STOP_GROUPS = (
    ("reaction_controller", "reaction_stack", "lwr_sim"),
    ("momentum_observer", "collision_monitor", "bag_recorder"),
)


def _process_options(run: PlannedRun) -> dict[str, Any]:
    """What must be equal for a run to reuse a process: its scheduling (set before rclpy.init, for the process's
    life) and, so that nothing machine-wide changes under a study's reused processes, its CPU latency limit and its
    idle polling."""
    return {
        name: (block.get("realtime_priority", 0), block.get("cpu_latency_us", -1), block.get("idle_poll", False))
        for name, block in run.params.items()
    }


def _shareable(run: PlannedRun, following: PlannedRun) -> bool:
    """Whether ``following`` can run in ``run``'s processes: the CPUs, the niceness and the scheduling are set per
    process, and the follower follows the clock for a manual trigger only."""
    return (
        following.layout == run.layout
        and following.cpus == run.cpus
        and following.niceness == run.niceness
        and _process_options(following) == _process_options(run)
        and (following.scenario.trigger == "topic") == (run.scenario.trigger == "topic")
    )


class _Follower:
    """An rclpy node on the run's domain: follows the simulated time, /controller/state and /diagnostics.

    The time comes from the stamps of /joint_states when ``follow_clock`` (the manual trigger must be sent at a precise
    time), else from lwr_sim's status on /diagnostics: one stream less for the 1 kHz loop to serve.
    """

    def __init__(self, domain: int, follow_clock: bool) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Empty, String

        from dcreact_ros.ros.io import CONTROL_QOS, LATCHED_LOG_QOS, with_message_info

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node("dcreact_run", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sim_time = -1.0
        #: The bag the run's recorder must report (its status's ``output``) before the run starts.
        self.bag_output = ""
        self.states: list[str] = []
        self._empty = Empty
        if follow_clock:
            # The stamps of /joint_states (raw CDR: sec at bytes 4-8, nanosec at 8-12), a stream lwr_sim
            # does not start before all its readers, this one included, are matched.
            self.node.create_subscription(
                JointState, "/joint_states", with_message_info(self._on_state_bytes), CONTROL_QOS, raw=True
            )
        self._follow_clock = follow_clock
        self.node.create_subscription(
            String, "/controller/state", lambda m: self.states.append(m.data), LATCHED_LOG_QOS
        )
        # A reaction's latched record: there even for a reader that matched the controller after the switch
        # (which gets the newest state alone), unlike REACTION in ``states``.
        self.reactions = 0
        self.node.create_subscription(String, "/reaction/active", self._on_reaction, LATCHED_LOG_QOS)
        self.trigger_pub = self.node.create_publisher(Empty, "/reaction/trigger", CONTROL_QOS)
        self.diagnostics: dict[str, dict[str, str]] = {}
        #: System time of the last :meth:`forget` [ns]: a status stamped before it is an earlier run's.
        self.forgot_ns = 0
        #: Wall time at which each node's status last arrived, and every status with its arrival.
        self.status_wall: dict[str, float] = {}
        self.status_history: dict[str, list[tuple[float, dict[str, str]]]] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, CONTROL_QOS)
        # lwr_sim's, made now so that it matches the service while the nodes start.
        self._parameter_clients: dict[str, Any] = {}
        self._parameter_client("lwr_sim")

    def _on_reaction(self, msg: Any) -> None:
        self.reactions += 1

    def _on_state_bytes(self, data: bytes, info: dict[str, Any]) -> None:
        if info.get("source_timestamp", self.forgot_ns) < self.forgot_ns:
            # Published by the last run's lwr_sim (system clock), late through DDS: its simulated time is not
            # this run's, and would send the manual trigger too early. (No info: the EventsExecutor's.)
            return
        stamp_ns = header_stamp_ns(data)
        if stamp_ns is not None:
            self.sim_time = max(self.sim_time, stamp_ns * 1e-9)

    def _on_diagnostics(self, msg: Any) -> None:
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self.forgot_ns - STAMP_CLOCK_WINDOW_NS < stamp_ns < self.forgot_ns:
            # Sent by a node of the last run before it was destroyed, late through DDS. (The window keeps a
            # node on simulated time, which stamps near 0, from being taken for one.)
            return
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.diagnostics[status.name] = values
            self.status_wall[status.name] = time.monotonic()
            self.status_history.setdefault(status.name, []).append((time.monotonic(), values))
            if status.name == "lwr_sim" and not self._follow_clock and values.get("started") == "true":
                self.sim_time = max(self.sim_time, float(values.get("sim_time_s", "-1")))

    def spin(self, seconds: float) -> None:
        """Take what comes for ``seconds``."""
        self.spin_until(lambda: False, seconds, slice_s=0.05)

    def spin_until(self, ready: Callable[[], bool], seconds: float, slice_s: float = 0.005) -> bool:
        """Spin until ``ready()`` (asked after every callback, and every ``slice_s``) or ``seconds`` pass; whether it
        is. The waits at a run's edges end when their condition does, not at the next slice of a fixed spin."""
        end = time.monotonic() + seconds
        while not ready():
            left = end - time.monotonic()
            if left <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(slice_s, left))
        return True

    def graph_ready(self, layout: str = "separate") -> bool:
        """Whether every node's endpoints of the run are on the graph, for the run's process ``layout``."""
        n = self.node
        return (
            n.count_subscribers("/joint_states") >= dds_readers(layout, "lwr_sim", STATE_READER_NODES)
            and n.count_publishers("/torque_command") >= 1
            and n.count_publishers("/observer/external_torque") >= 1
            and n.count_publishers("/collision/detected") >= 1
            and n.count_subscribers("/torque_command") >= 2  # lwr_sim and the recorder
            and n.count_subscribers("/sim/external_torque") >= 1  # the recorder (lwr_sim publishes it only then)
            and n.count_subscribers("/collision/event") >= 1  # the recorder
            and n.count_subscribers("/reaction/trigger") >= 2  # the controller and the recorder
            and n.count_publishers("/joint_states") >= 1
            and n.count_subscribers("/observer/external_torque")
            >= dds_readers(layout, "momentum_observer", RESIDUAL_READER_NODES)
            and self.recorder_matched()
        )

    def recorded_up_to(self, last_state_ns: int, slack_ns: int) -> bool:
        """Whether the bag holds the state stamped ``last_state_ns`` and its command, by the recorder's status.

        Both streams: each is delivered on its own, and a reliable stream waiting for the repair of one lost
        sample holds back every later one (a loaded run's bag once lacked its last 15 states, while every
        command had arrived). ``last_state_ns`` comes from a status's decimal seconds, ``slack_ns`` less than
        a period. A controller in FAULT commands nothing more, so then only the state must be there: lwr_sim
        goes on publishing, and a bag without the states up to the FAULT is as incomplete as any other.
        """
        status = self.diagnostics.get("bag_recorder", {})
        keys = [f"newest_{stream}_stamp_ns" for stream in self.bag_end_streams()]
        return all(int(status.get(key, "-1") or -1) >= last_state_ns - slack_ns for key in keys)

    def bag_end_streams(self) -> tuple[str, ...]:
        """The streams whose last message the bag must hold at a run's end: the state, and its command unless the
        controller is in FAULT (see :meth:`recorded_up_to`)."""
        faulted = bool(self.states) and self.states[-1] == "FAULT"
        return ("state",) if faulted else ("state", "command")

    def statuses_seen(self) -> bool:
        """Whether a status of every node has arrived: the follower's reader matched each node's writer.

        The graph lists a writer as soon as its process announces it; the match of two endpoints can come
        seconds later, after the repair of a lost discovery sample. A run that started before it ended once
        with none of three nodes' statuses.
        """
        return all(name in self.diagnostics for name in STATUS_NODES)

    def recorder_matched(self) -> bool:
        """Whether the recorder's readers of the run's essential topics have matched a publisher (its status).

        The graph above comes from each process's announcements, which can run seconds ahead of DDS's own
        matching of two endpoints; a latched value (the reaction's record) published before the recorder's
        reader matched its writer would reach it only at the match, after the run had it stopped.
        """
        status = self.diagnostics.get("bag_recorder")
        if status is None or "unmatched_topics" not in status or status.get("output") != self.bag_output:
            return False  # (a recorder's status of another run, e.g. late from a reused suite's last one)
        unmatched = set(filter(None, status["unmatched_topics"].split(",")))
        return not unmatched & RECORDER_MATCHES

    def trigger(self) -> None:
        self.trigger_pub.publish(self._empty())

    def statuses_settled(self, since: float) -> bool:
        """Whether every node has sent two statuses since ``since`` [wall time] with the same counters: it has
        taken everything queued for it (a node the machine's load held back may still be catching up)."""
        for name in STATUS_NODES:
            after = [values for t, values in self.status_history.get(name, []) if t > since]
            if len(after) < 2 or _counters(after[-1]) != _counters(after[-2]):
                return False
        return True

    def _parameter_client(self, node: str) -> Any:
        from rcl_interfaces.srv import SetParameters

        if node not in self._parameter_clients:
            self._parameter_clients[node] = self.node.create_client(SetParameters, f"/{node}/set_parameters")
        return self._parameter_clients[node]

    def set_parameter(self, node: str, name: str, value: Any, timeout_s: float = 30.0) -> None:
        """A SetParameters call to ``/node``; raises RunError when it is not answered or refused."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self._parameter_client(node)
        end = time.monotonic() + timeout_s
        while not client.service_is_ready():
            if time.monotonic() > end:
                raise RunError(f"/{node}/set_parameters not available after {timeout_s:g} s")
            self.spin_until(client.service_is_ready, 0.02)
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > end:
                raise RunError(f"/{node}/set_parameters did not answer within {timeout_s:g} s")
            self.spin_until(future.done, 0.02)
        result = future.result().results[0]
        if not result.successful:
            raise RunError(f"{node} refused {name} = {value!r}: {result.reason}")

    def sim_paused(self) -> bool:
        values = self.diagnostics.get("lwr_sim", {})
        return values.get("started") == "true" and values.get("paused") == "true"

    def held_at_start(self) -> bool:
        """lwr_sim holds at t = 0: a run's start, never the end of an earlier run of a reused suite."""
        return self.sim_paused() and float(self.diagnostics["lwr_sim"].get("sim_time_s") or "nan") == 0.0

    def forget(self) -> None:
        """Empty it for the next run of a reused suite, once the last run's nodes are destroyed (none of their
        writers is left to send anything): what was still on its way is taken first, then dropped."""
        self.spin(FORGET_DRAIN_S)
        self.forgot_ns = time.time_ns()
        self.sim_time = -1.0
        self.states = []
        self.reactions = 0
        self.diagnostics = {}
        self.status_wall = {}
        self.status_history = {}

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def rss_mb(pid: int) -> float | None:
    """Resident set size of a process [MB] (from /proc), or None if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def cpu_seconds(pid: int) -> float | None:
    """CPU time a process has used so far, user and system, all its threads [s] (from /proc); None if it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def thread_niceness(pid: int) -> list[int]:
    """The niceness values of a process's threads, sorted and each once; [] if it is gone."""
    values = set()
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return []
    for tid in tasks:
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            values.add(os.getpriority(os.PRIO_PROCESS, int(tid)))  # Linux: a thread id gives that thread's
    return sorted(values)


def _cpu_of(processes: dict[str, _Process]) -> dict[str, float | None]:
    return {name: cpu_seconds(process.proc.pid) for name, process in processes.items()}


def execute_run(run: PlannedRun, progress: Callable[[str], None] = print, rss_period_s: float = 0.0) -> dict[str, Any]:
    """Run one planned run to its end, in processes of its own; returns facts about it (see :func:`execute_runs`)."""
    return execute_runs([run], progress, rss_period_s)[0]


def execute_runs(
    runs: Sequence[PlannedRun],
    progress: Callable[[str], None] = print,
    rss_period_s: float = 0.0,
    reuse: bool = True,
) -> list[dict[str, Any]]:
    """Run planned runs one after the other; returns facts about each.

    With ``reuse`` (and more than one run), one set of node processes serves every run that can share them
    (:class:`_Suite`): each run still gets nodes built afresh from its own parameter file, its own bag, logs
    and ROS graph, and the same results as in processes of its own; without the start-up of five Python
    processes and their discovery, which took more wall time than a Sec. IV run itself.

    Keys of each: ``exit_codes``, ``wall_time_s`` (all of it), ``phases_s`` (``startup``, ``running``,
    ``closing``), ``rtf`` (simulated seconds per wall second while running), ``domain_id``, ``reused``
    (whether the run's nodes were built in the processes of an earlier run), ``controller_states``,
    ``diagnostics`` (the last /diagnostics status of every node, key/values), ``controller_fault_s``
    (about the simulated time at which a controller FAULT ended the run early, from lwr_sim's status,
    else None; ``report_runs`` dates it from the bag), and with ``rss_period_s`` > 0 ``rss_mb``: per node
    a list of (wall seconds since the simulator started, resident memory [MB]) samples.

    Raises
    ------
    RunError
        If a node dies, the graph does not come up, or simulated time stops advancing.
    """
    for run in runs:
        if run.bag_dir.exists() and any(run.bag_dir.iterdir()):
            raise RunError(f"{run.bag_dir} already holds a bag; choose another --out or remove it")
    reuse = reuse and len(runs) > 1
    facts: list[dict[str, Any]] = []
    with claim_domain() as domain:
        suite: _Suite | None = None
        try:
            for k, run in enumerate(runs):
                log_dir = run.out_dir / "logs"
                log_dir.mkdir(parents=True, exist_ok=True)
                params_file = run.out_dir / "params.yaml"
                params_file.write_text(params_yaml(run.params))
                last = k == len(runs) - 1 or not (reuse and _shareable(run, runs[k + 1]))
                progress(f"[{k + 1}/{len(runs)}] running {run.label} ...")
                facts.append(_execute(run, domain, suite, params_file, log_dir, last, progress, rss_period_s))
                suite = facts[-1].pop("_suite")
                progress(f"[{k + 1}/{len(runs)}] {run.label} done in {facts[-1]['wall_time_s']:.1f} s")
        finally:
            if suite is not None:
                suite.close()
    return facts


def _execute(
    run: PlannedRun,
    domain: int,
    suite: _Suite | None,
    params_file: Path,
    log_dir: Path,
    last: bool,
    progress: Callable[[str], None],
    rss_period_s: float,
) -> dict[str, Any]:
    """One run, in ``suite``'s processes (a new suite if None); ends it, and closes the suite if ``last``."""
    scenario = run.scenario
    duration = scenario.duration_s
    options_realtime = run.params["lwr_sim"].get("mode") == "realtime"
    reused = suite is not None
    codes: dict[str, int] = {}
    failed = True
    started = time.monotonic()
    follower: _Follower | None = None
    last_state_s = settled = None
    try:
        if suite is None:
            # Every node at once; lwr_sim holds at t = 0 (pause_at_s = 0) until every node is up and the run's
            # duration is set: the bag misses nothing, and no start-up waits for another. The follower is made
            # while the processes import.
            suite = _Suite(run, params_file, log_dir)
            follower = suite.follower = _Follower(domain, follow_clock=scenario.trigger == "topic")
        else:
            # The suite's follower, emptied at the last run's end, after that run's nodes were destroyed.
            follower = suite.follower
            assert follower is not None
            suite.begin_run(run, params_file, log_dir, progress)
        processes = suite.processes
        follower.bag_output = str(run.bag_dir.resolve())
        _wait(
            follower,
            processes,
            lambda: follower.graph_ready(run.layout) and follower.held_at_start() and follower.statuses_seen(),
            60.0,
            "the nodes to discover each other, a status of each, and lwr_sim to hold at t = 0",
        )
        # The nodes' own discovery of each other, beyond the follower's view (in reused processes the participants
        # know each other already: only the new endpoints match).
        follower.spin(REUSED_SETTLE_S if reused else START_SETTLE_S)
        # Applied when the call returns, and lwr_sim steps on at once (its stall is caught below). In lockstep a
        # manual trigger holds it at the state before the trigger time first (_HeldTrigger).
        end_pause_s = float(run.params["lwr_sim"]["pause_at_s"])
        pause_s = trigger_pause_s(run)
        held = None if pause_s is None else _HeldTrigger(pause_s, end_pause_s)
        follower.set_parameter("lwr_sim", "pause_at_s", end_pause_s if held is None else held.pause_s)
        triggers_sent, last_trigger = 0, -math.inf
        cpu_since = _cpu_of(processes)
        last_report = last_progress = running_since = last_rss = time.monotonic()
        last_time = first_time = follower.sim_time
        rss: dict[str, list[tuple[float, float]]] = {name: [] for name in processes}
        fault_at_s = None
        while follower.sim_time < duration:
            follower.spin(0.05)
            _check_alive(processes)
            now = time.monotonic()
            if "FAULT" in follower.states:
                # Nothing the controller does after a FAULT is part of the study (and in lockstep the
                # simulator would wait for commands that never come).
                fault_at_s = follower.sim_time
                progress(f"  {run.label}: the controller went to FAULT at about t = {fault_at_s:.3f} s; run ended")
                break
            losses = follower.diagnostics.get("lwr_sim", {}).get("commander_losses", "0")
            if not options_realtime and losses not in ("", "0"):
                # Lockstep waited command_timeout_s (2 s) for a command without a FAULT: the run is no
                # longer a reproduction of the study.
                raise RunError(
                    f"lwr_sim got no command for {run.params['lwr_sim'].get('command_timeout_s', 2.0)} s of wall "
                    f"time at t = {follower.sim_time:.3f} s and lost its commander: the run is not a "
                    "reproduction\n" + _tails(processes)
                )
            if rss_period_s > 0 and now - last_rss >= rss_period_s:
                last_rss = now
                for name, process in processes.items():
                    value = rss_mb(process.proc.pid)
                    if value is not None:
                        rss[name].append((now - running_since, value))
            if held is not None:
                warning = held.poll(follower, now)
                if warning:
                    progress(f"  {run.label}: {warning}")
            elif (
                scenario.trigger == "topic"
                and follower.sim_time >= scenario.trigger_time_s
                and not follower.reactions
                and now - last_trigger >= TRIGGER_RETRY_S
            ):
                # Real time (or no state to hold at): as an operator would, pressing the button again: on a loaded
                # machine a first sample can miss a reader still matching the publisher, repaired seconds later.
                follower.trigger()
                last_trigger = now
                triggers_sent += 1
            if follower.sim_time > last_time:
                last_time, last_progress = follower.sim_time, now
            elif now - last_progress > STALL_TIMEOUT_S:
                raise RunError(f"simulated time stuck at {follower.sim_time:.3f} s\n" + _tails(processes))
            if now - last_report > 2.0:
                last_report = now
                rate = follower.sim_time / max(now - started, 1e-9)
                progress(f"  {run.label}: t = {follower.sim_time:.2f} / {duration:.2f} s ({rate:.2f}× real time)")
        running_until = time.monotonic()
        cpu_until = _cpu_of(processes)
        niceness = {name: thread_niceness(process.proc.pid) for name, process in processes.items()}
        cpu_s = {
            name: until - cpu_since[name]
            for name, until in cpu_until.items()
            if until is not None and cpu_since.get(name) is not None
        }
        rtf = (follower.sim_time - first_time) / max(running_until - running_since, 1e-9)
        # The last statuses: every node has taken all that was queued for it (they publish at 2 to 10 Hz).
        settled = _wait(
            follower,
            processes,
            lambda: follower.statuses_settled(running_until),
            STATUS_WAIT_S,
            "the last status of every node",
            fail=False,
        )
        diagnostics = {name: dict(values) for name, values in follower.diagnostics.items() if name in STATUS_NODES}
        if not settled:
            progress(f"  WARNING: {run.label}: not every node sent its last status within {STATUS_WAIT_S:g} s")
        # The last state and its command must be in the bag before the nodes stop: DDS can hold a stream back
        # for a while (repairing a dropped sample), and a writer that exits takes the rest with it (a quiet
        # run's bag once lacked its last 50 commands). See bag_end_required for when that is an error.
        # (The newest simulated time seen, the pause's: a status snapshot can be older.)
        last_state_s = follower.sim_time
        last_state_ns = round(last_state_s * 1e9)
        slack_ns = round(min(500_000.0, 0.5e9 / float(run.params["lwr_sim"]["rate_hz"])))
        _wait(
            follower,
            processes,
            lambda: follower.recorded_up_to(last_state_ns, slack_ns),
            RECORDER_DRAIN_S,
            f"the recorder to receive the last {' and '.join(follower.bag_end_streams())} "
            f"(t = {last_state_ns * 1e-9:.3f} s); the bag would miss the run's end",
            fail=bag_end_required(run.params["lwr_sim"]),
        )
        # lwr_sim's own figure (its steps against its wall clock, stopped at the pause) is exact; the
        # follower's view of the simulated time can lag or jump when a status sample is late.
        sim_rtf = float(diagnostics.get("lwr_sim", {}).get("realtime_factor", "0") or 0)
        if sim_rtf > 0:
            rtf = sim_rtf
        failed = False
    finally:
        # lwr_sim has paused (the run's end) and every node has sent its last status since. The loop stops
        # first (its last messages, answers to the paused state, still reach the recorder), then the rest.
        # A run that failed takes its processes with it: none is left for the next run.
        # The states of the run, taken before its nodes stop: what a stopping controller says (INACTIVE) reaches
        # the follower or not, depending on when the stop comes.
        controller_states = list(follower.states) if follower is not None else []
        try:
            if suite is not None and not failed:
                # The last run too: its nodes stop in order, after which the processes can all end at once.
                try:
                    suite.end_run(codes)
                except (RunError, OSError):
                    if not last:
                        raise
                    # The run's record is complete: a process that died on its way out shows in its exit code.
        finally:
            if suite is not None and (last or failed):
                codes.update(suite.close())
                suite = None
            elif follower is not None:
                follower.forget()
    wall = time.monotonic() - started
    for name, code in sorted(codes.items()):
        if code != 0 and name != "bag_recorder":
            # After the run's results (a teardown that hung ends with 1, see run_node; killed: negative).
            progress(f"  WARNING: {name} exited with {code} (see {log_dir / (name + '.log')})")
    recovered_bag = False
    if codes.get("bag_recorder", 0) != 0:
        # A recorder that died on its way out leaves every chunk but the open one: recover them, say so.
        progress(
            f"  WARNING: bag_recorder exited with {codes['bag_recorder']} (see {log_dir / 'bag_recorder.log'}); "
            "recovering the bag"
        )
        try:
            report = recover_bag(run.bag_dir)
        except Exception as exc:  # any failure to read the bag back ends the run with the reason
            raise RunError(
                f"bag_recorder exited with {codes['bag_recorder']} and {run.bag_dir} is unrecoverable: {exc}"
            ) from exc
        progress(f"  recovered {report.message_count} messages from {run.bag_dir}")
        recovered_bag = True
    facts: dict[str, Any] = {
        # Wall time of the run's phases: start-up (processes, discovery, until lwr_sim runs), the simulation,
        # and closing (the last statuses, stopping every process, the bag's end).
        "phases_s": {
            "startup": running_since - started,
            "running": running_until - running_since,
            "closing": wall - (running_until - started),
        },
        "recovered_bag": recovered_bag,
        "triggers_sent": triggers_sent + (0 if held is None else held.sent),
        "exit_codes": codes,
        "wall_time_s": wall,
        "rtf": rtf,
        "domain_id": domain,
        "reused": reused,
        "controller_states": controller_states,
        "controller_fault_s": fault_at_s,
        "diagnostics": diagnostics,
        # Whether every node's last status came in time (else ``diagnostics`` may hold older counters), and the
        # newest state the runner saw [s of simulated time].
        "statuses_settled": settled,
        "last_state_s": last_state_s,
        # CPU time of each node's process while the run ran (user and system, every thread) [s].
        "cpu_s": cpu_s,
        # The niceness of each node process's threads at the run's end, each value once.
        "niceness": niceness,
    }
    if rss_period_s > 0:
        facts["rss_mb"] = rss
    facts["_suite"] = suite
    return facts


def trigger_pause_s(run: PlannedRun) -> float | None:
    """Where lwr_sim holds a lockstep run for its manual trigger: the last state before the trigger time [s].

    None in real time (the trigger is sent when its time goes by), without a manual trigger, and when that
    state would be the first or the run would end before it.
    """
    sim = run.params["lwr_sim"]
    if run.scenario.trigger != "topic" or sim.get("mode") == "realtime":
        return None
    step = step_ns(1.0 / float(sim["rate_hz"]))  # as lwr_sim gives its world
    before_ns = (math.ceil(round(run.scenario.trigger_time_s * 1e9) / step) - 1) * step
    if before_ns <= 0 or before_ns * 1e-9 >= float(sim["pause_at_s"]):
        return None
    return before_ns * 1e-9


class _HeldTrigger:
    """A lockstep run's manual trigger, with lwr_sim held at ``pause_s``, the state before the trigger time.

    The trigger goes out once lwr_sim's status says it is paused there, so the controller has answered that
    state; again every PAUSED_TRIGGER_RETRY_S while no status shows it taken. lwr_sim is let go (``pause_at_s``
    back to ``end_pause_s``) once the controller's status holds the request (``pending_reaction``), so the
    reaction starts at the first state at or after the trigger time, whatever the load; or, without that,
    PAUSED_TRIGGER_WAIT_S after the first trigger.
    """

    def __init__(self, pause_s: float, end_pause_s: float) -> None:
        self.pause_s = pause_s
        self.end_pause_s = end_pause_s
        self.holding = True
        self.sent = 0
        self._first = self._last = -math.inf  # wall times of the first and the last trigger [s]

    def poll(self, follower: _Follower, now: float) -> str | None:
        """Send or let go as due (``now``: wall time [s]); a warning when lwr_sim is let go without the trigger."""
        if not self.holding:
            return None
        taken = follower.diagnostics.get("reaction_controller", {}).get("pending_reaction", "") != ""
        sim = follower.diagnostics.get("lwr_sim", {})
        # In lockstep lwr_sim pauses at the step that the command for the held state would start.
        at_pause = sim.get("paused") == "true" and abs(float(sim.get("sim_time_s", "-1")) - self.pause_s) < 1e-6
        if not taken and at_pause and now - self._last >= PAUSED_TRIGGER_RETRY_S:
            follower.trigger()
            if not self.sent:
                self._first = now
            self._last = now
            self.sent += 1
        waited = now - self._first if self.sent else 0.0
        if not (taken or waited > PAUSED_TRIGGER_WAIT_S):
            return None
        follower.set_parameter("lwr_sim", "pause_at_s", self.end_pause_s)
        self.holding = False
        return None if taken else f"the trigger not taken in {waited:.0f} s; the run resumes without it"


#: Wall time between manual triggers while the controller has not switched to REACTION [s].
TRIGGER_RETRY_S = 0.05
#: The same while lwr_sim holds a lockstep run for the trigger: a status shows the request taken within about
#: two status periods, and DDS repairs a sample a reader missed while matching within its heartbeat (3 s) [s].
PAUSED_TRIGGER_RETRY_S = 1.0
#: How long a held run waits for the controller to take the trigger before it resumes without [s, wall time].
PAUSED_TRIGGER_WAIT_S = 10.0


def bag_end_required(sim_params: dict[str, Any]) -> bool:
    """Whether a run with these lwr_sim parameters ends with an error when its bag lacks the last state.

    In lockstep nothing may be missing. In real time the recorder's losses are a measured figure, and
    lwr_sim's own stream faults can drop, delay or corrupt the last state.
    """
    return sim_params.get("mode") != "realtime" and not any(sim_params.get(key) for key in SIM_STREAM_FAULTS)


#: lwr_sim's fault injections that can keep a state from its readers (see sim_bridge.faults).
SIM_STREAM_FAULTS = (
    "fault_drop_probability",
    "fault_delay_steps",
    "fault_corrupt_probability",
    "fault_reorder_probability",
    "fault_stall_ms",
)
#: The nodes that publish a status on /diagnostics.
STATUS_NODES = ("lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller")
#: Longest wait at a run's end for the recorder to hold every command sent [s, wall time].
RECORDER_DRAIN_S = 10.0
#: The controller's input timeouts in lockstep runs [s, wall time] (see _node_parameters).
LOCKSTEP_INPUT_TIMEOUT_S = 5.0
#: Topics whose publishers every run has and the recorder must have matched before the run starts.
RECORDER_MATCHES = frozenset(
    {
        "/joint_states",
        "/torque_command",
        "/observer/external_torque",
        "/collision/detected",
        "/controller/state",
        "/reaction/active",
    }
)
#: Longest wait for their last statuses after a run [s]: the slowest publishes at 2 Hz, two are needed.
STATUS_WAIT_S = 3.0
#: Status keys that change while a paused run stands still (re-sends, rates, latencies): not counters.
_VOLATILE_STATUS_KEYS = ("commands", "realtime_factor", "latency", "self_stalls", "late_checks", "rejected")


def _counters(values: dict[str, str]) -> dict[str, str]:
    return {k: v for k, v in values.items() if not k.startswith(_VOLATILE_STATUS_KEYS)}


#: After every node is up and discovered by the runner: time for their discovery of each other [s].
START_SETTLE_S = 0.2
#: The same for nodes built in reused processes, whose DDS participants have discovered each other [s].
REUSED_SETTLE_S = 0.05
#: How far before a forget() a status stamp counts as an earlier run's [ns]: statuses are stamped with the
#: system clock (a node on simulated time would stamp near 0, far outside).
STAMP_CLOCK_WINDOW_NS = 86_400 * 1_000_000_000
#: How long the follower takes what was still on its way before it forgets a run [s].
FORGET_DRAIN_S = 0.05
#: Highest niceness (nice(1)); raising it needs no privilege.
MAX_NICENESS = 19
#: The bag recorder's niceness in real time under default scheduling. It takes what is queued every 5 ms, a burst of
#: some 35 messages, and at nice 0 the loop's processes waking meanwhile wait behind it: at nice 10 a quarter to a
#: half fewer steps were late at 1 kHz, with no message lost beside up to six CPU hogs, though beside them lwr_sim's
#: watchdog held the arm more often (BENCHMARKS.md, "The recorder at nice 10"). At 5 no gain was measured, at 19 it
#: lost messages beside two hogs.
REALTIME_RECORDER_NICENESS = 10
#: Rate of every node's status during a run [Hz]: the runner's start (lwr_sim holding, the recorder's matches)
#: and end (two equal statuses of every node) wait for statuses.
RUN_STATUS_RATE_HZ = 20.0
#: The same in real time: at 20 Hz the statuses made about a point more of the steps late at 1 kHz with the priority
#: option on busy quarters of an hour (BENCHMARKS.md, "The nodes' statuses"); the price: a start and an end about a
#: second slower.
REALTIME_RUN_STATUS_RATE_HZ = 2.0


def _stop_together(processes: dict[str, _Process], names: Sequence[str], codes: dict[str, int]) -> None:
    """SIGINT to all of ``names`` at once, then wait for each (their exit codes into ``codes``)."""
    stopping = [processes.pop(name) for name in names if name in processes]
    for process in stopping:
        process.interrupt()
    for process in stopping:
        codes[process.name] = process.stop()


def _wait(
    follower: _Follower,
    processes: dict[str, _Process],
    ready: Callable[[], bool],
    timeout_s: float,
    what: str,
    fail: bool = True,
) -> bool:
    """Spin until ``ready()``; after ``timeout_s`` raise RunError (or, with ``fail=False``, return False)."""
    end = time.monotonic() + timeout_s
    while not ready():
        if time.monotonic() > end:
            if not fail:
                return False
            raise RunError(f"timed out after {timeout_s:.0f} s waiting for {what}\n" + _tails(processes))
        follower.spin_until(ready, 0.02)
        _check_alive(processes)
    return True


def _check_alive(processes: dict[str, _Process]) -> None:
    for name, process in processes.items():
        if not process.alive():
            raise RunError(f"{name} exited with {process.proc.returncode}:\n{process.tail()}")


def _tails(processes: dict[str, _Process]) -> str:
    return "\n".join(f"--- {name}\n{p.tail(8)}" for name, p in processes.items())
