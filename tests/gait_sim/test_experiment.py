"""``python -m gait_sim.experiment``: the tuning/experiment driver runs the product's loop."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gait_contract.joints import SEGMENTS
from gait_sim.experiment import main, parse_settings

SHARED = Path(__file__).resolve().parents[2].parent / 'shared' / 'data' / 'mocap' / 'cmu'
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason='../shared/data/mocap/cmu absent')


@needs_shared
def test_experiment_metrics_are_gait_sim_runs(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    from gait_sim.cli.main import main as gait_sim

    trial = SHARED / '08_03.bvh'
    assert main(['seed', str(trial), '--steps', '1', '--set', 'mpc.mpc.jit=false',
                 '--json', str(tmp_path / 'x.json')]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith('08_03') and 'MEAN[]' in printed
    (row,) = json.loads((tmp_path / 'x.json').read_text())['rows']
    config = tmp_path / 'nojit.yaml'
    config.write_text('mpc:\n  ros__parameters:\n    mpc:\n      jit: false\n')
    assert gait_sim(['run', '--mocap', str(trial), '--steps', '1', '--phases', 'seed',
                     '--config', str(config),
                     '--out', str(tmp_path / 'run'), '--no-progress']) == 0
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    assert row['rms_deg'] == [metrics['rms_deg'][s] for s in SEGMENTS]   # identical
    assert row['metrics']['steps'] == metrics['steps']
    assert row['metrics']['timing'] == metrics['timing']


def test_settings_are_checked_like_a_batch_grid(capsys: pytest.CaptureFixture[str]) -> None:
    setting = parse_settings(['mpc.mpc.knots=16', '*.model.parameter_set=seed'])
    assert setting.as_dict() == {'mpc.mpc.knots': 16, '*.model.parameter_set': 'seed'}
    assert main(['seed', 'nowhere.bvh', '--set', 'mpc.mpc.knots=many']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'mpc.mpc.knots' in err[0]
    assert main(['seed', 'nowhere.bvh']) == 2
    assert 'no such motion-capture file' in capsys.readouterr().err
    assert main(['seed', 'x.bvh', '--set', 'novalue']) == 2
