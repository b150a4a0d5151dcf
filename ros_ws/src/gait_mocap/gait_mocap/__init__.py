"""Motion capture: BVH/C3D readers, sagittal angles, gait events, step plans, playback node.

Pipeline: ``read_mocap(path) -> MocapTrial`` (joint centres, m) ->
``sagittal_kinematics(trial) -> SagittalKinematics`` (segment angles, rad, DESIGN section 2)
-> ``detect_gait_events(kin) -> GaitEvents`` (Zeni et al. 2008) ->
``plan_steps(kin, events, thigh_length_m=La, shin_length_m=Lb) -> StepSchedule``.
``load_schedule`` does all of it (or builds the bundled default gait for an empty file name);
``playback_node.PlaybackNode`` publishes the result. Names are imported lazily so that
``import gait_mocap`` (and ``gait-mocap --help``) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    'GaitEvents',
    'MocapTrial',
    'Playback',
    'SagittalKinematics',
    'StepSchedule',
    'default_events',
    'default_kinematics',
    'detect_gait_events',
    'load_kinematics',
    'load_schedule',
    'subject_parameters',
    'plan_steps',
    'read_mocap',
    'sagittal_kinematics',
]

_WHERE = {
    'GaitEvents': 'events', 'detect_gait_events': 'events',
    'MocapTrial': 'trial', 'read_mocap': 'read',
    'SagittalKinematics': 'segments', 'sagittal_kinematics': 'segments',
    'StepSchedule': 'steps', 'plan_steps': 'steps',
    'default_events': 'default_gait', 'default_kinematics': 'default_gait',
    'Playback': 'playback', 'load_kinematics': 'playback', 'load_schedule': 'playback',
    'subject_parameters': 'playback',
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f'gait_mocap.{_WHERE[name]}'), name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def __dir__() -> list[str]:
    return sorted(__all__)
