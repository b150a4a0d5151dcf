"""Leave-one-subject-out selection over a batch's results (an independent hand count)."""

from __future__ import annotations

from gait_sim.batch import step_time_s
from gait_sim.validation import (
    PACE_BOUNDS_S,
    leave_one_pace_out,
    leave_one_subject_out,
    loso_markdown,
    out_of_band,
    pace_of,
    subject_of,
)


def _row(trial: str, effort: float, rms: float, status: str = 'ok') -> dict:
    return {'trial': trial, 'mpc.mpc.weights.effort': effort, 'rms_mean': rms,
            'rms_trunk': rms / 2, 'status': status}


def test_subjects_from_cmu_names() -> None:
    assert subject_of('07_04') == '07' and subject_of('08_09') == '08'
    assert subject_of('FunctionalWalk') == 'FunctionalWalk'


def test_each_subject_is_scored_with_the_setting_best_on_the_others() -> None:
    rows = [  # setting A (effort 0.3) is best for 02 and 07, setting B for 08
        _row('02_01', 0.3, 3.0), _row('02_01', 1.0, 5.0),
        _row('07_01', 0.3, 4.0), _row('07_01', 1.0, 6.0),
        _row('07_03', 0.3, 4.0), _row('07_03', 1.0, 6.0),
        _row('08_03', 0.3, 9.0), _row('08_03', 1.0, 2.0),
    ]
    held = {h.group: h for h in leave_one_subject_out(rows, ['mpc.mpc.weights.effort'])}
    assert set(held) == {'02', '07', '08'}
    # without 02: A = mean(4, 4, 9) = 5.67, B = mean(6, 6, 2) = 4.67 -> B, scored 5.0 on 02
    assert held['02'].setting == {'mpc.mpc.weights.effort': 1.0}
    assert abs(held['02'].chosen_on - 14 / 3) < 1e-12
    assert [r['rms_mean'] for r in held['02'].rows] == [5.0]
    # without 07: A = mean(3, 9) = 6, B = mean(5, 2) = 3.5 -> B; without 08: A (3.67 < 5.67)
    assert held['07'].setting == {'mpc.mpc.weights.effort': 1.0}
    assert [r['rms_mean'] for r in held['07'].rows] == [6.0, 6.0]
    assert held['08'].setting == {'mpc.mpc.weights.effort': 0.3}
    text = loso_markdown(list(held.values()), ['rms_mean', 'rms_trunk'], 'rms_mean',
                         {'rms_mean': 4.0, 'rms_trunk': 2.0})
    assert '| **held-out mean** | | | | 6.50 | 3.25 |' in text   # (5 + 6 + 6 + 9) / 4
    assert 'in-sample best setting' in text


def test_a_setting_with_failed_runs_is_not_chosen_while_another_has_none() -> None:
    rows = [_row('02_01', 0.3, 3.0), _row('02_01', 1.0, 5.0),
            _row('07_01', 0.3, 1.0, status='failed'), _row('07_01', 1.0, 6.0),
            _row('07_03', 0.3, 1.0), _row('07_03', 1.0, 6.0)]
    held = {h.group: h for h in leave_one_subject_out(rows, ['mpc.mpc.weights.effort'])}
    assert held['02'].setting == {'mpc.mpc.weights.effort': 1.0}   # A failed on 07_01
    assert leave_one_subject_out([_row('02_01', 0.3, 3.0)], ['mpc.mpc.weights.effort']) == []


def test_paces_from_the_step_time() -> None:
    fast, slow = PACE_BOUNDS_S
    assert pace_of(fast - 1e-9) == 'fast' and pace_of(fast) == 'normal'
    assert pace_of(slow - 1e-9) == 'normal' and pace_of(slow) == 'slow'
    assert pace_of(None) is None and pace_of(0.0) is None and pace_of(float('nan')) is None
    assert step_time_s({'steps': [{'duration': 0.5}, {'duration': 0.7}]}) == 0.6
    assert step_time_s({'steps': []}) is None and step_time_s({}) is None


