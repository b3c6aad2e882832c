"""Every node's parameter schema, in the order of ``config/dcreact.yaml`` (ROS-free)."""

from __future__ import annotations

from dcreact_ros.schema import Schema

__all__ = ["node_schemas"]


def node_schemas() -> list[Schema]:
    """The schemas of lwr_sim, momentum_observer, collision_monitor, reaction_controller and bag_recorder."""
    from dcreact_ros.nodes import (
        bag_recorder_params,
        collision_monitor_params,
        momentum_observer_params,
        reaction_controller_params,
    )
    from sim_bridge import params as lwr_sim_params

    return [
        lwr_sim_params.SCHEMA,
        momentum_observer_params.SCHEMA,
        collision_monitor_params.SCHEMA,
        reaction_controller_params.SCHEMA,
        bag_recorder_params.SCHEMA,
    ]
