"""The compiled steps of :class:`gauge_ros.estimation.fusion.GyroFusion` (numba; imported on
first use, compiled once and cached on disk).

One hypothesis' error-state Kalman filter on (R, L, b[, e]) (paper eq. (31), the formulas of
:mod:`gauge_ros.estimation.fusion`): :func:`rate` (the predicted body rate), :func:`propagate`
(Heun step of the attitude, ``Phi = I + F h + (F h)^2 / 2``), :func:`innovation` (a gyro
sample's ``y``, ``H``, ``S`` and NIS) and :func:`correct` (the Joseph-form update).  The
3x3 and 12x12 algebra that numpy spent ~0.5 ms per joint and gyro sample on (the overhead of
small arrays, not the arithmetic) is plain loops here: the same formulas, a few microseconds.

Floating point: the operations are those of the numpy code they replace, but the order of
some sums differs from numpy's and BLAS' (matrix products are summed left to right here, the
3x3 solves are LU with partial pivoting as LAPACK's, and the projection onto SO(3) takes the
same polar factor by Newton's iteration instead of an SVD), so the results differ from that
code's in the last digits: a round-off per step, 1e-14 in R after thousands of steps
(test/test_estimation_fusion_kernel.py keeps that code as its oracle).  Every caller (the live
node and ``gauge-ros replay --midpoints causal``, both through
:class:`gauge_ros.estimation.imu_stream.ImuStage`) runs these same kernels, so live and
offline agree bit for bit.

Every array argument is float64 and C-contiguous (the signatures say so: another layout is
a TypeError, never a compilation in the middle of a stream); the outputs are new arrays (the
filter's snapshots keep references, see ``GyroFusion.snapshot``).  The signatures compile
eagerly at import: about 10 s of CPU the first time in a checkout, then loaded from the disk
cache (``__pycache__``; ~0.3-0.6 s, numba's import aside), which a node pays when its model
arrives (its warm-up runs the filter), not at its first sample.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types
from numpy.typing import NDArray

_V = types.float64[::1]
_M = types.float64[:, ::1]
_F = types.float64
_jit = numba.njit(cache=True, nogil=True)
_A = NDArray[np.float64]


@_jit
def _mm(A: _A, B: _A) -> _A:  # pragma: no cover - compiled
    """A @ B (summed over k in order)."""
    n, m = A.shape
    p = B.shape[1]
    C = np.zeros((n, p))
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(m):
                s += A[i, k] * B[k, j]
            C[i, j] = s
    return C


@_jit
def _mmt(A: _A, B: _A) -> _A:  # pragma: no cover - compiled
    """A @ B.T."""
    n, m = A.shape
    p = B.shape[0]
    C = np.zeros((n, p))
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(m):
                s += A[i, k] * B[j, k]
            C[i, j] = s
    return C


@_jit
def _mtm(A: _A, B: _A) -> _A:  # pragma: no cover - compiled
    """A.T @ B."""
    m, n = A.shape
    p = B.shape[1]
    C = np.zeros((n, p))
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(m):
                s += A[k, i] * B[k, j]
            C[i, j] = s
    return C


@_jit
def _mtv(A: _A, v: _A) -> _A:  # pragma: no cover - compiled
    """A.T @ v."""
    m, n = A.shape
    out = np.zeros(n)
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += A[k, i] * v[k]
        out[i] = s
    return out


@_jit
def _mv(A: _A, v: _A) -> _A:  # pragma: no cover - compiled
    """A @ v."""
    n, m = A.shape
    out = np.zeros(n)
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += A[i, k] * v[k]
        out[i] = s
    return out


@_jit
def _hat(w: _A) -> _A:  # pragma: no cover - compiled
    """[w]x (``so3.hat``)."""
    W = np.zeros((3, 3))
    W[0, 1] = -w[2]
    W[0, 2] = w[1]
    W[1, 0] = w[2]
    W[1, 2] = -w[0]
    W[2, 0] = -w[1]
    W[2, 1] = w[0]
    return W


@_jit
def _exp(w: _A) -> _A:  # pragma: no cover - compiled
    """Rodrigues ``I + a W + b W^2`` (``lie.rodrigues``: Taylor below |w| = 1e-4)."""
    th2 = (w[0] * w[0] + w[1] * w[1]) + w[2] * w[2]
    if th2 < 1e-8:
        a = 1.0 - th2 / 6.0 + th2 * th2 / 120.0
        b = 0.5 - th2 / 24.0 + th2 * th2 / 720.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / (th * th)
    W = _hat(w)
    W2 = _mm(W, W)
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = (a * W[i, j] + (1.0 if i == j else 0.0)) + W2[i, j] * b
    return R


@_jit
def _project(M: _A) -> _A:  # pragma: no cover - compiled
    """Nearest rotation to a matrix within round-off of one: the orthogonal polar factor of
    ``M`` (``lie.project``, which takes it from an SVD), by Newton's iteration
    ``X <- (X + X^-T) / 2`` (Higham 1986), to convergence (one or two steps from a product of
    rotations; eight at most).  ``X^-T`` is the cofactor matrix over the determinant."""
    X = M.copy()
    C = np.empty((3, 3))
    for _ in range(8):
        C[0, 0] = X[1, 1] * X[2, 2] - X[1, 2] * X[2, 1]
        C[0, 1] = X[1, 2] * X[2, 0] - X[1, 0] * X[2, 2]
        C[0, 2] = X[1, 0] * X[2, 1] - X[1, 1] * X[2, 0]
        C[1, 0] = X[0, 2] * X[2, 1] - X[0, 1] * X[2, 2]
        C[1, 1] = X[0, 0] * X[2, 2] - X[0, 2] * X[2, 0]
        C[1, 2] = X[0, 1] * X[2, 0] - X[0, 0] * X[2, 1]
        C[2, 0] = X[0, 1] * X[1, 2] - X[0, 2] * X[1, 1]
        C[2, 1] = X[0, 2] * X[1, 0] - X[0, 0] * X[1, 2]
        C[2, 2] = X[0, 0] * X[1, 1] - X[0, 1] * X[1, 0]
        det = (X[0, 0] * C[0, 0] + X[0, 1] * C[0, 1]) + X[0, 2] * C[0, 2]
        step = 0.0
        for i in range(3):
            for j in range(3):
                x = 0.5 * (X[i, j] + C[i, j] / det)
                step = max(step, abs(x - X[i, j]))
                X[i, j] = x
        if step <= 1e-15:
            break
    return X


@_jit
def _solve3(S: _A, B: _A) -> _A:  # pragma: no cover - compiled
    """S^-1 B for a 3x3 S and B (3, m): LU with partial pivoting (LAPACK's dgesv in
    order)."""
    A = S.copy()
    X = B.copy()
    m = X.shape[1]
    for c in range(3):
        p = c
        for r in range(c + 1, 3):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if p != c:
            for j in range(3):
                A[c, j], A[p, j] = A[p, j], A[c, j]
            for j in range(m):
                X[c, j], X[p, j] = X[p, j], X[c, j]
        if A[c, c] == 0.0:
            raise np.linalg.LinAlgError('Singular matrix')
        inv = 1.0 / A[c, c]
        for r in range(c + 1, 3):
            f = A[r, c] * inv
            A[r, c] = f
            for j in range(c + 1, 3):
                A[r, j] -= f * A[c, j]
            for j in range(m):
                X[r, j] -= f * X[c, j]
    for c in range(2, -1, -1):
        for j in range(m):
            s = X[c, j]
            for k in range(c + 1, 3):
                s -= A[c, k] * X[k, j]
            X[c, j] = s / A[c, c]
    return X


@numba.njit(types.boolean(_V), cache=True, nogil=True)
def all_finite(v: _A) -> bool:  # pragma: no cover - compiled
    """True when every element of ``v`` is finite (``np.isfinite(v).all()``)."""
    for x in v:
        if not math.isfinite(x):
            return False
    return True


@numba.njit(_M(_M), cache=True, nogil=True)
def inverse3(M: _A) -> _A:  # pragma: no cover - compiled
    """M^-1 of a 3x3 matrix (LU with partial pivoting); raises ``numpy.linalg.LinAlgError``
    ("Singular matrix", as ``numpy.linalg.inv``) on an exactly singular one."""
    return _solve3(M, np.eye(3))


@_jit
def _rate(
    R: _A,
    Iinv: _A,
    Om: _A,
    L: _A,
    e: _A,
    loose: bool,
) -> _A:  # pragma: no cover - compiled
    w = _mv(Iinv, _mtv(R, L))
    for i in range(3):
        w[i] -= Om[i]
    if loose:
        s = math.sqrt((Om[0] * Om[0] + Om[1] * Om[1]) + Om[2] * Om[2])
        for i in range(3):
            w[i] += s * e[i]
    return w


@numba.njit(
    types.float64[::1](_M, _M, _V, _V, _V, types.boolean),
    cache=True,
    nogil=True,
)
def rate(
    R: _A,
    Iinv: _A,
    Om: _A,
    L: _A,
    e: _A,
    loose: bool,
) -> _A:  # pragma: no cover - compiled
    """Body rate of eq. (31): ``omega = (I^S)^-1 R^T L - Omega`` (+ ``|Omega| e`` when
    ``loose``, the "URDF is off" hypothesis)."""
    return _rate(R, Iinv, Om, L, e, loose)


@numba.njit(
    types.Tuple((_M, _V, _M))(_M, _V, _V, _M, _F, _V, _M, _V, _M, _F, _F, _F, _F, _F),
    cache=True,
    nogil=True,
)
def propagate(
    R0: _A,
    L: _A,
    e: _A,
    P: _A,
    h: float,
    Om0: _A,
    Iinv0: _A,
    Om1: _A,
    Iinv1: _A,
    q_att: float,
    q_mom: float,
    q_bias: float,
    rel: float,
    tau: float,
) -> tuple[_A, _A, _A]:  # pragma: no cover - compiled
    """Heun step of dR/dt = R [omega]x over ``h`` s; covariance with Phi = exp(F h) to second
    order.  ``P`` 9x9 (the URDF hypothesis) or 12x12 (``rel > 0``, with ``e``); ``q_*`` the
    process noise of the step (variances per axis).  Returns the new ``(R, e, P)``."""
    n = P.shape[0]
    loose = n == 12
    w0 = _rate(R0, Iinv0, Om0, L, e, loose)
    hw = np.empty(3)
    for i in range(3):
        hw[i] = h * w0[i]
    Rp = _mm(R0, _exp(hw))
    e1 = e.copy()
    if loose:  # e decays over the step (Gauss-Markov): its value at the end
        a = math.exp(-h / tau)
        for i in range(3):
            e1[i] = a * e[i]
    w1 = _rate(Rp, Iinv1, Om1, L, e1, loose)
    wm = np.empty(3)
    for i in range(3):
        wm[i] = 0.5 * (w0[i] + w1[i])
    for i in range(3):
        hw[i] = h * wm[i]
    R = _project(_mm(R0, _exp(hw)))
    Iinv_m = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Iinv_m[i, j] = 0.5 * (Iinv0[i, j] + Iinv1[i, j])
    for i in range(3):
        hw[i] = 0.5 * h * wm[i]
    Rm = _mm(R0, _exp(hw))
    A = _mm(Iinv_m, _hat(_mtv(Rm, L)))
    B = _mmt(Iinv_m, Rm)
    F = np.zeros((n, n))
    Q = np.zeros((n, n))
    for i in range(3):
        for j in range(3):
            F[i, j] = A[i, j]
            F[i, 3 + j] = B[i, j]
    F[0, 1] += wm[2]  # -[wm]x
    F[0, 2] -= wm[1]
    F[1, 0] -= wm[2]
    F[1, 2] += wm[0]
    F[2, 0] += wm[1]
    F[2, 1] -= wm[0]
    for i in range(3):
        Q[i, i] = q_att
        Q[3 + i, 3 + i] = 0.0 if loose else q_mom  # loose: L as given
        Q[6 + i, 6 + i] = q_bias
    if loose:
        om = 0.5 * (
            math.sqrt((Om0[0] * Om0[0] + Om0[1] * Om0[1]) + Om0[2] * Om0[2])
            + math.sqrt((Om1[0] * Om1[0] + Om1[1] * Om1[1]) + Om1[2] * Om1[2])
        )
        a = math.exp(-h / tau)
        qe = rel * rel * (1.0 - a * a)
        for i in range(3):
            F[i, 9 + i] = om
            F[9 + i, 9 + i] = -1.0 / tau
            # the noise enters e during the step, not at its end: its share of the attitude
            # (Van Loan's discretisation to first order in h: h om / 2 and h^2 om^2 / 3)
            Q[9 + i, 9 + i] = qe
            Q[i, 9 + i] = 0.5 * h * om * qe
            Q[9 + i, i] = 0.5 * h * om * qe
            Q[i, i] += h * h * om * om * qe / 3.0
    Fh = F * h
    Phi = _mm(Fh, Fh)
    for i in range(n):
        for j in range(n):
            Phi[i, j] = ((1.0 if i == j else 0.0) + Fh[i, j]) + 0.5 * Phi[i, j]
    Pn = _mmt(_mm(Phi, P), Phi)
    for i in range(n):
        for j in range(n):
            Pn[i, j] += Q[i, j]
    return R, e1, Pn


@numba.njit(
    types.Tuple((_V, _M, _M, _F))(_M, _V, _V, _V, _M, _V, _M, _M, _V, _F),
    cache=True,
    nogil=True,
)
def innovation(
    R: _A,
    L: _A,
    b: _A,
    e: _A,
    P: _A,
    z: _A,
    R_ri: _A,
    Iinv: _A,
    Om: _A,
    var: float,
) -> tuple[_A, _A, _A, float]:  # pragma: no cover - compiled
    """``(y, H, S, nis)`` of a gyro sample ``z = R_ri^T omega + b + n`` (noise variance
    ``var`` per axis)."""
    n = P.shape[0]
    loose = n == 12
    RtI = _mtm(R_ri, Iinv)  # R_ri^T (I^S)^-1
    H = np.zeros((3, n))
    A = _mm(RtI, _hat(_mtv(R, L)))
    B = _mmt(RtI, R)
    s = math.sqrt((Om[0] * Om[0] + Om[1] * Om[1]) + Om[2] * Om[2]) if loose else 0.0
    for i in range(3):
        for j in range(3):
            H[i, j] = A[i, j]
            H[i, 3 + j] = B[i, j]
            if loose:
                H[i, 9 + j] = R_ri[j, i] * s
        H[i, 6 + i] = 1.0
    pred = _mtv(R_ri, _rate(R, Iinv, Om, L, e, loose))
    y = np.empty(3)
    for i in range(3):
        y[i] = z[i] - (pred[i] + b[i])
    S = _mmt(_mm(H, P), H)
    for i in range(3):
        S[i, i] += var
    Y = np.empty((3, 1))
    for i in range(3):
        Y[i, 0] = y[i]
    X = _solve3(S, Y)
    nis = (y[0] * X[0, 0] + y[1] * X[1, 0]) + y[2] * X[2, 0]
    return y, H, S, nis


@numba.njit(
    types.Tuple((_M, _V, _V, _V, _M, _V))(_M, _V, _V, _V, _M, _V, _M, _M, _F, _M, _V, _F),
    cache=True,
    nogil=True,
)
def correct(
    R: _A,
    L: _A,
    b: _A,
    e: _A,
    P: _A,
    y: _A,
    H: _A,
    S: _A,
    var: float,
    Iinv: _A,
    Om: _A,
    rel: float,
) -> tuple[
    _A,
    _A,
    _A,
    _A,
    _A,
    _A,
]:  # pragma: no cover - compiled
    """Joseph-form Kalman update, the error injected into R (right), L, b and e.  Under the
    "URDF is off" hypothesis (12x12 ``P``) the bias is a consider state while ``rel |Omega|``
    exceeds the gyro noise.  Returns the new ``(R, L, b, e, P, omega)``."""
    n = P.shape[0]
    loose = n == 12
    K = _solve3(S, _mmt(H, P)).T.copy()  # K = P H^T S^-1 (S symmetric)
    if loose and rel * rel * ((Om[0] * Om[0] + Om[1] * Om[1]) + Om[2] * Om[2]) > var:
        for i in range(6, 9):
            for j in range(3):
                K[i, j] = 0.0  # so is b while the model error may exceed the gyro noise
    dx = _mv(K, y)
    IKH = _mm(K, H)
    for i in range(n):
        for j in range(n):
            IKH[i, j] = (1.0 if i == j else 0.0) - IKH[i, j]
    Pj = _mmt(_mm(IKH, P), IKH)
    KvK = _mmt(K * var, K)
    Pn = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Pn[i, j] = 0.5 * ((Pj[i, j] + KvK[i, j]) + (Pj[j, i] + KvK[j, i]))
    R1 = _project(_mm(R, _exp(dx[0:3].copy())))
    L1 = np.empty(3)
    b1 = np.empty(3)
    e1 = e.copy()
    for i in range(3):
        L1[i] = L[i] + dx[3 + i]
        b1[i] = b[i] + dx[6 + i]
        if loose:
            e1[i] = e[i] + dx[9 + i]
    return R1, L1, b1, e1, Pn, _rate(R1, Iinv, Om, L1, e1, loose)
