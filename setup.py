"""Build script for dcreact_ros (ament_python; also a plain pip package)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "dcreact_ros"

# Every executable: console script under pip, and lib/dcreact_ros/<name> under colcon
# (setup.cfg points the script directory there), so that `ros2 run` finds it.
EXECUTABLES = {
    "lwr_sim": "sim_bridge.node:main",
    "momentum_observer": "dcreact_ros.nodes.momentum_observer:main",
    "collision_monitor": "dcreact_ros.nodes.collision_monitor:main",
    "reaction_controller": "dcreact_ros.nodes.reaction_controller:main",
    "bag_recorder": "dcreact_ros.nodes.bag_recorder:main",
    "reaction_stack": "dcreact_ros.nodes.reaction_stack:main",
    "dcreact": "dcreact_ros.cli.main:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["dcreact_ros", "dcreact_ros.*", "sim_bridge", "sim_bridge.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*.urdf")),
    ],
    package_data={"dcreact_ros": ["py.typed"]},
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="dcreact_ros maintainers",
    maintainer_email="maintainers@users.noreply.dcreactros.example",
    description=(
        "Dynamically-consistent collision reaction for the KUKA LWR IV+ on ROS 2 Jazzy, "
        "with a PyBullet fake of the hardware."
    ),
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
)
