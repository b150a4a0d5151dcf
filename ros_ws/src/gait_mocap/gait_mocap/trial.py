"""A motion-capture trial reduced to the joint centres of a sagittal 5-link model.

``MocapTrial`` is what every reader (BVH, C3D) returns: canonical joint-centre paths in metres
in the file's own axes, plus the skeleton's segment lengths and the subject height. It also
holds the helpers the readers share: length-unit detection, up-axis detection, and the
generic detection of an artificial first pose (T-pose) and a start-up transient.

Times: ``times_s`` are the file's own frame times of the *kept* frames (BVH: frame index x
Frame Time, so a trial whose first 8 frames were dropped starts at 8 x Frame Time; C3D: the
absolute trial time, ``(first_frame + index) / rate``, the clock of the C3D EVENT group).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import GaitInputError, JointNameError

__all__ = [
    'CANONICAL_JOINTS',
    'LEG_JOINTS',
    'UNIT_SCALES',
    'MocapTrial',
    'SEED_HIP_TO_ANKLE_FRACTION',
    'detect_start_frames',
    'detect_unit',
    'detect_up_axis',
    'unit_scale',
]

CANONICAL_JOINTS: tuple[str, ...] = (
    'pelvis', 'neck',
    'right_hip', 'left_hip', 'right_knee', 'left_knee', 'right_ankle', 'left_ankle',
    'right_toe', 'left_toe', 'right_heel', 'left_heel',
)
"""Joint centres every trial carries (m, file axes). ``pelvis`` is the BVH root or the
midpoint of the hip joint centres; ``neck`` the base of the neck / C7; toe and heel are foot
points (the heel may be estimated, see the reader's notes)."""

LEG_JOINTS: tuple[str, ...] = (
    'right_hip', 'left_hip', 'right_knee', 'left_knee', 'right_ankle', 'left_ankle',
)
"""The joints a file must provide (directly or by a published estimate)."""

UNIT_SCALES: dict[str, float] = {
    'm': 1.0, 'cm': 0.01, 'mm': 0.001, 'in': 0.0254, 'cmu': 0.056444,
}
"""Metres per file unit. ``cmu`` is the CMU ASF/AMC unit (MotionBuilder-friendly CMU BVH
files): metres = units x 0.056444 (CMU mocap documentation)."""

SEED_HIP_TO_ANKLE_FRACTION = 0.5208 - 0.0385
"""Hip-joint-to-ankle-joint height as a fraction of stature in the seed's anthropometry
(hip height 0.5208 H minus foot height 0.0385 H, DESIGN section 3). Used to estimate the
stature of a skeleton that does not record it, so that the model's legs
(``La + Lb = 0.4823 H``) have the skeleton's length."""

_TYPICAL_LEG_M = 0.82
_LEG_RANGE_M = (0.3, 1.4)


@dataclass(frozen=True)
class MocapTrial:
    """Joint-centre paths of one trial.

    Attributes:
        source: file name (for messages and reports).
        rate_hz: capture rate (Hz).
        times_s: times of the kept frames, shape (n,), s (see the module docstring).
        joints: canonical name (``CANONICAL_JOINTS``) -> positions, shape (n, 3), m, file axes.
        up_axis: index (0, 1, 2) of the file axis that points up (times ``up_sign``).
        unit_scale: metres per file unit used for the conversion.
        dropped_frames: indices (in the file) of frames removed at the start.
        notes: human-readable remarks (what was dropped and why, what was estimated).
        unit: name of the length unit (a key of ``UNIT_SCALES``, or ``'file'``).
        up_sign: +1 if ``+up_axis`` is up, -1 if ``-up_axis`` is up.
        height_m: subject stature (m), from the file or estimated (see ``notes``).
        thigh_length_m: hip-joint to knee-joint distance (m), both sides averaged.
        shin_length_m: knee-joint to ankle-joint distance (m), both sides averaged.
        n_file_frames: number of frames in the file before dropping.
    """

    source: str
    rate_hz: float
    times_s: NDArray[np.float64]
    joints: dict[str, NDArray[np.float64]]
    up_axis: int
    unit_scale: float
    dropped_frames: tuple[int, ...] = ()
    notes: tuple[str, ...] = ()
    unit: str = 'm'
    up_sign: int = 1
    height_m: float = float('nan')
    thigh_length_m: float = float('nan')
    shin_length_m: float = float('nan')
    n_file_frames: int = field(default=0)

    def __post_init__(self) -> None:
        times = np.asarray(self.times_s, dtype=float).reshape(-1)
        missing = [name for name in CANONICAL_JOINTS if name not in self.joints]
        if missing:
            raise JointNameError(f'{self.source}: trial lacks joints {missing}')
        joints = {}
        for name in CANONICAL_JOINTS:
            arr = np.asarray(self.joints[name], dtype=float)
            if arr.shape != (times.size, 3):
                raise ValueError(f'joint {name} has shape {arr.shape}, expected ({times.size}, 3)')
            joints[name] = arr
        object.__setattr__(self, 'times_s', times)
        object.__setattr__(self, 'joints', joints)
        if not self.n_file_frames:
            object.__setattr__(self, 'n_file_frames', times.size + len(self.dropped_frames))

    @property
    def n_frames(self) -> int:
        """Number of kept frames."""
        return int(self.times_s.size)


def unit_scale(unit: str) -> float:
    """Metres per ``unit`` (a key of ``UNIT_SCALES``, case-insensitive).

    Raises:
        GaitInputError: unknown unit.
    """
    key = unit.strip().lower()
    if key not in UNIT_SCALES:
        raise GaitInputError(f'unknown length unit {unit!r}: expected one of {sorted(UNIT_SCALES)}')
    return UNIT_SCALES[key]


def detect_unit(leg_length: float, source: str) -> tuple[str, float]:
    """Choose the length unit from the hip-to-ankle leg length in file units.

    The unit whose scaled leg length is closest (in ratio) to a typical adult 0.82 m wins,
    among those that put it in 0.3-1.4 m.

    Returns:
        (unit name, metres per unit).

    Raises:
        GaitInputError: no unit gives a plausible leg length (pass ``unit`` explicitly).
    """
    best: tuple[float, str] | None = None
    for name, scale in UNIT_SCALES.items():
        metres = leg_length * scale
        if _LEG_RANGE_M[0] <= metres <= _LEG_RANGE_M[1]:
            score = abs(np.log(metres / _TYPICAL_LEG_M))
            if best is None or score < best[0]:
                best = (score, name)
    if best is None:
        raise GaitInputError(
            f'{source}: cannot detect the length unit (hip-to-ankle length {leg_length:g} file '
            f'units is implausible in every unit {sorted(UNIT_SCALES)}); pass the unit explicitly')
    return best[1], UNIT_SCALES[best[1]]


def detect_up_axis(
    hip: NDArray[np.float64], ankle: NDArray[np.float64], source: str,
) -> tuple[int, int]:
    """The file axis pointing up: the dominant component of mean(hip - ankle).

    Args:
        hip: hip-joint positions, shape (n, 3) (any unit).
        ankle: ankle-joint positions, shape (n, 3).
        source: file name for messages.

    Returns:
        (axis index, sign).

    Raises:
        GaitInputError: the legs are not roughly vertical (no clear up axis).
    """
    mean = np.mean(np.asarray(hip) - np.asarray(ankle), axis=0)
    axis = int(np.argmax(np.abs(mean)))
    norm = float(np.linalg.norm(mean))
    if norm == 0.0 or abs(mean[axis]) < 0.8 * norm:
        raise GaitInputError(f'{source}: cannot find the up axis (hip-to-ankle mean {mean})')
    return axis, 1 if mean[axis] > 0 else -1


def detect_start_frames(
    segments: list[NDArray[np.float64]],
    rotations_deg: NDArray[np.float64] | None,
    rate_hz: float,
) -> tuple[tuple[int, ...], tuple[str, ...]]:
    """Find an artificial first pose and a start-up transient, generically.

    Two tests, no fixed frame count:

    1. *Artificial first pose* (e.g. a converter's T-pose): the largest frame-to-frame change
       of any rotation channel between frames 0 and 1 exceeds 3 times the largest such change
       anywhere in the middle 60 % of the trial.
    2. *Start-up transient*: the angular acceleration of the segment directions (central second
       difference of the unit vectors, largest over the given segments, deg/s^2) is compared
       with twice its median over the middle 60 % of the trial; the transient ends at the
       first frame that starts a run of three frames below that threshold. A transient that
       does not end within the first quarter of the trial is not dropped (it is noted).

    Args:
        segments: segment vectors, each shape (n, 3) (distal minus proximal joint).
        rotations_deg: rotation channels, shape (n, k) in degrees, or None.
        rate_hz: capture rate (Hz).

    Returns:
        (indices of the frames to drop, notes explaining why).
    """
    n = segments[0].shape[0]
    notes: list[str] = []
    if n < 20:
        return (), ()
    lo, hi = n // 5, n - n // 5
    start = 0
    if rotations_deg is not None and rotations_deg.shape[1] > 0:
        step = np.abs((np.diff(rotations_deg, axis=0) + 180.0) % 360.0 - 180.0).max(axis=1)
        typical = float(step[lo:hi].max())
        if step[0] > 3.0 * max(typical, 1e-6):
            start = 1
            notes.append(
                f'frame 0 dropped: an artificial pose (e.g. a T-pose); its rotations jump '
                f'{step[0]:.0f} deg to frame 1, {step[0] / max(typical, 1e-6):.1f}x the largest '
                f'frame-to-frame change in mid-trial')
    accel = np.zeros(n - start)
    for seg in segments:
        length = np.linalg.norm(seg[start:], axis=1, keepdims=True)
        # (a segment of zero length, two joints at one point, has no direction: left at 0)
        unit = np.divide(seg[start:], length, out=np.zeros_like(seg[start:], dtype=float),
                         where=length > 0)
        acc = np.zeros(n - start)
        acc[1:-1] = np.linalg.norm(unit[2:] - 2.0 * unit[1:-1] + unit[:-2], axis=1)
        accel = np.maximum(accel, np.degrees(acc) * rate_hz**2)
    accel[0], accel[-1] = accel[1], accel[-2]
    threshold = max(2.0 * float(np.median(accel[lo - start:hi - start])), 1000.0)
    calm = accel < threshold
    end = next((k for k in range(calm.size - 2) if calm[k:k + 3].all()), None)
    if end is None or end > (n - start) // 4:
        if end is not None:
            notes.append(f'a start-up transient seems to last {end} frames; not dropped')
        end = 0
    if end > 0:
        notes.append(
            f'frames {start}-{start + end - 1} dropped: start-up transient (segment angular '
            f'acceleration up to {accel[:end].max():.0f} deg/s^2, above twice the mid-trial '
            f'median, {threshold:.0f} deg/s^2)')
    return tuple(range(start + end)), tuple(notes)
