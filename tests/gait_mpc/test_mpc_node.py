"""MpcNode through a fake NodeContext: contract topics, layouts, robustness."""

from __future__ import annotations

import mpc_cases as cases
import numpy as np
import pytest

from gait_contract.joints import SEGMENTS, TORQUES, segments_from_coordinates, torques_from_inputs
from gait_contract.layouts import MPC_DIAGNOSTICS, PREDICTION_COLUMNS, TORQUE_COMMAND
from gait_contract.records import DiagnosticRecord, JointStateRecord, MultiArrayRecord
from gait_contract.timing import AWAIT_KEY, command_stamp, ready_record
from gait_contract.topics import (
    CAPTURED_BOUNDARIES,
    DIAGNOSTICS,
    MPC_PREDICTION,
    MPC_TORQUE_COMMAND,
    PLANT_SEGMENT_ANGLES,
    READY,
    STEP_PLAN,
)
from gait_contract.topics import MPC_DIAGNOSTICS as MPC_DIAGNOSTICS_TOPIC
from gait_mpc.mpc_node import MpcNode
from gait_plant.plant_node import PlantNode
from tests.fake_context import Bus, FakeContext

FAST = {'mpc.knots': 6, 'mpc.jit': False, 'phases': 'seed'}


def _state(plan, t, z=None, dz=None):
    z = plan.z0 if z is None else z
    dz = plan.dz0 if dz is None else dz
    return JointStateRecord(stamp_s=t, names=SEGMENTS,
                            position=segments_from_coordinates(z, plan.stance),
                            velocity=segments_from_coordinates(dz, plan.stance))


@pytest.fixture()
def node():
    bus = Bus()
    ctx = FakeContext(MpcNode, bus, FAST)
    n = MpcNode(ctx)
    plan = cases.nearby_plan(duration_s=0.1)
    bus.deliver(STEP_PLAN, plan.to_record())
    return bus, ctx, n, plan


def test_one_plant_state_gives_one_command_prediction_and_diagnostics(node):
    bus, ctx, _, plan = node
    bus.deliver(PLANT_SEGMENT_ANGLES, _state(plan, 0.0))
    (cmd,) = bus.on(MPC_TORQUE_COMMAND.name)
    assert isinstance(cmd, MultiArrayRecord)
    assert cmd.dims[0] == (TORQUE_COMMAND.label, 6, 6) and TORQUE_COMMAND.fields == TORQUES
    assert cmd.data.size == 6 and command_stamp(cmd) == 0.0   # stamped with its tick
    assert np.all(np.isfinite(cmd.data))
    (pred,) = bus.on(MPC_PREDICTION.name)
    table = pred.as_table()
    assert pred.dims[1][0] == ','.join(PREDICTION_COLUMNS) and table.shape == (7, 6)
    assert table[0, 0] == 0.0 and table[-1, 0] == pytest.approx(plan.t_end_s)
    np.testing.assert_allclose(table[0, 1:], segments_from_coordinates(plan.z0, plan.stance))
    (diag,) = bus.on(MPC_DIAGNOSTICS_TOPIC.name)
    row = dict(zip(MPC_DIAGNOSTICS.fields, diag.data, strict=True))
    assert diag.dims[0][0] == MPC_DIAGNOSTICS.label
    assert row['solves'] == 1 and row['failures'] == 0 and row['iterations'] > 0
    assert row['horizon'] == 6 and row['step_index'] == 0 and row['solve_ms'] > 0
    (ros,) = bus.on(DIAGNOSTICS.name)
    assert isinstance(ros, DiagnosticRecord) and ros.name == 'mpc' and ros.level in (0, 1)
    assert dict(ros.values)['solves'] == repr(1.0)
    assert set(ctx.publishers) == {MPC_TORQUE_COMMAND, MPC_PREDICTION, MPC_DIAGNOSTICS_TOPIC,
                                   DIAGNOSTICS, READY}


def test_a_repeated_stamp_resends_the_command_without_solving(node):
    bus, _, n, plan = node
    bus.deliver(PLANT_SEGMENT_ANGLES, _state(plan, 0.0))
    bus.deliver(PLANT_SEGMENT_ANGLES, _state(plan, 0.0))
    cmds = bus.on(MPC_TORQUE_COMMAND.name)
    assert len(cmds) == 2 and n.mpc.solves == 1
    np.testing.assert_array_equal(cmds[0].data, cmds[1].data)


