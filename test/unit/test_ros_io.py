"""The ROS adapters' pure helpers (no DDS): the pose of an impedance target, throttled logging."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from geometry_msgs.msg import PoseStamped

from dcreact_ros.ros import io as ros_io
from dcreact_ros.ros.io import log_throttled, pose_in_frame


def _pose(frame: str, position: list[float], quat_xyzw: list[float]) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = position
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = quat_xyzw
    return msg


def test_the_rotation_is_pinocchios_for_any_quaternion_scale(rng: np.random.Generator) -> None:
    for _ in range(50):
        quat = rng.normal(size=4)
        scale = float(rng.uniform(0.01, 100.0))
        position, rotation = pose_in_frame(_pose("base", [0.1, -0.2, 0.3], list(quat * scale)), "base")
        unit = quat / np.linalg.norm(quat)
        expected = pin.Quaternion(unit[3], unit[0], unit[1], unit[2]).toRotationMatrix()
        np.testing.assert_allclose(rotation, expected, atol=1e-12)
        np.testing.assert_array_equal(position, [0.1, -0.2, 0.3])


def test_an_empty_frame_is_the_base_and_bad_poses_are_refused() -> None:
    pose_in_frame(_pose("", [0, 0, 0], [0, 0, 0, 1]), "base")
    with pytest.raises(ValueError, match="frame must be base"):
        pose_in_frame(_pose("tool", [0, 0, 0], [0, 0, 0, 1]), "base")
    for position, quat in (([0, 0, 0], [0, 0, 0, 0]), ([np.nan, 0, 0], [0, 0, 0, 1]), ([0, 0, 0], [np.inf, 0, 0, 1])):
        with pytest.raises(ValueError, match="finite"):
            pose_in_frame(_pose("base", position, quat), "base")


class _Logger:
    def __init__(self, name: str) -> None:
        self.name = name
        self.lines: list[str] = []

    def warning(self, text: str) -> None:
        self.lines.append(text)


def test_a_throttled_site_logs_once_per_period_and_formats_only_what_it_logs(monkeypatch: pytest.MonkeyPatch) -> None:
    now = [100.0]
    monkeypatch.setattr(ros_io.time, "monotonic", lambda: now[0])
    logger, other = _Logger("node_a"), _Logger("node_b")
    formatted = []

    def text() -> str:
        formatted.append(now[0])
        return f"at {now[0]}"

    for step in range(25):  # 0.1 s apart: 2.5 s
        now[0] = 100.0 + 0.1 * step
        log_throttled(logger, "warning", "site", text)
        log_throttled(other, "warning", "site", "plain")
    assert logger.lines == ["at 100.0", "at 101.0", "at 102.0"]
    assert formatted == [100.0, 101.0, 102.0]  # the callable only when it logged
    assert other.lines == ["plain"] * 3  # another logger (node) has its own period
    assert log_throttled(logger, "warning", "another_site", "x")  # and so has another site
