"""The ROS 2 nodes of the suite (thin wrappers over dcreact_ros.core)."""
