"""BVH parser and forward kinematics against independent computations."""

from __future__ import annotations

from pathlib import Path

import mocap_synth as ms
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gait_contract.errors import GaitInputError, JointNameError, MocapFormatError
from gait_mocap.bvh import bvh_to_trial, find_leg_joints, load_bvh, parse_bvh, read_bvh
from gait_mocap.segments import sagittal_kinematics
from gait_mocap.trial import CANONICAL_JOINTS


def _scipy_fk(bvh, node: int, frame: int) -> np.ndarray:
    """Global position of ``node`` by composing scipy rotations along its chain (oracle)."""
    chain = bvh.ancestors(node)
    rot = Rotation.identity()
    pos = np.zeros(3)
    for i in chain:
        joint = bvh.joints[i]
        values = bvh.motion[frame, joint.channel_start:joint.channel_start + len(joint.channels)]
        translation = joint.offset.astype(float).copy()
        axes, angles = '', []
        for channel, value in zip(joint.channels, values, strict=True):
            if channel.lower().endswith('position'):
                translation['xyz'.index(channel[0].lower())] += value
            else:
                axes += channel[0].upper()
                angles.append(value)
        pos = pos + rot.apply(translation)
        if axes:
            rot = rot * Rotation.from_euler(axes, angles, degrees=True)  # intrinsic
    return pos


def test_fk_matches_scipy_on_cmu_frames(cmu_trials: list[Path]) -> None:
    bvh = load_bvh(cmu_trials[0])
    nodes = find_leg_joints(bvh)
    wanted = sorted(set(nodes.values()) | {bvh.index('rHand')})
    frames = np.array([0, 11, 120, bvh.n_frames - 1])
    fk = bvh.forward_kinematics(wanted, frames=frames)
    for node in wanted:
        for row, frame in enumerate(frames):
            np.testing.assert_allclose(fk[node][row], _scipy_fk(bvh, node, frame), atol=1e-9)


def test_fk_any_rotation_order_and_position_channels() -> None:
    text = """HIERARCHY
ROOT base
{
\tOFFSET 1 2 3
\tCHANNELS 6 Zposition Xrotation Xposition Zrotation Yposition Yrotation
\tJOINT mid
\t{
\t\tOFFSET 0 5 0
\t\tCHANNELS 4 Yrotation Xposition Xrotation Zrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 0 7
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.01
"""
    rng = np.random.default_rng(3)
    motion = rng.uniform(-170, 170, size=(3, 10))
    text += '\n'.join(' '.join(f'{v:.6f}' for v in row) for row in motion) + '\n'
    bvh = parse_bvh(text)
    fk = bvh.forward_kinematics()
    for node in range(len(bvh.joints)):
        for frame in range(3):
            np.testing.assert_allclose(fk[node][frame], _scipy_fk(bvh, node, frame), atol=1e-9)


def test_tolerant_of_crlf_tabs_whitespace_and_blank_lines() -> None:
    plain = ms.walker_bvh(n_frames=40)
    messy = '\n\n' + plain.replace('  ', '\t  ').replace(' ', '   ').replace('\n', ' \r\n')
    a, b = parse_bvh(plain), parse_bvh(messy)
    assert a.names == b.names
    np.testing.assert_array_equal(a.motion, b.motion)
    assert b.joints[-1].end_site and b.joints[-1].name == 'lFoot/End Site'


def test_sagittal_angles_of_a_synthetic_walker_equal_the_known_angles() -> None:
    times = ms.walker_times()
    for heading in (0.0, 37.0, 180.0):
        kin = sagittal_kinematics(bvh_to_trial(parse_bvh(ms.walker_bvh(heading_deg=heading))))
        assert kin.dropped_frames == ()
        np.testing.assert_allclose(kin.angles, ms.known_angles(times), atol=1e-6)
        # 6 Hz zero-lag filter: rates within 0.05 rad/s of the exact derivative away from ends
        err = np.abs(kin.rates - ms.known_angle_rates(times))[24:-24]
        assert err.max() < 0.05
        assert kin.unit == 'cm'
        assert kin.thigh_length_m == pytest.approx(ms.THIGH_CM / 100)
        assert kin.shin_length_m == pytest.approx(ms.SHIN_CM / 100)
        # knee flexion = thigh - shin, hip flexion = thigh - trunk
        th = ms.known_angles(times)
        np.testing.assert_allclose(kin.knee_flexion[:, 0], th[:, 1] - th[:, 3], atol=1e-6)
        np.testing.assert_allclose(kin.hip_flexion[:, 1], th[:, 2] - th[:, 0], atol=1e-6)


def test_unit_override_and_unknown_unit() -> None:
    bvh = parse_bvh(ms.walker_bvh(n_frames=60))
    cm = bvh_to_trial(bvh)
    mm = bvh_to_trial(bvh, unit='mm')
    assert mm.unit == 'mm' and mm.unit_scale == 0.001
    np.testing.assert_allclose(mm.joints['right_knee'] * 10, cm.joints['right_knee'])
    with pytest.raises(GaitInputError, match='unknown length unit'):
        bvh_to_trial(bvh, unit='furlong')


