"""``gait-sim bench``: the JSON of a tiny --quick run, and one-line errors for bad arguments."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gait_sim import bench
from gait_sim.cli.main import main


@pytest.fixture(scope='module')
def quick(tmp_path_factory):
    pytest.importorskip('do_mpc')
    out = tmp_path_factory.mktemp('bench') / 'bench.json'
    assert main(['bench', '--quick', '--out', str(out), '--no-progress']) == 0
    return out, json.loads(out.read_text())


def _ordered(stats):
    return 0 < stats['p50'] <= stats['p99'] <= stats['max'] and math.isfinite(stats['max'])


def test_quick_bench_has_the_required_keys(quick):
    _, result = quick
    for key in bench.REQUIRED_KEYS:
        assert key in result, key
    assert result['quick'] is True
    assert _ordered(result['mpc_solve_ms'])
    assert 0 < result['realtime_factor'] < math.inf
    for name in ('do_mpc', 'casadi_ipopt'):
        entry = result['baseline'][name]
        assert entry['solve_ms_p50'] > 0 and entry['ratio'] > 0
        # ratio = baseline / ours, as the JSON says
        assert entry['ratio'] == pytest.approx(
            entry['solve_ms_p50'] / result['baseline']['ours']['solve_ms_p50'])
    mach = result['machine']
    assert mach['cores'] >= 1 and mach['python'] and mach['casadi'] and mach['cpu_model']
    assert 'OPENBLAS_NUM_THREADS' in mach['env']
    for probe in (mach['speed_probe'], result['speed_probe_end']):
        assert probe['samples'] >= 5
        assert 0 < probe['min'] <= probe['p10'] <= probe['p50'] <= probe['p90'] <= probe['max']
        assert probe['slowdown_p50'] == pytest.approx(probe['p50'] / probe['min'])


def test_speed_probe_times_the_same_work_each_sample():
    a = np.eye(60)
    # the work is deterministic (the probe's spread is the machine's, not the work's)
    assert bench._probe_work(a) == bench._probe_work(a) == pytest.approx(
        sum(i * 0.5 for i in range(3000)) + 20.0)
    probe = bench.speed_probe(0.05)
    assert probe['samples'] >= 5 and probe['slowdown_p50'] >= 1.0


def test_quick_bench_values_are_sane(quick):
    out, result = quick
    # the solve times are the control steps' (as metrics.json counts them), not the
    # presolves each step gets before the walk
    runs = [run for by_rate in result['pipeline'].values() for run in by_rate]
    assert runs and all(run['solves'] == run['metrics_solves'] > 0 for run in runs)
    # the same NLPs: IPOPT on our formulation and do-mpc agree with plain CasADi + IPOPT
    agree = result['agreement']
    assert agree['do_mpc']['plan_torque_max_abs_nm'] < 1e-3
    assert agree['ours_ipopt']['plan_torque_max_abs_nm'] < 1e-3
    assert agree['ours']['plan_torque_max_abs_nm'] < 5.0  # FATROP at its looser tolerance
    misses = result['deadline_misses']
    assert set(misses) == {'100', '200'}
    for rate, m in misses.items():
        assert 0 <= m['count'] <= m['solves'] and m['deadline_ms'] == pytest.approx(
            1e3 / float(rate))
    # one step at 200 Hz has about twice the solves of 100 Hz
    assert misses['200']['solves'] == pytest.approx(2 * misses['100']['solves'], abs=2)
    horizon = result['scaling']['horizon']
    assert [p['knots'] for p in horizon] == list(bench.QUICK.knots)
    assert all(_ordered(p['solve_ms']) for p in horizon)
    assert [p['rate_hz'] for p in result['scaling']['rate']] == [100.0, 200.0]
    png = out.with_name('bench_scaling.png')
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert result['plot'] == png.name


def test_quick_bench_double_support_side_by_side(quick):
    _, result = quick
    ds = result['phase_baseline']
    assert ds['trials'] == ['default gait'] and ds['samples'] == bench.QUICK.samples
    assert ds['knots'] == bench.QUICK.mpc['mpc.knots']
    ours = ds['ours']['solve_ms_p50']
    for name in bench.PHASE_BASELINES:
        entry = ds[name]
        assert entry['successes'] == ds['samples'] and _ordered(entry['solve_ms'])
        assert entry['ratio'] == pytest.approx(entry['solve_ms_p50'] / ours)
    assert ds['ratio_ours_textbook_do_mpc'] == pytest.approx(
        [1.0, ds['casadi_ipopt']['ratio'], ds['do_mpc']['ratio']])
    # (the quick configuration's step has two local optima: no bound on the agreement here,
    # tests/gait_mpc/test_phase_baselines.py checks it)
    for name in ('casadi_ipopt', 'do_mpc'):
        agree = ds[name]['agreement_vs_ours']
        assert 0 <= agree['plan_torque_p50_abs_nm'] <= agree['plan_torque_max_abs_nm'] < 1e3
    assert ds['ipopt_tolerances']['tol'] == pytest.approx(1e-4)  # MpcSettings' default
    assert len(ds['presolves']) == 1 and set(ds['presolves'][0]) >= set(bench.PHASE_BASELINES)
    ipopt, conf = ds['closed_loop_ipopt']['default gait'], ds['configured']
    assert conf['solver'] == 'rti' and conf['default gait']['solves'] == ipopt['solves']
    assert ds['nlps_recorded'] == ipopt['solves'] + 1


def test_tables_render_the_result(quick):
    _, result = quick
    text = bench.format_table(result)
    assert 'MPC solve ms' in text and 'do_mpc' in text
    assert 'double support (default gait, N = 6)' in text and 'ours : textbook : do-mpc' in text
    md = bench.markdown_tables(result)
    assert md.count('| 4 |') >= 1 and '| do_mpc |' in md
    assert '| double support: formulation |' in md and '| default gait | rti |' in md


@pytest.mark.parametrize('argv', [
    ['--samples', '0'],
    ['--repeats', 'x'],
    ['--trial', 'no/such/file.bvh'],
])
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as err:
        main(['bench', *argv])
    assert err.value.code == 2
    assert 'error' in capsys.readouterr().err


@pytest.mark.parametrize('target', ['dir', 'txt'])
def test_bad_out_is_one_line_exit_2(target, tmp_path, capsys):
    out = tmp_path if target == 'dir' else tmp_path / 'bench.txt'
    assert main(['bench', '--quick', '--out', str(out), '--no-progress']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('gait-sim: error: --out')


def test_bad_config_is_a_one_line_error():
    with pytest.raises(bench.GaitInputError, match=r'mpc\.knots'):
        bench.run_bench(bench.BenchConfig(mpc={'mpc.knots': 0}), progress=False)
    with pytest.raises(bench.GaitInputError, match='rate'):
        bench.run_bench(bench.BenchConfig(rates_hz=(0.0,)), progress=False)


def test_missing_shared_trial_is_skipped_with_a_note(monkeypatch):
    monkeypatch.setattr(bench, 'find_shared_trial', lambda *a, **k: None)
    notes: list[str] = []
    assert bench._resolve_trials(bench.BenchConfig(), notes) == (None,)
    assert notes and 'skipped' in notes[0]
    assert bench._resolve_phase_trials(bench.BenchConfig(), notes) == (None,)
    assert 'default gait' in notes[1]


def test_without_out_the_json_goes_to_stdout(quick, monkeypatch, capsys):
    _, result = quick
    monkeypatch.setattr(bench, 'run_bench', lambda config, **kw: result)
    assert main(['bench', '--quick', '--no-progress', '--markdown']) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)['mpc_solve_ms'] == result['mpc_solve_ms']
    assert 'MPC solve ms' in captured.err and '| knots N |' in captured.err


def test_speed_variants_rti_and_fatrop_select_their_solver():
    from gait_model.config import ModelConfig
    from gait_mpc.settings import MpcSettings

    model = ModelConfig().build()
    base = MpcSettings(knots=4, jit=False)
    # rti is the default configuration, fatrop its converged counterpart in the stage
    assert MpcSettings().solver == 'rti' and 'rti' in bench.VARIANTS
    assert {'default', 'fatrop'} <= set(bench.BenchConfig().variants)
    rti = bench._variant_mpc('rti', model, base)
    assert rti.settings.solver == 'rti' and rti._rti is not None
    fat = bench._variant_mpc('fatrop_tol_1e-3', model, base.replace(solver='rti'))
    assert (fat.settings.solver, fat.settings.tol) == ('fatrop', 1e-3)


def test_trial_option_is_used_by_both_phase_modes(monkeypatch, capsys):
    seen = []

    def fake(config, **kwargs):
        seen.append(config)
        return {}

    monkeypatch.setattr(bench, 'run_bench', fake)
    assert main(['bench', '--trial', 'default', '--no-progress']) == 0
    capsys.readouterr()
    assert seen[0].trials == seen[0].phase_trials == (None,)
