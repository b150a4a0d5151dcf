"""Double support (closed chain, trailing foot on its toe) and heel strike: invariants, oracles."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gait_contract.errors import GaitInputError
from gait_model.anthropometry import de_leva_parameters, seed_parameters
from gait_model.double_support import (
    DoubleSupportModel,
    FootGeometry,
    build_double_support,
    contact_impact,
    heel_strike,
)
from gait_model.dynamics import build_model, relabel

PARAMS = {'de_leva': de_leva_parameters(70, 1.78), 'seed': seed_parameters(70, 1.78)}
Z_DS = np.array([0.05, 0.35, -0.25, 0.10, -0.60])
"""A double-support posture: leading (stance) leg forward, trailing leg behind."""


@pytest.fixture(params=list(PARAMS), scope='module')
def ds(request) -> DoubleSupportModel:
    return build_double_support(build_model(PARAMS[request.param]))


def _states(ds: DoubleSupportModel, n: int, seed: int = 3):
    """Random states near Z_DS, toe point from the flat foot, rates on the constraint."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        z = Z_DS + rng.uniform(-0.15, 0.15, 5)
        toe = ds.toe_point(z) + rng.uniform(-0.03, 0.03, 2)
        z = ds.project_position(z, toe)
        dz = ds.project_velocity(z, rng.uniform(-2, 2, 5), toe)
        w = rng.uniform(-60, 60, 6)
        yield z, dz, w, toe


def _foot_angle(ds: DoubleSupportModel, z, toe) -> float:
    e = np.asarray(toe) - ds.model.swing_ankle(z)
    return float(np.arctan2(e[1], e[0]))


def test_foot_geometry_defaults_and_bad_values() -> None:
    foot = FootGeometry.from_height(1.78)
    assert foot.ankle_height_m == pytest.approx(0.039 * 1.78)
    assert foot.flat_reach_m == pytest.approx(0.5 * 0.152 * 1.78)
    assert np.allclose(foot.flat_offset, [foot.flat_reach_m, -foot.ankle_height_m])
    for length, height in ((0.1, 0.12), (0.0, 0.0), (float('nan'), 0.05), (0.9, 0.05)):
        with pytest.raises(GaitInputError):
            FootGeometry(length, height)


def test_toe_point_on_the_ground_line(ds) -> None:
    lf, ha = ds.foot.length_m, ds.foot.ankle_height_m
    for dy in (-0.01, 0.0, 0.02, 0.05):
        z = Z_DS.copy()
        # move the trailing ankle height by tilting the trailing shin (solve for dy)
        for _ in range(30):
            y = ds.model.swing_ankle(z)[1]
            z[4] -= (y - dy) / (ds.params.Lb * np.sin(z[4]))
        toe = ds.toe_point(z)
        a2 = ds.model.swing_ankle(z)
        assert a2[1] == pytest.approx(dy, abs=1e-9)
        assert abs(ds.constraint(z, toe)) < 1e-12 and toe[0] > a2[0]
        assert toe[1] == pytest.approx(-ha)                     # stance-foot ground line
        assert ds.heel_floor(z, toe) == pytest.approx(min(0.0, dy))
    # an ankle far above the ground line: the foot is clipped to MAX_LIFT
    z = Z_DS.copy()
    z[2] -= 0.6
    toe = ds.toe_point(z)
    assert ds.model.swing_ankle(z)[1] - toe[1] == pytest.approx(0.9 * lf)


def test_constraint_jacobian_and_bias_match_finite_differences(ds) -> None:
    eps = 1e-6
    for z, dz, _, toe in _states(ds, 5):
        G = np.asarray(ds.f_constraint_jacobian(z, toe)).ravel()
        G_fd = np.array([(ds.constraint(z + eps * e, toe) - ds.constraint(z - eps * e, toe))
                         / (2 * eps) for e in np.eye(5)])
        assert np.allclose(G, G_fd, atol=1e-7)
        # d/dt (G dz) along a path with zero acceleration = bias
        rate = [ds.constraint_rate(z + s * dz, dz, toe) for s in (-eps, eps)]
        bias = float(ds.f_constraint_bias(z, dz, toe))
        assert (rate[1] - rate[0]) / (2 * eps) == pytest.approx(bias, rel=1e-5, abs=1e-6)


