"""The swing clearance of the double-support MPC: span, step-duration scaling, toe point."""

from __future__ import annotations

import dataclasses

import casadi as ca
import mpc_cases as cases
import numpy as np
import pytest

from gait_contract.errors import ConfigError
from gait_contract.schedule import quantise_plans
from gait_model.config import ModelConfig
from gait_mpc.double_support import (
    CLEARANCE_REFERENCE_STEP_S,
    N_WEIGHTS,
    DoubleSupportMpc,
    DoubleSupportSettings,
    phase_grid,
    swing_toe_drop,
)
from gait_mpc.endpoint_mpc import clearance_profile
from gait_mpc.settings import MpcSettings

CONFIG = ModelConfig()
SETTINGS = MpcSettings(jit=False)


@pytest.fixture(scope='module')
def setup():
    """A controller (not run) and the first quantised plan of the bundled default gait."""
    model = CONFIG.build()
    schedule = cases.default_gait_schedule()
    mpc = DoubleSupportMpc(model, SETTINGS)
    plans = cases.landing_plans_of(schedule, mpc)
    return mpc, quantise_plans(plans, SETTINGS.rate_hz)[0]


def _led(plan, settings: DoubleSupportSettings):
    """The plan as ``solve`` passes it on: the toe contact ends the lead early."""
    t0, toe = plan.t_start_s, plan.t_toe_off_s
    return dataclasses.replace(plan, t_toe_off_s=max(
        t0, toe - settings.toe_off_lead_s - settings.toe_off_lead_fraction * (toe - t0)))


def _low(mpc: DoubleSupportMpc, plan, settings: DoubleSupportSettings, t_s: float):
    """``_ankle_low`` at ``t_s`` with ``settings`` for ``plan`` (already led): (knot times
    (N,), delta (N,), low (N,))."""
    mpc.ds_settings = settings
    mpc.reset()
    h, delta = phase_grid(t_s, plan, SETTINGS.period_s, SETTINGS.knots)
    tau = np.cumsum(h)
    x = np.concatenate([plan.z0, plan.dz0])
    return t_s + tau, delta, mpc._ankle_low(t_s, tau, delta, x, plan)


def _profile(mpc, plan, t, t_from, lift):
    """The clearance profile written out: fractions from ``t_from`` to the step end."""
    s = SETTINGS
    y0 = -s.ground_tolerance_m
    yT = min(0.0, mpc._height(plan.zT)) - s.ground_tolerance_m
    return clearance_profile((t - t_from) / (plan.t_end_s - t_from), y0=y0, yT=yT,
                             height_m=lift, start=s.clearance_start, end=s.clearance_end)


def test_bad_clearance_options() -> None:
    with pytest.raises(ConfigError, match='clearance_span'):
        DoubleSupportSettings(clearance_span='swing')
    for bad in (-1.0, float('nan'), float('inf')):
        with pytest.raises(ConfigError, match='clearance_duration_exponent'):
            DoubleSupportSettings(clearance_duration_exponent=bad)
    assert {'mpc.double_support.clearance_span',
            'mpc.double_support.clearance_duration_exponent'} <= set(
                DoubleSupportSettings.PARAMETERS)


@pytest.mark.parametrize('t_s', [0.0, 0.2, 0.35])
def test_default_profile_runs_from_the_end_of_the_toe_contact(setup, t_s) -> None:
    mpc, plan = setup
    dss = DoubleSupportSettings()
    plan = _led(plan, dss)
    t, delta, low = _low(mpc, plan, dss, t_s)
    t_off = plan.t_toe_off_s   # (the end of the toe contact)
    assert t_off < setup[1].t_toe_off_s
    ss = (delta < 0.5) & (np.arange(len(t)) > 0)   # (knot 1 may be relaxed to the state)
    want = _profile(mpc, plan, t, t_off, dss.clearance_m)
    np.testing.assert_array_equal(low[ss], want[ss])


@pytest.mark.parametrize('t_s', [0.0, 0.3])
def test_step_span_runs_the_profile_over_the_whole_step(setup, t_s) -> None:
    mpc, plan = setup
    dss = DoubleSupportSettings(clearance_span='step')
    plan = _led(plan, dss)
    t, delta, low = _low(mpc, plan, dss, t_s)
    ss = (delta < 0.5) & (np.arange(len(t)) > 0)
    assert ss.sum() >= 5
    want = _profile(mpc, plan, t, plan.t_start_s, dss.clearance_m)
    np.testing.assert_allclose(low[ss], want[ss], rtol=0, atol=1e-15)
    # double support keeps the trailing heel's floor whatever the span
    _, _, low0 = _low(mpc, plan, DoubleSupportSettings(), t_s)
    np.testing.assert_array_equal(low[delta > 0.5], low0[delta > 0.5])


