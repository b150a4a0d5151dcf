"""C3D marker files (via ``ezc3d``) reduced to the joint centres of the sagittal model.

Markers: the Vicon Plug-in Gait (PiG) lower-body set (``LASI RASI LPSI RPSI`` or ``SACR``,
``LKNE LANK LHEE LTOE`` and the right-side twins), CMU's waist names (``LFWT RFWT LBWT RBWT``
for ASIS/PSIS), optional medial markers (``LKNEin``/``LANKin``), ``C7`` for the trunk, and the
PiG model outputs when present. Labels may carry a ``Subject:`` prefix.

Joint centres:

* hip: Harrington et al. (2007) regression from the pelvis markers, in the ISB pelvis frame
  (origin mid-ASIS; ``z`` = LASI -> RASI, ``x`` anterior in the ASIS/PSIS plane, ``y``
  superior), pelvic width ``PW`` = |RASI - LASI|, depth ``PD`` = |mid-ASIS - mid-PSIS| (mm):
  ``x = -0.24 PD - 9.9``, ``y = -0.30 PW - 10.9``, ``z = +-(0.33 PW + 7.3)`` (right +).
  Harrington ME, Zavatsky AB, Lawson SEM, Yuan Z, Theologis TN. "Prediction of the hip joint
  centre in adults, children, and patients with cerebral palsy based on magnetic resonance
  imaging." J Biomech 40(3):595-602, 2007.
* knee: the PiG femur origin (``LFEO``, the PiG knee joint centre) if present, else the
  midpoint of the lateral and medial knee markers, else the lateral knee marker (``LKNE``).
* ankle: the PiG tibia origin (``LTIO``), else mid lateral/medial malleolus, else ``LANK``.
* toe and heel: ``LTOE`` and ``LHEE``; pelvis: midpoint of the two hip joint centres;
  neck: ``C7``. Without a valid ``C7`` the trunk is taken upright (noted).

Gaps: the trial is cut to the frames where every marker used is present at both ends; inside,
gaps up to ``MAX_GAP_S`` are filled by linear interpolation (noted); a longer gap is an error
naming the marker. Length unit from ``POINT:UNITS`` (override with ``unit``); height from
``PROCESSING:Height`` when recorded, else estimated from the leg length like BVH.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import GaitInputError, JointNameError, MocapFormatError
from gait_mocap.trial import (
    SEED_HIP_TO_ANKLE_FRACTION,
    UNIT_SCALES,
    MocapTrial,
    detect_unit,
    detect_up_axis,
    unit_scale,
)

__all__ = ['MAX_GAP_S', 'harrington_hip_centres', 'read_c3d']

MAX_GAP_S = 0.1
"""Longest marker gap filled by interpolation (s)."""

_ALIASES: dict[str, tuple[str, ...]] = {
    'LASI': ('LASI', 'LFWT'), 'RASI': ('RASI', 'RFWT'),
    'LPSI': ('LPSI', 'LBWT'), 'RPSI': ('RPSI', 'RBWT'), 'SACR': ('SACR', 'SACRUM'),
    'LKNE': ('LKNE',), 'RKNE': ('RKNE',), 'LANK': ('LANK',), 'RANK': ('RANK',),
    'LHEE': ('LHEE',), 'RHEE': ('RHEE',), 'LTOE': ('LTOE',), 'RTOE': ('RTOE',),
    'LKNEin': ('LKNEin', 'LKNM', 'LMKNE'), 'RKNEin': ('RKNEin', 'RKNM', 'RMKNE'),
    'LANKin': ('LANKin', 'LMMA', 'LMED'), 'RANKin': ('RANKin', 'RMMA', 'RMED'),
    'LFEO': ('LFEO',), 'RFEO': ('RFEO',), 'LTIO': ('LTIO',), 'RTIO': ('RTIO',),
    'C7': ('C7', 'CV7', 'C7_'),
}
_REQUIRED = ('LASI', 'RASI', 'LKNE', 'RKNE', 'LANK', 'RANK', 'LHEE', 'RHEE', 'LTOE', 'RTOE')
_NECK_HEIGHT = 0.818
_HIP_HEIGHT = 0.5208


def harrington_hip_centres(
    lasi: NDArray[np.float64], rasi: NDArray[np.float64], sacrum: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Right and left hip joint centres by Harrington et al. (2007), positions in mm.

    Args:
        lasi: left anterior superior iliac spine marker, shape (n, 3), mm.
        rasi: right anterior superior iliac spine marker, shape (n, 3), mm.
        sacrum: mid-PSIS (or the sacral marker), shape (n, 3), mm.

    Returns:
        (right HJC, left HJC), each shape (n, 3), mm.
    """
    origin = 0.5 * (lasi + rasi)
    z = rasi - lasi
    width = np.linalg.norm(z, axis=1, keepdims=True)
    z = z / width
    back = origin - sacrum
    x = back - np.sum(back * z, axis=1, keepdims=True) * z
    depth = np.linalg.norm(origin - sacrum, axis=1, keepdims=True)
    x = x / np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    px = -0.24 * depth - 9.9
    py = -0.30 * width - 10.9
    pz = 0.33 * width + 7.3
    right = origin + px * x + py * y + pz * z
    left = origin + px * x + py * y - pz * z
    return right, left


