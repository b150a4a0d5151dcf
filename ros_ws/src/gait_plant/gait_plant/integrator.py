"""Time integration of the pinned single-support model under zero-order-hold torques.

``Rk4Integrator``: classical fourth-order Runge-Kutta at a fixed internal step (default 1 kHz)
on the model's ``f_ode`` (``x = [z, dz] -> [dz, f_forward(z, dz, w)]``), one CasADi function
per step, built once. ``AdaptiveIntegrator``: SciPy's ``DOP853`` with tight tolerances, an
independent check of the fixed-step one (slower). Both return the state at every internal step
so that the plant can look for swing-foot ground penetration between control steps.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from gait_contract.joints import N_INPUTS, STATE_DIM

__all__ = ['AdaptiveIntegrator', 'Integrator', 'Rk4Integrator', 'make_integrator']


class Integrator(Protocol):
    """Integrates ``x' = f(x, w)`` with ``w`` held constant."""

    def advance(self, x: NDArray[np.float64], w: NDArray[np.float64],
                duration_s: float) -> NDArray[np.float64]:
        """States after every internal step over ``duration_s`` (s), shape (k, 10).

        The last row is the state at the end. ``x``: (10,) ``[z, dz]``; ``w``: (6,) model
        inputs (N·m).
        """


def _ode(model: Any) -> ca.Function:
    f = getattr(model, 'f_ode', None)
    if f is not None:
        return f
    x = ca.SX.sym('x', STATE_DIM)
    w = ca.SX.sym('w', N_INPUTS)
    n = STATE_DIM // 2
    return ca.Function('ode', [x, w], [ca.vertcat(x[n:], model.f_forward(x[:n], x[n:], w))])


class Rk4Integrator:
    """Fixed-step RK4 at ``internal_rate_hz`` (Hz).

    A control interval of length ``T`` is split into ``ceil(T * rate - 1e-9)`` equal steps
    (exactly ``rate / control rate`` of them when the rates divide).
    """

    def __init__(self, model: Any, internal_rate_hz: float = 1000.0) -> None:
        self.internal_rate_hz = float(internal_rate_hz)
        f = _ode(model)
        x = ca.SX.sym('x', STATE_DIM)
        w = ca.SX.sym('w', N_INPUTS)
        h = ca.SX.sym('h')
        k1 = f(x, w)
        k2 = f(x + 0.5 * h * k1, w)
        k3 = f(x + 0.5 * h * k2, w)
        k4 = f(x + h * k3, w)
        self._step = ca.Function('rk4_step', [x, w, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])

    def advance(self, x: NDArray[np.float64], w: NDArray[np.float64],
                duration_s: float) -> NDArray[np.float64]:
        """See ``Integrator.advance``."""
        n = max(1, math.ceil(duration_s * self.internal_rate_hz - 1e-9))
        h = duration_s / n
        out = np.empty((n, STATE_DIM))
        xk = np.asarray(x, dtype=float)
        wk = np.asarray(w, dtype=float)
        for i in range(n):
            xk = np.asarray(self._step(xk, wk, h)).reshape(-1)
            out[i] = xk
        return out


class AdaptiveIntegrator:
    """SciPy ``DOP853`` (rtol 1e-10, atol 1e-12), sampled at ``internal_rate_hz``."""

    def __init__(self, model: Any, internal_rate_hz: float = 1000.0) -> None:
        self.internal_rate_hz = float(internal_rate_hz)
        self._f = _ode(model)

    def advance(self, x: NDArray[np.float64], w: NDArray[np.float64],
                duration_s: float) -> NDArray[np.float64]:
        """See ``Integrator.advance``."""
        n = max(1, math.ceil(duration_s * self.internal_rate_hz - 1e-9))
        wk = np.asarray(w, dtype=float)
        sol = solve_ivp(lambda _t, y: np.asarray(self._f(y, wk)).reshape(-1),
                        (0.0, duration_s), np.asarray(x, dtype=float), method='DOP853',
                        t_eval=np.linspace(duration_s / n, duration_s, n), rtol=1e-10,
                        atol=1e-12)
        return np.asarray(sol.y.T)


def make_integrator(model: Any, kind: str, internal_rate_hz: float) -> Integrator:
    """``'rk4'`` or ``'adaptive'`` (``ValueError`` otherwise)."""
    if kind == 'rk4':
        return Rk4Integrator(model, internal_rate_hz)
    if kind == 'adaptive':
        return AdaptiveIntegrator(model, internal_rate_hz)
    raise ValueError(f'unknown integrator {kind!r}')
