"""The double-support MPC's NLP built three ways, for a side-by-side like ``baselines``.

``gait_mpc.double_support.PhaseOcp`` (ours) is one parametric NLP over the rest of a step:
inverse-dynamics multiple shooting on ``N`` intervals (accelerations piecewise constant, exact
double-integrator updates), in a double-support interval (phase flag ``delta_k = 1``) the toe
multiplier ``lam_k`` and the trailing-ankle torque ``P2_k`` as decisions, the six torques
``w_k = [C5^-1 (B a + h - delta (G' lam + Cds[:, P2] P2)), delta P2]``, the toe constraint
and its rate at the double-support knots, the toe reaction compressive inside its friction
cone, the stance-ankle reaction ``R1 = M (a_com + g) - delta F`` likewise, torque bounds,
knee/hip range, the trailing heel floor and the swing-ankle clearance; cost: effort, torque
rate, terminal angle and rate, boundary-reference tracking and the small regularisation of the
unused ``lam``, ``P2`` in single support (``docs/double_support.md``). This module states the
*same* problem twice more:

* ``PhaseTextbookIpopt``: plain CasADi ``nlpsol`` with IPOPT, written the textbook way (one
  symbol per stage ``z_k, dz_k, a_k, lam_k, P2_k``, physical units, no scaling, no code
  generation), with the model's own functions: the closed-chain ``DoubleSupportModel``'s
  ``f_inverse`` (torques given ``lam`` and ``P2``), ``f_toe_force``, ``f_stance_force``,
  ``f_constraint``, ``f_constraint_rate`` and the biped's ``f_swing_ankle``;
* ``PhaseDoMpcBaseline``: do-mpc (``do_mpc.controller.MPC``) on a ``'discrete'`` model whose
  update is the same double integrator, the six torques of the previous interval carried as a
  state (as ours does), the interval lengths, rate weights, phase flags, contact flags,
  reference and heel/clearance floor as time-varying parameters (do-mpc's ``_tvp``), do-mpc's
  variable scaling set to ours (rates / 3 rad/s, torques / strength, accelerations /
  30 rad/s^2, ``lam`` / 300 N, ``P2`` / its strength).

What is matched exactly: the model (the subject's functions; ours uses a structured form of
``f_inverse``, equal to 1e-9), horizon, grid and phase pattern (``h_k``, ``delta_k`` are
parameters of all three), toe point, friction coefficient, cost (term by term, same weights),
bounds, discretisation, the first state, the initial guess of every solve and IPOPT's stopping
tolerances (``tol``, ``acceptable_tol``, ``acceptable_iter``, ``max_iter`` of ours: see
``ipopt_tolerances``; IPOPT's other options are its defaults in both baselines). The
regularisation term keeps ours' units (``lam`` in 300 N, ``P2`` over its strength scale): it
is a numerical device on ours' scaled decisions, and the same term in every formulation.

What differs only in form (do-mpc's structure forces it; the feasible sets and the optimum
are the same):

* do-mpc puts a nonlinear constraint only on ``(x_k, u_k)`` of stage ``k``, so the knot rows
  of knot ``k + 1`` (toe constraint and rate, ranges, heel floor / clearance; ours: functions
  of the knot variable ``x_{k+1}``) are written on the stage's predicted next state, and the
  tracking term likewise (as in ``gait_mpc.baselines``);
* do-mpc's nonlinear constraints are upper-bounded inequalities ``m(x, u) <= ub`` fixed when
  it is built. The toe equalities ``c = 0``, ``G dz = 0`` of the next knot are therefore
  do-mpc algebraic variables ``zeta_k`` of the discrete model (``set_alg``: ``zeta_k = [c,
  G dz](x_{k+1})``, an equality of the NLP) whose bounds are set per stage before each solve
  through do-mpc's ``lb_opt_x`` / ``ub_opt_x``: ``[0, 0]`` in contact (IPOPT then holds them
  as parameters: the equality of ours), free otherwise. (Measured first: the pairs
  ``+-contact_k c <= 0`` state the same feasible set, but IPOPT relaxes every inequality bound
  by its ``bound_relax_factor`` 1e-8 while the toe row one control period ahead carries a
  multiplier of order 1e5, and from the same guess it ended 2-6 % higher in cost with the
  torques 60-80 N·m away on most double-support NLPs, in the textbook statement too.) The
  rows that exist only in double support (toe force) and the optional stance unilaterality
  are multiplied by their 0/1 flag (a tvp, resp. a parameter), so an inactive row reads
  ``0 <= 0``;
* do-mpc fixes the first state with an equality constraint, ours and the textbook with
  variable bounds.

A solve of ours is captured with ``record_phase_instances`` (a ``PhaseInstance`` holds what the
NLP saw, in SI units) and replayed through all three with ``PhaseOursSolver``,
``PhaseTextbookIpopt`` and ``PhaseDoMpcBaseline``; ``gait_mpc.baselines.agreement`` compares
their torques. ``gait_sim.bench`` runs it (``phase_baseline`` of its JSON, docs/bench.md).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from gait_contract.joints import N_COORDINATES, N_INPUTS
from gait_mpc.baselines import (
    BaselineSolution,
    _import_do_mpc,
    _quiet,
    _RecordingSolver,
    _stats,
    _TextbookNlp,
    _TimedSolver,
    _violation,
)
from gait_mpc.double_support import (
    LAM_SCALE,
    N_WEIGHTS,
    DoubleSupportMpc,
    PhaseLayout,
    PhaseOcp,
    acceleration_terms,
)
from gait_mpc.ocp import ACC_SCALE, RATE_SCALE

__all__ = [
    'PhaseDoMpcBaseline',
    'PhaseInstance',
    'PhaseInstanceRecorder',
    'PhaseOursSolver',
    'PhaseTextbookIpopt',
    'PhaseTrajectory',
    'SOLVERS',
    'ipopt_tolerances',
    'phase_rollout',
    'record_phase_instances',
]

_NZ = N_COORDINATES
_NO_FLOOR = -1e3
"""A heel/clearance floor (m) standing for 'none' where a finite number is needed (do-mpc)."""
_NO_RANGE = 1e3
"""A knee/hip limit (rad) standing for 'none' where a finite number is needed (do-mpc)."""

SOLVERS: tuple[str, ...] = ('solver', 'warm_solver', 'presolver')
"""``PhaseOcp``'s IPOPT solvers a recorded call can have used (attribute names)."""

