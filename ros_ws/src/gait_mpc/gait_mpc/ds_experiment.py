"""Seed mode vs double-support mode on motion-capture trials (``docs/double_support.md``).

Both modes run the ROS-free closed loop in predictive mode on consecutive steps of each
trial: the seed mode is ``gait_mpc.closed_loop.simulate`` with H2's plans, the
double-support mode ``gait_mpc.double_support.simulate_phases`` with ``landing_plans`` and
the boundary reference of the captured rates.
The model is de Leva's set for a 70 kg subject with the trial's height and skeleton segment
lengths. The score is the raw RMS (degrees) of plant minus capture per segment, the capture
resampled (linear interpolation) to the control ticks; plus the physics checks of the
double-support mode (toe and stance reactions, heel and swing-foot penetration).

Command line (one process, sequential)::

    python -m gait_mpc.ds_experiment {seed,ds} TRIAL.bvh [...] [--set KEY=VALUE ...]
        [--tag NAME] [--json OUT.json]

``--set`` keys: ``mpc.<MpcSettings field>``, ``ds.<DoubleSupportSettings field>``,
``plant.<PlantSettings field>``, ``landing=<LANDINGS entry or none>``,
``reference=fd|plan|landing`` (the boundary states of ``boundary_reference``: the
captured finite-difference rates, H2's plans, or the landing plans),
``swing_fraction=F`` (``boundary_reference``'s, default
``DoubleSupportSettings.swing_fraction``). The double-support runs start from the
``DoubleSupportSettings`` defaults (toe tip, toe-off lead, weights, clearance, chosen by
leave-one-out over the six CMU trials); ``ds.<field>`` overrides them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ['TrialScore', 'main', 'run_trial', 'trial_setup']


@dataclass(frozen=True)
class TrialScore:
    """One closed-loop run against the capture (angles in degrees, forces in N)."""

    trial: str
    mode: str
    rms_deg: NDArray[np.float64]
    """(5,) RMS per segment, order ``SEGMENTS`` (trunk, R thigh, L thigh, R shin, L shin)."""
    failures: int
    endpoint_max_deg: float
    min_toe_fy: float
    min_stance_r1y: float
    tension_samples: int
    heel_samples: int
    swing_penetration: int
    solve_p50_ms: float
    wall_s: float

    def line(self) -> str:
        """One summary line."""
        r = self.rms_deg
        return (f'{self.trial} RMS {np.array2string(r, precision=2)} legs {r[1:].mean():.2f} '
                f'fail {self.failures} endmax {self.endpoint_max_deg:.2f} '
                f'minFy {self.min_toe_fy:.0f} minR1y {self.min_stance_r1y:.0f} '
                f'tension {self.tension_samples} heel {self.heel_samples} '
                f'pen {self.swing_penetration} p50 {self.solve_p50_ms:.0f}ms '
                f'wall {self.wall_s:.0f}s')


def trial_setup(mocap_file: str | Path, steps: int = 2, mass_kg: float = 70.0,
                parameter_set: str = 'de_leva') -> tuple[Any, Any, Any]:
    """``(kinematics, schedule, model)`` of a trial: skeleton lengths, the trial's height."""
    from gait_mocap.playback import load_schedule
    from gait_model.config import ModelConfig

    kin0, _, _ = load_schedule(mocap_file, steps=steps, thigh_length_m=0.4,
                               shin_length_m=0.4)
    cfg = ModelConfig(mass_kg=mass_kg, height_m=float(kin0.height_m),
                      parameter_set=parameter_set,
                      thigh_length_m=float(kin0.thigh_length_m),
                      shin_length_m=float(kin0.shin_length_m))
    model = cfg.build()
    p = model.params
    kin, _, schedule = load_schedule(mocap_file, steps=steps, thigh_length_m=p.La,
                                     shin_length_m=p.Lb)
    return kin, schedule, model


def _rms(kin: Any, schedule: Any, times: NDArray, angles: NDArray) -> NDArray[np.float64]:
    t_file = np.asarray(kin.times_s) - schedule.t0_s
    ref = np.stack([np.interp(times, t_file, kin.angles[:, j]) for j in range(5)], axis=1)
    return np.degrees(np.sqrt(np.mean((angles - ref) ** 2, axis=0)))


