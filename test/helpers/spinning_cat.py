"""The spinning falling cat in MuJoCo (fusion and IMU-replay tests): the base spins (L != 0)
while every joint oscillates, so I^S changes and a gyro bias can be told from L."""

from __future__ import annotations

import numpy as np

from gauge_ros.model import FreeFloatingModel
from gauge_ros.sim import FreeFloatingSim
from gauge_ros.trajectory import JointTrajectory

__all__ = ['spinning_cat_run']


def spinning_cat_run(duration, knots, rate_hz):
    """The falling cat (zero gravity, 1 ms steps, initial base rate (0.4, -0.3, 1.0) rad/s, root
    axes) tracking ``q_j = 0.6 sin(2 pi f_j t)``, ``f_j = 0.3 + 0.07 j`` Hz, through ``knots``
    trajectory points over ``duration`` s, recorded at ``rate_hz``.

    Returns:
        (model, the :class:`gauge_ros.sim.FreeFloatingSim`, its
        :class:`gauge_ros.sim.SimRecord`).
    """
    m = FreeFloatingModel.from_robot('falling_cat')
    tt = np.linspace(0, duration, knots)
    amp = 0.6 * np.ones(m.n)
    f = 0.3 + 0.07 * np.arange(m.n)
    q = amp * np.sin(2 * np.pi * f * tt[:, None])
    qd = amp * 2 * np.pi * f * np.cos(2 * np.pi * f * tt[:, None])
    sim = FreeFloatingSim(m.urdf_xml, timestep=1e-3, base_angular_velocity=(0.4, -0.3, 1.0))
    sim.set_trajectory(JointTrajectory(m.joint_names, tt, q, qd))
    return m, sim, sim.record(duration, rate_hz)
