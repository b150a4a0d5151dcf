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
Experiment-only keys (not settings fields, boundary values only): ``x.shin_weight``,
``x.stance_shin_weight``, ``x.stance_thigh_weight``, ``x.trunk_weight`` (per-coordinate
tracking weights), ``x.shin_ref=hermite|knee``, ``x.shin_fraction``, ``x.shin_delay`` (the
swing shin's reference) and ``x.stance_delay`` (the stance thigh's Hermite held at ``z0`` for
this fraction of the step).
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

from gait_mpc.tuning import parse_value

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
            ref_plans, swing_fraction=float(kv.get('swing_fraction', dss.swing_fraction)),
            stance_delay=dss.stance_delay)
        extra_w = {i: float(kv[k]) for i, k in ((4, 'x.shin_weight'), (3, 'x.stance_shin_weight'),
                                                (1, 'x.stance_thigh_weight'), (0, 'x.trunk_weight'))
                   if k in kv}
        if extra_w or 'x.stance_delay' in kv:
            mpc.reference = _shin_reference(mpc.reference, ref_plans, kv)
            mpc.ds_settings = _Weighted(dss, extra_w)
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


class _Weighted:
    """Experiment only: ``DoubleSupportSettings`` with extra per-coordinate weights."""

    def __init__(self, base: Any, extra: Mapping[int, float]) -> None:
        self._base, self._extra = base, dict(extra)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._base, name)

    @property
    def tracking_weights(self) -> NDArray[np.float64]:
        w = np.array(self._base.tracking_weights, dtype=float)
        for i, v in self._extra.items():
            w[i] = v
        return w


def _hermite(s: NDArray, T: float, z0: float, dz0: float, zT: float, dzT: float) -> NDArray:
    return ((2 * s**3 - 3 * s**2 + 1) * z0 + (s**3 - 2 * s**2 + s) * T * dz0
            + (-2 * s**3 + 3 * s**2) * zT + (s**3 - s**2) * T * dzT)


def _shin_reference(base: Any, plans: Sequence[Any], kv: Mapping[str, Any]) -> Any:
    """Experiment only: the swing shin's reference (``x.shin_ref``), boundary values only.

    ``hermite``: beta2's Hermite compressed to ``x.shin_fraction`` of the step;
    ``knee``: the swing thigh's reference minus the knee-flexion (alpha2 - beta2) Hermite
    over ``x.shin_fraction`` of the step.
    """
    by_index = {p.index: p for p in plans}
    kind = str(kv.get('x.shin_ref', 'hermite'))
    f = float(kv.get('x.shin_fraction', 1.0))
    d = float(kv.get('x.shin_delay', 0.0))

    def ref(times_s: NDArray[np.float64], plan: Any) -> NDArray[np.float64]:
        out = np.array(base(times_s, plan), dtype=float)
        b = by_index.get(plan.index, plan)
        T = max(plan.t_end_s - plan.t_start_s, 1e-9)
        u = (np.asarray(times_s, dtype=float) - plan.t_start_s) / T
        s = np.clip((u - d) / (f - d), 0.0, 1.0)
        Tf = (f - d) * T
        z0, zT, dz0, dzT = (np.asarray(a, dtype=float) for a in (b.z0, b.zT, b.dz0, b.dzT))
        ds_ = float(kv.get('x.stance_delay', 0.0))
        if ds_ > 0:
            s1 = np.clip((u - ds_) / (1 - ds_), 0.0, 1.0)
            out[:, 1] = _hermite(s1, (1 - ds_) * T, z0[1], dz0[1], zT[1], dzT[1])
        if 'x.shin_weight' not in kv:
            return out
        if kind == 'hermite':
            out[:, 4] = _hermite(s, Tf, z0[4], dz0[4], zT[4], dzT[4])
        else:
            k0, kT = z0[2] - z0[4], zT[2] - zT[4]
            dk0, dkT = dz0[2] - dz0[4], dzT[2] - dzT[4]
            out[:, 4] = out[:, 2] - _hermite(s, Tf, k0, dk0, kT, dkT)
        return out

    return ref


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
        kv[key] = parse_value(value)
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
