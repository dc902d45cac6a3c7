"""The offline ``--imu fuse``: a batch fit of L and the gyro bias over the whole bag, the model's
prediction with them where the model holds, the gyro's own attitude where it does not.

Replay has the whole bag, so it does not need the causal filter's compromise (the live node keeps
:class:`gauge_ros.estimation.fusion.GyroFusion`; ``--midpoints causal`` replays that):

1. **Fit.** Without external torque the inertial angular momentum is constant (paper eq. (22));
   in the reference frame ``R_k I^S_k (omega_k + Omega_k) = L`` (eq. (31)) at every joint
   sample.  With the body rate from the gyro, ``omega_k = R_ri (z_k - b)``, and ``R_k`` the
   gyro-integrated attitude, this is linear in (L, b): least squares over every sample, the
   attitude re-integrated with the new bias (:data:`ROUNDS` rounds).  From there, Gauss-Newton
   on the gyro's residual against the model's own prediction (:func:`_fit`).
2. **Predict.** The joints' prediction with that L: RKMK4 of eq. (31) from R_0 = I (the gauge
   core's integration, O(h^4)), so an ideal gyro gives the model's own accuracy.
3. **Decide.** Where the URDF is right, the gyro's residual against the prediction is its
   white noise; where it is off the residual is slow and systematic.  The prediction is kept
   unless a mean of the residual over :data:`WINDOW_S` exceeds :data:`CONSISTENCY` sigma of
   such a mean (sigma the larger of the configured density's and the one measured from the
   residual's sample-to-sample differences) plus :data:`FLOOR_RAD_S`.  Otherwise the result is
   the gyro's attitude without the bias (a wrong model cannot tell the bias) and
   ``model_error`` is set: never worse than the gyro alone.
"""

from __future__ import annotations

import math

import numpy as np

from gauge_ros._typing import FloatArray, StampArray
from gauge_ros.gauge import so3

from .imu import FusedImu, ImuSeries
from .integration import SampledGauge

ROUNDS = 3
"""Rounds of the start: the gyro's attitude is re-integrated with each new bias."""

GN_STEPS = 6
"""At most this many Gauss-Newton steps on the prediction's gyro residual."""

CONSISTENCY = 5.0
"""How many sigma a window mean of the gyro residual may reach before the model is taken to be
off."""

WINDOW_S = 0.25
"""s: the windows over which the gyro residual is averaged for the consistency test."""

FLOOR_RAD_S = 1e-5
"""rad/s: window means below this always count as agreement (the integrators' own error)."""


def _gyro_attitude(t: FloatArray, w: FloatArray) -> FloatArray:
    """R (N, 3, 3) from R_0 = I by ``dR/dt = R [w]x``, trapezoidal rate per step."""
    R = np.empty((t.size, 3, 3))
    R[0] = np.eye(3)
    steps = so3.exp(0.5 * np.diff(t)[:, None] * (w[1:] + w[:-1]))
    for k in range(t.size - 1):
        R[k + 1] = R[k] @ steps[k]
    return R


def _solve(R: FloatArray, w_ref: FloatArray, R_ri: FloatArray, gauge: SampledGauge) -> FloatArray:
    """(L, b): least squares for ``R_k I_k (w_k - R_ri b + Omega_k) = L`` at given R_k."""
    N = R.shape[0]
    RI = np.einsum('nij,njk->nik', R, gauge.locked_inertia)
    A = np.zeros((N, 3, 6))
    A[:, :, :3] = -np.eye(3)
    A[:, :, 3:] = -np.einsum('nij,jk->nik', RI, R_ri)
    rhs = -np.einsum('nij,nj->ni', RI, w_ref + gauge.Omega)
    return np.asarray(np.linalg.lstsq(A.reshape(3 * N, 6), rhs.reshape(3 * N), rcond=None)[0])