def test_states_outside_every_step_and_malformed_ones_are_ignored(node):
    bus, ctx, n, plan = node
    bus.deliver(PLANT_SEGMENT_ANGLES, _state(plan, plan.t_end_s))      # the walk is over
    bus.deliver(PLANT_SEGMENT_ANGLES, JointStateRecord(0.0, ('a', 'b'), [1.0, 2.0]))
    bus.deliver(PLANT_SEGMENT_ANGLES, _state(plan, 0.01, z=np.full(5, np.nan)))
    bus.deliver(STEP_PLAN, MultiArrayRecord.flat(TORQUE_COMMAND, np.zeros(6)))  # not a plan
    assert bus.on(MPC_TORQUE_COMMAND.name) == [] and n.mpc.solves == 0
    assert n.bad_messages == 3 and all(level == 'warn' for level, _ in ctx.logs)


def test_joint_names_in_any_order_are_mapped_by_name(node):
    bus, _, _, plan = node
    rec = _state(plan, 0.0)
    order = [4, 2, 0, 3, 1]
    shuffled = JointStateRecord(0.0, tuple(SEGMENTS[i] for i in order), rec.position[order],
                                rec.velocity[order])
    bus.deliver(PLANT_SEGMENT_ANGLES, shuffled)
    (pred,) = bus.on(MPC_PREDICTION.name)
    np.testing.assert_allclose(pred.as_table()[0, 1:], rec.position)


@pytest.mark.parametrize('timing', ['lockstep', 'realtime'])
def test_plant_and_mpc_nodes_close_the_loop_on_one_bus(timing):
    bus = Bus()
    mpc = MpcNode(FakeContext(MpcNode, bus, {**FAST, 'timing': timing}))
    pctx = FakeContext(PlantNode, bus, {AWAIT_KEY: 'mpc', 'timing': timing})
    plant = PlantNode(pctx)
    plan = cases.nearby_plan(duration_s=0.2)
    bus.deliver(STEP_PLAN, plan.to_record())
    (_, wall_tick), = pctx.wall_timers
    wall_tick()
    assert not plant.started and not mpc.ready     # the MPC waits for the announced steps
    bus.deliver(READY, ready_record('mocap_playback', 0.0, steps=1))
    assert mpc.ready and [r.name for r in bus.on(READY.name)] == ['mocap_playback', 'mpc']
    for _ in range(21 if timing == 'realtime' else 1):
        wall_tick()                  # lockstep: one start, the loop runs on the commands
    assert plant.finished and plant.missed_commands == 0
    assert mpc.mpc.solves == 20 and mpc.mpc.failures == 0
    stamps = [command_stamp(c) for c in bus.on(MPC_TORQUE_COMMAND.name)]
    assert stamps == pytest.approx([k * 0.01 for k in range(20)])   # one per tick
    states = bus.on(PLANT_SEGMENT_ANGLES.name)
    assert [s.stamp_s for s in states] == pytest.approx([k * 0.01 for k in range(21)])
    err = states[-1].position - segments_from_coordinates(plan.zT, plan.stance)
    assert np.degrees(np.abs(err)).max() < 1.0


def _default_gait(steps=2, pinned=False):
    """The default gait's schedule and its landing-consistent plans (the playback's, with
    the default foot and heel rocker, or the stance ankle pinned)."""
    from gait_mocap.playback import double_support_plans, load_schedule
    from gait_model.double_support import heel_rocker_from
    from gait_plant.plant_node import FOOT_PARAMETERS, foot_geometry

    p = cases.CONFIG.parameters()
    _, _, sch = load_schedule(None, steps=steps, thigh_length_m=p.La, shin_length_m=p.Lb)
    foot = foot_geometry(FOOT_PARAMETERS.__getitem__, p.height_m)
    rocker = None if pinned else heel_rocker_from(FOOT_PARAMETERS.__getitem__, p.height_m, foot)
    return sch, double_support_plans(sch, cases.model(), foot, rocker=rocker)


