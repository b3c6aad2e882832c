"""Shared fixtures (the robot model, its URDF, a seeded RNG, a ROS domain per test) and the layer markers.

Every test is marked with its layer from its directory: ``unit`` (test/unit: no DDS), ``integration``
(test/integration: nodes over real DDS) or ``system`` (test/system: whole-suite scenarios).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from helpers.ros import RosHarness, claim_domain

from dcreact_ros.core.model import RobotModel
from dcreact_ros.resources import urdf_path

LAYERS = ("unit", "integration", "system")
_TEST_ROOT = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        layer = Path(item.fspath).resolve().relative_to(_TEST_ROOT).parts[0]
        if layer not in LAYERS:
            raise pytest.UsageError(f"{item.nodeid}: every test lives in one of test/{{{','.join(LAYERS)}}}")
        item.add_marker(getattr(pytest.mark, layer))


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


@pytest.fixture
def lab(tmp_path):
    """Two network namespaces joined by veth, like two hosts (skipped, with the reason, where they cannot be made)."""
    from helpers.reliability import NetnsLab, netns_unavailable_reason

    reason = netns_unavailable_reason()
    if reason is not None:
        pytest.skip(f"network namespaces cannot be created here: {reason}")
    netns_lab = NetnsLab(tmp_path).up()
    try:
        yield netns_lab
    finally:
        netns_lab.down()
