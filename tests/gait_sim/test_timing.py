"""The timing contract (DESIGN 6a, ``gait_contract.timing``) through the local runtime.

The plant drives ``/clock``; the runtime follows it as a ROS graph with ``use_sim_time``
does. A scripted controller stands in for the MPC where a test needs commands that come late,
early or never; the real graph is used for readiness, the end of a run, realtime delay and
the rule that only the playback opens the capture file.
"""

from __future__ import annotations

import pathlib
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from gait_contract.records import StepPlan
from gait_contract.schedule import end_tick, tick
from gait_contract.timing import (
    AWAIT_KEY,
    CommandGate,
    command_record,
    command_stamp,
    ready_record,
)
from gait_contract.topics import (
    CLOCK,
    MPC_TORQUE_COMMAND,
    PLANT_SEGMENT_ANGLES,
    READY,
    RUN_STATUS,
    STEP_PLAN,
)
from gait_mocap.playback_node import PlaybackNode
from gait_plant.plant_node import PlantNode
from gait_sim.runtime import LocalRuntime

SHARED = Path(__file__).resolve().parents[2].parent / 'shared' / 'data' / 'mocap' / 'cmu'


NO_FALL = {'plant.fall.max_segment_angle_rad': 1e9, 'plant.fall.min_hip_height_fraction': -1e9}
"""The scripted torques are no walk: only the timing is under test here."""


class Scripted:
    """A controller stand-in: ``SCRIPT(k)`` gives the stamps (ticks) to answer state ``k`` with."""

    NAME: ClassVar[str] = 'scripted'
    PARAMETERS: ClassVar[dict[str, Any]] = {}
    SCRIPT: ClassVar[Callable[[int], list[int]]] = staticmethod(lambda k: [k])

    def __init__(self, ctx: Any) -> None:
        self._ctx = ctx
        self._pub = ctx.create_publisher(MPC_TORQUE_COMMAND)
        ctx.create_subscription(PLANT_SEGMENT_ANGLES, self._on_state)
        ctx.create_publisher(READY).publish(ready_record(self.NAME, 0.0))
        self.states: list[int] = []

    def _on_state(self, record: Any) -> None:
        k = tick(record.stamp_s, 100.0)
        self.states.append(k)
        for stamp in type(self).SCRIPT(k):
            self._pub.publish(command_record(np.full(6, float(stamp)), stamp / 100.0))

    def close(self) -> None:
        """Nothing to release."""


def _graph(script: Callable[[int], list[int]], **plant: Any
           ) -> tuple[LocalRuntime, Any, Any, int]:
    cls = type('S', (Scripted,), {'SCRIPT': staticmethod(script)})
    rt = LocalRuntime(parameters={
        'mocap_playback': {'steps': 1, 'publish_markers': False},
        'plant': {AWAIT_KEY: 'mocap_playback,scripted', **NO_FALL, **plant}})
    playback = rt.add_node(PlaybackNode)
    ctrl = rt.add_node(cls)
    node = rt.add_node(PlantNode)
    k_end = end_tick(playback.plans, 100.0)
    assert k_end is not None
    return rt, node, ctrl, k_end


def test_lockstep_waits_for_each_command_and_holds_a_missing_one_at_the_deadline() -> None:
    rt, plant, ctrl, k_end = _graph(lambda k: [] if k == 3 else [k])
    states: list[float] = []
    rt.observe(lambda topic, msg, ns: states.append(ns / 1e9)
               if topic.name == PLANT_SEGMENT_ANGLES.name else None)
    with rt:
        rt.run(k_end / 100.0)
    assert rt.sim_time and plant.finished
    assert plant.missed_commands == 1 and plant.gate.late == 0   # tick 3: held, counted
    assert ctrl.states == list(range(k_end + 1))                # one state per tick
    assert states == pytest.approx([k / 100.0 for k in range(k_end + 1)])
    np.testing.assert_array_equal(plant.gate.last, np.full(6, k_end - 1.0))


def test_a_late_command_is_dropped_and_counted_an_early_one_waits_for_its_tick() -> None:
    # state 3: no answer (held); state 4: the late answer for 3, then 4 and 5 (5 early);
    # state 5: no answer needed any more
    script = {3: [], 4: [3, 4, 5], 5: []}
    rt, plant, ctrl, k_end = _graph(lambda k: script.get(k, [k]))
    with rt:
        rt.run(k_end / 100.0)
    assert plant.finished and ctrl.states == list(range(k_end + 1))
    assert (plant.missed_commands, plant.gate.late, plant.gate.early) == (1, 1, 1)


