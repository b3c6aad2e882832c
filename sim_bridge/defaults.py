"""Defaults of the simulated LWR that the schema and the world share (kept free of PyBullet imports)."""

from __future__ import annotations

__all__ = ["DEFAULT_Q0", "TYPICAL_FRICTION_SCALE", "step_ns"]

#: The paper's q0 of the simulation study (Sec. IV) [rad].
DEFAULT_Q0: tuple[float, ...] = (-0.44, 0.9, 0.68, -1.1, 0.2, -0.4, 1.6)
#: A representative ``friction_scale``: the LWR's joint-torque loop removes most of the drive
#: friction; about 5 % of the identified values (0.6 Nm Coulomb on joint 1) is left on the link side.
TYPICAL_FRICTION_SCALE = 0.05


def step_ns(dt_s: float) -> int:
    """A simulated step of ``dt_s`` [s] in integer ns, as :class:`~sim_bridge.world.LwrWorld` keeps it: every state's
    simulated time is a multiple of it. lwr_sim's ``dt_s`` is ``1 / rate_hz``; ``dcreact run``'s hold for a manual
    trigger, which has no world, computes the same from the run's ``rate_hz``."""
    return round(dt_s * 1e9)
