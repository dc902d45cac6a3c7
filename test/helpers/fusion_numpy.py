"""The fusion filter's steps as numpy wrote them before they were compiled (the oracle of
test/test_estimation_fusion_kernel.py).

:class:`NumpyHypothesis` is :class:`gauge_ros.estimation.fusion._Hypothesis` with its four
per-sample steps (``rate``, ``propagate``, ``innovation``, ``correct``) as they were until the
filter got its numba kernel (gauge_ros/estimation/_fusion_kernel.py), line for line: numpy
matrix products, ``so3.exp``, ``so3.project_to_so3`` and ``np.linalg.solve``.  The compiled
steps sum in another order, so the two agree to round-off, not bit for bit.
:func:`numpy_fusion` turns a :class:`GyroFusion` into one that runs these steps.
"""

from __future__ import annotations

import math

import numpy as np

from gauge_ros._typing import FloatArray
from gauge_ros.estimation.fusion import GyroFusion, _Hypothesis
from gauge_ros.gauge import so3

_I3 = np.eye(3)


class NumpyHypothesis(_Hypothesis):
    """One hypothesis' filter steps in numpy (the previous implementation)."""

    def rate(self, R: FloatArray, Iinv: FloatArray, Om: FloatArray) -> FloatArray:
        """Body rate of eq. (31): ``omega = (I^S)^-1 R^T L - Omega`` (+ ``|Omega| e``)."""
        L = np.zeros(3) if self.L is None else self.L
        w = Iinv @ (R.T @ L) - Om
        if self.n == 12:
            return np.asarray(w + math.sqrt(float(Om @ Om)) * self.e)
        return np.asarray(w)

    def propagate(
        self,
        h: float,
        Om0: FloatArray,
        Iinv0: FloatArray,
        Om1: FloatArray,
        Iinv1: FloatArray,
        q: tuple[float, float, float],
    ) -> None:
        """Heun step of dR/dt = R [omega]x over ``h`` s; covariance with Phi = exp(F h) to
        second order."""
        L = np.zeros(3) if self.L is None else self.L
        R0 = self.R
        w0 = self.rate(R0, Iinv0, Om0)
        Rp = R0 @ so3.exp(h * w0)
        if self.n == 12:  # e decays over the step (Gauss-Markov): its value at the end
            self.e = math.exp(-h / self.tau) * self.e
        w1 = self.rate(Rp, Iinv1, Om1)
        wm = 0.5 * (w0 + w1)
        self.R = np.asarray(so3.project_to_so3(R0 @ so3.exp(h * wm)), dtype=float)
        Iinv_m = 0.5 * (Iinv0 + Iinv1)
        Rm = R0 @ so3.exp(0.5 * h * wm)
        n = self.n
        F = np.zeros((n, n))
        F[0:3, 0:3] = -so3.hat(wm) + Iinv_m @ so3.hat(Rm.T @ L)
        F[0:3, 3:6] = Iinv_m @ Rm.T
        Q9 = np.zeros((9, 9))
        Q9[0:3, 0:3] = _I3 * q[0]
        Q9[3:6, 3:6] = _I3 * q[1]
        Q9[6:9, 6:9] = _I3 * q[2]
        Q = np.zeros((n, n))
        Q[0:9, 0:9] = Q9
        if n == 12:
            Q[3:6, 3:6] = 0.0  # L as given (see the class docstring)
        if n == 12:
            om = 0.5 * (np.linalg.norm(Om0) + np.linalg.norm(Om1))
            F[0:3, 9:12] = _I3 * om
            F[9:12, 9:12] = _I3 * (-1.0 / self.tau)
            a = math.exp(-h / self.tau)
            qe = self.rel * self.rel * (1.0 - a * a)
            # the noise enters e during the step, not at its end: its share of the attitude
            # (Van Loan's discretisation to first order in h: h om / 2 and h^2 om^2 / 3)
            Q[9:12, 9:12] = _I3 * qe
            Q[0:3, 9:12] = Q[9:12, 0:3] = _I3 * (0.5 * h * om * qe)
            Q[0:3, 0:3] += _I3 * (h * h * om * om * qe / 3.0)
        Fh = F * h
        Phi = np.eye(n) + Fh + 0.5 * Fh @ Fh
        self.P = Phi @ self.P @ Phi.T + Q

    def innovation(
        self, z: FloatArray, R_ri: FloatArray, Iinv: FloatArray, Om: FloatArray, var: float
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(y, H, S)`` of a gyro sample ``z = R_ri^T omega + b + n``; sets :attr:`nis`."""
        assert self.L is not None
        RtL = self.R.T @ self.L
        H = np.zeros((3, self.n))
        H[:, 0:3] = R_ri.T @ Iinv @ so3.hat(RtL)
        H[:, 3:6] = R_ri.T @ Iinv @ self.R.T
        H[:, 6:9] = _I3
        if self.n == 12:
            H[:, 9:12] = R_ri.T * math.sqrt(float(Om @ Om))
        y = z - (R_ri.T @ self.rate(self.R, Iinv, Om) + self.b)
        S = H @ self.P @ H.T + _I3 * var
        self.nis = float(y @ np.linalg.solve(S, y))
        return np.asarray(y), H, np.asarray(S)

    def correct(
        self,
        y: FloatArray,
        H: FloatArray,
        S: FloatArray,
        var: float,
        Iinv: FloatArray,
        Om: FloatArray,
    ) -> None:
        """Joseph-form Kalman update; the error injected into R (right), L, b and e."""
        assert self.L is not None
        PHt = self.P @ H.T
        K = np.linalg.solve(S, PHt.T).T
        if self.n == 12:
            if self.rel * self.rel * float(Om @ Om) > var:
                K[6:9] = 0.0  # so is b while the model error may exceed the gyro noise
        dx = K @ y
        IKH = np.eye(self.n) - K @ H
        P = IKH @ self.P @ IKH.T + (K * var) @ K.T
        self.P = 0.5 * (P + P.T)
        self.R = np.asarray(so3.project_to_so3(self.R @ so3.exp(dx[0:3])), dtype=float)
        self.L = self.L + dx[3:6]
        self.b = self.b + dx[6:9]
        if self.n == 12:
            self.e = self.e + dx[9:12]
        self.omega = self.rate(self.R, Iinv, Om)


def numpy_fusion(fu: GyroFusion) -> GyroFusion:
    """``fu`` (fresh, or at any state) with its hypotheses running the numpy steps from now
    on; returns ``fu``."""
    for hy in fu._hyp:
        hy.__class__ = NumpyHypothesis
    return fu
