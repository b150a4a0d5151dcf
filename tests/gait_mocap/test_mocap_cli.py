"""``gait-mocap`` command line: inspect, angles, and one-line errors with exit code 2."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
from pathlib import Path

import mocap_synth as ms
import numpy as np
import pytest

from gait_contract.joints import SEGMENTS
from gait_mocap.cli import main
from gait_mocap.playback import load_kinematics


def test_inspect_text_names_everything(cmu_trials: list[Path], capsys) -> None:
    assert main(['inspect', str(cmu_trials[0])]) == 0
    out = capsys.readouterr().out
    for words in ('120 Hz', 'dropped   frames 0-', 'T-pose', 'start-up transient', 'unit      cm',
                  'height', 'thigh 0.368 m', 'heel strikes', 'toe offs', 'stance',
                  'right_thigh', 'flexion peak in swing'):
        assert words in out, words


def test_inspect_json(cmu_trials: list[Path], capsys) -> None:
    assert main(['inspect', str(cmu_trials[2]), '--json', '--thigh', '0.42', '--shin', '0.44']) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep['rate_hz'] == pytest.approx(120.0, rel=1e-4)
    assert rep['frames_used'] + len(rep['dropped_frames']) == rep['frames_in_file']
    assert rep['step_model_lengths_m'] == {'thigh': 0.42, 'shin': 0.44}
    assert len(rep['events']['right']['heel_strikes_s']) >= 2
    assert all(0.35 <= s['duration_s'] <= 0.9 for s in rep['steps'])
    assert set(rep['angles_deg']) == set(SEGMENTS)
    assert rep['warnings'] == []   # a walk (issue 15: a capture that is none is flagged)


def test_angles_csv(cmu_trials: list[Path], tmp_path: Path) -> None:
    out = tmp_path / 'angles.csv'
    assert main(['angles', str(cmu_trials[0]), '--csv', str(out)]) == 0
    with out.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == ('time_s',) + SEGMENTS
    data = np.array(rows[1:], dtype=float)
    kin, _ = load_kinematics(cmu_trials[0])
    assert data.shape == (kin.n_frames, 6)
    np.testing.assert_allclose(data[:, 0], kin.times_s, atol=1e-6)
    np.testing.assert_allclose(data[:, 1:], kin.angles, atol=1e-8)


def _bad_files(tmp: Path) -> dict[str, tuple[Path, str]]:
    good = ms.walker_bvh(n_frames=120)
    head, motion = good.split('MOTION\n')
    lines = motion.split('\n')
    files = {
        'missing': (tmp / 'missing.bvh', 'not found'),
        'empty': (tmp / 'empty.bvh', 'empty'),
        'truncated': (tmp / 'truncated.bvh', 'truncated'),
        'channels': (tmp / 'channels.bvh', 'values'),
        'legs': (tmp / 'legs.bvh', 'missing leg joints'),
        'nan': (tmp / 'nan.bvh', 'non-finite'),
        'standing': (tmp / 'standing.bvh', 'no detectable steps'),
        'garbage': (tmp / 'garbage.bvh', 'binary'),
        'garbage_c3d': (tmp / 'garbage.c3d', 'C3D'),
        'suffix': (tmp / 'walk.trc', 'unsupported file type'),
    }
    files['empty'][0].write_text('')
    files['truncated'][0].write_text(good[: len(good) - 300])
    files['channels'][0].write_text(head + 'MOTION\n' + '\n'.join(
        lines[:5] + [lines[5] + ' 0.0'] + lines[6:]))
    files['legs'][0].write_text(good.replace('rShin', 'rSpine').replace('rFoot', 'rHand'))
    files['nan'][0].write_text(head + 'MOTION\n' + '\n'.join(
        lines[:8] + [' '.join(['nan'] + lines[8].split()[1:])] + lines[9:]))
    files['standing'][0].write_text(ms.walker_bvh(n_frames=240, walking=False))
    files['garbage'][0].write_bytes(bytes(range(256)) * 20)
    files['garbage_c3d'][0].write_bytes(b'\x02P' + bytes(range(256)) * 20)
    files['suffix'][0].write_text(good)
    return files


@pytest.mark.parametrize('case', ['missing', 'empty', 'truncated', 'channels', 'legs', 'nan',
                                  'standing', 'garbage', 'garbage_c3d', 'suffix'])
def test_bad_input_is_one_line_and_exit_2(case: str, tmp_path: Path, capsys) -> None:
    path, words = _bad_files(tmp_path)[case]
    for argv in (['inspect', str(path)], ['angles', str(path), '--csv', str(tmp_path / 'o.csv')]):
        if case == 'standing' and argv[0] == 'angles':
            continue  # angles of a standing subject are fine
        code = main(argv)
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert code == 2, (case, captured.err)
        assert len(lines) == 1 and lines[0].startswith('gait-mocap: error: '), captured.err
        assert words in lines[0], lines[0]
        assert 'Traceback' not in captured.err


def test_unwritable_csv_and_argparse_errors(cmu_trials: list[Path], tmp_path: Path,
                                            capsys) -> None:
    assert main(['angles', str(cmu_trials[0]), '--csv', str(tmp_path / 'no' / 'dir.csv')]) == 2
    assert 'cannot write' in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(['inspect', str(cmu_trials[0]), '--unit', 'furlong'])
    assert exc.value.code == 2


def test_console_script_exit_code(tmp_path: Path) -> None:
    exe = shutil.which('gait-mocap') or str(Path(__file__).resolve().parents[2] / '.venv' / 'bin'
                                             / 'gait-mocap')
    if not Path(exe).exists():
        pytest.skip('gait-mocap console script not installed')
    bad = tmp_path / 'bad.bvh'
    bad.write_bytes(b'\x00\x01garbage')
    proc = subprocess.run([exe, 'inspect', str(bad)], capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert proc.stderr.count('\n') == 1 and 'Traceback' not in proc.stderr
