"""The multi-phase (double then single support) end-point MPC and its closed loop."""

from __future__ import annotations

import dataclasses

import mpc_cases as cases
import numpy as np
import pytest

from gait_contract.errors import ConfigError
from gait_contract.joints import Stance
from gait_contract.records import StepPlan
from gait_contract.schedule import quantise_plans
from gait_model.config import ModelConfig
from gait_model.dynamics import relabel
from gait_mpc.double_support import (
    CLEARANCE_REFERENCE_STEP_S,
    TOE_OFF_RESTART_STEPS,
    DoubleSupportMpc,
    DoubleSupportSettings,
    boundary_reference,
    captured_boundary_plans,
    phase_grid,
    phase_target,
    simulate_phases,
    torque_bounds6,
)
from gait_mpc.settings import MpcSettings

CONFIG = ModelConfig()
SETTINGS = MpcSettings(jit=False, solve_budget_s=60.0)   # (no wall-clock limit in tests)
PINNED = cases.pinned_ds()   # (the model these cases check the OCP machinery on)


@pytest.fixture(scope='module')
def walk():
    """Two steps of the bundled default gait with landing-consistent boundaries, simulated."""
    model = CONFIG.build()
    schedule = cases.default_gait_schedule()
    reference = boundary_reference(captured_boundary_plans(schedule.plans,
                                                           schedule.fd_stance_rates))
    mpc = DoubleSupportMpc(model, SETTINGS, PINNED, reference=reference)
    plans = cases.landing_plans_of(schedule, mpc)
    return mpc, plans, simulate_phases(plans, model, SETTINGS, mpc=mpc)


def _plan(t_start=0.0, duration=0.55, toe_off=0.15) -> StepPlan:
    z = np.zeros(5)
    return StepPlan(index=0, stance=Stance.LEFT, t_start_s=t_start, duration_s=duration,
                    t_toe_off_s=t_start + toe_off, z0=z, zT=z, dz0=z, dzT=z)


@pytest.mark.parametrize('t', [0.0, 0.05, 0.12, 0.14, 0.15, 0.3, 0.54])
def test_phase_grid(t) -> None:
    plan = _plan()
    h, delta = phase_grid(t, plan, 0.01, 16)
    assert h.sum() == pytest.approx(plan.t_end_s - t)
    assert np.all(h > 0)
    assert h[0] == pytest.approx(0.01)                       # the applied interval
    n_ds = int(delta.sum())
    assert np.all(delta[:n_ds] == 1) and np.all(delta[n_ds:] == 0)
    if t < plan.t_toe_off_s - 1e-9:
        assert n_ds >= 1
        assert t + h[:n_ds].sum() == pytest.approx(plan.t_toe_off_s)   # toe off on a knot
        assert n_ds <= round((plan.t_toe_off_s - t) / 0.01)
    else:
        assert n_ds == 0


def test_ankle_torque_sign_convention() -> None:
    """A body leaning forward over the stance foot is held by plantarflexion, ``P1 < 0``."""
    model = CONFIG.build()
    z = np.array([0.0, -0.05, -0.05, -0.05, -0.05])   # hip ahead of the stance ankle
    assert model.com(z)[0] > 0
    w = model.actuated_torques(model.inverse_dynamics(z, np.zeros(5), np.zeros(5)))
    assert w[4] < 0
    lo, hi = torque_bounds6(SETTINGS)
    assert lo[4] == lo[5] == -SETTINGS.ankle_plantarflexion_nm
    assert hi[4] == hi[5] == SETTINGS.ankle_dorsiflexion_nm
    assert lo[:4] == SETTINGS.torque_bounds()[0][:4]


