"""ReferenceNode against a tiny fake NodeContext (no runtime dependency)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from gait_contract.joints import SEGMENTS, Stance, coordinates_from_segments
from gait_contract.records import JointStateRecord, MultiArrayRecord, StepPlan
from gait_contract.topics import REFERENCE_SEGMENT_ANGLES, STEP_PLAN, Topic
from gait_model.config import ModelConfig
from gait_model.dynamics import linearisation
from gait_reference.boundary_value import ballistic_step, normal_modes
from gait_reference.reference_node import ReferenceNode


class _Pub:
    def __init__(self, sink: list, topic: Topic) -> None:
        self.sink, self.topic = sink, topic

    def publish(self, record: Any) -> None:
        self.sink.append((self.topic.name, record))


class FakeContext:
    """Implements the NodeContext methods the node uses; the test drives clock and timers."""

    def __init__(self, params: dict[str, Any]) -> None:
        self.params = params
        self.t = 0.0
        self.published: list[tuple[str, Any]] = []
        self.subs: dict[str, Callable[[Any], None]] = {}
        self.timers: list[tuple[float, Callable[[], None]]] = []
        self.logs: list[tuple[str, str]] = []

    name = 'reference'

    def create_publisher(self, topic: Topic) -> _Pub:
        return _Pub(self.published, topic)

    def create_subscription(self, topic: Topic, callback) -> None:
        self.subs[topic.name] = callback

    def create_timer(self, period_s: float, callback) -> None:
        self.timers.append((period_s, callback))

    def now_s(self) -> float:
        return self.t

    def parameter(self, name: str) -> Any:
        return self.params[name]

    def log(self, level: str, message: str) -> None:
        self.logs.append((level, message))

    def run_until(self, t_end: float) -> None:
        (period, cb), = self.timers
        k = round(self.t / period)
        while k * period <= t_end + 1e-12:
            self.t = k * period
            cb()
            k += 1


def _plan(index: int, stance: Stance, t0: float, T: float, z0, zT) -> MultiArrayRecord:
    return StepPlan(index=index, stance=stance, t_start_s=t0, duration_s=T,
                    t_toe_off_s=t0 + 0.1, z0=z0, zT=zT, dz0=np.zeros(5),
                    dzT=np.zeros(5)).to_record()


Z0 = np.array([0.05, -0.35, 0.30, -0.40, -0.10])
ZT = np.array([0.02, 0.30, -0.28, 0.05, -0.45])


@pytest.fixture
def ctx() -> FakeContext:
    return FakeContext({**ReferenceNode.PARAMETERS, 'phases': 'seed'})


def _angles(ctx: FakeContext) -> list[JointStateRecord]:
    return [r for name, r in ctx.published if name == REFERENCE_SEGMENT_ANGLES.name]


def test_parameters_and_wiring(ctx) -> None:
    assert ReferenceNode.NAME == 'reference'
    assert set(ModelConfig.PARAMETERS) < set(ReferenceNode.PARAMETERS)
    assert ReferenceNode.PARAMETERS['rate_hz'] == 100.0
    node = ReferenceNode(ctx)
    assert STEP_PLAN.name in ctx.subs
    assert ctx.timers[0][0] == pytest.approx(0.01)
    node.close()
    node.close()


def test_publishes_the_active_step_in_anatomical_order(ctx) -> None:
    ReferenceNode(ctx)
    # Second step (left stance) arrives first: plans must be sorted by start time.
    ctx.subs[STEP_PLAN.name](_plan(1, Stance.LEFT, 0.8, 0.6, ZT[[0, 2, 1, 4, 3]], Z0))
    ctx.subs[STEP_PLAN.name](_plan(0, Stance.RIGHT, 0.2, 0.6, Z0, ZT))
    ctx.run_until(2.0)
    out = _angles(ctx)
    stamps = np.array([r.stamp_s for r in out])
    assert stamps.min() == pytest.approx(0.2) and stamps.max() == pytest.approx(1.4)
    assert len(out) == 121            # 0.20 .. 1.40 at 100 Hz, nothing before or after
    assert all(r.names == SEGMENTS for r in out)
    B1, A = linearisation(ModelConfig().parameters())
    step0 = ballistic_step(B1, A, Z0, ZT, 0.6)
    step1 = ballistic_step(B1, A, ZT[[0, 2, 1, 4, 3]], Z0, 0.6)
    for r in out:
        if r.stamp_s < 0.8 - 1e-9:
            stance, step, t0 = Stance.RIGHT, step0, 0.2
        else:
            stance, step, t0 = Stance.LEFT, step1, 0.8
        z, dz = step.evaluate(r.stamp_s - t0)
        assert np.allclose(coordinates_from_segments(r.position, stance), z, atol=1e-12)
        assert np.allclose(coordinates_from_segments(r.velocity, stance), dz, atol=1e-12)
    first = out[0]
    assert np.allclose(first.position, Z0)   # right stance: model order == anatomical order
    # At the left-stance step start the right thigh is the swing thigh (alpha2).
    at = next(r for r in out if abs(r.stamp_s - 0.8) < 1e-9)
    assert at.position[SEGMENTS.index('right_thigh')] == pytest.approx(ZT[1])
    assert at.position[SEGMENTS.index('left_thigh')] == pytest.approx(ZT[2])


def test_nothing_before_first_plan(ctx) -> None:
    ReferenceNode(ctx)
    ctx.run_until(0.5)
    assert _angles(ctx) == []
    ctx.subs[STEP_PLAN.name](_plan(0, Stance.RIGHT, 1.0, 0.5, Z0, ZT))
    ctx.run_until(0.99)
    assert _angles(ctx) == []


def test_resonant_plan_is_skipped_with_one_warning(ctx) -> None:
    ReferenceNode(ctx)
    B1, A = linearisation(ModelConfig().parameters())
    m = normal_modes(B1, A)
    T_res = float(np.pi / m.omega[m.stable][0])
    ctx.subs[STEP_PLAN.name](_plan(0, Stance.RIGHT, 0.0, T_res, Z0, ZT))
    ctx.subs[STEP_PLAN.name](_plan(1, Stance.LEFT, T_res, 0.5, ZT[[0, 2, 1, 4, 3]], Z0))
    ctx.run_until(T_res + 0.5)
    warns = [m for level, m in ctx.logs if level == 'warn']
    assert len(warns) == 1 and 'step 0' in warns[0] and 'reson' in warns[0]
    stamps = [r.stamp_s for r in _angles(ctx)]
    assert stamps and min(stamps) >= T_res - 1e-9      # only the second step was published


def test_malformed_plan_is_logged_not_raised(ctx) -> None:
    node = ReferenceNode(ctx)
    ctx.subs[STEP_PLAN.name](MultiArrayRecord((('x', 3, 3),), [1.0, 2.0, 3.0]))
    ctx.subs[STEP_PLAN.name](MultiArrayRecord((('x', 3, 3),), [1.0, 2.0, 3.0]))
    assert len([1 for level, _ in ctx.logs if level == 'warn']) == 1
    assert node.skipped_plans == 2
    ctx.run_until(0.1)
    assert _angles(ctx) == []


def test_resent_plan_replaces_the_old_one(ctx) -> None:
    ReferenceNode(ctx)
    ctx.subs[STEP_PLAN.name](_plan(0, Stance.RIGHT, 0.0, 0.5, Z0, ZT))
    ctx.subs[STEP_PLAN.name](_plan(0, Stance.RIGHT, 0.0, 0.5, Z0, 0.5 * ZT))
    ctx.run_until(0.5)
    out = _angles(ctx)
    assert len(out) == 51
    assert np.allclose(out[-1].position, 0.5 * ZT)


def test_seed_parameter_set(ctx) -> None:
    ctx.params['model.parameter_set'] = 'seed'
    ReferenceNode(ctx)
    ctx.subs[STEP_PLAN.name](_plan(0, Stance.RIGHT, 0.0, 0.5, Z0, ZT))
    ctx.run_until(0.25)
    B1, A = linearisation(ModelConfig(parameter_set='seed').parameters())
    z, _ = ballistic_step(B1, A, Z0, ZT, 0.5).evaluate(0.25)
    assert np.allclose(_angles(ctx)[-1].position, z)


@pytest.mark.parametrize('lead, fraction, t_ds', [
    (0.045, 0.0, 0.155),      # double support: 0.2 .. 0.355 s (off-tick)
    (0.01, 0.25, 0.14),       # 0.01 s + a quarter of the 0.2 s double support
])
def test_double_support_mode_references_both_phases_of_a_step(lead, fraction, t_ds) -> None:
    """Hermite of the boundary states until the (earlier) toe off, then the ballistic step."""
    from gait_model.double_support import TOE_OFF_LEAD_FRACTION_KEY, TOE_OFF_LEAD_KEY

    t0, T, toe = 0.2, 0.6, 0.2
    dz0 = np.array([0.1, -1.2, 2.0, -0.5, 1.5])
    dzT = np.array([-0.2, -0.8, 1.0, -1.5, 0.5])
    ctx = FakeContext({**ReferenceNode.PARAMETERS, 'phases': 'double-support',
                       TOE_OFF_LEAD_KEY: lead, TOE_OFF_LEAD_FRACTION_KEY: fraction})
    node = ReferenceNode(ctx)
    assert node.phases == 'double-support'
    plan = StepPlan(index=0, stance=Stance.RIGHT, t_start_s=t0, duration_s=T,
                    t_toe_off_s=t0 + toe, z0=Z0, zT=ZT, dz0=dz0, dzT=dzT)
    ctx.subs[STEP_PLAN.name](plan.to_record())
    ctx.run_until(t0 + T)
    out = _angles(ctx)
    assert len(out) == 61
    assert t_ds == pytest.approx(toe - lead - fraction * toe)
    # the oracle: the Hermite as a cubic polynomial through the boundary states
    basis = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, T, T ** 2, T ** 3],
                      [0, 1, 2 * T, 3 * T ** 2]], dtype=float)
    coef = np.linalg.solve(basis, np.vstack([Z0, dz0, ZT, dzT]))       # (4, 5)
    B1, A = linearisation(ModelConfig().parameters())
    z_ds = np.array([1.0, t_ds, t_ds ** 2, t_ds ** 3]) @ coef
    single = ballistic_step(B1, A, z_ds, ZT, T - t_ds)
    for r in out:
        t = r.stamp_s - t0
        z = coordinates_from_segments(r.position, Stance.RIGHT)
        dz = coordinates_from_segments(r.velocity, Stance.RIGHT)
        if t < t_ds - 1e-9:
            np.testing.assert_allclose(z, np.array([1.0, t, t ** 2, t ** 3]) @ coef, atol=1e-12)
            np.testing.assert_allclose(dz, np.array([0.0, 1.0, 2 * t, 3 * t ** 2]) @ coef,
                                       atol=1e-10)
        else:
            zs, dzs = single.evaluate(t - t_ds)
            np.testing.assert_allclose(z, zs, atol=1e-12)
            np.testing.assert_allclose(dz, dzs, atol=1e-12)
    np.testing.assert_allclose(coordinates_from_segments(out[0].velocity, Stance.RIGHT), dz0,
                               atol=1e-12)                              # starts at dz0
    np.testing.assert_allclose(coordinates_from_segments(out[-1].position, Stance.RIGHT), ZT,
                               atol=1e-9)                               # ends at zT
    # the seed mode of the same plan is one ballistic step over the whole duration
    seed = FakeContext({**ReferenceNode.PARAMETERS, 'phases': 'seed'})
    ReferenceNode(seed)
    seed.subs[STEP_PLAN.name](plan.to_record())
    seed.run_until(t0 + T)
    whole = ballistic_step(B1, A, Z0, ZT, T)
    for r in _angles(seed):
        np.testing.assert_allclose(coordinates_from_segments(r.position, Stance.RIGHT),
                                   whole.evaluate(r.stamp_s - t0)[0], atol=1e-12)


def test_bad_phase_or_lead_is_refused() -> None:
    from gait_contract.errors import ConfigError, GaitInputError
    from gait_model.double_support import TOE_OFF_LEAD_FRACTION_KEY, TOE_OFF_LEAD_KEY

    with pytest.raises(ConfigError):
        ReferenceNode(FakeContext({**ReferenceNode.PARAMETERS, 'phases': 'double'}))
    with pytest.raises(GaitInputError, match='toe_off_lead_s'):
        ReferenceNode(FakeContext({**ReferenceNode.PARAMETERS, 'phases': 'double-support',
                                   TOE_OFF_LEAD_KEY: -0.1}))
    with pytest.raises(ConfigError, match='toe_off_lead_fraction'):
        ReferenceNode(FakeContext({**ReferenceNode.PARAMETERS, 'phases': 'double-support',
                                   TOE_OFF_LEAD_FRACTION_KEY: 1.0}))


def test_a_step_evaluated_at_once_equals_it_sample_by_sample() -> None:
    """``PhasedStep.evaluate`` on an array (the node's per-step table) equals scalar calls."""
    from gait_reference.phased import phased_step

    B1, A = linearisation(ModelConfig().parameters())
    dz0 = np.array([0.1, -1.2, 2.0, -0.5, 1.5])
    dzT = np.array([-0.2, -0.8, 1.0, -1.5, 0.5])
    step = phased_step(B1, A, Z0, dz0, ZT, dzT, 0.6, 0.155)
    t = np.concatenate([np.linspace(0.0, 0.6, 61), [0.155, 0.7]])   # the joint, past the end
    z, dz = step.evaluate(t)
    assert z.shape == dz.shape == (t.size, 5)
    for i, ti in enumerate(t):
        zi, dzi = step.evaluate(float(ti))
        np.testing.assert_allclose(z[i], zi, rtol=0, atol=1e-13)
        np.testing.assert_allclose(dz[i], dzi, rtol=0, atol=1e-12)


def test_off_tick_times_are_evaluated_directly() -> None:
    """A timer that fires between the control ticks (realtime jitter) gets the exact value."""
    ctx = FakeContext({**ReferenceNode.PARAMETERS, 'phases': 'seed'})
    ReferenceNode(ctx)
    ctx.subs[STEP_PLAN.name](_plan(0, Stance.RIGHT, 0.0, 0.5, Z0, ZT))
    (_, cb), = ctx.timers
    B1, A = linearisation(ModelConfig().parameters())
    whole = ballistic_step(B1, A, Z0, ZT, 0.5)
    for t in (0.1, 0.1234, 0.25, 0.3333):
        ctx.t = t
        cb()
        z = coordinates_from_segments(_angles(ctx)[-1].position, Stance.RIGHT)
        np.testing.assert_allclose(z, whole.evaluate(t)[0], rtol=0, atol=1e-12)
