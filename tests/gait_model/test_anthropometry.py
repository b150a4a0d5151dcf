"""Anthropometry: the seed's Appendix A reproduced, its defects switchable, de Leva default."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gait_contract.errors import GaitInputError
from gait_model.anthropometry import (
    BipedParameters,
    SubjectError,
    de_leva_parameters,
    make_parameters,
    seed_parameters,
)
from gait_model.dynamics import linearisation


def appendix_a(M: float = 70.0, height: float = 178.0) -> tuple[np.ndarray, np.ndarray]:
    """B and A exactly as the seed's MATLAB code computes them (height in cm)."""
    ms = -0.8290 + 0.0077 * M + 0.0073 * height
    mb = -1.5920 + 0.0362 * M + 0.0121 * height
    ma = -2.6490 + 0.1463 * M + 0.0137 * height
    mk = M - 2 * (mb + ma + ms)
    ls = 0.0385 * height / 100
    Lb = 0.2844 * height / 100 - ls
    La = 0.5208 * height / 100 - Lb - ls
    b = Lb - (-6.05 - 0.0390 * M + 0.142 * height) / 100
    a = La - (-2.420 + 0.0380 * M + 0.1350 * height) / 100
    r = 0.7415 * height / 100 - 0.5208 * height / 100
    Kb = mb * b
    Kr = mk * r
    Ka = ma * a + mb * La
    Jab = Kb * La
    Joa = (-1152 + 4.594 * M + 6.815 * height) / 10000 + ma * a**2
    Ja = Joa + mb * La**2
    Jb = (-3690 + 32.020 * M + 19.240 * height) / 10000 + mb * b**2
    J = mk * r**2
    B = np.array([
        [J, La * Kr, 0, Lb * Kr, 0],
        [La * Kr, Ja - 2 * La * Ka + M * La**2, -La * Ka, Jab - La * Kb - Lb * Ka + La * Lb * M,
         -La * Kb],
        [0, -La * Ka, Ja, -Lb * Ka, Jab],
        [Lb * Kr, Jab - La * Kb - Lb * Ka + La * Lb * M, -Lb * Ka, Jb - 2 * Lb * Kb + Lb**2 * M,
         -Lb * Kb],
        [0, -La * Kb, Jab, -Lb * Kb, Jb],
    ])
    A = np.diag([-Kr, Ka - La * M, Ka, Kb - Lb * M, Kb])
    return B, A


def _rel(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(x - ref)) / np.max(np.abs(ref)))


@pytest.mark.parametrize(('mass', 'height'), [(70.0, 1.78), (55.0, 1.62), (95.0, 1.91)])
def test_seed_reproduces_appendix_a(mass: float, height: float) -> None:
    B_ref, A_ref = appendix_a(mass, 100 * height)
    B1, A = linearisation(seed_parameters(mass, height))
    assert _rel(B1, B_ref) < 1e-9
    assert _rel(A, A_ref) < 1e-9
    # Element-wise too (small entries must not hide behind the largest one).
    nz = B_ref != 0
    assert np.all(np.abs(B1[nz] / B_ref[nz] - 1) < 1e-9)
    assert np.all(B1[~nz] == 0)
    assert np.allclose(np.diag(A) / np.diag(A_ref), 1, rtol=0, atol=1e-9)


@pytest.mark.parametrize('factory', [seed_parameters, de_leva_parameters])
@pytest.mark.parametrize(('mass', 'height'), [(70.0, 1.78), (50.0, 1.55), (110.0, 2.0)])
def test_three_unstable_two_stable_modes(factory, mass: float, height: float) -> None:
    p = factory(mass, height)
    B1, A = linearisation(p)
    lam = np.sort(np.linalg.eigvals(np.linalg.solve(B1, 9.81 * A)).real)
    assert (lam < 0).sum() == 3 and (lam > 0).sum() == 2
    assert np.all(np.linalg.eigvalsh(B1) > 0)


