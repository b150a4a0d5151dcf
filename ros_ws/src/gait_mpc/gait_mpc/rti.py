"""Real-time iteration: Gauss-Newton SQP steps per control step (``mpc.solver: rti``).

For ``EndpointOcp`` (seed mode) and the double-support ``PhaseOcp`` alike: their cost is a
sum of squares ``|r(v, p)|^2`` (``_residual``), so ``J' J`` is a positive semi-definite
Hessian that needs neither second derivatives nor regularisation (Gauss-Newton; constraint
curvature ignored). The step is taken in the condensed (single-shooting) form: the unknowns
are the scaled controls of the ``N`` intervals only (``ocp.condensed``: accelerations, and in
double support the toe multiplier and the trailing ankle torque); the states follow from
them by the NLP's own exact double-integrator updates and the torque states by the inverse
dynamics, so every iterate satisfies the dynamics exactly and only the path constraints
(torques, ranges, clearance, contact rows) remain as inequalities ``c(u)``. One step from
``u`` solves the dense QP in ``d``::

    min  1/2 d' (J' J + eps I) d + (J' r)' d      s.t.  lbc - c(u) <= J_c d <= ubc - c(u)

and moves to ``u + d`` (the iterate is the previous solution shifted in time, already close;
a step that leaves a row violated and increases the l1 merit function is shortened,
``RtiSolver._backtrack``). The QP is first tried with the last step's active set (a KKT
solve, kept only if primal and dual feasible: ``RtiSolver._warm_step``), else solved by DAQP
(dense dual active set, ``ca.conic(..., 'daqp')``). The residual and constraint Jacobians come
from code compiled to C once per source hash and cached on disk like the NLPs. Measured
alternatives (docs/tuning.md, "Speed"): HPIPM on the sparse stage-wise QP costs about 0.3 ms
per call plus 0.1 ms per interior-point iteration through CasADi's interface, more than the
dense solve of the condensed QP; qpOASES is as fast but multi-threads; OSQP and qrqp are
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
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.linalg.blas import dsyrk
from scipy.linalg.lapack import dposv, dpotrf, dtrtrs

from gait_mpc.ocp import CFLAGS
from gait_plant.integrator import FastFunction

if TYPE_CHECKING:
    from gait_mpc.double_support import PhaseOcp
    from gait_mpc.ocp import EndpointOcp

__all__ = ['LEVENBERG', 'QP_SOLVERS', 'RtiResult', 'RtiSolver']

QP_SOLVERS: tuple[str, ...] = ('daqp', 'qpoases', 'proxqp')
"""Dense QP solvers a ``RtiSolver`` can use (``daqp``: the default)."""

LEVENBERG = 1e-8
"""``eps`` added to the Gauss-Newton Hessian's diagonal (scaled accelerations)."""

BACKTRACK: tuple[float, ...] = (0.5, 0.25, 0.125, 0.0625)
"""Step fractions ``_backtrack`` tries, in order."""

