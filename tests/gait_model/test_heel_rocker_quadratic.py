"""The heel rocker's quadratic roll (the foot lands rolling) and the impact onto a moving ankle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import null_space

from gait_contract.errors import ConfigError
from gait_model.anthropometry import de_leva_parameters
from gait_model.double_support import (
    FOOT_PARAMETERS,
    HEEL_ROCKER_PROFILES,
    HeelRocker,
    build_double_support,
    check_heel_rocker_profile,
    contact_impact,
    heel_rocker,
    heel_strike,
    world_kinetic_energy,
)
from gait_model.dynamics import build_model, relabel

H = 1.75
T0, T1 = 0.2, 0.32


@pytest.fixture(scope='module')
def ds():
    return build_double_support(build_model(de_leva_parameters(70, H)))


def test_quadratic_pitch_values_rate_at_the_strike_and_none_at_flat() -> None:
    r = heel_rocker(10.0, H, profile='quadratic')
    th0, T = math.radians(10.0), T1 - T0
    th, dth, ddth = r.pitch([T0 - 0.01, T0, T0 + 0.5 * T, T1, T1 + 0.01], T0, T1)
    assert np.allclose(th, [th0, th0, th0 / 4, 0.0, 0.0], atol=1e-15)
    assert dth[1] == pytest.approx(-2 * th0 / T)                       # rolls at the strike
    assert dth[2] == pytest.approx(-th0 / T)
    assert dth[0] == 0.0 and dth[3] == 0.0 and dth[4] == 0.0            # flat: at rest
    assert np.allclose(ddth[1:3], 2 * th0 / T**2) and ddth[3] == 0.0    # constant inside
    # a third of smoothstep's peak acceleration (6 theta0 / T^2)
    smooth = heel_rocker(10.0, H).pitch([T0], T0, T1)[2]
    assert abs(smooth[0]) == pytest.approx(3 * ddth[1])
    # the ankle moves at the strike: b' = theta' R'(theta0) r0 (forward and down)
    b, db, _ = r.offset([T0, T1], T0, T1)
    assert db[0, 0] > 0.1 and db[0, 1] < -0.05 and np.all(db[1] == 0.0)
    assert np.all(b[1] == 0.0)
    # the same pitch and offset at the strike as smoothstep (the same foot)
    assert np.array_equal(b[0], heel_rocker(10.0, H).offset(T0, T0, T1)[0][0])


def test_quadratic_derivatives_are_finite_differences() -> None:
    r = heel_rocker(20.0, H, profile='quadratic')
    t = np.linspace(T0 + 0.003, T1 - 0.003, 11)
    eps = 1e-6
    _, dth, ddth = r.pitch(t, T0, T1)
    thp, dthp, _ = r.pitch(t + eps, T0, T1)
    thm, dthm, _ = r.pitch(t - eps, T0, T1)
    assert np.allclose((thp - thm) / (2 * eps), dth, atol=1e-7)
    assert np.allclose((dthp - dthm) / (2 * eps), ddth, atol=1e-4)
    _, db, ddb = r.offset(t, T0, T1)
    bp, dbp, _ = r.offset(t + eps, T0, T1)
    bm, dbm, _ = r.offset(t - eps, T0, T1)
    assert np.allclose((bp - bm) / (2 * eps), db, atol=1e-8)
    assert np.allclose((dbp - dbm) / (2 * eps), ddb, atol=1e-5)
    # the rate from the right at the strike, continuous to zero at flat
    assert r.pitch(T0 + 1e-9, T0, T1)[1][0] == pytest.approx(r.pitch(T0, T0, T1)[1][0],
                                                              rel=1e-6)
    assert abs(r.pitch(T1 - 1e-9, T0, T1)[1][0]) < 1e-6


def test_smoothstep_is_the_class_default_and_bit_identical() -> None:
    assert HEEL_ROCKER_PROFILES == ('smoothstep', 'quadratic')
    # the node parameters roll with the quadratic profile; the class keeps smoothstep
    assert FOOT_PARAMETERS['model.heel_rocker_profile'] == 'quadratic'
    a, b = heel_rocker(25.0, H), heel_rocker(25.0, H, profile='smoothstep')
    assert a == b and a.profile == 'smoothstep'
    t = np.linspace(T0 - 0.02, T1 + 0.02, 41)
    # the formula of the first implementation, written out
    T = T1 - T0
    s = (t - T0) / T
    inside = (s >= 0.0) & (s < 1.0)
    s = np.clip(s, 0.0, 1.0)
    th0 = a.pitch_rad
    ref = (th0 * (1.0 - (3.0 * s**2 - 2.0 * s**3)),
           np.where(inside, -th0 * 6.0 * s * (1.0 - s) / T, 0.0),
           np.where(inside, -th0 * (6.0 - 12.0 * s) / T**2, 0.0))
    for got, want in zip(a.pitch(t, T0, T1), ref, strict=True):
        assert np.array_equal(got, want)
    assert np.all(a.offset(T0, T0, T1)[1] == 0.0)                      # lands at rest


def test_an_unknown_profile_is_a_config_error() -> None:
    assert check_heel_rocker_profile('quadratic') == 'quadratic'
    for bad in ('linear', '', 'Quadratic', None, 2.0):
        with pytest.raises(ConfigError, match='heel_rocker_profile'):
            check_heel_rocker_profile(bad)
        with pytest.raises(ConfigError, match='heel_rocker_profile'):
            heel_rocker(10.0, H, profile=bad)
        with pytest.raises(ConfigError, match='heel_rocker_profile'):
            HeelRocker(0.1, 0.06, 0.07, bad)


def _pre_impact(ds, seed=0):
    """A landing posture (new labels) and a free-hip pre-impact velocity: the landing ankle
    moving forward and down at about 1 m/s, as captured heel strikes do."""
    m = ds.model
    rng = np.random.default_rng(seed)
    z = np.array([0.05, 0.30, -0.30, 0.30, -0.75]) + rng.uniform(-0.03, 0.03, 5)
    dz = np.array([0.1, -1.2, -0.5, -2.0, 1.5]) + rng.uniform(-0.3, 0.3, 5)
    q = m.free_coordinates(z)
    Ja = m.ankle_jacobians(q)
    v_hip = np.array([1.3, -0.05]) + rng.uniform(-0.1, 0.1, 2)
    dq = np.concatenate([v_hip, dz])
    return z, dq, Ja


def _oracle(ds, z, dq_minus, v_land, lock_knee):
    """The impulse-momentum equations solved in the constraints' null space (numpy/scipy):
    dq+ = a particular solution + N y minimising |dq+ - dq-|_M (the impulse along G^T)."""
    m = ds.model
    q = m.free_coordinates(z)
    M7 = m.free_mass_matrix(q)
    Ja = m.ankle_jacobians(q)
    toe = ds.toe_point(z)
    d = m.swing_ankle(z) - toe
    rows = [Ja[0], Ja[1], d / np.linalg.norm(d) @ Ja[2:4]]
    rhs = [v_land[0], v_land[1], 0.0]
    if lock_knee:
        e = np.zeros(7)
        e[3], e[5] = 1.0, -1.0
        rows.append(e)
        rhs.append(float(e @ dq_minus))
    G, c = np.array(rows), np.array(rhs)
    part = np.linalg.lstsq(G, c, rcond=None)[0]
    N = null_space(G)
    y = np.linalg.solve(N.T @ M7 @ N, N.T @ M7 @ (dq_minus - part))
    return part + N @ y, M7, G, c


@pytest.mark.parametrize('lock_knee', [False, True])
def test_impact_with_a_landing_velocity_matches_the_impulse_momentum_equations(
        ds, lock_knee) -> None:
    m = ds.model
    z, dq, Ja = _pre_impact(ds)
    r = heel_rocker(15.0, H, profile='quadratic')
    v = r.offset(T0, T0, T0 + 0.08)[1][0]
    assert np.linalg.norm(v) > 0.3
    out = contact_impact(ds, z, dq, lock_knee=lock_knee, landing_velocity=v)
    dq_plus, M7, G, c = _oracle(ds, z, dq, v, lock_knee)
    assert np.allclose(out.dz, dq_plus[2:], atol=1e-10)
    # the landing ankle moves at b' after it, the trailing toe stays at rest in the world
    q = m.free_coordinates(z)
    assert np.allclose(Ja[0:2] @ dq_plus, v, atol=1e-12)
    hip = v + m.hip_velocity(z, out.dz)       # the hip over the moving ankle
    assert np.allclose(hip, dq_plus[:2], atol=1e-10)
    assert np.allclose(m.ankle_jacobians(q)[0:2] @ np.concatenate([hip, out.dz]), v,
                       atol=1e-10)
    # in the moving ankle's frame: G dz = n . p' with p' = -b'
    toe = ds.toe_point(z)
    assert abs(float(ds.f_constraint_rate_moving(z, out.dz, toe, -v))) < 1e-11
    # the impulse is along the constraints: M (dq+ - dq-) in the row space of G
    imp = M7 @ (dq_plus - dq)
    lam = np.linalg.lstsq(G.T, imp, rcond=None)[0]
    assert np.allclose(G.T @ lam, imp, atol=1e-8)
    assert np.allclose(out.impulse[:2], lam[:2], atol=1e-8)
    # kinetic energy: the world value, and the change (|c|_W^2 - |G dq-|_W^2) / 2
    W = np.linalg.inv(G @ np.linalg.solve(M7, G.T))
    dT = 0.5 * (c @ W @ c - (G @ dq) @ W @ (G @ dq))
    assert -out.energy_loss_j == pytest.approx(dT, abs=1e-9)
    assert world_kinetic_energy(m, z, out.dz, v) == pytest.approx(
        0.5 * dq_plus @ M7 @ dq_plus, rel=1e-12)


def test_zero_or_no_landing_velocity_is_todays_map(ds) -> None:
    z, dq, _ = _pre_impact(ds, 3)
    for lock in (False, True):
        a = contact_impact(ds, z, dq, lock_knee=lock)
        b = contact_impact(ds, z, dq, lock_knee=lock, landing_velocity=np.zeros(2))
        assert np.array_equal(a.dz, b.dz) and np.array_equal(a.impulse, b.impulse)
        assert a.energy_loss_j == b.energy_loss_j
    z_old = relabel(z)
    dz_old = relabel(dq[2:])
    for mode in ('impact', 'relabel'):
        a = heel_strike(ds, z_old, dz_old, mode=mode, lock_knee=True)
        b = heel_strike(ds, z_old, dz_old, mode=mode, lock_knee=True, landing_velocity=None)
        assert np.array_equal(a.dz, b.dz) and a.energy_loss_j == b.energy_loss_j


@pytest.fixture(scope='module')
def captured():
    """The bundled gait's heel strikes: the capture's pre-impact states, as ``landing_plans``
    uses them (free-hip: the landing ankle moving), and the steps' toe contacts."""
    from gait_mocap.playback import load_schedule
    from gait_model.config import ModelConfig

    config = ModelConfig()
    params = config.parameters()
    dsm = build_double_support(config.build())
    _, _, sch = load_schedule(None, steps=5, thigh_length_m=params.La, shin_length_m=params.Lb)
    strikes = []
    for k, plan in enumerate(sch.plans[:-1]):
        fdT = np.array(plan.dzT, dtype=float)
        fdT[[1, 3]] = sch.fd_stance_rates[k, 1]
        nxt = sch.plans[k + 1]
        strikes.append((relabel(np.asarray(plan.zT)), relabel(fdT), sch.hip_velocity[k, 1],
                        np.asarray(plan.zT), np.asarray(plan.dzT),
                        float(nxt.t_toe_off_s - nxt.t_start_s)))
    return dsm, params.height_m, strikes