def test_forward_dynamics_keep_the_toe_and_invert(ds) -> None:
    for z, dz, w, toe in _states(ds, 10):
        ddz, lam = ds.forward_dynamics(z, dz, w, toe)
        G = np.asarray(ds.f_constraint_jacobian(z, toe)).ravel()
        assert G @ ddz + float(ds.f_constraint_bias(z, dz, toe)) == pytest.approx(0, abs=1e-9)
        sym = np.asarray(ds.f_forward(z, dz, w, toe, 0.0)).ravel()
        assert np.allclose(sym, np.concatenate([ddz, [lam]]), rtol=1e-9, atol=1e-8)
        # inverse dynamics with the same multiplier and P2 recovers the torques
        assert np.allclose(ds.inverse_dynamics(z, dz, ddz, lam, w[5], toe), w, atol=1e-8)


def test_multipliers_match_the_free_hip_closed_chain(ds) -> None:
    """Independent oracle: the free-hip 7-DOF form with the stance ankle held by two
    constraints and the trailing ankle on the toe circle, solved as one KKT system."""
    m, lf = ds.model, ds.foot.length_m
    for z, dz, w, toe in _states(ds, 10, seed=11):
        q, dq = m.free_coordinates(z), m.free_velocities(z, dz)
        M7, h7, C7 = m.free_mass_matrix(q), m.free_bias(q, dq), m.free_input_matrix(q)
        Ja = m.ankle_jacobians(q)
        ba = np.asarray(m.f_ankle_bias(q, dq)).ravel()
        a2 = m.ankle_positions(q)[2:]
        n = (a2 - toe) / np.linalg.norm(a2 - toe)
        t = np.array([-n[1], n[0]])
        v2 = Ja[2:] @ dq
        v_perp = v2 - n * (n @ v2)
        G = np.vstack([Ja[:2], n @ Ja[2:]])
        gamma = np.concatenate([ba[:2], [n @ ba[2:] + v_perp @ v_perp / lf]])
        f_ext = C7 @ w + Ja[2:].T @ (t * w[5] / lf) - h7
        K = np.block([[M7, -G.T], [G, np.zeros((3, 3))]])
        sol = np.linalg.solve(K, np.concatenate([f_ext, -gamma]))
        qdd, R1, lam_oracle = sol[:7], sol[7:9], sol[9]
        ddz, lam = ds.forward_dynamics(z, dz, w, toe)
        assert np.allclose(qdd[2:], ddz, rtol=1e-8, atol=1e-7)
        assert lam == pytest.approx(lam_oracle, rel=1e-8, abs=1e-7)
        F = ds.toe_force(z, lam, w[5], toe)
        R1_model = ds.stance_force(z, dz, ddz, lam, w[5], toe)
        assert np.allclose(R1_model, R1, rtol=1e-8, atol=1e-6)
        # the reactions as external forces on the unconstrained free-hip body
        qdd_free = np.linalg.solve(M7, C7 @ w + Ja[:2].T @ R1_model + Ja[2:].T @ F - h7)
        assert np.allclose(qdd_free[2:], ddz, rtol=1e-8, atol=1e-7)
        assert np.allclose(Ja[:2] @ qdd_free + ba[:2], 0.0, atol=1e-7)   # stance ankle stays


def test_foot_moment_balance_and_momentum(ds) -> None:
    p = ds.params
    for z, dz, w, toe in _states(ds, 6, seed=5):
        ddz, lam = ds.forward_dynamics(z, dz, w, toe)
        F = ds.toe_force(z, lam, w[5], toe)
        r = ds.model.swing_ankle(z) - toe
        assert r[0] * F[1] - r[1] * F[0] == pytest.approx(w[5], rel=1e-9, abs=1e-9)
        # sum of ground reactions = M (a_com + g), a_com by finite differences of the COM
        R1 = ds.stance_force(z, dz, ddz, lam, w[5], toe)
        eps = 1e-5
        com = [ds.model.com(z + s * dz + 0.5 * s * s * ddz) for s in (-eps, 0.0, eps)]
        a_com = (com[0] - 2 * com[1] + com[2]) / eps**2
        assert np.allclose(R1 + F, p.M * (a_com + [0, p.g]), rtol=1e-4, atol=1e-2)


def test_p2_column_is_the_ankle_power(ds) -> None:
    """``Cds[:, P2] . dz`` equals the relative rate foot - shin, ``d(phi)/dt - beta2'``."""
    eps = 1e-6
    for z, dz, _, toe in _states(ds, 5, seed=8):
        col = np.asarray(ds.f_input_matrix(z, toe))[:, 5]
        dphi = (_foot_angle(ds, z + eps * dz, toe) - _foot_angle(ds, z - eps * dz, toe)) / (
            2 * eps)
        assert col @ dz == pytest.approx(dphi - dz[4], rel=1e-6, abs=1e-8)


