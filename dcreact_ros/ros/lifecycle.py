"""rclpy's LifecycleNode, with two of its defects in rclpy 7.1 mended, for the suite's managed nodes.

* A ``~/change_state`` request for a transition the current state does not have makes rclpy's own
  handler raise ``RCLError`` out of the executor, ending the node. :class:`ManagedNode` refuses it
  instead (success false), logs it with the transitions there are, and counts it.
It also destroys what *configure* created, at *cleanup* (:meth:`ManagedNode.destroy_configured`).

* ``destroy_node()`` leaves the lifecycle state machine, which holds the node's handle, alive, so the
  node stays in the ROS graph until garbage collection (measured: still listed 0.5 s after
  ``destroy_node``; gone once the state machine is destroyed). :meth:`ManagedNode.destroy_node`
  destroys it too.
"""

from __future__ import annotations

import traceback
from typing import Any

from lifecycle_msgs.srv import ChangeState
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from dcreact_ros.schema import ParameterError

__all__ = ["ManagedNode"]


class ManagedNode(LifecycleNode):
    """A lifecycle node whose ``~/change_state`` refuses an unavailable transition (see the module docstring).

    A subclass implements :meth:`configure` (build, create what a cleanup removes; raise ParameterError or
    ValueError to fail), :meth:`activate` and :meth:`deactivate`; the transitions around them are here:
    cleanup destroys what configure created, shutdown deactivates an active node and cleans up, and
    :meth:`close` (the executable's SIGINT/SIGTERM) shuts down.

    Attributes
    ----------
    refused_transitions : int
        ``~/change_state`` requests refused: no such transition from the current state.
    active : bool
        Whether the node is in the lifecycle state ``active``.
    configure_error : str
        Why the last configure failed ('' if it did not).
    """

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.refused_transitions = 0
        self.active = False
        self.configure_error = ""
        self._configured = False
        service = self._service_change_state
        self._unguarded_change_state = service.callback
        service.callback = self._on_change_state

    # ------------------------------------------------------------------ what a subclass implements
    def configure(self) -> None:
        """Load and check what the node needs and create its topics (raise ParameterError/ValueError to fail)."""

    def activate(self) -> None:
        """Start working (``active`` is set after it)."""

    def deactivate(self) -> None:
        """Stop working safely (``active`` is cleared before it)."""

    # ------------------------------------------------------------------ the transitions
    def start(self, autostart: bool) -> None:
        """With ``autostart``, configure and activate now (else wait for ``~/change_state``).

        Raises
        ------
        ParameterError
            If configuring fails, with the reason.
        """
        if autostart:
            if self.trigger_configure() is not TransitionCallbackReturn.SUCCESS:
                raise ParameterError(self.configure_error or "configure failed")
            self.trigger_activate()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._configured = True
            self.configure()
        except Exception as exc:  # whatever it is, the node goes back to unconfigured with nothing half-built
            self._configured = False
            self.destroy_configured()
            expected = isinstance(exc, (ParameterError, ValueError))
            self.configure_error = str(exc) if expected else f"{type(exc).__name__}: {exc}"
            self.get_logger().error(
                f"configure failed: {self.configure_error}"
                + ("" if expected else "\n" + "".join(traceback.format_exception(exc)))
            )
            return TransitionCallbackReturn.FAILURE
        self.configure_error = ""
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.activate()
        self.active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.deactivate()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.destroy_configured()
        self._configured = False
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.active:
            self.on_deactivate(state)
        return self.on_cleanup(state)

    def close(self) -> None:
        """The executable's stop (SIGINT/SIGTERM): shut down, so that a deactivation is the last word."""
        if self._configured:
            self.trigger_shutdown()

    def keep_entities(self) -> None:
        """Mark every entity the node has now as its own for good: :meth:`destroy_configured` leaves them."""
        self._kept = {id(e) for e in self._all_entities()}

    def keep(self, *entities: Any) -> None:
        """Keep ``entities``, made by a configure, across cleanups too."""
        self._kept = getattr(self, "_kept", set()) | {id(e) for e in entities}

    def destroy_configured(self) -> None:
        """Destroy the publishers, subscriptions, timers and services made since :meth:`keep_entities` (cleanup)."""
        kept = getattr(self, "_kept", set())
        destroyers = (
            (self.publishers, self.destroy_publisher),
            (self.subscriptions, self.destroy_subscription),
            (self.timers, self.destroy_timer),
            (self.services, self.destroy_service),
        )
        for entities, destroy in destroyers:
            for entity in [e for e in entities if id(e) not in kept]:
                destroy(entity)

    def _all_entities(self) -> list[Any]:
        return [*self.publishers, *self.subscriptions, *self.timers, *self.services]

    @property
    def lifecycle_state(self) -> str:
        """The label of the current lifecycle state (``unconfigured``, ``inactive``, ``active``, ``finalized``...)."""
        return self._state_machine.current_state[1]

    def _on_change_state(self, request: ChangeState.Request, response: ChangeState.Response) -> ChangeState.Response:
        wanted = request.transition
        available = self._state_machine.available_transitions  # (id, label, start id, start, goal id, goal)
        if not any(t[1] == wanted.label if wanted.label else t[0] == wanted.id for t in available):
            self.refused_transitions += 1
            self.get_logger().warning(
                f"refused ~/change_state {wanted.label or wanted.id}: not a transition from {self.lifecycle_state} "
                f"(these are: {', '.join(t[1] for t in available)})"
            )
            response.success = False
            return response
        return self._unguarded_change_state(request, response)

    def destroy_node(self) -> None:
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()
