"""The ROS 2 adapters of the suite: QoS and message plumbing, parameters, the executor, the node runner,
diagnostics and ROS domains. Everything that imports rclpy lives here or in the nodes."""
