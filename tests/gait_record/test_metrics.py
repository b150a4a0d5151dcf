import json
import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from gait_contract.joints import SEGMENTS, Stance, coordinates_from_segments
from gait_contract.layouts import MPC_DIAGNOSTICS
from gait_contract.records import StepPlan
from gait_record.metrics import (
    JOINTS,
    compute_metrics,
    joint_angles,
    metrics_json,
    seed_style_rms_deg,
    summarise_metrics,
    write_metrics,
)
from gait_record.run_data import AngleSeries, RunData, run_from_messages, synthetic_messages


@pytest.mark.parametrize(('offset_deg', 'amp_deg', 'periods'), [
    ([1.0, -2.0, 3.0, 0.0, 0.5], [0.0, 4.0, 2.0, 7.0, 1.0], 3),
    ([0.0, 0.0, 0.0, 0.0, 0.0], [5.0, 5.0, 5.0, 5.0, 5.0], 1),
    ([-4.0, 3.0, 2.5, -1.0, 6.0], [2.0, 0.0, 9.0, 3.0, 3.0], 7),
])
def test_raw_rms_of_offset_plus_sinusoid_is_exact(offset_deg, amp_deg, periods):
    msgs, md = synthetic_messages(np.radians(offset_deg), np.radians(amp_deg), periods)
    metrics = compute_metrics(run_from_messages(msgs, md))
    c, a = np.asarray(offset_deg), np.asarray(amp_deg)
    expected = np.sqrt(c ** 2 + a ** 2 / 2)
    got = np.array([metrics['rms_deg'][s] for s in SEGMENTS])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    # hip = thigh - trunk and knee = thigh - shin: the differences combine linearly
    idx = {s: i for i, s in enumerate(SEGMENTS)}
    for joint, (p, d) in {'right_hip': ('right_thigh', 'trunk'),
                          'left_hip': ('left_thigh', 'trunk'),
                          'right_knee': ('right_thigh', 'right_shin'),
                          'left_knee': ('left_thigh', 'left_shin')}.items():
        dc, da = c[idx[p]] - c[idx[d]], a[idx[p]] - a[idx[d]]
        assert metrics['joint_rms_deg'][joint] == pytest.approx(
            math.sqrt(dc ** 2 + da ** 2 / 2), abs=1e-9)


def test_endpoint_error_is_the_offset_where_the_sinusoid_vanishes():
    offset = np.array([1.0, -2.0, 3.0, 0.5, -1.5])
    msgs, md = synthetic_messages(np.radians(offset), np.radians(3.0), periods=3)
    steps = compute_metrics(run_from_messages(msgs, md))['steps']
    assert [(s['index'], s['stance'], s['t_start'], s['duration']) for s in steps] == \
        [(0, 'right', 0.0, 0.5), (1, 'left', 0.5, 0.5)]
    # step 0 ends at 0.5 s where sin(2 pi 3 t / 1 s) = 0: error = offset exactly
    got = np.array([steps[0]['endpoint_error_deg'][s] for s in SEGMENTS])
    np.testing.assert_allclose(got, offset, rtol=0, atol=1e-9)


def _run(plant_t, plant_y, mocap_t, mocap_y, plans, **kw):
    return RunData(AngleSeries(plant_t, plant_y), AngleSeries(mocap_t, mocap_y), tuple(plans),
                   **kw)


def test_endpoint_target_is_mapped_from_stance_coordinates():
    # left stance: zT = [psi, alpha1 (left thigh), alpha2 (right thigh), beta1, beta2]
    target_seg = np.radians([2.0, 10.0, -20.0, 5.0, -30.0])
    z_t = coordinates_from_segments(target_seg, Stance.LEFT)
    assert z_t[1] == target_seg[SEGMENTS.index('left_thigh')]
    plan = StepPlan(4, Stance.LEFT, 0.0, 1.0, 0.1, np.zeros(5), z_t, np.zeros(5), np.zeros(5))
    t = np.linspace(0.0, 1.0, 11)
    held = np.radians([3.0, 10.0, -18.0, 5.0, -31.0])
    run = _run(t, np.tile(held, (11, 1)), t, np.zeros((11, 5)), [plan])
    step = compute_metrics(run)['steps'][0]
    assert step['stance'] == 'left' and step['index'] == 4
    got = [step['endpoint_error_deg'][s] for s in SEGMENTS]
    np.testing.assert_allclose(got, [1.0, 0.0, 2.0, 0.0, -1.0], atol=1e-12)