def test_defect_1_inertia_regressions_are_swapped() -> None:
    """Seed thigh/shin inertias are the shank/thigh regressions; literature decides which."""
    M, H = 70.0, 178.0
    shank_reg = (-1152 + 4.594 * M + 6.815 * H) / 1e4    # kg m^2 about the COM
    thigh_reg = (-3690 + 32.02 * M + 19.24 * H) / 1e4
    seed = seed_parameters(70, 1.78).segments()
    assert seed['thigh']['inertia_com_kgm2'] == pytest.approx(shank_reg, rel=1e-12)
    assert seed['shin']['inertia_com_kgm2'] == pytest.approx(thigh_reg, rel=1e-12)
    fixed = seed_parameters(70, 1.78, swap_inertia=True).segments()
    assert fixed['thigh']['inertia_com_kgm2'] == pytest.approx(thigh_reg, rel=1e-12)
    assert fixed['shin']['inertia_com_kgm2'] == pytest.approx(shank_reg, rel=1e-12)
    # de Leva (1996) male: thigh 14.16 % M, length 0.4222/1.741 H, r_gyr 0.329;
    # shank 4.33 % M, 0.4340/1.741 H, r_gyr 0.249 (about the medio-lateral axis).
    s = 1.78 / 1.741
    thigh_lit = 0.1416 * M * (0.329 * 0.4222 * s) ** 2
    shank_lit = 0.0433 * M * (0.249 * 0.4340 * s) ** 2
    assert abs(thigh_reg / thigh_lit - 1) < 0.05     # the -3690 regression is the thigh's
    assert abs(shank_reg / shank_lit - 1) < 0.10     # the -1152 regression is the shank's
    assert seed['thigh']['inertia_com_kgm2'] < 0.3 * thigh_lit   # the seed's thigh is far off


def test_defect_2_total_mass_in_dynamics() -> None:
    seed = seed_parameters(70, 1.78)
    assert seed.M == 70.0
    assert seed.modelled_mass_kg < 70.0
    assert seed.hip_point_mass_kg == pytest.approx(70.0 - seed.modelled_mass_kg)
    fixed = seed_parameters(70, 1.78, total_mass_in_dynamics=False)
    assert fixed.M == pytest.approx(fixed.modelled_mass_kg, rel=1e-15)
    assert fixed.hip_point_mass_kg == pytest.approx(0.0, abs=1e-12)


def test_defect_3_foot_mass() -> None:
    M, H = 70.0, 178.0
    ms = -0.829 + 0.0077 * M + 0.0073 * H
    seed = seed_parameters(70, 1.78)
    assert seed.body_mass_kg - seed.modelled_mass_kg == pytest.approx(2 * ms, rel=1e-12)
    kept = seed_parameters(70, 1.78, drop_foot_mass=False, total_mass_in_dynamics=False)
    assert kept.modelled_mass_kg == pytest.approx(70.0, rel=1e-12)
    assert kept.mb == pytest.approx(seed.mb + ms)
    # Foot at the ankle: the shin COM moves towards the ankle, its inertia grows by ms Lb^2.
    assert seed.b < kept.b < kept.Lb
    assert kept.Jb == pytest.approx(seed.Jb + ms * seed.Lb**2)
    assert kept.Kb == pytest.approx(seed.Kb + ms * seed.Lb)


def test_de_leva_default() -> None:
    p = make_parameters('de_leva', 70, 1.78)
    assert p.name == 'de_leva'
    assert make_parameters('default', 70, 1.78) == p
    assert p.M == pytest.approx(70.0) and p.modelled_mass_kg == pytest.approx(70.0)
    assert p.hip_point_mass_kg == pytest.approx(0.0, abs=1e-12)
    assert p.ma == pytest.approx(0.1416 * 70)
    assert p.mb == pytest.approx((0.0433 + 0.0137) * 70)
    assert p.La == pytest.approx(0.4222 * 1.78 / 1.741)
    assert 0.35 < p.a / p.La < 0.45
    assert 0.5 < p.b / p.Lb < 0.65          # shank COM at 44.6 % plus the foot at the ankle
    assert 0.4 < p.r / p.trunk_length_m < 0.65
    for seg in p.segments().values():
        assert seg['inertia_com_kgm2'] > 0
        assert seg['inertia_kgm2'] > seg['mass_kg'] * seg['com_m'] ** 2
    # Proportions scale: twice the mass doubles masses and inertias, lengths unchanged.
    q = de_leva_parameters(140, 1.78)
    assert q.La == p.La and q.J == pytest.approx(2 * p.J) and q.Jb == pytest.approx(2 * p.Jb)


def test_segments_json_shape() -> None:
    seg = seed_parameters(70, 1.78).segments()
    assert set(seg) == {'trunk', 'thigh', 'shin'}
    for entry in seg.values():
        for key in ('mass_kg', 'length_m', 'com_m', 'inertia_kgm2', 'inertia_about'):
            assert key in entry
    assert seg['shin']['inertia_about'] == 'knee'
    d = seed_parameters(70, 1.78).as_dict()
    assert d['E'] == pytest.approx(seed_parameters(70, 1.78).E)


