"""Loaded by every Python process started with this folder on PYTHONPATH (tools/profile_nodes.py sets it).

In a suite node (``DCREACT_PROFILE_FUNCTIONS`` set, the process one of the suite's executables) it wraps each named
function (``module:Qualified.name``) so that its main-thread calls add their CPU time (``time.thread_time_ns``,
inclusive) and their count, and the rcl wait of the WaitSetExecutor (``WaitSet.wait``) the same way; at exit it
writes ``{name: [cpu_ns, calls]}`` to ``$DCREACT_PROFILE_OUT/<executable>-<pid>.json``.
"""

from __future__ import annotations

import atexit
import functools
import importlib
import json
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

_EXECUTABLES = (
    "lwr_sim",
    "momentum_observer",
    "collision_monitor",
    "reaction_controller",
    "bag_recorder",
    "reaction_stack",
)


def _install(specs: list[str], out_dir: str) -> None:
    clock = time.thread_time_ns
    main = threading.main_thread()
    totals: dict[str, list[int]] = {}

    def timed(name: str, function: Callable[..., Any]) -> Callable[..., Any]:
        total = totals.setdefault(name, [0, 0])

        @functools.wraps(function)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if threading.current_thread() is not main:
                return function(*args, **kwargs)
            start = clock()
            try:
                return function(*args, **kwargs)
            finally:
                total[0] += clock() - start
                total[1] += 1

        return wrapper

    for spec in specs:
        module_name, _, qualified = spec.partition(":")
        try:
            owner = importlib.import_module(module_name)
            *path, attribute = qualified.split(".")
            for part in path:
                owner = getattr(owner, part)
            setattr(owner, attribute, timed(spec, getattr(owner, attribute)))
        except (ImportError, AttributeError) as exc:
            print(f"profile_nodes: cannot wrap {spec}: {exc}", file=sys.stderr)

    # The executor's rcl wait: its CPU time is rcl's and Fast DDS's, not the node's Python.
    from dcreact_ros.ros import executor

    rclpy_implementation = executor._rclpy
    wait_total = totals.setdefault("WaitSet.wait", [0, 0])

    class _TimedWaitSet:
        def __init__(self, *args: object) -> None:
            self._wait_set = rclpy_implementation.WaitSet(*args)

        def wait(self, timeout_ns: int) -> object:
            start = clock()
            try:
                return self._wait_set.wait(timeout_ns)
            finally:
                wait_total[0] += clock() - start
                wait_total[1] += 1

        def __getattr__(self, name: str) -> object:
            return getattr(self._wait_set, name)

    class _Implementation:
        WaitSet = _TimedWaitSet

        def __getattr__(self, name: str) -> object:
            return getattr(rclpy_implementation, name)

    executor._rclpy = _Implementation()

    def write() -> None:
        name = os.path.basename(sys.argv[0])
        with open(os.path.join(out_dir, f"{name}-{os.getpid()}.json"), "w") as handle:
            json.dump(totals, handle)

    atexit.register(write)


_specs = os.environ.get("DCREACT_PROFILE_FUNCTIONS", "")
if _specs and os.path.basename(sys.argv[0]) in _EXECUTABLES:
    _install(_specs.split(","), os.environ["DCREACT_PROFILE_OUT"])
