"""The suite's executor, :class:`dcreact_ros.ros.executor.WaitSetExecutor`, over real DDS.

Every node executable spins with it (``run_node``), and so does the test harness (``helpers.ros.RosHarness``),
so these tests pin down what the in-process tests rely on: timers (only when due), typed and raw
subscriptions (everything queued at a wake-up taken in that wake-up, but not what arrives during the drain),
services and clients, guard conditions, QoS event callbacks, ``dcreact_polled`` subscriptions left to
``take_polled``, a wait set rebuilt when entities come and go, and a clean shutdown.

Each test asserts something the executor could get wrong; none depends on the machine's speed beyond
generous waits for things to happen at all.
"""

from __future__ import annotations

import time

import pytest
import rclpy
from helpers.ros import RosHarness, call_service
from rclpy.context import Context
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import Duration, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from std_msgs.msg import String
from std_srvs.srv import SetBool

from dcreact_ros.ros.executor import BatchCallback, WaitSetExecutor, take_polled

#: Depth of the test streams: more than the messages queued in one test, so nothing is lost to it.
DEPTH = 50


def _matched(ros: RosHarness, publisher, readers: int) -> None:
    ros.spin_until(lambda: publisher.get_subscription_count() >= readers, 10.0, f"{readers} readers")


def _destroyed(subscription) -> bool:
    """Whether rclpy has really destroyed the subscription's handle (it waits while anyone holds it)."""
    try:
        subscription.handle.get_topic_name()
    except Exception:  # rclpy's RCLError: the handle is gone
        return True
    return False


def test_the_harness_spins_with_the_wait_set_executor(ros: RosHarness) -> None:
    """In-process tests run their nodes' production path: the executor of ``run_node``."""
    assert type(ros.executor) is WaitSetExecutor


def test_timers_run_when_due_and_only_then(ros: RosHarness) -> None:
    """A 20 ms timer fires again and again; a 10 s timer never fires in the first half second."""
    node = ros.node("timers")
    fast, slow = [], []
    created = time.monotonic()
    node.create_timer(0.02, lambda: fast.append(time.monotonic()))
    node.create_timer(10.0, lambda: slow.append(time.monotonic()))
    ros.spin_until(lambda: len(fast) >= 5, 10.0, "five ticks of the 20 ms timer")
    ros.spin_for(max(0.0, 0.5 - (time.monotonic() - created)))
    assert slow == []


def test_coroutine_callbacks_run_to_completion(ros: RosHarness) -> None:
    """A timer whose callback is a coroutine is driven to its end in the spinning thread."""
    node = ros.node("coroutines")
    done = []

    async def tick() -> None:
        done.append(1)

    timer = node.create_timer(0.02, tick)
    ros.spin_until(lambda: bool(done), 10.0, "the coroutine timer")
    timer.cancel()


def test_typed_and_raw_subscriptions_take_everything_queued_in_one_wake_up(ros: RosHarness) -> None:
    """20 messages queued before a wake-up are all delivered in it, in order, typed and as CDR bytes."""
    node = ros.node("drain")
    typed: list[str] = []
    raw: list[bytes] = []
    node.create_subscription(String, "/drain", lambda m: typed.append(m.data), DEPTH)
    node.create_subscription(String, "/drain", raw.append, DEPTH, raw=True)
    pub = node.create_publisher(String, "/drain", DEPTH)
    _matched(ros, pub, 2)
    ros.spin_for(0.1)  # the wait set is built; nothing is pending
    sent = [f"m{k}" for k in range(20)]
    for text in sent:
        pub.publish(String(data=text))
    time.sleep(0.2)  # (delivery within the process is synchronous; this is margin)
    before = ros.executor.wakeups
    ros.executor.spin_once(timeout_sec=5.0)
    assert ros.executor.wakeups == before + 1
    assert typed == sent
    assert all(isinstance(b, bytes) for b in raw)
    assert [deserialize_message(b, String).data for b in raw] == sent