def test_constants_match_design_definitions() -> None:
    p = de_leva_parameters(72, 1.8)
    assert p.Kr == pytest.approx(p.mk * p.r)
    assert p.Ka == pytest.approx(p.ma * p.a + p.mb * p.La)
    assert p.Kb == pytest.approx(p.mb * p.b)
    assert p.Ja == pytest.approx(p.Ja0 + p.mb * p.La**2)
    assert p.Jab == pytest.approx(p.Kb * p.La)
    assert p.E == pytest.approx(p.Jab - p.La * p.Kb - p.Lb * p.Ka + p.La * p.Lb * p.M)


def test_length_override_rescales_consistently() -> None:
    p = make_parameters('de_leva', 70, 1.78)
    q = make_parameters('de_leva', 70, 1.78, thigh_length_m=0.40, shin_length_m=0.47)
    assert q.La == 0.40 and q.Lb == 0.47
    assert q.a / q.La == pytest.approx(p.a / p.La)
    assert q.b / q.Lb == pytest.approx(p.b / p.Lb)
    assert q.Ja0 == pytest.approx(p.Ja0 * (0.40 / p.La) ** 2)
    assert q.Jb == pytest.approx(p.Jb * (0.47 / p.Lb) ** 2)
    assert q.ma == p.ma and q.mk == p.mk and q.J == p.J
    assert make_parameters('seed', 70, 1.78, thigh_length_m=0.0) == seed_parameters(70, 1.78)


@pytest.mark.parametrize(('mass', 'height', 'words'), [
    (float('nan'), 1.78, ['body mass', 'nan', 'kg']),
    (70.0, float('inf'), ['height', 'inf', 'm']),
    (-70.0, 1.78, ['body mass', '-70', 'kg']),
    (0.0, 1.78, ['body mass', '0', 'kg']),
    (70.0, 0.0, ['height', '0', 'm']),
    (500.0, 1.78, ['body mass', '500', 'kg']),
    (10.0, 1.78, ['body mass', '10', 'kg']),
    (70.0, 178.0, ['height', '178', 'm', 'cm']),
    (70.0, 0.5, ['height', '0.5', 'm']),
    ('heavy', 1.78, ['body mass', 'heavy']),
])
@pytest.mark.parametrize('parameter_set', ['seed', 'de_leva'])
def test_bad_subject_is_one_line_input_error(mass, height, words, parameter_set) -> None:
    with pytest.raises(GaitInputError) as info:
        make_parameters(parameter_set, mass, height)
    msg = str(info.value)
    assert '\n' not in msg
    for word in words:
        assert word in msg
    assert isinstance(info.value, SubjectError)


@pytest.mark.parametrize('kwargs', [
    {'thigh_length_m': -0.4}, {'shin_length_m': float('nan')}, {'thigh_length_m': 4.0},
])
def test_bad_length_override(kwargs) -> None:
    with pytest.raises(SubjectError, match='length'):
        make_parameters('de_leva', 70, 1.78, **kwargs)


def test_unknown_parameter_set() -> None:
    with pytest.raises(SubjectError, match="unknown parameter set 'winter'"):
        make_parameters('winter', 70, 1.78)


def test_regression_that_breaks_down_is_reported() -> None:
    # check() must catch any non-physical parameter instead of letting NaNs through.
    p = BipedParameters(
        name='bad', body_mass_kg=70, height_m=1.78, mk=40, ma=10, mb=3, La=0.4, Lb=0.4,
        r=0.3, a=0.2, b=0.2, J=1.0, Ja0=0.1, Jb=0.2, M=70, trunk_length_m=0.6)
    with pytest.raises(SubjectError, match='negative trunk moment of inertia'):
        p.check()
    # A small subject: the seed's (shank) inertia regression used for the thigh goes negative.
    with pytest.raises(SubjectError, match='negative thigh moment of inertia') as info:
        seed_parameters(20, 1.0)
    assert '20 kg' in str(info.value)
    assert math.isfinite(de_leva_parameters(20, 1.0).Ja0)


def test_shin_com_reading() -> None:
    """The seed puts the shin COM 62 % below the knee; read from the knee it is 38 %."""
    seed = seed_parameters(70, 1.78)
    reg = (-6.05 - 0.0390 * 70 + 0.142 * 178) / 100
    assert seed.b == pytest.approx(seed.Lb - reg)
    assert seed.b / seed.Lb > 0.6
    fixed = seed_parameters(70, 1.78, shin_com_from_knee=True)
    assert fixed.b == pytest.approx(reg)
    assert 0.35 < fixed.b / fixed.Lb < 0.47      # de Leva: 0.4459 (KJC-LMAL)
    assert fixed.name == 'seed+shin_com_from_knee'
