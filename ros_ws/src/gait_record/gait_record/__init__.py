"""MCAP rosbag2 recorder, metrics and figures."""
