"""Plant core: energy, integrator agreement, stance change, impact, ground penetration."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from gait_contract.errors import ConfigError
from gait_contract.joints import Stance, segments_from_coordinates
from gait_contract.records import StepPlan
from gait_model.config import ModelConfig
from gait_plant.integrator import AdaptiveIntegrator, Rk4Integrator
from gait_plant.plant import Plant, PlantSettings

MODEL = ModelConfig().build()
X_MOVING = np.array([0.05, 0.2, -0.3, 0.1, -0.6, 0.3, -1.2, 2.0, -0.8, 1.5])


def _energy(x):
    t, v = MODEL.energy(x[:5], x[5:])
    return t + v


def _drift(rate_hz, duration=0.3):
    integ = Rk4Integrator(MODEL, rate_hz)
    xs = integ.advance(X_MOVING, np.zeros(6), duration)
    e = np.array([_energy(x) for x in xs])
    return np.abs(e - _energy(X_MOVING)).max()


def test_rk4_at_1khz_conserves_energy_without_torque():
    scale = _energy(X_MOVING) - MODEL.energy(np.zeros(5), np.zeros(5))[1]  # J above standing
    drift_1k = _drift(1000.0)
    # fourth order: halving the step divides the error by about 16, so the drift measured is
    # integration error, not a modelling leak; at 1 kHz it is below 1e-6 of the energy swing
    drift_2k = _drift(2000.0)
    assert drift_1k < 1e-6 * abs(scale)
    assert 8.0 < drift_1k / drift_2k < 32.0


def test_rk4_agrees_with_an_adaptive_integrator_under_torque():
    w = np.array([5.0, -3.0, 10.0, -8.0, 20.0, 0.0])
    a = Rk4Integrator(MODEL, 1000.0).advance(X_MOVING, w, 0.2)
    b = AdaptiveIntegrator(MODEL, 1000.0).advance(X_MOVING, w, 0.2)
    assert a.shape == b.shape == (200, 10)
    np.testing.assert_allclose(a, b, atol=1e-8)


def test_torque_changes_the_motion_as_the_model_says():
    plant = Plant(MODEL)
    plant.set_state(X_MOVING, Stance.RIGHT, 0.0)
    w = np.array([0.0, 0.0, 0.0, 0.0, 30.0, 0.0])
    plant.advance(w, 0.001)
    x1 = plant.x.copy()
    # one small RK4 step ~ Euler for the rates: ddz = f_forward(z, dz, w)
    acc = MODEL.forward_dynamics(X_MOVING[:5], X_MOVING[5:], w)
    np.testing.assert_allclose((x1[5:] - X_MOVING[5:]) / 0.001, acc, rtol=0.02, atol=0.05)
    np.testing.assert_allclose(plant.generalised_torques(), MODEL.input_matrix(x1[:5])[:, :6] @ w)
    assert plant.t_s == pytest.approx(0.001)


def _landing_posture():
    # swing ankle exactly on the ground: solve beta2
    def height(b2):
        return MODEL.swing_ankle([0.05, -0.25, 0.35, -0.45, b2])[1]
    b2 = brentq(height, 0.0, 0.8)
    return np.array([0.05, -0.25, 0.35, -0.45, b2])


def test_relabel_swaps_the_legs_without_moving_anything():
    z = _landing_posture()
    dz = np.array([0.1, -1.5, 0.5, -2.0, -0.3])
    plant = Plant(MODEL)
    plant.set_state(np.concatenate([z, dz]), Stance.RIGHT, 0.5)
    plant.stance_ankle = np.array([1.2, 0.0])
    before = plant.joint_points()
    ang, rates, _ = plant.segment_state()
    plant.change_stance(Stance.LEFT)
    after = plant.joint_points()
    ang2, rates2, _ = plant.segment_state()
    np.testing.assert_allclose(ang2, ang)        # anatomical angles unchanged
    np.testing.assert_allclose(rates2, rates)    # seed mode keeps the velocities
    np.testing.assert_allclose(after['stance_ankle'], before['swing_ankle'], atol=1e-12)
    np.testing.assert_allclose(after['swing_ankle'], before['stance_ankle'], atol=1e-12)
    np.testing.assert_allclose(after['hip'], before['hip'], atol=1e-12)
    assert plant.stance == Stance.LEFT and plant.landing_heights_m == [pytest.approx(0, abs=1e-12)]


def test_impact_stops_the_landing_foot_and_does_not_add_energy():
    z = _landing_posture()
    dz = np.array([0.1, -1.5, 0.5, -2.0, -0.3])
    plant = Plant(MODEL, PlantSettings(impact='impact'))
    plant.set_state(np.concatenate([z, dz]), Stance.RIGHT, 0.5)
    e_before = plant.energy()
    ang = plant.segment_state()[0]
    plant.change_stance(Stance.LEFT)
    # pinned at the new stance foot: the free-hip velocity of that ankle is zero
    q = MODEL.free_coordinates(plant.x[:5], plant.stance_ankle)
    dq = MODEL.free_velocities(plant.x[:5], plant.x[5:])
    np.testing.assert_allclose(MODEL.ankle_jacobians(q)[:2] @ dq, 0.0, atol=1e-9)
    np.testing.assert_allclose(plant.segment_state()[0], ang)
    assert plant.energy() <= e_before + 1e-9          # a plastic impact dissipates
    assert plant.impulses[-1][1] > 0                  # the ground pushes up


def test_swing_foot_penetration_is_detected_and_counted():
    z = np.array([0.0, 0.0, -0.2, 0.0, -0.25])  # swing ankle just above the ground
    plant = Plant(MODEL)
    plan = StepPlan(0, Stance.RIGHT, 0.0, 1.0, 0.0, z, z, np.zeros(5), np.zeros(5))
    plant.reset(plan)
    assert plant.swing_height(z) > 0
    hold = np.zeros(6)
    plant.advance(hold, 0.3)  # unpowered: the legs swing down through the floor
    assert plant.penetration.events >= 1 and plant.penetration.samples > 0
    assert plant.penetration.max_depth_m > plant.settings.ground_tolerance_m


def test_no_penetration_is_reported_for_a_lifted_swing_foot():
    z = np.array([0.0, 0.0, 0.3, 0.0, -0.4])
    plant = Plant(MODEL)
    plan = StepPlan(0, Stance.RIGHT, 0.0, 1.0, 0.0, z, z, np.zeros(5), np.zeros(5))
    plant.reset(plan)
    plant.advance(np.zeros(6), 0.02)
    assert plant.penetration.samples == 0


def test_segment_state_is_anatomical():
    plant = Plant(MODEL)
    plant.set_state(X_MOVING, Stance.LEFT, 0.0)
    ang, rates, _ = plant.segment_state()
    np.testing.assert_array_equal(ang, segments_from_coordinates(X_MOVING[:5], Stance.LEFT))
    np.testing.assert_array_equal(rates, segments_from_coordinates(X_MOVING[5:], Stance.LEFT))


@pytest.mark.parametrize('key, value', [
    ('plant.rate_hz', 0.0), ('plant.internal_rate_hz', 50.0), ('plant.impact', 'bounce'),
    ('plant.integrator', 'euler'), ('plant.ground_tolerance_m', -0.1), ('plant.rate_hz', 'fast'),
])
def test_bad_plant_settings_raise_config_errors(key, value):
    values = dict(PlantSettings.PARAMETERS)
    values[key] = value
    with pytest.raises(ConfigError, match=key.replace('.', r'\.')):
        PlantSettings.from_parameters(values.get)


def test_non_finite_torques_are_refused():
    plant = Plant(MODEL)
    plant.set_state(X_MOVING, Stance.RIGHT, 0.0)
    with pytest.raises(ValueError):
        plant.advance(np.full(6, np.nan), 0.01)
