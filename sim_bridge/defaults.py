"""Defaults of the simulated LWR that the schema and the world share (kept free of PyBullet imports)."""

from __future__ import annotations

__all__ = ["DEFAULT_Q0", "TYPICAL_FRICTION_SCALE"]

#: The paper's q0 of the simulation study (Sec. IV) [rad].
DEFAULT_Q0: tuple[float, ...] = (-0.44, 0.9, 0.68, -1.1, 0.2, -0.4, 1.6)
#: A representative ``friction_scale``: the LWR's joint-torque loop removes most of the drive
#: friction; about 5 % of the identified values (0.6 Nm Coulomb on joint 1) is left on the link side.
TYPICAL_FRICTION_SCALE = 0.05
