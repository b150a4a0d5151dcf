"""The phase MPC with the stance foot rolling on its heel: parameters, rows, wiring."""

from __future__ import annotations

import math

import mpc_cases as cases
import numpy as np
import pytest

from gait_contract.errors import ConfigError
from gait_model.config import ModelConfig
from gait_model.double_support import HEEL_ROCKER_KEY, HEEL_ROCKER_PROFILE_KEY, HEEL_SLIDE_KEY
from gait_mpc.double_support import (
    N_WEIGHTS,
    DoubleSupportMpc,
    DoubleSupportSettings,
    phase_target,
)
from gait_mpc.settings import MpcSettings
from gait_mpc.targets import nominal_start_state

CONFIG = ModelConfig()
SETTINGS = MpcSettings(jit=False, solver='ipopt', solve_budget_s=60.0)


@pytest.fixture(scope='module')
def step():
    model = CONFIG.build()
    schedule = cases.default_gait_schedule()
    mpc = DoubleSupportMpc(model, SETTINGS, cases.pinned_ds())   # (landing at rest)
    plans = cases.landing_plans_of(schedule, mpc)
    target = phase_target(plans[0], plans[1])
    return model, target, nominal_start_state(target, None)


def _capture(mpc):
    """Record the parameters and bounds of every solve."""
    seen = {}
    bounds = mpc.ocp.bounds

    def wrapped(**kw):
        seen['ankle_low'] = np.asarray(kw['ankle_low']).copy()
        seen['bounds'] = bounds(**kw)
        return seen['bounds']

    mpc.ocp.bounds = wrapped
    solver = mpc.ocp.solver

    class Spy:
        def __call__(self, **args):
            seen['p'] = np.asarray(args['p']).copy()
            seen['sol'] = solver(**args)
            return seen['sol']

        def stats(self):
            return solver.stats()

    mpc.ocp.solver = Spy()
    return seen


def test_bad_pitch_is_a_config_error() -> None:
    for bad in (-1.0, 60.0, 90.0, float('nan'), float('inf')):
        with pytest.raises(ConfigError, match='heel_rocker'):
            DoubleSupportSettings(heel_rocker_pitch_deg=bad)
    assert DoubleSupportSettings.PARAMETERS[HEEL_ROCKER_KEY] == 10.0   # (the default rolls)


def test_the_nodes_read_the_pitch_and_reject_a_bad_one() -> None:
    from gait_mpc.mpc_node import MpcNode
    from gait_plant.plant_node import PlantNode
    from tests.fake_context import Bus, FakeContext

    ds = {'phases': 'double-support'}
    fast = {**ds, 'mpc.jit': False, 'mpc.knots': 6}
    plant = PlantNode(FakeContext(PlantNode, Bus(), {**ds, HEEL_ROCKER_KEY: 20.0}))
    assert plant.plant.rocker.pitch_rad == pytest.approx(math.radians(20.0))
    mpc = MpcNode(FakeContext(MpcNode, Bus(), {**fast, HEEL_ROCKER_KEY: 20.0}))
    assert mpc.mpc.rocker.pitch_rad == pytest.approx(math.radians(20.0))
    assert mpc.mpc.ocp.moving
    assert plant.plant.rocker == mpc.mpc.rocker                   # the same foot roll
    for node, over in ((PlantNode, ds), (MpcNode, fast)):
        with pytest.raises(ConfigError, match='heel_rocker'):
            node(FakeContext(node, Bus(), {**over, HEEL_ROCKER_KEY: 65.0}))
    seed = PlantNode(FakeContext(PlantNode, Bus(), {'phases': 'seed', HEEL_ROCKER_KEY: 20.0}))
    assert not hasattr(seed.plant, 'rocker')                      # seed mode ignores it


def test_off_gives_the_parameters_and_bounds_of_the_pinned_ocp(step) -> None:
    model, target, x0 = step
    mpc = DoubleSupportMpc(model, SETTINGS, cases.pinned_ds())
    assert not mpc.ocp.moving and not mpc.rocker.active
    seen = _capture(mpc)
    mpc.solve(target.t_start_s, x0, target)
    lay = mpc.ocp.layout
    p, n = seen['p'], lay.knots
    off = lay.knot_toe_offset
    assert off == 20 + 3 * n + 6 + N_WEIGHTS + 5 + 5 * n + 2           # appended at the end
    assert np.array_equal(p[off - 2:off], mpc.toe)
    knot = p[off:].reshape(n + 1, 6)
    assert np.array_equal(knot[:, :2], np.tile(mpc.toe, (n + 1, 1)))
    assert np.all(knot[:, 2:] == 0.0)
    # the heel floor as before: the step's constant floor in double support
    h = p[20:20 + n]
    delta = p[20 + 2 * n:20 + 3 * n]
    tau = np.cumsum(h)
    plan = mpc._led[1] or target
    low = mpc._ankle_low(target.t_start_s, tau, delta, x0, plan)
    assert np.array_equal(seen['ankle_low'], low)


