"""Figures of a run (matplotlib Agg, PNG): model versus motion capture at a glance.

``write_figures(run, metrics, out_dir)`` writes, when the run holds the data for them:

* ``angle_<segment>.png`` (five): the segment angle over time, mocap dashed, model solid,
  analytic reference dotted, the seed-style degree-15 fit of the model thin, each step's
  target posture (``zT``) as a circle at its end; step boundaries as vertical lines with the
  stance leg labelled and double support shaded, as the seed's figures 6.1-6.8;
* ``joint_angles.png``: hip and knee flexion (clinical convention of ``gait_record.metrics``),
  model solid, mocap dashed;
* ``stick_figures.png``: a strip of model (blue) and mocap (black, dashed) stick figures at
  step starts, mid-steps and the end: the posture drawn from the segment angles with the
  hips together (left leg paler) and, when the bag has ``/plant/markers`` and
  ``/mocap/markers``, below it the recorded markers in the world frame (x forward, z up);
* ``mpc_solve_time.png``: wall time of every MPC solve against the control period;
* ``torques.png``: the six commanded joint torques.

Times on the x axes are the run clock (s); angles in degrees, torques in N·m.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory
from numpy.polynomial import Polynomial
from numpy.typing import NDArray

from gait_contract.joints import SEGMENTS, TORQUES, segments_from_coordinates
from gait_contract.layouts import MPC_DIAGNOSTICS, SolveStatus
from gait_contract.records import MarkerArrayRecord, StepPlan
from gait_record.metrics import JOINT_LABELS, JOINTS, SEED_DEGREE, fmt, joint_angles
from gait_record.run_data import RunData, stick_points

__all__ = ['FIGURE_NAMES', 'write_figures']

FIGURE_NAMES: tuple[str, ...] = tuple(f'angle_{s}' for s in SEGMENTS) + (
    'joint_angles', 'stick_figures', 'mpc_solve_time', 'torques')
"""File stems, in the order ``write_figures`` returns them (absent data: no file)."""

_TITLES = dict(zip(SEGMENTS, ('Trunk', 'Right thigh', 'Left thigh', 'Right shin', 'Left shin'),
                   strict=True))
MODEL, MOCAP, REFERENCE = 'tab:blue', 'black', 'tab:green'
_DPI = 110


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI, metadata={'Software': None})
    return path


def _mark_steps(ax: Axes, plans: Sequence[StepPlan], t0: float, t1: float,
                top: bool = True) -> None:
    """Vertical lines at step boundaries, double support shaded, stance labelled (top/bottom)."""
    trans = blended_transform_factory(ax.transData, ax.transAxes)
    shaded = False
    for plan in plans:
        if plan.t_start_s >= t1:
            continue
        start, end = plan.t_start_s, min(plan.t_end_s, t1)
        ax.axvline(start, color='0.45', lw=0.9, zorder=1)
        if plan.t_toe_off_s > start:
            ax.axvspan(start, min(plan.t_toe_off_s, end), color='0.85', lw=0, zorder=0,
                       label=None if shaded else 'double support')
            shaded = True
        mid = 0.5 * (max(start, t0) + end)
        ax.text(mid, 0.98 if top else 0.02, f'{plan.stance.label} stance', transform=trans,
                ha='center', va='top' if top else 'bottom', fontsize=8, color='0.3')
    if plans and plans[-1].t_end_s <= t1 + 1e-9:
        ax.axvline(plans[-1].t_end_s, color='0.45', lw=0.9, zorder=1)


def _x_end(run: RunData, t1: float) -> float:
    """``t1``, or the step end just after it when the plant stopped within a period of it."""
    period = 1.0 / (run.rate_hz or 100.0)
    ends = [p.t_end_s for p in run.plans if t1 < p.t_end_s <= t1 + period]
    return max([t1, *ends])


def _angle_figure(run: RunData, metrics: Mapping[str, Any], seg: str, t0: float,
                  t1: float, path: Path) -> Path:
    k = SEGMENTS.index(seg)
    plant, mocap = run.plant.within(t0, t1), run.mocap.within(t0, t1)
    fig = Figure(figsize=(8.0, 4.2))
    ax = fig.add_subplot()
    ax.plot(mocap.times_s, np.degrees(mocap.angles[:, k]), '--', color=MOCAP, lw=1.6,
            label='mocap (experiment)')
    ax.plot(plant.times_s, np.degrees(plant.angles[:, k]), '-', color=MODEL, lw=1.8,
            label='model')
    ref = run.reference.within(t0, t1)
    if len(ref):
        ax.plot(ref.times_s, np.degrees(ref.angles[:, k]), ':', color=REFERENCE, lw=1.6,
                label='analytic reference')
    y = plant.angles[:, k]
    if len(plant) > 1 and np.all(np.isfinite(y)):
        fit = Polynomial.fit(plant.times_s, y, min(SEED_DEGREE, len(plant) - 1))
        ax.plot(plant.times_s, np.degrees(fit(plant.times_s)), '-', color=MODEL, lw=0.8,
                alpha=0.5, label=f'model, degree-{SEED_DEGREE} fit (seed style)')
    x_end = _x_end(run, t1)
    ends = [(p.t_end_s, segments_from_coordinates(p.zT, p.stance)[k])
            for p in run.plans if t0 < p.t_end_s <= x_end]
    if ends:
        te, ze = zip(*ends, strict=True)
        ax.plot(te, np.degrees(ze), 'o', mfc='none', mec='tab:red', ms=8,
                label='step target (zT)')
    _mark_steps(ax, run.plans, t0, x_end)
    raw = (metrics.get('rms_deg') or {}).get(seg)
    seed = (metrics.get('rms_deg_seed_style') or {}).get(seg)
    ax.set_title(f'{_TITLES[seg]} angle: model vs mocap (RMS {fmt(raw)}°, '
                 f'seed-style {fmt(seed)}°)', fontsize=11)
    ax.set_xlabel('time (s)')
    ax.set_ylabel(f'{_TITLES[seg].lower()} angle from vertical (deg)')
    ax.set_xlim(t0, x_end)
    ax.grid(True, alpha=0.3)
    ax.margins(y=0.18)
    ax.legend(loc='center left', bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False)
    fig.tight_layout()
    return _save(fig, path)


def _joint_figure(run: RunData, metrics: Mapping[str, Any], t0: float, t1: float,
                  path: Path) -> Path:
    plant, mocap = run.plant.within(t0, t1), run.mocap.within(t0, t1)
    jm, jc = np.degrees(joint_angles(plant.angles)), np.degrees(joint_angles(mocap.angles))
    rms = metrics.get('joint_rms_deg') or {}
    fig = Figure(figsize=(10.0, 6.0))
    axes = fig.subplots(2, 2, sharex=True)
    for i, joint in enumerate(JOINTS):
        ax = axes[i // 2, i % 2]
        ax.plot(mocap.times_s, jc[:, i], '--', color=MOCAP, lw=1.4, label='mocap')
        ax.plot(plant.times_s, jm[:, i], '-', color=MODEL, lw=1.6, label='model')
        _mark_steps(ax, run.plans, t0, t1)
        ax.set_title(f'{JOINT_LABELS[joint]} flexion (RMS {fmt(rms.get(joint))}°)', fontsize=10)
        ax.set_ylabel('flexion (deg)')
        ax.grid(True, alpha=0.3)
        ax.margins(y=0.2)
        ax.set_xlim(t0, t1)
    for ax in axes[1]:
        ax.set_xlabel('time (s)')
    axes[0, 0].legend(loc='best', fontsize=8)
    fig.suptitle('Joint angles: hip = thigh - trunk, knee = thigh - shin, flexion positive')
    fig.tight_layout()
    return _save(fig, path)


def _instants(plans: Sequence[StepPlan], t0: float, t1: float, most: int = 7) -> list[float]:
    times = []
    for plan in plans:
        times += [plan.t_start_s, plan.t_start_s + 0.5 * plan.duration_s]
    times.append(t1)
    times = sorted({round(min(max(t, t0), t1), 9) for t in times})
    if len(times) > most:
        pick = np.linspace(0, len(times) - 1, most).round().astype(int)
        times = [times[i] for i in pick]
    return times


def _nearest(markers: Sequence[MarkerArrayRecord], t: float) -> MarkerArrayRecord:
    stamps = np.array([m.stamp_s for m in markers])
    return markers[int(np.argmin(np.abs(stamps - t)))]


def _marker_lines(rec: MarkerArrayRecord) -> list[NDArray[np.float64]]:
    """Each strip's (x, z) points as recorded (REP-103: x forward, z up), m."""
    return [s.points[:, [0, 2]] for s in rec.strips if len(s.points)]


