"""Measure MPC settings on motion-capture trials (the numbers behind ``docs/tuning.md``).

``evaluate_trial`` runs the ROS-free closed loop (``gait_mpc.closed_loop.simulate``) on
consecutive steps of one trial in predictive mode and compares the plant's segment angles
with the capture, raw, resampled (linear interpolation) to the plant's stamps; it reports the
RMS per segment, the end-point error of every segment angle at each step end, solver
statistics and the plant's ground-penetration report.

Command line (one process, sequential)::

    python -m gait_mpc.tuning TRIAL.bvh [...] [--steps 2] [--set mpc.knots=12 ...]

prints one line per trial and a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gait_contract.joints import SEGMENTS
from gait_mpc.settings import MpcSettings

__all__ = ['TrialReport', 'evaluate_trial', 'main', 'parse_value']


@dataclass(frozen=True)
class TrialReport:
    """What one closed-loop run on a trial gave (angles in degrees, times in ms)."""

    trial: str
    rms_deg: dict[str, float]
    """RMS of plant minus capture per segment (``SEGMENTS``), degrees."""
    endpoint_deg: list[dict[str, float]]
    """Per step: ``|z(T) - zT|`` per segment, degrees."""
    solves: int
    failures: int
    deadline_misses: int
    solve_ms: dict[str, float]
    """Wall time per solve: p50, p99, max (ms)."""
    cpu_ms: dict[str, float]
    """CPU time per solve: p50, p99, max (ms)."""
    iterations: dict[str, float]
    """Solver iterations per solve: p50, max."""
    penetration_events: int
    penetration_max_cm: float
    landing_heights_cm: list[float]
    wall_s: float

    def line(self) -> str:
        """One summary line."""
        r = self.rms_deg
        ee = max(max(e.values()) for e in self.endpoint_deg)
        return (f'{self.trial}: RMS rt {r["right_thigh"]:.2f} lt {r["left_thigh"]:.2f} '
                f'rs {r["right_shin"]:.2f} ls {r["left_shin"]:.2f} trunk {r["trunk"]:.2f} deg'
                f' | end max {ee:.2f} deg | fail {self.failures}/{self.solves} | solve ms '
                f'p50 {self.solve_ms["p50"]:.1f} p99 {self.solve_ms["p99"]:.1f} '
                f'max {self.solve_ms["max"]:.1f} (cpu p50 {self.cpu_ms["p50"]:.1f} '
                f'p99 {self.cpu_ms["p99"]:.1f}) | it p50 {self.iterations["p50"]:.0f} '
                f'max {self.iterations["max"]:.0f} | penetration {self.penetration_events} '
                f'({self.penetration_max_cm:.1f} cm)')


def _stats(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {'p50': math.nan, 'p99': math.nan, 'max': math.nan}
    return {'p50': float(np.percentile(values, 50)), 'p99': float(np.percentile(values, 99)),
            'max': float(values.max())}


def evaluate_trial(mocap_file: str | Path, settings: MpcSettings, *, steps: int = 2,
                   first_step: int = 0, model_overrides: Mapping[str, Any] | None = None,
                   plant_overrides: Mapping[str, Any] | None = None,
                   lengths: str = 'skeleton', mpc: Any = None) -> TrialReport:
    """Closed loop on ``steps`` consecutive steps of a trial (predictive), against the capture.

    Args:
        mocap_file: BVH/C3D file.
        settings: MPC settings.
        steps: consecutive steps simulated.
        first_step: first step index in the trial.
        model_overrides: ``ModelConfig`` fields (e.g. ``{'mass_kg': 75.0,
            'parameter_set': 'seed'}``); height defaults to the trial's.
        plant_overrides: ``PlantSettings`` fields.
        lengths: ``'skeleton'`` (thigh and shin lengths of the captured skeleton) or
            ``'regression'`` (the parameter set's).
        mpc: a controller to reuse (same model and settings).
    """
    from gait_mocap.playback import load_kinematics, load_schedule
    from gait_model.config import ModelConfig
    from gait_mpc.closed_loop import simulate
    from gait_plant.plant import PlantSettings

    kin0, _ = load_kinematics(mocap_file)
    fields: dict[str, Any] = {'height_m': float(kin0.height_m)}
    if lengths == 'skeleton':
        fields.update(thigh_length_m=float(kin0.thigh_length_m),
                      shin_length_m=float(kin0.shin_length_m))
    fields.update(model_overrides or {})
    config = ModelConfig(**fields)
    params = config.parameters()
    model = config.build()
    kin, _, schedule = load_schedule(mocap_file, steps=steps, first_step=first_step,
                                     thigh_length_m=params.La, shin_length_m=params.Lb)
    t0 = time.perf_counter()
    res = simulate(schedule.plans, model, settings, PlantSettings(**(plant_overrides or {})),
                   mpc=mpc)
    wall = time.perf_counter() - t0
    t_file = np.asarray(kin.times_s) - schedule.t0_s
    ref = np.stack([np.interp(res.times_s, t_file, kin.angles[:, j]) for j in range(5)], axis=1)
    rms = np.degrees(np.sqrt(np.mean((res.angles - ref) ** 2, axis=0)))
    ends = np.degrees(np.abs(res.endpoint_errors()))
    solved = [r for r in res.results if r.horizon > 0]
    return TrialReport(
        trial=Path(mocap_file).stem,
        rms_deg={n: float(v) for n, v in zip(SEGMENTS, rms, strict=True)},
        endpoint_deg=[{n: float(v) for n, v in zip(SEGMENTS, e, strict=True)} for e in ends],
        solves=len(solved), failures=res.failures, deadline_misses=res.deadline_misses,
        solve_ms=_stats(1e3 * np.array([r.solve_time_s for r in solved])),
        cpu_ms=_stats(1e3 * np.array([r.cpu_time_s for r in solved])),
        iterations={'p50': float(np.median([r.iterations for r in solved])),
                    'max': float(max(r.iterations for r in solved))},
        penetration_events=res.penetration.events,
        penetration_max_cm=100 * res.penetration.max_depth_m,
        landing_heights_cm=[100 * h for h in res.landing_heights_m], wall_s=wall)


def parse_value(text: str) -> Any:
    """A ``--set KEY=VALUE`` value: ``true``/``false``, an int, a float, else the text."""
    low = text.lower()
    if low in ('true', 'false'):
        return low == 'true'
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: evaluate settings on trials; prints lines and a JSON summary."""
    ap = argparse.ArgumentParser(prog='python -m gait_mpc.tuning', description=__doc__)
    ap.add_argument('trials', nargs='+', help='BVH/C3D files')
    ap.add_argument('--steps', type=int, default=2)
    ap.add_argument('--first-step', type=int, default=0)
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='MPC parameter (e.g. mpc.knots=12), model.<field> or plant.<field>')
    ap.add_argument('--lengths', choices=('skeleton', 'regression'), default='skeleton')
    ap.add_argument('--json', type=Path, help='write the reports here')
    args = ap.parse_args(argv)
    mpc_kv, model_kv, plant_kv = {}, {}, {}
    for item in args.set:
        key, _, value = item.partition('=')
        if key.startswith('model.'):
            model_kv[key[6:]] = parse_value(value)
        elif key.startswith('plant.'):
            plant_kv[key[6:]] = parse_value(value)
        else:
            mpc_kv[key] = parse_value(value)
    settings = MpcSettings.from_mapping(mpc_kv)
    reports = []
    for trial in args.trials:
        rep = evaluate_trial(trial, settings, steps=args.steps, first_step=args.first_step,
                             model_overrides=model_kv, plant_overrides=plant_kv,
                             lengths=args.lengths)
        print(rep.line(), flush=True)
        reports.append(rep)
    if args.json:
        args.json.write_text(json.dumps([r.__dict__ for r in reports], indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