def test_one_solve_keeps_the_moving_toe_and_the_fictitious_force(step) -> None:
    model, target, x0 = step
    dss = DoubleSupportSettings(heel_rocker_pitch_deg=2.5, heel_rocker_profile='smoothstep',
                                heel_slide_m=0.0)   # (the roll alone)
    mpc = DoubleSupportMpc(model, SETTINGS, dss)
    assert mpc.ocp.moving
    seen = _capture(mpc)
    r = mpc.solve(target.t_start_s, x0, target)
    assert r.success, r.solver_status
    ocp, lay, ds = mpc.ocp, mpc.ocp.layout, mpc.ds
    n = lay.knots
    p = seen['p']
    knot = p[lay.knot_toe_offset:].reshape(n + 1, 6)
    delta = p[20 + 2 * n:20 + 3 * n]
    h = p[20:20 + n]
    n_ds = int(delta.sum())
    assert n_ds >= 1
    # the toe moves in the stance ankle's frame, from the toe point at the strike to flat
    assert np.array_equal(knot[0, :2], mpc.toe)
    b0 = mpc.rocker.offset(target.t_start_s, *mpc._roll)[0][0]
    assert np.allclose(knot[n_ds, :2], mpc.toe + b0)              # flat at the end of the toe
    assert np.linalg.norm(knot[n_ds, :2] - knot[0, :2]) > 0.003          # 4 mm at 2.5 deg
    v = np.asarray(seen['sol']['x']).ravel()
    blocks = lay.unpack(v, ocp.torque_scale)
    torques = np.asarray(ocp.f_torques(v, p))
    for k in range(n_ds):
        z1, dz1 = blocks['z'][k + 1], blocks['dz'][k + 1]
        assert abs(ds.constraint(z1, knot[k + 1, :2])) < 1e-6
        assert abs(float(ds.f_constraint_rate_moving(z1, dz1, knot[k + 1, :2],
                                                     knot[k + 1, 2:4]))) < 1e-6
        # the rows' torques are the moving-frame inverse dynamics with the interval's mean b''
        ddp = (knot[k + 1, 2:4] - knot[k, 2:4]) / h[k]
        assert np.allclose(knot[k, 4:6], ddp)
        w = np.asarray(ds.f_inverse_moving(blocks['z'][k], blocks['dz'][k], blocks['a'][k],
                                           blocks['lam'][k], blocks['P2'][k], knot[k, :2],
                                           ddp)).ravel()
        assert np.allclose(torques[k], w, atol=1e-6)
    # the heel floor follows the toe in double support
    low = seen['ankle_low']
    drift = knot[1:, 1] - mpc.toe[1]
    base = mpc._heel_low
    assert np.allclose(low[1:n_ds], base + drift[1:n_ds])


def test_the_profile_is_read_by_the_nodes_and_checked() -> None:
    from gait_mpc.mpc_node import MpcNode
    from gait_plant.plant_node import PlantNode
    from tests.fake_context import Bus, FakeContext

    assert DoubleSupportSettings.PARAMETERS[HEEL_ROCKER_PROFILE_KEY] == 'quadratic'
    with pytest.raises(ConfigError, match='heel_rocker_profile'):
        DoubleSupportSettings(heel_rocker_profile='linear')
    ds = {'phases': 'double-support', HEEL_ROCKER_KEY: 10.0}
    fast = {**ds, 'mpc.jit': False, 'mpc.knots': 6}
    q = {HEEL_ROCKER_PROFILE_KEY: 'smoothstep'}
    plant = PlantNode(FakeContext(PlantNode, Bus(), {**ds, **q}))
    mpc = MpcNode(FakeContext(MpcNode, Bus(), {**fast, **q}))
    assert plant.plant.rocker.profile == mpc.mpc.rocker.profile == 'smoothstep'
    assert plant.plant.rocker == mpc.mpc.rocker
    assert PlantNode(FakeContext(PlantNode, Bus(), ds)).plant.rocker.profile == 'quadratic'
    for node, over in ((PlantNode, ds), (MpcNode, fast)):
        with pytest.raises(ConfigError, match='heel_rocker_profile'):
            node(FakeContext(node, Bus(), {**over, HEEL_ROCKER_PROFILE_KEY: 'cubic'}))


