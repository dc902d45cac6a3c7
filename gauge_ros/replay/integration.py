"""Attitude from the gauge potential sampled at the samples and the RKMK4 mid-steps.

``dR/dt = R [omega]x`` with ``omega = (I^S)^-1 R^T L - Omega`` (paper eq. (31); ``omega =
-Omega`` at L = 0, eq. (35)), integrated by the gauge core's RKMK4 from values known at every
sample and mid-step (:func:`gauge_ros.gauge.attitude.integrate_sampled`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gauge_ros.gauge.attitude import integrate_sampled

from .aliases import FloatArray


@dataclass
class SampledGauge:
    """Omega (N, 3) and I^S (N, 3, 3) at the sample times t (N,, s), and both at the
    mid-steps (t_k + t_{k+1}) / 2 (N-1 rows)."""

    t: FloatArray
    Omega: FloatArray
    Omega_mid: FloatArray
    locked_inertia: FloatArray
    locked_inertia_mid: FloatArray

    def head(self, k: int) -> SampledGauge:
        """Samples 0..k (and the k mid-steps between them)."""
        return SampledGauge(
            self.t[: k + 1],
            self.Omega[: k + 1],
            self.Omega_mid[:k],
            self.locked_inertia[: k + 1],
            self.locked_inertia_mid[:k],
        )

    def attitude(self, angular_momentum: FloatArray | None = None) -> FloatArray:
        """R(t_k) (N, 3, 3) from R(t_0) = I; ``angular_momentum`` the inertial L (None or 0:
        L = 0)."""
        R: FloatArray = integrate_sampled(
            self.t,
            self.Omega,
            self.Omega_mid,
            self.locked_inertia,
            self.locked_inertia_mid,
            angular_momentum=angular_momentum,
        )
        return R

    def body_rate(self, R: FloatArray, angular_momentum: FloatArray | None = None) -> FloatArray:
        """omega (N, 3) = (I^S)^-1 R^T L - Omega at the samples (eq. (31)); -Omega at L = 0."""
        if angular_momentum is None or not np.any(angular_momentum != 0):
            return -self.Omega
        RtL = np.einsum('nji,j->ni', R, angular_momentum)
        return np.asarray(np.linalg.solve(self.locked_inertia, RtL[..., None])[..., 0]) - self.Omega
