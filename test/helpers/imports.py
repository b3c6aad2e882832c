"""The one check that a part of the package is ROS-free: importing it, in a fresh interpreter, loads no ROS."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterable, Sequence

__all__ = ["ROS_ROOTS", "imported_roots"]

#: Top-level packages of ROS 2 (rclpy and the message packages the suite uses).
ROS_ROOTS = frozenset(
    {
        "rclpy",
        "rcl_interfaces",
        "sensor_msgs",
        "geometry_msgs",
        "std_msgs",
        "std_srvs",
        "rosgraph_msgs",
        "diagnostic_msgs",
        "builtin_interfaces",
        "lifecycle_msgs",
    }
)


def imported_roots(modules: Sequence[str], roots: Iterable[str] = ROS_ROOTS, packages: Sequence[str] = ()) -> list[str]:
    """The modules among ``roots`` (top-level names) that importing ``modules`` loads, in a fresh interpreter.

    ``packages``: import every module of these packages too (walked with pkgutil).
    """
    code = (
        "import importlib, json, pkgutil, sys\n"
        f"modules = {list(modules)!r}\n"
        f"for package in {list(packages)!r}:\n"
        "    p = importlib.import_module(package)\n"
        "    modules += [m.name for m in pkgutil.walk_packages(p.__path__, package + '.')]\n"
        "for m in modules: importlib.import_module(m)\n"
        f"roots = {sorted(roots)!r}\n"
        "print(json.dumps(sorted(k for k in sys.modules if k.split('.')[0] in roots)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])
