"""Flange motion of a recorded run through the robot model: pose, twist and acceleration over time.

The flange's linear and angular acceleration is

    [p̈; ω̇] = J(q) q̈ + J̇(q, q̇) q̇        (classical acceleration of the frame origin, base axes)

with q, q̇ as measured and q̈ estimated from q̇ by :func:`joint_acceleration`.
Pinocchio's forward kinematics with (q, q̇, q̈) gives exactly this sum (it is linear in
q̈), one pass per sample.

The q̈ estimate
---------------
The simulator (and the LWR's FRI torque mode) holds the torque computed from state k
over the period [t_k, t_k+1], so the forward difference (q̇_k+1 − q̇_k)/Δt is the
acceleration that sample k's command produced; on the PyBullet simulator it is the
model acceleration exactly (30.000 m/s² at the switch of a projected_exact reaction
with a_des,0 = 30). Differencing amplifies measurement noise, so it is averaged
over a centred window of ``window`` = 2m+1 periods (default 5: m = 2):

    q̈_k = (q̇_k+m+1 − q̇_k−m) / (t_k+m+1 − t_k−m)

i.e. the mean acceleration over [t_k−m, t_k+m+1] (time-weighted, so a missing sample
only widens the window), with the window cut at the ends of the record. It is
zero-phase about the mid-point t_k + Δt/2 of the period that sample k's command acts
over, which is where the forward difference belongs.

What it does, at 1 kHz with the default window of 5:

* a step of q̈ at t_s becomes a linear ramp of 5 samples, 20 %, 40 %, 60 %, 80 %,
  100 % at t_s − 2 ms … t_s + 2 ms: the onset is smeared over 4 ms, centred on the
  switch, so the paper's sharp onset at the trigger stays a sharp edge on any plot
  longer than ~50 ms;
* a pulse lasting at least 5 periods keeps its peak exactly (the a_des,0 plateau of a
  retreat at 30 m/s² lasts ~7 ms), a shorter one of p periods peaks at p/5 of its height;
* the gain at frequency f is |sin(π f w Δt) / (w sin(π f Δt))|: 0.90 at 50 Hz, −3 dB at
  90 Hz, zero at 200 Hz and 0.2 at the 500 Hz Nyquist rate, so the sample-to-sample
  (1 kHz) quantisation noise of a differenced velocity drops five-fold while the
  oscillations the paper discusses (tens of Hz) pass;
* white noise of standard deviation σ on q̇ gives √2 σ / (w Δt) on q̈ instead of √2 σ / Δt.

``window=1`` is the plain forward difference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from dcreact_ros.core.model import RobotModel

__all__ = [
    "DEFAULT_WINDOW",
    "FlangeKinematics",
    "flange_kinematics",
    "joint_acceleration",
    "rotation_angle",
]

#: Default averaging window of the q̈ estimate [sampling periods].
DEFAULT_WINDOW = 5

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def joint_acceleration(t: np.ndarray, dq: np.ndarray, window: int = DEFAULT_WINDOW) -> np.ndarray:
    """Estimate q̈ at each sample from the measured q̇ (see the module docstring).

    Parameters
    ----------
    t : (N,) array
        Sample times [s], strictly increasing.
    dq : (N, n) array
        Joint velocities [rad/s].
    window : int
        Odd number of sampling periods averaged (≥ 1); 1 = forward difference.

    Returns
    -------
    (N, n) array
        q̈ [rad/s²]; zeros when N < 2.
    """
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be a positive odd number of samples, got {window}")
    t = np.asarray(t, dtype=float)
    dq = np.asarray(dq, dtype=float)
    N = t.size
    if N < 2:
        return np.zeros_like(dq)
    m = window // 2
    k = np.arange(N)
    hi = np.minimum(k + m + 1, N - 1)
    lo = np.maximum(k - m, 0)
    lo = np.where(hi == lo, hi - 1, lo)  # the last sample with window 1: backward difference
    return (dq[hi] - dq[lo]) / (t[hi] - t[lo])[:, None]


def rotation_angle(R_ref: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Angle of the rotation from ``R_ref`` to each ``R`` [rad], in [0, π].

    Computed as atan2(‖vee(Rₑ − Rₑᵀ)‖ / 2, (tr Rₑ − 1) / 2) with Rₑ = R_refᵀ R, which
    stays accurate for small angles (arccos of the trace alone loses half the digits).

    Parameters
    ----------
    R_ref : (3, 3) array
        Reference orientation.
    R : (N, 3, 3) array
        Orientations, same base axes.
    """
    rel = np.einsum("ji,njk->nik", R_ref, R)
    skew = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0], rel[:, 1, 0] - rel[:, 0, 1]], axis=1)
    sin = 0.5 * np.linalg.norm(skew, axis=1)
    cos = 0.5 * (np.trace(rel, axis1=1, axis2=2) - 1.0)
    return np.arctan2(sin, cos)


