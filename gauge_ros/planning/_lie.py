"""SO(3) pieces the planner needs that the gauge core :mod:`gauge_ros.gauge.so3` lacks.

Convention (DESIGN.md): ``dR/dt = R [omega]x`` (body frame), ``[w]x`` the standard hat.
Everything else (hat, Rodrigues exp, log, quaternions, ``angle_between``, dexp^-1 and its
matrix, the inverse right Jacobian) is used from :mod:`gauge_ros.gauge.so3` directly.  The
reported prediction of a plan comes from :mod:`gauge_ros.gauge.attitude` (see
:mod:`gauge_ros.planning.holonomy`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gauge_ros.gauge import so3

__all__ = ["right_jacobian", "rpy_matrix"]


def right_jacobian(w: ArrayLike) -> NDArray[np.float64]:
    """J_r(w): exp(w + d) ~= exp(w) exp(J_r(w) d), batched over leading axes (the inverse is
    :func:`gauge_ros.gauge.so3.dexp_inv_matrix`)."""
    v = np.asarray(w, dtype=float)
    th2 = np.sum(v * v, axis=-1)[..., None, None]
    th = np.sqrt(th2)
    small = th2 < 1e-8
    safe = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    b = np.where(small, 1.0 / 6.0 - th2 / 120.0, (safe - np.sin(safe)) / (safe**3))
    W = so3.hat(v)
    eye = np.broadcast_to(np.eye(3), W.shape)
    result: NDArray[np.float64] = eye - a * W + b * (W @ W)
    return result


def rpy_matrix(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """ROS fixed-axis convention R = Rz(yaw) Ry(pitch) Rx(roll) (radians)."""
    result: NDArray[np.float64] = (
        so3.exp([0, 0, yaw]) @ so3.exp([0, pitch, 0]) @ so3.exp([roll, 0, 0])
    )
    return result