def test_bad_settings() -> None:
    with pytest.raises(ConfigError, match='friction'):
        DoubleSupportSettings(friction=0.0)
    with pytest.raises(ConfigError, match='target'):
        DoubleSupportSettings(target='sideways')
    with pytest.raises(ConfigError, match='heel_tolerance'):
        DoubleSupportSettings(heel_tolerance_m=-1.0)
    with pytest.raises(ConfigError, match='tracking_coordinates'):
        DoubleSupportSettings(tracking_coordinates='psi,knee')
    with pytest.raises(ConfigError, match='tracking_weight'):
        DoubleSupportSettings(tracking_weight=-1.0)
    for steps in (0, 2.5, True):
        with pytest.raises(ConfigError, match='rti_max_steps'):
            DoubleSupportSettings(rti_max_steps=steps)
    assert DoubleSupportSettings.from_mapping(
        {'mpc': {'double_support': {'rti_max_steps': 2}}}).rti_max_steps == 2
    assert DoubleSupportSettings(tracking_coordinates='psi, alpha1').tracking_mask.tolist() \
        == [1.0, 1.0, 0.0, 0.0, 0.0]
    s = DoubleSupportSettings.from_mapping({'mpc': {'double_support': {'friction': 0.5}}})
    assert s.friction == 0.5
    assert set(DoubleSupportSettings.PARAMETERS) >= {'mpc.double_support.friction',
                                                     'model.foot_length_m'}


def test_landing_plans_are_consistent_with_both_contacts(walk) -> None:
    mpc, plans, _ = walk
    ds = mpc.ds
    for plan in plans:
        toe = ds.toe_point(plan.z0)
        assert abs(ds.constraint_rate(plan.z0, plan.dz0, toe)) < 1e-10
        zT_next = relabel(np.asarray(plan.zT))
        assert abs(ds.constraint_rate(zT_next, relabel(plan.dzT), ds.toe_point(zT_next))) < 1e-10
    # the end of step 0 is the start of step 1 (same captured frame, same impact)
    assert np.allclose(relabel(plans[0].dzT), plans[1].dz0)
    assert np.allclose(phase_target(plans[0], plans[1]).dzT, plans[0].dzT)


def test_boundary_reference_joins_the_boundary_states() -> None:
    rng = np.random.default_rng(5)
    z0, zT, dz0, dzT = (rng.uniform(-1, 1, 5) for _ in range(4))
    plan = StepPlan(index=3, stance=Stance.RIGHT, t_start_s=0.4, duration_s=0.5,
                    t_toe_off_s=0.55, z0=z0, zT=zT, dz0=dz0, dzT=dzT)
    ref = boundary_reference([plan], swing_fraction=1.0, stance_delay=0.0)
    eps = 1e-6
    t = np.array([0.4, 0.4 + eps, 0.9 - eps, 0.9])
    z = ref(t, plan)
    assert np.allclose(z[0], z0) and np.allclose(z[3], zT)
    assert np.allclose((z[1] - z[0]) / eps, dz0, atol=1e-4)
    assert np.allclose((z[3] - z[2]) / eps, dzT, atol=1e-4)
    assert np.allclose(ref(np.array([0.0, 2.0]), plan), [z0, zT])     # held outside
    # a quantised copy of the step uses its own times with the stored boundary states
    q = dataclasses.replace(plan, t_start_s=0.41, duration_s=0.5, z0=np.zeros(5))
    assert np.allclose(ref(np.array([0.41]), q)[0], z0)
    fd = np.arange(4.0).reshape(1, 2, 2)
    cap = captured_boundary_plans([plan], fd)[0]
    assert np.allclose(cap.dz0[[1, 3]], [0.0, 1.0]) and np.allclose(cap.dzT[[1, 3]], [2, 3])
    assert np.allclose(cap.dz0[[0, 2, 4]], dz0[[0, 2, 4]])


def test_swing_fraction_compresses_only_the_swing_thigh() -> None:
    rng = np.random.default_rng(7)
    z0, zT, dz0, dzT = (rng.uniform(-1, 1, 5) for _ in range(4))
    plan = StepPlan(index=0, stance=Stance.LEFT, t_start_s=0.2, duration_s=0.5,
                    t_toe_off_s=0.3, z0=z0, zT=zT, dz0=dz0, dzT=dzT)
    plain = boundary_reference([plan], swing_fraction=1.0, stance_delay=0.0)
    ref = boundary_reference([plan], swing_fraction=0.6, stance_delay=0.0)
    t = np.linspace(0.2, 0.7, 41)
    others = [0, 1, 3, 4]
    assert np.allclose(ref(t, plan)[:, others], plain(t, plan)[:, others])
    eps = 1e-6
    t_end = 0.2 + 0.6 * 0.5                               # the swing thigh's own end
    a = ref(np.array([0.2, 0.2 + eps, t_end - eps, t_end, 0.65, 0.7]), plan)[:, 2]
    assert a[0] == pytest.approx(z0[2]) and a[3] == pytest.approx(zT[2])
    assert (a[1] - a[0]) / eps == pytest.approx(dz0[2], abs=1e-4)
    assert (a[3] - a[2]) / eps == pytest.approx(dzT[2], abs=1e-4)
    assert a[4] == pytest.approx(zT[2]) and a[5] == pytest.approx(zT[2])   # held after
    for bad in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match='swing_fraction'):
            boundary_reference([plan], swing_fraction=bad)


