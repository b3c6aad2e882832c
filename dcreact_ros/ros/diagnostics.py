"""Low-rate status of a node on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray)."""

from __future__ import annotations

from collections.abc import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from dcreact_ros.joint_state import encode_diagnostic_array
from dcreact_ros.ros.io import CONTROL_QOS

__all__ = ["DiagnosticsPublisher"]

HARDWARE_ID = "lwr4plus"


class DiagnosticsPublisher:
    """Publishes one status (name = the node's name) at ``rate_hz`` of wall time.

    Parameters
    ----------
    node : Node
        The publishing node.
    values : callable
        Returns ``(level, message, key/values)``; level is a DiagnosticStatus level byte.
    rate_hz : float
        Publication rate [Hz, wall clock]; the timer runs even while simulated time stands still.
    hardware_id : str
        The status's ``hardware_id``.
    """

    def __init__(
        self,
        node: Node,
        values: Callable[[], tuple[bytes, str, Mapping[str, object]]],
        rate_hz: float,
        hardware_id: str = HARDWARE_ID,
    ) -> None:
        self._node = node
        self._values = values
        self._hardware_id = hardware_id
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", CONTROL_QOS)
        self._timer = node.create_timer(1.0 / rate_hz, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self) -> None:
        """The status now (the timer's, and a node's own on a change it reports at once)."""
        level, message, values = self._values()
        params = getattr(self._node, "params", None)
        if params is not None and hasattr(params, "refused"):
            values = {**values, "refused_parameter_changes": params.refused}
        # Serialized here: as rclpy message objects a status cost the node's loop 300 to 500 µs (BENCHMARKS.md).
        pairs = ((str(k), str(v)) for k, v in values.items())
        stamp_ns = self._node.get_clock().now().nanoseconds
        name = self._node.get_name()
        self._pub.publish(encode_diagnostic_array(stamp_ns, level, name, message, self._hardware_id, pairs))
