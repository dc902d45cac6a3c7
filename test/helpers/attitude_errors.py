"""Attitude errors against a truth, and the gyro-integration baseline they are compared with."""

from __future__ import annotations

import numpy as np

from gauge_ros.gauge import so3

__all__ = ['errors_deg', 'gyro_integration']


def errors_deg(R, Rtrue):
    """(rms, final, max) geodesic angle in degrees between rotations ``R`` and ``Rtrue``
    (N, 3, 3)."""
    e = np.degrees(so3.angle_between(R, Rtrue))
    return float(np.sqrt(np.mean(e**2))), float(e[-1]), float(e.max())


def gyro_integration(t, w, R0):
    """Body rates ``w`` (N, 3) at times ``t`` integrated from ``R0`` with the trapezoidal rate
    on each step, ``R_{k+1} = R_k exp(dt (w_k + w_{k+1}) / 2)``: (N, 3, 3)."""
    R = np.empty((len(t), 3, 3))
    R[0] = R0
    for k in range(len(t) - 1):
        R[k + 1] = R[k] @ so3.exp((t[k + 1] - t[k]) * 0.5 * (w[k] + w[k + 1]))
    return R
