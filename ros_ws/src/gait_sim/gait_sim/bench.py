"""Benchmarks (DESIGN section 12): MPC solve time, real-time factor, baselines, scaling.

``run_bench(BenchConfig(...))`` runs, in one process and one after the other:

1. **pipeline**: the whole node graph in the local runtime (``gait_sim.pipeline``), full
   two-step runs on the bundled default gait and on a shared trial, at 100 Hz (the headline:
   ``mpc_solve_ms``, ``realtime_factor``) and at the other control rates (rate scaling,
   deadline misses at 200 Hz). The MPC node's own ``SolveResult.solve_time_s`` of every
   solve is collected (the figure ``/mpc/diagnostics`` carries);
2. **closed loop**: the ROS-free loop (``gait_mpc.closed_loop.simulate``) on the same steps,
   recording every NLP our MPC solved (``gait_mpc.baselines.record_instances``);
3. **baselines**: a sample of those NLPs solved, interleaved, by ours (default
   configuration), ours with IPOPT, plain CasADi + IPOPT (MX and SX) and do-mpc, each from
   the same data and initial guess; solve times, ratios (baseline / ours) and the torque
   agreement;
4. **double-support baselines**: a closed loop of the double-support MPC with IPOPT every
   control step on a shared trial (``PHASE_TRIAL``), recording every ``PhaseOcp`` it solved
   (``gait_mpc.phase_baselines.record_phase_instances``); a sample of those NLPs solved,
   interleaved, by ours (its compiled IPOPT solver), plain CasADi + IPOPT and do-mpc, all at
   ours' IPOPT tolerances from the same data and initial guess: solve times, ratios and the
   agreement with ours; beside it the configuration's own per-step time (the real-time
   iteration by default) in a closed loop on the same steps;
5. **horizon scaling**: closed loops at several knot counts (CasADi's virtual machine, no
   JIT: a JIT build takes minutes per horizon), and the baselines on a few of their NLPs;
6. **speed variants**: closed loops of prototype configurations against an IPOPT reference
   (tolerance 1e-8): solve times and the RMS of the angle difference.

Times are wall-clock (``time.perf_counter``) on whatever else the machine runs: the JSON
records the load average before and after, and a speed probe (``speed_probe``: one fixed
piece of work timed for a few seconds) at the start and the end, since a shared virtual
machine's speed varies by up to two times from one second to the next with nothing else
running. Nothing here is used by tests for timing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import math
import os
import platform
import re
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import GaitInputError
from gait_contract.threads import blas_threads, limit_blas_threads

__all__ = ['BenchConfig', 'DEFAULT_TRIAL', 'PHASE_TRIAL', 'QUICK', 'REQUIRED_KEYS',
           'find_shared_trial', 'format_table', 'jsonable', 'machine_info', 'markdown_tables',
           'plot_scaling', 'run_bench']

DEFAULT_TRIAL = 'cmu/07_01.bvh'
"""The shared trial of the benchmark, relative to ``shared/data/mocap``."""

PHASE_TRIAL = 'cmu/02_01.bvh'
"""The shared trial of the double-support side-by-side, relative to ``shared/data/mocap``."""

REQUIRED_KEYS = ('machine', 'mpc_solve_ms', 'realtime_factor', 'deadline_misses', 'baseline',
                 'agreement', 'phase_baseline', 'scaling')
"""Top-level keys every benchmark JSON has."""

BASELINES = ('ours', 'ours_ipopt', 'casadi_ipopt', 'casadi_ipopt_sx', 'do_mpc')
"""Formulations of the side-by-side: ours (default configuration), ours with IPOPT at tol
1e-8 (no JIT), textbook CasADi + IPOPT (MX, the baseline of record; SX) and do-mpc."""

PHASE_BASELINES = ('ours', 'casadi_ipopt', 'do_mpc')
"""Formulations of the double-support side-by-side: ours (``PhaseOcp``'s compiled IPOPT
solver, as the MPC calls it), textbook CasADi + IPOPT (MX) and do-mpc, all at ours' IPOPT
tolerances (``gait_mpc.phase_baselines.ipopt_tolerances``); the agreement is against ours."""


@dataclass(frozen=True)
class BenchConfig:
    """What to run. Defaults are the full benchmark of ``make bench``."""

    trials: tuple[Path | None, ...] | None = None
    """Motion-capture files; ``None`` entries = the bundled default gait. Default (``None``):
    the default gait and ``DEFAULT_TRIAL`` when ``../shared`` is there."""
    phase_trials: tuple[Path | None, ...] | None = None
    """Trials of the double-support side-by-side (``None`` entries = the default gait).
    Default (``None``): ``PHASE_TRIAL`` when ``../shared`` is there, else the default gait."""
    steps: int = 2
    mpc: Mapping[str, Any] = field(default_factory=dict)
    """``mpc.*`` parameter overrides of the configuration under test (default: none)."""
    rates_hz: tuple[float, ...] = (50.0, 100.0, 200.0)
    """Control rates of the pipeline runs (100 Hz is always run)."""
    knots: tuple[int, ...] = (10, 25, 50, 100)
    """Horizon lengths of the scaling study (the configuration's own is always added)."""
    samples: int = 40
    """NLPs of the closed loop replayed per formulation (spread evenly over all trials); the
    same number in the double-support side-by-side."""
    repeats: int = 3
    """Solves per sample and formulation (the median counts)."""
    scaling_samples: int = 4
    """(at most 2 from N = 100 on: plain CasADi + IPOPT takes ~20 s per solve there)"""
    """NLPs per horizon length replayed by the baselines (0: none)."""
    scaling_baselines: tuple[str, ...] = ('casadi_ipopt', 'do_mpc')
    variants: tuple[str, ...] = ('default', 'fatrop', 'fatrop_tol_1e-3')
    """Speed variants measured against the IPOPT reference (empty: skip the stage)."""
    quick: bool = False


QUICK = BenchConfig(
    # (the bundled gait's first step holds the stance ankle at the 50 N·m dorsiflexion bound,
    # where the formulations end in different local optima (costs within 1 %); the quick run
    # checks the path and the agreement, so it widens that bound. Its double-support NLPs still
    # have two local optima 4 % apart in cost: there the baselines need not agree with ours)
    trials=(None,), phase_trials=(None,), steps=1,
    mpc={'mpc.knots': 6, 'mpc.jit': False, 'mpc.bounds.ankle_dorsiflexion_nm': 180.0},
    rates_hz=(100.0, 200.0), knots=(4, 6), samples=3, repeats=1, scaling_samples=0,
    variants=(), quick=True)
"""A tiny configuration (one short step, few samples) that checks the whole path quickly."""


# --------------------------------------------------------------------------- machine
def _cpu_model() -> str:
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.lower().startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _ipopt_version() -> str | None:
    import casadi

    for path in sorted(Path(casadi.__file__).parent.glob('libipopt*')):
        try:
            match = re.search(rb'Ipopt version ([0-9][0-9.]*)', path.read_bytes())
        except OSError:
            continue
        if match:
            return match.group(1).decode()
    return None


def _version(dist: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def machine_info() -> dict[str, Any]:
    """CPU, cores, Python, solver versions, thread environment and the load average."""
    import casadi

    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count() or 0
    env = {k: os.environ.get(k) for k in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS',
                                           'MKL_NUM_THREADS', 'GAIT_MPC_CACHE', 'CC')}
    return {
        'cpu_model': _cpu_model(),
        'cores': os.cpu_count(),
        'usable_cores': usable,
        'platform': platform.platform(),
        'python': platform.python_version(),
        'numpy': np.__version__,
        'casadi': casadi.__version__,
        'ipopt': _ipopt_version(),
        'do_mpc': _version('do-mpc'),
        'env': env,
        'blas_threads': blas_threads(),   # after limit_blas_threads (gait_contract.threads)
        'load_average': list(os.getloadavg()) if hasattr(os, 'getloadavg') else None,
    }


PROBE_SECONDS = 3.0
"""How long ``speed_probe`` samples the machine at the start and the end of a bench."""


def _probe_work(a: NDArray[np.float64]) -> float:
    """A fixed piece of work like a control tick's: a Python loop and small matrix products."""
    s = 0.0
    for i in range(3000):
        s += i * 0.5
    for _ in range(20):
        s += float((a @ a)[0, 0])
    return s


def speed_probe(seconds: float = PROBE_SECONDS) -> dict[str, float | int]:
    """Time one fixed piece of work repeatedly for ``seconds`` (s): this machine's speed now.

    On a shared virtual machine the same work takes up to twice as long from one moment to
    the next (measured: p50 1.7 times the fastest sample with nothing else running), and a
    two-step walk lasts only 0.1-0.4 s of wall time: its real-time factor samples that
    spread. ``slowdown_p50`` (p50 / min) says how far below its best the machine ran.
    Returns ``min``, ``p10``, ``p50``, ``p90``, ``max`` (ms), ``samples`` and ``slowdown_p50``.
    """
    a = np.random.default_rng(0).standard_normal((60, 60)) / 60.0
    times: list[float] = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or len(times) < 5:
        t0 = time.perf_counter()
        _probe_work(a)
        times.append(time.perf_counter() - t0)
        time.sleep(0.005)   # (samples spread over the interval, not one burst)
    ms = 1e3 * np.asarray(times)
    lo = float(ms.min())
    return {'min': lo, 'p10': float(np.percentile(ms, 10)), 'p50': float(np.median(ms)),
            'p90': float(np.percentile(ms, 90)), 'max': float(ms.max()),
            'samples': int(ms.size), 'slowdown_p50': float(np.median(ms)) / lo}


# --------------------------------------------------------------------------- trials
def find_shared_trial(name: str = DEFAULT_TRIAL) -> Path | None:
    """``shared/data/mocap/<name>`` next to the repository (or ``$GAIT_SHARED_DATA``)."""
    roots = []
    if os.environ.get('GAIT_SHARED_DATA'):
        roots.append(Path(os.environ['GAIT_SHARED_DATA']))
    here = Path(__file__).resolve()
    roots += [p.parent / 'shared' / 'data' / 'mocap' for p in here.parents]
    roots.append(Path.cwd().parent / 'shared' / 'data' / 'mocap')
    for root in roots:
        candidate = root / name
        if candidate.is_file():
            return candidate
    return None


def _trial_name(trial: Path | None) -> str:
    return 'default gait' if trial is None else Path(trial).name


def _resolve_trials(config: BenchConfig, notes: list[str]) -> tuple[Path | None, ...]:
    if config.trials is not None:
        return tuple(config.trials)
    shared = find_shared_trial()
    if shared is None:
        notes.append(f'shared trial {DEFAULT_TRIAL} not found (../shared absent): skipped')
        return (None,)
    return (None, shared)


def _resolve_phase_trials(config: BenchConfig, notes: list[str]) -> tuple[Path | None, ...]:
    if config.phase_trials is not None:
        return tuple(config.phase_trials)
    shared = find_shared_trial(PHASE_TRIAL)
    if shared is None:
        notes.append(f'shared trial {PHASE_TRIAL} not found (../shared absent): the '
                     'double-support side-by-side runs on the default gait')
        return (None,)
    return (shared,)


def _validate(config: BenchConfig) -> None:
    from gait_mpc.settings import MpcSettings

    if config.steps < 1:
        raise GaitInputError(f'steps {config.steps}: expected at least 1')
    if config.samples < 1 or config.repeats < 1 or config.scaling_samples < 0:
        raise GaitInputError('samples and repeats must be >= 1, scaling samples >= 0')
    for r in config.rates_hz:
        if not (math.isfinite(r) and 0 < r <= 1000):
            raise GaitInputError(f'control rate {r!r} Hz: expected 0 < rate <= 1000')
    for n in config.knots:
        if int(n) < 1:
            raise GaitInputError(f'horizon {n}: expected at least 1 knot interval')
    for t in (*(config.trials or ()), *(config.phase_trials or ())):
        if t is not None and not Path(t).is_file():
            raise GaitInputError(f'{t}: no such motion-capture file')
    unknown = [v for v in config.variants if v not in VARIANTS]
    if unknown:
        raise GaitInputError(f'unknown speed variant {unknown[0]!r}: expected one of '
                             f'{", ".join(VARIANTS)}')
    MpcSettings.from_mapping(dict(config.mpc))  # ConfigError (a GaitInputError) if bad


# --------------------------------------------------------------------------- helpers
def _summary(values_ms: Sequence[float]) -> dict[str, float]:
    from gait_mpc.baselines import summarise

    return summarise(values_ms)


def _stage_bar(total: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc='gait-sim bench', unit='stage', file=sys.stderr,
                disable=None if enabled else True,
                bar_format='{desc}: {n}/{total} |{bar}| [{elapsed}<{remaining}] {postfix}')


class _Stages:
    """Progress over the bench stages (tqdm on stderr)."""

    def __init__(self, total: int, enabled: bool) -> None:
        self._bar = _stage_bar(total, enabled)

    @contextlib.contextmanager
    def stage(self, label: str) -> Iterator[None]:
        self._bar.set_postfix_str(label)
        try:
            yield
        finally:
            self._bar.update(1)

    def close(self) -> None:
        self._bar.close()


def _settings(config: BenchConfig, **changes: Any) -> Any:
    from gait_mpc.settings import MpcSettings

    return MpcSettings.from_mapping(dict(config.mpc)).replace(**changes)


@dataclass
class _Problem:
    """One trial's model and step plans, built as the pipeline's nodes build them."""

    trial: Path | None
    model: Any
    plans: tuple[Any, ...]


def _problem(trial: Path | None, steps: int) -> _Problem:
    from gait_mocap.playback import load_schedule
    from gait_model.config import ModelConfig

    config = ModelConfig()
    params = config.parameters()
    _, _, schedule = load_schedule('' if trial is None else str(trial), steps=steps,
                                   thigh_length_m=params.La, shin_length_m=params.Lb)
    return _Problem(trial, config.build(), tuple(schedule.plans))


# --------------------------------------------------------------------------- stage 1
def _pipeline_run(trial: Path | None, config: BenchConfig, rate_hz: float,
                  workdir: Path, phases: str | None = None) -> dict[str, Any]:
    """One ``run_pipeline`` (whole graph, local runtime) and its MPC solve times.

    ``phases``: the phase mode (``None``: the default, double support).
    """
    from gait_sim.pipeline import RunRequest, run_pipeline

    times: list[float] = []
    cpu: list[float] = []
    iterations: list[int] = []
    held: dict[str, Any] = {}

    def hook(runtime: Any) -> None:
        held['runtime'] = runtime
        mpc = runtime.nodes['mpc'].mpc
        solve = mpc.solve

        def timed(*args: Any, **kwargs: Any) -> Any:
            presolve = bool(getattr(mpc, '_presolving', False))   # (off the clock, no step)
            result = solve(*args, **kwargs)
            if result.horizon > 0 and not presolve:
                times.append(1e3 * result.solve_time_s)
                cpu.append(1e3 * result.cpu_time_s)
                iterations.append(result.iterations)
            return result

        mpc.solve = timed

    mpc = {k: v for k, v in config.mpc.items()}
    mpc['mpc.rate_hz'] = float(rate_hz)
    overrides = {'mpc': mpc, 'plant': {'plant.rate_hz': float(rate_hz)},
                 'reference': {'rate_hz': float(rate_hz)}}
    out = workdir / f'run_{len(list(workdir.iterdir()))}'
    t0 = time.perf_counter()
    outcome = run_pipeline(RunRequest(out_dir=out, mocap=trial, steps=config.steps,
                                      phases=phases, overrides=overrides),
                           progress=False, on_runtime=hook)
    wall = time.perf_counter() - t0
    metrics = outcome.metrics
    deadline_ms = 1e3 / rate_hz
    m = metrics.get('mpc', {})
    stats = held['runtime'].stats()
    per_node: dict[str, float] = {}
    for (node, _kind, _what), cb in stats.callbacks.items():
        per_node[node] = per_node.get(node, 0.0) + cb.total_s
    ticks = max(1, round(stats.sim_time_s * rate_hz))
    return {
        'runtime_wall_s': stats.wall_time_s, 'sim_time_s': stats.sim_time_s,
        'node_ms_per_tick': {k: 1e3 * v / ticks for k, v in sorted(per_node.items())},
        'trial': _trial_name(trial), 'rate_hz': float(rate_hz),
        'phases': str(metrics.get('phases')),
        'realtime_factor': float(metrics.get('realtime_factor', math.nan)),
        'solves': len(times), 'metrics_solves': int(m.get('solves', -1)),
        'failures': int(m.get('failures', 0)),
        'solve_ms': _summary(times), 'cpu_ms': _summary(cpu), 'deadline_ms': deadline_ms,
        'deadline_misses': int(sum(t > deadline_ms for t in times)),
        'iterations_p50': float(np.median(iterations)) if iterations else math.nan,
        'wall_s': wall, '_times_ms': times, '_cpu_ms': cpu,
    }


# --------------------------------------------------------------------------- stages 2-3
def _closed_loop_instances(problem: _Problem, settings: Any) -> tuple[Any, list[Any], Any]:
    """A closed loop of ours that records every NLP; returns ``(mpc, instances, result)``.

    With ``solver='rti'`` a control step takes Gauss-Newton steps instead of an NLP solve, so
    the loop runs the same NLP with FATROP to convergence (``ours`` of the side-by-side table):
    every control step then has a converged NLP the baselines solve too.
    """
    from gait_mpc.baselines import record_instances
    from gait_mpc.closed_loop import simulate
    from gait_mpc.endpoint_mpc import EndpointMpc

    if settings.solver == 'rti':
        settings = settings.replace(solver='fatrop')
    mpc = EndpointMpc(problem.model, settings)
    with record_instances(mpc) as rec:
        res = simulate(problem.plans, problem.model, settings, mpc=mpc)
    return mpc, rec.instances, res


def _spread(items: Sequence[Any], count: int) -> list[Any]:
    if count >= len(items):
        return list(items)
    idx = np.unique(np.linspace(0, len(items) - 1, count).round().astype(int))
    return [items[i] for i in idx]


def _formulations(names: Sequence[str], model: Any, mpc: Any) -> dict[str, Any]:
    """Solver objects with ``solve(instance) -> BaselineSolution`` for ``names``."""
    from gait_mpc.baselines import DoMpcBaseline, OursSolver, TextbookIpopt
    from gait_mpc.endpoint_mpc import EndpointMpc

    knots = mpc.settings.knots
    out: dict[str, Any] = {}
    for name in names:
        if name == 'ours':
            out[name] = OursSolver(mpc.ocp)
        elif name == 'ours_ipopt':
            ref = EndpointMpc(model, mpc.settings.replace(solver='ipopt', tol=1e-8, jit=False))
            out[name] = OursSolver(ref.ocp)
        elif name == 'casadi_ipopt':
            out[name] = TextbookIpopt(model, knots)
        elif name == 'casadi_ipopt_sx':
            out[name] = TextbookIpopt(model, knots, symbolic='SX')
        elif name == 'do_mpc':
            out[name] = DoMpcBaseline(model, knots, mpc.ocp.torque_scale)
        else:
            raise ValueError(name)
    return out


def _side_by_side(groups: Sequence[tuple[Any, Any, list[Any]]], names: Sequence[str],
                  repeats: int, reference: str = 'casadi_ipopt',
                  factory: Any = None) -> dict[str, Any]:
    """Solve every instance with every formulation (interleaved); times and agreement.

    ``groups``: ``(model, mpc, instances)`` per trial (each trial its own model);
    ``factory(names, model, mpc)``: the formulations (default ``_formulations``).
    """
    from gait_mpc.baselines import agreement

    solve: dict[str, list[float]] = {n: [] for n in names}
    step: dict[str, list[float]] = {n: [] for n in names}
    iters: dict[str, list[int]] = {n: [] for n in names}
    ok: dict[str, int] = {n: 0 for n in names}
    agree: dict[str, list[dict[str, float]]] = {n: [] for n in names if n != reference}
    cost_rel: dict[str, list[float]] = {n: [] for n in names if n != reference}
    build_s: dict[str, float] = {n: 0.0 for n in names}
    count = 0
    for model, mpc, instances in groups:
        forms = {}
        for n in names:
            t0 = time.perf_counter()
            forms.update((factory or _formulations)([n], model, mpc))
            build_s[n] += time.perf_counter() - t0
        for inst in instances:
            answers = {}
            for n in names:
                runs = [forms[n].solve(inst) for _ in range(repeats)]
                answers[n] = runs[-1]
                solve[n].append(1e3 * float(np.median([r.solve_s for r in runs])))
                step[n].append(1e3 * float(np.median([r.step_s for r in runs])))
                iters[n].append(runs[-1].iterations)
                ok[n] += int(runs[-1].success)
            count += 1
            if reference in answers:
                ref = answers[reference]
                for n in agree:
                    agree[n].append(agreement(answers[n], ref))
                    cost_rel[n].append(abs(answers[n].cost - ref.cost)
                                       / max(abs(ref.cost), 1e-12))
    ours_p50 = float(np.median(solve['ours'])) if 'ours' in solve else math.nan
    ours_step = float(np.median(step['ours'])) if 'ours' in step else math.nan
    table: dict[str, Any] = {}
    for n in names:
        p50 = float(np.median(solve[n]))
        s50 = float(np.median(step[n]))
        entry: dict[str, Any] = {
            'solve_ms_p50': p50, 'solve_ms': _summary(solve[n]),
            'ratio': p50 / ours_p50 if ours_p50 > 0 else math.nan,
            'step_ms_p50': s50, 'step_ratio': s50 / ours_step if ours_step > 0 else math.nan,
            'iterations_p50': float(np.median(iters[n])), 'successes': ok[n],
            'build_s': build_s[n],
        }
        if agree.get(n):
            entry['agreement_vs_' + reference] = {
                'applied_torque_max_abs_nm': max(a['applied_nm'] for a in agree[n]),
                'plan_torque_max_abs_nm': max(a['plan_nm'] for a in agree[n]),
                'plan_torque_p50_abs_nm': float(np.median([a['plan_nm'] for a in agree[n]])),
                'cost_rel_diff_max': max(cost_rel[n]),
            }
        table[n] = entry
    table['samples'] = count
    table['repeats'] = repeats
    table['reference'] = reference
    return table


# --------------------------------------------------------------------------- stage 4
@dataclass
class _PhaseRun:
    """One trial's double-support closed loops (IPOPT recorded; the configured controller)."""

    trial: Path | None
    model: Any
    mpc: Any
    """The recorded ``DoubleSupportMpc`` (``solver: ipopt``)."""
    instances: list[Any]
    loop: Any
    """Its ``PhasesResult``."""
    configured: Any
    """``PhasesResult`` of the configuration under test (default: real-time iteration)."""
    configured_solver: str


def _phase_run(trial: Path | None, config: BenchConfig) -> _PhaseRun:
    """Both double-support closed loops of ``trial``, built as ``gait-sim run`` builds them.

    The boundary-state reference and the landing-consistent plans of the MPC node's default
    (``double_support.reference: fd``), the double-support settings from ``config.mpc`` with
    the stance ankle pinned (heel rocker off): the do-mpc and plain CasADi baselines write
    the pinned OCP only (``gait_mpc.phase_baselines``), so every solver here solves that one.
    """
    import dataclasses

    from gait_mocap.playback import load_schedule
    from gait_model.config import ModelConfig
    from gait_mpc.double_support import (
        DoubleSupportMpc,
        DoubleSupportSettings,
        boundary_reference,
        captured_boundary_plans,
        landing_plans,
        simulate_phases,
    )
    from gait_mpc.phase_baselines import record_phase_instances

    model_config = ModelConfig()
    params = model_config.parameters()
    model = model_config.build()
    _, _, schedule = load_schedule('' if trial is None else str(trial), steps=config.steps,
                                   thigh_length_m=params.La, shin_length_m=params.Lb)
    dss = dataclasses.replace(DoubleSupportSettings.from_mapping(dict(config.mpc)),
                              heel_rocker_pitch_deg=0.0)
    reference = boundary_reference(
        captured_boundary_plans(schedule.plans, schedule.fd_stance_rates),
        swing_fraction=dss.swing_fraction, stance_delay=dss.stance_delay)
    settings = _settings(config)
    ipopt = settings.replace(solver='ipopt')
    mpc = DoubleSupportMpc(model, ipopt, dss, reference=reference)
    plans = landing_plans(schedule.plans, schedule.hip_velocity, schedule.fd_stance_rates,
                          mpc.ds, toe_off_lead_s=dss.toe_off_lead_s,
                          toe_off_lead_fraction=dss.toe_off_lead_fraction)
    with record_phase_instances(mpc) as rec:
        loop = simulate_phases(plans, model, ipopt, mpc=mpc)
    own = DoubleSupportMpc(model, settings, dss, ds=mpc.ds, reference=reference)
    configured = simulate_phases(plans, model, settings, mpc=own)
    return _PhaseRun(trial, model, mpc, rec.instances, loop, configured, own.settings.solver)


def _phase_formulations(names: Sequence[str], model: Any, mpc: Any) -> dict[str, Any]:
    """``PHASE_BASELINES`` solver objects for ``mpc`` (a ``DoubleSupportMpc``)."""
    from gait_mpc.phase_baselines import (
        PhaseDoMpcBaseline,
        PhaseOursSolver,
        PhaseTextbookIpopt,
        ipopt_tolerances,
    )

    ocp = mpc.ocp
    tol = ipopt_tolerances(ocp)
    mu = mpc.ds_settings.friction
    out: dict[str, Any] = {}
    for name in names:
        if name == 'ours':
            out[name] = PhaseOursSolver(ocp)
        elif name == 'casadi_ipopt':
            out[name] = PhaseTextbookIpopt(mpc.ds, ocp.layout.knots, friction=mu, options=tol)
        elif name == 'do_mpc':
            out[name] = PhaseDoMpcBaseline(mpc.ds, ocp.layout.knots, ocp.torque_scale,
                                           friction=mu, options=tol)
        else:
            raise ValueError(name)
    return out


def _presolves(runs: Sequence[_PhaseRun], names: Sequence[str]) -> list[dict[str, Any]]:
    """Each step's presolve (a cold start) solved once by every formulation."""
    from gait_mpc.baselines import agreement

    out = []
    for run in runs:
        forms = _phase_formulations(names, run.model, run.mpc)
        for inst in (i for i in run.instances if i.solver == 'presolver'):
            answers = {n: f.solve(inst) for n, f in forms.items()}
            ours = answers['ours']
            out.append({'trial': _trial_name(run.trial), **{n: {
                'solve_ms': 1e3 * a.solve_s, 'iterations': a.iterations, 'status': a.status,
                'cost': a.cost, 'plan_torque_max_abs_nm_vs_ours': agreement(a, ours)['plan_nm']}
                for n, a in answers.items()}})
    return out


def _loop_times(result: Any) -> dict[str, Any]:
    """Per-step solve times (ms), iterations and failures of a ``PhasesResult``."""
    solved = [r for r in result.loop.results if r.horizon > 0]
    return {'solve_ms': _summary([1e3 * r.solve_time_s for r in solved]),
            'cpu_ms': _summary([1e3 * r.cpu_time_s for r in solved]),
            'iterations_p50': float(np.median([r.iterations for r in solved])),
            'solves': len(solved), 'failures': int(sum(r.held for r in solved))}


def _phase_side_by_side(runs: Sequence[_PhaseRun], config: BenchConfig,
                        notes: list[str]) -> dict[str, Any]:
    """The double-support table: ``PHASE_BASELINES`` on a sample of the recorded NLPs."""
    from gait_mpc.phase_baselines import ipopt_tolerances

    per_trial = max(1, math.ceil(config.samples / len(runs)))
    steps = [[i for i in r.instances if i.solver != 'presolver'] for r in runs]
    groups = [(r.model, r.mpc, _spread(insts, per_trial))
              for r, insts in zip(runs, steps, strict=True)]
    names = [n for n in PHASE_BASELINES if n != 'do_mpc' or _version('do-mpc')]
    if 'do_mpc' not in names:
        notes.append('do-mpc is not installed: its double-support baseline was skipped')
    table = _side_by_side(groups, names, config.repeats, reference='ours',
                          factory=_phase_formulations)
    sample = [i for _, _, insts in groups for i in insts]
    ours_p50 = table['ours']['solve_ms_p50']
    tol = ipopt_tolerances(runs[0].mpc.ocp)
    table.update({
        'trials': [_trial_name(r.trial) for r in runs],
        'knots': runs[0].mpc.ocp.layout.knots,
        'nlps_recorded': sum(len(r.instances) for r in runs),
        'double_support_nlps': int(sum(bool(i.contact.any()) for i in sample)),
        'presolves': _presolves(runs, names),
        'ipopt_tolerances': {k.split('.', 1)[1]: v for k, v in tol.items()},
        'ratio_ours_textbook_do_mpc': [1.0] + [
            table[n]['solve_ms_p50'] / ours_p50 if n in table else math.nan
            for n in ('casadi_ipopt', 'do_mpc')],
        'closed_loop_ipopt': {_trial_name(r.trial): _loop_times(r.loop) for r in runs},
        'configured': {'solver': runs[0].configured_solver,
                       **{_trial_name(r.trial): _loop_times(r.configured) for r in runs}},
        'note': ('NLPs recorded along a closed loop of the double-support MPC with IPOPT at '
                 'every control step, replayed by each formulation from the same data and '
                 'initial guess at the same IPOPT tolerances; ratio = baseline / ours (solve '
                 'p50); agreement against ours. presolves: the off-line solve of each step, '
                 'cold from the Hermite guess, once per formulation. configured: the '
                 "configuration's own controller per control step, closed loop on the same "
                 'plans (the real-time iteration solves no NLP)'),
    })
    return table


# --------------------------------------------------------------------------- stage 6
VARIANTS = ('default', 'rti', 'fatrop', 'fatrop_tol_1e-3', 'gn_sqp_3', 'gn_sqp_2',
            'rti_hpipm')
"""Speed variants: ``default`` (the configuration under test), ``rti`` (``mpc.solver: rti``,
one condensed Gauss-Newton step per control step, ``gait_mpc.rti``), ``fatrop`` (FATROP
whatever the default), ``fatrop_tol_1e-3`` (a
looser FATROP; an iteration cap instead is not usable: FATROP's
iteration-limit return is counted as a failure and the plan held), ``gn_sqp_3`` and
``gn_sqp_2`` (Gauss-Newton SQP with HPIPM QPs, 3 or 2 iterations per control step, no JIT),
``rti_hpipm`` (exact-Hessian SQP, one iteration). The SQP variants presolve each step with
the full solver (``SwappedSolverMpc``)."""


def _variant_mpc(name: str, model: Any, settings: Any) -> Any:
    from gait_mpc.baselines import SwappedSolverMpc, gauss_newton_solver, rti_solver
    from gait_mpc.endpoint_mpc import EndpointMpc

    if name == 'ipopt_reference':
        return EndpointMpc(model, settings.replace(solver='ipopt', tol=1e-8, jit=False))
    if name == 'default':
        return EndpointMpc(model, settings)
    if name in ('rti', 'fatrop'):
        return EndpointMpc(model, settings.replace(solver=name))
    if name == 'fatrop_tol_1e-3':
        return EndpointMpc(model, settings.replace(solver='fatrop', tol=1e-3))
    if name.startswith('gn_sqp_'):
        mpc = EndpointMpc(model, settings)
        return SwappedSolverMpc(mpc, gauss_newton_solver(mpc.ocp, iterations=int(name[7:])))
    if name == 'rti_hpipm':
        mpc = EndpointMpc(model, settings)
        return SwappedSolverMpc(mpc, rti_solver(mpc.ocp, 'hpipm'))
    raise ValueError(name)


def _closed_loop(problem: _Problem, mpc: Any) -> tuple[Any, list[float], list[float], list[int]]:
    """One closed loop; ``(result, wall ms, cpu ms, iterations)`` of every solve."""
    from gait_mpc.closed_loop import simulate

    res = simulate(problem.plans, problem.model, mpc.settings, mpc=mpc)
    solved = [r for r in res.results if r.horizon > 0]
    return (res, [1e3 * r.solve_time_s for r in solved], [1e3 * r.cpu_time_s for r in solved],
            [r.iterations for r in solved])


def _variants(problems: Sequence[_Problem], config: BenchConfig,
              rounds: int = 2) -> dict[str, Any]:
    """Closed loops of every variant, ``rounds`` times in turn (load shifts hit all alike)."""
    settings = _settings(config)
    out: dict[str, Any] = {'reference': 'ipopt_reference (solver ipopt, tol 1e-8, no JIT)',
                           'rms_tolerance_deg': 0.2, 'rounds': rounds,
                           'note': 'cpu_ms (CPU time of the solving thread) is less sensitive to '
                                   'the load of other processes than the wall time'}
    names = list(config.variants)
    acc: dict[str, dict[str, Any]] = {
        n: {'wall': [], 'cpu': [], 'it': [], 'fail': 0, 'rms': np.zeros(5)} for n in names}
    for problem in problems:
        ref = _closed_loop(problem, _variant_mpc('ipopt_reference', problem.model, settings))[0]
        mpcs = {n: _variant_mpc(n, problem.model, settings) for n in names}
        for n in names:  # a first loop fills caches (JIT libraries, warm memory)
            _closed_loop(problem, mpcs[n])
        for _ in range(rounds):
            for n in names:
                res, wall, cpu, it = _closed_loop(problem, mpcs[n])
                a = acc[n]
                a['wall'] += wall
                a['cpu'] += cpu
                a['it'] += it
                a['fail'] += res.failures
                rms = np.degrees(np.sqrt(np.mean((res.angles - ref.angles) ** 2, axis=0)))
                a['rms'] = np.maximum(a['rms'], rms)
    for n in names:
        a = acc[n]
        worst = float(a['rms'].max())
        out[n] = {'solve_ms': _summary(a['wall']), 'cpu_ms': _summary(a['cpu']),
                  'iterations_p50': float(np.median(a['it'])), 'failures': a['fail'],
                  'rms_vs_ipopt_deg_max': worst, 'within_tolerance': bool(worst <= 0.2),
                  'deadline_misses_100hz': int(sum(t > 10.0 for t in a['wall'])),
                  'solves': len(a['wall'])}
    return out


# --------------------------------------------------------------------------- the bench
def run_bench(config: BenchConfig = BenchConfig(), *, progress: bool = True,
              out: Path | None = None) -> dict[str, Any]:
    """Run every stage; returns the result (and writes JSON + PNG when ``out`` is given).

    Raises:
        GaitInputError: a bad configuration, or ``out`` is not a writable file path.
    """
    _validate(config)
    limit_blas_threads()   # as the MPC and plant nodes run (gait_contract.threads)
    if out is not None:
        out = Path(out)
        if out.is_dir():
            raise GaitInputError(f'--out {out}: is a directory; expected a .json file path')
    t_start = time.perf_counter()
    notes: list[str] = []
    trials = _resolve_trials(config, notes)
    phase_trials = _resolve_phase_trials(config, notes)
    rates = sorted({*config.rates_hz, 100.0})
    knots = tuple(sorted({int(n) for n in config.knots} | {_settings(config).knots}))
    n_stages = (1 + len(trials) * (len(rates) + 1) + 1 + 1 + len(phase_trials) + 1
                + len(knots) + (1 if config.variants else 0))
    bar = _Stages(n_stages, progress)
    result: dict[str, Any] = {
        'schema': 'gait-sim bench 1', 'quick': config.quick,
        'created': _dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}
    try:
        with bar.stage('machine'):
            result['machine'] = machine_info()
            result['machine']['speed_probe'] = speed_probe(
                PROBE_SECONDS / 10 if config.quick else PROBE_SECONDS)
            settings = _settings(config)
            result['configuration'] = {
                'mpc': {k: getattr(settings, k) for k in
                        ('solver', 'knots', 'tol', 'max_iter', 'warm_start', 'jit',
                         'presolve', 'rate_hz')},
                'steps': config.steps, 'trials': [_trial_name(t) for t in trials],
                'subject': 'ModelConfig() defaults (as gait-sim run without --mass/--height)',
            }
        with tempfile.TemporaryDirectory(prefix='gait_bench_') as tmp:
            pipeline: dict[str, list[dict[str, Any]]] = {}
            for rate in rates:
                for trial in trials:
                    with bar.stage(f'pipeline {_trial_name(trial)} {rate:g} Hz'):
                        pipeline.setdefault(f'{rate:g}', []).append(
                            _pipeline_run(trial, config, rate, Path(tmp)))
            seed = []
            for trial in trials:   # the other phase mode, at 100 Hz
                with bar.stage(f'pipeline {_trial_name(trial)} seed phases'):
                    seed.append(_pipeline_run(trial, config, 100.0, Path(tmp), phases='seed'))
        _headline(result, pipeline)
        result['phases'] = {
            runs[0]['phases']: _phase_summary(runs) for runs in (pipeline['100'], seed)}
        with bar.stage('closed loop'):
            problems = [_problem(t, config.steps) for t in trials]
            loops = [_closed_loop_instances(p, settings) for p in problems]
            result['closed_loop'] = {
                _trial_name(p.trial): {
                    'solve_ms': _summary([1e3 * r.solve_time_s for r in res.results
                                          if r.horizon > 0]),
                    'cpu_ms': _summary([1e3 * r.cpu_time_s for r in res.results
                                        if r.horizon > 0]),
                    'failures': res.failures, 'nlps_recorded': len(inst)}
                for p, (_, inst, res) in zip(problems, loops, strict=True)}
            result['closed_loop_solve_ms'] = _summary(
                [1e3 * r.solve_time_s for _, _, res in loops for r in res.results
                 if r.horizon > 0])
        with bar.stage('baselines'):
            per_trial = max(1, math.ceil(config.samples / len(problems)))
            groups = [(p.model, mpc, _spread(inst, per_trial))
                      for p, (mpc, inst, _) in zip(problems, loops, strict=True)]
            names = [n for n in BASELINES if n != 'do_mpc' or _version('do-mpc')]
            if 'do_mpc' not in names:
                notes.append('do-mpc is not installed: its baseline was skipped '
                             '(pip install "do-mpc>=5.1,<6")')
            table = _side_by_side(groups, names, config.repeats)
            result['baseline'] = {k: v for k, v in table.items()}
            ours = table['ours']
            result['agreement'] = {
                name: table[name].get('agreement_vs_casadi_ipopt')
                for name in names if name != 'casadi_ipopt'}
            result['agreement']['note'] = (
                'max |torque difference| (N·m) against plain CasADi + IPOPT (tol 1e-8) over '
                f'{table["samples"]} NLPs recorded along FATROP closed loops of the default '
                f'NLP; ours runs FATROP at tol {settings.tol:g} (with mpc.solver=rti the MPC '
                'itself takes Gauss-Newton steps per control step: mpc_solve_ms)')
            result['max_abs_torque_diff_nm'] = ours.get(
                'agreement_vs_casadi_ipopt', {}).get('plan_torque_max_abs_nm', math.nan)
        phase_runs = []
        for trial in phase_trials:
            with bar.stage(f'double-support closed loops {_trial_name(trial)}'):
                phase_runs.append(_phase_run(trial, config))
        with bar.stage('double-support baselines'):
            result['phase_baseline'] = _phase_side_by_side(phase_runs, config, notes)
        horizon = []
        for n in knots:
            with bar.stage(f'horizon N={n}'):
                horizon.append(_horizon_point(problems[0], config, n))
        result['scaling'] = {
            'horizon': horizon,
            'horizon_note': (f'closed loops on {_trial_name(problems[0].trial)} with '
                             'jit=False (CasADi virtual machine): a JIT build takes minutes '
                             'per horizon; the default configuration is the 100 Hz pipeline'),
            'rate': [_rate_point(pipeline[f'{r:g}']) for r in rates],
        }
        if config.variants:
            with bar.stage('speed variants'):
                result['speed'] = _variants(problems, config)
    finally:
        bar.close()
    result['notes'] = notes + [
        'times are wall-clock on a shared machine: see machine.load_average (start) and '
        'load_average_end, and machine.speed_probe and speed_probe_end (one fixed piece of '
        'work timed over a few seconds; slowdown_p50 = its p50 over its fastest)']
    result['load_average_end'] = list(os.getloadavg()) if hasattr(os, 'getloadavg') else None
    result['speed_probe_end'] = speed_probe(PROBE_SECONDS / 10 if config.quick
                                            else PROBE_SECONDS)
    result['wall_s'] = time.perf_counter() - t_start
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        png = out.with_name(out.stem + '_scaling.png')
        plot_scaling(result, png)
        result['plot'] = png.name
        out.write_text(json.dumps(jsonable(result), indent=1, allow_nan=True) + '\n')
    return result


def _phase_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Solve times, deadline misses and real-time factors of one phase mode's 100 Hz runs."""
    times = [t for run in runs for t in run['_times_ms']]
    return {'mpc_solve_ms': _summary(times), 'solves': len(times),
            'deadline_misses': int(sum(run['deadline_misses'] for run in runs)),
            'failures': int(sum(run['failures'] for run in runs)),
            'realtime_factor': {run['trial']: run['realtime_factor'] for run in runs},
            'node_ms_per_tick': {run['trial']: run['node_ms_per_tick'] for run in runs}}


def _headline(result: dict[str, Any], pipeline: Mapping[str, list[dict[str, Any]]]) -> None:
    at100 = pipeline['100']
    times = [t for run in at100 for t in run['_times_ms']]
    rtf = [run['realtime_factor'] for run in at100]
    result['mpc_solve_ms'] = _summary(times)
    result['mpc_cpu_ms'] = _summary([t for run in at100 for t in run['_cpu_ms']])
    result['mpc_solves'] = len(times)
    result['mpc_failures'] = sum(run['failures'] for run in at100)
    result['realtime_factor'] = float(min(rtf))
    result['realtime_factor_note'] = 'the lowest over the 100 Hz pipeline runs (per run below)'
    misses = {}
    for key, runs in pipeline.items():
        ts = [t for run in runs for t in run['_times_ms']]
        deadline = 1e3 / float(key)
        misses[key] = {'deadline_ms': deadline, 'count': int(sum(t > deadline for t in ts)),
                       'solves': len(ts)}
    result['deadline_misses'] = misses
    result['pipeline'] = {k: [{kk: vv for kk, vv in run.items() if not kk.startswith('_')}
                              for run in runs] for k, runs in pipeline.items()}


def _rate_point(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    ts = [t for run in runs for t in run['_times_ms']]
    rate = runs[0]['rate_hz']
    return {'rate_hz': rate, 'solve_ms': _summary(ts), 'deadline_ms': 1e3 / rate,
            'deadline_misses': int(sum(t > 1e3 / rate for t in ts)), 'solves': len(ts),
            'realtime_factor_min': float(min(run['realtime_factor'] for run in runs))}


def _horizon_point(problem: _Problem, config: BenchConfig, knots: int) -> dict[str, Any]:
    from gait_mpc.endpoint_mpc import EndpointMpc

    settings = _settings(config, knots=knots, jit=False)
    res, times, _, iterations = _closed_loop(problem, EndpointMpc(problem.model, settings))
    point: dict[str, Any] = {
        'knots': knots, 'jit': False, 'solver': settings.solver,
        'solve_ms': _summary(times),
        'iterations_p50': float(np.median(iterations)),
        'failures': res.failures, 'solves': len(times),
    }
    # the NLPs the baselines replay (and, with rti, the converged FATROP loop's own times)
    mpc, instances, fres = _closed_loop_instances(problem, settings)
    if fres is not res and settings.solver == 'rti':
        point['fatrop_solve_ms'] = _summary([1e3 * r.solve_time_s for r in fres.results
                                             if r.horizon > 0])
    if config.scaling_samples > 0 and config.scaling_baselines:
        names = ['ours'] + [n for n in config.scaling_baselines
                            if n != 'do_mpc' or _version('do-mpc')]
        count = config.scaling_samples if knots < 100 else min(2, config.scaling_samples)
        table = _side_by_side([(problem.model, mpc, _spread(instances, count))], names, 1)
        point['baselines'] = {n: {'solve_ms_p50': table[n]['solve_ms_p50'],
                                  'ratio': table[n]['ratio']} for n in names}
    return point


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars, paths and dataclasses turned into JSON types."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return jsonable(dataclasses.asdict(value))
    return value


# --------------------------------------------------------------------------- reporting
def _f(v: Any, digits: int = 2) -> str:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return '-'
    return '-' if not math.isfinite(x) else f'{x:.{digits}f}'


def _g(v: Any) -> str:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return '-'
    return '-' if not math.isfinite(x) else f'{x:.2g}'


def _probe(probe: Mapping[str, Any] | None) -> str:
    if not probe:
        return 'speed probe -'
    return (f'speed probe p50 {_f(probe.get("p50"))} ms = {_f(probe.get("slowdown_p50"))} x '
            f'its fastest')


def format_table(result: Mapping[str, Any]) -> str:
    """A short plain-text summary of a bench result (ms, N·m)."""
    mach = result.get('machine', {})
    s = result.get('mpc_solve_ms', {})
    lines = [f'machine: {mach.get("cpu_model")} ({mach.get("cores")} cores), python '
             f'{mach.get("python")}, casadi {mach.get("casadi")}, ipopt {mach.get("ipopt")}, '
             f'do-mpc {mach.get("do_mpc")}; load {_load(mach.get("load_average"))} -> '
             f'{_load(result.get("load_average_end"))}',
             f'{_probe(mach.get("speed_probe"))} (start) -> '
             f'{_probe(result.get("speed_probe_end"))} (end)',
             f'MPC solve ms (100 Hz, pipeline, {result.get("mpc_solves")} solves): p50 '
             f'{_f(s.get("p50"))}  p99 {_f(s.get("p99"))}  max {_f(s.get("max"))} (CPU p50 '
             f'{_f(result.get("mpc_cpu_ms", {}).get("p50"))}); real-time factor '
             f'{_f(result.get("realtime_factor"))}',
             'deadline misses: ' + ', '.join(
                 f'{k} Hz {v["count"]}/{v["solves"]}'
                 for k, v in sorted(result.get('deadline_misses', {}).items(),
                                    key=lambda kv: float(kv[0])))]
    for phases, p in result.get('phases', {}).items():
        ps = p.get('mpc_solve_ms', {})
        rtf = ', '.join(f'{k} {_f(v)}' for k, v in p.get('realtime_factor', {}).items())
        lines.append(f'phases {phases} (100 Hz): solve ms p50 {_f(ps.get("p50"))}  p99 '
                     f'{_f(ps.get("p99"))}  max {_f(ps.get("max"))}; deadline misses '
                     f'{p.get("deadline_misses")}/{p.get("solves")}; real-time factor {rtf}')
    base = result.get('baseline', {})
    if base:
        lines.append(f'{"formulation":<18}{"solve p50 ms":>14}{"ratio":>8}{"step p50 ms":>13}'
                     f'{"iters":>7}{"max |dtau| N·m":>16}')
        for name in BASELINES:
            if name not in base:
                continue
            e = base[name]
            agree = e.get('agreement_vs_casadi_ipopt', {}) or {}
            lines.append(f'{name:<18}{_f(e["solve_ms_p50"]):>14}{_f(e["ratio"], 1):>8}'
                         f'{_f(e["step_ms_p50"]):>13}{_f(e["iterations_p50"], 0):>7}'
                         f'{_g(agree.get("plan_torque_max_abs_nm")):>16}')
    lines += _phase_lines(result.get('phase_baseline', {}))
    scaling = result.get('scaling', {})
    if scaling.get('horizon'):
        lines.append('horizon N: ' + ', '.join(
            f'{p["knots"]}: p50 {_f(p["solve_ms"]["p50"])} ms' for p in scaling['horizon']))
    if scaling.get('rate'):
        lines.append('rate Hz: ' + ', '.join(
            f'{p["rate_hz"]:g}: p50 {_f(p["solve_ms"]["p50"])} p99 {_f(p["solve_ms"]["p99"])}'
            f' ms, misses {p["deadline_misses"]}/{p["solves"]}' for p in scaling['rate']))
    for note in result.get('notes', []):
        lines.append(f'note: {note}')
    return '\n'.join(lines)


def _phase_lines(ds: Mapping[str, Any]) -> list[str]:
    """``format_table``'s lines of the double-support side-by-side."""
    if not ds:
        return []
    tol = ds.get('ipopt_tolerances', {})
    lines = [f'double support ({", ".join(ds.get("trials", []))}, N = {ds.get("knots")}): '
             f'{ds.get("samples")} of {ds.get("nlps_recorded")} NLPs, '
             f'{ds.get("double_support_nlps")} in double support; IPOPT tol '
             f'{tol.get("tol", math.nan):g} for all',
             f'{"formulation":<18}{"solve p50 ms":>14}{"p99":>9}{"ratio":>8}{"iters":>7}'
             f'{"solved":>8}{"max |dtau| N·m":>16}{"cost rel":>10}']
    for name in PHASE_BASELINES:
        if name not in ds:
            continue
        e = ds[name]
        agree = e.get('agreement_vs_ours', {}) or {}
        lines.append(f'{name:<18}{_f(e["solve_ms_p50"]):>14}{_f(e["solve_ms"]["p99"]):>9}'
                     f'{_f(e["ratio"], 1):>8}{_f(e["iterations_p50"], 0):>7}'
                     f'{e["successes"]:>5}/{ds.get("samples", 0):<2}'
                     f'{_g(agree.get("plan_torque_max_abs_nm")):>16}'
                     f'{_g(agree.get("cost_rel_diff_max")):>10}')
    for pre in ds.get('presolves', []):
        lines.append(f'presolve ({pre["trial"]}, cold start): ' + ', '.join(
            f'{n} cost {v["cost"]:.5g} ({v["iterations"]} it, '
            f'{_g(v["plan_torque_max_abs_nm_vs_ours"])} N·m from ours)'
            for n, v in pre.items() if isinstance(v, dict)))
    ratio = ds.get('ratio_ours_textbook_do_mpc', [])
    conf = ds.get('configured', {})
    per_trial = [v for k, v in conf.items() if isinstance(v, dict)]
    if ratio:
        text = ' : '.join(_f(r, 1) for r in ratio)
        lines.append(f'ours : textbook : do-mpc = {text} (solve p50)' + ''.join(
            f'; {conf.get("solver")} per control step on the same steps p50 '
            f'{_f(v["solve_ms"]["p50"])} p99 {_f(v["solve_ms"]["p99"])} ms'
            for v in per_trial))
    return lines


def _phase_markdown(ds: Mapping[str, Any]) -> list[str]:
    """``markdown_tables``' table of the double-support side-by-side."""
    if not ds:
        return []
    lines = ['', '| double support: formulation | solve p50 (ms) | p99 | ratio | step p50 (ms) | '
             'iterations p50 | solved | max abs torque diff vs ours (N·m): plan | applied | '
             'cost rel diff max |', '|---|---|---|---|---|---|---|---|---|---|']
    for name in PHASE_BASELINES:
        if name not in ds:
            continue
        e = ds[name]
        agree = e.get('agreement_vs_ours')
        cells = ([_g(agree['plan_torque_max_abs_nm']), _g(agree['applied_torque_max_abs_nm']),
                  _g(agree['cost_rel_diff_max'])] if agree else ['reference'] * 3)
        lines.append(f'| {name} | {_f(e["solve_ms_p50"])} | {_f(e["solve_ms"]["p99"])} | '
                     f'{_f(e["ratio"], 1)} | {_f(e["step_ms_p50"])} | '
                     f'{_f(e["iterations_p50"], 0)} | {e["successes"]} / {ds["samples"]} | '
                     + ' | '.join(cells) + ' |')
    lines += ['', '| double support: closed loop (same plans) | solver | solve p50 (ms) | p99 | '
              'max | iterations p50 | held / solves |', '|---|---|---|---|---|---|---|']
    loops = [(t, 'ipopt', v) for t, v in ds.get('closed_loop_ipopt', {}).items()]
    conf = ds.get('configured', {})
    loops += [(t, conf.get('solver'), v) for t, v in conf.items() if isinstance(v, dict)]
    for trial, solver, v in loops:
        s = v['solve_ms']
        lines.append(f'| {trial} | {solver} | {_f(s["p50"])} | {_f(s["p99"])} | '
                     f'{_f(s["max"])} | {_f(v["iterations_p50"], 0)} | {v["failures"]} / '
                     f'{v["solves"]} |')
    return lines


def _load(values: Any) -> str:
    return '-' if not values else '/'.join(f'{v:.2f}' for v in values)


def markdown_tables(result: Mapping[str, Any]) -> str:
    """Markdown tables of the baseline side-by-side and the scaling (for BENCH.md)."""
    lines = ['| formulation | solve p50 (ms) | ratio | step p50 (ms) | iterations p50 | '
             'max abs torque diff vs CasADi+IPOPT (N·m) |', '|---|---|---|---|---|---|']
    base = result.get('baseline', {})
    for name in BASELINES:
        if name in base:
            e = base[name]
            agree = e.get('agreement_vs_casadi_ipopt', {}) or {}
            diff = _g(agree.get('plan_torque_max_abs_nm')) if agree else 'reference'
            lines.append(f'| {name} | {_f(e["solve_ms_p50"])} | {_f(e["ratio"], 1)} | '
                         f'{_f(e["step_ms_p50"])} | {_f(e["iterations_p50"], 0)} | {diff} |')
    lines += _phase_markdown(result.get('phase_baseline', {}))
    lines += ['', '| knots N | solve p50 (ms) | p99 | max | iterations p50 | failures | '
              'FATROP p50 (ms) | CasADi+IPOPT p50 (ms) | ratio | do-mpc p50 (ms) | ratio |',
              '|---|---|---|---|---|---|---|---|---|---|---|']
    for p in result.get('scaling', {}).get('horizon', []):
        b = p.get('baselines', {})
        tb, dm = b.get('casadi_ipopt', {}), b.get('do_mpc', {})
        fat = p.get('fatrop_solve_ms', {}).get('p50', p['solve_ms']['p50'])
        lines.append(f'| {p["knots"]} | {_f(p["solve_ms"]["p50"])} | {_f(p["solve_ms"]["p99"])}'
                     f' | {_f(p["solve_ms"]["max"])} | {_f(p["iterations_p50"], 0)} | '
                     f'{p["failures"]} | {_f(fat)} | {_f(tb.get("solve_ms_p50"))} | '
                     f'{_f(tb.get("ratio"), 0)} | {_f(dm.get("solve_ms_p50"))} | '
                     f'{_f(dm.get("ratio"), 0)} |')
    lines += ['', '| rate (Hz) | deadline (ms) | solve p50 (ms) | p99 | max | misses / solves '
              '| real-time factor (min) |', '|---|---|---|---|---|---|---|']
    for p in result.get('scaling', {}).get('rate', []):
        s = p['solve_ms']
        lines.append(f'| {p["rate_hz"]:g} | {_f(p["deadline_ms"])} | {_f(s["p50"])} | '
                     f'{_f(s["p99"])} | {_f(s["max"])} | {p["deadline_misses"]} / '
                     f'{p["solves"]} | {_f(p["realtime_factor_min"])} |')
    speed = result.get('speed')
    if speed:
        lines += ['', '| variant | wall p50 (ms) | p99 | max | CPU p50 (ms) | CPU p99 | '
                  'iterations p50 | held (failed) solves | RMS vs IPOPT (deg, max) |',
                  '|---|---|---|---|---|---|---|---|---|']
        for name, e in speed.items():
            if isinstance(e, dict):
                s, c = e['solve_ms'], e['cpu_ms']
                lines.append(f'| {name} | {_f(s["p50"])} | {_f(s["p99"])} | {_f(s["max"])} | '
                             f'{_f(c["p50"])} | {_f(c["p99"])} | {_f(e["iterations_p50"], 0)} | '
                             f'{e["failures"]} / {e["solves"]} | '
                             f'{_f(e["rms_vs_ipopt_deg_max"], 3)} |')
    return '\n'.join(lines)


def plot_scaling(result: Mapping[str, Any], path: Path) -> Path:
    """Solve time against horizon length and control rate (PNG, matplotlib Agg)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    scaling = result.get('scaling', {})
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    hz = scaling.get('horizon', [])
    if hz:
        n = [p['knots'] for p in hz]
        solver = hz[0].get('solver', 'ours')
        for key, style in (('p50', 'o-'), ('p99', 's--')):
            ax1.plot(n, [p['solve_ms'][key] for p in hz], style, label=f'ours ({solver}) {key}')
        fat = [(p['knots'], p['fatrop_solve_ms']['p50']) for p in hz if 'fatrop_solve_ms' in p]
        if fat:
            ax1.plot(*zip(*fat, strict=True), 'd-.', label='ours (fatrop, converged) p50')
        for base, style in (('casadi_ipopt', 'v:'), ('do_mpc', '^:')):
            pts = [(p['knots'], p['baselines'][base]['solve_ms_p50']) for p in hz
                   if base in p.get('baselines', {})]
            if pts:
                ax1.plot(*zip(*pts, strict=True), style, label=f'{base} p50')
        head = result.get('mpc_solve_ms')
        knots_default = result.get('configuration', {}).get('mpc', {}).get('knots')
        if head and knots_default:
            ax1.plot([knots_default], [head['p50']], 'k*', markersize=11,
                     label='ours p50, default (JIT, 100 Hz pipeline)')
        ax1.set_xscale('log')
        ax1.set_yscale('log')
        ax1.set_xlabel('horizon intervals N')
        ax1.set_ylabel('solve time (ms)')
        ax1.set_title('horizon (closed loop, no JIT)')
        ax1.grid(True, which='both', alpha=0.3)
        ax1.legend(fontsize=8)
    rate = scaling.get('rate', [])
    if rate:
        r = [p['rate_hz'] for p in rate]
        ax2.plot(r, [p['solve_ms']['p50'] for p in rate], 'o-', label='p50')
        ax2.plot(r, [p['solve_ms']['p99'] for p in rate], 's--', label='p99')
        ax2.plot(r, [p['solve_ms']['max'] for p in rate], 'x:', label='max')
        ax2.plot(r, [1e3 / x for x in r], 'k-', alpha=0.5, label='deadline (period)')
        ax2.set_xlabel('control rate (Hz)')
        ax2.set_ylabel('solve time (ms)')
        ax2.set_title('control rate (pipeline, default configuration)')
        ax2.grid(True, alpha=0.3)
        ax2.legend(fontsize=8)
    mach = result.get('machine', {})
    fig.suptitle(f'gait-sim bench: {mach.get("cpu_model", "")}, {mach.get("cores", "")} cores, '
                 f'load {_load(mach.get("load_average"))}', fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