_TOLERANCES = ('tol', 'acceptable_tol', 'acceptable_iter', 'max_iter')


def ipopt_tolerances(ocp: PhaseOcp) -> dict[str, Any]:
    """IPOPT's stopping criteria of ``ocp``'s solver (``ipopt.*`` option names).

    ``tol``, ``acceptable_tol``, ``acceptable_iter``, ``max_iter``: what the baselines get, so
    that all formulations stop at the same tolerance (the wall-time budgets are not copied).
    """
    plugin, opts = ocp._solver_options(False)
    if plugin != 'ipopt':
        raise ValueError(f'PhaseOcp with solver {ocp.settings.solver!r}: expected ipopt')
    return {f'ipopt.{k}': opts['ipopt'][k] for k in _TOLERANCES}


# --------------------------------------------------------------------------- instances
@dataclass(frozen=True)
class PhaseInstance:
    """Everything one solve of ``PhaseOcp`` saw, in SI units (what the NLP really used).

    Row ``k`` of ``ref``, ``ankle_low`` and ``contact`` belongs to interval ``k`` and its end,
    knot ``k + 1``. ``from_arguments`` decodes the solver's arguments; ``arguments`` encodes
    them again (the round trip is exact).
    """

    knots: int
    x: NDArray[np.float64]
    """Measured state ``[z, dz]`` (rad, rad/s), shape (10,)."""
    w_prev: NDArray[np.float64]
    """Torque applied before this solve ``[u1, u2, q1, q2, P1, P2]`` (N·m), shape (6,)."""
    zT: NDArray[np.float64]
    dzT: NDArray[np.float64]
    h: NDArray[np.float64]
    """Interval lengths (s), shape (N,)."""
    rate_scale: NDArray[np.float64]
    """Torque-rate weights per interval (1/s), shape (N,)."""
    delta: NDArray[np.float64]
    """Phase flag per interval (1 = double support), shape (N,)."""
    weights: NDArray[np.float64]
    """``[effort, torque_rate, terminal_angle, terminal_rate, tracking, regularisation,
    acceleration]`` (``gait_mpc.double_support.N_WEIGHTS``)."""
    mask: NDArray[np.float64]
    """Per-coordinate tracking factor (``sqrt`` of the weight share), shape (5,)."""
    ref: NDArray[np.float64]
    """Tracking reference (rad), shape (N, 5)."""
    toe: NDArray[np.float64]
    """Toe point of the trailing foot (m, relative to the stance ankle), shape (2,)."""
    torque_scale: NDArray[np.float64]
    """Strength scale ``s`` of each of the six torques (N·m), shape (6,)."""
    torque_lo: NDArray[np.float64]
    torque_hi: NDArray[np.float64]
    contact: NDArray[np.bool_]
    """Toe rows enforced: toe force of interval ``k``, toe constraint and rate of knot
    ``k + 1`` (``delta_k = 1`` and ``h_k > 0``), shape (N,)."""
    stance_unilateral: bool
    """Stance-ankle reaction compressive with friction in every interval."""
    knee: tuple[float, float]
    """(min, max) knee flexion ``alpha - beta`` (rad)."""
    hip: tuple[float, float]
    """(min, max) hip flexion ``alpha - psi`` (rad)."""
    ankle_low: NDArray[np.float64]
    """Lowest trailing/swing ankle height at knots 1..N (m), shape (N,)."""
    guess_a: NDArray[np.float64]
    """Initial guess: accelerations (N, 5) rad/s^2."""
    guess_lam: NDArray[np.float64]
    """Initial guess: toe multipliers (N,) N."""
    guess_P2: NDArray[np.float64]
    """Initial guess: trailing-ankle torques (N,) N·m."""
    guess_z: NDArray[np.float64]
    """Initial guess: angles (N+1, 5) rad."""
    guess_dz: NDArray[np.float64]
    """Initial guess: rates (N+1, 5) rad/s."""
    guess_w: NDArray[np.float64]
    """Initial guess of ours' torque states ``w_{k-1}`` (N+1, 6) N·m (row 0: ``w_prev``)."""
    args: dict[str, NDArray[np.float64]] = field(repr=False, default_factory=dict)
    """Our solver's own call arguments (``x0, p, lbg, ubg, lbx, ubx``), for
    ``PhaseOursSolver``."""
    solver: str = 'solver'
    """Which of ``SOLVERS`` ours used for this call."""

    @classmethod
    def from_arguments(cls, ocp: PhaseOcp, args: dict[str, Any],
                       solver: str = 'solver') -> PhaseInstance:
        """Decode one call of one of ``ocp``'s ``SOLVERS`` (layouts of ``PhaseOcp``).

        Raises:
            ValueError: the vectors do not have ``ocp``'s sizes, or a bound is not of the
                pattern ``PhaseOcp.bounds`` writes.
        """
        if solver not in SOLVERS:
            raise ValueError(f'solver {solver!r}: expected one of {", ".join(SOLVERS)}')
        lay = ocp.layout
        n = lay.knots
        a = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in args.items()
             if k in ('x0', 'p', 'lbg', 'ubg', 'lbx', 'ubx')}
        if sorted(a) != ['lbg', 'lbx', 'p', 'ubg', 'ubx', 'x0']:
            raise ValueError('arguments need x0, p, lbg, ubg, lbx and ubx')
        if (a['p'].size != lay.n_p or a['x0'].size != lay.n_x or a['lbx'].size != lay.n_x
                or a['lbg'].size != ocp.n_g or a['ubg'].size != ocp.n_g):
            raise ValueError('arguments do not match the PhaseOcp layout')
        p = a['p']
        scale = np.asarray(ocp.torque_scale, dtype=float)
        x0 = a['lbx'][:lay.NXS]
        if not np.array_equal(x0, a['ubx'][:lay.NXS]):
            raise ValueError('the first state is not fixed by its bounds')
        x = np.concatenate([x0[:_NZ], RATE_SCALE * x0[_NZ:2 * _NZ]])
        w_prev = x0[2 * _NZ:] * scale
        o = 20 + 3 * n + N_INPUTS
        om = o + N_WEIGHTS
        kinds = ocp._kinds
        lbg, ubg = a['lbg'], a['ubg']
        tq = kinds == 'torque'
        knot_lo = lbg[kinds == 'knot'].reshape(n, ocp.N_KNOT_G)
        knot_hi = ubg[kinds == 'knot'].reshape(n, ocp.N_KNOT_G)
        contact = knot_lo[:, 0] == 0.0
        f_lo = lbg[kinds == 'force'].reshape(n, 3)
        sf_lo = lbg[kinds == 'stance_force']
        ok = (np.all(f_lo == np.where(contact, 0.0, -np.inf)[:, None])
              and np.all(knot_hi[:, :2] == np.where(contact, 0.0, np.inf)[:, None])
              and (np.all(sf_lo == 0.0) or np.all(sf_lo == -np.inf))
              and np.all(knot_lo[:, 2:6] == knot_lo[0, 2:6])
              and np.all(knot_hi[:, 2:6] == knot_hi[0, 2:6]))
        if not ok:
            raise ValueError('constraint bounds are not of the pattern of PhaseOcp.bounds')
        blocks = lay.unpack(a['x0'], scale)
        return cls(
            knots=n, x=x, w_prev=w_prev, zT=p[10:15].copy(), dzT=p[15:20].copy(),
            h=p[20:20 + n].copy(), rate_scale=p[20 + n:20 + 2 * n].copy(),
            delta=p[20 + 2 * n:20 + 3 * n].copy(), weights=p[o:o + N_WEIGHTS].copy(),
            mask=p[om:om + 5].copy(), ref=p[om + 5:om + 5 + 5 * n].reshape(n, _NZ).copy(),
            toe=p[om + 5 + 5 * n:om + 7 + 5 * n].copy(), torque_scale=scale,
            torque_lo=lbg[tq][:N_INPUTS] * scale, torque_hi=ubg[tq][:N_INPUTS] * scale,
            contact=contact, stance_unilateral=bool(np.all(sf_lo == 0.0)),
            knee=(float(knot_lo[0, 2]), float(knot_hi[0, 2])),
            hip=(float(knot_lo[0, 4]), float(knot_hi[0, 4])), ankle_low=knot_lo[:, 6].copy(),
            guess_a=blocks['a'], guess_lam=blocks['lam'], guess_P2=blocks['P2'],
            guess_z=blocks['z'], guess_dz=blocks['dz'], guess_w=blocks['w_prev'], args=a,
            solver=solver)

    def arguments(self, ocp: PhaseOcp) -> dict[str, NDArray[np.float64]]:
        """``ocp``'s solver arguments for this instance, assembled by ``ocp``'s own methods.

        ``PhaseOcp.bounds`` derives the contact rows from ``delta`` and ``h`` and the stance
        rows from its settings: an instance they do not reproduce raises.

        Raises:
            ValueError: another horizon, or bounds ``ocp`` does not write this way.
        """
        if ocp.layout.knots != self.knots:
            raise ValueError(f'instance of {self.knots} knots, OCP of {ocp.layout.knots}')
        lay = ocp.layout
        p = lay.params(x0=self.x, zT=self.zT, dzT=self.dzT, h=self.h,
                       rate_scale=self.rate_scale, delta=self.delta, w_prev=self.w_prev,
                       weights=self.weights, mask=self.mask, ref=self.ref.T, toe=self.toe)
        lbg, ubg = ocp.bounds(delta=self.delta, h=self.h, knee=self.knee, hip=self.hip,
                              ankle_low=self.ankle_low)
        tq = ocp._kinds == 'torque'
        lbg[tq] = np.tile(self.torque_lo / self.torque_scale, self.knots)
        ubg[tq] = np.tile(self.torque_hi / self.torque_scale, self.knots)
        active = (self.delta > 0.5) & (self.h > 1e-9)
        sf = ocp._kinds == 'stance_force'
        if not np.array_equal(active, self.contact) or \
                self.stance_unilateral != bool(np.all(lbg[sf] == 0.0)):
            raise ValueError('contact rows or stance rows differ from what PhaseOcp.bounds '
                             'writes for this phase pattern and its settings')
        lbx, ubx = ocp.var_bounds(self.x, self.w_prev)
        x0 = lay.pack(a=self.guess_a, lam=self.guess_lam, P2=self.guess_P2, z=self.guess_z,
                      dz=self.guess_dz, w_prev=self.guess_w, torque_scale=self.torque_scale)
        return {'x0': x0, 'p': p, 'lbg': lbg, 'ubg': ubg, 'lbx': lbx, 'ubx': ubx}

    def starting_from(self, traj: PhaseTrajectory) -> PhaseInstance:
        """A copy whose initial guess (of every formulation) is ``traj``."""
        x0 = PhaseLayout(self.knots).pack(a=traj.a, lam=traj.lam, P2=traj.P2, z=traj.z,
                                          dz=traj.dz, w_prev=traj.w,
                                          torque_scale=self.torque_scale)
        return dataclasses.replace(
            self, guess_a=traj.a, guess_lam=traj.lam, guess_P2=traj.P2, guess_z=traj.z,
            guess_dz=traj.dz, guess_w=traj.w, args={**self.args, 'x0': x0})


