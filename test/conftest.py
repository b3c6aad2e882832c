"""Shared fixtures: the robot model, its URDF, the paper's configurations and a seeded RNG."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from ros_support import RosHarness, claim_domain

from dcreact_ros.core.model import RobotModel
from dcreact_ros.resources import urdf_path


@pytest.fixture(scope="session")
def urdf() -> str:
    return str(urdf_path())


@pytest.fixture(scope="session")
def model(urdf: str) -> RobotModel:
    return RobotModel.from_urdf(urdf)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20231001)


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A ROS domain id of this test's own, exported as ROS_DOMAIN_ID for subprocesses."""
    with claim_domain() as domain:
        yield domain


@pytest.fixture
def ros(ros_domain: int) -> Iterator[RosHarness]:
    """An rclpy context and executor on this test's own domain."""
    harness = RosHarness(ros_domain)
    try:
        yield harness
    finally:
        harness.shutdown()
