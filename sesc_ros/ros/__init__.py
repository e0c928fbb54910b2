"""The ROS 2 front end: the calibrator node, its parameters, diagnostics and executor (the only rclpy user)."""
