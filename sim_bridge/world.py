"""PyBullet fake of the KUKA LWR IV+ in FRI joint-torque mode (ROS-free).

:class:`LwrWorld` steps a PyBullet model of the arm at a fixed ``dt`` (1 ms by
default) the way the real robot behaves under FRI "torque control" (fact sheet
§5.2: joint impedance with zero stiffness plus ``addJntTrq``):

    applied torque = sat( g(q) + τ_command )          (per joint, at the URDF effort limits)

where g(q) is the hardware's own gravity compensation, computed on the model of
the *simulated* robot. On top of that it can add the imperfections of real
hardware (all off by default, reproducible with ``seed``): a robot whose
inertials differ from the URDF the controllers use, residual joint friction,
sensor noise and a command delay. It reports the ground truth the real robot
cannot: the external joint torque τ_ext from every contact and push, and the
total external wrench.

Frames and conventions
----------------------
* The base (the URDF's root link, ``lwr_link_0`` for the LWR) sits at the world origin with
  world axes, so "world" and "base" axes are the same. Gravity is −9.81 m/s² along z.
* Joint vectors are in URDF order (``lwr_joint_1`` … ``lwr_joint_7`` for the LWR); SI units
  (rad, rad/s, Nm).
* A *step* integrates from t_k to t_{k+1} = t_k + dt. Quantities reported with
  state k+1 (``tau_measured``, ``tau_ext_true``, the wrenches) are those that
  acted over that step; PyBullet's semi-implicit Euler scheme then satisfies,
  with M, C evaluated at the start of the step (q_k, q̇_k),

      M (q̇_{k+1} − q̇_k) / dt + C q̇_k + g = tau_measured + tau_ext_true

  to round-off (the tests check it).

Physics choices (why)
---------------------
* The default velocity motors PyBullet attaches to every joint are switched
  off, and its default link/joint damping is zeroed, so that the only torques
  are the ones modelled here.
* Split impulse is off: with it on, PyBullet drops the position correction of
  the joint-limit constraints of a multibody, and a joint that overshoots a
  limit stays beyond it. With it off a limit is restored within a few steps;
  the overshoot is at most one step of motion, |q̇| dt.
* Coulomb friction is PyBullet's velocity motor with target 0 and a maximum
  torque (implicit, so stable even on the ~1e-4 kg·m² wrist); viscous friction
  is integrated implicitly (backward Euler), for the same reason.
* The watchdog hold (:meth:`LwrWorld.brake`) is PyBullet's position motor at
  the configuration where it engaged, limited to the effort limits, plus
  gravity compensation: brakes-like and implicit.
* PyBullet's own joint-speed clamp (100 rad/s) is left in place: far above the
  LWR's 1.9–3.6 rad/s, it is reached only by absurd torques on the ~1e-4 kg·m²
  wrist, and it keeps such a run finite.
* Self-collision is off (adjacent links overlap at the joints by design of the
  collision primitives); contacts with the fixed base link cause no joint
  torque and are ignored.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p

from dcreact_ros.core.friction import JUBIEN_COULOMB_NM, JUBIEN_VISCOUS_NMS
from dcreact_ros.core.model import DEFAULT_EE_FRAME, ModelError, RobotModel
from dcreact_ros.resources import urdf_path as package_urdf_path
from sim_bridge.defaults import DEFAULT_Q0, TYPICAL_FRICTION_SCALE, step_ns
from sim_bridge.scenario import ObstacleSpec, PushSpec, ScenarioError, check_wrench

__all__ = [
    "DEFAULT_Q0",
    "JUBIEN_COULOMB_NM",
    "JUBIEN_VISCOUS_NMS",
    "TYPICAL_FRICTION_SCALE",
    "LwrWorld",
    "SimConfig",
    "SimConfigError",
    "SimState",
    "write_perturbed_urdf",
]

GRAVITY = 9.81
#: Length scale of the centre-of-mass perturbation of ``model_error`` [m] (about half a link).
MODEL_ERROR_COM_LENGTH_M = 0.1
# PyBullet position-motor gains of the watchdog hold (its defaults: stiff, no overshoot at 1 ms).
_BRAKE_POSITION_GAIN = 0.1
_BRAKE_VELOCITY_GAIN = 1.0


class SimConfigError(ValueError):
    """A :class:`SimConfig` field is invalid; ``field`` names it, ``reason`` says why."""

    def __init__(self, field_name: str, message: str) -> None:
        super().__init__(f"{field_name}: {message}")
        self.field = field_name
        self.reason = message


@dataclass
class SimConfig:
    """Configuration of :class:`LwrWorld`.

    ``gravity_compensation`` and the ``noise_*`` fields are read at every step
    and may be changed between steps; the others are fixed at construction.

    Attributes
    ----------
    urdf_path : str
        URDF of the robot ('' = the package's ``urdf/lwr4plus.urdf``).
    ee_frame : str
        End-effector frame of the model (must be a frame of the URDF).
    base_frame : str
        Base frame of the model; '' = the URDF's root link.
    dt : float
        Time step [s].
    gui : bool
        Open the PyBullet GUI instead of the headless DIRECT server.
    q0 : sequence of 7 float
        Initial and reset configuration [rad].
    gravity_compensation : bool
        Add the hardware's gravity compensation g(q) to the command (FRI behaviour).
    obstacles : sequence of ObstacleSpec
        Boxes, tables and floors to create.
    push_schedule : sequence of PushSpec
        Scripted wrenches on robot links.
    model_error : float
        Relative size of the difference between the simulated robot and the URDF:
        each moving link's mass and inertia are scaled by 1 + model_error·u, its
        inertia rotated by model_error·u rad and its COM moved by
        model_error·u·0.1 m per axis (u uniform in [−1, 1], seeded). 0 = exact.
    friction_scale : float
        Residual link-side friction as a fraction of the Jubien values
        (Coulomb ``JUBIEN_COULOMB_NM``, viscous ``JUBIEN_VISCOUS_NMS``); 0 = none,
        ``TYPICAL_FRICTION_SCALE`` (0.05) is representative of the LWR.
    friction_error : float
        Relative error of each joint's friction against that scaled model: its Coulomb and viscous
        values are multiplied by 1 + friction_error·u (u uniform in [−1, 1] per joint, seeded), so a
        controller's friction estimate from the same values is off by up to this fraction. 0 = exact.
    noise_q_std, noise_dq_std, noise_tau_std : float
        Standard deviations of Gaussian noise on the measured q [rad], q̇ [rad/s], τ [Nm].
    command_delay_steps : int
        A command takes effect this many steps after it is given.
    seed : int
        Seed of the model perturbation and the noise (independent streams).
    """

    urdf_path: str = ""
    ee_frame: str = DEFAULT_EE_FRAME
    base_frame: str = ""
    dt: float = 0.001
    gui: bool = False
    q0: Sequence[float] = DEFAULT_Q0
    gravity_compensation: bool = True
    obstacles: Sequence[ObstacleSpec] = ()
    push_schedule: Sequence[PushSpec] = ()
    model_error: float = 0.0
    friction_scale: float = 0.0
    friction_error: float = 0.0
    noise_q_std: float = 0.0
    noise_dq_std: float = 0.0
    noise_tau_std: float = 0.0
    command_delay_steps: int = 0
    seed: int = 0

    def check(self) -> None:
        """Raise :class:`SimConfigError` on a value out of range (q0 is checked against the model later)."""
        if not (math.isfinite(self.dt) and 1e-5 <= self.dt <= 0.02):
            raise SimConfigError("dt", f"must be within [1e-5, 0.02] s, got {self.dt!r}")
        if not 0.0 <= self.model_error <= 0.5:
            raise SimConfigError("model_error", f"must be within [0, 0.5], got {self.model_error!r}")
        if not 0.0 <= self.friction_scale <= 1.0:
            raise SimConfigError("friction_scale", f"must be within [0, 1], got {self.friction_scale!r}")
        if not 0.0 <= self.friction_error <= 0.5:
            raise SimConfigError("friction_error", f"must be within [0, 0.5], got {self.friction_error!r}")
        for name in ("noise_q_std", "noise_dq_std", "noise_tau_std"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise SimConfigError(name, f"must be >= 0, got {value!r}")
        if not 0 <= int(self.command_delay_steps) <= 1000:
            raise SimConfigError("command_delay_steps", f"must be within [0, 1000], got {self.command_delay_steps}")
        if int(self.seed) < 0:
            raise SimConfigError("seed", f"must be >= 0, got {self.seed}")


@dataclass
class SimState:
    """The robot after one step (or a reset); arrays in joint order, world axes.

    Attributes
    ----------
    step : int
        Steps since the start (a reset with ``keep_time`` counts as one).
    t_ns : int
        Simulated time at the end of the step [ns] (exact: ``step * dt``).
    q, dq : (7,) arrays
        Measured joint positions [rad] and velocities [rad/s] (with noise, if on).
    tau_measured : (7,) array
        What the joint torque sensors report [Nm]: the torque the drives applied to
        the links over the step (gravity compensation + command after delay and
        saturation, plus the friction torque, which opposes the motion), with noise.
    q_true, dq_true : (7,) arrays
        The noiseless state.
    tau_command : (7,) array
        The command that took effect in this step (after the delay, before saturation) [Nm].
    tau_applied : (7,) array
        Actuator torque after saturation, gravity compensation included [Nm].
    tau_friction : (7,) array
        Friction torque on the links over the step (opposes motion) [Nm].
    tau_brake : (7,) array
        Torque of the watchdog hold's position motors [Nm] (zero when not held).
    tau_ext_true : (7,) array
        Ground-truth external joint torque Σ Jᵀ F of all contacts and pushes [Nm].
    contact_force, contact_torque : (3,) arrays
        Sum of the contact forces on the robot [N] and their moment about the world origin [Nm].
    push_force, push_torque : (3,) arrays
        The same for the pushes (wrenches at link origins).
    contact_count : int
        Contact points with a non-zero force on the robot.
    saturated : (7,) bool array
        Joints whose actuator torque was clipped at the effort limit in this step.
    braked : bool
        The watchdog hold was engaged during the step.
    """

    step: int
    t_ns: int
    q: np.ndarray
    dq: np.ndarray
    tau_measured: np.ndarray
    q_true: np.ndarray
    dq_true: np.ndarray
    tau_command: np.ndarray
    tau_applied: np.ndarray
    tau_friction: np.ndarray
    tau_brake: np.ndarray
    tau_ext_true: np.ndarray
    contact_force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    contact_torque: np.ndarray = field(default_factory=lambda: np.zeros(3))
    push_force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    push_torque: np.ndarray = field(default_factory=lambda: np.zeros(3))
    contact_count: int = 0
    saturated: np.ndarray = field(default_factory=lambda: np.zeros(7, dtype=bool))
    braked: bool = False

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self.t_ns * 1e-9

    @property
    def external_force(self) -> np.ndarray:
        """Total external force on the robot, contacts and pushes [N], world axes."""
        return self.contact_force + self.push_force

    @property
    def external_torque(self) -> np.ndarray:
        """Total external moment about the world origin, contacts and pushes [Nm]."""
        return self.contact_torque + self.push_torque


# ---------------------------------------------------------------------------------------------- model error
def _rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF roll-pitch-yaw → rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    r, pt, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(pt), math.sin(pt), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors (np.cross costs tens of µs per call; this runs in the 1 kHz loop)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def write_perturbed_urdf(src: str | os.PathLike[str], scale: float, rng: np.random.Generator) -> str:
    """Write a copy of a URDF whose moving links' inertials are perturbed; returns the temp file path.

    Each link that is the child of a revolute or prismatic joint gets, with u
    uniform in [−1, 1] (independently for every number):

    * mass × (1 + scale·u),
    * centre of mass + scale·u·``MODEL_ERROR_COM_LENGTH_M`` per axis [m],
    * inertia about the COM × (1 + scale·u), rotated by scale·u rad about a random
      axis. Scaling and rotating keep it a physically valid rigid-body inertia.

    The caller deletes the file. Relative mesh paths are made absolute so that the
    copy loads from the temporary directory.
    """
    src = os.fspath(src)
    tree = ET.parse(src)
    root = tree.getroot()
    moving = {
        j.find("child").get("link")
        for j in root.findall("joint")
        if j.get("type") in ("revolute", "prismatic", "continuous") and j.find("child") is not None
    }
    for link in root.findall("link"):
        inertial = link.find("inertial")
        if link.get("name") not in moving or inertial is None:
            continue
        mass_el = inertial.find("mass")
        inertia_el = inertial.find("inertia")
        origin_el = inertial.find("origin")
        if mass_el is None or inertia_el is None:
            continue
        if origin_el is None:
            origin_el = ET.SubElement(inertial, "origin")
        xyz = np.array([float(v) for v in origin_el.get("xyz", "0 0 0").split()])
        rpy = [float(v) for v in origin_el.get("rpy", "0 0 0").split()]
        ixx, iyy, izz, ixy, ixz, iyz = (
            float(inertia_el.get(k, "0")) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
        )
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        R0 = _rpy_matrix(rpy)
        inertia = R0 @ inertia @ R0.T  # into link axes, so the copy can use rpy = 0
        mass = float(mass_el.get("value")) * (1.0 + scale * rng.uniform(-1.0, 1.0))
        xyz = xyz + scale * MODEL_ERROR_COM_LENGTH_M * rng.uniform(-1.0, 1.0, 3)
        rot = _axis_angle(rng.normal(size=3), scale * rng.uniform(-1.0, 1.0))
        inertia = (1.0 + scale * rng.uniform(-1.0, 1.0)) * (rot @ inertia @ rot.T)
        mass_el.set("value", repr(mass))
        origin_el.set("xyz", " ".join(repr(float(v)) for v in xyz))
        origin_el.set("rpy", "0 0 0")
        for key, (a, b) in {
            "ixx": (0, 0),
            "iyy": (1, 1),
            "izz": (2, 2),
            "ixy": (0, 1),
            "ixz": (0, 2),
            "iyz": (1, 2),
        }.items():
            inertia_el.set(key, repr(float(inertia[a, b])))
    base_dir = Path(src).resolve().parent
    for mesh in root.iter("mesh"):
        name = mesh.get("filename", "")
        if name and "://" not in name and not os.path.isabs(name):
            mesh.set("filename", str(base_dir / name))
    fd, path = tempfile.mkstemp(prefix="lwr_sim_perturbed_", suffix=".urdf")
    with os.fdopen(fd, "wb") as handle:
        tree.write(handle, encoding="utf-8", xml_declaration=True)
    return path


# ---------------------------------------------------------------------------------------------- the world
class LwrWorld:
    """The simulated LWR IV+ with its obstacles and pushes.

    Parameters
    ----------
    config : SimConfig, optional
        Defaults: the package URDF, dt = 1 ms, q0 = ``DEFAULT_Q0``, gravity
        compensation on, no obstacles, no imperfections.

    Raises
    ------
    SimConfigError
        On an invalid configuration (the field is named), including a q0 of the
        wrong length or outside the joint limits.
    ModelError
        If the URDF cannot be loaded or does not describe the expected arm.

    Attributes
    ----------
    model : RobotModel
        Pinocchio model of the *simulated* robot (perturbed when ``model_error`` > 0):
        the ground truth of Jacobians and the hardware's gravity compensation.
    joint_names : tuple of str
        Actuated joints in order.
    n : int
        Number of joints (7).
    dt : float
        Time step [s]; ``step_ns`` is the same in integer nanoseconds.
    client, robot : int
        PyBullet physics client and body id of the robot (read them, do not step them).
    obstacle_ids : list of int
        PyBullet body ids of the obstacles, in creation order.
    saturation_steps : int
        Steps in which at least one joint saturated; ``saturation_counts`` per joint.
    """

    def __init__(self, config: SimConfig | None = None) -> None:
        cfg = SimConfig() if config is None else config
        cfg.check()
        self.config = cfg
        self.step_ns = step_ns(cfg.dt)
        self.dt = self.step_ns * 1e-9
        self.nominal_urdf_path = cfg.urdf_path or str(package_urdf_path())
        self._client = -1
        # Independent streams: turning one imperfection on does not change the draws of another.
        self._rng_noise = np.random.default_rng([int(cfg.seed), 2])
        sim_path = self.nominal_urdf_path
        temp_path: str | None = None
        if cfg.model_error > 0.0:
            if not os.path.isfile(sim_path):
                raise ModelError(f"URDF file not found: {sim_path!r}")
            temp_path = write_perturbed_urdf(sim_path, cfg.model_error, np.random.default_rng([int(cfg.seed), 1]))
            sim_path = temp_path
        try:
            self.model = RobotModel.from_urdf(sim_path, ee_frame=cfg.ee_frame, base_frame=cfg.base_frame)
            self._connect_and_load(sim_path)
        except BaseException:
            self.close()
            raise
        finally:
            if temp_path is not None:
                os.remove(temp_path)
        self.joint_names = self.model.joint_names
        self.n = self.model.n
        self._effort_limit = np.array(self.model.effort_limit, dtype=float)
        self._zeros = np.zeros(self.n)
        self._q0 = self._check_q0(cfg.q0)
        if self.n != len(JUBIEN_COULOMB_NM) and cfg.friction_scale > 0.0:
            raise SimConfigError("friction_scale", f"the friction values are for 7 joints, the URDF has {self.n}")
        # The friction's own error stream: seeding it apart keeps the model error and the noise as they were.
        factor = 1.0 + cfg.friction_error * np.random.default_rng([int(cfg.seed), 3]).uniform(-1.0, 1.0, self.n)
        self.friction_factor = factor
        scale = cfg.friction_scale * factor
        self._coulomb = scale * np.array(JUBIEN_COULOMB_NM) if cfg.friction_scale > 0 else self._zeros
        self._viscous = scale * np.array(JUBIEN_VISCOUS_NMS) if cfg.friction_scale > 0 else None
        self._delay: deque[np.ndarray] | None = None
        if cfg.command_delay_steps > 0:
            self._delay = deque([self._zeros.copy() for _ in range(int(cfg.command_delay_steps))])
        self._braked = False
        self._held: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._schedule: list[tuple[int, PushSpec, np.ndarray, np.ndarray]] = []
        self.obstacle_ids: list[int] = []
        self._obstacle_poses: list[tuple[int, tuple[float, ...], tuple[float, ...]]] = []
        self.saturation_steps = 0
        self.saturation_counts = np.zeros(self.n, dtype=np.int64)
        self._set_free_motors()
        for spec in cfg.obstacles:
            self.add_obstacle(spec)
        for push in cfg.push_schedule:
            self.add_push(push)
        self._step = 0
        self._t_ns = 0
        self._q = self._q0.copy()
        self._dq = self._zeros.copy()
        self._state = self.reset()

    # ------------------------------------------------------------------ set-up
    def _connect_and_load(self, path: str) -> None:
        cfg = self.config
        self._client = p.connect(p.GUI if cfg.gui else p.DIRECT)
        if self._client < 0:
            raise RuntimeError("cannot connect to a PyBullet physics server")
        c = self._client
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.dt,
            numSubSteps=0,
            useSplitImpulse=0,  # see the module docstring: joint limits need their position correction
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        p.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=c)
        try:
            self._robot = p.loadURDF(path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        except p.error as exc:
            raise ModelError(f"PyBullet cannot load {path!r}: {exc}") from exc
        body = self._robot
        self._link_index: dict[str, int] = {p.getBodyInfo(body, physicsClientId=c)[0].decode(): -1}
        joints: list[tuple[str, int]] = []
        for j in range(p.getNumJoints(body, physicsClientId=c)):
            info = p.getJointInfo(body, j, physicsClientId=c)
            self._link_index[info[12].decode()] = j
            if info[2] in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC):
                joints.append((info[1].decode(), j))
                lower, upper = info[8], info[9]
                # PyBullet creates a limit constraint only when the URDF gives lower <= upper.
                if not lower < upper:
                    raise ModelError(f"joint {info[1].decode()!r} has no position limits in the URDF")
            # Zero PyBullet's default damping so that only modelled torques act (friction is ours).
            p.changeDynamics(
                body, j, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, lateralFriction=1.0, physicsClientId=c
            )
        p.changeDynamics(body, -1, linearDamping=0.0, angularDamping=0.0, lateralFriction=1.0, physicsClientId=c)
        names = [name for name, _ in joints]
        if names != list(self.model.joint_names):
            raise ModelError(
                f"PyBullet and Pinocchio disagree on the joints: {names} vs {list(self.model.joint_names)}"
            )
        self._joints = [j for _, j in joints]
        # Pinocchio frame of every PyBullet link that can be touched or pushed (the base cannot move).
        self._frame_of = {
            idx: self.model.frame_id(name)
            for name, idx in self._link_index.items()
            if idx >= 0 and name in self.model.frame_names()
        }
        self.pushable_links: tuple[str, ...] = tuple(
            name for name, idx in sorted(self._link_index.items(), key=lambda kv: kv[1]) if idx >= 0
        )

    def _check_q0(self, q0: Sequence[float]) -> np.ndarray:
        try:
            q = self.model.check_vector(q0, "q0")
        except ModelError as exc:
            raise SimConfigError("q0", str(exc)) from exc
        lo, hi = self.model.position_lower, self.model.position_upper
        bad = [i for i in range(self.n) if not lo[i] <= q[i] <= hi[i]]
        if bad:
            detail = ", ".join(f"{self.joint_names[i]}={q[i]:g} not in [{lo[i]:g}, {hi[i]:g}]" for i in bad)
            raise SimConfigError("q0", f"outside the joint limits: {detail}")
        return q

    def _set_free_motors(self) -> None:
        """Torque mode: the velocity motors only model Coulomb friction (max torque 0 when off)."""
        p.setJointMotorControlArray(
            self._robot,
            self._joints,
            p.VELOCITY_CONTROL,
            targetVelocities=[0.0] * self.n,
            forces=self._coulomb.tolist(),
            physicsClientId=self._client,
        )

    # ------------------------------------------------------------------ properties
    @property
    def client(self) -> int:
        return self._client

    @property
    def robot(self) -> int:
        return self._robot

    @property
    def state(self) -> SimState:
        """The latest state (after the last step or reset)."""
        return self._state

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self._t_ns * 1e-9

    @property
    def t_ns(self) -> int:
        """Simulated time [ns]."""
        return self._t_ns

    @property
    def step_count(self) -> int:
        return self._step

    @property
    def braked(self) -> bool:
        return self._braked

    @property
    def q0(self) -> np.ndarray:
        return self._q0.copy()

    @property
    def coulomb_friction(self) -> np.ndarray:
        """Coulomb friction torque per joint [Nm] (friction_scale × Jubien Fs × the seeded friction error)."""
        return self._coulomb.copy()

    @property
    def viscous_friction(self) -> np.ndarray:
        """Viscous friction coefficient per joint [Nm·s/rad] (friction_scale × Jubien Fv × the friction error)."""
        return self._zeros.copy() if self._viscous is None else self._viscous.copy()

    def link_index(self, name: str) -> int:
        """PyBullet link index of a URDF link (−1 = the base); raises KeyError if unknown."""
        return self._link_index[name]

    # ------------------------------------------------------------------ obstacles and pushes
    def add_obstacle(self, spec: ObstacleSpec) -> int:
        """Create an obstacle; returns its PyBullet body id.

        Boxes with ``mass`` > 0 are free rigid bodies (inertia from the box
        shape), the rest are fixed. The robot's links have friction μ = 1 and
        PyBullet multiplies the two bodies' coefficients, so ``spec.friction`` is
        the coefficient of robot–obstacle contacts.
        """
        c = self._client
        quat = p.getQuaternionFromEuler(spec.rpy)
        if spec.kind == "floor":
            shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
            visual = -1
        else:
            half = [0.5 * s for s in spec.size]
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
            visual = (
                p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.8, 0.7, 0.5, 1.0], physicsClientId=c)
                if self.config.gui
                else -1
            )
        body = p.createMultiBody(
            baseMass=spec.mass if spec.kind == "box" else 0.0,
            baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=visual,
            basePosition=list(spec.position),
            baseOrientation=quat,
            physicsClientId=c,
        )
        p.changeDynamics(
            body, -1, lateralFriction=spec.friction, linearDamping=0.0, angularDamping=0.0, physicsClientId=c
        )
        if spec.stiffness > 0.0:
            # A compliant contact (PyBullet's soft contact model): the box gives way like cardboard.
            p.changeDynamics(body, -1, contactStiffness=spec.stiffness, contactDamping=spec.damping, physicsClientId=c)
        self.obstacle_ids.append(body)
        self._obstacle_poses.append((body, tuple(spec.position), tuple(quat)))
        return body

    def _pushable_index(self, link: str) -> int:
        idx = self._link_index.get(link)
        if idx is None or idx < 0 or idx not in self._frame_of:
            raise ScenarioError(f"cannot push {link!r}; pushable links are {list(self.pushable_links)}")
        return idx

    def set_wrench(self, link: str, force: Sequence[float], torque: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Hold a wrench at the origin of ``link`` (world axes, [N], [Nm]) until replaced; zero removes it.

        Raises
        ------
        ScenarioError
            Unknown link, non-finite or too large a wrench (nothing changes then).
        """
        idx = self._pushable_index(link)
        f = np.array(force, dtype=float).reshape(3)
        m = np.array(torque, dtype=float).reshape(3)
        check_wrench(f, m, f"wrench on {link}")
        if not (f.any() or m.any()):
            self._held.pop(idx, None)
        else:
            self._held[idx] = (f, m)

    def clear_wrenches(self) -> None:
        """Remove every held wrench (scheduled pushes stay)."""
        self._held.clear()

    @property
    def held_wrenches(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Held wrenches by link name: (force [N], torque [Nm]), world axes."""
        names = {idx: name for name, idx in self._link_index.items()}
        return {names[i]: (f.copy(), m.copy()) for i, (f, m) in self._held.items()}

    def add_push(self, push: PushSpec) -> None:
        """Schedule a wrench for ``push.start_s`` ≤ t < ``push.end_s`` (t at the start of a step)."""
        idx = self._pushable_index(push.link)
        f = np.array(push.force, dtype=float)
        m = np.array(push.torque, dtype=float)
        check_wrench(f, m, f"push on {push.link}")
        self._schedule.append((idx, push, f, m))

    def _active_pushes(self, t: float) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        if not self._held and not self._schedule:
            return {}
        out = {idx: (f.copy(), m.copy()) for idx, (f, m) in self._held.items()}
        for idx, push, f, m in self._schedule:
            if push.active(t):
                if idx in out:
                    out[idx][0][:] += f
                    out[idx][1][:] += m
                else:
                    out[idx] = (f.copy(), m.copy())
        return out

    # ------------------------------------------------------------------ control
    def brake(self, on: bool) -> None:
        """Engage (True) or release (False) the watchdog hold.

        Engaged, the joints are held at the configuration of this moment by
        position motors limited to the effort limits, with gravity compensated,
        and commands are ignored. Released, the joints are torque-controlled again.
        """
        on = bool(on)
        if on == self._braked:
            return
        self._braked = on
        if on:
            p.setJointMotorControlArray(
                self._robot,
                self._joints,
                p.POSITION_CONTROL,
                targetPositions=self._q.tolist(),
                targetVelocities=[0.0] * self.n,
                forces=self._effort_limit.tolist(),
                positionGains=[_BRAKE_POSITION_GAIN] * self.n,
                velocityGains=[_BRAKE_VELOCITY_GAIN] * self.n,
                physicsClientId=self._client,
            )
        else:
            self._set_free_motors()

    def reset(
        self, q0: Sequence[float] | None = None, dq0: Sequence[float] | None = None, *, keep_time: bool = False
    ) -> SimState:
        """Put the robot at ``q0`` (default: the configured q0), at rest, and the obstacles at their start poses.

        Held wrenches and the command delay line are cleared and the hold is
        released; scheduled pushes stay (they follow simulated time).

        Parameters
        ----------
        q0 : sequence of 7 float, optional
            Configuration [rad], within the joint limits.
        dq0 : sequence of 7 float, optional
            Joint velocity [rad/s] (default: at rest).
        keep_time : bool
            Keep simulated time running: the reset state gets the next step's
            time stamp (so that every published stamp stays unique and
            increasing). Otherwise time, step count and saturation counters
            restart from zero.

        Raises
        ------
        SimConfigError
            If ``q0`` is malformed or outside the joint limits.
        """
        q = self._q0.copy() if q0 is None else self._check_q0(q0)
        try:
            dq = self._zeros.copy() if dq0 is None else self.model.check_vector(dq0, "dq0").copy()
        except ModelError as exc:
            raise SimConfigError("dq0", str(exc)) from exc
        c = self._client
        for i, j in enumerate(self._joints):
            p.resetJointState(self._robot, j, float(q[i]), float(dq[i]), physicsClientId=c)
        for body, position, quat in self._obstacle_poses:
            p.resetBasePositionAndOrientation(body, position, quat, physicsClientId=c)
            p.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=c)
        self._held.clear()
        if self._delay is not None:
            for buf in self._delay:
                buf[:] = 0.0
        self.brake(False)
        if keep_time:
            self._step += 1
            self._t_ns += self.step_ns
        else:
            self._step = 0
            self._t_ns = 0
            self.saturation_steps = 0
            self.saturation_counts[:] = 0
        self._q = q
        self._dq = dq
        # Before any step the drives apply just the gravity compensation (the robot standing still).
        applied = np.clip(self.model.gravity(q), -self._effort_limit, self._effort_limit)
        if not self.config.gravity_compensation:
            applied = self._zeros.copy()
        z = self._zeros
        self._state = self._make_state(
            q, self._dq.copy(), z.copy(), applied, z.copy(), z.copy(), z.copy(), np.zeros(3), np.zeros(self.n, bool)
        )
        return self._state

    def step(self, tau_command: Sequence[float] | np.ndarray | None = None) -> SimState:
        """Advance one time step with a joint torque command.

        Parameters
        ----------
        tau_command : (7,) array, optional
            Torque added to the hardware's gravity compensation [Nm] (FRI ``addJntTrq``);
            ``None`` = zero. Ignored (but still fed to the delay line) while the hold is engaged.

        Returns
        -------
        SimState
            The state at the end of the step.

        Raises
        ------
        ModelError
            If the command is not a finite vector of length 7 (the world is unchanged).
        """
        cmd = self._zeros if tau_command is None else self.model.check_vector(tau_command, "tau_command")
        if self._delay is not None:
            self._delay.append(np.array(cmd, dtype=float))
            cmd = self._delay.popleft()
        c, body, model = self._client, self._robot, self.model
        q, dq = self._q, self._dq  # the state at the start of the step
        cfg = self.config
        braked = self._braked
        if braked:
            actuator = model.gravity(q)  # the hold always compensates gravity
        elif cfg.gravity_compensation:
            actuator = model.gravity(q) + cmd
        else:
            actuator = np.array(cmd, dtype=float)
        limit = self._effort_limit
        saturated = np.abs(actuator) > limit
        if saturated.any():
            np.clip(actuator, -limit, limit, out=actuator)
            self.saturation_steps += 1
            self.saturation_counts += saturated
        if self._viscous is not None and not braked:
            viscous = self._viscous_torque(q, dq)
            torque = actuator + viscous
        else:
            viscous = None
            torque = actuator
        p.setJointMotorControlArray(body, self._joints, p.TORQUE_CONTROL, forces=torque.tolist(), physicsClientId=c)
        pushes = self._active_pushes(self._t_ns * 1e-9)
        origins: dict[int, np.ndarray] = {}
        for idx, (f, m) in pushes.items():
            origins[idx] = model.frame_pose(q, self._frame_of[idx])[1]
            p.applyExternalForce(body, idx, f.tolist(), origins[idx].tolist(), p.WORLD_FRAME, physicsClientId=c)
            if m.any():
                # WORLD_FRAME torques on multibody links are world-aligned in PyBullet 3.2.7 (tested).
                p.applyExternalTorque(body, idx, m.tolist(), p.WORLD_FRAME, physicsClientId=c)
        p.stepSimulation(physicsClientId=c)
        js = p.getJointStates(body, self._joints, physicsClientId=c)
        q1 = np.array([s[0] for s in js])
        dq1 = np.array([s[1] for s in js])
        motor = np.array([s[3] for s in js])  # velocity motor = Coulomb friction; position motor = the hold
        tau_ext, contact_force, contact_torque, count = self._contact_terms(q)
        push_force = np.zeros(3)
        push_torque = np.zeros(3)
        for idx, (f, m) in pushes.items():
            tau_ext += model.jacobian(q, self._frame_of[idx]).T @ np.concatenate((f, m))
            push_force += f
            push_torque += _cross(origins[idx], f) + m
        if braked:
            friction = self._zeros.copy()
            brake = motor
        else:
            friction = motor if viscous is None else motor + viscous
            brake = self._zeros.copy()
        self._q, self._dq = q1, dq1
        self._step += 1
        self._t_ns += self.step_ns
        self._state = self._make_state(
            q1, dq1, cmd, actuator, friction, brake, tau_ext, contact_force, saturated, braked
        )
        state = self._state
        state.contact_torque = contact_torque
        state.push_force = push_force
        state.push_torque = push_torque
        state.contact_count = count
        return state

    def _make_state(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        cmd: np.ndarray,
        actuator: np.ndarray,
        friction: np.ndarray,
        brake: np.ndarray,
        tau_ext: np.ndarray,
        contact_force: np.ndarray,
        saturated: np.ndarray,
        braked: bool = False,
    ) -> SimState:
        tau = actuator + friction + brake
        q_m, dq_m = q.copy(), dq.copy()
        cfg = self.config
        rng = self._rng_noise
        if cfg.noise_q_std > 0.0:
            q_m += rng.normal(0.0, cfg.noise_q_std, self.n)
        if cfg.noise_dq_std > 0.0:
            dq_m += rng.normal(0.0, cfg.noise_dq_std, self.n)
        if cfg.noise_tau_std > 0.0:
            tau = tau + rng.normal(0.0, cfg.noise_tau_std, self.n)
        return SimState(
            step=self._step,
            t_ns=self._t_ns,
            q=q_m,
            dq=dq_m,
            tau_measured=tau,
            q_true=q.copy(),
            dq_true=dq.copy(),
            tau_command=np.array(cmd, dtype=float),
            tau_applied=actuator,
            tau_friction=friction,
            tau_brake=brake,
            tau_ext_true=tau_ext,
            contact_force=contact_force,
            saturated=saturated,
            braked=braked,
        )

    def _viscous_torque(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Viscous friction −D q̇, integrated by backward Euler: −D (I + dt M⁻¹ D)⁻¹ q̇.

        An explicit −D q̇ is unstable when dt·D/M > 2, which the light wrist
        (M77 ≈ 1e-4 kg·m²) reaches already at a few percent of the Jubien values.
        """
        D = self._viscous
        A = np.eye(self.n) + self.dt * self.model.mass_matrix_inverse(q) * D[np.newaxis, :]
        return -D * np.linalg.solve(A, dq)

    def _contact_terms(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """τ_ext = Σ J_pᵀ f over the contact points of the last step, with J at ``q`` (its start).

        PyBullet reports each point with the robot as body A: ``positionOnA``,
        the normal on B (pointing from B to the robot), the normal force and two
        lateral friction forces along their directions. The force *on the robot*
        is fn·n + f1·d1 + f2·d2. Points are grouped per link so that one Jacobian
        per touched link suffices: τ = J_linkᵀ [Σ f; Σ (p − o) × f].
        """
        tau = np.zeros(self.n)
        total_force = np.zeros(3)
        total_torque = np.zeros(3)
        points = p.getContactPoints(bodyA=self._robot, physicsClientId=self._client)
        if not points:
            return tau, total_force, total_torque, 0
        per_link: dict[int, list[np.ndarray]] = {}
        count = 0
        for cp in points:
            link = cp[3]
            fn, f1, f2 = cp[9], cp[10], cp[12]
            if link < 0 or (fn == 0.0 and f1 == 0.0 and f2 == 0.0):
                continue  # the fixed base, or a point that carried no force in this step
            force = fn * np.asarray(cp[7]) + f1 * np.asarray(cp[11]) + f2 * np.asarray(cp[13])
            point = np.asarray(cp[5])
            moment = _cross(point, force)
            count += 1
            total_force += force
            total_torque += moment
            acc = per_link.get(link)
            if acc is None:
                per_link[link] = [force, moment]
            else:
                acc[0] = acc[0] + force
                acc[1] = acc[1] + moment
        for link, (force, moment) in per_link.items():
            fid = self._frame_of.get(link)
            if fid is None:
                continue
            origin = self.model.frame_pose(q, fid)[1]
            moment_about_origin = moment - _cross(origin, force)
            tau += self.model.jacobian(q, fid).T @ np.concatenate((force, moment_about_origin))
        return tau, total_force, total_torque, count

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Disconnect from PyBullet (idempotent)."""
        if self._client >= 0:
            with contextlib.suppress(p.error):
                p.disconnect(physicsClientId=self._client)
            self._client = -1

    def __enter__(self) -> LwrWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        # Best effort only: close() is the documented way; the interpreter may be shutting down.
        with contextlib.suppress(Exception):
            self.close()
