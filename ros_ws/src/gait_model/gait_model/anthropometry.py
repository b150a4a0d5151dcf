"""Segment parameters of the planar 5-link biped from body mass and height (DESIGN section 3).

Two parameter sets:

* ``seed``: the regression of the seed thesis (Appendix A; Zatsiorsky-Seluyanov mass, COM and
  inertia regressions, length fractions of the height), reproduced exactly by default,
  *including* its defects. Each defect of DESIGN section 3 can be switched off:

  1. ``swap_inertia=True`` swaps the thigh and shin inertia regressions back (the seed uses
     the shank regression ``-1152+4.594M+6.815H`` for the thigh and the thigh regression
     ``-3690+32.02M+19.24H`` for the shin);
  2. ``total_mass_in_dynamics=False`` uses the modelled mass ``mk+2ma+2mb`` as ``M`` in the
     dynamics instead of the body mass (with the body mass the surplus acts as a point mass
     at the hip joint);
  3. ``drop_foot_mass=False`` lumps each foot's regression mass at the ankle into the shin
     instead of dropping it.

  Further, beyond DESIGN's three (see the package README): the shin COM lies 62 % of the
  shin length below the knee (literature ~44 %; ``shin_com_from_knee=True`` reads the
  regression from the knee instead), and the trunk is a point mass (``J = mk r^2``, not
  switchable).

* ``de_leva`` (default): de Leva (1996) male segment fractions (joint-centre based); the trunk
  segment is head + arms + trunk (HAT) with the arms hanging along the trunk; each foot is lumped
  as a point mass at the ankle into the shin, so ``M`` is the body mass and every kilogram is
  modelled.

Units: kg, m, kg m^2. The seed's regressions take the height in cm; this API takes metres.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

from gait_contract.errors import GaitInputError

__all__ = [
    'PARAMETER_SETS',
    'BipedParameters',
    'SubjectError',
    'de_leva_parameters',
    'make_parameters',
    'seed_parameters',
]

PARAMETER_SETS: tuple[str, ...] = ('de_leva', 'seed')
"""Names accepted by ``make_parameters``; ``'default'`` is an alias of ``'de_leva'``."""

MASS_RANGE_KG = (20.0, 250.0)
HEIGHT_RANGE_M = (1.0, 2.5)
SEGMENT_LENGTH_RANGE_M = (0.15, 0.8)
G = 9.81


class SubjectError(GaitInputError):
    """Body mass, height or a segment length is missing, non-finite or implausible."""


@dataclass(frozen=True)
class BipedParameters:
    """Inertial and geometric parameters of the 5-link model (SI units).

    Segments: trunk (``k``, from the hip joint up), thigh (``a``, hip to knee) and shin
    (``b``, knee to ankle); both legs equal. Distances of the centres of mass are measured
    from the proximal joint along the segment (hip for trunk and thigh, knee for the shin).
    """

    name: str
    """``'seed'`` or ``'de_leva'`` (possibly with a suffix naming switched defects)."""
    body_mass_kg: float
    height_m: float
    mk: float
    """Trunk mass (kg)."""
    ma: float
    """Thigh mass (kg)."""
    mb: float
    """Shin mass (kg)."""
    La: float
    """Thigh length, hip to knee joint (m)."""
    Lb: float
    """Shin length, knee to ankle joint (m)."""
    r: float
    """Hip joint to trunk COM (m)."""
    a: float
    """Hip joint to thigh COM (m)."""
    b: float
    """Knee joint to shin COM (m)."""
    J: float
    """Trunk moment of inertia about the hip joint O (kg m^2)."""
    Ja0: float
    """Thigh moment of inertia about the hip joint O (kg m^2)."""
    Jb: float
    """Shin moment of inertia about the knee joint (kg m^2)."""
    M: float
    """Mass in the dynamics (kg): ``mk+2ma+2mb`` or, in the seed, the body mass (defect 2)."""
    trunk_length_m: float
    """Hip joint to neck / C7 (m), for stick figures and mocap comparison."""
    g: float = G
    """Gravitational acceleration (m/s^2)."""

    # --- DESIGN section 4 constants -----------------------------------------------------
    @property
    def modelled_mass_kg(self) -> float:
        """Sum of the segment masses ``mk + 2 ma + 2 mb`` (kg)."""
        return self.mk + 2.0 * self.ma + 2.0 * self.mb

    @property
    def hip_point_mass_kg(self) -> float:
        """``M - (mk+2ma+2mb)``: the mass the dynamics carry at the hip joint (kg, >= 0)."""
        return self.M - self.modelled_mass_kg

    @property
    def Kr(self) -> float:
        """``mk r`` (kg m)."""
        return self.mk * self.r

    @property
    def Ka(self) -> float:
        """``ma a + mb La`` (kg m)."""
        return self.ma * self.a + self.mb * self.La

    @property
    def Kb(self) -> float:
        """``mb b`` (kg m)."""
        return self.mb * self.b

    @property
    def Ja(self) -> float:
        """``Ja0 + mb La^2``: thigh plus shin mass at the knee, about the hip (kg m^2)."""
        return self.Ja0 + self.mb * self.La**2

    @property
    def Jab(self) -> float:
        """``Kb La`` (kg m^2)."""
        return self.Kb * self.La

    @property
    def E(self) -> float:
        """``Jab - La Kb - Lb Ka + La Lb M`` (kg m^2)."""
        return self.Jab - self.La * self.Kb - self.Lb * self.Ka + self.La * self.Lb * self.M

    @property
    def leg_length_m(self) -> float:
        """Hip to ankle with a straight leg (m)."""
        return self.La + self.Lb

    def segments(self) -> dict[str, dict[str, Any]]:
        """Per segment: mass_kg, length_m, com_m (from the proximal joint), inertia_kgm2.

        ``inertia_kgm2`` is about the proximal joint (named in ``inertia_about``);
        ``inertia_com_kgm2`` is about the segment's own centre of mass.
        """
        return {
            'trunk': {
                'mass_kg': self.mk, 'length_m': self.trunk_length_m, 'com_m': self.r,
                'com_from': 'hip', 'inertia_kgm2': self.J, 'inertia_about': 'hip',
                'inertia_com_kgm2': self.J - self.mk * self.r**2,
            },
            'thigh': {
                'mass_kg': self.ma, 'length_m': self.La, 'com_m': self.a,
                'com_from': 'hip', 'inertia_kgm2': self.Ja0, 'inertia_about': 'hip',
                'inertia_com_kgm2': self.Ja0 - self.ma * self.a**2,
            },
            'shin': {
                'mass_kg': self.mb, 'length_m': self.Lb, 'com_m': self.b,
                'com_from': 'knee', 'inertia_kgm2': self.Jb, 'inertia_about': 'knee',
                'inertia_com_kgm2': self.Jb - self.mb * self.b**2,
            },
        }

    def as_dict(self) -> dict[str, Any]:
        """All fields plus the derived constants, for JSON and bag metadata."""
        out: dict[str, Any] = asdict(self)
        for key in ('Kr', 'Ka', 'Kb', 'Ja', 'Jab', 'E', 'modelled_mass_kg', 'hip_point_mass_kg'):
            out[key] = getattr(self, key)
        return out

    def with_lengths(
        self, thigh_length_m: float | None = None, shin_length_m: float | None = None
    ) -> BipedParameters:
        """The same subject with measured segment lengths (m); ``None``/0 keeps a length.

        COM distances scale with the length and inertias about the proximal joint with its
        square (masses unchanged, i.e. the same shape stretched along the segment).
        """
        out = self
        if thigh_length_m:
            _check_length('thigh length', thigh_length_m)
            k = float(thigh_length_m) / self.La
            out = replace(out, La=float(thigh_length_m), a=self.a * k, Ja0=self.Ja0 * k * k)
        if shin_length_m:
            _check_length('shin length', shin_length_m)
            k = float(shin_length_m) / self.Lb
            out = replace(out, Lb=float(shin_length_m), b=self.b * k, Jb=self.Jb * k * k)
        return out

    def check(self) -> BipedParameters:
        """Raise ``SubjectError`` if a mass, length or inertia is not positive; return self."""
        subject = f'{self.body_mass_kg:g} kg, {self.height_m:g} m'
        for label, value in (
            ('trunk mass', self.mk), ('thigh mass', self.ma), ('shin mass', self.mb),
            ('thigh length', self.La), ('shin length', self.Lb), ('trunk COM distance', self.r),
            ('thigh COM distance', self.a), ('shin COM distance', self.b),
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise SubjectError(
                    f'the {self.name} regressions give a non-positive {label} ({value:.4g}) '
                    f'for {subject}')
        for label, value in (
            ('trunk', self.J - self.mk * self.r**2),
            ('thigh', self.Ja0 - self.ma * self.a**2),
            ('shin', self.Jb - self.mb * self.b**2),
        ):
            if not (math.isfinite(value) and value >= -1e-12):
                raise SubjectError(
                    f'the {self.name} regressions give a negative {label} moment of inertia '
                    f'({value:.4g} kg m^2) for {subject}')
        if self.hip_point_mass_kg < -1e-9:
            raise SubjectError(f'dynamics mass M={self.M:.4g} kg is below the segment masses')
        return self


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------
def _finite(label: str, value: object, unit: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise SubjectError(f'{label} {value!r} is not a number ({unit})') from None
    if not math.isfinite(v):
        raise SubjectError(f'{label} {v} {unit} is not a finite number')
    return v


def _check_subject(mass_kg: object, height_m: object) -> tuple[float, float]:
    mass = _finite('body mass', mass_kg, 'kg')
    height = _finite('height', height_m, 'm')
    if mass <= 0.0:
        raise SubjectError(f'body mass {mass:g} kg must be positive')
    if height <= 0.0:
        raise SubjectError(f'height {height:g} m must be positive')
    lo, hi = MASS_RANGE_KG
    if not lo <= mass <= hi:
        raise SubjectError(f'body mass {mass:g} kg is outside the plausible {lo:g}-{hi:g} kg')
    lo, hi = HEIGHT_RANGE_M
    if not lo <= height <= hi:
        hint = ' (give metres, not cm)' if height > 10.0 else ''
        raise SubjectError(
            f'height {height:g} m is outside the plausible {lo:g}-{hi:g} m{hint}')
    return mass, height


def _check_length(label: str, value: object) -> float:
    v = _finite(label, value, 'm')
    lo, hi = SEGMENT_LENGTH_RANGE_M
    if not lo <= v <= hi:
        raise SubjectError(f'{label} {v:g} m is outside the plausible {lo:g}-{hi:g} m')
    return v


# --------------------------------------------------------------------------------------------
# The seed's regression (Appendix A)
# --------------------------------------------------------------------------------------------
# Zatsiorsky-Seluyanov regressions Y = B0 + B1 M + B2 H, M in kg, H in cm.
_MASS_FOOT = (-0.829, 0.0077, 0.0073)
_MASS_SHIN = (-1.592, 0.0362, 0.0121)
_MASS_THIGH = (-2.649, 0.1463, 0.0137)
_COM_SHIN_CM = (-6.05, -0.0390, 0.142)     # Appendix A: b = Lb - this / 100
_COM_THIGH_CM = (-2.420, 0.0380, 0.1350)   # Appendix A: a = La - this / 100
_INERTIA_SHANK_KGCM2 = (-1152.0, 4.594, 6.815)     # the usual shank value (used for the thigh)
_INERTIA_THIGH_KGCM2 = (-3690.0, 32.020, 19.240)   # the usual thigh value (used for the shin)
# Height fractions: ankle (foot height), knee, hip, trunk COM.
_F_ANKLE, _F_KNEE, _F_HIP, _F_TRUNK_COM = 0.0385, 0.2844, 0.5208, 0.7415
_F_TRUNK_LENGTH = 603.3 / 1741.0   # hip to C7 (de Leva CERV-MIDH), for stick figures only


def _reg(coef: tuple[float, float, float], mass: float, height_cm: float) -> float:
    return coef[0] + coef[1] * mass + coef[2] * height_cm


def seed_parameters(
    mass_kg: float,
    height_m: float,
    *,
    swap_inertia: bool = False,
    total_mass_in_dynamics: bool = True,
    drop_foot_mass: bool = True,
    shin_com_from_knee: bool = False,
    g: float = G,
) -> BipedParameters:
    """The seed's Appendix A parameters; defaults reproduce it exactly, defects included.

    Args:
        mass_kg: body mass M (kg).
        height_m: body height (m; the regressions use H = 100 height_m in cm).
        swap_inertia: correct defect 1 (give the thigh the thigh inertia regression and the
            shin the shank one).
        total_mass_in_dynamics: keep defect 2 (``M`` = body mass). ``False`` uses the
            modelled mass ``mk + 2ma + 2mb``.
        drop_foot_mass: keep defect 3 (foot mass dropped). ``False`` lumps each foot at the
            ankle into the shin (then ``M`` equals the body mass either way).
        shin_com_from_knee: read the shin COM regression as the distance from the knee
            (``b = reg``) instead of the seed's ``b = Lb - reg`` (COM at 62 % of the shin
            below the knee for 70 kg / 1.78 m; literature ~44 %). Not one of DESIGN's three.
        g: gravitational acceleration (m/s^2).

    Raises:
        SubjectError: non-finite or implausible mass/height, or regressions that give a
            non-positive mass, length or inertia.
    """
    mass, height = _check_subject(mass_kg, height_m)
    H = 100.0 * height  # cm
    ms = _reg(_MASS_FOOT, mass, H)
    mb = _reg(_MASS_SHIN, mass, H)
    ma = _reg(_MASS_THIGH, mass, H)
    mk = mass - 2.0 * (mb + ma + ms)

    ls = _F_ANKLE * H / 100.0
    Lb = _F_KNEE * H / 100.0 - ls
    La = _F_HIP * H / 100.0 - Lb - ls
    b = Lb - _reg(_COM_SHIN_CM, mass, H) / 100.0
    if shin_com_from_knee:
        b = _reg(_COM_SHIN_CM, mass, H) / 100.0
    a = La - _reg(_COM_THIGH_CM, mass, H) / 100.0
    r = _F_TRUNK_COM * H / 100.0 - _F_HIP * H / 100.0

    thigh_reg, shin_reg = _INERTIA_SHANK_KGCM2, _INERTIA_THIGH_KGCM2   # as in the seed
    if swap_inertia:
        thigh_reg, shin_reg = shin_reg, thigh_reg
    Ja0 = _reg(thigh_reg, mass, H) / 10000.0 + ma * a**2
    Jb = _reg(shin_reg, mass, H) / 10000.0 + mb * b**2
    J = mk * r**2   # the seed's trunk is a point mass at its COM

    if not drop_foot_mass:
        # Foot as a point mass at the ankle (distance Lb from the knee).
        Jb = Jb + ms * Lb**2
        b = (mb * b + ms * Lb) / (mb + ms)
        mb = mb + ms
    modelled = mk + 2.0 * ma + 2.0 * mb
    M = mass if total_mass_in_dynamics else modelled

    flags = []
    if swap_inertia:
        flags.append('inertia_swapped_back')
    if not total_mass_in_dynamics:
        flags.append('modelled_mass')
    if not drop_foot_mass:
        flags.append('foot_at_ankle')
    if shin_com_from_knee:
        flags.append('shin_com_from_knee')
    name = 'seed' if not flags else 'seed+' + '+'.join(flags)
    return BipedParameters(
        name=name, body_mass_kg=mass, height_m=height, mk=mk, ma=ma, mb=mb, La=La, Lb=Lb,
        r=r, a=a, b=b, J=J, Ja0=Ja0, Jb=Jb, M=M, trunk_length_m=_F_TRUNK_LENGTH * height, g=g,
    ).check()


# --------------------------------------------------------------------------------------------
# de Leva (1996), male, joint-centre referenced
# --------------------------------------------------------------------------------------------
_DL_STATURE_MM = 1741.0
# name: (mass fraction, length mm, COM fraction from the proximal end, r_gyration sagittal-plane)
# The sagittal-plane (flexion) radius is de Leva's "transverse" column (about the
# medio-lateral axis).
_DL = {
    'head': (0.0694, 242.9, 0.5002, 0.315),       # VERT-CERV, COM from the vertex
    'trunk': (0.4346, 603.3, 0.5138, 0.306),      # CERV-MIDH, COM from C7
    'upper_arm': (0.0271, 281.7, 0.5772, 0.269),  # SJC-EJC
    'forearm': (0.0162, 268.9, 0.4574, 0.265),    # EJC-WJC
    'hand': (0.0061, 86.2, 0.7900, 0.513),        # WJC-MET3
    'thigh': (0.1416, 422.2, 0.4095, 0.329),      # HJC-KJC
    'shank': (0.0433, 434.0, 0.4459, 0.249),      # KJC-LMAL
    'foot': (0.0137, 258.1, 0.4415, 0.245),       # HEEL-TTIP (lumped at the ankle)
}
_DL_SHOULDER_FRACTION = 0.85
"""Assumed height of the shoulder joint centres on the trunk line, fraction of hip-to-C7."""


def de_leva_parameters(mass_kg: float, height_m: float, *, g: float = G) -> BipedParameters:
    """Corrected default: de Leva (1996) male fractions, scaled by stature and mass.

    Trunk segment = head + trunk + both arms (HAT), rigid, arms hanging along the trunk from
    shoulder joints at 0.85 of the hip-to-C7 distance; its COM and inertia about the hip
    follow from the parts (parallel axes). Shin = shank + foot, the foot a point mass at the
    ankle. Thus ``M = mk + 2ma + 2mb`` equals the body mass.

    Raises:
        SubjectError: non-finite or implausible mass/height.
    """
    mass, height = _check_subject(mass_kg, height_m)
    s = height / (_DL_STATURE_MM / 1000.0)

    def seg(name: str) -> tuple[float, float, float, float]:
        frac, length_mm, com, rg = _DL[name]
        length = length_mm / 1000.0 * s
        m = frac * mass
        return m, length, com * length, m * (rg * length) ** 2  # mass, length, com, I_com

    # HAT: positions along the trunk line measured from the hip upwards.
    m_t, L_t, c_t, i_t = seg('trunk')
    m_h, L_h, c_h, i_h = seg('head')
    parts = [(m_t, L_t - c_t, i_t), (m_h, L_t + (L_h - c_h), i_h)]
    y = _DL_SHOULDER_FRACTION * L_t
    for name in ('upper_arm', 'forearm', 'hand'):
        m_s, L_s, c_s, i_s = seg(name)
        parts.append((2.0 * m_s, y - c_s, 2.0 * i_s))
        y -= L_s
    mk = sum(p[0] for p in parts)
    r = sum(p[0] * p[1] for p in parts) / mk
    J = sum(p[2] + p[0] * p[1] ** 2 for p in parts)

    ma, La, a, i_a = seg('thigh')
    m_sh, Lb, c_sh, i_sh = seg('shank')
    m_ft = _DL['foot'][0] * mass
    mb = m_sh + m_ft
    b = (m_sh * c_sh + m_ft * Lb) / mb
    Jb = i_sh + m_sh * c_sh**2 + m_ft * Lb**2
    Ja0 = i_a + ma * a**2
    return BipedParameters(
        name='de_leva', body_mass_kg=mass, height_m=height, mk=mk, ma=ma, mb=mb, La=La, Lb=Lb,
        r=r, a=a, b=b, J=J, Ja0=Ja0, Jb=Jb, M=mk + 2.0 * ma + 2.0 * mb, trunk_length_m=L_t,
        g=g,
    ).check()


def make_parameters(
    parameter_set: str,
    mass_kg: float,
    height_m: float,
    *,
    thigh_length_m: float | None = None,
    shin_length_m: float | None = None,
) -> BipedParameters:
    """Parameters of a named set for a subject, optionally with measured segment lengths.

    Args:
        parameter_set: ``'de_leva'`` (alias ``'default'``) or ``'seed'``.
        mass_kg: body mass (kg), 20-250.
        height_m: body height (m), 1.0-2.5.
        thigh_length_m: measured hip-to-knee length (m); ``None`` or 0 = from the regression.
        shin_length_m: measured knee-to-ankle length (m); ``None`` or 0 = from the regression.

    Raises:
        SubjectError: unknown set, or a non-finite, non-positive or implausible value.
    """
    name = str(parameter_set).strip().lower()
    if name == 'default':
        name = 'de_leva'
    if name == 'de_leva':
        params = de_leva_parameters(mass_kg, height_m)
    elif name == 'seed':
        params = seed_parameters(mass_kg, height_m)
    else:
        raise SubjectError(
            f'unknown parameter set {parameter_set!r}: expected one of {", ".join(PARAMETER_SETS)}')
    if thigh_length_m or shin_length_m:
        params = params.with_lengths(thigh_length_m, shin_length_m).check()
    return params
