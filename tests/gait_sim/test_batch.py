"""Batch studies: grid validation, failures in the table, resuming, executors agree.

The mechanics run with a fake run function (deterministic metrics from the request, written
like ``run_pipeline`` writes them); two tests use the real pipeline and skip while the node
graph is incomplete.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import math
import os
import statistics
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

import gait_sim.batch as batch
import gait_sim.params
from gait_contract.errors import GaitInputError
from gait_contract.joints import SEGMENTS
from gait_record.recorder_node import RecorderNode
from gait_sim.batch import (
    DONE_FILE,
    METRIC_COLUMNS,
    TIMING_COLUMNS,
    Trial,
    load_grid,
    parse_grid,
    resolve_trials,
    run_batch,
)
from gait_sim.cli import main as cli_main
from gait_sim.pipeline import RunRequest, _validate


class FakePlayback:
    NAME = 'mocap_playback'
    PARAMETERS: dict[str, Any] = {'mocap_file': '', 'steps': 2, 'mode': 'predictive',
                                  'model.parameter_set': 'de_leva', 'subject.mass_kg': 70.0}


class FakeMpc:
    NAME = 'mpc'
    PARAMETERS: dict[str, Any] = {'mpc.horizon': 40, 'mpc.weights.effort': 1.0,
                                  'mpc.weights.terminal': [1.0, 1.0],
                                  'model.parameter_set': 'de_leva', 'subject.mass_kg': 70.0}


class FakePlant:
    NAME = 'plant'
    PARAMETERS: dict[str, Any] = {'model.parameter_set': 'de_leva', 'subject.mass_kg': 70.0,
                                  'rate_hz': 100.0}


CLASSES = (FakePlayback, FakeMpc, FakePlant, RecorderNode)
GRID = {'mpc.mpc.weights.effort': [0.5, 2.0]}


def _unit(*parts: object) -> float:
    """A deterministic number in [0, 1) from the parts (the fake's 'physics')."""
    digest = hashlib.sha256(json.dumps(parts, default=str).encode()).digest()
    return int.from_bytes(digest[:6], 'big') / 2 ** 48


def fake_metrics(req: RunRequest) -> dict[str, Any]:
    trial = Path(req.out_dir).name.split('__')[0]
    effort = req.overrides.get('mpc', {}).get('mpc.weights.effort', 1.0)
    pset = req.overrides.get('plant', {}).get('model.parameter_set', 'de_leva')
    rms = {s: 2.0 + 8.0 * _unit(trial, effort, pset, req.steps, s) for s in SEGMENTS}
    seed = {s: v * 0.9 for s, v in rms.items()}
    steps = [{'index': i, 'stance': 'right', 't_start': 0.5 * i, 'duration': 0.5,
              'endpoint_error_deg': {s: (-1) ** i * _unit(trial, effort, i, s) for s in SEGMENTS}}
             for i in range(req.steps or 2)]
    return {'mode': req.mode, 'mocap': trial, 'steps': steps, 'rms_deg': rms,
            'rms_deg_seed_style': seed,
            'mpc': {'solves': 10, 'failures': int(effort > 1.5), 'solve_ms_p50': 1.0,
                    'solve_ms_p99': 2.0}}


def fake_run(req: RunRequest, progress: bool = False, log: Path | None = None,
             interrupt_after: int | None = None) -> SimpleNamespace:
    """Behaves like ``run_pipeline`` on the file system: refuses an existing bag, writes
    ``bag/``, ``metrics.json`` then a report; raises for a negative effort."""
    if log is not None:
        with open(log, 'a', encoding='utf-8') as f:
            f.write(Path(req.out_dir).name + '\n')
        if interrupt_after is not None and len(log.read_text().splitlines()) > interrupt_after:
            raise KeyboardInterrupt
    _validate(req)
    out = Path(req.out_dir)
    if (out / 'bag').exists():
        raise GaitInputError(f'{out / "bag"}: exists already; choose another --out')
    if req.overrides.get('mpc', {}).get('mpc.weights.effort', 1.0) < 0:
        raise RuntimeError('solver diverged\n  (second line of detail)')
    (out / 'bag').mkdir(parents=True)
    (out / 'bag' / 'data.mcap').write_bytes(b'x')
    metrics = fake_metrics(req)
    (out / 'metrics.json').write_text(json.dumps(metrics), encoding='utf-8')
    (out / 'report.md').write_text('report\n', encoding='utf-8')
    return SimpleNamespace(interrupted=False, metrics=metrics)


def crashing_run(req: RunRequest, progress: bool = False, log: Path | None = None) -> Any:
    """Kills its worker process for trial t2 at effort 0.5 (a segfault, an OOM kill)."""
    if Path(req.out_dir).name.startswith('t2__effort=0.5'):
        os._exit(3)
    return fake_run(req, log=log)


def calls(log: Path) -> list[str]:
    return log.read_text().splitlines() if log.exists() else []


@pytest.fixture
def fake_graph(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gait_sim.params, 'graph_node_classes', lambda: CLASSES)
    monkeypatch.setitem(cli_main.VERBS, 'batch', ('gait_sim.cli.batch', 'batch'))


def use_run_fn(monkeypatch: pytest.MonkeyPatch, run_fn: Any) -> None:
    """Make the CLI's batch call ``run_fn`` in place of the pipeline."""
    real = batch.run_batch
    monkeypatch.setattr(batch, 'run_batch', lambda *a, **k: real(*a, **{**k, 'run_fn': run_fn}))


def write_grid(tmp_path: Path, text: str) -> Path:
    path = tmp_path / 'grid.yaml'
    path.write_text(text, encoding='utf-8')
    return path


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline='', encoding='utf-8') as f:
        return list(csv.DictReader(f))


