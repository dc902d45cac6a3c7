"""The ROS 2 nodes of gauge_ros (rclpy): sim, shape_estimator, gauge, planner, logger."""
