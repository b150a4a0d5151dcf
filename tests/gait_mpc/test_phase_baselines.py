"""The double-support NLP built three ways (ours, plain CasADi + IPOPT, do-mpc): one problem."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gait_mocap.playback import load_schedule
from gait_model.config import ModelConfig
from gait_mpc import phase_baselines as pb
from gait_mpc.baselines import agreement
from gait_mpc.double_support import (
    N_WEIGHTS,
    DoubleSupportMpc,
    DoubleSupportSettings,
    boundary_reference,
    captured_boundary_plans,
    landing_plans,
    simulate_phases,
    torque_bounds6,
)
from gait_mpc.settings import MpcSettings

KNOTS = 6
TIGHT = MpcSettings(knots=KNOTS, jit=False, solver='ipopt', tol=1e-9)
PLAN_TOL_NM = 1e-2
"""Largest planned-torque difference between formulations at TIGHT (measured: 1e-6 when all
three end at 'Solve_Succeeded'; up to 2.5e-3 when one ends at IPOPT's acceptable level)."""
COST_TOL = 1e-6
"""Relative cost difference (measured: under 5e-7)."""


def _walk(settings: MpcSettings):
    """One step of the bundled gait, closed loop, every IPOPT solve recorded."""
    config = ModelConfig()
    params = config.parameters()
    model = config.build()
    _, _, sch = load_schedule(None, steps=1, thigh_length_m=params.La,
                              shin_length_m=params.Lb)
    dss = DoubleSupportSettings(heel_rocker_pitch_deg=0.0)   # the baselines' pinned OCP
    reference = boundary_reference(captured_boundary_plans(sch.plans, sch.fd_stance_rates),
                                   swing_fraction=dss.swing_fraction,
                                   stance_delay=dss.stance_delay)
    mpc = DoubleSupportMpc(model, settings, dss, reference=reference)
    plans = landing_plans(sch.plans, sch.hip_velocity, sch.fd_stance_rates, mpc.ds)
    with pb.record_phase_instances(mpc) as rec:
        run = simulate_phases(plans, model, settings, mpc=mpc)
    return mpc, rec.instances, run


@pytest.fixture(scope='module')
def walk():
    return _walk(TIGHT)


def _pick(instances, contact: bool):
    """A warm-started instance (not a presolve) in double (``contact``) or single support."""
    warm = [i for i in instances if i.solver == 'solver']
    chosen = [i for i in warm if bool(i.contact.any()) == contact]
    return chosen[1] if contact else chosen[len(chosen) // 2]


def test_every_solve_is_recorded_and_decoded(walk):
    mpc, instances, run = walk
    loop = run.loop
    solved = [r for r in loop.results if r.horizon > 0]
    assert len(instances) == len(solved) + 1          # one presolve, then every control step
    assert instances[0].solver == 'presolver' and {i.solver for i in instances[1:]} == {'solver'}
    lo, hi = torque_bounds6(TIGHT)
    for k, inst in enumerate(instances[1:]):
        np.testing.assert_allclose(inst.x, loop.states[k], rtol=1e-14, atol=1e-14)
        assert inst.h.sum() == pytest.approx(loop.plans[0].t_end_s - loop.times_s[k])
        np.testing.assert_array_equal(inst.contact, (inst.delta > 0.5) & (inst.h > 1e-9))
        np.testing.assert_allclose(inst.torque_lo, lo)
        np.testing.assert_allclose(inst.torque_hi, hi)
        np.testing.assert_array_equal(inst.toe, mpc.toe)
    assert instances[1].contact.any() and not instances[-1].contact.any()
    assert instances[1].stance_unilateral
    assert instances[1].weights[5] == DoubleSupportSettings().regularisation


def test_instance_round_trip(walk):
    """Decoded SI data encoded again by the OCP's own methods gives the recorded arguments."""
    mpc, instances, _ = walk
    for inst in (instances[0], _pick(instances, True), _pick(instances, False)):
        again = inst.arguments(mpc.ocp)
        for key, value in inst.args.items():
            np.testing.assert_allclose(again[key], value, rtol=1e-12, atol=1e-12,
                                       err_msg=key)
        redecoded = pb.PhaseInstance.from_arguments(mpc.ocp, again, inst.solver)
        for f in dataclasses.fields(pb.PhaseInstance):
            if f.name not in ('args', 'solver'):
                np.testing.assert_allclose(getattr(redecoded, f.name), getattr(inst, f.name),
                                           rtol=1e-12, atol=1e-12, err_msg=f.name)


def test_replay_of_ours_gives_what_the_mpc_planned(walk):
    mpc, instances, run = walk
    solved = [r for r in run.loop.results if r.horizon > 0]
    ours = pb.PhaseOursSolver(mpc.ocp)
    for k in (0, 5, len(solved) - 3):
        again = ours.solve(instances[k + 1])
        np.testing.assert_allclose(again.torques[:, :5], solved[k].torques_plan, atol=1e-6)


@pytest.fixture(scope='module')
def formulations(walk):
    pytest.importorskip('do_mpc')
    mpc, _, _ = walk
    tol = pb.ipopt_tolerances(mpc.ocp)
    mu = mpc.ds_settings.friction
    return {
        'ours': pb.PhaseOursSolver(mpc.ocp),
        'textbook_mx': pb.PhaseTextbookIpopt(mpc.ds, KNOTS, friction=mu, options=tol),
        'textbook_sx': pb.PhaseTextbookIpopt(mpc.ds, KNOTS, friction=mu, symbolic='SX',
                                             options=tol),
        'do_mpc': pb.PhaseDoMpcBaseline(mpc.ds, KNOTS, mpc.ocp.torque_scale, friction=mu,
                                        options=tol),
    }


def test_three_formulations_are_one_function(walk, formulations):
    """Same cost and the same feasibility at the optimum and at dynamically consistent points
    around and far from it (the NLPs are one function, not just one solution)."""
    mpc, instances, _ = walk
    inst = _pick(instances, True)
    sol = mpc.ocp.solver(**inst.args)
    opt = mpc.ocp.layout.unpack(np.array(sol['x']).ravel(), inst.torque_scale)
    rng = np.random.default_rng(7)
    points = [(opt['a'], opt['lam'], opt['P2']),
              (0.9 * opt['a'], opt['lam'], opt['P2']),          # off the toe constraint
              (opt['a'], -opt['lam'], opt['P2'])]                # the toe pulls
    points += [(rng.normal(0.0, s, (KNOTS, 5)), rng.normal(0.0, 30 * s, KNOTS),
                rng.normal(0.0, 3 * s, KNOTS)) for s in (1, 30)]
    feasible = []
    for a, lam, P2 in points:
        traj = pb.phase_rollout(mpc.ds, inst, a, lam, P2)
        values = {name: f.evaluate(inst, traj) for name, f in formulations.items()}
        cost = values['textbook_mx'][0]
        for name, (c, _) in values.items():
            assert c == pytest.approx(cost, rel=1e-9), name
        # ours and do-mpc bound torques and forces in scaled units, the textbook in N·m, N
        assert values['do_mpc'][1] == pytest.approx(values['ours'][1], rel=1e-6, abs=1e-9)
        assert values['textbook_sx'][1] == pytest.approx(values['textbook_mx'][1], rel=1e-6,
                                                         abs=1e-9)
        flags = {name: v > 1e-6 for name, (_, v) in values.items()}
        assert len(set(flags.values())) == 1, values
        feasible.append(not flags['ours'])
    assert feasible[0] and not any(feasible[1:])  # the check can fail both ways


def test_the_acceleration_cost_is_the_same_term_in_all_three(walk, formulations):
    """``acceleration_weight`` adds ``w sum_k h_k |joint accelerations_k|^2`` to every
    formulation's cost (oracle: the joints' accelerations written out in numpy)."""
    mpc, instances, _ = walk
    inst = _pick(instances, True)
    assert inst.weights.size == N_WEIGHTS
    plan = walk[2].loop.plans[0]
    assert mpc.acceleration_weight(plan) > 0   # the default, scaled by the step duration
    assert inst.weights[6] == pytest.approx(mpc.acceleration_weight(plan), rel=1e-12)
    assert mpc.acceleration_weight(plan) != DoubleSupportSettings().acceleration_weight
    w_acc = 2e-3
    none, heavy = (dataclasses.replace(inst, weights=np.concatenate([inst.weights[:6], [w]]))
                   for w in (0.0, w_acc))
    none, heavy = (dataclasses.replace(i, args=i.arguments(mpc.ocp))     # (ours reads args)
                   for i in (none, heavy))
    rng = np.random.default_rng(3)
    a = rng.normal(0.0, 20.0, (KNOTS, 5))
    traj = pb.phase_rollout(mpc.ds, inst, a, rng.normal(0.0, 30.0, KNOTS),
                            rng.normal(0.0, 3.0, KNOTS))
    hips = a[:, 1:3] - a[:, [0]]
    knees = a[:, 1:3] - a[:, 3:5]
    extra = w_acc * float(np.sum(inst.h * (np.sum(hips ** 2, 1) + np.sum(knees ** 2, 1))))
    assert extra > 1.0
    for name, f in formulations.items():
        plain, heavier = f.evaluate(none, traj)[0], f.evaluate(heavy, traj)[0]
        assert heavier - plain == pytest.approx(extra, rel=1e-9), name


@pytest.mark.parametrize('phase', ['double_support', 'single_support'])
def test_three_formulations_reach_the_same_optimum(walk, formulations, phase):
    _, instances, _ = walk
    inst = _pick(instances, phase == 'double_support')
    answers = {name: f.solve(inst) for name, f in formulations.items()}
    assert all(x.success for x in answers.values()), {k: x.status for k, x in answers.items()}
    ref = answers['ours']
    assert np.abs(ref.torques).max() > 5.0  # a real answer, not all zeros
    if phase == 'double_support':
        assert np.abs(ref.torques[:, 5]).max() > 1.0   # the trailing ankle pushes
    else:
        assert np.all(ref.torques[:, 5] == 0.0)
    for name, x in answers.items():
        d = agreement(x, ref)
        # (the NLP is not convex: a cold start may end in another local optimum; these
        # instances start from the previous solution shifted, as the MPC does)
        assert d['plan_nm'] < PLAN_TOL_NM, (name, d)
        assert x.cost == pytest.approx(ref.cost, rel=COST_TOL), name


def test_binding_torque_bounds_are_the_same_in_all_three():
    """Weak hips: the hip and ankle torque bounds are active in the optimum of all three."""
    pytest.importorskip('do_mpc')
    weak = TIGHT.replace(hip_flexion_nm=15.0, hip_extension_nm=15.0)
    mpc, instances, _ = _walk(weak)
    inst = _pick(instances, True)
    tol = pb.ipopt_tolerances(mpc.ocp)
    mu = mpc.ds_settings.friction
    answers = [pb.PhaseOursSolver(mpc.ocp).solve(inst),
               pb.PhaseTextbookIpopt(mpc.ds, KNOTS, friction=mu, options=tol).solve(inst),
               pb.PhaseDoMpcBaseline(mpc.ds, KNOTS, mpc.ocp.torque_scale, friction=mu,
                                     options=tol).solve(inst)]
    hip = answers[0].torques[:, 2:4]
    assert np.isclose(np.abs(hip), 15.0, atol=1e-3).any()
    for x in answers:
        assert x.success and agreement(x, answers[0])['plan_nm'] < PLAN_TOL_NM
        assert np.abs(x.torques[:, 2:4]).max() <= 15.0 + 1e-4


def test_bad_inputs(walk):
    mpc, instances, _ = walk
    inst = instances[1]
    with pytest.raises(ValueError, match='knots'):
        pb.PhaseTextbookIpopt(mpc.ds, KNOTS + 1, friction=0.8).solve(inst)
    with pytest.raises(ValueError, match='layout'):
        pb.PhaseInstance.from_arguments(mpc.ocp, {**inst.args, 'p': inst.args['p'][:-1]})
    with pytest.raises(ValueError, match='solver'):
        pb.PhaseInstance.from_arguments(mpc.ocp, inst.args, 'fatrop')
    lbg = inst.args['lbg'].copy()
    lbg[mpc.ocp._kinds == 'force'] = 0.0      # toe force bounded in single support too
    with pytest.raises(ValueError, match='pattern'):
        pb.PhaseInstance.from_arguments(mpc.ocp, {**inst.args, 'lbg': lbg})
    flipped = dataclasses.replace(inst, contact=~inst.contact)
    with pytest.raises(ValueError, match='contact'):
        flipped.arguments(mpc.ocp)


def test_recorder_restores_the_solvers(walk):
    mpc, _, _ = walk
    saved = [getattr(mpc.ocp, n) for n in pb.SOLVERS]
    with pb.record_phase_instances(mpc):
        assert mpc.ocp.solver is not saved[0]
    assert all(getattr(mpc.ocp, n) is f for n, f in zip(pb.SOLVERS, saved, strict=True))
    rti = DoubleSupportMpc(mpc.model, TIGHT.replace(solver='sqp_rti'), mpc.ds_settings,
                           ds=mpc.ds)
    with pytest.raises(ValueError, match='ipopt'), pb.record_phase_instances(rti):
        pass


def test_a_rolling_stance_foot_is_refused_by_the_recorder() -> None:
    """The baselines write the pinned-ankle OCP: a heel-rocker MPC is not recorded for them."""
    rolling = DoubleSupportMpc(ModelConfig().build(), TIGHT,
                               DoubleSupportSettings(heel_rocker_pitch_deg=10.0))
    assert rolling.ocp.moving
    with pytest.raises(ValueError, match='rolling stance foot'):
        with pb.record_phase_instances(rolling):
            pass
