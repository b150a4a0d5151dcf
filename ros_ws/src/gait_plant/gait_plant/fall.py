"""When a walk has fallen: the plant leaves the region of walking (issue 15).

A walk the MPC cannot follow must end, not wind its segments round for minutes. After every
control interval the plant node asks ``fall_reason``: a non-finite state, a segment angle
beyond ``max_segment_angle_rad`` from the vertical (walking stays within about 1.2 rad: a
shin in early swing), or the hip lower than ``min_hip_height_fraction`` of the leg length
(thigh + shin) above the stance ankle (walking keeps it above about 0.9). The walk then ends
as ``fell`` at that time (``/gait/run_status``), and the run goes on to close its outputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from gait_contract.errors import ConfigError

__all__ = ['FallLimits', 'fall_reason']


@dataclass(frozen=True)
class FallLimits:
    """The region of walking (SI units; see the module docstring)."""

    max_segment_angle_rad: float = 2.0
    """Largest |segment angle| from the vertical (rad), default 2.0 (115 deg)."""
    min_hip_height_fraction: float = 0.5
    """Lowest hip height above the stance ankle, in leg lengths, default 0.5."""

    PARAMETERS: ClassVar[dict[str, Any]] = {
        'plant.fall.max_segment_angle_rad': 2.0,
        'plant.fall.min_hip_height_fraction': 0.5,
    }

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_segment_angle_rad) and self.max_segment_angle_rad > 0):
            raise ConfigError('plant.fall.max_segment_angle_rad', self.max_segment_angle_rad,
                              'an angle > 0 (rad)')
        if not (math.isfinite(self.min_hip_height_fraction)
                and self.min_hip_height_fraction < 1):
            raise ConfigError('plant.fall.min_hip_height_fraction',
                              self.min_hip_height_fraction, 'a fraction < 1 of the leg length')

    @classmethod
    def from_parameters(cls, get: Callable[[str], Any]) -> FallLimits:
        """Read ``PARAMETERS`` through ``get``."""
        return cls(float(get('plant.fall.max_segment_angle_rad')),
                   float(get('plant.fall.min_hip_height_fraction')))


def fall_reason(x: np.ndarray, angles: np.ndarray, hip_height_m: float, leg_length_m: float,
                limits: FallLimits) -> str | None:
    """Why the state is outside the region of walking, or ``None`` while it walks.

    Args:
        x: the plant state (any coordinates; only its finiteness is checked).
        angles: the segment angles (rad), anatomical order.
        hip_height_m: hip above the stance ankle (m).
        leg_length_m: thigh + shin length (m).
        limits: the region.
    """
    if not (np.all(np.isfinite(x)) and math.isfinite(hip_height_m)):
        return 'non-finite state'
    worst = float(np.max(np.abs(angles)))
    if worst > limits.max_segment_angle_rad:
        return f'a segment {math.degrees(worst):.0f} deg from the vertical'
    if hip_height_m < limits.min_hip_height_fraction * leg_length_m:
        return (f'hip {hip_height_m:.2f} m above the stance ankle '
                f'(< {limits.min_hip_height_fraction:g} leg lengths)')
    return None
