"""The stance foot's forward slide after the heel strike (``model.heel_slide_m``): the ankle
lands still moving and stops at foot flat, on top of the roll."""

from __future__ import annotations

import numpy as np
import pytest

from gait_contract.errors import ConfigError
from gait_model.double_support import (
    FOOT_PARAMETERS,
    HEEL_SLIDE_KEY,
    HeelRocker,
    check_heel_slide,
    heel_rocker,
    heel_rocker_from,
)

H = 1.75
T0, T = 0.2, 0.06


@pytest.mark.parametrize('profile', ['quadratic', 'smoothstep'])
def test_the_slide_adds_a_decelerating_forward_travel_to_the_roll(profile: str) -> None:
    roll = heel_rocker(10.0, H, profile=profile)
    slid = heel_rocker(10.0, H, profile=profile, slide_m=0.02)
    t = np.linspace(T0, T0 + T, 601)
    b0, db0, ddb0 = roll.offset(t, T0, T0 + T)
    b, db, ddb = slid.offset(t, T0, T0 + T)
    s = (t - T0) / T
    # the difference is the slide alone: horizontal, -d (1 - s)^2, nothing vertical
    assert np.allclose(b[:, 0] - b0[:, 0], -0.02 * (1 - s)**2, atol=1e-15)
    assert np.array_equal(b[:, 1], b0[:, 1]) and np.array_equal(db[:, 1], db0[:, 1])
    # lands 2 cm behind its flat place at 2 d / T forward, stops at foot flat
    assert b[0, 0] - b0[0, 0] == pytest.approx(-0.02)
    assert db[0, 0] - db0[0, 0] == pytest.approx(2 * 0.02 / T)
    assert b[-1, 0] == pytest.approx(0.0, abs=1e-15) and db[-1, 0] == pytest.approx(0.0)
    # its rate and acceleration are the derivatives of its offset (central differences)
    dt = t[1] - t[0]
    fd = np.gradient(b[:, 0] - b0[:, 0], dt)
    assert np.allclose(fd[1:-1], (db[:, 0] - db0[:, 0])[1:-1], atol=1e-9)
    assert np.allclose(ddb[:-1, 0] - ddb0[:-1, 0], -2 * 0.02 / T**2)
    # before the strike and after foot flat nothing moves
    before, _, _ = slid.offset([T0 - 0.01], T0, T0 + T)
    after, dafter, ddafter = slid.offset([T0 + T + 0.01], T0, T0 + T)
    assert before[0, 0] == pytest.approx(roll.offset([T0 - 0.01], T0, T0 + T)[0][0, 0] - 0.02)
    assert np.all(after == 0.0) and np.all(dafter == 0.0) and np.all(ddafter == 0.0)


def test_no_slide_is_bit_identical_and_the_parameter_default_is_3_cm() -> None:
    a = heel_rocker(10.0, H, profile='quadratic')
    b = heel_rocker(10.0, H, profile='quadratic', slide_m=0.0)
    assert a == b and a.slide_m == 0.0 and FOOT_PARAMETERS[HEEL_SLIDE_KEY] == 0.03
    t = np.linspace(T0, T0 + T, 9)
    for x, y in zip(a.offset(t, T0, T0 + T), b.offset(t, T0, T0 + T), strict=True):
        assert np.array_equal(x, y)
    # without a roll there is no slide either (the pinned stance ankle)
    flat = heel_rocker(0.0, H, slide_m=0.03)
    assert not flat.active and np.all(flat.offset(t, T0, T0 + T)[0] == 0.0)


def test_the_slide_is_read_from_the_parameters_and_checked() -> None:
    params = {**FOOT_PARAMETERS, HEEL_SLIDE_KEY: 0.025}
    assert heel_rocker_from(params.__getitem__, H).slide_m == 0.025
    assert check_heel_slide(0) == 0.0
    for bad in (-0.01, 0.1, 0.5, float('nan'), float('inf'), 'far', None):
        with pytest.raises(ConfigError, match='heel_slide_m'):
            check_heel_slide(bad)
        with pytest.raises(ConfigError, match='heel_slide_m'):
            heel_rocker(10.0, H, slide_m=bad)
    with pytest.raises(ConfigError, match='heel_slide_m'):
        HeelRocker(0.2, 0.06, 0.07, 'quadratic', 0.0, -0.02)


def test_the_nodes_share_the_slide_and_the_plans_land_with_it() -> None:
    from gait_mocap.playback_node import PlaybackNode
    from gait_mpc.double_support import DoubleSupportSettings
    from gait_mpc.mpc_node import MpcNode
    from gait_plant.plant_node import PlantNode
    from tests.fake_context import Bus, FakeContext

    assert DoubleSupportSettings.PARAMETERS[HEEL_SLIDE_KEY] == FOOT_PARAMETERS[HEEL_SLIDE_KEY]
    with pytest.raises(ConfigError, match='heel_slide_m'):
        DoubleSupportSettings(heel_slide_m=-0.01)
    ds = {'phases': 'double-support', HEEL_SLIDE_KEY: 0.02}
    plant = PlantNode(FakeContext(PlantNode, Bus(), ds))
    mpc = MpcNode(FakeContext(MpcNode, Bus(), {**ds, 'mpc.jit': False, 'mpc.knots': 6}))
    assert plant.plant.rocker == mpc.mpc.rocker and plant.plant.rocker.slide_m == 0.02
    # the landing plans carry the sliding ankle's rate into the steps' start states
    plain = PlaybackNode(FakeContext(PlaybackNode, Bus(), {'phases': 'double-support',
                                                           HEEL_SLIDE_KEY: 0.0}))
    slid = PlaybackNode(FakeContext(PlaybackNode, Bus(), ds))
    for a, b in zip(plain.plans, slid.plans, strict=True):
        assert np.array_equal(a.z0, b.z0)
        assert np.max(np.abs(a.dz0 - b.dz0)) > 1e-3