@dataclass(frozen=True)
class PhaseTrajectory:
    """A dynamically consistent point of the NLP (SI units), the same for every formulation."""

    a: NDArray[np.float64]
    """Accelerations (N, 5) rad/s^2."""
    lam: NDArray[np.float64]
    """Toe multipliers (N,) N."""
    P2: NDArray[np.float64]
    """Trailing-ankle torque decisions (N,) N·m."""
    z: NDArray[np.float64]
    """Angles (N+1, 5) rad."""
    dz: NDArray[np.float64]
    """Rates (N+1, 5) rad/s."""
    w: NDArray[np.float64]
    """Torque carried into each knot ``w_{k-1}`` (N+1, 6) N·m (row 0: ``w_prev``)."""


def phase_rollout(ds: Any, inst: PhaseInstance, a: NDArray[np.float64],
                  lam: NDArray[np.float64], P2: NDArray[np.float64]) -> PhaseTrajectory:
    """Controls ``a`` (N, 5), ``lam`` (N,), ``P2`` (N,) integrated from ``inst.x``.

    The torques come from the closed-chain model's inverse dynamics (``ds.f_inverse`` with
    ``delta lam``, ``delta P2``), so the dynamics rows of every formulation hold exactly.
    """
    n = inst.knots
    a = np.asarray(a, dtype=float).reshape(n, _NZ)
    lam = np.asarray(lam, dtype=float).reshape(n)
    P2 = np.asarray(P2, dtype=float).reshape(n)
    z = np.empty((n + 1, _NZ))
    dz = np.empty((n + 1, _NZ))
    w = np.empty((n + 1, N_INPUTS))
    z[0], dz[0], w[0] = inst.x[:_NZ], inst.x[_NZ:], inst.w_prev
    for k in range(n):
        h, d = inst.h[k], inst.delta[k]
        z[k + 1] = z[k] + h * dz[k] + 0.5 * h ** 2 * a[k]
        dz[k + 1] = dz[k] + h * a[k]
        w[k + 1] = np.asarray(ds.f_inverse(z[k], dz[k], a[k], d * lam[k], d * P2[k],
                                           inst.toe)).reshape(-1)
    return PhaseTrajectory(a, lam, P2, z, dz, w)


