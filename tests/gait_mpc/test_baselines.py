"""The OCP built three ways (ours, plain CasADi + IPOPT, do-mpc) solves to the same torques."""

from __future__ import annotations

import numpy as np
import pytest

from gait_mocap.playback import load_schedule
from gait_model.config import ModelConfig
from gait_mpc import baselines as bl
from gait_mpc.endpoint_mpc import EndpointMpc
from gait_mpc.settings import MpcSettings

KNOTS = 6
# The bundled gait's first step holds the stance ankle at the default 50 N·m dorsiflexion
# bound for most of the step, and there the NLP has several local optima (costs within 2 %):
# the bound is widened so that only the cases below decide which bounds are active.
TIGHT = MpcSettings(knots=KNOTS, jit=False, solver='ipopt', tol=1e-9, max_iter=200,
                    ankle_dorsiflexion_nm=180.0)


@pytest.fixture(scope='module')
def case():
    config = ModelConfig()
    params = config.parameters()
    model = config.build()
    _, _, schedule = load_schedule('', steps=1, thigh_length_m=params.La,
                                   shin_length_m=params.Lb)
    return model, schedule.plans[0]


def _record(model, plan, settings, t_offset=0.0):
    mpc = EndpointMpc(model, settings)
    x = np.concatenate([plan.z0, plan.dz0])
    with bl.record_instances(mpc) as rec:
        result = mpc.solve(plan.t_start_s + t_offset, x, plan)
    assert len(rec.instances) == 1
    return mpc, rec.instances[0], result, x


def test_instance_decodes_what_the_mpc_passed(case):
    model, plan = case
    mpc, inst, result, x = _record(model, plan, TIGHT)
    np.testing.assert_allclose(inst.x, x, atol=1e-12)
    np.testing.assert_allclose(inst.zT, plan.zT)
    assert inst.h.shape == (KNOTS,) and inst.h.sum() == pytest.approx(plan.duration_s)
    assert inst.h[0] == pytest.approx(TIGHT.period_s)
    lo, hi = TIGHT.torque_bounds()
    np.testing.assert_allclose(inst.torque_lo, lo)
    np.testing.assert_allclose(inst.torque_hi, hi)
    np.testing.assert_allclose(inst.weights[[0, 2]], [TIGHT.w_effort, TIGHT.w_terminal_angle])
    # the replay of ours gives what the MPC itself planned
    again = bl.OursSolver(mpc.ocp).solve(inst)
    np.testing.assert_allclose(again.torques, result.torques_plan, atol=1e-6)


def test_recorder_restores_the_solvers(case):
    model, _ = case
    mpc = EndpointMpc(model, TIGHT)
    cold, warm = mpc.ocp.solver, mpc.ocp.warm_solver
    with bl.record_instances(mpc):
        assert mpc.ocp.solver is not cold
    assert mpc.ocp.solver is cold and mpc.ocp.warm_solver is warm


@pytest.fixture(scope='module')
def formulations(case):
    pytest.importorskip('do_mpc')
    model, _ = case
    mpc = EndpointMpc(model, TIGHT)
    return mpc, {
        'ours': bl.OursSolver(mpc.ocp),
        'textbook_mx': bl.TextbookIpopt(model, KNOTS),
        'textbook_sx': bl.TextbookIpopt(model, KNOTS, symbolic='SX'),
        'do_mpc': bl.DoMpcBaseline(model, KNOTS, mpc.ocp.torque_scale),
    }


def test_three_formulations_are_one_function(case, formulations):
    """Same cost and the same feasibility at the optimum and at dynamically consistent points
    around and far from it (the NLPs are one function, not just one solution)."""
    model, plan = case
    mpc, forms = formulations
    x = np.concatenate([plan.z0, plan.dz0])
    with bl.record_instances(mpc) as rec:
        mpc.solve(plan.t_start_s + 0.05, x, plan)
    inst = rec.instances[0]
    sol = mpc.ocp.solver(**inst.args)
    a_opt = mpc.ocp.layout.unpack(np.array(sol['x']).ravel(), inst.torque_scale)[0]
    rng = np.random.default_rng(11)
    points = [a_opt, 0.9 * a_opt] + [rng.normal(0.0, s, (KNOTS, 5)) for s in (1, 30, 300)]
    feasible = []
    for a in points:
        traj = bl.rollout(model, inst, a)
        values = {name: f.evaluate(inst, traj) for name, f in forms.items()}
        cost, viol = values['textbook_mx']
        for name, (c, _) in values.items():
            assert c == pytest.approx(cost, rel=1e-9), name
        # ours and do-mpc bound torques in units of the strength scale, the textbook in N·m
        assert values['do_mpc'][1] == pytest.approx(values['ours'][1], rel=1e-6, abs=1e-9)
        assert values['textbook_sx'][1] == pytest.approx(viol, rel=1e-6, abs=1e-9)
        flags = {name: v > 1e-6 for name, (_, v) in values.items()}
        assert len(set(flags.values())) == 1, values
        feasible.append(not flags['ours'])
    assert feasible[0] and not any(feasible[1:])  # the check can fail both ways


