"""The plant with double support: each step is double support until toe off, then single.

``DoubleSupportPlant`` extends ``gait_plant.plant.Plant`` (single support, stance ankle
pinned) with the double-support phase of ``gait_model.double_support``: from a step's start
(heel strike of the new stance leg) to the plan's ``t_toe_off_s`` the trailing leg stands on
its toe (massless foot pivoting about a fixed toe point) and the closed chain is integrated by
RK4 at the internal rate on the KKT (index-1) dynamics with Baumgarte stabilisation, the
position and velocity projected back onto the constraint after every internal step. At toe
off the toe reaction is released (a smooth transition: no velocity jump) and the inherited
single-support integration takes over, with the trailing ankle torque ``P2`` set to zero.

Heel strike (``change_stance``): ``gait_model.double_support.heel_strike`` with the plant's
``impact`` setting: ``'relabel'`` (velocities kept, then projected onto the new toe
constraint) or ``'impact'`` (rigid impact with both post-impact contacts, the landing knee
braced by default). The toe point of
the new double support is ``DoubleSupportModel.toe_point`` of the post-impact posture.

Logged for tests and reports: the ground reactions at every internal double-support step
(``grf``: time, toe force, stance-ankle force, N), tension at the toe (``Fy < 0``) and heel
penetration in double support (trailing ankle below ``DoubleSupportModel.heel_floor``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from gait_contract.joints import N_COORDINATES, N_INPUTS, STATE_DIM, Stance
from gait_contract.records import StepPlan
from gait_model.double_support import (
    DoubleSupportModel,
    FootGeometry,
    HeelRocker,
    HeelStrike,
    build_double_support,
    heel_strike,
    toe_contact_end_s,
)
from gait_plant.integrator import FastFunction, compile_function
from gait_plant.plant import Plant, PlantSettings

__all__ = ['DEFAULT_BAUMGARTE_HZ', 'DoubleSupportLog', 'DoubleSupportPlant', 'Phase']

DEFAULT_BAUMGARTE_HZ = 20.0
"""Baumgarte rate ``omega`` (1/s) of the constraint stabilisation (critically damped)."""

PROJECTION_ITERATIONS = 3
"""Gauss-Newton steps of the compiled position projection (an RK4 step leaves a residual
of about 1e-9 m; each step squares it)."""

_NZ = N_COORDINATES
_EPS_S = 1e-9
_PROJECTION_TOL_M = 1e-9
"""Largest residual (m) after the compiled projection; more: the step-by-step numpy
projection runs (and says when the toe is out of reach)."""


class Phase:
    """Names of the phases of a step."""

    DOUBLE = 'double_support'
    SINGLE = 'single_support'


@dataclass
class DoubleSupportLog:
    """What the plant saw in double support (all internal steps of all steps)."""

    times_s: list[float] = field(default_factory=list)
    toe_force: list[NDArray[np.float64]] = field(default_factory=list)
    """Ground reaction at the trailing toe ``[Fx, Fy]`` (N) per internal step."""
    stance_force: list[NDArray[np.float64]] = field(default_factory=list)
    """Ground reaction on the stance ankle ``[Rx, Ry]`` (N) per internal step."""
    tension_samples: int = 0
    """Internal steps with the toe pulling on the ground (``Fy < 0``)."""
    heel_samples: int = 0
    """Internal steps with the trailing heel below the ground (ankle below the phase's
    ``heel_floor`` minus the plant's ground tolerance)."""
    max_constraint_m: float = 0.0
    """Largest constraint residual before projection (m)."""
    heel_strikes: list[HeelStrike] = field(default_factory=list)
    start_rate_change: float = 0.0
    """Largest rate change (rad/s) when the first state was projected onto the constraint."""

    def arrays(self) -> tuple[NDArray, NDArray, NDArray]:
        """``(times (k,), toe force (k, 2), stance force (k, 2))``."""
        return (np.array(self.times_s), np.array(self.toe_force).reshape(-1, 2),
                np.array(self.stance_force).reshape(-1, 2))


class DoubleSupportPlant(Plant):
    """``Plant`` with a double-support phase at the start of every step.

    Args:
        model: a ``gait_model.BipedModel``.
        settings: rates, integrator, stance-change mode (``impact``) as for ``Plant``.
        foot: the trailing foot (default from the subject's height).
        baumgarte_hz: constraint stabilisation rate ``omega`` (1/s), >= 0.
        brace_knee: with ``impact='impact'`` the landing knee is braced through the impact
            (``gait_model.double_support.contact_impact``), as ``landing_plans`` assumes.
        toe_off_lead_s: the toe is released this long (s, >= 0) before each plan's
            ``t_toe_off_s`` (not before the step start); default 0. The double-support MPC's
            ``mpc.double_support.toe_off_lead_s`` must be the same.
        toe_off_lead_fraction: and, added to that lead, this fraction (0 <= v < 1) of each
            plan's heel strike to toe off (``gait_model.double_support.toe_contact_end_s``);
            default 0. The MPC's ``mpc.double_support.toe_off_lead_fraction`` must be the
            same.
        rocker: the stance foot's heel rocker in double support (default off: the stance
            ankle pinned at the heel strike). With one the stance ankle moves by
            ``HeelRocker.offset`` from the heel strike to the end of the toe contact, the
            equations are those of its (translating) frame and the toe point, fixed on the
            ground, moves in it.

    Attributes:
        ds: the double-support model.
        phase: ``Phase.DOUBLE`` or ``Phase.SINGLE``.
        toe: toe point of the current double support, relative to the stance ankle (m)
            (with a rocker: at the current time).
        stance_ankle: the stance ankle in the world plane (m), with the rocker's offset.
        heel_floor_m: lowest trailing-ankle height of the current double support (m).
        t_toe_off_s: end of the current double support (s, run clock).
        log: ``DoubleSupportLog``.
    """

    def __init__(self, model: Any, settings: PlantSettings | None = None, *,
                 foot: FootGeometry | None = None,
                 baumgarte_hz: float = DEFAULT_BAUMGARTE_HZ, brace_knee: bool = True,
                 toe_off_lead_s: float = 0.0, toe_off_lead_fraction: float = 0.0,
                 rocker: HeelRocker | None = None) -> None:
        super().__init__(model, settings)
        self.rocker = rocker if rocker is not None else HeelRocker()
        if not (math.isfinite(toe_off_lead_s) and toe_off_lead_s >= 0):
            raise ValueError(f'toe_off_lead_s {toe_off_lead_s}: expected a finite number >= 0')
        self.toe_off_lead_s = float(toe_off_lead_s)
        if not (math.isfinite(toe_off_lead_fraction) and 0.0 <= toe_off_lead_fraction < 1.0):
            raise ValueError(f'toe_off_lead_fraction {toe_off_lead_fraction}: expected a '
                             'number in [0, 1)')
        self.toe_off_lead_fraction = float(toe_off_lead_fraction)
        if not (math.isfinite(baumgarte_hz) and baumgarte_hz >= 0):
            raise ValueError(f'baumgarte_hz {baumgarte_hz}: expected a finite number >= 0')
        self.ds: DoubleSupportModel = build_double_support(model, foot)
        self.baumgarte_hz = float(baumgarte_hz)
        self.brace_knee = bool(brace_knee)
        x = ca.SX.sym('x', STATE_DIM)
        w = ca.SX.sym('w', N_INPUTS)
        p = ca.SX.sym('p', 2)
        h = ca.SX.sym('h')
        om = self.baumgarte_hz

        def f(xx: ca.SX) -> ca.SX:
            return self.ds.f_ode(xx, w, p, om)

        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x_rk4 = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if self.rocker.active:
            # per internal step the toe point, its rate and acceleration in the stance
            # ankle's frame at the step's start, middle and end (the RK4 stages)
            P = ca.SX.sym('P', 18)

            def fm(xx: ca.SX, j: int) -> ca.SX:
                return self.ds.f_ode_moving(xx, w, P[6 * j:6 * j + 2], P[6 * j + 2:6 * j + 4],
                                            P[6 * j + 4:6 * j + 6], om)

            k1 = fm(x, 0)
            k2 = fm(x + 0.5 * h * k1, 1)
            k3 = fm(x + 0.5 * h * k2, 1)
            k4 = fm(x + h * k3, 2)
            x_rk4 = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            self._rk4 = ca.Function('ds_rk4', [x, w, P, h], [x_rk4])
            kernel = self._step_kernel_moving(x, w, P, h, x_rk4)
        else:
            self._rk4 = ca.Function('ds_rk4', [x, w, p, h], [x_rk4])
            kernel = self._step_kernel(x, w, p, h, x_rk4)
        compiled = compile_function(kernel, 'plant_ds')
        self.compiled = compiled is not None
        """The double-support step runs as compiled C (else on CasADi's virtual machine)."""
        self._kernel = compiled if compiled is not None else kernel
        self._periods: dict[int, FastFunction] = {}
        self._f_input_ds = FastFunction(self.ds.f_input_matrix)   # (once a tick, published)
        self.phase = Phase.SINGLE
        self.toe = np.zeros(2)
        self.toe_flat = np.zeros(2)
        """The toe point relative to the stance ankle's final (flat) position (m)."""
        self.ankle_flat = np.zeros(2)
        """The stance ankle's final (flat-foot) world position (m)."""
        self._roll = (0.0, 0.0)
        """``(t_start, t_flat)`` of the current step's heel rocker (s)."""
        self.heel_floor_m = -math.inf
        self.t_toe_off_s = -math.inf
        self.log = DoubleSupportLog()

    def _step_kernel(self, x: ca.SX, w: ca.SX, p: ca.SX, h: ca.SX,
                     x_rk4: ca.SX) -> ca.Function:
        """One internal double-support step as one function ``(x, w, toe, h) -> (x1, y)``.

        ``x1``: the RK4 step projected onto the toe constraint, the position by
        ``PROJECTION_ITERATIONS`` Gauss-Newton steps (``DoubleSupportModel.project_position``),
        the rates in the kinetic-energy metric (``project_velocity``). ``y`` (7): the
        constraint residual before and after the projection (m), the toe force ``[Fx, Fy]``
        and the stance-ankle force ``[Rx, Ry]`` (N) of ``w`` at ``x1`` (exact KKT solve,
        no Baumgarte term), the trailing ankle's height (m, relative to the stance ankle).
        """
        ds = self.ds
        c_before = ds.f_constraint(x_rk4[:_NZ], p)
        z, G, B_inv_G = self._projected(x_rk4[:_NZ], p)
        dz0 = x_rk4[_NZ:]
        dz = dz0 - B_inv_G * ca.dot(G, dz0) / ca.dot(G, B_inv_G)
        sol = ds.f_forward(z, dz, w, p, 0.0)
        ddz, lam = sol[:_NZ], sol[_NZ]
        F = ds.f_toe_force(z, lam, w[5], p)
        R1 = ds.f_stance_force(z, dz, ddz, lam, w[5], p)
        y = ca.vertcat(c_before, ds.f_constraint(z, p), F, R1,
                       self.model.f_swing_ankle(z)[1])
        return ca.Function('gait_plant_ds_step', [x, w, p, h], [ca.vertcat(z, dz), y])

    def _projected(self, z: ca.SX, p: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """``(z, G, B^-1 G)``: ``z`` projected onto ``|a2 - p| = lf``, the gradient there.

        ``PROJECTION_ITERATIONS`` Gauss-Newton steps; ``B^-1 G`` is for the rates' projection.
        """
        ds = self.ds
        for _ in range(PROJECTION_ITERATIONS):
            G = ds.f_constraint_jacobian(z, p).T
            z = z - G * ds.f_constraint(z, p) / ca.dot(G, G)
        G = ds.f_constraint_jacobian(z, p).T
        return z, G, ca.solve(self.model.f_mass_matrix(z), G)

    def _step_kernel_moving(self, x: ca.SX, w: ca.SX, P: ca.SX, h: ca.SX,
                            x_rk4: ca.SX) -> ca.Function:
        """``_step_kernel`` with the moving stance ankle: ``(x, w, P (18), h) -> (x1, y)``.

        The position projected onto ``|a2 - p(t1)| = lf``, the rates onto ``G dz = n . p'(t1)``
        (kinetic-energy metric), the forces with ``p''(t1)`` (``P[12:18]`` = the step's end).
        """
        ds = self.ds
        p, dp, ddp = P[12:14], P[14:16], P[16:18]
        c_before = ds.f_constraint(x_rk4[:_NZ], p)
        z, G, B_inv_G = self._projected(x_rk4[:_NZ], p)
        dz0 = x_rk4[_NZ:]
        d = self.model.f_swing_ankle(z) - p
        target = ca.dot(d, dp) / ca.sqrt(ca.dot(d, d))
        dz = dz0 - B_inv_G * (ca.dot(G, dz0) - target) / ca.dot(G, B_inv_G)
        sol = ds.f_forward_moving(z, dz, w, p, dp, ddp, 0.0)
        ddz, lam = sol[:_NZ], sol[_NZ]
        F = ds.f_toe_force(z, lam, w[5], p)
        R1 = ds.f_stance_force_moving(z, dz, ddz, lam, w[5], p, ddp)
        y = ca.vertcat(c_before, ds.f_constraint(z, p), F, R1,
                       self.model.f_swing_ankle(z)[1])
        return ca.Function('gait_plant_ds_step_m', [x, w, P, h], [ca.vertcat(z, dz), y])

    def roll_offset(self, t: NDArray[np.float64] | float
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The stance ankle's offset ``b``, ``b'``, ``b''`` (k, 2) at times ``t`` (s)."""
        return self.rocker.offset(t, *self._roll)

    def _toe_columns(self, t0: float, h: float, n: int) -> NDArray[np.float64]:
        """(18, n): ``[p, p', p'']`` at each internal step's start, middle and end."""
        times = t0 + h * np.arange(n)
        out = np.empty((18, n))
        for j, frac in enumerate((0.0, 0.5, 1.0)):
            b, db, ddb = self.roll_offset(times + frac * h)
            out[6 * j:6 * j + 2] = (self.toe_flat[None, :] - b).T
            out[6 * j + 2:6 * j + 4] = -db.T
            out[6 * j + 4:6 * j + 6] = -ddb.T
        return out

    def _set_roll_time(self) -> None:
        """``toe`` and ``stance_ankle`` at ``t_s`` (the rocker's offset then)."""
        if self.rocker.active:
            b = self.roll_offset(self.t_s)[0][0]
            self.toe = self.toe_flat - b
            self.stance_ankle = self.ankle_flat + b

    def _landing_velocity(self) -> NDArray[np.float64] | None:
        """The stance ankle's ``b'`` at ``t_s`` (2,) if the foot rolls then, else ``None``.

        Non-zero at a step's start with ``HeelRocker.profile='quadratic'`` only (the
        smoothstep roll starts at rest: ``None``, the pinned maps exactly).
        """
        if not self.rocker.active:
            return None
        db = self.roll_offset(self.t_s)[1][0]
        return db if np.any(db != 0.0) else None

    def _start_roll(self, plan: StepPlan | None) -> NDArray[np.float64]:
        """The roll of a step that starts now: its window, ``b(t_s)`` (2,).

        From the step start to the end of its toe contact; none without a plan.
        """
        if plan is None or not self.rocker.active:
            self._roll = (0.0, 0.0)
            return np.zeros(2)
        self._roll = (float(plan.t_start_s), self._toe_off(plan))
        return self.roll_offset(self.t_s)[0][0]

    def _period(self, n: int) -> FastFunction:
        """``(x0, w, toe, h) -> (X (10 x n), Y (7 x n))``: ``n`` steps in one call."""
        fast = self._periods.get(n)
        if fast is None:
            x0 = ca.MX.sym('x0', STATE_DIM)
            w = ca.MX.sym('w', N_INPUTS)
            h = ca.MX.sym('h')
            acc = self._kernel.mapaccum('ds_steps', n, [0], [0])
            if self.rocker.active:   # (per-step toe columns)
                p = ca.MX.sym('P', 18, n)
                xs, ys = acc(x0, ca.repmat(w, 1, n), p, ca.repmat(h, 1, n))
            else:
                p = ca.MX.sym('p', 2)
                xs, ys = acc(x0, ca.repmat(w, 1, n), ca.repmat(p, 1, n), ca.repmat(h, 1, n))
            fast = FastFunction(ca.Function(f'ds_{n}', [x0, w, p, h], [xs, ys]))
            if len(self._periods) >= 32:
                self._periods.pop(next(iter(self._periods)))
            self._periods[n] = fast
        return fast

    # -- phases -----------------------------------------------------------------------
    def reset(self, plan: StepPlan, stance_ankle_xy: tuple[float, float] = (0.0, 0.0)) -> None:
        """Start at ``plan``'s start state in double support.

        The rates are projected onto the toe constraint; the change is recorded in
        ``log.start_rate_change``.
        """
        super().reset(plan, stance_ankle_xy)
        self.log = DoubleSupportLog()
        z, dz = self.x[:_NZ], self.x[_NZ:]
        self.toe = self.ds.toe_point(z)
        b0 = self._start_roll(plan)
        self.toe_flat = self.toe + b0
        self.ankle_flat = self.stance_ankle - np.array([b0[0], 0.0])
        self.stance_ankle = self.ankle_flat + b0
        v0 = self._landing_velocity()   # b' at the start (None: at rest)
        if v0 is None:
            projected = self.ds.project_velocity(z, dz, self.toe)
        else:   # G dz = n . p', p' = -b'
            projected = self.ds.project_velocity_moving(z, dz, self.toe, -v0)
        self.log.start_rate_change = float(np.max(np.abs(projected - dz)))
        self.x = np.concatenate([z, projected])
        self._begin_double_support(plan)

    def resume(self, x: NDArray[np.float64], plan: StepPlan, t_s: float) -> None:
        """Take over the state ``x`` at ``t_s`` inside ``plan`` (e.g. to predict from it).

        Double support until the plan's toe off (with the lead), the toe where the trailing
        foot's toe is in that posture: on the ground line, which a rolling stance foot moves
        relative to its ankle (``b_y(t_start) - b_y(t_s)`` above the flat-foot line, the
        heel strike's toe height, as ``reset`` and the heel strike put it).
        """
        self.set_state(x, plan.stance, t_s)
        b = self._start_roll(plan)
        ground = -self.ds.foot.ankle_height_m
        if self.rocker.active:
            b0 = self.roll_offset(float(plan.t_start_s))[0][0]
            ground += float(b0[1] - b[1])
        self.toe = self.ds.toe_point(self.x[:_NZ], ground)
        self.toe_flat = self.toe + b
        self.ankle_flat = self.stance_ankle - b
        self.phase = Phase.DOUBLE
        self.set_toe_off(self._toe_off(plan))

    def set_toe_off(self, t_toe_off_s: float) -> None:
        """End of the current double support (s); at or before ``t_s`` = none."""
        self.t_toe_off_s = float(t_toe_off_s)
        if self.t_toe_off_s <= self.t_s + _EPS_S:
            self.phase = Phase.SINGLE

    def _toe_off(self, plan: StepPlan) -> float:
        """The plan's toe off less the lead (s), not before the step start."""
        return toe_contact_end_s(plan.t_start_s, plan.t_toe_off_s, self.toe_off_lead_s,
                                 self.toe_off_lead_fraction)

    def _begin_double_support(self, plan: StepPlan | None) -> None:
        # (relative to the flat stance ankle: the heel floor of the frame at the start plus
        # the rocker's offset then)
        self.heel_floor_m = self.ds.heel_floor(self.x[:_NZ], self.toe) + float(
            self.stance_ankle[1] - self.ankle_flat[1])
        self.phase = Phase.DOUBLE
        self.set_toe_off(self._toe_off(plan) if plan is not None else -math.inf)

    def change_stance(self, new_stance: Stance, plan: StepPlan | None = None) -> None:
        """Heel strike of the swing foot: swap legs and start the new step's double support.

        Args:
            new_stance: the landing leg.
            plan: the new step (its ``t_toe_off_s`` ends the double support; at or before
                now: none, and the heel strike is the seed's single-support one); ``None`` =
                double support until ``set_toe_off`` is called.
        """
        new_stance = Stance(new_stance)
        if new_stance == self.stance:
            return
        z, dz = self.x[:_NZ], self.x[_NZ:]
        swing = self.stance_ankle + np.asarray(self.model.f_swing_ankle(z)).reshape(2)
        self.landing_heights_m.append(float(swing[1]))
        double = plan is None or self._toe_off(plan) > self.t_s + _EPS_S
        # the heel rocker's roll of the new step (its window), and the landing ankle's
        # velocity b' at the strike (a quadratic roll: the foot lands rolling)
        b0 = self._start_roll(plan if double else None)
        v_land = self._landing_velocity() if double else None
        hs = heel_strike(self.ds, z, dz, mode=self.settings.impact, double_support=double,
                         lock_knee=self.brace_knee, landing_velocity=v_land)
        self.log.heel_strikes.append(hs)
        self.impulses.append(hs.impulse.copy())
        self.x = np.concatenate([hs.z, hs.dz])
        self.w = self.w[[1, 0, 3, 2, 5, 4]]
        self.stance = new_stance
        self.stance_ankle = np.array([swing[0], 0.0])
        self._below = False
        self.toe = hs.toe if hs.toe is not None else self.ds.toe_point(hs.z)
        # the heel rocker: the new stance ankle lands pitched, at b(t_s) from its flat place
        self.ankle_flat = np.array([swing[0] - b0[0], 0.0])
        self.stance_ankle = self.ankle_flat + b0
        self.toe_flat = self.toe + b0
        self._begin_double_support(plan)

    # -- integration --------------------------------------------------------------------
    def advance(self, w: NDArray[np.float64], duration_s: float) -> NDArray[np.float64]:
        """Integrate ``duration_s`` (s) with ``w`` (6, N·m) held; double support first.

        An interval that contains the toe off is split there; in single support ``P2`` is
        zero whatever ``w`` says.

        Returns:
            States at every internal step, shape (k, 10).

        Raises:
            ValueError: non-finite torques or a negative duration.
        """
        w = self._checked_inputs(w, duration_s)
        if duration_s == 0:
            return self.x[None, :].copy()
        t_end = self.t_s + duration_s
        parts: list[NDArray[np.float64]] = []
        if self.phase == Phase.DOUBLE:
            d = min(duration_s, self.t_toe_off_s - self.t_s)
            if d > _EPS_S:
                parts.append(self._advance_double(w, d))
            if self.t_s >= self.t_toe_off_s - _EPS_S:
                self.phase = Phase.SINGLE
        rest = t_end - self.t_s
        if rest > _EPS_S:
            w_ss = w.copy()
            w_ss[5] = 0.0
            parts.append(super().advance(w_ss, rest))
        self.t_s = t_end
        return np.vstack(parts) if parts else self.x[None, :].copy()

    def _advance_double(self, w: NDArray[np.float64], duration_s: float) -> NDArray:
        rate = self.settings.internal_rate_hz
        n = max(1, math.ceil(duration_s * rate - 1e-9))
        h = duration_s / n
        moving = self.rocker.active
        if moving:
            cols = self._toe_columns(self.t_s, h, n)
            res = self._period(n).call(self.x, w, cols, h)
        else:
            res = self._period(n).call(self.x, w, self.toe, h)
        out, y = res[0].copy(), res[1].copy()
        if moving:   # trailing ankle height relative to the flat stance ankle
            y[:, 6] += self.roll_offset(self.t_s + h * np.arange(1, n + 1))[0][:, 1]
        if np.all(np.isfinite(out)) and np.all(np.abs(y[:, 1]) <= _PROJECTION_TOL_M):
            log = self.log
            log.max_constraint_m = max(log.max_constraint_m, float(np.max(np.abs(y[:, 0]))))
            log.times_s.extend((self.t_s + h * np.arange(1, n + 1)).tolist())
            log.toe_force.extend(y[:, 2:4].copy())
            log.stance_force.extend(y[:, 4:6].copy())
            log.tension_samples += int(np.count_nonzero(y[:, 3] < 0.0))
            heel_min = self.heel_floor_m - self.settings.ground_tolerance_m
            log.heel_samples += int(np.count_nonzero(y[:, 6] < heel_min))
            self.x = out[-1].copy()
            self.w = w.copy()
            self.t_s += duration_s
            self._set_roll_time()
            return out
        return self._advance_double_stepwise(w, n, h)

    def _advance_double_stepwise(self, w: NDArray[np.float64], n: int, h: float) -> NDArray:
        """``_advance_double`` one internal step at a time, with the numpy projections.

        Raises:
            ValueError: the toe is out of reach of the trailing ankle.
        """
        duration_s = n * h
        ds, toe, log = self.ds, self.toe, self.log
        tol = self.settings.ground_tolerance_m
        heel_min = self.heel_floor_m - tol
        out = np.empty((n, STATE_DIM))
        x = self.x.copy()
        moving = self.rocker.active
        cols = self._toe_columns(self.t_s, h, n) if moving else None
        for i in range(n):
            if cols is not None:
                toe, dtoe, ddtoe = cols[12:14, i], cols[14:16, i], cols[16:18, i]
                x = np.asarray(self._rk4(x, w, cols[:, i], h)).reshape(-1)
            else:
                x = np.asarray(self._rk4(x, w, toe, h)).reshape(-1)
            log.max_constraint_m = max(log.max_constraint_m,
                                       abs(ds.constraint(x[:_NZ], toe)))
            z = ds.project_position(x[:_NZ], toe)
            if cols is not None:
                dz = ds.project_velocity_moving(z, x[_NZ:], toe, dtoe)
                ddz, lam = ds.forward_dynamics_moving(z, dz, w, toe, dtoe, ddtoe)
                R1 = np.asarray(ds.f_stance_force_moving(z, dz, ddz, lam, w[5], toe,
                                                         ddtoe)).reshape(2)
                lift = float(self.model.f_swing_ankle(z)[1]) + float(
                    self.toe_flat[1] - toe[1])
            else:
                dz = ds.project_velocity(z, x[_NZ:], toe)
                ddz, lam = ds.forward_dynamics(z, dz, w, toe)
                R1 = ds.stance_force(z, dz, ddz, lam, w[5], toe)
                lift = float(self.model.f_swing_ankle(z)[1])
            x = np.concatenate([z, dz])
            out[i] = x
            F = ds.toe_force(z, lam, w[5], toe)
            log.times_s.append(self.t_s + (i + 1) * h)
            log.toe_force.append(F)
            log.stance_force.append(R1)
            if F[1] < 0.0:
                log.tension_samples += 1
            if lift < heel_min:
                log.heel_samples += 1
        self.x = out[-1].copy()
        self.w = w.copy()
        self.t_s += duration_s
        self._set_roll_time()
        return out

    # -- outputs --------------------------------------------------------------------------
    def generalised_torques(self, w: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """``Q`` (5, N·m) of the held ``w``: ``Cds w`` in double support, ``C w`` after."""
        if self.phase != Phase.DOUBLE:
            return super().generalised_torques(w)
        w = self.w if w is None else np.asarray(w, dtype=float)
        C = self._f_input_ds.call(self.x[:_NZ], self.toe)[0].T   # (5, 6)
        return C @ w

    def toe_world(self) -> NDArray[np.float64]:
        """The current toe point in the world model plane (m)."""
        if self.rocker.active:
            return self.ankle_flat + self.toe_flat
        return self.stance_ankle + self.toe
