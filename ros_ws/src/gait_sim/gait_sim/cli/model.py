"""``gait-sim model``: a subject's segment parameters, B1, A, eigenvalues and mode frequencies.

Text output is a readable table (degrees never appear; frequencies also in Hz); ``--json``
prints one JSON object with ``B1`` (5x5, kg m^2), ``A`` (5x5, kg m, without g), ``eigenvalues``
(of ``B1^-1 g A``, ascending, 1/s^2, g = 9.81), ``omega`` (rad/s), ``segments`` (SI units),
``parameter_set``, ``mass_kg``, ``height_m`` and the model constants. Coordinate order is
``gait_contract.joints.COORDINATES``.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from gait_contract.joints import COORDINATES

DESCRIPTION = "print a subject's segment parameters, B1, A and modes"

_SETS = ('de_leva', 'seed', 'default')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gait-sim model``."""
    parser.add_argument('--mass', type=float, default=70.0, metavar='KG',
                        help='body mass in kg (default 70)')
    parser.add_argument('--height', type=float, default=1.78, metavar='M',
                        help='body height in m (default 1.78)')
    parser.add_argument('--params', choices=_SETS, default='de_leva',
                        help="parameter set: 'de_leva' (corrected default) or 'seed' "
                             "(the thesis' Appendix A, defects included)")
    parser.add_argument('--thigh-length', type=float, default=0.0, metavar='M',
                        help='measured hip-to-knee length in m (default: regression)')
    parser.add_argument('--shin-length', type=float, default=0.0, metavar='M',
                        help='measured knee-to-ankle length in m (default: regression)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def model_report(
    parameter_set: str, mass_kg: float, height_m: float, *,
    thigh_length_m: float = 0.0, shin_length_m: float = 0.0,
) -> dict[str, Any]:
    """Everything ``gait-sim model`` prints, as a JSON-ready dict (SI units)."""
    from gait_model.anthropometry import make_parameters
    from gait_model.dynamics import linearisation
    from gait_reference.boundary_value import normal_modes

    params = make_parameters(parameter_set, mass_kg, height_m,
                             thigh_length_m=thigh_length_m or None,
                             shin_length_m=shin_length_m or None)
    B1, A = linearisation(params)
    g = 9.81
    modes = normal_modes(B1, A, g)
    constants = {k: getattr(params, k) for k in ('M', 'Kr', 'Ka', 'Kb', 'J', 'Ja', 'Jb', 'Jab',
                                                 'E')}
    return {
        'parameter_set': params.name,
        'mass_kg': params.body_mass_kg,
        'height_m': params.height_m,
        'g': g,
        'coordinates': list(COORDINATES),
        'segments': params.segments(),
        'dynamics_mass_kg': params.M,
        'modelled_mass_kg': params.modelled_mass_kg,
        'hip_point_mass_kg': params.hip_point_mass_kg,
        'constants': constants,
        'B1': B1.tolist(),
        'A': A.tolist(),
        'eigenvalues': modes.eigenvalues.tolist(),
        'omega': modes.omega.tolist(),
        'stable': modes.stable.tolist(),
        'mode_shapes': modes.R.tolist(),
    }


def _matrix_lines(name: str, m: np.ndarray, unit: str) -> list[str]:
    head = f'{name} ({unit})'
    cols = ''.join(f'{c:>12}' for c in COORDINATES)
    lines = [head, f'{"":8}{cols}']
    for c, row in zip(COORDINATES, m, strict=True):
        lines.append(f'{c:8}' + ''.join(f'{v:12.5f}' for v in row))
    return lines


def format_report(rep: dict[str, Any]) -> str:
    """The human-readable table of ``model_report``."""
    lines = [
        f"5-link model, parameter set '{rep['parameter_set']}': "
        f"body mass {rep['mass_kg']:g} kg, height {rep['height_m']:g} m",
        f"  dynamics mass M {rep['dynamics_mass_kg']:.4f} kg, segments sum "
        f"{rep['modelled_mass_kg']:.4f} kg, point mass at the hip "
        f"{rep['hip_point_mass_kg']:.4f} kg",
        '',
        f'{"segment":8}{"mass kg":>10}{"length m":>10}{"COM m":>10}{"from":>6}'
        f'{"I kg m^2":>11}{"about":>7}{"I_com":>10}',
    ]
    for name, s in rep['segments'].items():
        lines.append(
            f'{name:8}{s["mass_kg"]:10.4f}{s["length_m"]:10.4f}{s["com_m"]:10.4f}'
            f'{s["com_from"]:>6}{s["inertia_kgm2"]:11.5f}{s["inertia_about"]:>7}'
            f'{s["inertia_com_kgm2"]:10.5f}')
    lines.append('')
    lines.append('constants: ' + ', '.join(f'{k}={v:.5g}' for k, v in rep['constants'].items()))
    lines.append('')
    lines += _matrix_lines('B1 = B(0)', np.array(rep['B1']), 'kg m^2')
    lines.append('')
    lines += _matrix_lines('A (without g)', np.array(rep['A']), 'kg m')
    lines.append('')
    lines.append(f'modes of B1^-1 g A (g = {rep["g"]} m/s^2), ascending:')
    lines.append(f'{"mode":>6}{"lambda 1/s^2":>16}{"omega rad/s":>14}{"f Hz":>10}  kind')
    for i, (lam, w) in enumerate(zip(rep['eigenvalues'], rep['omega'], strict=True)):
        kind = 'stable (oscillates)' if lam > 0 else 'unstable (diverges)'
        lines.append(f'{i:>6}{lam:16.5f}{w:14.5f}{w / (2 * math.pi):10.4f}  {kind}')
    return '\n'.join(lines)


def main(args: argparse.Namespace) -> int:
    """Print the report; a bad mass/height raises ``GaitInputError`` (exit 2 in cli.main)."""
    rep = model_report(args.params, args.mass, args.height,
                       thigh_length_m=args.thigh_length, shin_length_m=args.shin_length)
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        print(format_report(rep))
    return 0
