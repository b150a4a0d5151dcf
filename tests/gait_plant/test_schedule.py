"""gait_contract.schedule: the one rule by which plant and MPC agree on the active step."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gait_contract.joints import Stance
from gait_contract.records import StepPlan
from gait_contract.schedule import active_plan, end_tick, quantise_plans, step_ticks, tick

Z = np.zeros(5)
P0 = StepPlan(0, Stance.RIGHT, 0.0, 0.5583, 0.1, Z, Z, Z, Z)
P1 = dataclasses.replace(P0, index=1, stance=Stance.LEFT, t_start_s=0.5583, duration_s=0.5417)


def test_tick_rounds_to_the_nearest_grid_point_without_float_noise():
    assert [tick(k / 100.0, 100.0) for k in range(0, 200, 7)] == list(range(0, 200, 7))
    assert tick(0.5583, 100.0) == 56 and tick(0.554, 100.0) == 55 and tick(0.555, 100.0) == 56


def test_quantised_steps_stay_contiguous_and_keep_their_boundary_values():
    q0, q1 = quantise_plans([P1, P0], 100.0)
    assert (q0.index, q1.index) == (0, 1)
    assert q0.t_start_s == 0.0 and q0.t_end_s == pytest.approx(0.56)
    assert q1.t_start_s == pytest.approx(0.56) and q1.t_end_s == pytest.approx(1.10)
    assert step_ticks(q0, 100.0)[1] == step_ticks(q1, 100.0)[0]
    np.testing.assert_array_equal(q1.zT, P1.zT)


def test_active_plan_switches_exactly_at_the_quantised_boundary():
    plans = [P0, P1]
    assert active_plan(plans, 0.55, 100.0).index == 0
    assert active_plan(plans, 0.56, 100.0).index == 1     # raw boundary 0.5583 -> tick 56
    assert active_plan(plans, 1.09, 100.0).index == 1
    assert active_plan(plans, 1.10, 100.0) is None        # the walk is over
    assert active_plan(plans, -0.01, 100.0) is None
    assert end_tick(plans, 100.0) == 110 and end_tick([], 100.0) is None


def test_a_step_shorter_than_a_tick_keeps_one_tick():
    short = dataclasses.replace(P0, duration_s=0.001)
    assert step_ticks(short, 100.0) == (0, 1)


def test_active_plan_memoises_the_quantised_plan_per_plan_and_rate():
    plans = [P0, P1]
    first = active_plan(plans, 0.3, 100.0)
    assert active_plan(plans, 0.31, 100.0) is first   # no rebuild per tick
    fresh = dataclasses.replace(P0)                    # an equal plan, another object
    assert active_plan([fresh, P1], 0.3, 100.0) is not first
    at_50 = active_plan(plans, 0.3, 50.0)              # another grid: quantised again
    assert at_50 is not first and at_50.t_end_s == pytest.approx(0.56)
    assert active_plan(plans, 0.57, 50.0).index == 1 and active_plan(plans, 0.57, 100.0).index == 1
