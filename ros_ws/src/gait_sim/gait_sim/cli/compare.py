"""``gait-sim compare BAG [BAG ...] [--out DIR]``: metrics, figures and report from bags.

One bag: ``metrics.json``, ``figures/*.png`` and ``report.md`` in DIR (default: beside the
bag, ``BAG/../compare/`` for a bag named ``bag`` as ``gait-sim run`` writes it, else
``BAG/../<name>_compare/``), and a summary table on stdout. Several bags: the same per bag
(in ``DIR/<label>/`` with ``--out``), then one table with a row per bag plus the mean and the
sample standard deviation across bags, also written as ``summary.md`` and ``summary.csv`` in
DIR (default: ``compare/`` in the bags' common parent directory). Every bag is read before
anything is written; a bad bag is a one-line error (exit 2).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gait_contract.joints import SEGMENTS
from gait_record.metrics import (
    JOINT_LABELS,
    JOINTS,
    SEGMENT_LABELS,
    endpoint_max_deg,
    fmt,
    summarise_metrics,
)
from gait_record.report import write_analysis
from gait_record.run_data import RunData, load_run, resolve_bag_dir
from gait_sim.cli._types import output_dir

__all__ = [
    'DESCRIPTION',
    'SUMMARY_COLUMNS',
    'add_arguments',
    'main',
    'summarise_many',
    'summary_csv',
    'summary_rows',
    'summarise_metrics',
]

DESCRIPTION = 'recompute metrics, figures and a report from recorded bags'

SUMMARY_COLUMNS: tuple[tuple[str, str, str], ...] = (
    tuple((f'rms_deg.{s}', 'RMS raw', SEGMENT_LABELS[s]) for s in SEGMENTS)
    + tuple((f'rms_deg_seed_style.{s}', 'RMS seed', SEGMENT_LABELS[s]) for s in SEGMENTS)
    + tuple((f'joint_rms_deg.{j}', 'joint RMS', JOINT_LABELS[j]) for j in JOINTS)
    + (('endpoint_max_deg', 'end-point', 'max'), ('solve_ms_p50', 'solve', 'p50 ms'),
       ('solve_ms_p99', 'solve', 'p99 ms'), ('failures', 'MPC', 'failures'))
)
"""``(CSV column, group, header)`` of the multi-bag summary (degrees, ms, a count). The
terminal table leaves out the joint-RMS group (it stays in summary.md and summary.csv)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``gait-sim compare``."""
    parser.add_argument(
        'bags', nargs='+', metavar='BAG',
        help='rosbag2 bag directory (metadata.yaml + .mcap), or a run directory holding bag/')
    parser.add_argument(
        '--out', type=output_dir, metavar='DIR', default=None,
        help='output directory (default: beside the bag; several bags: DIR/<label>/ per bag'
             ' and summary.md, summary.csv in DIR)')


def _run_dir(bag: Path) -> Path:
    """The run directory a bag stands for: ``DIR`` for ``DIR/bag``, else the bag itself."""
    return bag.parent if bag.name == 'bag' else bag


def _default_out(bag: Path) -> Path:
    return bag.parent / ('compare' if bag.name == 'bag' else f'{bag.name}_compare')


def _labels(bags: Sequence[Path]) -> list[str]:
    """Short unique row labels: the run directories relative to their common parent."""
    runs = [_run_dir(b).resolve() for b in bags]
    if len(runs) == 1:
        return [runs[0].name]
    common = Path(os.path.commonpath(runs))
    labels = [r.relative_to(common).as_posix() if r != common else r.name for r in runs]
    seen: dict[str, int] = {}
    out = []
    for label in labels:
        seen[label] = seen.get(label, 0) + 1
        out.append(label if seen[label] == 1 else f'{label}#{seen[label]}')
    return out


def _value(metrics: Mapping[str, Any], key: str) -> float | None:
    if key == 'endpoint_max_deg':
        vals = [v for v in endpoint_max_deg(metrics).values() if v is not None]
        return max(vals) if vals else None
    if key in ('solve_ms_p50', 'solve_ms_p99', 'failures'):
        v = (metrics.get('mpc') or {}).get(key)
    else:
        group, name = key.split('.')
        v = (metrics.get(group) or {}).get(name)
    return None if v is None else float(v)


def _mean_std(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return None, None
    mean = math.fsum(vals) / len(vals)
    if len(vals) < 2:
        return mean, None
    var = math.fsum((v - mean) ** 2 for v in vals) / (len(vals) - 1)
    return mean, math.sqrt(var)


def summary_rows(labels: Sequence[str], metrics: Sequence[Mapping[str, Any]],
                 ) -> list[tuple[str, list[float | None]]]:
    """Rows ``(label, values in SUMMARY_COLUMNS order)``: one per bag, then mean and std.

    The spread is the sample standard deviation (ddof 1) over the bags that have the value.
    """
    rows = [(label, [_value(m, key) for key, _, _ in SUMMARY_COLUMNS])
            for label, m in zip(labels, metrics, strict=True)]
    columns = list(zip(*(values for _, values in rows), strict=True))
    stats = [_mean_std(col) for col in columns]
    return rows + [('mean', [s[0] for s in stats]), ('std', [s[1] for s in stats])]


def summarise_many(labels: Sequence[str], metrics: Sequence[Mapping[str, Any]],
                   markdown: bool = False) -> str:
    """The multi-bag table (degrees, ms): aligned text, or Markdown with ``markdown``.

    The text table has a group header row and omits the joint-RMS columns to stay narrow.
    """
    rows = summary_rows(labels, metrics)
    keep = [i for i, c in enumerate(SUMMARY_COLUMNS) if markdown or c[1] != 'joint RMS']
    if markdown:
        head = ['bag'] + [f'{SUMMARY_COLUMNS[i][1]} {SUMMARY_COLUMNS[i][2]}' for i in keep]
        lines = ['| ' + ' | '.join(head) + ' |', '|---|' + '---:|' * len(keep)]
        lines += ['| ' + ' | '.join([label] + [fmt(values[i]) for i in keep]) + ' |'
                  for label, values in rows]
        return '\n'.join(lines)
    groups = [''] + [SUMMARY_COLUMNS[i][1] for i in keep]
    head = ['bag'] + [SUMMARY_COLUMNS[i][2] for i in keep]
    body = [[label] + [fmt(values[i]) for i in keep] for label, values in rows]
    widths = [max(len(r[j]) for r in [head, *body]) for j in range(len(head))]
    # the group name is printed once, above its first column
    group_row = [g if j == 0 or g != groups[j - 1] else '' for j, g in enumerate(groups)]

    def line(cells: Sequence[str], align_right: bool = True) -> str:
        out = [cells[0].ljust(widths[0])]
        out += [c.rjust(w) if align_right else c.ljust(w)
                for c, w in zip(cells[1:], widths[1:], strict=True)]
        return '  '.join(out).rstrip()

    return '\n'.join([line(group_row, align_right=False)] + [line(r) for r in [head, *body]])


def summary_csv(labels: Sequence[str], metrics: Sequence[Mapping[str, Any]]) -> str:
    """The multi-bag table as CSV, full-precision values, empty cells for missing ones."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator='\n')
    writer.writerow(['bag'] + [key for key, _, _ in SUMMARY_COLUMNS])
    for label, values in summary_rows(labels, metrics):
        writer.writerow([label] + ['' if v is None else repr(v) for v in values])
    return buf.getvalue()