def test_a_subscription_in_a_loop_with_its_peer_does_not_starve_the_others(ros: RosHarness) -> None:
    """A callback that answers its own stream (like a controller and a lockstep simulator) gets one
    wake-up's worth of messages at a time, and a reader of a second stream with a short queue loses none.

    Draining "everything queued" must not include what arrives during the drain: otherwise the loop
    goes on inside one wake-up and the other reader's queue (depth 5) overflows (seen: the observer
    re-seeding next to the controller in one process).
    """
    node = ros.node("loop")
    ping = node.create_publisher(String, "/ping", DEPTH)
    side = node.create_publisher(String, "/side", DEPTH)
    count = {"n": 0}
    seen: list[int] = []
    looping = {"on": True}

    def answer(msg: String) -> None:
        count["n"] += 1
        side.publish(String(data=str(count["n"])))
        if looping["on"]:
            ping.publish(String(data="again"))  # the peer answers at once

    node.create_subscription(String, "/ping", answer, DEPTH)
    node.create_subscription(String, "/side", lambda m: seen.append(int(m.data)), QoSProfile(depth=5))
    _matched(ros, ping, 1)
    _matched(ros, side, 1)
    ros.spin_for(0.1)
    ping.publish(String(data="start"))
    time.sleep(0.1)
    for _ in range(200):
        before = count["n"]
        ros.executor.spin_once(timeout_sec=5.0)
        # The queued message, and at most the one that arrived while it was handled.
        assert count["n"] - before <= 2, count["n"] - before
    looping["on"] = False
    ros.spin_until(lambda: bool(seen) and seen[-1] == count["n"], 5.0, "the last side message")
    assert count["n"] >= 100
    assert seen == list(range(1, count["n"] + 1))  # none lost


def test_services_and_clients(ros: RosHarness) -> None:
    """A service of one node answers a client of another, both in the executor; the harness's
    ``call_service`` takes any service type and request."""
    server = ros.node("server")
    calls: list[bool] = []

    def on_set(request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        calls.append(request.data)
        response.success = not request.data
        response.message = f"got {request.data}"
        return response

    server.create_service(SetBool, "~/set", on_set)
    client_node = ros.node("client")
    client = client_node.create_client(SetBool, "/server/set")
    ros.spin_until(client.service_is_ready, 10.0, "the service")
    future = client.call_async(SetBool.Request(data=True))
    ros.spin_until(future.done, 10.0, "the response")
    assert future.result().message == "got True" and future.result().success is False
    response = call_service(ros, "server", "set", SetBool, SetBool.Request(data=False))
    assert response.success is True and response.message == "got False"
    assert calls == [True, False]


def test_guard_conditions_run_when_triggered(ros: RosHarness) -> None:
    node = ros.node("guards")
    calls = []
    guard = node.create_guard_condition(lambda: calls.append(1))
    ros.spin_for(0.2)
    assert calls == []
    guard.trigger()
    ros.spin_until(lambda: len(calls) == 1, 5.0, "the guard condition's callback")
    ros.spin_for(0.2)
    assert calls == [1]  # once per trigger


def test_qos_event_callbacks(ros: RosHarness) -> None:
    """Incompatible QoS is reported to both sides; a reader sees a writer's liveliness come and go (the
    controller's watch on the collision monitor), from the event wait set polled every EVENT_POLL_S."""
    node = ros.node("events")
    incompatible: list[str] = []
    node.create_publisher(
        String,
        "/mismatch",
        QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
        event_callbacks=PublisherEventCallbacks(incompatible_qos=lambda e: incompatible.append("publisher")),
    )
    node.create_subscription(
        String,
        "/mismatch",
        lambda m: None,
        QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
        event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda e: incompatible.append("subscription")),
    )
    ros.spin_until(lambda: {"publisher", "subscription"} <= set(incompatible), 10.0, "both incompatible-QoS events")

    lease = Duration(seconds=0.2)
    writer_qos = QoSProfile(depth=1, liveliness=LivelinessPolicy.MANUAL_BY_TOPIC, liveliness_lease_duration=lease)
    reader_qos = QoSProfile(
        depth=1, liveliness=LivelinessPolicy.MANUAL_BY_TOPIC, liveliness_lease_duration=Duration(seconds=0.5)
    )
    alive: list[int] = []
    node.create_subscription(
        String,
        "/alive",
        lambda m: None,
        reader_qos,
        event_callbacks=SubscriptionEventCallbacks(liveliness=lambda e: alive.append(e.alive_count)),
    )
    writer = node.create_publisher(String, "/alive", writer_qos)
    _matched(ros, writer, 1)
    writer.assert_liveliness()
    ros.spin_until(lambda: 1 in alive, 10.0, "the writer alive")
    # No more assertions: the lease runs out.
    ros.spin_until(lambda: alive[-1] == 0, 10.0, "the writer's liveliness lost")