@pytest.mark.parametrize('bounds', ['nominal', 'binding'])
def test_three_formulations_give_the_same_torques(case, bounds):
    pytest.importorskip('do_mpc')
    model, plan = case
    settings = TIGHT
    if bounds == 'binding':  # weak hips: the torque bounds are active in the optimum
        settings = TIGHT.replace(hip_flexion_nm=15.0, hip_extension_nm=15.0)
    mpc, inst, result, _ = _record(model, plan, settings)
    assert result.success
    answers = {
        'ours': bl.OursSolver(mpc.ocp).solve(inst),
        'textbook_mx': bl.TextbookIpopt(model, KNOTS).solve(inst),
        'textbook_sx': bl.TextbookIpopt(model, KNOTS, symbolic='SX').solve(inst),
        'do_mpc': bl.DoMpcBaseline(model, KNOTS, mpc.ocp.torque_scale).solve(inst),
    }
    ref = answers['textbook_mx']
    assert all(x.success for x in answers.values()), {k: x.status for k, x in answers.items()}
    assert np.abs(ref.torques).max() > 5.0  # a real answer, not all zeros
    for name, x in answers.items():
        d = bl.agreement(x, ref)
        # (the NLP is not convex: if this fails after a change of the defaults, check
        # test_three_formulations_are_one_function first; a cold start may end in another
        # local optimum)
        assert d['plan_nm'] < 1e-3, (name, d)
        assert x.cost == pytest.approx(ref.cost, rel=1e-6), name
    if bounds == 'binding':
        hip = ref.torques[:, 2:4]
        assert np.isclose(np.abs(hip), 15.0, atol=1e-3).any()
        assert np.abs(hip).max() <= 15.0 + 1e-4


def test_rollout_torques_equal_the_inverse_dynamics_knot_by_knot(case):
    model, _ = case
    mpc = EndpointMpc(model, TIGHT.replace(solver='fatrop'))
    rng = np.random.default_rng(1)
    a = rng.uniform(-20, 20, (KNOTS, 5))
    h = rng.uniform(0.01, 0.1, KNOTS)
    x = np.concatenate([rng.uniform(-0.5, 0.5, 5), rng.uniform(-2, 2, 5)])
    _, z, dz, w = mpc.ocp.layout.unpack(mpc._rollout(a, h, x), mpc.ocp.torque_scale)
    for k in range(KNOTS):  # oracle: the double-integrator step and f_inverse per knot
        np.testing.assert_allclose(z[k + 1], z[k] + h[k] * dz[k] + 0.5 * h[k] ** 2 * a[k])
        q = np.array(model.f_inverse(z[k], dz[k], a[k])).reshape(-1)
        np.testing.assert_allclose(w[k + 1], mpc.ocp.cinv @ q, atol=1e-9)


def test_sqp_prototypes_keep_a_converged_solution_and_gauss_newton_converges(case):
    model, plan = case
    mpc, inst, _, _ = _record(model, plan, TIGHT)
    sol = mpc.ocp.solver(**inst.args)
    optimum = np.array(mpc.ocp.f_torques(sol['x'], inst.args['p']))
    at_optimum = {**inst.args, 'x0': np.array(sol['x']).ravel()}
    for solver in (bl.rti_solver(mpc.ocp, 'hpipm'),
                   bl.gauss_newton_solver(mpc.ocp, iterations=1)):
        step = solver(**at_optimum)
        assert np.abs(np.array(mpc.ocp.f_torques(step['x'], inst.args['p'])) - optimum).max() \
            < 1e-2
    # from the MPC's own initial guess, a few Gauss-Newton steps reach the optimum
    gn = bl.gauss_newton_solver(mpc.ocp, iterations=12)(**inst.args)
    guess = np.array(mpc.ocp.f_torques(inst.args['x0'], inst.args['p']))
    reached = np.array(mpc.ocp.f_torques(gn['x'], inst.args['p']))
    assert np.abs(guess - optimum).max() > 10.0
    assert np.abs(reached - optimum).max() < 0.01


def test_textbook_rejects_an_instance_of_another_horizon(case):
    model, plan = case
    _, inst, _, _ = _record(model, plan, TIGHT)
    with pytest.raises(ValueError, match='knots'):
        bl.TextbookIpopt(model, KNOTS + 1).solve(inst)
