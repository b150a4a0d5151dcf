"""PlantNode through a fake NodeContext: start, zero-order hold, stance change, stop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gait_contract.joints import SEGMENTS, Stance, segments_from_coordinates, torques_from_inputs
from gait_contract.layouts import TORQUE_COMMAND
from gait_contract.records import JointStateRecord, MarkerArrayRecord, MultiArrayRecord, StepPlan
from gait_contract.timing import AWAIT_KEY, DEADLINE_KEY, command_record
from gait_contract.topics import (
    CLOCK,
    MPC_TORQUE_COMMAND,
    PLANT_MARKERS,
    PLANT_SEGMENT_ANGLES,
    RUN_STATUS,
    STEP_PLAN,
)
from gait_model.config import ModelConfig
from gait_model.double_support import TOE_OFF_LEAD_S
from gait_plant.plant import Plant
from gait_plant.plant_node import LEG_OFFSET_M, PlantNode
from tests.fake_context import Bus, FakeContext

Z0 = np.array([0.05, 0.0, -0.1, 0.05, -0.4])
PLAN0 = StepPlan(0, Stance.RIGHT, 0.0, 0.05, 0.0, Z0, Z0, np.zeros(5), np.zeros(5))
PLAN1 = dataclasses.replace(PLAN0, index=1, stance=Stance.LEFT, t_start_s=0.05)


def _start(plans=(PLAN0, PLAN1), **overrides):
    """A plant awaiting nobody, its plans delivered and its first wall tick fired (started)."""
    bus = Bus()
    ctx = FakeContext(PlantNode, bus, {AWAIT_KEY: '', **overrides})
    node = PlantNode(ctx)
    assert ctx.timers == []   # the plant drives the clock: no sim-time timer of its own
    for p in plans:
        bus.deliver(STEP_PLAN, p.to_record())
    (period, wall_tick), = ctx.wall_timers
    wall_tick()
    return bus, ctx, node, period, wall_tick


def _command(tau, k, period=0.01):
    return command_record(tau, k * period)


def test_initial_state_is_published_at_the_first_step_start():
    bus, _, node, period, _ = _start()
    assert period == pytest.approx(0.01) and node.rate_hz == 100.0
    assert [c.stamp_s for c in bus.on(CLOCK.name)] == [0.0]   # the clock starts at the step
    assert [r.message for r in bus.on(RUN_STATUS.name)] == ['waiting', 'running']
    (state,) = bus.on(PLANT_SEGMENT_ANGLES.name)
    assert isinstance(state, JointStateRecord) and state.stamp_s == 0.0
    assert state.names == SEGMENTS
    np.testing.assert_allclose(state.position, segments_from_coordinates(Z0, Stance.RIGHT))
    np.testing.assert_allclose(state.velocity, 0.0)
    np.testing.assert_allclose(state.effort, 0.0)
    (markers,) = bus.on(PLANT_MARKERS.name)
    assert isinstance(markers, MarkerArrayRecord) and markers.frame_id == 'world'
    trunk, _, right, left = markers.strips
    assert np.all(right.points[:, 1] == -LEG_OFFSET_M) and np.all(left.points[:, 1] == LEG_OFFSET_M)
    assert trunk.points[1, 2] > trunk.points[0, 2] > 0.5   # z up: trunk above the hip
    assert right.points[-1, 2] == pytest.approx(0.0)        # right = stance ankle on the ground


def test_held_command_is_integrated_like_the_core_plant():
    bus, _, node, period, _ = _start()
    w = np.array([1.0, -2.0, 3.0, 4.0, 20.0, 0.0])
    bus.deliver(MPC_TORQUE_COMMAND, _command(torques_from_inputs(w, Stance.RIGHT), 0))
    ref = Plant(ModelConfig().build())
    ref.reset(PLAN0)
    ref.advance(w, period)
    state = bus.on(PLANT_SEGMENT_ANGLES.name)[-1]
    assert state.stamp_s == pytest.approx(0.01)
    np.testing.assert_allclose(state.position, segments_from_coordinates(ref.x[:5], Stance.RIGHT))
    np.testing.assert_allclose(state.effort,
                               segments_from_coordinates(ref.generalised_torques(), Stance.RIGHT))
    assert node.missed_commands == 0


def test_missed_commands_are_counted_and_the_torque_held():
    bus, ctx, node, _period, wall_tick = _start()
    deadline = PlantNode.PARAMETERS[DEADLINE_KEY]
    wall_tick()                             # within the deadline: the plant waits
    assert len(bus.on(PLANT_SEGMENT_ANGLES.name)) == 1
    for k in (1, 2, 3):
        bus.wall = k * deadline
        wall_tick()
    assert node.missed_commands == 3 and len(bus.on(PLANT_SEGMENT_ANGLES.name)) == 4
    assert [lv for lv, _ in ctx.logs] == ['warn'] * 3


def test_a_late_command_is_dropped_and_an_early_one_waits_for_its_tick():
    bus, _, node, _period, _ = _start()
    tau = np.arange(1.0, 7.0)
    bus.deliver(MPC_TORQUE_COMMAND, _command(tau, 2))      # early: for tick 2, plant at 0
    assert len(bus.on(PLANT_SEGMENT_ANGLES.name)) == 1 and node.gate.early == 1
    bus.deliver(MPC_TORQUE_COMMAND, _command(tau, 0))      # tick 0 -> advance to 1
    bus.deliver(MPC_TORQUE_COMMAND, _command(tau, 0))      # late: tick 0 is done
    assert node.gate.late == 1 and len(bus.on(PLANT_SEGMENT_ANGLES.name)) == 2
    bus.deliver(MPC_TORQUE_COMMAND, _command(tau, 1))      # tick 1, then the early one: 2
    assert len(bus.on(PLANT_SEGMENT_ANGLES.name)) == 4 and node.missed_commands == 0


def test_stance_changes_at_the_step_boundary_and_publishing_stops_after_the_last_step():
    bus, _, node, period, _ = _start()
    for k in range(15):
        bus.deliver(MPC_TORQUE_COMMAND, _command(np.zeros(6), k))
    states = bus.on(PLANT_SEGMENT_ANGLES.name)
    assert [s.stamp_s for s in states] == pytest.approx([k * 0.01 for k in range(11)])
    assert [c.stamp_s for c in bus.on(CLOCK.name)] == pytest.approx([k * 0.01 for k in range(11)])
    assert node.finished and node.plant.stance == Stance.LEFT
    status = bus.on(RUN_STATUS.name)[-1]
    assert status.message == 'finished' and dict(status.values)['ticks'] == '10'
    assert node.missed_commands == 0 and node.gate.late == 0
    ref = Plant(ModelConfig().build())
    ref.reset(PLAN0)
    for _ in range(5):
        ref.advance(np.zeros(6), period)
    # t = 0.05: the first state of step 1 = the end of step 0, anatomically unchanged
    np.testing.assert_allclose(states[5].position,
                               segments_from_coordinates(ref.x[:5], Stance.RIGHT), atol=1e-12)
    ref.change_stance(Stance.LEFT)
    for _ in range(5):
        ref.advance(np.zeros(6), period)
    np.testing.assert_allclose(node.plant.x, ref.x, atol=1e-12)
    np.testing.assert_allclose(node.plant.stance_ankle, ref.stance_ankle)


def test_malformed_commands_and_plans_are_ignored():
    bus, ctx, node, _period, _ = _start()
    bus.deliver(MPC_TORQUE_COMMAND, MultiArrayRecord(((TORQUE_COMMAND.label, 3, 3),), [1, 2, 3]))
    bus.deliver(MPC_TORQUE_COMMAND, MultiArrayRecord.flat(TORQUE_COMMAND, np.full(6, np.inf)))
    bus.deliver(STEP_PLAN, MultiArrayRecord.flat(TORQUE_COMMAND, np.zeros(6)))
    assert node.bad_messages == 3 and ctx.logs and all(lv == 'warn' for lv, _ in ctx.logs)
    assert len(bus.on(PLANT_SEGMENT_ANGLES.name)) == 1   # nothing valid arrived: waiting
    bus.deliver(MPC_TORQUE_COMMAND, MultiArrayRecord.flat(TORQUE_COMMAND, np.ones(6)))
    assert len(bus.on(PLANT_SEGMENT_ANGLES.name)) == 2   # unstamped: for the tick waited on
    assert np.all(np.isfinite(bus.on(PLANT_SEGMENT_ANGLES.name)[-1].position))


def test_nothing_happens_without_plans():
    bus = Bus()
    ctx = FakeContext(PlantNode, bus, {AWAIT_KEY: ''})
    node = PlantNode(ctx)
    (_period, wall_tick), = ctx.wall_timers
    wall_tick()
    assert bus.on(PLANT_SEGMENT_ANGLES.name) == [] and not node.started


def test_the_clock_waits_for_every_awaited_node_and_the_announced_plans():
    from gait_contract.timing import ready_record
    from gait_contract.topics import READY

    bus = Bus()
    ctx = FakeContext(PlantNode, bus)     # default: the four other nodes of the graph
    node = PlantNode(ctx)
    bus.deliver(STEP_PLAN, PLAN0.to_record())
    (_, wall_tick), = ctx.wall_timers
    for name in ('mocap_playback', 'reference', 'mpc'):
        extra = {'steps': 2} if name == 'mocap_playback' else {}
        bus.deliver(READY, ready_record(name, 0.0, **extra))
        wall_tick()
        assert not node.started
    bus.deliver(READY, ready_record('recorder', 0.0))
    bus.publishers[MPC_TORQUE_COMMAND.name] = 1
    wall_tick()
    assert not node.started                # one of two announced plans
    bus.deliver(STEP_PLAN, PLAN1.to_record())
    wall_tick()
    assert not node.started                # nobody subscribes to the state yet
    bus.subs.setdefault(PLANT_SEGMENT_ANGLES.name, []).append(lambda r: None)
    wall_tick()
    assert node.started and len(bus.on(PLANT_SEGMENT_ANGLES.name)) == 1


def test_realtime_ticks_on_the_wall_clock_with_the_command_fixed_at_each_tick_start():
    bus = Bus()
    ctx = FakeContext(PlantNode, bus, {AWAIT_KEY: '', 'timing': 'realtime'})
    node = PlantNode(ctx)
    for p in (PLAN0, PLAN1):
        bus.deliver(STEP_PLAN, p.to_record())
    tau = np.arange(1.0, 7.0)
    bus.deliver(MPC_TORQUE_COMMAND, _command(tau, 0))      # the MPC's first, before the start
    (_, wall_tick), = ctx.wall_timers
    wall_tick()                                              # start: tick 0's command fixed
    bus.deliver(MPC_TORQUE_COMMAND, _command(2 * tau, 1))  # in time for tick 1
    assert len(bus.on(PLANT_SEGMENT_ANGLES.name)) == 1     # nobody waits for commands...
    wall_tick()                                              # ...the wall clock ends tick 0
    np.testing.assert_allclose(node.gate.last, 2 * tau)     # tick 1's, fixed as it began
    bus.deliver(MPC_TORQUE_COMMAND, _command(5 * tau, 1))  # too late: tick 1 is fixed
    wall_tick()                                              # ends tick 1; tick 2: none, held
    wall_tick()
    assert len(bus.on(PLANT_SEGMENT_ANGLES.name)) == 4
    assert node.missed_commands == 2                         # ticks 2 and 3 held the last one
    np.testing.assert_allclose(node.gate.last, 5 * tau)    # (the newest, at tick 2's start)


# -- phases=double-support ------------------------------------------------------------------
def _ds_plans():
    """Two short steps from the default gait's first heel strike (landing-consistent rates):
    0.05 s each, toe off 0.02 s after each start."""
    from gait_mocap.playback import double_support_plans, load_schedule
    from gait_plant.plant_node import foot_geometry

    config = ModelConfig()
    p = config.parameters()
    _, _, sch = load_schedule(None, steps=1, thigh_length_m=p.La, shin_length_m=p.Lb)
    foot = foot_geometry({**PlantNode.PARAMETERS}.__getitem__, p.height_m)
    (plan,) = double_support_plans(sch, config.build(), foot)
    first = dataclasses.replace(plan, duration_s=0.05, t_toe_off_s=0.02)
    second = dataclasses.replace(first, index=1, stance=Stance(1 - int(plan.stance)),
                                 t_start_s=0.05, t_toe_off_s=0.07)
    return first, second, foot


def test_double_support_node_integrates_like_the_core_plant_with_its_heel_strikes():
    from gait_contract.joints import inputs_from_torques
    from gait_contract.node_api import STATUS_PERIOD_KEY
    from gait_contract.records import DiagnosticRecord
    from gait_contract.topics import DIAGNOSTICS
    from gait_model.double_support import (
        HEEL_SLIDE_KEY,
        TOE_OFF_LEAD_FRACTION,
        TOE_OFF_LEAD_FRACTION_KEY,
    )
    from gait_plant.double_support import DoubleSupportPlant, Phase
    from gait_plant.plant_node import DS_DIAGNOSTICS, TOE_OFF_LEAD_KEY

    first, second, foot = _ds_plans()
    default = PlantNode(FakeContext(PlantNode, Bus(), {'phases': 'double-support'}))
    assert default.plant.toe_off_lead_s == TOE_OFF_LEAD_S        # the MPC's defaults too
    assert default.plant.toe_off_lead_fraction == TOE_OFF_LEAD_FRACTION
    assert TOE_OFF_LEAD_S > 0 or TOE_OFF_LEAD_FRACTION > 0       # (a lead by default)
    bus = Bus()
    # (these short plans leave toe off 20 ms after each start: the toe is released on time;
    # the default 3 cm slide within 20 ms would land the foot at 3 m/s and the walk falls)
    ctx = FakeContext(PlantNode, bus, {'phases': 'double-support', TOE_OFF_LEAD_KEY: 0.0,
                                       TOE_OFF_LEAD_FRACTION_KEY: 0.0,
                                       HEEL_SLIDE_KEY: 0.0, AWAIT_KEY: '',
                                       STATUS_PERIOD_KEY: 0.0})
    node = PlantNode(ctx)
    assert isinstance(node.plant, DoubleSupportPlant) and DIAGNOSTICS in ctx.publishers
    assert node.plant.toe_off_lead_s == node.plant.toe_off_lead_fraction == 0.0
    for p in (first, second):
        bus.deliver(STEP_PLAN, p.to_record())
    (period, wall_tick), = ctx.wall_timers
    wall_tick()
    tau = torques_from_inputs(np.array([5.0, -3.0, 2.0, 4.0, -20.0, -15.0]), first.stance)
    for k in range(11):
        bus.deliver(MPC_TORQUE_COMMAND, _command(tau, k))
    assert node.finished
    # the oracle: the core plant driven by hand, the heel strike given the new step's plan
    assert node.plant.rocker.active                        # the default foot rolls
    ref = DoubleSupportPlant(ModelConfig().build(), foot=foot, rocker=node.plant.rocker)
    ref.reset(first)
    phases = []
    for k in range(10):
        plan = first if k < 5 else second
        ref.advance(inputs_from_torques(tau, plan.stance), period)   # P2 kept
        if k == 4:
            ref.change_stance(second.stance, second)
        phases.append(ref.phase)
    np.testing.assert_allclose(node.plant.x, ref.x, atol=1e-12)
    assert node.plant.stance == second.stance and len(node.plant.log.heel_strikes) == 1
    # one plant status per integrated interval, with the double-support ground reactions
    diags = [r for r in bus.on(DIAGNOSTICS.name) if isinstance(r, DiagnosticRecord)]
    assert len(diags) == 10 and {d.name for d in diags} == {'plant'}
    values = [dict(d.values) for d in diags]
    assert all(tuple(v) == DS_DIAGNOSTICS for v in values)
    assert [v['phase'] for v in values] == phases
    assert phases[:2] == [Phase.DOUBLE, Phase.SINGLE] and phases[4] == Phase.DOUBLE
    toe = np.array([float(v['toe_fy_min_n']) for v in values])
    assert list(np.flatnonzero(np.isfinite(toe))) == [0, 1, 5, 6]  # toe off at 0.02, 0.07 s
    t_log, toe_log, stance_log = ref.log.arrays()
    first_interval = t_log <= period + 1e-9
    assert toe[0] == toe_log[first_interval, 1].min()
    assert float(values[0]['stance_ry_min_n']) == stance_log[first_interval, 1].min()
    assert values[-1]['tension_samples'] == str(ref.log.tension_samples)

    # The default status period (1 s, longer than this walk): a status at every change of
    # level or message (phase, toe tension) and at the end, each with the minima of every
    # interval since the one before (the oracle: the statuses of every interval above).
    bus2 = Bus()
    node2 = PlantNode(FakeContext(PlantNode, bus2, {'phases': 'double-support',
                                                    TOE_OFF_LEAD_KEY: 0.0, HEEL_SLIDE_KEY: 0.0,
                                                    AWAIT_KEY: ''}))
    for p in (first, second):
        bus2.deliver(STEP_PLAN, p.to_record())
    ctx2 = node2._ctx
    ctx2.wall_timers[0][1]()
    for k in range(11):
        bus2.deliver(MPC_TORQUE_COMMAND, _command(tau, k))
    assert node2.finished
    sent = [dict(r.values) for r in bus2.on(DIAGNOSTICS.name) if isinstance(r, DiagnosticRecord)]
    status = [(d.level, d.message) for d in diags]
    ends = [k for k in range(10) if k in (0, 9) or status[k] != status[k - 1]]
    assert len(ends) < len(diags) and [v['phase'] for v in sent] == [phases[k] for k in ends]
    for j, k in enumerate(ends):
        since = ends[j - 1] + 1 if j else 0
        expected = toe[since:k + 1]
        got = float(sent[j]['toe_fy_min_n'])
        if np.isfinite(expected).any():
            assert got == np.nanmin(expected)
        else:
            assert np.isnan(got)


def test_double_support_foot_is_the_mpcs():
    from gait_contract.errors import ConfigError
    from gait_mpc.double_support import DoubleSupportSettings
    from gait_plant.plant_node import FOOT_PARAMETERS, foot_geometry

    ds_keys = {k: v for k, v in DoubleSupportSettings.PARAMETERS.items() if k.startswith('model.')}
    assert FOOT_PARAMETERS == ds_keys
    for values in ({}, {'model.toe_reach_fraction': 0.77}, {'model.foot_length_m': 0.2},
                   {'model.ankle_height_m': 0.08}):
        params = {**FOOT_PARAMETERS, **values}
        settings = DoubleSupportSettings.from_parameters(params.get)
        assert foot_geometry(params.__getitem__, 1.7) == settings.foot(1.7)
    with pytest.raises(ConfigError, match='phases'):
        PlantNode(FakeContext(PlantNode, Bus(), {'phases': 'double'}))
