"""Double support of the planar 5-link biped: a trailing foot pivoting about its toe (issue 7).

Model (see ``docs/double_support.md``). In double support the new stance leg
(index 1) has just landed: its ankle is pinned at the origin, exactly as in the seed's single
support model (``gait_model.dynamics``; coordinates ``z = [psi, alpha1, alpha2, beta1, beta2]``,
rad, ``gait_contract.joints``). The trailing leg (index 2) stands on a *massless rigid foot*
of length ``lf`` (``FootGeometry``) from its ankle to a toe contact point ``p`` that is fixed
on the ground until toe off. The foot pivots freely about ``p``, so the trailing ankle can
rise as the heel lifts (the foot rolls over the toes). Eliminating the (massless) foot angle
leaves one holonomic constraint on ``z``::

    c(z; p) = |a2(z) - p| - lf = 0

with ``a2`` the trailing (swing-index) ankle of the pinned model. The foot transmits a force
``F`` from the ground to the shin at the ankle; its moment balance about the toe gives

    F = lam n + (P2 / lf) t,   n = (a2 - p) / |a2 - p|,   t = (-n_y, n_x),

``lam`` (N, > 0 = compressive) being the Lagrange multiplier of ``c`` and ``P2`` the trailing
ankle torque (``gait_contract.joints``: the shin exerts ``P2`` on the foot). ``F`` is also the
ground reaction at the toe (the foot is massless). The equations of motion are

    B(z) z'' + h(z, z') = Cds(z; p) w + G(z; p)^T lam,     G = dc/dz = n^T J2,

with ``w = [u1, u2, q1, q2, P1, P2]`` (N·m, order ``INPUTS``) and ``Cds`` the seed's ``C`` with
the ``P2`` column extended by the foot: ``C[:, P2] + J2^T t / lf``. The stance-ankle ground
reaction follows from the linear momentum, ``R1 = M (a_com + g e_y) - F``.

Everything is derived from the existing Lagrangian (``BipedModel``: ``f_mass_matrix``,
``f_bias``, ``f_input_matrix``, ``f_swing_ankle``, ``f_com``); nothing is re-derived here.
Forward dynamics solve the index-1 KKT system (with optional Baumgarte stabilisation);
inverse dynamics take the multiplier ``lam`` and ``P2`` as given (double support is
over-actuated: 6 torques and 1 multiplier for 5 equations).

Heel strike (``heel_strike``): the transition from single support into the next step's
double support, either ``'relabel'`` (the seed's velocity continuity, then the rates projected
onto the new toe constraint in the kinetic-energy metric) or ``'impact'`` (a rigid, perfectly
inelastic impact of the landing foot in the free-hip form with the post-impact contacts
enforced: new stance ankle at rest and the trailing foot on its toe). ``contact_impact`` is
that impact for any free-hip pre-impact velocity, optionally with the landing knee braced
(it keeps its flexion rate through the impact).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gait_contract.errors import ConfigError
from gait_contract.joints import N_COORDINATES, N_INPUTS
from gait_contract.records import StepPlan
from gait_model.anthropometry import SubjectError
from gait_model.dynamics import BipedModel, relabel

__all__ = [
    'BALL_REACH_FRACTION',
    'FOOT_PARAMETERS',
    'HEEL_ROCKER_KEY',
    'HEEL_ROCKER_PROFILES',
    'HEEL_ROCKER_PROFILE_KEY',
    'HEEL_ROCKER_RATE_KEY',
    'HEEL_SLIDE_KEY',
    'HEEL_STRIKE_MODES',
    'LANDINGS',
    'MAX_HEEL_SLIDE_M',
    'MAX_LIFT',
    'MIN_LIFT',
    'TOE_OFF_LEAD_FRACTION',
    'TOE_OFF_LEAD_FRACTION_KEY',
    'TOE_OFF_LEAD_KEY',
    'TOE_OFF_LEAD_S',
    'TOE_TIP_REACH_FRACTION',
    'DoubleSupportModel',
    'FootGeometry',
    'HeelRocker',
    'HeelStrike',
    'build_double_support',
    'check_heel_rocker_rate',
    'check_heel_slide',
    'check_toe_off_lead',
    'check_toe_off_lead_fraction',
    'contact_impact',
    'foot_geometry',
    'heel_rocker',
    'heel_rocker_from',
    'heel_strike',
    'landing_plans',
    'toe_contact_end_s',
]

HEEL_STRIKE_MODES: tuple[str, ...] = ('relabel', 'impact')
"""``'relabel'``: velocity continuity (seed) plus projection onto the new contact;
``'impact'``: rigid-impact map (impulsive reactions, inelastic)."""

MIN_LIFT = 0.1
"""Smallest trailing-ankle height above its toe point at a phase start (foot lengths)."""
MAX_LIFT = 0.9
"""Largest trailing-ankle height above its toe point at a phase start (foot lengths)."""

_NZ = N_COORDINATES
_P2 = 5
"""Column of ``P2`` in ``w`` (order ``INPUTS``)."""

# Drillis & Contini (1966), as tabulated by Winter (2009, fig. 4.1): foot length 0.152 H,
# ankle height 0.039 H. The ankle is taken 0.23 and the metatarsal heads 0.73 foot lengths
# from the heel.
_FOOT_LENGTH_FRACTION = 0.152
_ANKLE_HEIGHT_FRACTION = 0.039
BALL_REACH_FRACTION = 0.5
"""Ankle to the ball of the foot, in foot lengths (horizontal, foot flat)."""
TOE_TIP_REACH_FRACTION = 0.77
"""Ankle to the toe tip, in foot lengths (horizontal, foot flat)."""
TOE_OFF_LEAD_KEY = 'mpc.double_support.toe_off_lead_s'
"""The parameter key of that lead, one name for every node that needs it (the MPC's
``DoubleSupportSettings.toe_off_lead_s``, the plant, the reference)."""
TOE_OFF_LEAD_S = 0.06
"""How long (s) before the detected toe off (Zeni) the toe contact of double support ends by
default: the toe is nearly unloaded at the end of pre-swing (chosen by leave-one-out over
the six CMU trials, docs/double_support.md)."""
TOE_OFF_LEAD_FRACTION_KEY = 'mpc.double_support.toe_off_lead_fraction'
"""The parameter key of the lead's part that scales with the double support, read by the
same nodes as ``TOE_OFF_LEAD_KEY``."""
TOE_OFF_LEAD_FRACTION = 0.0
"""Default of that part: the fraction (of the plan's double support, heel strike to the
detected toe off) added to ``TOE_OFF_LEAD_S``; 0 = a fixed lead."""


def toe_contact_end_s(t_start_s: float, t_toe_off_s: float, lead_s: float = TOE_OFF_LEAD_S,
                      lead_fraction: float = TOE_OFF_LEAD_FRACTION) -> float:
    """When the trailing toe's contact ends (s, on the clock of the arguments).

    The plan's detected toe off ``t_toe_off_s`` less a lead of
    ``lead_s + lead_fraction (t_toe_off_s - t_start_s)``, never before the step start
    ``t_start_s``: the toe is nearly unloaded over the end of pre-swing, a part of the double
    support that lasts longer on slower walks. The one rule of the MPC, the plant, the
    reference and the landing plans.
    """
    t0, t_off = float(t_start_s), float(t_toe_off_s)
    lead = float(lead_s) + float(lead_fraction) * max(0.0, t_off - t0)
    if lead <= 0.0:
        return t_off
    return max(t0, t_off - lead)


@dataclass(frozen=True)
class FootGeometry:
    """The trailing leg's foot: a massless rigid link from the ankle to the toe contact.

    Attributes:
        length_m: ankle joint to the toe contact point (ball of the foot) (m).
        ankle_height_m: ankle joint above the ground with the foot flat (m); the trailing
            ankle may not come lower above the ground line (heel on the ground).
    """

    length_m: float
    ankle_height_m: float

    def __post_init__(self) -> None:
        lf, ha = float(self.length_m), float(self.ankle_height_m)
        if not (math.isfinite(lf) and math.isfinite(ha) and 0.0 < ha < lf <= 0.5):
            raise SubjectError(
                f'foot geometry length {lf:g} m, ankle height {ha:g} m: expected '
                '0 < ankle height < length <= 0.5 m')

    @property
    def flat_reach_m(self) -> float:
        """Horizontal ankle-to-toe distance with the foot flat (m)."""
        return math.sqrt(self.length_m**2 - self.ankle_height_m**2)

    @property
    def flat_offset(self) -> NDArray[np.float64]:
        """Toe point minus ankle with the foot flat, ``[reach, -ankle height]`` (m)."""
        return np.array([self.flat_reach_m, -self.ankle_height_m])

    @classmethod
    def from_height(cls, height_m: float, reach_fraction: float = BALL_REACH_FRACTION
                    ) -> FootGeometry:
        """Anthropometric default for a subject of ``height_m`` (m).

        Foot length 0.152 H and ankle height 0.039 H (Drillis & Contini, in Winter 2009);
        the toe contact ``reach_fraction`` foot lengths in front of the ankle: 0.5 = the ball
        of the foot (metatarsal heads, default), ``TOE_TIP_REACH_FRACTION`` = the toe tip.
        """
        h = float(height_m)
        reach = float(reach_fraction) * _FOOT_LENGTH_FRACTION * h
        ha = _ANKLE_HEIGHT_FRACTION * h
        return cls(length_m=math.hypot(reach, ha), ankle_height_m=ha)


FOOT_PARAMETERS: dict[str, Any] = {
    'model.foot_length_m': 0.0, 'model.toe_reach_fraction': TOE_TIP_REACH_FRACTION,
    'model.ankle_height_m': 0.0, 'model.heel_rocker_pitch_deg': 10.0,
    'model.heel_rocker_profile': 'quadratic', 'model.heel_rocker_max_rate_deg_s': 0.0,
    'model.heel_slide_m': 0.03,
}
"""The trailing foot of double support (the keys and defaults of
``gait_mpc.double_support.DoubleSupportSettings``, read by the playback, MPC and plant
nodes; 0 = from the subject's height), and the stance foot's heel rocker
(``HEEL_ROCKER_KEY``, deg, 0 = off, ``HEEL_ROCKER_PROFILE_KEY`` and the experimental
``HEEL_ROCKER_RATE_KEY``, deg/s, 0 = no limit, and ``HEEL_SLIDE_KEY``, m, 0 = off; the
playback, the MPC and the plant read them). The rocker's defaults, 10 deg and
``'quadratic'`` (with the MPC's ``swing_tracking_weight`` then 300), are leave-one-subject-out's
choice over a pitch x weight grid of the ten shared walks among
the pitches that walk the bundled default gait without a failed solve (``docs/speeds.md``,
session 10); no rate limit (session 11); a slide of 3 cm (leave one subject out and leave one
pace out over {0, 1, 2, 3, 4} cm, session 13)."""


def foot_geometry(get: Callable[[str], Any], height_m: float) -> FootGeometry:
    """The trailing foot from the ``FOOT_PARAMETERS`` read with ``get(name)`` (m).

    The rule of ``DoubleSupportSettings.foot``: a length or height of 0 is taken from
    ``FootGeometry.from_height(height_m, toe_reach_fraction)``.
    """
    default = FootGeometry.from_height(height_m, float(get('model.toe_reach_fraction')))
    return FootGeometry(float(get('model.foot_length_m')) or default.length_m,
                        float(get('model.ankle_height_m')) or default.ankle_height_m)


HEEL_ROCKER_KEY = 'model.heel_rocker_pitch_deg'
"""The parameter key of the stance foot's pitch at the heel strike (deg, toe up; 0 = off)."""
HEEL_BACK_FRACTION = 0.23
"""Heel point behind the ankle, in anatomical foot lengths (0.152 H)."""
MAX_HEEL_ROCKER_DEG = 60.0
"""The pitch at the heel strike must be below this (deg)."""
HEEL_ROCKER_PROFILE_KEY = 'model.heel_rocker_profile'
"""The parameter key of the roll's pitch profile (``HEEL_ROCKER_PROFILES``)."""
HEEL_ROCKER_RATE_KEY = 'model.heel_rocker_max_rate_deg_s'
"""The parameter key of the roll's largest pitch rate (deg/s; 0 = no limit): a roll shorter
than the pitch allows starts from a smaller pitch (``HeelRocker.max_rate_rad_s``)."""
HEEL_SLIDE_KEY = 'model.heel_slide_m'
"""The parameter key of the stance ankle's forward travel after the heel strike (m; 0 = off):
the foot lands still moving forward and stops over its roll (``HeelRocker.slide_m``)."""
MAX_HEEL_SLIDE_M = 0.1
"""The slide must be below this (m)."""
HEEL_ROCKER_PROFILES: tuple[str, ...] = ('smoothstep', 'quadratic')
"""``theta(s) / theta0``: ``'smoothstep'`` = ``1 - (3 s^2 - 2 s^3)`` (no rate at the strike or at
foot flat; ``HeelRocker``'s default); ``'quadratic'`` = ``(1 - s)^2`` (the parameter default,
``FOOT_PARAMETERS``: the foot lands rolling, rate ``-2 theta0 / T`` at the strike, constant
acceleration ``2 theta0 / T^2``, no rate at foot flat)."""


def check_heel_rocker_profile(value: Any) -> str:
    """``model.heel_rocker_profile`` checked: one of ``HEEL_ROCKER_PROFILES``.

    Raises:
        ConfigError: otherwise.
    """
    if not isinstance(value, str) or value not in HEEL_ROCKER_PROFILES:
        raise ConfigError(HEEL_ROCKER_PROFILE_KEY, value, 'one of ' + ', '.join(
            HEEL_ROCKER_PROFILES))
    return value


def _finite_number(key: str, value: Any, ok: Callable[[float], bool], expected: str) -> float:
    """``float(value)`` if it is finite and ``ok``; else ``ConfigError(key, value, expected)``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(key, value, expected) from None
    if not (math.isfinite(v) and ok(v)):
        raise ConfigError(key, value, expected)
    return v


def check_heel_rocker_rate(value: Any) -> float:
    """``model.heel_rocker_max_rate_deg_s`` checked: finite and ``>= 0`` (deg/s, 0 = no limit).

    Raises:
        ConfigError: otherwise.
    """
    return _finite_number(HEEL_ROCKER_RATE_KEY, value, lambda v: v >= 0.0,
                          'a number >= 0 (deg/s)')


def check_heel_slide(value: Any) -> float:
    """``model.heel_slide_m`` checked: finite, ``0 <= v < 0.1`` (m, 0 = off).

    Raises:
        ConfigError: otherwise.
    """
    return _finite_number(HEEL_SLIDE_KEY, value, lambda v: 0.0 <= v < MAX_HEEL_SLIDE_M,
                          'a number in [0, 0.1) (m)')


def check_toe_off_lead(value: Any) -> float:
    """``mpc.double_support.toe_off_lead_s`` checked: finite and ``>= 0`` (s).

    Raises:
        ConfigError: otherwise.
    """
    return _finite_number(TOE_OFF_LEAD_KEY, value, lambda v: v >= 0.0, 'a number >= 0 (s)')


def check_toe_off_lead_fraction(value: Any) -> float:
    """``mpc.double_support.toe_off_lead_fraction`` checked: finite, ``0 <= v < 1``.

    Raises:
        ConfigError: otherwise.
    """
    return _finite_number(TOE_OFF_LEAD_FRACTION_KEY, value, lambda v: 0.0 <= v < 1.0,
                          'a number in [0, 1) (fraction of the double support)')


def check_heel_rocker_pitch(value: Any) -> float:
    """``model.heel_rocker_pitch_deg`` checked: finite, ``0 <= v < 60`` (deg).

    Raises:
        ConfigError: otherwise.
    """
    return _finite_number(HEEL_ROCKER_KEY, value, lambda v: 0.0 <= v < MAX_HEEL_ROCKER_DEG,
                          'a number in [0, 60) (deg)')


@dataclass(frozen=True)
class HeelRocker:
    """The stance foot rolling on its heel in double support (prescribed pitch).

    The stance foot is rigid and pivots about its heel point; its pitch (rad, toe up
    positive) is ``theta(t) = pitch_rad (1 - smoothstep(s))``, ``smoothstep(s) = 3 s^2 -
    2 s^3``, ``s = (t - t_start) / (t_flat - t_start)`` clipped to ``[0, 1]``: from the heel
    strike ``t_start`` to the end of the toe contact ``t_flat`` (foot flat), zero rate at
    both ends; ``profile='quadratic'``: ``theta = pitch_rad (1 - s)^2`` (the foot lands
    rolling, rate ``-2 pitch_rad / T`` at ``t_start``, none at ``t_flat``). With the foot
    flat the ankle is ``r0 = (heel_back_m, ankle_height_m)`` from
    the heel; at pitch ``theta`` it is ``R(theta) r0`` (counter-clockwise). The stance
    ankle's offset from its final (flat) position is ``b(t) = R(theta(t)) r0 - r0``; ``b = 0``
    once flat (single support is the pinned model).

    With ``max_rate_rad_s > 0`` a roll of duration ``T`` starts from ``min(pitch_rad,
    max_rate_rad_s T / k)``, ``k`` = 2 (quadratic) or 1.5 (smoothstep): the largest pitch
    rate of the roll is then at most ``max_rate_rad_s``, so a short double support lands
    flatter instead of slapping the foot down faster.

    With ``slide_m > 0`` (and a roll) the foot also lands still travelling forward: the
    offset gains ``(-slide_m (1 - s)^2, 0)`` over the same window, so the ankle starts
    ``slide_m`` behind its final place at ``2 slide_m / T`` forward and stops at foot flat
    (constant deceleration). At the heel strike the captured stance leg barely rotates while
    the body moves on (``docs/speeds.md``, session 13): the foot has not stopped yet (heel
    slip, heel pad and shoe).

    Attributes:
        pitch_rad: ``theta0`` (rad), 0 = off (the pinned stance ankle).
        heel_back_m: the ankle in front of the heel point (m), ``0.23 * 0.152 H``.
        ankle_height_m: the ankle above the heel point (m), the foot's ankle height.
        profile: one of ``HEEL_ROCKER_PROFILES`` (default ``'smoothstep'``).
        max_rate_rad_s: the roll's largest pitch rate (rad/s), 0 = no limit (default).
        slide_m: the ankle's forward travel from the heel strike to foot flat (m), 0 = none
            (default); only with a roll (``pitch_rad > 0``).
    """

    pitch_rad: float = 0.0
    heel_back_m: float = 0.0
    ankle_height_m: float = 0.0
    profile: str = 'smoothstep'
    max_rate_rad_s: float = 0.0
    slide_m: float = 0.0

    def __post_init__(self) -> None:
        check_heel_rocker_profile(self.profile)
        _finite_number(HEEL_ROCKER_RATE_KEY, self.max_rate_rad_s, lambda v: v >= 0.0,
                       'a number >= 0 (rad/s here)')
        check_heel_slide(self.slide_m)

    @property
    def active(self) -> bool:
        """Whether the stance foot rolls (``pitch_rad > 0``)."""
        return self.pitch_rad > 0.0

    @property
    def r0(self) -> NDArray[np.float64]:
        """Ankle relative to the heel point with the foot flat (m)."""
        return np.array([self.heel_back_m, self.ankle_height_m])

    def initial_pitch(self, duration_s: float) -> float:
        """``theta0`` (rad) of a roll lasting ``duration_s`` (s).

        ``pitch_rad``, or less when ``max_rate_rad_s`` limits the roll's peak rate.
        """
        if self.max_rate_rad_s <= 0.0:
            return self.pitch_rad
        k = 2.0 if self.profile == 'quadratic' else 1.5   # peak rate = k theta0 / T
        return min(self.pitch_rad, self.max_rate_rad_s * max(float(duration_s), 0.0) / k)

    def pitch(self, t: ArrayLike, t_start: float, t_flat: float
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``theta, dtheta/dt, d2theta/dt2`` (rad, rad/s, rad/s^2) at times ``t`` (s)."""
        tt = np.asarray(t, dtype=float).reshape(-1)
        T = float(t_flat) - float(t_start)
        if not self.active or T <= 1e-9:
            z = np.zeros(tt.size)
            return z, z.copy(), z.copy()
        s = (tt - float(t_start)) / T
        # (the acceleration jumps at both ends: the value of the interval that starts at
        # ``t``, i.e. from the right: -6 theta0 / T^2 at ``t_start``, 0 at ``t_flat``)
        inside = (s >= 0.0) & (s < 1.0)
        s = np.clip(s, 0.0, 1.0)
        th0 = self.initial_pitch(T)
        if self.profile == 'quadratic':
            # (the rate from the right at ``t_start``: -2 theta0 / T; before it the foot is
            # at theta0 without rate)
            theta = th0 * (1.0 - s)**2
            dtheta = np.where(inside, -2.0 * th0 * (1.0 - s) / T, 0.0)
            ddtheta = np.where(inside, 2.0 * th0 / T**2, 0.0)
            return theta, dtheta, ddtheta
        theta = th0 * (1.0 - (3.0 * s**2 - 2.0 * s**3))
        dtheta = np.where(inside, -th0 * 6.0 * s * (1.0 - s) / T, 0.0)
        ddtheta = np.where(inside, -th0 * (6.0 - 12.0 * s) / T**2, 0.0)
        return theta, dtheta, ddtheta

    def offset(self, t: ArrayLike, t_start: float, t_flat: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``b, db/dt, d2b/dt2`` (m, m/s, m/s^2), each shape (k, 2), at times ``t`` (s).

        ``b = R(theta) r0 - r0``; ``b' = theta' R'(theta) r0``, ``b'' = theta'' R'(theta) r0
        - theta'^2 R(theta) r0`` (``R' r0 = R(theta) (-r0_y, r0_x)``), plus the slide's
        ``(-slide_m (1 - s)^2, 0)`` and its derivatives (the acceleration from the right at
        ``t_start``, as the pitch's).
        """
        theta, dth, ddth = self.pitch(t, t_start, t_flat)
        c, s = np.cos(theta), np.sin(theta)
        rx, ry = self.heel_back_m, self.ankle_height_m
        Rr = np.column_stack([c * rx - s * ry, s * rx + c * ry])     # R(theta) r0
        dRr = np.column_stack([-s * rx - c * ry, c * rx - s * ry])   # R'(theta) r0
        b = Rr - self.r0
        if not self.active:
            b = np.zeros_like(Rr)
        db = dth[:, None] * dRr
        ddb = ddth[:, None] * dRr - (dth**2)[:, None] * Rr
        T = float(t_flat) - float(t_start)
        if self.slide_m > 0.0 and self.active and T > 1e-9:
            u = (np.asarray(t, dtype=float).reshape(-1) - float(t_start)) / T
            inside = (u >= 0.0) & (u < 1.0)
            u = np.clip(u, 0.0, 1.0)
            d = self.slide_m
            b[:, 0] -= d * (1.0 - u)**2
            db[:, 0] += np.where(inside, 2.0 * d * (1.0 - u) / T, 0.0)
            ddb[:, 0] += np.where(inside, -2.0 * d / T**2, 0.0)
        return b, db, ddb


def heel_rocker(pitch_deg: float, height_m: float, foot: FootGeometry | None = None,
                profile: str = 'smoothstep', max_rate_deg_s: float = 0.0,
                slide_m: float = 0.0) -> HeelRocker:
    """The heel rocker of a subject of ``height_m`` (m) with ``pitch_deg`` at heel strike.

    Heel point ``0.23 * 0.152 H`` behind and the ankle height (``foot.ankle_height_m``,
    default ``0.039 H``) below the ankle; the roll's pitch rate at most ``max_rate_deg_s``
    (deg/s, 0 = no limit); the ankle's forward slide ``slide_m`` (m, 0 = none).

    Raises:
        ConfigError: ``pitch_deg`` not in ``[0, 60)``, ``profile`` not one of
            ``HEEL_ROCKER_PROFILES``, ``max_rate_deg_s`` negative or not finite, or
            ``slide_m`` not in ``[0, 0.1)``.
    """
    deg = check_heel_rocker_pitch(pitch_deg)
    prof = check_heel_rocker_profile(profile)
    rate = math.radians(check_heel_rocker_rate(max_rate_deg_s))
    slide = check_heel_slide(slide_m)
    h = float(height_m)
    ha = foot.ankle_height_m if foot is not None else _ANKLE_HEIGHT_FRACTION * h
    return HeelRocker(math.radians(deg), HEEL_BACK_FRACTION * _FOOT_LENGTH_FRACTION * h, ha,
                      prof, rate, slide)


def heel_rocker_from(get: Callable[[str], Any], height_m: float,
                     foot: FootGeometry | None = None) -> HeelRocker:
    """The stance foot's heel rocker from the ``FOOT_PARAMETERS`` read with ``get(name)``.

    ``heel_rocker`` of ``HEEL_ROCKER_KEY``, ``HEEL_ROCKER_PROFILE_KEY``,
    ``HEEL_ROCKER_RATE_KEY`` and ``HEEL_SLIDE_KEY`` (the rule the playback and plant nodes
    share, as ``foot_geometry`` for the foot).

    Raises:
        ConfigError: a pitch, profile, rate or slide ``heel_rocker`` refuses.
    """
    return heel_rocker(get(HEEL_ROCKER_KEY), height_m, foot, get(HEEL_ROCKER_PROFILE_KEY),
                       get(HEEL_ROCKER_RATE_KEY), get(HEEL_SLIDE_KEY))


@dataclass(frozen=True)
class HeelStrike:
    """Result of ``heel_strike``: the new step's state and what the transition did.

    Attributes:
        z: angles after the transition, new stance labels (rad), shape (5,).
        dz: rates after the transition, new stance labels (rad/s), shape (5,).
        toe: the trailing toe point of the new double support, relative to the new stance
            ankle (m), shape (2,); ``None`` when no double support follows.
        impulse: impulses (N·s): ``[new stance ankle x, y, trailing toe (along the foot)]``
            (the last one 0 without double support); zeros for ``'relabel'`` without
            projection.
        energy_loss_j: kinetic energy lost (J, >= 0 for an impact).
        dz_change: largest absolute change of a rate beyond relabelling (rad/s).
    """

    z: NDArray[np.float64]
    dz: NDArray[np.float64]
    toe: NDArray[np.float64] | None
    impulse: NDArray[np.float64]
    energy_loss_j: float
    dz_change: float


def _vec(v: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    arr = np.asarray(v, dtype=float).reshape(-1)
    if arr.size != n:
        raise ValueError(f'{name} must have {n} values, got {arr.size}')
    return arr


class DoubleSupportModel:
    """Closed-chain double-support dynamics of one subject (CasADi functions, build once).

    Args:
        model: the subject's ``BipedModel`` (pinned single support and free-hip form).
        foot: the trailing foot.

    Attributes (``casadi.Function``, SX inside; ``p`` = toe point (m, relative to the stance
    ankle), shape (2,)):
        f_constraint: ``(z, p) -> c`` (m), ``|a2 - p| - lf``.
        f_constraint_jacobian: ``(z, p) -> G`` (1x5) (m/rad).
        f_constraint_bias: ``(z, dz, p) -> dG/dt dz`` (m/s^2).
        f_constraint_rate: ``(z, dz, p) -> G dz`` (m/s).
        f_input_matrix: ``(z, p) -> Cds`` (5x6), columns ``INPUTS``.
        f_toe_force: ``(z, lam, P2, p) -> F`` (2,) ground reaction at the toe (N).
        f_forward: ``(z, dz, w, p, omega) -> [ddz (5), lam (1)]``: KKT solve; ``omega``
            (1/s) is the Baumgarte rate (``G ddz = -bias - 2 omega c' - omega^2 c``), 0 = none.
        f_inverse: ``(z, dz, ddz, lam, P2, p) -> w`` (6,) joint torques (N·m) with the given
            multiplier ``lam`` (N) and trailing ankle torque ``P2`` (N·m).
        f_stance_force: ``(z, dz, ddz, lam, P2, p) -> R1`` (2,) ground reaction on the stance
            ankle (N).
        f_ode: ``(x[10], w[6], p, omega) -> dx[10]``.
        f_com_acceleration: ``(z, dz, ddz) -> a_com`` (2,) whole-body COM acceleration
            (m/s^2); the stance-ankle reaction is ``M (a_com + g e_y) - F``.
    """

    def __init__(self, model: BipedModel, foot: FootGeometry) -> None:
        self.model = model
        self.foot = foot
        self.params = model.params
        self._build()

    # ------------------------------------------------------------------ construction
    def _build(self) -> None:
        m = self.model
        lf = self.foot.length_m
        z = ca.SX.sym('z', _NZ)
        dz = ca.SX.sym('dz', _NZ)
        ddz = ca.SX.sym('ddz', _NZ)
        w = ca.SX.sym('w', N_INPUTS)
        p = ca.SX.sym('p', 2)
        lam = ca.SX.sym('lam')
        P2 = ca.SX.sym('P2')
        omega = ca.SX.sym('omega')
        x = ca.SX.sym('x', 2 * _NZ)

        B = m.f_mass_matrix(z)
        h = m.f_bias(z, dz)
        C6 = m.f_input_matrix(z)[:, :N_INPUTS]
        a2 = m.f_swing_ankle(z)
        J2 = ca.jacobian(a2, z)
        d = a2 - p
        dist = ca.sqrt(ca.dot(d, d))
        n = d / dist
        t = ca.vertcat(-n[1], n[0])
        c = dist - lf
        G = ca.jacobian(c, z)
        rate = ca.mtimes(G, dz)
        bias = ca.jtimes(rate, z, dz)
        Cds = ca.horzcat(C6[:, :_P2], C6[:, _P2] + ca.mtimes(J2.T, t) / lf)
        F = lam * n + (P2 / lf) * t

        kkt = ca.blockcat([[B, -G.T], [G, ca.SX.zeros(1, 1)]])
        rhs = ca.vertcat(ca.mtimes(Cds, w) - h,
                         -bias - 2.0 * omega * rate - omega**2 * c)
        sol = ca.solve(kkt, rhs)
        w_full = ca.vertcat(ca.SX.zeros(_P2), P2)
        Q = ca.mtimes(B, ddz) + h - ca.mtimes(G.T, lam) - ca.mtimes(Cds, w_full)
        c5inv = ca.DM(np.linalg.inv(np.asarray(m.f_input_matrix(np.zeros(_NZ)))[:, :_P2]))
        w_inv = ca.vertcat(ca.mtimes(c5inv, Q), P2)

        com = m.f_com(z)
        Jc = ca.jacobian(com, z)
        a_com = ca.mtimes(Jc, ddz) + ca.jtimes(ca.mtimes(Jc, dz), z, dz)
        R1 = self.params.M * (a_com + ca.vertcat(0.0, self.params.g)) - F
        self.f_com_acceleration = ca.Function('com_acceleration', [z, dz, ddz], [a_com],
                                              ['z', 'dz', 'ddz'], ['a'])

        self.f_constraint = ca.Function('ds_c', [z, p], [c], ['z', 'p'], ['c'])
        self.f_constraint_jacobian = ca.Function('ds_G', [z, p], [G], ['z', 'p'], ['G'])
        self.f_constraint_bias = ca.Function('ds_bias', [z, dz, p], [bias],
                                             ['z', 'dz', 'p'], ['gamma'])
        self.f_constraint_rate = ca.Function('ds_rate', [z, dz, p], [rate],
                                             ['z', 'dz', 'p'], ['dc'])
        self.f_input_matrix = ca.Function('ds_C', [z, p], [Cds], ['z', 'p'], ['C'])
        self.f_toe_force = ca.Function('ds_toe_force', [z, lam, P2, p], [F],
                                       ['z', 'lam', 'P2', 'p'], ['F'])
        self.f_forward = ca.Function('ds_forward', [z, dz, w, p, omega], [sol],
                                     ['z', 'dz', 'w', 'p', 'omega'], ['ddz_lam'])
        self.f_inverse = ca.Function('ds_inverse', [z, dz, ddz, lam, P2, p], [w_inv],
                                     ['z', 'dz', 'ddz', 'lam', 'P2', 'p'], ['w'])
        self.f_stance_force = ca.Function('ds_stance_force', [z, dz, ddz, lam, P2, p], [R1],
                                          ['z', 'dz', 'ddz', 'lam', 'P2', 'p'], ['R1'])
        sol_x = ca.substitute(sol, ca.vertcat(z, dz), x)
        self.f_ode = ca.Function('ds_ode', [x, w, p, omega],
                                 [ca.vertcat(x[_NZ:], sol_x[:_NZ])], ['x', 'w', 'p', 'omega'],
                                 ['dx'])
        self._f_terms = ca.Function('ds_terms', [z, dz, p], [B, h, Cds, G, bias, c, rate])
        self.f_ankle_lift = ca.Function('ds_ankle_lift', [z, p], [a2[1] - p[1]], ['z', 'p'],
                                        ['dy'])

        # The moving stance ankle (heel rocker): equations in the frame of the stance ankle,
        # which translates by b(t); the toe point moves in it, p(t) = p_world - b(t), so
        # dp = -b', ddp = -b''. Each term is the pinned one plus a correction that is exactly
        # 0 for dp = ddp = 0.
        dp = ca.SX.sym('dp', 2)
        ddp = ca.SX.sym('ddp', 2)
        e = ca.mtimes(J2, dz)                       # a2' in the frame
        n_dp = ca.dot(n, dp)
        rate_m = rate - n_dp                        # n . (J2 z' - p')
        bias_m = bias - ca.dot(n, ddp) + (
            -2.0 * ca.dot(e, dp) + ca.dot(dp, dp) + 2.0 * ca.dot(n, e) * n_dp - n_dp**2) / dist
        fict = -self.params.M * ca.mtimes(Jc.T, ddp)    # M J_com^T b'' (b'' = -ddp)
        h_m = h + fict
        rhs_m = ca.vertcat(ca.mtimes(Cds, w) - h_m,
                           -bias_m - 2.0 * omega * rate_m - omega**2 * c)
        sol_m = ca.solve(kkt, rhs_m)
        w_inv_m = ca.vertcat(ca.mtimes(c5inv, Q + fict), P2)
        R1_m = self.params.M * (a_com - ddp + ca.vertcat(0.0, self.params.g)) - F
        self.f_constraint_rate_moving = ca.Function(
            'ds_rate_m', [z, dz, p, dp], [rate_m], ['z', 'dz', 'p', 'dp'], ['dc'])
        self.f_constraint_bias_moving = ca.Function(
            'ds_bias_m', [z, dz, p, dp, ddp], [bias_m], ['z', 'dz', 'p', 'dp', 'ddp'], ['gamma'])
        self.f_fictitious = ca.Function('ds_fictitious', [z, ddp], [fict], ['z', 'ddp'], ['Q'])
        self.f_forward_moving = ca.Function(
            'ds_forward_m', [z, dz, w, p, dp, ddp, omega], [sol_m],
            ['z', 'dz', 'w', 'p', 'dp', 'ddp', 'omega'], ['ddz_lam'])
        self.f_inverse_moving = ca.Function(
            'ds_inverse_m', [z, dz, ddz, lam, P2, p, ddp], [w_inv_m],
            ['z', 'dz', 'ddz', 'lam', 'P2', 'p', 'ddp'], ['w'])
        self.f_stance_force_moving = ca.Function(
            'ds_stance_force_m', [z, dz, ddz, lam, P2, p, ddp], [R1_m],
            ['z', 'dz', 'ddz', 'lam', 'P2', 'p', 'ddp'], ['R1'])
        sol_mx = ca.substitute(sol_m, ca.vertcat(z, dz), x)
        self.f_ode_moving = ca.Function(
            'ds_ode_m', [x, w, p, dp, ddp, omega], [ca.vertcat(x[_NZ:], sol_mx[:_NZ])],
            ['x', 'w', 'p', 'dp', 'ddp', 'omega'], ['dx'])

    # ------------------------------------------------------------------ numpy API
    def toe_point(self, z: ArrayLike, ground_y_m: float | None = None) -> NDArray[np.float64]:
        """Toe point (m, relative to the stance ankle) of the trailing foot at posture ``z``.

        The toe is on the ground line ``y = -ankle height`` (the stance foot flat) at the
        foot length in front of the trailing ankle, so the foot is already pitched when the
        trailing ankle is above its flat-foot height (the heel has lifted). The ankle's height
        above the toe is clipped to ``[MIN_LIFT, MAX_LIFT]`` foot lengths (an ankle below the
        ground line or out of reach of it: where a phase starts). ``ground_y_m``: a known
        ground line instead (a foot already on its toe, e.g. while the stance foot rolls,
        which moves the line relative to its ankle); the lift is then only kept within
        ``[0, 1]`` foot lengths.
        """
        a2 = self.model.swing_ankle(_vec(z, _NZ, 'z'))
        lf = self.foot.length_m
        if ground_y_m is None:
            lift = float(np.clip(a2[1] + self.foot.ankle_height_m, MIN_LIFT * lf, MAX_LIFT * lf))
        else:
            lift = float(np.clip(a2[1] - float(ground_y_m), 0.0, lf))
        return np.array([a2[0] + math.sqrt(lf**2 - lift**2), a2[1] - lift])

    def heel_floor(self, z_start: ArrayLike, toe: ArrayLike) -> float:
        """Lowest trailing-ankle height (m, relative to the stance ankle) in double support.

        The flat-foot ankle height above the ground line through the toe, or the ankle's
        height at the start of the phase if it is lower (segment lengths that do not match
        the capture can put it there): below it the heel would go through the ground.
        """
        start = float(self.model.swing_ankle(_vec(z_start, _NZ, 'z_start'))[1])
        return min(float(_vec(toe, 2, 'toe')[1]) + self.foot.ankle_height_m, start)

    def constraint(self, z: ArrayLike, toe: ArrayLike) -> float:
        """``c = |a2 - p| - lf`` (m); 0 on the constraint."""
        return float(self.f_constraint(_vec(z, _NZ, 'z'), _vec(toe, 2, 'toe')))

    def constraint_rate(self, z: ArrayLike, dz: ArrayLike, toe: ArrayLike) -> float:
        """``dc/dt = G dz`` (m/s)."""
        return float(self.f_constraint_rate(_vec(z, _NZ, 'z'), _vec(dz, _NZ, 'dz'),
                                            _vec(toe, 2, 'toe')))

    def ankle_lift(self, z: ArrayLike, toe: ArrayLike) -> float:
        """Trailing ankle height above its toe point (m); ``>= ankle height`` = heel clear."""
        return float(self.f_ankle_lift(_vec(z, _NZ, 'z'), _vec(toe, 2, 'toe')))

    def forward_dynamics(self, z: ArrayLike, dz: ArrayLike, w: ArrayLike, toe: ArrayLike,
                         omega: float = 0.0) -> tuple[NDArray[np.float64], float]:
        """Accelerations (5,) rad/s^2 and the multiplier ``lam`` (N) for torques ``w`` (6,).

        Args:
            z: angles (rad), shape (5,).
            dz: rates (rad/s), shape (5,).
            w: joint torques ``[u1, u2, q1, q2, P1, P2]`` (N·m).
            toe: toe point (m).
            omega: Baumgarte rate (1/s); 0 = exact index-1 system.
        """
        zz, dd = _vec(z, _NZ, 'z'), _vec(dz, _NZ, 'dz')
        B, h, C, G, bias, c, rate = (np.asarray(v, dtype=float)
                                     for v in self._f_terms(zz, dd, _vec(toe, 2, 'toe')))
        K = np.zeros((_NZ + 1, _NZ + 1))
        K[:_NZ, :_NZ] = B
        K[:_NZ, _NZ] = -G.ravel()
        K[_NZ, :_NZ] = G.ravel()
        rhs = np.concatenate([C @ _vec(w, N_INPUTS, 'w') - h.ravel(),
                              [-bias.item() - 2 * omega * rate.item() - omega**2 * c.item()]])
        sol = np.linalg.solve(K, rhs)
        return sol[:_NZ], float(sol[_NZ])

    def inverse_dynamics(self, z: ArrayLike, dz: ArrayLike, ddz: ArrayLike, lam: float,
                         P2: float, toe: ArrayLike) -> NDArray[np.float64]:
        """Joint torques ``w`` (6,) N·m realising ``ddz`` with multiplier ``lam`` and ``P2``."""
        return np.asarray(self.f_inverse(_vec(z, _NZ, 'z'), _vec(dz, _NZ, 'dz'),
                                         _vec(ddz, _NZ, 'ddz'), float(lam), float(P2),
                                         _vec(toe, 2, 'toe'))).reshape(N_INPUTS)

    def toe_force(self, z: ArrayLike, lam: float, P2: float,
                  toe: ArrayLike) -> NDArray[np.float64]:
        """Ground reaction ``[Fx, Fy]`` (N) at the toe (``Fy >= 0`` = pushing up)."""
        return np.asarray(self.f_toe_force(_vec(z, _NZ, 'z'), float(lam), float(P2),
                                           _vec(toe, 2, 'toe'))).reshape(2)

    def stance_force(self, z: ArrayLike, dz: ArrayLike, ddz: ArrayLike, lam: float,
                     P2: float, toe: ArrayLike) -> NDArray[np.float64]:
        """Ground reaction ``[Rx, Ry]`` (N) on the stance ankle (linear momentum balance)."""
        return np.asarray(self.f_stance_force(
            _vec(z, _NZ, 'z'), _vec(dz, _NZ, 'dz'), _vec(ddz, _NZ, 'ddz'), float(lam),
            float(P2), _vec(toe, 2, 'toe'))).reshape(2)

    def project_position(self, z: ArrayLike, toe: ArrayLike, *, tol: float = 1e-12,
                         max_iter: int = 20) -> NDArray[np.float64]:
        """The nearest ``z`` (Euclidean, Gauss-Newton) with ``c(z) = 0``.

        Raises:
            ValueError: the toe is out of reach (no convergence).
        """
        zz = _vec(z, _NZ, 'z').copy()
        p = _vec(toe, 2, 'toe')
        for _ in range(max_iter):
            c = float(self.f_constraint(zz, p))
            if abs(c) <= tol:
                return zz
            G = np.asarray(self.f_constraint_jacobian(zz, p)).reshape(_NZ)
            zz = zz - G * c / float(G @ G)
        if abs(float(self.f_constraint(zz, p))) <= 1e3 * tol:
            return zz
        raise ValueError('toe point out of reach of the trailing ankle')

    def project_velocity(self, z: ArrayLike, dz: ArrayLike,
                         toe: ArrayLike) -> NDArray[np.float64]:
        """``dz`` projected onto ``G dz = 0`` in the kinetic-energy metric.

        The plastic impulsive projection ``dz - B^-1 G^T (G B^-1 G^T)^-1 G dz``.
        """
        zz, dd = _vec(z, _NZ, 'z'), _vec(dz, _NZ, 'dz')
        G = np.asarray(self.f_constraint_jacobian(zz, _vec(toe, 2, 'toe'))).reshape(1, _NZ)
        Binv_Gt = np.linalg.solve(self.model.mass_matrix(zz), G.T)
        return dd - (Binv_Gt @ np.linalg.solve(G @ Binv_Gt, G @ dd)).reshape(_NZ)

    def forward_dynamics_moving(self, z: ArrayLike, dz: ArrayLike, w: ArrayLike,
                                toe: ArrayLike, dtoe: ArrayLike, ddtoe: ArrayLike,
                                omega: float = 0.0) -> tuple[NDArray[np.float64], float]:
        """``forward_dynamics`` in the frame of a moving stance ankle (heel rocker).

        ``toe``, ``dtoe``, ``ddtoe``: the toe point relative to the stance ankle and its rate
        and acceleration (m, m/s, m/s^2; ``-b'``, ``-b''`` for a fixed toe).
        """
        sol = np.asarray(self.f_forward_moving(
            _vec(z, _NZ, 'z'), _vec(dz, _NZ, 'dz'), _vec(w, N_INPUTS, 'w'),
            _vec(toe, 2, 'toe'), _vec(dtoe, 2, 'dtoe'), _vec(ddtoe, 2, 'ddtoe'),
            float(omega))).reshape(-1)
        return sol[:_NZ], float(sol[_NZ])

    def project_velocity_moving(self, z: ArrayLike, dz: ArrayLike, toe: ArrayLike,
                                dtoe: ArrayLike) -> NDArray[np.float64]:
        """``dz`` projected onto ``G dz = n . dtoe`` in the kinetic-energy metric.

        ``dz - B^-1 G^T (G B^-1 G^T)^-1 (G dz - n . dtoe)``; ``project_velocity`` for a
        resting toe.
        """
        zz, dd = _vec(z, _NZ, 'z'), _vec(dz, _NZ, 'dz')
        p = _vec(toe, 2, 'toe')
        G = np.asarray(self.f_constraint_jacobian(zz, p)).reshape(1, _NZ)
        d = self.model.swing_ankle(zz) - p
        target = float(d @ _vec(dtoe, 2, 'dtoe')) / float(np.linalg.norm(d))
        Binv_Gt = np.linalg.solve(self.model.mass_matrix(zz), G.T)
        return dd - (Binv_Gt @ np.linalg.solve(G @ Binv_Gt, G @ dd - target)).reshape(_NZ)

    def energy(self, z: ArrayLike, dz: ArrayLike) -> float:
        """Total mechanical energy ``T + V`` (J) (the massless foot carries none)."""
        T, V = self.model.energy(z, dz)
        return T + V


def build_double_support(model: BipedModel, foot: FootGeometry | None = None
                         ) -> DoubleSupportModel:
    """The double-support model of ``model`` (cheap: a few ms).

    Args:
        model: the subject's ``BipedModel``.
        foot: the trailing foot; default ``FootGeometry.from_height(params.height_m)``.
    """
    return DoubleSupportModel(model, foot or FootGeometry.from_height(model.params.height_m))


def heel_strike(ds: DoubleSupportModel, z: ArrayLike, dz: ArrayLike, *, mode: str = 'impact',
                double_support: bool = True, lock_knee: bool = False,
                landing_velocity: ArrayLike | None = None) -> HeelStrike:
    """Transition at the swing foot's heel strike into the next step (new stance = old swing).

    Args:
        ds: the double-support model.
        z: angles just before heel strike (rad), labels of the ending step: its stance
            ankle is pinned (at rest) and its swing ankle lands.
        dz: rates just before heel strike (rad/s), same labels.
        mode: ``'relabel'`` or ``'impact'`` (``HEEL_STRIKE_MODES``).
        double_support: whether the old stance foot stays on the ground on its toe (the
            improved mode); ``False`` = the seed's single support follows.
        lock_knee: ``'impact'`` only: the landing knee is braced through the impact
            (``contact_impact``).
        landing_velocity: the new stance ankle's velocity after the transition (m/s, world;
            the heel rocker's ``b'`` at the strike: the foot lands rolling on its heel, the
            heel point at rest); ``None`` = at rest (the map without it exactly). The
            trailing toe stays at rest in the world, so in the new stance ankle's frame
            ``G dz = -n . landing_velocity``. ``'impact'``: ``contact_impact``'s target;
            ``'relabel'``: the rates are projected onto that constraint. ``energy_loss_j``
            is then the world kinetic energy lost (the free-hip form).

    Returns:
        The new step's state in its own labels (the landing leg is index 1) and the impulses.
        With ``double_support`` the trailing toe point is ``DoubleSupportModel.toe_point``
        of the new state (the old stance foot on the ground line of the new stance foot).

    Raises:
        ValueError: unknown mode or wrong shapes.
    """
    if mode not in HEEL_STRIKE_MODES:
        raise ValueError(f'heel strike mode {mode!r}: expected one of {HEEL_STRIKE_MODES}')
    m = ds.model
    z_old, dz_old = _vec(z, _NZ, 'z'), _vec(dz, _NZ, 'dz')
    z_new = relabel(z_old)
    T_before, _ = m.energy(z_old, dz_old)
    toe = ds.toe_point(z_new) if double_support else None
    v_land = None if landing_velocity is None else _vec(landing_velocity, 2,
                                                         'landing_velocity')
    if mode == 'relabel':
        dz_new = relabel(dz_old)
        impulse = np.zeros(3)
        if toe is not None:
            if v_land is None:
                projected = ds.project_velocity(z_new, dz_new, toe)
            else:
                projected = ds.project_velocity_moving(z_new, dz_new, toe, -v_land)
            change = float(np.max(np.abs(projected - dz_new)))
            dz_new = projected
        else:
            change = 0.0
        if v_land is None:
            T_after, _ = m.energy(z_new, dz_new)
        else:
            T_after = world_kinetic_energy(m, z_new, dz_new, v_land)
        return HeelStrike(z_new, dz_new, toe, impulse, T_before - T_after, change)

    out = contact_impact(ds, z_new, np.concatenate([m.hip_velocity(z_old, dz_old),
                                                    relabel(dz_old)]),
                         double_support=double_support, lock_knee=lock_knee,
                         landing_velocity=v_land)
    if v_land is None:
        T_after, _ = m.energy(z_new, out.dz)
    else:
        T_after = world_kinetic_energy(m, z_new, out.dz, v_land)
    return HeelStrike(z_new, out.dz, out.toe, out.impulse, T_before - T_after,
                      float(np.max(np.abs(out.dz - relabel(dz_old)))))


def world_kinetic_energy(m: BipedModel, z: ArrayLike, dz: ArrayLike,
                         ankle_velocity: ArrayLike) -> float:
    """Kinetic energy (J) with the stance ankle moving at ``ankle_velocity`` (m/s, world).

    The free-hip form: hip velocity ``ankle_velocity + hip_velocity(z, dz)``, rates ``dz``.
    """
    zz, dd = _vec(z, _NZ, 'z'), _vec(dz, _NZ, 'dz')
    dq = np.concatenate([_vec(ankle_velocity, 2, 'ankle_velocity') + m.hip_velocity(zz, dd),
                         dd])
    return 0.5 * float(dq @ m.free_mass_matrix(m.free_coordinates(zz)) @ dq)


def contact_impact(ds: DoubleSupportModel, z: ArrayLike, dq_minus: ArrayLike, *,
                   double_support: bool = True, lock_knee: bool = False,
                   lock_thigh: bool = False,
                   landing_velocity: ArrayLike | None = None) -> HeelStrike:
    """Rigid, perfectly inelastic impact of the stance foot landing (free-hip form).

    Args:
        ds: the double-support model.
        z: posture (rad), labels of the step that starts: index 1 = the landing leg (its
            ankle is the origin), index 2 = the trailing leg.
        dq_minus: free-hip rates before the impact ``[hip vx, hip vy, dz]`` (m/s, rad/s),
            shape (7,); the landing ankle may move.
        double_support: the trailing foot stays on its toe (``ds.toe_point(z)``): its ankle
            may only turn about the toe after the impact; ``False`` = it leaves the ground
            without impulse.
        lock_knee: the landing leg's knee keeps its flexion rate through the impact (an
            impulsive knee torque; the extensors are braced at heel strike), so the landing
            leg acts as a rigid strut and redirects the hip instead of buckling.
        lock_thigh: the landing thigh keeps its absolute rate through the impact (an
            impulsive hip torque); the knee takes the impact. Not with ``lock_knee``.
        landing_velocity: the landing ankle's post-impact velocity (m/s, world), the target
            of its contact rows; ``None`` = at rest (zeros: the rigid inelastic map exactly).
            With the heel rocker it is ``b'`` of the new step at the strike (the foot rolls
            on, its heel point at rest); the trailing toe stays at rest in the world (its
            row's target 0), i.e. ``G dz = -n . landing_velocity`` in the landing ankle's
            frame. The kinetic energy changes by ``(|c|_W^2 - |G dq^-|_W^2) / 2`` (``c`` the
            rows' targets, ``W = (G M^-1 G^T)^-1``): it cannot rise while the target is
            slower than the landing ankle's pre-impact velocity in that metric.

    Returns:
        ``HeelStrike`` with ``z``, the post-impact rates ``dz`` (the angle rates: the
        pinned model's rates with the landing ankle at rest, the moving frame's with a
        ``landing_velocity``), the toe point and the impulses ``[landing ankle x, y,
        trailing toe along the foot]`` (N·s); ``energy_loss_j`` is the kinetic energy lost
        in the free-hip form.
    """
    m = ds.model
    zz = _vec(z, _NZ, 'z')
    dq = _vec(dq_minus, _NZ + 2, 'dq_minus')
    q = m.free_coordinates(zz)
    M7 = m.free_mass_matrix(q)
    Ja = m.ankle_jacobians(q)
    rows = [Ja[0:2]]                                   # landing ankle at rest
    toe = ds.toe_point(zz) if double_support else None
    if toe is not None:
        d = m.swing_ankle(zz) - toe                    # toe -> trailing ankle
        rows.append((d / np.linalg.norm(d) @ Ja[2:4])[None, :])
    rhs = [0.0] * sum(r.shape[0] for r in rows)
    if landing_velocity is not None:
        rhs[0:2] = _vec(landing_velocity, 2, 'landing_velocity').tolist()
    if lock_knee and lock_thigh:
        raise ValueError('lock_knee and lock_thigh are exclusive')
    if lock_knee or lock_thigh:
        brace = np.zeros((1, _NZ + 2))
        brace[0, 3] = 1.0                              # alpha1'
        if lock_knee:
            brace[0, 5] = -1.0                         # alpha1' - beta1'
        rows.append(brace)
        rhs.append(float(brace[0] @ dq))
    G = np.vstack(rows)
    k = G.shape[0]
    K = np.block([[M7, -G.T], [G, np.zeros((k, k))]])
    sol = np.linalg.solve(K, np.concatenate([M7 @ dq, rhs]))
    dq_plus = sol[:7]
    impulse = np.zeros(3)
    n_contact = k - (1 if lock_knee or lock_thigh else 0)
    impulse[:n_contact] = sol[7:7 + n_contact]
    loss = 0.5 * float(dq @ M7 @ dq - dq_plus @ M7 @ dq_plus)
    return HeelStrike(zz, dq_plus[2:].copy(), toe, impulse, loss,
                      float(np.max(np.abs(dq_plus[2:] - dq[2:]))))


# ------------------------------------------------------------------------------------------
# Boundary states of double support from captured heel strikes
# ------------------------------------------------------------------------------------------
LANDINGS: tuple[str, ...] = ('impact', 'braced', 'thigh', 'fd')
"""How ``landing_plans`` makes the captured heel strikes consistent with double support:
``'impact'`` (rigid landing impact of the captured state), ``'braced'`` (the same with the
landing knee braced: it keeps its captured flexion rate through the impact), ``'thigh'``
(the landing thigh keeps its captured rate, the knee gives) or ``'fd'`` (the captured
finite-difference rates projected onto the contacts in the kinetic-energy metric)."""


def landing_plans(plans: Sequence[StepPlan], hip_velocity: NDArray[np.float64],
                  fd_stance_rates: NDArray[np.float64], ds: DoubleSupportModel,
                  mode: str = 'braced', rocker: HeelRocker | None = None,
                  toe_off_lead_s: float = TOE_OFF_LEAD_S,
                  toe_off_lead_fraction: float = TOE_OFF_LEAD_FRACTION) -> tuple[StepPlan, ...]:
    """Plans whose boundary rates are the captured heel strikes after a rigid landing impact.

    At each captured heel strike (a step's start, and its end = the next step's start) the
    pre-impact state is the capture itself in the free-hip form: the hip velocity and every
    segment's finite-difference rate (the landing ankle still moving, as Zeni's heel strike
    finds it). ``gait_model.double_support.contact_impact`` then stops the landing ankle and
    keeps the trailing foot on its toe, which gives a state consistent with both contacts of
    double support. ``dz0`` is that state, ``dzT`` the one at the end (in this step's labels).
    Only boundary values are used (predictive-honest).

    Args:
        plans: the step plans (e.g. ``gait_mocap.steps.plan_steps``).
        hip_velocity: (k, 2, 2) capture hip velocity at (start, end) of each step (m/s).
        fd_stance_rates: (k, 2, 2) finite-difference stance rates ``(dalpha1, dbeta1)`` at
            (start, end) (rad/s) that the plans' pinned-foot rates replaced.
        ds: the double-support model.
        mode: one of ``LANDINGS`` (default ``'braced'``).
        rocker: the stance foot's heel rocker; with a roll that starts with a rate
            (``profile='quadratic'``) each heel strike lands rolling: the landing ankle's
            target is ``b'`` of the step that starts there (its roll from the start to its
            toe off less the lead, ``toe_contact_end_s``; ``contact_impact``'s
            ``landing_velocity``, the projection's ``G dz = -n . b'`` with ``'fd'``). Default /
            smoothstep: at rest.
        toe_off_lead_s: the toe-off lead of the double-support MPC and plant (s).
        toe_off_lead_fraction: its part that scales with the double support
            (``toe_contact_end_s``).
    """
    if mode not in LANDINGS:
        raise ValueError(f'landing mode {mode!r}: expected one of {LANDINGS}')

    def rolling(plan: StepPlan) -> NDArray[np.float64] | None:
        if rocker is None or not rocker.active:
            return None
        t0 = float(plan.t_start_s)
        t_flat = toe_contact_end_s(t0, plan.t_toe_off_s, toe_off_lead_s,
                                   toe_off_lead_fraction)
        db = rocker.offset(t0, t0, t_flat)[1][0]
        return db if np.any(db != 0.0) else None

    def consistent(z: NDArray, dz_fd: NDArray, v_hip: NDArray,
                   v_land: NDArray | None) -> NDArray[np.float64]:
        if mode == 'fd':
            if v_land is not None:
                return ds.project_velocity_moving(z, dz_fd, ds.toe_point(z), -v_land)
            return ds.project_velocity(z, dz_fd, ds.toe_point(z))
        return contact_impact(ds, z, np.concatenate([v_hip, dz_fd]),
                              lock_knee=mode == 'braced', lock_thigh=mode == 'thigh',
                              landing_velocity=v_land).dz

    out = []
    for k, plan in enumerate(plans):
        fd0 = np.array(plan.dz0, dtype=float)
        fd0[[1, 3]] = fd_stance_rates[k, 0]
        dz0 = consistent(np.asarray(plan.z0), fd0, hip_velocity[k, 0], rolling(plan))
        fdT = np.array(plan.dzT, dtype=float)
        fdT[[1, 3]] = fd_stance_rates[k, 1]
        nxt = rolling(plans[k + 1]) if k + 1 < len(plans) else None
        after = consistent(relabel(np.asarray(plan.zT)), relabel(fdT), hip_velocity[k, 1], nxt)
        out.append(dataclasses.replace(plan, dz0=dz0, dzT=relabel(after)))
    return tuple(out)