def test_prepare_projects_the_nominal_start_onto_the_rolling_frame(step) -> None:
    model, target, x0 = step
    smooth = DoubleSupportMpc(model, SETTINGS, DoubleSupportSettings(   # (the roll alone)
        heel_rocker_pitch_deg=5.0, heel_rocker_profile='smoothstep', heel_slide_m=0.0))
    assert smooth.start_ankle_velocity(target) is None      # lands at rest: unchanged
    dss = DoubleSupportSettings(heel_rocker_pitch_deg=5.0, heel_rocker_profile='quadratic',
                                heel_slide_m=0.0)
    mpc = DoubleSupportMpc(model, SETTINGS, dss)
    v0 = mpc.start_ankle_velocity(target)
    t0, toe = target.t_start_s, target.t_toe_off_s
    t_flat = max(t0, toe - dss.toe_off_lead_s - dss.toe_off_lead_fraction * (toe - t0))
    assert np.allclose(v0, mpc.rocker.offset(target.t_start_s, target.t_start_s, t_flat)[1][0])
    assert np.linalg.norm(v0) > 0.1
    ds = mpc.ds
    toe = ds.toe_point(x0[:5])
    # the nominal start (the pinned landing map) is at rest on the toe, not rolling
    assert abs(float(ds.f_constraint_rate(x0[:5], x0[5:], toe))) < 1e-9
    assert abs(float(ds.f_constraint_rate_moving(x0[:5], x0[5:], toe, -v0))) > 1e-3
    r = mpc.prepare(target, x0)
    assert r.success, r.solver_status
    assert mpc.start_projection[target.index] > 0.0
    nominal = mpc._nominal[target.index]
    blocks = mpc.ocp.layout.unpack(nominal['v'], mpc.ocp.torque_scale)
    z0, dz0 = blocks['z'][0], blocks['dz'][0]
    assert np.allclose(z0, x0[:5])
    assert abs(float(ds.f_constraint_rate_moving(z0, dz0, toe, -v0))) < 1e-9
    # the projection is the plant's (kinetic-energy metric)
    assert np.allclose(dz0, ds.project_velocity_moving(x0[:5], x0[5:], toe, -v0), atol=1e-9)


def test_the_playback_lands_its_plans_rolling_with_the_quadratic_profile() -> None:
    from gait_mocap.playback_node import PlaybackNode
    from gait_model.double_support import (
        TOE_OFF_LEAD_FRACTION,
        TOE_OFF_LEAD_FRACTION_KEY,
        TOE_OFF_LEAD_KEY,
        TOE_OFF_LEAD_S,
    )
    from tests.fake_context import Bus, FakeContext

    ds = {'phases': 'double-support', HEEL_ROCKER_KEY: 10.0, HEEL_SLIDE_KEY: 0.0}   # (the roll)
    pinned = PlaybackNode(FakeContext(PlaybackNode, Bus(), {'phases': 'double-support',
                                                            HEEL_ROCKER_KEY: 0.0}))
    smooth = PlaybackNode(FakeContext(PlaybackNode, Bus(),
                                      {**ds, HEEL_ROCKER_PROFILE_KEY: 'smoothstep'}))
    quad = PlaybackNode(FakeContext(PlaybackNode, Bus(),
                                    {**ds, HEEL_ROCKER_PROFILE_KEY: 'quadratic'}))
    assert PlaybackNode.PARAMETERS[TOE_OFF_LEAD_KEY] == TOE_OFF_LEAD_S     # the MPC's too
    assert PlaybackNode.PARAMETERS[TOE_OFF_LEAD_FRACTION_KEY] == TOE_OFF_LEAD_FRACTION
    for a, b, c in zip(pinned.plans, smooth.plans, quad.plans, strict=True):
        assert np.array_equal(a.dz0, b.dz0)                     # smoothstep: at rest
        assert np.max(np.abs(a.dz0 - c.dz0)) > 1e-3             # quadratic: rolling
    with pytest.raises(ConfigError, match='heel_rocker_profile'):
        PlaybackNode(FakeContext(PlaybackNode, Bus(), {**ds, HEEL_ROCKER_PROFILE_KEY: 'x'}))
