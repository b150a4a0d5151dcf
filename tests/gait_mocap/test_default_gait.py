"""The bundled default gait: the issue's Fourier table, events, plans."""

from __future__ import annotations

import numpy as np
import pytest

from gait_contract.errors import GaitInputError
from gait_contract.joints import SEGMENTS, Stance
from gait_mocap.default_gait import (
    STRIDE_PERIOD_S,
    default_events,
    default_kinematics,
    default_schedule_lengths,
)
from gait_mocap.steps import model_hip_velocity, plan_steps

# Hand-copied from issue 3 ("Default gait"): a0, a1, b1, a2, b2, a3, b3 (deg), enough for a
# check at phases where higher harmonics are evaluated by the module too.
ISSUE_A0 = {'trunk': -0.305, 'right_thigh': 17.089, 'left_thigh': 15.531,
            'right_shin': -24.295, 'left_shin': -22.132}
ISSUE_SUM_A = {  # a0 + sum of all a_h: the angle at p = 0 (right heel strike)
    'trunk': -0.305 + 0.833 - 1.199 + 0.016 - 0.361 - 0.025 + 0.018,
    'right_thigh': 17.089 + 25.172 - 6.737 - 0.389 - 0.002 - 0.611 + 0.376,
    'left_thigh': 15.531 - 25.403 - 6.738 + 1.177 - 0.107 + 0.845 + 0.400,
    'right_shin': -24.295 + 14.940 + 12.114 + 1.510 + 1.302 + 0.568 - 0.034,
    'left_shin': -22.132 - 15.114 + 13.031 - 1.675 + 1.061 - 0.717 - 0.141,
}
# at p = 1/4: cos(2 pi h/4) = 0, -1, 0, 1, 0, -1 ; sin = 1, 0, -1, 0, 1, 0
ISSUE_QUARTER = {
    'right_thigh': 17.089 + 3.670 + 6.737 - 3.553 - 0.002 + 0.044 - 0.376,
    'left_shin': -22.132 - 17.162 - 13.031 - 3.655 + 1.061 - 0.010 + 0.141,
}


def test_angles_follow_the_issue_table() -> None:
    kin = default_kinematics(strides=1, rate_hz=1000.0 / STRIDE_PERIOD_S)
    deg = np.degrees(kin.angles)
    for k, name in enumerate(SEGMENTS):
        assert deg[0, k] == pytest.approx(ISSUE_SUM_A[name], abs=1e-9)
        assert deg[:-1, k].mean() == pytest.approx(ISSUE_A0[name], abs=1e-6)  # full period
    kin_q = default_kinematics(strides=1, rate_hz=4 / STRIDE_PERIOD_S * 10)
    deg_q = np.degrees(kin_q.angles[10])
    assert kin_q.times_s[10] == pytest.approx(STRIDE_PERIOD_S / 4)
    assert deg_q[SEGMENTS.index('right_thigh')] == pytest.approx(ISSUE_QUARTER['right_thigh'])
    assert deg_q[SEGMENTS.index('left_shin')] == pytest.approx(ISSUE_QUARTER['left_shin'])
    np.testing.assert_allclose(kin.angles[0], kin.angles[-1], atol=1e-12)  # periodic


def test_rates_are_the_derivative() -> None:
    kin = default_kinematics(strides=2, rate_hz=1000.0)
    numeric = np.gradient(kin.angles, kin.times_s, axis=0)
    np.testing.assert_allclose(kin.rates[1:-1], numeric[1:-1], atol=2e-3)


def test_default_events_and_plans() -> None:
    strides = 3
    kin = default_kinematics(strides)
    events = default_events(strides)
    assert events.heel_strikes['right'].size == strides + 1
    la, lb = default_schedule_lengths()
    schedule = plan_steps(kin, events, thigh_length_m=la, shin_length_m=lb)
    assert len(schedule.plans) == 2 * strides
    stances = [p.stance for p in schedule.plans]
    assert stances == [Stance.RIGHT, Stance.LEFT] * strides
    for plan in schedule.plans:
        expect = 0.496 if plan.stance is Stance.RIGHT else 0.504
        assert plan.duration_s == pytest.approx(expect * STRIDE_PERIOD_S, abs=1 / 120 + 1e-9)
        toe = 0.601 - 0.496 if plan.stance is Stance.LEFT else 0.117
        assert plan.t_toe_off_s - plan.t_start_s == pytest.approx(
            toe * STRIDE_PERIOD_S, abs=1 / 120 + 1e-9)
    # the hip path: at walking speed at every boundary, and in single support moving as the
    # pinned stance leg moves it (exact rates), up to the 0.02 m/s vertical drift correction
    hip_v = np.gradient(kin.hip_centre(), kin.times_s, axis=0)
    for plan in schedule.plans:
        v = model_hip_velocity(plan.z0, plan.dz0, la, lb)
        assert 0.9 < v[0] < 1.5 and abs(v[1]) < 0.5
    mid = np.argmin(np.abs(kin.times_s - 0.3 * STRIDE_PERIOD_S))  # right single support
    exact = model_hip_velocity(kin.angles[mid], kin.rates[mid], la, lb)
    np.testing.assert_allclose(hip_v[mid], exact, atol=0.03)
    speed = (kin.hip_centre()[-1, 0] - kin.hip_centre()[0, 0]) / kin.times_s[-1]
    assert 1.0 < speed < 1.2
    assert np.all(np.abs(schedule.swing_ankle_height_m) < 0.06)


def test_bad_strides() -> None:
    with pytest.raises(GaitInputError):
        default_kinematics(0)
    with pytest.raises(GaitInputError):
        default_kinematics(2, rate_hz=float('nan'))
