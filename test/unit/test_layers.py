"""The architecture's layers hold: the ROS-free parts import no ROS, and the nodes are thin.

This is the one copy of the ROS-free import check (``helpers.imports.imported_roots``): each part is
imported in a fresh interpreter and the ROS 2 packages it loaded are listed. It fails the moment a
ROS-free module imports rclpy or a message package, directly or through another module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from helpers.imports import ROS_ROOTS, imported_roots
from helpers.ros import ROOT

#: The parts that must run without ROS (a user's script, the analysis machine, the unit tests).
ROS_FREE_PACKAGES = ["dcreact_ros.core", "dcreact_ros.bag", "dcreact_ros.analysis"]
ROS_FREE_MODULES = [
    "dcreact_ros.joint_state",
    "dcreact_ros.commands",
    "dcreact_ros.gate",
    "dcreact_ros.cpu_latency",
    "dcreact_ros.idle_poll",
    "dcreact_ros.schema",
    "dcreact_ros.resources",
    "dcreact_ros.robot_models",
    "dcreact_ros.bench_report",
    "dcreact_ros.nodes.schemas",
    "dcreact_ros.nodes.reaction_controller_params",
    "dcreact_ros.nodes.momentum_observer_params",
    "dcreact_ros.nodes.collision_monitor_params",
    "dcreact_ros.nodes.bag_recorder_params",
    "dcreact_ros.cli.analyze",
    "dcreact_ros.cli.bag",
    "sim_bridge.world",
    "sim_bridge.faults",
    "sim_bridge.scenario",
    "sim_bridge.stepper",
    "sim_bridge.params",
    "sim_bridge.defaults",
]


def test_ros_free_parts_import_no_ros() -> None:
    """The core, the joint-state codec and gate, the schemas, bags, analysis and the simulator's world and policy."""
    assert imported_roots(ROS_FREE_MODULES, packages=ROS_FREE_PACKAGES) == []


def test_core_loads_no_simulator_plotting_or_yaml() -> None:
    """At run time too (through any import chain): the core pulls in no scipy, PyBullet, matplotlib or YAML."""
    assert imported_roots([], roots={"scipy", "pybullet", "matplotlib", "yaml"}, packages=["dcreact_ros.core"]) == []


def test_the_check_sees_a_ros_import() -> None:
    """The check itself can fail: a node module does load rclpy and messages."""
    loaded = imported_roots(["dcreact_ros.nodes.reaction_controller"])
    assert "rclpy" in loaded and "sensor_msgs" in loaded


def test_bag_library_needs_no_rosbags_or_mcap_ros2() -> None:
    """Writing, reading and recovering bags needs neither rosbags nor mcap_ros2 (nor ROS)."""
    assert (
        imported_roots(
            ["dcreact_ros.bag", "dcreact_ros.bag.recover", "dcreact_ros.cli.bag"],
            roots={"rosbags", "mcap_ros2", *ROS_ROOTS},
        )
        == []
    )


def test_core_imports_only_numpy_pinocchio_and_the_standard_library() -> None:
    """dcreact_ros/core imports nothing but numpy, pinocchio (with eigenpy), the standard library and itself."""
    allowed = {"numpy", "pinocchio", "eigenpy", "dcreact_ros", "__future__"}
    import sys

    stdlib = set(sys.stdlib_module_names)
    for path in sorted((ROOT / "dcreact_ros" / "core").glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                root = name.split(".")[0]
                assert root in allowed or root in stdlib, f"{path.name} imports {name}"
                if root == "dcreact_ros":
                    assert name.startswith("dcreact_ros.core"), f"{path.name} imports {name} from outside the core"


NODE_MODULES = [
    ROOT / "dcreact_ros" / "nodes" / "reaction_controller.py",
    ROOT / "dcreact_ros" / "nodes" / "momentum_observer.py",
    ROOT / "dcreact_ros" / "nodes" / "collision_monitor.py",
    ROOT / "dcreact_ros" / "nodes" / "reaction_stack.py",
    ROOT / "sim_bridge" / "node.py",
]


@pytest.mark.parametrize("path", NODE_MODULES, ids=lambda p: p.stem)
def test_nodes_are_plumbing(path: Path) -> None:
    """A node module holds plumbing only: no parameter declarations (they are in the schemas) and under 400 lines.

    The 1 kHz nodes were 724 (controller) and 757 (simulator) lines before their algorithms and their
    schemas moved to the core, the gate, the stepper and the schema modules.
    """
    text = path.read_text()
    assert "Param(" not in text, f"{path.name} declares parameters itself"
    assert len(text.splitlines()) < 400, f"{path.name} has {len(text.splitlines())} lines"
