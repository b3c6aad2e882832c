"""Reliability matrix, nothing lost (issue 9): bag_recorder stopped by SIGINT or killed by SIGKILL mid-collision.

The whole suite runs (in-process, lockstep) with the installed ``bag_recorder`` recording every topic.
Collisions are made by pushing the elbow (60 N on ``lwr_link_4``), one after another: push, detection,
``stop`` reaction, release, then ~/reset of the observer, the monitor and the controller for the next
one. After a few seconds of them, the recorder is signalled while the last push is held and its reaction
runs. Pass: every /collision/event published more than 1 s (of wall time) before the signal is in the
bag, with its stamp and joint names, after ``recover_bag`` for SIGKILL (the recorder closes a chunk at
most ``max_chunk_interval_s`` = 0.5 s after its first message); after SIGINT the bag is complete without
recovery; the latched /collision/detected = true of those collisions is in the bag too.

The 1 s is wall time by nature (the chunk interval is); a machine at half speed meets it, since the recorder
takes the suite's streams with most of its time to spare and still closes its chunks every 0.5 s, and it
still fails for a recorder that keeps its data in memory until it closes the bag.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
from helpers.reliability import SUITE, ReliabilityProbe
from helpers.ros import NodeProcess, RosHarness, call_service
from helpers.suite import start_inprocess

from dcreact_ros.bag import iter_messages, recover_bag
from dcreact_ros.bag.recover import is_complete_mcap

PUSH_LINK = "lwr_link_4"
PUSH = (0.0, 0.0, -60.0)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_recorder_keeps_the_collision_events(ros: RosHarness, tmp_path: Path, sig: int) -> None:
    bag = tmp_path / "bag"
    recorder = NodeProcess("bag_recorder", ["-p", f"output:={bag}"], log_dir=tmp_path)
    try:
        probe = ReliabilityProbe(ros.node("probe"))
        ros.spin_until(
            lambda: (
                probe.node.count_subscribers("/collision/event") >= 2
                and probe.node.count_subscribers("/joint_states") >= 2
            ),
            30.0,
            "the recorder's subscriptions",
        )
        ros.spin_for(1.0)  # the recorder sees the probe's publishers too (see test_bag_recorder.py)
        params = {
            # Readers of /joint_states: the observer, the controller, the probe and the recorder.
            "lwr_sim": {"min_subscribers": 4},
            "reaction_controller": {"strategy": "stop", "reaction_timeout_s": 0.2},
        }
        start_inprocess(ros, params, SUITE)
        ros.spin_until(lambda: probe.sim_time >= 0.1, 60.0, "the suite to run")
        while True:
            count = len(probe.events)
            probe.push(PUSH_LINK, PUSH)
            ros.spin_until(lambda c=count: len(probe.events) > c, 30.0, f"collision {count + 1}")
            # Two collisions more than 1 s old by now, whatever the machine's pace (three collisions after 3 s
            # could have the last two within the final second).
            if sum(wall < time.monotonic() - 1.0 for wall in probe.event_wall) >= 2:
                break  # the last push stays on: signal the recorder during this collision
            ros.spin_until(lambda: probe.controller_states[-1:] == ["POST_REACTION"], 30.0, "the end of the reaction")
            probe.push(PUSH_LINK, (0.0, 0.0, 0.0))
            end = probe.sim_time + 0.05
            ros.spin_until(lambda e=end: probe.sim_time >= e, 30.0, "50 ms after the release")
            for node in ("momentum_observer", "collision_monitor", "reaction_controller"):
                assert call_service(ros, node, "reset").success
            ros.spin_until(lambda: probe.detected[-1:] == [False], 10.0, "the monitor's latch cleared")
            end = probe.sim_time + 0.05
            ros.spin_until(lambda e=end: probe.sim_time >= e, 30.0, "50 ms after the reset")
        # The collision is under way: the reaction runs, the push is held.
        ros.spin_until(lambda: probe.controller_states[-1:] == ["REACTION"], 10.0, "the reaction")
        signalled = time.monotonic()
        recorder.send_signal(sig)
        code = recorder.wait(20.0)
    finally:
        if recorder.alive():
            recorder.stop(signal.SIGKILL)
        recorder.stop()
    log = recorder.log_path.read_text()
    if sig == signal.SIGINT:
        assert code == 0, log
        assert is_complete_mcap(bag / "bag_0.mcap"), log
    else:
        assert code == -signal.SIGKILL
        assert not is_complete_mcap(bag / "bag_0.mcap")
        print(recover_bag(bag).format())
    recorded = {
        (m.message.header.stamp.sec * 1_000_000_000 + m.message.header.stamp.nanosec, tuple(m.message.name))
        for m in iter_messages(bag, ["/collision/event"], decode=True)
    }
    detected = [m.message.data for m in iter_messages(bag, ["/collision/detected"], decode=True)]
    old = [
        (stamp, tuple(names))
        for (stamp, names, _), wall in zip(probe.events, probe.event_wall, strict=True)
        if wall < signalled - 1.0
    ]
    newest = [
        (stamp, tuple(names))
        for (stamp, names, _), wall in zip(probe.events, probe.event_wall, strict=True)
        if wall >= signalled - 1.0
    ]
    print(
        f"{signal.Signals(sig).name}: {len(probe.events)} collisions, {len(old)} older than 1 s; bag has "
        f"{len(recorded)} events; of the newer ones {sum(e in recorded for e in newest)}/{len(newest)} kept"
    )
    assert len(old) >= 2
    missing = [e for e in old if e not in recorded]
    assert not missing, f"collision events older than 1 s missing from the bag: {missing}"
    assert detected.count(True) >= len(old)
