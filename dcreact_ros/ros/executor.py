"""A lean single-threaded executor: one cached wait set, every ready entity served per wake-up.

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set on every ``spin_once`` (it
walks every node's entities, enters each handle, allocates a new ``WaitSet``) and
routes each callback through a task and a generator. For a 1 kHz loop that overhead
dominates the cost of a message. :class:`WaitSetExecutor` keeps the entity lists and
the wait set until the nodes' entities change, and after each wait runs every ready
timer, subscription (draining what is queued), service, client and guard condition
directly; QoS event handlers are polled every EVENT_POLL_S from a wait set of their own (in
the main one they cost about ten spurious wake-ups per message on Fast DDS). Callbacks run
in the spinning thread.

A subscription with the attribute ``dcreact_polled = True`` is left out of the wait set:
its node takes from it itself (see :func:`take_polled`).
A subscription with a ``dcreact_take`` takes with it instead of rclpy's take (the publisher's GID:
:func:`dcreact_ros.ros.publisher_gid.take_with_publisher_gid`).

It supports what the suite's nodes use: plain (non-async) callbacks of timers,
subscriptions (including raw ones), services, clients, guard conditions, and QoS
event handlers; a coroutine callback is driven to completion synchronously.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any

from rclpy.executors import Executor, ExternalShutdownException, ShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.subscription import Subscription
from rclpy.utilities import timeout_sec_to_nsec

__all__ = ["EVENT_POLL_S", "BatchCallback", "WaitSetExecutor", "take_polled"]

#: How often the QoS event handlers (incompatible QoS, liveliness, ...) are polled [s].
EVENT_POLL_S = 0.05


def _run(result: Any) -> None:
    """Drive a coroutine returned by a callback to its end (the suite's callbacks are synchronous)."""
    if inspect.iscoroutine(result):
        try:
            while True:
                result.send(None)
        except StopIteration:
            pass


class BatchCallback:
    """A subscription's callback that also marks the end of each batch of its messages.

    Any executor calls it once per message: it runs ``per_message``, then ``end_of_batch`` (a message alone is a
    batch of one). :func:`take_polled`, the suite's executor's drain, runs ``per_message`` on every message of a
    drain and ``end_of_batch`` once after them, so that a node behind its input may hold back what it computed
    until then (the observer: :class:`dcreact_ros.gate.NewestOutputs`).

    Parameters
    ----------
    per_message : callable
        The callback proper: ``(message)`` or ``(message, info)``, which rclpy tells apart by its signature.
    end_of_batch : callable
        Called without arguments after the messages of a batch.
    """

    def __init__(self, per_message: Callable[..., Any], end_of_batch: Callable[[], Any]) -> None:
        self.per_message = per_message
        self.end_of_batch = end_of_batch
        self.__signature__ = inspect.signature(per_message)

    def __call__(self, *message: Any) -> None:
        self.per_message(*message)
        self.end_of_batch()


def take_polled(subscription: Subscription, limit: int = 1000, received_by_ns: int | None = None) -> int:
    """Run ``subscription``'s callback on every message already queued on it; returns how many.

    For a subscription marked ``dcreact_polled`` (not waited on): its node calls this when it
    wants the stream's news, e.g. once per control cycle. The executor drains the subscriptions it
    waits on the same way (everything queued since the last wake-up, not just one message).

    ``received_by_ns`` (system time [ns], the executor's wake-up): stop after the first message
    received later. Without it a callback in a loop with its peer (a controller answering lockstep
    states) would keep the drain going on messages that arrive during it, and starve every other
    entity of the executor meanwhile (the readers of the same stream then overflow their queues).

    A :class:`BatchCallback` has its ``per_message`` run on each message and its ``end_of_batch`` once after
    them, if there were any.
    """
    # A subscription that follows one publisher takes with the publisher's GID (dcreact_ros.ros.publisher_gid).
    take: Callable[..., Any] = getattr(subscription, "dcreact_take", None) or subscription.handle.take_message
    message_only = subscription._callback_type is Subscription.CallbackType.MessageOnly
    callback = subscription.callback
    batch = callback if isinstance(callback, BatchCallback) else None
    if batch is not None:
        callback = batch.per_message
    count = 0
    for _ in range(limit):
        taken = take(subscription.msg_type, subscription.raw)
        if taken is None:
            break
        _run(callback(taken[0]) if message_only else callback(*taken))
        count += 1
        if received_by_ns is not None and taken[1]["received_timestamp"] > received_by_ns:
            break  # arrived during this drain: the next wake-up takes what follows
    if count and batch is not None:
        batch.end_of_batch()
    return count


class WaitSetExecutor(Executor):
    """Single-threaded executor with a cached wait set (see the module docstring)."""

    def __init__(self, *, context: Any = None) -> None:
        super().__init__(context=context)
        self._sigint_gc = SignalHandlerGuardCondition(context)
        self._key: tuple[int, ...] | None = None
        self._wait_set: Any = None
        self._entities: dict[str, list[Any]] = {}
        self._by_pointer: dict[str, dict[int, Any]] = {}
        self._held: ExitStack | None = None
        self._dirty = True
        self._event_wait_set: Any = None
        self._events_polled = 0.0
        self._has_slow = False  # services, clients or QoS event handlers to poll (set by _rebuild)
        self.wakeups = 0

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        self._release()
        done = super().shutdown(timeout_sec)
        if self._sigint_gc is not None:
            self._sigint_gc.destroy()
            self._sigint_gc = None
        return done

    # ------------------------------------------------------------------ entities and wait set
    def _current_key(self, nodes: list[Any]) -> tuple[int, ...]:
        # The nodes' entity collections are generators: their identities fingerprint the set.
        key: list[int] = []
        for node in nodes:
            key.append(id(node))
            for kind in ("subscriptions", "timers", "services", "clients", "guards", "waitables"):
                key += [id(entity) for entity in getattr(node, kind)]
        return tuple(key)

    def _rebuild(self, nodes: list[Any]) -> None:
        self._release()
        entities: dict[str, list[Any]] = {
            k: [] for k in ("subs", "timers", "services", "clients", "guards", "waitables")
        }
        for node in nodes:
            # A subscription marked ``dcreact_polled`` is taken by its node itself (e.g. a stream read
            # once per control cycle): waiting on it too would only add a wake-up per message.
            entities["subs"] += [sub for sub in node.subscriptions if not getattr(sub, "dcreact_polled", False)]
            entities["timers"] += list(node.timers)
            entities["services"] += list(node.services)
            entities["clients"] += list(node.clients)
            entities["guards"] += list(node.guards)
            entities["waitables"] += list(node.waitables)
        entities["guards"] += [self._guard, self._sigint_gc]
        base_counts = [len(entities["subs"]), len(entities["guards"]), len(entities["timers"]), 0, 0, 0]
        event_counts = [0, 0, 0, len(entities["clients"]), len(entities["services"]), 0]
        for waitable in entities["waitables"]:
            extra = waitable.get_num_entities()
            event_counts[0] += extra.num_subscriptions
            event_counts[1] += extra.num_guard_conditions
            event_counts[2] += extra.num_timers
            event_counts[3] += extra.num_clients
            event_counts[4] += extra.num_services
            event_counts[5] += extra.num_events
        # The handles stay entered (kept alive) while this set of entities is cached: entering
        # some thirty context managers on every wake-up was most of a spin's cost.
        stack = ExitStack()
        for kind in ("subs", "timers", "services", "clients", "guards"):
            for entity in entities[kind]:
                stack.enter_context(entity.handle)
        for waitable in entities["waitables"]:
            stack.enter_context(waitable)
        stack.enter_context(self._context.handle)
        self._held = stack
        self._wait_set = _rclpy.WaitSet(*base_counts, self._context.handle)
        self._event_wait_set = _rclpy.WaitSet(*event_counts, self._context.handle)
        self._entities = entities
        self._has_slow = bool(entities["waitables"] or entities["services"] or entities["clients"])
        self._by_pointer = {
            kind: {entity.handle.pointer: entity for entity in entities[kind]}
            for kind in ("subs", "timers", "services", "clients", "guards")
        }

    def _release(self) -> None:
        if self._held is not None:
            self._held.close()
            self._held = None

    # ------------------------------------------------------------------ spinning
    def spin_once(self, timeout_sec: float | None = None) -> None:
        if self._dirty:
            # Nodes wake the executor (its guard condition) whenever they create an entity, so the
            # cached set is checked only then, not on every wake-up.
            self._dirty = False
            nodes = self.get_nodes()
            key = self._current_key(nodes)
            if key != self._key:
                self._rebuild(nodes)
                self._key = key
        e = self._entities
        wait_set = self._wait_set
        wait_set.clear_entities()
        for sub in e["subs"]:
            wait_set.add_subscription(sub.handle)
        for tmr in e["timers"]:
            wait_set.add_timer(tmr.handle)
        for gc in e["guards"]:
            wait_set.add_guard_condition(gc.handle)
        # Services, clients and QoS event handlers live in a second wait set, polled every
        # EVENT_POLL_S: the cost of an rmw wait grows with its entities, and in the main one Fast DDS
        # wakes it on every status change of the event handlers' readers and writers (about ten
        # spurious wake-ups per message), none of which they then report as ready.
        timeout_ns = timeout_sec_to_nsec(timeout_sec)
        if self._has_slow:
            poll_ns = int(EVENT_POLL_S * 1e9)
            timeout_ns = poll_ns if timeout_ns < 0 else min(timeout_ns, poll_ns)
        wait_set.wait(timeout_ns)
        woke_ns = time.time_ns()  # the clock of the messages' received_timestamp
        if self._is_shutdown:
            raise ShutdownException()
        if not self._context.ok():
            raise ExternalShutdownException()
        self.wakeups += 1
        by_pointer = self._by_pointer
        guards_ready = wait_set.get_ready_entities("guard_condition")
        if self._guard.handle.pointer in guards_ready:
            # The nodes' entities changed (a lifecycle cleanup, say): rebuild before anything is dispatched or
            # taken, so that no callback runs for an entity destroyed since the wait set was built. What is
            # ready stays ready for the next wait.
            self._dirty = True
            return
        data, services_ready, clients_ready = self._poll_slow()
        for pointer in wait_set.get_ready_entities("timer") if e["timers"] else ():
            tmr = by_pointer["timers"].get(pointer)
            if tmr is not None and tmr.handle.is_timer_ready():
                tmr.handle.call_timer()
                _run(tmr.callback())
        for pointer in wait_set.get_ready_entities("subscription"):
            sub = by_pointer["subs"].get(pointer)
            if sub is not None:
                take_polled(sub, received_by_ns=woke_ns)
        for pointer in services_ready:
            srv = by_pointer["services"].get(pointer)
            if srv is not None:
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
                if header is not None:
                    response = srv.callback(request, srv.srv_type.Response())
                    srv.send_response(response, header)
        for pointer in clients_ready:
            cli = by_pointer["clients"].get(pointer)
            if cli is not None:
                header, response = cli.handle.take_response(cli.srv_type.Response)
                if header is not None:
                    try:
                        future = cli.get_pending_request(header.request_id.sequence_number)
                    except KeyError:
                        continue  # the request was cancelled
                    future._set_executor(self)
                    future.set_result(response)
        for pointer in guards_ready:
            gc = by_pointer["guards"].get(pointer)
            if gc is not None and gc.callback is not None:
                _run(gc.callback())
        for waitable, taken in data:
            for future in waitable._futures:
                future._set_executor(self)
            _run(waitable.execute(taken))

    def _poll_slow(self) -> tuple[list[tuple[Any, Any]], list[int], list[int]]:
        """Services, clients and QoS events that are ready, at most every EVENT_POLL_S (else nothing)."""
        e = self._entities
        now = time.monotonic()
        if not self._has_slow or now - self._events_polled < EVENT_POLL_S:
            return [], [], []
        self._events_polled = now
        slow = self._event_wait_set
        slow.clear_entities()
        for srv in e["services"]:
            slow.add_service(srv.handle)
        for cli in e["clients"]:
            slow.add_client(cli.handle)
        waitables = e["waitables"]
        for waitable in waitables:
            waitable.add_to_wait_set(slow)
        slow.wait(0)
        data = [(w, w.take_data()) for w in waitables if w.is_ready(slow)]
        services = slow.get_ready_entities("service") if e["services"] else []
        clients = slow.get_ready_entities("client") if e["clients"] else []
        return data, services, clients

    def spin_once_until_future_complete(self, future: Any, timeout_sec: float | None = None) -> None:
        self.spin_once(timeout_sec)

    def add_node(self, node: Any) -> bool:
        self._dirty = True
        return super().add_node(node)

    def remove_node(self, node: Any) -> None:
        # Let go of the node's handles before rclpy destroys them.
        self._release()
        self._key = None
        self._dirty = True
        super().remove_node(node)
