"""Time integration of the pinned single-support model under zero-order-hold torques.

``Rk4Integrator``: classical fourth-order Runge-Kutta at a fixed internal step (default 1 kHz)
on the model's ``f_ode`` (``x = [z, dz] -> [dz, f_forward(z, dz, w)]``). One step is a CasADi
function (optionally with per-step outputs such as the swing-ankle height), compiled to C once
per source hash and cached on disk beside the MPC's library (``$GAIT_MPC_CACHE`` or
``~/.cache/gait_mpc``; CasADi's virtual machine when no C compiler works: same arithmetic, same
numbers, slower). A control interval of ``n`` internal steps is ONE call of that step mapped
with ``mapaccum`` over ``n``, evaluated through CasADi's buffer interface straight into numpy
arrays. ``AdaptiveIntegrator``: SciPy's ``DOP853`` with tight tolerances, an independent check
of the fixed-step one (slower). Both return the state at every internal step so that the plant
can look for swing-foot ground penetration between control steps.

``FastFunction`` evaluates any dense CasADi function that way (a few microseconds per call
instead of tens through ``DM`` conversions).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Any, Protocol

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from gait_contract.joints import N_INPUTS, STATE_DIM

__all__ = [
    'CFLAGS',
    'AdaptiveIntegrator',
    'FastFunction',
    'Integrator',
    'Rk4Integrator',
    'compile_function',
    'make_integrator',
]

CFLAGS: tuple[str, ...] = ('-O1', '-fPIC', '-shared')
"""C compiler flags of the compiled step (no ``-ffast-math``, no FMA: the VM's arithmetic)."""

_MAX_PERIODS = 32
"""Interval lengths (numbers of internal steps) whose mapped function is kept per integrator."""

_LOADED: dict[str, ca.Function] = {}
"""Compiled functions loaded in this process, by library path."""


class Integrator(Protocol):
    """Integrates ``x' = f(x, w)`` with ``w`` held constant."""

    def advance(self, x: NDArray[np.float64], w: NDArray[np.float64],
                duration_s: float) -> NDArray[np.float64]:
        """States after every internal step over ``duration_s`` (s), shape (k, 10).

        The last row is the state at the end. ``x``: (10,) ``[z, dz]``; ``w``: (6,) model
        inputs (N·m).
        """

    def advance_outputs(self, x: NDArray[np.float64], w: NDArray[np.float64],
                        duration_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(states (k, 10), outputs (k, m))``: ``advance`` and its ``output`` of every state.

        ``m = 0`` when the integrator has no ``output`` function.
        """


def _ode(model: Any) -> ca.Function:
    f = getattr(model, 'f_ode', None)
    if f is not None:
        return f
    x = ca.SX.sym('x', STATE_DIM)
    w = ca.SX.sym('w', N_INPUTS)
    n = STATE_DIM // 2
    return ca.Function('ode', [x, w], [ca.vertcat(x[n:], model.f_forward(x[:n], x[n:], w))])


def _steps(duration_s: float, rate_hz: float) -> int:
    """Internal steps of an interval: ``ceil(T rate - 1e-9)``, at least 1."""
    return max(1, math.ceil(duration_s * rate_hz - 1e-9))


def _cache_dir() -> Path:
    return Path(os.environ.get('GAIT_MPC_CACHE', Path.home() / '.cache' / 'gait_mpc'))


def compile_function(f: ca.Function, prefix: str) -> ca.Function | None:
    """``f`` compiled to C and loaded (``ca.external``), or ``None`` without a C compiler.

    The library ``<prefix>_<hash>.so`` is cached in ``$GAIT_MPC_CACHE`` (default
    ``~/.cache/gait_mpc``), the hash taken over the generated source, the compiler and
    ``CFLAGS``; code is generated and compiled in a private temporary directory (never the
    working directory) and moved into place atomically, so concurrent processes share it.
    """
    cache = _cache_dir()
    cc = os.environ.get('CC', 'gcc')
    try:
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=cache) as tmp:
            with contextlib.chdir(tmp):
                f.generate(f'{prefix}.c', {'with_header': False})
            src = Path(tmp) / f'{prefix}.c'
            digest = hashlib.sha256(src.read_bytes() + cc.encode()
                                    + ' '.join(CFLAGS).encode()).hexdigest()[:20]
            library = cache / f'{prefix}_{digest}.so'
            loaded = _LOADED.get(str(library))
            if loaded is not None:
                return loaded
            if not library.exists():
                out = Path(tmp) / f'{prefix}.so'
                subprocess.run([cc, *CFLAGS, str(src), '-o', str(out)],
                               check=True, capture_output=True)
                os.replace(out, library)
        loaded = ca.external(f.name(), str(library))
    except (OSError, subprocess.CalledProcessError, RuntimeError):
        return None
    _LOADED[str(library)] = loaded
    return loaded


class FastFunction:
    """A CasADi function called through its buffer interface into preallocated numpy arrays.

    ``call(*args)`` copies each argument (column-major, dense) into a preallocated float64
    array, evaluates, and returns the dense outputs as views of preallocated arrays, each
    shaped ``(columns, rows)``: the transpose of CasADi's (column-major) shape, i.e. one row
    per output column. A sparse output is evaluated into its nonzeros and scattered into its
    dense array (structural zeros stay 0; no densifying wrapper function, which cost as much
    as the Jacobians it wrapped); sparse inputs are densified by a wrapper. The views are
    overwritten by the next call: copy what you keep. Not re-entrant (one caller at a time
    per instance).
    """

    def __init__(self, f: ca.Function) -> None:
        if not all(f.sparsity_in(i).is_dense() for i in range(f.n_in())):
            sym = ca.SX if f.is_a('SXFunction') else ca.MX
            ins = [sym.sym(f'i{i}', f.size1_in(i), f.size2_in(i)) for i in range(f.n_in())]
            f = ca.Function(f.name(), ins, f.call(ins))
        self.function = f
        self._buffer, self._eval = f.buffer()
        self._args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self._args):
            self._buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            self._buffer.set_res(i, memoryview(r))
        dense = [np.zeros(f.numel_out(i)) for i in range(f.n_out())]
        self._scatter: list[tuple[NDArray[np.float64], NDArray[np.intp], NDArray]] = []
        for i in range(f.n_out()):
            sp = f.sparsity_out(i)
            if sp.is_dense():
                dense[i] = self._res[i]
            else:   # column-major position of each nonzero
                rows, cols = (np.asarray(v, dtype=np.intp) for v in sp.get_triplet())
                self._scatter.append((dense[i], cols * sp.size1() + rows, self._res[i]))
        self._out = [d.reshape(f.size2_out(i), f.size1_out(i)) for i, d in enumerate(dense)]

    def call(self, *args: ArrayLike) -> list[NDArray[np.float64]]:
        """Evaluate at ``args`` (one per input, any shape with that many values)."""
        for buf, value in zip(self._args, args, strict=True):
            buf[:] = np.ravel(value, order='F')
        self._eval()
        for dense, where, nonzeros in self._scatter:
            dense[where] = nonzeros
        return self._out


class Rk4Integrator:
    """Fixed-step RK4 at ``internal_rate_hz`` (Hz), one compiled call per interval.

    A control interval of length ``T`` is split into ``ceil(T * rate - 1e-9)`` equal steps
    (exactly ``rate / control rate`` of them when the rates divide).

    Args:
        model: a ``gait_model.BipedModel`` (its ``f_ode``).
        internal_rate_hz: internal step rate (Hz).
        output: optional CasADi function ``x (10) -> y (m)`` evaluated after every internal
            step in the same call (``advance_outputs``), e.g. the swing-ankle height.
        jit: compile the step to C (cached; falls back to the virtual machine).
    """

    def __init__(self, model: Any, internal_rate_hz: float = 1000.0, *,
                 output: ca.Function | None = None, jit: bool = True) -> None:
        self.internal_rate_hz = float(internal_rate_hz)
        f = _ode(model)
        x = ca.SX.sym('x', STATE_DIM)
        w = ca.SX.sym('w', N_INPUTS)
        h = ca.SX.sym('h')
        k1 = f(x, w)
        k2 = f(x + 0.5 * h * k1, w)
        k3 = f(x + 0.5 * h * k2, w)
        k4 = f(x + h * k3, w)
        x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self._step = ca.Function('rk4_step', [x, w, h], [x_next])
        y = output(x_next) if output is not None else ca.SX(0, 1)
        self.n_outputs = int(y.numel())
        kernel = ca.Function('gait_plant_rk4', [x, w, h], [x_next, y])
        compiled = compile_function(kernel, 'plant_rk4') if jit else None
        self.compiled = compiled is not None
        """The step runs as compiled C (else on CasADi's virtual machine)."""
        self._kernel = compiled if compiled is not None else kernel
        self._periods: dict[int, FastFunction] = {}

    def _period(self, n: int) -> FastFunction:
        """``(x0, w, h) -> (X (10 x n), Y (m x n))``: ``n`` steps in one call."""
        fast = self._periods.get(n)
        if fast is None:
            x0 = ca.MX.sym('x0', STATE_DIM)
            w = ca.MX.sym('w', N_INPUTS)
            h = ca.MX.sym('h')
            acc = self._kernel.mapaccum('rk4_steps', n, [0], [0])
            xs, ys = acc(x0, ca.repmat(w, 1, n), ca.repmat(h, 1, n))
            outs = [xs, ys] if self.n_outputs else [xs]
            fast = FastFunction(ca.Function(f'rk4_{n}', [x0, w, h], outs))
            if len(self._periods) >= _MAX_PERIODS:
                self._periods.pop(next(iter(self._periods)))
            self._periods[n] = fast
        return fast

    def advance_outputs(self, x: NDArray[np.float64], w: NDArray[np.float64],
                        duration_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """See ``Integrator.advance_outputs``."""
        n = _steps(duration_s, self.internal_rate_hz)
        res = self._period(n).call(x, w, duration_s / n)
        states = res[0].copy()
        outputs = res[1].copy() if self.n_outputs else np.empty((n, 0))
        return states, outputs

    def advance(self, x: NDArray[np.float64], w: NDArray[np.float64],
                duration_s: float) -> NDArray[np.float64]:
        """See ``Integrator.advance``."""
        n = _steps(duration_s, self.internal_rate_hz)
        return self._period(n).call(x, w, duration_s / n)[0].copy()


class AdaptiveIntegrator:
    """SciPy ``DOP853`` (rtol 1e-10, atol 1e-12), sampled at ``internal_rate_hz``.

    ``output`` as for ``Rk4Integrator`` (evaluated on the samples afterwards).
    """

    def __init__(self, model: Any, internal_rate_hz: float = 1000.0, *,
                 output: ca.Function | None = None) -> None:
        self.internal_rate_hz = float(internal_rate_hz)
        self._f = _ode(model)
        self._output = output

    def advance(self, x: NDArray[np.float64], w: NDArray[np.float64],
                duration_s: float) -> NDArray[np.float64]:
        """See ``Integrator.advance``."""
        n = _steps(duration_s, self.internal_rate_hz)
        wk = np.asarray(w, dtype=float)
        sol = solve_ivp(lambda _t, y: np.asarray(self._f(y, wk)).reshape(-1),
                        (0.0, duration_s), np.asarray(x, dtype=float), method='DOP853',
                        t_eval=np.linspace(duration_s / n, duration_s, n), rtol=1e-10,
                        atol=1e-12)
        return np.asarray(sol.y.T)

    def advance_outputs(self, x: NDArray[np.float64], w: NDArray[np.float64],
                        duration_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """See ``Integrator.advance_outputs``."""
        states = self.advance(x, w, duration_s)
        if self._output is None:
            return states, np.empty((len(states), 0))
        ys = np.asarray(self._output.map(len(states))(states.T))
        return states, ys.T.reshape(len(states), -1)


def make_integrator(model: Any, kind: str, internal_rate_hz: float, *,
                    output: ca.Function | None = None) -> Integrator:
    """``'rk4'`` or ``'adaptive'`` (``ValueError`` otherwise); ``output`` as for both."""
    if kind == 'rk4':
        return Rk4Integrator(model, internal_rate_hz, output=output)
    if kind == 'adaptive':
        return AdaptiveIntegrator(model, internal_rate_hz, output=output)
    raise ValueError(f'unknown integrator {kind!r}')
