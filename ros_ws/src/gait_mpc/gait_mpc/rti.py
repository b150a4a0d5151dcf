"""Real-time iteration: one Gauss-Newton SQP step per control step (``mpc.solver: rti``).

The cost of ``EndpointOcp`` is a sum of squares ``|r(v, p)|^2`` (``EndpointOcp._residual``),
so ``J' J`` is a positive semi-definite Hessian that needs neither second derivatives nor
regularisation (Gauss-Newton; constraint curvature ignored). The step is taken in the
condensed (single-shooting) form: the unknowns are the scaled joint accelerations
``u = a / ACC_SCALE`` of the ``N`` intervals only (``5 N`` values); the states follow from
them by the NLP's own exact double-integrator updates and the torque states by the inverse
dynamics, so every iterate satisfies the dynamics exactly and only the path constraints
(torques, ranges, clearance) remain as inequalities ``c(u)``. One step from ``u`` solves the
dense QP in ``d``::

    min  1/2 d' (J' J + eps I) d + (J' r)' d      s.t.  lbc - c(u) <= J_c d <= ubc - c(u)

and moves to ``u + d`` (full step, no line search: the iterate is the previous solution
shifted in time, already close). The whole step (QP data, QP, check of the new iterate) is
one CasADi function: the residual and constraint Jacobians come from code compiled to C once
per source hash and cached on disk like ``EndpointOcp._compiled``, the QP is solved by DAQP
(dense dual active set, ``ca.conic(..., 'daqp')``). Measured alternatives (docs/tuning.md,
"Speed"): HPIPM on the sparse stage-wise QP (``N``/``nx``/``nu``/``ng`` options) costs about
0.3 ms per call plus 0.1 ms per interior-point iteration through CasADi's interface, more than
the dense solve of the condensed QP; qpOASES is as fast but multi-threads; OSQP and qrqp are
slower or fail.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import math
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from gait_mpc.ocp import ACC_SCALE, CFLAGS, N_CONSTS, RATE_SCALE, EndpointOcp

__all__ = ['LEVENBERG', 'QP_SOLVERS', 'RtiResult', 'RtiSolver']

QP_SOLVERS: tuple[str, ...] = ('daqp', 'qpoases', 'proxqp')
"""Dense QP solvers a ``RtiSolver`` can use (``daqp``: the default)."""

LEVENBERG = 1e-8
"""``eps`` added to the Gauss-Newton Hessian's diagonal (scaled accelerations)."""


@dataclass(frozen=True)
class RtiResult:
    """The iterate after ``RtiSolver.solve`` and its checked values."""

    x: NDArray[np.float64]
    """Decision vector of the NLP (``OcpLayout``, scaled); its dynamics hold exactly."""
    g: NDArray[np.float64]
    """All constraint rows of ``EndpointOcp`` at ``x``."""
    torques: NDArray[np.float64]
    """Actuated inputs ``[u1, u2, q1, q2, P1]`` per interval at ``x`` (N·m), shape (N, 5)."""
    f: float
    """Cost at ``x``."""
    lam_g: NDArray[np.float64]
    """QP multipliers of the constraint rows (0 on the dynamics rows)."""
    steps: int
    """Gauss-Newton steps taken (QPs solved)."""
    qp_ok: bool
    """Every QP solver call reported success."""
    violation: float
    """Largest constraint violation at ``x`` (as ``solution_quality``; inf if not finite)."""
    finite: bool
    """All values finite."""


def _qp_options(qpsol: str) -> dict[str, Any]:
    opts: dict[str, Any] = {'error_on_fail': False}
    if qpsol == 'qpoases':
        opts['printLevel'] = 'none'
    return opts


