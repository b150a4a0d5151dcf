"""``make ros-check``: the real ROS 2 graph against ``gait-sim run``, on the same trials.

Needs a sourced ROS 2 Jazzy (``/opt/ros/jazzy/setup.bash``, the Jazzy image of ``docker/``,
or a source build) with the project's Python dependencies. Never part of ``make test`` or CI.

For each trial and timing it runs ``gait-sim run`` (the in-process runtime) and
``ros2 launch gait_bringup gait.launch.py`` (five processes over DDS) on a ``colcon build`` of
``ros_ws`` made in a temporary folder, checks that the launch ends by itself with exit code 0,
and compares the two bags' ``/plant/segment_angles``: number of samples, largest difference
at any common stamp, and both runs' raw RMS against the capture. ``--load N`` keeps N busy
processes running during the launches (the lockstep walk must not change).

Stage 1 (this module run by any Python 3): build, then re-run itself inside the built
environment (stage 2, ``--stage compare``), which imports the gait packages from the build.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PROG = 'gait-ros-check'
SHARED_TRIALS = ('cmu/02_01.bvh', 'cmu/07_01.bvh', 'cmu/08_03.bvh')
"""Default trials under ``../shared/data/mocap`` (three subjects)."""


def _fail(message: str) -> int:
    print(f'{PROG}: error: {message}', file=sys.stderr)
    return 2


def _default_src() -> Path | None:
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / 'gait_bringup' / 'launch').is_dir():
            return parent
    return Path('/ws/src') if Path('/ws/src/gait_bringup').is_dir() else None


def _default_trials(src: Path) -> list[str]:
    for root in (src.parent.parent / '..' / 'shared' / 'data' / 'mocap',
                 Path('/data')):
        if all((root / t).is_file() for t in SHARED_TRIALS):
            return [str((root / t).resolve()) for t in SHARED_TRIALS]
    return ['']   # the bundled default gait


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n\n')[0])
    p.add_argument('trials', nargs='*', help='BVH/C3D files (default: three shared CMU '
                   'trials if ../shared is there, else the bundled default gait)')
    p.add_argument('--timings', default='lockstep,realtime', help='comma-separated')
    p.add_argument('--phases', default='', help='seed or double-support (default: YAML)')
    p.add_argument('--config', type=Path, default=None,
                   help='ROS 2 parameter YAML for both runs (gait-sim run --config, the '
                        'launch\'s params_file), e.g. another control rate')
    p.add_argument('--repeat', type=int, default=1, help='launches per trial and timing')
    p.add_argument('--load', type=int, default=0, help='busy processes during launches')
    p.add_argument('--timeout', type=float, default=600.0, help='s per launch')
    p.add_argument('--src', type=Path, default=None, help='ros_ws/src (default: this tree)')
    p.add_argument('--keep', type=Path, default=None, help='work folder to keep')
    p.add_argument('--json', type=Path, default=None, help='also write the table as JSON')
    p.add_argument('--stage', default='build', choices=('build', 'compare'),
                   help=argparse.SUPPRESS)
    p.add_argument('--install', type=Path, default=None, help=argparse.SUPPRESS)
    return p


def main(argv: list[str] | None = None) -> int:
    """Build and re-run in the built environment (stage 1), or compare (stage 2)."""
    args = _parser().parse_args(argv)
    if args.stage == 'compare':
        return _compare(args)
    if shutil.which('ros2') is None or shutil.which('colcon') is None:
        return _fail('no ROS 2 environment: source /opt/ros/jazzy/setup.bash (ros2 and colcon '
                     'must be on PATH)')
    src = args.src or _default_src()
    if src is None or not (src / 'gait_bringup').is_dir():
        return _fail('no ros_ws/src found; give --src')
    work = args.keep or Path(tempfile.mkdtemp(prefix='gait-ros-check-'))
    work.mkdir(parents=True, exist_ok=True)
    print(f'{PROG}: colcon build of {src} in {work}', flush=True)
    build = subprocess.run(
        ['colcon', 'build', '--base-paths', str(src), '--build-base', str(work / 'build'),
         '--install-base', str(work / 'install'), '--merge-install', '--symlink-install'],
        cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, check=False)
    if build.returncode != 0:
        print(build.stdout[-3000:], file=sys.stderr)
        return _fail(f'colcon build failed (exit {build.returncode})')
    trials = args.trials or _default_trials(src)
    if args.config is not None:
        trials = [*trials, '--config', str(args.config.resolve())]
    rest = [*trials, '--timings', args.timings, '--phases', args.phases, '--repeat',
            str(args.repeat), '--load', str(args.load), '--timeout', str(args.timeout),
            '--stage', 'compare', '--install', str(work / 'install'), '--keep', str(work)]
    if args.json:
        rest += ['--json', str(args.json.resolve())]
    script = (f'set +u; source {shlex.quote(str(work / "install" / "setup.bash"))} && '
              f'exec python3 -m gait_sim.ros_check {shlex.join(rest)}')
    return subprocess.run(['bash', '-c', script], check=False).returncode


def _busy() -> None:   # pragma: no cover - a load generator
    while True:
        pass


def _launch(trial: str, timing: str, phases: str, out: Path, timeout: float,
            config: Path | None = None) -> tuple[int, float]:
    """``ros2 launch`` of the graph; ``(exit code, wall s)``; a hung launch gets SIGINT."""
    cmd = ['ros2', 'launch', 'gait_bringup', 'gait.launch.py', f'output_dir:={out}',
           f'timing:={timing}']
    if config is not None:
        cmd.append(f'params_file:={config}')
    if trial:
        cmd.append(f'mocap_file:={trial}')
    if phases:
        cmd.append(f'phases:={phases}')
    log = (out.parent / f'{out.name}.log').open('w')
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        code = proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 2)
        try:
            code = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            code = proc.wait()
        code = code if code else -1
    log.close()
    return code, time.monotonic() - t0


def _compare(args: argparse.Namespace) -> int:
    import numpy as np

    from gait_contract.joints import SEGMENTS
    from gait_record.metrics import compute_metrics
    from gait_record.run_data import load_run
    from gait_sim.pipeline import RunRequest, run_pipeline

    work = Path(args.keep)
    timings = [t.strip() for t in args.timings.split(',') if t.strip()]
    rows = []
    busy = [multiprocessing.Process(target=_busy, daemon=True) for _ in range(args.load)]
    for trial in args.trials:
        name = Path(trial).stem if trial else 'default'
        for timing in timings:
            local_dir = work / f'local_{name}_{timing}'
            shutil.rmtree(local_dir, ignore_errors=True)
            local = run_pipeline(RunRequest(   # steps, like the launch: the YAML's (2)
                out_dir=local_dir, mocap=Path(trial) if trial else None, config=args.config,
                timing=timing, phases=args.phases or None), progress=False)
            ref = load_run(local.bag_dir)
            for rep in range(args.repeat):
                out = work / f'ros_{name}_{timing}_{rep}'
                shutil.rmtree(out, ignore_errors=True)
                for p in busy:
                    if not p.is_alive():
                        p.start()
                code, wall = _launch(trial, timing, args.phases, out, args.timeout,
                                     args.config)
                row = {'trial': name, 'timing': timing, 'run': rep, 'exit': code,
                       'wall_s': round(wall, 1), 'load': args.load}
                try:
                    ros = load_run(out)
                except Exception as err:   # a failed launch: report it in the table
                    row['error'] = str(err).splitlines()[0][:120]
                    rows.append(row)
                    continue
                common, ia, ib = np.intersect1d(np.round(ref.plant.times_s, 6),
                                                np.round(ros.plant.times_s, 6),
                                                return_indices=True)
                diff = np.degrees(np.abs(ref.plant.angles[ia] - ros.plant.angles[ib]))
                m_ref, m_ros = compute_metrics(ref), compute_metrics(ros)
                row.update({
                    'samples_local': len(ref.plant.times_s),
                    'samples_ros': len(ros.plant.times_s), 'common': len(common),
                    'max_diff_deg': float(diff.max()) if diff.size else None,
                    'rms_local': [m_ref['rms_deg'][s] for s in SEGMENTS],
                    'rms_ros': [m_ros['rms_deg'][s] for s in SEGMENTS],
                    'held_ros': (m_ros.get('timing') or {}).get('held_commands'),
                    'distro': _distro(out),
                })
                rows.append(row)
                print(_row_text(row), flush=True)
    for p in busy:
        if p.is_alive():
            p.terminate()
    print(_table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + '\n', 'utf8')
    ok = all(r.get('exit') == 0 and 'error' not in r for r in rows)
    return 0 if ok else 1


def _distro(bag: Path) -> str:
    import yaml

    info = yaml.safe_load((bag / 'metadata.yaml').read_text('utf8'))
    return str(info['rosbag2_bagfile_information'].get('ros_distro', ''))


def _fmt(v: object, digits: int = 3) -> str:
    return '-' if v is None else f'{v:.{digits}f}' if isinstance(v, float) else str(v)


def _row_text(r: dict) -> str:
    if 'error' in r:
        return f"{r['trial']} {r['timing']} #{r['run']}: exit {r['exit']}, {r['error']}"
    rms = lambda v: '/'.join(f'{x:.2f}' for x in v)   # noqa: E731
    return (f"{r['trial']} {r['timing']} #{r['run']}: exit {r['exit']}, samples "
            f"{r['samples_local']}/{r['samples_ros']}, max diff {_fmt(r['max_diff_deg'], 4)} "
            f"deg, RMS local {rms(r['rms_local'])}, ROS {rms(r['rms_ros'])}, held "
            f"{r['held_ros']}, {r['wall_s']} s")


def _table(rows: list[dict]) -> str:
    head = ('| trial | timing | run | load | exit | samples local/ROS | max diff (deg) | '
            'RMS local (trunk/RT/LT/RS/LS) | RMS ROS | held | wall (s) |')
    lines = [head, '|' + '---|' * 11]
    for r in rows:
        if 'error' in r:
            lines.append(f"| {r['trial']} | {r['timing']} | {r['run']} | {r['load']} | "
                         f"{r['exit']} | {r['error']} | | | | | {r['wall_s']} |")
            continue
        rms = lambda v: ' / '.join(f'{x:.2f}' for x in v)   # noqa: E731
        lines.append(
            f"| {r['trial']} | {r['timing']} | {r['run']} | {r['load']} | {r['exit']} | "
            f"{r['samples_local']}/{r['samples_ros']} | {_fmt(r['max_diff_deg'], 4)} | "
            f"{rms(r['rms_local'])} | {rms(r['rms_ros'])} | {r['held_ros']} | "
            f"{r['wall_s']} |")
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.exit(main())
