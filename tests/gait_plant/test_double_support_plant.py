"""The plant with double support: closed-chain integration, toe off, heel strike, GRF log."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gait_contract.joints import Stance
from gait_contract.records import StepPlan
from gait_model.config import ModelConfig
from gait_model.dynamics import relabel
from gait_plant.double_support import DoubleSupportPlant, Phase
from gait_plant.plant import Plant, PlantSettings

MODEL = ModelConfig().build()
Z_DS = np.array([0.05, 0.35, -0.25, 0.10, -0.60])
"""Leading (stance) leg forward, trailing leg behind, both feet on the ground."""


def _plan(toe_off_s: float = 0.1, dz0=None, stance: Stance = Stance.RIGHT) -> StepPlan:
    dz = np.array([0.0, -1.0, 0.6, -1.2, 1.0]) if dz0 is None else np.asarray(dz0)
    return StepPlan(index=0, stance=stance, t_start_s=0.0, duration_s=0.5,
                    t_toe_off_s=toe_off_s, z0=Z_DS, zT=Z_DS, dz0=dz, dzT=np.zeros(5))


@pytest.fixture()
def plant() -> DoubleSupportPlant:
    p = DoubleSupportPlant(MODEL, PlantSettings())
    p.reset(_plan())
    return p


def test_reset_starts_in_double_support_on_the_constraint(plant) -> None:
    ds = plant.ds
    z, dz = plant.x[:5], plant.x[5:]
    assert plant.phase == Phase.DOUBLE
    assert abs(ds.constraint(z, plant.toe)) < 1e-12
    assert abs(ds.constraint_rate(z, dz, plant.toe)) < 1e-12
    assert plant.log.start_rate_change > 0          # the given rates were not consistent
    assert plant.toe_world()[0] > plant.stance_ankle[0] + MODEL.swing_ankle(z)[0]


def test_zero_torque_keeps_energy_and_the_toe(plant) -> None:
    e0 = plant.energy()
    plant.advance(np.zeros(6), 0.05)
    assert plant.phase == Phase.DOUBLE
    # RK4 at 1 kHz plus projection: tiny drift only
    assert abs(plant.energy() - e0) < 1e-3 * abs(e0)
    assert abs(plant.ds.constraint(plant.x[:5], plant.toe)) < 1e-12
    assert plant.log.max_constraint_m < 1e-6
    t, toe_f, stance_f = plant.log.arrays()
    assert t.shape == (50,) and toe_f.shape == (50, 2) and stance_f.shape == (50, 2)
    assert np.all(np.diff(t) > 0)


def test_toe_off_releases_the_toe_and_ignores_p2(plant) -> None:
    other = DoubleSupportPlant(MODEL, PlantSettings())
    other.reset(_plan())
    w = np.array([10.0, -5.0, 20.0, 5.0, -30.0, -40.0])
    for p in (plant, other):
        p.advance(w, 0.1)                           # exactly to toe off
    assert plant.phase == Phase.SINGLE
    x_off = plant.x.copy()
    # the release is smooth: the state leaves toe off with the single-support derivative
    w_ss = w.copy()
    w_ss[5] = 0.0
    slope = np.asarray(MODEL.f_ode(x_off, w_ss)).ravel()
    plant.advance(w, 1e-4)
    assert np.allclose((plant.x - x_off) / 1e-4, slope, rtol=1e-2, atol=1e-2)
    plant.advance(w, 0.02 - 1e-4)
    w2 = w.copy()
    w2[5] = 99.0                                    # a trailing ankle torque after toe off
    other.advance(w2, 1e-4)
    other.advance(w2, 0.02 - 1e-4)
    assert np.array_equal(plant.x, other.x)
    assert len(plant.log.times_s) == 100            # no GRF samples after toe off


def test_an_interval_across_toe_off_is_split() -> None:
    a = DoubleSupportPlant(MODEL, PlantSettings())
    b = DoubleSupportPlant(MODEL, PlantSettings())
    a.reset(_plan(toe_off_s=0.015))
    b.reset(_plan(toe_off_s=0.015))
    w = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -20.0])
    a.advance(w, 0.02)
    b.advance(w, 0.015)
    assert b.phase == Phase.SINGLE
    b.advance(w, 0.005)
    assert np.allclose(a.x, b.x, atol=1e-12)
    assert a.t_s == pytest.approx(0.02)


def test_toe_off_lead_releases_the_toe_earlier() -> None:
    w = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -20.0])
    lead = DoubleSupportPlant(MODEL, PlantSettings(), toe_off_lead_s=0.04)
    same = DoubleSupportPlant(MODEL, PlantSettings())
    lead.reset(_plan(toe_off_s=0.1))
    same.reset(_plan(toe_off_s=0.06))         # the oracle: the same toe off, given directly
    assert lead.t_toe_off_s == pytest.approx(0.06)
    for p in (lead, same):
        p.advance(w, 0.08)
    assert lead.phase == same.phase == Phase.SINGLE
    assert np.allclose(lead.x, same.x, atol=1e-12)
    # a lead longer than the double support: none, from the step start
    short = DoubleSupportPlant(MODEL, PlantSettings(), toe_off_lead_s=0.2)
    short.reset(_plan(toe_off_s=0.1))
    assert short.phase == Phase.SINGLE and short.t_toe_off_s == pytest.approx(0.0)
    with pytest.raises(ValueError, match='toe_off_lead_s'):
        DoubleSupportPlant(MODEL, toe_off_lead_s=-0.01)


def test_the_lead_can_scale_with_the_double_support() -> None:
    """``toe_off_lead_fraction`` of the heel strike to toe off is added to the fixed lead."""
    w = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -20.0])
    scaled = DoubleSupportPlant(MODEL, PlantSettings(), toe_off_lead_s=0.01,
                                toe_off_lead_fraction=0.3)
    same = DoubleSupportPlant(MODEL, PlantSettings())
    scaled.reset(_plan(toe_off_s=0.1))          # 0.01 s + 30 % of 0.1 s: released at 0.06 s
    same.reset(_plan(toe_off_s=0.06))
    assert scaled.t_toe_off_s == pytest.approx(0.06)
    for p in (scaled, same):
        p.advance(w, 0.08)
    assert scaled.phase == same.phase == Phase.SINGLE
    assert np.allclose(scaled.x, same.x, atol=1e-12)
    for bad in (-0.1, 1.0, float('nan')):
        with pytest.raises(ValueError, match='toe_off_lead_fraction'):
            DoubleSupportPlant(MODEL, toe_off_lead_fraction=bad)


def test_generalised_torques_include_the_foot_in_double_support(plant) -> None:
    w = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    plant.advance(w, 0.01)
    C = np.asarray(plant.ds.f_input_matrix(plant.x[:5], plant.toe))
    assert np.allclose(plant.generalised_torques(), C @ w)


@pytest.mark.parametrize('impact', ['relabel', 'impact'])
def test_heel_strike_starts_the_next_double_support(impact) -> None:
    p = DoubleSupportPlant(MODEL, PlantSettings(impact=impact))
    p.reset(_plan(toe_off_s=0.0))
    late = np.array([0.05, -0.25, 0.35, -0.55, 0.10])     # swing foot ahead, landing
    p.set_state(np.concatenate([late, [0.0, -1.5, 0.5, -1.8, -1.0]]), Stance.RIGHT, 0.5)
    swing_x = p.stance_ankle[0] + MODEL.swing_ankle(late)[0]
    nxt = dataclasses.replace(_plan(), index=1, stance=Stance.LEFT, t_start_s=0.5,
                              t_toe_off_s=0.6)
    p.change_stance(Stance.LEFT, nxt)
    assert p.stance == Stance.LEFT and p.phase == Phase.DOUBLE
    assert np.allclose(p.x[:5], relabel(late))
    assert p.stance_ankle[0] == pytest.approx(swing_x)
    assert abs(p.ds.constraint(p.x[:5], p.toe)) < 1e-12
    assert abs(p.ds.constraint_rate(p.x[:5], p.x[5:], p.toe)) < 1e-10
    assert p.t_toe_off_s == pytest.approx(0.6)
    assert len(p.log.heel_strikes) == 1


def test_without_double_support_it_is_the_seed_plant() -> None:
    """Plans whose toe off is at the step start: the same states as ``gait_plant.Plant``."""
    seed = Plant(MODEL, PlantSettings())
    ds = DoubleSupportPlant(MODEL, PlantSettings())
    plan = _plan(toe_off_s=0.0)
    seed.reset(plan)
    ds.reset(plan)
    ds.x = seed.x.copy()                  # reset projected the rates onto a toe constraint
    w = np.array([5.0, -3.0, 10.0, -2.0, 8.0, 0.0])
    for _ in range(5):
        seed.advance(w, 0.01)
        ds.advance(w, 0.01)
    assert ds.phase == Phase.SINGLE
    assert np.allclose(ds.x, seed.x, rtol=0, atol=1e-12)
    nxt = dataclasses.replace(plan, index=1, stance=Stance.LEFT, t_start_s=0.05,
                              t_toe_off_s=0.05)
    seed.change_stance(Stance.LEFT)
    ds.change_stance(Stance.LEFT, nxt)
    assert np.allclose(ds.x, seed.x, atol=1e-12)
    assert ds.phase == Phase.SINGLE


def test_bad_inputs() -> None:
    p = DoubleSupportPlant(MODEL)
    p.reset(_plan())
    with pytest.raises(ValueError):
        p.advance(np.full(6, np.nan), 0.01)
    with pytest.raises(ValueError):
        p.advance(np.zeros(6), -0.01)
    with pytest.raises(ValueError):
        DoubleSupportPlant(MODEL, baumgarte_hz=-1.0)


def test_compiled_step_matches_the_numpy_projections() -> None:
    """One call per control step (RK4, projections, forces) = the step-by-step numpy path."""
    a = DoubleSupportPlant(MODEL, PlantSettings())
    b = DoubleSupportPlant(MODEL, PlantSettings())
    w = np.array([5.0, -3.0, 2.0, -1.0, -20.0, -10.0])
    for p in (a, b):
        p.reset(_plan(toe_off_s=0.05))
    for _ in range(4):
        xa = a.advance(w, 0.01)
        b.w = w.copy()   # (the step-by-step path, as the fallback runs it)
        xb = b._advance_double_stepwise(w, 10, 0.001)
        np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
        assert a.t_s == pytest.approx(b.t_s, abs=1e-15)
    ta, fa, sa = a.log.arrays()
    tb, fb, sb = b.log.arrays()
    np.testing.assert_allclose(ta, tb, atol=1e-15)
    np.testing.assert_allclose(fa, fb, rtol=1e-9, atol=1e-8)    # N
    np.testing.assert_allclose(sa, sb, rtol=1e-9, atol=1e-8)
    assert a.log.max_constraint_m == pytest.approx(b.log.max_constraint_m, rel=1e-6)
    assert (a.log.tension_samples, a.log.heel_samples) == (b.log.tension_samples,
                                                           b.log.heel_samples)


def test_an_unprojectable_step_falls_back_to_the_numpy_path() -> None:
    """A toe out of reach: the compiled projection cannot close the chain, the numpy one says
    so."""
    p = DoubleSupportPlant(MODEL, PlantSettings())
    p.reset(_plan())
    p.toe = p.toe + np.array([5.0, 0.0])    # beyond the reach of both legs
    with pytest.raises(ValueError, match='out of reach'):
        p.advance(np.zeros(6), 0.01)
