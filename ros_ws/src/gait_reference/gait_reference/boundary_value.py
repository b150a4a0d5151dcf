"""Analytic ballistic step: the linearised two-point boundary-value problem (DESIGN section 5).

``B1 z'' + g A z = 0`` (linearisation at the upright posture ``z = 0``). With the generalised
symmetric eigenproblem ``g A R = B1 R Lambda``, ``R^T B1 R = I``, normal coordinates
``x = R^-1 z`` decouple into ``x_i'' + lambda_i x_i = 0``. With ``w_i = sqrt(|lambda_i|)``
and boundary values ``x(0)``, ``x(T)``:

* ``lambda > 0`` (stable): ``x(t) = [x(0) sin(w(T-t)) + x(T) sin(w t)] / sin(w T)``;
* ``lambda < 0`` (unstable): the same with ``sinh``;
* ``lambda = 0``: the straight line.

(The seed's (4.66)/(4.67) put the sines in the wrong places; these are the correct forms.)
Modes are classified by the sign of ``lambda``, never by their index. ``x'(0)`` is the
"impulse" of the ballistic step. A stable mode with ``sin(w T) ~ 0`` is a resonance: no (or no
unique) solution, raised as ``ResonanceError``.

Coordinates: ``z = [psi, alpha1, alpha2, beta1, beta2]`` (rad), order
``gait_contract.joints.COORDINATES``; time in s from the start of the step.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from gait_contract.errors import GaitInputError, ResonanceError

__all__ = ['RESONANCE_TOL', 'BallisticStep', 'NormalModes', 'ballistic_step', 'normal_modes']

RESONANCE_TOL = 1e-3
"""A stable mode with ``|sin(w T)|`` below this is a resonance (amplification > 1000)."""

_ZERO_EIG = 1e-12


@dataclass(frozen=True)
class NormalModes:
    """Normal modes of ``B1 z'' + g A z = 0``.

    Attributes:
        R: (5, 5) mode shapes as columns, ``R^T B1 R = I``, ``R^T g A R = diag(eigenvalues)``.
        eigenvalues: (5,) ascending eigenvalues ``lambda`` of ``B1^-1 g A`` (1/s^2).
        omega: (5,) ``sqrt(|lambda|)`` (rad/s).
        B1: (5, 5) the mass matrix used (kg m^2).
    """

    R: NDArray[np.float64]
    eigenvalues: NDArray[np.float64]
    omega: NDArray[np.float64]
    B1: NDArray[np.float64]

    @property
    def stable(self) -> NDArray[np.bool_]:
        """``lambda > 0`` (oscillating modes)."""
        return self.eigenvalues > _ZERO_EIG * np.abs(self.eigenvalues).max()

    @property
    def unstable(self) -> NDArray[np.bool_]:
        """``lambda < 0`` (diverging modes)."""
        return self.eigenvalues < -_ZERO_EIG * np.abs(self.eigenvalues).max()

    def to_modal(self, z: ArrayLike) -> NDArray[np.float64]:
        """``x = R^-1 z = R^T B1 z``; shape (..., 5)."""
        return np.asarray(z, dtype=float) @ (self.R.T @ self.B1).T

    def from_modal(self, x: ArrayLike) -> NDArray[np.float64]:
        """``z = R x``; shape (..., 5)."""
        return np.asarray(x, dtype=float) @ self.R.T


def _matrix(m: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(m, dtype=float)
    if arr.shape != (5, 5):
        raise GaitInputError(f'{name} must be 5x5, got shape {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise GaitInputError(f'{name} contains NaN or inf')
    return arr


def normal_modes(B1: ArrayLike, A: ArrayLike, g: float = 9.81) -> NormalModes:
    """Solve ``g A R = B1 R Lambda`` with ``R^T B1 R = I`` (scipy.linalg.eigh).

    Args:
        B1: (5, 5) symmetric positive definite mass matrix at ``z = 0`` (kg m^2).
        A: (5, 5) symmetric (diagonal) potential matrix without g (kg m).
        g: gravitational acceleration (m/s^2).
    """
    B1 = _matrix(B1, 'B1')
    A = _matrix(A, 'A')
    try:
        lam, R = scipy.linalg.eigh(g * 0.5 * (A + A.T), 0.5 * (B1 + B1.T))
    except np.linalg.LinAlgError as err:
        raise GaitInputError(f'B1 is not positive definite: {err}') from None
    lam = np.asarray(lam, dtype=float)
    return NormalModes(R=np.asarray(R), eigenvalues=lam, omega=np.sqrt(np.abs(lam)), B1=B1)


def _as_vec(v: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(v, dtype=float).reshape(-1)
    if arr.size != 5:
        raise GaitInputError(f'{name} must have 5 values (rad), got {arr.size}')
    if not np.all(np.isfinite(arr)):
        raise GaitInputError(f'{name} contains NaN or inf: {arr.tolist()}')
    return arr


@dataclass(frozen=True)
class _StepConstants:
    """Per-class mode data of a ``BallisticStep``: stable ``st``, unstable ``un``, ``zero``.

    Index arrays into the modes, their ``omega`` (rad/s), eigenvalues (1/s^2), modal boundary
    values (rad), ``sin(w T)`` (stable) and ``1 - exp(-2 w T)`` (unstable).
    """

    st: NDArray[np.intp]
    st_w: NDArray[np.float64]
    st_lam: NDArray[np.float64]
    st_x0: NDArray[np.float64]
    st_xT: NDArray[np.float64]
    st_den: NDArray[np.float64]
    un: NDArray[np.intp]
    un_w: NDArray[np.float64]
    un_lam: NDArray[np.float64]
    un_x0: NDArray[np.float64]
    un_xT: NDArray[np.float64]
    un_q: NDArray[np.float64]
    zero: NDArray[np.intp]
    zero_x0: NDArray[np.float64]
    zero_xT: NDArray[np.float64]


@dataclass(frozen=True)
class BallisticStep:
    """The ballistic trajectory between two postures in ``duration_s`` seconds.

    Attributes:
        modes: the normal modes used.
        z0: (5,) start posture (rad).
        zT: (5,) end posture (rad).
        duration_s: step duration T (s).
    """

    modes: NormalModes
    z0: NDArray[np.float64]
    zT: NDArray[np.float64]
    duration_s: float

    @functools.cached_property
    def _constants(self) -> _StepConstants:
        """What every evaluation shares (modal boundary values, mode classes), built once."""
        m = self.modes
        T = self.duration_s
        x0 = m.to_modal(self.z0)
        xT = m.to_modal(self.zT)
        st = np.flatnonzero(m.stable)
        un = np.flatnonzero(m.unstable)
        zero = np.setdiff1d(np.arange(5), np.concatenate([st, un]))
        w, lam = m.omega, m.eigenvalues
        return _StepConstants(
            st=st, st_w=w[st], st_lam=lam[st], st_x0=x0[st], st_xT=xT[st],
            st_den=np.array([math.sin(wi * T) for wi in w[st]]),
            un=un, un_w=w[un], un_lam=lam[un], un_x0=x0[un], un_xT=xT[un],
            un_q=np.array([-math.expm1(-2.0 * wi * T) for wi in w[un]]),
            zero=zero, zero_x0=x0[zero], zero_xT=xT[zero])

    def _modal(self, t: NDArray[np.float64], order: int) -> NDArray[np.float64]:
        """``d^order x / dt^order`` at times ``t`` (k,), shape (k, 5).

        The modes of one class are evaluated together (the same elementwise operations as
        one mode at a time, so the values are identical).
        """
        T = self.duration_s
        c = self._constants
        tc = t[:, None]
        s = T - tc
        out = np.empty((t.size, 5))
        if c.st.size:
            w = c.st_w
            if order == 0:
                v = (c.st_x0 * np.sin(w * s) + c.st_xT * np.sin(w * tc)) / c.st_den
            elif order == 1:
                v = w * (-c.st_x0 * np.cos(w * s) + c.st_xT * np.cos(w * tc)) / c.st_den
            else:
                v = -c.st_lam * (c.st_x0 * np.sin(w * s) + c.st_xT * np.sin(w * tc)) / c.st_den
            out[:, c.st] = v
        if c.un.size:
            # sinh(w s)/sinh(w T) etc. in a form that cannot overflow for large w T.
            w, q = c.un_w, c.un_q

            def sh(u: NDArray[np.float64]) -> NDArray[np.float64]:
                return np.exp(w * (u - T)) * (-np.expm1(-2.0 * w * u)) / q

            def ch(u: NDArray[np.float64]) -> NDArray[np.float64]:
                return np.exp(w * (u - T)) * (1.0 + np.exp(-2.0 * w * u)) / q

            if order == 0:
                v = c.un_x0 * sh(s) + c.un_xT * sh(tc)
            elif order == 1:
                v = w * (-c.un_x0 * ch(s) + c.un_xT * ch(tc))
            else:
                v = -c.un_lam * (c.un_x0 * sh(s) + c.un_xT * sh(tc))
            out[:, c.un] = v
        if c.zero.size:  # lambda == 0: uniform motion
            if order == 0:
                v = c.zero_x0 + (c.zero_xT - c.zero_x0) * tc / T
            elif order == 1:
                v = np.broadcast_to((c.zero_xT - c.zero_x0) / T, (t.size, c.zero.size))
            else:
                v = np.zeros((t.size, c.zero.size))
            out[:, c.zero] = v
        return out

    def _eval(self, t: ArrayLike, order: int) -> NDArray[np.float64]:
        tt = np.asarray(t, dtype=float)
        x = self._modal(tt.reshape(-1), order)
        z = self.modes.from_modal(x)
        return z.reshape(5) if tt.ndim == 0 else z

    def evaluate(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posture (rad) and rates (rad/s) at ``t`` (s from the step start).

        Returns shape (5,) each for a scalar ``t``, (k, 5) for an array of k times.
        """
        return self._eval(t, 0), self._eval(t, 1)

    def acceleration(self, t: ArrayLike) -> NDArray[np.float64]:
        """``z''`` (rad/s^2) at ``t``, analytic; shape as in ``evaluate``."""
        return self._eval(t, 2)

    @property
    def dz0(self) -> NDArray[np.float64]:
        """Start rates (rad/s): the "impulse" ``R x'(0)`` of the ballistic step."""
        return self._eval(0.0, 1)

    @property
    def dzT(self) -> NDArray[np.float64]:
        """End rates (rad/s)."""
        return self._eval(self.duration_s, 1)

    @property
    def amplification(self) -> float:
        """``max 1/|sin(w T)|`` over the stable modes (1 = far from any resonance)."""
        st = self.modes.stable
        if not st.any():
            return 1.0
        return float(np.max(1.0 / np.abs(np.sin(self.modes.omega[st] * self.duration_s))))


