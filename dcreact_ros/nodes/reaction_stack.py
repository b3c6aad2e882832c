"""``reaction_stack``: the momentum_observer, collision_monitor and reaction_controller nodes in one process.

The same three nodes as their own executables, with the same names, topics, services and parameters (one
``--params-file`` serves all three: each reads its own block), on one executor. What differs is how the 1 kHz
data reaches them:

* one ``/joint_states`` subscription (the observer node's) runs the controller's cycle first, so that its command
  goes out at once, then the observer's update;
* every residual goes from the observer straight to the monitor and the controller, and onto DDS for the other
  readers (the recorder, a plot);
* the monitor's verdict goes to the controller at once, as well as on ``/collision/detected``.

That saves, per step, two deliveries of the state and two of the residual between processes, and the wake-ups
of two processes. And it makes two things of lockstep reproducible that separate processes leave to DDS's
timing: a reaction started by the monitor starts at the state after the detection, and ``reflex`` (eq. 10)
uses the residual of the state before. Runs with a scheduled trigger give the same results as with separate
processes (tested, bag for bag). Separate processes stay the default (``dcreact run --layout separate``);
BENCHMARKS.md has what this one buys.

Differences a user can see: the three nodes live and die together (a crash of one ends the others, as in any
composed process), and they share one core's time where separate processes can use two (in real time at 1 kHz
on a 2-core machine that makes more steps late, measured). As with separate
processes, the observer and the monitor go on while the controller is unconfigured (lifecycle), and the
controller follows one publisher of the states by its GID while the observer takes every valid state.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

from sensor_msgs.msg import JointState

from dcreact_ros.nodes.collision_monitor import CollisionMonitorNode
from dcreact_ros.nodes.momentum_observer import MomentumObserverNode
from dcreact_ros.nodes.reaction_controller import NODE_NAME as CONTROLLER_NAME
from dcreact_ros.nodes.reaction_controller import ReactionControllerNode
from dcreact_ros.ros.executor import BatchCallback
from dcreact_ros.ros.io import CONTROL_QOS, with_message_info
from dcreact_ros.ros.node_runner import EXIT_BAD_PARAMETER, requested_priority, run_node

__all__ = ["EXECUTABLE", "main", "make_nodes"]

EXECUTABLE = "reaction_stack"


class _StateHandOver:
    """The process's ``/joint_states`` callback: the controller's cycle (once it is built), then the observer's."""

    def __init__(self, observer: MomentumObserverNode) -> None:
        self.observer = observer
        self.controller_state: Callable[..., None] | None = None

    def __call__(self, data: bytes, info: dict[str, Any]) -> None:
        if self.controller_state is not None:
            self.controller_state(data, info)
        self.observer.on_state(data)


def _while_configured(node: ReactionControllerNode, handler: Callable[..., None]) -> Callable[..., None]:
    """``handler`` for what the controller takes only while configured (it has no subscriptions otherwise)."""

    def call(*message: Any) -> None:
        if node.controller is not None:
            handler(*message)

    return call


def make_nodes(**kwargs: Any) -> tuple[ReactionControllerNode, CollisionMonitorNode, MomentumObserverNode]:
    """The three nodes, wired for the in-process hand-over, in the order they stop (the loop's node first).

    Parameters
    ----------
    **kwargs
        rclpy Node's keyword arguments, the same for the three (``cli_args`` and the like).

    Raises
    ------
    ParameterError
        If a start-up parameter of any of them is invalid (those already built are destroyed).
    """
    built: list[Any] = []
    try:
        observer = MomentumObserverNode(subscribe_states=False, **kwargs)
        built.append(observer)
        monitor = CollisionMonitorNode(subscribe_residuals=False, **kwargs)
        built.append(monitor)
        hand_over = _StateHandOver(observer)
        on_state = BatchCallback(with_message_info(hand_over), observer.end_of_batch)
        states = observer.create_subscription(JointState, "joint_states", on_state, CONTROL_QOS, raw=True)
        controller = ReactionControllerNode(state_subscription=states, subscribe_residuals=False, **kwargs)
    except BaseException:
        for node in reversed(built):
            node.destroy_node()
        raise
    hand_over.controller_state = _while_configured(controller, controller.on_state)
    observer.residual_listeners += [monitor.on_residual, _while_configured(controller, controller.on_residual)]
    monitor.detection_listeners.append(_while_configured(controller, controller.on_collision))
    return controller, monitor, observer


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    if requested_priority(argv, CONTROLLER_NAME):
        # One thread runs the three nodes: the priority would reach the observer and the monitor too (measured,
        # BENCHMARKS.md: more steps late than separate processes with it, and one run whose loop stalled).
        print(
            f"[{EXECUTABLE}] invalid parameter: {CONTROLLER_NAME}.realtime_priority is for the controller's own "
            "process (reaction_controller); in reaction_stack it would run the observer and the monitor at it too",
            file=sys.stderr,
            flush=True,
        )
        return EXIT_BAD_PARAMETER
    return run_node(make_nodes, EXECUTABLE, argv)
