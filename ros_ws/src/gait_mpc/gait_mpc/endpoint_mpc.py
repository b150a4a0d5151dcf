"""End-point NMPC of one walking step at a time (DESIGN section 6, seed chapter 5).

``EndpointMpc(model, settings)`` builds the parametric NLP (``gait_mpc.ocp``) and its solver
once; ``solve(t_s, x, plan)`` is the one entry point per control step (OCS2's ``run``): the
shrinking horizon ends at the end of the active step, ``x`` is the measured state in that
step's model coordinates, and the result carries the six model inputs to apply until the next
control step, the predicted angles, and the solver's status, iterations, cost and wall time.

Horizon: ``knots`` intervals, the first one control period long (the interval whose torque the
plant applies), the rest sharing the remaining time of the step evenly, so the problem size
never changes while the horizon shrinks (seed section 5.7: ``P = C = N - k``).

A failed solve never raises: the last plan is shifted to the current time (or the last torque
held) and the failure counted; ``SolveResult.held`` says so.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import InfeasibleSettingsError
from gait_contract.joints import (
    N_COORDINATES,
    N_INPUTS,
    Stance,
    inputs_from_torques,
    torques_from_inputs,
)
from gait_contract.layouts import SolveStatus
from gait_contract.records import StepPlan
from gait_mpc.ocp import (
    ACC_SCALE,
    N_ACTUATED,
    RATE_SCALE,
    EndpointOcp,
    integrate_accelerations,
)
from gait_mpc.settings import MpcSettings
from gait_plant.integrator import FastFunction

__all__ = ['EndpointMpc', 'Presolving', 'ReferenceFn', 'SolveResult', 'clearance_profile',
           'hermite_accelerations']

ReferenceFn = Callable[[NDArray[np.float64], StepPlan], NDArray[np.float64]]
"""``ref(times_s (k,), plan) -> z (k, 5)``: a trajectory to track, model coordinates of the
plan's stance leg, at absolute run-clock times."""

_IPOPT_OK = {'Solve_Succeeded'}
_IPOPT_ACCEPTABLE = {'Solved_To_Acceptable_Level', 'Maximum_Iterations_Exceeded',
                     'Maximum_CpuTime_Exceeded', 'Maximum_WallTime_Exceeded',
                     'Search_Direction_Becomes_Too_Small'}
_LIMITED = {'SOLVER_RET_LIMITED'}
FALLBACK_STREAK = 3
"""After this many failed full solves in a row in control steps (or a failed presolve), the
real-time iteration runs alone (one probe step per control step, from the cold guess when
there is no plan; a failed one holds the last plan) until one succeeds: a controller that
cannot follow the walk no longer pays a full solve on every control step (issue 15: an
infeasible setting still runs in real time, every failure counted). One was too few: a
tracking walk fell after a single failed fallback."""
_FEASIBILITY_TOL = 1e-4


@dataclass(frozen=True)
class SolveResult:
    """The outcome of one ``EndpointMpc.solve``.

    ``w`` holds the six model inputs ``[u1, u2, q1, q2, P1, P2]`` (N·m, ``P2 = 0``) to apply
    from ``stamp_s`` to the next control step; ``prediction`` the predicted angles (rad,
    model coordinates, order ``COORDINATES``) at ``prediction_times_s`` (absolute s), the
    first row being the measured state.
    """

    stamp_s: float
    step_index: int
    stance: Stance
    success: bool
    status: int
    """``gait_contract.layouts.SolveStatus`` code."""
    iterations: int
    solve_time_s: float
    """Wall time of the whole ``solve`` call (s)."""
    cpu_time_s: float
    """CPU time of the calling thread over the call (s; ``time.thread_time``: the process
    clock would sum over every thread, and reading it can take milliseconds)."""
    cost: float
    w: NDArray[np.float64]
    prediction_times_s: NDArray[np.float64]
    prediction: NDArray[np.float64]
    prediction_rates: NDArray[np.float64]
    horizon: int
    """Knots of the horizon (fixed), 0 when no solve was needed (the step is over)."""
    remaining_s: float
    """Time left in the step (s)."""
    held: bool = False
    """True when the solver failed and the last plan was shifted or the torque held."""
    late: bool = False
    """True when the wall time exceeded the deadline."""
    max_violation: float = 0.0
    """Largest constraint violation of the returned plan (solver units: rad, N·m, m)."""
    solver_status: str = ''
    """The solver's own return status text."""
    torques_plan: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 5)))
    """Planned actuated inputs ``[u1, u2, q1, q2, P1]`` per interval (N·m), shape (N, 5)."""

    @property
    def anatomical_torques(self) -> NDArray[np.float64]:
        """``w`` in anatomical order ``TORQUES`` (N·m)."""
        return torques_from_inputs(self.w, self.stance)


