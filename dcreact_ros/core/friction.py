"""The LWR IV+ joint friction identified by Jubien, Gautier and Janot 2014 (fact sheet §3.4), ROS-free.

Coulomb Fs [Nm] and viscous Fv [Nm·s/rad] per joint, motor side. The LWR's joint-torque loop removes
most of it; what is left on the link side is a fraction of these values (lwr_sim's ``friction_scale``).
"""

from __future__ import annotations

__all__ = ["JUBIEN_COULOMB_NM", "JUBIEN_VISCOUS_NMS"]

#: Coulomb friction Fs per joint [Nm].
JUBIEN_COULOMB_NM: tuple[float, ...] = (11.9, 11.5, 8.98, 8.35, 8.31, 4.72, 6.04)
#: Viscous friction Fv per joint [Nm·s/rad].
JUBIEN_VISCOUS_NMS: tuple[float, ...] = (14.4, 15.3, 6.55, 11.0, 4.29, 2.26, 1.6)
