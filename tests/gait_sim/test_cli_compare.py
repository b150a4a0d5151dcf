import csv
import json
import math

import numpy as np
import pytest

from gait_contract import topics
from gait_contract.joints import SEGMENTS
from gait_record.bag import BagWriter
from gait_record.metrics import compute_metrics, metrics_json
from gait_record.run_data import run_from_messages, synthetic_messages
from gait_sim.cli.compare import summarise_many
from gait_sim.cli.main import main


def write_bag(path, messages, metadata):
    with BagWriter(path, metadata=metadata) as writer:
        for name, _type, t_ns, record in messages:
            writer.write_record(topics.topic_by_name(name), record, t_ns)
    return path


def _numbers(tree, prefix=''):
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _numbers(v, f'{prefix}/{k}')
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _numbers(v, f'{prefix}/{i}')
    else:
        yield prefix, tree


def test_compare_one_bag_recomputes_the_in_memory_metrics(tmp_path, capsys):
    offset, amp = np.radians([1.0, -2.0, 3.0, 0.5, 2.0]), np.radians([0.0, 3.0, 1.0, 2.0, 4.0])
    msgs, md = synthetic_messages(offset, amp)
    bag = write_bag(tmp_path / 'run' / 'bag', msgs, md)
    assert main(['compare', str(bag)]) == 0
    out = tmp_path / 'run' / 'compare'  # default: beside the bag
    got = json.loads((out / 'metrics.json').read_text())
    expected = compute_metrics(run_from_messages(msgs, md))
    flat_got, flat_exp = dict(_numbers(got)), dict(_numbers(expected))
    assert flat_got.keys() == flat_exp.keys()
    for key, value in flat_exp.items():
        if isinstance(value, float):
            assert flat_got[key] == pytest.approx(value, abs=1e-9), key
        else:
            assert flat_got[key] == value, key
    assert (out / 'metrics.json').read_text() == metrics_json(expected)  # byte-identical
    exact = np.degrees(np.sqrt(offset ** 2 + amp ** 2 / 2))
    np.testing.assert_allclose([got['rms_deg'][s] for s in SEGMENTS], exact, atol=1e-9)
    assert (out / 'report.md').is_file()
    pngs = sorted((out / 'figures').glob('*.png'))
    assert len(pngs) == 9 and all(p.stat().st_size > 10_000 for p in pngs)
    stdout = capsys.readouterr().out
    assert 'RMS vs mocap (raw)' in stdout and f'{exact[4]:.2f}' in stdout


def test_compare_several_bags_gives_mean_and_spread(tmp_path, capsys):
    bags = []
    for name, deg in (('slow', 1.0), ('fast', 3.0)):
        msgs, md = synthetic_messages(np.radians(deg), 0.0)
        bags.append(write_bag(tmp_path / 'runs' / name / 'bag', msgs, md))
    out = tmp_path / 'cmp'
    assert main(['compare', *map(str, bags), '--out', str(out)]) == 0
    for name in ('slow', 'fast'):
        assert (out / name / 'metrics.json').is_file() and (out / name / 'report.md').is_file()
    with open(out / 'summary.csv', newline='') as fh:
        rows = {r['bag']: r for r in csv.DictReader(fh)}
    assert list(rows) == ['slow', 'fast', 'mean', 'std']
    for seg in SEGMENTS:
        col = f'rms_deg.{seg}'
        assert float(rows['slow'][col]) == pytest.approx(1.0, abs=1e-9)
        assert float(rows['fast'][col]) == pytest.approx(3.0, abs=1e-9)
        assert float(rows['mean'][col]) == pytest.approx(2.0, abs=1e-9)
        assert float(rows['std'][col]) == pytest.approx(math.sqrt(2.0), abs=1e-9)
    assert float(rows['mean']['failures']) == 1.0 and float(rows['std']['failures']) == 0.0
    md_text = (out / 'summary.md').read_text()
    assert '| mean |' in md_text and '| std |' in md_text and 'joint RMS R hip' in md_text
    stdout = capsys.readouterr().out
    assert 'slow' in stdout and 'mean' in stdout and '1.41' in stdout


def test_summary_table_of_one_value_has_no_spread():
    metrics = {'rms_deg': {'trunk': 2.0}, 'mpc': {'failures': 0}, 'steps': []}
    text = summarise_many(['a'], [metrics])
    std_row = text.splitlines()[-1].split()
    assert std_row[0] == 'std' and set(std_row[1:]) == {'-'}


def _error_line(capsys):
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith('gait-sim: error: ')
    return lines[0]


def test_bag_missing_a_topic_exits_2_with_one_line(tmp_path, capsys):
    msgs, md = synthetic_messages(0.01, 0.0)
    msgs = [m for m in msgs if m[0] != topics.STEP_PLAN.name]
    bag = write_bag(tmp_path / 'bag', msgs, md)
    assert main(['compare', str(bag), '--out', str(tmp_path / 'o')]) == 2
    assert topics.STEP_PLAN.name in _error_line(capsys)
    assert not (tmp_path / 'o').exists()


def test_bag_without_time_overlap_exits_2_with_one_line(tmp_path, capsys):
    msgs, md = synthetic_messages(0.01, 0.0)
    shift_ns = 50_000_000_000
    moved = []
    for name, typ, t_ns, rec in msgs:
        if name == topics.MOCAP_SEGMENT_ANGLES.name:
            rec = type(rec)(rec.stamp_s + shift_ns / 1e9, rec.names, rec.position, rec.velocity)
            t_ns += shift_ns
        moved.append((name, typ, t_ns, rec))
    bag = write_bag(tmp_path / 'bag', moved, md)
    assert main(['compare', str(bag)]) == 2
    assert 'no time overlap' in _error_line(capsys)


def test_a_bad_bag_among_several_writes_nothing(tmp_path, capsys):
    msgs, md = synthetic_messages(0.01, 0.0)
    good = write_bag(tmp_path / 'good' / 'bag', msgs, md)
    out = tmp_path / 'o'
    assert main(['compare', str(good), str(tmp_path / 'absent'), '--out', str(out)]) == 2
    assert 'absent' in _error_line(capsys)
    assert not out.exists()
