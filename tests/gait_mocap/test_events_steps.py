"""Gait events, plausibility on every CMU trial, and step plans with pinned-foot velocities."""

from __future__ import annotations

import itertools
from pathlib import Path

import mocap_synth as ms
import numpy as np
import pytest

from gait_contract.errors import GaitInputError, InfeasibleSettingsError
from gait_contract.joints import Stance, coordinates_from_segments
from gait_mocap.bvh import bvh_to_trial, parse_bvh, read_bvh
from gait_mocap.events import detect_gait_events, swing_knee_flexion_peaks
from gait_mocap.segments import sagittal_kinematics
from gait_mocap.steps import (
    double_support_travel,
    model_hip_velocity,
    pinned_stance_rates,
    plan_steps,
    swing_ankle_height,
)

LA, LB = 0.42, 0.44  # model lengths differing from the skeleton's on purpose


@pytest.fixture(scope='module')
def cmu(cmu_trials: list[Path]) -> list[tuple[str, object, object]]:
    out = []
    for path in cmu_trials:
        kin = sagittal_kinematics(read_bvh(path))
        out.append((path.name, kin, detect_gait_events(kin)))
    return out


def test_every_cmu_trial_is_plausible_walking(cmu: list) -> None:
    for name, kin, events in cmu:
        for side in ('right', 'left'):
            assert events.heel_strikes[side].size >= 2, (name, side)
            assert events.toe_offs[side].size >= 1, (name, side)
        schedule = plan_steps(kin, events, thigh_length_m=LA, shin_length_m=LB)
        assert len(schedule.plans) >= 3, name
        for plan in schedule.plans:
            assert 0.35 <= plan.duration_s <= 0.9, (name, plan.duration_s)
        p2p = np.degrees(np.ptp(kin.angles[:, 1:3], axis=0))
        assert np.all((p2p >= 45) & (p2p <= 75)), (name, p2p)
        peaks = swing_knee_flexion_peaks(kin, events)
        for side in ('right', 'left'):
            deg = np.degrees(peaks[side])
            assert deg.size >= 1 and np.all((deg >= 55) & (deg <= 95)), (name, side, deg)
        # stride time between same-side strikes equals two steps
        for side in ('right', 'left'):
            strides = np.diff(events.heel_strikes[side])
            assert np.all((strides > 0.8) & (strides < 1.6)), (name, strides)


def test_events_alternate_heel_strike_and_toe_off(cmu: list) -> None:
    for name, _, events in cmu:
        for side in ('right', 'left'):
            seq = [kind for _, s, kind in events.sequence() if s == side]
            assert all(a != b for a, b in itertools.pairwise(seq)), (name, side, seq)