class PhaseInstanceRecorder:
    """Collects a ``PhaseInstance`` for every IPOPT call of one ``DoubleSupportMpc``.

    Attributes:
        instances: in call order (the ``prepare`` presolves of a closed loop included).
    """

    def __init__(self, mpc: DoubleSupportMpc) -> None:
        self.mpc = mpc
        self.instances: list[PhaseInstance] = []

    def _keep(self, kwargs: dict[str, Any], name: str) -> None:
        self.instances.append(PhaseInstance.from_arguments(self.mpc.ocp, kwargs, name))


@contextlib.contextmanager
def record_phase_instances(mpc: DoubleSupportMpc) -> Iterator[PhaseInstanceRecorder]:
    """Record every IPOPT solve of ``mpc`` while the block runs (solvers restored after).

    With ``mpc.solver: ipopt`` that is every control step and presolve; with ``rti`` only the
    presolves and the fallbacks (real-time iterations solve no NLP). Decoding costs some tens
    of microseconds per call, after the solver returned: time a run without recording.

    Raises:
        ValueError: ``mpc`` does not solve its NLP with IPOPT (``sqp_rti``), or its stance
            foot rolls (a heel rocker: the baselines write the pinned-ankle OCP only).
    """
    ocp = mpc.ocp
    if ocp.settings.solver != 'ipopt':
        raise ValueError(f'a PhaseOcp solved by {ocp.settings.solver!r}: expected ipopt')
    if ocp.moving:
        raise ValueError('a PhaseOcp with a rolling stance foot (heel rocker): the baselines '
                         'formulate the pinned stance ankle only')
    saved = {name: getattr(ocp, name) for name in SOLVERS}
    rec = PhaseInstanceRecorder(mpc)
    wrapped: dict[int, _RecordingSolver] = {}
    for name, inner in saved.items():   # (an alias stays one wrapper, named by its first)
        wrapped.setdefault(id(inner), _RecordingSolver(
            inner, lambda kw, name=name: rec._keep(kw, name)))
        setattr(ocp, name, wrapped[id(inner)])
    try:
        yield rec
    finally:
        for name, inner in saved.items():
            setattr(ocp, name, inner)


