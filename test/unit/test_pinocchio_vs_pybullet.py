"""Pinocchio and PyBullet, both loading urdf/lwr4plus.urdf, compute the same dynamics."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest
from helpers.model import random_configuration, random_velocity
from numpy.testing import assert_allclose

from dcreact_ros.core.model import RobotModel

N_CONFIGS = 50
GRAVITY = 9.81


@pytest.fixture(scope="module")
def bullet(urdf: str) -> Iterator[tuple[int, int]]:
    client = p.connect(p.DIRECT)
    p.setGravity(0, 0, -GRAVITY, physicsClientId=client)
    body = p.loadURDF(urdf, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    yield client, body
    p.disconnect(client)


def _revolute(client: int, body: int) -> list[int]:
    return [
        j
        for j in range(p.getNumJoints(body, physicsClientId=client))
        if p.getJointInfo(body, j, physicsClientId=client)[2] == p.JOINT_REVOLUTE
    ]


def test_pybullet_reads_the_file_inertias(bullet: tuple[int, int], model: RobotModel) -> None:
    client, body = bullet
    joints = _revolute(client, body)
    assert [p.getJointInfo(body, j, physicsClientId=client)[1].decode() for j in joints] == list(model.joint_names)
    # No link got PyBullet's default 1 kg: every mass is the URDF's.
    masses = [p.getDynamicsInfo(body, j, physicsClientId=client)[0] for j in range(p.getNumJoints(body))]
    assert masses[:7] == pytest.approx(
        [4.1948152162, 4.2996847737, 3.658530333, 2.3846673548, 1.7035567183, 0.4000713156, 0.6501439811]
    )
    assert masses[7] == pytest.approx(1e-6)


def test_mass_matrix_and_gravity_agree(bullet: tuple[int, int], model: RobotModel) -> None:
    client, body = bullet
    assert model.pinocchio_model.gravity.linear == pytest.approx([0, 0, -GRAVITY])
    rng = np.random.default_rng(7)
    zeros = [0.0] * 7
    for _ in range(N_CONFIGS):
        q = random_configuration(model, rng, margin=0.0)
        M_pb = np.array(p.calculateMassMatrix(body, q.tolist(), physicsClientId=client))
        M_pin = model.mass_matrix(q)
        assert np.linalg.norm(M_pb - M_pin) <= 1e-8 * np.linalg.norm(M_pin)
        g_pb = np.array(p.calculateInverseDynamics(body, q.tolist(), zeros, zeros, physicsClientId=client))
        g_pin = model.gravity(q)
        assert np.linalg.norm(g_pb - g_pin) <= 1e-8 * np.linalg.norm(g_pin)


def test_inverse_dynamics_agree(bullet: tuple[int, int], model: RobotModel) -> None:
    client, body = bullet
    rng = np.random.default_rng(11)
    for _ in range(N_CONFIGS):
        q = random_configuration(model, rng, margin=0.0)
        dq = random_velocity(model, rng, fraction=1.0)
        ddq = rng.normal(scale=5.0, size=7)
        tau_pb = np.array(
            p.calculateInverseDynamics(body, q.tolist(), dq.tolist(), ddq.tolist(), physicsClientId=client)
        )
        tau_pin = model.inverse_dynamics(q, dq, ddq)
        assert_allclose(tau_pb, tau_pin, rtol=1e-8, atol=1e-8 * np.linalg.norm(tau_pin))