@pytest.mark.parametrize('pitch_deg', [5.0, 10.0])
def test_the_rolling_landing_creates_no_kinetic_energy(captured, pitch_deg) -> None:
    """At 5 and 10 deg on the bundled gait's strikes (toe contacts 60-80 ms after the lead).

    Not a theorem: the energy changes by ``(|c|_W^2 - |G dq-|_W^2) / 2``
    (``test_impact_with_a_landing_velocity_matches_the_impulse_momentum_equations``); at
    20 deg the prescribed roll (1.1 m/s at a 60 ms toe contact) is about as fast as the
    captured landing ankle (1.2 m/s) and one of these four strikes gains 2.4 J (at 30 deg:
    two, 11.5 and 6.8 J; ``test_a_roll_faster_than_the_landing_adds_energy``).
    """
    dsm, height, strikes = captured
    m = dsm.model
    r = heel_rocker(pitch_deg, height, dsm.foot, profile='quadratic')
    assert len(strikes) >= 3
    for z, fd, v_hip, z_old, dz_old, toe_contact in strikes:
        # the toe contact of the step (less the MPC's default 60 ms lead), at least 40 ms
        v = r.offset(T0, T0, T0 + max(0.04, toe_contact - 0.06))[1][0]
        dq = np.concatenate([v_hip, fd])
        Ja = m.ankle_jacobians(m.free_coordinates(z))
        assert np.linalg.norm(Ja[0:2] @ dq) > np.linalg.norm(v)   # slower than the landing
        for lock in (False, True):
            out = contact_impact(dsm, z, dq, lock_knee=lock, landing_velocity=v)
            pinned = contact_impact(dsm, z, dq, lock_knee=lock)
            assert out.energy_loss_j > 0.0
            assert out.energy_loss_j < pinned.energy_loss_j   # the ankle keeps moving
        # through heel_strike from the pinned end state: the world kinetic energy
        T_before, _ = m.energy(z_old, dz_old)
        for mode in ('impact', 'relabel'):
            hs = heel_strike(dsm, z_old, dz_old, mode=mode, lock_knee=True,
                             landing_velocity=v)
            assert hs.energy_loss_j == pytest.approx(
                T_before - world_kinetic_energy(m, hs.z, hs.dz, v), abs=1e-9)
            assert hs.energy_loss_j > 0.0, mode
            assert abs(float(dsm.f_constraint_rate_moving(hs.z, hs.dz, hs.toe, -v))) < 1e-10


