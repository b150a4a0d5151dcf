"""Settings measured on motion-capture trials through the product's own loop (the node graph).

One experiment = one phase mode and one set of parameter overrides, run on each trial with
``gait_sim.pipeline.run_pipeline`` (exactly ``gait-sim run``: the five nodes, the timing
contract, the bag, ``metrics.json``), so a figure measured here is the figure a user gets from
``gait-sim run`` and, in lockstep timing, from ``ros2 launch``. It prints one line per trial
(raw RMS per segment, worst end-point error, solver counts) and the mean over the trials; the
numbers behind ``docs/tuning.md`` and ``docs/double_support.md`` come from here.

Command line::

    python -m gait_sim.experiment {seed,double-support} TRIAL.bvh [...] [--steps 2]
        [--timing lockstep|realtime] [--set KEY=VALUE ...] [--tag NAME] [--json OUT.json]
        [--keep DIR]

``--set`` keys are those of a ``gait-sim batch`` grid (``<node>.<param>``, ``*.<param>``,
or ``mode``, ``steps``, ``mass_kg``, ``height_m``), with one value each; values are YAML
scalars with the parameter's ROS 2 type (``mpc.mpc.knots=16``,
``'*.model.parameter_set=seed'``). Bad keys or values are one line and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gait_contract.errors import GaitInputError
from gait_contract.joints import SEGMENTS
from gait_contract.schedule import PHASES
from gait_contract.timing import TIMINGS
from gait_sim.batch import parse_settings

__all__ = ['TrialScore', 'main', 'parse_settings', 'run_trial']


@dataclass(frozen=True)
class TrialScore:
    """What one trial gave: the run's ``metrics.json`` and a summary of it."""

    trial: str
    metrics: Mapping[str, Any]

    @property
    def rms_deg(self) -> list[float]:
        """Raw RMS per segment (degrees), order ``SEGMENTS``."""
        return [float(self.metrics['rms_deg'][s]) for s in SEGMENTS]

    @property
    def endpoint_max_deg(self) -> float:
        """Largest |end-point error| over the steps and segments (degrees)."""
        from gait_record.metrics import endpoint_max_deg

        errors = [v for v in endpoint_max_deg(self.metrics).values() if v is not None]
        return max(errors) if errors else math.nan

    def line(self) -> str:
        """One summary line."""
        mpc = self.metrics.get('mpc', {})
        timing = self.metrics.get('timing', {})
        rms = ' '.join(f'{v:6.2f}' for v in self.rms_deg)
        return (f'{self.trial:<12} RMS {rms}  end-point max {self.endpoint_max_deg:5.2f}  '
                f'solves {mpc.get("solves")} failed {mpc.get("failures")} held '
                f'{timing.get("held_commands")}')


def run_trial(trial: str | Path, phases: str, setting: Any, *, steps: int = 2,
              timing: str | None = None, out_dir: Path | None = None) -> TrialScore:
    """Run the node graph on ``trial`` with ``setting``; its metrics (``gait-sim run``'s)."""
    from gait_sim.pipeline import RunRequest, run_pipeline

    work = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix='gait-x-'))
    try:
        base = RunRequest(out_dir=work, mocap=Path(trial), steps=steps, phases=phases,
                          timing=timing)
        outcome = run_pipeline(setting.apply(base), progress=False)
        if outcome.interrupted:
            raise KeyboardInterrupt
        return TrialScore(Path(trial).stem, outcome.metrics)
    finally:
        if out_dir is None:
            shutil.rmtree(work, ignore_errors=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: one experiment over trials; per-trial lines, the mean, optional JSON."""
    ap = argparse.ArgumentParser(prog='python -m gait_sim.experiment',
                                 description=__doc__.split('\n\n')[0])
    ap.add_argument('phases', choices=PHASES)
    ap.add_argument('trials', nargs='+', help='BVH/C3D files')
    ap.add_argument('--steps', type=int, default=2)
    ap.add_argument('--timing', choices=TIMINGS, default=None)
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    ap.add_argument('--tag', default='')
    ap.add_argument('--json', type=Path, help='write the scores here')
    ap.add_argument('--keep', type=Path, help='keep each run (bag, metrics) under DIR/<trial>')
    args = ap.parse_args(argv)
    try:
        setting = parse_settings(args.set)
        for trial in args.trials:
            if not Path(trial).is_file():
                raise GaitInputError(f'{trial}: no such motion-capture file')
        scores = []
        for trial in args.trials:
            out = None if args.keep is None else args.keep / Path(trial).stem
            score = run_trial(trial, args.phases, setting, steps=args.steps,
                              timing=args.timing, out_dir=out)
            print(score.line(), flush=True)
            scores.append(score)
    except GaitInputError as err:
        print(f'{ap.prog}: error: {err}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'{ap.prog}: interrupted', file=sys.stderr)
        return 130
    mean = [sum(col) / len(col) for col in zip(*(s.rms_deg for s in scores), strict=True)]
    legs = mean[1:]
    print(f'MEAN[{args.tag}] ' + ' '.join(f'{v:.2f}' for v in mean)
          + f'  legs-max {max(legs):.2f} legs-mean {sum(legs) / len(legs):.2f}', flush=True)
    if args.json:
        args.json.write_text(json.dumps({
            'tag': args.tag, 'phases': args.phases, 'set': setting.as_dict(),
            'rows': [{'trial': s.trial, 'rms_deg': s.rms_deg, 'metrics': s.metrics}
                     for s in scores], 'mean': mean}, indent=1, sort_keys=True) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
