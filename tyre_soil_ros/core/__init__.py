"""ROS-free numerical core of tyre_soil_ros.

Nothing in this sub-package imports rclpy or any ROS message package: it depends on numpy,
scipy, filterpy and PyYAML only, so the physics, the estimator and the controller can be
tested and reused without a ROS installation (a test enforces this).
"""