def solution_quality(sol: dict[str, Any] | None, lbg: NDArray,
                     ubg: NDArray) -> tuple[NDArray[np.float64] | None, float, bool]:
    """``(x, max constraint violation, all finite)`` of an nlpsol result (``None``: no result)."""
    if sol is None:
        return None, math.inf, False
    v = np.array(sol['x']).reshape(-1)
    g = np.array(sol['g']).reshape(-1)
    violation = float(max(np.max(lbg - g, initial=0.0), np.max(g - ubg, initial=0.0)))
    return v, violation, bool(np.all(np.isfinite(v)))


def clearance_profile(s: NDArray[np.float64], *, y0: float, yT: float, height_m: float,
                      start: float, end: float) -> NDArray[np.float64]:
    """Lowest allowed swing-ankle height (m) at step fractions ``s`` (0..1).

    A ground line from ``y0`` (s = 0) to ``yT`` (s = 1) plus a lift
    ``height_m * sin^2(pi (s - start) / (end - start))`` between ``start`` and ``end``; it is
    relaxed to the ground line before heel strike.
    """
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    base = (1.0 - s) * y0 + s * yT
    u = np.clip((s - start) / (end - start), 0.0, 1.0)
    return base + height_m * np.sin(np.pi * u) ** 2


class Presolving:
    """``prepare``: a step solved once before it starts, kept as its warm start.

    For a controller with ``solve(t_s, x, plan)``, the warm start ``_prev`` of the step being
    solved, ``_nominal`` (step index -> presolved ``_prev``), ``_fallback_streak`` and the
    ``_presolving`` flag. ``_LOOP_STATE`` names the attributes of the running walk that a
    presolve must leave as they were (the step, its warm start, counters).
    """

    _LOOP_STATE: ClassVar[tuple[str, ...]]

    def prepare(self, plan: StepPlan, x_start: NDArray[np.float64]) -> SolveResult:
        """Solve ``plan`` once from ``x_start`` at its start, off-line, as a warm start.

        The first solve of a step otherwise starts cold (many more iterations). Calling this
        for every step before the walk (with the nominal start state, e.g.
        ``gait_mpc.targets.nominal_start_state``) moves that work out of the control loop;
        it uses only the plan and does not count as a solve.
        """
        mpc: Any = self
        saved = {name: getattr(mpc, name) for name in self._LOOP_STATE}
        mpc._prev, mpc._w_prev, mpc._stance, mpc._step = None, None, None, None
        mpc._fallback_streak = 0
        nominal = mpc._nominal.pop(plan.index, None)
        mpc._presolving = True
        try:
            result = mpc.solve(plan.t_start_s, x_start, plan)
            if not result.held and mpc._prev is not None:
                mpc._nominal[plan.index] = mpc._prev
            elif nominal is not None:
                mpc._nominal[plan.index] = nominal
        finally:
            mpc._presolving = False
            for name, value in saved.items():
                setattr(mpc, name, value)
        if result.held:   # the full solver cannot solve this step: no fallbacks at first
            mpc._fallback_streak = max(mpc._fallback_streak, FALLBACK_STREAK)
        return result

    def _take_nominal(self, index: int) -> None:
        """A step's first control step: its presolve as the warm start.

        The presolve's active set becomes the real-time iteration's guess; the last one
        belongs to the last step's problem.
        """
        mpc: Any = self
        mpc._prev = mpc._nominal.get(index)
        if mpc._prev is not None and mpc._rti is not None:
            mpc._rti.guess_active(mpc._prev['lam_g'])