def test_t_pose_and_startup_transient_are_detected_generically() -> None:
    rate = 120.0
    walk_rows = ms.motion_rows(np.arange(6, 10) / rate, 0.0, True)
    first = np.array(walk_rows[0])
    t_pose = first.copy()
    t_pose[3:] = 0.0
    ramp = [t_pose + f * (first - t_pose) for f in (0.35, 0.8, 1.25, 1.3, 0.9, 1.08)]
    prefix = [list(t_pose)] + [list(r) for r in ramp]
    text = ms.walker_bvh(n_frames=360, prefix_rows=prefix)
    trial = bvh_to_trial(parse_bvh(text))
    assert trial.dropped_frames[0] == 0
    assert 6 <= len(trial.dropped_frames) <= 12
    assert any('T-pose' in n for n in trial.notes)
    assert any('transient' in n for n in trial.notes)
    assert trial.times_s[0] == pytest.approx(len(trial.dropped_frames) / rate)


def test_cmu_trials_drop_frame_zero_and_a_short_transient(cmu_trials: list[Path]) -> None:
    assert len(cmu_trials) == 6
    for path in cmu_trials:
        trial = read_bvh(path)
        assert trial.dropped_frames[0] == 0, path.name
        assert 6 <= len(trial.dropped_frames) <= 15, (path.name, trial.dropped_frames)
        assert trial.unit == 'cm' and trial.up_axis == 1 and trial.up_sign == 1
        assert set(trial.joints) == set(CANONICAL_JOINTS)
        assert trial.thigh_length_m == pytest.approx(0.368, abs=0.002)
        assert trial.shin_length_m == pytest.approx(0.454, abs=0.002)
        assert 1.6 < trial.height_m < 1.8


def test_motionbuilder_names_map_to_canonical_joints() -> None:
    text = ms.walker_bvh(n_frames=60)
    for daz, mb in (('rThigh', 'RightUpLeg'), ('rShin', 'RightLeg'), ('rFoot', 'RightFoot'),
                    ('lThigh', 'LeftUpLeg'), ('lShin', 'LeftLeg'), ('lFoot', 'LeftFoot'),
                    ('ROOT hip', 'ROOT Hips'), ('neck', 'Neck')):
        text = text.replace(daz, mb)
    bvh = parse_bvh(text)
    nodes = find_leg_joints(bvh)
    assert bvh.joints[nodes['right_knee']].name == 'RightLeg'
    assert bvh.joints[nodes['pelvis']].name == 'Hips'
    assert bvh.joints[nodes['left_toe']].name == 'LeftFoot/End Site'


BROKEN = {
    'empty': ('', 'empty'),
    'no header': ('ROOT hip {', 'HIERARCHY'),
    'no motion': ('HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\n', 'MOTION'),
    'unbalanced': ('HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\nMOTION\n'
                   'Frames: 1\nFrame Time: 0.1\n0\n', 'HIERARCHY'),
    'bad channel': ('HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Wrotation\n}\nMOTION\n'
                    'Frames: 1\nFrame Time: 0.1\n0\n', 'unknown channel'),
    'bad frame time': ('HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\n'
                       'Frames: 1\nFrame Time: -0.1\n0\n', 'not positive'),
    'wrong channel count': ('HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation '
                            'Yrotation\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 1 2\n0 1\n',
                            'frame 0 has 3 values'),
    'truncated': ('HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Yrotation\n}\n'
                  'MOTION\nFrames: 3\nFrame Time: 0.1\n0 1\n0 1\n0', 'truncated'),
    'nan': ('HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Yrotation\n}\n'
            'MOTION\nFrames: 2\nFrame Time: 0.1\n0 1\n0 nan\n', 'non-finite'),
    'text value': ('HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Yrotation\n}\n'
                   'MOTION\nFrames: 2\nFrame Time: 0.1\n0 1\n0 x1\n', 'non-numeric'),
    'binary': ('HIERARCHY\x00\x01\x02', 'binary'),
}


@pytest.mark.parametrize('case', sorted(BROKEN))
def test_broken_files_raise_a_clear_error(case: str) -> None:
    text, words = BROKEN[case]
    with pytest.raises(MocapFormatError, match=words):
        parse_bvh(text, source='x.bvh')


def test_missing_leg_joints_and_missing_file(tmp_path: Path) -> None:
    text = ms.walker_bvh(n_frames=40).replace('lShin', 'lElbow')
    with pytest.raises(JointNameError, match='left_knee'):
        bvh_to_trial(parse_bvh(text))
    with pytest.raises(MocapFormatError, match='not found'):
        load_bvh(tmp_path / 'nope.bvh')
    (tmp_path / 'empty.bvh').write_bytes(b'')
    with pytest.raises(MocapFormatError, match='empty'):
        load_bvh(tmp_path / 'empty.bvh')


def test_start_frames_of_a_segment_with_zero_length_frames_are_found_without_warnings() -> None:
    import warnings

    from gait_mocap.trial import detect_start_frames

    t = np.arange(240) / 120.0
    swing = np.stack([np.sin(2 * np.pi * t), -np.cos(2 * np.pi * t), 0 * t], axis=1)
    collapsed = swing.copy()
    collapsed[100:103] = 0.0   # two joints at one point for three frames
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        dropped, notes = detect_start_frames([swing, collapsed], None, 120.0)
    assert dropped == () and notes == ()   # a smooth walk from its first frame
