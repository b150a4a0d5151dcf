import json

import numpy as np
import pytest

from gait_contract import topics
from gait_contract.errors import BagReadError
from gait_contract.joints import SEGMENTS, TORQUES, Stance
from gait_contract.layouts import MPC_DIAGNOSTICS
from gait_contract.records import JointStateRecord, MultiArrayRecord, StepPlan
from gait_record.bag import BagWriter
from gait_record.run_data import (
    DRAWING_FRACTIONS,
    load_run,
    run_from_messages,
    stick_points,
    synthetic_messages,
)

JS, FA = topics.JOINT_STATE, topics.FLOAT64_MULTI_ARRAY


def write_bag(path, messages, metadata):
    with BagWriter(path, metadata=metadata) as writer:
        for name, _type, t_ns, record in messages:
            writer.write_record(topics.topic_by_name(name), record, t_ns)
    return path


def _plan(index, stance, t0, duration):
    return StepPlan(index, stance, t0, duration, t0 + 0.1, np.zeros(5), np.zeros(5),
                    np.zeros(5), np.zeros(5))


def _minimal(plant_times=(0.0, 0.1, 0.2, 0.3), mocap_times=(0.0, 0.1, 0.2, 0.3, 0.4)):
    msgs = [(topics.PLANT_SEGMENT_ANGLES.name, JS, int(t * 1e9),
             JointStateRecord(t, SEGMENTS, np.full(5, t))) for t in plant_times]
    msgs += [(topics.MOCAP_SEGMENT_ANGLES.name, JS, int(t * 1e9),
              JointStateRecord(t, SEGMENTS, np.zeros(5))) for t in mocap_times]
    msgs.append((topics.STEP_PLAN.name, FA, 0, _plan(0, Stance.RIGHT, 0.0, 0.4).to_record()))
    return msgs