def test_the_deadline_is_wall_time_and_zero_waits_for_ever() -> None:
    rt, plant, ctrl, k_end = _graph(lambda k: [] if k == 3 else [k],
                                    **{'clock.deadline_s': 0.0})
    rt._idle_limit_ns = int(2e9)    # (a stalled graph ends the run after 2 s of idle wall)
    with rt:
        rt.run(k_end / 100.0)
    assert not plant.finished and ctrl.states == [0, 1, 2, 3] and plant.missed_commands == 0


def test_the_clock_starts_only_when_every_awaited_node_is_ready() -> None:
    rt = LocalRuntime(parameters={'mocap_playback': {'steps': 1},
                                  'plant': {AWAIT_KEY: 'mocap_playback,absent'}},
                      idle_limit_s=1.0)
    rt.add_node(PlaybackNode)
    plant = rt.add_node(PlantNode)
    clock: list[float] = []
    rt.observe(lambda topic, msg, ns: clock.append(ns) if topic.name == CLOCK.name else None)
    with rt:
        rt.run(1.0)
    assert not plant.started and clock == [] and rt.now_s == 0.0


def test_command_gate_realtime_takes_the_newest_command_at_or_before_the_tick() -> None:
    gate = CommandGate('realtime', 100.0)
    gate.begin(0)
    gate.offer(np.full(6, 1.0), 0.01)      # for tick 1
    gate.offer(np.full(6, 2.0), 0.02)      # for tick 2
    tau, fresh = gate.take(0)
    assert not fresh and np.all(tau == 0.0) and gate.held == 1   # nothing for tick 0 yet
    tau, fresh = gate.take(2)
    assert fresh and np.all(tau == 2.0)                         # newest <= 2, 1 skipped
    tau, fresh = gate.take(3)
    assert not fresh and np.all(tau == 2.0) and gate.held == 2   # held


def test_command_stamp_round_trip_and_unstamped() -> None:
    rec = command_record(np.arange(6.0), 1.23)
    assert command_stamp(rec) == pytest.approx(1.23) and rec.data.size == 6
    from gait_contract.layouts import TORQUE_COMMAND
    from gait_contract.records import MultiArrayRecord

    assert command_stamp(MultiArrayRecord.flat(TORQUE_COMMAND, np.zeros(6))) is None
    with pytest.raises(ValueError):
        command_record(np.zeros(5), 0.0)


# -- the real graph -------------------------------------------------------------------------
def _run(tmp_path: Path, timing: str, **kw: Any) -> Any:
    from gait_sim.pipeline import RunRequest, run_pipeline

    return run_pipeline(RunRequest(out_dir=tmp_path / timing, timing=timing,
                                   overrides={'mpc': {'mpc.jit': False}}, **kw),
                        progress=False)


def test_realtime_in_process_is_one_period_of_compensated_delay(tmp_path: Path) -> None:
    from gait_record.run_data import load_run

    lock = _run(tmp_path, 'lockstep', steps=1)
    real = _run(tmp_path, 'realtime', steps=1)
    assert real.metrics['timing']['timing'] == 'realtime'
    assert lock.metrics['timing'] == {'timing': 'lockstep', 'state': 'finished',
                                      'ticks': lock.metrics['timing']['ticks'],
                                      'held_commands': 0, 'late_commands': 0}
    assert real.metrics['timing']['held_commands'] == 0
    run = load_run(real.bag_dir)
    # every command is stamped one period after the state it answers (the first, for tick 0,
    # before the start from the step's planned start state)
    assert run.torque_times_s[0] == 0.0
    np.testing.assert_allclose(np.diff(run.torque_times_s), 0.01)
    # with the plant model as predictor and no deadline missed, the walk is lockstep's
    a, b = load_run(lock.bag_dir).plant, run.plant
    assert len(a.times_s) == len(b.times_s)
    assert np.degrees(np.abs(a.angles - b.angles)).max() < 0.05


def test_a_walk_that_leaves_the_region_of_walking_ends_as_fallen(tmp_path: Path) -> None:
    rt, plant, ctrl, k_end = _graph(lambda k: [k], **{
        'plant.fall.min_hip_height_fraction': 0.5, 'plant.fall.max_segment_angle_rad': 2.0})
    status: list[tuple[str, dict[str, str]]] = []
    rt.observe(lambda topic, msg, ns: status.append(
        (msg.status[0].message, {kv.key: kv.value for kv in msg.status[0].values}))
        if topic.name == RUN_STATUS.name else None)
    with rt:
        rt.run(k_end / 100.0)    # 6 N·m and more in every joint, rising: no walk
    assert plant.fell is not None and plant.finished
    assert status[-1][0] == 'fell' and status[-1][1]['fell'] == plant.fell
    k_fell = int(status[-1][1]['ticks'])
    assert 0 < k_fell < k_end and ctrl.states == list(range(k_fell + 1))   # then nothing


