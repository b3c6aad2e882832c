"""dcreact_ros: dynamically-consistent collision reaction for the KUKA LWR IV+ on ROS 2 Jazzy."""

__version__ = "0.1.0"