def test_stance_delay_holds_only_the_stance_thigh() -> None:
    rng = np.random.default_rng(11)
    z0, zT, dz0, dzT = (rng.uniform(-1, 1, 5) for _ in range(4))
    plan = StepPlan(index=0, stance=Stance.RIGHT, t_start_s=0.2, duration_s=0.5,
                    t_toe_off_s=0.3, z0=z0, zT=zT, dz0=dz0, dzT=dzT)
    plain = boundary_reference([plan], swing_fraction=0.75, stance_delay=0.0)
    ref = boundary_reference([plan], swing_fraction=0.75, stance_delay=0.2)
    t = np.linspace(0.2, 0.7, 41)
    others = [0, 2, 3, 4]
    assert np.allclose(ref(t, plan)[:, others], plain(t, plan)[:, others])
    eps = 1e-6
    t_on = 0.2 + 0.2 * 0.5                                # the stance thigh starts moving
    a = ref(np.array([0.2, 0.25, t_on, t_on + eps, 0.7 - eps, 0.7]), plan)[:, 1]
    assert a[0] == pytest.approx(z0[1]) and a[1] == pytest.approx(z0[1])    # held
    assert a[2] == pytest.approx(z0[1]) and a[5] == pytest.approx(zT[1])
    assert (a[3] - a[2]) / eps == pytest.approx(dz0[1], abs=1e-4)
    assert (a[5] - a[4]) / eps == pytest.approx(dzT[1], abs=1e-4)
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match='stance_delay'):
            boundary_reference([plan], stance_delay=bad)
    with pytest.raises(ConfigError, match='stance_delay'):
        DoubleSupportSettings(stance_delay=1.0)
    w = DoubleSupportSettings(tracking_weight=3e3, trunk_tracking_weight=300.0).tracking_weights
    assert w[0] == 300.0 and w[1] == 3e3
    assert DoubleSupportSettings(trunk_tracking_weight=0.0).tracking_weights[0] == 3e3


def test_swing_tracking_weight_and_clearance_settings() -> None:
    s = DoubleSupportSettings(tracking_weight=3000.0, tracking_coordinates='psi,alpha1',
                              swing_tracking_weight=1000.0, trunk_tracking_weight=0.0)
    assert np.allclose(s.tracking_weights, [3000, 3000, 1000, 0, 0])
    off = DoubleSupportSettings(tracking_weight=3000.0, swing_tracking_weight=0.0,
                                trunk_tracking_weight=0.0)
    assert np.allclose(off.tracking_weights, [3000, 3000, 0, 0, 0])
    untracked = DoubleSupportSettings(tracking_coordinates='alpha1', trunk_tracking_weight=300.0)
    assert untracked.tracking_weights[0] == 0.0          # psi not tracked: stays off
    for name in ('swing_tracking_weight', 'clearance_m', 'toe_off_lead_s',
                 'trunk_tracking_weight', 'torque_rate_weight', 'acceleration_weight'):
        with pytest.raises(ConfigError, match=name):
            DoubleSupportSettings(**{name: -1.0})
    for bad in (0.0, 1.5, float('nan')):
        with pytest.raises(ConfigError, match='swing_fraction'):
            DoubleSupportSettings(swing_fraction=bad)
    for bad in (-0.1, 1.0, float('nan')):
        with pytest.raises(ConfigError, match='toe_off_lead_fraction'):
            DoubleSupportSettings(toe_off_lead_fraction=bad)
    assert {'mpc.double_support.torque_rate_weight',
            'mpc.double_support.swing_tracking_weight', 'mpc.double_support.clearance_m',
            'mpc.double_support.toe_off_lead_s', 'mpc.double_support.toe_off_lead_fraction',
            'mpc.double_support.swing_fraction'} <= set(
                DoubleSupportSettings.PARAMETERS)


class _CapturedError(Exception):
    pass


