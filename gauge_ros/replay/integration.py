"""Attitude from the gauge potential sampled at the samples and the RKMK4 mid-steps.

``dR/dt = R [omega]x`` with ``omega = (I^S)^-1 R^T L - Omega`` (paper eq. (31); ``omega =
-Omega`` at L = 0, eq. (35)), integrated by the gauge core's RKMK4 from values known at every
sample and mid-step.  L = 0: the body rate does not depend on R, so every step's RKMK4
increment is computed at once (:func:`free_increments`, the numbers of
:func:`gauge_ros.gauge.attitude.rkmk4_increments` on component arrays) and the step
exponentials are composed block-wise (:func:`compose_blocked`); L != 0 couples R into the
stages and goes step by step (:func:`gauge_ros.gauge.attitude.integrate_sampled`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gauge_ros._typing import FloatArray, StampArray
from gauge_ros.gauge import lie, so3
from gauge_ros.gauge.attitude import integrate_sampled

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
    nb = -(-M // BLOCK)
    out = np.empty((nb * BLOCK + 1, 3, 3))  # the last block padded with identity steps
    out[0] = R0
    if M == 0:
        return out[:1]
    if M < nb * BLOCK:
        E = np.concatenate([E, np.broadcast_to(np.eye(3), (nb * BLOCK - M, 3, 3))])
    P = E.reshape(nb, BLOCK, 3, 3)
    for j in range(1, BLOCK):
        P[:, j] = P[:, j - 1] @ P[:, j]
    S = np.empty((nb + 1, 3, 3))
    S[0] = R0
    for b in range(nb):
        S[b + 1] = lie.project(S[b] @ P[b, -1])
    R = out[1:].reshape(nb, BLOCK, 3, 3)
    np.matmul(S[:-1, None], P, out=R)
    R[:, -1] = S[1:]
    return out[: M + 1]


def _dexp_inv_columns(u: FloatArray, v: FloatArray) -> FloatArray:
    """dexp^-1_u(v) = v + [u]x v / 2 + c(|u|) [u]x^2 v (:func:`gauge_ros.gauge.so3.dexp_inv`,
    c = (1 - (theta/2) cot(theta/2)) / theta^2, Taylor 1/12 + theta^2/720 below theta = 1e-4)
    for the columns of u, v (3, M): the operations of the gauge core's batch version on rows,
    on contiguous component arrays."""
    u0, u1, u2 = u
    v0, v1, v2 = v
    c = so3.dexp_inv_coefficients(u0 * u0 + u1 * u1 + u2 * u2)
    x0, x1, x2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0  # u x v
    y0, y1, y2 = u1 * x2 - u2 * x1, u2 * x0 - u0 * x2, u0 * x1 - u1 * x0  # u x (u x v)
    return np.stack([v0 + 0.5 * x0 + c * y0, v1 + 0.5 * x1 + c * y1, v2 + 0.5 * x2 + c * y2])


def free_increments(h: FloatArray, Omega: FloatArray, Omega_mid: FloatArray) -> FloatArray:
    """The RKMK4 increments u_k (M, 3) of the M = N - 1 steps at L = 0 (eq. (35), omega =
    -Omega; R_{k+1} = R_k exp([u_k]x)) from Omega at the samples (N, 3) and mid-steps (M, 3),
    step lengths h (M,): k1 = h w_k, k2 = h dexp^-1_{k1/2}(w_m), k3 = h dexp^-1_{k2/2}(w_m),
    k4 = h dexp^-1_{k3}(w_{k+1}), u = (k1 + 2 k2 + 2 k3 + k4) / 6 -- the numbers of
    :func:`gauge_ros.gauge.attitude.rkmk4_increments`, bit for bit, computed on (3, M)
    component arrays (contiguous, about twice as fast as on rows)."""
    W = -np.ascontiguousarray(np.asarray(Omega, dtype=float).T)  # omega at the samples
    Wm = -np.ascontiguousarray(np.asarray(Omega_mid, dtype=float).T)
    k1 = h * W[:, :-1]
    k2 = h * _dexp_inv_columns(0.5 * k1, Wm)
    k3 = h * _dexp_inv_columns(0.5 * k2, Wm)
    k4 = h * _dexp_inv_columns(k3, W[:, 1:])
    return np.ascontiguousarray(((k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0).T)


def free_attitude(
    t: FloatArray, Omega: FloatArray, Omega_mid: FloatArray, R0: FloatArray
) -> FloatArray:
    """R(t_k) (N, 3, 3) at L = 0 (eq. (35), omega = -Omega) from R(t_0) = ``R0``: the RKMK4
    increments of all steps at once (:func:`free_increments`), composed by
    :func:`compose_blocked`."""
    return compose_blocked(R0, free_increments(np.diff(t), Omega, Omega_mid))


MIDPOINTS = ('connection', 'exact', 'spline')
"""How the RKMK4 mid-step values are had: ``connection`` (the default) -- the connection A(q)
and I^S from the local cubic through their sample values, times the shape interpolant's
mid-step joint velocity (:func:`connection_midpoints`); ``exact`` -- one more centroidal map at
the shape interpolant's mid-step (:func:`gauge_ros.replay.pipeline.sample_gauge`); ``spline`` --
Omega and I^S from the local cubic through their sample values (:func:`spline_midpoints`)."""


def _cubic_weights(t: FloatArray, first: int, last: int) -> tuple[StampArray, list[FloatArray]]:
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


def _weighted_rows(Y: FloatArray, start: StampArray, weights: list[FloatArray]) -> FloatArray:
    """Sum over a of weights[a] * Y[start + a], term by term in the order of a."""
    Yf = Y.reshape(Y.shape[0], -1)
    out = np.zeros((start.size, Yf.shape[1]))
    term = np.empty_like(out)
    for a, w in enumerate(weights):
        np.take(Yf, start + a, axis=0, out=term, mode='clip')  # indices in range: unbuffered
        term *= w[:, None]
        out += term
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


def connection_midpoints(
    t: FloatArray, connection: FloatArray, locked_inertia: FloatArray, qdot_mid: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Omega and I^S at the mid-steps: ``Omega_m = A_m qdot_m`` (paper eq. (15)), with the
    connection ``A_m`` and ``I^S_m`` from the local cubic through their sample values
    (:func:`cubic_midpoints`, the weights of :func:`spline_midpoints`) and ``qdot_m`` the shape
    interpolant's mid-step joint velocity, which carries the measured joint increment.

    A(q) and I^S(q) depend on the shape alone, so they are as smooth as q(t) and their cubic is
    O(h^4); the joint velocity, whose measured increment :func:`spline_midpoints` cannot see,
    comes from the shape interpolant as with ``exact`` -- without its second centroidal map
    per step.  On G1's MuJoCo runs (500 Hz and 1 kHz, velocities measured or not) it lands
    within 5 % of ``exact``'s error, 100-300x below ``spline``'s.

    Args:
        t: the sample times (N,), s.
        connection: A at the samples (N, 3, n).
        locked_inertia: I^S at the samples (N, 3, 3).
        qdot_mid: the mid-step joint velocities (N - 1, n).

    Returns:
        (Omega (N - 1, 3), I^S (N - 1, 3, 3)) at the mid-steps.
    """
    start, weights = _cubic_weights(t, 0, t.size - 1)
    A_mid = _weighted_rows(connection, start, weights)
    return np.einsum('kij,kj->ki', A_mid, qdot_mid), _weighted_rows(locked_inertia, start, weights)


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
        """The body rate omega (N, 3) = (I^S)^-1 R^T L - Omega at the samples (eq. (31));
        -Omega at L = 0."""
        if angular_momentum is None or not np.any(angular_momentum != 0):
            return -self.Omega
        RtL = np.einsum('nji,j->ni', R, angular_momentum)
        return np.asarray(np.linalg.solve(self.locked_inertia, RtL[..., None])[..., 0]) - self.Omega
