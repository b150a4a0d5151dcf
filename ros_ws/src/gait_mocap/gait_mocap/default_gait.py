"""The bundled default gait: a smooth periodic walk, so ``gait-sim run`` works with no data.

Origin (issue 3, "Default gait"): measured from real walking, CMU Graphics Lab motion capture
subject 07, trials 01, 03 and 06 (``mocap.cs.cmu.edu``, cgspeed "Daz-friendly" BVH), 4 right
strides; thigh = hip joint to knee joint, shin = knee to ankle, trunk = pelvis root to neck;
sign convention of DESIGN section 2 (``gait_contract.joints``). Each segment angle, in degrees,
is a 6-harmonic Fourier series of the stride phase ``p`` in [0, 1), ``p = 0`` at right heel
strike::

    theta(p) = a0 + sum_{h=1..6} (a_h cos(2 pi h p) + b_h sin(2 pi h p))

Fit residual below 0.6 deg; stride-to-stride spread of the data about 1.5 deg. Stride period
1.154 s. Gait events (stride phase): right heel strike 0, left toe off 0.117, left heel strike
0.496, right toe off 0.601. Subject defaults: mass 70 kg, height 1.78 m (the seed's).

Rates are the exact derivatives of the series. Joint points (for the stick figure and for the
hip velocity that ``steps.plan_steps`` matches) come from a pinned-foot construction with the
seed's segment lengths at 1.78 m (thigh ``(0.5208 - 0.2844) H``, shin ``(0.2844 - 0.0385) H``,
ankle ``0.0385 H`` above the ground). In single support the hip moves with the velocity the
stance leg gives it with its ankle pinned. In double support (heel strike to the other foot's
toe off) the two legs disagree: like the captured walkers, the newly striking leg's rates give
a hip almost at rest, the trailing leg's a hip at walking speed. So the hip velocity is blended
linearly in time from the trailing leg's (at heel strike) to the new stance leg's (at toe
off), which keeps it continuous: mean forward speed 1.08 m/s, stride length 1.24 m. Integrated
over a stride, the vertical velocity leaves a 2.4 cm drop (the angles do not close with those
lengths); it is removed as a constant vertical velocity (0.02 m/s). Trunk length (pelvis to
neck) ``(0.818 - 0.5208) H``; the feet are drawn flat
(heel 0.05 m behind, toe 0.15 m in front of the ankle, at the ground), for display only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import GaitInputError
from gait_contract.joints import SEGMENTS
from gait_mocap.events import GaitEvents
from gait_mocap.segments import SagittalKinematics

__all__ = [
    'COEFFICIENTS_DEG',
    'DEFAULT_HEIGHT_M',
    'DEFAULT_MASS_KG',
    'EVENT_PHASES',
    'SOURCE',
    'STRIDE_PERIOD_S',
    'default_events',
    'default_kinematics',
    'default_schedule_lengths',
    'segment_angles_at_phase',
]

SOURCE = 'default gait (CMU subject 07, trials 01/03/06)'
STRIDE_PERIOD_S = 1.154
DEFAULT_MASS_KG = 70.0
DEFAULT_HEIGHT_M = 1.78
EVENT_PHASES: dict[str, float] = {
    'right_heel_strike': 0.0,
    'left_toe_off': 0.117,
    'left_heel_strike': 0.496,
    'right_toe_off': 0.601,
}
"""Gait events as stride phase (right heel strike = 0)."""

COEFFICIENTS_DEG: dict[str, tuple[float, ...]] = {
    # a0 | a1, b1 | a2, b2 | a3, b3 | a4, b4 | a5, b5 | a6, b6
    'trunk': (-0.305, 0.833, -0.175, -1.199, -0.060, 0.016, -0.173,
              -0.361, -0.247, -0.025, -0.079, 0.018, -0.108),
    'right_thigh': (17.089, 25.172, 3.670, -6.737, -4.708, -0.389, 3.553,
                    -0.002, -0.806, -0.611, 0.044, 0.376, 0.310),
    'left_thigh': (15.531, -25.403, -4.141, -6.738, -5.715, 1.177, -2.664,
                   -0.107, -0.560, 0.845, 0.465, 0.400, 0.833),
    'right_shin': (-24.295, 14.940, 14.827, 12.114, -0.182, 1.510, -3.255,
                   1.302, -0.225, 0.568, -0.273, -0.034, -0.329),
    'left_shin': (-22.132, -15.114, -17.162, 13.031, -0.200, -1.675, 3.655,
                  1.061, -0.594, -0.717, -0.010, -0.141, -0.796),
}
"""Fourier coefficients (deg) per segment: a0, then (a_h, b_h) for h = 1..6."""

_FOOT_HEIGHT = 0.0385
_HIP_HEIGHT = 0.5208
_KNEE_HEIGHT = 0.2844
_NECK_HEIGHT = 0.818
_HEEL_BACK_M = 0.05
_RIGHT_WEIGHT_PHASES = (
    EVENT_PHASES['right_heel_strike'], EVENT_PHASES['left_toe_off'],
    EVENT_PHASES['left_heel_strike'], EVENT_PHASES['right_toe_off'], 1.0,
)
"""Phases where the right leg's share of the hip velocity is 0, 1, 1, 0, 0 (linear between)."""
_TOE_FRONT_M = 0.15