def _solved_weights(monkeypatch, index: int, cases_: list) -> list[float]:
    """Entry ``index`` of the OCP weights one control step passes to the solver (no solve),
    for each ``(DoubleSupportSettings, duration_s or None)`` of ``cases_``, on the bundled
    gait's first quantised plan."""
    model = CONFIG.build()
    mpc = DoubleSupportMpc(model, SETTINGS)
    plan = quantise_plans(cases.landing_plans_of(cases.default_gait_schedule(), mpc),
                          SETTINGS.rate_hz)[0]
    seen = []

    def params(self, **kw):   # (the weights the control step would solve with; no solve)
        seen.append(kw['weights'][index])
        raise _CapturedError

    monkeypatch.setattr(type(mpc.ocp.layout), 'params', params)
    x = np.concatenate([plan.z0, plan.dz0])
    for dss, duration_s in cases_:
        mpc.ds_settings = dss
        mpc.reset()
        step = plan if duration_s is None else dataclasses.replace(plan, duration_s=duration_s)
        with pytest.raises(_CapturedError):
            mpc.solve(plan.t_start_s, x, step)
    return seen


def test_this_modes_torque_rate_weight_replaces_the_seed_modes(monkeypatch) -> None:
    """The OCP's torque-rate weight is ``torque_rate_weight`` (0: ``mpc.weights.torque_rate``)."""
    assert DoubleSupportSettings().torque_rate_weight == 0.45 != SETTINGS.w_torque_rate
    seen = _solved_weights(monkeypatch, 1, [
        (DoubleSupportSettings(), None), (DoubleSupportSettings(torque_rate_weight=0.0), None),
        (DoubleSupportSettings(torque_rate_weight=1.5), None)])
    assert seen == [0.45, SETTINGS.w_torque_rate, 1.5]


def test_the_smoothness_weight_scales_with_the_step_duration(monkeypatch) -> None:
    """The OCP's acceleration weight is ``acceleration_weight (T / T_ref)^k`` for a step of
    ``T`` s (``k`` = ``acceleration_duration_exponent``, default 4; 0: the same on every
    step)."""
    w = DoubleSupportSettings().acceleration_weight
    T_ref = CLEARANCE_REFERENCE_STEP_S
    assert DoubleSupportSettings().acceleration_duration_exponent == 4.0
    grid = [(k, T) for k in (0.0, 1.5, 4.0) for T in (0.8 * T_ref, T_ref, 1.4 * T_ref)]
    seen = _solved_weights(monkeypatch, 6, [
        (DoubleSupportSettings(acceleration_duration_exponent=k), T) for k, T in grid])
    np.testing.assert_allclose(seen, [w * (T / T_ref) ** k for k, T in grid], rtol=1e-12)
    assert seen[:3] == [w] * 3 and seen[-1] > 3.5 * w
    with pytest.raises(ConfigError, match='acceleration_duration_exponent'):
        DoubleSupportSettings(acceleration_duration_exponent=-1.0)
    assert 'mpc.double_support.acceleration_duration_exponent' in DoubleSupportSettings.PARAMETERS


def test_tracking_pulls_the_prediction_to_the_reference(walk) -> None:
    mpc, plans, _ = walk
    q = quantise_plans(plans, SETTINGS.rate_hz)
    plan = phase_target(q[0], q[1])
    x = np.concatenate([plan.z0, plan.dz0])
    errors = []
    for weight in (0.0, mpc.ds_settings.tracking_weight):
        mpc.ds_settings = dataclasses.replace(mpc.ds_settings, tracking_weight=weight)
        mpc.reset()
        r = mpc.solve(plan.t_start_s, x, plan)
        assert r.success
        ref = mpc.reference(r.prediction_times_s, plan)
        errors.append(np.sqrt(np.mean((r.prediction[:, 1] - ref[:, 1]) ** 2)))
    mpc.reset()
    assert errors[0] > 2 * errors[1]


