"""The double-support plant with the stance foot rolling on its heel (``HeelRocker``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gait_contract.joints import Stance
from gait_contract.records import StepPlan
from gait_model.config import ModelConfig
from gait_model.double_support import heel_rocker
from gait_plant.double_support import DoubleSupportPlant, Phase
from gait_plant.plant import PlantSettings

MODEL = ModelConfig().build()
H = MODEL.params.height_m
Z_DS = np.array([0.05, 0.35, -0.25, 0.10, -0.60])
W = np.array([5.0, -3.0, 2.0, -1.0, -20.0, -10.0])


def _plan(toe_off_s: float = 0.15, index: int = 0, t0: float = 0.0,
          stance: Stance = Stance.RIGHT) -> StepPlan:
    return StepPlan(index=index, stance=stance, t_start_s=t0, duration_s=0.5,
                    t_toe_off_s=t0 + toe_off_s, z0=Z_DS, zT=Z_DS,
                    dz0=np.array([0.0, -1.0, 0.6, -1.2, 1.0]), dzT=np.zeros(5))


def _plant(pitch_deg: float) -> DoubleSupportPlant:
    return DoubleSupportPlant(MODEL, PlantSettings(),
                              rocker=heel_rocker(pitch_deg, H, None))


def test_stance_ankle_rolls_forward_and_the_toe_stays_on_the_ground() -> None:
    p = _plant(25.0)
    p.reset(_plan())
    r = p.rocker
    b0 = r.offset(0.0, 0.0, 0.15)[0][0]
    ankle0, toe_w = p.stance_ankle.copy(), p.toe_world().copy()
    assert np.allclose(ankle0, [0.0, b0[1]]) and b0[0] < -0.03
    xs = []
    for k in range(15):
        p.advance(W, 0.01)
        assert p.phase == (Phase.DOUBLE if k < 14 else Phase.SINGLE)
        assert np.allclose(p.toe_world(), toe_w, atol=1e-15)          # fixed on the ground
        assert abs(p.ds.constraint(p.x[:5], p.toe)) < 1e-9              # the foot on its toe
        assert np.allclose(p.stance_ankle - p.ankle_flat, r.offset(p.t_s, 0.0, 0.15)[0][0])
        xs.append(p.stance_ankle[0])
    assert np.all(np.diff(xs) >= 0)                                    # always forward
    travel = p.stance_ankle - ankle0
    assert travel[0] == pytest.approx(-b0[0], abs=1e-12)               # 3.4 cm
    assert travel[1] == pytest.approx(-b0[1], abs=1e-12)
    assert np.allclose(p.stance_ankle, p.ankle_flat) and p.stance_ankle[1] == 0.0
    assert p.log.max_constraint_m < 1e-6                               # before projection
    # single support after it: the pinned plant (the ankle stays)
    p.advance(W * 0.1, 0.02)
    assert np.allclose(p.stance_ankle, p.ankle_flat)


def test_off_is_the_pinned_plant_bit_for_bit() -> None:
    a = DoubleSupportPlant(MODEL, PlantSettings())
    b = _plant(0.0)
    for p in (a, b):
        p.reset(_plan())
        for _ in range(20):
            p.advance(W, 0.01)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.stance_ankle, b.stance_ankle)
    assert np.array_equal(np.array(a.log.stance_force), np.array(b.log.stance_force))


def test_the_rocker_changes_the_walk_and_the_stance_reaction() -> None:
    a, b = _plant(0.0), _plant(25.0)
    for p in (a, b):
        p.reset(_plan())
        for _ in range(10):
            p.advance(W, 0.01)
    assert np.max(np.abs(a.x - b.x)) > 1e-3
    # momentum balance: R1 = M (a_com + b'' + g) - F with b'' from the rocker
    sa, sb = np.array(a.log.stance_force), np.array(b.log.stance_force)
    assert np.max(np.abs(sa - sb)) > 1.0


def test_compiled_step_matches_the_numpy_path_with_the_rocker() -> None:
    a, b = _plant(30.0), _plant(30.0)
    for p in (a, b):
        p.reset(_plan(toe_off_s=0.08))
    for _ in range(6):
        xa = a.advance(W, 0.01)
        if b.phase == Phase.DOUBLE:
            b.w = W.copy()
            xb = b._advance_double_stepwise(W, 10, 0.001)
        else:
            xb = b.advance(W, 0.01)
        np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-11)
        np.testing.assert_allclose(a.stance_ankle, b.stance_ankle, atol=1e-14)
    np.testing.assert_allclose(np.array(a.log.stance_force), np.array(b.log.stance_force),
                               rtol=1e-9, atol=1e-7)
    assert a.log.heel_samples == b.log.heel_samples


def test_heel_strike_lands_pitched_and_rolls_in_the_next_step() -> None:
    p = _plant(20.0)
    p.reset(_plan(toe_off_s=0.1))
    for _ in range(30):
        p.advance(W * 0.2, 0.01)
    swing = p.stance_ankle + MODEL.swing_ankle(p.x[:5])
    nxt = dataclasses.replace(_plan(toe_off_s=0.12, index=1, t0=p.t_s, stance=Stance.LEFT))
    p.change_stance(Stance.LEFT, nxt)
    b0 = p.rocker.offset(p.t_s, p.t_s, p.t_s + 0.12)[0][0]
    assert p.phase == Phase.DOUBLE
    assert p.stance_ankle[0] == pytest.approx(swing[0], abs=1e-12)     # the landing ankle
    assert np.allclose(p.ankle_flat, [swing[0] - b0[0], 0.0])
    assert abs(p.ds.constraint(p.x[:5], p.toe)) < 1e-9
    toe_w = p.toe_world().copy()
    p.advance(W * 0.2, 0.12)
    assert p.phase == Phase.SINGLE and np.allclose(p.stance_ankle, p.ankle_flat)
    assert np.allclose(p.toe_world(), toe_w)


def _quadratic(pitch_deg: float, impact: str = 'relabel') -> DoubleSupportPlant:
    return DoubleSupportPlant(MODEL, PlantSettings(impact=impact),
                              rocker=heel_rocker(pitch_deg, H, None, profile='quadratic'))


def test_quadratic_roll_starts_moving_and_the_start_rates_follow_it() -> None:
    p = _quadratic(10.0)
    p.reset(_plan(toe_off_s=0.1))
    v0 = p.rocker.offset(0.0, 0.0, 0.1)[1][0]
    assert np.linalg.norm(v0) > 0.2 and np.array_equal(p._landing_velocity(), v0)
    # the rates are in the moving frame: G dz = n . p', p' = -b'
    assert abs(float(p.ds.f_constraint_rate_moving(p.x[:5], p.x[5:], p.toe, -v0))) < 1e-12
    assert abs(float(p.ds.f_constraint_rate(p.x[:5], p.x[5:], p.toe))) > 1e-3
    toe_w = p.toe_world().copy()
    for _ in range(10):
        p.advance(W, 0.01)
        assert np.allclose(p.toe_world(), toe_w, atol=1e-15)
        assert abs(p.ds.constraint(p.x[:5], p.toe)) < 1e-9
    assert p.phase == Phase.SINGLE and np.allclose(p.stance_ankle, p.ankle_flat)
    # smoothstep lands at rest: the pinned start projection, as before
    s = _plant(10.0)
    s.reset(_plan(toe_off_s=0.1))
    assert s._landing_velocity() is None


@pytest.mark.parametrize('impact', ['relabel', 'impact'])
def test_quadratic_heel_strike_lands_rolling(impact) -> None:
    p = _quadratic(10.0, impact)
    p.reset(_plan(toe_off_s=0.1))
    for _ in range(30):
        p.advance(W * 0.2, 0.01)
    z_old, dz_old = p.x[:5].copy(), p.x[5:].copy()
    nxt = _plan(toe_off_s=0.12, index=1, t0=p.t_s, stance=Stance.LEFT)
    p.change_stance(Stance.LEFT, nxt)
    hs = p.log.heel_strikes[-1]
    v = p.rocker.offset(p.t_s, p.t_s, p.t_s + 0.12)[1][0]
    assert np.linalg.norm(v) > 0.1
    assert abs(float(p.ds.f_constraint_rate_moving(p.x[:5], p.x[5:], p.toe, -v))) < 1e-10
    # the same map as gait_model's heel strike with the landing ankle's b'
    from gait_model.double_support import heel_strike
    ref = heel_strike(p.ds, z_old, dz_old, mode=impact, lock_knee=True, landing_velocity=v)
    assert np.array_equal(hs.dz, ref.dz) and np.array_equal(p.x[5:], ref.dz)
    toe_w = p.toe_world().copy()
    p.advance(W * 0.2, 0.12)
    assert p.phase == Phase.SINGLE and np.allclose(p.toe_world(), toe_w)


@pytest.mark.parametrize('profile', ['smoothstep', 'quadratic'])
def test_resume_mid_roll_continues_the_same_walk(profile: str) -> None:
    """``resume`` (the realtime MPC's one-period predictor) mid-roll: the toe where the heel
    strike put it, so the prediction is the plant's own next state."""
    def plant() -> DoubleSupportPlant:
        return DoubleSupportPlant(MODEL, PlantSettings(),
                                  rocker=heel_rocker(15.0, H, None, profile=profile))

    a, b = plant(), plant()
    plan = _plan(toe_off_s=0.06)
    a.reset(plan)
    for _ in range(7):
        b.resume(a.x.copy(), plan, a.t_s)
        if a.phase == Phase.DOUBLE:   # (the toe in front of the trailing ankle, as in walking)
            assert a.toe[0] > a.ds.model.swing_ankle(a.x[:5])[0]
            np.testing.assert_allclose(b.toe, a.toe, atol=1e-12)
            np.testing.assert_allclose(b.toe_flat, a.toe_flat, atol=1e-12)
        a.advance(W, 0.01)
        b.advance(W, 0.01)
        np.testing.assert_allclose(b.x, a.x, atol=1e-10)
        assert b.phase == a.phase
    assert a.phase == Phase.SINGLE                 # through the end of the toe contact
