"""C3D reader: ezc3d round trip with known angles, Harrington HJC, gaps, real PiG trials."""

from __future__ import annotations

from pathlib import Path

import ezc3d
import mocap_synth as ms
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gait_contract.errors import GaitInputError, JointNameError, MocapFormatError
from gait_mocap.c3d import harrington_hip_centres, read_c3d
from gait_mocap.events import detect_gait_events
from gait_mocap.read import read_mocap
from gait_mocap.segments import sagittal_kinematics

RATE = 100.0


def _times(n: int = 300) -> np.ndarray:
    return np.arange(n) / RATE


def test_harrington_values_and_rotation_equivariance() -> None:
    # Pelvis frame = world with x anterior, y superior, z right.
    lasi = np.array([[0.0, 0.0, -125.0]])
    rasi = np.array([[0.0, 0.0, 125.0]])
    sacrum = np.array([[-160.0, 0.0, 0.0]])
    right, left = harrington_hip_centres(lasi, rasi, sacrum)
    hx, hy, hz = ms.HARRINGTON_MM
    np.testing.assert_allclose(right[0], [hx, hy, hz])
    np.testing.assert_allclose(left[0], [hx, hy, -hz])
    assert hx == pytest.approx(-48.3) and hy == pytest.approx(-85.9) and hz == pytest.approx(89.8)
    rot = Rotation.from_euler('xyz', [20, -35, 70], degrees=True)
    shift = np.array([400.0, -30.0, 950.0])
    moved = [rot.apply(p) + shift for p in (lasi, rasi, sacrum)]
    r2, l2 = harrington_hip_centres(*moved)
    np.testing.assert_allclose(r2, rot.apply(right) + shift, atol=1e-9)
    np.testing.assert_allclose(l2, rot.apply(left) + shift, atol=1e-9)


def test_round_trip_gives_the_known_angles(tmp_path: Path) -> None:
    times = _times()
    path = tmp_path / 'walk.c3d'
    ms.write_c3d(path, ms.walker_markers(times), RATE)
    trial = read_mocap(path)
    assert trial.unit == 'mm' and trial.up_axis == 2 and trial.rate_hz == RATE
    assert trial.height_m == pytest.approx(1.75)
    assert trial.thigh_length_m == pytest.approx(ms.THIGH_CM / 100, abs=1e-5)
    assert trial.shin_length_m == pytest.approx(ms.SHIN_CM / 100, abs=1e-5)
    kin = sagittal_kinematics(trial)
    np.testing.assert_allclose(kin.angles, ms.known_angles(times), atol=2e-5)
    events = detect_gait_events(kin)
    assert min(len(v) for v in events.heel_strikes.values()) >= 2


def test_short_gap_is_filled_and_long_gap_is_an_error(tmp_path: Path) -> None:
    times = _times()
    markers = ms.walker_markers(times)
    markers['RKNE'][100:106] = np.nan
    path = tmp_path / 'gap.c3d'
    ms.write_c3d(path, markers, RATE)
    trial = read_c3d(path)
    assert any('RKNE (6)' in n for n in trial.notes)
    kin = sagittal_kinematics(trial)
    np.testing.assert_allclose(kin.angles, ms.known_angles(times), atol=0.01)
    markers['RKNE'][100:150] = np.nan
    ms.write_c3d(path, markers, RATE)
    with pytest.raises(GaitInputError, match='RKNE is missing for 50 frames'):
        read_c3d(path)


def test_leading_gap_trims_and_unit_override(tmp_path: Path) -> None:
    times = _times()
    markers = ms.walker_markers(times)
    markers['LTOE'][:20] = np.nan
    path = tmp_path / 'lead.c3d'
    ms.write_c3d(path, markers, RATE, height_mm=None)
    trial = read_c3d(path)
    assert trial.times_s[0] == pytest.approx(0.2)
    assert trial.dropped_frames == tuple(range(20))
    assert any('estimated' in n for n in trial.notes)
    assert read_c3d(path, unit='cm').unit_scale == 0.01


def test_missing_markers_and_garbage(tmp_path: Path) -> None:
    markers = ms.walker_markers(_times())
    del markers['LKNE']
    path = tmp_path / 'nokne.c3d'
    ms.write_c3d(path, markers, RATE)
    with pytest.raises(JointNameError, match='LKNE'):
        read_c3d(path)
    bad = tmp_path / 'bad.c3d'
    bad.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(MocapFormatError, match='C3D'):
        read_c3d(bad)
    (tmp_path / 'empty.c3d').write_bytes(b'')
    with pytest.raises(MocapFormatError, match='empty'):
        read_c3d(tmp_path / 'empty.c3d')


def _file_events(path: Path) -> dict[tuple[str, str], np.ndarray]:
    ev = ezc3d.c3d(str(path))['parameters']['EVENT']
    times = np.asarray(ev['TIMES']['value'], dtype=float)
    pairs = times.reshape(2, -1).T if times.ndim == 2 else times.reshape(-1, 2)
    out: dict[tuple[str, str], list[float]] = {}
    for ctx, label, (minutes, seconds) in zip(ev['CONTEXTS']['value'], ev['LABELS']['value'],
                                              pairs, strict=True):
        out.setdefault((ctx.lower(), label), []).append(60 * minutes + seconds)
    return {k: np.sort(v) for k, v in out.items()}


def test_real_plug_in_gait_trials(c3d_dir: Path) -> None:
    files = sorted(c3d_dir.glob('*.c3d'))
    assert len(files) == 3
    for path in files:
        trial = read_c3d(path)
        assert trial.unit == 'mm' and trial.up_axis == 2
        assert 0.35 < trial.thigh_length_m < 0.5 and 0.35 < trial.shin_length_m < 0.5
        # Harrington HJC vs the PiG model's own hip centre (Davis-based): within 35 mm
        c3d = ezc3d.c3d(str(path))
        labels = [s.split(':')[-1] for s in c3d['parameters']['POINT']['LABELS']['value']]
        first = c3d['header']['points']['first_frame']
        frames = np.round(trial.times_s * trial.rate_hz).astype(int) - first
        for side, name in (('R', 'right'), ('L', 'left')):
            fep = c3d['data']['points'][:3, labels.index(f'{side}FEP'), frames].T * 1e-3
            err = np.median(np.linalg.norm(trial.joints[f'{name}_hip'] - fep, axis=1))
            assert err < 0.035, (path.name, side, err)
        kin = sagittal_kinematics(trial)
        events = detect_gait_events(kin)
        truth = _file_events(path)
        for side in ('right', 'left'):
            for mine, key, tol in ((events.heel_strikes[side], 'Foot Strike', 0.08),
                                   (events.toe_offs[side], 'Foot Off', 0.03)):
                ref = truth.get((side, key), np.zeros(0))
                ref = ref[(ref > kin.times_s[0] + 0.1) & (ref < kin.times_s[-1] - 0.1)]
                assert mine.size >= ref.size
                for t in ref:  # every lab event inside the window is found by Zeni's method
                    assert np.min(np.abs(mine - t)) < tol, (path.name, side, key, t, mine)
