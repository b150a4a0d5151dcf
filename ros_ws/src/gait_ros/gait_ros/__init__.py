"""The thin rclpy adapter: runs any ROS-free gait node as an rclpy node."""
