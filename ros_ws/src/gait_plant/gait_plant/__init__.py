"""Multibody plant: integrates the 5-link model under MPC torques, and its node.

``plant``: ``Plant`` and ``PlantSettings`` (ROS-free core); ``integrator``: fixed-step RK4
and an adaptive check; ``plant_node``: ``PlantNode`` on ``gait_contract.node_api``.
"""

from gait_plant.integrator import AdaptiveIntegrator, Rk4Integrator, make_integrator
from gait_plant.plant import IMPACT_MODES, INTEGRATORS, PenetrationReport, Plant, PlantSettings

__all__ = [
    'IMPACT_MODES',
    'INTEGRATORS',
    'AdaptiveIntegrator',
    'PenetrationReport',
    'Plant',
    'PlantSettings',
    'Rk4Integrator',
    'make_integrator',
]