# --------------------------------------------------------------------------- ours
class PhaseOursSolver:
    """Replays an instance through ``PhaseOcp``'s own solver with its exact arguments."""

    def __init__(self, ocp: PhaseOcp) -> None:
        self.ocp = ocp
        nlp = ocp._nlp
        self._f_cost = ca.Function('cost', [nlp['x'], nlp['p']], [nlp['f']])

    def solve(self, inst: PhaseInstance) -> BaselineSolution:
        """Solve with the solver the recorded call used (``inst.solver``)."""
        t0 = time.perf_counter()
        solver = getattr(self.ocp, inst.solver)
        sol = solver(**inst.args)
        t1 = time.perf_counter()
        torques = np.array(self.ocp.f_torques(sol['x'], inst.args['p']))
        ok, status, it = _stats(solver)
        t2 = time.perf_counter()
        return BaselineSolution(torques, float(sol['f']), ok, status, it, t1 - t0, t2 - t0)

    def evaluate(self, inst: PhaseInstance, traj: PhaseTrajectory) -> tuple[float, float]:
        """``(cost, largest constraint violation)`` of this NLP at ``traj``."""
        a = inst.starting_from(traj).args
        cost = float(self._f_cost(a['x0'], a['p']))
        g = np.array(self.ocp.f_g(a['x0'], a['p']))
        x_fix = np.abs(np.clip(a['x0'], a['lbx'], a['ubx']) - a['x0']).max()
        return cost, max(_violation(g, a['lbg'], a['ubg']), float(x_fix))


# --------------------------------------------------------------------------- textbook IPOPT
def _friction_cone(F: Any, mu: float) -> Any:
    """``[F_y, mu F_y - F_x, mu F_y + F_x]``: all >= 0 inside the cone (N)."""
    return ca.vertcat(F[1], mu * F[1] - F[0], mu * F[1] + F[0])


class PhaseTextbookIpopt(_TextbookNlp):
    """``PhaseOcp``'s NLP in plain CasADi + IPOPT, as a textbook writes it.

    Decision vector ``[z_0, dz_0, a_0, lam_0, P2_0, ..., z_N, dz_N]`` in SI units, the first
    state fixed by its bounds. Torques ``w_k = ds.f_inverse(z_k, dz_k, a_k, delta_k lam_k,
    delta_k P2_k, toe)`` are expressions, bounded in N·m; reactions in N; toe rows in m and m/s;
    the torque-rate term of interval 0 uses the applied torque (a parameter). Constraint rows
    per interval as ``PhaseOcp``'s (dynamics 10, torques 6, toe force 3, stance force 3, knot
    rows 7), without the scaling. IPOPT options: its defaults, the print level and ``options``.

    Args:
        ds: the ``gait_model.double_support.DoubleSupportModel`` of ours (``mpc.ds``).
        knots: intervals ``N``.
        friction: friction coefficient ``mu`` of both contacts (ours':
            ``DoubleSupportSettings.friction``).
        symbolic: ``'MX'`` (default: the model's functions are nodes of the expression
            graph) or ``'SX'`` (everything inlined).
        options: extra ``nlpsol`` options, e.g. ``ipopt_tolerances(ocp)``.
    """

    def __init__(self, ds: Any, knots: int, *, friction: float, symbolic: str = 'MX',
                 options: dict[str, Any] | None = None) -> None:
        if symbolic not in ('MX', 'SX'):
            raise ValueError(f'symbolic must be MX or SX, got {symbolic!r}')
        S = ca.MX if symbolic == 'MX' else ca.SX
        n = int(knots)
        self.knots = n
        mu = float(friction)
        f_sw = ds.model.f_swing_ankle
        zT, dzT = S.sym('zT', _NZ), S.sym('dzT', _NZ)
        h, rate, delta = S.sym('h', n), S.sym('rate', n), S.sym('delta', n)
        w_prev, wts = S.sym('w_prev', N_INPUTS), S.sym('weights', N_WEIGHTS)
        mask, ref = S.sym('mask', _NZ), S.sym('ref', _NZ, n)
        toe, scale = S.sym('toe', 2), S.sym('scale', N_INPUTS)
        params = [zT, dzT, h, rate, delta, w_prev, wts, mask, ca.vec(ref), toe, scale]
        Z = [S.sym(f'z_{k}', _NZ) for k in range(n + 1)]
        DZ = [S.sym(f'dz_{k}', _NZ) for k in range(n + 1)]
        A = [S.sym(f'a_{k}', _NZ) for k in range(n)]
        LAM = [S.sym(f'lam_{k}') for k in range(n)]
        P2 = [S.sym(f'P2_{k}') for k in range(n)]
        w_eff, w_rate, w_tz, w_tdz, w_tr, w_reg, w_acc = (wts[i] for i in range(N_WEIGHTS))
        x: list[Any] = []
        g: list[Any] = []
        kinds: list[str] = []
        cost = 0
        torques = []
        previous = w_prev
        for k in range(n):
            x += [Z[k], DZ[k], A[k], LAM[k], P2[k]]
            d = delta[k]
            tau = ds.f_inverse(Z[k], DZ[k], A[k], d * LAM[k], d * P2[k], toe)
            torques.append(tau)
            g.append(Z[k + 1] - (Z[k] + h[k] * DZ[k] + 0.5 * h[k] ** 2 * A[k]))
            g.append(DZ[k + 1] - (DZ[k] + h[k] * A[k]))
            kinds += ['eq'] * (2 * _NZ)
            g.append(tau)
            kinds += ['torque'] * N_INPUTS
            g.append(_friction_cone(ds.f_toe_force(Z[k], LAM[k], P2[k], toe), mu))
            kinds += ['force'] * 3
            g.append(_friction_cone(ds.f_stance_force(Z[k], DZ[k], A[k], d * LAM[k],
                                                      d * P2[k], toe), mu))
            kinds += ['stance_force'] * 3
            z1, dz1 = Z[k + 1], DZ[k + 1]
            g.append(ca.vertcat(ds.f_constraint(z1, toe), ds.f_constraint_rate(z1, dz1, toe),
                                z1[1] - z1[3], z1[2] - z1[4], z1[1] - z1[0], z1[2] - z1[0],
                                f_sw(z1)[1]))
            kinds += ['knot'] * 7
            cost += w_eff * h[k] * ca.sumsqr(tau / scale)
            cost += w_rate * rate[k] * ca.sumsqr((tau - previous) / scale)
            cost += w_reg * (1 - d) * ((LAM[k] / LAM_SCALE) ** 2 + (P2[k] / scale[5]) ** 2)
            cost += w_tr * h[k] * ca.sumsqr(mask * (z1 - ref[:, k]))
            cost += w_acc * h[k] * ca.sumsqr(acceleration_terms(A[k]))
            previous = tau
        x += [Z[n], DZ[n]]
        cost += w_tz * ca.sumsqr(Z[n] - zT) + w_tdz * ca.sumsqr(DZ[n] - dzT)
        self._x = ca.vertcat(*x)
        self._p = ca.vertcat(*params)
        nlp = {'x': self._x, 'p': self._p, 'f': cost, 'g': ca.vertcat(*g)}
        opts: dict[str, Any] = {'ipopt.print_level': 0, 'ipopt.sb': 'yes', 'print_time': False}
        opts.update(options or {})
        self.solver = ca.nlpsol('phase_textbook', 'ipopt', nlp, opts)
        self.f_torques = ca.Function('torques', [self._x, self._p], [ca.horzcat(*torques).T])
        self.f_cost = ca.Function('cost', [self._x, self._p], [cost])
        self.f_g = ca.Function('g', [self._x, self._p], [nlp['g']])
        self._kinds = np.array(kinds)

    def arguments(self, inst: PhaseInstance) -> dict[str, NDArray[np.float64]]:
        """``nlpsol`` arguments for ``inst``: parameters, bounds, initial guess (SI)."""
        n = self.knots
        if inst.knots != n:
            raise ValueError(f'instance of {inst.knots} knots, formulation of {n}')
        p = np.concatenate([inst.zT, inst.dzT, inst.h, inst.rate_scale, inst.delta,
                            inst.w_prev, inst.weights, inst.mask, inst.ref.reshape(-1),
                            inst.toe, inst.torque_scale])
        blocks = [np.concatenate([inst.guess_z[k], inst.guess_dz[k], inst.guess_a[k],
                                  [inst.guess_lam[k], inst.guess_P2[k]]]) for k in range(n)]
        x0 = np.concatenate(blocks + [inst.guess_z[n], inst.guess_dz[n]])
        lbx = np.full(x0.size, -np.inf)
        ubx = np.full(x0.size, np.inf)
        lbx[:2 * _NZ] = ubx[:2 * _NZ] = inst.x
        kinds = self._kinds
        lbg = np.zeros(kinds.size)
        ubg = np.zeros(kinds.size)
        tq = kinds == 'torque'
        lbg[tq] = np.tile(inst.torque_lo, n)
        ubg[tq] = np.tile(inst.torque_hi, n)
        contact = np.asarray(inst.contact, dtype=bool)
        fo = kinds == 'force'
        lbg[fo] = np.repeat(np.where(contact, 0.0, -np.inf), 3)
        ubg[fo] = np.inf
        sf = kinds == 'stance_force'
        lbg[sf] = 0.0 if inst.stance_unilateral else -np.inf
        ubg[sf] = np.inf
        lo = np.empty((n, 7))
        hi = np.empty((n, 7))
        lo[:, 0:2] = np.where(contact, 0.0, -np.inf)[:, None]
        hi[:, 0:2] = np.where(contact, 0.0, np.inf)[:, None]
        lo[:, 2:4], hi[:, 2:4] = inst.knee
        lo[:, 4:6], hi[:, 4:6] = inst.hip
        lo[:, 6], hi[:, 6] = inst.ankle_low, np.inf
        kn = kinds == 'knot'
        lbg[kn], ubg[kn] = lo.reshape(-1), hi.reshape(-1)
        return {'x0': x0, 'p': p, 'lbx': lbx, 'ubx': ubx, 'lbg': lbg, 'ubg': ubg}


