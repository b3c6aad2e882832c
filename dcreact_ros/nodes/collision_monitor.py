"""``collision_monitor``: |r_j| > r_limit,j → a latched collision state and one event per detection.

* subscribes ``/observer/external_torque`` (the residual r);
* publishes ``/collision/detected`` (std_msgs/Bool, latched: TRANSIENT_LOCAL, published on
  every change, with a DDS liveliness lease that the node asserts from its executor every
  ``LIVELINESS_ASSERT_S``, so that readers notice a dead or hung monitor) and
  ``/collision/event`` (JointState: stamp = detection time, ``name`` = the joints over their
  limit, ``effort`` = their residuals);
* ``~/reset`` (std_srvs/Trigger) clears the latch;
* ``~/propose_thresholds`` (std_srvs/Trigger) answers, as JSON in the message, per-joint limits
  proposed from the residuals seen since start-up or the last reset while no collision was
  latched: ``proposal_factor`` × max |r_j| (never below ``proposal_minimum``).

In the composed executable (:mod:`dcreact_ros.nodes.reaction_stack`) the residuals come from the observer in
the same process (``subscribe_residuals=False``) through :meth:`CollisionMonitorNode.on_residual`, and every
value published on ``/collision/detected`` goes to the :attr:`~CollisionMonitorNode.detection_listeners` in the
process as well.

A thin node over :class:`dcreact_ros.core.detection.CollisionDetector` (schema in
:mod:`dcreact_ros.nodes.collision_monitor_params`); the state gate drops invalid residuals, older
stamps and repeats.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import LivelinessPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from dcreact_ros.core.detection import CollisionDetector
from dcreact_ros.gate import StateGate
from dcreact_ros.joint_state import RejectCounter
from dcreact_ros.nodes.collision_monitor_params import SCHEMA, detector_config
from dcreact_ros.ros.diagnostics import DiagnosticsPublisher
from dcreact_ros.ros.io import CONTROL_QOS, LATCHED_QOS, JointStateWriter, heartbeat_qos, log_throttled
from dcreact_ros.ros.node_runner import run_node
from dcreact_ros.ros.params import ParameterSet, destroyed_if_init_fails, model_from_parameters

__all__ = ["NODE_NAME", "CollisionMonitorNode", "main"]

NODE_NAME = "collision_monitor"
#: Period of the liveliness assertions on /collision/detected [s, wall time]; the lease is HEARTBEAT_LEASE_S.
LIVELINESS_ASSERT_S = 0.05


class CollisionMonitorNode(Node):
    """Thin node over :class:`dcreact_ros.core.detection.CollisionDetector`.

    Parameters
    ----------
    subscribe_residuals : bool
        Subscribe ``/observer/external_torque`` (default); False: the residuals come through :meth:`on_residual`.
    **kwargs
        rclpy Node's keyword arguments.
    """

    @destroyed_if_init_fails
    def __init__(self, *, subscribe_residuals: bool = True, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.params = ParameterSet(self, SCHEMA)
        self.detector = CollisionDetector(detector_config(self.params.as_dict()))
        self.params.on_change(self._on_params)
        #: The URDF's actuated joints, the order of the residuals.
        self.joint_names = model_from_parameters(self.params, self).joint_names
        self.gate = StateGate(self.joint_names, ("effort",))
        self.events = 0
        #: Called with every message published on /collision/detected (std_msgs/Bool), after its publication.
        self.detection_listeners: list[Callable[[Bool], None]] = []
        # MANUAL_BY_TOPIC, asserted by a timer of this node: with AUTOMATIC liveliness Fast DDS lets the lease of
        # a reader in the same process (one participant: composed nodes, in-process tests) expire although the
        # writer lives, and the controller faults for nothing; a manual assertion also tells a hung executor.
        detected_qos = heartbeat_qos(LATCHED_QOS)
        detected_qos.liveliness = LivelinessPolicy.MANUAL_BY_TOPIC
        self._pub_detected = self.create_publisher(Bool, "collision/detected", detected_qos)
        self.create_timer(
            LIVELINESS_ASSERT_S, self._pub_detected.assert_liveliness, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._pub_event = self.create_publisher(JointState, "collision/event", CONTROL_QOS)
        if subscribe_residuals:
            self.create_subscription(JointState, "observer/external_torque", self.on_residual, CONTROL_QOS, raw=True)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(Trigger, "~/propose_thresholds", self._on_propose)
        self._diagnostics = DiagnosticsPublisher(self, self._status, self.params["diagnostics_rate_hz"])
        self._publish_detected(False)
        self.get_logger().info(f"thresholds {np.asarray(self.params['thresholds']).tolist()} Nm")

    @property
    def rejects(self) -> RejectCounter:
        return self.gate.rejects

    def _on_params(self, changes: dict[str, Any], values: dict[str, Any]) -> None:
        self.detector.reconfigure(detector_config(values))

    def on_residual(self, data: bytes) -> None:
        """One residual (serialized JointState): the node's subscription's callback, or the observer's in
        reaction_stack."""
        sample = self.gate.admit(data)
        if sample is None:
            log_throttled(
                self.get_logger(),
                "warning",
                "rejected_residual",
                lambda: f"rejected a residual ({self.gate.last_reason}); rejected so far: {self.rejects.summary()}",
            )
            return
        if sample.repeat:
            return
        event = self.detector.update(sample.fields["effort"], sample.stamp_ns * 1e-9)
        if event is None:
            return
        self.events += 1
        names = [self.joint_names[j] for j in event.joints]
        self._pub_event.publish(JointStateWriter(names).serialize(sample.stamp_ns, effort=event.residuals))
        self._publish_detected(True)
        self.get_logger().warning(
            f"collision at t = {event.time:.4f} s: "
            + ", ".join(
                f"{n} r = {v:+.2f} Nm (limit {t:.2f})"
                for n, v, t in zip(names, event.residuals, event.thresholds, strict=True)
            )
        )

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was_latched = self.detector.latched
        self.detector.reset()
        self.gate.forget_stamp()
        self._publish_detected(False)
        response.success = True
        response.message = "collision latch cleared" if was_latched else "no collision was latched"
        self.get_logger().info(response.message)
        return response

    def _publish_detected(self, detected: bool) -> None:
        msg = Bool(data=detected)
        self._pub_detected.publish(msg)
        for listener in self.detection_listeners:
            listener(msg)

    def _on_propose(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        detector = self.detector
        try:
            proposal = detector.propose()
        except ValueError as exc:
            response.success = False
            response.message = str(exc)
            return response
        response.success = True
        response.message = json.dumps(
            {
                "thresholds": [round(float(v), 4) for v in proposal],
                "noise_floor": [round(float(v), 5) for v in detector.noise_floor],
                "factor": detector.config.proposal_factor,
                "samples": detector.quiet_samples,
            }
        )
        return response

    def _status(self) -> tuple[bytes, str, dict[str, object]]:
        latched = self.detector.latched
        return (
            DiagnosticStatus.WARN if latched else DiagnosticStatus.OK,
            "collision latched" if latched else "monitoring",
            {
                "events": self.events,
                "rejected": self.rejects.total,
                "rejected_by_reason": self.rejects.summary(),
                "thresholds": json.dumps([float(v) for v in self.detector.thresholds]),
            },
        )


def main(args: Sequence[str] | None = None) -> int:
    return run_node(CollisionMonitorNode, NODE_NAME, args)