class EndpointMpc(Presolving):
    """The end-point NMPC: problem and solver built once, ``solve`` per control step.

    Args:
        model: a ``gait_model.BipedModel`` (uses ``f_inverse``, ``f_swing_ankle``,
            ``f_input_matrix``).
        settings: weights, bounds, horizon and solver.
        reference: optional tracking trajectory (``ReferenceFn``); used when
            ``settings.w_tracking > 0``. Without it the analytic ballistic reference of each
            step is built (``gait_reference``) when ``tracking_reference='ballistic'``.
    """

    _LOOP_STATE: ClassVar[tuple[str, ...]] = (
        '_prev', '_w_prev', '_stance', '_step', '_y_start', '_x_start', '_step_constants',
        'solves', 'failures', 'deadline_misses', 'rti_fallbacks', '_fallback_streak')

    def __init__(self, model: Any, settings: MpcSettings,
                 reference: ReferenceFn | None = None) -> None:
        self.model = model
        self.settings = settings
        self.ocp = EndpointOcp(model, settings)
        if settings.mode == 'tracking' and reference is None:
            raise InfeasibleSettingsError(
                'mode=tracking needs the capture frames as reference (mocap_file)')
        self.reference = reference
        self._f_sw = FastFunction(model.f_swing_ankle)   # (one call per control step)
        self._f_inv = model.f_inverse
        # Torques of a whole rollout in one call: inverse dynamics mapped over the knots,
        # then the actuated map (the initial guess is built every solve).
        n = settings.knots
        zs, dzs, acc = (ca.SX.sym(name, N_COORDINATES, n) for name in ('z', 'dz', 'a'))
        self._f_torques_map = ca.Function(
            'rollout_torques', [zs, dzs, acc],
            [ca.mtimes(ca.DM(self.ocp.cinv), model.f_inverse.map(n)(zs, dzs, acc))]).expand()
        lo, hi = settings.torque_bounds()
        self._tau_lo = np.array(lo)
        self._tau_hi = np.array(hi)
        # Constants of every solve, built once: weights, the constraint-bound templates
        # (torque rows fixed, state rows filled per solve) and the variable-bound templates.
        self._weights = np.array([settings.w_effort, settings.w_torque_rate,
                                  settings.w_terminal_angle, settings.w_terminal_rate,
                                  settings.w_tracking])
        self._zero_ref = np.zeros((n, N_COORDINATES))
        self._lbg0, self._ubg0 = self.ocp.bounds(
            torque_lo=self._tau_lo, torque_hi=self._tau_hi, knee=(0.0, 0.0), hip=(0.0, 0.0),
            ground=np.zeros(n))
        self._state_rows = np.flatnonzero(self.ocp._kinds == 'state')
        self._lbx0 = np.full(self.ocp.layout.n_x, -np.inf)
        self._ubx0 = np.full(self.ocp.layout.n_x, np.inf)
        lay = self.ocp.layout
        self._n_stage = lay.knots * (lay.NXS + lay.NUS)
        self._p_template, self._p_slices = self._parameter_template()
        self._rti: Any = None
        if settings.solver == 'rti':
            from gait_mpc.rti import RtiSolver
            self._rti = RtiSolver(self.ocp, jit=settings.jit)
        self.solves = 0
        self.failures = 0
        self.deadline_misses = 0
        self.rti_fallbacks = 0
        """Real-time iterations whose result failed the check (the full solver ran)."""
        self.rti_fallback = True
        """Run the full solver when a real-time iteration fails its check (default). Off
        (``timing: realtime``): a finite iterate is used as it is (``ACCEPTABLE``) and one
        that is not holds the last plan: no control step waits for a full solve."""
        self._presolving = False
        self._ballistic: dict[int, Any] = {}
        self.reset()

    # -- state carried between solves -------------------------------------------------
    def reset(self) -> None:
        """Forget the warm starts, the prepared steps and the previous torque (a new walk)."""
        self._nominal: dict[int, dict[str, Any]] = {}
        self._prev: dict[str, Any] | None = None
        self._w_prev: NDArray[np.float64] | None = None
        self._stance: Stance | None = None
        self._step: int | None = None
        self._y_start = 0.0
        self._x_start: NDArray[np.float64] | None = None
        self._step_constants: dict[str, Any] = {}
        self._fallback_streak = 0

    def _carry_previous_torque(self, plan: StepPlan) -> None:
        if self._w_prev is not None and self._stance is not None and \
                Stance(plan.stance) != self._stance:
            tau = torques_from_inputs(self._w_prev, self._stance)
            self._w_prev = inputs_from_torques(tau, plan.stance)
            self._w_prev[5] = 0.0

    # -- one solve -----------------------------------------------------------------------
    def solve(self, t_s: float, x: NDArray[np.float64], plan: StepPlan) -> SolveResult:
        """One control step: plan to the end of ``plan`` from the measured state ``x``.

        Args:
            t_s: current stamp on the run clock (s); the step ends at ``plan.t_end_s``.
            x: measured state ``[z, dz]`` (rad, rad/s), shape (10,), model coordinates of
                ``plan.stance``.
            plan: the active step (quantised to the control grid by the caller).

        Returns:
            A ``SolveResult``; never raises on solver failure.
        """
        t_cpu = time.thread_time()   # (read first: only the wall clock times the solve)
        t_wall = time.perf_counter()
        s = self.settings
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != 2 * N_COORDINATES:
            raise ValueError(f'state must have 10 values [z, dz], got {x.size}')
        if not np.isfinite(x).all():
            self.solves += 1
            self.failures += 1
            return self._hold(t_s, np.nan_to_num(x), plan, (t_wall, t_cpu),
                              plan.t_end_s - t_s, status=SolveStatus.FAILED,
                              status_text='non-finite state')
        new_step = plan.index != self._step
        if new_step:
            self._carry_previous_torque(plan)
            self._take_nominal(plan.index)
            self._step = plan.index
            self._stance = Stance(plan.stance)
            self._x_start = x.copy()
            self._y_start = self._swing_height(x[:N_COORDINATES])
            self._step_constants = self._constants_of(plan)
        remaining = plan.t_end_s - t_s
        n = s.knots
        if remaining <= 1e-9:
            return self._hold(t_s, x, plan, (t_wall, t_cpu), remaining,
                              status=SolveStatus.SUCCESS, count=False)

        const = self._step_constants
        h = self._grid(remaining)
        tau = np.cumsum(h)
        ocp = self.ocp
        w_prev5 = np.zeros(N_ACTUATED) if self._w_prev is None else self._w_prev[:N_ACTUATED]
        rate_scale = np.empty(n)
        rate_scale[0] = 0.0 if self._w_prev is None else 1.0 / s.period_s
        rate_scale[1:] = 1.0 / np.maximum(h[:-1], s.period_s)
        reference = const['reference']
        if reference is not None:
            ref = np.asarray(reference(t_s + tau, plan), dtype=float).reshape(n, -1)
        else:
            ref = self._zero_ref
        p = self._params(x, plan, h, rate_scale, w_prev5, const['mask'], ref)
        y_now = self._swing_height(x[:N_COORDINATES])
        lbg, ubg = self._bounds(t_s, tau, x, plan, y_now)
        self.solves += 1
        sol: dict[str, Any] | None = None
        torques: NDArray[np.float64] | None = None
        iterations = 0
        # Real-time iteration on every control step that has a plan to start from: the
        # previous solution, or at a step's first control step its presolve (``prepare``);
        # the full solver only without one (or as the fallback).
        breaker = self._rti is not None and self._fallback_streak >= FALLBACK_STREAK
        use_rti = self._rti is not None and s.warm_start != 'none' and (
            self._prev is not None or breaker)
        ran_full = False
        if use_rti:
            a_init = (self._shifted_accelerations(self._prev, t_s, tau, h)
                      if self._prev is not None else
                      hermite_accelerations(x, plan.zT, plan.dzT, tau, h))
            sol, torques, iterations, status_text = self._solve_rti(
                a_init, p, lbg, ubg, max_steps=1 if breaker else s.rti_max_steps)
            success = sol is not None and status_text == 'RTI'
            unified = ''
        if sol is None and ((self.rti_fallback and not breaker) or not use_rti):
            ran_full = True
            if use_rti:
                x_init, lam_g, lam_x = self._rollout(a_init, h, x), None, None
            else:
                x_init, lam_g, lam_x = self._initial_guess(t_s, tau, h, x, plan)
            lbx, ubx = self._var_bounds(x, w_prev5)
            args: dict[str, Any] = {'x0': x_init, 'p': p, 'lbg': lbg, 'ubg': ubg,
                                    'lbx': lbx, 'ubx': ubx}
            if lam_g is not None and s.solver not in ('fatrop', 'rti'):
                args['lam_g0'] = lam_g
                args['lam_x0'] = lam_x
            warm = lam_g is not None or (s.solver in ('fatrop', 'rti')
                                         and self._prev is not None
                                         and s.warm_start != 'none')
            # with the real-time iteration (the default) a control step's full solve stops
            # at the wall-clock budget: IPOPT, not FATROP (no time limit); the presolves
            # keep FATROP, and so does `mpc.solver: fatrop` (chosen as it is)
            solver = (ocp.bounded_solver if s.solver == 'rti' and not self._presolving
                      else ocp.warm_solver if warm else ocp.solver)
            try:
                sol = solver(**args)
                stats = solver.stats()
                ok_numeric = True
            except RuntimeError:
                sol, stats, ok_numeric = None, {'return_status': 'exception'}, False
            status_text = str(stats.get('return_status', ''))
            unified = str(stats.get('unified_return_status', ''))
            if status_text.lstrip('-').isdigit():
                status_text = unified
            iterations += int(stats.get('iter_count', 0))
            if not ok_numeric:
                sol = None
            success = bool(stats.get('success', False)) or status_text in _IPOPT_OK
        if use_rti and torques is not None and sol is not None:
            # An accepted real-time iteration was checked already (finite, violation).
            v, violation, finite = sol['x'], sol['violation'], True
        else:
            v, violation, finite = solution_quality(sol, lbg, ubg)
        success = finite and success
        unchecked = status_text == 'RTI_UNCHECKED'
        usable = finite and (violation <= _FEASIBILITY_TOL or unchecked) and (
            success or status_text in _IPOPT_ACCEPTABLE or unified in _LIMITED
            or s.solver == 'sqp_rti' or unchecked)
        ok = usable and v is not None and sol is not None
        if ran_full or status_text == 'RTI':
            self._fallback_streak = 0 if ok else self._fallback_streak + 1
        if not ok:
            self.failures += 1
            return self._hold(t_s, x, plan, (t_wall, t_cpu), remaining,
                              status=SolveStatus.FAILED,
                              iterations=iterations, status_text=status_text,
                              violation=violation)
        _, zk, dzk, _ = ocp.layout.unpack(v, ocp.torque_scale)
        if torques is None:
            torques = ocp.f_torques(v, p).full()
        w6 = np.zeros(N_INPUTS)
        w6[:N_ACTUATED] = torques[0]
        self._prev = {'t': t_s, 'tau': tau.copy(), 'v': v.copy(), 'torques': torques,
                      'lam_g': _flat(sol['lam_g']), 'lam_x': _flat(sol['lam_x']),
                      'x': x.copy()}
        self._w_prev = w6.copy()
        elapsed = time.perf_counter() - t_wall
        late = elapsed > s.deadline
        if late:
            self.deadline_misses += 1
        if success and not late:
            status = SolveStatus.SUCCESS
        elif success:
            status = SolveStatus.LATE
        else:
            status = SolveStatus.ACCEPTABLE
        times = np.concatenate([[t_s], t_s + tau])
        return SolveResult(
            stamp_s=t_s, step_index=plan.index, stance=Stance(plan.stance), success=success,
            status=status, iterations=iterations, solve_time_s=elapsed,
            cpu_time_s=time.thread_time() - t_cpu, cost=float(sol['f']), w=w6,
            prediction_times_s=times, prediction=zk, prediction_rates=dzk, horizon=n,
            remaining_s=remaining, late=late, max_violation=violation,
            solver_status=status_text, torques_plan=torques)

    # -- pieces ---------------------------------------------------------------------------
    def _swing_height(self, z: NDArray[np.float64]) -> float:
        """Height of the swing ankle above the stance ankle (m) at the coordinates ``z``."""
        return float(self._f_sw.call(z)[0][0, 1])

    def _grid(self, remaining: float) -> NDArray[np.float64]:
        n = self.settings.knots
        h0 = min(self.settings.period_s, remaining)
        if n == 1:
            return np.array([remaining])
        rest = max(remaining - h0, 0.0) / (n - 1)
        h = np.full(n, rest)
        h[0] = h0
        return h

    def _parameter_template(self) -> tuple[NDArray[np.float64], dict[str, slice] | None]:
        """The NLP parameter vector with its per-solve parts zero, and where those parts go.

        The constant parts (weights, model constants) are those of ``OcpLayout.params``. The
        slices follow its documented order; they are checked against ``params`` here once
        (``None``: not matching, every solve then calls ``params``).
        """
        lay, n, nz = self.ocp.layout, self.settings.knots, N_COORDINATES

        def assemble(x0: NDArray, zT: NDArray, dzT: NDArray, h: NDArray, rate: NDArray,
                     w_prev: NDArray, mask: NDArray, ref: NDArray) -> NDArray[np.float64]:
            return lay.params(x0=x0, zT=zT, dzT=dzT, h=h, rate_scale=rate, w_prev=w_prev,
                              weights=self._weights, mask=mask, ref=ref,
                              consts=self.ocp.consts)

        template = assemble(np.zeros(2 * nz), np.zeros(nz), np.zeros(nz), np.zeros(n),
                            np.zeros(n), np.zeros(N_ACTUATED), np.zeros(nz),
                            np.zeros((n, nz)))
        o = 2 * nz
        slices = {'x0': slice(0, o), 'zT': slice(o, o + nz), 'dzT': slice(o + nz, o + 2 * nz)}
        o += 2 * nz
        slices.update(h=slice(o, o + n), rate=slice(o + n, o + 2 * n),
                      w_prev=slice(o + 2 * n, o + 2 * n + N_ACTUATED))
        o += 2 * n + N_ACTUATED + len(self._weights)
        slices.update(mask=slice(o, o + nz), ref=slice(o + nz, o + nz + n * nz))
        # The check: distinct values everywhere, both ways.
        probe = np.arange(1.0, 2 * nz + 2 * nz + 2 * n + N_ACTUATED + nz + n * nz + 1)
        parts = np.split(probe, np.cumsum([2 * nz, nz, nz, n, n, N_ACTUATED, nz]))
        sl = slices
        expected = assemble(*parts[:7], parts[7].reshape(n, nz))
        got = template.copy()
        for key, part in zip(('x0', 'zT', 'dzT'), parts[:3], strict=True):
            got[sl[key]] = part
        got[sl['h']] = np.sqrt(parts[3])
        got[sl['rate']] = np.sqrt(parts[4])
        got[sl['w_prev']] = parts[5]
        got[sl['mask']] = parts[6]
        got[sl['ref']] = parts[7]
        return template, (slices if np.array_equal(got, expected) else None)

    def _params(self, x: NDArray, plan: StepPlan, h: NDArray, rate_scale: NDArray,
                w_prev5: NDArray, mask: NDArray, ref: NDArray) -> NDArray[np.float64]:
        """``OcpLayout.params`` of one solve (the same vector, filled into the template)."""
        sl = self._p_slices
        if sl is None:
            return self.ocp.layout.params(
                x0=x, zT=plan.zT, dzT=plan.dzT, h=h, rate_scale=rate_scale, w_prev=w_prev5,
                weights=self._weights, mask=mask, ref=ref, consts=self.ocp.consts)
        p = self._p_template.copy()
        p[sl['x0']] = x
        p[sl['zT']] = plan.zT
        p[sl['dzT']] = plan.dzT
        p[sl['h']] = np.sqrt(h)
        p[sl['rate']] = np.sqrt(rate_scale)
        p[sl['w_prev']] = w_prev5
        p[sl['mask']] = mask
        p[sl['ref']] = np.ravel(ref)
        return p

    def _constants_of(self, plan: StepPlan) -> dict[str, Any]:
        """What stays fixed during a step: reference, mask, boundary ranges and heights.

        Needs ``self._x_start`` and ``self._y_start`` of the step.
        """
        s = self.settings
        # Tracking mode follows the capture on every coordinate; predictive mode tracks only
        # what the settings name, on a reference built from the boundary values.
        tracked = tuple(range(N_COORDINATES)) if s.mode == 'tracking' else s.tracked
        reference = self._reference_for(plan) if tracked else None
        mask = np.zeros(N_COORDINATES)
        if reference is not None:
            mask[list(tracked)] = 1.0
        zs = [plan.z0, plan.zT]
        if self._x_start is not None:
            zs.append(self._x_start[:N_COORDINATES])
        knee = [z[1] - z[3] for z in zs] + [z[2] - z[4] for z in zs]
        hip = [z[1] - z[0] for z in zs] + [z[2] - z[0] for z in zs]
        y_plan0 = self._swing_height(plan.z0)
        y_planT = self._swing_height(plan.zT)
        return {
            'reference': reference, 'mask': mask,
            'knee': (min(knee), max(knee)), 'hip': (min(hip), max(hip)),
            'y0': min(0.0, y_plan0, self._y_start) - s.ground_tolerance_m,
            'yT': min(0.0, y_planT) - s.ground_tolerance_m,
            'toe': (plan.t_toe_off_s - plan.t_start_s) / plan.duration_s,
        }

    def _bounds(self, t_s: float, tau: NDArray, x: NDArray, plan: StepPlan,
                y_now: float) -> tuple[NDArray, NDArray]:
        """``(lbg, ubg)`` of this solve (``EndpointOcp.bounds``, from the step constants).

        ``y_now``: the swing-ankle height of ``x`` (m).
        """
        s = self.settings
        c = self._step_constants
        knee_x = (x[1] - x[3], x[2] - x[4])
        hip_x = (x[1] - x[0], x[2] - x[0])
        tol = s.range_tolerance_rad
        knee_rng = (min(s.knee_flexion_min_rad, min(c['knee'][0], *knee_x) - tol),
                    max(s.knee_flexion_max_rad, max(c['knee'][1], *knee_x) + tol))
        hip_rng = (min(s.hip_flexion_min_rad, min(c['hip'][0], *hip_x) - tol),
                   max(s.hip_flexion_max_rad, max(c['hip'][1], *hip_x) + tol))
        y0, yT, toe = c['y0'], c['yT'], c['toe']
        frac = (t_s + tau - plan.t_start_s) / plan.duration_s
        start = s.clearance_start
        n = s.knots
        lo = np.empty((n, EndpointOcp.N_STATE_G))
        hi = np.empty((n, EndpointOcp.N_STATE_G))
        lo[:, 0:2], hi[:, 0:2] = knee_rng
        lo[:, 2:4], hi[:, 2:4] = hip_rng
        if s.toe_off_hold and 0.0 < toe < s.clearance_end:
            start = max(start, toe)
            hi[:, 4] = np.where(frac < toe, max(y0, y_now) + 2 * s.ground_tolerance_m,
                                np.inf)
        else:
            hi[:, 4] = np.inf
        ground = clearance_profile(frac, y0=y0, yT=yT, height_m=s.clearance_m,
                                   start=start, end=s.clearance_end)
        ground[0] = min(ground[0], y_now - s.ground_tolerance_m)
        lo[:, 4] = ground
        lbg = self._lbg0.copy()
        ubg = self._ubg0.copy()
        lbg[self._state_rows] = lo.reshape(-1)
        ubg[self._state_rows] = hi.reshape(-1)
        return lbg, ubg

    def _var_bounds(self, x: NDArray, w_prev: NDArray) -> tuple[NDArray, NDArray]:
        """``EndpointOcp.var_bounds`` from the templates."""
        ocp = self.ocp
        nxs = ocp.layout.NXS
        x0 = np.concatenate([x[:N_COORDINATES], x[N_COORDINATES:] / RATE_SCALE,
                             np.asarray(w_prev, dtype=float) / ocp.torque_scale])
        lbx = self._lbx0.copy()
        ubx = self._ubx0.copy()
        lbx[:nxs] = x0
        ubx[:nxs] = x0
        return lbx, ubx

    def _solve_rti(self, a_init: NDArray, p: NDArray, lbg: NDArray, ubg: NDArray,
                   max_steps: int) -> tuple[dict[str, Any] | None, NDArray | None, int, str]:
        """Real-time iteration from the shifted previous solution (``gait_mpc.rti``).

        Returns ``(solution like nlpsol's or None, torques (N, 5), steps, status)``; ``None``
        when the iterate fails the check (non-finite, a QP failure, or a constraint violated
        by more than the feasibility tolerance after ``rti_max_steps`` steps): the caller
        then runs the full solver.
        """
        try:
            res = self._rti.solve(a_init / ACC_SCALE, p, lbg, ubg, max_steps=max_steps,
                                  tol=_FEASIBILITY_TOL)
        except RuntimeError:
            self.rti_fallbacks += 1
            return None, None, 0, 'RTI_EXCEPTION'
        sol = {'x': res.x, 'g': res.g, 'f': res.f, 'lam_g': res.lam_g,
               'lam_x': np.zeros(res.x.size), 'violation': res.violation}
        if not (res.finite and res.qp_ok and res.violation <= _FEASIBILITY_TOL):
            self.rti_fallbacks += 1
            if not self.rti_fallback and res.finite and res.qp_ok:
                return sol, res.torques, res.steps, 'RTI_UNCHECKED'
            return None, None, res.steps, 'RTI_FALLBACK'
        return sol, res.torques, res.steps, 'RTI'

    def _initial_guess(self, t_s: float, tau: NDArray, h: NDArray, x: NDArray,
                       plan: StepPlan) -> tuple[NDArray, NDArray | None, NDArray | None]:
        prev = self._prev
        mode = self.settings.warm_start
        if mode != 'none' and prev is not None:
            v = self._shifted(prev, t_s, tau, h, x)
            if mode == 'primal_dual':
                return v, prev['lam_g'], prev['lam_x']
            return v, None, None
        a = hermite_accelerations(x, plan.zT, plan.dzT, tau, h)
        return self._rollout(a, h, x), None, None

    def _rollout(self, a: NDArray, h: NDArray, x: NDArray) -> NDArray[np.float64]:
        """Decision vector of accelerations ``a`` integrated from ``x`` (dynamics hold)."""
        ocp = self.ocp
        n = len(h)
        z, dz = integrate_accelerations(x, a, h)
        w = np.empty((n + 1, N_ACTUATED))
        w[0] = np.zeros(N_ACTUATED) if self._w_prev is None else self._w_prev[:N_ACTUATED]
        w[1:] = np.array(self._f_torques_map(z[:-1].T, dz[:-1].T, np.asarray(a).T)).T
        return ocp.layout.pack(a, z, dz, w, ocp.torque_scale)

    def _shifted(self, prev: dict[str, Any], t_s: float, tau: NDArray, h: NDArray,
                 x: NDArray) -> NDArray[np.float64]:
        """Previous plan resampled at the new knots, re-integrated from the measured state."""
        return self._rollout(self._shifted_accelerations(prev, t_s, tau, h), h, x)

    def _shifted_accelerations(self, prev: dict[str, Any], t_s: float, tau: NDArray,
                               h: NDArray) -> NDArray[np.float64]:
        """The previous plan's accelerations (rad/s^2) sampled mid-interval on the new knots.

        Shape (N, 5).
        """
        a_p = ACC_SCALE * prev['v'][:self._n_stage].reshape(
            self.settings.knots, -1)[:, self.ocp.layout.NXS:]
        t_knots_prev = prev['t'] + np.concatenate([[0.0], prev['tau']])
        t_mid = t_s + np.concatenate([[0.0], tau[:-1]]) + 0.5 * h
        idx = np.clip(np.searchsorted(t_knots_prev, t_mid, side='right') - 1, 0,
                      len(a_p) - 1)
        return a_p[idx]

    def _reference_for(self, plan: StepPlan) -> ReferenceFn | None:
        if self.settings.mode == 'tracking':
            return self.reference  # the capture frames (required in tracking mode)
        kind = self.settings.tracking_reference
        if kind == 'linear':
            return _linear_reference
        if plan.index not in self._ballistic:
            self._ballistic[plan.index] = _ballistic_reference(self.model, plan)
        return self._ballistic[plan.index]

    def _hold(self, t_s: float, x: NDArray, plan: StepPlan, t0: tuple[float, float],
              remaining: float,
              *, status: int, iterations: int = 0, status_text: str = '',
              violation: float = 0.0, count: bool = True) -> SolveResult:
        """Shift the last plan to ``t_s`` (or hold the last torque); never raises."""
        w6 = np.zeros(N_INPUTS)
        prev = self._prev
        if prev is not None:
            t_knots = prev['t'] + np.concatenate([[0.0], prev['tau'][:-1]])
            k = int(np.clip(np.searchsorted(t_knots, t_s, side='right') - 1, 0,
                            len(t_knots) - 1))
            w6[:N_ACTUATED] = prev['torques'][k]
        elif self._w_prev is not None:
            w6[:N_ACTUATED] = self._w_prev[:N_ACTUATED]
        held = status == SolveStatus.FAILED
        if held:
            self._w_prev = w6.copy()
        elapsed = time.perf_counter() - t0[0]
        late = count and elapsed > self.settings.deadline
        if late:
            self.deadline_misses += 1
        zeros = np.zeros((1, N_COORDINATES))
        return SolveResult(
            stamp_s=t_s, step_index=plan.index, stance=Stance(plan.stance),
            success=not held, status=status, iterations=iterations, solve_time_s=elapsed,
            cpu_time_s=time.thread_time() - t0[1], cost=math.nan, w=w6,
            prediction_times_s=np.array([t_s]),
            prediction=x[None, :N_COORDINATES] + zeros,
            prediction_rates=x[None, N_COORDINATES:] + zeros,
            horizon=self.settings.knots if count else 0, remaining_s=remaining, held=held,
            late=late, max_violation=violation, solver_status=status_text)