def _draw(ax: Axes, lines: Sequence[NDArray[np.float64]], colour: str, style: str,
          width: float, label: str, alphas: Sequence[float] | None = None) -> None:
    for i, pts in enumerate(lines):
        alpha = 1.0 if alphas is None else alphas[i]
        ax.plot(pts[:, 0], pts[:, 1], style, color=colour, lw=width, alpha=alpha,
                label=label if i == 0 else None)


def _stick_figure(run: RunData, t0: float, t1: float, path: Path) -> Path:
    instants = _instants(run.plans, t0, t1)
    with_markers = bool(run.plant_markers) and bool(run.mocap_markers)
    height = (run.subject or {}).get('height_m', 1.75)
    rows = 2 if with_markers else 1
    fig = Figure(figsize=(2.0 * len(instants) + 0.8, 3.6 * rows + 0.4))
    axes = np.asarray(fig.subplots(rows, len(instants), squeeze=False))
    alphas = [1.0, 1.0, 0.4]  # trunk, right leg, left leg (paler)
    for col, t in enumerate(instants):
        step = next((p for p in reversed(run.plans) if p.t_start_s <= t + 1e-9), None)
        ax = axes[0, col]
        _draw(ax, list(stick_points(run.mocap.angles_at(t), height).values()), MOCAP, '--',
              1.6, 'mocap', alphas)
        _draw(ax, list(stick_points(run.plant.angles_at(t), height).values()), MODEL, '-',
              2.2, 'model', alphas)
        ax.set_title(f't = {t:.2f} s' + (f'\n{step.stance.label} stance' if step else ''),
                     fontsize=9)
        ax.set_aspect('equal', adjustable='datalim')
        ax.grid(True, alpha=0.25)
        ax.tick_params(labelsize=7)
        if with_markers:
            ax = axes[1, col]
            _draw(ax, _marker_lines(_nearest(run.mocap_markers, t)), MOCAP, '--', 1.4, 'mocap')
            _draw(ax, _marker_lines(_nearest(run.plant_markers, t)), MODEL, '-', 2.0, 'model')
            ax.set_aspect('equal', adjustable='datalim')
            ax.grid(True, alpha=0.25)
            ax.tick_params(labelsize=7)
    axes[0, 0].set_ylabel('posture: hip at 0 (m)')
    axes[0, 0].legend(loc='lower left', fontsize=7)
    if with_markers:
        axes[1, 0].set_ylabel('markers: world x, z (m)')
    fig.suptitle('Stick figures: model (blue) vs mocap (black dashed)\n'
                 + ('top: ' if with_markers else '')
                 + 'posture from the segment angles, hips together, left leg paler'
                 + ('; bottom: /plant/markers and /mocap/markers as recorded'
                    if with_markers else ''), fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _solve_figure(run: RunData, metrics: Mapping[str, Any], t0: float, t1: float,
                  path: Path) -> Path:
    d = run.diagnostics
    t = d[:, MPC_DIAGNOSTICS.index('stamp')]
    ms = d[:, MPC_DIAGNOSTICS.index('solve_ms')]
    status = d[:, MPC_DIAGNOSTICS.index('status')]
    mpc = metrics.get('mpc') or {}
    fig = Figure(figsize=(8.0, 4.0))
    ax = fig.add_subplot()
    ax.plot(t, ms, '.-', color=MODEL, lw=0.8, ms=3, label='solve time')
    for code, colour, name in ((SolveStatus.FAILED, 'tab:red', 'failed'),
                               (SolveStatus.LATE, 'tab:orange', 'late')):
        sel = status == code
        if np.any(sel):
            ax.plot(t[sel], ms[sel], 'x', color=colour, ms=8, mew=2,
                    label=f'{name} ({int(np.count_nonzero(sel))})')
    rate = run.rate_hz
    if rate:
        ax.axhline(1000.0 / rate, color='tab:red', ls='--', lw=1.2,
                   label=f'control period {1000.0 / rate:.3g} ms ({rate:.4g} Hz)')
    _mark_steps(ax, run.plans, min(t0, float(t.min())), max(t1, float(t.max())), top=False)
    finite = ms[np.isfinite(ms)]
    top = max([float(finite.max()) if finite.size else 1.0] + ([1000.0 / rate] if rate else []))
    ax.set_ylim(0.0, 1.4 * top)  # room for the legend above the period line
    ax.set_title(f'MPC solve time per control step (p50 {fmt(mpc.get("solve_ms_p50"))} ms, '
                 f'p99 {fmt(mpc.get("solve_ms_p99"))} ms, {mpc.get("failures", 0)} failures)',
                 fontsize=10)
    ax.set_xlabel('time (s)')
    ax.set_ylabel('wall time (ms)')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _torque_figure(run: RunData, t0: float, t1: float, path: Path) -> Path:
    t, tau = run.torque_times_s, run.torques
    fig = Figure(figsize=(10.0, 7.0))
    axes = fig.subplots(3, 2, sharex=True)
    for i, name in enumerate(TORQUES):
        side, joint = name.split('_')
        ax = axes[('hip', 'knee', 'ankle').index(joint), 0 if side == 'right' else 1]
        ax.plot(t, tau[:, i], '-', color=MODEL, lw=1.3)
        ax.axhline(0.0, color='0.6', lw=0.6)
        _mark_steps(ax, run.plans, t0, t1)
        ax.set_title(f'{side} {joint}', fontsize=10)
        ax.set_ylabel('torque (N·m)')
        ax.grid(True, alpha=0.3)
        ax.margins(y=0.2)
        ax.set_xlim(min(t0, float(t.min())), max(t1, float(t.max())))
    for ax in axes[2]:
        ax.set_xlabel('time (s)')
    fig.suptitle('Joint torques commanded by the MPC (/mpc/torque_command)')
    fig.tight_layout()
    return _save(fig, path)


def write_figures(run: RunData, metrics: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Write the run's PNG figures into ``out_dir`` (created); see the module docstring.

    Args:
        run: the recorded run.
        metrics: ``compute_metrics(run)`` (for the numbers in the titles).
        out_dir: the figures directory (``DIR/figures``).

    Returns:
        The written files, in ``FIGURE_NAMES`` order; figures without data are skipped
        (no diagnostics: no solve-time figure; no torques: no torque figure).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0, t1 = run.window()
    paths = [_angle_figure(run, metrics, seg, t0, t1, out / f'angle_{seg}.png')
             for seg in SEGMENTS]
    paths.append(_joint_figure(run, metrics, t0, t1, out / 'joint_angles.png'))
    paths.append(_stick_figure(run, t0, t1, out / 'stick_figures.png'))
    if run.diagnostics.shape[0]:
        paths.append(_solve_figure(run, metrics, t0, t1, out / 'mpc_solve_time.png'))
    if run.torques.shape[0]:
        paths.append(_torque_figure(run, t0, t1, out / 'torques.png'))
    return paths