# -- grid -------------------------------------------------------------------------------------
@pytest.mark.parametrize(('text', 'key', 'words'), [
    ('nodez.mpc.horizon: [10]', 'nodez.mpc.horizon', 'unknown node'),
    ('mpc.mpc.bogus: [1.0]', 'mpc.mpc.bogus', 'declares parameter'),
    ("'*.nothing': [1]", '*.nothing', 'no node declares'),
    ('mpc.mpc.weights.effort: [1.0, 2]', 'mpc.mpc.weights.effort', 'integer for a double'),
    ('mpc.mpc.horizon: [20, 2.5]', 'mpc.mpc.horizon', 'integer'),
    ("'*.model.parameter_set': [seed, 3]", '*.model.parameter_set', 'string'),
    ('mpc.mpc.weights.terminal: [[1.0, 2.0], [1, 2]]', 'mpc.mpc.weights.terminal', 'double_array'),
    ('mpc.mpc.horizon: []', 'mpc.mpc.horizon', 'empty list'),
    ('mpc.mpc.horizon: 20', 'mpc.mpc.horizon', 'list of values'),
    ('mpc.mpc.horizon: [20, 20]', 'mpc.mpc.horizon', 'twice'),
    ('mode: [predictive, dreaming]', 'mode', 'predictive, tracking'),
    ('steps: [0]', 'steps', 'integer >= 1'),
    ('steps: [2.0]', 'steps', 'integer >= 1'),
    ('mass_kg: [70, 400.0]', 'mass_kg', '20-250 kg'),
    ('height_m: [tall]', 'height_m', 'number'),
    ('mocap_playback.mocap_file: [a.bvh]', 'mocap_playback.mocap_file', 'MOCAP arguments'),
    ("'*.output_dir': [x]", '*.output_dir', 'DIR/runs'),
    ('horizon: [10]', 'horizon', '<node>.<param>'),
])
def test_bad_grid_fails_before_any_run_with_one_line(
    fake_graph: None, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    text: str, key: str, words: str,
) -> None:
    grid = write_grid(tmp_path, text)
    out = tmp_path / 'batch'
    code = cli_main.main(['batch', 'default', '--grid', str(grid), '--out', str(out),
                          '--no-progress'])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count('\n') == 1 and err.startswith('gait-sim: error: ')
    assert repr(key) in err and words in err
    assert not out.exists()  # nothing started