def test_polled_subscriptions_are_taken_only_by_take_polled(ros: RosHarness) -> None:
    """A ``dcreact_polled`` subscription is not waited on: its messages wait for its node's take_polled."""
    node = ros.node("polled")
    polled: list[str] = []
    plain: list[str] = []
    sub = node.create_subscription(String, "/polled", lambda m: polled.append(m.data), DEPTH)
    sub.dcreact_polled = True  # before the executor's next rebuild
    node.create_subscription(String, "/polled", lambda m: plain.append(m.data), DEPTH)
    pub = node.create_publisher(String, "/polled", DEPTH)
    _matched(ros, pub, 2)
    for k in range(5):
        pub.publish(String(data=str(k)))
    ros.spin_until(lambda: len(plain) == 5, 10.0, "the plain subscription's messages")
    ros.spin_for(0.3)
    assert polled == []  # the executor left them queued
    assert take_polled(sub) == 5
    assert polled == ["0", "1", "2", "3", "4"]
    assert take_polled(sub) == 0


def test_a_subscription_hears_of_the_end_of_each_batch_it_was_given(ros: RosHarness) -> None:
    """A BatchCallback's end of batch runs once after the messages of a drain, after the last of them, and not after
    an empty one; called by itself (as rclpy's executors do), a message is a batch of one."""
    node = ros.node("batches")
    events: list[str] = []
    on_message = BatchCallback(lambda m: events.append(m.data), lambda: events.append("end"))
    sub = node.create_subscription(String, "/batches", on_message, DEPTH)
    pub = node.create_publisher(String, "/batches", DEPTH)
    _matched(ros, pub, 1)
    ros.spin_for(0.1)
    for k in range(5):
        pub.publish(String(data=str(k)))
    time.sleep(0.2)
    ros.executor.spin_once(timeout_sec=5.0)
    assert events == ["0", "1", "2", "3", "4", "end"]
    assert take_polled(sub) == 0
    ros.spin_for(0.2)
    assert events == ["0", "1", "2", "3", "4", "end"]
    on_message(String(data="5"))
    assert events[-2:] == ["5", "end"]
    # rclpy reads the callback's arity from its signature: the per-message callback's, message only here.
    assert sub._callback_type is Subscription.CallbackType.MessageOnly
    with_info = BatchCallback(lambda m, info: None, lambda: None)
    assert node.create_subscription(String, "/batches", with_info, DEPTH)._callback_type is (
        Subscription.CallbackType.WithMessageInfo
    )