# --------------------------------------------------------------------------- do-mpc
class PhaseDoMpcBaseline:
    """``PhaseOcp``'s NLP in do-mpc: a ``'discrete'`` model, ``MPC`` with IPOPT.

    States ``z`` (rad), ``dz`` (rad/s), ``wp`` (the six torques of the previous interval,
    N·m); inputs ``a`` (rad/s^2), ``lam`` (N), ``P2`` (N·m); time-varying parameters per stage
    ``h`` (s), ``rate`` (1/s), ``delta``, ``contact`` (0/1), ``ref`` (rad) and ``low`` (m) of
    the next knot; parameters ``zT, dzT``, weights, mask, toe point, ranges, torque bounds and
    scale, ``unilateral`` (0/1); algebraic variables ``toe`` (m, m/s: the toe rows of the next
    knot, fixed at 0 in contact). The knot rows and the tracking term use the stage's
    predicted next state; flagged rows are multiplied by their flag (module docstring).

    Args:
        ds: the ``DoubleSupportModel`` of ours (``mpc.ds``).
        knots: intervals ``N`` (do-mpc's ``n_horizon``).
        torque_scale: strength scale of the six torques (N·m), do-mpc's scaling of ``wp``
            and ``P2``.
        friction: friction coefficient ``mu`` of both contacts.
        options: extra IPOPT options in do-mpc's ``nlpsol_opts`` (``ipopt.*`` keys), e.g.
            ``ipopt_tolerances(ocp)``.

    Raises:
        ImportError: do-mpc is not installed.
    """

    def __init__(self, ds: Any, knots: int, torque_scale: NDArray[np.float64], *,
                 friction: float, options: dict[str, Any] | None = None) -> None:
        with _quiet():
            self._build(ds, int(knots), np.asarray(torque_scale, dtype=float).reshape(-1),
                        float(friction), dict(options or {}))

    def _build(self, ds: Any, n: int, torque_scale: NDArray[np.float64], mu: float,
               options: dict[str, Any]) -> None:
        do_mpc = _import_do_mpc()
        self.knots = n
        f_sw = ds.model.f_swing_ankle
        m = do_mpc.model.Model('discrete', 'SX')
        for name, size in (('z', _NZ), ('dz', _NZ), ('wp', N_INPUTS)):
            m.set_variable('_x', name, (size, 1))
        for name, size in (('a', _NZ), ('lam', 1), ('P2', 1)):
            m.set_variable('_u', name, (size, 1))
        m.set_variable('_z', 'toe', (2, 1))  # toe constraint and rate at the next knot
        for name, size in (('h', 1), ('rate', 1), ('delta', 1), ('contact', 1),
                           ('ref', _NZ), ('low', 1)):
            m.set_variable('_tvp', name, (size, 1))
        for name, size in (('zT', _NZ), ('dzT', _NZ), ('weights', N_WEIGHTS), ('mask', _NZ),
                           ('toe', 2), ('ranges', 4), ('tau_lo', N_INPUTS),
                           ('tau_hi', N_INPUTS), ('scale', N_INPUTS), ('unilateral', 1)):
            m.set_variable('_p', name, (size, 1))  # ranges: knee lo, hi, hip lo, hi

        def stage(x: Any, u: Any, tvp: Any, par: Any) -> tuple[Any, Any, Any]:
            z, dz, a, h, d = x['z'], x['dz'], u['a'], tvp['h'], tvp['delta']
            tau = ds.f_inverse(z, dz, a, d * u['lam'], d * u['P2'], par['toe'])
            return z + h * dz + 0.5 * h ** 2 * a, dz + h * a, tau

        def toe_rows(z: Any, dz: Any, toe: Any) -> Any:
            return ca.vertcat(ds.f_constraint(z, toe), ds.f_constraint_rate(z, dz, toe))

        z1, dz1, tau = stage(m.x, m.u, m.tvp, m.p)
        m.set_rhs('z', z1)
        m.set_rhs('dz', dz1)
        m.set_rhs('wp', tau)
        m.set_alg('toe', m.z['toe'] - toe_rows(z1, dz1, m.p['toe']))
        m.set_expression('tau', tau)
        m.setup()
        zs, dzs, ps = ca.SX.sym('z', _NZ), ca.SX.sym('dz', _NZ), ca.SX.sym('toe', 2)
        self._f_toe_rows = ca.Function('toe_rows', [zs, dzs, ps], [toe_rows(zs, dzs, ps)])
        x, u, tvp, par = m.x, m.u, m.tvp, m.p
        z, dz, wp = x['z'], x['dz'], x['wp']
        z1, dz1, tau = stage(x, u, tvp, par)
        h, d, contact = tvp['h'], tvp['delta'], tvp['contact']
        wts, scale, toe, rng = par['weights'], par['scale'], par['toe'], par['ranges']
        mpc = do_mpc.controller.MPC(m)
        mpc.settings.n_horizon = n
        mpc.settings.t_step = 0.01  # unused by a discrete model with our tvp function
        mpc.settings.store_full_solution = False
        mpc.settings.store_lagr_multiplier = False
        mpc.settings.supress_ipopt_output()
        mpc.settings.nlpsol_opts.update(options)
        lterm = (wts[0] * h * ca.sumsqr(tau / scale)
                 + wts[1] * tvp['rate'] * ca.sumsqr((tau - wp) / scale)
                 + wts[5] * (1 - d) * ((u['lam'] / LAM_SCALE) ** 2 + (u['P2'] / scale[5]) ** 2)
                 + wts[4] * h * ca.sumsqr(par['mask'] * (z1 - tvp['ref']))
                 + wts[6] * h * ca.sumsqr(acceleration_terms(u['a'])))
        mterm = wts[2] * ca.sumsqr(z - par['zT']) + wts[3] * ca.sumsqr(dz - par['dzT'])
        mpc.set_objective(lterm=lterm, mterm=mterm)
        mpc.set_rterm(a=np.zeros((_NZ, 1)), lam=0.0, P2=0.0)
        mpc.set_nl_cons('tau_hi', (tau - par['tau_hi']) / scale, ub=0.0)
        mpc.set_nl_cons('tau_lo', (par['tau_lo'] - tau) / scale, ub=0.0)
        toe_cone = _friction_cone(ds.f_toe_force(z, u['lam'], u['P2'], toe), mu) / LAM_SCALE
        mpc.set_nl_cons('toe_force', -contact * toe_cone, ub=0.0)
        stance = _friction_cone(ds.f_stance_force(z, dz, u['a'], d * u['lam'], d * u['P2'],
                                                  toe), mu) / LAM_SCALE
        mpc.set_nl_cons('stance_force', -par['unilateral'] * stance, ub=0.0)
        knee = ca.vertcat(z1[1] - z1[3], z1[2] - z1[4])
        hipf = ca.vertcat(z1[1] - z1[0], z1[2] - z1[0])
        mpc.set_nl_cons('knee_hi', knee - rng[1], ub=0.0)
        mpc.set_nl_cons('knee_lo', rng[0] - knee, ub=0.0)
        mpc.set_nl_cons('hip_hi', hipf - rng[3], ub=0.0)
        mpc.set_nl_cons('hip_lo', rng[2] - hipf, ub=0.0)
        mpc.set_nl_cons('ankle_low', tvp['low'] - f_sw(z1)[1], ub=0.0)
        mpc.scaling['_x', 'dz'] = RATE_SCALE
        mpc.scaling['_x', 'wp'] = torque_scale.reshape(-1, 1)
        mpc.scaling['_u', 'a'] = ACC_SCALE
        mpc.scaling['_u', 'lam'] = LAM_SCALE
        mpc.scaling['_u', 'P2'] = torque_scale[5]
        self._tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda _t: self._tvp)
        self._p = mpc.get_p_template(1)
        mpc.set_p_fun(lambda _t: self._p)
        mpc.setup()
        self._timed = _TimedSolver(mpc.S)
        mpc.S = self._timed
        nlp = mpc.nlp
        self._f_fg = ca.Function('fg', [nlp['x'], nlp['p']], [nlp['f'], nlp['g']])
        self.mpc = mpc
        self._x_scale = np.concatenate([np.ones(_NZ), np.full(_NZ, RATE_SCALE), torque_scale])
        self._u_scale = np.concatenate([np.full(_NZ, ACC_SCALE), [LAM_SCALE, torque_scale[5]]])

    def _load(self, inst: PhaseInstance) -> NDArray[np.float64]:
        """Fill the tvp/p templates and the initial guess; returns the physical ``x0``."""
        n = self.knots
        if inst.knots != n:
            raise ValueError(f'instance of {inst.knots} knots, formulation of {n}')
        tvp = self._tvp
        for k in range(n + 1):
            j = min(k, n - 1)
            tvp['_tvp', k, 'h'] = inst.h[j]
            tvp['_tvp', k, 'rate'] = inst.rate_scale[j]
            tvp['_tvp', k, 'delta'] = inst.delta[j]
            tvp['_tvp', k, 'contact'] = float(inst.contact[j])
            tvp['_tvp', k, 'ref'] = inst.ref[j]
            tvp['_tvp', k, 'low'] = max(inst.ankle_low[j], _NO_FLOOR)
        p = self._p
        p['_p', 0, 'zT'] = inst.zT
        p['_p', 0, 'dzT'] = inst.dzT
        p['_p', 0, 'weights'] = inst.weights
        p['_p', 0, 'mask'] = inst.mask
        p['_p', 0, 'toe'] = inst.toe
        p['_p', 0, 'ranges'] = np.clip([inst.knee[0], inst.knee[1], inst.hip[0], inst.hip[1]],
                                       -_NO_RANGE, _NO_RANGE)
        p['_p', 0, 'tau_lo'] = inst.torque_lo
        p['_p', 0, 'tau_hi'] = inst.torque_hi
        p['_p', 0, 'scale'] = inst.torque_scale
        p['_p', 0, 'unilateral'] = float(inst.stance_unilateral)
        # the same initial guess as ours: states along the guess, wp_k = ours' torque state
        opt = self.mpc.opt_x_num
        for k in range(n + 1):
            xk = np.concatenate([inst.guess_z[k], inst.guess_dz[k], inst.guess_w[k]])
            opt['_x', k, 0, 0] = xk / self._x_scale
        for k in range(n):
            uk = np.concatenate([inst.guess_a[k], [inst.guess_lam[k], inst.guess_P2[k]]])
            opt['_u', k, 0] = uk / self._u_scale
            # the toe rows: fixed at 0 in contact (IPOPT then treats them as parameters,
            # the algebraic equation as the equality), else free, guessed at their value
            opt['_z', k, 0, 0] = self._f_toe_rows(inst.guess_z[k + 1], inst.guess_dz[k + 1],
                                                  inst.toe)
            fixed = bool(inst.contact[k])
            self.mpc.lb_opt_x['_z', k, 0, 0] = np.zeros(2) if fixed else np.full(2, -np.inf)
            self.mpc.ub_opt_x['_z', k, 0, 0] = np.zeros(2) if fixed else np.full(2, np.inf)
        self.mpc.flags['set_initial_guess'] = True
        return np.concatenate([inst.x, inst.w_prev])

    def evaluate(self, inst: PhaseInstance, traj: PhaseTrajectory) -> tuple[float, float]:
        """``(cost, largest constraint violation)`` of do-mpc's NLP at ``traj``."""
        mpc = self.mpc
        with _quiet():
            x0 = self._load(inst.starting_from(traj))
            p = mpc.opt_p_num
            p['_x0'] = x0
            p['_tvp'] = self._tvp['_tvp']
            p['_p'] = self._p['_p']
            f, g = self._f_fg(mpc.opt_x_num, p)
            lbg, ubg = np.array(mpc.nlp_cons_lb).ravel(), np.array(mpc.nlp_cons_ub).ravel()
            v = np.array(mpc.opt_x_num.cat).ravel()
            lbx = np.array(mpc._lb_opt_x.cat).ravel()   # (the documented lb_opt_x is an
            ubx = np.array(mpc._ub_opt_x.cat).ravel()   # indexed view of these, scaled)
        return float(f), max(_violation(np.array(g), lbg, ubg), _violation(v, lbx, ubx))

    def solve(self, inst: PhaseInstance) -> BaselineSolution:
        """``make_step`` from ``inst.x`` with ``inst``'s data and initial guess."""
        x0 = self._load(inst)
        self.mpc.reset_history()
        with _quiet():
            t0 = time.perf_counter()
            self.mpc.make_step(x0)
            t1 = time.perf_counter()
        aux = self.mpc.opt_aux_num
        torques = np.array([np.array(aux['_aux', k, 0, 'tau']).reshape(-1)
                            for k in range(self.knots)])
        ok, status, it = _stats(self._timed)
        return BaselineSolution(torques, self._timed.last_cost, ok, status, it,
                                self._timed.last_s, t1 - t0)
