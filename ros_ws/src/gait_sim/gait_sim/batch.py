"""Batch studies: every trial x every combination of a settings grid, one ``run_pipeline`` each.

A batch is ``trials x settings``; every pair is an independent run writing
``DIR/runs/<trial>__<setting>/`` (the ``gait-sim run`` outputs). After all runs the batch
writes ``DIR/results.csv`` and ``DIR/results.md`` (one row per run, ordered by trial then
setting, never by completion), ``DIR/summary.md`` (mean and sample std over trials per
setting, the best setting by a chosen metric) and ``DIR/rms_by_setting.png``.

**Grid.** A YAML map of ``key: [values...]``. Keys are ``<node>.<param>`` (node names are the
node classes' ``NAME``: ``mocap_playback``, ``reference``, ``mpc``, ``plant``, ``recorder``),
``*.<param>`` (every node that declares the parameter: ``'*.model.parameter_set'`` gives all
nodes one subject model) or a run-level key (``mode``, ``steps``, ``mass_kg``, ``height_m``).
The whole grid is validated before any run (ROS 2 types, as ``gait_sim.params`` checks them).

**Resumable.** A run is complete when its done-file ``batch_done.json`` (written atomically,
after ``metrics.json``, figures and report) holds the run's fingerprint (trial file, setting,
base values, config file content) and ``metrics.json`` parses. Re-running a batch skips
complete runs; any other run directory (half-written, failed, stale) is removed and redone.

**Executors.** ``inline`` (this process, sequential), ``processes``
(``ProcessPoolExecutor``, spawn context) or ``dask`` (``distributed.Client`` on a scheduler
address, or a ``LocalCluster``); results are gathered as they finish. Runs of a Dask cluster
must see ``DIR`` on a shared file system. The solve-time columns (``TIMING_COLUMNS``) are
wall-clock measurements and differ between any two executions; every other column is
deterministic.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import io
import itertools
import json
import math
import os
import re
import shutil
import statistics
import sys
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from gait_contract.errors import GaitInputError
from gait_contract.joints import SEGMENTS
from gait_sim import params as _params
from gait_sim.pipeline import MODES, RunRequest
from gait_sim.validation import KNEE_COLUMN, out_of_band

__all__ = [
    'DONE_FILE',
    'EXECUTORS',
    'METRIC_COLUMNS',
    'RUN_KEYS',
    'TIMING_COLUMNS',
    'BatchResult',
    'Grid',
    'GridAxis',
    'RunRecord',
    'RunTask',
    'Setting',
    'Trial',
    'execute_task',
    'is_complete',
    'load_grid',
    'parse_grid',
    'parse_settings',
    'plan_batch',
    'resolve_trials',
    'run_batch',
    'step_time_s',
]

RUN_KEYS: tuple[str, ...] = ('mode', 'steps', 'mass_kg', 'height_m')
"""Grid keys that set a ``RunRequest`` field rather than a node parameter."""

WILDCARD = '*'
"""Node part of a grid key that applies to every node declaring the parameter."""

DEFAULT_TRIAL = 'default'
"""The word that names the bundled default gait among the trials."""

_RESERVED: dict[str, str] = {
    'mocap_file': 'the batch sets it from each trial (give the trials as MOCAP arguments)',
    'output_dir': 'the batch writes each run to DIR/runs/<run>/bag',
}
"""Node parameters the batch sets itself; a grid may not vary them."""

DONE_FILE = 'batch_done.json'
"""Written last (atomically) in a run directory: the run is complete."""

LEG_SEGMENTS: tuple[str, ...] = SEGMENTS[1:]
"""The four leg segments (``SEGMENTS`` lists the trunk first); the seed publishes only these."""

RMS_COLUMNS: tuple[str, ...] = tuple(f'rms_{s}' for s in SEGMENTS)
"""Raw RMS vs mocap per segment (deg), order ``SEGMENTS``."""

TIMING_COLUMNS: tuple[str, ...] = ('solve_ms_p50', 'solve_ms_p99')
"""Wall-clock measurements: they differ between two executions of the same run."""

METRIC_COLUMNS: tuple[str, ...] = (
    *RMS_COLUMNS, 'rms_mean', 'rms_leg_max', 'rms_seed_mean', 'endpoint_max_deg', KNEE_COLUMN,
    *TIMING_COLUMNS, 'mpc_failures',
)
"""Numeric result columns (lower is better for all): ``rms_mean`` is the mean raw RMS of the
four leg segments, ``rms_leg_max`` the largest of the four (a setting that trades one segment
for another scores worse by it), ``rms_seed_mean`` the mean of the seed-style (smoothed) RMS,
``endpoint_max_deg`` the largest |end-point error| over steps and segments (deg),
``swing_knee_err_deg`` the largest |model - capture| peak swing knee flexion (deg),
``mpc_failures`` the MPC's failed solves."""

EXECUTORS: tuple[str, ...] = ('inline', 'processes', 'dask')

RunFn = Callable[..., Any]
"""``run_fn(request, progress=False) -> outcome`` (``run_pipeline``'s signature); the outcome
has ``interrupted`` and the run must have written ``out_dir/metrics.json``."""