def test_a_roll_faster_than_the_landing_adds_energy(captured) -> None:
    """The limit of the rolling landing: the prescribed rate does work through the impulse."""
    dsm, height, strikes = captured
    r = heel_rocker(30.0, height, dsm.foot, profile='quadratic')
    z, fd, v_hip, *_ = strikes[0]
    v = r.offset(T0, T0, T0 + 0.06)[1][0]
    out = contact_impact(dsm, z, np.concatenate([v_hip, fd]), lock_knee=True,
                         landing_velocity=v)
    assert out.energy_loss_j < 0.0


def test_landing_plans_land_rolling_with_a_quadratic_rocker() -> None:
    from gait_mocap.playback import load_schedule
    from gait_model.config import ModelConfig
    from gait_model.double_support import landing_plans

    config = ModelConfig()
    params = config.parameters()
    dsm = build_double_support(config.build())
    _, _, sch = load_schedule(None, steps=4, thigh_length_m=params.La, shin_length_m=params.Lb)
    args = (sch.plans, sch.hip_velocity, sch.fd_stance_rates, dsm)
    base = landing_plans(*args)
    smooth = landing_plans(*args, rocker=heel_rocker(10.0, params.height_m, dsm.foot))
    for a, b in zip(base, smooth, strict=True):        # smoothstep lands at rest: unchanged
        assert np.array_equal(a.dz0, b.dz0) and np.array_equal(a.dzT, b.dzT)
    r = heel_rocker(10.0, params.height_m, dsm.foot, profile='quadratic')
    for mode in ('braced', 'fd'):
        plans = landing_plans(*args, mode=mode, rocker=r, toe_off_lead_s=0.06,
                              toe_off_lead_fraction=0.0)
        for k, plan in enumerate(plans):
            t0 = plan.t_start_s
            v = r.offset(t0, t0, max(t0, plan.t_toe_off_s - 0.06))[1][0]
            z0 = np.asarray(plan.z0)
            assert abs(float(dsm.f_constraint_rate_moving(
                z0, plan.dz0, dsm.toe_point(z0), -v))) < 1e-10
            assert np.max(np.abs(plan.dz0 - base[k].dz0)) > 1e-3 or mode == 'fd'
            if k + 1 < len(plans):   # the end = the next step's rolling start
                nxt = plans[k + 1]
                t1 = nxt.t_start_s
                v1 = r.offset(t1, t1, max(t1, nxt.t_toe_off_s - 0.06))[1][0]
                zT = relabel(np.asarray(plan.zT))
                assert abs(float(dsm.f_constraint_rate_moving(
                    zT, relabel(plan.dzT), dsm.toe_point(zT), -v1))) < 1e-10
    # a lead that scales with the double support: the roll's window ends 0.01 s + 40 % of
    # each double support before its toe off (the oracle: that window written out)
    scaled = landing_plans(*args, mode='fd', rocker=r, toe_off_lead_s=0.01,
                           toe_off_lead_fraction=0.4)
    for k, plan in enumerate(scaled):
        t0, toe = plan.t_start_s, plan.t_toe_off_s
        v = r.offset(t0, t0, toe - 0.01 - 0.4 * (toe - t0))[1][0]
        z0 = np.asarray(plan.z0)
        assert abs(float(dsm.f_constraint_rate_moving(
            z0, plan.dz0, dsm.toe_point(z0), -v))) < 1e-10
        assert np.max(np.abs(plan.dz0 - plans[k].dz0)) > 1e-4   # not the fixed lead's
