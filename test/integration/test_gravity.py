"""A robot whose hardware does not compensate gravity (a Gazebo or MuJoCo ros2_control arm), over real DDS.

lwr_sim with ``gravity_compensation: false`` applies the command as the whole joint torque. The controller
with ``hardware_gravity_compensation: false`` adds g(q) itself; the observer reads the total joint torque
from /joint_states and needs no setting. Lockstep, the nodes in the test process on a domain of their own.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from helpers.ros import RosHarness
from rclpy.parameter import Parameter

from dcreact_ros.core.controller import ControllerState
from dcreact_ros.core.model import RobotModel
from dcreact_ros.nodes.momentum_observer import MomentumObserverNode
from dcreact_ros.nodes.reaction_controller import ReactionControllerNode
from sim_bridge.defaults import DEFAULT_Q0
from sim_bridge.node import LwrSimNode

Q0 = np.array(DEFAULT_Q0)


def _overrides(params: dict[str, Any]) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in params.items()]


def _run(ros: RosHarness, model: RobotModel, hardware_gravity_compensation: bool) -> dict[str, Any]:
    """0.5 s of simulated time of the hold at q0 on an arm without gravity compensation."""
    sim = ros.add(LwrSimNode(context=ros.context, parameter_overrides=_overrides({"gravity_compensation": False})))
    controller = ros.add(
        ReactionControllerNode(
            context=ros.context,
            parameter_overrides=_overrides(
                {
                    "hardware_gravity_compensation": hardware_gravity_compensation,
                    "require_monitor": False,
                    "require_observer": False,
                }
            ),
        )
    )
    observer = ros.add(MomentumObserverNode(context=ros.context))
    start = model.frame_pose(Q0, "lwr_flange")[1]
    worst = [0.0]

    def done() -> bool:
        state = sim.world.state
        worst[0] = max(worst[0], float(np.linalg.norm(model.frame_pose(state.q_true, "lwr_flange")[1] - start)))
        return sim.world.t >= 0.5 or sim.stepper.safety_stops > 0

    # Lockstep: the result does not depend on the wall clock; 120 s is the deadline of a stuck run only.
    ros.spin_until(done, 120.0, "0.5 s of simulated time")
    ros.spin_for(0.2)  # the observer's last residuals
    return {
        "displacement_m": worst[0],
        "safety_stops": sim.stepper.safety_stops,
        "state": controller.controller.state,
        "residual_nm": float(np.abs(observer.observer.residual).max()),
        "updates": observer.observer.updates,
    }


def test_the_controller_adds_gravity_where_the_hardware_does_not(ros: RosHarness, model: RobotModel) -> None:
    """Pass: the hold keeps the flange within 1 mm of q0 for 0.5 s (the rate limiter brings g(q), up to ~60 Nm
    on joint 2, in over the first two cycles, during which the arm sags by far less), no speed stop, still in
    HOLD; the observer's residual stays under 0.5 Nm, against a collision threshold of 1.5 Nm on the wrist
    and 9 Nm on the shoulder: the torque it reads includes the controller's g(q), and the model's g cancels it."""
    result = _run(ros, model, hardware_gravity_compensation=False)
    assert result["safety_stops"] == 0 and result["state"] is ControllerState.HOLD, result
    assert result["displacement_m"] < 1e-3, result
    assert result["updates"] > 400 and result["residual_nm"] < 0.5, result


def test_a_controller_that_counts_on_the_hardware_lets_such_an_arm_fall(ros: RosHarness, model: RobotModel) -> None:
    """The control experiment: the same arm, the controller left at its default (the hardware compensates):
    the 5 Hz hold alone carries gravity only by deflecting (11 mm in 0.5 s here), beyond 5 × the 1 mm above."""
    result = _run(ros, model, hardware_gravity_compensation=True)
    assert result["safety_stops"] > 0 or result["displacement_m"] > 5e-3, result
