"""Analytic ballistic step reference (linearised BVP in normal coordinates) and its node.

``boundary_value``: ``normal_modes``, ``ballistic_step`` (DESIGN section 5);
``reference_node``: ``ReferenceNode`` (publishes ``/reference/segment_angles``).
"""

from gait_reference.boundary_value import (
    RESONANCE_TOL,
    BallisticStep,
    NormalModes,
    ballistic_step,
    normal_modes,
)

__all__ = ['RESONANCE_TOL', 'BallisticStep', 'NormalModes', 'ballistic_step', 'normal_modes']