def main(args: argparse.Namespace) -> int:
    """Compare each bag with its motion capture; print the summary. Returns 0."""
    bags = [resolve_bag_dir(b) for b in args.bags]
    runs: list[RunData] = [load_run(b) for b in bags]  # every bag checked before writing
    labels = _labels(bags)
    several = len(bags) > 1
    out: Path | None = args.out
    results = []
    for bag, label, run in zip(bags, labels, runs, strict=True):
        if out is None:
            target = _default_out(bag)
        else:
            target = out / label if several else out
        analysis = write_analysis(run, target)
        results.append(analysis.metrics)
        print(f'{label}: wrote {analysis.metrics_path}, {analysis.report_path} and '
              f'{len(analysis.figures)} figures in {analysis.metrics_path.parent / "figures"}')
    if not several:
        print(summarise_metrics(results[0]))
        return 0
    summary_dir = out if out is not None else (
        Path(os.path.commonpath([b.resolve().parent for b in bags])) / 'compare')
    summary_dir.mkdir(parents=True, exist_ok=True)
    table = summarise_many(labels, results)
    (summary_dir / 'summary.md').write_text(
        '# Comparison of runs\n\nDegrees (RMS over the compared window; "seed" = seed-style '
        'degree-15 fit; "end max" = largest end-point error), solve times in ms; mean and '
        'sample standard deviation across bags.\n\n'
        + summarise_many(labels, results, markdown=True) + '\n', encoding='utf-8')
    (summary_dir / 'summary.csv').write_text(summary_csv(labels, results), encoding='utf-8')
    print(table)
    print(f'wrote {summary_dir / "summary.md"} and {summary_dir / "summary.csv"}')
    return 0
