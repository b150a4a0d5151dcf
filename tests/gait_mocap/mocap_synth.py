"""Synthetic walking with known sagittal angles, written as BVH text or a C3D file.

The walker is planar: absolute segment angles (rad, DESIGN section 2 convention) are chosen
sinusoids of the stride phase; the pelvis moves forward at a constant speed with a small
vertical bob. BVH: Y up, progression along a chosen horizontal heading, the lateral axis is the
rotation axis, so sagittal angles are exact rotations. C3D: Z up, X forward, mm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gait_contract.joints import SEGMENTS

STRIDE_S = 1.1
SPEED = 1.2
THIGH_CM = 40.0
SHIN_CM = 42.0
TRUNK_CM = 50.0
FOOT_CM = 15.0
HIP_HALF_WIDTH_CM = 9.0


def known_angles(times_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Segment angles (n, 5), rad, order SEGMENTS: a plausible walking-like pattern."""
    p = 2 * np.pi * np.asarray(times_s) / STRIDE_S
    right_thigh = 0.15 + 0.45 * np.sin(p)
    left_thigh = 0.15 + 0.45 * np.sin(p + np.pi)
    right_shin = right_thigh - (0.35 + 0.45 * np.sin(p - 1.2))
    left_shin = left_thigh - (0.35 + 0.45 * np.sin(p - 1.2 + np.pi))
    trunk = 0.03 * np.sin(2 * p)
    out = {'trunk': trunk, 'right_thigh': right_thigh, 'left_thigh': left_thigh,
           'right_shin': right_shin, 'left_shin': left_shin}
    return np.stack([out[s] for s in SEGMENTS], axis=1)


