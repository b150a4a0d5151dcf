"""Sagittal-plane segment angles of a trial (DESIGN sections 2 and 13).

The sagittal plane is spanned by the progression direction and the vertical:

* vertical = the file's up axis (``MocapTrial.up_axis``/``up_sign``);
* progression = the principal horizontal direction of the pelvis path, oriented along its net
  displacement; when the pelvis travels less than 0.3 m (treadmill, standing) the mean
  horizontal heel-to-toe direction of the feet is used instead.

Sagittal coordinates of a point ``p`` (m): ``x = (p - pelvis_0) . e_progression`` (0 at the
pelvis of the first kept frame) and ``y = height above the ground``, the ground being the
median over frames of the lowest foot point (toe or heel) of that frame.

Segment angles (rad), absolute from the vertical, counter-clockwise positive seen from the
subject's right side walking to +x (``gait_contract.joints``), order ``SEGMENTS``:

* thigh = hip joint -> knee joint, shin = knee joint -> ankle joint, for a distal-minus-proximal
  vector ``(dx, dy)``: ``theta = atan2(dx, -dy)`` (positive swings the distal end forward);
* trunk = pelvis -> neck: ``psi = atan2(-dx, dy)`` (positive leans the trunk back).

Gait-lab joint angles (rad, [right, left]): hip flexion = thigh angle - trunk angle (the model
has no pelvis segment, so the trunk line stands in for the pelvis), knee flexion = thigh angle -
shin angle (0 straight, positive flexed).

Rates (rad/s) are the time derivative (``numpy.gradient``) of the angles after the low-pass
filter gait labs use: a 2nd-order Butterworth run forward and backward (``filtfilt``: zero lag,
4th order in effect) at 6 Hz, the design cut-off corrected for the double pass by Winter's
factor 0.802 (Winter, Biomechanics and Motor Control of Human Movement, 4th ed., 2009, 3.4.4).
The angles themselves are kept raw.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, filtfilt

from gait_contract.errors import GaitInputError
from gait_contract.joints import SEGMENTS
from gait_mocap.trial import CANONICAL_JOINTS, MocapTrial

__all__ = [
    'CUTOFF_HZ',
    'SagittalKinematics',
    'lowpass',
    'sagittal_angles',
    'sagittal_kinematics',
    'smoothed_derivative',
]

CUTOFF_HZ = 6.0
"""Low-pass cut-off for rates (Hz)."""
_WINTER_DOUBLE_PASS = 0.802
_MIN_TRAVEL_M = 0.3


@dataclass(frozen=True)
class SagittalKinematics:
    """Sagittal segment angles, rates and joint points of one trial.

    Attributes:
        source: file name.
        rate_hz: sample rate (Hz).
        times_s: sample times, shape (n,), s (the trial's clock).
        angles: segment angles, shape (n, 5), rad, order ``SEGMENTS``, convention above.
        rates: smoothed angle rates, shape (n, 5), rad/s, order ``SEGMENTS``.
        points: joint name -> sagittal positions, shape (n, 2), m, (x progression, y up from
            the ground); the canonical joints plus ``'hip_centre'`` (midpoint of the hips).
        hip_flexion: shape (n, 2), rad, [right, left].
        knee_flexion: shape (n, 2), rad, [right, left].
        height_m: subject stature (m) from the file or estimated from the skeleton.
        thigh_length_m: hip-to-knee length of the skeleton (m).
        shin_length_m: knee-to-ankle length of the skeleton (m).
        progression: unit progression direction in file axes, shape (3,) (zeros if synthetic).
        dropped_frames: file frames dropped at the start (see ``MocapTrial``).
        notes: remarks carried from the reader and added here.
        unit: the file's length unit.
        n_file_frames: frames in the file.
    """

    source: str
    rate_hz: float
    times_s: NDArray[np.float64]
    angles: NDArray[np.float64]
    rates: NDArray[np.float64]
    points: dict[str, NDArray[np.float64]]
    hip_flexion: NDArray[np.float64]
    knee_flexion: NDArray[np.float64]
    height_m: float
    thigh_length_m: float
    shin_length_m: float
    progression: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    dropped_frames: tuple[int, ...] = ()
    notes: tuple[str, ...] = ()
    unit: str = 'm'
    n_file_frames: int = 0

    @property
    def n_frames(self) -> int:
        """Number of samples."""
        return int(self.times_s.size)

    def hip_centre(self) -> NDArray[np.float64]:
        """Sagittal hip-joint-centre midpoint, shape (n, 2), m."""
        return self.points['hip_centre']


def lowpass(values: NDArray[np.float64], rate_hz: float,
            cutoff_hz: float = CUTOFF_HZ) -> NDArray[np.float64]:
    """Zero-lag low-pass (2nd-order Butterworth, forward and backward) along axis 0.

    Returns the input unchanged when the cut-off is at or above the Nyquist frequency.

    Raises:
        GaitInputError: fewer than 10 samples.
    """
    values = np.asarray(values, dtype=float)
    if values.shape[0] < 10:
        raise GaitInputError(f'only {values.shape[0]} samples: too short to filter')
    wn = cutoff_hz / _WINTER_DOUBLE_PASS / (0.5 * rate_hz)
    if wn >= 1.0:
        return values.copy()
    b, a = butter(2, wn)
    return filtfilt(b, a, values, axis=0, padlen=min(3 * max(len(a), len(b)), values.shape[0] - 1))


def smoothed_derivative(values: NDArray[np.float64], times_s: NDArray[np.float64],
                        rate_hz: float) -> NDArray[np.float64]:
    """Time derivative of ``lowpass(values)`` along axis 0 (units of values per s)."""
    return np.gradient(lowpass(values, rate_hz), np.asarray(times_s, dtype=float), axis=0)


def sagittal_angles(points: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
    """The five segment angles from sagittal joint points.

    Args:
        points: ``pelvis``, ``neck``, ``{right,left}_{hip,knee,ankle}`` -> (n, 2) m.

    Returns:
        Shape (n, 5), rad, order ``SEGMENTS``, unwrapped in time.
    """
    def limb(top: str, bottom: str) -> NDArray[np.float64]:
        d = points[bottom] - points[top]
        return np.arctan2(d[:, 0], -d[:, 1])

    trunk_vec = points['neck'] - points['pelvis']
    columns = {
        'trunk': np.arctan2(-trunk_vec[:, 0], trunk_vec[:, 1]),
        'right_thigh': limb('right_hip', 'right_knee'),
        'left_thigh': limb('left_hip', 'left_knee'),
        'right_shin': limb('right_knee', 'right_ankle'),
        'left_shin': limb('left_knee', 'left_ankle'),
    }
    return np.unwrap(np.stack([columns[s] for s in SEGMENTS], axis=1), axis=0)


def _progression(trial: MocapTrial, horizontal: list[int]) -> tuple[NDArray[np.float64], str]:
    pelvis = trial.joints['pelvis'][:, horizontal]
    travel = pelvis[-1] - pelvis[0]
    if np.linalg.norm(travel) >= _MIN_TRAVEL_M:
        centred = pelvis - pelvis.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        direction = vt[0] * np.sign(vt[0] @ travel)
        return direction, ''
    feet = [trial.joints[f'{s}_toe'] - trial.joints[f'{s}_heel'] for s in ('right', 'left')]
    direction = np.mean(np.concatenate(feet), axis=0)[horizontal]
    if np.linalg.norm(direction) < 1e-9:
        raise GaitInputError(f'{trial.source}: cannot find the walking direction')
    return direction / np.linalg.norm(direction), (
        f'pelvis travels {np.linalg.norm(travel):.2f} m only: progression taken from the '
        'feet (heel-to-toe direction)')


def sagittal_kinematics(trial: MocapTrial) -> SagittalKinematics:
    """Project a trial into the sagittal plane and compute angles and rates.

    Raises:
        GaitInputError: too few frames, no walking direction.
    """
    if trial.n_frames < 10:
        raise GaitInputError(f'{trial.source}: only {trial.n_frames} frames, too short')
    horizontal = [k for k in range(3) if k != trial.up_axis]
    direction, note = _progression(trial, horizontal)
    e_prog = np.zeros(3)
    e_prog[horizontal] = direction
    origin = trial.joints['pelvis'][0]
    feet = np.stack([trial.up_sign * trial.joints[name][:, trial.up_axis]
                     for name in ('right_toe', 'left_toe', 'right_heel', 'left_heel')])
    ground = float(np.median(feet.min(axis=0)))
    points = {}
    for name in CANONICAL_JOINTS:
        p = trial.joints[name]
        points[name] = np.stack(
            [(p - origin) @ e_prog, trial.up_sign * p[:, trial.up_axis] - ground], axis=1)
    points['hip_centre'] = 0.5 * (points['right_hip'] + points['left_hip'])
    angles = sagittal_angles(points)
    rates = smoothed_derivative(angles, trial.times_s, trial.rate_hz)
    idx = {s: i for i, s in enumerate(SEGMENTS)}
    hip_flexion = np.stack([angles[:, idx[f'{s}_thigh']] - angles[:, idx['trunk']]
                            for s in ('right', 'left')], axis=1)
    knee_flexion = np.stack([angles[:, idx[f'{s}_thigh']] - angles[:, idx[f'{s}_shin']]
                             for s in ('right', 'left')], axis=1)
    notes = trial.notes + ((note,) if note else ())
    return SagittalKinematics(
        source=trial.source,
        rate_hz=trial.rate_hz,
        times_s=trial.times_s,
        angles=angles,
        rates=rates,
        points=points,
        hip_flexion=hip_flexion,
        knee_flexion=knee_flexion,
        height_m=trial.height_m,
        thigh_length_m=trial.thigh_length_m,
        shin_length_m=trial.shin_length_m,
        progression=e_prog,
        dropped_frames=trial.dropped_frames,
        notes=notes,
        unit=trial.unit,
        n_file_frames=trial.n_file_frames,
    )