def _labels(params: dict[str, Any], n_points: int) -> list[str]:
    point = params.get('POINT', {})
    labels: list[str] = []
    for key in ('LABELS', 'LABELS2', 'LABELS3', 'LABELS4'):
        if key in point:
            labels += [str(v) for v in point[key]['value']]
    labels = [lab.split(':')[-1].strip() for lab in labels[:n_points]]
    return labels + [f'_unlabelled{k}' for k in range(len(labels), n_points)]


def _first_value(params: dict[str, Any], group: str, name: str) -> Any:
    try:
        value = params[group][name]['value']
    except KeyError:
        return None
    if not isinstance(value, str) and hasattr(value, '__len__'):
        return value[0] if len(value) else None
    return value


def _load(path: Path) -> Any:
    if not path.exists():
        raise MocapFormatError(path, 'file not found')
    if not path.is_file():
        raise MocapFormatError(path, 'not a regular file')
    size = path.stat().st_size
    if size == 0:
        raise MocapFormatError(path, 'empty file')
    with path.open('rb') as fh:
        head = fh.read(512)
    if len(head) < 512 or head[1] != 0x50:
        raise MocapFormatError(path, 'not a C3D file (no C3D header)')
    import ezc3d

    try:
        return ezc3d.c3d(str(path), extract_forceplat_data=False)
    except Exception as err:  # ezc3d raises RuntimeError/IndexError/... on corrupt files
        raise MocapFormatError(path, f'unreadable C3D ({type(err).__name__}: {err})') from err


def _fill_gaps(values: NDArray[np.float64], valid: NDArray[np.bool_], name: str,
               rate_hz: float, t0_s: float, source: str) -> tuple[NDArray[np.float64], int]:
    if valid.all():
        return values, 0
    idx = np.flatnonzero(valid)
    bad = np.flatnonzero(~valid)
    # Runs of missing frames.
    splits = np.flatnonzero(np.diff(bad) > 1)
    starts = np.concatenate([[bad[0]], bad[splits + 1]])
    ends = np.concatenate([bad[splits], [bad[-1]]])
    longest = int(np.argmax(ends - starts))
    gap = int(ends[longest] - starts[longest] + 1)
    if gap / rate_hz > MAX_GAP_S:
        raise GaitInputError(
            f'{source}: marker {name} is missing for {gap} frames ({gap / rate_hz:.2f} s) from '
            f'{t0_s + starts[longest] / rate_hz:.2f} s; gaps up to {MAX_GAP_S} s are filled')
    out = values.copy()
    for k in range(3):
        out[~valid, k] = np.interp(bad, idx, values[idx, k])
    return out, int(bad.size)


