"""Settings of the end-point NMPC (DESIGN section 6): one dataclass, flat dotted parameter names.

Every field states its unit and default. ``MpcSettings.PARAMETERS`` maps the dotted names
(``'mpc.rate_hz'``, ``'mpc.weights.effort'``, ...) to the defaults, as a node declares them;
``MpcSettings.from_parameters(get)`` reads them back and validates them. Invalid values raise
``gait_contract.errors.ConfigError`` with a one-line message naming the key.

Torque bounds (defaults): rounded peak isometric joint torques of young men, of the order
reported by Anderson, Madigan & Nussbaum (2007), "Maximum voluntary joint torque as a function
of joint angle and angular velocity", J. Biomech. 40(14):3105-3113 (hip extension ~ 200 N·m,
hip flexion ~ 150, knee extension ~ 200, knee flexion ~ 130, ankle plantarflexion ~ 180,
dorsiflexion ~ 50). Walking itself needs about 1-1.5 N·m/kg at most (Winter, "Biomechanics and
Motor Control of Human Movement", 4th ed. 2009, ch. 5), so these are limits, not targets.

Sign of each bound in model inputs (``gait_contract.joints``): hip ``q > 0`` flexes the hip
(thigh forward), knee ``u > 0`` extends the knee (shin forward relative to the thigh). Ankle:
``P`` is the torque the shin exerts on the foot (counter-clockwise positive seen from the
right) and the ground acts with ``-P`` on the shin; a plantarflexor moment turns the foot
toe-down (clockwise), so stance plantarflexion is ``P1 < 0`` (the ground then turns the shin
back, holding a body that leans forward over the stance foot) and dorsiflexion ``P1 > 0``:
``-ankle_plantarflexion_nm <= P1 <= ankle_dorsiflexion_nm``. Joint angles: knee flexion
``alpha_i - beta_i`` (0 = straight, positive flexed), hip flexion ``alpha_i - psi`` (thigh
ahead of the trunk line).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from gait_contract.errors import ConfigError
from gait_contract.joints import COORDINATES
from gait_mpc._params import flatten, parameters_of, values_from

__all__ = ['MODES', 'MpcSettings', 'SOLVERS', 'WARM_STARTS']

SOLVERS: tuple[str, ...] = ('rti', 'fatrop', 'ipopt', 'sqp_rti')
"""``rti`` (default): real-time iteration, Gauss-Newton SQP steps (at most
``rti_max_steps``) on the condensed problem (``gait_mpc.rti``) from the previous solution
or the step's presolve; FATROP for the presolve, for a step without one and as the
fallback. ``fatrop``: structure-exploiting interior point (Riccati recursion over the
stages), solved to ``tol`` at every control step. ``ipopt``: general interior point with
MUMPS. ``sqp_rti``: one SQP iteration per control step (CasADi ``sqpmethod`` + ``qrqp``);
kept for experiments, measured slower and less reliable on this problem
(docs/tuning.md)."""

WARM_STARTS: tuple[str, ...] = ('primal', 'primal_dual', 'none')
"""How a solve is initialised from the previous one (see ``MpcSettings.warm_start``)."""

MODES: tuple[str, ...] = ('predictive', 'tracking')
"""``predictive``: only boundary values, duration and anthropometrics per step (the honest
mode). ``tracking``: adds a tracking cost on a given trajectory (e.g. the mocap frames)."""


def _key(name: str) -> dict[str, str]:
    return {'key': name}


@dataclass(frozen=True)
class MpcSettings:
    """Weights, bounds, horizon and solver of the end-point MPC."""

    rate_hz: float = field(default=100.0, metadata=_key('mpc.rate_hz'))
    """Control rate (Hz), default 100. One solve per plant state."""
    mode: str = field(default='predictive', metadata=_key('mode'))
    """``'predictive'`` (default) or ``'tracking'``, see ``MODES``."""
    solver: str = field(default='rti', metadata=_key('mpc.solver'))
    """NLP solver, one of ``SOLVERS``; default ``'rti'``: on the six CMU trials its RMS is
    within 0.15 degree of FATROP's (solved to ``tol`` every step) on every angle, at a third
    of the CPU time per control step (docs/tuning.md, "Speed")."""
    knots: int = field(default=12, metadata=_key('mpc.knots'))
    """Intervals of the shrinking horizon (>= 1), default 12. The first interval is one
    control period; the others share the rest of the step evenly (time-scaled grid), so
    the problem keeps its size while the horizon shrinks to the end of the step."""
    rti_max_steps: int = field(default=8, metadata=_key('mpc.rti.max_steps'))
    """``solver='rti'``: Gauss-Newton steps per control step at most (>= 1), default 8; the
    first step is always taken, another only while a constraint is violated by more than
    1e-4; if the check still fails, the full solver (FATROP) runs. With 2, 1-5 fallbacks per
    six-trial run set the p99; with 4 none on the six trials, but 08_06's second step start
    fell back (about 100 ms); with 8 none (docs/tuning.md, "Speed"). The seed mode only:
    double support has ``mpc.double_support.rti_max_steps``."""
    max_iter: int = field(default=100, metadata=_key('mpc.max_iter'))
    """Solver iteration limit per solve (>= 1), default 100 (``sqp_rti`` always does 1)."""
    tol: float = field(default=1e-4, metadata=_key('mpc.tol'))
    """Solver convergence tolerance (> 0), default 1e-4 (1e-6 changed no angle by more than
    0.1 degree and cost a third more iterations)."""
    deadline_s: float = field(default=0.0, metadata=_key('mpc.deadline_s'))
    """Wall-time budget of one solve (s); 0 (default) means one control period."""
    solve_budget_s: float = field(default=0.0, metadata=_key('mpc.solve_budget_s'))
    """Wall-clock limit (s, >= 0) of an IPOPT solve in a control step (the fallback of a
    real-time iteration, or every step with ``solver: ipopt``; IPOPT's ``max_wall_time``);
    0 (default) means 20 control periods (0.2 s at 100 Hz). No control step runs unbounded,
    and Ctrl-C or SIGTERM (handled between solves) takes effect within a second; presolves
    get 1 s. A real-time iteration takes milliseconds. FATROP (seed mode) has no such
    limit."""
    warm_start: str = field(default='primal', metadata=_key('mpc.warm_start'))
    """``'primal'`` (default): start each solve from the previous solution shifted in time;
    ``'primal_dual'``: also reuse the multipliers (IPOPT warm-start point); ``'none'``: a
    fresh guess every time."""
    presolve: bool = field(default=True, metadata=_key('mpc.presolve'))
    """Solve every step once from its nominal start state when the plans arrive, as the warm
    start of its first control step (``EndpointMpc.prepare``), default on."""
    warm_mu_init: float = field(default=1e-3, metadata=_key('mpc.warm_mu_init'))
    """Initial barrier parameter of a warm-started interior-point solve (> 0), default
    1e-3."""
    jit: bool = field(default=True, metadata=_key('mpc.jit'))
    """Compile the NLP functions to C with the system compiler (``$CC`` or ``gcc``), cached
    on disk (``$GAIT_MPC_CACHE`` or ``~/.cache/gait_mpc``), default on: about twice as fast
    per solve. Subject and bounds are parameters of the compiled problem, so one library
    serves every subject; the first build for a horizon and solver takes about 40 s of CPU.
    Without a working compiler the solver silently runs on CasADi's virtual machine."""

    w_effort: float = field(default=0.3, metadata=_key('mpc.weights.effort'))
    """Weight of the effort integral ``sum_j (tau_j / s_j)^2 dt`` (1/s), ``s_j`` the mean of
    joint ``j``'s two torque bounds; default 0.3."""
    w_torque_rate: float = field(default=0.3, metadata=_key('mpc.weights.torque_rate'))
    """Weight of ``sum_j (dtau_j/dt / s_j)^2 dt`` (s), default 0.3; the first term is taken
    against the previously applied torque."""
    w_terminal_angle: float = field(default=1e4, metadata=_key('mpc.weights.terminal_angle'))
    """Weight of ``|z(T) - zT|^2`` (1/rad^2), default 1e4."""
    w_terminal_rate: float = field(default=10.0, metadata=_key('mpc.weights.terminal_rate'))
    """Weight of ``|dz(T) - dzT|^2`` ((s/rad)^2), default 10."""
    w_tracking: float = field(default=30.0, metadata=_key('mpc.weights.tracking'))
    """Weight of the tracking integral ``sum_c (z_c - ref_c)^2 dt`` (1/(rad^2 s)), default
    30; 0 switches tracking off."""
    tracking_coordinates: str = field(default='psi', metadata=_key('mpc.tracking.coordinates'))
    """Comma-separated model coordinates to track (``COORDINATES`` names), default ``psi``
    (the trunk; the seed tracked the swing shin ``beta2``, which made it worse here)."""
    landing: str = field(default='next_step', metadata=_key('mpc.landing'))
    """End rates of the swing leg: ``'next_step'`` (default: the next plan's pinned stance
    rates, a foot landing at rest) or ``'plan'`` (the plan's own ``dzT``); see
    ``gait_mpc.targets``."""
    tracking_reference: str = field(default='linear', metadata=_key('mpc.tracking.reference'))
    """``'ballistic'``: the analytic reference of the step (seed section 4.6); ``'linear'``:
    the straight line from ``z0`` to ``zT`` (both from boundary values only, predictive);
    ``'mocap'``: the capture frames (only in ``mode='tracking'``)."""

    hip_flexion_nm: float = field(default=150.0, metadata=_key('mpc.bounds.hip_flexion_nm'))
    """Largest hip flexion torque, ``q <= +value`` (N·m, > 0), default 150."""
    hip_extension_nm: float = field(default=200.0, metadata=_key('mpc.bounds.hip_extension_nm'))
    """Largest hip extension torque, ``q >= -value`` (N·m, > 0), default 200."""
    knee_extension_nm: float = field(
        default=200.0, metadata=_key('mpc.bounds.knee_extension_nm'))
    """Largest knee extension torque, ``u <= +value`` (N·m, > 0), default 200."""
    knee_flexion_nm: float = field(default=130.0, metadata=_key('mpc.bounds.knee_flexion_nm'))
    """Largest knee flexion torque, ``u >= -value`` (N·m, > 0), default 130."""
    ankle_plantarflexion_nm: float = field(
        default=180.0, metadata=_key('mpc.bounds.ankle_plantarflexion_nm'))
    """Largest stance-ankle plantarflexion torque, ``P1 >= -value`` (N·m, > 0; plantarflexion
    is ``P1 < 0``, the ground turning the shin back), default 180."""
    ankle_dorsiflexion_nm: float = field(
        default=50.0, metadata=_key('mpc.bounds.ankle_dorsiflexion_nm'))
    """Largest stance-ankle dorsiflexion torque, ``P1 <= +value`` (N·m, > 0), default 50."""

    knee_flexion_min_rad: float = field(
        default=0.0, metadata=_key('mpc.range.knee_flexion_min_rad'))
    """Smallest knee flexion ``alpha - beta`` (rad), default 0 (no hyperextension)."""
    knee_flexion_max_rad: float = field(
        default=2.4, metadata=_key('mpc.range.knee_flexion_max_rad'))
    """Largest knee flexion (rad), default 2.4 (about 140 degrees)."""
    hip_flexion_min_rad: float = field(
        default=-0.6, metadata=_key('mpc.range.hip_flexion_min_rad'))
    """Smallest hip flexion ``alpha - psi`` (rad), default -0.6 (about 35 degrees extension)."""
    hip_flexion_max_rad: float = field(
        default=2.1, metadata=_key('mpc.range.hip_flexion_max_rad'))
    """Largest hip flexion (rad), default 2.1 (about 120 degrees)."""
    range_tolerance_rad: float = field(
        default=0.02, metadata=_key('mpc.range.tolerance_rad'))
    """A range is widened to include the step's own boundary postures plus this margin (rad),
    default 0.02, so a captured posture just outside a limit stays feasible."""

    clearance_m: float = field(default=0.1, metadata=_key('mpc.clearance.height_m'))
    """Swing-ankle lift above the ground line mid-swing (m, >= 0), default 0.1; 0 only keeps
    the ankle above the ground line."""
    clearance_start: float = field(default=0.15, metadata=_key('mpc.clearance.start_fraction'))
    """Fraction of the step where the clearance profile starts rising, default 0.15."""
    clearance_end: float = field(default=0.85, metadata=_key('mpc.clearance.end_fraction'))
    """Fraction of the step where it is back to the ground line (relaxed towards heel
    strike), default 0.85."""
    toe_off_hold: bool = field(default=True, metadata=_key('mpc.clearance.toe_off_hold'))
    """Keep the swing ankle on the ground line (within twice the tolerance) until the plan's
    ``t_toe_off`` and start the lift there (the trailing foot of double support), default
    on."""
    ground_tolerance_m: float = field(
        default=0.005, metadata=_key('mpc.clearance.tolerance_m'))
    """The ground line is ``min(0, boundary ankle heights) - tolerance`` (m, >= 0), default
    0.005: with captured segment lengths the boundary swing ankle may be slightly below 0."""

    PARAMETERS: ClassVar[dict[str, Any]]

    def __post_init__(self) -> None:
        self.validate()

    @property
    def period_s(self) -> float:
        """Control period (s)."""
        return 1.0 / self.rate_hz

    @property
    def deadline(self) -> float:
        """Effective solve deadline (s)."""
        return self.deadline_s if self.deadline_s > 0 else self.period_s

    @property
    def solve_budget(self) -> float:
        """Effective wall-clock limit of a control step's full solve (s)."""
        return self.solve_budget_s if self.solve_budget_s > 0 else 20.0 * self.period_s

    @property
    def tracked(self) -> tuple[int, ...]:
        """Indices in ``COORDINATES`` of the tracked coordinates (empty when off)."""
        if self.w_tracking <= 0:
            return ()
        names = [n.strip() for n in self.tracking_coordinates.split(',') if n.strip()]
        return tuple(COORDINATES.index(n) for n in names)

    def torque_bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Lower and upper bounds (N·m) of the actuated inputs ``[u1, u2, q1, q2, P1]``.

        Stance plantarflexion is ``P1 < 0`` (module docstring), so the ankle bound is
        ``-ankle_plantarflexion_nm <= P1 <= ankle_dorsiflexion_nm``.
        """
        lo = (-self.knee_flexion_nm, -self.knee_flexion_nm, -self.hip_extension_nm,
              -self.hip_extension_nm, -self.ankle_plantarflexion_nm)
        hi = (self.knee_extension_nm, self.knee_extension_nm, self.hip_flexion_nm,
              self.hip_flexion_nm, self.ankle_dorsiflexion_nm)
        return lo, hi

    def validate(self) -> None:
        """Check every field; raise ``ConfigError`` on the first bad one."""
        key = {f.name: f.metadata['key'] for f in dataclasses.fields(self)}

        def bad(name: str, expected: str) -> ConfigError:
            return ConfigError(key[name], getattr(self, name), expected)

        for name in ('rate_hz', 'tol', 'warm_mu_init') + _BOUND_FIELDS:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise bad(name, 'a finite number > 0')
        for name in _WEIGHT_FIELDS + ('deadline_s', 'solve_budget_s', 'clearance_m',
                                      'ground_tolerance_m',
                                      'range_tolerance_rad'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise bad(name, 'a finite number >= 0')
        if self.knots < 1:
            raise bad('knots', 'an integer >= 1 (intervals of the horizon)')
        if self.max_iter < 1:
            raise bad('max_iter', 'an integer >= 1')
        if self.rti_max_steps < 1:
            raise bad('rti_max_steps', 'an integer >= 1')
        if self.warm_start not in WARM_STARTS:
            raise bad('warm_start', 'one of ' + ', '.join(WARM_STARTS))
        if self.solver not in SOLVERS:
            raise bad('solver', 'one of ' + ', '.join(SOLVERS))
        if self.mode not in MODES:
            raise bad('mode', 'one of ' + ', '.join(MODES))
        if self.landing not in ('next_step', 'horizontal', 'plan'):
            raise bad('landing', 'next_step, horizontal or plan')
        if self.tracking_reference not in ('ballistic', 'linear', 'mocap'):
            raise bad('tracking_reference', 'ballistic, linear or mocap')
        if self.tracking_reference == 'mocap' and self.mode != 'tracking':
            raise bad('tracking_reference', "'ballistic' in predictive mode (mocap frames "
                      "may be tracked only with mpc.mode=tracking)")
        names = [n.strip() for n in self.tracking_coordinates.split(',') if n.strip()]
        if any(n not in COORDINATES for n in names):
            raise bad('tracking_coordinates', 'names from ' + ', '.join(COORDINATES))
        if not 0.0 <= self.clearance_start < self.clearance_end <= 1.0:
            raise bad('clearance_end', '0 <= start_fraction < end_fraction <= 1')
        for lo, hi in (('knee_flexion_min_rad', 'knee_flexion_max_rad'),
                       ('hip_flexion_min_rad', 'hip_flexion_max_rad')):
            vlo, vhi = getattr(self, lo), getattr(self, hi)
            if not (math.isfinite(vlo) and math.isfinite(vhi) and vlo < vhi):
                raise bad(hi, f'a finite number > {key[lo]}')

    @classmethod
    def from_parameters(cls, get: Callable[[str], Any]) -> MpcSettings:
        """Read every ``PARAMETERS`` name with ``get(name)`` (``None`` keeps the default).

        Raises:
            ConfigError: a missing-type or out-of-range value.
        """
        return cls(**values_from(cls, get))

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]) -> MpcSettings:
        """From a flat (``'mpc.knots'``) or nested (``{'mpc': {'knots': ...}}``) mapping.

        Raises:
            ConfigError: an unknown ``mpc.*`` key or a bad value.
        """
        flat = flatten(mapping)
        unknown = sorted(k for k in flat if k.startswith('mpc.') and k not in cls.PARAMETERS)

        if unknown:
            raise ConfigError(unknown[0], flat[unknown[0]], 'a known mpc.* parameter')
        return cls.from_parameters(flat.get)

    def replace(self, **changes: Any) -> MpcSettings:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


_BOUND_FIELDS = ('hip_flexion_nm', 'hip_extension_nm', 'knee_extension_nm', 'knee_flexion_nm',
                 'ankle_plantarflexion_nm', 'ankle_dorsiflexion_nm')
_WEIGHT_FIELDS = ('w_effort', 'w_torque_rate', 'w_terminal_angle', 'w_terminal_rate',
                  'w_tracking')

MpcSettings.PARAMETERS = parameters_of(MpcSettings)
