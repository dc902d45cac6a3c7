"""gauge_ros.planning: torque-free attitude planning (the falling cat as a function call).

``plan_attitude(model, target, duration, ..., objective='velocity') -> AttitudePlan``; see
:mod:`gauge_ros.planning.planner` for the method (velocity objective),
:mod:`gauge_ros.planning.effort` for the effort objective and docs/planning.md for usage.
"""

from gauge_ros.planning.api import OBJECTIVES, plan_attitude
from gauge_ros.planning.request import PlanOptions
from gauge_ros.planning.result import AttitudePlan, LoopSpec

__all__ = ['OBJECTIVES', 'AttitudePlan', 'LoopSpec', 'PlanOptions', 'plan_attitude']
