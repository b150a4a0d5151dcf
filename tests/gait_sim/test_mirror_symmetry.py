"""The whole pipeline is left-right symmetric: a mirrored capture gives the mirrored walk.

The model (two identical legs), the reference, the MPC and the plant treat the legs alike, so
swapping the legs of a capture (its joint names ``rThigh`` <-> ``lThigh``, ...) must swap
every left and right result and leave the trunk's alone. An independent check of every
stance-dependent sign and relabelling, and the evidence that a difference between the sides
of a walk comes from the capture, not from the code.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from gait_contract.joints import SEGMENTS
from gait_record.run_data import load_run
from gait_sim.pipeline import RunRequest, run_pipeline

_OTHER = {'right': 'left', 'left': 'right'}


def other_side(name: str) -> str:
    """The other side's segment or joint (``right_thigh`` -> ``left_thigh``; ``trunk``)."""
    side, _, rest = name.partition('_')
    return f'{_OTHER[side]}_{rest}' if side in _OTHER else name


def mirrored_bvh(src: Path, dst: Path) -> Path:
    """``src`` with its legs (and arms) swapped: every ``JOINT r...`` <-> ``JOINT l...``."""
    text = src.read_text()
    swapped, n = re.subn(r'JOINT ([rl])(?=[A-Z])',
                         lambda m: 'JOINT ' + {'r': 'l', 'l': 'r'}[m.group(1)], text)
    assert n >= 8 and swapped != text   # (the legs are among them)
    dst.write_text(swapped)
    return dst


@pytest.fixture(scope='module')
def runs(cmu_dir, tmp_path_factory):
    tmp = tmp_path_factory.mktemp('mirror')
    original = cmu_dir / '02_01.bvh'
    mirror = mirrored_bvh(original, tmp / '02_01_mirrored.bvh')
    return tuple(run_pipeline(RunRequest(out_dir=tmp / name, mocap=trial, steps=2),
                              progress=False)
                 for name, trial in (('original', original), ('mirror', mirror)))


def test_a_mirrored_capture_walks_the_mirrored_walk(runs) -> None:
    original, mirror = runs
    a, b = original.metrics, mirror.metrics
    assert a['status'] == b['status'] == 'ok'
    for seg in SEGMENTS:
        assert b['rms_deg'][other_side(seg)] == pytest.approx(a['rms_deg'][seg], abs=1e-6), seg
    for joint, value in a['joint_rms_deg'].items():
        assert b['joint_rms_deg'][other_side(joint)] == pytest.approx(value, abs=1e-6), joint
    # the steps swap their stance legs and keep their times
    assert [s['stance'] for s in a['steps']] == [_OTHER[s['stance']] for s in b['steps']]
    assert [(s['t_start'], s['duration']) for s in a['steps']] == [
        (s['t_start'], s['duration']) for s in b['steps']]
    knees_a, knees_b = a['gait_lab']['swing_knee'], b['gait_lab']['swing_knee']
    assert [k['swing'] for k in knees_a] == [_OTHER[k['swing']] for k in knees_b]
    for ka, kb in zip(knees_a, knees_b, strict=True):
        assert kb['model_peak_deg'] == pytest.approx(ka['model_peak_deg'], abs=1e-6)
        assert kb['capture_peak_deg'] == pytest.approx(ka['capture_peak_deg'], abs=1e-9)


def test_the_mirrored_plant_angles_are_the_original_ones_swapped(runs) -> None:
    original, mirror = (load_run(r.bag_dir) for r in runs)
    pa, pb = original.plant, mirror.plant
    np.testing.assert_array_equal(pa.times_s, pb.times_s)
    order = [SEGMENTS.index(other_side(seg)) for seg in SEGMENTS]
    # (the same arithmetic on relabelled coordinates: equal to rounding)
    np.testing.assert_allclose(pb.angles[:, order], pa.angles, rtol=0, atol=1e-9)
    assert np.abs(pa.angles[:, 1] - pa.angles[:, 2]).max() > 0.3   # (the legs do differ)