def test_bad_inputs_fail_before_any_run(fake_graph: None, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'batch'
    assert cli_main.main(['batch', str(tmp_path / 'nowhere' / '*.bvh'), '--out', str(out)]) == 2
    assert 'no motion-capture file matches' in capsys.readouterr().err
    assert cli_main.main(['batch', '--out', str(out)]) == 2
    assert 'no trials' in capsys.readouterr().err
    assert cli_main.main(['batch', str(tmp_path), '--out', str(out)]) == 2
    assert 'is a directory' in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli_main.main(['batch', 'default', '--out', str(out), '--knee-band', '0'])
    assert exc.value.code == 2 and '--knee-band' in capsys.readouterr().err
    assert not out.exists()


def test_grid_keys_reach_the_right_nodes() -> None:
    grid = parse_grid({'*.model.parameter_set': ['seed', 'de_leva'],
                       'plant': {'model.parameter_set': ['seed']},  # nested map, named node
                       'steps': [1, 3], 'mass_kg': [80]}, CLASSES)
    settings = grid.settings()
    assert len(settings) == 2 * 1 * 2 * 1
    assert [s.as_dict()['steps'] for s in settings] == [1, 3, 1, 3]  # last key fastest
    req = settings[2].apply(RunRequest(out_dir=Path('x'), steps=5, mode='tracking'))
    assert (req.steps, req.mass_kg, req.mode) == (1, 80.0, 'tracking')
    assert req.overrides['plant'] == {'model.parameter_set': 'seed'}  # named node wins
    for node in ('mocap_playback', 'mpc'):
        assert req.overrides[node] == {'model.parameter_set': 'de_leva'}
    assert 'recorder' not in req.overrides
    assert len({s.slug for s in settings}) == len(settings)
    assert all('/' not in s.slug for s in settings)


def test_empty_grid_is_one_base_setting() -> None:
    (only,) = parse_grid(None, CLASSES).settings()
    assert only.slug == 'base'
    assert only.apply(RunRequest(out_dir=Path('x'), steps=2)).steps == 2


def test_resolve_trials(tmp_path: Path) -> None:
    for sub in ('a', 'b'):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / '01.bvh').write_text('x')
    (tmp_path / 'a' / '02.bvh').write_text('x')
    lst = tmp_path / 'trials.txt'
    lst.write_text('# my study\ndefault\n\na/*.bvh  # both\nb/01.bvh\nmissing.bvh\n')
    trials = resolve_trials([str(tmp_path / 'a' / '02.bvh')], lst)
    names = [t.name for t in trials]
    # duplicates dropped, input order kept, colliding stems made unique, missing file kept
    assert names[:2] == ['02', 'default'] and names[-1] == 'missing'
    assert len(names) == 5 and len(set(names)) == 5
    assert sum(n.startswith('01-') for n in names) == 2
    assert trials[1].mocap is None
    with pytest.raises(GaitInputError, match=r'trials.txt:2: .*no motion'):
        lst.write_text('default\nzz/*.bvh\n')
        resolve_trials([], lst)