def test_leave_one_pace_out_takes_a_trials_step_time_from_any_of_its_runs() -> None:
    def row(trial: str, effort: float, rms: float, step: float | None,
            status: str = 'ok') -> dict:
        return {**_row(trial, effort, rms, status), 'step_s': step}

    rows = [  # 08_04's failed run has no step time; its pace comes from its other run
        row('08_09', 0.3, 3.0, 0.45), row('08_09', 1.0, 5.0, 0.45),
        row('02_01', 0.3, 3.0, 0.55), row('02_01', 1.0, 4.0, 0.55),
        row('08_04', 0.3, 9.0, None, status='failed'), row('08_04', 1.0, 2.0, 0.66),
        row('nostep', 0.3, 1.0, None), row('nostep', 1.0, 1.0, None),   # left out
    ]
    held = {h.group: h for h in leave_one_pace_out(rows, ['mpc.mpc.weights.effort'])}
    assert set(held) == {'fast', 'normal', 'slow'}
    # without slow: 0.3 = 3 < 1.0 = 4.5 -> 0.3; without fast: 0.3 failed on 08_04 -> 1.0
    assert held['slow'].setting == {'mpc.mpc.weights.effort': 0.3}
    assert [r['status'] for r in held['slow'].rows] == ['failed']
    assert held['fast'].setting == {'mpc.mpc.weights.effort': 1.0}
    assert [r['rms_mean'] for r in held['fast'].rows] == [5.0]
    text = loso_markdown(list(held.values()), ['rms_mean'], 'rms_mean', group='pace')
    assert text.startswith('| pace | trial |') and '| slow | 08_04 |' in text


def test_a_knee_band_prefers_the_setting_whose_swing_knee_stays_within_it() -> None:
    def row(trial: str, effort: float, rms: float, knee: float | None,
            status: str = 'ok') -> dict:
        return {**_row(trial, effort, rms, status), 'swing_knee_err_deg': knee}

    rows = [  # A (0.3) has the lower RMS everywhere, but its knee is 12° off on 07_01
        row('02_01', 0.3, 3.0, 4.0), row('02_01', 1.0, 3.5, 6.0),
        row('07_01', 0.3, 3.0, 12.0), row('07_01', 1.0, 3.5, 9.9),
        row('08_03', 0.3, 3.0, 10.0), row('08_03', 1.0, 3.5, 15.0),
        row('09_01', 0.3, 3.0, None), row('09_01', 1.0, 3.5, 30.0, status='failed'),
    ]
    key = ['mpc.mpc.weights.effort']
    a, b = {key[0]: 0.3}, {key[0]: 1.0}
    assert all(h.setting == a for h in leave_one_subject_out(rows, key))
    held = {h.group: h for h in leave_one_subject_out(rows, key, knee_band_deg=10.0)}
    # 10.0 itself is within the band and a missing value counts as within; the failed run
    # is not counted as out, but B is not chosen while A has no failure (every fold but 09)
    assert {g: h.setting for g, h in held.items()} == {'02': a, '07': a, '08': a, '09': a}
    held = {h.group: h for h in leave_one_subject_out(rows[:6], key, knee_band_deg=10.0)}
    # without 02: A 1 out (07_01), B 1 (08_03) -> A; without 07: A 0, B 1 -> A;
    # without 08: A 1 (07_01), B 0 -> B although its RMS is higher
    assert {g: h.setting for g, h in held.items()} == {'02': a, '07': a, '08': b}
    assert held['08'].chosen_on == 3.5
    assert out_of_band(rows, 10.0) == 2 and out_of_band(rows, None) == 0   # not the failed
    text = loso_markdown(list(held.values()), ['rms_mean'], 'rms_mean', knee_band_deg=10.0)
    # held out: 02_01 (A, 4°), 07_01 (A, 12°), 08_03 (B, 15°)
    assert 'more than 10° off' in text and 'Held out: 2 of 3 trials out of that band' in text
    assert 'band' not in loso_markdown(list(held.values()), ['rms_mean'], 'rms_mean')
