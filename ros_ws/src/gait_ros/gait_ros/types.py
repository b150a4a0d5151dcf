"""The rclpy flavour of ``gait_contract.conversions.MessageTypes``.

Message classes come from ``rosidl_runtime_py.utilities.get_message`` (the generated Python
classes of the sourced ROS 2 install); ``float64[]`` fields take ``array.array('d')``,
``uint8[]`` fields ``array.array('B')`` and ``byte`` fields a one-byte ``bytes``, which is what
rclpy's generated setters accept without conversion. Importable without ROS; the ROS import
happens on the first ``msg_class`` call.
"""

from __future__ import annotations

import array
from typing import Any

import numpy as np

__all__ = ['RCLPY_TYPES', 'RclpyTypes']


class RclpyTypes:
    """rclpy message classes, looked up once per type name."""

    def __init__(self) -> None:
        self._classes: dict[str, type] = {}

    def msg_class(self, type_name: str) -> type:
        """The generated class of ``type_name``, e.g. ``'sensor_msgs/msg/JointState'``."""
        cls = self._classes.get(type_name)
        if cls is None:
            from rosidl_runtime_py.utilities import get_message

            cls = self._classes[type_name] = get_message(type_name)
        return cls

    def float_array(self, values: Any) -> array.array:
        """A ``float64[]`` value."""
        out = array.array('d')
        out.frombytes(np.ascontiguousarray(values, dtype=np.float64).reshape(-1).tobytes())
        return out

    def uint8_array(self, values: Any) -> array.array:
        """A ``uint8[]`` value."""
        return array.array('B', values)

    def byte(self, value: int) -> bytes:
        """A ``byte`` value."""
        return bytes([value])


RCLPY_TYPES = RclpyTypes()
"""The shared instance (caches classes)."""
