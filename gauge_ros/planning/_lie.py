"""SO(3) helpers used inside the planner's fast integrators.

Convention (DESIGN.md): ``dR/dt = R [omega]x`` (body frame), ``[w]x`` the standard hat.
The formulas live once, in the gauge core :mod:`gauge_ros.gauge.so3` (batched over leading
axes: hat, Rodrigues exp, log, quaternions, dexp^-1); this module re-exports them under the
names the planner uses and adds the planner-only pieces (the batched right Jacobian, ROS
roll-pitch-yaw).  The reported prediction of a plan comes from :mod:`gauge_ros.gauge.attitude`
(see :mod:`gauge_ros.planning.holonomy`).
"""

from __future__ import annotations

import numpy as np

from gauge_ros.gauge import so3
from gauge_ros.gauge.so3 import exp, hat, log, matrix_from_quat, quat_from_matrix

__all__ = [
    "hat",
    "exp",
    "log",
    "quat_from_matrix",
    "matrix_from_quat",
    "right_jacobian",
    "right_jacobian_inv",
    "angle_between",
    "rpy_matrix",
]


def right_jacobian(w):
    """J_r(w): exp(w + d) ~= exp(w) exp(J_r(w) d), batched over leading axes."""
    w = np.asarray(w, dtype=float)
    th2 = np.sum(w * w, axis=-1)[..., None, None]
    th = np.sqrt(th2)
    small = th2 < 1e-8
    safe = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    b = np.where(small, 1.0 / 6.0 - th2 / 120.0, (safe - np.sin(safe)) / (safe**3))
    W = hat(w)
    eye = np.broadcast_to(np.eye(3), W.shape)
    return eye - a * W + b * (W @ W)


def right_jacobian_inv(w):
    """J_r(w)^-1 for one w: the gauge core's dexp^-1 as a matrix (:func:`so3.dexp_inv_matrix`)."""
    return so3.dexp_inv_matrix(w)


def angle_between(R1, R2) -> float:
    """Geodesic distance |log(R1^T R2)| in rad, as a Python float."""
    return float(so3.angle_between(R1, R2))


def rpy_matrix(roll, pitch, yaw) -> np.ndarray:
    """ROS fixed-axis convention R = Rz(yaw) Ry(pitch) Rx(roll) (radians)."""
    return exp([0, 0, yaw]) @ exp([0, pitch, 0]) @ exp([roll, 0, 0])
