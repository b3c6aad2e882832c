"""PyBullet fake of the KUKA LWR IV+ hardware: a ROS-free world and a thin ROS 2 node."""
