"""``momentum_observer``: the residual r ≈ τ_ext (paper eq. 2) and the flange wrench, from /joint_states.

* subscribes ``/joint_states`` (q, q̇ and the applied torque over the step that ended at the stamp);
* publishes ``/observer/external_torque`` (JointState, ``effort`` = r [Nm], stamped like the state)
  and ``/observer/external_wrench`` (WrenchStamped at the ``lwr_flange`` origin, ``lwr_link_0``
  axes, from r with a damped pseudo-inverse of Jᵀ);
* ``~/reset`` (std_srvs/Trigger) re-seeds the observer.

A state that is invalid (names, lengths, NaN/Inf), older than the last one or with a
non-increasing stamp is dropped and counted; so is one whose values make the residual
non-finite (the observer then re-seeds). A gap longer than ``reseed_gap_s`` between
two states re-seeds the observer: the torque applied during the gap is unknown.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from dcreact_ros.core.controller import estimate_wrench
from dcreact_ros.core.observer import MomentumObserver
from dcreact_ros.diagnostics import DiagnosticsPublisher
from dcreact_ros.node_runner import run_node
from dcreact_ros.params import Param, ParameterError, ParameterSet, destroyed_if_init_fails, model_from_parameter
from dcreact_ros.ros_io import (
    CONTROL_QOS,
    JointStateReader,
    JointStateWriter,
    RejectCounter,
    heartbeat_qos,
    stamp_to_ns,
)

__all__ = ["PARAMETERS", "MomentumObserverNode", "main"]

NODE_NAME = "momentum_observer"
WRENCH_FRAME = "lwr_link_0"

PARAMETERS = [
    Param(
        "gains",
        [50.0] * 7,
        "observer gains K_o per joint [1/s]: r follows τ_ext with time constant 1/K_o",
        length=7,
        min=0.0,
        exclusive_min=True,
    ),
    Param(
        "nominal_dt_s",
        0.001,
        "nominal sample period [s]; K_o·dt must be < 1 (the actual dt comes from the stamps)",
        min=1e-5,
        max=0.1,
        read_only=True,
    ),
    Param(
        "reseed_gap_s",
        0.005,
        "a gap between states longer than this re-seeds the observer [s]: keep it at most the hardware's command "
        "watchdog (lwr_sim watchdog_timeout_s, 5 ms), since in a longer gap the arm may have been braked and the "
        "torque applied in the gap is unknown (integrating it as the last sample's torque gives a false residual)",
        min=0.0,
        exclusive_min=True,
    ),
    Param(
        "wrench_damping",
        0.01,
        "damping λ of the pseudo-inverse of Jᵀ for the flange wrench [m or rad, as J]",
        min=0.0,
        exclusive_min=True,
        max=1.0,
    ),
    Param("urdf_path", "", "URDF of the robot; '' = the package's urdf/lwr4plus.urdf", read_only=True),
    Param("diagnostics_rate_hz", 2.0, "rate of the /diagnostics status [Hz, wall time]", min=0.1, max=100.0),
]


def _cross_check(values: Mapping[str, Any]) -> None:
    product = np.asarray(values["gains"]) * values["nominal_dt_s"]
    if np.any(product >= 1.0):
        raise ParameterError(
            f"parameter 'gains': K_o·nominal_dt_s must be < 1 for every joint, got max {product.max():.3g}"
        )


class MomentumObserverNode(Node):
    """Thin node over :class:`dcreact_ros.core.observer.MomentumObserver`."""

    @destroyed_if_init_fails
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.params = ParameterSet(self, PARAMETERS, _cross_check)
        P = self.params
        self.model = model_from_parameter(P["urdf_path"])
        self.observer = MomentumObserver(self.model, P["gains"], P["nominal_dt_s"])
        self.params.on_change(self._on_params)
        self.reader = JointStateReader(self.model.joint_names)
        self.rejects: RejectCounter = self.reader.rejects
        self.reseeds = 0
        self.published = 0
        self.repeated_states = 0
        self._last_stamp_ns: int | None = None
        self._torque_writer = JointStateWriter(self.model.joint_names)
        self._wrench = WrenchStamped()
        self._wrench.header.frame_id = WRENCH_FRAME
        self._terms = self.model.compute(np.zeros(self.model.n), np.zeros(self.model.n))
        self._pub_torque = self.create_publisher(JointState, "observer/external_torque", heartbeat_qos(CONTROL_QOS))
        self._pub_wrench = self.create_publisher(WrenchStamped, "observer/external_wrench", CONTROL_QOS)
        self.create_subscription(JointState, "joint_states", self._on_state, CONTROL_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._diagnostics = DiagnosticsPublisher(self, self._status, P["diagnostics_rate_hz"])
        self.get_logger().info(f"observing {self.model.n} joints with K_o = {np.asarray(P['gains']).tolist()} 1/s")

    def _on_params(self, changes: dict[str, Any]) -> None:
        if "gains" in changes:
            # New gains apply to the residual dynamics from the next sample on; p(0) and r are kept.
            self.observer.gains = np.array(changes["gains"], dtype=float)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.observer.reset()
        self._last_stamp_ns = None
        response.success = True
        response.message = "observer re-seeds from the next state"
        self.get_logger().info(response.message)
        return response

    def _on_state(self, msg: JointState) -> None:
        arrays = self.reader.read(msg)
        if arrays is None:
            self.get_logger().warning(
                f"rejected /joint_states ({self.reader.last_reason}); rejected so far: {self.rejects.summary()}",
                throttle_duration_sec=1.0,
            )
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        last = self._last_stamp_ns
        if last is not None and stamp_ns <= last:
            # A repeated stamp is the simulator re-publishing a state while it waits to start; an
            # older one is out of order. Neither is integrated.
            if stamp_ns == last:
                self.repeated_states += 1
                self._pub_torque.publish(self._torque_writer.msg)  # the same answer again: still alive
            else:
                self.rejects["stamp_not_increasing"] += 1
                self.get_logger().warning(
                    f"dropped a state stamped {stamp_ns} ns, older than {last} ns", throttle_duration_sec=1.0
                )
            return
        dt = None if last is None else (stamp_ns - last) * 1e-9
        if dt is not None and dt > self.params["reseed_gap_s"]:
            self.observer.reset()
            self.reseeds += 1
            self.get_logger().warning(
                f"{dt * 1e3:.1f} ms without states: observer re-seeded", throttle_duration_sec=1.0
            )
            dt = None
        q, dq, tau = arrays["position"], arrays["velocity"], arrays["effort"]
        self._last_stamp_ns = stamp_ns
        try:
            r = self.observer.update(q, dq, tau, dt, check=False)  # the reader validated them
            wrench = estimate_wrench(self.model.jacobian(q), r, self.params["wrench_damping"])
            if not (np.isfinite(r).all() and np.isfinite(wrench).all()):
                raise ValueError("the residual is not finite")
        except ValueError as exc:
            # Finite but absurd values (e.g. |q̇| ~ 1e200 overflows Cᵀq̇, |q| > 1e154 fails the model's check)
            # would poison r for good or escape: drop the state, count it, re-seed from the next one.
            self.rejects["state_not_usable"] += 1
            self.observer.reset()
            self.reseeds += 1
            self.get_logger().warning(
                f"dropped an unusable state ({exc}); observer re-seeded", throttle_duration_sec=1.0
            )
            return
        self._publish(msg, r, wrench)

    def _publish(self, state: JointState, r: np.ndarray, wrench: np.ndarray) -> None:
        torque = self._torque_writer.fill(0, effort=r)
        torque.header.stamp = state.header.stamp
        self._pub_torque.publish(torque)
        w = self._wrench
        w.header.stamp = state.header.stamp
        w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = (float(v) for v in wrench[:3])
        w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z = (float(v) for v in wrench[3:])
        self._pub_wrench.publish(w)
        self.published += 1

    def _status(self) -> tuple[bytes, str, dict[str, object]]:
        level = DiagnosticStatus.OK if self.rejects.total == 0 else DiagnosticStatus.WARN
        return (
            level,
            "observing" if self.observer.seeded else "waiting for states",
            {
                "published": self.published,
                "rejected": self.rejects.total,
                "rejected_by_reason": self.rejects.summary(),
                "reseeds": self.reseeds,
                "max_abs_residual_nm": float(np.abs(self.observer.residual).max()),
            },
        )


def main(args: Sequence[str] | None = None) -> int:
    return run_node(MomentumObserverNode, NODE_NAME, args)
