"""Helpers shared by the tests (import as ``from support import ...``)."""

from __future__ import annotations

import numpy as np

from dcreact_ros.core.model import RobotModel

# The paper's configurations (Sec. IV and Sec. V).
Q0_SIM = np.array([-0.44, 0.9, 0.68, -1.1, 0.2, -0.4, 1.6])
Q0_EXP = np.array([-0.2, 0.9, -0.21, -1.1, 0.20, 1.14, 0.0])


def random_configuration(model: RobotModel, rng: np.random.Generator, margin: float = 0.05) -> np.ndarray:
    """A configuration uniformly inside the joint limits, ``margin`` rad away from them."""
    return rng.uniform(model.position_lower + margin, model.position_upper - margin)


def random_velocity(model: RobotModel, rng: np.random.Generator, fraction: float = 0.5) -> np.ndarray:
    """A joint velocity within ``fraction`` of the speed limits."""
    return rng.uniform(-fraction, fraction, model.n) * model.velocity_limit
