"""``python -m gait_sim.experiment``: the tuning/experiment driver runs the product's loop."""

from __future__ import annotations

import json
import math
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


@needs_shared
def test_run_set_is_the_parameter_file_override_and_wins_over_it(tmp_path: Path) -> None:
    from gait_sim.cli.main import main as gait_sim

    config = tmp_path / 'knots.yaml'
    config.write_text('mpc:\n  ros__parameters:\n    mpc:\n      jit: false\n      knots: 8\n')
    common = ['run', '--mocap', str(SHARED / '08_03.bvh'), '--steps', '1', '--phases', 'seed',
              '--no-progress']

    def run(name: str, *extra: str) -> dict:
        assert gait_sim([*common, *extra, '--out', str(tmp_path / name)]) == 0
        return json.loads((tmp_path / name / 'metrics.json').read_text())

    by_file = run('file', '--config', str(config))
    by_set = run('set', '--set', 'mpc.mpc.jit=false', '--set', 'mpc.mpc.knots=8')
    assert by_set['rms_deg'] == by_file['rms_deg'] and by_set['steps'] == by_file['steps']
    over = run('over', '--config', str(config), '--set', 'mpc.mpc.knots=12')
    plain = run('plain', '--set', 'mpc.mpc.jit=false')   # knots 12 by default
    assert over['rms_deg'] == plain['rms_deg']
    assert over['rms_deg'] != by_file['rms_deg']          # 12 knots, not the file's 8


@pytest.mark.parametrize(('item', 'needle'), [
    ('novalue', 'expected KEY=VALUE'),
    ('steps=3', '--steps'),
    ('mpc.mpc.no_such_key=1', 'no_such_key'),
    ('mpc.mpc.knots=many', 'mpc.mpc.knots'),
    ('mpc.mpc.knots=[1', 'not a YAML value'),
])
def test_run_set_refuses_bad_items_in_one_line(tmp_path: Path, item: str, needle: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from gait_sim.cli.main import main as gait_sim

    assert gait_sim(['run', '--set', item, '--out', str(tmp_path / 'x')]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and 'Traceback' not in err[0]
    assert not (tmp_path / 'x').exists()


def test_the_worst_end_point_error_is_the_largest_magnitude() -> None:
    from gait_sim.experiment import TrialScore

    steps = [{'endpoint_error_deg': {'trunk': 0.05, 'left_shin': -0.4}},
             {'endpoint_error_deg': {'trunk': 0.1, 'left_shin': None}}]
    assert TrialScore('t', {'steps': steps}).endpoint_max_deg == 0.4   # not the largest signed
    assert math.isnan(TrialScore('t', {'steps': []}).endpoint_max_deg)   # no step: nan
