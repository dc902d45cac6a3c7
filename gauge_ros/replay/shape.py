"""The shape between the samples: (q, qdot) at the RKMK4 mid-steps from the shape interpolant."""

from __future__ import annotations

import numpy as np

from gauge_ros._typing import FloatArray


def shape_midpoints(
    t: FloatArray, q: FloatArray, qdot: FloatArray | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(qdot at the samples, q and qdot at the mid-steps) from the shape interpolant.

    Measured velocities: the cubic Hermite interpolant of (q, qdot) at the mid-step, in closed
    form, q_m = (q0 + q1)/2 + h (v0 - v1)/8, qdot_m = 3 (q1 - q0)/(2h) - (v0 + v1)/4.
    Positions only ("differentiate them properly"): the interpolating quintic spline (cubic
    below 6 samples) and its derivative, O(h^5) on smooth motion, any sampling.  These are the
    interpolants of :func:`gauge_ros.gauge.attitude.integrate_shape_path`.
    """
    if qdot is not None:
        h = np.diff(t)[:, None]
        q0, q1, v0, v1 = q[:-1], q[1:], qdot[:-1], qdot[1:]
        # the two formulas evaluated in place, operation by operation (the same bits)
        qm = np.add(q0, q1)
        qm *= 0.5
        dv = np.subtract(v0, v1)
        dv *= 0.125 * h
        qm += dv  # 0.5 (q0 + q1) + 0.125 h (v0 - v1)
        qdm = np.subtract(q1, q0)
        qdm *= 1.5
        qdm /= h
        sv = np.add(v0, v1, out=dv)
        sv *= 0.25
        qdm -= sv  # 1.5 (q1 - q0) / h - 0.25 (v0 + v1)
        return qdot, qm, qdm
    from scipy.interpolate import make_interp_spline  # noqa: PLC0415 - scipy: start-up time

    k = 5 if t.size >= 6 else (3 if t.size >= 4 else 1)
    spl = make_interp_spline(t, q, k=k)
    der = spl.derivative()
    tm = 0.5 * (t[1:] + t[:-1])
    return np.asarray(der(t)), np.asarray(spl(tm)), np.asarray(der(tm))
