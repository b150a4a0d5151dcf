"""Shared contract of the gait packages: names, layouts, records, errors, node API.

Pure Python (numpy only): imports neither rclpy nor casadi.
"""