# -- grid ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GridAxis:
    """One grid key with its values (already type-checked)."""

    key: str
    """As written in the grid, e.g. ``mpc.mpc.weights.effort`` or ``steps``."""
    values: tuple[Any, ...]
    targets: tuple[tuple[str, str], ...] = ()
    """``(node, parameter)`` pairs the key sets; empty for a run-level key."""


@dataclass(frozen=True)
class Setting:
    """One combination of grid values: ``((key, value), ...)`` in grid key order."""

    values: tuple[tuple[str, Any], ...]
    targets: tuple[tuple[tuple[str, str], ...], ...] = ()
    """Per value, the ``(node, parameter)`` pairs it sets (empty for a run-level key)."""

    @property
    def digest(self) -> str:
        """8 hex digits of SHA-256 over the canonical JSON of the values (order-free)."""
        text = json.dumps(sorted(self.values, key=lambda kv: kv[0]), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:8]

    @property
    def slug(self) -> str:
        """Readable, file-name safe name: ``effort=1.0_parameter_set=seed-<digest>``."""
        if not self.values:
            return 'base'
        text = '_'.join(f'{k.rsplit(".", 1)[-1]}={_text(v)}' for k, v in self.values)
        return f'{_safe(text)[:48]}-{self.digest}'

    def as_dict(self) -> dict[str, Any]:
        """``{grid key: value}``."""
        return dict(self.values)

    def apply(self, base: RunRequest) -> RunRequest:
        """``base`` with this setting's run-level fields and node overrides."""
        fields: dict[str, Any] = {}
        overrides: dict[str, dict[str, Any]] = {n: dict(p) for n, p in base.overrides.items()}
        order = sorted(range(len(self.values)),  # wildcards first: a named node wins
                       key=lambda i: not self.values[i][0].startswith(WILDCARD + '.'))
        targets = self.targets or ((),) * len(self.values)
        for i in order:
            key, value = self.values[i]
            if key in RUN_KEYS:
                fields[key] = value
            for node, param in targets[i]:
                overrides.setdefault(node, {})[param] = value
        return RunRequest(**{**_request_fields(base), **fields, 'overrides': overrides})


@dataclass(frozen=True)
class Grid:
    """The validated grid; ``settings()`` is the product in key order (last key fastest)."""

    axes: tuple[GridAxis, ...] = ()

    def settings(self) -> tuple[Setting, ...]:
        """Every combination; one empty setting (the base) for an empty grid."""
        keys = tuple(a.key for a in self.axes)
        targets = tuple(a.targets for a in self.axes)
        return tuple(Setting(tuple(zip(keys, combo, strict=True)), targets)
                     for combo in itertools.product(*(a.values for a in self.axes)))

    @property
    def keys(self) -> tuple[str, ...]:
        """Grid keys in file order."""
        return tuple(a.key for a in self.axes)


def _node_classes(node_classes: Iterable[type] | None) -> tuple[type, ...]:
    if node_classes is not None:
        return tuple(node_classes)
    try:
        return _params.graph_node_classes()
    except ImportError as err:  # a node package missing from the install
        raise GaitInputError(f'cannot load the node graph to check the grid: {err}') from None


def _check_run_value(key: str, value: Any) -> Any:
    """A run-level grid value, converted (``steps`` int, ``mass_kg``/``height_m`` float)."""
    from gait_sim.pipeline import _validate

    if key == 'mode':
        if value not in MODES:
            raise GaitInputError(f'{value!r}: expected one of {", ".join(MODES)}')
        return value
    if key == 'steps':
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise GaitInputError(f'{value!r}: expected an integer >= 1')
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GaitInputError(f'{value!r}: expected a number')
    try:  # the pipeline's ranges; its message names the CLI flag, keep only the range
        _validate(RunRequest(out_dir=Path('.'), **{key: float(value)}))
    except GaitInputError as err:
        raise GaitInputError(f'{value!r}: {str(err).partition(": ")[2]}') from None
    return float(value)


def parse_settings(items: Sequence[str], source: str = '--set') -> Setting:
    """``KEY=VALUE`` items -> one ``Setting``, checked as a grid is (values parsed as YAML).

    The keys of a grid: ``<node>.<param>``, ``*.<param>`` (every node that declares it) or a
    run-level key (``RUN_KEYS``). Used by ``gait-sim run --set`` and the experiment driver.

    Raises:
        GaitInputError: one line: an item without ``=``, a key given twice, or what
            ``parse_grid`` refuses.
    """
    tree: dict[str, list[Any]] = {}
    for item in items:
        key, eq, text = item.partition('=')
        if not eq or not key:
            raise GaitInputError(f'{source} {item!r}: expected KEY=VALUE')
        if key in tree:
            raise GaitInputError(f'{source} {key}: given twice')
        try:
            tree[key] = [yaml.safe_load(text)]
        except yaml.YAMLError as err:
            problem = str(err).splitlines()[0]
            raise GaitInputError(f'{source} {key}: not a YAML value ({problem})') from None
    (setting,) = parse_grid(tree, source=source).settings()
    return setting


