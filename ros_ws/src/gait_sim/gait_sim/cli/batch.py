"""``gait-sim batch``: every trial x every grid setting as an independent run, one table."""

from __future__ import annotations

import argparse

from gait_sim.cli._types import existing_file, output_dir, positive_float, positive_int

DESCRIPTION = 'run trials x a settings grid (local processes or Dask); tables and summary'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``gait-sim batch``."""
    from gait_sim.batch import METRIC_COLUMNS  # light: no numpy, CasADi or Dask

    parser.add_argument('mocap', nargs='*', metavar='MOCAP',
                        help='motion-capture files or globs (quote them); "default" = the '
                             'bundled default gait')
    parser.add_argument('--list', type=existing_file, metavar='FILE', dest='list_file',
                        help='file with one MOCAP entry per line (relative to its folder)')
    parser.add_argument('--grid', type=existing_file, metavar='YAML',
                        help='settings grid: "<node>.<param>", "*.<param>", mode, steps, '
                             'mass_kg or height_m, each with a list of values; default: one '
                             'setting (the base)')
    parser.add_argument('--out', type=output_dir, required=True, metavar='DIR',
                        help='batch folder (re-running it skips complete runs)')
    parser.add_argument('--config', type=existing_file, metavar='YAML',
                        help='ROS 2 parameter file applied to every run (grid values win)')
    parser.add_argument('--steps', type=positive_int, metavar='N',
                        help='steps per run unless the grid sets steps')
    parser.add_argument('--mode', choices=('predictive', 'tracking'), default='predictive',
                        help='mode of every run unless the grid sets mode (default predictive)')
    ex = parser.add_mutually_exclusive_group()
    ex.add_argument('--workers', type=positive_int, default=1, metavar='N',
                    help='local worker processes (default 1)')
    ex.add_argument('--scheduler', metavar='tcp://HOST:PORT',
                    help='run on an existing Dask distributed scheduler (shared file system)')
    ex.add_argument('--local-cluster', type=positive_int, metavar='N',
                    help='start a Dask LocalCluster of N single-threaded worker processes')
    parser.add_argument('--metric', default='rms_mean', choices=METRIC_COLUMNS, metavar='NAME',
                        help='column that picks the best setting, lowest mean (default '
                             f'rms_mean: mean raw RMS of the four leg segments); one of '
                             f'{", ".join(METRIC_COLUMNS)}')
    parser.add_argument('--knee-band', type=positive_float, metavar='DEG',
                        help='choose (best, --loso, --lopo) among the settings with the fewest '
                             'runs whose swing knee peaks more than DEG off the capture\'s, '
                             'then by --metric (e.g. 10); default: by --metric alone')
    parser.add_argument('--loso', action='store_true',
                        help='leave one subject out: per subject, the setting best on the '
                             'others (by --metric) scored on that subject; DIR/loso.md')
    parser.add_argument('--lopo', action='store_true',
                        help='leave one pace out: the same per walking pace (fast, normal, '
                             'slow: mean step time below 0.50 s, 0.50-0.65 s, from 0.65 s on); '
                             'DIR/lopo.md')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')


def main(args: argparse.Namespace) -> int:
    """Validate everything, run the batch, print where the tables are.

    Returns 0 when every run succeeded, 1 when some failed (see the tables), 130 when
    interrupted (``main`` handles the ``KeyboardInterrupt``).
    """
    from gait_sim.batch import load_grid, parse_grid, resolve_trials, run_batch
    from gait_sim.pipeline import RunRequest

    trials = resolve_trials(args.mocap, args.list_file)
    grid = load_grid(args.grid) if args.grid is not None else parse_grid(None)
    base = RunRequest(out_dir=args.out, config=args.config, steps=args.steps, mode=args.mode)
    if args.scheduler is not None or args.local_cluster is not None:
        executor, workers = 'dask', args.local_cluster or 1
    else:
        executor, workers = 'processes', args.workers
    result = run_batch(trials, grid, args.out, base=base, executor=executor, workers=workers,
                       scheduler=args.scheduler, metric=args.metric,
                       progress=not args.no_progress, knee_band_deg=args.knee_band)
    resumed = len(result.tasks) - result.executed
    print(f'{len(result.tasks)} runs ({len(trials)} trials x {len(grid.settings())} settings): '
          f'{len(result.tasks) - result.failed} ok, {result.failed} failed, {resumed} complete '
          f'from before; {result.wall_s:.1f} s')
    for task, rec in zip(result.tasks, result.records, strict=True):
        if rec.status != 'ok':
            print(f'  failed {task.run_id}: {rec.error}')
    if result.best is not None:
        band = '' if args.knee_band is None else (
            f' ({result.best.out_of_band} runs out of the {args.knee_band:g}° knee band)')
        print(f'best setting by {result.metric}: {result.best.label} = '
              f'{result.best.mean[result.metric]:.3f}{band}')
    print(f'wrote {result.results_csv}, {result.results_md}, {result.summary_md}'
          + (f', {result.plot}' if result.plot else ''))
    if args.loso or args.lopo:
        from gait_sim.batch import RMS_COLUMNS
        from gait_sim.validation import (
            KNEE_COLUMN,
            leave_one_pace_out,
            leave_one_subject_out,
            loso_markdown,
        )

        columns = [*RMS_COLUMNS, 'rms_mean', KNEE_COLUMN]
        if args.metric not in columns:
            columns.insert(len(RMS_COLUMNS) + 1, args.metric)
        in_sample = result.best.mean if result.best is not None else None
        for wanted, group, fn, name, title in (
                (args.loso, 'subject', leave_one_subject_out, 'loso.md', 'Leave one subject out'),
                (args.lopo, 'pace', leave_one_pace_out, 'lopo.md', 'Leave one pace out')):
            if not wanted:
                continue
            text = loso_markdown(fn(result.rows, grid.keys, result.metric, args.knee_band),
                                 columns, result.metric, in_sample, group=group,
                                 knee_band_deg=args.knee_band)
            path = result.out_dir / name
            path.write_text(f'# {title}\n\n' + text, encoding='utf-8')
            print(text, end='')
            print(f'wrote {path}')
    return 0 if result.failed == 0 else 1
