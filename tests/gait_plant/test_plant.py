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


# -- one compiled call per control interval ------------------------------------------------

def _rk4_oracle(x, w, duration, rate=1000.0):
    """RK4 step by step in numpy on the model's ``f_ode`` (the loop the plant used to run)."""
    n = max(1, int(np.ceil(duration * rate - 1e-9)))
    h = duration / n
    out = []
    x = np.asarray(x, dtype=float)

    def f(v):
        return np.asarray(MODEL.f_ode(v, w)).reshape(-1)

    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize('duration', [0.01, 0.0037, 0.0005, 0.3])
def test_one_call_per_interval_is_rk4_step_by_step(duration):
    w = np.array([5.0, -3.0, 10.0, -8.0, 20.0, 0.0])
    integ = Rk4Integrator(MODEL, 1000.0)
    states = integ.advance(X_MOVING, w, duration)
    expected = _rk4_oracle(X_MOVING, w, duration)
    assert states.shape == expected.shape == (max(1, round(duration * 1000 + 0.4999)), 10)
    np.testing.assert_allclose(states, expected, rtol=0, atol=1e-12)


def test_compiled_step_and_virtual_machine_agree_and_outputs_are_the_swing_heights():
    import casadi as ca
    x = ca.SX.sym('x', 10)
    out = ca.Function('y', [x], [MODEL.f_swing_ankle(x[:5])])
    w = np.array([1.0, -2.0, 3.0, 1.0, -5.0, 0.0])
    vm = Rk4Integrator(MODEL, 1000.0, output=out, jit=False)
    assert not vm.compiled
    jit = Rk4Integrator(MODEL, 1000.0, output=out)
    for duration in (0.01, 0.0123):
        s_vm, y_vm = vm.advance_outputs(X_MOVING, w, duration)
        s_jit, y_jit = jit.advance_outputs(X_MOVING, w, duration)
        np.testing.assert_allclose(s_jit, s_vm, rtol=0, atol=1e-12)
        np.testing.assert_allclose(y_jit, y_vm, rtol=0, atol=1e-12)
        assert y_vm.shape == (len(s_vm), 2)
        np.testing.assert_allclose(y_vm, [MODEL.swing_ankle(s[:5]) for s in s_vm], atol=1e-14)


def test_penetration_counts_match_a_sample_by_sample_count():
    z = np.array([0.0, 0.0, -0.2, 0.0, -0.25])
    plan = StepPlan(0, Stance.RIGHT, 0.0, 1.0, 0.0, z, z, np.zeros(5), np.zeros(5))
    plant = Plant(MODEL)
    plant.reset(plan)
    tol = plant.settings.ground_tolerance_m
    samples = events = 0
    depth = 0.0
    below = False
    rng = np.random.default_rng(4)
    for i in range(60):  # irregular intervals; now and then the floor moves under the foot
        if i % 4 == 0:
            plant.stance_ankle = np.array([0.0, rng.uniform(-0.02, 0.3)])
        for x in plant.advance(np.zeros(6), float(rng.choice([0.01, 0.0037, 0.001, 0.02]))):
            y = plant.swing_height(x[:5])
            if y < -tol:
                samples += 1
                depth = max(depth, -y)
                events += not below
            below = y < -tol
    assert events >= 2  # the case is not trivial
    assert (plant.penetration.samples, plant.penetration.events) == (samples, events)
    assert plant.penetration.max_depth_m == depth


def test_compiled_step_is_cached_once_and_falls_back_without_a_compiler(tmp_path, monkeypatch):
    import shutil
    if shutil.which('gcc') is None:
        pytest.skip('no C compiler')
    cache = tmp_path / 'cache'
    work = tmp_path / 'work'
    work.mkdir()
    monkeypatch.setenv('GAIT_MPC_CACHE', str(cache))
    monkeypatch.chdir(work)
    first = Rk4Integrator(MODEL, 1000.0)
    libraries = sorted(cache.iterdir())
    assert first.compiled and [p.suffix for p in libraries] == ['.so']  # no temp dirs left
    stamp = libraries[0].stat().st_mtime_ns
    assert Rk4Integrator(MODEL, 1000.0).compiled
    assert sorted(cache.iterdir()) == libraries and libraries[0].stat().st_mtime_ns == stamp
    monkeypatch.setenv('CC', str(tmp_path / 'no-such-compiler'))
    fallback = Rk4Integrator(MODEL, 1000.0)
    assert not fallback.compiled
    assert list(work.iterdir()) == []  # nothing generated in the working directory
    w = np.array([5.0, -3.0, 10.0, -8.0, 20.0, 0.0])
    np.testing.assert_allclose(fallback.advance(X_MOVING, w, 0.01),
                               first.advance(X_MOVING, w, 0.01), rtol=0, atol=1e-12)


def test_fast_function_densifies_and_reuses_its_buffers():
    from gait_plant.integrator import FastFunction
    f = FastFunction(MODEL.f_input_matrix)  # sparse output (structural zeros)
    z1, z2 = X_MOVING[:5], X_MOVING[5:]
    c1 = f.call(z1)[0].T.copy()
    np.testing.assert_array_equal(c1, MODEL.input_matrix(z1))
    view = f.call(z2)[0]
    np.testing.assert_array_equal(view.T, MODEL.input_matrix(z2))
    assert f.call(z1)[0] is view  # the same buffer, overwritten
    with pytest.raises(ValueError):
        f.call(z1, z2)


def test_fast_function_with_sparse_inputs_and_outputs_matches_its_formula():
    import casadi as ca

    from gait_plant.integrator import FastFunction
    x = ca.SX.sym('x', ca.Sparsity.lower(3))   # a sparse input: densified by a wrapper
    y = ca.SX.sym('y', 2)
    f = ca.Function('f', [x, y], [ca.jacobian(ca.vertcat(y[0] * ca.sum1(x[:, 0]),
                                                         ca.sin(y[1])), y),   # diagonal
                                  ca.mtimes(x, ca.vertcat(y, 1.0))])
    assert not f.sparsity_out(0).is_dense()
    fast = FastFunction(f)
    rng = np.random.default_rng(3)
    for _ in range(3):   # (structural zeros stay zero across calls)
        X, Y = np.tril(rng.normal(size=(3, 3))), rng.normal(size=2)
        jac, prod = fast.call(X, Y)
        np.testing.assert_array_equal(jac.T, np.diag([X[:, 0].sum(), np.cos(Y[1])]))
        np.testing.assert_allclose(prod[0], X @ np.r_[Y, 1.0], rtol=0, atol=1e-15)