def read_c3d(path: str | Path, *, unit: str | None = None) -> MocapTrial:
    """Read a C3D marker file into a ``MocapTrial`` (see the module docstring).

    Args:
        path: the ``.c3d`` file.
        unit: length unit override; None = ``POINT:UNITS``.

    Raises:
        MocapFormatError: missing, empty, unreadable file.
        JointNameError: required markers missing.
        GaitInputError: long gaps, too few frames, bad unit.
    """
    path = Path(path)
    source = path.name
    c3d = _load(path)
    params = c3d['parameters']
    points = np.asarray(c3d['data']['points'], dtype=float)
    if points.ndim != 3 or points.shape[1] == 0 or points.shape[2] < 10:
        raise MocapFormatError(path, f'no marker data ({points.shape[2] if points.ndim == 3 else 0}'
                                     ' frames)')
    n_frames = points.shape[2]
    labels = _labels(params, points.shape[1])
    rate = float(_first_value(params, 'POINT', 'RATE') or c3d['header']['points']['frame_rate'])
    if not (np.isfinite(rate) and rate > 0):
        raise MocapFormatError(path, f'bad point rate {rate}')
    first_frame = int(c3d['header']['points']['first_frame'])
    residuals = np.asarray(c3d['data']['meta_points']['residuals'], dtype=float)
    by_label: dict[str, int] = {}
    for i, lab in enumerate(labels):
        by_label.setdefault(lab.upper(), i)

    def valid_of(i: int) -> NDArray[np.bool_]:
        xyz = points[:3, i, :]
        ok = np.all(np.isfinite(xyz), axis=0) & np.any(xyz != 0.0, axis=0)
        if residuals.shape[1] > i:
            ok &= residuals[0, i, :] >= 0
        return ok

    found: dict[str, int] = {}
    for key, names in _ALIASES.items():
        for name in names:
            i = by_label.get(name.upper())
            if i is not None and valid_of(i).sum() >= 10:
                found[key] = i
                break
    need = list(_REQUIRED)
    if 'LPSI' in found and 'RPSI' in found:
        need += ['LPSI', 'RPSI']
    elif 'SACR' in found:
        need += ['SACR']
    else:
        raise JointNameError(f'{source}: no posterior pelvis markers (LPSI and RPSI, or SACR)')
    missing = [m for m in _REQUIRED if m not in found]
    if missing:
        raise JointNameError(f'{source}: missing markers {missing} (Plug-in Gait names expected; '
                             f'found {labels[:40]})')
    notes: list[str] = []
    for side in 'LR':
        for virtual, medial in ((f'{side}FEO', f'{side}KNEin'), (f'{side}TIO', f'{side}ANKin')):
            if virtual in found:
                need.append(virtual)
            elif medial in found:
                need.append(medial)
    use_c7 = 'C7' in found
    if use_c7:
        need.append('C7')
    valid = {m: valid_of(found[m]) for m in need}
    starts = [int(np.argmax(v)) for v in valid.values()]
    ends = [int(n_frames - 1 - np.argmax(v[::-1])) for v in valid.values()]
    lo, hi = max(starts), min(ends)
    if hi - lo + 1 < 10:
        raise GaitInputError(f'{source}: fewer than 10 frames where all markers are present')
    t_first = (first_frame + lo) / rate
    markers: dict[str, NDArray[np.float64]] = {}
    filled = []
    for m in need:
        values = points[:3, found[m], lo:hi + 1].T
        values, count = _fill_gaps(values, valid[m][lo:hi + 1], labels[found[m]], rate, t_first,
                                   source)
        if count:
            filled.append(f'{labels[found[m]]} ({count})')
        markers[m] = values
    if lo > 0 or hi < n_frames - 1:
        notes.append(f'frames {first_frame + lo}-{first_frame + hi} used (markers present)')
    if filled:
        notes.append(f'gaps filled by linear interpolation: {", ".join(filled)} frames')
    units = str(_first_value(params, 'POINT', 'UNITS') or '').strip().lower()
    if unit is not None:
        unit_name, scale = unit.strip().lower(), unit_scale(unit)
    elif units in UNIT_SCALES:
        unit_name, scale = units, UNIT_SCALES[units]
    else:
        leg = np.median(np.linalg.norm(markers['LASI'] - markers['LANK'], axis=1))
        unit_name, scale = detect_unit(float(leg), source)
        notes.append(f'POINT:UNITS {units!r} not understood; unit {unit_name} from the leg length')
    mm = scale / 0.001
    sacrum = (0.5 * (markers['LPSI'] + markers['RPSI']) if 'LPSI' in markers else markers['SACR'])
    r_hjc, l_hjc = harrington_hip_centres(markers['LASI'] * mm, markers['RASI'] * mm, sacrum * mm)
    joints = {'right_hip': r_hjc * 0.001, 'left_hip': l_hjc * 0.001}
    notes.append('hip joint centres from the pelvis markers (Harrington et al. 2007)')
    for side, name in (('L', 'left'), ('R', 'right')):
        for joint, virtual, medial, lateral in (('knee', 'FEO', 'KNEin', 'KNE'),
                                                ('ankle', 'TIO', 'ANKin', 'ANK')):
            if side + virtual in markers:
                joints[f'{name}_{joint}'] = markers[side + virtual] * scale
                how = f'PiG {side}{virtual}'
            elif side + medial in markers:
                joints[f'{name}_{joint}'] = 0.5 * (markers[side + medial]
                                                    + markers[side + lateral]) * scale
                how = f'mid {side}{lateral}/{side}{medial}'
            else:
                joints[f'{name}_{joint}'] = markers[side + lateral] * scale
                how = f'marker {side}{lateral}'
            if side == 'L':
                notes.append(f'{joint} centre: {how} (and the right twin)')
        joints[f'{name}_heel'] = markers[f'{side}HEE'] * scale
        joints[f'{name}_toe'] = markers[f'{side}TOE'] * scale
    joints['pelvis'] = 0.5 * (joints['right_hip'] + joints['left_hip'])
    up_axis, up_sign = detect_up_axis(
        joints['pelvis'], 0.5 * (joints['right_ankle'] + joints['left_ankle']), source)
    thigh = float(np.mean([np.median(np.linalg.norm(joints[f'{s}_knee'] - joints[f'{s}_hip'],
                                                    axis=1)) for s in ('right', 'left')]))
    shin = float(np.mean([np.median(np.linalg.norm(joints[f'{s}_ankle'] - joints[f'{s}_knee'],
                                                   axis=1)) for s in ('right', 'left')]))
    height_mm = _first_value(params, 'PROCESSING', 'Height')
    if height_mm is not None and np.isfinite(float(height_mm)) and float(height_mm) > 0:
        height = float(height_mm) * 0.001
        notes.append('height from PROCESSING:Height')
    else:
        height = (thigh + shin) / SEED_HIP_TO_ANKLE_FRACTION
        notes.append(f'height {height:.2f} m estimated from the leg length')
    if use_c7:
        joints['neck'] = markers['C7'] * scale
    else:
        up = np.zeros(3)
        up[up_axis] = up_sign * (_NECK_HEIGHT - _HIP_HEIGHT) * height
        joints['neck'] = joints['pelvis'] + up
        notes.append('no valid C7 marker: trunk taken upright (trunk angle 0)')
    times = (first_frame + np.arange(lo, hi + 1)) / rate
    return MocapTrial(
        source=source, rate_hz=rate, times_s=times, joints=joints, up_axis=up_axis,
        unit_scale=scale, dropped_frames=tuple(range(lo)), notes=tuple(notes), unit=unit_name,
        up_sign=up_sign, height_m=height, thigh_length_m=thigh, shin_length_m=shin,
        n_file_frames=n_frames,
    )
