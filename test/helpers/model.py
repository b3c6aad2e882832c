"""Helpers shared by the tests (import as ``from helpers.model import ...``)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from dcreact_ros.core.model import RobotModel

#: The LWR's joints in URDF order (the interface's names).
JOINTS: tuple[str, ...] = tuple(f"lwr_joint_{i}" for i in range(1, 8))

# The paper's configurations (Sec. IV and Sec. V).
Q0_SIM = np.array([-0.44, 0.9, 0.68, -1.1, 0.2, -0.4, 1.6])
Q0_EXP = np.array([-0.2, 0.9, -0.21, -1.1, 0.20, 1.14, 0.0])


def random_configuration(model: RobotModel, rng: np.random.Generator, margin: float = 0.05) -> np.ndarray:
    """A configuration uniformly inside the joint limits, ``margin`` rad away from them."""
    return rng.uniform(model.position_lower + margin, model.position_upper - margin)


def random_velocity(model: RobotModel, rng: np.random.Generator, fraction: float = 0.5) -> np.ndarray:
    """A joint velocity within ``fraction`` of the speed limits."""
    return rng.uniform(-fraction, fraction, model.n) * model.velocity_limit


def rollout(
    model: RobotModel,
    q0: np.ndarray,
    command: Callable[[float, np.ndarray, np.ndarray], np.ndarray | None],
    duration: float,
    dt: float = 1e-3,
    substeps: int = 4,
    tau_ext: Callable[[float, np.ndarray, np.ndarray], np.ndarray] | None = None,
    dq0: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Closed loop of a 1 kHz torque controller on the rigid-body model (Pinocchio ABA, RK4).

    Like the hardware, the command and the gravity compensation g(q_k) are held over each
    control step (zero-order hold) while the dynamics are integrated with ``substeps`` RK4
    steps. ``command(t, q, dq)`` returns the torque on top of gravity compensation (``None``
    = zero). Returns samples at the start of every step: t, q, dq, the applied torque over
    the step (gravity included) and τ_ext.
    """
    pin_model = model.pinocchio_model
    data = pin_model.createData()
    steps = round(duration / dt)
    h = dt / substeps
    q = np.array(q0, dtype=float)
    dq = np.zeros(model.n) if dq0 is None else np.array(dq0, dtype=float)
    out = {k: np.zeros((steps, model.n)) for k in ("q", "dq", "tau_applied", "tau_ext")}
    out["t"] = np.arange(steps) * dt
    for k in range(steps):
        t = k * dt
        tau_cmd = command(t, q, dq)
        applied = pin.computeGeneralizedGravity(pin_model, data, q).copy()
        if tau_cmd is not None:
            applied += tau_cmd
        ext = np.zeros(model.n) if tau_ext is None else np.asarray(tau_ext(t, q, dq), float)
        out["q"][k], out["dq"][k], out["tau_applied"][k], out["tau_ext"][k] = q, dq, applied, ext
        total = applied + ext

        def f(qq: np.ndarray, vv: np.ndarray, total: np.ndarray = total) -> tuple[np.ndarray, np.ndarray]:
            return vv, pin.aba(pin_model, data, qq, vv, total).copy()

        for _ in range(substeps):
            k1q, k1v = f(q, dq)
            k2q, k2v = f(q + 0.5 * h * k1q, dq + 0.5 * h * k1v)
            k3q, k3v = f(q + 0.5 * h * k2q, dq + 0.5 * h * k2v)
            k4q, k4v = f(q + h * k3q, dq + h * k3v)
            q = q + h / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
            dq = dq + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return out
