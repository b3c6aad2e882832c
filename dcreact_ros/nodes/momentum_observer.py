"""``momentum_observer``: the residual r ≈ τ_ext (paper eq. 2) and the flange wrench, from /joint_states.

* subscribes ``/joint_states`` (q, q̇ and the applied torque over the step that ended at the stamp);
* publishes ``/observer/external_torque`` (JointState, ``effort`` = r [Nm], stamped like the state)
  and ``/observer/external_wrench`` (WrenchStamped at the ``ee_frame`` origin, ``base_frame``
  axes, from r with a damped pseudo-inverse of Jᵀ);
* ``~/reset`` (std_srvs/Trigger) re-seeds the observer.

In the composed executable (:mod:`dcreact_ros.nodes.reaction_stack`) the states come from that process's
own subscription (``subscribe_states=False``) through :meth:`MomentumObserverNode.on_state`, and each residual
goes to the :attr:`~MomentumObserverNode.residual_listeners` in the process as well as onto DDS.

A thin node over :class:`dcreact_ros.core.observer.MomentumObserver` (schema in
:mod:`dcreact_ros.nodes.momentum_observer_params`): the state gate drops invalid states, older
stamps and repeats (a repeated state gets the last residual again: the observer is alive); the core
re-seeds on a gap longer than ``reseed_gap_s`` and drops a state whose values it cannot use.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from dcreact_ros.core.observer import MomentumObserver
from dcreact_ros.gate import NewestOutputs, StateGate
from dcreact_ros.joint_state import RejectCounter, WrenchStampedCodec
from dcreact_ros.nodes.momentum_observer_params import BATCH_SPAN_STATES, SCHEMA, observer_config
from dcreact_ros.ros.diagnostics import DiagnosticsPublisher
from dcreact_ros.ros.executor import BatchCallback
from dcreact_ros.ros.io import CONTROL_QOS, JointStateWriter, heartbeat_qos, log_throttled
from dcreact_ros.ros.node_runner import run_node
from dcreact_ros.ros.params import ParameterSet, destroyed_if_init_fails, model_from_parameters

__all__ = ["NODE_NAME", "MomentumObserverNode", "main"]

NODE_NAME = "momentum_observer"


class MomentumObserverNode(Node):
    """Thin node over :class:`dcreact_ros.core.observer.MomentumObserver`.

    Parameters
    ----------
    subscribe_states : bool
        Subscribe ``/joint_states`` (default); False: the states come through :meth:`on_state` only.
    **kwargs
        rclpy Node's keyword arguments.
    """

    @destroyed_if_init_fails
    def __init__(self, *, subscribe_states: bool = True, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.params = ParameterSet(self, SCHEMA)
        P = self.params
        self.model = model_from_parameters(P, self)  # the URDF file, or the text on robot_description_topic
        self.params.attach_model(self.model)
        self.observer = MomentumObserver(self.model, observer_config(P.as_dict()))
        self.params.on_change(self._on_params)
        self.gate = StateGate(self.model.joint_names, ("position", "velocity", "effort"))
        self.published = 0
        self._last_residual: bytes | None = None
        #: Called with every residual published (serialized JointState), after its publication.
        self.residual_listeners: list[Callable[[bytes], None]] = []
        self._torque_writer = JointStateWriter(self.model.joint_names)
        self._wrench_codec = WrenchStampedCodec(self.model.base_frame)
        self._pub_torque = self.create_publisher(JointState, "observer/external_torque", heartbeat_qos(CONTROL_QOS))
        self._pub_wrench = self.create_publisher(WrenchStamped, "observer/external_wrench", CONTROL_QOS)
        limit = P["max_residuals_per_batch"]
        self._newest = NewestOutputs(limit, BATCH_SPAN_STATES) if limit else None
        if subscribe_states:
            on_states = BatchCallback(self.on_state, self.end_of_batch)
            self.create_subscription(JointState, "joint_states", on_states, CONTROL_QOS, raw=True)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._diagnostics = DiagnosticsPublisher(self, self._status, P["diagnostics_rate_hz"])
        self.get_logger().info(f"observing {self.model.n} joints with K_o = {np.asarray(P['gains']).tolist()} 1/s")

    @property
    def rejects(self) -> RejectCounter:
        return self.gate.rejects

    @property
    def reseeds(self) -> int:
        return self.observer.reseeds

    @property
    def repeated_states(self) -> int:
        return self.gate.repeats

    def _on_params(self, changes: dict[str, Any], values: dict[str, Any]) -> None:
        # New gains apply to the residual dynamics from the next sample on; p(0) and r are kept.
        self.observer.reconfigure(observer_config(values))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.observer.reset()
        self.gate.forget_stamp()
        response.success = True
        response.message = "observer re-seeds from the next state"
        self.get_logger().info(response.message)
        return response

    def on_state(self, data: bytes) -> None:
        """One state (serialized JointState): the node's subscription's callback, or reaction_stack's."""
        sample = self.gate.admit(data)
        if sample is None:
            log_throttled(
                self.get_logger(),
                "warning",
                "rejected_state",
                lambda: f"rejected /joint_states ({self.gate.last_reason}); rejected so far: {self.rejects.summary()}",
            )
            return
        if sample.repeat:
            # The simulator re-publishes a state while it waits to start: nothing to integrate, the same answer.
            if self._last_residual is not None:
                self._publish_residual(self._last_residual)
            return
        fields = sample.fields
        q = fields["position"]
        reseeds = self.observer.reseeds
        try:
            r = self.observer.observe(sample.stamp_ns, q, fields["velocity"], fields["effort"])
        except ValueError as exc:
            self._drop_unusable(exc)
            return
        if self.observer.reseeds != reseeds:
            log_throttled(self.get_logger(), "warning", "gap", "a gap between states: observer re-seeded")
        output = (sample.stamp_ns, q, r)
        # The wrench only of what is published: a skipped state's would cost as much as its integration.
        self._publish((output,) if self._newest is None else self._newest.add(output))

    def end_of_batch(self) -> None:
        """After the states taken at once (the executor's drain; after each state under rclpy's executors):
        publish what ``max_residuals_per_batch`` held back."""
        if self._newest is not None:
            self._publish(self._newest.take())

    def _publish(self, outputs: Sequence[tuple[int, np.ndarray, np.ndarray]]) -> None:
        """The residual and the flange wrench of each (stamp [ns], q, r), in order."""
        for stamp_ns, q, r in outputs:
            try:
                wrench = self.observer.wrench(self.model.jacobian(q), r)
                if not np.isfinite(wrench).all():
                    raise ValueError("the wrench is not finite")
            except ValueError as exc:
                self._drop_unusable(exc)
                return  # the outputs after it carry the same poisoned integration
            self._last_residual = self._torque_writer.serialize(stamp_ns, effort=r)
            self._publish_residual(self._last_residual)
            self._pub_wrench.publish(self._wrench_codec.encode(stamp_ns, wrench[:3], wrench[3:]))
            self.published += 1

    def _drop_unusable(self, exc: ValueError) -> None:
        # Finite but absurd values (e.g. |q̇| ~ 1e200 overflows Cᵀq̇): dropped, counted, re-seeded.
        self.observer.reset()
        self.rejects["state_not_usable"] += 1
        log_throttled(
            self.get_logger(), "warning", "unusable_state", f"dropped an unusable state ({exc}); observer re-seeded"
        )

    def _publish_residual(self, data: bytes) -> None:
        self._pub_torque.publish(data)
        for listener in self.residual_listeners:
            listener(data)

    def _status(self) -> tuple[bytes, str, dict[str, object]]:
        level = DiagnosticStatus.OK if self.rejects.total == 0 else DiagnosticStatus.WARN
        return (
            level,
            "observing" if self.observer.seeded else "waiting for states",
            {
                "published": self.published,
                "rejected": self.rejects.total,
                "rejected_by_reason": self.rejects.summary(),
                "reseeds": self.observer.reseeds,
                "skipped": self._newest.skipped if self._newest is not None else 0,
                "max_abs_residual_nm": float(np.abs(self.observer.residual).max()),
            },
        )


def main(args: Sequence[str] | None = None) -> int:
    return run_node(MomentumObserverNode, NODE_NAME, args)
