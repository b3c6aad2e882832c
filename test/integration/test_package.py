"""Packaging: colcon builds the ament_python layout, pip provides console scripts.

(That the core and the other ROS-free layers import no ROS is checked once, in test/unit/test_layers.py.)
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
SKIP_DIRS = {".venv", ".git", "build", "install", "log", "out", ".pytest_cache", ".ruff_cache", "__pycache__"}


def _executables() -> list[str]:
    """The EXECUTABLES dict of setup.py, read without running setup.py."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "EXECUTABLES":
            return list(ast.literal_eval(node.value).keys())
    raise AssertionError("setup.py defines no EXECUTABLES")


def test_executables_are_the_interface_ones() -> None:
    assert sorted(_executables()) == sorted(
        [
            "lwr_sim",
            "momentum_observer",
            "collision_monitor",
            "reaction_controller",
            "reaction_stack",
            "bag_recorder",
            "dcreact",
        ]
    )


def test_console_scripts_are_installed_in_the_venv() -> None:
    for name in _executables():
        assert (BIN / name).is_file(), f"{name} is not a console script in {BIN}"


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ws = tmp_path_factory.mktemp("colcon_ws")
    shutil.copytree(ROOT, ws / "src" / "dcreact_ros", ignore=lambda _d, names: SKIP_DIRS.intersection(names))
    env = dict(os.environ)
    env.pop("AMENT_PREFIX_PATH", None)
    result = subprocess.run(
        [str(BIN / "colcon"), "build", "--base-paths", "src", "--event-handlers", "console_direct-"],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return ws / "install" / "dcreact_ros"


def test_colcon_installs_every_executable(colcon_install: Path) -> None:
    lib = colcon_install / "lib" / "dcreact_ros"
    for name in _executables():
        script = lib / name
        assert script.is_file(), f"lib/dcreact_ros/{name} missing"
        assert os.access(script, os.X_OK), f"lib/dcreact_ros/{name} is not executable"


def test_colcon_installs_share_and_ament_index(colcon_install: Path) -> None:
    assert (colcon_install / "share" / "ament_index" / "resource_index" / "packages" / "dcreact_ros").is_file()
    share = colcon_install / "share" / "dcreact_ros"
    assert (share / "package.xml").is_file()
    assert (share / "config" / "dcreact.yaml").is_file()
    assert (share / "urdf" / "lwr4plus.urdf").is_file()


def test_colcon_install_finds_its_own_share(colcon_install: Path, tmp_path: Path) -> None:
    """The installed package, not the source tree, is imported, and it finds its URDF via the ament index."""
    site = next((colcon_install / "lib").glob("python3*/site-packages"))
    env = dict(os.environ)
    env.pop("DCREACT_SHARE", None)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    env["AMENT_PREFIX_PATH"] = str(colcon_install)
    code = (
        "import dcreact_ros, dcreact_ros.resources as r; "
        "from dcreact_ros.core.model import RobotModel; "
        "m = RobotModel.from_urdf(r.urdf_path()); "
        "print(dcreact_ros.__file__); print(r.urdf_path()); print(m.n)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    module_file, urdf, n = out.stdout.split()
    assert Path(module_file).is_relative_to(colcon_install)
    assert Path(urdf) == colcon_install / "share" / "dcreact_ros" / "urdf" / "lwr4plus.urdf"
    assert n == "7"


def test_package_xml_declares_the_runtime_dependencies() -> None:
    text = (ROOT / "package.xml").read_text()
    assert '<package format="3">' in text
    assert "<build_type>ament_python</build_type>" in text
    for key in [
        "rclpy",
        "sensor_msgs",
        "geometry_msgs",
        "std_msgs",
        "std_srvs",
        "rosgraph_msgs",
        "python3-numpy",
        "pinocchio",
        "python3-pybullet",
    ]:
        assert f"<exec_depend>{key}</exec_depend>" in text, key
