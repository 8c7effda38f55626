"""The ROS 2 adapters, the only subpackage that imports rclpy and message packages: the node,
the player, the demo, the publishing of a designed motion."""
