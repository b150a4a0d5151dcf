"""End-point NMPC over a whole step with double support: one multi-phase OCP (issue 7).

A step (heel strike of the stance leg at ``t_start`` to the swing foot's heel strike at
``t_end``) is double support until ``t_toe_off`` and single support after. ``PhaseOcp``
transcribes the rest of the step as ONE parametric NLP of ``knots`` intervals, so the
end-point cost at the step end sees the whole step. Which interval belongs to which phase is
a parameter ``delta_k`` (1 = double support), so the NLP is built once and the phase boundary
moves with the shrinking horizon; the toe off always falls on a knot.

Transcription: the inverse-dynamics multiple shooting of ``gait_mpc.ocp`` (accelerations
``a_k`` piecewise constant, exact double-integrator updates, no mass-matrix solve), with the
closed-chain model of ``gait_model.double_support`` as internal model. In a double-support
interval the decision variables also carry the toe multiplier ``lam_k`` (N) and the trailing
ankle torque ``P2_k`` (N·m), and the actuated torques follow from

    w5 = C5^-1 (B a + h - G^T lam - Cds[:, P2] P2)        (``Cds``, ``G`` at the toe point)

In single support ``delta_k = 0`` removes both terms (``P2`` applied = 0) and a tiny
regularisation drives the unused ``lam_k``, ``P2_k`` to 0. Per double-support knot: the toe
constraint ``c(z) = 0`` and its rate ``G dz = 0`` (equalities), the ground reaction at the toe
``F = lam n + (P2/lf) t`` compressive with friction ``F_y >= 0``, ``|F_x| <= mu F_y``, and the
trailing heel above the ground (``DoubleSupportModel.heel_floor``). Per
single-support knot: swing-ankle clearance (H5's ``clearance_profile`` over the single-support
part of the step). Every interval: the stance-ankle reaction ``R1 = M (a_com + g) - delta F``
compressive with friction, torque bounds (6 torques, ankles with plantarflexion ``P < 0``,
``torque_bounds6``); every knot: knee and hip range. Cost as
``gait_mpc.ocp`` (effort, torque rate, terminal angle and rate, optional tracking), with the
trailing ankle torque in the effort and rate terms, plus the joints' angular accelerations
(``acceleration_terms``, weight ``DoubleSupportSettings.acceleration_weight``).

``DoubleSupportMpc.solve(t_s, x, plan)`` mirrors ``EndpointMpc.solve`` and returns its
``SolveResult`` (``w`` includes ``P2`` in double support). ``simulate_phases`` is the closed
loop of ``gait_mpc.closed_loop.simulate`` with this controller and
``gait_plant.double_support.DoubleSupportPlant``. ``landing_plans`` makes the captured heel
strikes consistent with both contacts (braced landing impact) and is the recommended source
of the plans' boundary rates in this mode. Measurements: ``docs/double_support.md``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import ConfigError
from gait_contract.joints import (
    COORDINATES,
    N_COORDINATES,
    N_INPUTS,
    STATE_DIM,
    Stance,
    inputs_from_torques,
    segments_from_coordinates,
    torques_from_inputs,
)
from gait_contract.layouts import SolveStatus
from gait_contract.records import StepPlan
from gait_contract.schedule import quantise_plans, step_ticks
from gait_mocap.steps import captured_boundary_plans
from gait_model.double_support import (
    FOOT_PARAMETERS,
    HEEL_ROCKER_KEY,
    HEEL_ROCKER_PROFILE_KEY,
    HEEL_ROCKER_RATE_KEY,
    HEEL_SLIDE_KEY,
    LANDINGS,
    TOE_OFF_LEAD_FRACTION,
    TOE_OFF_LEAD_FRACTION_KEY,
    TOE_OFF_LEAD_KEY,
    TOE_OFF_LEAD_S,
    TOE_TIP_REACH_FRACTION,
    DoubleSupportModel,
    FootGeometry,
    HeelRocker,
    build_double_support,
    check_heel_rocker_pitch,
    check_heel_rocker_profile,
    check_heel_rocker_rate,
    check_heel_slide,
    check_toe_off_lead_fraction,
    heel_rocker,
    landing_plans,
    toe_contact_end_s,
)
from gait_model.dynamics import relabel
from gait_mpc._params import flatten, parameters_of, values_from
from gait_mpc.closed_loop import ClosedLoopResult, StepEnd
from gait_mpc.endpoint_mpc import (
    FALLBACK_STREAK,
    Presolving,
    SolveResult,
    clearance_profile,
    hermite_accelerations,
    solution_quality,
)
from gait_mpc.ocp import (
    ACC_SCALE,
    RATE_SCALE,
    EndpointOcp,
    actuated_map,
    compiled_nlp,
    condensed_decision,
    integrate_accelerations,
    structured_inverse_dynamics,
)
from gait_mpc.settings import MpcSettings
from gait_mpc.targets import nominal_start_state, terminal_target
from gait_plant.integrator import FastFunction

__all__ = [
    'LANDINGS',
    'N_WEIGHTS',
    'STANCE_DELAY',
    'TARGETS',
    'acceleration_terms',
    'boundary_reference',
    'captured_boundary_plans',
    'DoubleSupportMpc',
    'DoubleSupportSettings',
    'PhaseLayout',
    'PhaseOcp',
    'PhasesResult',
    'landing_plans',
    'phase_grid',
    'phase_target',
    'swing_toe_drop',
    'simulate_phases',
    'torque_bounds6',
]

_NZ = N_COORDINATES
LAM_SCALE = 300.0
"""Toe multipliers are decision variables in units of 300 N."""
_IPOPT_OK = {'Solve_Succeeded'}
_IPOPT_ACCEPTABLE = {'Solved_To_Acceptable_Level', 'Maximum_Iterations_Exceeded',
                     'Maximum_CpuTime_Exceeded', 'Maximum_WallTime_Exceeded',
                     'Search_Direction_Becomes_Too_Small'}
_FEASIBILITY_TOL = 1e-4
RTI_ACCEPTABLE_VIOLATION = 1e-2
"""A real-time iteration still violating a constraint by at most this much (solver units:
rad, m, m/s, forces over ``LAM_SCALE``; torques: ``RTI_ACCEPTABLE_TORQUE``) after
``DoubleSupportSettings.rti_max_steps`` steps is used (status ``ACCEPTABLE``) if the torques
it applies now are within their bounds; more, or those out of bounds: IPOPT (lockstep) or the
iterate as it is (realtime). Measured: such iterates come after a heel strike, with a future
interval's ankle torque over its bound, and converge over the next control steps."""
FORCE_TOL_N = 5.0
"""A real-time iterate may leave a ground-reaction row (compression, friction cone) violated
by this much (N, under 1 % of body weight; ``_FEASIBILITY_TOL`` on the scaled rows is 0.03 N).
Measured on 08_03: without it 63 % of the control steps took a second Gauss-Newton step
for 0.1-2 N at the stance ankle's friction cone at the end of the horizon."""
PRESOLVE_BUDGET_S = 1.0
"""Wall-clock limit of a presolve (s; ``prepare``, before the walk)."""
RTI_ACCEPTABLE_TORQUE = 5e-2
"""The same for torque rows, in units of each torque's half range (``torque_scale``)."""
TOE_OFF_RESTART_STEPS = 1
"""Gauss-Newton steps of the cold start at a toe off (``DoubleSupportSettings.
toe_off_restart``): one gave the same ten walks as four (to 0.01°; the next control steps go
on iterating from the iterate kept) at about half the cost of that tick (on 08_03 the
restart tick took 7-10 ms with four, 4-6 ms with one)."""
RTI_STEP_TOL = 0.0
"""Default ``DoubleSupportSettings.rti_step_tol``: off."""
RTI_MAX_STEPS = 4
"""Default ``DoubleSupportSettings.rti_max_steps``. Measured (session 9): 8 leaves the ten
shared walks the same to 0.01° but on the bundled default gait three heel-strike control
steps whose fourth iterate was used (``RTI_UNCONVERGED``) then end with an applied torque
out of bounds and fall back to IPOPT (1 IPOPT solve with 4 steps, 4 with 8)."""


CLEARANCE_SPANS: tuple[str, ...] = ('contact_end', 'step')
"""Values of ``DoubleSupportSettings.clearance_span``."""
CLEARANCE_POINTS: tuple[str, ...] = ('ankle', 'toe')
"""Values of ``DoubleSupportSettings.clearance_point``."""
CLEARANCE_REFERENCE_STEP_S = 0.55
"""Step duration (s) at which ``clearance_m`` is the lift whatever
``clearance_duration_exponent``, and ``acceleration_weight`` the smoothness weight whatever
``acceleration_duration_exponent`` (about the mean step of the six walks of normal pace the
defaults were chosen on, 0.45-0.62 s)."""


STANCE_DELAY: float = 0.2
"""Default ``stance_delay`` of ``boundary_reference`` and ``DoubleSupportSettings``: the
stance thigh's reference is held at its heel-strike angle for this fraction of the step
(leave-one-out over the six CMU trials, ``docs/double_support.md``)."""


def _key(name: str) -> dict[str, str]:
    return {'key': name}


