"""``gait-sim run`` as a library call: the node graph in the local runtime, then the metrics.

One run = the five nodes of DESIGN section 1 in one ``LocalRuntime`` (recorder first, so
it sees every message from t = 0), run until the last step's end, the bag closed (also on
Ctrl-C / SIGTERM), then ``metrics.json``, figures and ``report.md`` computed *from the bag*
with the same code as ``gait-sim compare`` (so both agree by construction).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gait_contract.errors import GaitInputError
from gait_contract.schedule import (
    DOUBLE_SUPPORT,
    PHASES,
    check_phases,
    end_tick,
    phases_for_mode,
    run_mode_label,
)
from gait_contract.timing import LOCKSTEP, TIMING_KEY, TIMINGS, check_timing
from gait_contract.topics import RUN_STATUS

__all__ = ['RunOutcome', 'RunRequest', 'build_parameters', 'run_mode_label', 'run_pipeline']

MODES = ('predictive', 'tracking')


@dataclass(frozen=True)
class RunRequest:
    """What one ``gait-sim run`` asks for (SI units)."""

    out_dir: Path
    mocap: Path | None = None
    """Motion-capture file (BVH/C3D); ``None`` = the bundled default gait."""
    mass_kg: float | None = None
    """Body mass; ``None`` = the configuration's (70 kg, the seed's, by default)."""
    height_m: float | None = None
    """Body height; ``None`` = the configuration's (1.78 m by default)."""
    steps: int | None = None
    """Number of steps; ``None`` = the configuration's."""
    mode: str = 'predictive'
    """``predictive`` (boundary values only) or ``tracking`` (follows the mocap frames)."""
    phases: str | None = None
    """Phase mode, one of ``gait_contract.schedule.PHASES`` (``double-support``: each step
    starts in double support; ``seed``: single support only, the thesis' model); ``None`` =
    the configuration's (``double-support`` by default; ``seed`` in tracking mode)."""
    timing: str | None = None
    """Timing contract, one of ``gait_contract.timing.TIMINGS`` (``lockstep``: the plant
    waits for each command; ``realtime``: one period of computation delay, compensated by
    the MPC); ``None`` = the configuration's (``lockstep`` by default)."""
    config: Path | None = None
    """ROS 2 parameter YAML (the one ``ros2 launch`` uses); ``None`` = built-in defaults."""
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Extra per-node parameters, applied last."""
    paced: bool = False
    """Pace the simulated clock to wall time (live view); default as fast as possible."""
    rate: float = 1.0
    """Pacing speed-up (simulated s per wall s) when ``paced``."""


@dataclass(frozen=True)
class RunOutcome:
    """What a run produced."""

    out_dir: Path
    bag_dir: Path
    metrics: dict[str, Any]
    figures: tuple[Path, ...]
    report: Path
    interrupted: bool = False


def _validate(req: RunRequest) -> None:
    if req.mode not in MODES:
        raise GaitInputError(f'--mode {req.mode!r}: expected one of {", ".join(MODES)}')
    if req.phases is not None and req.phases not in PHASES:
        raise GaitInputError(f'--phases {req.phases!r}: expected one of {", ".join(PHASES)}')
    if req.timing is not None and req.timing not in TIMINGS:
        raise GaitInputError(f'--timing {req.timing!r}: expected one of {", ".join(TIMINGS)}')
    for name, value, lo, hi, unit in (('--mass', req.mass_kg, 20.0, 250.0, 'kg'),
                                      ('--height', req.height_m, 1.0, 2.5, 'm')):
        if value is not None and not (math.isfinite(value) and lo <= value <= hi):
            raise GaitInputError(f'{name} {value!r}: expected {lo:g}-{hi:g} {unit}')
    if req.steps is not None and req.steps < 1:
        raise GaitInputError(f'--steps {req.steps}: expected at least 1 step')
    if req.mocap is not None and not Path(req.mocap).is_file():
        raise GaitInputError(f'{req.mocap}: no such motion-capture file')


def build_parameters(req: RunRequest, node_classes: tuple[type, ...]) -> dict[str, dict[str, Any]]:
    """Per-node parameters: config file < capture's subject < command line < overrides.

    With ``--mocap``, the subject's height and thigh/shin lengths come from the file's skeleton
    (``gait_mocap.playback.subject_parameters``), as the launch file does. Command-line
    values go to every node that declares the parameter (``subject.mass_kg``,
    ``subject.height_m``, ``mocap_file``, ``steps``, ``mode``, ``phases``), so all nodes see
    one subject and one phase mode.
    """
    from gait_mocap.playback import subject_parameters
    from gait_sim.params import load_parameters

    from_file: dict[str, dict[str, Any]] = {}
    if req.config is not None:
        from_file = load_parameters(req.config, node_classes)
    subject = subject_parameters(req.mocap) if req.mocap is not None else {}
    cli: dict[str, Any] = {'mode': req.mode}
    if req.mocap is not None:
        cli['mocap_file'] = str(Path(req.mocap).resolve())
    if req.mass_kg is not None:
        cli['subject.mass_kg'] = float(req.mass_kg)
    if req.height_m is not None:
        cli['subject.height_m'] = float(req.height_m)
    if req.steps is not None:
        cli['steps'] = int(req.steps)
    phases = phases_for_mode(req.mode, req.phases)
    if phases is not None:
        cli['phases'] = phases
    if req.timing is not None:
        cli[TIMING_KEY] = str(req.timing)
    params: dict[str, dict[str, Any]] = {}
    for cls in node_classes:
        declared = cls.PARAMETERS
        mine = params.setdefault(cls.NAME, {})
        mine.update(from_file.get(cls.NAME, {}))
        mine.update({k: v for k, v in subject.items() if k in declared})
        mine.update({k: v for k, v in cli.items() if k in declared})
        mine.update(req.overrides.get(cls.NAME, {}))
    recorder = params.setdefault('recorder', {})
    recorder['output_dir'] = str(Path(req.out_dir) / 'bag')
    recorder['end_grace_s'] = -1.0   # the pipeline closes the bag itself (metadata first)
    return params


def _software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f'gait_sim {version("gait_sim")}'
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return 'gait_sim (source tree)'


def _node_order(classes: tuple[type, ...]) -> tuple[type, ...]:
    """Recorder first (it must see the plant's t = 0 state), then the graph's order."""
    return tuple(sorted(classes, key=lambda c: c.NAME != 'recorder'))


def run_pipeline(
    req: RunRequest, *, progress: bool = True,
    on_runtime: Callable[[Any], None] | None = None,
) -> RunOutcome:
    """Run the graph offline and write ``bag/``, ``metrics.json``, ``figures/``, ``report.md``.

    Args:
        req: the run.
        progress: show a progress bar on stderr (simulated seconds).
        on_runtime: called with the ``LocalRuntime`` once all nodes exist (tests, live view).

    Raises:
        GaitInputError: bad file, setting or value (one line; the CLI exits 2).
    """
    from gait_record.bag import durable_signals
    from gait_record.report import write_analysis
    from gait_record.run_data import load_run
    from gait_sim.params import graph_node_classes
    from gait_sim.runtime import LocalRuntime

    _validate(req)
    out_dir = Path(req.out_dir)
    bag_dir = out_dir / 'bag'
    if bag_dir.exists():
        raise GaitInputError(f'{bag_dir}: exists already; choose another --out')
    classes = graph_node_classes()
    params = build_parameters(req, classes)
    effective = _effective_parameters(classes, params)
    phases = _phase_mode(effective)
    timing = _timing_mode(effective)
    if phases == DOUBLE_SUPPORT and effective['mpc'].get('mode') == 'tracking':
        raise GaitInputError(f'--phases {DOUBLE_SUPPORT} runs in predictive mode only (the '
                             'double-support MPC has no tracking); drop --mode tracking')
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise GaitInputError(f'--out {out_dir}: cannot create the directory ({err.strerror})'
                             ) from None

    runtime = LocalRuntime(parameters=params, paced=req.paced, rate=req.rate)
    interrupted = False
    with durable_signals():
        try:
            nodes = {cls.NAME: runtime.add_node(cls) for cls in _node_order(classes)}
            recorder = nodes['recorder']
            playback = nodes['mocap_playback']
            plans = playback.plans
            rate_hz = float(runtime.nodes['plant'].rate_hz)
            last = end_tick(plans, rate_hz)
            until_s = (last or 0) / rate_hz
            meta = {
                'mode': run_mode_label(req.mode, phases),
                'phases': phases,
                'timing': timing,
                'mocap': Path(req.mocap).name if req.mocap else 'default gait',
                'subject': json.dumps({'mass_kg': effective['plant']['subject.mass_kg'],
                                       'height_m': effective['plant']['subject.height_m']},
                                      sort_keys=True),
                'rate_hz': repr(rate_hz),
                'steps': str(len(plans)),
                'parameter_set': str(effective['plant']['model.parameter_set']),
                'config': json.dumps(effective, sort_keys=True),
                'software_version': _software_version(),
            }
            for key, value in meta.items():
                recorder.set_metadata(key, value)
            if on_runtime is not None:
                on_runtime(runtime)
            runtime.observe(_end_when_fallen(runtime), topics=(RUN_STATUS.name,))
            stats = _run_with_progress(runtime, until_s, progress)
            recorder.set_metadata('realtime_factor', repr(stats.realtime_factor))
            recorder.set_metadata('startup_wall_s', repr(stats.startup_wall_s))
        except KeyboardInterrupt:
            interrupted = True
        finally:
            runtime.close()
    if interrupted:
        print(f'gait-sim: interrupted; the bag up to that moment is complete in {bag_dir}',
              file=sys.stderr)
        return RunOutcome(out_dir, bag_dir, {}, (), out_dir / 'report.md', interrupted=True)

    analysis = write_analysis(load_run(bag_dir), out_dir)
    return RunOutcome(out_dir, bag_dir, analysis.metrics, tuple(analysis.figures),
                      analysis.report_path)


def _end_when_fallen(runtime: Any) -> Callable[[Any, Any, int], None]:
    """An observer that ends the run once the plant says the walk fell."""
    def observe(topic: Any, msg: Any, _ns: int) -> None:
        if topic.name == RUN_STATUS.name and msg.status and msg.status[0].message == 'fell':
            runtime.end_run()

    return observe


def _phase_mode(effective: Mapping[str, Mapping[str, Any]]) -> str:
    """The one phase mode of the graph, checked before any node or bag exists.

    Every node declaring ``phases`` must have the same value, one of ``PHASES``.
    """
    values = {node: p['phases'] for node, p in effective.items() if 'phases' in p}
    modes = set(values.values())
    if len(modes) > 1:
        listed = ', '.join(f'{node}.phases={v!r}' for node, v in sorted(values.items()))
        raise GaitInputError(f'the nodes disagree on the phase mode ({listed}); set it once, '
                             'e.g. in a "/**" section or with --phases')
    phases = check_phases(modes.pop()) if modes else PHASES[0]
    if phases == DOUBLE_SUPPORT:
        for key in SHARED_DOUBLE_SUPPORT_KEYS:
            seen = {node: p[key] for node, p in effective.items() if key in p}
            if len({v if isinstance(v, str) else float(v) for v in seen.values()}) > 1:
                listed = ', '.join(f'{node}: {v!r}' for node, v in sorted(seen.items()))
                raise GaitInputError(f'the nodes disagree on {key} ({listed}); set it once, '
                                     'e.g. in a "/**" section')
    return phases


def _timing_mode(effective: Mapping[str, Mapping[str, Any]]) -> str:
    """The one timing of the graph: the plant and the MPC must agree."""
    values = {node: p[TIMING_KEY] for node, p in effective.items() if TIMING_KEY in p}
    modes = set(values.values())
    if len(modes) > 1:
        listed = ', '.join(f'{node}.timing={v!r}' for node, v in sorted(values.items()))
        raise GaitInputError(f'the nodes disagree on the timing ({listed}); set it once, '
                             'e.g. in a "/**" section or with --timing')
    return check_timing(modes.pop()) if modes else LOCKSTEP


SHARED_DOUBLE_SUPPORT_KEYS: tuple[str, ...] = (
    'model.foot_length_m', 'model.toe_reach_fraction', 'model.ankle_height_m',
    'model.heel_rocker_pitch_deg', 'model.heel_rocker_profile',
    'model.heel_rocker_max_rate_deg_s', 'model.heel_slide_m',
    'mpc.double_support.toe_off_lead_s', 'mpc.double_support.toe_off_lead_fraction')
"""Parameters several nodes read in double-support mode (the trailing foot, the end of its
toe contact): the playback's landing plans, the MPC's model, the plant and the reference must
agree."""


def _effective_parameters(
    classes: tuple[type, ...], params: Mapping[str, Mapping[str, Any]]
) -> dict[str, dict[str, Any]]:
    """Every node's full parameter set (defaults + overrides), as the nodes see it."""
    from gait_sim.params import resolve_parameters

    return {cls.NAME: resolve_parameters(cls.NAME, cls.PARAMETERS, params.get(cls.NAME, {}))
            for cls in classes}


def _run_with_progress(runtime: Any, until_s: float, progress: bool) -> Any:
    if not progress:
        return runtime.run(until_s)
    from tqdm import tqdm

    with tqdm(total=round(until_s, 3), unit='sim s', desc='gait-sim run',
              bar_format='{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} sim s '
                         '[{elapsed}<{remaining}]', file=sys.stderr, disable=None) as bar:
        def tick(now_s: float) -> None:
            bar.update(round(min(now_s, until_s), 3) - bar.n)

        return runtime.run(until_s, progress=tick)
