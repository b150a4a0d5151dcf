"""Planar 5-link biped: anthropometry and symbolic Lagrangian dynamics (CasADi).

``anthropometry``: segment parameters (``seed`` reproduction, ``de_leva`` default);
``dynamics``: ``BipedModel`` (CasADi functions derived from the Lagrangian), ``relabel``,
``linearisation``; ``config``: ``ModelConfig`` (node parameters -> model).
"""

from gait_model.anthropometry import (
    PARAMETER_SETS,
    BipedParameters,
    SubjectError,
    de_leva_parameters,
    make_parameters,
    seed_parameters,
)
from gait_model.config import ModelConfig
from gait_model.dynamics import (
    JOINT_POINTS,
    BipedModel,
    build_model,
    linearisation,
    relabel,
    relabel_state,
)

__all__ = [
    'JOINT_POINTS',
    'PARAMETER_SETS',
    'BipedModel',
    'BipedParameters',
    'ModelConfig',
    'SubjectError',
    'build_model',
    'de_leva_parameters',
    'linearisation',
    'make_parameters',
    'relabel',
    'relabel_state',
    'seed_parameters',
]
