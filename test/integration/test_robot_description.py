"""The model from a latched ``/robot_description``, as robot_state_publisher offers it, over real DDS.

The description published is the renamed arm with a tool (``robot_models.renamed_urdf_text``) while the
nodes' ``urdf_path`` stays the package's LWR: a model with ``arm_*`` joints can only have come from the topic.
"""

from __future__ import annotations

import time
from typing import Any

import pytest
from geometry_msgs.msg import WrenchStamped
from helpers.ros import RosHarness, publish_robot_description
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message

from dcreact_ros.nodes.collision_monitor import CollisionMonitorNode
from dcreact_ros.nodes.momentum_observer import MomentumObserverNode
from dcreact_ros.robot_models import renamed_urdf_text
from dcreact_ros.ros.description import wait_for_robot_description
from dcreact_ros.schema import ParameterError

ARM_JOINTS = tuple(f"arm_joint_{i}" for i in range(1, 8))


def _overrides(params: dict[str, Any]) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in params.items()]


def _publish_description(ros: RosHarness, topic: str = "/robot_description") -> str:
    """Publish the renamed arm's URDF once, latched, as a node of the test."""
    text = renamed_urdf_text()
    publish_robot_description(ros, text, topic)
    return text


def test_the_observer_and_the_monitor_build_their_model_from_the_latched_description(ros: RosHarness) -> None:
    _publish_description(ros)  # before the nodes exist: they get it as late joiners
    params = {"robot_description_topic": "/robot_description", "ee_frame": "arm_tool_tip"}
    observer = ros.add(MomentumObserverNode(context=ros.context, parameter_overrides=_overrides(params)))
    assert observer.model.joint_names == ARM_JOINTS
    assert (observer.model.ee_frame, observer.model.base_frame) == ("arm_tool_tip", "arm_link_0")
    assert observer.model.urdf_path == "/robot_description"
    assert observer.params["urdf_path"] == ""  # the package's LWR file, not what was loaded
    # Its wrench is published in the loaded model's base frame.
    wrench = deserialize_message(observer._wrench_codec.encode(0, [0.0] * 3, [0.0] * 3), WrenchStamped)
    assert wrench.header.frame_id == "arm_link_0"
    monitor = ros.add(CollisionMonitorNode(context=ros.context, parameter_overrides=_overrides(params)))
    assert monitor.joint_names == ARM_JOINTS
    # Both went into the test's executor afterwards and still serve it (their local spin let them go).
    ros.spin_for(0.2)
    assert observer.executor is ros.executor and monitor.executor is ros.executor


def test_a_frame_the_description_lacks_names_the_parameter_and_the_frames(ros: RosHarness) -> None:
    _publish_description(ros)
    params = {"robot_description_topic": "/robot_description"}  # ee_frame stays lwr_flange: not on this arm
    with pytest.raises(ParameterError, match=r"^parameter 'ee_frame': .*no frame 'lwr_flange'; frames are .*arm_tool0"):
        MomentumObserverNode(context=ros.context, parameter_overrides=_overrides(params))


def test_no_description_in_time_is_a_clear_parameter_error(ros: RosHarness) -> None:
    params = {"robot_description_topic": "/no_description", "robot_description_timeout_s": 0.3}
    started = time.monotonic()
    message = r"^parameter 'robot_description_topic': no robot description on /no_description within 0.3 s"
    with pytest.raises(ParameterError, match=message):
        MomentumObserverNode(context=ros.context, parameter_overrides=_overrides(params))
    assert 0.3 <= time.monotonic() - started < 5.0


def test_a_node_already_in_an_executor_gets_the_description_through_a_helper(ros: RosHarness) -> None:
    """A lifecycle node configured from a service call is in its executor: it cannot be spun locally."""
    text = _publish_description(ros, "/description_b")
    node = ros.node("already_spinning")
    assert wait_for_robot_description(node, "/description_b", 5.0) == text
    assert node.executor is ros.executor
    assert "already_spinning_description" not in node.get_node_names()