def test_a_step_the_plant_never_finished_has_no_endpoint_error():
    t = np.linspace(0.0, 0.5, 51)
    plans = [StepPlan(i, Stance(i % 2), 0.4 * i, 0.4, 0.4 * i, np.zeros(5), np.zeros(5),
                      np.zeros(5), np.zeros(5)) for i in range(3)]
    steps = compute_metrics(_run(t, np.zeros((51, 5)), t, np.zeros((51, 5)), plans))['steps']
    assert [s['index'] for s in steps] == [0, 1]  # step 2 starts after the plant stopped
    assert steps[0]['endpoint_error_deg'] is not None
    assert steps[1]['endpoint_error_deg'] is None


@pytest.mark.parametrize('degree', [3, 9, 15])
def test_seed_style_fit_reproduces_a_polynomial_on_raw_seconds(degree):
    # the run clock far from 0: MATLAB-style polyfit on raw seconds is ill conditioned there
    rng = np.random.default_rng(degree)
    t0 = 120.0
    coef = rng.normal(size=(degree + 1, 5)) * 0.3
    polys = [Polynomial(coef[:, k], domain=[t0, t0 + 1.2]) for k in range(5)]
    tp = t0 + np.arange(0, 1.2, 0.01)
    tm = t0 + np.arange(0.004, 1.19, 1 / 120)
    model = np.stack([p(tp) for p in polys], axis=1)
    c = np.radians([0.5, 1.0, 2.0, 3.0, 4.0])
    mocap = np.stack([p(tm) for p in polys], axis=1) - c
    np.testing.assert_allclose(seed_style_rms_deg(tp, model, tm, mocap), np.degrees(c),
                               rtol=0, atol=1e-9)


def test_seed_style_rms_in_the_metrics_is_the_fit_against_raw_mocap():
    t0 = 3.0
    tp = t0 + np.arange(0, 1.0, 0.01)
    tm = t0 + np.arange(0.0, 1.05, 1 / 120)
    base = Polynomial([0.1, -0.4, 0.9, 0.3, -0.7], domain=[t0, t0 + 1])
    model = np.tile(base(tp)[:, None], (1, 5))
    offsets = np.radians([0.0, 1.0, 2.0, 3.0, 4.0])
    mocap = base(tm)[:, None] + offsets
    plan = StepPlan(0, Stance.RIGHT, t0, 1.0, t0, np.zeros(5), np.zeros(5), np.zeros(5),
                    np.zeros(5))
    m = compute_metrics(_run(tp, model, tm, mocap, [plan]))
    seed = [m['rms_deg_seed_style'][s] for s in SEGMENTS]
    np.testing.assert_allclose(seed, np.degrees(offsets), rtol=0, atol=1e-9)
    # the raw RMS interpolates mocap linearly: close to, not exactly, the offset
    raw = np.array([m['rms_deg'][s] for s in SEGMENTS])
    np.testing.assert_allclose(raw, np.degrees(offsets), atol=1e-2)
    assert abs(raw[0] - seed[0]) > 1e-4


def test_seed_style_smoothing_removes_what_a_polynomial_cannot_follow():
    t = np.arange(0.0, 1.0, 0.005)
    smooth = np.sin(2 * np.pi * t)
    wiggle = 0.05 * np.sin(2 * np.pi * 40 * t)  # 40 Hz: far beyond a degree-15 fit
    seed = seed_style_rms_deg(t, (smooth + wiggle)[:, None], t, smooth[:, None])[0]
    raw = np.degrees(np.sqrt(np.mean(wiggle ** 2)))
    assert seed < 0.2 * raw


