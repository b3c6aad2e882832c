"""Fixtures of the unit layer."""

from __future__ import annotations

import pytest
from helpers.bags import SyntheticRun, synthetic_run

from dcreact_ros.core.model import RobotModel


@pytest.fixture(scope="session")
def synthetic(model: RobotModel) -> SyntheticRun:
    """The synthetic projected_exact run of helpers.bags (integrated once; the tests only read it)."""
    return synthetic_run(model)