def parse_grid(
    tree: Any, node_classes: Iterable[type] | None = None, source: str = 'grid'
) -> Grid:
    """Validate a grid mapping (see the module docstring); nested maps flatten with dots.

    Args:
        tree: ``{key: [values...]}`` as loaded from YAML; ``None`` is the empty grid.
        node_classes: classes with ``NAME`` and ``PARAMETERS``; default the graph's five.
        source: what to name in errors (the file).

    Raises:
        GaitInputError: one line naming the key: unknown node or key, undeclared or reserved
            parameter, a value of the wrong type, an empty or duplicated list of values.
    """
    if tree is None:
        return Grid()
    if not isinstance(tree, Mapping):
        raise GaitInputError(f'{source}: expected a map of "<node>.<param>: [values...]"')
    flat = _params.flatten({str(k): v for k, v in tree.items()})
    declared = {cls.NAME: dict(cls.PARAMETERS) for cls in _node_classes(node_classes)}
    axes = []
    for key, raw in flat.items():
        def fail(problem: str, key: str = key) -> GaitInputError:
            return GaitInputError(f'{source}: grid key {key!r}: {problem}')

        if not isinstance(raw, list):
            raise fail(f'expected a list of values, got {raw!r}')
        if not raw:
            raise fail('empty list of values')
        targets: tuple[tuple[str, str], ...] = ()
        if key in RUN_KEYS:
            def check(v: Any, k: str = key) -> Any:
                return _check_run_value(k, v)
        else:
            node, dot, param = key.partition('.')
            if not dot or not param:
                raise fail(f'expected <node>.<param>, {WILDCARD}.<param> or one of '
                           f'{", ".join(RUN_KEYS)}')
            if node != WILDCARD and node not in declared:
                raise fail(f'unknown node {node!r} (nodes: {", ".join(sorted(declared))}; '
                           f'or {WILDCARD} for all)')
            if param in _RESERVED:
                raise fail(f'{param} cannot vary in a batch: {_RESERVED[param]}')
            nodes = [n for n in declared if param in declared[n]] if node == WILDCARD else (
                [node] if param in declared[node] else [])
            if not nodes:
                where = 'no node' if node == WILDCARD else f'node {node}'
                raise fail(f'{where} declares parameter {param!r}')
            targets = tuple((n, param) for n in nodes)
            default = declared[nodes[0]][param]
            for n in nodes[1:]:
                if _params.parameter_type(declared[n][param]) != _params.parameter_type(default):
                    raise fail(f'nodes {nodes[0]} and {n} declare {param!r} with different types')

            def check(v: Any, p: str = param, d: Any = default, n: str = nodes[0]) -> Any:
                return _params.check_parameter(f'{n}.{p}', d, v)
        values = []
        for v in raw:
            try:
                values.append(check(v))
            except GaitInputError as err:
                raise fail(str(err)) from None
        seen: set[str] = set()
        for v in values:
            canon = json.dumps(v)
            if canon in seen:
                raise fail(f'value {v!r} appears twice')
            seen.add(canon)
        axes.append(GridAxis(key, tuple(values), targets))
    return Grid(tuple(axes))


def load_grid(path: str | Path, node_classes: Iterable[type] | None = None) -> Grid:
    """Read and validate a grid YAML file (``parse_grid``); ``GaitInputError`` on any problem."""
    p = Path(path)
    try:
        tree = yaml.safe_load(p.read_text(encoding='utf-8'))
    except OSError as err:
        raise GaitInputError(f'{p}: cannot read grid file ({err.strerror})') from None
    except UnicodeDecodeError:
        raise GaitInputError(f'{p}: not a UTF-8 text file') from None
    except yaml.YAMLError as err:
        raise GaitInputError(f'{p}: not valid YAML ({err})'.replace('\n', ' ')) from None
    return parse_grid(tree, node_classes, source=str(p))


# -- trials ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Trial:
    """One motion-capture input; ``mocap`` ``None`` is the bundled default gait."""

    name: str
    """Run-directory prefix (file stem, made unique)."""
    mocap: Path | None


def _is_glob(text: str) -> bool:
    return any(c in text for c in '*?[')


def _expand(entry: str, base: Path | None, origin: str) -> list[Path | None]:
    if entry == DEFAULT_TRIAL:
        return [None]
    path = Path(entry).expanduser()
    if base is not None and not path.is_absolute():
        path = base / path
    if _is_glob(entry):
        found = sorted(Path(p) for p in glob.glob(str(path), recursive=True))
        files = [p for p in found if p.is_file()]
        if not files:
            raise GaitInputError(f'{origin}{entry}: no motion-capture file matches')
        return list(files)
    if path.is_dir():
        raise GaitInputError(f'{origin}{entry}: is a directory (give files or a glob like '
                             f'{entry.rstrip("/")}/*.bvh)')
    return [path]  # a missing file fails its runs (reported in the table)


