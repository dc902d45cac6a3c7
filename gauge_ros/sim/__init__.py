"""gauge_ros.sim: MuJoCo free-floating simulator (pure, no ROS).  See docs/sim.md."""

from gauge_ros.sim.loops import circle_loop
from gauge_ros.sim.mujoco_sim import FreeFloatingSim, SimRecord, strip_urdf, urdf_joint_order

__all__ = ['FreeFloatingSim', 'SimRecord', 'circle_loop', 'strip_urdf', 'urdf_joint_order']
