"""gauge_ros.sim: MuJoCo free-floating simulator (pure, no ROS).  See docs/sim.md."""

from gauge_ros.sim.loops import circle_loop
from gauge_ros.sim.mjcf import strip_urdf, urdf_joint_order
from gauge_ros.sim.mujoco_sim import FreeFloatingSim, SimRecord

__all__ = ['FreeFloatingSim', 'SimRecord', 'circle_loop', 'strip_urdf', 'urdf_joint_order']