_ACTIVE_TOL = 1e-9
"""Multipliers above this are active rows; the warm step's feasibility tolerance."""
ACTIVE_SET_CORRECTIONS = 10
"""How many times ``RtiSolver._warm_step`` corrects a wrong guess of the active set (adds the
violated rows, drops the rows whose multiplier has the wrong sign) before it hands the QP to
the QP solver; 0 = the last active set or the QP solver. Each correction costs triangular
solves, a QP solver call about 1.4 ms: over the ten shared walks 10 corrections (and releasing
rows held at a bound they no longer have) cut the DAQP calls from 157 to 71 in seed mode and
from 36 to 5 in double support, with the same walks."""
GUESS_ACTIVE_TOL = 1e-3
"""``RtiSolver.guess_active``: smallest multiplier magnitude (scaled rows) of an active row
in an interior-point solution, whose inactive rows keep multipliers of about 1e-6."""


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
        ocp: the transcribed problem: its least-squares residual ``_residual``, constraint
            rows ``f_g`` and their kinds (``'eq'``: the dynamics, eliminated), torques
            ``f_torques``, layout and ``condensed(u, p)`` (the decision vector of its
            controls, ``gait_mpc.ocp.condensed_decision``): ``EndpointOcp`` or the
            double-support ``PhaseOcp``.
        qpsol: one of ``QP_SOLVERS``.
        jit: compile the Jacobians to C (cached in ``$GAIT_MPC_CACHE`` or
            ``~/.cache/gait_mpc``, about 15 s of CPU once); CasADi's virtual machine when
            no compiler works.

    The Jacobian and check functions are built with common-subexpression elimination
    (CasADi's ``cse``): the double-support Jacobians shrink from 230k to 84k instructions,
    compile in half the time and, called once per control tick with the other nodes'
    work in between (cold caches), ran 0.11 instead of 0.36 ms on CMU 08_03; the values
    are bit-identical.
    """

    def __init__(self, ocp: EndpointOcp | PhaseOcp, qpsol: str = 'daqp', *,
                 jit: bool = True) -> None:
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
        v = ocp.condensed(u, p)
        nlp_x, nlp_p = ocp._nlp['x'], ocp._nlp['p']
        res = ca.Function('residual', [nlp_x, nlp_p], [ocp._residual])(v, p)
        g = ocp.f_g(v, p)
        c = g[self.rows.tolist()]
        jac = ca.Function('rti_jacobians', [u, p],
                          [res, ca.jacobian(res, u), c, ca.jacobian(c, u)], {'cse': True})
        torques = ocp.f_torques(v, p)
        self.n_torques = int(torques.shape[1])
        check = ca.Function('rti_check', [u, p], [v, g, torques, ca.sumsqr(res)],
                            {'cse': True})
        self.compiled = False
        if jit:
            library = _compiled([jac, check], f'rti-condensed-{type(ocp).__name__}')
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
        # The same QP data and check, evaluated apart for the warm active-set step.
        self._jac = FastFunction(jac)
        self._check = FastFunction(check)
        self._active = np.zeros(self.rows.size, dtype=np.int8)
        """Working-set guess per QP row: +1 upper bound active, -1 lower, 0 inactive (the
        last step's active set)."""
        self.warm_steps = 0
        """Steps whose QP was solved by the warm active set (``_warm_step``)."""
        self.qp_calls = 0
        """Steps that called the QP solver."""
        self.warm_active_set = True
        """Try the last active set first (``_warm_step``); False: always the QP solver."""
        self.line_search = True
        """Shorten a step that leaves a constraint violated and increases the merit
        function (``_backtrack``); False: full steps only."""
        self.line_searches = 0
        """Steps shortened by ``_backtrack``."""

    def guess_active(self, lam_g: NDArray[np.float64], tol: float = GUESS_ACTIVE_TOL) -> None:
        """Take the working-set guess from a solution's multipliers ``lam_g`` (all rows).

        For a new problem whose last active set belongs to another one (a new step): the
        rows whose multiplier exceeds ``tol`` in magnitude, with its sign (CasADi's: > 0 upper
        bound). An interior-point solution's inactive rows keep small multipliers, hence
        the tolerance; a wrong guess only costs the corrections or the QP solver.
        """
        lam = np.asarray(lam_g, dtype=float).reshape(-1)[self.rows]
        self._active = np.where(np.abs(lam) > tol, np.sign(lam), 0).astype(np.int8)

    def _warm_step(self, u: NDArray[np.float64], p: NDArray[np.float64], lbc: NDArray,
                   ubc: NDArray, equality: NDArray[np.bool_]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The QP's exact solution if the last active set is still the right one, else None.

        Solves the KKT system of the QP with the equality rows and the last step's active
        inequality rows held at their bounds, and accepts the result only if it satisfies
        every other row (primal) and each held inequality's multiplier has its sign (dual):
        then it is the QP's unique optimum (strictly convex), as the QP solver would return
        it. A wrong guess is corrected up to ``ACTIVE_SET_CORRECTIONS`` times (violated rows
        added, wrong-signed ones dropped) before the QP solver gets it. This is the hot
        start of an active-set method: consecutive control steps mostly share their active
        set (measured on the double-support walk of 02_01: 1-4 active rows; the guess held on
        75 of 112 steps), so the dense QP solver runs only on the others.

        Returns ``(step d, multipliers lam_a of the QP rows)`` (CasADi's sign: > 0 upper).
        """
        # (FastFunction gives each output transposed: Jt is J', Jct is Jc')
        r, Jt, c0, Jct = self._jac.call(u, p)
        # H = J'J + LEVENBERG I, its lower triangle only (all that dpotrf reads); Jt.T is
        # J in Fortran order, so BLAS reads the buffer without a copy
        H = dsyrk(1.0, Jt.T, trans=1, lower=1)
        H.flat[::H.shape[0] + 1] += LEVENBERG
        grad = Jt @ r[0]
        Jc = Jct.T
        lo, hi = lbc - c0[0], ubc - c0[0]
        # H = L L' once; every guess of the active set then costs triangular solves and
        # its Schur complement A H^-1 A' (held rows only), not a new KKT system. LAPACK is
        # called directly: scipy.linalg's wrappers cost more than these small solves.
        L, info = dpotrf(H, lower=1)
        if info != 0:
            return None
        y, _ = dtrtrs(L, -grad, lower=1)   # L y = -grad
        active = self._active.copy()
        # a row held at a bound this step does not have (a time-dependent row that is
        # one-sided or free now) cannot be active: released, not a reason to give up
        active[((active < 0) & ~np.isfinite(lo)) | ((active > 0) & ~np.isfinite(hi))] = 0
        for _ in range(1 + ACTIVE_SET_CORRECTIONS):
            held = equality | (active != 0)
            value = np.where(equality | (active < 0), lo, hi)[held]
            if not np.all(np.isfinite(value)):
                return None
            A = Jc[held]
            m = A.shape[0]
            if m > u.size:               # more rows than unknowns: not a vertex to solve
                return None
            if m:
                # KKT [H A'; A 0] [d; mu] = [-grad; value]: with W = L^-1 A',
                # (W'W) mu = W'y - value and L' d = y - W mu.
                W, _ = dtrtrs(L, A.T, lower=1)
                _, mu, info = dposv(W.T @ W, W.T @ y - value, lower=1)
                if info != 0:             # dependent held rows: not a vertex to solve
                    return None
                rhs = y - W @ mu
            else:
                mu, rhs = np.zeros(0), y
            d, _ = dtrtrs(L, rhs, lower=1, trans=1)
            Ad = Jc @ d
            tol = _ACTIVE_TOL * (1.0 + np.abs(Ad))
            free = ~held
            below = free & (Ad < lo - tol)
            above = free & (Ad > hi + tol)
            side = active[held]
            wrong = np.zeros(active.size, dtype=bool)
            wrong[np.flatnonzero(held)] = ((side > 0) & (mu < -_ACTIVE_TOL)) | (
                (side < 0) & (mu > _ACTIVE_TOL))
            if not (below.any() or above.any() or wrong.any()):
                lam = np.zeros(self.rows.size)
                lam[held] = mu
                return d, lam           # primal and dual feasible: the QP's optimum
            # the next guess: the violated rows held at the bound they cross, the rows
            # with a multiplier of the wrong sign released (a primal-dual active-set step)
            active[below] = -1
            active[above] = 1
            active[wrong & ~equality] = 0
        return None

    def _evaluate(self, u: NDArray[np.float64], p: NDArray[np.float64]
                  ) -> tuple[NDArray, NDArray, NDArray, float]:
        """``(v, g, torques (N, n_torques), cost)`` at the controls ``u``."""
        v, g, tq, f = (a.copy() for a in self._check.call(u, p))
        return v[0], g[0], tq.T, float(f[0, 0])

    def _backtrack(self, start: NDArray[np.float64],
                   here: tuple[NDArray, NDArray, NDArray, float], full: NDArray[np.float64],
                   values: tuple[NDArray, NDArray, NDArray, float], lam_a: NDArray,
                   p: NDArray, lbg: NDArray, ubg: NDArray
                   ) -> tuple[NDArray[np.float64], tuple[NDArray, NDArray, NDArray, float]]:
        """The full step ``start -> full`` or a shorter one, by the l1 merit function.

        ``phi(u) = f(u) + rho |violation(u)|_1`` with ``rho = 2 max|lam| + 1`` (an exact
        penalty, Nocedal & Wright 2006, section 18.3): the full step is kept if it does not
        increase ``phi``, else the first of ``BACKTRACK`` fractions of it that decreases it
        (one evaluation each). Run only when the full step leaves a constraint violated:
        a linearisation that overshoots (a torque bound through the contact forces in
        double support) would otherwise make the next Gauss-Newton steps oscillate.
        """
        rho = 2.0 * float(np.max(np.abs(lam_a), initial=0.0)) + 1.0

        def merit(g: NDArray, f: float) -> float:
            return f + rho * float(np.sum(np.maximum(lbg - g, 0.0))
                                   + np.sum(np.maximum(g - ubg, 0.0)))

        phi0 = merit(here[1], here[3])
        if not math.isfinite(phi0) or merit(values[1], values[3]) <= phi0:
            return full, values
        self.line_searches += 1
        d = full - start
        for alpha in BACKTRACK:
            u = start + alpha * d
            trial = self._evaluate(u, p)
            if np.all(np.isfinite(trial[1])) and merit(trial[1], trial[3]) < phi0:
                return u, trial
        return full, values

    def solve(self, u0: NDArray[np.float64], p: NDArray[np.float64], lbg: NDArray,
              ubg: NDArray, *, max_steps: int = 1, tol: float | NDArray = 1e-4,
              step_tol: float = math.inf) -> RtiResult:
        """Gauss-Newton steps from the scaled accelerations ``u0`` until the constraints hold.

        Args:
            u0: initial accelerations ``a / ACC_SCALE`` (N x 5, interval-major); the states
                are integrated from the measured state in ``p``.
            p: NLP parameter vector (``OcpLayout.params``).
            lbg: lower bounds of all ``EndpointOcp`` constraint rows.
            ubg: upper bounds of the same rows.
            max_steps: steps at most (>= 1; the first is always taken).
            tol: stop once no row is violated by more than this (a number, or one per
                row of ``lbg``) and the QPs succeeded ...
            step_tol: ... and the last step changed no control by more than this (max norm,
                scaled units; ``inf`` = the constraints alone decide).

        Raises:
            RuntimeError: a CasADi evaluation failed.
        """
        u = np.asarray(u0, dtype=float).reshape(-1)
        arg_u, arg_p, arg_lb, arg_ub = self._args
        arg_p[:] = p
        arg_lb[:] = lbg[self.rows]
        arg_ub[:] = ubg[self.rows]
        equality = np.isfinite(arg_lb) & (arg_lb == arg_ub)
        sl = self._slices
        qp_ok = True
        steps = 0
        here: tuple[NDArray, NDArray, NDArray, float] | None = None   # values at u
        while True:
            start = u
            warm = (self._warm_step(u, p, arg_lb, arg_ub, equality)
                    if self.warm_active_set and np.all(np.isfinite(u)) else None)
            if warm is not None:
                d, lam_a = warm
                u = u + d
                v, g, torques, f = self._evaluate(u, p)
                self.warm_steps += 1
            else:
                arg_u[:] = u
                self._eval()
                if self._buffer.ret() != 0:
                    raise RuntimeError(f'rti_step evaluation failed ({self._buffer.ret()})')
                out = self._out.copy()
                self.qp_calls += 1
                qp_ok = qp_ok and bool(self._buffer.stats().get('success', False))
                u, v, g, lam_a = out[sl[0]], out[sl[1]], out[sl[2]], out[sl[5]]
                torques = out[sl[3]].reshape(-1, self.n_torques)
                f = float(out[sl[4]][0])
            steps += 1
            finite = bool(np.all(np.isfinite(u)) and np.all(np.isfinite(g))
                          and np.all(np.isfinite(v)))
            if self.line_search and finite and not _within(g, lbg, ubg, tol):
                if here is None:
                    here = self._evaluate(start, p)
                u, (v, g, torques, f) = self._backtrack(start, here, u, (v, g, torques, f),
                                                        lam_a, p, lbg, ubg)
            here = (v, g, torques, f)
            self._active = np.where(np.abs(lam_a) > _ACTIVE_TOL,
                                    np.sign(lam_a), 0).astype(np.int8) if finite else \
                np.zeros_like(self._active)
            self._active[equality] = 0
            violation = _violation(g, lbg, ubg) if finite else math.inf
            small = float(np.max(np.abs(u - start), initial=0.0)) <= step_tol if finite \
                else False
            if steps >= max_steps or not finite or (
                    _within(g, lbg, ubg, tol) and qp_ok and small):
                break
        lam_g = np.zeros(lbg.size)
        lam_g[self.rows] = lam_a
        return RtiResult(x=v, g=g, torques=torques, f=f, lam_g=lam_g, steps=steps,
                         qp_ok=qp_ok, violation=violation, finite=finite)


def _violation(g: NDArray, lbg: NDArray, ubg: NDArray) -> float:
    """Largest violation of ``lbg <= g <= ubg`` (0 if none)."""
    return float(max(np.max(lbg - g, initial=0.0), np.max(g - ubg, initial=0.0)))


def _within(g: NDArray, lbg: NDArray, ubg: NDArray, tol: float | NDArray) -> bool:
    """No row of ``g`` outside ``[lbg, ubg]`` by more than ``tol`` (scalar or per row)."""
    return bool(np.all(lbg - g <= tol) and np.all(g - ubg <= tol))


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