def test_the_wait_set_follows_entities_and_nodes_added_and_removed(ros: RosHarness) -> None:
    """Entities created while spinning are served; destroyed ones are let go of (rclpy can destroy them)
    and no longer served; a node removed from the executor stops running and is let go of at once."""
    node = ros.node("changing")
    pub = node.create_publisher(String, "/changing", DEPTH)
    ros.spin_for(0.1)
    got: list[str] = []
    sub = node.create_subscription(String, "/changing", lambda m: got.append(m.data), DEPTH)
    _matched(ros, pub, 1)
    pub.publish(String(data="a"))
    ros.spin_until(lambda: got == ["a"], 10.0, "a message to the subscription created while spinning")
    node.destroy_subscription(sub)
    ros.spin_for(0.1)
    assert _destroyed(sub)  # the executor let go of its handle at the rebuild
    pub.publish(String(data="b"))
    ros.spin_for(0.3)
    assert got == ["a"]

    other = Node("other", context=ros.context)
    ticks: list[float] = []
    other.create_timer(0.02, lambda: ticks.append(time.monotonic()))
    other_sub = other.create_subscription(String, "/changing", lambda m: None, DEPTH)
    ros.executor.add_node(other)
    try:
        ros.spin_until(lambda: len(ticks) >= 3, 10.0, "the added node's timer")
        ros.executor.remove_node(other)
        other.destroy_subscription(other_sub)
        assert _destroyed(other_sub)  # remove_node let go of the node's handles
        stopped = len(ticks)
        ros.spin_for(0.3)
        assert len(ticks) == stopped
    finally:
        other.destroy_node()


def test_shutdown_lets_go_of_everything_and_a_lost_context_ends_the_spin(ros_domain: int) -> None:
    """``shutdown()`` (same thread, as ``run_node`` calls it) returns True and releases every handle; a
    context shut down under a spinning executor raises ExternalShutdownException, which ``run_node`` ends on."""
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        executor = WaitSetExecutor(context=context)
        node = Node("stopping", context=context)
        ticks: list[int] = []
        node.create_timer(0.01, lambda: ticks.append(1))
        sub = node.create_subscription(String, "/stopping", lambda m: None, DEPTH)
        executor.add_node(node)
        deadline = time.monotonic() + 10.0
        while len(ticks) < 3 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert len(ticks) >= 3
        assert executor.shutdown(timeout_sec=1.0)
        node.destroy_subscription(sub)
        assert _destroyed(sub)
        node.destroy_node()

        executor = WaitSetExecutor(context=context)
        node = Node("stopping_again", context=context)
        executor.add_node(node)
        executor.spin_once(timeout_sec=0.05)
        rclpy.shutdown(context=context)
        with pytest.raises(ExternalShutdownException):
            executor.spin_once(timeout_sec=0.05)
        assert executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize("kind", ["waitset", "single", "events"])
def test_callbacks_with_the_message_info_run_under_every_executor(
    ros_domain: int, kind: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A ``(data, info)`` raw callback wrapped by ``with_message_info`` gets every message under each executor a
    node can spin in: rclpy 7.1.6's EventsExecutor fails on any callback taking the info (``SystemError: null
    argument to internal routine``), so there the wrapper passes ``{}``; the others pass the real info."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    from dcreact_ros.ros.io import EXECUTOR_VARIABLE, with_message_info

    monkeypatch.setenv(EXECUTOR_VARIABLE, kind)
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        node = Node("info_callbacks", context=context)
        received: list[tuple[bytes, dict]] = []
        callback = with_message_info(lambda data, info: received.append((data, info)))
        node.create_subscription(String, "/info", callback, DEPTH, raw=True)
        publisher = node.create_publisher(String, "/info", DEPTH)
        executor = {"waitset": WaitSetExecutor, "single": SingleThreadedExecutor, "events": EventsExecutor}[kind](
            context=context
        )
        executor.add_node(node)
        end = time.monotonic() + 10.0
        while len(received) < 5 and time.monotonic() < end:
            publisher.publish(String(data="x"))
            executor.spin_once(timeout_sec=0.05)
        assert len(received) >= 5
        assert all(deserialize_message(data, String).data == "x" for data, _ in received)
        infos = [info for _, info in received]
        if kind == "events":
            assert infos[0] == {}
        else:
            assert infos[0]["received_timestamp"] > 0
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