@dataclass(frozen=True)
class DoubleSupportSettings:
    """Double-support specific settings (the rest is ``MpcSettings``)."""

    friction: float = field(default=0.8, metadata=_key('mpc.double_support.friction'))
    """Friction coefficient ``mu`` of the toe contact (> 0), default 0.8 (shoe on floor)."""
    heel_tolerance_m: float = field(
        default=0.005, metadata=_key('mpc.double_support.heel_tolerance_m'))
    """The trailing ankle may come this much (m, >= 0) below its ``heel_floor``, default
    0.005."""
    stance_unilateral: bool = field(
        default=True, metadata=_key('mpc.double_support.stance_unilateral'))
    """Keep the stance-ankle ground reaction compressive with friction (every interval)."""
    target: str = field(default='next_step', metadata=_key('mpc.double_support.target'))
    """End-of-step rate targets, one of ``TARGETS`` (default ``'next_step'``)."""
    regularisation: float = field(
        default=1e-4, metadata=_key('mpc.double_support.regularisation'))
    """Weight (>= 0) pulling the unused toe multiplier and ``P2`` to 0 in single support."""
    foot_length_m: float = field(default=0.0, metadata=_key('model.foot_length_m'))
    """Ankle to toe contact (m); 0 = ``FootGeometry.from_height`` with ``toe_reach``."""
    toe_reach: float = field(default=TOE_TIP_REACH_FRACTION,
                             metadata=_key('model.toe_reach_fraction'))
    """Toe contact in front of the ankle, in foot lengths: 0.77 the toe tip (default,
    measured better with the boundary reference than 0.5, the ball: ``docs/double_support.md``;
    the plant node reads the same key)."""
    ankle_height_m: float = field(default=0.0, metadata=_key('model.ankle_height_m'))
    """Ankle above the ground with the foot flat (m); 0 = from the height."""
    heel_rocker_pitch_deg: float = field(default=FOOT_PARAMETERS[HEEL_ROCKER_KEY],
                                         metadata=_key(HEEL_ROCKER_KEY))
    """The stance foot's pitch at the heel strike (deg, toe up, 0 <= v < 60): in double
    support it rolls on its heel to flat at the end of the toe contact
    (``gait_model.double_support.HeelRocker``); 0 = off, the stance ankle pinned at the heel
    strike. Default 10 (``FOOT_PARAMETERS``, with the quadratic profile and
    ``swing_tracking_weight`` 300: leave one subject out, ``docs/speeds.md`` session 10). The
    plant node reads the same key."""
    heel_rocker_profile: str = field(default=FOOT_PARAMETERS[HEEL_ROCKER_PROFILE_KEY],
                                     metadata=_key(HEEL_ROCKER_PROFILE_KEY))
    """The roll's pitch profile (``gait_model.double_support.HEEL_ROCKER_PROFILES``):
    ``'quadratic'`` (default: the foot lands rolling) or ``'smoothstep'`` (no rate at the
    strike). The plant node reads the same key."""
    heel_rocker_max_rate_deg_s: float = field(
        default=FOOT_PARAMETERS[HEEL_ROCKER_RATE_KEY], metadata=_key(HEEL_ROCKER_RATE_KEY))
    """The roll's largest pitch rate (deg/s, >= 0; 0 = no limit, the default): a double
    support too short for ``heel_rocker_pitch_deg`` at that rate lands flatter
    (``gait_model.double_support.HeelRocker.max_rate_rad_s``; experimental,
    ``docs/speeds.md`` session 11). The plant node reads the same key."""
    heel_slide_m: float = field(default=FOOT_PARAMETERS[HEEL_SLIDE_KEY],
                                metadata=_key(HEEL_SLIDE_KEY))
    """The stance ankle's forward travel from the heel strike to foot flat (m, in [0, 0.1);
    0 = none; default 0.03, chosen by leave one subject out and leave one pace out): the foot
    lands still moving and stops over its roll (``gait_model.double_support.HeelRocker.slide_m``;
    ``docs/speeds.md`` session 13). The playback and plant nodes read the same key."""
    tracking_weight: float = field(
        default=3e3, metadata=_key('mpc.double_support.tracking_weight'))
    """Weight (>= 0, per s and rad^2) of tracking the controller's ``reference`` (if it has
    one) on ``tracking_coordinates``; 0 = none. Default 3e3 (leave-one-out over the six CMU
    trials, ``docs/double_support.md``)."""
    tracking_coordinates: str = field(
        default='psi,alpha1',
        metadata=_key('mpc.double_support.tracking_coordinates'))
    """Comma-separated names from ``gait_contract.joints.COORDINATES``."""
    swing_tracking_weight: float = field(
        default=600.0, metadata=_key('mpc.double_support.swing_tracking_weight'))
    """Weight (>= 0, per s and rad^2) of tracking the reference on the swing thigh
    ``alpha2`` (overrides ``tracking_weight`` there); 0 = as ``tracking_coordinates``.
    Default 600, with the smoothness weight scaled by the step duration (leave one subject
    out over every shared walk, ``docs/speeds.md`` session 16; 300 before)."""
    swing_fraction: float = field(
        default=0.725, metadata=_key('mpc.double_support.swing_fraction'))
    """``boundary_reference``'s ``swing_fraction`` (0 < f <= 1): the swing thigh's reference
    reaches its landing angle at this fraction of the step, default 0.725 (leave one subject
    out over every shared walk, ``docs/speeds.md`` session 18; 0.75 before). Peak hip flexion
    comes at about 85 % of the gait cycle = 70 % of the step (Perry & Burnfield 2010)."""
    stance_delay: float = field(
        default=STANCE_DELAY, metadata=_key('mpc.double_support.stance_delay'))
    """``boundary_reference``'s ``stance_delay`` (0 <= d < 1): the stance thigh's reference
    stays at its heel-strike angle for this fraction of the step (loading response: the
    captured stance foot still slides), default 0.2 (leave-one-out)."""
    trunk_tracking_weight: float = field(
        default=1000.0, metadata=_key('mpc.double_support.trunk_tracking_weight'))
    """Weight (>= 0, per s and rad^2) of tracking the reference on the trunk ``psi``
    (overrides ``tracking_weight`` there if ``psi`` is tracked); 0 = ``tracking_weight``.
    Default 1000 (leave one subject out over every shared walk, ``docs/speeds.md`` session
    15, kept by session 16's grid; 300 before)."""
    torque_rate_weight: float = field(
        default=0.45, metadata=_key('mpc.double_support.torque_rate_weight'))
    """Weight (>= 0) of the torque-rate term in this mode, replacing
    ``MpcSettings.w_torque_rate`` (``mpc.weights.torque_rate``, the seed mode's 0.3); 0 = that
    one. Default 0.45 (leave one subject out over the ten shared walks, docs/speeds.md
    session 12: every subject's fold picks it)."""
    acceleration_weight: float = field(
        default=0.0015, metadata=_key('mpc.double_support.acceleration_weight'))
    """Weight (>= 0, per s and (rad/s^2)^2) of the joints' angular accelerations in the cost
    (``acceleration_terms``, hips and knees: smoothness, the integral of their squares over
    the horizon) for a step of ``CLEARANCE_REFERENCE_STEP_S``; 0 = none. Default 0.0015 with
    ``acceleration_duration_exponent`` 4 (leave one subject out over every shared walk, the
    ten of ``cmu/`` and ``cmu_speeds/``, the three C3D walks and the bundled gait, with the
    swing-thigh weight, ``docs/speeds.md`` session 16; 0.0005 on every step before)."""
    acceleration_duration_exponent: float = field(
        default=4.0, metadata=_key('mpc.double_support.acceleration_duration_exponent'))
    """``k`` (>= 0) of the smoothness weight's dependence on the step duration ``T``: the
    weight is ``acceleration_weight (T / CLEARANCE_REFERENCE_STEP_S)^k``. At ``k = 3`` the
    term is the same for the same motion in the step's own time ``s = t / T``
    (``int |d^2q/ds^2|^2 ds = T^3 int |q''|^2 dt``), so a slower step pays as much for the
    same shape; larger ``k`` smooths slow steps more and fast ones less. Default 4 (every
    fold of leave one subject out picks 4, ``docs/speeds.md`` session 16); 0 = the same
    weight on every step."""
    clearance_m: float = field(default=0.12, metadata=_key('mpc.double_support.clearance_m'))
    """Swing-ankle lift mid-swing (m, >= 0) of this mode, replacing
    ``MpcSettings.clearance_m``; 0 = that one. Default 0.12 (leave one subject out over every
    shared walk with the knee band, ``docs/speeds.md`` session 17; 0.115 before). With
    ``clearance_point='toe'`` the lift of the lower of ankle and toe."""
    clearance_span: str = field(
        default='contact_end', metadata=_key('mpc.double_support.clearance_span'))
    """Over which part of the step the clearance profile's fractions
    (``mpc.clearance.start_fraction``, ``end_fraction``) run, one of ``CLEARANCE_SPANS``:
    ``'contact_end'`` (default: from the end of the toe contact, the toe off less
    ``toe_off_lead_s``, to the step end) or ``'step'`` (the whole step, as the seed mode)."""
    clearance_point: str = field(
        default='ankle', metadata=_key('mpc.double_support.clearance_point'))
    """Which point of the swing leg the clearance profile bounds in single support, one of
    ``CLEARANCE_POINTS``: ``'ankle'`` (default) or ``'toe'``: the lower of the ankle and the
    toe contact point of a foot held ``swing_foot_angle_deg`` dorsiflexed from
    perpendicular to the shank, as a height on the ankle's scale (0 = the foot lying flat
    on the ground line), so that a shank inclined backwards needs the ankle higher."""
    swing_foot_angle_deg: float = field(
        default=10.0, metadata=_key('mpc.double_support.swing_foot_angle_deg'))
    """The swing foot's dorsiflexion from perpendicular to the shank (deg, -45 < v < 45)
    for ``clearance_point='toe'``, default 10."""
    clearance_duration_exponent: float = field(
        default=0.0, metadata=_key('mpc.double_support.clearance_duration_exponent'))
    """``p`` (>= 0) of the lift's dependence on the step duration ``T``: the lift is
    ``clearance_m (CLEARANCE_REFERENCE_STEP_S / T)^p``; 0 (the default) = the same lift on
    every step."""
    toe_off_lead_s: float = field(
        default=TOE_OFF_LEAD_S, metadata=_key(TOE_OFF_LEAD_KEY))
    """The toe contact ends this long (s, >= 0) before each plan's ``t_toe_off_s`` (not
    before the step start): the toe is nearly unloaded at the end of pre-swing. Default 0.06
    (leave-one-out); the plant's ``DoubleSupportPlant(toe_off_lead_s=...)`` must be the
    same (the plant node reads the same key)."""
    toe_off_lead_fraction: float = field(
        default=TOE_OFF_LEAD_FRACTION, metadata=_key(TOE_OFF_LEAD_FRACTION_KEY))
    """The lead's part that scales with the double support: this fraction (0 <= v < 1) of each
    plan's heel strike to toe off is added to ``toe_off_lead_s``
    (``gait_model.double_support.toe_contact_end_s``); the plant's
    ``DoubleSupportPlant(toe_off_lead_fraction=...)`` must be the same (the playback, plant
    and reference nodes read the same key)."""

    rti_max_steps: int = field(
        default=RTI_MAX_STEPS, metadata=_key('mpc.double_support.rti_max_steps'))
    """Gauss-Newton steps per control step at most (>= 1) in this mode; the seed mode's
    ``mpc.rti.max_steps`` (default 8) does not apply here. Default ``RTI_MAX_STEPS``."""
    rti_step_tol: float = field(
        default=RTI_STEP_TOL, metadata=_key('mpc.double_support.rti_step_tol'))
    """The real-time iteration takes another Gauss-Newton step (up to ``rti_max_steps``)
    while the last one changed a scaled control (acceleration / 30 rad/s^2, toe multiplier
    / 1 kN, trailing-ankle torque / its half range) by more than this, even when the
    constraints already hold; 0 (the default) = off, stop once they hold (the seed mode's
    rule). Without ``toe_off_restart`` 0.1 took the slow walk 07_04's right shin from 23.0 to
    11.5° RMS (1.7 steps per tick); with it 0 gives the same as 0.1 to 0.02° on the ten
    shared walks (``docs/speeds.md``)."""

    toe_off_restart: bool = field(
        default=True, metadata=_key('mpc.double_support.toe_off_restart'))
    """At each step's toe off the real-time iteration also starts from the cold guess (the
    Hermite to the end state) and the cheaper checked iterate is used: the problem changes
    there and a warm start can stay on a far costlier local optimum (``docs/speeds.md``)."""

    PARAMETERS: ClassVar[dict[str, Any]]

    def __post_init__(self) -> None:
        key = {f.name: f.metadata['key'] for f in dataclasses.fields(self)}
        check_heel_rocker_pitch(self.heel_rocker_pitch_deg)
        check_heel_rocker_profile(self.heel_rocker_profile)
        check_heel_rocker_rate(self.heel_rocker_max_rate_deg_s)
        check_heel_slide(self.heel_slide_m)
        check_toe_off_lead_fraction(self.toe_off_lead_fraction)
        if isinstance(self.rti_max_steps, bool) or not (
                isinstance(self.rti_max_steps, int) and self.rti_max_steps >= 1):
            raise ConfigError(key['rti_max_steps'], self.rti_max_steps, 'an integer >= 1')
        if not (math.isfinite(self.rti_step_tol) and self.rti_step_tol >= 0):
            raise ConfigError(key['rti_step_tol'], self.rti_step_tol, 'a finite number >= 0')
        if self.clearance_span not in CLEARANCE_SPANS:
            raise ConfigError(key['clearance_span'], self.clearance_span,
                              'one of ' + ', '.join(CLEARANCE_SPANS))
        if self.clearance_point not in CLEARANCE_POINTS:
            raise ConfigError(key['clearance_point'], self.clearance_point,
                              'one of ' + ', '.join(CLEARANCE_POINTS))
        if not (math.isfinite(self.swing_foot_angle_deg) and
                -45.0 < self.swing_foot_angle_deg < 45.0):
            raise ConfigError(key['swing_foot_angle_deg'], self.swing_foot_angle_deg,
                              'a number in (-45, 45)')
        if self.target not in TARGETS:
            raise ConfigError(key['target'], self.target, 'one of ' + ', '.join(TARGETS))
        if not (math.isfinite(self.friction) and self.friction > 0):
            raise ConfigError(key['friction'], self.friction, 'a finite number > 0')
        names = [n.strip() for n in self.tracking_coordinates.split(',') if n.strip()]
        if any(n not in COORDINATES for n in names):
            raise ConfigError(key['tracking_coordinates'], self.tracking_coordinates,
                              'names from ' + ', '.join(COORDINATES))
        for name in ('heel_tolerance_m', 'regularisation', 'foot_length_m', 'ankle_height_m',
                     'toe_reach', 'tracking_weight', 'swing_tracking_weight', 'clearance_m',
                     'toe_off_lead_s', 'trunk_tracking_weight',
                     'clearance_duration_exponent', 'torque_rate_weight',
                     'acceleration_weight', 'acceleration_duration_exponent'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(key[name], v, 'a finite number >= 0')
        if not (math.isfinite(self.swing_fraction) and 0.0 < self.swing_fraction <= 1.0):
            raise ConfigError(key['swing_fraction'], self.swing_fraction, 'a number in (0, 1]')
        if not (math.isfinite(self.stance_delay) and 0.0 <= self.stance_delay < 1.0):
            raise ConfigError(key['stance_delay'], self.stance_delay, 'a number in [0, 1)')

    @property
    def tracking_mask(self) -> NDArray[np.float64]:
        """(5,) 1 for the tracked coordinates."""
        mask = np.zeros(_NZ)
        for n in self.tracking_coordinates.split(','):
            if n.strip():
                mask[COORDINATES.index(n.strip())] = 1.0
        return mask

    @property
    def tracking_weights(self) -> NDArray[np.float64]:
        """(5,) tracking weight per coordinate (per s and rad^2)."""
        w = self.tracking_weight * self.tracking_mask
        if self.swing_tracking_weight > 0:
            w[COORDINATES.index('alpha2')] = self.swing_tracking_weight
        i_psi = COORDINATES.index('psi')
        if self.trunk_tracking_weight > 0 and w[i_psi] > 0:
            w[i_psi] = self.trunk_tracking_weight
        return w

    def rocker(self, height_m: float, foot: FootGeometry | None = None) -> HeelRocker:
        """The stance foot's heel rocker of a subject of ``height_m`` (m)."""
        return heel_rocker(self.heel_rocker_pitch_deg, height_m, foot or self.foot(height_m),
                           self.heel_rocker_profile, self.heel_rocker_max_rate_deg_s,
                           self.heel_slide_m)

    def foot(self, height_m: float) -> FootGeometry:
        """The foot of a subject of ``height_m`` (m) with these overrides."""
        default = FootGeometry.from_height(height_m, self.toe_reach)
        return FootGeometry(self.foot_length_m or default.length_m,
                            self.ankle_height_m or default.ankle_height_m)

    @classmethod
    def from_parameters(cls, get: Callable[[str], Any]) -> DoubleSupportSettings:
        """Read ``PARAMETERS`` through ``get`` (``None`` keeps the default)."""
        return cls(**values_from(cls, get))

    @classmethod
    def from_mapping(cls, mapping: dict[str, Any]) -> DoubleSupportSettings:
        """From a flat or nested mapping (unknown keys are ignored here)."""
        return cls.from_parameters(flatten(mapping).get)


DoubleSupportSettings.PARAMETERS = parameters_of(DoubleSupportSettings)



# ------------------------------------------------------------------------------------------
# Targets
# ------------------------------------------------------------------------------------------
TARGETS: tuple[str, ...] = ('next_step', 'swing_only')
"""End-of-step rate targets: ``'next_step'`` = all rates from the next plan's start
(``relabel(next.dz0)``: the end of a step is the start of the next); ``'swing_only'`` = H5's
``gait_mpc.targets.terminal_target`` (the swing leg's rates from the next plan)."""


def swing_toe_drop(beta: Any, foot_length_m: float, ankle_height_m: float,
                   angle_rad: float) -> Any:
    """How far (m, <= 0) the swing foot's toe point is below where it is with the foot flat.

    The foot is held ``angle_rad`` dorsiflexed from perpendicular to the shank (absolute
    angle ``beta``, rad, positive with the ankle ahead of the knee), its toe contact
    ``foot_length_m`` ahead of the ankle and ``ankle_height_m`` below it:
    ``min(0, lf sin(g) - ha cos(g) + ha)``, ``g = beta + angle``. 0 when the toe is at or
    above its flat-foot height (then the ankle is the lower point). ``beta``: a number, an
    array or a CasADi expression.
    """
    if isinstance(beta, (ca.SX, ca.MX)):
        g = beta + angle_rad
        return ca.fmin(0.0, foot_length_m * ca.sin(g) - ankle_height_m * ca.cos(g)
                       + ankle_height_m)
    g = np.asarray(beta, dtype=float) + angle_rad
    return np.minimum(0.0, foot_length_m * np.sin(g) - ankle_height_m * np.cos(g)
                      + ankle_height_m)


def phase_target(plan: StepPlan, next_plan: StepPlan | None, mode: str = 'next_step'
                 ) -> StepPlan:
    """``plan`` with the end rates the double-support MPC aims at (``zT`` unchanged).

    With ``'next_step'`` every end rate is the next plan's start rate in this step's labels:
    the swing leg lands with the next step's pinned stance rates and the stance leg ends with
    the rates the capture shows for the next step's trailing leg (finite differences), the
    trunk likewise. Only boundary values of the plans are used. The last step keeps its own.
    """
    if mode == 'swing_only' or next_plan is None:
        return terminal_target(plan, next_plan, 'next_step')
    if mode != 'next_step':
        raise ValueError(f'unknown target mode {mode!r}')
    return dataclasses.replace(plan, dzT=relabel(np.asarray(next_plan.dz0, dtype=float)))


def boundary_reference(plans: Sequence[StepPlan],
                       swing_fraction: float = 1.0, stance_delay: float = STANCE_DELAY
                       ) -> Callable[[NDArray[np.float64], StepPlan], NDArray[np.float64]]:
    """A ``ReferenceFn``: per step, the cubic Hermite between its boundary states.

    Step ``plan.index`` of ``plans`` gives ``(z0, dz0)`` and ``(zT, dzT)``; the curve runs
    over the active plan's ``[t_start_s, t_end_s]`` (so quantised plans work) and is held
    constant outside. Only boundary values are used (predictive-honest).

    ``swing_fraction`` (0 < f <= 1, default 1; the nodes use
    ``DoubleSupportSettings.swing_fraction``) compresses the swing thigh's (``alpha2``)
    Hermite into the first ``f`` of the step (same boundary states), then holds ``zT``: the
    thigh reaches its landing angle in terminal swing, before the heel strike. ``f = 1`` is
    the plain Hermite on the swing thigh.

    ``stance_delay`` (0 <= d < 1, default ``STANCE_DELAY``; the nodes use
    ``DoubleSupportSettings.stance_delay``) holds the stance thigh's (``alpha1``) reference at
    ``z0`` for the first ``d`` of the step, then runs its Hermite (same boundary states) over
    the rest: in loading response the captured stance thigh hardly moves. ``d = 0`` and
    ``f = 1`` give the plain Hermite on every coordinate.
    """
    if not (0.0 < swing_fraction <= 1.0):
        raise ValueError(f'swing_fraction {swing_fraction}: expected 0 < f <= 1')
    if not (0.0 <= stance_delay < 1.0):
        raise ValueError(f'stance_delay {stance_delay}: expected 0 <= d < 1')
    by_index = {p.index: p for p in plans}
    # Per coordinate, the curve runs over [offset, offset + scale] of the step (fractions)
    # and holds its boundary values outside.
    offset = np.zeros(_NZ)
    scale = np.ones(_NZ)
    scale[2] = swing_fraction
    offset[1], scale[1] = stance_delay, 1.0 - stance_delay
    coefficients: dict[tuple[int, float], tuple[NDArray, NDArray, NDArray, NDArray]] = {}

    def horner(plan: StepPlan, T: float) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """``z0, c1, c2, c3`` of ``z(s) = z0 + s (c1 + s (c2 + s c3))`` (the Hermite)."""
        known = plan.index in by_index   # (else the plan's own boundary states, uncached)
        key = (plan.index, T)
        c = coefficients.get(key) if known else None
        if c is None:
            b = by_index[plan.index] if known else plan
            z0, zT = np.asarray(b.z0, dtype=float), np.asarray(b.zT, dtype=float)
            m0 = scale * T * np.asarray(b.dz0, dtype=float)
            m1 = scale * T * np.asarray(b.dzT, dtype=float)
            c = (z0, m0, 3.0 * (zT - z0) - 2.0 * m0 - m1, 2.0 * (z0 - zT) + m0 + m1)
            if known:
                if len(coefficients) > 64:   # (a long walk: steps are not revisited)
                    coefficients.clear()
                coefficients[key] = c
        return c

    def ref(times_s: NDArray[np.float64], plan: StepPlan) -> NDArray[np.float64]:
        T = max(plan.t_end_s - plan.t_start_s, 1e-9)
        z0, c1, c2, c3 = horner(plan, T)
        u = (np.asarray(times_s, dtype=float).reshape(-1, 1) - plan.t_start_s) / T
        s = np.clip((u - offset) / scale, 0.0, 1.0)
        return z0 + s * (c1 + s * (c2 + s * c3))

    return ref


# ------------------------------------------------------------------------------------------
# The horizon grid
# ------------------------------------------------------------------------------------------
def phase_grid(t_s: float, plan: StepPlan, period_s: float,
               knots: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Interval lengths ``h`` (s) and phase flags ``delta`` (1 = double support) of a horizon.

    The first interval is one control period; the double-support part (to ``t_toe_off``) gets
    a share of the knots proportional to its time (at least one, at most one per remaining
    control tick), the single-support part the rest; each part is split evenly.

    Args:
        t_s: now (s); the horizon ends at ``plan.t_end_s``.
        plan: the active step (quantised).
        period_s: control period (s).
        knots: number of intervals ``N`` (>= 2 for two phases).
    """
    remaining = plan.t_end_s - t_s
    r_ds = min(max(plan.t_toe_off_s - t_s, 0.0), remaining)
    h = np.zeros(knots)
    delta = np.zeros(knots)
    if r_ds <= 1e-9 or knots == 1:
        h0 = min(period_s, remaining)
        h[0] = h0 if knots > 1 else remaining
        if knots > 1:
            h[1:] = max(remaining - h0, 0.0) / (knots - 1)
        if r_ds > 1e-9:
            delta[0] = 1.0
        return h, delta
    r_ss = remaining - r_ds
    ticks = max(1, round(r_ds / period_s))
    n_ds = round(knots * r_ds / remaining)
    n_ds = max(min(2, ticks), min(n_ds, ticks))
    n_ds = max(1, min(n_ds, knots - (1 if r_ss > 1e-9 else 0)))
    n_ss = knots - n_ds
    h0 = min(period_s, r_ds)
    h[0] = h0 if n_ds > 1 else r_ds
    if n_ds > 1:
        h[1:n_ds] = (r_ds - h0) / (n_ds - 1)
    if n_ss > 0:
        h[n_ds:] = r_ss / n_ss
    else:
        h[n_ds - 1] += r_ss
    delta[:n_ds] = 1.0
    return h, delta


# ------------------------------------------------------------------------------------------
# The NLP
# ------------------------------------------------------------------------------------------
def torque_bounds6(settings: MpcSettings) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Lower and upper bounds (N·m) of ``[u1, u2, q1, q2, P1, P2]``.

    Hips and knees as ``MpcSettings.torque_bounds``. Ankles: in the contract's convention
    (``gait_contract.joints``: the shin exerts ``P`` on the foot, counter-clockwise positive
    seen from the right) a plantarflexor moment turns the foot toe-down, i.e. clockwise, so
    plantarflexion is ``P < 0`` (the ground then turns the shin back, ``-P > 0``; push-off at
    the toe is ``P2 < 0``). Hence ``-ankle_plantarflexion_nm <= P <= ankle_dorsiflexion_nm``.
    """
    lo, hi = settings.torque_bounds()
    lo_a, hi_a = -settings.ankle_plantarflexion_nm, settings.ankle_dorsiflexion_nm
    return (*lo[:4], lo_a, lo_a), (*hi[:4], hi_a, hi_a)

N_WEIGHTS = 7
"""Entries of the OCP's weight parameter, in order: effort, torque rate, terminal angle,
terminal rate, tracking, regularisation, acceleration (``PhaseLayout.params``)."""


def acceleration_terms(a: Any) -> Any:
    """The angular accelerations the smoothness cost weighs, from the coordinates' ``a``.

    ``a`` = ``[psi'', alpha1'', alpha2'', beta1'', beta2'']`` (rad/s^2, the OCP's decision
    accelerations). Returned: the joints' ``[hip1, hip2, knee1, knee2]`` accelerations, hip
    ``alpha_i'' - psi''`` and knee ``alpha_i'' - beta_i''`` (rad/s^2; CasADi SX or MX).
    """
    return ca.vertcat(a[1] - a[0], a[2] - a[0], a[1] - a[3], a[2] - a[4])


@dataclass(frozen=True)
class PhaseLayout:
    """Decision and parameter vectors of ``PhaseOcp``.

    Decision vector, stage-wise ``x_0, u_0, ..., x_N``: ``x_k = [z_k (rad), dz_k / RATE_SCALE,
    w_{k-1} / s]`` (16: the previous six torques carried for the rate cost) and
    ``u_k = [a_k / ACC_SCALE (5), lam_k / LAM_SCALE, P2_k / s_P2]`` (7).
    """

    knots: int
    NXS: ClassVar[int] = 2 * _NZ + N_INPUTS
    NUS: ClassVar[int] = _NZ + 2

    @property
    def n_x(self) -> int:
        """Length of the decision vector."""
        return self.knots * (self.NXS + self.NUS) + self.NXS

    def unpack(self, v: NDArray[np.float64],
               torque_scale: NDArray[np.float64]) -> dict[str, NDArray]:
        """SI blocks: ``a (N,5), lam (N,), P2 (N,), z (N+1,5), dz (N+1,5), w_prev (N+1,6)``."""
        v = np.asarray(v, dtype=float).reshape(-1)
        n, sx, su = self.knots, self.NXS, self.NUS
        stages = v[:n * (sx + su)].reshape(n, sx + su)
        xs = np.vstack([stages[:, :sx], v[n * (sx + su):][None, :]])
        us = stages[:, sx:]
        return {'a': ACC_SCALE * us[:, :_NZ], 'lam': LAM_SCALE * us[:, _NZ],
                'P2': torque_scale[5] * us[:, _NZ + 1], 'z': xs[:, :_NZ],
                'dz': RATE_SCALE * xs[:, _NZ:2 * _NZ], 'w_prev': xs[:, 2 * _NZ:] * torque_scale}

    def pack(self, *, a: NDArray, lam: NDArray, P2: NDArray, z: NDArray, dz: NDArray,
             w_prev: NDArray, torque_scale: NDArray[np.float64]) -> NDArray[np.float64]:
        """Inverse of ``unpack``."""
        xs = np.hstack([z, np.asarray(dz) / RATE_SCALE, np.asarray(w_prev) / torque_scale])
        us = np.hstack([np.asarray(a) / ACC_SCALE, np.asarray(lam)[:, None] / LAM_SCALE,
                        np.asarray(P2)[:, None] / torque_scale[5]])
        return np.concatenate([np.hstack([xs[:-1], us]).reshape(-1), xs[-1]])

    # parameters: x0 (10) zT (5) dzT (5) h (N) rate_scale (N) delta (N) w_prev (6)
    # weights (N_WEIGHTS: eff, rate, tz, tdz, tr, reg, acc) mask (5) ref (5N) toe (2)
    # knot toes (6 (N+1): per knot 0..N the toe point, its rate and acceleration relative to
    # the moving stance ankle; used with a heel rocker only)
    @property
    def n_p(self) -> int:
        """Length of the parameter vector."""
        n = self.knots
        return 20 + 3 * n + 6 + N_WEIGHTS + 5 + 5 * n + 2 + 6 * (n + 1)

    @property
    def knot_toe_offset(self) -> int:
        """Index of the knot toes in the parameter vector (the last ``6 (N+1)``)."""
        return self.n_p - 6 * (self.knots + 1)

    def params(self, *, x0: NDArray, zT: NDArray, dzT: NDArray, h: NDArray,
               rate_scale: NDArray, delta: NDArray, w_prev: NDArray, weights: NDArray,
               mask: NDArray, ref: NDArray, toe: NDArray,
               knot_toe: NDArray | None = None) -> NDArray[np.float64]:
        """Assemble the parameter vector (``ref`` shape (5, N), column k = knot k+1).

        ``knot_toe`` (N+1, 6): ``[p, p', p'']`` (m, m/s, m/s^2) of the toe relative to the
        stance ankle at knots 0..N (heel rocker); default ``toe`` at rest.
        """
        if knot_toe is None:
            knot_toe = np.zeros((self.knots + 1, 6))
            knot_toe[:, :2] = np.asarray(toe, dtype=float).reshape(2)
        p = np.concatenate([np.ravel(a) for a in (x0, zT, dzT, h, rate_scale, delta, w_prev,
                                                  weights, mask, np.asarray(ref).T, toe,
                                                  knot_toe)])
        if p.size != self.n_p:
            raise ValueError(f'parameter vector of {p.size}, expected {self.n_p}')
        return p


class PhaseOcp:
    """The multi-phase NLP (see the module docstring) and its solvers, built once.

    Constraint vector, stage-wise, per interval ``k``: 16 dynamics equalities, 6 torques
    ``w_k / s``, 3 toe-force rows ``[F_y, mu F_y - F_x, mu F_y + F_x] / LAM_SCALE``, the same
    3 rows of the stance-ankle reaction ``R1 = M (a_com + g) - delta F``, then for
    knot ``k+1``: toe constraint ``c`` (m) and rate ``G dz`` (m/s), knee flexion of legs 1-2,
    hip flexion of legs 1-2, trailing/swing ankle height ``y`` (m, relative to the stance
    ankle). ``bounds`` fills the limits for a phase pattern ``delta``.

    With a heel rocker (``ds_settings.heel_rocker_pitch_deg > 0``) the stance ankle moves:
    interval ``k`` uses the toe point ``p_k`` of the knot toes and adds the fictitious force
    ``M J_com^T b''_k`` to the inverse dynamics and ``b''_k`` to the stance-ankle reaction
    (``b'' = -p''``); knot ``k+1``'s rows use ``p_{k+1}`` and the rate ``n . (J2 dz - p'_{k+1})``.
    """

    N_KNOT_G = 7

    def __init__(self, ds: DoubleSupportModel, settings: MpcSettings,
                 ds_settings: DoubleSupportSettings | None = None) -> None:
        if settings.solver not in ('ipopt', 'sqp_rti'):
            raise ConfigError('mpc.solver', settings.solver,
                              'ipopt or sqp_rti with phases=double-support')
        self.ds = ds
        self.settings = settings
        self.ds_settings = ds_settings or DoubleSupportSettings()
        model = ds.model
        n = settings.knots
        self.layout = lay = PhaseLayout(n)
        self.cinv = actuated_map(model)
        lo6, hi6 = torque_bounds6(settings)
        self.torque_lo = np.array(lo6)
        self.torque_hi = np.array(hi6)
        self.torque_scale = np.array([0.5 * (b - a) for a, b in zip(lo6, hi6, strict=True)])
        scale = ca.DM(self.torque_scale)
        f_inv = structured_inverse_dynamics(model)
        lf = ds.foot.length_m
        mu = self.ds_settings.friction
        M_total = model.params.M
        g_vec = ca.DM([0.0, model.params.g])

        v = ca.SX.sym('v', lay.n_x)
        p = ca.SX.sym('p', lay.n_p)
        zT, dzT = p[10:15], p[15:20]
        o = 20
        h = p[o:o + n]
        rate_scale = p[o + n:o + 2 * n]
        delta = p[o + 2 * n:o + 3 * n]
        o += 3 * n + 6
        wts = p[o:o + N_WEIGHTS]
        o += N_WEIGHTS
        mask = p[o:o + 5]
        ref = ca.reshape(p[o + 5:o + 5 + 5 * n], 5, n)
        toe = p[o + 5 + 5 * n:o + 7 + 5 * n]
        ok = lay.knot_toe_offset
        knot_toe = ca.reshape(p[ok:ok + 6 * (n + 1)], 6, n + 1)
        self.moving = moving = self.ds_settings.heel_rocker_pitch_deg > 0.0
        """The stance ankle rolls on the heel (the knot toes are used)."""
        w_eff, w_rate, w_tz, w_tdz, w_tr, w_reg, w_acc = (wts[i] for i in range(N_WEIGHTS))
        cinv = ca.DM(self.cinv)
        sx, su = lay.NXS, lay.NUS

        zs = ca.SX.sym('z', _NZ)
        dzs = ca.SX.sym('dz', _NZ)
        ps = ca.SX.sym('p', 2)
        a2 = model.f_swing_ankle(zs)
        d = a2 - ps
        nrm = d / ca.sqrt(ca.dot(d, d))
        f_geo = ca.Function('geo', [zs, ps], [
            ds.f_constraint_jacobian(zs, ps).T, ds.f_input_matrix(zs, ps)[:, 5], nrm])
        f_knot = ca.Function('knot', [zs, dzs, ps], [ca.vertcat(
            ds.f_constraint(zs, ps), ds.f_constraint_rate(zs, dzs, ps),
            zs[1] - zs[3], zs[2] - zs[4], zs[1] - zs[0], zs[2] - zs[0], a2[1])])
        dps = ca.SX.sym('dp', 2)
        f_knot_m = ca.Function('knot_m', [zs, dzs, ps, dps], [ca.vertcat(
            ds.f_constraint(zs, ps), ds.f_constraint_rate_moving(zs, dzs, ps, dps),
            zs[1] - zs[3], zs[2] - zs[4], zs[1] - zs[0], zs[2] - zs[0], a2[1])])

        def state(k: int) -> ca.SX:
            return v[k * (sx + su):k * (sx + su) + sx]

        self.toe_clearance = self.ds_settings.clearance_point == 'toe'
        """Single-support knots bound the lower of the swing ankle and toe
        (``swing_toe_drop``) instead of the ankle."""
        foot_angle = math.radians(self.ds_settings.swing_foot_angle_deg)

        cost = 0
        g: list[ca.SX] = []
        res: list[ca.SX] = []
        kinds: list[str] = []
        torques = []
        forces = []
        for k in range(n):
            xk = state(k)
            u = v[k * (sx + su) + sx:(k + 1) * (sx + su)]
            x1 = state(k + 1)
            z, dz, wp = xk[:_NZ], RATE_SCALE * xk[_NZ:2 * _NZ], xk[2 * _NZ:]
            a = ACC_SCALE * u[:_NZ]
            lam = LAM_SCALE * u[_NZ]
            P2 = self.torque_scale[5] * u[_NZ + 1]
            toe_k = knot_toe[0:2, k] if moving else toe
            Gt, cP2, nv = f_geo(z, toe_k)
            dk = delta[k]
            Q = f_inv(z, dz, a) - dk * (Gt * lam + cP2 * P2)
            if moving:   # the fictitious force of the accelerating stance ankle's frame
                Q = Q + ds.f_fictitious(z, knot_toe[4:6, k])
            w = ca.vertcat(ca.mtimes(cinv, Q), dk * P2) / scale
            torques.append(w * scale)
            tv = ca.vertcat(-nv[1], nv[0])
            F = lam * nv + (P2 / lf) * tv
            forces.append(F)
            hk = h[k]
            z1 = z + hk * dz + 0.5 * hk ** 2 * a
            dz1 = dz + hk * a
            g.append(x1 - ca.vertcat(z1, dz1 / RATE_SCALE, w))
            kinds += ['eq'] * sx
            g.append(w)
            kinds += ['torque'] * N_INPUTS
            g.append(ca.vertcat(F[1], mu * F[1] - F[0], mu * F[1] + F[0]) / LAM_SCALE)
            kinds += ['force'] * 3
            R1 = M_total * (ds.f_com_acceleration(z, dz, a) + g_vec) - dk * F
            if moving:   # M b'' (b'' = -p'')
                R1 = R1 - M_total * knot_toe[4:6, k]
            g.append(ca.vertcat(R1[1], mu * R1[1] - R1[0], mu * R1[1] + R1[0]) / LAM_SCALE)
            kinds += ['stance_force'] * 3
            if moving:
                g.append(f_knot_m(x1[:_NZ], RATE_SCALE * x1[_NZ:2 * _NZ],
                                  knot_toe[0:2, k + 1], knot_toe[2:4, k + 1]))
            else:
                g.append(f_knot(x1[:_NZ], RATE_SCALE * x1[_NZ:2 * _NZ], toe))
            if self.toe_clearance:   # (a double-support knot keeps the trailing ankle)
                g[-1] = g[-1] + ca.vertcat(ca.DM.zeros(self.N_KNOT_G - 1), (1 - dk) * (
                    swing_toe_drop(x1[4], ds.foot.length_m, ds.foot.ankle_height_m,
                                   foot_angle)))
            kinds += ['knot'] * self.N_KNOT_G
            cost += w_eff * hk * ca.sumsqr(w)
            cost += w_rate * rate_scale[k] * ca.sumsqr(w - wp)
            cost += w_reg * (1 - dk) * ca.sumsqr(u[_NZ:])
            cost += w_tr * hk * ca.sumsqr(mask * (x1[:_NZ] - ref[:, k]))
            acc = acceleration_terms(a)
            cost += w_acc * hk * ca.sumsqr(acc)
            res += [ca.sqrt(w_eff * hk) * w, ca.sqrt(w_rate * rate_scale[k]) * (w - wp),
                    ca.sqrt(w_reg * (1 - dk)) * u[_NZ:],
                    ca.sqrt(w_tr * hk) * mask * (x1[:_NZ] - ref[:, k]),
                    ca.sqrt(w_acc * hk) * acc]
        xN = state(n)
        zN, dzN = xN[:_NZ], RATE_SCALE * xN[_NZ:2 * _NZ]
        cost += w_tz * ca.sumsqr(zN - zT) + w_tdz * ca.sumsqr(dzN - dzT)
        res += [ca.sqrt(w_tz) * (zN - zT), ca.sqrt(w_tdz) * (dzN - dzT)]
        self._residual = ca.vertcat(*res)
        """Least-squares residual: ``cost = |r|^2`` (the real-time iteration's Gauss-Newton
        Hessian ``J' J``)."""
        self._kinds = np.array(kinds)
        self.n_g = int(sum(int(gi.shape[0]) for gi in g))
        self._bound_rows = {kind: np.flatnonzero(self._kinds == kind)
                            for kind in ('force', 'knot')}
        self._bounds0 = self._fixed_bounds()
        self._nlp = {'x': v, 'p': p, 'f': cost, 'g': ca.vertcat(*g)}
        self.f_torques = ca.Function('torques', [v, p], [ca.horzcat(*torques).T])
        self.f_toe_forces = ca.Function('toe_forces', [v, p], [ca.horzcat(*forces).T])
        self.f_g = ca.Function('g', [v, p], [self._nlp['g']])
        self.solver = self._make_solver(False)
        self.warm_solver = self._make_solver(True) if settings.solver == 'ipopt' else self.solver
        self.presolver = self._make_solver(False, presolve=True)
        """``solver`` with ``PRESOLVE_BUDGET_S`` (``DoubleSupportMpc.prepare``)."""

    def condensed(self, u: ca.SX, p: ca.SX) -> ca.SX:
        """The decision vector from the scaled controls of the intervals.

        ``u_k = [a_k / ACC_SCALE, lam_k / LAM_SCALE, P2_k / s]`` (``condensed_decision``).
        """
        lay = self.layout
        n = lay.knots
        o = 20 + 3 * n
        return condensed_decision(u, p, nu=lay.NUS, h=[p[20 + k] for k in range(n)],
                                  w_prev=p[o:o + N_INPUTS], scale=ca.DM(self.torque_scale),
                                  f_torques=self.f_torques)

    def _make_solver(self, warm: bool, presolve: bool = False) -> ca.Function:
        """The NLP solver, with ``jit`` on functions compiled once and cached on disk.

        (``gait_mpc.ocp.compiled_nlp``: the subject's constants are in the source, so one
        library per subject, foot and horizon.)
        """
        plugin, opts = self._solver_options(warm, presolve)
        if self.settings.jit:
            library = compiled_nlp(self._nlp, plugin, opts, 'phases')
            if library is not None:
                return ca.nlpsol('phase_mpc', plugin, str(library), opts)
        return ca.nlpsol('phase_mpc', plugin, self._nlp, {**opts, 'expand': True})

    def _solver_options(self, warm: bool, presolve: bool = False
                        ) -> tuple[str, dict[str, Any]]:
        s = self.settings
        common: dict[str, Any] = {'print_time': False}
        if s.solver == 'sqp_rti':
            opts = dict(common)
            opts.update({'qpsol': 'qrqp', 'max_iter': 1, 'print_header': False,
                         'print_iteration': False, 'print_status': False,
                         'error_on_fail': False, 'convexify_strategy': 'regularize',
                         'qpsol_options': {'print_iter': False, 'print_header': False,
                                           'error_on_fail': False}})
            return 'sqpmethod', opts
        opts = dict(common)
        opts['ipopt'] = {
            'print_level': 0, 'sb': 'yes', 'linear_solver': 'mumps', 'tol': s.tol,
            'acceptable_tol': max(10 * s.tol, 1e-4), 'acceptable_iter': 5,
            'max_iter': s.max_iter, 'mu_strategy': 'adaptive',
            'nlp_scaling_method': 'gradient-based', 'bound_relax_factor': 1e-9,
            'max_wall_time': PRESOLVE_BUDGET_S if presolve else s.solve_budget,
        }
        if warm:
            opts['ipopt'].update({
                'warm_start_init_point': 'yes', 'mu_init': s.warm_mu_init,
                'warm_start_bound_push': 1e-6, 'warm_start_slack_bound_push': 1e-6,
                'warm_start_mult_bound_push': 1e-6, 'mu_strategy': 'monotone'})
        return 'ipopt', opts

    def _fixed_bounds(self) -> tuple[NDArray, NDArray]:
        """``(lbg, ubg)`` of the rows that are the same on every control step.

        The torque and stance-ankle reaction rows (the dynamics rows are 0); ``bounds`` fills
        in the rest.
        """
        n = self.layout.knots
        lbg = np.zeros(self.n_g)
        ubg = np.zeros(self.n_g)
        tq = self._kinds == 'torque'
        lbg[tq] = np.tile(self.torque_lo / self.torque_scale, n)
        ubg[tq] = np.tile(self.torque_hi / self.torque_scale, n)
        ubg[self._kinds == 'force'] = np.inf
        sf = self._kinds == 'stance_force'
        lbg[sf] = 0.0 if self.ds_settings.stance_unilateral else -np.inf
        ubg[sf] = np.inf
        return lbg, ubg

    def bounds(self, *, delta: NDArray, h: NDArray, knee: tuple[float, float],
               hip: tuple[float, float], ankle_low: NDArray) -> tuple[NDArray, NDArray]:
        """``(lbg, ubg)``: double-support rows active where ``delta_k = 1`` and ``h_k > 0``.

        Args:
            delta: phase flags (N,).
            h: interval lengths (N,) (s).
            knee: (min, max) knee flexion (rad).
            hip: (min, max) hip flexion (rad).
            ankle_low: lowest trailing/swing ankle height at knots 1..N (m), shape (N,).
        """
        n = self.layout.knots
        lbg, ubg = (b.copy() for b in self._bounds0)
        active = (np.asarray(delta) > 0.5) & (np.asarray(h) > 1e-9)
        lbg[self._bound_rows['force']] = np.repeat(np.where(active, 0.0, -np.inf), 3)
        lo = np.empty((n, self.N_KNOT_G))
        hi = np.empty((n, self.N_KNOT_G))
        lo[:, 0:2] = np.where(active[:, None], 0.0, -np.inf)
        hi[:, 0:2] = np.where(active[:, None], 0.0, np.inf)
        lo[:, 2:4], hi[:, 2:4] = knee
        lo[:, 4:6], hi[:, 4:6] = hip
        lo[:, 6], hi[:, 6] = np.asarray(ankle_low), np.inf
        knot = self._bound_rows['knot']
        lbg[knot] = lo.reshape(-1)
        ubg[knot] = hi.reshape(-1)
        return lbg, ubg

    # The same first-state bounds as the single-support OCP (layout.NXS, torque_scale).
    var_bounds = EndpointOcp.var_bounds


# ------------------------------------------------------------------------------------------
# The controller
# ------------------------------------------------------------------------------------------
class DoubleSupportMpc(Presolving):
    """End-point NMPC with the phase of each step (double support, then single support).

    Args:
        model: a ``gait_model.BipedModel``.
        settings: ``MpcSettings`` (weights, bounds, knots, solver). ``rti`` (the default):
            a real-time iteration (``gait_mpc.rti.RtiSolver`` on ``PhaseOcp``'s condensed
            problem, up to ``ds_settings.rti_max_steps`` Gauss-Newton steps from the previous
            solution shifted in time), with IPOPT for each step's presolve (``prepare``), for a step
            without one and as the fallback; ``ipopt``: IPOPT every control step; ``fatrop``
            is replaced by ipopt; ``sqp_rti``: CasADi's sqpmethod, one iteration.
        ds_settings: friction, heel tolerance, foot geometry.
        ds: an already built double-support model (default: from ``ds_settings``).
        reference: optional trajectory (``gait_mpc.endpoint_mpc.ReferenceFn``) tracked with
            ``ds_settings.tracking_weight`` on ``ds_settings.tracking_mask``, e.g.
            ``boundary_reference`` (boundary values only, predictive).

    The toe point of each step is computed from the state at the step's first solve
    (``DoubleSupportModel.toe_point``), the same rule the plant uses at heel strike.
    """

    _LOOP_STATE: ClassVar[tuple[str, ...]] = (
        '_prev', '_w_prev', '_stance', '_step', '_x_start', 'toe', 'toe_flat', '_roll',
        'solves', 'failures',
        'deadline_misses', 'rti_fallbacks', 'rti_unconverged', '_fallback_streak',
        '_heel_low', '_swing_end_height')
    """What ``prepare`` leaves as it was (``Presolving``); it uses the plan and the toe point
    of ``x_start`` only."""

    def __init__(self, model: Any, settings: MpcSettings,
                 ds_settings: DoubleSupportSettings | None = None,
                 ds: DoubleSupportModel | None = None,
                 reference: Callable[[NDArray[np.float64], StepPlan], NDArray[np.float64]]
                 | None = None) -> None:
        self.model = model
        self.reference = reference
        if settings.solver == 'fatrop':
            # FATROP fixes which rows are equalities when it is built; here the toe rows are
            # equalities in double support and free in single support, so IPOPT is used.
            settings = settings.replace(solver='ipopt')
        self.settings = settings
        self.ds_settings = ds_settings or DoubleSupportSettings()
        self.ds = ds or build_double_support(model, self.ds_settings.foot(model.params.height_m))
        full = settings.replace(solver='ipopt') if settings.solver == 'rti' else settings
        self.ocp = PhaseOcp(self.ds, full, self.ds_settings)
        self.rocker = self.ds_settings.rocker(model.params.height_m, self.ds.foot)
        """The stance foot's heel rocker (``HeelRocker``; off by default)."""
        self._rti: Any = None
        if settings.solver == 'rti':
            from gait_mpc.rti import RtiSolver
            self._rti = RtiSolver(self.ocp, jit=settings.jit)
        forces = np.isin(self.ocp._kinds, ('force', 'stance_force'))
        self._rti_tolerance = np.where(forces, FORCE_TOL_N / LAM_SCALE, _FEASIBILITY_TOL)
        """Per constraint row: how far a real-time iteration may violate it (solver units):
        ``_FEASIBILITY_TOL``, forces ``FORCE_TOL_N``."""
        self.rti_fallbacks = 0
        """Real-time iterations whose result failed the check."""
        self.rti_unconverged = 0
        """Real-time iterations used although a constraint was still violated by more than
        1e-4 (at most ``RTI_ACCEPTABLE_VIOLATION``; the applied torques within bounds)."""
        self.toe_off_restarts = 0
        """Toe-off ticks whose cold-started real-time iteration was cheaper than the warm one
        (and was used)."""
        self.rti_fallback = True
        """Run IPOPT when a real-time iteration fails its check (default). Off (``timing:
        realtime``): a finite iterate is used as it is (``ACCEPTABLE``), one that is not holds
        the last plan: no control step waits for a full solve."""
        self._nominal: dict[int, dict[str, Any]] = {}
        self._fallback_streak = 0
        self._presolving = False
        self._f_sw = model.f_swing_ankle
        self._fast_sw = FastFunction(model.f_swing_ankle)
        self._heel_low: float | None = None
        self._swing_end_height: float | None = None
        """The swing ankle's height at the step's end posture (m; per step)."""
        self._weights_of: tuple[DoubleSupportSettings, NDArray[np.float64]] | None = None
        """``ds_settings.tracking_weights`` and the settings they are of."""
        self.solves = 0
        self.failures = 0
        self.deadline_misses = 0
        self.reset()

    def prepare(self, plan: StepPlan, x_start: NDArray[np.float64]) -> SolveResult:
        """``Presolving.prepare`` with the start rates consistent with a rolling foot.

        With a roll that starts with a rate (``HeelRocker.profile='quadratic'``) the stance
        ankle moves at ``b'`` at the strike and the toe (at rest in the world) moves in its
        frame at ``p' = -b'``: the nominal start rates (from the pinned landing map) are
        projected onto ``G dz = n . p'`` in the kinetic-energy metric, as the plant's heel
        strike does (``start_projection`` records the change). Otherwise unchanged.
        """
        x = np.asarray(x_start, dtype=float).reshape(-1)
        projected = self.start_state(plan, x)
        if projected is not x:
            self.start_projection[int(plan.index)] = float(np.max(np.abs(projected - x)))
        return super().prepare(plan, projected)

    def start_state(self, plan: StepPlan, x_start: NDArray[np.float64]) -> NDArray[np.float64]:
        """``x_start`` (10,) with its rates consistent with the foot at ``plan``'s start.

        With a roll that starts with a rate the rates projected onto ``G dz = n . p'`` (the
        plant's heel strike and ``reset`` do the same); else ``x_start`` itself. The realtime
        node's first command, solved before the plant exists, starts from it.
        """
        x = np.asarray(x_start, dtype=float).reshape(-1)
        v0 = self.start_ankle_velocity(plan)
        if v0 is None:
            return x
        z = x[:_NZ]
        dz = self.ds.project_velocity_moving(z, x[_NZ:], self.ds.toe_point(z), -v0)
        return np.concatenate([z, dz])

    def start_ankle_velocity(self, plan: StepPlan) -> NDArray[np.float64] | None:
        """The stance ankle's ``b'`` (2,) at ``plan``'s start, ``None`` when at rest."""
        if not self.rocker.active:
            return None
        t0 = float(plan.t_start_s)
        t_flat = self.contact_end_s(plan)
        db = self.rocker.offset(t0, t0, t_flat)[1][0]
        return db if np.any(db != 0.0) else None

    def acceleration_weight(self, plan: StepPlan) -> float:
        """The smoothness weight (per s and (rad/s^2)^2) of ``plan``'s step.

        ``acceleration_weight (T / CLEARANCE_REFERENCE_STEP_S)^acceleration_duration_exponent``,
        ``T`` the plan's duration (s).
        """
        dss = self.ds_settings
        w = dss.acceleration_weight
        if dss.acceleration_duration_exponent > 0:
            w *= (max(plan.duration_s, 1e-9) / CLEARANCE_REFERENCE_STEP_S) ** \
                dss.acceleration_duration_exponent
        return w

    def contact_end_s(self, plan: StepPlan) -> float:
        """When ``plan``'s toe contact ends (s, run clock): its toe off less the lead."""
        return toe_contact_end_s(plan.t_start_s, plan.t_toe_off_s,
                                 self.ds_settings.toe_off_lead_s,
                                 self.ds_settings.toe_off_lead_fraction)

    def reset(self) -> None:
        """Forget warm start, presolves, previous torque and step (a new walk)."""
        self._nominal = {}
        self.start_projection: dict[int, float] = {}
        """Per step: the largest change (rad/s) of ``prepare``'s start-rate projection."""
        self._fallback_streak = 0
        self._heel_low = None
        self._swing_end_height = None
        self._restarted: set[int] = set()
        self._prev: dict[str, Any] | None = None
        self._w_prev: NDArray[np.float64] | None = None
        self._stance: Stance | None = None
        self._step: int | None = None
        self._x_start: NDArray[np.float64] | None = None
        self.toe = np.zeros(2)
        self.toe_flat = np.zeros(2)
        """The step's toe point relative to the stance ankle's flat position (m)."""
        self._roll = (0.0, 0.0)
        """``(t_start, t_flat)`` of the step's heel rocker (s)."""
        self._led: tuple[StepPlan | None, StepPlan | None] = (None, None)
        """The last plan given to ``solve`` and it with the toe-off lead applied."""

    def _new_step(self, x: NDArray, plan: StepPlan, t_s: float | None = None) -> None:
        if self._w_prev is not None and self._stance is not None and \
                Stance(plan.stance) != self._stance:
            tau = torques_from_inputs(self._w_prev, self._stance)
            self._w_prev = inputs_from_torques(tau, plan.stance)
        self._take_nominal(plan.index)
        self._step = plan.index
        self._stance = Stance(plan.stance)
        self._x_start = x.copy()
        self.toe = self.ds.toe_point(x[:_NZ])
        self._heel_low = None
        self._swing_end_height = None
        # heel rocker: the toe is fixed on the ground, relative to the stance ankle's flat
        # position it is b(t) + the toe point at the first solve (at the heel strike)
        self._roll = (float(plan.t_start_s), float(plan.t_toe_off_s))
        t = float(plan.t_start_s) if t_s is None else float(t_s)
        self.toe_flat = self.toe + self.rocker.offset(t, *self._roll)[0][0]

    def knot_toes(self, times_s: NDArray[np.float64], h: NDArray[np.float64] | None = None
                  ) -> NDArray[np.float64]:
        """(k, 6) ``[p, p', p'']`` of the toe relative to the stance ankle at ``times_s``.

        With the interval lengths ``h`` (k-1,) the acceleration of knot ``k < N`` is the
        average over interval ``k``, ``(p'_{k+1} - p'_k) / h_k``, as the double integrator
        of the piecewise-constant accelerations needs (the velocities at the knots exact);
        the roll's acceleration changes sign within a double support of one or two intervals.
        """
        b, db, ddb = self.rocker.offset(times_s, *self._roll)
        out = np.hstack([self.toe_flat[None, :] - b, -db, -ddb])
        if h is not None:
            hh = np.asarray(h, dtype=float)
            ok = hh > 1e-9
            avg = np.diff(out[:, 2:4], axis=0) / np.where(ok, hh, 1.0)[:, None]
            out[:-1, 4:6] = np.where(ok[:, None], avg, out[:-1, 4:6])
        return out

    def solve(self, t_s: float, x: NDArray[np.float64], plan: StepPlan) -> SolveResult:
        """One control step from the measured state ``x`` (10,) to the end of ``plan``.

        Returns:
            ``SolveResult``; ``w`` holds six inputs (``P2`` non-zero in double support).
            Never raises on solver failure (the last plan is shifted or held).
        """
        t_cpu = time.thread_time()   # (read first: only the wall clock times the solve)
        t_wall = time.perf_counter()
        s = self.settings
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != STATE_DIM or not np.all(np.isfinite(x)):
            raise ValueError('state must be 10 finite values [z, dz]')
        given, led = self._led
        if plan is not given:   # (the same plan object on every tick of a step)
            led = dataclasses.replace(plan, t_toe_off_s=self.contact_end_s(plan))
            self._led = (plan, led)
        plan = led
        if plan.index != self._step:
            self._new_step(x, plan, t_s)
        remaining = plan.t_end_s - t_s
        n = s.knots
        if remaining <= 1e-9:
            return self._hold(t_s, x, plan, (t_wall, t_cpu), remaining, SolveStatus.SUCCESS,
                              count=False)
        h, delta = phase_grid(t_s, plan, s.period_s, n)
        tau = np.cumsum(h)
        ocp = self.ocp
        w_prev = np.zeros(N_INPUTS) if self._w_prev is None else self._w_prev.copy()
        rate_scale = np.empty(n)
        rate_scale[0] = 0.0 if self._w_prev is None else 1.0 / s.period_s
        rate_scale[1:] = 1.0 / np.maximum(h[:-1], s.period_s)
        mask = np.zeros(_NZ)
        ref = np.zeros((_NZ, n))
        w_track = 0.0
        cached = self._weights_of
        if cached is None or cached[0] is not self.ds_settings:
            cached = self._weights_of = (self.ds_settings, self.ds_settings.tracking_weights)
        w_coord = cached[1]
        if self.reference is not None and w_coord.max() > 0:
            w_track = float(w_coord.max())
            mask = np.sqrt(w_coord / w_track)
            ref = np.asarray(self.reference(t_s + tau, plan), dtype=float).T
        rate_weight = self.ds_settings.torque_rate_weight or s.w_torque_rate
        weights = np.array([s.w_effort, rate_weight, s.w_terminal_angle, s.w_terminal_rate,
                            w_track, self.ds_settings.regularisation,
                            self.acceleration_weight(plan)])
        knot_toe = None
        if self.rocker.active:
            knot_toe = self.knot_toes(np.concatenate([[t_s], t_s + tau]), h)
        p = ocp.layout.params(x0=x, zT=plan.zT, dzT=plan.dzT, h=h, rate_scale=rate_scale,
                              delta=delta, w_prev=w_prev, weights=weights, mask=mask, ref=ref,
                              toe=self.toe, knot_toe=knot_toe)
        knee, hip = self._range(x, plan)
        lbg, ubg = ocp.bounds(delta=delta, h=h, knee=knee, hip=hip,
                              ankle_low=self._ankle_low(t_s, tau, delta, x, plan, knot_toe))
        self.solves += 1
        sol: dict[str, Any] | None = None
        torques: NDArray[np.float64] | None = None
        iterations = 0
        status_text = ''
        success = False
        # A real-time iteration on every control step with a plan to start from (the
        # previous solution or the step's presolve); IPOPT without one or as the fallback.
        # After FALLBACK_STREAK failed IPOPT solves in a row: real-time iterations only (from
        # the cold guess when there is no plan), until one succeeds.
        breaker = self._rti is not None and self._fallback_streak >= FALLBACK_STREAK
        use_rti = self._rti is not None and s.warm_start != 'none' and (
            self._prev is not None or breaker)
        if use_rti:
            controls = (self._shifted_controls(t_s, tau, h) if self._prev is not None else
                        self._cold_controls(tau, h, delta, x, plan))
            sol, torques, iterations, status_text = self._solve_rti(
                controls, p, lbg, ubg,
                max_steps=1 if breaker else self.ds_settings.rti_max_steps)
            if not breaker and self._toe_off_tick(t_s, plan):
                sol, torques, iterations, status_text = self._restart(
                    (sol, torques, iterations, status_text), tau, h, delta, x, plan, p, lbg,
                    ubg)
            success = status_text == 'RTI'
        fallback = self.rti_fallback and not breaker
        if sol is None and (fallback or not use_rti):
            lbx, ubx = ocp.var_bounds(x, w_prev)
            if use_rti:
                x_init, lam_g, lam_x = self._rollout(*controls, h, x), None, None
            else:
                x_init, lam_g, lam_x = self._initial_guess(t_s, tau, h, delta, x, plan)
            args: dict[str, Any] = {'x0': x_init, 'p': p, 'lbg': lbg, 'ubg': ubg,
                                    'lbx': lbx, 'ubx': ubx}
            if lam_g is not None:
                args['lam_g0'] = lam_g
                args['lam_x0'] = lam_x
            solver = (ocp.presolver if self._presolving else
                      ocp.warm_solver if lam_g is not None else ocp.solver)
            try:
                sol = solver(**args)
                stats = solver.stats()
            except RuntimeError:
                sol, stats = None, {'return_status': 'exception'}
            status_text = str(stats.get('return_status', ''))
            iterations += int(stats.get('iter_count', 0))
            success = bool(stats.get('success', False)) or status_text in _IPOPT_OK
            torques = None
            ran_ipopt = True
        else:
            ran_ipopt = False
        if torques is not None and sol is not None:   # a checked real-time iteration
            v, violation, finite = sol['x'], sol['violation'], True
        else:
            v, violation, finite = solution_quality(sol, lbg, ubg)
        success = finite and success
        # (an 'RTI' iterate was checked row by row against its tolerances already)
        unchecked = status_text in ('RTI', 'RTI_UNCHECKED', 'RTI_UNCONVERGED')
        usable = finite and (violation <= _FEASIBILITY_TOL or unchecked) and (
            success or status_text in _IPOPT_ACCEPTABLE or s.solver == 'sqp_rti' or unchecked)
        ok = usable and v is not None and sol is not None
        if ran_ipopt or status_text == 'RTI':
            self._fallback_streak = 0 if ok else self._fallback_streak + 1
        if not ok:
            self.failures += 1
            return self._hold(t_s, x, plan, (t_wall, t_cpu), remaining, SolveStatus.FAILED,
                              iterations=iterations, status_text=status_text,
                              violation=violation)
        blocks = ocp.layout.unpack(v, ocp.torque_scale)
        if torques is None:
            torques = np.array(ocp.f_torques(v, p))
        # the command within the torque bounds (a solution meets them to its tolerance)
        w6 = np.clip(torques[0], ocp.torque_lo, ocp.torque_hi)
        self._prev = {'t': t_s, 'tau': tau.copy(), 'v': v.copy(), 'torques': torques,
                      'delta': delta.copy(), 'lam_g': np.array(sol['lam_g']).reshape(-1),
                      'lam_x': np.array(sol['lam_x']).reshape(-1),
                      'u': np.column_stack([blocks['a'], blocks['lam'], blocks['P2']])}
        self._w_prev = w6.copy()
        elapsed = time.perf_counter() - t_wall
        late = elapsed > s.deadline
        if late:
            self.deadline_misses += 1
        status = (SolveStatus.SUCCESS if success and not late else
                  SolveStatus.LATE if success else SolveStatus.ACCEPTABLE)
        return _result(
            cpu_time_s=time.thread_time() - t_cpu,
            stamp_s=t_s, step_index=plan.index, stance=Stance(plan.stance), success=success,
            status=status, iterations=iterations, solve_time_s=elapsed, cost=float(sol['f']),
            w=w6, prediction_times_s=np.concatenate([[t_s], t_s + tau]),
            prediction=blocks['z'], prediction_rates=blocks['dz'], horizon=n,
            remaining_s=remaining, late=late, max_violation=violation,
            solver_status=status_text, torques_plan=torques[:, :5])

    def planned_toe_forces(self) -> NDArray[np.float64]:
        """Toe forces (N) per interval of the last solution with its phase flags.

        Shape (N, 3) = ``[Fx, Fy, delta]``; empty before the first solve.
        """
        prev = self._prev
        if prev is None:
            return np.zeros((0, 3))
        lay = self.ocp.layout
        blocks = lay.unpack(prev['v'], self.ocp.torque_scale)
        out = []
        toes = (self.knot_toes(np.concatenate([[prev['t']], prev['t'] + prev['tau']]))
                if self.rocker.active else None)
        for k in range(lay.knots):
            toe = self.toe if toes is None else toes[k, :2]
            F = self.ds.toe_force(blocks['z'][k], blocks['lam'][k], blocks['P2'][k], toe)
            out.append([F[0], F[1], prev['delta'][k]])
        return np.array(out)

    # -- pieces ---------------------------------------------------------------------------
    def _range(self, x: NDArray, plan: StepPlan) -> tuple[tuple[float, float],
                                                          tuple[float, float]]:
        s = self.settings
        zs = [plan.z0, plan.zT, x[:_NZ]]
        if self._x_start is not None:
            zs.append(self._x_start[:_NZ])
        knee = [z[1] - z[3] for z in zs] + [z[2] - z[4] for z in zs]
        hip = [z[1] - z[0] for z in zs] + [z[2] - z[0] for z in zs]
        tol = s.range_tolerance_rad
        return ((min(s.knee_flexion_min_rad, min(knee) - tol),
                 max(s.knee_flexion_max_rad, max(knee) + tol)),
                (min(s.hip_flexion_min_rad, min(hip) - tol),
                 max(s.hip_flexion_max_rad, max(hip) + tol)))

    def _ankle_low(self, t_s: float, tau: NDArray, delta: NDArray, x: NDArray,
                   plan: StepPlan, knot_toe: NDArray | None = None) -> NDArray[np.float64]:
        """Lowest trailing/swing ankle height at knots 1..N (m, relative to the stance ankle).

        With a heel rocker (``knot_toe``, (N+1, 6)) the heel floor of double support follows
        the toe point as it moves in the stance ankle's frame (``p_{k+1,y}`` + ankle height).
        """
        s = self.settings
        heel = self._heel_low
        if heel is None:   # (per step: the start posture and the toe point are fixed)
            z_start = x[:_NZ] if self._x_start is None else self._x_start[:_NZ]
            heel = self.ds.heel_floor(z_start, self.toe) - self.ds_settings.heel_tolerance_m
            self._heel_low = heel
        t_off = min(max(plan.t_toe_off_s, plan.t_start_s), plan.t_end_s)
        y_T = self._swing_end_height
        if y_T is None:   # (per step: the end posture is fixed)
            y_T = self._swing_end_height = self._height(plan.zT)
        y0 = -s.ground_tolerance_m
        yT = min(0.0, y_T) - s.ground_tolerance_m
        dss = self.ds_settings
        t_from = plan.t_start_s if dss.clearance_span == 'step' else t_off
        span = max(plan.t_end_s - t_from, 1e-9)
        frac = (t_s + tau - t_from) / span
        lift = dss.clearance_m or s.clearance_m
        if dss.clearance_duration_exponent > 0:
            lift *= (CLEARANCE_REFERENCE_STEP_S / max(plan.duration_s, 1e-9)) ** \
                dss.clearance_duration_exponent
        low = clearance_profile(frac, y0=y0, yT=yT, height_m=lift,
                                start=s.clearance_start, end=s.clearance_end)
        if knot_toe is not None:   # the floor moves with the toe (0 at the step's toe point)
            heel = heel + (knot_toe[1:, 1] - self.toe[1])
        ds_knot = np.asarray(delta) > 0.5
        now = self._height(x[:_NZ])
        if self.ocp.toe_clearance:
            # the toe is bounded once the profile starts rising (just after the toe contact
            # the foot is still pitched on its toe, not held at the swing angle)
            low = np.where(frac < s.clearance_start, -np.inf, low)
            if not ds_knot[0]:
                now += float(swing_toe_drop(x[4], self.ds.foot.length_m,
                                            self.ds.foot.ankle_height_m,
                                            math.radians(dss.swing_foot_angle_deg)))
        low = np.where(ds_knot, heel, low)
        low[0] = min(low[0], now - s.ground_tolerance_m)
        return low

    def _height(self, z: NDArray) -> float:
        """Swing/trailing ankle height above the stance ankle (m) at posture ``z``."""
        return float(self._fast_sw.call(z)[0][0, 1])

    def _shifted_controls(self, t_s: float, tau: NDArray, h: NDArray
                          ) -> tuple[NDArray, NDArray, NDArray]:
        """The previous plan averaged over each interval of the new knots.

        The controls are piecewise constant, so the average over a new interval keeps the
        previous plan's rate change across it (the double integrator's velocity at every new
        knot is the previous plan's there). Returns ``(a (N, 5) rad/s^2, lam (N,) N,
        P2 (N,) N·m)``.
        """
        prev = self._prev
        assert prev is not None
        u = prev.get('u')
        if u is None:   # (a presolve's plan: its controls taken once)
            blocks = self.ocp.layout.unpack(prev['v'], self.ocp.torque_scale)
            u = prev['u'] = np.column_stack([blocks['a'], blocks['lam'], blocks['P2']])
        old = np.empty(prev['tau'].size + 1)
        old[0] = prev['t']
        old[1:] = prev['t'] + prev['tau']
        new = np.empty(tau.size + 1)
        new[0] = t_s
        new[1:] = t_s + tau
        np.clip(new, old[0], old[-1], out=new)
        # The integral of the piecewise-constant controls at each new knot: exact from the
        # interval that holds it.
        cum = np.zeros_like(u)
        np.cumsum((u * np.diff(old)[:, None])[:-1], axis=0, out=cum[1:])
        k = np.clip(np.searchsorted(old, new, side='right') - 1, 0, u.shape[0] - 1)
        at = cum[k] + u[k] * (new - old[k])[:, None]
        width = np.diff(new)
        avg = np.diff(at, axis=0) / np.where(width > 1e-12, width, 1.0)[:, None]
        # an interval past the previous horizon's end (none in a shrinking horizon) keeps
        # the previous plan's last controls
        avg[width <= 1e-12] = u[-1]
        return avg[:, :5], avg[:, 5], avg[:, 6]

    def _toe_off_tick(self, t_s: float, plan: StepPlan) -> bool:
        """Whether this is the step's first control step after its toe off (once per step).

        Only for a step with a double-support phase, with ``toe_off_restart`` on.
        """
        if not self.ds_settings.toe_off_restart or plan.index in self._restarted:
            return False
        if not (plan.t_start_s + 1e-9 < plan.t_toe_off_s <= t_s + 1e-9):
            return False
        self._restarted.add(plan.index)
        return True

    def _restart(self, warm: tuple[Any, Any, int, str], tau: NDArray, h: NDArray,
                 delta: NDArray, x: NDArray, plan: StepPlan, p: NDArray, lbg: NDArray,
                 ubg: NDArray) -> tuple[Any, Any, int, str]:
        """At the toe off, the real-time iteration again from the cold guess; the cheaper wins.

        Of the two checked iterates the one with the lower cost is kept. The toe rows leave
        the problem there and its optimum can move to another basin: on the slow walk 07_04
        the warm iterate stayed on a local optimum of cost 13, the cold one found 2.8, the one
        IPOPT reaches on every control step (``docs/speeds.md``). The cold start takes
        ``TOE_OFF_RESTART_STEPS``; iterations of both count.
        """
        active = self._rti._active.copy()
        cold = self._solve_rti(self._cold_controls(tau, h, delta, x, plan), p, lbg, ubg,
                               max_steps=TOE_OFF_RESTART_STEPS)
        steps = warm[2] + cold[2]
        if cold[0] is not None and cold[3] == 'RTI' and (
                warm[0] is None or float(cold[0]['f']) < float(warm[0]['f'])):
            self.toe_off_restarts += 1
            return cold[0], cold[1], steps, cold[3]
        self._rti._active = active
        return warm[0], warm[1], steps, warm[3]

    def _solve_rti(self, controls: tuple[NDArray, NDArray, NDArray], p: NDArray,
                   lbg: NDArray, ubg: NDArray, max_steps: int
                   ) -> tuple[dict[str, Any] | None, NDArray | None, int, str]:
        """Real-time iteration from ``controls``, ``max_steps`` Gauss-Newton steps at most.

        Returns ``(solution like nlpsol's or None, torques (N, 6), steps, status)``: status
        ``RTI`` (checked), ``RTI_UNCONVERGED`` (nearly feasible, the applied torques within
        bounds: used), ``RTI_UNCHECKED`` (the check failed, no fallback: used as it is)
        or ``None`` with ``RTI_FALLBACK`` / ``RTI_EXCEPTION`` (the caller runs IPOPT).
        """
        a, lam, P2 = controls
        u0 = np.column_stack([a / ACC_SCALE, lam / LAM_SCALE,
                              P2 / self.ocp.torque_scale[5]]).reshape(-1)
        tol = self._rti_tolerance
        try:
            res = self._rti.solve(u0, p, lbg, ubg, max_steps=max_steps, tol=tol,
                                  step_tol=self.ds_settings.rti_step_tol or math.inf)
        except RuntimeError:
            self.rti_fallbacks += 1
            return None, None, 0, 'RTI_EXCEPTION'
        excess = np.maximum(lbg - res.g, res.g - ubg)
        sol = {'x': res.x, 'g': res.g, 'f': res.f, 'lam_g': res.lam_g,
               'lam_x': np.zeros(res.x.size), 'violation': res.violation}
        if res.finite and res.qp_ok and np.all(excess <= tol):
            return sol, res.torques, res.steps, 'RTI'
        tolerance = np.where(self.ocp._kinds == 'torque', RTI_ACCEPTABLE_TORQUE,
                             RTI_ACCEPTABLE_VIOLATION)
        if res.finite and res.qp_ok and np.all(excess <= np.maximum(tolerance, tol)):
            # not converged yet, but the command it applies is within the torque bounds and
            # the rest of the plan is nearly feasible: the next control steps go on
            # iterating (the real-time iteration's premise), no full solve
            slack = _FEASIBILITY_TOL * self.ocp.torque_scale   # (as a converged iterate's)
            w0 = res.torques[0]
            if np.all(w0 >= self.ocp.torque_lo - slack) and \
                    np.all(w0 <= self.ocp.torque_hi + slack):
                self.rti_unconverged += 1
                return sol, res.torques, res.steps, 'RTI_UNCONVERGED'
        self.rti_fallbacks += 1
        if not self.rti_fallback and res.finite and res.qp_ok:
            return sol, res.torques, res.steps, 'RTI_UNCHECKED'
        return None, None, res.steps, 'RTI_FALLBACK'

    def _initial_guess(self, t_s: float, tau: NDArray, h: NDArray, delta: NDArray,
                       x: NDArray, plan: StepPlan
                       ) -> tuple[NDArray, NDArray | None, NDArray | None]:
        prev = self._prev
        mode = self.settings.warm_start
        if mode != 'none' and prev is not None:
            v = self._rollout(*self._shifted_controls(t_s, tau, h), h, x)
            if mode == 'primal_dual' and self._rti is None:
                return v, prev['lam_g'], prev['lam_x']
            return v, None, None
        return self._rollout(*self._cold_controls(tau, h, delta, x, plan), h, x), None, None

    def _cold_controls(self, tau: NDArray, h: NDArray, delta: NDArray, x: NDArray,
                       plan: StepPlan) -> tuple[NDArray, NDArray, NDArray]:
        """A first guess without a previous plan.

        The cubic Hermite's accelerations to the end state, a third of the body weight on the
        toe in double support, no ``P2``.
        """
        a = hermite_accelerations(x, plan.zT, plan.dzT, tau, h)
        lam0 = np.where(np.asarray(delta) > 0.5, 0.3 * self.model.params.M * 9.81, 0.0)
        return a, lam0, np.zeros(len(h))

    def _rollout(self, a: NDArray, lam: NDArray, P2: NDArray, h: NDArray,
                 x: NDArray) -> NDArray[np.float64]:
        n = len(h)
        z, dz = integrate_accelerations(x, a, h)
        w = np.zeros((n + 1, N_INPUTS))
        if self._w_prev is not None:
            w[0] = self._w_prev
        w[1:] = w[0]
        return self.ocp.layout.pack(a=a, lam=lam, P2=P2, z=z, dz=dz, w_prev=w,
                                    torque_scale=self.ocp.torque_scale)

    def _hold(self, t_s: float, x: NDArray, plan: StepPlan, t0: tuple[float, float],
              remaining: float, status: int, *, iterations: int = 0, status_text: str = '',
              violation: float = 0.0, count: bool = True) -> SolveResult:
        t_wall, t_cpu = t0
        w6 = np.zeros(N_INPUTS)
        prev = self._prev
        if prev is not None:
            t_knots = prev['t'] + np.concatenate([[0.0], prev['tau'][:-1]])
            k = int(np.clip(np.searchsorted(t_knots, t_s, side='right') - 1, 0,
                            len(t_knots) - 1))
            w6 = prev['torques'][k].copy()
        elif self._w_prev is not None:
            w6 = self._w_prev.copy()
        held = status == SolveStatus.FAILED
        if held:
            self._w_prev = w6.copy()
        elapsed = time.perf_counter() - t_wall
        late = count and elapsed > self.settings.deadline
        if late:
            self.deadline_misses += 1
        zeros = np.zeros((1, _NZ))
        return _result(
            cpu_time_s=time.thread_time() - t_cpu,
            stamp_s=t_s, step_index=plan.index, stance=Stance(plan.stance), success=not held,
            status=status, iterations=iterations, solve_time_s=elapsed, cost=math.nan, w=w6,
            prediction_times_s=np.array([t_s]), prediction=x[None, :_NZ] + zeros,
            prediction_rates=x[None, _NZ:] + zeros,
            horizon=self.settings.knots if count else 0, remaining_s=remaining, held=held,
            late=late, max_violation=violation, solver_status=status_text)


_RESULT_FIELDS = {f.name: f for f in dataclasses.fields(SolveResult)}


def _result(**values: Any) -> SolveResult:
    """A ``SolveResult`` from the values its fields name (extra values dropped)."""
    return SolveResult(**{k: v for k, v in values.items() if k in _RESULT_FIELDS})


# ------------------------------------------------------------------------------------------
# Closed loop
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PhasesResult:
    """A walk with double support: H5's ``ClosedLoopResult`` plus the phase log.

    Attributes:
        loop: the walk (states, torques, solve results, step ends).
        phase: (n,) 1 where the state at ``loop.times_s[i]`` is in double support.
        grf_times_s: (k,) internal double-support steps (s).
        toe_force: (k, 2) ground reaction at the trailing toe (N).
        stance_force: (k, 2) ground reaction on the stance ankle in double support (N).
        tension_samples: internal steps with the toe pulling on the ground.
        heel_samples: internal steps with the trailing heel below the ground.
        swing_penetration: single-support swing-ankle penetration (``PenetrationReport``).
        heel_strikes: the transitions (``gait_model.double_support.HeelStrike``).
        start_rate_change: rate change (rad/s) of projecting the first state on the contact.
    """

    loop: ClosedLoopResult
    phase: NDArray[np.int64]
    grf_times_s: NDArray[np.float64]
    toe_force: NDArray[np.float64]
    stance_force: NDArray[np.float64]
    tension_samples: int
    heel_samples: int
    swing_penetration: Any
    heel_strikes: tuple[Any, ...]
    start_rate_change: float


def simulate_phases(
    plans: Sequence[StepPlan], model: Any, mpc_settings: MpcSettings,
    plant_settings: Any = None, *, ds_settings: DoubleSupportSettings | None = None,
    rate_hz: float | None = None, mpc: DoubleSupportMpc | None = None,
    progress: Callable[[float], None] | None = None,
    reference: Callable[[NDArray[np.float64], StepPlan], NDArray[np.float64]] | None = None,
) -> PhasesResult:
    """The closed loop of ``gait_mpc.closed_loop.simulate`` with double support.

    Args:
        plans: step plans (contiguous steps).
        model: a ``gait_model.BipedModel``.
        mpc_settings: MPC settings.
        plant_settings: ``gait_plant.PlantSettings`` (its ``impact`` selects the heel-strike
            map: ``'relabel'`` or ``'impact'``).
        ds_settings: double-support settings (foot, friction).
        rate_hz: control rate (Hz); default ``mpc_settings.rate_hz``.
        mpc: a controller to reuse (reset here).
        progress: called with the run-clock time after every tick.
        reference: tracking trajectory for a new controller (``boundary_reference``; the
            recommended one is ``boundary_reference(captured_boundary_plans(plans,
            fd_stance_rates))``); ignored when ``mpc`` is given.

    Raises:
        ValueError: no plans, or gaps between steps.
    """
    from gait_plant.double_support import DoubleSupportPlant, Phase
    from gait_plant.plant import PlantSettings

    if not plans:
        raise ValueError('no step plans')
    rate = float(rate_hz or mpc_settings.rate_hz)
    dt = 1.0 / rate
    qplans = quantise_plans(plans, rate)
    ds_settings = ds_settings or DoubleSupportSettings()
    if mpc is None:
        mpc = DoubleSupportMpc(model, mpc_settings, ds_settings, reference=reference)
    mpc.reset()
    plant = DoubleSupportPlant(model, plant_settings or PlantSettings(),
                               foot=mpc.ds.foot,
                               toe_off_lead_s=mpc.ds_settings.toe_off_lead_s,
                               toe_off_lead_fraction=mpc.ds_settings.toe_off_lead_fraction,
                               rocker=mpc.rocker)
    plant.reset(qplans[0])
    targets = [phase_target(p, qplans[i + 1] if i + 1 < len(qplans) else None,
                            mpc.ds_settings.target) for i, p in enumerate(qplans)]
    if mpc_settings.presolve:   # as the MPC node does when the plans arrive
        for i, target in enumerate(targets):
            mpc.prepare(target, nominal_start_state(target, targets[i - 1] if i else None))
    times, stances, states, torques, efforts, phases = [], [], [], [], [], []
    results: list[SolveResult] = []
    ends: list[StepEnd] = []
    previous_end: int | None = None
    for i, plan in enumerate(qplans):
        k0, k1 = step_ticks(plan, rate)
        if previous_end is not None and k0 != previous_end:
            raise ValueError(f'step {plan.index} starts at tick {k0}, the previous ended at '
                             f'{previous_end}: steps must be contiguous')
        if i > 0:
            plant.change_stance(plan.stance, plan)
        target = targets[i]
        for k in range(k0, k1):
            t = k * dt
            times.append(t)
            stances.append(int(plan.stance))
            states.append(plant.x.copy())
            phases.append(int(plant.phase == Phase.DOUBLE))
            result = mpc.solve(t, plant.x, target)
            results.append(result)
            efforts_q = None
            if plant.phase == Phase.DOUBLE:
                efforts_q = plant.generalised_torques(result.w)
            plant.advance(result.w, dt)
            torques.append(torques_from_inputs(result.w, plan.stance))
            if efforts_q is None:
                efforts_q = plant.generalised_torques()
            efforts.append(segments_from_coordinates(efforts_q, plan.stance))
            if progress is not None:
                progress((k + 1) * dt)
        ends.append(StepEnd(plan.index, Stance(plan.stance), k1 * dt, plant.x.copy(), plan.zT))
        previous_end = k1
    last = qplans[-1]
    assert previous_end is not None
    times.append(previous_end * dt)
    stances.append(int(last.stance))
    states.append(plant.x.copy())
    phases.append(int(plant.phase == Phase.DOUBLE))
    st = np.array(states).reshape(-1, STATE_DIM)
    stance_arr = np.array(stances, dtype=np.int64)
    angles = np.array([segments_from_coordinates(x[:_NZ], s)
                       for x, s in zip(st, stance_arr, strict=True)])
    rates = np.array([segments_from_coordinates(x[_NZ:], s)
                      for x, s in zip(st, stance_arr, strict=True)])
    loop = ClosedLoopResult(
        plans=qplans, times_s=np.array(times), stance=stance_arr, states=st, angles=angles,
        rates=rates, torques=np.array(torques), efforts=np.array(efforts),
        results=tuple(results), step_ends=tuple(ends), penetration=plant.penetration,
        landing_heights_m=tuple(plant.landing_heights_m))
    t_grf, toe_f, stance_f = plant.log.arrays()
    return PhasesResult(
        loop=loop, phase=np.array(phases, dtype=np.int64), grf_times_s=t_grf,
        toe_force=toe_f, stance_force=stance_f, tension_samples=plant.log.tension_samples,
        heel_samples=plant.log.heel_samples, swing_penetration=plant.penetration,
        heel_strikes=tuple(plant.log.heel_strikes),
        start_rate_change=plant.log.start_rate_change)