def _fit(
    t: FloatArray, w_ref: FloatArray, R_ri: FloatArray, gauge: SampledGauge
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(L, b, R, omega): a start from the momentum equation on the gyro's attitude, then
    Gauss-Newton on the gyro's residual against the model's own prediction,
    ``sum_k |w_k - R_ri b - omega_k(L)|^2`` with ``omega_k(L)`` from the RKMK4 attitude of that
    L (eq. (31)); the bias, which enters linearly, is eliminated (the mean residual), the
    Jacobian in L is by finite differences (three more integrations per step).  Iterating
    the momentum equation on the prediction instead diverges: the bias and L feed back through
    R."""
    x = np.zeros(6)
    R = _gyro_attitude(t, w_ref)
    for _ in range(ROUNDS):
        x = _solve(R, w_ref, R_ri, gauge)
        R = _gyro_attitude(t, w_ref - x[3:] @ R_ri.T)
    L = x[:3]

    def predict(Lv: FloatArray) -> tuple[FloatArray, FloatArray]:
        Rv = gauge.attitude(Lv)
        return Rv, gauge.body_rate(Rv, Lv)

    R, om = predict(L)
    for _ in range(GN_STEPS):
        c = (w_ref - om).mean(axis=0)
        r = (w_ref - c - om).reshape(-1)
        h = 1e-6 * max(float(np.abs(L).max()), 1e-3)
        J = np.empty((r.size, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            d_om = (predict(L + e)[1] - om) / h
            J[:, j] = -(d_om - d_om.mean(axis=0)).reshape(-1)  # the bias follows L
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        L = L + step
        R, om = predict(L)
        if float(np.abs(step).max()) <= 1e-12 + 1e-9 * float(np.abs(L).max()):
            break
    b = R_ri.T @ (w_ref - om).mean(axis=0)
    return L, b, R, om


def _consistent(t: FloatArray, res: FloatArray, gyro_noise_density: float) -> bool:
    """The gyro residual ``res`` (N, 3) of the prediction is white noise: its means over
    windows of :data:`WINDOW_S` stay within :data:`CONSISTENCY` sigma of the mean of that many
    white samples (sigma: the larger of the configured density and the one measured from the
    residual's sample-to-sample differences) plus :data:`FLOOR_RAD_S`.  A URDF that is off
    leaves a slow, systematic residual instead."""
    if t.size < 8:
        return True
    dt = float(np.median(np.diff(t)))
    sigma = max(
        float(np.sqrt(np.mean(np.diff(res, axis=0) ** 2) / 2.0)),
        gyro_noise_density / math.sqrt(dt),
    )
    n = max(1, min(t.size, int(round(WINDOW_S / dt))))
    m = (t.size // n) * n
    means = res[:m].reshape(-1, n, 3).mean(axis=1)
    return bool(np.abs(means).max() <= CONSISTENCY * sigma / math.sqrt(n) + FLOOR_RAD_S)


def smooth_imu(
    imu: ImuSeries,
    t0_ns: int,
    stamp_ns: StampArray,
    gauge: SampledGauge,
    R_ri: FloatArray,
    imu_link: str,
    gyro_noise_density: float,
) -> FusedImu:
    """The batch fit, prediction and decision of the module docstring over one bag.

    Args:
        imu: the bag's gyro samples (any stamps; interpolated to the joint samples inside
            their span, held at the ends).
        t0_ns: stamp of the first joint sample (t = 0).
        stamp_ns: the joint samples' stamps (N,).
        gauge: Omega and I^S at the joint samples and mid-steps.
        R_ri: IMU axes -> reference axes.
        imu_link: the IMU's link (for the result).
        gyro_noise_density: the configured white noise, rad/s/sqrt(Hz).

    Returns:
        R, omega, L and the bias at every joint sample (constant L and bias), ``model_error``
        set where the gyro's attitude was kept.
    """
    t = np.asarray((stamp_ns - t0_ns) * 1e-9, dtype=float)
    t_imu = np.asarray((imu.stamp_ns - t0_ns) * 1e-9, dtype=float)
    z = np.stack([np.interp(t, t_imu, imu.omega[:, a]) for a in range(3)], axis=1)
    w_ref = z @ R_ri.T
    L, b, R_model, omega_model = _fit(t, w_ref, R_ri, gauge)
    model_error = not _consistent(t, w_ref - b @ R_ri.T - omega_model, gyro_noise_density)
    N = t.size
    if model_error:
        R = _gyro_attitude(t, w_ref)
        omega = w_ref
        bias = np.zeros((N, 3))
    else:
        R, omega = R_model, omega_model
        bias = np.broadcast_to(b, (N, 3)).copy()
    used = int(np.count_nonzero((imu.stamp_ns >= stamp_ns[0]) & (imu.stamp_ns <= stamp_ns[-1])))
    return FusedImu(
        R=R,
        omega=omega,
        angular_momentum=np.broadcast_to(L, (N, 3)).copy(),
        bias=bias,
        updates=used,
        rejected=0,
        late=0,
        dropped=imu.bad + imu.stamp_ns.size - used,
        imu_link=imu_link,
        model_error=model_error,
        method='smoother',
    )