def default_schedule_lengths(height_m: float = DEFAULT_HEIGHT_M) -> tuple[float, float]:
    """(thigh, shin) lengths (m) of the seed's regression at ``height_m``."""
    return (_HIP_HEIGHT - _KNEE_HEIGHT) * height_m, (_KNEE_HEIGHT - _FOOT_HEIGHT) * height_m


def segment_angles_at_phase(phase: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                  NDArray[np.float64]]:
    """Angles (rad) and d(angle)/d(phase) (rad per stride) at stride phases, shape (n, 5)."""
    p = np.asarray(phase, dtype=float).reshape(-1, 1)
    harmonics = np.arange(1, 7).reshape(1, -1)
    arg = 2.0 * np.pi * harmonics * p
    angles, slopes = [], []
    for name in SEGMENTS:
        c = np.asarray(COEFFICIENTS_DEG[name])
        a, b = c[1::2], c[2::2]
        angles.append(c[0] + (np.cos(arg) * a + np.sin(arg) * b).sum(axis=1))
        slopes.append((2.0 * np.pi * harmonics * (-np.sin(arg) * a + np.cos(arg) * b)).sum(axis=1))
    return np.radians(np.stack(angles, axis=1)), np.radians(np.stack(slopes, axis=1))


def _check(strides: int, rate_hz: float) -> None:
    if int(strides) != strides or strides < 1:
        raise GaitInputError(f'default gait: strides={strides}, expected an integer >= 1')
    if not (np.isfinite(rate_hz) and 10.0 <= rate_hz <= 10000.0):
        raise GaitInputError(f'default gait: rate {rate_hz} Hz, expected 10-10000 Hz')


def default_events(strides: int = 3) -> GaitEvents:
    """Gait events of ``strides`` default strides (times in s, first right heel strike at 0).

    Right heel strikes at ``k T`` for ``k = 0..strides`` (the last one closes the last
    stride), the other events inside each stride at their ``EVENT_PHASES``.
    """
    _check(strides, 100.0)
    k = np.arange(strides)
    return GaitEvents(
        heel_strikes={
            'right': np.arange(strides + 1) * STRIDE_PERIOD_S,
            'left': (k + EVENT_PHASES['left_heel_strike']) * STRIDE_PERIOD_S,
        },
        toe_offs={
            'right': (k + EVENT_PHASES['right_toe_off']) * STRIDE_PERIOD_S,
            'left': (k + EVENT_PHASES['left_toe_off']) * STRIDE_PERIOD_S,
        },
        method='bundled default gait phases (CMU subject 07)',
    )


