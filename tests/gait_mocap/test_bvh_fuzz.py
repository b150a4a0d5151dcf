"""Property test: mutated BVH files give a clean GaitInputError or valid output, nothing else."""

from __future__ import annotations

import mocap_synth as ms
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gait_contract.errors import GaitInputError
from gait_mocap.bvh import bvh_to_trial, parse_bvh
from gait_mocap.events import detect_gait_events
from gait_mocap.segments import sagittal_kinematics
from gait_mocap.steps import plan_steps

BASE = ms.walker_bvh(n_frames=150)
TOKENS = ['{', '}', 'JOINT', 'End', 'Site', 'OFFSET', 'CHANNELS', '3', '0', '-1', 'nan', 'inf',
          'Xrotation', 'Zposition', 'MOTION', 'Frames:', 'Frame Time:', '1e400', '\x00', '\r\n',
          '\t', 'ROOT', 'x', '99999999']


@st.composite
def mutated(draw: st.DrawFn) -> str:
    text = BASE
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(['delete', 'insert', 'replace', 'truncate', 'duplicate']))
        i = draw(st.integers(0, len(text)))
        if kind == 'delete':
            j = draw(st.integers(i, min(len(text), i + 200)))
            text = text[:i] + text[j:]
        elif kind == 'insert':
            token = draw(st.sampled_from(TOKENS) | st.text(max_size=5))
            text = text[:i] + ' ' + token + ' ' + text[i:]
        elif kind == 'replace':
            words = text.split(' ')
            k = draw(st.integers(0, len(words) - 1))
            words[k] = draw(st.sampled_from(TOKENS))
            text = ' '.join(words)
        elif kind == 'truncate':
            text = text[:i]
        else:
            lines = text.split('\n')
            k = draw(st.integers(0, len(lines) - 1))
            lines.insert(k, lines[k])
            text = '\n'.join(lines)
    return text


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_bvh_gives_clean_error_or_valid_output(text: str) -> None:
    try:
        bvh = parse_bvh(text, source='fuzz.bvh')
    except GaitInputError as err:
        assert str(err).startswith('fuzz.bvh: ')
        assert '\n' not in str(err).strip()
        return
    n_channels = sum(len(j.channels) for j in bvh.joints)
    assert bvh.motion.shape == (bvh.n_frames, n_channels)
    assert np.all(np.isfinite(bvh.motion))
    assert bvh.frame_time_s > 0
    try:
        kin = sagittal_kinematics(bvh_to_trial(bvh))
        events = detect_gait_events(kin)
        schedule = plan_steps(kin, events, thigh_length_m=0.4, shin_length_m=0.42)
    except GaitInputError:
        return
    assert np.all(np.isfinite(kin.angles))
    for plan in schedule.plans:
        assert plan.duration_s > 0
        assert np.all(np.isfinite(plan.to_array()))