def test_plan_boundaries_pin_the_stance_foot(cmu: list) -> None:
    from gait_mocap.segments import smoothed_derivative

    for name, kin, events in cmu:
        schedule = plan_steps(kin, events, thigh_length_m=LA, shin_length_m=LB)
        v_hip = smoothed_derivative(kin.hip_centre(), kin.times_s, kin.rate_hz)
        hip = kin.hip_centre()  # independent: a 7-frame secant of the raw hip path
        secant = np.full_like(hip, np.nan)
        secant[3:-3] = (hip[6:] - hip[:-6]) / (kin.times_s[6:] - kin.times_s[:-6])[:, None]
        plans = schedule.plans
        assert all(m == ('exact', 'exact') for m in schedule.boundary_method), name
        assert plans[0].t_start_s == 0.0
        for k, (plan, (i0, i1)) in enumerate(zip(plans, schedule.frames, strict=True)):
            assert plan.index == k
            assert plan.t_start_s == pytest.approx(kin.times_s[i0] - schedule.t0_s)
            assert plan.t_start_s < plan.t_toe_off_s < plan.t_end_s
            if k:
                assert plan.stance is plans[k - 1].stance.other
                assert plan.t_start_s == pytest.approx(plans[k - 1].t_end_s)
            for z, dz, frame in ((plan.z0, plan.dz0, i0), (plan.zT, plan.dzT, i1)):
                np.testing.assert_allclose(
                    z, coordinates_from_segments(kin.angles[frame], plan.stance))
                v_model = model_hip_velocity(z, dz, LA, LB)
                np.testing.assert_allclose(v_model, v_hip[frame], atol=1e-9)
                assert np.linalg.norm(v_model - secant[frame]) < 0.15, name
                fd = coordinates_from_segments(kin.rates[frame], plan.stance)
                np.testing.assert_allclose(dz[[0, 2, 4]], fd[[0, 2, 4]])
            assert schedule.swing_ankle_height_m[k, 0] == pytest.approx(
                swing_ankle_height(plan.z0, LA, LB))
        # the finite-difference stance rates would give a hip that nearly stops
        fd_v = []
        for plan, (i0, _), fd in zip(plans, schedule.frames, schedule.fd_stance_rates,
                                     strict=True):
            dz = coordinates_from_segments(kin.rates[i0], plan.stance).copy()
            dz[[1, 3]] = fd[0]
            fd_v.append(np.linalg.norm(model_hip_velocity(plan.z0, dz, LA, LB)))
        assert np.median(fd_v) < 0.5 * np.median(np.linalg.norm(v_hip, axis=1)), name


def test_step_selection() -> None:
    kin = sagittal_kinematics(bvh_to_trial(parse_bvh(ms.walker_bvh(n_frames=600))))
    events = detect_gait_events(kin)
    every = plan_steps(kin, events, thigh_length_m=LA, shin_length_m=LB)
    assert every.n_available == len(every.plans) >= 6
    two = plan_steps(kin, events, thigh_length_m=LA, shin_length_m=LB, n_steps=2, first_step=1)
    assert len(two.plans) == 2 and two.plans[0].t_start_s == 0.0
    np.testing.assert_allclose(two.plans[0].z0, every.plans[1].z0)
    assert two.t0_s == pytest.approx(every.t0_s + every.plans[1].t_start_s)
    with pytest.raises(InfeasibleSettingsError, match='consecutive steps'):
        plan_steps(kin, events, thigh_length_m=LA, shin_length_m=LB, n_steps=50)
    with pytest.raises(InfeasibleSettingsError):
        plan_steps(kin, events, thigh_length_m=-1.0, shin_length_m=LB)


def test_standing_still_has_no_steps() -> None:
    kin = sagittal_kinematics(bvh_to_trial(parse_bvh(ms.walker_bvh(walking=False))))
    events = detect_gait_events(kin)
    assert all(v.size == 0 for v in events.heel_strikes.values())
    with pytest.raises(GaitInputError, match='no detectable steps'):
        plan_steps(kin, events, thigh_length_m=LA, shin_length_m=LB)


def test_stance_is_the_leg_that_struck() -> None:
    kin = sagittal_kinematics(bvh_to_trial(parse_bvh(ms.walker_bvh(n_frames=600))))
    events = detect_gait_events(kin)
    schedule = plan_steps(kin, events, thigh_length_m=LA, shin_length_m=LB)
    for plan in schedule.plans:
        side = plan.stance.label
        t = plan.t_start_s + schedule.t0_s
        assert np.min(np.abs(events.heel_strikes[side] - t)) < 1e-9
        assert plan.stance in (Stance.RIGHT, Stance.LEFT)


