"""Analytic ballistic step: exact solution of the linear BVP, modes by sign, resonance."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from gait_contract.errors import GaitInputError, ResonanceError
from gait_model.anthropometry import de_leva_parameters, seed_parameters
from gait_model.dynamics import linearisation
from gait_reference.boundary_value import ballistic_step, normal_modes

G = 9.81
LIN = {name: linearisation(p) for name, p in (
    ('seed', seed_parameters(70, 1.78)), ('de_leva', de_leva_parameters(70, 1.78)))}
Z0 = np.array([0.05, -0.35, 0.30, -0.40, -0.10])   # heel strike-like postures (rad)
ZT = np.array([0.02, 0.30, -0.28, 0.05, -0.45])


@pytest.fixture(params=list(LIN))
def lin(request):
    return LIN[request.param]


def test_modes_normalised_and_classified_by_sign(lin) -> None:
    B1, A = lin
    m = normal_modes(B1, A, G)
    assert np.allclose(m.R.T @ B1 @ m.R, np.eye(5), atol=1e-10)
    assert np.allclose(m.R.T @ (G * A) @ m.R, np.diag(m.eigenvalues), atol=1e-8)
    assert np.all(np.diff(m.eigenvalues) > 0)
    assert m.unstable.sum() == 3 and m.stable.sum() == 2
    assert np.allclose(m.omega, np.sqrt(np.abs(m.eigenvalues)))
    ref = np.sort(np.linalg.eigvals(np.linalg.solve(B1, G * A)).real)
    assert np.allclose(m.eigenvalues, ref, rtol=1e-9)
    z = np.random.default_rng(0).normal(size=(3, 5))
    assert np.allclose(m.from_modal(m.to_modal(z)), z)


def test_classification_does_not_rely_on_index_order() -> None:
    """A system whose positive eigenvalues come first in index order still classifies right."""
    B1 = np.diag([1.0, 2.0, 1.5, 0.5, 3.0])
    A = np.diag([2.0, 3.0, -1.0, -2.0, -4.0])
    m = normal_modes(B1, A, G)
    assert m.stable.sum() == 2 and m.unstable.sum() == 3
    assert np.all(m.eigenvalues[m.stable] > 0) and np.all(m.eigenvalues[m.unstable] < 0)


@pytest.mark.parametrize('T', [0.35, 0.55, 0.62, 1.1])
def test_solution_satisfies_ode_and_boundary_conditions(lin, T) -> None:
    B1, A = lin
    step = ballistic_step(B1, A, Z0, ZT, T, G)
    t = np.linspace(0, T, 301)
    z, dz = step.evaluate(t)
    assert z.shape == (301, 5) and dz.shape == (301, 5)
    ddz = step.acceleration(t)
    scale = np.abs(B1 @ ddz.T).max() + np.abs(G * A @ z.T).max()
    assert np.abs(B1 @ ddz.T + G * A @ z.T).max() / scale < 1e-9
    assert np.allclose(z[0], Z0, atol=1e-12) and np.allclose(z[-1], ZT, atol=1e-12)
    z0, dz0 = step.evaluate(0.0)
    assert z0.shape == (5,) and np.allclose(dz0, step.dz0)
    assert np.allclose(step.evaluate(T)[1], step.dzT)


def test_velocities_and_accelerations_match_finite_differences(lin) -> None:
    B1, A = lin
    step = ballistic_step(B1, A, Z0, ZT, 0.58, G)
    t = np.linspace(0.01, 0.57, 40)
    h = 1e-6
    zp, dzp = step.evaluate(t + h)
    zm, dzm = step.evaluate(t - h)
    _, dz = step.evaluate(t)
    assert np.allclose((zp - zm) / (2 * h), dz, rtol=1e-6, atol=1e-6 * np.abs(dz).max())
    ddz = step.acceleration(t)
    assert np.allclose((dzp - dzm) / (2 * h), ddz, rtol=1e-5, atol=1e-5 * np.abs(ddz).max())
    # Residual of the ODE with finite-difference accelerations (independent of acceleration()).
    hh = 1e-4
    zpp = (step.evaluate(t + hh)[0] - 2 * step.evaluate(t)[0] + step.evaluate(t - hh)[0]) / hh**2
    res = B1 @ zpp.T + G * A @ step.evaluate(t)[0].T
    assert np.abs(res).max() / (np.abs(G * A @ step.evaluate(t)[0].T).max()) < 1e-5


def test_long_steps_do_not_overflow(lin) -> None:
    B1, A = lin
    m = normal_modes(B1, A, G)
    T = 30.0 / m.omega.max() * 30     # omega T ~ 900 for the fastest mode: sinh overflows
    T = float(T)
    while np.min(np.abs(np.sin(m.omega[m.stable] * T))) < 0.1:
        T += 0.01
    step = ballistic_step(B1, A, Z0, ZT, T, G)
    z, dz = step.evaluate(np.linspace(0, T, 50))
    assert np.all(np.isfinite(z)) and np.all(np.isfinite(dz))
    assert np.allclose(z[0], Z0) and np.allclose(z[-1], ZT)


def test_resonance_is_a_clear_error(lin) -> None:
    B1, A = lin
    m = normal_modes(B1, A, G)
    w = m.omega[m.stable][0]
    T = np.pi / w
    with pytest.raises(ResonanceError, match='resonates') as info:
        ballistic_step(B1, A, Z0, ZT, T, G)
    assert '\n' not in str(info.value)
    assert isinstance(info.value, GaitInputError)
    # Slightly off resonance works (large but finite amplification).
    step = ballistic_step(B1, A, Z0, ZT, T * 1.01, G)
    assert 10 < step.amplification < 1e3


@pytest.mark.parametrize('T', [0.0, -0.5, float('nan'), float('inf'), 'x'])
def test_bad_duration(lin, T) -> None:
    B1, A = lin
    with pytest.raises(GaitInputError, match='duration'):
        ballistic_step(B1, A, Z0, ZT, T, G)


def test_bad_postures_and_matrices(lin) -> None:
    B1, A = lin
    with pytest.raises(GaitInputError, match='z0'):
        ballistic_step(B1, A, [np.nan] * 5, ZT, 0.6, G)
    with pytest.raises(GaitInputError, match='zT must have 5'):
        ballistic_step(B1, A, Z0, ZT[:4], 0.6, G)
    with pytest.raises(GaitInputError, match='positive definite'):
        normal_modes(-np.eye(5), A, G)
    with pytest.raises(GaitInputError, match='5x5'):
        normal_modes(np.eye(4), A, G)


def test_matches_direct_matrix_solution(lin) -> None:
    """Cross-check against the state-transition matrix solution (independent algebra)."""
    B1, A = lin
    T = 0.5
    step = ballistic_step(B1, A, Z0, ZT, T, G)
    K = np.linalg.solve(B1, G * A)
    F = np.block([[np.zeros((5, 5)), np.eye(5)], [-K, np.zeros((5, 5))]])
    Phi = scipy.linalg.expm(F * T)
    # z(T) = P11 z0 + P12 dz0  ->  dz0 = P12^-1 (zT - P11 z0)
    dz0 = np.linalg.solve(Phi[:5, 5:], ZT - Phi[:5, :5] @ Z0)
    assert np.allclose(step.dz0, dz0, rtol=1e-6, atol=1e-6 * np.abs(dz0).max())
    for t in (0.1, 0.25, 0.4):
        x = scipy.linalg.expm(F * t) @ np.r_[Z0, dz0]
        z, dz = step.evaluate(t)
        assert np.allclose(z, x[:5], atol=1e-6)
        assert np.allclose(dz, x[5:], atol=1e-5 * np.abs(dz0).max())


def _per_mode(step, t: float, order: int) -> np.ndarray:
    """Oracle: one mode at a time, the closed forms of the module docstring."""
    m, T = step.modes, step.duration_s
    x0, xT = m.to_modal(step.z0), m.to_modal(step.zT)
    out = np.empty(5)
    for i, (lam, w) in enumerate(zip(m.eigenvalues, m.omega, strict=True)):
        if m.stable[i]:
            f = (np.sin, np.cos, np.sin)[order]
            sign = -1 if order == 1 else 1
            v = (x0[i] * f(w * (T - t)) * sign + xT[i] * f(w * t)) / np.sin(w * T)
            v *= (1.0, w, -lam)[order]
        else:
            f = (np.sinh, np.cosh, np.sinh)[order]
            sign = -1 if order == 1 else 1
            v = (x0[i] * f(w * (T - t)) * sign + xT[i] * f(w * t)) / np.sinh(w * T)
            v *= (1.0, w, -lam)[order]
        out[i] = v
    return m.from_modal(out)


def test_modes_evaluated_together_equal_the_per_mode_closed_forms(lin) -> None:
    B1, A = lin
    rng = np.random.default_rng(3)
    step = ballistic_step(B1, A, rng.normal(0, 0.2, 5), rng.normal(0, 0.2, 5), 0.45)
    ts = np.linspace(0.0, 0.45, 7)
    z, dz = step.evaluate(ts)
    acc = step.acceleration(ts)
    for k, t in enumerate(ts):
        for order, got in enumerate((z[k], dz[k], acc[k])):
            np.testing.assert_allclose(got, _per_mode(step, t, order), rtol=1e-9, atol=1e-9)
        z1, dz1 = step.evaluate(t)     # a scalar time (the reference node's per-tick call)
        np.testing.assert_allclose(z1, _per_mode(step, t, 0), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(dz1, _per_mode(step, t, 1), rtol=1e-9, atol=1e-9)
