"""gauge_ros.model: URDF -> Pinocchio free-floating model -> shape, I^S, A(q), F (docs/model.md)."""

from gauge_ros.model.robot import FreeFloatingModel, GaugeTerms
from gauge_ros.model.robots import PANDA_READY, list_bundled, resolve_robot

__all__ = ['PANDA_READY', 'FreeFloatingModel', 'GaugeTerms', 'list_bundled', 'resolve_robot']