def run_trial(mocap_file: str | Path, mode: str, overrides: Mapping[str, Any] | None = None,
              steps: int = 2) -> TrialScore:
    """Run one mode (``'seed'`` or ``'ds'``) on one trial with ``--set``-style overrides."""
    from gait_mpc.closed_loop import simulate
    from gait_mpc.double_support import (
        DoubleSupportMpc,
        DoubleSupportSettings,
        boundary_reference,
        captured_boundary_plans,
        landing_plans,
        simulate_phases,
    )
    from gait_mpc.settings import MpcSettings
    from gait_plant.plant import PlantSettings

    kv = dict(overrides or {})
    mpc_kv = {k[4:]: v for k, v in kv.items() if k.startswith('mpc.')}
    ds_kv = {k[3:]: v for k, v in kv.items() if k.startswith('ds.')}
    plant_kv = {k[6:]: v for k, v in kv.items() if k.startswith('plant.')}
    settings = MpcSettings().replace(**mpc_kv)
    plant = dataclasses.replace(PlantSettings(), **plant_kv)
    kin, schedule, model = trial_setup(mocap_file, steps=steps)
    t0 = time.perf_counter()
    if mode == 'seed':
        res = simulate(schedule.plans, model, settings, plant)
        loop, extra = res, {'min_toe_fy': np.nan, 'min_stance_r1y': np.nan,
                            'tension_samples': 0, 'heel_samples': 0,
                            'swing_penetration': res.penetration.samples}
    elif mode == 'ds':
        dss = dataclasses.replace(DoubleSupportSettings(), **ds_kv)
        mpc = DoubleSupportMpc(model, settings, dss)
        landing = str(kv.get('landing', 'braced'))
        plans = (schedule.plans if landing == 'none' else
                 landing_plans(schedule.plans, schedule.hip_velocity,
                               schedule.fd_stance_rates, mpc.ds, landing))
        ref_kind = str(kv.get('reference', 'fd'))
        ref_plans = {'fd': lambda: captured_boundary_plans(schedule.plans,
                                                           schedule.fd_stance_rates),
                     'plan': lambda: schedule.plans, 'landing': lambda: plans}[ref_kind]()
        mpc.reference = boundary_reference(
            ref_plans, swing_fraction=float(kv.get('swing_fraction', dss.swing_fraction)))
        out = simulate_phases(plans, model, settings, plant, ds_settings=dss, mpc=mpc)
        loop = out.loop
        extra = {'min_toe_fy': float(out.toe_force[:, 1].min()) if len(out.toe_force) else
                 np.nan,
                 'min_stance_r1y': float(out.stance_force[:, 1].min())
                 if len(out.stance_force) else np.nan,
                 'tension_samples': out.tension_samples, 'heel_samples': out.heel_samples,
                 'swing_penetration': out.swing_penetration.samples}
    else:
        raise ValueError(f'mode {mode!r}: expected seed or ds')
    wall = time.perf_counter() - t0
    st = loop.solve_times_s
    return TrialScore(
        trial=Path(mocap_file).stem, mode=mode,
        rms_deg=_rms(kin, schedule, loop.times_s, loop.angles), failures=loop.failures,
        endpoint_max_deg=float(np.degrees(np.abs(loop.endpoint_errors())).max()),
        solve_p50_ms=float(1e3 * np.median(st)) if st.size else np.nan, wall_s=wall, **extra)


def _parse_value(text: str) -> Any:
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
    """Command line: one mode over trials; per-trial lines, the mean, optional JSON."""
    ap = argparse.ArgumentParser(prog='python -m gait_mpc.ds_experiment', description=__doc__)
    ap.add_argument('mode', choices=('seed', 'ds'))
    ap.add_argument('trials', nargs='+', help='BVH/C3D files')
    ap.add_argument('--steps', type=int, default=2)
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    ap.add_argument('--tag', default='')
    ap.add_argument('--json', type=Path, help='write the scores here')
    args = ap.parse_args(argv)
    kv = {}
    for item in args.set:
        key, _, value = item.partition('=')
        kv[key] = _parse_value(value)
    scores = []
    for trial in args.trials:
        score = run_trial(trial, args.mode, kv, steps=args.steps)
        print(score.line(), flush=True)
        scores.append(score)
    m = np.mean([s.rms_deg for s in scores], axis=0)
    print(f'MEAN[{args.tag}] {np.array2string(m, precision=2)} legs-max {m[1:].max():.2f} '
          f'legs-mean {m[1:].mean():.2f}', flush=True)
    if args.json:
        rows = [{**dataclasses.asdict(s), 'rms_deg': s.rms_deg.tolist()} for s in scores]
        args.json.write_text(json.dumps({'tag': args.tag, 'mode': args.mode, 'set': kv,
                                         'rows': rows, 'mean': m.tolist()}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
