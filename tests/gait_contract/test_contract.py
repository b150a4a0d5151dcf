import numpy as np
import pytest

from gait_contract import joints, layouts, topics
from gait_contract.joints import Stance
from gait_contract.records import MultiArrayRecord, StepPlan


@pytest.mark.parametrize('stance', list(Stance))
def test_segment_and_torque_maps_are_inverse(stance):
    z = np.arange(5.0) + 1.0
    seg = joints.segments_from_coordinates(z, stance)
    np.testing.assert_array_equal(joints.coordinates_from_segments(seg, stance), z)
    w = np.arange(6.0) + 1.0
    tau = joints.torques_from_inputs(w, stance)
    np.testing.assert_array_equal(joints.inputs_from_torques(tau, stance), w)


def test_left_stance_puts_stance_thigh_on_left_thigh():
    z = np.array([0.0, 1.0, 2.0, 3.0, 4.0])  # psi, alpha1 (stance), alpha2, beta1, beta2
    seg = dict(zip(joints.SEGMENTS, joints.segments_from_coordinates(z, Stance.LEFT), strict=True))
    assert seg == {'trunk': 0.0, 'left_thigh': 1.0, 'right_thigh': 2.0,
                   'left_shin': 3.0, 'right_shin': 4.0}
    w = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])  # u1 u2 q1 q2 P1 P2
    tau = dict(zip(joints.TORQUES, joints.torques_from_inputs(w, Stance.LEFT), strict=True))
    assert tau == {'left_knee': 1.0, 'right_knee': 2.0, 'left_hip': 3.0, 'right_hip': 4.0,
                   'left_ankle': 5.0, 'right_ankle': 6.0}


def test_step_plan_round_trip_and_layout():
    rng = np.random.default_rng(0)
    plan = StepPlan(3, Stance.LEFT, 1.25, 0.6, 1.4, *rng.normal(size=(4, 5)))
    arr = plan.to_array()
    assert arr.size == layouts.STEP_PLAN.size == 25
    back = StepPlan.from_array(arr)
    assert back.stance is Stance.LEFT and back.index == 3
    np.testing.assert_array_equal(back.to_array(), arr)
    rec = plan.to_record()
    assert rec.dims[0][0].split(',')[5] == 'z0.psi'
    with pytest.raises(ValueError):
        StepPlan.from_array(arr[:-1])


def test_table_layout_reshapes():
    rec = MultiArrayRecord.table('knot', layouts.PREDICTION_COLUMNS, np.arange(18.0))
    assert rec.as_table().shape == (3, 6)
    assert rec.dims[1][0] == ','.join(layouts.PREDICTION_COLUMNS)


def test_topic_names_unique_and_step_plan_latched():
    names = [t.name for t in topics.ALL_TOPICS]
    assert len(names) == len(set(names))
    assert topics.STEP_PLAN.qos.transient_local
    assert topics.topic_by_name('/plant/segment_angles').msg_type == topics.JOINT_STATE


@pytest.mark.parametrize('index, value', [(2, np.nan), (3, 0.0), (3, -0.5), (7, np.inf)])
def test_step_plan_from_array_refuses_what_no_step_can_be(index, value):
    arr = StepPlan(0, Stance.RIGHT, 0.0, 0.6, 0.1, *np.zeros((4, 5))).to_array()
    arr[index] = value
    with pytest.raises(ValueError):
        StepPlan.from_array(arr)


def test_decode_plan_round_trips_and_rejects_malformed_records() -> None:
    from gait_contract.schedule import decode_plan

    plan = StepPlan(2, Stance.LEFT, 0.5, 0.55, 0.65, np.arange(5.0), np.ones(5), np.zeros(5),
                    np.full(5, -1.0))
    back = decode_plan(plan.to_record())
    assert back.index == 2 and back.stance == Stance.LEFT and back.t_toe_off_s == 0.65
    np.testing.assert_array_equal(back.zT, plan.zT)
    for bad in (object(), MultiArrayRecord.flat(layouts.TORQUE_COMMAND, np.zeros(6))):
        with pytest.raises(ValueError):
            decode_plan(bad)


def test_warn_once_counts_every_input_and_logs_each_kind_once() -> None:
    from gait_contract.node_api import WarnOnce

    class Ctx:
        logs: list[tuple[str, str]] = []

        def log(self, level: str, message: str) -> None:
            self.logs.append((level, message))

    ctx = Ctx()
    warn = WarnOnce(ctx)  # type: ignore[arg-type]
    warn('plan', 'first')
    warn('plan', 'second')
    warn(('state', 3), 'third')
    warn('stale', 'skipped, not malformed', count=False)
    assert warn.count == 3
    assert ctx.logs == [('warn', 'first'), ('warn', 'third'), ('warn', 'skipped, not malformed')]


def test_status_throttle_sends_changes_at_once_and_repeats_once_a_period():
    from gait_contract.errors import ConfigError
    from gait_contract.node_api import StatusThrottle, status_throttle

    throttle = StatusThrottle(1.0)
    sent = [t for t, level, msg in [(0.0, 0, 'ok'), (0.01, 0, 'ok'), (0.5, 1, 'late'),
                                    (0.6, 1, 'late'), (0.7, 0, 'ok'), (1.69, 0, 'ok'),
                                    (1.7, 0, 'ok'), (1.71, 0, 'ok'), (0.2, 0, 'ok')]
            if throttle.due(t, level, msg)]
    # changes at once, a repeat after a period, and a clock that went back (a new run)
    assert sent == [0.0, 0.5, 0.7, 1.7, 0.2]
    every = StatusThrottle(0.0)
    assert all(every.due(0.1 * k, 0, 'ok') for k in range(5))
    assert status_throttle('2.5').period_s == 2.5
    for bad in (-1.0, float('inf'), float('nan'), 'soon'):
        with pytest.raises(ConfigError, match=r'diagnostics\.period_s'):
            status_throttle(bad)
