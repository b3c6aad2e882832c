"""The robot's URDF from a latched ``/robot_description`` (std_msgs/String), as robot_state_publisher offers it.

robot_state_publisher publishes the description once, RELIABLE + TRANSIENT_LOCAL with depth 1, so a
reader with the same policies gets it whenever it joins. A node that builds its model from it waits
for it while it is constructed (or configured): :func:`wait_for_robot_description` spins the node in an
executor of its own until the text arrives or the time is up. A lifecycle node configured through
``~/change_state`` waits inside that service call, so its executor serves nothing else meanwhile (up to
``robot_description_timeout_s``); with the description already published, as robot_state_publisher
does before anything else, that wait is one DDS match.
"""

from __future__ import annotations

import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

from dcreact_ros.ros.io import LATCHED_QOS
from dcreact_ros.schema import ParameterError

__all__ = ["DESCRIPTION_QOS", "wait_for_robot_description"]

#: robot_state_publisher's policies for ``/robot_description`` (our latched topics' too): RELIABLE,
#: TRANSIENT_LOCAL, depth 1: the last description, to late joiners as well.
DESCRIPTION_QOS = LATCHED_QOS

#: Longest single wait of the local spin [s]: the deadline is checked at least this often.
_SPIN_STEP_S = 0.05


def wait_for_robot_description(node: Node, topic: str, timeout_s: float) -> str:
    """Wait for the URDF on a latched description topic and return it.

    The node subscribes to ``topic`` (std_msgs/String, :data:`DESCRIPTION_QOS`) and is spun in an
    executor of its own until a message arrives; the subscription is destroyed afterwards. A node that is
    already in an executor (a lifecycle node configured from a service call, say) cannot be spun here:
    a helper node in its context, ``<name>_description``, subscribes in its place.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that needs the description.
    topic : str
        The topic, e.g. ``/robot_description`` (resolved by ``node``: its namespace and remaps).
    timeout_s : float
        How long to wait [s, wall time], > 0.

    Returns
    -------
    str
        The URDF text (the newest message's ``data``).

    Raises
    ------
    ParameterError
        Naming ``robot_description_topic``, if nothing (or only an empty text) arrived in time.
    """
    # Resolved by the node itself (its namespace and remaps), whichever node then reads it.
    topic = node.resolve_topic_name(topic)
    if node.executor is None:
        reader = node
    else:
        reader = Node(
            f"{node.get_name()}_description",
            namespace=node.get_namespace(),
            context=node.context,
            use_global_arguments=False,  # a __node:= remap of the process must not rename it too
        )
    received: list[str] = []
    subscription = reader.create_subscription(String, topic, lambda msg: received.append(msg.data), DESCRIPTION_QOS)
    resolved = subscription.topic_name
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(reader)
    deadline = time.monotonic() + timeout_s
    try:
        while not (received and received[-1].strip()) and node.context.ok():
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            executor.spin_once(timeout_sec=min(_SPIN_STEP_S, remaining))
    finally:
        reader.executor = None  # out of the local executor, free for the node's own
        executor.shutdown(timeout_sec=0.0)
        reader.destroy_subscription(subscription)
        if reader is not node:
            reader.destroy_node()
    if not (received and received[-1].strip()):
        what = "only an empty description" if received else "no robot description"
        raise ParameterError(
            f"parameter 'robot_description_topic': {what} on {resolved} within {timeout_s:g} s "
            "(it is published latched by robot_state_publisher; is it running, on this ROS domain?)"
        )
    return received[-1]