def test_joint_states_are_reordered_by_name_and_sorted_by_stamp():
    names = ('left_shin', 'trunk', 'right_shin', 'left_thigh', 'right_thigh')
    values = {'trunk': 1.0, 'right_thigh': 2.0, 'left_thigh': 3.0, 'right_shin': 4.0,
              'left_shin': 5.0}
    msgs = _minimal()
    msgs = [m for m in msgs if m[0] != topics.PLANT_SEGMENT_ANGLES.name]
    for t in (0.3, 0.1, 0.0, 0.2):  # out of order on purpose
        pos = [values[n] * (1 + t) for n in names]
        msgs.append((topics.PLANT_SEGMENT_ANGLES.name, JS, 0,
                     JointStateRecord(t, names, pos, [10 * p for p in pos])))
    run = run_from_messages(msgs)
    np.testing.assert_array_equal(run.plant.times_s, [0.0, 0.1, 0.2, 0.3])
    expected = np.array([[values[s] * (1 + t) for s in SEGMENTS] for t in run.plant.times_s])
    np.testing.assert_allclose(run.plant.angles, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(run.plant.rates, 10 * expected, rtol=0, atol=1e-14)
    assert np.all(np.isnan(run.plant.effort))  # not given -> NaN
    assert np.all(np.isnan(run.mocap.rates))


def test_a_joint_state_missing_a_segment_is_an_error():
    msgs = _minimal()
    msgs.append((topics.PLANT_SEGMENT_ANGLES.name, JS, 0,
                 JointStateRecord(0.05, SEGMENTS[:4], np.zeros(4))))
    with pytest.raises(BagReadError, match='left_shin'):
        run_from_messages(msgs)


@pytest.mark.parametrize('missing', [t.name for t in (
    topics.PLANT_SEGMENT_ANGLES, topics.MOCAP_SEGMENT_ANGLES, topics.STEP_PLAN)])
def test_missing_required_topic_is_a_one_line_error(missing):
    msgs = [m for m in _minimal() if m[0] != missing]
    with pytest.raises(BagReadError) as err:
        run_from_messages(msgs, source='some/bag')
    text = str(err.value)
    assert missing in text and 'some/bag' in text and '\n' not in text


def test_no_time_overlap_is_an_error():
    msgs = _minimal(mocap_times=(5.0, 5.1, 5.2))
    with pytest.raises(BagReadError, match='no time overlap') as err:
        run_from_messages(msgs)
    assert '\n' not in str(err.value)


def test_overlap_of_a_single_plant_sample_is_not_enough():
    with pytest.raises(BagReadError, match='no time overlap'):
        run_from_messages(_minimal(mocap_times=(0.3, 0.35, 0.4)))


def test_window_is_the_intersection_of_plant_mocap_and_steps():
    run = run_from_messages(_minimal(plant_times=np.arange(0.0, 0.5, 0.05),
                                     mocap_times=(0.1, 0.2, 0.3, 0.45)))
    assert run.window() == (0.1, 0.4)  # mocap start, plan end


def test_last_plan_per_index_wins_and_plans_are_sorted():
    msgs = _minimal()
    msgs.append((topics.STEP_PLAN.name, FA, 5, _plan(1, Stance.LEFT, 0.4, 0.5).to_record()))
    msgs.append((topics.STEP_PLAN.name, FA, 9, _plan(0, Stance.RIGHT, 0.0, 0.45).to_record()))
    run = run_from_messages(msgs)
    assert [p.index for p in run.plans] == [0, 1]
    assert run.plans[0].duration_s == 0.45 and run.plans[1].stance is Stance.LEFT


def test_malformed_step_plan_is_an_error():
    msgs = _minimal()
    msgs.append((topics.STEP_PLAN.name, FA, 0, MultiArrayRecord((('x', 3, 3),), [1, 2, 3])))
    with pytest.raises(BagReadError, match='malformed message on /gait/step_plan'):
        run_from_messages(msgs)


def test_diagnostic_tables_and_torques_follow_their_labels():
    fields = MPC_DIAGNOSTICS.fields
    shuffled = fields[::-1]
    rows = np.arange(20.0).reshape(2, 10)  # columns in `shuffled` order
    msgs = _minimal()
    msgs.append((topics.MPC_DIAGNOSTICS.name, FA, 0,
                 MultiArrayRecord.table('solves', shuffled, rows)))
    tau_names = TORQUES[::-1]
    msgs.append((topics.MPC_TORQUE_COMMAND.name, FA, 2_000_000_000,
                 MultiArrayRecord((( ','.join(tau_names), 6, 6),), np.arange(6.0))))
    msgs.append((topics.MPC_TORQUE_COMMAND.name, FA, 1_000_000_000,
                 MultiArrayRecord((( ','.join(tau_names), 6, 6),), np.arange(6.0) + 10)))
    run = run_from_messages(msgs)
    for k, name in enumerate(fields):
        np.testing.assert_array_equal(run.diagnostics[:, k], rows[:, shuffled.index(name)])
    np.testing.assert_array_equal(run.torque_times_s, [1.0, 2.0])
    np.testing.assert_array_equal(run.torques[1], np.arange(6.0)[::-1])
    np.testing.assert_array_equal(run.torques[0], np.arange(6.0)[::-1] + 10)


def test_metadata_is_optional_and_parsed_tolerantly():
    run = run_from_messages(_minimal())
    assert run.mode is None and run.subject is None and run.rate_hz is None
    assert run.realtime_factor is None and run.config == {}
    run = run_from_messages(_minimal(), {'subject': '{not json', 'rate_hz': 'fast',
                                         'realtime_factor': 'nan', 'mode': 'tracking'})
    assert run.subject is None and run.rate_hz is None and run.realtime_factor is None
    assert run.mode == 'tracking'
    run = run_from_messages(_minimal(), {'subject': json.dumps({'mass_kg': 80, 'height_m': 1.8}),
                                         'rate_hz': '50', 'realtime_factor': '3.5'})
    assert run.subject == {'mass_kg': 80.0, 'height_m': 1.8}
    assert run.rate_hz == 50.0 and run.realtime_factor == 3.5


def test_rate_falls_back_to_the_solve_stamps():
    msgs = _minimal()
    for i in range(5):
        row = np.zeros(10)
        row[MPC_DIAGNOSTICS.index('stamp')] = 0.02 * i
        msgs.append((topics.MPC_DIAGNOSTICS.name, FA, 0, MultiArrayRecord.flat(MPC_DIAGNOSTICS,
                                                                               row)))
    assert run_from_messages(msgs).rate_hz == pytest.approx(50.0)


def test_stick_points_keep_segment_lengths_and_directions():
    height = 1.8
    angles = np.radians([10.0, 20.0, -15.0, 5.0, -40.0])
    pts = stick_points(angles, height, hip_xz=(1.0, 0.9))
    trunk = pts['trunk'][1] - pts['trunk'][0]
    assert np.hypot(*trunk) == pytest.approx(DRAWING_FRACTIONS['trunk'] * height)
    assert trunk[0] < 0  # positive trunk angle leans back (-x)
    right = pts['right_leg']
    thigh, shin = right[1] - right[0], right[2] - right[1]
    assert np.hypot(*thigh) == pytest.approx(DRAWING_FRACTIONS['thigh'] * height)
    assert np.hypot(*shin) == pytest.approx(DRAWING_FRACTIONS['shin'] * height)
    assert thigh[0] > 0 and shin[1] < 0  # positive thigh angle: knee forward
    assert np.arctan2(thigh[0], -thigh[1]) == pytest.approx(angles[1])
    assert np.arctan2(shin[0], -shin[1]) == pytest.approx(angles[3])
    left = pts['left_leg']
    assert np.arctan2(*(left[2] - left[1]) * [1, -1]) == pytest.approx(angles[4])


@pytest.fixture(scope='module')
def synthetic():
    return synthetic_messages(offset_rad=np.radians([1, 2, 3, 4, 5]),
                              amplitude_rad=np.radians([0, 3, 2, 1, 4]))


def test_bag_round_trip_gives_identical_arrays(tmp_path, synthetic):
    msgs, md = synthetic
    write_bag(tmp_path / 'run' / 'bag', msgs, md)
    mem = run_from_messages(msgs, md)
    for path in (tmp_path / 'run' / 'bag', tmp_path / 'run'):  # bag dir or run dir
        run = load_run(path)
        assert run.source == str(tmp_path / 'run' / 'bag')
        for name in ('plant', 'mocap', 'reference'):
            a, b = getattr(mem, name), getattr(run, name)
            for field in ('times_s', 'angles', 'rates', 'effort'):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        np.testing.assert_array_equal(mem.torques, run.torques)
        np.testing.assert_array_equal(mem.torque_times_s, run.torque_times_s)
        np.testing.assert_array_equal(mem.diagnostics, run.diagnostics)
        assert [p.to_array().tolist() for p in mem.plans] == \
            [p.to_array().tolist() for p in run.plans]
        assert len(run.plant_markers) == len(mem.plant_markers) > 0
        np.testing.assert_array_equal(run.mocap_markers[3].strips[1].points,
                                      mem.mocap_markers[3].strips[1].points)
        assert run.metadata == md


def test_load_run_rejects_what_is_not_a_bag(tmp_path):
    with pytest.raises(BagReadError, match='no such bag'):
        load_run(tmp_path / 'absent')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagReadError, match=r'metadata\.yaml'):
        load_run(tmp_path / 'empty')
