"""``gait-sim run``: the node graph offline; writes DIR/bag/, DIR/metrics.json, figures, report."""

from __future__ import annotations

import argparse
from pathlib import Path

from gait_contract.schedule import PHASES
from gait_contract.timing import TIMINGS
from gait_sim.cli._types import existing_file, positive_float, positive_int

DESCRIPTION = 'run the node graph offline and write bag, metrics, figures'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``gait-sim run`` (DESIGN section 10)."""
    parser.add_argument('--mocap', type=existing_file, metavar='FILE',
                        help='motion capture (BVH or C3D); default: the bundled default gait')
    parser.add_argument('--mass', type=positive_float, metavar='KG', help='body mass (kg)')
    parser.add_argument('--height', type=positive_float, metavar='M', help='body height (m)')
    parser.add_argument('--steps', type=positive_int, metavar='N', help='number of steps')
    parser.add_argument('--mode', choices=('predictive', 'tracking'), default='predictive',
                        help='predictive: each step sees only its boundary postures, duration '
                             'and anthropometrics (default); tracking: follows the mocap frames')
    parser.add_argument('--phases', metavar='{' + ','.join(PHASES) + '}',
                        help='double-support: each step starts in double support (both feet '
                             'loaded) until toe off; seed: single support only, the seed\'s '
                             'model; default: the configuration\'s (double-support; seed in '
                             'tracking mode)')
    parser.add_argument('--timing', metavar='{' + ','.join(TIMINGS) + '}',
                        help='lockstep: the plant waits for each tick\'s command (the '
                             'deterministic simulation, as `ros2 launch` by default); realtime: '
                             'the MPC solves for the next tick from a one-period prediction, as '
                             'a real-time deployment must; default: the configuration\'s '
                             '(lockstep)')
    parser.add_argument('--config', type=existing_file, metavar='YAML',
                        help='ROS 2 parameter file (the one the launch file uses)')
    parser.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                        help='one node parameter, as a batch grid key: <node>.<param> or '
                             '*.<param> (every node that declares it), the value as YAML '
                             '(mpc.mpc.knots=16, \'*.model.heel_rocker_pitch_deg=10.0\'); '
                             'repeatable; wins over --config')
    parser.add_argument('--out', type=Path, required=True, metavar='DIR',
                        help='output directory (DIR/bag must not exist)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    live = parser.add_argument_group('live view (Foxglove WebSocket, no ROS needed)')
    live.add_argument('--live', action='store_true',
                      help='pace to real time and serve every topic to Foxglove while recording')
    live.add_argument('--host', default='127.0.0.1', help='address to serve on (loopback)')
    live.add_argument('--port', type=int, default=8765, help='WebSocket port (default 8765)')
    live.add_argument('--rate', type=positive_float, default=None, metavar='X',
                      help='pacing speed-up, simulated s per wall s (with --live; default 1)')


EXIT_FAILED = 3
"""Exit code of a run whose MPC failed on most control steps (``metrics.json`` ``failed``)."""
EXIT_FELL = 4
"""Exit code of a run whose walk fell (``metrics.json`` ``fell``)."""


def main(args: argparse.Namespace) -> int:
    """Run, print the summary table.

    Returns 0 for a walk that finished (``ok``, or ``degraded`` with a warning line),
    ``EXIT_FELL`` (4) when it fell, ``EXIT_FAILED`` (3) when the MPC failed on most control
    steps, 130 when interrupted.
    """
    import sys

    from gait_contract.errors import GaitInputError
    from gait_record.metrics import status_warning, summarise_metrics
    from gait_sim.batch import RUN_KEYS, parse_settings
    from gait_sim.pipeline import RunRequest, run_pipeline

    setting = parse_settings(args.set)
    run_level = [key for key in setting.as_dict() if key in RUN_KEYS]
    if run_level:
        raise GaitInputError(f'--set {run_level[0]}: a run option, not a node parameter; use '
                             f'--{run_level[0].split("_")[0]}')
    if args.rate is not None and not args.live:
        raise GaitInputError('--rate paces the clock for --live only; add --live or drop --rate')
    req = RunRequest(out_dir=args.out, mocap=args.mocap, mass_kg=args.mass,
                     height_m=args.height, steps=args.steps, mode=args.mode,
                     phases=args.phases, timing=args.timing, config=args.config,
                     paced=args.live, rate=args.rate or 1.0)
    req = setting.apply(req)   # (node overrides: they win over --config)
    if args.live:
        from gait_sim.live import LiveServer

        with LiveServer(args.host, args.port) as live:
            print(f'gait-sim: serving Foxglove WebSocket on {live.url}')
            outcome = run_pipeline(req, progress=not args.no_progress, on_runtime=live.attach)
    else:
        outcome = run_pipeline(req, progress=not args.no_progress)
    if outcome.interrupted:
        return 130
    print(summarise_metrics(outcome.metrics))
    print(f'wrote {outcome.bag_dir}/, {outcome.out_dir / "metrics.json"}, '
          f'{len(outcome.figures)} figures, {outcome.report}')
    warning = status_warning(outcome.metrics)
    if warning is not None:
        print(f'gait-sim: {warning}', file=sys.stderr)
    return {'fell': EXIT_FELL, 'failed': EXIT_FAILED}.get(outcome.metrics.get('status'), 0)