def test_one_solve_respects_the_contact_constraints(walk) -> None:
    mpc, plans, _ = walk
    q = quantise_plans(plans, SETTINGS.rate_hz)
    plan = phase_target(q[0], q[1])
    x = np.concatenate([plan.z0, plan.dz0])
    mpc.reset()
    r = mpc.solve(plan.t_start_s, x, plan)
    assert r.success and not r.held and r.max_violation < 1e-5
    # the toe contact ends the lead (toe_off_lead_s + toe_off_lead_fraction of the double
    # support) before the plan's toe off
    lead = mpc.ds_settings.toe_off_lead_s + mpc.ds_settings.toe_off_lead_fraction * (
        plan.t_toe_off_s - plan.t_start_s)
    early = dataclasses.replace(plan, t_toe_off_s=max(plan.t_start_s, plan.t_toe_off_s - lead))
    _, delta = phase_grid(plan.t_start_s, early, SETTINGS.period_s, SETTINGS.knots)
    forces = mpc.planned_toe_forces()
    ds_rows = forces[forces[:, 2] > 0.5]
    assert len(ds_rows) == int(delta.sum()) >= 2
    mu = mpc.ds_settings.friction
    assert np.all(ds_rows[:, 1] >= -1e-3)                       # compressive
    assert np.all(np.abs(ds_rows[:, 0]) <= mu * ds_rows[:, 1] + 1e-3)
    lo, hi = torque_bounds6(SETTINGS)
    assert np.all(r.w >= np.array(lo) - 1e-6) and np.all(r.w <= np.array(hi) + 1e-6)
    # the predicted double-support knots keep the trailing foot on its toe
    n_ds = int(delta.sum())
    for z in r.prediction[1:n_ds + 1]:
        assert abs(mpc.ds.constraint(z, mpc.toe)) < 1e-5


def test_closed_loop_double_support(walk) -> None:
    _, plans, out = walk
    loop = out.loop
    assert loop.failures == 0
    assert np.degrees(np.abs(loop.endpoint_errors())).max() < 1.0
    # ground reaction at the toe compressive, trailing heel and swing foot above the ground
    assert out.toe_force.shape[0] > 0
    assert out.toe_force[:, 1].min() > 0.0
    assert out.tension_samples == 0 and out.heel_samples == 0
    assert out.swing_penetration.samples == 0
    assert out.stance_force[:, 1].min() > 0.0
    # the phases follow the plans: double support from each start to its toe off (brought
    # forward by the lead)
    q = loop.plans
    dss = walk[0].ds_settings
    for plan in q:
        sel = (loop.times_s >= plan.t_start_s - 1e-9) & (loop.times_s < plan.t_end_s - 1e-9)
        lead = dss.toe_off_lead_s + dss.toe_off_lead_fraction * (
            plan.t_toe_off_s - plan.t_start_s)
        in_ds = loop.times_s[sel] < max(plan.t_start_s, plan.t_toe_off_s - lead) - 1e-9
        assert np.array_equal(out.phase[sel].astype(bool), in_ds)
    # trailing ankle torque only in double support
    tau = loop.torques
    ds_ticks = out.phase[:-1].astype(bool)
    p2 = np.array([r.w[5] for r in loop.results])
    assert np.all(p2[~ds_ticks] == 0.0) and np.any(p2[ds_ticks] != 0.0)
    assert tau.shape == (len(loop.times_s) - 1, 6)
    assert len(out.heel_strikes) == len(plans) - 1


def test_without_double_support_the_plans_run_in_single_support() -> None:
    model = CONFIG.build()
    schedule = cases.default_gait_schedule(steps=1)
    plan = dataclasses.replace(schedule.plans[0], t_toe_off_s=schedule.plans[0].t_start_s)
    out = simulate_phases([plan], model, SETTINGS.replace(knots=8))
    assert out.phase.sum() == 0 and out.toe_force.shape[0] == 0
    assert all(r.w[5] == 0.0 for r in out.loop.results)


@pytest.fixture(scope='module')
def ipopt_instance(walk):
    """One double-support NLP instance (first step, a few ticks in), IPOPT's tight optimum
    and a real-time iteration on the same problem."""
    from gait_mpc.rti import RtiSolver

    mpc, plans, _ = walk
    tight = DoubleSupportMpc(mpc.model, SETTINGS.replace(solver='ipopt', tol=1e-10), PINNED,
                             reference=mpc.reference)
    q = quantise_plans(plans, SETTINGS.rate_hz)
    plan = phase_target(q[0], q[1])
    captured = {}
    full = tight.ocp.solver

    def recording(**kw):
        sol = full(**kw)
        captured.update(args=kw, x=np.array(sol['x']).ravel())
        return sol

    recording.stats = full.stats  # type: ignore[attr-defined]
    tight.ocp.solver = recording
    r = tight.solve(plan.t_start_s, np.concatenate([plan.z0, plan.dz0]), plan)
    assert r.success
    return tight, captured, RtiSolver(tight.ocp, jit=False)