# -- batch mechanics (fake run) ---------------------------------------------------------------
def test_failed_runs_are_reported_and_the_batch_goes_on(tmp_path: Path) -> None:
    log = tmp_path / 'calls.log'
    trials = (Trial('default', None), Trial('ghost', tmp_path / 'ghost.bvh'))
    grid = parse_grid({'mpc.mpc.weights.effort': [1.0, -1.0, 2.0]}, CLASSES)
    res = run_batch(trials, grid, tmp_path / 'b', base=RunRequest(out_dir=tmp_path, steps=2),
                    executor='inline', progress=False,
                    run_fn=functools.partial(fake_run, log=log))
    assert len(calls(log)) == 6  # every run attempted
    status = [(r['trial'], r['mpc.mpc.weights.effort'], r['status']) for r in res.rows]
    assert status == [('default', 1.0, 'ok'), ('default', -1.0, 'failed'),
                      ('default', 2.0, 'ok'), ('ghost', 1.0, 'failed'),
                      ('ghost', -1.0, 'failed'), ('ghost', 2.0, 'failed')]
    errors = [r['error'] for r in res.rows]
    assert errors[1] == 'RuntimeError: solver diverged (second line of detail)'
    assert 'ghost.bvh: no such motion-capture file' in errors[3]
    assert all('\n' not in e for e in errors) and errors[0] == errors[2] == ''
    table = read_csv(res.results_csv)
    assert [r['status'] for r in table] == [r['status'] for r in res.rows]
    assert table[1]['rms_mean'] == '' and table[1]['error'] == errors[1]
    assert float(table[0]['step_s']) == 0.5 and table[1]['step_s'] == ''   # the steps' mean
    # the numbers of an ok run are those of its metrics.json
    m = json.loads((res.tasks[0].run_dir / 'metrics.json').read_text())
    assert float(table[0]['rms_trunk']) == m['rms_deg']['trunk']
    legs = [m['rms_deg'][s] for s in SEGMENTS if s != 'trunk']
    assert float(table[0]['rms_mean']) == pytest.approx(sum(legs) / 4, rel=1e-15)
    assert float(table[0]['rms_leg_max']) == max(legs) and table[1]['rms_leg_max'] == ''
    ends = [abs(v) for st in m['steps'] for v in st['endpoint_error_deg'].values()]
    assert float(table[0]['endpoint_max_deg']) == max(ends)
    assert 'RuntimeError: solver diverged' in res.results_md.read_text()
    assert not (res.tasks[1].run_dir / DONE_FILE).exists()
    assert res.failed == 4


def test_summary_statistics_best_setting_and_plot(tmp_path: Path) -> None:
    trials = (Trial('default', None), Trial('t2', None), Trial('t3', None))
    grid = parse_grid({'mpc.mpc.weights.effort': [0.5, 1.0, 2.0]}, CLASSES)

    def run_fn(req: RunRequest, progress: bool = False) -> Any:
        # different 'trials' via a fake mocap name in the metrics; fail one run of S2
        if Path(req.out_dir).name.startswith('t3__effort=1.0'):
            raise GaitInputError('t3: corrupt file')
        return fake_run(req)

    res = run_batch(trials, grid, tmp_path / 'b', executor='inline', progress=False,
                    run_fn=run_fn, metric='rms_seed_mean')
    by_label = {s.label: s for s in res.summaries}
    for i, s in enumerate(res.summaries):
        ok_rows = [r for r in res.rows[i::3] if r['status'] == 'ok']
        vals = [r['rms_seed_mean'] for r in ok_rows]
        assert s.ok == len(vals) and s.failed == 3 - len(vals)
        assert s.mean['rms_seed_mean'] == pytest.approx(statistics.fmean(vals))
        assert s.std['rms_seed_mean'] == pytest.approx(statistics.stdev(vals))
    assert by_label['S2'].failed == 1
    clean = [s for s in res.summaries if s.failed == 0]
    expected = min(clean, key=lambda s: s.mean['rms_seed_mean'])
    assert res.best is not None and res.best.label == expected.label
    text = res.summary_md.read_text()
    assert f'**{expected.label}**' in text and 'rms_seed_mean' in text
    assert res.plot is not None and res.plot.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    with pytest.raises(GaitInputError, match='--metric'):
        run_batch(trials, grid, tmp_path / 'c', metric='speed', run_fn=run_fn)


def edited_run(req: RunRequest, progress: bool = False, *,
               edit: Callable[[dict[str, Any], str, float], None]) -> SimpleNamespace:
    """``fake_run``, then ``edit(metrics, trial, effort)`` rewrites its ``metrics.json`` (a
    module-level function, so that ``functools.partial`` of it pickles for the workers)."""
    outcome = fake_run(req)
    trial = Path(req.out_dir).name.split('__')[0]
    edit(outcome.metrics, trial, req.overrides['mpc']['mpc.weights.effort'])
    (Path(req.out_dir) / 'metrics.json').write_text(json.dumps(outcome.metrics),
                                                    encoding='utf-8')
    return outcome