def resolve_trials(
    entries: Sequence[str] = (), list_file: str | Path | None = None
) -> tuple[Trial, ...]:
    """Trials from paths, globs and ``default``, then the lines of ``list_file``.

    A list file has one entry per line (``#`` comments and blank lines ignored); its relative
    paths and globs are relative to the list file's folder. Globs are sorted; duplicates (same
    resolved path) are dropped; a glob that matches nothing is an error. Names are file stems,
    with ``-<hash>`` of the path added where two stems collide.

    Raises:
        GaitInputError: no trials, unreadable list file, a glob without matches, a folder.
    """
    paths: list[Path | None] = []
    for entry in entries:
        paths += _expand(entry, None, '')
    if list_file is not None:
        lf = Path(list_file)
        try:
            lines = lf.read_text(encoding='utf-8').splitlines()
        except OSError as err:
            raise GaitInputError(f'{lf}: cannot read trial list ({err.strerror})') from None
        except UnicodeDecodeError:
            raise GaitInputError(f'{lf}: not a UTF-8 text file') from None
        for number, line in enumerate(lines, 1):
            entry = line.split('#', 1)[0].strip()
            if entry:
                paths += _expand(entry, lf.parent, f'{lf}:{number}: ')
    unique: dict[str, Path | None] = {}
    for p in paths:
        unique.setdefault('' if p is None else str(p.resolve()), p)
    if not unique:
        raise GaitInputError('no trials: give MOCAP files or globs, "default", or --list FILE')
    stems = [DEFAULT_TRIAL if p is None else _safe(p.stem) for p in unique.values()]
    trials = []
    for (key, p), stem in zip(unique.items(), stems, strict=True):
        name = stem if stems.count(stem) == 1 else (
            f'{stem}-{hashlib.sha256(key.encode()).hexdigest()[:6]}')
        trials.append(Trial(name, p))
    return tuple(trials)


# -- one run ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunTask:
    """One run of the batch (picklable: it travels to worker processes)."""

    run_id: str
    """``<trial>__<setting slug>``: the folder under ``DIR/runs``."""
    trial: Trial
    setting: Setting
    request: RunRequest
    fingerprint: str
    """SHA-256 of what determines the run (trial path, setting, base values, config bytes)."""
    run_fn: RunFn | None = None
    """``None`` = ``gait_sim.pipeline.run_pipeline``."""

    @property
    def run_dir(self) -> Path:
        """The run's output folder."""
        return Path(self.request.out_dir)


@dataclass(frozen=True)
class RunRecord:
    """What became of one run."""

    run_id: str
    status: str
    """``ok`` or ``failed``."""
    error: str = ''
    """One line for a failed run."""
    resumed: bool = False
    """Complete from an earlier batch; not run again."""
    wall_s: float = 0.0


def _one_line(err: BaseException) -> str:
    text = str(err) if isinstance(err, GaitInputError) else f'{type(err).__name__}: {err}'
    text = ' '.join(text.split())
    return text if len(text) <= 300 else text[:297] + '...'


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return None


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    tmp.write_text(text, encoding='utf-8')
    os.replace(tmp, path)


def is_complete(task: RunTask) -> bool:
    """The run's done-file matches its fingerprint and its ``metrics.json`` parses."""
    done = _read_json(task.run_dir / DONE_FILE)
    if not isinstance(done, dict) or done.get('fingerprint') != task.fingerprint:
        return False
    return isinstance(_read_json(task.run_dir / 'metrics.json'), dict)


def _clear(run_dir: Path) -> None:
    (run_dir / DONE_FILE).unlink(missing_ok=True)  # first: a crash mid-removal stays incomplete
    if run_dir.exists():
        shutil.rmtree(run_dir)


def _default_run_fn(request: RunRequest, progress: bool = False) -> Any:
    from gait_sim.pipeline import run_pipeline

    return run_pipeline(request, progress=progress)


def execute_task(task: RunTask) -> RunRecord:
    """Run one task in this process: clear its folder, run, write the done-file last.

    Any exception of the run becomes a ``failed`` record with its one-line error (the batch
    goes on); only ``KeyboardInterrupt`` escapes.
    """
    t0 = time.perf_counter()
    run_fn = task.run_fn or _default_run_fn
    try:
        _clear(task.run_dir)
        outcome = run_fn(task.request, progress=False)
        if getattr(outcome, 'interrupted', False):
            raise GaitInputError('interrupted')
        if not isinstance(_read_json(task.run_dir / 'metrics.json'), dict):
            raise GaitInputError(f'{task.run_dir}: the run wrote no valid metrics.json')
    except Exception as err:
        return RunRecord(task.run_id, 'failed', _one_line(err),
                         wall_s=time.perf_counter() - t0)
    wall_s = time.perf_counter() - t0
    _write_atomic(task.run_dir / DONE_FILE, json.dumps(
        {'run_id': task.run_id, 'fingerprint': task.fingerprint, 'status': 'ok',
         'wall_s': wall_s}, sort_keys=True, indent=2) + '\n')
    return RunRecord(task.run_id, 'ok', wall_s=wall_s)