def ballistic_step(
    B1: ArrayLike,
    A: ArrayLike,
    z0: ArrayLike,
    zT: ArrayLike,
    duration_s: float,
    g: float = 9.81,
    *,
    resonance_tol: float = RESONANCE_TOL,
) -> BallisticStep:
    """The ballistic step from ``z0`` to ``zT`` (rad) in ``duration_s`` (s).

    Raises:
        GaitInputError: non-positive or non-finite duration, bad shapes, NaN postures.
        ResonanceError: a stable mode has ``|sin(w T)| < resonance_tol``.
    """
    try:
        T = float(duration_s)
    except (TypeError, ValueError):
        raise GaitInputError(f'step duration {duration_s!r} is not a number (s)') from None
    if not math.isfinite(T) or T <= 0.0:
        raise GaitInputError(f'step duration {T} s must be positive and finite')
    modes = normal_modes(B1, A, g)
    step = BallisticStep(modes=modes, z0=_as_vec(z0, 'z0'), zT=_as_vec(zT, 'zT'), duration_s=T)
    for i in np.flatnonzero(modes.stable):
        w = modes.omega[i]
        if abs(math.sin(w * T)) < resonance_tol:
            k = max(1, round(w * T / math.pi))
            raise ResonanceError(
                f'step duration {T:.4g} s resonates with mode {i} of the linearised model '
                f'(omega = {w:.4g} rad/s, |sin(omega T)| = {abs(math.sin(w * T)):.2g}; '
                f'resonant durations are multiples of {math.pi / w:.4g} s, here {k})')
    return step