def _knee_off_on_t2(metrics: dict[str, Any], trial: str, effort: float) -> None:
    """Effort 0.5 has the lower RMS but its swing knee 12° off on t2."""
    metrics['rms_deg'] = dict.fromkeys(SEGMENTS, 3.0 if effort == 0.5 else 3.5)
    metrics['mpc']['failures'] = 0
    metrics['gait_lab'] = {'swing_knee_peak_error_max_deg':
                           12.0 if (effort, trial) == (0.5, 't2') else 10.0}


kneed_run = functools.partial(edited_run, edit=_knee_off_on_t2)


def test_a_knee_band_picks_the_best_setting_among_those_with_the_fewest_runs_out_of_it(
        tmp_path: Path) -> None:
    trials = (Trial('default', None), Trial('t2', None))
    grid = parse_grid({'mpc.mpc.weights.effort': [0.5, 1.0]}, CLASSES)
    plain = run_batch(trials, grid, tmp_path / 'a', executor='inline', progress=False,
                      run_fn=kneed_run)
    assert plain.best is not None and plain.best.label == 'S1'   # 3.0 < 3.5
    banded = run_batch(trials, grid, tmp_path / 'a', executor='inline', progress=False,
                       run_fn=kneed_run, knee_band_deg=10.0)
    assert banded.executed == 0   # the same runs, chosen again
    assert [s.out_of_band for s in banded.summaries] == [1, 0]
    assert banded.best is not None and banded.best.label == 'S2'
    assert 'more than 10° off (0 for this one)' in banded.summary_md.read_text()
    for bad in (0.0, -1.0, float('nan')):
        with pytest.raises(GaitInputError, match='--knee-band'):
            run_batch(trials, grid, tmp_path / 'b', run_fn=kneed_run, knee_band_deg=bad)


def cli_batch_of_two_trials(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, run_fn: Any,
                            *flags: str) -> Path:
    """``gait-sim batch default t2.bvh --loso FLAGS`` over effort {0.5, 1.0}, one step, with
    ``run_fn`` in place of the pipeline; asserts exit 0 and returns the batch's folder."""
    use_run_fn(monkeypatch, run_fn)
    (tmp_path / 't2.bvh').write_text('')
    grid = write_grid(tmp_path, 'mpc.mpc.weights.effort: [0.5, 1.0]\n')
    out = tmp_path / 'b'
    argv = ['batch', 'default', str(tmp_path / 't2.bvh'), '--grid', str(grid), '--out',
            str(out), '--steps', '1', '--no-progress', '--loso', *flags]
    assert cli_main.main(argv) == 0
    return out


