"""The heel rocker's largest pitch rate (``model.heel_rocker_max_rate_deg_s``): a short double
support lands flatter instead of rolling faster."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gait_contract.errors import ConfigError
from gait_model.double_support import (
    FOOT_PARAMETERS,
    HEEL_ROCKER_KEY,
    HEEL_ROCKER_RATE_KEY,
    HeelRocker,
    check_heel_rocker_rate,
    heel_rocker,
    heel_rocker_from,
)

H = 1.75
T0 = 0.2


@pytest.mark.parametrize('profile, k', [('quadratic', 2.0), ('smoothstep', 1.5)])
def test_the_rate_limit_bounds_the_roll_and_keeps_long_rolls(profile, k) -> None:
    free = heel_rocker(20.0, H, profile=profile)
    limited = heel_rocker(20.0, H, profile=profile, max_rate_deg_s=300.0)
    w = math.radians(300.0)
    for T in (0.03, 0.05, 0.08, 0.2, 0.4):
        t = np.linspace(T0, T0 + T, 401)
        th, dth, _ = limited.pitch(t, T0, T0 + T)
        th_free, dth_free, _ = free.pitch(t, T0, T0 + T)
        th0 = min(math.radians(20.0), w * T / k)
        assert limited.initial_pitch(T) == pytest.approx(th0)
        assert th[0] == pytest.approx(th0) and th[-1] == 0.0
        assert np.max(np.abs(dth)) <= w * (1 + 1e-9)              # never faster
        if T * w / k >= math.radians(20.0):                       # long enough: unchanged
            assert np.array_equal(th, th_free) and np.array_equal(dth, dth_free)
        else:                                                     # at the limit, flatter
            assert np.max(np.abs(dth)) == pytest.approx(w, rel=1e-2)
            assert np.max(np.abs(dth_free)) > w
    # the offset follows the limited pitch (same foot)
    T = 0.05
    b, db, _ = limited.offset([T0], T0, T0 + T)
    scaled = heel_rocker(math.degrees(w * T / k), H, profile=profile)
    b_ref, db_ref, _ = scaled.offset([T0], T0, T0 + T)
    assert np.allclose(b, b_ref, atol=1e-15) and np.allclose(db, db_ref, atol=1e-12)


def test_no_limit_is_the_default_and_bit_identical() -> None:
    a = heel_rocker(20.0, H, profile='quadratic')
    b = heel_rocker(20.0, H, profile='quadratic', max_rate_deg_s=0.0)
    assert a == b and a.max_rate_rad_s == 0.0
    t = np.linspace(T0, T0 + 0.04, 9)
    for x, y in zip(a.pitch(t, T0, T0 + 0.04), b.pitch(t, T0, T0 + 0.04), strict=True):
        assert np.array_equal(x, y)
    assert a.initial_pitch(0.01) == a.pitch_rad


def test_the_rate_is_read_from_the_parameters_and_checked() -> None:
    params = {**FOOT_PARAMETERS, HEEL_ROCKER_RATE_KEY: 250.0}
    r = heel_rocker_from(params.__getitem__, H)
    assert r.max_rate_rad_s == pytest.approx(math.radians(250.0))
    assert check_heel_rocker_rate(0) == 0.0
    for bad in (-1.0, float('nan'), float('inf'), 'fast', None):
        with pytest.raises(ConfigError, match='heel_rocker_max_rate_deg_s'):
            check_heel_rocker_rate(bad)
        with pytest.raises(ConfigError, match='heel_rocker_max_rate_deg_s'):
            heel_rocker(10.0, H, max_rate_deg_s=bad)
    for bad in (-0.1, float('nan'), float('inf')):
        with pytest.raises(ConfigError, match='heel_rocker_max_rate_deg_s'):
            HeelRocker(0.2, 0.06, 0.07, 'quadratic', bad)


def test_the_nodes_share_the_rate() -> None:
    from gait_mpc.double_support import DoubleSupportSettings
    from gait_mpc.mpc_node import MpcNode
    from gait_plant.plant_node import PlantNode
    from tests.fake_context import Bus, FakeContext

    assert DoubleSupportSettings.PARAMETERS[HEEL_ROCKER_RATE_KEY] == FOOT_PARAMETERS[
        HEEL_ROCKER_RATE_KEY]
    with pytest.raises(ConfigError, match='heel_rocker_max_rate_deg_s'):
        DoubleSupportSettings(heel_rocker_max_rate_deg_s=-5.0)
    ds = {'phases': 'double-support', HEEL_ROCKER_RATE_KEY: 333.0}
    plant = PlantNode(FakeContext(PlantNode, Bus(), ds))
    mpc = MpcNode(FakeContext(MpcNode, Bus(), {**ds, 'mpc.jit': False, 'mpc.knots': 6}))
    assert plant.plant.rocker == mpc.mpc.rocker
    assert plant.plant.rocker.max_rate_rad_s == pytest.approx(math.radians(333.0))
    # the playback's landing plans land the limited roll (the bundled gait's double supports
    # are too short for 20 deg at 300 deg/s)
    from gait_mocap.playback_node import PlaybackNode

    steep = {'phases': 'double-support', HEEL_ROCKER_KEY: 20.0}
    free = PlaybackNode(FakeContext(PlaybackNode, Bus(), steep))
    slow = PlaybackNode(FakeContext(PlaybackNode, Bus(), {**steep, HEEL_ROCKER_RATE_KEY: 300.0}))
    same = PlaybackNode(FakeContext(PlaybackNode, Bus(), {**steep, HEEL_ROCKER_RATE_KEY: 1e4}))
    for a, b, c in zip(free.plans, slow.plans, same.plans, strict=True):
        assert np.max(np.abs(a.dz0 - b.dz0)) > 1e-3
        assert np.array_equal(a.dz0, c.dz0) and np.array_equal(a.dzT, c.dzT)
