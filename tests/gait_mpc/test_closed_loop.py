"""The ROS-free closed loop over whole walks."""

from __future__ import annotations

import mpc_cases as cases
import numpy as np
import pytest

from gait_contract.joints import SEGMENTS, segments_from_coordinates
from gait_contract.schedule import step_ticks
from gait_mocap.playback import load_kinematics, load_schedule
from gait_model.config import ModelConfig
from gait_mpc.closed_loop import simulate
from gait_mpc.settings import MpcSettings
from gait_plant.plant import PlantSettings


def _schedule(mocap=None):
    if mocap is None:
        config = ModelConfig()
        kin = None
    else:
        kin, _ = load_kinematics(mocap)
        config = ModelConfig(height_m=float(kin.height_m),
                             thigh_length_m=float(kin.thigh_length_m),
                             shin_length_m=float(kin.shin_length_m))
    params = config.parameters()
    kin, _, schedule = load_schedule(mocap, steps=2, thigh_length_m=params.La,
                                     shin_length_m=params.Lb)
    return config.build(), kin, schedule


@pytest.fixture(scope='module')
def default_walk():
    model, _, schedule = _schedule(None)
    return schedule, simulate(schedule.plans, model, MpcSettings(jit=False))


def test_two_steps_of_the_default_gait_reach_every_end_posture(default_walk):
    _, res = default_walk
    assert res.failures == 0
    assert len(res.step_ends) == 2
    assert np.degrees(np.abs(res.endpoint_errors())).max() < 1.0


def test_the_second_step_starts_where_the_plant_is(default_walk):
    _, res = default_walk
    k0, _ = step_ticks(res.plans[1], 100.0)
    i = int(np.argmin(np.abs(res.times_s - k0 / 100.0)))
    end = res.step_ends[0]
    # relabelled end state of step 0 (seed mode keeps the velocities) ...
    np.testing.assert_allclose(res.states[i], end.x[[0, 2, 1, 4, 3, 5, 7, 6, 9, 8]], atol=1e-12)
    # ... so the anatomical angles are continuous across the stance change
    np.testing.assert_allclose(res.angles[i],
                               segments_from_coordinates(end.x[:5], res.plans[0].stance))
    # and it is not the plan's own start posture (closed loop, not a reset)
    assert np.abs(res.states[i, :5] - res.plans[1].z0).max() > 1e-6
    assert res.stance[i] == int(res.plans[1].stance)
    assert res.stance[i - 1] == int(res.plans[0].stance)


def test_result_arrays_line_up(default_walk):
    _, res = default_walk
    n = len(res.times_s)
    assert res.angles.shape == (n, len(SEGMENTS)) and res.states.shape == (n, 10)
    assert res.torques.shape == (n - 1, 6) and len(res.results) == n - 1
    assert np.all(np.diff(res.times_s) > 0)
    np.testing.assert_allclose(np.diff(res.times_s), 0.01, atol=1e-12)


def test_gaps_between_steps_are_refused():
    plan = cases.nearby_plan(duration_s=0.1)
    later = type(plan)(**{**plan.__dict__, 'index': 1, 't_start_s': 0.2})
    with pytest.raises(ValueError, match='contiguous'):
        simulate([plan, later], cases.model(), MpcSettings(knots=4, jit=False), PlantSettings())


def test_a_cmu_trial_meets_the_end_point_target(cmu_dir):
    model, kin, schedule = _schedule(cmu_dir / '07_01.bvh')
    res = simulate(schedule.plans, model, MpcSettings(jit=False))
    assert res.failures == 0
    assert np.degrees(np.abs(res.endpoint_errors())).max() < 1.0
    t_file = kin.times_s - schedule.t0_s
    ref = np.stack([np.interp(res.times_s, t_file, kin.angles[:, j]) for j in range(5)], axis=1)
    rms = np.degrees(np.sqrt(np.mean((res.angles - ref) ** 2, axis=0)))
    assert np.all(rms[1:] < 15.0)  # a walk, not a fall (the measured values are in docs/tuning.md)