def test_double_support_node_solves_with_the_phase_aware_mpc():
    from gait_contract.schedule import quantise_plans
    from gait_model.double_support import HEEL_ROCKER_KEY
    from gait_mpc.double_support import (
        DoubleSupportMpc,
        boundary_reference,
        captured_boundary_plans,
        phase_target,
    )
    from gait_mpc.settings import MpcSettings
    from gait_mpc.targets import nominal_start_state

    bus = Bus()
    # (pinned stance ankle: 6 knots are too few for the default rolling foot's first solve)
    n = MpcNode(FakeContext(MpcNode, bus, {**FAST, 'phases': 'double-support',
                                           HEEL_ROCKER_KEY: 0.0}))
    assert isinstance(n.mpc, DoubleSupportMpc) and n.settings.solver == 'rti'
    assert n.mpc.reference is None and n.ds_settings.tracking_weight > 0
    sch, plans = _default_gait(pinned=True)
    for plan in plans:
        bus.deliver(STEP_PLAN, plan.to_record())
    # the capture's boundary states come from the playback, on a topic (not the file)
    for plan in captured_boundary_plans(sch.plans, sch.fd_stance_rates):
        bus.deliver(CAPTURED_BOUNDARIES, plan.to_record())
    assert n.mpc.reference is not None
    first = plans[0]
    bus.deliver(PLANT_SEGMENT_ANGLES, _state(first, 0.0))
    (cmd,) = bus.on(MPC_TORQUE_COMMAND.name)
    (ros,) = bus.on(DIAGNOSTICS.name)
    assert dict(ros.values)['phases'] == 'double-support' and ros.level in (0, 1)
    # the oracle: the same controller core, solved directly on the double-support target
    q0, q1 = quantise_plans(plans, 100.0)
    # (default reference: the capture's boundary states with its finite-difference rates)
    reference = boundary_reference(captured_boundary_plans(sch.plans, sch.fd_stance_rates),
                                   swing_fraction=n.ds_settings.swing_fraction,
                                   stance_delay=n.ds_settings.stance_delay)
    core = DoubleSupportMpc(cases.model(), MpcSettings(knots=6, jit=False), n.ds_settings,
                            reference=reference)
    t0, t1 = phase_target(q0, q1), phase_target(q1, None)   # presolved as the node does
    core.prepare(t0, nominal_start_state(t0, None))
    core.prepare(t1, nominal_start_state(t1, t0))
    res = core.solve(0.0, np.concatenate([first.z0, first.dz0]), t0)
    assert res.solver_status == 'RTI'   # the first control step is a real-time iteration
    np.testing.assert_allclose(cmd.data, torques_from_inputs(res.w, first.stance), atol=1e-9)
    trailing_ankle = TORQUES.index(f'{first.stance.other.label}_ankle')
    assert abs(cmd.data[trailing_ankle]) > 1.0            # the trailing foot pushes off
    (pred,) = bus.on(MPC_PREDICTION.name)
    assert pred.as_table().shape == (7, 6)


@pytest.mark.parametrize('overrides, needle', [
    ({'phases': 'double'}, 'phases'),
    ({'phases': 'double-support', 'mode': 'tracking'}, 'tracking'),
    ({'phases': 'double-support', 'double_support.reference': 'x'}, 'reference'),
])
def test_bad_phase_settings_are_config_errors(overrides, needle):
    from gait_contract.errors import ConfigError

    with pytest.raises(ConfigError, match=needle):
        MpcNode(FakeContext(MpcNode, Bus(), {**FAST, **overrides}))


def test_double_support_reference_from_the_received_plans():
    bus = Bus()
    n = MpcNode(FakeContext(MpcNode, bus, {**FAST, 'phases': 'double-support',
                                           'double_support.reference': 'landing'}))
    assert n.mpc.reference is None
    _, plans = _default_gait()
    for plan in plans:
        bus.deliver(STEP_PLAN, plan.to_record())
    for plan in plans:   # the Hermite joins each received plan's boundary postures
        ends = n.mpc.reference(np.array([plan.t_start_s, plan.t_end_s]), plan)
        np.testing.assert_allclose(ends, [plan.z0, plan.zT], atol=1e-12)