def _controls(ocp, v):
    lay = ocp.layout
    n, sx, su = lay.knots, lay.NXS, lay.NUS
    return np.asarray(v)[:n * (sx + su)].reshape(n, sx + su)[:, sx:].reshape(-1)


def test_least_squares_residual_is_the_cost(ipopt_instance) -> None:
    tight, cap, _ = ipopt_instance
    ocp, args = tight.ocp, cap['args']
    import casadi as ca
    f_res = ca.Function('r', [ocp._nlp['x'], ocp._nlp['p']], [ocp._residual])
    f_cost = ca.Function('f', [ocp._nlp['x'], ocp._nlp['p']], [ocp._nlp['f']])
    rng = np.random.default_rng(2)
    for v in (cap['x'], cap['x'] + rng.normal(0, 0.05, cap['x'].size)):
        assert float(ca.sumsqr(f_res(v, args['p']))) == pytest.approx(
            float(f_cost(v, args['p'])), rel=1e-12)


def test_real_time_iteration_converges_to_the_ipopt_optimum(ipopt_instance) -> None:
    tight, cap, rti = ipopt_instance
    args, ocp = cap['args'], tight.ocp
    u_opt = _controls(ocp, cap['x'])
    u0 = u_opt + np.random.default_rng(4).normal(0.0, 0.05, u_opt.shape)
    one = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=1, tol=-1.0)
    many = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=25, tol=-1.0)
    w_opt = np.array(ocp.f_torques(cap['x'], args['p']))
    err_one = np.abs(one.torques - w_opt).max()
    err_many = np.abs(many.torques - w_opt).max()
    assert many.qp_ok and many.violation < 1e-8
    assert err_many < 1e-3 < err_one        # N·m: the same KKT point as IPOPT
    # every iterate keeps the dynamics exactly, from the measured state
    eq = ocp._kinds == 'eq'
    assert np.abs(many.g[eq]).max() < 1e-12 and np.abs(one.g[eq]).max() < 1e-12
    np.testing.assert_allclose(many.x[:16], args['lbx'][:16], atol=1e-12)
    # the double-support rows of the first knots (toe on the ground) hold at the optimum
    ds_rows = (args['lbg'] == args['ubg']) & ~eq
    assert ds_rows.sum() >= 2 and np.abs(many.g[ds_rows]).max() < 1e-8


def test_step_tolerance_keeps_iterating_a_feasible_iterate(ipopt_instance) -> None:
    """With ``step_tol`` the iteration does not stop at the first feasible iterate: it goes on
    while the steps are large, and ends nearer IPOPT's optimum than the feasibility rule."""
    tight, cap, rti = ipopt_instance
    args, ocp = cap['args'], tight.ocp
    u_opt = _controls(ocp, cap['x'])
    u0 = u_opt + np.random.default_rng(6).normal(0.0, 0.05, u_opt.shape)
    loose = np.full(args['lbg'].size, 1e3)          # every iterate counts as feasible
    w_opt = np.array(ocp.f_torques(cap['x'], args['p']))
    first = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=20, tol=loose)
    assert first.steps == 1
    stepped = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=20, tol=loose,
                        step_tol=1e-6)
    assert 1 < stepped.steps < 20
    assert np.abs(stepped.torques - w_opt).max() < 1e-3 < np.abs(first.torques - w_opt).max()
    assert DoubleSupportSettings().rti_step_tol == 0.0          # off: the feasibility rule
    with pytest.raises(ConfigError, match='rti_step_tol'):
        DoubleSupportSettings(rti_step_tol=-0.1)


