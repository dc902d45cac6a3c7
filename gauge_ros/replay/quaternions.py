"""Attitude series as wxyz quaternion rows: from rotation matrices, and the angle between two.

Both go through the gauge core's :mod:`gauge_ros.gauge.so3` (Shepperd's method, and the
angle of the relative rotation); what is added here is the sign choice a *time series* needs.
"""

from __future__ import annotations

import numpy as np

from gauge_ros._typing import FloatArray
from gauge_ros.gauge import so3


def continuous_quaternions(R: FloatArray) -> FloatArray:
    """Rotation matrices (N, 3, 3) -> wxyz quaternions (N, 4) on one continuous hemisphere.

    :func:`so3.quat_from_matrix_batch` (Shepperd's method, vectorised over the rows) gives
    each row with w >= 0; a series that turns by more than 180 deg would then jump from q to
    -q where w crosses 0.  Here the first row keeps w >= 0
    and every later row takes the sign closer to its predecessor (q and -q are the same
    rotation), so plots and CSV columns stay continuous.
    """
    q: FloatArray = so3.quat_from_matrix_batch(np.asarray(R, dtype=float).reshape(-1, 3, 3))
    if len(q) > 1:
        flip = np.sum(q[1:] * q[:-1], axis=1) < 0
        sign = np.cumprod(np.where(flip, -1.0, 1.0))
        q[1:] *= sign[:, None]
    return q


def quaternion_angle_deg(qa: FloatArray, qb: FloatArray) -> FloatArray:
    """Rotation angle (deg) of qb^-1 qa for rows of wxyz quaternions, accurate near zero
    (:func:`so3.quat_angle`: 2 atan2(|vec|, |w|) of the relative quaternion)."""
    return np.asarray(np.degrees(so3.quat_angle(qa, qb)), dtype=float)