def _request_fields(req: RunRequest) -> dict[str, Any]:
    from dataclasses import fields

    return {f.name: getattr(req, f.name) for f in fields(req)}


def _file_digest(path: Path | None) -> str | None:
    if path is None:
        return None
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as err:
        raise GaitInputError(f'{path}: cannot read parameter file ({err.strerror})') from None


def plan_batch(
    trials: Sequence[Trial], grid: Grid, out_dir: str | Path, *,
    base: RunRequest | None = None, run_fn: RunFn | None = None,
) -> tuple[RunTask, ...]:
    """Every ``trial x setting`` task, ordered by trial then setting.

    ``base`` supplies what no grid key sets (``config``, ``steps``, ``mode``, ...; its
    ``out_dir`` and ``mocap`` are replaced per run).
    """
    base = base or RunRequest(out_dir=Path(out_dir))
    runs = Path(out_dir).resolve() / 'runs'  # absolute: workers may have another cwd
    config = None if base.config is None else Path(base.config).resolve()
    config_digest = _file_digest(config)
    tasks = []
    for trial in trials:
        mocap = None if trial.mocap is None else Path(trial.mocap).resolve()
        for setting in grid.settings():
            run_id = f'{trial.name}__{setting.slug}'
            req = setting.apply(RunRequest(**{
                **_request_fields(base), 'out_dir': runs / run_id, 'mocap': mocap,
                'config': config}))
            identity = {
                'mocap': None if mocap is None else str(mocap),
                'setting': [list(kv) for kv in setting.values],
                'config_sha256': config_digest,
                'request': {k: v for k, v in _request_fields(req).items()
                            if k not in ('out_dir', 'mocap', 'config')},
            }
            fingerprint = hashlib.sha256(
                json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()
            tasks.append(RunTask(run_id, trial, setting, req, fingerprint, run_fn))
    ids = [t.run_id for t in tasks]
    if len(set(ids)) != len(ids):  # pragma: no cover - needs a digest collision
        raise GaitInputError('two runs of the batch map to one folder; rename a trial file')
    return tuple(tasks)


# -- executors -------------------------------------------------------------------------------
def _failed(task: RunTask, err: BaseException) -> RunRecord:
    return RunRecord(task.run_id, 'failed', _one_line(err))


def _run_inline(tasks: Sequence[RunTask], _workers: int, _scheduler: str | None
                ) -> Iterator[RunRecord]:
    for task in tasks:
        yield execute_task(task)


def _pool_round(tasks: Sequence[RunTask], workers: int, broken: list[RunTask] | None
                ) -> Iterator[RunRecord]:
    """One process pool over ``tasks``; runs lost to a dead worker go to ``broken`` (if given)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=workers,
                               mp_context=multiprocessing.get_context('spawn'))
    try:
        futures = {pool.submit(execute_task, t): t for t in tasks}
        for fut in as_completed(futures):
            try:
                yield fut.result()
            except BrokenProcessPool as err:
                if broken is None:
                    yield _failed(futures[fut], err)
                else:
                    broken.append(futures[fut])
            except Exception as err:  # pickling and the like
                yield _failed(futures[fut], err)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run_processes(tasks: Sequence[RunTask], workers: int, _scheduler: str | None
                   ) -> Iterator[RunRecord]:
    """A spawn ``ProcessPoolExecutor`` of ``workers`` processes.

    A dead worker breaks the whole pool, so the runs it took down are retried one per fresh
    single-worker pool: a crash then is the run's own.
    """
    broken: list[RunTask] = []
    yield from _pool_round(tasks, workers, broken)
    for task in sorted(broken, key=tasks.index):
        yield from _pool_round([task], 1, None)


def _run_dask(tasks: Sequence[RunTask], workers: int, scheduler: str | None
              ) -> Iterator[RunRecord]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise GaitInputError("Dask executors need Dask: pip install 'dask[distributed]'"
                             ) from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout='10s')
        except (OSError, TimeoutError, ValueError) as err:
            raise GaitInputError(f'cannot reach Dask scheduler {scheduler}: '
                                 f'{" ".join(str(err).split())}') from None
    try:
        tag = uuid.uuid4().hex[:8]  # keys unique per batch on a long-lived scheduler
        futures = {client.submit(execute_task, t, pure=False, key=f'gait-{tag}-{t.run_id}'): t
                   for t in tasks}
        for fut in as_completed(list(futures)):
            task = futures.pop(fut)
            try:
                record = fut.result()
            except Exception as err:  # KilledWorker and the like
                record = _failed(task, err)
            fut.release()  # a result in hand: a worker lost later must not redo this run
            yield record
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


_EXECUTOR_FNS = {'inline': _run_inline, 'processes': _run_processes, 'dask': _run_dask}


# -- results ---------------------------------------------------------------------------------
def _num(value: Any) -> float | None:
    if value is None or isinstance(value, bool):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def _mean(values: Iterable[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return statistics.fmean(vals) if vals else None


def metric_row(metrics: Mapping[str, Any]) -> dict[str, float | None]:
    """The ``METRIC_COLUMNS`` of one run from its ``metrics.json`` content (deg, ms)."""
    from gait_record.metrics import endpoint_max_deg

    rms = metrics.get('rms_deg') or {}
    seed = metrics.get('rms_deg_seed_style') or {}
    mpc = metrics.get('mpc') or {}
    ends = [v for v in endpoint_max_deg(metrics).values() if v is not None]
    row: dict[str, float | None] = {f'rms_{s}': _num(rms.get(s)) for s in SEGMENTS}
    legs = [_num(rms.get(s)) for s in LEG_SEGMENTS]
    known = [v for v in legs if v is not None]
    row['rms_mean'] = _mean(legs)
    row['rms_leg_max'] = max(known) if len(known) == len(legs) else None
    row['rms_seed_mean'] = _mean(_num(seed.get(s)) for s in LEG_SEGMENTS)
    row['endpoint_max_deg'] = max(ends) if ends else None
    row[KNEE_COLUMN] = _num((metrics.get('gait_lab') or {}).get(
        'swing_knee_peak_error_max_deg'))
    row['solve_ms_p50'] = _num(mpc.get('solve_ms_p50'))
    row['solve_ms_p99'] = _num(mpc.get('solve_ms_p99'))
    row['mpc_failures'] = _num(mpc.get('failures'))
    return row


def step_time_s(metrics: Mapping[str, Any]) -> float | None:
    """Mean duration of a run's steps (s), from its ``metrics.json`` content (``None``: none).

    The steps are the capture's (each step's time between its detected heel strikes), so a
    trial has the same step time in every setting's run; ``validation.pace_of`` reads it.
    """
    steps = [_num(s.get('duration')) for s in metrics.get('steps') or []
             if isinstance(s, Mapping)]
    return _mean(steps)


def _text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def _safe(text: str) -> str:
    return re.sub(r'[^A-Za-z0-9_.=+-]+', '-', text).strip('-') or 'x'


def _csv_cell(value: Any) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return repr(value)
    return _text(value)


def _md_cell(value: Any, digits: int = 2) -> str:
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.{digits}f}'
    return _text(value).replace('|', '\\|')


def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return '\n'.join(lines) + '\n'


@dataclass(frozen=True)
class SettingSummary:
    """Statistics of one setting over the trials (ok runs only)."""

    label: str
    """``S1``, ``S2``, ... in grid order."""
    setting: Setting
    ok: int
    failed: int
    mean: dict[str, float | None]
    std: dict[str, float | None]
    """Sample standard deviation (n - 1); ``None`` with fewer than two values."""
    out_of_band: int = 0
    """Successful runs whose swing knee peaks outside the batch's knee band
    (``gait_sim.validation.out_of_band``; 0 without a band)."""


@dataclass(frozen=True)
class BatchResult:
    """What a batch produced."""

    out_dir: Path
    tasks: tuple[RunTask, ...]
    records: tuple[RunRecord, ...]
    """One per task, same order."""
    rows: tuple[dict[str, Any], ...]
    """The results table: ``run, trial, step_s, <grid keys>, METRIC_COLUMNS, status, walk,
    error`` (``step_s``: the trial's mean step time, s, ``step_time_s``).

    ``status`` is the run's (``ok``/``failed``: it raised), ``walk`` the walk's
    (``metrics.json`` ``status``: ``ok``, ``degraded``, ``fell``, ``failed``).
    """
    summaries: tuple[SettingSummary, ...]
    best: SettingSummary | None
    metric: str
    results_csv: Path
    results_md: Path
    summary_md: Path
    plot: Path | None
    executed: int = 0
    """Runs executed by this call (the others were complete already)."""
    wall_s: float = 0.0

    @property
    def failed(self) -> int:
        """Number of failed runs."""
        return sum(r.status != 'ok' for r in self.records)


def _rows(tasks: Sequence[RunTask], records: Sequence[RunRecord], keys: Sequence[str]
          ) -> list[dict[str, Any]]:
    rows = []
    for task, rec in zip(tasks, records, strict=True):
        metrics = _read_json(task.run_dir / 'metrics.json') if rec.status == 'ok' else None
        values = metric_row(metrics) if isinstance(metrics, dict) else dict.fromkeys(
            METRIC_COLUMNS)
        setting = task.setting.as_dict()
        walk = metrics.get('status') if isinstance(metrics, dict) else None
        step = step_time_s(metrics) if isinstance(metrics, dict) else None
        rows.append({'run': task.run_id, 'trial': task.trial.name, 'step_s': step,
                     **{k: setting.get(k) for k in keys}, **values,
                     'status': rec.status, 'walk': walk, 'error': rec.error})
    return rows


def _summaries(tasks: Sequence[RunTask], rows: Sequence[Mapping[str, Any]], grid: Grid,
               knee_band_deg: float | None = None) -> list[SettingSummary]:
    out = []
    for i, setting in enumerate(grid.settings(), 1):
        mine = [r for t, r in zip(tasks, rows, strict=True) if t.setting == setting]
        ok = [r for r in mine if r['status'] == 'ok']
        mean: dict[str, float | None] = {}
        std: dict[str, float | None] = {}
        for col in METRIC_COLUMNS:
            vals = [r[col] for r in ok if r[col] is not None]
            mean[col] = statistics.fmean(vals) if vals else None
            std[col] = statistics.stdev(vals) if len(vals) > 1 else None
        out.append(SettingSummary(f'S{i}', setting, len(ok), len(mine) - len(ok), mean, std,
                                  out_of_band(ok, knee_band_deg)))
    return out


def _best(summaries: Sequence[SettingSummary], metric: str) -> SettingSummary | None:
    """The best setting: lowest mean of ``metric``, fewest runs out of the knee band first.

    Among settings without failed runs (else among all); ``SettingSummary.out_of_band``.
    """
    for pool in ([s for s in summaries if s.failed == 0], list(summaries)):
        scored = [s for s in pool if s.mean[metric] is not None]
        if scored:   # first in grid order on ties
            return min(scored, key=lambda s: (s.out_of_band, s.mean[metric]))
    return None


def _setting_text(setting: Setting) -> str:
    return ', '.join(f'{k}={_text(v)}' for k, v in setting.values) or '(base settings)'


def _write_tables(out_dir: Path, rows: Sequence[Mapping[str, Any]]) -> tuple[Path, Path]:
    header = list(rows[0]) if rows else ['run', 'trial', 'step_s', *METRIC_COLUMNS, 'status',
                                         'walk', 'error']
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator='\n')
    writer.writerow(header)
    for row in rows:
        writer.writerow([_csv_cell(row[h]) for h in header])
    csv_path = out_dir / 'results.csv'
    _write_atomic(csv_path, buf.getvalue())
    md_header = [h for h in header if h != 'run']
    md = ('# Batch results\n\nOne row per run (folder `runs/<run>`), `step_s` the trial\'s mean '
          'step time in s, RMS vs mocap in deg '
          '(raw; `rms_mean` and `rms_leg_max`: the mean and the largest of the four leg '
          'segments; `rms_seed_mean`: seed-style, mean of the four), end-point max '
          '|error| in deg, MPC solve time in ms (wall clock).\n\n'
          + _md_table(md_header, ([_md_cell(r[h]) for h in md_header] for r in rows)))
    md_path = out_dir / 'results.md'
    _write_atomic(md_path, md)
    return csv_path, md_path


def _write_plot(path: Path, summaries: Sequence[SettingSummary]) -> Path | None:
    if not summaries:
        return None
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from gait_record.metrics import SEGMENT_LABELS

    n_seg = len(SEGMENTS)
    width = 0.8 / n_seg
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(summaries) + 2.0), 4.0))
    for j, seg in enumerate(SEGMENTS):
        col = f'rms_{seg}'
        xs = [i + (j - (n_seg - 1) / 2) * width for i in range(len(summaries))]
        ys = [s.mean[col] if s.mean[col] is not None else math.nan for s in summaries]
        err = [s.std[col] if s.std[col] is not None else 0.0 for s in summaries]
        ax.bar(xs, ys, width, yerr=err, capsize=2, label=SEGMENT_LABELS[seg])
    ax.set_xticks(range(len(summaries)), [s.label for s in summaries])
    ax.set_xlabel('setting (see summary.md)')
    ax.set_ylabel('RMS vs mocap (deg)')
    ax.set_title('Raw RMS per segment: mean over trials, bars = sample std')
    ax.legend(ncols=n_seg, fontsize='small', loc='upper center', bbox_to_anchor=(0.5, -0.15))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _write_summary(out_dir: Path, summaries: Sequence[SettingSummary],
                   best: SettingSummary | None, metric: str, n_trials: int,
                   plot: Path | None, knee_band_deg: float | None = None) -> Path:
    cols = ['rms_mean', 'rms_leg_max', 'rms_seed_mean', 'endpoint_max_deg', *RMS_COLUMNS,
            *TIMING_COLUMNS, 'mpc_failures']

    def cell(s: SettingSummary, col: str) -> str:
        m, sd = s.mean[col], s.std[col]
        return '-' if m is None else (f'{m:.2f}' if sd is None else f'{m:.2f} ± {sd:.2f}')

    lines = [
        '# Batch summary', '',
        f'{len(summaries)} settings x {n_trials} trials. Per setting: mean ± sample std over '
        'the trials whose run succeeded (deg; solve times in ms, wall clock).', '',
        _md_table(['setting', 'values'],
                  ([s.label, _setting_text(s.setting).replace('|', '\\|')] for s in summaries)),
        _md_table(['setting', 'ok', 'failed', *cols],
                  ([s.label, str(s.ok), str(s.failed), *(cell(s, c) for c in cols)]
                   for s in summaries)),
    ]
    if best is None:
        lines.append(f'Best setting by `{metric}`: none (no successful run).')
    else:
        note = '' if best.failed == 0 else ' (every setting had failed runs)'
        band = ('' if knee_band_deg is None else
                f', among the settings with the fewest runs whose swing knee peaks more than '
                f'{knee_band_deg:g}° off ({best.out_of_band} for this one)')
        lines.append(f'Best setting by `{metric}` (lowest mean{band}): **{best.label}** '
                     f'({_setting_text(best.setting)}) = {best.mean[metric]:.3f}{note}.')
    if plot is not None:
        lines += ['', f'![RMS per segment across settings]({plot.name})']
    path = out_dir / 'summary.md'
    _write_atomic(path, '\n'.join(lines) + '\n')
    return path


# -- the batch -------------------------------------------------------------------------------
def run_batch(
    trials: Sequence[Trial], grid: Grid, out_dir: str | Path, *,
    base: RunRequest | None = None, executor: str = 'processes', workers: int = 1,
    scheduler: str | None = None, metric: str = 'rms_mean', progress: bool = True,
    run_fn: RunFn | None = None, knee_band_deg: float | None = None,
) -> BatchResult:
    """Run every ``trial x setting`` not complete yet, then write tables, summary and plot.

    Args:
        trials: the inputs (``resolve_trials``).
        grid: the validated grid (``load_grid`` / ``parse_grid``).
        out_dir: the batch folder (created; reused when re-running).
        base: values for every run that no grid key sets (``config``, ``steps``, ...).
        executor: ``inline``, ``processes`` or ``dask``.
        workers: processes (``processes``) or ``LocalCluster`` workers (``dask`` without
            ``scheduler``).
        scheduler: a Dask scheduler address (``tcp://HOST:PORT``), with ``executor='dask'``.
        metric: the ``METRIC_COLUMNS`` entry that picks the best setting (lowest mean).
        progress: a progress bar over runs on stderr.
        run_fn: replaces ``run_pipeline`` (tests); must be picklable for other executors.
        knee_band_deg: if given (deg, > 0), ``best`` is the setting with the fewest runs
            whose swing knee peaks more than this off the capture's, then the lowest metric.

    Raises:
        GaitInputError: a bad argument (before any run), or an unreachable scheduler.
        KeyboardInterrupt: after writing the tables of what finished.
    """
    if executor not in EXECUTORS:
        raise GaitInputError(f'executor {executor!r}: expected one of {", ".join(EXECUTORS)}')
    if metric not in METRIC_COLUMNS:
        raise GaitInputError(f'--metric {metric!r}: expected one of {", ".join(METRIC_COLUMNS)}')
    if workers < 1:
        raise GaitInputError(f'--workers {workers}: expected at least 1')
    if knee_band_deg is not None and not (math.isfinite(knee_band_deg) and knee_band_deg > 0):
        raise GaitInputError(f'--knee-band {knee_band_deg}: expected a number > 0 (deg)')
    if scheduler is not None and executor != 'dask':
        raise GaitInputError('a Dask scheduler address needs the dask executor')
    t0 = time.perf_counter()
    out = Path(out_dir).resolve()
    tasks = plan_batch(trials, grid, out, base=base, run_fn=run_fn)
    (out / 'runs').mkdir(parents=True, exist_ok=True)
    _write_atomic(out / 'batch.json', json.dumps({
        'trials': [{'name': t.name, 'mocap': None if t.mocap is None else str(t.mocap)}
                   for t in trials],
        'grid': {a.key: list(a.values) for a in grid.axes},
        'runs': [t.run_id for t in tasks],
    }, indent=2, default=str) + '\n')
    records: dict[str, RunRecord] = {
        t.run_id: RunRecord(t.run_id, 'ok', resumed=True) for t in tasks if is_complete(t)}
    todo = [t for t in tasks if t.run_id not in records]
    from tqdm import tqdm

    interrupted = False
    with tqdm(total=len(tasks), initial=len(records), unit='run', desc='gait-sim batch',
              file=sys.stderr, disable=None if progress else True) as bar:
        try:
            if todo:
                for rec in _EXECUTOR_FNS[executor](todo, min(workers, len(todo)), scheduler):
                    records[rec.run_id] = rec
                    bar.update(1)
                    failed = sum(r.status != 'ok' for r in records.values())
                    if failed:
                        bar.set_postfix(failed=failed)
        except KeyboardInterrupt:
            interrupted = True
    for t in tasks:
        records.setdefault(t.run_id, RunRecord(t.run_id, 'failed', 'not run (interrupted)'))
    ordered = tuple(records[t.run_id] for t in tasks)
    rows = _rows(tasks, ordered, grid.keys)
    summaries = _summaries(tasks, rows, grid, knee_band_deg)
    best = _best(summaries, metric)
    csv_path, md_path = _write_tables(out, rows)
    plot = _write_plot(out / 'rms_by_setting.png', summaries)
    summary = _write_summary(out, summaries, best, metric, len(trials), plot, knee_band_deg)
    if interrupted:
        raise KeyboardInterrupt
    return BatchResult(out, tasks, ordered, tuple(rows), tuple(summaries), best, metric,
                       csv_path, md_path, summary, plot, executed=len(todo),
                       wall_s=time.perf_counter() - t0)