def test_cli_knee_band_reaches_the_best_setting_and_the_held_out_tables(
    fake_graph: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = cli_batch_of_two_trials(monkeypatch, tmp_path, kneed_run, '--knee-band', '10')
    text = capsys.readouterr().out
    assert 'best setting by rms_mean: S2 = 3.500 (0 runs out of the 10° knee band)' in text
    loso = (out / 'loso.md').read_text()
    # held out t2: chosen on 'default', where both settings are within the band -> 0.5
    assert '| t2 | t2 | mpc.mpc.weights.effort=0.5 |' in loso
    assert 'Held out: 1 of 2 trials out of that band' in loso


def _one_bad_segment(metrics: dict[str, Any], trial: str, effort: float) -> None:
    """Effort 0.5 has the lower leg mean (2.125 against 3) from one bad segment (5.5°),
    effort 1.0 the same 3° on every segment."""
    metrics['rms_deg'] = dict.fromkeys(SEGMENTS, 3.0 if effort == 1.0 else 1.0)
    if effort == 0.5:
        metrics['rms_deg']['left_thigh'] = 5.5


lopsided_run = functools.partial(edited_run, edit=_one_bad_segment)


def test_the_worst_leg_segment_as_the_metric_prefers_the_balanced_setting(
    fake_graph: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    trials = (Trial('default', None), Trial('t2', None))
    grid = parse_grid({'mpc.mpc.weights.effort': [0.5, 1.0]}, CLASSES)
    by_mean = run_batch(trials, grid, tmp_path / 'a', executor='inline', progress=False,
                        run_fn=lopsided_run)
    assert by_mean.best is not None and by_mean.best.label == 'S1'   # 2.125 < 3
    by_max = run_batch(trials, grid, tmp_path / 'a', executor='inline', progress=False,
                       run_fn=lopsided_run, metric='rms_leg_max')
    assert by_max.executed == 0 and by_max.best is not None and by_max.best.label == 'S2'
    assert [s.mean['rms_leg_max'] for s in by_max.summaries] == [5.5, 3.0]
    # the CLI: the held-out table carries the metric's own column
    out = cli_batch_of_two_trials(monkeypatch, tmp_path, lopsided_run, '--metric',
                                  'rms_leg_max')
    assert 'best setting by rms_leg_max: S2 = 3.000' in capsys.readouterr().out
    loso = (out / 'loso.md').read_text()
    assert '| rms_mean | rms_leg_max | swing_knee_err_deg |' in loso
    assert '| t2 | t2 | mpc.mpc.weights.effort=1.0 | 3.000 |' in loso


def test_rerun_redoes_only_incomplete_runs(tmp_path: Path) -> None:
    log = tmp_path / 'calls.log'
    run_fn = functools.partial(fake_run, log=log)
    trials = (Trial('default', None), Trial('t2', None))
    grid = parse_grid(GRID, CLASSES)
    out = tmp_path / 'b'
    first = run_batch(trials, grid, out, executor='inline', progress=False, run_fn=run_fn)
    assert len(calls(log)) == 4 and first.executed == 4
    table = first.results_csv.read_text()
    # a kill after metrics.json but before the done-file: the half-written run dir remains
    half, gone = first.tasks[1], first.tasks[2]
    (half.run_dir / DONE_FILE).unlink()
    (half.run_dir / 'figures').mkdir()
    import shutil
    shutil.rmtree(gone.run_dir)
    log.unlink()
    second = run_batch(trials, grid, out, executor='inline', progress=False, run_fn=run_fn)
    assert sorted(calls(log)) == sorted([half.run_id, gone.run_id])  # fake refuses a bag
    assert second.executed == 2 and second.failed == 0
    assert not (half.run_dir / 'figures').exists()  # the stale folder was cleaned
    assert second.results_csv.read_text() == table
    log.unlink()
    third = run_batch(trials, grid, out, executor='inline', progress=False, run_fn=run_fn)
    assert calls(log) == [] and third.executed == 0
    # a different base (steps) is a different run: everything redone
    run_batch(trials, grid, out, base=RunRequest(out_dir=out, steps=1), executor='inline',
              progress=False, run_fn=run_fn)
    assert len(calls(log)) == 4


def test_interrupted_batch_completes_only_missing_runs(tmp_path: Path) -> None:
    log = tmp_path / 'calls.log'
    trials = (Trial('default', None), Trial('t2', None), Trial('t3', None))
    grid = parse_grid(GRID, CLASSES)
    out = tmp_path / 'b'
    with pytest.raises(KeyboardInterrupt):
        run_batch(trials, grid, out, executor='inline', progress=False,
                  run_fn=functools.partial(fake_run, log=log, interrupt_after=3))
    done = sorted(p.parent.name for p in (out / 'runs').glob(f'*/{DONE_FILE}'))
    assert len(done) == 3
    partial = read_csv(out / 'results.csv')  # written for what finished
    assert [r['status'] for r in partial] == ['ok'] * 3 + ['failed'] * 3
    log.unlink()
    res = run_batch(trials, grid, out, executor='inline', progress=False,
                    run_fn=functools.partial(fake_run, log=log))
    assert sorted(calls(log)) == sorted(t.run_id for t in res.tasks[3:])
    assert res.failed == 0 and res.executed == 3


def test_processes_and_local_cluster_give_identical_tables(tmp_path: Path) -> None:
    pytest.importorskip('distributed')
    log = tmp_path / 'calls.log'
    trials = (Trial('default', None), Trial('t2', None))
    grid = parse_grid({'mpc.mpc.weights.effort': [0.5, -1.0, 2.0]}, CLASSES)
    run_fn = functools.partial(fake_run, log=log)
    procs = run_batch(trials, grid, tmp_path / 'p', executor='processes', workers=2,
                      progress=False, run_fn=run_fn)
    dask = run_batch(trials, grid, tmp_path / 'd', executor='dask', workers=2,
                     progress=False, run_fn=run_fn)
    assert len(calls(log)) == 12
    order = [(r['trial'], r['mpc.mpc.weights.effort']) for r in procs.rows]
    assert order == [(t, e) for t in ('default', 't2') for e in (0.5, -1.0, 2.0)]
    assert procs.rows == dask.rows and procs.failed == 2
    for name in ('results.csv', 'results.md', 'summary.md'):
        assert (tmp_path / 'p' / name).read_text() == (tmp_path / 'd' / name).read_text()


def test_a_dead_worker_process_fails_only_its_own_run(tmp_path: Path) -> None:
    log = tmp_path / 'calls.log'
    trials = (Trial('default', None), Trial('t2', None), Trial('t3', None))
    res = run_batch(trials, parse_grid(GRID, CLASSES), tmp_path / 'b', workers=2,
                    progress=False, run_fn=functools.partial(crashing_run, log=log))
    assert [r['status'] for r in res.rows] == ['ok', 'ok', 'failed', 'ok', 'ok', 'ok']
    assert 'terminated abruptly' in res.rows[2]['error']
    assert len(set(calls(log))) == 5  # every other run completed (some after a retry)


_PACED_STEP_S = {'fa_01': 0.45, 'no_01': 0.55, 'sl_01': 0.70, 'sl_02': 0.72}
_PACED_RMS = {('fast', 0.5): 3.0, ('fast', 2.0): 4.0, ('normal', 0.5): 3.0,
              ('normal', 2.0): 4.0, ('slow', 0.5): 6.0, ('slow', 2.0): 4.0}


def _paced(metrics: dict[str, Any], trial: str, effort: float) -> None:
    """A step time per trial and an RMS set by pace and effort."""
    pace = {'fa': 'fast', 'no': 'normal', 'sl': 'slow'}[trial[:2]]
    metrics['rms_deg'] = dict.fromkeys(SEGMENTS, _PACED_RMS[(pace, effort)])
    for step in metrics['steps']:
        step['duration'] = _PACED_STEP_S[trial]


paced_run = functools.partial(edited_run, edit=_paced)


def test_cli_leave_one_pace_out_scores_each_pace_with_the_setting_of_the_others(
    fake_graph: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    use_run_fn(monkeypatch, paced_run)
    files = []
    for name in _PACED_STEP_S:
        files.append(tmp_path / f'{name}.bvh')
        files[-1].write_text('')
    grid = write_grid(tmp_path, 'mpc.mpc.weights.effort: [0.5, 2.0]\n')
    out = tmp_path / 'b'
    argv = ['batch', *map(str, files), '--grid', str(grid), '--out', str(out), '--steps', '1',
            '--no-progress', '--lopo']
    assert cli_main.main(argv) == 0
    capsys.readouterr()
    text = (out / 'lopo.md').read_text()
    assert not (out / 'loso.md').exists()   # only what was asked for
    # without fast: effort 0.5 = mean(3, 6, 6) = 5 > 4 -> 2.0, scored 4 on fast; the same
    # for normal; without slow: 0.5 = 3 < 4 -> 0.5, scored 6 on both slow trials
    chosen = {line.split(' | ')[1]: line.split(' | ')[2] for line in text.splitlines()
              if line.startswith('| ') and line.split(' | ')[1] in _PACED_STEP_S}
    assert chosen == {'fa_01': 'mpc.mpc.weights.effort=2.0', 'no_01': 'mpc.mpc.weights.effort=2.0',
                      'sl_01': 'mpc.mpc.weights.effort=0.5', 'sl_02': 'mpc.mpc.weights.effort=0.5'}
    assert '| pace | trial |' in text and '| slow | sl_02 |' in text
    assert '| **held-out mean** | | | | 5.00 | 5.00 |' in text   # (4 + 4 + 6 + 6) / 4


def test_cli_runs_the_batch_and_exits_1_on_failed_runs(
    fake_graph: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    seen: dict[str, Any] = {}
    real = batch.run_batch

    def spy(*args: Any, **kwargs: Any) -> Any:
        seen.update(kwargs)
        return real(*args, **{**kwargs, 'run_fn': fake_run})

    monkeypatch.setattr(batch, 'run_batch', spy)
    grid = write_grid(tmp_path, 'mpc.mpc.weights.effort: [0.5, 2.0]\n')
    out = tmp_path / 'b'
    argv = ['batch', 'default', str(tmp_path / 'ghost.bvh'), '--grid', str(grid),
            '--out', str(out), '--steps', '1', '--no-progress']
    assert cli_main.main(argv) == 1
    text = capsys.readouterr().out
    assert '4 runs (2 trials x 2 settings): 2 ok, 2 failed' in text
    assert text.count('failed ghost__') == 2 and 'best setting by rms_mean' in text
    assert seen['executor'] == 'processes' and seen['workers'] == 1
    assert seen['base'].steps == 1
    with pytest.raises(SystemExit) as exc:  # one executor at a time
        cli_main.main(argv + ['--workers', '2', '--scheduler', 'tcp://x:1'])
    assert exc.value.code == 2
    capsys.readouterr()
    assert cli_main.main(argv + ['--local-cluster', '2', '--metric', 'rms_trunk']) == 1
    text = capsys.readouterr().out
    assert '2 complete from before' in text  # only the failed runs were tried again
    assert (seen['executor'], seen['workers'], seen['metric']) == ('dask', 2, 'rms_trunk')


# -- the real pipeline (skipped until every node of the graph exists) -------------------------
def _real_graph() -> None:
    try:
        gait_sim.params.graph_node_classes()
    except ImportError as err:
        pytest.skip(f'node graph not complete yet: {err}')


REAL_GRID = "'*.model.parameter_set': [seed, de_leva]\n"
NO_JIT = 'mpc:\n  ros__parameters:\n    mpc:\n      jit: false\n'
"""(the seed parameter set is a subject of its own: no two-minute compilation of its
double-support NLP in the tests)"""


def test_real_pipeline_batch_workers_and_local_cluster_agree(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    _real_graph()
    pytest.importorskip('distributed')
    monkeypatch.setitem(cli_main.VERBS, 'batch', ('gait_sim.cli.batch', 'batch'))
    grid = write_grid(tmp_path, REAL_GRID)
    out = tmp_path / 'p'
    config = tmp_path / 'nojit.yaml'
    config.write_text(NO_JIT)
    code = cli_main.main(['batch', 'default', '--grid', str(grid), '--steps', '1',
                          '--config', str(config), '--workers', '2', '--out', str(out),
                          '--no-progress'])
    rows = read_csv(out / 'results.csv')
    assert code == 0, [r['error'] for r in rows]
    assert [r['*.model.parameter_set'] for r in rows] == ['seed', 'de_leva']
    for row in rows:
        m = json.loads((out / 'runs' / row['run'] / 'metrics.json').read_text())
        assert float(row['rms_left_shin']) == m['rms_deg']['left_shin']
        assert math.isfinite(float(row['rms_mean']))
    assert rows[0]['rms_mean'] != rows[1]['rms_mean']  # the subject model matters
    dask = run_batch((Trial('default', None),), load_grid(grid), tmp_path / 'd',
                     base=RunRequest(out_dir=tmp_path, steps=1, config=config), executor='dask',
                     workers=2,
                     progress=False)

    def strip(rs: Any) -> list[dict[str, str]]:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rs]

    assert strip(read_csv(dask.results_csv)) == strip(rows)
    assert set(METRIC_COLUMNS) - set(TIMING_COLUMNS) <= set(strip(rows)[0])
