"""PlaybackNode against a tiny fake NodeContext (no gait_sim runtime)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mocap_synth as ms
import numpy as np
import pytest

from gait_contract.errors import GaitInputError
from gait_contract.joints import SEGMENTS
from gait_contract.layouts import CAPTURE_COLUMNS
from gait_contract.layouts import STEP_PLAN as STEP_PLAN_LAYOUT
from gait_contract.records import (
    JointStateRecord,
    MarkerArrayRecord,
    MultiArrayRecord,
    StepPlan,
)
from gait_contract.topics import (
    CAPTURE_FRAMES,
    CAPTURED_BOUNDARIES,
    MOCAP_MARKERS,
    MOCAP_SEGMENT_ANGLES,
    READY,
    STEP_PLAN,
    Topic,
)
from gait_mocap.markers import LEG_OFFSET_M
from gait_mocap.playback import load_schedule
from gait_mocap.playback_node import PlaybackNode
from gait_model.config import ModelConfig


class _Pub:
    def __init__(self, ctx: FakeContext, topic: Topic) -> None:
        self.ctx, self.topic = ctx, topic

    def publish(self, record: Any) -> None:
        self.ctx.published.setdefault(self.topic.name, []).append((self.ctx.t, record))


class FakeContext:
    """Parameters, publishers, one clock; timers fire at k * period (k >= 1) like rclpy."""

    def __init__(self, **overrides: Any) -> None:
        self.name = PlaybackNode.NAME
        self.params = {**PlaybackNode.PARAMETERS, **overrides}
        self.published: dict[str, list[tuple[float, Any]]] = {}
        self.topics: list[Topic] = []
        self.timers: list[tuple[float, Callable[[], None]]] = []
        self.logs: list[tuple[str, str]] = []
        self.t = 0.0

    def create_publisher(self, topic: Topic) -> _Pub:
        self.topics.append(topic)
        return _Pub(self, topic)

    def create_subscription(self, topic: Topic, callback: Any) -> None:
        raise AssertionError('playback subscribes to nothing')

    def create_raw_subscription(self, topic: Topic, callback: Any) -> None:
        raise AssertionError('playback subscribes to nothing')

    def create_timer(self, period_s: float, callback: Callable[[], None]) -> None:
        self.timers.append((period_s, callback))

    def now_s(self) -> float:
        return self.t

    def parameter(self, name: str) -> Any:
        return self.params[name]

    def log(self, level: str, message: str) -> None:
        self.logs.append((level, message))

    def run(self, until_s: float) -> None:
        (period, callback), = self.timers
        for k in range(1, math.floor(until_s / period + 1e-9) + 1):
            self.t = k * period
            callback()


def _lengths(**params: Any) -> tuple[float, float]:
    p = ModelConfig.from_parameters({**PlaybackNode.PARAMETERS, **params}.__getitem__).parameters()
    return p.La, p.Lb


def test_parameters_include_the_model_configuration() -> None:
    for name in ModelConfig.PARAMETERS:
        assert name in PlaybackNode.PARAMETERS
    for name, default in (('mocap_file', ''), ('steps', 2), ('first_step', 0), ('rate_hz', 0.0),
                          ('unit', ''), ('publish_markers', True)):
        assert PlaybackNode.PARAMETERS[name] == default


def test_default_gait_plays_plans_then_frames() -> None:
    ctx = FakeContext(steps=3)
    node = PlaybackNode(ctx)
    assert {t.name for t in ctx.topics} == {MOCAP_SEGMENT_ANGLES.name, MOCAP_MARKERS.name,
                                            STEP_PLAN.name, CAPTURED_BOUNDARIES.name,
                                            CAPTURE_FRAMES.name, READY.name}
    (frames,) = (r for _, r in ctx.published[CAPTURE_FRAMES.name])   # tracking mode's
    table = frames.as_table()
    assert frames.dims[1][0] == ','.join(CAPTURE_COLUMNS) and table.shape[1] == 6
    np.testing.assert_allclose(table[:, 0],
                               np.asarray(node.kinematics.times_s) - node.schedule.t0_s)
    (ready,) = (r for _, r in ctx.published[READY.name])
    assert ready.name == 'mocap_playback' and dict(ready.values)['steps'] == '3'
    captured = [StepPlan.from_array(r.data) for _, r in ctx.published[CAPTURED_BOUNDARIES.name]]
    assert [p.index for p in captured] == [0, 1, 2]
    for cap, plan in zip(captured, node.plans, strict=True):   # boundary postures only
        np.testing.assert_array_equal(cap.z0, plan.z0)
        np.testing.assert_array_equal(cap.zT, plan.zT)
        assert (cap.t_start_s, cap.duration_s) == (plan.t_start_s, plan.duration_s)
    plans = ctx.published[STEP_PLAN.name]
    assert len(plans) == 3 and all(t == 0.0 for t, _ in plans)  # at construction
    decoded = []
    for _, record in plans:
        assert isinstance(record, MultiArrayRecord)
        assert record.dims[0][0] == STEP_PLAN_LAYOUT.label
        decoded.append(StepPlan.from_array(record.data))
    assert [p.index for p in decoded] == [0, 1, 2]
    for a, b in zip(decoded, node.plans, strict=True):
        np.testing.assert_array_equal(a.to_array(), b.to_array())
    la, lb = _lengths()
    assert node.schedule.thigh_length_m == pytest.approx(la)
    assert node.schedule.shin_length_m == pytest.approx(lb)
    assert MOCAP_SEGMENT_ANGLES.name not in ctx.published  # nothing before the first tick

    t_end = node.plans[-1].t_end_s
    ctx.run(t_end + 0.5)
    angles = ctx.published[MOCAP_SEGMENT_ANGLES.name]
    kin, schedule = node.kinematics, node.schedule
    first, last = schedule.frames[0][0], schedule.frames[-1][1]
    assert len(angles) == last - first + 1
    stamps = np.array([r.stamp_s for _, r in angles])
    np.testing.assert_allclose(stamps, kin.times_s[first:last + 1] - schedule.t0_s, atol=1e-12)
    assert stamps[0] == 0.0 and stamps[-1] == pytest.approx(t_end)
    for (t_pub, rec), frame in zip(angles, range(first, last + 1), strict=True):
        assert isinstance(rec, JointStateRecord)
        assert rec.names == SEGMENTS
        assert rec.stamp_s <= t_pub + 1e-9  # never published ahead of the clock
        np.testing.assert_array_equal(rec.position, kin.angles[frame])
        np.testing.assert_array_equal(rec.velocity, kin.rates[frame])
    markers = ctx.published[MOCAP_MARKERS.name]
    assert len(markers) == len(angles)


def test_markers_are_rep103_stick_figures() -> None:
    ctx = FakeContext(steps=2)
    node = PlaybackNode(ctx)
    ctx.run(0.05)
    _, first = ctx.published[MOCAP_MARKERS.name][0]
    assert isinstance(first, MarkerArrayRecord) and first.stamp_s == 0.0
    strips = {s.id: s for s in first.strips}
    right_leg, left_leg = strips[2].points, strips[3].points
    assert np.all(right_leg[:, 1] == -LEG_OFFSET_M) and np.all(left_leg[:, 1] == LEG_OFFSET_M)
    kin, frame = node.kinematics, node.schedule.frames[0][0]
    ankle = kin.points['right_ankle'][frame]  # step 0 of the default gait: right stance
    assert right_leg[2, 0] == pytest.approx(0.0)  # stance ankle at the world origin in x
    assert right_leg[2, 2] == pytest.approx(ankle[1])  # sagittal y -> world z
    trunk = strips[0].points
    assert trunk[1, 2] > trunk[0, 2] > right_leg[2, 2]  # neck above pelvis above ankle


def test_cmu_file_with_first_step_and_resampling(cmu_trials: list[Path]) -> None:
    path = str(cmu_trials[1])
    ctx = FakeContext(mocap_file=path, steps=2, first_step=1, rate_hz=100.0,
                      publish_markers=False)
    node = PlaybackNode(ctx)
    assert MOCAP_MARKERS.name not in {t.name for t in ctx.topics}
    la, lb = _lengths()
    _, _, whole = load_schedule(path, steps=None, thigh_length_m=la, shin_length_m=lb)
    np.testing.assert_allclose(node.plans[0].z0, whole.plans[1].z0)
    assert node.plans[0].t_start_s == 0.0
    ctx.run(node.plans[-1].t_end_s + 0.1)
    angles = [r for _, r in ctx.published[MOCAP_SEGMENT_ANGLES.name]]
    stamps = np.array([r.stamp_s for r in angles])
    np.testing.assert_allclose(stamps, np.arange(stamps.size) / 100.0, atol=1e-12)
    assert stamps[-1] <= node.plans[-1].t_end_s < stamps[-1] + 0.01
    kin = node.kinematics
    k = 37
    expect = [np.interp(stamps[k] + node.schedule.t0_s, kin.times_s, kin.angles[:, j])
              for j in range(5)]
    np.testing.assert_allclose(angles[k].position, expect)


def test_bad_file_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / 'walk.bvh'
    bad.write_text('HIERARCHY\nROOT a\n{\n')
    with pytest.raises(GaitInputError, match=r'walk\.bvh'):
        PlaybackNode(FakeContext(mocap_file=str(bad)))
    walk = tmp_path / 'synthetic.bvh'
    walk.write_text(ms.walker_bvh(n_frames=400))
    assert len(PlaybackNode(FakeContext(mocap_file=str(walk), steps=0)).plans) >= 4  # 0 = all
    with pytest.raises(GaitInputError, match='consecutive steps'):
        PlaybackNode(FakeContext(mocap_file=str(walk), steps=50))


def test_double_support_plans_are_the_landing_consistent_ones() -> None:
    """phases=double-support: the same steps and postures, boundary rates after the landing.

    With the pinned stance ankle (heel rocker off); the rolling landing of the default:
    ``tests/gait_mpc/test_heel_rocker_mpc.py``.
    """
    from gait_contract.errors import ConfigError
    from gait_model.double_support import HEEL_ROCKER_KEY, build_double_support
    from gait_model.dynamics import relabel
    from gait_mpc.double_support import DoubleSupportSettings, landing_plans

    seed = PlaybackNode(FakeContext(steps=2, phases='seed'))
    ctx = FakeContext(steps=2, phases='double-support', **{HEEL_ROCKER_KEY: 0.0})
    node = PlaybackNode(ctx)
    published = [StepPlan.from_array(r.data) for _, r in ctx.published[STEP_PLAN.name]]
    for a, b in zip(published, node.plans, strict=True):
        np.testing.assert_array_equal(a.to_array(), b.to_array())
    # the oracle: the MPC's own foot and landing map, built independently of the node
    config = ModelConfig()
    model = config.build()
    ds = build_double_support(model, DoubleSupportSettings().foot(config.parameters().height_m))
    sch = seed.schedule
    expect = landing_plans(sch.plans, sch.hip_velocity, sch.fd_stance_rates, ds, 'braced')
    for got, want, pinned in zip(node.plans, expect, seed.plans, strict=True):
        np.testing.assert_allclose(got.to_array(), want.to_array(), atol=1e-12)
        np.testing.assert_array_equal(got.z0, pinned.z0)        # postures and times unchanged
        np.testing.assert_array_equal(got.zT, pinned.zT)
        assert (got.t_start_s, got.t_toe_off_s) == (pinned.t_start_s, pinned.t_toe_off_s)
        assert got.t_toe_off_s > got.t_start_s                   # a double support to run
        assert np.abs(np.asarray(got.dz0) - pinned.dz0).max() > 1e-3   # new rates
        # consistent with both contacts: trailing ankle on its toe circle, no rate along it
        z, dz = np.asarray(got.z0), np.asarray(got.dz0)
        np.testing.assert_allclose(ds.project_velocity(z, dz, ds.toe_point(z)), dz, atol=1e-9)
    # the end of a step is the start of the next (in that step's labels)
    np.testing.assert_allclose(node.plans[0].dzT, relabel(node.plans[1].dz0), atol=1e-9)
    with pytest.raises(ConfigError, match='phases'):
        PlaybackNode(FakeContext(phases='double'))
    with pytest.raises(ConfigError, match=r'double_support\.landing'):
        PlaybackNode(FakeContext(phases='double-support', **{'double_support.landing': 'x'}))


def test_prerendered_records_are_the_ones_built_on_demand() -> None:
    """The node builds every sample's records at start-up; they equal fresh ones."""
    from gait_contract.topics import MARKER_ARRAY
    from gait_record.record_cdr import encode

    ctx = FakeContext(steps=2)
    node = PlaybackNode(ctx)
    fresh = PlaybackNode(FakeContext(steps=2, publish_markers=False)).playback
    pb = node.playback
    for k in (0, pb.n_samples // 2, pb.n_samples - 1):
        assert pb.segment_angles(k) is pb.segment_angles(k)      # kept, not rebuilt
        a, b = pb.segment_angles(k), fresh.segment_angles(k)
        assert a.stamp_s == b.stamp_s
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.velocity, b.velocity)
        m = pb.markers(k)
        assert m is pb.markers(k)
        assert encode(m, MARKER_ARRAY) == encode(fresh.markers(k), MARKER_ARRAY)   # same bytes
    ctx.run(pb.stamps_s[-1] + 0.1)
    sent = [r for _, r in ctx.published[MOCAP_MARKERS.name]]
    assert len(sent) == pb.n_samples and all(r is pb.markers(k) for k, r in enumerate(sent))
