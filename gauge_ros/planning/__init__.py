"""gauge_ros.planning: torque-free attitude planning (the falling cat as a function call).

``plan_attitude(model, target, duration, ...) -> AttitudePlan``; see
:mod:`gauge_ros.planning.planner` for the method and docs/planning.md for usage.
"""

from gauge_ros.planning._lie import rpy_matrix
from gauge_ros.planning.planner import AttitudePlan, LoopSpec, plan_attitude

__all__ = ['AttitudePlan', 'LoopSpec', 'plan_attitude', 'rpy_matrix']
