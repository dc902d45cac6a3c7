"""Attitude from the gauge potential sampled at the samples and the RKMK4 mid-steps.

``dR/dt = R [omega]x`` with ``omega = (I^S)^-1 R^T L - Omega`` (paper eq. (31); ``omega =
-Omega`` at L = 0, eq. (35)), integrated by the gauge core's RKMK4 from values known at every
sample and mid-step.  L = 0: the body rate does not depend on R, so every step's RKMK4
increment is computed at once (:func:`gauge_ros.gauge.attitude.rkmk4_increments`) and the step
exponentials are composed block-wise (:func:`compose_blocked`); L != 0 couples R into the
stages and goes step by step (:func:`gauge_ros.gauge.attitude.integrate_sampled`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gauge_ros.gauge import lie, so3
from gauge_ros.gauge.attitude import integrate_sampled, rkmk4_increments

from .aliases import FloatArray, IntArray

BLOCK = 64
"""Steps per block of :func:`compose_blocked` (and the re-projection period onto SO(3))."""


def compose_blocked(R0: FloatArray, u: FloatArray) -> FloatArray:
    """R_k (M+1, 3, 3) from R_0 and the RKMK4 increments u (M, 3): ``R_{k+1} = R_k exp([u_k]x)``
    (the composition of :func:`gauge_ros.gauge.attitude.compose_increments`, re-projected onto
    SO(3) every 64 steps), vectorised over samples: within each block of 64 steps the partial
    products ``exp(u_b0) ... exp(u_bj)`` of all blocks at once (63 batched products), then one
    product per block from its start attitude, re-projected at the block end.  A replay split
    at block boundaries gives the same numbers chunk by chunk."""
    E = so3.exp(np.asarray(u, dtype=float).reshape(-1, 3))
    M = E.shape[0]
    R0 = np.asarray(R0, dtype=float)
    out = np.empty((M + 1, 3, 3))
    out[0] = R0
    if M == 0:
        return out
    nb = -(-M // BLOCK)
    Eb = np.broadcast_to(np.eye(3), (nb * BLOCK, 3, 3)).copy()
    Eb[:M] = E
    P = Eb.reshape(nb, BLOCK, 3, 3)
    for j in range(1, BLOCK):
        P[:, j] = P[:, j - 1] @ P[:, j]
    S = np.empty((nb + 1, 3, 3))
    S[0] = R0
    for b in range(nb):
        S[b + 1] = lie.project(S[b] @ P[b, -1])
    R = S[:-1, None] @ P
    R[:, -1] = S[1:]
    out[1:] = R.reshape(-1, 3, 3)[:M]
    return out


def free_attitude(
    t: FloatArray, Omega: FloatArray, Omega_mid: FloatArray, R0: FloatArray
) -> FloatArray:
    """R(t_k) (N, 3, 3) at L = 0 (eq. (35), omega = -Omega) from R(t_0) = ``R0``: the RKMK4
    increments of all steps at once, composed by :func:`compose_blocked`."""
    u = rkmk4_increments(np.diff(t), -Omega[:-1], -Omega_mid, -Omega[1:])
    return compose_blocked(R0, u)


MIDPOINTS = ('exact', 'spline')
"""How the RKMK4 mid-step values are had: ``exact`` -- one more centroidal map at the shape
interpolant's mid-step (:func:`gauge_ros.replay.pipeline.sample_gauge`); ``spline`` -- from the
piecewise cubic through the sample values (:func:`spline_midpoints`)."""


def _cubic_weights(t: FloatArray, first: int, last: int) -> tuple[IntArray, list[FloatArray]]:
    """The local cubic of :func:`cubic_midpoints` for the steps j = ``first`` .. ``last`` - 1:
    the first of each step's rows (j - 1 clipped to the array) and the Lagrange weight of each
    of its rows at the mid-step, a product of (tm - t_b) / (t_a - t_b) over the other rows b."""
    N = t.size
    m = min(4, N)
    j = np.arange(first, last)
    start = np.clip(j - 1, 0, N - m)
    tm = 0.5 * (t[j + 1] + t[j])
    tp = [t[start + a] for a in range(m)]  # the time of each step's row a
    weights = []
    for a in range(m):
        w: FloatArray | None = None
        for b in range(m):
            if b != a:
                f = (tm - tp[b]) / (tp[a] - tp[b])
                w = f if w is None else w * f
        weights.append(np.ones(j.size) if w is None else w)
    return start, weights


def _weighted_rows(Y: FloatArray, start: IntArray, weights: list[FloatArray]) -> FloatArray:
    """Sum over a of weights[a] * Y[start + a], term by term in the order of a."""
    Yf = Y.reshape(Y.shape[0], -1)
    out = np.zeros((start.size, Yf.shape[1]))
    for a, w in enumerate(weights):
        out += w[:, None] * np.take(Yf, start + a, axis=0)
    return out.reshape((start.size,) + Y.shape[1:])


def cubic_midpoints(
    t: FloatArray, Y: FloatArray, first: int = 0, last: int | None = None
) -> FloatArray:
    """Y (rows, ...) at the mid-steps (t_j + t_{j+1}) / 2 of the steps j = ``first`` ..
    ``last`` - 1 (default all) from the local cubic through the four rows j-1 .. j+2, the
    window clipped to the array (fewer than four rows: the polynomial through all).  Each
    mid-step value depends only on its four rows and is summed term by term, so a window of
    rows gives the same bits as the whole series (the chunked replay relies on it)."""
    start, weights = _cubic_weights(t, first, t.size - 1 if last is None else last)
    return _weighted_rows(Y, start, weights)


def spline_midpoints(
    t: FloatArray, Omega: FloatArray, locked_inertia: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Omega and I^S at the mid-steps (t_k + t_{k+1}) / 2 from the local cubic through the four
    samples around each step (k-1 .. k+2; the first and last step use the four at their end;
    fewer samples: the polynomial through all; :func:`cubic_midpoints`, its weights computed
    once for both): O(h^4) on smooth motion like the not-a-knot spline of
    :func:`gauge_ros.gauge.attitude.integrate_attitude` (weights (-1, 9, 9, -1)/16 at uniform
    steps), with no centroidal evaluation and no global solve.  It sees the samples, not the
    measured joint increment in between (``exact`` does)."""
    start, weights = _cubic_weights(t, 0, t.size - 1)
    return _weighted_rows(Omega, start, weights), _weighted_rows(locked_inertia, start, weights)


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
        L = 0); L = 0 from ``R0`` (default I) with :func:`compose_blocked`."""
        if angular_momentum is None or not np.any(angular_momentum != 0):
            return free_attitude(self.t, self.Omega, self.Omega_mid, np.eye(3))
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
