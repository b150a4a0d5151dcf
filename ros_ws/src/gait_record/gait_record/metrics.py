"""Model versus motion capture: the numbers of ``metrics.json`` (DESIGN section 11).

All angles inside are rad; every number written is in degrees (``*_deg``) or ms.

* ``rms_deg`` (raw): over the compared window (``RunData.window()``), mocap linearly
  interpolated to the plant stamps, no smoothing: ``sqrt(mean((model - mocap)^2))``.
* ``rms_deg_seed_style``: the seed's Appendix A method. A degree-15 least-squares polynomial
  is fitted to the model output over the window (model stamps), evaluated at the raw mocap
  stamps inside the window, and the RMS taken against the raw mocap there. The seed calls
  MATLAB ``polyfit(x, y, 15)`` on raw seconds; here ``numpy.polynomial.Polynomial.fit`` maps
  the window onto [-1, 1] first (same least-squares polynomial in exact arithmetic, but well
  conditioned at degree 15). With fewer than 16 model samples the degree drops to n - 1.
  One polynomial spans the whole window, as in the seed's two-step runs; over many steps a
  degree-15 polynomial cannot follow the gait and this number grows (use the raw RMS).
* ``joint_rms_deg``: the same raw RMS for clinical joint angles computed from the segment
  angles of model and mocap alike, flexion positive (segment angles are absolute, from the
  vertical, counter-clockwise positive, DESIGN section 2):

  - hip flexion = thigh angle - trunk angle (the thigh rotated forward relative to the
    trunk; a trunk leaning back opens the hip, i.e. extends it);
  - knee flexion = thigh angle - shin angle (the shin rotated back relative to the thigh;
    zero with the leg straight, positive when the knee bends).

* ``steps[].endpoint_error_deg``: signed model - target at the step's end on the control
  grid (``gait_contract.schedule.quantise_plan``: the tick where plant and MPC end the step,
  within half a control period of ``t_start + duration``), the plant interpolated there; the
  target is the plan's ``zT`` (the mocap posture at that heel strike as the playback planned
  it) mapped from the step's stance coordinates to ``SEGMENTS``.
  Null when the plant did not reach the step's end.
* ``mpc``: counts are the final running counters of ``/mpc/diagnostics`` (they count every
  solve even if a row was lost); solve-time percentiles (linear interpolation) over the
  recorded rows; ``rate_hz`` from the bag metadata (else the median solve rate).
* ``gait_lab``: hip and knee range of motion and the swing knee's peak flexion per step, model
  beside capture (``gait_lab``).
* ``status`` (``STATUSES``: ``ok``, ``degraded``, ``fell``, ``failed``), ``failure_share``
  (failed solves / solves) and ``fell`` (why the walk fell, else null): ``walk_status``.
* ``timing``: the timing contract (``lockstep`` / ``realtime``, ``gait_contract.timing``) and
  the plant's counts from its last ``/gait/run_status``: ``state`` (``finished`` for a
  complete run), ``ticks`` integrated, ``held_commands`` (ticks integrated without their own
  command: missed deadlines, the last command held) and ``late_commands`` (dropped).

Output is deterministic: ``metrics_json`` writes ``json.dumps(sort_keys=True, indent=2)`` of
full-precision floats, so two identical runs give byte-identical files. Non-finite values
become ``null``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.polynomial import Polynomial
from numpy.typing import NDArray

from gait_contract.joints import SEGMENTS, segments_from_coordinates
from gait_contract.layouts import MPC_DIAGNOSTICS
from gait_contract.schedule import quantise_plan
from gait_record.run_data import RunData

__all__ = [
    'JOINTS',
    'SEED_DEGREE',
    'SEED_PUBLISHED_RMS_DEG',
    'compute_metrics',
    'joint_angles',
    'metrics_json',
    'rms_deg',
    'seed_style_rms_deg',
    'summarise_metrics',
    'write_metrics',
]

SEED_DEGREE = 15
"""Degree of the seed's smoothing polynomial (Appendix A, ``polyfit(x, y, 15)``)."""