def _integrate(ds, z, dz, w, toe, t_end, omega):
    def rhs(_t, x):
        return np.asarray(ds.f_ode(x, w, toe, omega)).ravel()

    return solve_ivp(rhs, (0.0, t_end), np.concatenate([z, dz]), method='DOP853',
                     rtol=1e-10, atol=1e-11, dense_output=True)


def test_energy_conserved_with_zero_torque(ds) -> None:
    z = ds.project_position(Z_DS, ds.toe_point(Z_DS))
    toe = ds.toe_point(Z_DS)
    dz = ds.project_velocity(z, np.array([0.0, -1.2, 0.8, -1.0, 1.5]), toe)
    sol = _integrate(ds, z, dz, np.zeros(6), toe, 0.25, omega=0.0)
    assert sol.success
    E = [ds.energy(x[:5], x[5:]) for x in sol.y.T]
    drift = [abs(ds.constraint(x[:5], toe)) for x in sol.y.T]
    assert max(abs(e - E[0]) for e in E) < 1e-6 * (1 + abs(E[0]))
    assert max(drift) < 1e-7
    # it is really moving (not a trivial test)
    assert np.max(np.abs(sol.y[:5, -1] - z)) > 0.05


def test_ankle_torque_work_equals_energy_change(ds) -> None:
    z = ds.project_position(Z_DS, ds.toe_point(Z_DS))
    toe = ds.toe_point(Z_DS)
    dz = ds.project_velocity(z, np.array([0.0, -1.0, 0.5, -0.8, 1.0]), toe)
    P2 = 40.0
    w = np.array([0, 0, 0, 0, 0, P2])
    sol = _integrate(ds, z, dz, w, toe, 0.15, omega=20.0)
    x1 = sol.y[:, -1]
    dE = ds.energy(x1[:5], x1[5:]) - ds.energy(z, dz)
    work = P2 * ((_foot_angle(ds, x1[:5], toe) - _foot_angle(ds, z, toe)) - (x1[4] - z[4]))
    assert dE == pytest.approx(work, rel=1e-6, abs=1e-6)
    assert abs(work) > 0.1


def test_baumgarte_pulls_a_drifted_state_back(ds) -> None:
    toe = ds.toe_point(Z_DS)
    z = Z_DS + np.array([0, 0, 0.01, 0, 0.01])      # off the constraint by ~ 1 cm
    dz = np.zeros(5)
    c0 = abs(ds.constraint(z, toe))
    assert c0 > 1e-3
    free = _integrate(ds, z, dz, np.zeros(6), toe, 0.2, omega=0.0)
    assert abs(ds.constraint(free.y[:5, -1], toe)) == pytest.approx(c0, rel=1e-4)  # c'' = 0
    sol = _integrate(ds, z, dz, np.zeros(6), toe, 0.2, omega=40.0)
    # critically damped: c(t) = c0 (1 + omega t) exp(-omega t) ~ 3e-3 c0 at t = 0.2 s
    assert abs(ds.constraint(sol.y[:5, -1], toe)) < 5e-3 * c0


def test_projections(ds) -> None:
    rng = np.random.default_rng(2)
    toe = ds.toe_point(Z_DS)
    for _ in range(5):
        z = Z_DS + rng.normal(0, 0.02, 5)
        zp = ds.project_position(z, toe)
        assert abs(ds.constraint(zp, toe)) < 1e-11
        assert np.linalg.norm(zp - z) < 2 * abs(ds.constraint(z, toe)) / np.linalg.norm(
            np.asarray(ds.f_constraint_jacobian(z, toe)).ravel()) + 1e-9
        dz = rng.normal(0, 1, 5)
        dzp = ds.project_velocity(zp, dz, toe)
        assert abs(ds.constraint_rate(zp, dzp, toe)) < 1e-12
        assert np.allclose(ds.project_velocity(zp, dzp, toe), dzp, atol=1e-12)  # idempotent
        # the kinetic-energy-metric projection never adds kinetic energy
        assert ds.model.energy(zp, dzp)[0] <= ds.model.energy(zp, dz)[0] + 1e-12
    with pytest.raises(ValueError, match='reach'):
        ds.project_position(Z_DS, toe + [3.0, 0.0])


def _pre_impact(ds, seed):
    """A late-swing state: swing (index 2) foot ahead, landing; stance leg behind."""
    rng = np.random.default_rng(seed)
    z = np.array([0.05, -0.25, 0.35, -0.55, 0.10]) + rng.uniform(-0.05, 0.05, 5)
    dz = np.array([0.0, -1.5, 0.5, -1.8, -1.0]) + rng.uniform(-0.3, 0.3, 5)
    return z, dz