def test_the_recorders_shutdown_request_ends_a_run_after_the_last_step(tmp_path: Path) -> None:
    from gait_sim.params import graph_node_classes

    rt = LocalRuntime(parameters={'recorder': {'output_dir': str(tmp_path / 'bag')},
                                  'mocap_playback': {'steps': 1},
                                  'mpc': {'mpc.jit': False}})
    for cls in sorted(graph_node_classes(), key=lambda c: c.NAME != 'recorder'):
        rt.add_node(cls)
    status: list[str] = []
    rt.observe(lambda topic, msg, ns: status.append(msg.status[0].message)
               if topic.name == RUN_STATUS.name else None)
    with rt:
        rt.run(60.0)                  # far past the walk: the recorder ends it
        assert rt.shutdown_requests == {'recorder'} and rt.stop_requested
        assert rt.nodes['recorder'].writer.finished
    assert status == ['running', 'finished']   # ('waiting' went out while it was added)
    assert rt.now_s == pytest.approx(end_tick(rt.nodes['mocap_playback'].plans, 100.0) / 100.0)
    # without gait-sim run's metadata, the recorder describes the run from what the nodes
    # announced, in the pipeline's formats (so a ros2 launch bag compares like a local one)
    from gait_record.bag import bag_metadata

    meta = bag_metadata(tmp_path / 'bag')
    assert {k: meta[k] for k in ('mode', 'phases', 'timing', 'mocap', 'steps',
                                 'parameter_set', 'rate_hz', 'subject')} == {
        'mode': 'predictive, double-support', 'phases': 'double-support', 'timing': 'lockstep',
        'mocap': 'default gait',
        'steps': '1', 'parameter_set': 'de_leva', 'rate_hz': '100.0',
        'subject': '{"height_m": 1.78, "mass_kg": 70.0}'}
    assert meta['wall_clock_start_utc'].startswith('20')


@pytest.mark.skipif(not SHARED.is_dir(), reason='../shared/data/mocap/cmu is not there')
@pytest.mark.parametrize('phases, mode', [('double-support', 'predictive'),
                                          ('seed', 'tracking')])
def test_no_node_but_the_playback_opens_the_capture_file(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch,
                                                         phases: str, mode: str) -> None:
    trial = (SHARED / '07_01.bvh').resolve()
    readers: list[list[str]] = []
    real_read = pathlib.Path.read_bytes

    def spy(self: Path) -> bytes:
        if self.resolve() == trial:
            readers.append([Path(f.filename).name for f in traceback.extract_stack()])
        return real_read(self)

    monkeypatch.setattr(pathlib.Path, 'read_bytes', spy)
    out = _run(tmp_path, 'lockstep', mocap=trial, steps=1, phases=phases, mode=mode)
    assert out.metrics['timing']['state'] == 'finished'
    assert out.metrics['mode'].startswith(mode)
    nodes = [s for s in readers if 'runtime.py' in s]   # reads from inside a node
    assert nodes and all('playback_node.py' in s for s in nodes)
    for stack in readers:
        assert not {'mpc_node.py', 'plant_node.py', 'reference_node.py',
                    'recorder_node.py'} & set(stack)


def test_step_plans_are_unchanged_by_the_ready_protocol() -> None:
    rt = LocalRuntime(parameters={'mocap_playback': {'steps': 2}})
    playback = rt.add_node(PlaybackNode)
    got: list[StepPlan] = []
    ready: list[Any] = []

    class Listener:
        NAME: ClassVar[str] = 'listener'
        PARAMETERS: ClassVar[dict[str, Any]] = {}

        def __init__(self, ctx: Any) -> None:
            ctx.create_subscription(STEP_PLAN, lambda r: got.append(StepPlan.from_array(r.data)))
            ctx.create_subscription(READY, ready.append)

        def close(self) -> None:
            """Nothing."""

    with rt:
        rt.add_node(Listener)    # a late joiner gets the latched plans and the ready
    assert [p.index for p in got] == [0, 1] and len(playback.plans) == 2
    (only,) = ready
    assert only.name == 'mocap_playback' and dict(only.values) == {
        'steps': '2', 'mocap': 'default gait', 'mass_kg': '70.0', 'height_m': '1.78',
        'parameter_set': 'de_leva'}
