"""Benchmark (not a test): read a 10 000-frame BVH made by repeating a CMU trial's frames.

Run: ``.venv/bin/python tests/gait_mocap/bench_read_bvh.py [N_FRAMES]``. Prints the median of
5 runs for parsing alone, parsing + forward kinematics of every joint, and the whole
``read_bvh`` + ``sagittal_kinematics`` + events path.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

CMU = Path(__file__).resolve().parents[3] / 'shared' / 'data' / 'mocap' / 'cmu' / '07_01.bvh'


def make_file(n_frames: int, out: Path) -> Path:
    """A BVH with ``n_frames`` frames: the trial's frames repeated (header patched)."""
    text = CMU.read_text()
    head, motion = text.split('MOTION', 1)
    lines = motion.strip().splitlines()
    frames = lines[2:]
    body = [frames[k % len(frames)] for k in range(n_frames)]
    out.write_text(head + f'MOTION\nFrames: {n_frames}\n{lines[1]}\n' + '\n'.join(body) + '\n')
    return out


def _median(fn, repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    """Print the timings."""
    from gait_mocap.bvh import load_bvh, read_bvh
    from gait_mocap.events import detect_gait_events
    from gait_mocap.segments import sagittal_kinematics

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 10_000
    with tempfile.TemporaryDirectory() as tmp:
        path = make_file(n, Path(tmp) / 'long.bvh')
        size_mb = path.stat().st_size / 1e6
        bvh = load_bvh(path)
        print(f'{n} frames, {bvh.motion.shape[1]} channels, {len(bvh.joints)} nodes, '
              f'{size_mb:.1f} MB')
        print(f'parse (load_bvh)                         {_median(lambda: load_bvh(path)):.3f} s')
        print(f'forward kinematics, all nodes            '
              f'{_median(lambda: bvh.forward_kinematics()):.3f} s')
        print(f'read_bvh (parse + FK of used joints)     '
              f'{_median(lambda: read_bvh(path)):.3f} s')

        def whole() -> None:
            detect_gait_events(sagittal_kinematics(read_bvh(path)))

        print(f'read_bvh + sagittal angles + events      {_median(whole):.3f} s')


if __name__ == '__main__':
    main()
