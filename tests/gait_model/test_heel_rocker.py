"""The stance foot's heel rocker in double support: the prescribed roll, the moving frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gait_contract.errors import ConfigError
from gait_model.anthropometry import de_leva_parameters
from gait_model.double_support import (
    HeelRocker,
    build_double_support,
    check_heel_rocker_pitch,
    heel_rocker,
)
from gait_model.dynamics import build_model

H = 1.75
Z_DS = np.array([0.05, 0.35, -0.25, 0.10, -0.60])
T0, T1 = 0.2, 0.36


@pytest.fixture(scope='module')
def ds():
    return build_double_support(build_model(de_leva_parameters(70, H)))


def test_offset_ends_flat_with_zero_rate_and_the_rotation_travel() -> None:
    r = heel_rocker(25.0, H)
    r0 = np.array([0.23 * 0.152 * H, 0.039 * H])
    assert np.allclose(r.r0, r0)
    b, db, _ = r.offset([T0, T1, T1 + 0.1, T0 - 0.05], T0, T1)
    th = math.radians(25.0)
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    assert np.allclose(b[0], rot @ r0 - r0, atol=1e-15)            # pitched at the strike
    assert np.all(b[1:3] == 0.0) and np.all(db[:3] == 0.0)          # flat, at rest, after
    assert np.allclose(db[0], 0.0) and np.allclose(db[3], 0.0)
    assert b[0, 0] == pytest.approx(-0.0346, abs=5e-4)              # 3.5 cm forward travel
    assert b[0, 1] == pytest.approx(0.0195, abs=5e-4)               # 1.9 cm drop
    assert np.linalg.norm(b[0] + r0) == pytest.approx(np.linalg.norm(r0))   # a pivot


def test_rate_and_acceleration_are_finite_differences() -> None:
    r = heel_rocker(30.0, H)
    t = np.linspace(T0 + 0.005, T1 - 0.005, 9)
    eps = 1e-6
    _, db, ddb = r.offset(t, T0, T1)
    bp, dbp, _ = r.offset(t + eps, T0, T1)
    bm, dbm, _ = r.offset(t - eps, T0, T1)
    assert np.allclose((bp - bm) / (2 * eps), db, atol=1e-7)
    assert np.allclose((dbp - dbm) / (2 * eps), ddb, atol=1e-5)
    assert np.max(np.abs(db)) > 0.1    # not trivially zero


def test_off_is_zero_and_the_pitch_is_checked() -> None:
    b, db, ddb = HeelRocker().offset([0.0, 0.1], 0.0, 0.2)
    assert not HeelRocker().active and np.all(b == 0) and np.all(db == 0) and np.all(ddb == 0)
    assert check_heel_rocker_pitch('20') == 20.0
    for bad in (-1.0, 60.0, float('nan'), float('inf'), 'x', None):
        with pytest.raises(ConfigError):
            check_heel_rocker_pitch(bad)
        with pytest.raises(ConfigError):
            heel_rocker(bad, H)


def _state(ds, seed=1):
    rng = np.random.default_rng(seed)
    z = Z_DS + rng.uniform(-0.1, 0.1, 5)
    toe = ds.toe_point(z) + rng.uniform(-0.02, 0.02, 2)
    z = ds.project_position(z, toe)
    return rng, z, toe


def test_moving_functions_equal_the_pinned_ones_at_rest(ds) -> None:
    rng, z, toe = _state(ds)
    dz = ds.project_velocity(z, rng.uniform(-2, 2, 5), toe)
    w = rng.uniform(-50, 50, 6)
    ddz = rng.uniform(-20, 20, 5)
    zero = np.zeros(2)
    assert np.array_equal(np.asarray(ds.f_forward_moving(z, dz, w, toe, zero, zero, 7.0)),
                          np.asarray(ds.f_forward(z, dz, w, toe, 7.0)))
    assert np.array_equal(np.asarray(ds.f_inverse_moving(z, dz, ddz, 80.0, 3.0, toe, zero)),
                          np.asarray(ds.f_inverse(z, dz, ddz, 80.0, 3.0, toe)))
    assert np.array_equal(
        np.asarray(ds.f_stance_force_moving(z, dz, ddz, 80.0, 3.0, toe, zero)),
        np.asarray(ds.f_stance_force(z, dz, ddz, 80.0, 3.0, toe)))
    assert float(ds.f_constraint_rate_moving(z, dz, toe, zero)) == \
        float(ds.f_constraint_rate(z, dz, toe))
    assert float(ds.f_constraint_bias_moving(z, dz, toe, zero, zero)) == \
        float(ds.f_constraint_bias(z, dz, toe))
    assert np.array_equal(ds.project_velocity_moving(z, dz + 0.3, toe, zero),
                          ds.project_velocity(z, dz + 0.3, toe))


def test_rate_and_bias_are_the_time_derivatives_of_the_moving_constraint(ds) -> None:
    rng, z, toe = _state(ds, 2)
    dz, ddz = rng.uniform(-2, 2, 5), rng.uniform(-10, 10, 5)
    dp, ddp = rng.uniform(-0.5, 0.5, 2), rng.uniform(-5, 5, 2)

    def c(t):   # c(z(t), p(t)) along a quadratic path
        return ds.constraint(z + t * dz + 0.5 * t**2 * ddz, toe + t * dp + 0.5 * t**2 * ddp)

    eps = 1e-4
    rate = float(ds.f_constraint_rate_moving(z, dz, toe, dp))
    G = np.asarray(ds.f_constraint_jacobian(z, toe)).reshape(5)
    acc = float(G @ ddz) + float(ds.f_constraint_bias_moving(z, dz, toe, dp, ddp))
    assert rate == pytest.approx((c(eps) - c(-eps)) / (2 * eps), abs=1e-7)
    assert acc == pytest.approx((c(eps) - 2 * c(0) + c(-eps)) / eps**2, abs=1e-4)


def test_fictitious_force_form_equals_the_free_hip_equations(ds) -> None:
    """Oracle: the 7-dof free-hip model, stance ankle driven on b(t), toe fixed in the world."""
    m = ds.model
    rng, z, toe_w = _state(ds, 4)
    dz = rng.uniform(-1.5, 1.5, 5)
    w = rng.uniform(-50, 50, 6)
    b, db, ddb = rng.uniform(-0.03, 0.03, 2), rng.uniform(-0.3, 0.3, 2), rng.uniform(-4, 4, 2)
    toe = toe_w - b                      # relative to the moving stance ankle
    dtoe, ddtoe = -db, -ddb
    dz = ds.project_velocity_moving(z, dz, toe, dtoe)
    ddz, lam = ds.forward_dynamics_moving(z, dz, w, toe, dtoe, ddtoe)

    # free hip: q = [hip, z] with the stance ankle at b; dq with the ankle moving at db
    q = m.free_coordinates(z, b)
    dq = np.concatenate([m.hip_velocity(z, dz) + db, dz])
    M7 = m.free_mass_matrix(q)
    h7 = m.free_bias(q, dq)
    C7 = m.free_input_matrix(q)
    Ja = m.ankle_jacobians(q)
    abias = np.asarray(m.f_ankle_bias(q, dq)).reshape(4)
    a2 = m.ankle_positions(q)[2:4]
    d = a2 - toe_w
    dist = np.linalg.norm(d)
    n = d / dist
    v2 = Ja[2:4] @ dq
    # rows: stance ankle acceleration = ddb; toe constraint |a2 - p_w| = lf (second derivative)
    G = np.vstack([Ja[0:2], n @ Ja[2:4]])
    rhs_c = np.concatenate([ddb - abias[0:2],
                            [-(n @ abias[2:4]) - (v2 @ v2 - (n @ v2)**2) / dist]])
    # the trailing foot's P2 acts through the toe force (as in Cds): apply F at the ankle
    t = np.array([-n[1], n[0]])
    lf = ds.foot.length_m
    Qw = C7 @ w + Ja[2:4].T @ (t * w[5] / lf)
    K = np.block([[M7, -G.T], [G, np.zeros((3, 3))]])
    sol = np.linalg.solve(K, np.concatenate([Qw - h7, rhs_c]))
    assert np.allclose(sol[2:7], ddz, atol=1e-8)
    assert sol[9] == pytest.approx(lam, abs=1e-6)
    # the stance ankle's reaction is the free-hip multiplier of the ankle rows
    R1 = np.asarray(ds.f_stance_force_moving(z, dz, ddz, lam, w[5], toe, ddtoe)).reshape(2)
    assert np.allclose(R1, sol[7:9], atol=1e-6)


def test_integrated_double_support_keeps_the_moving_constraint(ds) -> None:
    r = heel_rocker(25.0, H)
    rng, z0, toe0 = _state(ds, 5)
    b0 = r.offset(T0, T0, T1)[0][0]
    toe_w = toe0 + b0                    # fixed on the ground (flat-ankle frame)
    dz0 = ds.project_velocity(z0, rng.uniform(-1, 1, 5), toe0)
    w = np.array([5.0, -5.0, 10.0, 0.0, -20.0, -10.0])

    def f(t, x):
        b, db, ddb = (a[0] for a in r.offset(t, T0, T1))
        ddz, _ = ds.forward_dynamics_moving(x[:5], x[5:], w, toe_w - b, -db, -ddb)
        return np.concatenate([x[5:], ddz])

    sol = solve_ivp(f, (T0, T1), np.concatenate([z0, dz0]), rtol=1e-10, atol=1e-10,
                    dense_output=True)
    assert sol.success
    worst = 0.0
    for t in np.linspace(T0, T1, 17):
        x = sol.sol(t)
        b, db, _ = (a[0] for a in r.offset(t, T0, T1))
        worst = max(worst, abs(ds.constraint(x[:5], toe_w - b)))
        assert abs(float(ds.f_constraint_rate_moving(x[:5], x[5:], toe_w - b, -db))) < 1e-6
    assert worst < 1e-7
    # the pinned equations with the same toe drift off it (the rocker matters)
    def f_pinned(t, x):
        ddz, _ = ds.forward_dynamics(x[:5], x[5:], w, toe0)
        return np.concatenate([x[5:], ddz])
    pinned = solve_ivp(f_pinned, (T0, T1), np.concatenate([z0, dz0]), rtol=1e-10, atol=1e-10)
    assert abs(ds.constraint(pinned.y[:5, -1], toe_w)) > 1e-3
