"""The contract's ``QosProfile`` as rclpy QoS (Jazzy ``rclpy.qos``).

``qos_settings`` is the mapping on plain values (testable without ROS); ``to_rclpy_qos``
builds the ``rclpy.qos.QoSProfile`` and is only called under ROS.
"""

from __future__ import annotations

from typing import Any

from gait_contract.topics import QosProfile

__all__ = ['qos_settings', 'to_rclpy_qos']


def qos_settings(profile: QosProfile) -> dict[str, Any]:
    """``{'history', 'depth', 'reliability', 'durability'}`` with rclpy's policy names.

    History is always ``KEEP_LAST`` with the profile's depth; ``reliable`` selects
    ``RELIABLE`` or ``BEST_EFFORT``; ``transient_local`` selects ``TRANSIENT_LOCAL`` (latched:
    late joiners get the last ``depth`` messages) or ``VOLATILE``.
    """
    if profile.depth < 1:
        raise ValueError(f'QoS depth must be >= 1 with KEEP_LAST, got {profile.depth}')
    return {
        'history': 'KEEP_LAST',
        'depth': int(profile.depth),
        'reliability': 'RELIABLE' if profile.reliable else 'BEST_EFFORT',
        'durability': 'TRANSIENT_LOCAL' if profile.transient_local else 'VOLATILE',
    }


def to_rclpy_qos(profile: QosProfile) -> Any:
    """The ``rclpy.qos.QoSProfile`` of ``profile`` (imports rclpy)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    s = qos_settings(profile)
    return QoSProfile(
        history=HistoryPolicy[s['history']],
        depth=s['depth'],
        reliability=ReliabilityPolicy[s['reliability']],
        durability=DurabilityPolicy[s['durability']],
    )