JOINTS: tuple[str, ...] = ('right_hip', 'left_hip', 'right_knee', 'left_knee')
"""Clinical joint angles in ``joint_rms_deg`` (flexion positive)."""

_SEG = {name: i for i, name in enumerate(SEGMENTS)}
# joint -> (a, b): flexion = angle[a] - angle[b] (see the module docstring).
_TRUNK, _R_THIGH, _L_THIGH, _R_SHIN, _L_SHIN = SEGMENTS
_JOINT_DEF = dict(zip(JOINTS, ((_R_THIGH, _TRUNK), (_L_THIGH, _TRUNK), (_R_THIGH, _R_SHIN),
                               (_L_THIGH, _L_SHIN)), strict=True))

SEED_PUBLISHED_RMS_DEG: dict[str, dict[str, float]] = {
    'model 1': dict(zip(SEGMENTS[1:], (6.2546, 7.5277, 8.3327, 7.9761), strict=True)),
    'model 2': dict(zip(SEGMENTS[1:], (6.8226, 6.6601, 5.95, 10.145), strict=True)),
}
"""The seed's published errors (section 6.2, "MSE", in fact the RMS of its Appendix A code,
after its degree-15 smoothing); it calls the thighs "hip". No trunk value is published."""


def joint_angles(angles: NDArray[np.float64]) -> NDArray[np.float64]:
    """Clinical joint flexion angles from segment angles.

    Args:
        angles: (..., 5) absolute segment angles, order ``SEGMENTS`` (rad).

    Returns:
        (..., 4) flexion angles (rad), order ``JOINTS``: hip = thigh - trunk,
        knee = thigh - shin, flexion positive.
    """
    a = np.asarray(angles, dtype=float)
    return np.stack([a[..., _SEG[p]] - a[..., _SEG[d]] for p, d in
                     (_JOINT_DEF[j] for j in JOINTS)], axis=-1)


