"""Offline engine: in-process runtime and the gait-sim / gait-mocap command line."""