def test_joint_angle_convention():
    deg = np.radians
    # trunk upright, thigh forward 20 deg, shin vertical: hip flexed 20, knee flexed 20
    a = joint_angles(deg([0.0, 20.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(np.degrees(a), [20.0, 0.0, 20.0, 0.0], atol=1e-12)
    # trunk leaning back 10 deg with the thighs vertical opens the hips: extension (< 0)
    a = joint_angles(deg([10.0, 0.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(np.degrees(a), [-10.0, -10.0, 0.0, 0.0], atol=1e-12)
    # left shin swung back 30 deg (foot behind) under a vertical thigh: left knee flexed 30
    a = joint_angles(deg([0.0, 0.0, 0.0, 0.0, -30.0]))
    assert dict(zip(JOINTS, np.degrees(a), strict=True))['left_knee'] == pytest.approx(30.0)


def _diag_row(stamp, ms, status, solves, failures, misses):
    row = np.zeros(MPC_DIAGNOSTICS.size)
    for name, v in (('stamp', stamp), ('solve_ms', ms), ('status', status),
                    ('solves', solves), ('failures', failures), ('deadline_misses', misses)):
        row[MPC_DIAGNOSTICS.index(name)] = v
    return row


def test_mpc_statistics_from_the_diagnostics():
    t = np.linspace(0.0, 1.0, 101)
    plan = StepPlan(0, Stance.RIGHT, 0.0, 1.0, 0.1, np.zeros(5), np.zeros(5), np.zeros(5),
                    np.zeros(5))
    ms = np.arange(1.0, 101.0)
    # counters are running totals; one row was lost (counter says 101 solves)
    diag = [_diag_row(0.01 * i, ms[i], 0, i + 2, i // 50, i // 90) for i in range(100)]
    run = _run(t, np.zeros((101, 5)), t, np.zeros((101, 5)), [plan], diagnostics=diag,
               metadata={'rate_hz': '100'})
    mpc = compute_metrics(run)['mpc']
    assert mpc == {'solves': 101, 'failures': 1, 'deadline_misses': 1,
                   'solve_ms_p50': pytest.approx(50.5), 'solve_ms_p99': pytest.approx(99.01),
                   'solve_ms_max': 100.0, 'rate_hz': 100.0}


def test_no_diagnostics_gives_zero_counts_and_null_times():
    t = np.linspace(0.0, 1.0, 11)
    plan = StepPlan(0, Stance.RIGHT, 0.0, 1.0, 0.1, np.zeros(5), np.zeros(5), np.zeros(5),
                    np.zeros(5))
    m = compute_metrics(_run(t, np.zeros((11, 5)), t, np.zeros((11, 5)), [plan]))
    assert m['mpc'] == {'solves': 0, 'failures': 0, 'deadline_misses': 0, 'solve_ms_p50': None,
                        'solve_ms_p99': None, 'solve_ms_max': None, 'rate_hz': None}
    assert m['realtime_factor'] is None and m['mode'] is None and m['subject'] is None


def test_metrics_json_has_the_design_schema_and_is_deterministic(tmp_path):
    msgs, md = synthetic_messages(0.01, 0.02)
    m1 = compute_metrics(run_from_messages(msgs, md))
    m2 = compute_metrics(run_from_messages(list(reversed(msgs)), dict(md)))
    assert metrics_json(m1) == metrics_json(m2)
    # DESIGN section 11's keys, plus 'phases' (--phases; None when the bag does not say)
    # and 'timing' (DESIGN 6a: the plant's run status; None values without one)
    # and the walk's status (issue 15)
    assert set(m1) == {'mode', 'phases', 'mocap', 'subject', 'steps', 'rms_deg',
                       'rms_deg_seed_style', 'joint_rms_deg', 'mpc', 'realtime_factor',
                       'startup_wall_s', 'timing', 'status', 'failure_share', 'fell', 'gait_lab'}
    assert m1['timing'] == {'timing': None, 'state': None, 'ticks': None,
                            'held_commands': None, 'late_commands': None}
    assert set(m1['rms_deg']) == set(SEGMENTS) == set(m1['rms_deg_seed_style'])
    assert set(m1['joint_rms_deg']) == set(JOINTS)
    assert set(m1['mpc']) == {'solves', 'failures', 'solve_ms_p50', 'solve_ms_p99',
                              'solve_ms_max', 'deadline_misses', 'rate_hz'}
    assert set(m1['steps'][0]) == {'index', 'stance', 't_start', 'duration',
                                   'endpoint_error_deg'}
    assert m1['mode'] == 'predictive' and m1['mocap'] == 'synthetic'
    assert m1['subject'] == {'mass_kg': 70.0, 'height_m': 1.75}
    assert m1['realtime_factor'] == 2.5
    path = write_metrics(m1, tmp_path / 'out' / 'metrics.json')
    text = path.read_text()
    assert text == json.dumps(m1, sort_keys=True, indent=2) + '\n'
    assert json.loads(text) == m1


def test_a_diverged_plant_gives_null_not_nan():
    t = np.linspace(0.0, 1.0, 51)
    y = np.zeros((51, 5))
    y[30:, 2] = np.nan
    plan = StepPlan(0, Stance.RIGHT, 0.0, 1.0, 0.1, np.zeros(5), np.zeros(5), np.zeros(5),
                    np.zeros(5))
    m = compute_metrics(_run(t, y, t, np.zeros((51, 5)), [plan]))
    assert m['rms_deg']['left_thigh'] is None and m['rms_deg']['trunk'] == 0.0
    assert m['rms_deg_seed_style']['left_thigh'] is None
    assert m['joint_rms_deg']['left_hip'] is None
    json.loads(metrics_json(m))  # valid strict JSON


def test_summary_names_every_number():
    msgs, md = synthetic_messages(np.radians(2.0), 0.0)
    m = compute_metrics(run_from_messages(msgs, md))
    text = summarise_metrics(m)
    assert 'R thigh' in text and 'seed-style' in text and 'p99' in text
    assert text.count('2.00') >= 10  # raw and seed-style RMS of every segment
    assert '1 failures' in text


def test_gait_lab_measures_see_a_stiff_swing_knee() -> None:
    """An independent check: a model whose swing knee stays straight shows its peak deficit."""
    from gait_contract.joints import Stance
    from gait_contract.records import StepPlan
    from gait_record.metrics import gait_lab
    from gait_record.run_data import AngleSeries, RunData

    t = np.linspace(0.0, 0.5, 51)
    plan = StepPlan(0, Stance.RIGHT, 0.0, 0.5, 0.1, np.zeros(5), np.zeros(5), np.zeros(5),
                    np.zeros(5))
    capture = np.zeros((t.size, 5))
    flex = np.radians(60.0) * np.sin(np.pi * t / 0.5) ** 2     # left knee: peak 60 at mid step
    capture[:, 4] = -flex                                       # left shin behind the thigh
    model = capture.copy()
    model[:, 4] = 0.2 * capture[:, 4]                           # stiff: peak 12 deg
    empty = AngleSeries(np.zeros(0), np.zeros((0, 5)))
    run = RunData(plant=empty, mocap=empty, reference=empty, plans=(plan,))
    lab = gait_lab(run, t, model, capture)
    (knee,) = lab['swing_knee']
    assert knee['swing'] == 'left'
    assert knee['capture_peak_deg'] == pytest.approx(60.0)
    assert knee['model_peak_deg'] == pytest.approx(12.0)
    assert knee['peak_error_deg'] == pytest.approx(-48.0)
    assert knee['capture_peak_at'] == pytest.approx(0.5)
    assert lab['swing_knee_peak_error_max_deg'] == pytest.approx(48.0)
    assert lab['rom_deg']['left_knee'] == {'model': pytest.approx(12.0),
                                           'capture': pytest.approx(60.0)}