def rms_deg(diff_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """Root mean square over axis 0 of a difference in rad, returned in degrees."""
    d = np.asarray(diff_rad, dtype=float)
    return np.degrees(np.sqrt(np.mean(d * d, axis=0)))


def seed_style_rms_deg(
    model_t: NDArray[np.float64], model_y: NDArray[np.float64],
    mocap_t: NDArray[np.float64], mocap_y: NDArray[np.float64],
    degree: int = SEED_DEGREE,
) -> NDArray[np.float64]:
    """The seed's RMS: polynomial fit of the model output, evaluated at the mocap stamps.

    Args:
        model_t: (n,) model stamps (s).
        model_y: (n, k) model values (rad).
        mocap_t: (m,) mocap stamps (s), inside the model's span.
        mocap_y: (m, k) mocap values (rad).
        degree: polynomial degree (the seed's 15; at most n - 1 is used).

    Returns:
        (k,) RMS of ``fit(mocap_t) - mocap_y`` in degrees; NaN for a column whose model values
        are not all finite. The fit is ``numpy.polynomial.Polynomial.fit`` (least squares on
        the domain scaled to [-1, 1]).
    """
    t = np.asarray(model_t, dtype=float)
    y = np.asarray(model_y, dtype=float).reshape(t.size, -1)
    tm = np.asarray(mocap_t, dtype=float)
    ym = np.asarray(mocap_y, dtype=float).reshape(tm.size, -1)
    deg = min(int(degree), t.size - 1)
    fitted = np.full((tm.size, y.shape[1]), np.nan)
    for k in range(y.shape[1]):
        if np.all(np.isfinite(y[:, k])):
            fitted[:, k] = Polynomial.fit(t, y[:, k], deg)(tm)
    return rms_deg(fitted - ym)


def _num(value: float | np.floating | None) -> float | None:
    if value is None:
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def _by_name(names: Sequence[str], values: NDArray[np.float64]) -> dict[str, float | None]:
    return {n: _num(v) for n, v in zip(names, values, strict=True)}


def _steps(run: RunData, t1: float) -> list[dict[str, Any]]:
    plant = run.plant
    dt = float(np.median(np.diff(plant.times_s))) if len(plant) > 1 else 0.0
    last = float(plant.times_s[-1]) + dt
    out = []
    for plan in run.plans:
        if plan.t_start_s >= t1:
            continue  # never simulated
        t_end = (quantise_plan(plan, run.rate_hz).t_end_s
                 if run.rate_hz and math.isfinite(run.rate_hz) else plan.t_end_s)
        target = segments_from_coordinates(plan.zT, plan.stance)
        error: dict[str, float | None] | None = None
        if plant.times_s[0] <= t_end <= last:
            error = _by_name(SEGMENTS, np.degrees(plant.angles_at(t_end) - target))
        out.append({
            'index': int(plan.index), 'stance': plan.stance.label,
            't_start': float(plan.t_start_s), 'duration': float(plan.duration_s),
            'endpoint_error_deg': error,
        })
    return out


def _mpc(run: RunData) -> dict[str, Any]:
    diag = run.diagnostics
    col = MPC_DIAGNOSTICS.index
    solve_ms = diag[:, col('solve_ms')]
    solve_ms = solve_ms[np.isfinite(solve_ms)]

    def count(name: str, default: int) -> int:
        values = diag[:, col(name)]
        values = values[np.isfinite(values)]
        return int(values.max()) if values.size else default

    has = solve_ms.size > 0
    return {
        'solves': count('solves', diag.shape[0]),
        'failures': count('failures', 0),
        'deadline_misses': count('deadline_misses', 0),
        'solve_ms_p50': _num(np.percentile(solve_ms, 50)) if has else None,
        'solve_ms_p99': _num(np.percentile(solve_ms, 99)) if has else None,
        'solve_ms_max': _num(solve_ms.max()) if has else None,
        'rate_hz': _num(run.rate_hz),
    }


def compute_metrics(run: RunData) -> dict[str, Any]:
    """The ``metrics.json`` content of a run (DESIGN section 11); see the module docstring.

    Raises ``BagReadError`` when plant, mocap and step plans do not overlap in time.
    """
    t0, t1 = run.window()
    plant = run.plant.within(t0, t1)
    mocap_at_plant = run.mocap.angles_at(plant.times_s)
    mocap = run.mocap.within(t0, t1)
    raw = rms_deg(plant.angles - mocap_at_plant)
    joints = rms_deg(joint_angles(plant.angles) - joint_angles(mocap_at_plant))
    if len(mocap):
        seed = seed_style_rms_deg(plant.times_s, plant.angles, mocap.times_s, mocap.angles)
    else:
        seed = np.full(len(SEGMENTS), np.nan)
    return {
        'mode': run.mode,
        'phases': run.phases,
        'mocap': run.mocap_name,
        'subject': run.subject,
        'steps': _steps(run, t1),
        'rms_deg': _by_name(SEGMENTS, raw),
        'rms_deg_seed_style': _by_name(SEGMENTS, seed),
        'joint_rms_deg': _by_name(JOINTS, joints),
        'mpc': _mpc(run),
        'gait_lab': gait_lab(run, plant.times_s, plant.angles, mocap_at_plant),
        'timing': _timing(run),
        'realtime_factor': _num(run.realtime_factor),
        'startup_wall_s': _num(run.startup_wall_s),
        **walk_status(run),
    }


STATUSES: tuple[str, ...] = ('ok', 'degraded', 'fell', 'failed')
"""``metrics.json`` ``status``: ``ok`` (every solve succeeded, no command held), ``degraded``
(some failed solves or held commands), ``fell`` (the plant left the region of walking,
``gait_plant.fall``), ``failed`` (the MPC failed on most control steps, or the run stopped
before its end)."""

FAILED_SHARE = 0.5
"""Above this share of failed solves a run is ``failed``."""


def walk_status(run: RunData) -> dict[str, Any]:
    """``{'status': .., 'failure_share': .., 'fell': reason or None}`` of a run."""
    mpc = _mpc(run)
    solves, failures = int(mpc['solves'] or 0), int(mpc['failures'] or 0)
    share = failures / solves if solves else 0.0
    status = run.run_status
    state = status.get('state')
    held = int(status.get('held_commands', 0) or 0)
    if state == 'fell':
        verdict = 'fell'
    elif share > FAILED_SHARE or (state is not None and state != 'finished'):
        verdict = 'failed'
    elif failures or held:
        verdict = 'degraded'
    else:
        verdict = 'ok'
    return {'status': verdict, 'failure_share': share, 'fell': status.get('fell')}


def status_warning(metrics: Mapping[str, Any]) -> str | None:
    """One warning line for a run that is not ``ok`` (``None`` if it is)."""
    verdict = metrics.get('status')
    if verdict in (None, 'ok'):
        return None
    mpc = metrics.get('mpc') or {}
    timing = metrics.get('timing') or {}
    share = 100.0 * float(metrics.get('failure_share') or 0.0)
    what = {'degraded': 'the walk finished, degraded',
            'fell': f'the walk FELL ({metrics.get("fell")})',
            'failed': 'the run FAILED'}.get(str(verdict), str(verdict))
    return (f'warning: {what}: {mpc.get("failures", 0)} of {mpc.get("solves", 0)} solves '
            f'failed ({share:.0f} %), {timing.get("held_commands", 0)} commands held')


def gait_lab(run: RunData, times_s: NDArray[np.float64], model: NDArray[np.float64],
             capture: NDArray[np.float64]) -> dict[str, Any]:
    """Gait-lab measures of the model beside the capture's, at the same stamps (degrees).

    ``rom_deg``: per joint (``JOINTS``), the range of motion (peak to peak of the flexion
    angle) of model and capture over the compared window. ``swing_knee``: per step, the swing
    leg's (the leg that is not the step's stance) peak knee flexion over the step, model and
    capture, and when it happens as a fraction of the step; a stiff-legged swing shows as a
    model peak far below the capture's. ``swing_knee_peak_error_max_deg``: the largest
    |model - capture| peak over the steps.
    """
    jm, jc = np.degrees(joint_angles(model)), np.degrees(joint_angles(capture))
    rom = {j: {'model': _num(np.ptp(jm[:, i])) if len(jm) else None,
               'capture': _num(np.ptp(jc[:, i])) if len(jc) else None}
           for i, j in enumerate(JOINTS)}
    steps = []
    for plan in run.plans:
        inside = (times_s >= plan.t_start_s - 1e-9) & (times_s <= plan.t_end_s + 1e-9)
        if np.count_nonzero(inside) < 3:
            continue
        side = plan.stance.other.label
        i = JOINTS.index(f'{side}_knee')
        t = times_s[inside]
        km, kc = jm[inside, i], jc[inside, i]
        am, ac = int(np.argmax(km)), int(np.argmax(kc))
        steps.append({
            'index': int(plan.index), 'swing': side,
            'model_peak_deg': _num(km[am]), 'capture_peak_deg': _num(kc[ac]),
            'peak_error_deg': _num(km[am] - kc[ac]),
            'model_peak_at': _num((t[am] - plan.t_start_s) / plan.duration_s),
            'capture_peak_at': _num((t[ac] - plan.t_start_s) / plan.duration_s),
        })
    errors = [abs(s['peak_error_deg']) for s in steps if s['peak_error_deg'] is not None]
    return {'rom_deg': rom, 'swing_knee': steps,
            'swing_knee_peak_error_max_deg': max(errors) if errors else None}


def _timing(run: RunData) -> dict[str, Any]:
    """The timing contract's counts from the plant's ``/gait/run_status`` (DESIGN 6a)."""
    status = run.run_status

    def count(key: str) -> int | None:
        try:
            return int(status[key])
        except (KeyError, ValueError):
            return None

    return {
        'timing': status.get('timing') or run.metadata.get('timing'),
        'state': status.get('state'),
        'ticks': count('ticks'),
        'held_commands': count('held_commands'),
        'late_commands': count('late_commands'),
    }


def metrics_json(metrics: Mapping[str, Any]) -> str:
    """Deterministic JSON text: sorted keys, indent 2, full floats, trailing newline."""
    return json.dumps(metrics, sort_keys=True, indent=2, allow_nan=False) + '\n'


def write_metrics(metrics: Mapping[str, Any], path: str | Path) -> Path:
    """Write ``metrics_json(metrics)`` to ``path`` (parents created); returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(metrics_json(metrics), encoding='utf-8')
    return p


# -- text summary (printed by ``gait-sim run`` and ``gait-sim compare``) --------------------
SEGMENT_LABELS = dict(zip(SEGMENTS, ('trunk', 'R thigh', 'L thigh', 'R shin', 'L shin'),
                          strict=True))
JOINT_LABELS = {'right_hip': 'R hip', 'left_hip': 'L hip',
                'right_knee': 'R knee', 'left_knee': 'L knee'}


def fmt(value: float | None, digits: int = 2) -> str:
    """A number for tables; ``-`` for None/NaN."""
    if value is None or not math.isfinite(float(value)):
        return '-'
    return f'{float(value):.{digits}f}'


def endpoint_max_deg(metrics: Mapping[str, Any]) -> dict[str, float | None]:
    """Largest |end-point error| (deg) over the steps, per segment (None without any)."""
    out: dict[str, float | None] = {}
    for seg in SEGMENTS:
        vals = [abs(s['endpoint_error_deg'][seg]) for s in metrics.get('steps', [])
                if s.get('endpoint_error_deg') and s['endpoint_error_deg'].get(seg) is not None]
        out[seg] = max(vals) if vals else None
    return out


def summarise_metrics(metrics: Mapping[str, Any]) -> str:
    """A plain-text table of one run's metrics (degrees, ms), for the terminal."""
    head = f'{"(deg)":<24}' + ''.join(f'{SEGMENT_LABELS[s]:>9}' for s in SEGMENTS)
    ends = endpoint_max_deg(metrics)
    rows = [
        ('RMS vs mocap (raw)', metrics.get('rms_deg') or {}),
        (f'RMS seed-style (deg {SEED_DEGREE})', metrics.get('rms_deg_seed_style') or {}),
        ('end-point max |error|', ends),
    ]
    lines = [head]
    for label, values in rows:
        lines.append(f'{label:<24}' + ''.join(f'{fmt(values.get(s)):>9}' for s in SEGMENTS))
    jr = metrics.get('joint_rms_deg') or {}
    lines.append('joint RMS (flexion):     ' + '  '.join(
        f'{JOINT_LABELS[j]} {fmt(jr.get(j))}' for j in JOINTS))
    mpc = metrics.get('mpc') or {}
    period = (f' (period {fmt(1000.0 / mpc["rate_hz"])} ms)' if mpc.get('rate_hz') else '')
    lines.append(
        f'MPC: {mpc.get("solves", 0)} solves, {mpc.get("failures", 0)} failures, '
        f'{mpc.get("deadline_misses", 0)} deadline misses; solve ms p50 '
        f'{fmt(mpc.get("solve_ms_p50"))}, p99 {fmt(mpc.get("solve_ms_p99"))}, max '
        f'{fmt(mpc.get("solve_ms_max"))}{period}')
    steps = metrics.get('steps') or []
    lines.append(f'steps: {len(steps)}; mode {metrics.get("mode") or "-"}; mocap '
                 f'{metrics.get("mocap") or "-"}; real-time factor '
                 f'{fmt(metrics.get("realtime_factor"))} (after '
                 f'{fmt(metrics.get("startup_wall_s"))} s of start-up)')
    lab = metrics.get('gait_lab') or {}
    knees = lab.get('swing_knee') or []
    if knees:
        peaks = ', '.join(f'{fmt(k["model_peak_deg"], 0)}/{fmt(k["capture_peak_deg"], 0)}'
                          for k in knees)
        lines.append(f'swing knee peak flexion, model/capture (deg): {peaks}; worst '
                     f'difference {fmt(lab.get("swing_knee_peak_error_max_deg"), 1)}')
    timing = metrics.get('timing') or {}
    if timing.get('timing'):
        lines.append(f'timing: {timing["timing"]}; run {timing.get("state") or "-"}; '
                     f'{timing.get("held_commands", "-")} commands held (missed deadlines), '
                     f'{timing.get("late_commands", "-")} late')
    return '\n'.join(lines)
