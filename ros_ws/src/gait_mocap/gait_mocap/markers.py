"""Stick figures of sagittal joint points as ``MarkerArrayRecord`` (``/mocap/markers``).

World frame REP-103 (x forward, y left, z up), metres: sagittal ``x`` -> world ``x``,
sagittal ``y`` (up) -> world ``z``; the right leg is drawn at ``y = -0.1`` m, the left leg at
``y = +0.1`` m, trunk and pelvis centre at ``y = 0``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from gait_contract.records import LineStrip, MarkerArrayRecord

__all__ = ['LEG_OFFSET_M', 'NAMESPACE', 'stick_figure']

LEG_OFFSET_M = 0.1
"""Lateral offset of each leg from the midline (m)."""
NAMESPACE = 'mocap'

_RIGHT_RGBA = (0.85, 0.25, 0.2, 1.0)
_LEFT_RGBA = (0.2, 0.4, 0.9, 1.0)
_TRUNK_RGBA = (0.5, 0.5, 0.5, 1.0)


def _world(point: NDArray[np.float64], lateral: float, x_offset: float) -> list[float]:
    return [float(point[0]) - x_offset, lateral, float(point[1])]


def stick_figure(
    points: Mapping[str, NDArray[np.float64]],
    stamp_s: float,
    *,
    x_offset_m: float = 0.0,
    frame_id: str = 'world',
    namespace: str = NAMESPACE,
) -> MarkerArrayRecord:
    """Line strips of one frame: trunk, pelvis, and each leg hip-knee-ankle(-heel-toe-ankle).

    Args:
        points: joint name -> sagittal point (2,), m (x progression, y up); needs ``pelvis``,
            ``neck`` and ``{right,left}_{hip,knee,ankle}``; ``_heel``/``_toe`` draw the foot.
        stamp_s: stamp (s, run clock).
        x_offset_m: subtracted from every ``x`` (m).
        frame_id: frame of the points.
        namespace: marker namespace.
    """
    strips = [
        LineStrip(namespace, 0, [_world(points['pelvis'], 0.0, x_offset_m),
                                 _world(points['neck'], 0.0, x_offset_m)], _TRUNK_RGBA),
        LineStrip(namespace, 1, [_world(points['right_hip'], -LEG_OFFSET_M, x_offset_m),
                                 _world(points['pelvis'], 0.0, x_offset_m),
                                 _world(points['left_hip'], LEG_OFFSET_M, x_offset_m)],
                  _TRUNK_RGBA),
    ]
    for k, (side, lateral, rgba) in enumerate((('right', -LEG_OFFSET_M, _RIGHT_RGBA),
                                               ('left', LEG_OFFSET_M, _LEFT_RGBA))):
        chain = [f'{side}_hip', f'{side}_knee', f'{side}_ankle']
        if f'{side}_heel' in points and f'{side}_toe' in points:
            chain += [f'{side}_heel', f'{side}_toe', f'{side}_ankle']
        strips.append(LineStrip(namespace, 2 + k,
                                [_world(points[name], lateral, x_offset_m) for name in chain],
                                rgba))
    return MarkerArrayRecord(stamp_s=float(stamp_s), strips=tuple(strips), frame_id=frame_id)
