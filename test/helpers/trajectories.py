"""Joint trajectories for the live tests: the closed shape loops whose holonomy turns the base.

The rotation a closed loop in shape space produces is the path-ordered exponential of the gauge
potential around it (paper: ``omega = -A(q) qdot``, eq. (35)); for a small loop of area ``a`` in
the (q_a, q_b) plane it is ``-a F_ab`` (test-cases C4).
"""

from __future__ import annotations

import math

import numpy as np

from gauge_ros.nodes.convert import trajectory_to_msg
from gauge_ros.trajectory import JointTrajectory


def loop_trajectory(
    joint_names,
    a: str,
    b: str,
    amplitude: float,
    duration: float,
    dt: float = 0.05,
    center=None,
    turns: int = 1,
):
    """trajectory_msgs/JointTrajectory: ``q_a = c_a + r (1 - cos phi)``, ``q_b = c_b + r sin phi``,
    ``phi = 2 pi turns t / T``, other joints at ``center`` (default 0); positions + velocities
    (cubic), first point at t = 0 (the loop starts and ends at ``center``)."""
    names = list(joint_names)
    n = len(names)
    c = np.zeros(n) if center is None else np.asarray(center, dtype=float)
    ia, ib = names.index(a), names.index(b)
    K = int(round(duration / dt))
    w = 2.0 * math.pi * turns / duration
    t = np.arange(K + 1) * dt
    q = np.repeat(c[None, :], K + 1, axis=0)
    qd = np.zeros((K + 1, n))
    q[:, ia] += amplitude * (1.0 - np.cos(w * t))
    q[:, ib] += amplitude * np.sin(w * t)
    qd[:, ia] = amplitude * w * np.sin(w * t)
    qd[:, ib] = amplitude * w * np.cos(w * t)
    qd[-1] = 0.0  # end at rest so the held last point is smooth
    return trajectory_to_msg(JointTrajectory(names, t, q, qd))