@pytest.mark.parametrize('p', [0.5, 1.0, 2.0])
def test_lift_scales_with_the_step_duration(setup, p) -> None:
    """The lift above the ground line is ``clearance (T_ref / T)^p``, the ground line kept."""
    mpc, plan = setup
    for T in (0.5 * CLEARANCE_REFERENCE_STEP_S, CLEARANCE_REFERENCE_STEP_S,
              1.4 * CLEARANCE_REFERENCE_STEP_S):
        dss0 = DoubleSupportSettings()
        longer = _led(dataclasses.replace(plan, duration_s=T,
                                          t_toe_off_s=plan.t_start_s + 0.3 * T), dss0)
        t, dlt, base = _low(mpc, longer, dss0, 0.1 * T)
        _, _, scaled = _low(mpc, longer, DoubleSupportSettings(
            clearance_duration_exponent=p), 0.1 * T)
        ground = _profile(mpc, longer, t, longer.t_toe_off_s, 0.0)
        keep = (dlt < 0.5) & (np.arange(len(t)) > 0) & (base - ground > 1e-6)
        ratio = (scaled - ground)[keep] / (base - ground)[keep]
        np.testing.assert_allclose(ratio, (CLEARANCE_REFERENCE_STEP_S / T) ** p, rtol=1e-9)
        np.testing.assert_array_equal(scaled[dlt > 0.5], base[dlt > 0.5])


def test_swing_toe_drop_is_the_rotated_foots_toe() -> None:
    """Oracle: rotate the flat foot's toe ``(lf, -ha)`` with the shank and compare heights."""
    lf, ha = 0.21, 0.066
    for beta in np.radians([-70.0, -45.0, -20.0, -10.0, 0.0, 5.0, 20.0]):
        for angle in np.radians([0.0, 10.0, 20.0]):
            g = beta + angle   # the foot's rotation from flat (counter-clockwise = toe up)
            rot = np.array([[np.cos(g), -np.sin(g)], [np.sin(g), np.cos(g)]])
            toe = rot @ np.array([lf, -ha])
            want = min(0.0, toe[1] + ha)
            assert float(swing_toe_drop(beta, lf, ha, angle)) == pytest.approx(want, abs=1e-15)
            sym = swing_toe_drop(ca.SX(beta), lf, ha, angle)
            assert float(ca.evalf(sym)) == pytest.approx(want, abs=1e-15)
    assert float(swing_toe_drop(0.0, lf, ha, 0.0)) == 0.0   # flat foot: no drop
    # a shank inclined backwards drops the toe, more the steeper it is
    drops = swing_toe_drop(np.radians([-60.0, -40.0, -20.0]), lf, ha, 0.0)
    assert np.all(drops < 0) and np.all(np.diff(drops) > 0)


def test_bad_toe_clearance_options() -> None:
    with pytest.raises(ConfigError, match='clearance_point'):
        DoubleSupportSettings(clearance_point='heel')
    for bad in (-45.0, 45.0, float('nan')):
        with pytest.raises(ConfigError, match='swing_foot_angle_deg'):
            DoubleSupportSettings(swing_foot_angle_deg=bad)


def test_toe_clearance_row_bounds_the_toe_in_single_support_only() -> None:
    """The knot's clearance row: ankle height in double support, ankle + toe drop after."""
    model = CONFIG.build()
    dss = DoubleSupportSettings(clearance_point='toe', swing_foot_angle_deg=10.0)
    toe_mpc = DoubleSupportMpc(model, SETTINGS, dss)
    ocp = toe_mpc.ocp
    assert ocp.toe_clearance and not DoubleSupportMpc(model, SETTINGS).ocp.toe_clearance
    n = ocp.layout.knots
    rng = np.random.default_rng(3)
    z = np.tile(np.radians([0.0, 10.0, -10.0, 5.0, -50.0]), (n + 1, 1))
    z += rng.normal(0.0, 0.05, z.shape)
    v = ocp.layout.pack(a=np.zeros((n, 5)), lam=np.zeros(n), P2=np.zeros(n), z=z,
                        dz=np.zeros((n + 1, 5)), w_prev=np.zeros((n + 1, 6)),
                        torque_scale=ocp.torque_scale)
    delta = np.zeros(n)
    delta[:3] = 1.0
    p = ocp.layout.params(x0=np.zeros(10), zT=np.zeros(5), dzT=np.zeros(5),
                          h=np.full(n, 0.03), rate_scale=np.zeros(n), delta=delta,
                          w_prev=np.zeros(6), weights=np.zeros(N_WEIGHTS), mask=np.zeros(5),
                          ref=np.zeros((5, n)), toe=np.array([-0.5, -0.07]))
    g = np.array(ocp.f_g(v, p)).reshape(-1)
    rows = np.flatnonzero(ocp._kinds == 'knot').reshape(n, ocp.N_KNOT_G)[:, 6]
    foot = toe_mpc.ds.foot
    for k in range(n):
        zk = z[k + 1]
        y = float(model.f_swing_ankle(zk)[1])
        drop = 0.0 if delta[k] else float(swing_toe_drop(
            zk[4], foot.length_m, foot.ankle_height_m, np.radians(10.0)))
        assert g[rows[k]] == pytest.approx(y + drop, abs=1e-12)
    assert any(g[rows[k]] < float(model.f_swing_ankle(z[k + 1])[1]) - 0.05
               for k in range(3, n))   # (the shank inclined backwards: the toe is lower)
