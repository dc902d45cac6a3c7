"""Shape loops to drive a simulated robot with: closed paths in a plane of two joints.

A closed loop in shape space turns the body by the holonomy of the connection (the paper's
geometric phase; for a small loop of area a in the (q_a, q_b) plane the rotation vector is
``-a F_ab``, docs/DESIGN.md).  These helpers build such loops as
:class:`gauge_ros.trajectory.JointTrajectory` objects that start and end at rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros.errors import BadInputError, UnknownJointError
from gauge_ros.trajectory import JointTrajectory, minimum_jerk

__all__ = ['circle_loop']


def circle_loop(
    joint_names: Sequence[str],
    joint_a: str,
    joint_b: str,
    amplitude: float = 0.5,
    period: float = 2.0,
    loops: int = 2,
    q0: ArrayLike | None = None,
    rate_hz: float = 50.0,
    t0: float = 0.0,
    accelerations: bool = True,
) -> JointTrajectory:
    """Circles of two joints, from rest to rest.

    ``loops`` counter-clockwise circles of radius ``amplitude`` in the (q_a, q_b) plane,
    starting and ending at ``q0`` (default zeros) at rest:

        q_a = q0_a + A (1 - cos th),  q_b = q0_b + A sin th,
        th(t) = 2 pi loops s((t - t0) / (loops period)),  s = minimum-jerk 10u^3 - 15u^4 + 6u^5
        (:func:`gauge_ros.trajectory.minimum_jerk`),

    so the circle is centred at ``q0 + A e_a`` and traversed with zero velocity and acceleration
    at both ends.  Knots at ``rate_hz`` with exact velocities (and accelerations: quintic
    interpolation when ``accelerations``).  Counter-clockwise means from +q_a towards +q_b.
    """
    names = list(joint_names)
    for j in (joint_a, joint_b):
        if j not in names:
            raise UnknownJointError(f'circle_loop: unknown joint {j!r} (joints: {names})')
    if joint_a == joint_b:
        raise BadInputError('circle_loop: needs two different joints')
    if not (period > 0 and rate_hz > 0 and int(loops) >= 1):
        raise BadInputError('circle_loop: period and rate must be positive, loops >= 1')
    n = len(names)
    q_start = np.zeros(n) if q0 is None else np.asarray(q0, dtype=float).reshape(n)
    T = float(period) * int(loops)
    K = max(2, int(math.ceil(T * rate_hz)) + 1)
    t = np.linspace(0.0, T, K)
    s, ds, dds = minimum_jerk(t / T)
    c = 2.0 * math.pi * int(loops)
    th, thd, thdd = c * s, c * ds / T, c * dds / T**2
    a, b = names.index(joint_a), names.index(joint_b)
    A = float(amplitude)
    q = np.tile(q_start, (K, 1))
    qd = np.zeros((K, n))
    qdd = np.zeros((K, n))
    q[:, a] += A * (1.0 - np.cos(th))
    qd[:, a] = A * np.sin(th) * thd
    qdd[:, a] = A * (np.cos(th) * thd**2 + np.sin(th) * thdd)
    q[:, b] += A * np.sin(th)
    qd[:, b] = A * np.cos(th) * thd
    qdd[:, b] = A * (-np.sin(th) * thd**2 + np.cos(th) * thdd)
    return JointTrajectory(names, t + float(t0), q, qd, qdd if accelerations else None)