def known_angle_rates(times_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Exact time derivative of ``known_angles`` (rad/s)."""
    h = 1e-6
    return (known_angles(times_s + h) - known_angles(times_s - h)) / (2 * h)


def motion_rows(times_s: NDArray[np.float64], heading_deg: float, walking: bool,
                 ) -> list[list[float]]:
    th = known_angles(times_s)
    if not walking:
        th = np.zeros_like(th) + np.array([0.0, 0.05, 0.05, 0.0, 0.0])
    idx = {s: i for i, s in enumerate(SEGMENTS)}
    hd = np.radians(heading_deg)
    forward = np.array([np.cos(hd), 0.0, -np.sin(hd)])  # heading about +Y from +X
    rows = []
    for k, t in enumerate(times_s):
        dist = SPEED * 100.0 * t if walking else 0.0
        pos = forward * dist + np.array([0.0, 90.0 + (1.5 * np.sin(4 * np.pi * t / STRIDE_S)
                                                        if walking else 0.0), 0.0])
        # Root: Yrotation = heading (so the local +X is the walking direction), then
        # Zrotation = psi (trunk lean, rotates the whole body): compensate legs below.
        psi = th[k, idx['trunk']]
        row = [pos[0], pos[1], pos[2], heading_deg, np.degrees(psi), 0.0]
        # abdomen (trunk) no extra rotation; neck none.
        row += [0.0, 0.0, 0.0]
        for side in ('right', 'left'):
            thigh = th[k, idx[f'{side}_thigh']]
            shin = th[k, idx[f'{side}_shin']]
            # hip joint: relative to the rotated root frame (root Z = psi).
            row += [np.degrees(thigh - psi), 0.0, 0.0]
            row += [np.degrees(shin - thigh), 0.0, 0.0]
            row += [0.0, 0.0, 0.0]  # foot
        rows.append(row)
    return rows


HIERARCHY = """HIERARCHY
ROOT hip
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Zrotation Xrotation
  JOINT abdomen
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT neck
    {
      OFFSET 0 {TRUNK_REST} 0
      End Site
      {
        OFFSET 0 10 0
      }
    }
  }
  JOINT rThigh
  {
    OFFSET 0 0 {HALF}
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT rShin
    {
      OFFSET 0 -{THIGH} 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT rFoot
      {
        OFFSET 0 -{SHIN} 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {
          OFFSET {FOOT} -5 0
        }
      }
    }
  }
  JOINT lThigh
  {
    OFFSET 0 0 -{HALF}
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT lShin
    {
      OFFSET 0 -{THIGH} 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT lFoot
      {
        OFFSET 0 -{SHIN} 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {
          OFFSET {FOOT} -5 0
        }
      }
    }
  }
}
"""


def walker_bvh(n_frames: int = 360, rate_hz: float = 120.0, *, heading_deg: float = 0.0,
               walking: bool = True, prefix_rows: list[list[float]] | None = None) -> str:
    """BVH text of the synthetic walker (cm, Y up), frame k at time k / rate_hz.

    The neck joint has no channels (the trunk is rigid with the root); the root's Zrotation is
    the trunk angle psi. ``prefix_rows`` are extra frames inserted before the walk (their times
    shift the walk by that many frames).
    """
    extra = len(prefix_rows or [])
    times = (np.arange(n_frames) + extra) / rate_hz
    rows = (prefix_rows or []) + motion_rows(times, heading_deg, walking)
    head = (HIERARCHY.replace('{TRUNK_REST}', f'{TRUNK_CM - 10:g}')
            .replace('{HALF}', f'{HIP_HALF_WIDTH_CM:g}').replace('{THIGH}', f'{THIGH_CM:g}')
            .replace('{SHIN}', f'{SHIN_CM:g}').replace('{FOOT}', f'{FOOT_CM:g}'))
    lines = [head + 'MOTION', f'Frames: {len(rows)}', f'Frame Time: {1.0 / rate_hz:.8f}']
    lines += [' '.join(f'{v:.6f}' for v in row) for row in rows]
    return '\n'.join(lines) + '\n'


def walker_times(n_frames: int = 360, rate_hz: float = 120.0) -> NDArray[np.float64]:
    """Frame times of ``walker_bvh`` without prefix rows (s)."""
    return np.arange(n_frames) / rate_hz


# --------------------------------------------------------------------------------------
# C3D (Plug-in Gait markers, mm, Z up, X forward, Y left)

PELVIS_WIDTH_MM = 250.0
PELVIS_DEPTH_MM = 160.0
HARRINGTON_MM = (-0.24 * PELVIS_DEPTH_MM - 9.9, -0.30 * PELVIS_WIDTH_MM - 10.9,
                 0.33 * PELVIS_WIDTH_MM + 7.3)
"""HJC in the pelvis frame (x anterior, y superior, z right), hand-evaluated Harrington."""


def walker_markers(times_s: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    """PiG markers (n, 3) in mm for the known angles; hip centres where Harrington puts them."""
    th = known_angles(times_s)
    idx = {s: i for i, s in enumerate(SEGMENTS)}
    n = times_s.size
    hip = np.stack([SPEED * 1000.0 * times_s, np.zeros(n),
                    900.0 + 15.0 * np.sin(4 * np.pi * times_s / STRIDE_S)], axis=1)
    hx, hy, hz = HARRINGTON_MM
    # untilted pelvis: x anterior = +X, y superior = +Z, z right = -Y.
    origin = hip - np.array([hx, 0.0, hy])
    right = np.array([0.0, -1.0, 0.0])
    m = {
        'RASI': origin + 0.5 * PELVIS_WIDTH_MM * right,
        'LASI': origin - 0.5 * PELVIS_WIDTH_MM * right,
        'RPSI': origin + np.array([-PELVIS_DEPTH_MM, -45.0, 0.0]),
        'LPSI': origin + np.array([-PELVIS_DEPTH_MM, 45.0, 0.0]),
    }
    psi = th[:, idx['trunk']]
    m['C7'] = hip + TRUNK_CM * 10 * np.stack([-np.sin(psi), np.zeros(n), np.cos(psi)], axis=1)
    for side, lat in (('R', -1.0), ('L', 1.0)):
        name = 'right' if side == 'R' else 'left'
        hjc = hip + np.array([0.0, lat * hz, 0.0])
        a, b = th[:, idx[f'{name}_thigh']], th[:, idx[f'{name}_shin']]
        knee = hjc + THIGH_CM * 10 * np.stack([np.sin(a), np.zeros(n), -np.cos(a)], axis=1)
        ankle = knee + SHIN_CM * 10 * np.stack([np.sin(b), np.zeros(n), -np.cos(b)], axis=1)
        m[f'{side}KNE'] = knee
        m[f'{side}ANK'] = ankle
        m[f'{side}HEE'] = ankle + np.array([-50.0, 0.0, -60.0])
        m[f'{side}TOE'] = ankle + np.array([150.0, 0.0, -60.0])
    return m


def write_c3d(path: Path, markers: dict[str, NDArray[np.float64]], rate_hz: float,
              *, units: str = 'mm', height_mm: float | None = 1750.0) -> None:
    """Write markers (name -> (n, 3)) to a C3D file with ezc3d; NaN = missing."""
    import ezc3d

    names = list(markers)
    n = next(iter(markers.values())).shape[0]
    c3d = ezc3d.c3d()
    c3d['parameters']['POINT']['RATE']['value'] = [rate_hz]
    c3d['parameters']['POINT']['LABELS']['value'] = tuple(names)
    c3d['parameters']['POINT']['UNITS']['value'] = [units]
    if height_mm is not None:
        c3d.add_parameter('PROCESSING', 'Height', [float(height_mm)])
    pts = np.ones((4, len(names), n))
    for i, name in enumerate(names):
        pts[:3, i, :] = markers[name].T
    c3d['data']['points'] = pts
    c3d.write(str(path))