def default_kinematics(strides: int = 3, rate_hz: float = 120.0) -> SagittalKinematics:
    """The default gait sampled at ``rate_hz`` over ``strides`` strides, end point included.

    Returns:
        Kinematics with exact angle rates and pinned-foot joint points (module docstring).
    """
    _check(strides, rate_hz)
    n = round(strides * STRIDE_PERIOD_S * rate_hz) + 1
    times = np.arange(n) / rate_hz
    angles, slopes = segment_angles_at_phase(times / STRIDE_PERIOD_S)
    rates = slopes / STRIDE_PERIOD_S
    height = DEFAULT_HEIGHT_M
    la, lb = default_schedule_lengths(height)
    ls = _FOOT_HEIGHT * height
    idx = {s: i for i, s in enumerate(SEGMENTS)}
    phase = (times / STRIDE_PERIOD_S) % 1.0
    weight_right = np.interp(phase, _RIGHT_WEIGHT_PHASES, [0.0, 1.0, 1.0, 0.0, 0.0])

    def pinned_velocity(side: str) -> NDArray[np.float64]:
        a, b = angles[:, idx[f'{side}_thigh']], angles[:, idx[f'{side}_shin']]
        da, db = rates[:, idx[f'{side}_thigh']], rates[:, idx[f'{side}_shin']]
        return np.stack([-la * da * np.cos(a) - lb * db * np.cos(b),
                         -la * da * np.sin(a) - lb * db * np.sin(b)], axis=1)

    v_hip = (weight_right[:, None] * pinned_velocity('right')
             + (1.0 - weight_right[:, None]) * pinned_velocity('left'))
    hip = np.zeros((n, 2))
    hip[1:] = np.cumsum(0.5 * (v_hip[1:] + v_hip[:-1]) * np.diff(times)[:, None], axis=0)
    a0, b0 = angles[0, idx['right_thigh']], angles[0, idx['right_shin']]
    hip[:, 0] += -la * np.sin(a0) - lb * np.sin(b0)
    hip[:, 1] += ls + la * np.cos(a0) + lb * np.cos(b0)
    hip[:, 1] -= (hip[-1, 1] - hip[0, 1]) * times / times[-1]
    points: dict[str, NDArray[np.float64]] = {'hip_centre': hip, 'pelvis': hip.copy()}
    psi = angles[:, idx['trunk']]
    trunk_len = (_NECK_HEIGHT - _HIP_HEIGHT) * height
    points['neck'] = hip + trunk_len * np.stack([-np.sin(psi), np.cos(psi)], axis=1)
    for side in ('right', 'left'):
        a, b = angles[:, idx[f'{side}_thigh']], angles[:, idx[f'{side}_shin']]
        knee = hip + la * np.stack([np.sin(a), -np.cos(a)], axis=1)
        ankle = knee + lb * np.stack([np.sin(b), -np.cos(b)], axis=1)
        points[f'{side}_hip'] = hip.copy()
        points[f'{side}_knee'] = knee
        points[f'{side}_ankle'] = ankle
        points[f'{side}_heel'] = ankle + np.array([-_HEEL_BACK_M, -ls])
        points[f'{side}_toe'] = ankle + np.array([_TOE_FRONT_M, -ls])
    hip_flexion = np.stack([angles[:, idx[f'{s}_thigh']] - psi for s in ('right', 'left')], axis=1)
    knee_flexion = np.stack([angles[:, idx[f'{s}_thigh']] - angles[:, idx[f'{s}_shin']]
                             for s in ('right', 'left')], axis=1)
    return SagittalKinematics(
        source=SOURCE,
        rate_hz=float(rate_hz),
        times_s=times,
        angles=angles,
        rates=rates,
        points=points,
        hip_flexion=hip_flexion,
        knee_flexion=knee_flexion,
        height_m=height,
        thigh_length_m=la,
        shin_length_m=lb,
        notes=(f'bundled default gait: {strides} strides of {STRIDE_PERIOD_S} s, Fourier fit to '
               'CMU subject 07 (trials 01, 03, 06)',),
        unit='m',
        n_file_frames=n,
    )
