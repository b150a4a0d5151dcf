"""``ros2 run gait_mocap playback``: PlaybackNode under ROS 2 Jazzy (rclpy)."""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node until shutdown; ``argv`` as ``sys.argv``. Exit code 0, or 2 without ROS."""
    from gait_mocap.playback_node import PlaybackNode
    from gait_ros.adapter import run_node

    return run_node(PlaybackNode, argv)


if __name__ == '__main__':
    sys.exit(main())