def _flat(value: Any) -> NDArray[np.float64]:
    """A CasADi DM or array as a flat float array."""
    if isinstance(value, ca.DM):
        return value.full().reshape(-1)
    return np.asarray(value, dtype=float).reshape(-1)


def hermite_accelerations(x: NDArray, zT: NDArray, dzT: NDArray, tau: NDArray,
                          h: NDArray) -> NDArray[np.float64]:
    """Cold-start guess: accelerations (N, 5) of a cubic Hermite, sampled mid-interval.

    The cubic runs from ``x`` to ``(zT, dzT)`` over ``tau[-1]``.
    """
    T = float(tau[-1])
    z0, dz0 = x[:N_COORDINATES], x[N_COORDINATES:]
    zT = np.asarray(zT, dtype=float)
    dzT = np.asarray(dzT, dtype=float)
    # z(t) = z0 + dz0 t + c2 t^2 + c3 t^3
    c2 = (3 * (zT - z0) - (2 * dz0 + dzT) * T) / T ** 2
    c3 = (-2 * (zT - z0) + (dz0 + dzT) * T) / T ** 3
    t_mid = np.concatenate([[0.0], tau[:-1]]) + 0.5 * h
    return 2 * c2[None, :] + 6 * c3[None, :] * t_mid[:, None]


def _linear_reference(times_s: NDArray[np.float64], plan: StepPlan) -> NDArray[np.float64]:
    """Straight line in posture space from ``plan.z0`` to ``plan.zT`` (boundary values only)."""
    s = np.clip((np.asarray(times_s, dtype=float) - plan.t_start_s) / plan.duration_s, 0.0, 1.0)
    return (1.0 - s)[:, None] * plan.z0[None, :] + s[:, None] * plan.zT[None, :]


def _ballistic_reference(model: Any, plan: StepPlan) -> ReferenceFn | None:
    """The analytic ballistic step of ``plan`` (seed section 4.6) as a reference, if available."""
    try:
        from gait_model.dynamics import linearisation
        from gait_reference.boundary_value import ballistic_step
    except ImportError:
        return None
    B1, A = linearisation(model.params)
    step = ballistic_step(B1, A, plan.z0, plan.zT, plan.duration_s, model.params.g)

    def ref(times_s: NDArray[np.float64], _plan: StepPlan) -> NDArray[np.float64]:
        t = np.clip(np.asarray(times_s, dtype=float) - plan.t_start_s, 0.0, plan.duration_s)
        z, _ = step.evaluate(t)
        return np.asarray(z, dtype=float)

    return ref