def test_pinned_rates_exact_and_straight_knee_fallback() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        a = rng.uniform(-0.6, 0.6)
        b = a - rng.uniform(0.2, 1.2)  # flexed knee
        v = rng.uniform(-1.5, 1.5, size=2)
        rates, method = pinned_stance_rates(a, b, v, LA, LB, np.zeros(2))
        assert method == 'exact'
        z, dz = np.array([0, a, 0, b, 0]), np.array([0, rates[0], 0, rates[1], 0])
        np.testing.assert_allclose(model_hip_velocity(z, dz, LA, LB), v, atol=1e-12)
    # straight knee: the hip cannot move along the leg; the knee keeps its measured rate and the
    # leg's rotation matches the velocity across the leg
    a = b = 0.3
    fd = np.array([0.4, 0.1])
    v = np.array([1.2, -0.3])
    rates, method = pinned_stance_rates(a, b, v, LA, LB, fd, max_knee_rate=8.0)
    assert method == 'fd_knee'
    assert rates[0] - rates[1] == pytest.approx(fd[0] - fd[1])
    z, dz = np.array([0, a, 0, b, 0]), np.array([0, rates[0], 0, rates[1], 0])
    residual = model_hip_velocity(z, dz, LA, LB) - v
    leg = np.array([-np.sin(a), np.cos(a)])  # ankle -> hip direction
    across = np.array([leg[1], -leg[0]])
    assert residual @ across == pytest.approx(0.0, abs=1e-12)
    assert residual @ leg == pytest.approx(-(v @ leg), abs=1e-3)


def test_c3d_straight_knees_keep_rates_physiological(c3d_dir: Path) -> None:
    from gait_mocap.c3d import read_c3d
    from gait_mocap.segments import smoothed_derivative

    for path in sorted(c3d_dir.glob('*.c3d')):
        kin = sagittal_kinematics(read_c3d(path))
        events = detect_gait_events(kin)
        schedule = plan_steps(kin, events, thigh_length_m=LA, shin_length_m=LB)
        knee_rate = smoothed_derivative(kin.knee_flexion, kin.times_s, kin.rate_hz)
        for plan, methods, (i0, i1), err in zip(schedule.plans, schedule.boundary_method,
                                                schedule.frames,
                                                schedule.hip_velocity_error_m_s, strict=True):
            col = 0 if plan.stance is Stance.RIGHT else 1
            bound = 1.5 * np.abs(knee_rate[:, col]).max()
            for dz, method, frame, e in ((plan.dz0, methods[0], i0, err[0]),
                                         (plan.dzT, methods[1], i1, err[1])):
                assert abs(dz[1] - dz[3]) <= bound + 1e-9, path.name
                assert np.all(np.abs(dz[[1, 3]]) < np.radians(400)), (path.name, dz)
                if method == 'exact':
                    assert e < 1e-9
                else:
                    fd = coordinates_from_segments(kin.rates[frame], plan.stance)
                    assert dz[1] - dz[3] == pytest.approx(fd[1] - fd[3])
                    assert e < 0.8


def test_double_support_travel_is_each_points_forward_motion(cmu: list) -> None:
    """Stance ankle and trailing toe moved by known amounts between heel strike and toe off."""
    import dataclasses

    _, kin, events = cmu[0]
    schedule = plan_steps(kin, events, thigh_length_m=LA, shin_length_m=LB)
    plan = schedule.plans[0]
    stance = plan.stance.label
    trailing = 'left' if stance == 'right' else 'right'
    t = kin.times_s
    points = dict(kin.points)
    points[f'{stance}_ankle'] = np.column_stack([0.4 * t, np.full_like(t, 0.1)])   # 0.4 m/s
    points[f'{trailing}_toe'] = np.column_stack([np.full_like(t, -0.3), 0.02 * t])  # still
    moved = dataclasses.replace(kin, points=points)
    ankle, toe = double_support_travel(moved, plan, schedule.t0_s)
    ds = plan.t_toe_off_s - plan.t_start_s
    assert ds > 0.05
    assert ankle == pytest.approx(0.4 * ds, abs=1e-9)
    assert toe == pytest.approx(0.0, abs=1e-12)
    # on the capture itself the stance foot moves forward, less than a foot length
    ankle, toe = double_support_travel(kin, plan, schedule.t0_s)
    assert 0.0 < ankle < 0.2 and -0.05 < toe < 0.2
