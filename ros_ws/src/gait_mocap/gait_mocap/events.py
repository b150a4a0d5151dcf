"""Gait events from foot kinematics: Zeni, Richards and Higginson (2008).

Zeni JA, Richards JG, Higginson JS. "Two simple methods for determining gait events during
treadmill and overground walking using kinematic data." Gait & Posture 27(4):710-714, 2008.
The coordinate-based method: along the progression direction and relative to the pelvis
(sacrum in the paper), heel strike is a maximum of the heel's position (the heel furthest in
front of the pelvis) and toe off a minimum of the toe's position (furthest behind).

Here the positions are the sagittal ``x`` of ``SagittalKinematics.points`` minus the pelvis
``x``, low-pass filtered (``segments.lowpass``, 6 Hz) before the extrema are taken. An extremum
counts when it is at least 0.5 s from the next one of its kind on that foot (a stride is
longer) and stands out by at least 30 % of the signal's 5-95 % range and 5 cm. A foot whose
signal spans less than 10 cm does not walk: no events. Event times are frame times.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.signal import find_peaks

from gait_mocap.segments import SagittalKinematics, lowpass

__all__ = ['SIDES', 'GaitEvents', 'detect_gait_events', 'swing_knee_flexion_peaks']

SIDES: tuple[str, str] = ('right', 'left')
_MIN_SEPARATION_S = 0.5
_MIN_PROMINENCE_FRACTION = 0.3
_MIN_PROMINENCE_M = 0.05
_MIN_RANGE_M = 0.10


def _empty() -> dict[str, NDArray[np.float64]]:
    return {s: np.zeros(0) for s in SIDES}


@dataclass(frozen=True)
class GaitEvents:
    """Heel strikes and toe offs per side.

    Attributes:
        heel_strikes: ``'right'``/``'left'`` -> times (s, trial clock), increasing.
        toe_offs: ``'right'``/``'left'`` -> times (s), increasing.
        method: how they were found.
    """

    heel_strikes: dict[str, NDArray[np.float64]] = field(default_factory=_empty)
    toe_offs: dict[str, NDArray[np.float64]] = field(default_factory=_empty)
    method: str = 'Zeni et al. 2008 (heel/toe relative to pelvis along progression)'

    def __post_init__(self) -> None:
        for name in ('heel_strikes', 'toe_offs'):
            table = getattr(self, name)
            object.__setattr__(self, name, {
                s: np.sort(np.asarray(table.get(s, ()), dtype=float).reshape(-1)) for s in SIDES})

    def sequence(self) -> list[tuple[float, str, str]]:
        """All events in time order as ``(time_s, side, 'heel_strike' | 'toe_off')``."""
        items = [(float(t), s, 'heel_strike') for s in SIDES for t in self.heel_strikes[s]]
        items += [(float(t), s, 'toe_off') for s in SIDES for t in self.toe_offs[s]]
        return sorted(items)

    def count(self) -> dict[str, dict[str, int]]:
        """``{'right': {'heel_strikes': n, 'toe_offs': m}, 'left': {...}}``."""
        return {s: {'heel_strikes': int(self.heel_strikes[s].size),
                    'toe_offs': int(self.toe_offs[s].size)} for s in SIDES}


def _extrema(signal: NDArray[np.float64], rate_hz: float) -> NDArray[np.intp]:
    lo, hi = np.percentile(signal, [5.0, 95.0])
    spread = hi - lo
    if spread < _MIN_RANGE_M:
        return np.zeros(0, dtype=np.intp)
    peaks, _ = find_peaks(
        signal,
        distance=max(1, round(_MIN_SEPARATION_S * rate_hz)),
        prominence=max(_MIN_PROMINENCE_FRACTION * spread, _MIN_PROMINENCE_M),
    )
    return peaks.astype(np.intp)


def detect_gait_events(kin: SagittalKinematics) -> GaitEvents:
    """Heel strikes and toe offs of both feet (Zeni et al. 2008, see the module docstring).

    Args:
        kin: sagittal kinematics with ``points`` for pelvis, heels and toes.

    Returns:
        The events (possibly none for a foot that does not walk).
    """
    pelvis_x = kin.points['pelvis'][:, 0]
    heel_strikes, toe_offs = {}, {}
    for side in SIDES:
        heel = lowpass(kin.points[f'{side}_heel'][:, 0] - pelvis_x, kin.rate_hz)
        toe = lowpass(kin.points[f'{side}_toe'][:, 0] - pelvis_x, kin.rate_hz)
        heel_strikes[side] = kin.times_s[_extrema(heel, kin.rate_hz)]
        toe_offs[side] = kin.times_s[_extrema(-toe, kin.rate_hz)]
    return GaitEvents(heel_strikes=heel_strikes, toe_offs=toe_offs)


def swing_knee_flexion_peaks(kin: SagittalKinematics,
                             events: GaitEvents) -> dict[str, NDArray[np.float64]]:
    """Peak knee flexion (rad) of every complete swing phase (toe off to next heel strike).

    Returns:
        ``'right'``/``'left'`` -> peaks, one per swing, in time order.
    """
    out = {}
    for k, side in enumerate(SIDES):
        peaks = []
        for t_off in events.toe_offs[side]:
            later = events.heel_strikes[side][events.heel_strikes[side] > t_off]
            if later.size:
                window = (kin.times_s >= t_off) & (kin.times_s <= later[0])
                peaks.append(float(kin.knee_flexion[window, k].max()))
        out[side] = np.array(peaks)
    return out