class RtiSolver:
    """Gauss-Newton SQP steps on ``ocp``'s NLP in condensed form, a dense QP per step.

    Args:
        ocp: the transcribed problem (its residual, constraints and layout are used).
        qpsol: one of ``QP_SOLVERS``.
        jit: compile the Jacobians to C (cached in ``$GAIT_MPC_CACHE`` or
            ``~/.cache/gait_mpc``, about 15 s of CPU once); CasADi's virtual machine when
            no compiler works.
    """

    def __init__(self, ocp: EndpointOcp, qpsol: str = 'daqp', *, jit: bool = True) -> None:
        if qpsol not in QP_SOLVERS:
            raise ValueError(f'qpsol must be one of {QP_SOLVERS}, got {qpsol!r}')
        self.ocp = ocp
        self.qpsol = qpsol
        lay = ocp.layout
        n = lay.knots
        nu = lay.NUS
        self.rows = np.flatnonzero(ocp._kinds != 'eq')
        """Rows of ``EndpointOcp``'s constraints that stay in the QP (path constraints)."""
        u = ca.SX.sym('u', nu * n)
        p = ca.SX.sym('p', lay.n_p)
        v = self._decision(u, p)
        nlp_x, nlp_p = ocp._nlp['x'], ocp._nlp['p']
        res = ca.Function('residual', [nlp_x, nlp_p], [ocp._residual])(v, p)
        g = ocp.f_g(v, p)
        c = g[self.rows.tolist()]
        jac = ca.Function('rti_jacobians', [u, p],
                          [res, ca.jacobian(res, u), c, ca.jacobian(c, u)])
        check = ca.Function('rti_check', [u, p], [v, g, ocp.f_torques(v, p), ca.sumsqr(res)])
        self.compiled = False
        if jit:
            library = _compiled([jac, check], 'rti-condensed')
            if library is not None:
                jac = ca.external('rti_jacobians', str(library))
                check = ca.external('rti_check', str(library))
                self.compiled = True
        U = ca.MX.sym('u', nu * n)
        P = ca.MX.sym('p', lay.n_p)
        LB = ca.MX.sym('lbc', self.rows.size)
        UB = ca.MX.sym('ubc', self.rows.size)
        r, J, c0, Jc = jac(U, P)
        H = ca.mtimes(J.T, J) + LEVENBERG * ca.MX.eye(nu * n)
        self.qp = ca.conic('rti_qp', qpsol, {'h': H.sparsity(), 'a': Jc.sparsity()},
                           _qp_options(qpsol))
        sol = self.qp(h=H, g=ca.mtimes(J.T, r), a=Jc, lba=LB - c0, uba=UB - c0)
        U1 = U + sol['x']
        v1, g1, tq1, f1 = check(U1, P)
        # one dense output (one conversion per call), split by ``_slices``
        outputs = [U1, v1, g1, ca.vec(tq1.T), f1, sol['lam_a']]
        sizes = np.cumsum([0] + [int(o.numel()) for o in outputs])
        self._slices = [slice(int(a), int(b)) for a, b in itertools.pairwise(sizes)]
        self.f_step = ca.Function('rti_step', [U, P, LB, UB], [ca.vertcat(*outputs)],
                                  ['u', 'p', 'lbc', 'ubc'], ['out'])
        # Evaluated through a buffer bound to these arrays: no argument or result
        # conversion per call (about a third of the call's time).
        self._args = [np.zeros(nu * n), np.zeros(lay.n_p), np.zeros(self.rows.size),
                      np.zeros(self.rows.size)]
        self._out = np.zeros(int(sizes[-1]))
        self._buffer, self._eval = self.f_step.buffer()
        for i, arg in enumerate(self._args):
            self._buffer.set_arg(i, memoryview(arg))
        self._buffer.set_res(0, memoryview(self._out))

    def _decision(self, u: ca.SX, p: ca.SX) -> ca.SX:
        """The NLP's decision vector as a function of the scaled accelerations ``u``.

        Same updates as ``EndpointOcp`` (``z_{k+1} = z_k + h_k dz_k + h_k^2 a_k / 2``,
        ``dz_{k+1} = dz_k + h_k a_k``) from the measured state ``p[:10]``; the torque state
        of knot ``k + 1`` is the torque of interval ``k`` (``EndpointOcp.f_torques``, which
        does not depend on the torque states), that of knot 0 the previous torque.
        """
        lay = self.ocp.layout
        n, nz = lay.knots, lay.NUS
        scale = p[lay.n_p - N_CONSTS + 32:lay.n_p - N_CONSTS + 37]
        sqrt_h = p[20:20 + n]
        w_prev = p[20 + 2 * n:20 + 2 * n + 5]
        z, dz = [p[:nz]], [p[nz:2 * nz]]
        for k in range(n):
            a = ACC_SCALE * u[nz * k:nz * (k + 1)]
            hk = sqrt_h[k] ** 2
            z.append(z[k] + hk * dz[k] + 0.5 * hk ** 2 * a)
            dz.append(dz[k] + hk * a)

        def vector(w_states: list[ca.SX]) -> ca.SX:
            parts: list[ca.SX] = []
            for k in range(n):
                parts += [z[k], dz[k] / RATE_SCALE, w_states[k], u[nz * k:nz * (k + 1)]]
            return ca.vertcat(*parts, z[n], dz[n] / RATE_SCALE, w_states[n])

        w0 = w_prev / scale
        torques = self.ocp.f_torques(vector([w0] * (n + 1)), p)  # (N, 5) N·m
        return vector([w0] + [torques[k, :].T / scale for k in range(n)])

    def solve(self, u0: NDArray[np.float64], p: NDArray[np.float64], lbg: NDArray,
              ubg: NDArray, *, max_steps: int = 1, tol: float = 1e-4) -> RtiResult:
        """Gauss-Newton steps from the scaled accelerations ``u0`` until the constraints hold.

        Args:
            u0: initial accelerations ``a / ACC_SCALE`` (N x 5, interval-major); the states
                are integrated from the measured state in ``p``.
            p: NLP parameter vector (``OcpLayout.params``).
            lbg: lower bounds of all ``EndpointOcp`` constraint rows.
            ubg: upper bounds of the same rows.
            max_steps: steps at most (>= 1; the first is always taken).
            tol: stop once the largest violation is at most this (and the QPs succeeded).

        Raises:
            RuntimeError: a CasADi evaluation failed.
        """
        u = np.asarray(u0, dtype=float).reshape(-1)
        arg_u, arg_p, arg_lb, arg_ub = self._args
        arg_p[:] = p
        arg_lb[:] = lbg[self.rows]
        arg_ub[:] = ubg[self.rows]
        sl = self._slices
        qp_ok = True
        steps = 0
        while True:
            arg_u[:] = u
            self._eval()
            if self._buffer.ret() != 0:
                raise RuntimeError(f'rti_step evaluation failed ({self._buffer.ret()})')
            out = self._out.copy()
            steps += 1
            qp_ok = qp_ok and bool(self._buffer.stats().get('success', False))
            u = out[sl[0]]
            g = out[sl[2]]
            finite = bool(np.all(np.isfinite(out)))
            violation = float(max(np.max(lbg - g, initial=0.0),
                                  np.max(g - ubg, initial=0.0))) if finite else math.inf
            if steps >= max_steps or not finite or (violation <= tol and qp_ok):
                break
        lam_g = np.zeros(lbg.size)
        lam_g[self.rows] = out[sl[5]]
        return RtiResult(x=out[sl[1]], g=g, torques=out[sl[3]].reshape(-1, 5),
                         f=float(out[sl[4]][0]), lam_g=lam_g, steps=steps, qp_ok=qp_ok,
                         violation=violation, finite=finite)


def _compiled(functions: list[ca.Function], tag: str) -> Path | None:
    """``functions`` compiled into one shared library, cached on disk by source hash.

    ``None`` when no C compiler works (the caller keeps the uncompiled functions).
    """
    cache = Path(os.environ.get('GAIT_MPC_CACHE', Path.home() / '.cache' / 'gait_mpc'))
    try:
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=cache) as tmp:
            cg = ca.CodeGenerator('rti.c', {'with_header': False})
            for f in functions:
                cg.add(f)
            # CasADi writes into the working directory: generate in our private one.
            with contextlib.chdir(tmp):
                cg.generate()
            src = Path(tmp) / 'rti.c'
            digest = hashlib.sha256(src.read_bytes() + tag.encode()
                                    + ' '.join(CFLAGS).encode()).hexdigest()[:20]
            library = cache / f'rti_{digest}.so'
            if library.exists():
                return library
            out = Path(tmp) / 'rti.so'
            cc = os.environ.get('CC', 'gcc')
            subprocess.run([cc, *CFLAGS, str(src), '-o', str(out)], check=True,
                           capture_output=True)
            os.replace(out, library)
            return library
    except (OSError, subprocess.CalledProcessError, RuntimeError):
        return None
