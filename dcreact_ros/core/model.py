"""Rigid-body model of the arm on Pinocchio.

Every controller in the project computes from one :class:`RobotModel`. It wraps a
Pinocchio ``Model``/``Data`` pair built from the URDF and gives the terms of the
paper's eq. (1)

    M(q) q̈ + C(q, q̇) q̇ + g(q) = τ + τ_ext

together with frame poses, Jacobians and J̇q̇.

Conventions
-----------
* Joint order is the URDF chain order (for the package's LWR ``lwr_joint_1`` … ``lwr_joint_7``).
* The base frame (the URDF's root link, or a frame fixed to it at the identity) coincides with
  Pinocchio's world frame.
* Jacobians are 6×n, rows ``[v; ω]``: the linear velocity of the frame *origin*
  and the angular velocity of the frame, both in base-aligned axes (Pinocchio's
  ``LOCAL_WORLD_ALIGNED``).
* J̇q̇ is the *classical* acceleration of the frame origin at q̈ = 0, so that the
  linear part satisfies p̈ = J_v q̈ + (J̇q̇)_v exactly.

Cost
----
The model owns one ``pinocchio.Data`` and reuses it; calls are not thread-safe.
Single-term getters return fresh copies (safe to keep). The 1 kHz paths use
:meth:`RobotModel.compute`, which evaluates every term a controller needs in one
pass into preallocated buffers of a :class:`DynamicsTerms`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

__all__ = ["DEFAULT_EE_FRAME", "DynamicsTerms", "FrameError", "ModelError", "RobotModel"]

#: The end-effector frame of the package's URDF (``urdf/lwr4plus.urdf``).
DEFAULT_EE_FRAME = "lwr_flange"

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class ModelError(ValueError):
    """Raised for a bad URDF, an unknown frame or a malformed joint vector."""


class FrameError(ModelError):
    """The end-effector or base frame asked for is not usable in this URDF.

    Attributes
    ----------
    role : str
        ``"ee_frame"`` or ``"base_frame"``: which frame (the name of the nodes' parameter).
    """

    def __init__(self, role: str, message: str) -> None:
        super().__init__(message)
        self.role = role


@dataclass
class DynamicsTerms:
    """Dynamics and end-effector kinematics at one state (q, q̇).

    All arrays are preallocated and overwritten in place by
    :meth:`RobotModel.compute`; copy them if they must outlive the next call.

    Attributes
    ----------
    q, dq : (n,) arrays
        The state the terms were computed at [rad], [rad/s].
    M : (n, n) array
        Joint-space inertia matrix M(q) [kg·m²]; current when ``has_mass_matrix``.
    M_inv : (n, n) array
        Its inverse M(q)⁻¹.
    g : (n,) array
        Gravity torque g(q) [Nm]; current (like ``c`` and ``Jdot_qdot``) when ``has_velocity_terms``.
    C : (n, n) array
        Coriolis/centrifugal matrix with Ṁ = C + Cᵀ [Nm·s]; filled only when
        ``coriolis=True`` was asked.
    c : (n,) array
        Velocity torque C(q, q̇) q̇ [Nm].
    J : (6, n) array
        End-effector Jacobian [v; ω] at the frame origin, base-aligned axes.
    Jdot_qdot : (6,) array
        J̇q̇, classical, base-aligned axes [m/s², rad/s²].
    position : (3,) array
        End-effector position in the base frame [m].
    rotation : (3, 3) array
        End-effector orientation, columns = frame axes in base axes.
    """

    n: int
    q: np.ndarray = field(init=False)
    dq: np.ndarray = field(init=False)
    M: np.ndarray = field(init=False)
    M_inv: np.ndarray = field(init=False)
    g: np.ndarray = field(init=False)
    C: np.ndarray = field(init=False)
    c: np.ndarray = field(init=False)
    J: np.ndarray = field(init=False)
    Jdot_qdot: np.ndarray = field(init=False)
    position: np.ndarray = field(init=False)
    rotation: np.ndarray = field(init=False)
    has_coriolis_matrix: bool = field(init=False, default=False)
    has_mass_matrix: bool = field(init=False, default=False)
    has_velocity_terms: bool = field(init=False, default=False)

    def __post_init__(self) -> None:
        n = self.n
        self.q = np.zeros(n)
        self.dq = np.zeros(n)
        self.M = np.zeros((n, n))
        self.M_inv = np.zeros((n, n))
        self.g = np.zeros(n)
        self.C = np.zeros((n, n))
        self.c = np.zeros(n)
        self.J = np.zeros((6, n))
        self.Jdot_qdot = np.zeros(6)
        self.position = np.zeros(3)
        self.rotation = np.eye(3)


class RobotModel:
    """Dynamics and kinematics of a fixed-base serial arm, from a URDF.

    Build it with :meth:`from_urdf`. The limits are read from the URDF.

    Attributes
    ----------
    joint_names : tuple of str
        Actuated joints in model order.
    n : int
        Number of joints.
    ee_frame : str
        Name of the end-effector frame (default ``lwr_flange``).
    base_frame : str
        Name of the base frame (by default the root link's, ``lwr_link_0`` for the LWR): poses and
        Jacobians are in its axes.
    position_lower, position_upper : (n,) arrays
        Joint position limits [rad].
    velocity_limit : (n,) array
        Joint speed limits [rad/s].
    effort_limit : (n,) array
        Joint torque limits [Nm].
    """

    def __init__(self, pin_model: pin.Model, ee_frame: str, urdf_path: str = "", base_frame: str | None = None) -> None:
        self._model = pin_model
        self._data = pin_model.createData()
        self.urdf_path = urdf_path
        self.n = int(pin_model.nv)
        if pin_model.nq != pin_model.nv:
            raise ModelError("only revolute/prismatic joints are supported (nq must equal nv)")
        self.joint_names: tuple[str, ...] = tuple(pin_model.names[i] for i in range(1, pin_model.njoints))
        self.position_lower = np.array(pin_model.lowerPositionLimit, dtype=float)
        self.position_upper = np.array(pin_model.upperPositionLimit, dtype=float)
        self.velocity_limit = np.array(pin_model.velocityLimit, dtype=float)
        self.effort_limit = np.array(pin_model.effortLimit, dtype=float)
        for name in ("position_lower", "position_upper", "velocity_limit", "effort_limit"):
            getattr(self, name).setflags(write=False)
        if not pin_model.existFrame(ee_frame):
            raise FrameError("ee_frame", f"{self._what()} has no frame {ee_frame!r}; frames are {self.frame_names()}")
        self.ee_frame = ee_frame
        self.ee_frame_id = self.frame_id(ee_frame)
        # The root link (the first body fixed to the universe): the frame whose axes "base axes" means.
        root = next(
            (f.name for f in pin_model.frames if f.parentJoint == 0 and f.type == pin.FrameType.BODY), "universe"
        )
        self.base_frame = root if not base_frame else self._checked_base_frame(base_frame)
        self._zeros = np.zeros(self.n)
        self._terms = DynamicsTerms(self.n)

    def _what(self) -> str:
        return f"URDF {self.urdf_path!r}" if self.urdf_path else "the URDF"

    def _checked_base_frame(self, name: str) -> str:
        """``name`` if it is a frame fixed to the universe that coincides with the world frame."""
        model = self._model
        if not model.existFrame(name):
            raise FrameError("base_frame", f"{self._what()} has no frame {name!r}; frames are {self.frame_names()}")
        frame = model.frames[model.getFrameId(name)]
        # Poses and Jacobians are computed in the world frame: only a frame that is the world frame can name it.
        if frame.parentJoint != 0 or not frame.placement.isIdentity(1e-12):
            fixed = [f.name for f in model.frames if f.parentJoint == 0 and f.placement.isIdentity(1e-12)]
            raise FrameError(
                "base_frame",
                f"frame {name!r} is not the URDF's root (it moves with a joint or is offset from it); "
                f"the frames at the root are {fixed}",
            )
        return name

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls, path: str | os.PathLike[str], ee_frame: str = DEFAULT_EE_FRAME, base_frame: str | None = None
    ) -> RobotModel:
        """Load a fixed-base model from a URDF file.

        Parameters
        ----------
        path : str or PathLike
            URDF file.
        ee_frame : str
            Frame used as the end effector by the controllers.
        base_frame : str, optional
            Name of the base frame; by default (None or '') the URDF's root link. It must be the
            root link or a frame fixed to it at the identity (poses are computed in the root's frame).

        Raises
        ------
        ModelError
            If the file is missing or unreadable; :class:`FrameError` if ``ee_frame`` or
            ``base_frame`` is not usable (the message lists the frames).
        """
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ModelError(f"URDF file not found: {path!r}")
        try:
            text = Path(path).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ModelError(f"cannot read URDF {path!r}: {exc}") from exc
        return cls.from_urdf_text(text, ee_frame, base_frame, source=path)

    @classmethod
    def from_urdf_text(
        cls, text: str, ee_frame: str = DEFAULT_EE_FRAME, base_frame: str | None = None, source: str = ""
    ) -> RobotModel:
        """Build a fixed-base model from the text of a URDF (e.g. a ``/robot_description``).

        Parameters
        ----------
        text : str
            The URDF document.
        ee_frame, base_frame : str
            As for :meth:`from_urdf`.
        source : str
            Where the text came from, for messages and :attr:`urdf_path` (e.g. the topic).

        Raises
        ------
        ModelError
            If the text is not a URDF Pinocchio can read; :class:`FrameError` as for :meth:`from_urdf`.
        """
        origin = f" from {source}" if source else ""
        if not text.strip():
            raise ModelError(f"empty URDF text{origin}")
        try:
            pin_model = pin.buildModelFromXML(text)
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"cannot parse the URDF{origin}: {exc}") from exc
        return cls(pin_model, ee_frame, source, base_frame)

    @property
    def pinocchio_model(self) -> pin.Model:
        """The underlying ``pinocchio.Model`` (read it, do not modify it)."""
        return self._model

    def frame_id(self, name: str) -> int:
        """Pinocchio id of a frame; raises :class:`ModelError` if unknown."""
        if not self._model.existFrame(name):
            raise ModelError(f"unknown frame {name!r}")
        return int(self._model.getFrameId(name))

    def frame_names(self) -> list[str]:
        """Names of every frame of the model (links, joints, fixed frames)."""
        return [f.name for f in self._model.frames]

    # ------------------------------------------------------------------ validation
    def check_vector(self, x: object, name: str = "q") -> np.ndarray:
        """Return ``x`` as a finite float64 vector of length n.

        Raises
        ------
        ModelError
            On a wrong shape or a non-finite entry, naming ``name``.
        """
        try:
            arr = np.asarray(x, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ModelError(f"{name} is not a numeric vector: {exc}") from exc
        if arr.shape != (self.n,):
            raise ModelError(f"{name} must have shape ({self.n},), got {arr.shape}")
        # One dot product is non-finite iff an entry is (or an entry is beyond 1e154, no joint value).
        if not math.isfinite(float(arr @ arr)):
            raise ModelError(f"{name} has non-finite entries: {arr.tolist()}")
        return arr

    def _frame(self, frame: str | int | None) -> int:
        if frame is None:
            return self.ee_frame_id
        if isinstance(frame, str):
            return self.frame_id(frame)
        fid = int(frame)
        if not 0 <= fid < self._model.nframes:
            raise ModelError(f"frame id {fid} out of range")
        return fid

    # ------------------------------------------------------------------ single terms
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia M(q), (n, n) [kg·m²]."""
        q = self.check_vector(q, "q")
        return pin.crba(self._model, self._data, q).copy()

    def mass_matrix_inverse(self, q: np.ndarray) -> np.ndarray:
        """M(q)⁻¹, (n, n), computed in O(n²) by Pinocchio (no factorisation)."""
        q = self.check_vector(q, "q")
        return pin.computeMinverse(self._model, self._data, q).copy()

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, q̇), (n, n), in the factorisation with Ṁ = C + Cᵀ."""
        q = self.check_vector(q, "q")
        dq = self.check_vector(dq, "dq")
        return pin.computeCoriolisMatrix(self._model, self._data, q, dq).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque g(q), (n,) [Nm]."""
        q = self.check_vector(q, "q")
        return pin.computeGeneralizedGravity(self._model, self._data, q).copy()

    def nonlinear_effects(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, q̇) q̇ + g(q), (n,) [Nm]."""
        q = self.check_vector(q, "q")
        dq = self.check_vector(dq, "dq")
        return pin.nonLinearEffects(self._model, self._data, q, dq).copy()

    def n_term(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """n(q, q̇) = g(q) − C(q, q̇)ᵀ q̇ of the momentum observer (paper eq. 2), (n,) [Nm]."""
        q = self.check_vector(q, "q")
        dq = self.check_vector(dq, "dq")
        C = pin.computeCoriolisMatrix(self._model, self._data, q, dq)
        g = pin.computeGeneralizedGravity(self._model, self._data, q)
        return g - C.T @ dq  # eq. (2): n = g − Cᵀ q̇

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """τ = M q̈ + C q̇ + g (RNEA), (n,) [Nm]."""
        q = self.check_vector(q, "q")
        dq = self.check_vector(dq, "dq")
        ddq = self.check_vector(ddq, "ddq")
        return pin.rnea(self._model, self._data, q, dq, ddq).copy()

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ = M⁻¹ (τ − C q̇ − g) (ABA), (n,) [rad/s²]."""
        q = self.check_vector(q, "q")
        dq = self.check_vector(dq, "dq")
        tau = self.check_vector(tau, "tau")
        return pin.aba(self._model, self._data, q, dq, tau).copy()

    def frame_pose(self, q: np.ndarray, frame: str | int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pose of a frame in the base frame.

        Returns
        -------
        rotation : (3, 3) array
            Columns are the frame's axes in base axes.
        position : (3,) array
            Origin of the frame in the base frame [m].
        """
        q = self.check_vector(q, "q")
        fid = self._frame(frame)
        pin.forwardKinematics(self._model, self._data, q)
        placement = pin.updateFramePlacement(self._model, self._data, fid)
        return placement.rotation.copy(), placement.translation.copy()

    def jacobian(self, q: np.ndarray, frame: str | int | None = None) -> np.ndarray:
        """6×n Jacobian [v; ω] at the frame origin, base-aligned axes."""
        q = self.check_vector(q, "q")
        fid = self._frame(frame)
        return pin.computeFrameJacobian(self._model, self._data, q, fid, _WORLD_ALIGNED).copy()

    def jdot_qdot(self, q: np.ndarray, dq: np.ndarray, frame: str | int | None = None) -> np.ndarray:
        """J̇q̇ (classical acceleration at q̈ = 0) of a frame origin, (6,), base-aligned axes."""
        q = self.check_vector(q, "q")
        dq = self.check_vector(dq, "dq")
        fid = self._frame(frame)
        pin.forwardKinematics(self._model, self._data, q, dq, self._zeros)
        acc = pin.getFrameClassicalAcceleration(self._model, self._data, fid, _WORLD_ALIGNED)
        return np.array(acc.vector)

    def frame_velocity(self, q: np.ndarray, dq: np.ndarray, frame: str | int | None = None) -> np.ndarray:
        """Twist [v; ω] of a frame origin, (6,), base-aligned axes."""
        q = self.check_vector(q, "q")
        dq = self.check_vector(dq, "dq")
        fid = self._frame(frame)
        pin.forwardKinematics(self._model, self._data, q, dq)
        return np.array(pin.getFrameVelocity(self._model, self._data, fid, _WORLD_ALIGNED).vector)

    # ------------------------------------------------------------------ one pass for 1 kHz loops
    def compute(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        *,
        mass: bool = True,
        velocity_terms: bool = True,
        coriolis: bool = False,
        out: DynamicsTerms | None = None,
        check: bool = True,
    ) -> DynamicsTerms:
        """Evaluate every term a controller needs at (q, q̇) in one pass.

        One forward kinematics pass serves the pose, the Jacobian and J̇q̇; M⁻¹
        comes directly from Pinocchio's O(n²) algorithm, so nothing is factorised here.

        Parameters
        ----------
        q, dq : (n,) arrays
            Joint positions [rad] and velocities [rad/s].
        mass : bool
            Fill M (CRBA). M⁻¹, J and the pose are always filled.
        velocity_terms : bool
            Fill g, C q̇ and J̇q̇.
        coriolis : bool
            Also fill the matrix C (one more Pinocchio pass).
        out : DynamicsTerms, optional
            Buffers to fill; by default the model's own (overwritten by the next call).
        check : bool
            Validate shapes and finiteness (leave on unless the caller already did).

        Returns
        -------
        DynamicsTerms
            The filled buffers (``out`` or the model's own); its ``has_*`` flags say which
            optional terms are current.
        """
        if check:
            q = self.check_vector(q, "q")
            dq = self.check_vector(dq, "dq")
        t = self._terms if out is None else out
        model, data = self._model, self._data
        t.q[:] = q
        t.dq[:] = dq
        if mass:
            t.M[:] = pin.crba(model, data, q)
        t.M_inv[:] = pin.computeMinverse(model, data, q)
        fid = self.ee_frame_id
        if velocity_terms:
            t.g[:] = pin.computeGeneralizedGravity(model, data, q)
            # nonLinearEffects gives C q̇ + g; the velocity part follows by difference.
            np.subtract(pin.nonLinearEffects(model, data, q, dq), t.g, out=t.c)
            pin.forwardKinematics(model, data, q, dq, self._zeros)
            pin.computeJointJacobians(model, data)
            t.Jdot_qdot[:] = pin.getFrameClassicalAcceleration(model, data, fid, _WORLD_ALIGNED).vector
        else:
            pin.computeJointJacobians(model, data, q)
        if coriolis:
            t.C[:] = pin.computeCoriolisMatrix(model, data, q, dq)
        t.has_mass_matrix = mass
        t.has_velocity_terms = velocity_terms
        t.has_coriolis_matrix = coriolis
        placement = pin.updateFramePlacement(model, data, fid)
        t.position[:] = placement.translation
        t.rotation[:] = placement.rotation
        t.J[:] = pin.getFrameJacobian(model, data, fid, _WORLD_ALIGNED)
        return t
