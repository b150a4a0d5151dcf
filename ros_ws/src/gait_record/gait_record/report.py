"""The one-page run report (``DIR/report.md``) and the one call that writes everything.

``write_analysis(run, out_dir)`` is what ``gait-sim run`` and ``gait-sim compare`` both call:
``metrics.json``, ``figures/*.png`` and ``report.md`` in ``out_dir``, all computed from the
same ``RunData`` (read from the bag), so both verbs give identical numbers.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from gait_contract.joints import SEGMENTS
from gait_record.figures import write_figures
from gait_record.metrics import (
    JOINT_LABELS,
    JOINTS,
    SEED_DEGREE,
    SEED_PUBLISHED_RMS_DEG,
    compute_metrics,
    endpoint_max_deg,
    fmt,
    write_metrics,
)
from gait_record.run_data import RunData

__all__ = ['Analysis', 'render_report', 'write_analysis', 'write_report']

_SEG_ROW = dict(zip(SEGMENTS, ('trunk', 'right thigh (seed: "right hip")',
                               'left thigh (seed: "left hip")', 'right shin', 'left shin'),
                    strict=True))


class Analysis(NamedTuple):
    """What ``write_analysis`` wrote."""

    metrics: dict[str, Any]
    metrics_path: Path
    figures: list[Path]
    report_path: Path


def _pub(value: float | None) -> str:
    """A published value as the seed prints it."""
    return '-' if value is None else f'{value:g}'


def _timing_text(timing: Mapping[str, Any]) -> str:
    if not timing.get('timing'):
        return '-'
    return (f'{timing["timing"]} (run {timing.get("state") or "-"}, '
            f'{timing.get("held_commands", "-")} commands held, '
            f'{timing.get("late_commands", "-")} late)')


def _settings_rows(run: RunData, metrics: Mapping[str, Any]) -> list[tuple[str, str]]:
    subject = metrics.get('subject') or {}
    mpc = metrics.get('mpc') or {}
    md = run.metadata
    rate = mpc.get('rate_hz')
    return [
        ('bag', f'`{run.source}`' if run.source else '(in memory)'),
        ('mode', str(metrics.get('mode') or '-')),
        ('phases', str(metrics.get('phases') or '-')),
        ('timing', _timing_text(metrics.get('timing') or {})),
        ('motion capture', f'`{metrics.get("mocap")}`' if metrics.get('mocap') else '-'),
        ('subject', f'{fmt(subject.get("mass_kg"), 1)} kg, {fmt(subject.get("height_m"), 3)} m'
         if subject else '-'),
        ('parameter set', md.get('parameter_set', '-')),
        ('control rate', f'{rate:g} Hz (period {1000.0 / rate:.4g} ms)'
         if rate else '-'),
        ('steps simulated', str(len(metrics.get('steps') or []))),
        ('compared window', '{:.3f} to {:.3f} s'.format(*run.window())),
        ('real-time factor', fmt(metrics.get('realtime_factor'))),
        ('software version', md.get('software_version', '-')),
    ]


def render_report(run: RunData, metrics: Mapping[str, Any], figures: Sequence[Path],
                  out_dir: str | Path) -> str:
    """The Markdown text of ``report.md``; figure links relative to ``out_dir``."""
    out = Path(out_dir)
    lines = ['# Gait simulation report', '']
    lines += ['## Subject and settings', '', '| | |', '|---|---|']
    lines += [f'| {k} | {v} |' for k, v in _settings_rows(run, metrics)]

    rms, seed = metrics.get('rms_deg') or {}, metrics.get('rms_deg_seed_style') or {}
    ends = endpoint_max_deg(metrics)
    pub1, pub2 = SEED_PUBLISHED_RMS_DEG['model 1'], SEED_PUBLISHED_RMS_DEG['model 2']
    lines += ['', '## Model versus motion capture (degrees)', '',
              '| segment | RMS raw | RMS seed-style | end-point max \\|error\\| '
              '| seed model 1 | seed model 2 |',
              '|---|---:|---:|---:|---:|---:|']
    for seg in SEGMENTS:
        lines.append(f'| {_SEG_ROW[seg]} | {fmt(rms.get(seg))} | {fmt(seed.get(seg))} | '
                     f'{fmt(ends.get(seg))} | {_pub(pub1.get(seg))} | {_pub(pub2.get(seg))} |')
    lines += ['', f'*RMS raw*: over the compared window, mocap linearly interpolated to the '
              f'model stamps, no smoothing. *Seed-style*: the seed\'s Appendix A method '
              f'(degree-{SEED_DEGREE} polynomial fit of the model output, evaluated at the mocap '
              'stamps); the seed\'s published values (section 6.2, two steps of its own Vicon '
              'trial, no trunk value) were computed this way, so compare them with that column. '
              '*End-point*: model minus the step\'s target posture at each step end.']
    jr = metrics.get('joint_rms_deg') or {}
    lines += ['', '| joint (flexion) | ' + ' | '.join(JOINT_LABELS[j] for j in JOINTS) + ' |',
              '|---|' + '---:|' * len(JOINTS),
              '| RMS raw | ' + ' | '.join(fmt(jr.get(j)) for j in JOINTS) + ' |',
              '', 'Hip flexion = thigh - trunk angle, knee flexion = thigh - shin angle, '
              'flexion positive, for model and mocap alike.']

    steps = metrics.get('steps') or []
    if steps:
        lines += ['', '### End-point error per step (model - target, degrees)', '',
                  '| step | stance | start (s) | duration (s) | '
                  + ' | '.join(_SEG_ROW[s].split(' (')[0] for s in SEGMENTS) + ' |',
                  '|---:|---|---:|---:|' + '---:|' * len(SEGMENTS)]
        for st in steps:
            err = st.get('endpoint_error_deg') or {}
            lines.append(f'| {st["index"]} | {st["stance"]} | {st["t_start"]:.3f} | '
                         f'{st["duration"]:.3f} | '
                         + ' | '.join(fmt(err.get(s)) for s in SEGMENTS) + ' |')

    lab = metrics.get('gait_lab') or {}
    if lab.get('swing_knee') or lab.get('rom_deg'):
        lines += ['', '### Gait-lab measures (degrees; model beside capture)', '',
                  '| step | swing leg | peak knee flexion model | capture | difference | '
                  'at (fraction of the step) model | capture |',
                  '|---:|---|---:|---:|---:|---:|---:|']
        for k in lab.get('swing_knee') or []:
            lines.append(f'| {k["index"]} | {k["swing"]} | {fmt(k["model_peak_deg"], 1)} | '
                         f'{fmt(k["capture_peak_deg"], 1)} | {fmt(k["peak_error_deg"], 1)} | '
                         f'{fmt(k["model_peak_at"])} | {fmt(k["capture_peak_at"])} |')
        lines += ['', '| range of motion | model | capture |', '|---|---:|---:|']
        for joint, r in (lab.get('rom_deg') or {}).items():
            lines.append(f'| {joint.replace("_", " ")} flexion | {fmt(r.get("model"), 1)} | '
                         f'{fmt(r.get("capture"), 1)} |')

    mpc = metrics.get('mpc') or {}
    rate = mpc.get('rate_hz')
    lines += ['', '## Solver', '',
              f'{mpc.get("solves", 0)} solves, {mpc.get("failures", 0)} failures, '
              f'{mpc.get("deadline_misses", 0)} deadline misses. Solve time p50 '
              f'{fmt(mpc.get("solve_ms_p50"))} ms, p99 {fmt(mpc.get("solve_ms_p99"))} ms, max '
              f'{fmt(mpc.get("solve_ms_max"))} ms'
              + (f' against a control period of {1000.0 / rate:.4g} ms.' if rate else '.')]
    p99 = mpc.get('solve_ms_p99')
    if rate and p99 is not None:
        verdict = 'within' if p99 <= 1000.0 / rate else '**over**'
        lines.append(f'The p99 solve time is {verdict} the control period.')

    if figures:
        lines += ['', '## Figures', '']
        for fig in figures:
            rel = Path(os.path.relpath(fig, out)).as_posix()
            lines += [f'![{fig.stem}]({rel})', '']
    config = run.config
    if config:
        lines += ['', '<details><summary>All node parameters of the run</summary>', '',
                  '```json', json.dumps(config, sort_keys=True, indent=2), '```', '',
                  '</details>']
    return '\n'.join(lines).rstrip() + '\n'


def write_report(run: RunData, metrics: Mapping[str, Any], figures: Sequence[Path],
                 out_dir: str | Path) -> Path:
    """Write ``out_dir/report.md`` (see ``render_report``); returns its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / 'report.md'
    path.write_text(render_report(run, metrics, figures, out), encoding='utf-8')
    return path


def write_analysis(run: RunData, out_dir: str | Path) -> Analysis:
    """Compute the metrics and write ``metrics.json``, ``figures/*.png`` and ``report.md``.

    Args:
        run: the run, normally ``load_run(bag_dir)`` so the numbers come from the bag.
        out_dir: output directory (created).
    """
    out = Path(out_dir)
    metrics = compute_metrics(run)
    metrics_path = write_metrics(metrics, out / 'metrics.json')
    figures = write_figures(run, metrics, out / 'figures')
    report = write_report(run, metrics, figures, out)
    return Analysis(metrics, metrics_path, figures, report)