@dataclass
class FlangeKinematics:
    """Motion of one frame of the arm at every sample; vectors in base (``lwr_link_0``) axes.

    Attributes
    ----------
    frame : str
        The frame (``lwr_flange`` by default).
    t : (N,) array
        Sample times [s].
    position : (N, 3) array
        Frame origin [m].
    rotation : (N, 3, 3) array
        Orientation; columns are the frame's axes.
    velocity : (N, 3) array
        Linear velocity of the origin, J_v q̇ [m/s].
    angular_velocity : (N, 3) array
        ω = J_ω q̇ [rad/s].
    acceleration : (N, 3) array
        Classical linear acceleration of the origin, J_v q̈ + (J̇q̇)_v [m/s²].
    angular_acceleration : (N, 3) array
        ω̇ = J_ω q̈ + (J̇q̇)_ω [rad/s²].
    ddq : (N, n) array
        The q̈ estimate used [rad/s²].
    window : int
        Its averaging window [samples].
    """

    frame: str
    t: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    acceleration: np.ndarray
    angular_acceleration: np.ndarray
    ddq: np.ndarray
    window: int


def flange_kinematics(
    model: RobotModel,
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    *,
    window: int = DEFAULT_WINDOW,
    ddq: np.ndarray | None = None,
    frame: str | None = None,
) -> FlangeKinematics:
    """Pose, twist and acceleration of a frame at every sample.

    Parameters
    ----------
    model : RobotModel
        The arm; q and q̇ columns in its joint order.
    t : (N,) array
        Sample times [s].
    q, dq : (N, n) arrays
        Joint positions [rad] and velocities [rad/s].
    window : int
        Averaging window of the q̈ estimate (:func:`joint_acceleration`) [samples].
    ddq : (N, n) array, optional
        Use these joint accelerations instead of the estimate [rad/s²] (e.g. the exact
        ones of a synthetic trajectory).
    frame : str, optional
        Frame to follow; the model's end effector (``lwr_flange``) by default.

    Returns
    -------
    FlangeKinematics
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    N = t.size
    if q.shape != (N, model.n) or dq.shape != (N, model.n):
        raise ValueError(f"q and dq must have shape {(N, model.n)}, got {q.shape} and {dq.shape}")
    acc_joint = joint_acceleration(t, dq, window) if ddq is None else np.asarray(ddq, dtype=float)
    if acc_joint.shape != (N, model.n):
        raise ValueError(f"ddq must have shape {(N, model.n)}, got {acc_joint.shape}")
    name = frame or model.ee_frame
    fid = model.frame_id(name)
    pin_model = model.pinocchio_model
    data = pin_model.createData()  # our own, so that the model's buffers are left alone
    position = np.empty((N, 3))
    rotation = np.empty((N, 3, 3))
    twist = np.empty((N, 6))
    accel = np.empty((N, 6))
    for k in range(N):
        # One pass with (q, q̇, q̈): the classical frame acceleration is then J q̈ + J̇q̇ exactly.
        pin.forwardKinematics(pin_model, data, q[k], dq[k], acc_joint[k])
        placement = pin.updateFramePlacement(pin_model, data, fid)
        position[k] = placement.translation
        rotation[k] = placement.rotation
        twist[k] = pin.getFrameVelocity(pin_model, data, fid, _WORLD_ALIGNED).vector
        accel[k] = pin.getFrameClassicalAcceleration(pin_model, data, fid, _WORLD_ALIGNED).vector
    return FlangeKinematics(
        frame=name,
        t=t,
        position=position,
        rotation=rotation,
        velocity=twist[:, :3],
        angular_velocity=twist[:, 3:],
        acceleration=accel[:, :3],
        angular_acceleration=accel[:, 3:],
        ddq=acc_joint,
        window=window,
    )