def test_warm_active_set_gives_the_qp_solvers_step(ipopt_instance, monkeypatch) -> None:
    """The hot-started KKT solve returns what DAQP returns, and only when it is right."""
    import gait_mpc.rti as rti_module

    tight, cap, rti = ipopt_instance
    args = cap['args']
    u0 = _controls(tight.ocp, cap['x']) + 0.02
    rti.warm_active_set = False
    rti._active[:] = 0
    qp = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=1, tol=-1.0)
    active = rti._active.copy()
    inequality = ~(args['lbg'][rti.rows] == args['ubg'][rti.rows])
    assert np.count_nonzero(active[inequality]) >= 1     # a case with active inequalities
    rti.warm_active_set = True
    before = rti.warm_steps
    warm = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=1, tol=-1.0)
    assert rti.warm_steps == before + 1                  # the QP solver did not run
    np.testing.assert_allclose(warm.x, qp.x, atol=1e-5)   # (DAQP stops at its tolerance)
    np.testing.assert_allclose(warm.lam_g, qp.lam_g, rtol=1e-3, atol=1e-4)
    # a wrong guess (one active row dropped) is corrected by the active-set steps: the same
    # step as DAQP's, without it
    dropped = np.flatnonzero(inequality & (active != 0))
    rti._active[:] = active
    rti._active[dropped[0]] = 0
    calls = rti.qp_calls
    fixed = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=1, tol=-1.0)
    assert rti.qp_calls == calls
    np.testing.assert_allclose(fixed.x, qp.x, atol=1e-5)
    # a guess that holds a row at a bound it does not have (a one-sided row at its open
    # side, as after a time-dependent row changes) is released, not handed to DAQP
    lo, hi = args['lbg'][rti.rows], args['ubg'][rti.rows]
    open_upper = np.flatnonzero((active == 0) & np.isfinite(lo) & ~np.isfinite(hi))
    open_lower = np.flatnonzero((active == 0) & ~np.isfinite(lo) & np.isfinite(hi))
    assert open_upper.size + open_lower.size >= 1
    rti._active[:] = active
    rti._active[open_upper[:1]] = 1
    rti._active[open_lower[:1]] = -1
    released = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=1, tol=-1.0)
    assert rti.qp_calls == calls
    np.testing.assert_allclose(released.x, qp.x, atol=1e-5)
    # without corrections it is detected and handed to the QP solver
    monkeypatch.setattr(rti_module, 'ACTIVE_SET_CORRECTIONS', 0)
    rti._active[:] = active
    rti._active[dropped[0]] = 0
    again = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=1, tol=-1.0)
    assert rti.qp_calls == calls + 1
    np.testing.assert_allclose(again.x, qp.x, atol=1e-12)


def test_real_time_iteration_walk_matches_ipopt_every_step(walk) -> None:
    """The default double-support controller (RTI) walks as IPOPT solving every control step."""
    mpc, plans, out = walk
    assert mpc.settings.solver == 'rti'
    statuses = [r.solver_status for r in out.loop.results]
    assert set(statuses) <= {'RTI', 'RTI_UNCONVERGED', 'Solve_Succeeded'}
    # presolved steps: the loop is real-time iterations, IPOPT (fallback) on a few at most
    assert statuses.count('RTI') >= 0.85 * len(statuses)
    assert statuses.count('Solve_Succeeded') <= 3
    model = CONFIG.build()
    full = simulate_phases(plans, model, SETTINGS.replace(solver='ipopt'),
                           reference=mpc.reference, ds_settings=PINNED)
    assert full.loop.failures == 0
    # (one Gauss-Newton step per control step is not a converged solve: measured 0.05-0.37
    # deg RMS here, and within 0.1 deg of IPOPT's RMS vs the capture on the six CMU trials)
    diff = np.degrees(out.loop.angles - full.loop.angles)
    rms = np.sqrt(np.mean(diff ** 2, axis=0))
    assert rms.max() < 0.5 and np.abs(diff).max() < 1.5, (rms, np.abs(diff).max())


