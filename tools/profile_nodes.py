#!/usr/bin/env python3
"""Where each node's main thread spends its CPU per step, measured in place: the Sec. IV projected run.

Every node process of the run loads ``tools/profile_nodes/sitecustomize.py``, which wraps the functions of the
suite's 1-kHz paths (FUNCTIONS, or ``--functions``) to add up their main-thread CPU time. Unlike cProfile, which
times every call and slowed the run to a third, this times a few functions only, so the nodes run almost as they do
in ``dcreact bench``, cold caches and all: a function's cost here is what it costs in the loop, several times what
a tight loop of it alone measures. Times are inclusive: a function's figure holds its callees, and the timing of
those that are wrapped too (about 3 µs per call, two ``clock_gettime`` system calls).

    .venv/bin/python tools/profile_nodes.py [--duration 8] [--realtime [--rt-priority 40]] [--layout composed]
                                            [--functions module:Class.method,...]

In lockstep by default; ``--realtime`` runs on a 1-kHz wall clock (``dcreact run --realtime``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

#: The suite's per-step path, node by node.
FUNCTIONS = (
    "dcreact_ros.ros.executor:WaitSetExecutor.spin_once",
    "dcreact_ros.ros.executor:take_polled",
    "rclpy.publisher:Publisher.publish",
    "dcreact_ros.gate:StateGate.admit",
    "dcreact_ros.joint_state:JointStateReader.read_raw",
    "dcreact_ros.ros.publisher_gid:FollowedStream.admits",
    "dcreact_ros.ros.diagnostics:DiagnosticsPublisher.publish",
    "sim_bridge.node:LwrSimNode._on_command",
    "sim_bridge.node:LwrSimNode._publish",
    "sim_bridge.node:LwrSimNode.publish_diagnostics",
    "sim_bridge.stepper:Stepper.on_command",
    "sim_bridge.world:LwrWorld.step",
    "dcreact_ros.nodes.momentum_observer:MomentumObserverNode.on_state",
    "dcreact_ros.nodes.momentum_observer:MomentumObserverNode._publish",
    "dcreact_ros.core.observer:MomentumObserver.observe",
    "dcreact_ros.core.observer:MomentumObserver.wrench",
    "dcreact_ros.nodes.collision_monitor:CollisionMonitorNode.on_residual",
    "dcreact_ros.core.detection:CollisionDetector.update",
    "dcreact_ros.nodes.reaction_controller:ReactionControllerNode.on_state",
    "dcreact_ros.nodes.reaction_controller:ReactionControllerNode.on_residual",
    "dcreact_ros.core.controller:SwitchingController.update",
    "dcreact_ros.nodes.bag_recorder:BagRecorder._take_queued",
    "dcreact_ros.nodes.bag_recorder:BagRecorder._store",
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=8.0, help="simulated seconds of the run (default 8)")
    parser.add_argument("--realtime", action="store_true", help="on a 1-kHz wall clock instead of lockstep")
    parser.add_argument("--rt-priority", type=int, default=0, help="the priority option with --realtime (default 0)")
    parser.add_argument("--layout", choices=("separate", "composed"), default="separate", help="dcreact run --layout")
    parser.add_argument("--functions", default=",".join(FUNCTIONS), help="module:Qualified.name,... to time")
    args = parser.parse_args()

    from dcreact_ros.bench import _suite_run, cpu_per_step

    with tempfile.TemporaryDirectory() as work, tempfile.TemporaryDirectory() as out:
        os.environ["PYTHONPATH"] = os.pathsep.join(
            filter(None, [str(Path(__file__).resolve().parent / "profile_nodes"), os.environ.get("PYTHONPATH")])
        )
        os.environ["DCREACT_PROFILE_FUNCTIONS"] = args.functions
        os.environ["DCREACT_PROFILE_OUT"] = out
        _, facts = _suite_run(
            "profile", Path(work), args.duration, args.realtime, priority=args.rt_priority, layout=args.layout
        )
        sim = facts["diagnostics"].get("lwr_sim", {})
        steps = max(int(sim.get("steps", "0")), 1)
        if args.realtime:
            late = int(sim.get("late", "0")) / steps
            print(f"real time {args.duration:g} s at 1 kHz: {steps} steps, {100 * late:.1f} % without their command")
        else:
            print(f"lockstep {args.duration:g} s: {steps} steps at {facts['rtf']:.3f} × real time")
        processes = cpu_per_step(facts)
        for path in sorted(Path(out).glob("*.json")):
            name = path.name.rsplit("-", 1)[0]
            totals = json.loads(path.read_text())
            print(f"\n{name}: {processes.get(name, float('nan')):.0f} µs of CPU per step (all threads, while it ran)")
            print(f"  {'µs/step':>8} {'calls/step':>10} {'µs/call':>8}  function (main thread, inclusive)")
            for function, (cpu_ns, calls) in sorted(totals.items(), key=lambda item: -item[1][0]):
                if calls:
                    print(
                        f"  {cpu_ns / steps / 1e3:8.1f} {calls / steps:10.2f} {cpu_ns / calls / 1e3:8.1f}  {function}"
                    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