@pytest.mark.parametrize('double_support', [True, False])
def test_impact_map(ds, double_support) -> None:
    m = ds.model
    for seed in range(4):
        z, dz = _pre_impact(ds, seed)
        hs = heel_strike(ds, z, dz, mode='impact', double_support=double_support)
        assert np.allclose(hs.z, relabel(z))
        # free-hip check in the old labels: landing ankle at rest, momentum balance
        q = m.free_coordinates(z)
        dq_minus = m.free_velocities(z, dz)
        dq_plus = np.concatenate([np.zeros(2), relabel(hs.dz)])
        # hip velocity after impact from the new pinned model, in the old frame
        dq_plus[:2] = m.hip_velocity(hs.z, hs.dz)
        Ja = m.ankle_jacobians(q)
        assert np.allclose(Ja[2:] @ dq_plus, 0.0, atol=1e-10)
        M7 = m.free_mass_matrix(q)
        impulses = Ja[2:].T @ hs.impulse[:2]
        if double_support:
            d = m.swing_ankle(hs.z) - hs.toe
            impulses = impulses + (d / np.linalg.norm(d) @ Ja[:2]) * hs.impulse[2]
            assert abs(ds.constraint_rate(hs.z, hs.dz, hs.toe)) < 1e-10
            assert abs(ds.constraint(hs.z, hs.toe)) < 1e-12
            assert hs.toe[0] > m.swing_ankle(hs.z)[0]        # toe in front of the ankle
        else:
            assert hs.toe is None and hs.impulse[2] == 0.0
        assert np.allclose(M7 @ (dq_plus - dq_minus), impulses, atol=1e-8)
        assert hs.energy_loss_j >= -1e-9
        assert hs.impulse[1] > 0          # the ground pushes the landing foot up


def test_relabel_heel_strike(ds) -> None:
    z, dz = _pre_impact(ds, 0)
    seed_like = heel_strike(ds, z, dz, mode='relabel', double_support=False)
    assert np.array_equal(seed_like.dz, relabel(dz)) and seed_like.dz_change == 0.0
    hs = heel_strike(ds, z, dz, mode='relabel')
    assert np.allclose(hs.z, relabel(z))
    assert abs(ds.constraint_rate(hs.z, hs.dz, hs.toe)) < 1e-10
    assert hs.dz_change > 0
    with pytest.raises(ValueError, match='mode'):
        heel_strike(ds, z, dz, mode='bounce')


def test_braced_impact_keeps_the_landing_knee_rate(ds) -> None:
    m = ds.model
    z = Z_DS.copy()
    # captured-like pre-impact state: landing ankle still moving with the hip
    dq = np.concatenate([[1.4, -0.1], [0.0, 0.1, -2.5, -0.2, -0.8]])
    free = contact_impact(ds, z, dq)
    braced = contact_impact(ds, z, dq, lock_knee=True)
    for out in (free, braced):
        hip_v = m.hip_velocity(z, out.dz)
        q = m.free_coordinates(z)
        J = m.ankle_jacobians(q)
        dq_plus = np.concatenate([hip_v, out.dz])
        assert np.allclose(J[:2] @ dq_plus, 0.0, atol=1e-10)          # landing ankle stops
        assert abs(ds.constraint_rate(z, out.dz, out.toe)) < 1e-10     # trailing toe holds
        assert out.energy_loss_j > 0
    assert braced.dz[1] - braced.dz[3] == pytest.approx(dq[3] - dq[5], abs=1e-10)
    assert abs(free.dz[1] - free.dz[3]) > abs(braced.dz[1] - braced.dz[3]) + 1.0  # it buckles
    assert braced.energy_loss_j > free.energy_loss_j                   # a stiffer collision
    with pytest.raises(ValueError):
        contact_impact(ds, z, dq[:5])


def test_thigh_locked_impact_keeps_the_landing_thigh_rate(ds) -> None:
    m = ds.model
    z = Z_DS.copy()
    dq = np.concatenate([[1.4, -0.1], [0.0, 0.1, -2.5, -0.2, -0.8]])
    out = contact_impact(ds, z, dq, lock_thigh=True)
    q = m.free_coordinates(z)
    dq_plus = np.concatenate([m.hip_velocity(z, out.dz), out.dz])
    assert np.allclose(m.ankle_jacobians(q)[:2] @ dq_plus, 0.0, atol=1e-10)
    assert abs(ds.constraint_rate(z, out.dz, out.toe)) < 1e-10
    assert out.dz[1] == pytest.approx(dq[3], abs=1e-10)               # thigh rate kept
    assert out.energy_loss_j > contact_impact(ds, z, dq).energy_loss_j - 1e-9
    with pytest.raises(ValueError, match='exclusive'):
        contact_impact(ds, z, dq, lock_knee=True, lock_thigh=True)
