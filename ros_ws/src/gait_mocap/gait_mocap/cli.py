"""``gait-mocap``: inspect a motion-capture file, export its segment angles.

``gait-mocap inspect FILE [--json] [--unit U]`` prints the rate, frames, dropped frames and
why, unit, height, segment lengths, gait events per side, steps with durations and angle
ranges. ``gait-mocap angles FILE --csv OUT`` writes time (s) and the five segment angles (rad,
order ``SEGMENTS``), one row per kept frame. Bad input: one line ``gait-mocap: error: ...``
on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gait_contract.errors import GaitInputError
from gait_contract.joints import SEGMENTS
from gait_mocap.trial import UNIT_SCALES

__all__ = ['build_parser', 'inspect_report', 'main']

PROG = 'gait-mocap'


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (sub-commands ``inspect`` and ``angles``)."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Inspect motion capture (BVH, C3D) and export segment angles.')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    units = sorted(UNIT_SCALES)
    ins = sub.add_parser('inspect', help='rate, frames, unit, height, events, steps, angles')
    ins.add_argument('file', type=Path, metavar='FILE', help='.bvh or .c3d file')
    ins.add_argument('--json', action='store_true', help='print JSON instead of text')
    ins.add_argument('--unit', choices=units, help='length unit of the file (default: detect)')
    ins.add_argument('--thigh', type=float, metavar='M',
                     help='model thigh length for the step plans (default: the skeleton\'s)')
    ins.add_argument('--shin', type=float, metavar='M',
                     help='model shin length for the step plans (default: the skeleton\'s)')
    ang = sub.add_parser('angles', help='write the five segment angles (rad) as CSV')
    ang.add_argument('file', type=Path, metavar='FILE', help='.bvh or .c3d file')
    ang.add_argument('--csv', type=Path, required=True, metavar='OUT', help='output CSV file')
    ang.add_argument('--unit', choices=units, help='length unit of the file (default: detect)')
    return parser


def _ranges(values: np.ndarray, names: Sequence[str]) -> dict[str, dict[str, float]]:
    deg = np.degrees(values)
    return {name: {'min': round(float(deg[:, k].min()), 2), 'max': round(float(deg[:, k].max()), 2),
                   'p2p': round(float(np.ptp(deg[:, k])), 2)} for k, name in enumerate(names)}


def inspect_report(path: Path, *, unit: str | None = None, thigh_length_m: float | None = None,
                   shin_length_m: float | None = None) -> dict[str, Any]:
    """Everything ``inspect`` prints, as a JSON-ready dict (times on the file's clock, s).

    Raises:
        GaitInputError: bad file or no detectable steps.
    """
    from gait_mocap.events import swing_knee_flexion_peaks
    from gait_mocap.playback import load_kinematics, walking_warnings
    from gait_mocap.steps import double_support_travel, plan_steps

    kin, events = load_kinematics(path, unit=unit)
    la = thigh_length_m or kin.thigh_length_m
    lb = shin_length_m or kin.shin_length_m
    schedule = plan_steps(kin, events, thigh_length_m=la, shin_length_m=lb)
    peaks = swing_knee_flexion_peaks(kin, events)
    steps = []
    for plan, (h0, h1), method, err in zip(schedule.plans, schedule.swing_ankle_height_m,
                                           schedule.boundary_method,
                                           schedule.hip_velocity_error_m_s, strict=True):
        steps.append({
            'index': plan.index, 'stance': plan.stance.label,
            't_start_s': round(plan.t_start_s + schedule.t0_s, 4),
            'duration_s': round(plan.duration_s, 4),
            't_toe_off_s': round(plan.t_toe_off_s + schedule.t0_s, 4),
            'swing_ankle_height_m': [round(float(h0), 4), round(float(h1), 4)],
            'boundary_method': list(method),
            'hip_velocity_error_m_s': [round(float(e), 4) for e in err],
            'double_support_travel_m': {
                k: round(v, 4) for k, v in zip(('stance_ankle', 'trailing_toe'),
                                               double_support_travel(kin, plan, schedule.t0_s),
                                               strict=True)},
        })
    return {
        'file': path.name,
        'format': path.suffix.lower().lstrip('.'),
        'rate_hz': round(kin.rate_hz, 4),
        'frames_in_file': kin.n_file_frames,
        'frames_used': kin.n_frames,
        'time_s': [round(float(kin.times_s[0]), 4), round(float(kin.times_s[-1]), 4)],
        'dropped_frames': list(kin.dropped_frames),
        'unit': kin.unit,
        'height_m': round(kin.height_m, 4),
        'thigh_length_m': round(kin.thigh_length_m, 4),
        'shin_length_m': round(kin.shin_length_m, 4),
        'events': {side: {'heel_strikes_s': [round(float(t), 4) for t in events.heel_strikes[side]],
                          'toe_offs_s': [round(float(t), 4) for t in events.toe_offs[side]]}
                   for side in ('right', 'left')},
        'event_method': events.method,
        'step_model_lengths_m': {'thigh': round(la, 4), 'shin': round(lb, 4)},
        'steps': steps,
        'angles_deg': _ranges(kin.angles, SEGMENTS),
        'hip_flexion_deg': _ranges(kin.hip_flexion, ('right', 'left')),
        'knee_flexion_deg': _ranges(kin.knee_flexion, ('right', 'left')),
        'swing_knee_flexion_peak_deg': {side: [round(float(np.degrees(v)), 2) for v in peaks[side]]
                                        for side in ('right', 'left')},
        'notes': list(kin.notes) + list(schedule.notes),
        'warnings': walking_warnings(kin.angles, SEGMENTS),
    }


def _print_text(rep: dict[str, Any]) -> None:
    out = sys.stdout
    dropped = rep['dropped_frames']
    print(f'file      {rep["file"]} ({rep["format"].upper()})', file=out)
    print(f'rate      {rep["rate_hz"]:g} Hz; {rep["frames_in_file"]} frames in the file, '
          f'{rep["frames_used"]} used ({rep["time_s"][0]:.3f}-{rep["time_s"][1]:.3f} s)', file=out)
    why = [n for n in rep['notes'] if 'dropped' in n]
    print(f'dropped   {f"frames {dropped[0]}-{dropped[-1]}" if dropped else "none"}', file=out)
    for note in why:
        print(f'          {note}', file=out)
    print(f'unit      {rep["unit"]}', file=out)
    print(f'height    {rep["height_m"]:.3f} m', file=out)
    print(f'segments  thigh {rep["thigh_length_m"]:.3f} m, shin {rep["shin_length_m"]:.3f} m',
          file=out)
    for side in ('right', 'left'):
        ev = rep['events'][side]
        hs = ', '.join(f'{t:.3f}' for t in ev['heel_strikes_s'])
        to = ', '.join(f'{t:.3f}' for t in ev['toe_offs_s'])
        print(f'{side:<9} {len(ev["heel_strikes_s"])} heel strikes ({hs} s), '
              f'{len(ev["toe_offs_s"])} toe offs ({to} s)', file=out)
    lengths = rep['step_model_lengths_m']
    print(f'steps     {len(rep["steps"])} (swing-ankle height above the stance ankle with thigh '
          f'{lengths["thigh"]:.3f} m, shin {lengths["shin"]:.3f} m)', file=out)
    print('          #  stance  start_s  duration_s  toe_off_s  ankle_h_start_cm  ankle_h_end_cm'
          '  boundary_rates  ds_travel_cm (stance ankle/trailing toe)', file=out)
    for s in rep['steps']:
        h0, h1 = s['swing_ankle_height_m']
        travel = s['double_support_travel_m']
        print(f'          {s["index"]:<2} {s["stance"]:<7} {s["t_start_s"]:7.3f}  '
              f'{s["duration_s"]:10.3f}  {s["t_toe_off_s"]:9.3f}  {100 * h0:16.1f}  '
              f'{100 * h1:14.1f}  {"/".join(s["boundary_method"]):<14}  '
              f'{100 * travel["stance_ankle"]:.1f}/{100 * travel["trailing_toe"]:.1f}', file=out)
    print('angles    segment        min_deg  max_deg  p2p_deg', file=out)
    for name, r in rep['angles_deg'].items():
        print(f'          {name:<13} {r["min"]:8.1f} {r["max"]:8.1f} {r["p2p"]:8.1f}', file=out)
    for side in ('right', 'left'):
        peaks = ', '.join(f'{v:.1f}' for v in rep['swing_knee_flexion_peak_deg'][side])
        print(f'knee      {side} flexion peak in swing: {peaks or "-"} deg', file=out)
    for note in rep['notes']:
        if note not in why:
            print(f'note      {note}', file=out)
    for warning in rep.get('warnings', []):
        print(f'warning   {warning}', file=out)


def _angles(path: Path, out: Path, unit: str | None) -> None:
    from gait_mocap.playback import load_kinematics

    kin, _ = load_kinematics(path, unit=unit)
    try:
        with out.open('w', newline='', encoding='utf-8') as fh:
            writer = csv.writer(fh)
            writer.writerow(('time_s',) + SEGMENTS)
            for t, row in zip(kin.times_s, kin.angles, strict=True):
                writer.writerow([f'{t:.6f}'] + [f'{v:.9f}' for v in row])
    except OSError as err:
        raise GaitInputError(f'{out}: cannot write ({err.strerror or err})') from err


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``gait-mocap``; returns the exit code (0 ok, 2 bad input)."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == 'inspect':
            rep = inspect_report(args.file, unit=args.unit, thigh_length_m=args.thigh,
                                 shin_length_m=args.shin)
            if args.json:
                print(json.dumps(rep, indent=2))
            else:
                _print_text(rep)
        else:
            _angles(args.file, args.csv, args.unit)
    except GaitInputError as err:
        message = ' '.join(str(err).split())
        print(f'{PROG}: error: {message}', file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`: not an error
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