def test_toe_off_restart_keeps_the_cheaper_iterate(walk) -> None:
    """Once per step, at its first tick after the toe off, the iteration also runs from the
    cold guess and the cheaper checked iterate is used; the warm one keeps its active set."""
    walked, plans, _ = walk
    mpc = DoubleSupportMpc(walked.model, SETTINGS, PINNED, reference=walked.reference)
    assert mpc.ds_settings.toe_off_restart
    simulate_phases(plans[:1], walked.model, SETTINGS, mpc=mpc)
    assert mpc._restarted == {plans[0].index}               # the step's toe off, once
    q = quantise_plans(plans, SETTINGS.rate_hz)
    plan = phase_target(q[0], q[1])
    assert mpc._toe_off_tick(plan.t_toe_off_s, plan) is False   # (already done this step)
    mpc._restarted.clear()
    assert mpc._toe_off_tick(plan.t_toe_off_s - 0.01, plan) is False   # still on the toe
    assert mpc._toe_off_tick(plan.t_toe_off_s, plan) is True
    assert mpc._toe_off_tick(plan.t_toe_off_s + 0.01, plan) is False
    # the two outcomes: a warm iterate cheaper than any other is kept, with its active set;
    # a costlier one is replaced by the cold start's
    mpc._prev = None
    calls = []

    def fake_rti(controls, p, lbg, ubg, max_steps):
        calls.append(max_steps)
        mpc._rti._active[:] = 7                            # the cold solve's active set
        return {'f': 5.0}, np.ones((2, 6)), 3, 'RTI'

    mpc._solve_rti = fake_rti
    try:
        args = (np.array([0.1]), np.array([0.1]), np.array([1.0]), np.zeros(10), plan,
                None, None, None)
        before = mpc._rti._active.copy()
        kept = mpc._restart(({'f': 1.0}, np.zeros((2, 6)), 2, 'RTI'), *args)
        assert kept[0]['f'] == 1.0 and kept[2] == 5 and kept[3] == 'RTI'
        np.testing.assert_array_equal(mpc._rti._active, before)
        used = mpc.toe_off_restarts
        swapped = mpc._restart(({'f': 9.0}, np.zeros((2, 6)), 2, 'RTI'), *args)
        assert swapped[0]['f'] == 5.0 and swapped[2] == 5 and mpc.toe_off_restarts == used + 1
        assert calls == [TOE_OFF_RESTART_STEPS] * 2
    finally:
        del mpc._solve_rti


def test_a_controller_that_cannot_follow_stops_paying_for_full_solves(walk) -> None:
    """Tiny torque bounds: IPOPT fails the presolve, so every control step is a real-time
    iteration (no full solve), each failure counted; nothing raises."""
    mpc, plans, _ = walk
    weak = SETTINGS.replace(hip_flexion_nm=5.0, hip_extension_nm=5.0, knee_extension_nm=5.0,
                            knee_flexion_nm=5.0, ankle_plantarflexion_nm=5.0,
                            ankle_dorsiflexion_nm=5.0)
    core = DoubleSupportMpc(mpc.model, weak, PINNED, reference=mpc.reference)
    q = quantise_plans(plans, SETTINGS.rate_hz)
    plan = phase_target(q[0], q[1])
    assert core.prepare(plan, np.concatenate([plan.z0, plan.dz0])).held
    x = np.concatenate([plan.z0, plan.dz0])
    results = [core.solve(plan.t_start_s + k * 0.01, x, plan) for k in range(5)]
    assert core.solves == 5 and core.failures == 5
    assert all(r.held for r in results)
    assert all(r.solver_status.startswith('RTI') for r in results)   # never IPOPT
    assert all(r.iterations <= 1 for r in results)                    # one probe step each


def test_an_interior_point_solutions_multipliers_give_the_active_set(ipopt_instance) -> None:
    """``guess_active`` from IPOPT's multipliers: the warm step then needs no QP solver."""
    from gait_mpc.rti import GUESS_ACTIVE_TOL

    tight, cap, rti = ipopt_instance
    args = cap['args']
    lam = np.asarray(tight._prev['lam_g'])[rti.rows]
    u0 = _controls(tight.ocp, cap['x']) + 0.02
    rti.warm_active_set = False
    reference = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=1, tol=-1.0)
    rti._active[:] = 0
    rti.guess_active(tight._prev['lam_g'])
    held = np.abs(lam) > GUESS_ACTIVE_TOL
    np.testing.assert_array_equal(rti._active != 0, held)
    np.testing.assert_array_equal(rti._active[held], np.sign(lam[held]))
    inequality = ~(args['lbg'][rti.rows] == args['ubg'][rti.rows])
    assert np.count_nonzero(rti._active[inequality]) >= 1   # a guess with inequalities in it
    rti.warm_active_set = True
    calls, warm = rti.qp_calls, rti.warm_steps
    step = rti.solve(u0, args['p'], args['lbg'], args['ubg'], max_steps=1, tol=-1.0)
    assert rti.qp_calls == calls and rti.warm_steps == warm + 1
    np.testing.assert_allclose(step.x, reference.x, atol=1e-5)
