"""SO(3) helpers: hat/vee, Rodrigues exp, robust log, quaternions (w, x, y, z).

Convention (stated once in :mod:`gauge_ros.gauge`): ``hat(w) @ v == cross(w, v)``,
``dR/dt = R hat(omega)`` for the body angular velocity (paper eq. (52, R_omega)).
All functions accept a single item or a leading batch axis.

This is the 3D fast path of :mod:`.lie`: :func:`hat` / :func:`vee` *are* ``lie.hat(w, 3)`` /
``lie.vee`` and :func:`exp` (Rodrigues) *is* ``lie.rodrigues`` (one implementation each, in
:mod:`.lie`, which does not import this module); :func:`dexp_inv` (the Bernoulli series summed
in closed form) is the 3D closed form of ``lie.dexp_inv``.  The canonical angle functions are
:func:`angle_between` (matrices) and :func:`quat_angle` (quaternions).
"""

from __future__ import annotations

import math

import numpy as np

from gauge_ros._typing import ArrayLike, FloatArray

from . import lie

__all__ = [
    "hat",
    "vee",
    "exp",
    "log",
    "quat_from_matrix",
    "quat_from_matrix_batch",
    "matrix_from_quat",
    "quat_multiply",
    "quat_conjugate",
    "angle_between",
    "quat_angle",
    "project_to_so3",
    "dexp_inv",
    "dexp_inv_coefficients",
    "dexp_inv_matrix",
    "right_jacobian",
    "rotation_about",
    "from_rpy",
]


def hat(w: ArrayLike) -> FloatArray:
    """Skew matrix [w]x = [[0,-w3,w2],[w3,0,-w1],[-w2,w1,0]], so that [w]x v = w x v:
    ``lie.hat(w, 3)`` (Hodge pair order)."""
    return lie.hat(w, 3)


def vee(W: ArrayLike) -> FloatArray:
    """Inverse of :func:`hat` (antisymmetric part only): ``lie.vee``."""
    return lie.vee(W)


def exp(w: ArrayLike) -> FloatArray:
    """Rodrigues: the matrix exponential of [w]x, Taylor-expanded for |w| < 1e-4 (no 0/0):
    ``lie.rodrigues``."""
    return lie.rodrigues(w)


def quat_from_matrix(R: ArrayLike) -> FloatArray:
    """Rotation matrix -> unit quaternion (w, x, y, z) with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        return np.array(_quat_from_matrix_one(R.tolist()))
    batch = R.shape[:-2]
    Rf = R.reshape(-1, 3, 3)
    q = np.empty((Rf.shape[0], 4))
    tr = Rf[:, 0, 0] + Rf[:, 1, 1] + Rf[:, 2, 2]
    diag = np.stack([Rf[:, 0, 0], Rf[:, 1, 1], Rf[:, 2, 2]], axis=-1)
    choice = np.argmax(np.concatenate([tr[:, None], diag], axis=1), axis=1)
    for i in range(Rf.shape[0]):
        m = Rf[i]
        c = choice[i]
        if c == 0:
            s = 2.0 * np.sqrt(max(1.0 + tr[i], 0.0))
            q[i] = [
                0.25 * s,
                (m[2, 1] - m[1, 2]) / s,
                (m[0, 2] - m[2, 0]) / s,
                (m[1, 0] - m[0, 1]) / s,
            ]
        elif c == 1:
            s = 2.0 * np.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
            q[i] = [
                (m[2, 1] - m[1, 2]) / s,
                0.25 * s,
                (m[0, 1] + m[1, 0]) / s,
                (m[0, 2] + m[2, 0]) / s,
            ]
        elif c == 2:
            s = 2.0 * np.sqrt(max(1.0 - m[0, 0] + m[1, 1] - m[2, 2], 0.0))
            q[i] = [
                (m[0, 2] - m[2, 0]) / s,
                (m[0, 1] + m[1, 0]) / s,
                0.25 * s,
                (m[1, 2] + m[2, 1]) / s,
            ]
        else:
            s = 2.0 * np.sqrt(max(1.0 - m[0, 0] - m[1, 1] + m[2, 2], 0.0))
            q[i] = [
                (m[1, 0] - m[0, 1]) / s,
                (m[0, 2] + m[2, 0]) / s,
                (m[1, 2] + m[2, 1]) / s,
                0.25 * s,
            ]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q.reshape(batch + (4,))


def _quat_from_matrix_one(m: list[list[float]]) -> list[float]:
    """:func:`quat_from_matrix` of one matrix on Python floats (the same operations in the same
    order, so the same bits, at a tenth of the cost: the TF and hot paths)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    tr = m00 + m11 + m22
    c = max(range(4), key=(tr, m00, m11, m22).__getitem__)  # the first largest, as argmax
    if c == 0:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = [0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s]
    elif c == 1:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = [(m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s]
    elif c == 2:
        s = 2.0 * math.sqrt(max(1.0 - m00 + m11 - m22, 0.0))
        q = [(m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 - m00 - m11 + m22, 0.0))
        q = [(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s]
    w, x, y, z = q
    n = math.sqrt(((w * w + x * x) + y * y) + z * z)
    q = [w / n, x / n, y / n, z / n]
    return [-v for v in q] if q[0] < 0 else q


def quat_from_matrix_batch(R: ArrayLike) -> FloatArray:
    """:func:`quat_from_matrix` vectorised over the rows (the same bits): Shepperd's method,
    each row's branch (the largest of trace, R00, R11, R22) evaluated for all rows at once
    with the same floating-point operations in the same order.  For series of attitudes
    (a replay's N rotations); one matrix is cheaper through :func:`quat_from_matrix`."""
    R = np.asarray(R, dtype=float)
    batch = R.shape[:-2]
    Rf = R.reshape(-1, 3, 3)
    m00, m01, m02 = Rf[:, 0, 0], Rf[:, 0, 1], Rf[:, 0, 2]
    m10, m11, m12 = Rf[:, 1, 0], Rf[:, 1, 1], Rf[:, 1, 2]
    m20, m21, m22 = Rf[:, 2, 0], Rf[:, 2, 1], Rf[:, 2, 2]
    tr = m00 + m11 + m22
    choice = np.argmax(np.stack([tr, m00, m11, m22], axis=1), axis=1)
    q = np.empty((Rf.shape[0], 4))
    # branch c: s = 2 sqrt(radicand), component c = s / 4, the other three (a -/+ b) / s
    radicands = (1.0 + tr, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22)
    others = (
        ((1, m21, m12, -1), (2, m02, m20, -1), (3, m10, m01, -1)),
        ((0, m21, m12, -1), (2, m01, m10, 1), (3, m02, m20, 1)),
        ((0, m02, m20, -1), (1, m01, m10, 1), (3, m12, m21, 1)),
        ((0, m10, m01, -1), (1, m02, m20, 1), (2, m12, m21, 1)),
    )
    for c in range(4):
        rows = np.flatnonzero(choice == c)
        if rows.size == 0:
            continue
        s = 2.0 * np.sqrt(np.maximum(radicands[c][rows], 0.0))
        q[rows, c] = 0.25 * s
        for col, a, b, sign in others[c]:
            q[rows, col] = ((a[rows] - b[rows]) if sign < 0 else (a[rows] + b[rows])) / s
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q.reshape(batch + (4,))


def matrix_from_quat(q: ArrayLike) -> FloatArray:
    """Unit quaternion (w, x, y, z) -> rotation matrix (normalises the input)."""
    q = np.asarray(q, dtype=float)
    qn: FloatArray = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = qn[..., 0], qn[..., 1], qn[..., 2], qn[..., 3]
    R = np.empty(qn.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def quat_multiply(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """Hamilton product p*q (wxyz):
    matrix_from_quat(p*q) == matrix_from_quat(p) @ matrix_from_quat(q)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate (inverse of a unit quaternion), wxyz."""
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def log(R: ArrayLike) -> FloatArray:
    """Rotation vector of R (|result| in [0, pi]); robust near 0 and pi (via the quaternion)."""
    q = quat_from_matrix(R)
    w = q[..., 0]
    v = q[..., 1:]
    n = np.linalg.norm(v, axis=-1)
    # angle = 2 atan2(n, w) (w >= 0); factor = angle / n, Taylor for n -> 0
    small = n < 1e-6
    ns = np.where(small, 1.0, n)
    ws = np.where(small, np.maximum(w, 1e-300), w)
    fac = np.where(small, 2.0 / ws * (1.0 - n * n / (3.0 * ws * ws)), 2.0 * np.arctan2(ns, w) / ns)
    return fac[..., None] * v


def angle_between(R1: ArrayLike, R2: ArrayLike) -> FloatArray:
    """Geodesic distance |log(R1^T R2)| in rad (accurate for tiny angles, unlike arccos)."""
    R1 = np.asarray(R1, dtype=float)
    R2 = np.asarray(R2, dtype=float)
    return np.linalg.norm(log(np.swapaxes(R1, -1, -2) @ R2), axis=-1)


def quat_angle(qa: ArrayLike, qb: ArrayLike) -> FloatArray:
    """Rotation angle (rad) of qb^-1 qa for wxyz quaternions (rows or single), accurate near
    zero: 2 atan2(|vec|, |w|) of the relative quaternion, not arccos of a dot product."""
    qa = np.asarray(qa, dtype=float)
    qb = np.asarray(qb, dtype=float)
    rel = quat_multiply(quat_conjugate(qb), qa)
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def project_to_so3(M: ArrayLike) -> FloatArray:
    """Nearest rotation matrix (polar decomposition via SVD, det fixed to +1): ``lie.project``."""
    return lie.project(M)


def dexp_inv(u: ArrayLike, v: ArrayLike) -> FloatArray:
    """Inverse right-trivialised dexp: if R(t) = R0 exp([u(t)]x) and R^-1 dR/dt = [v]x then
    du/dt = dexp_inv(u, v) (exact closed form, Bernoulli series summed)."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    c = _dexp_inv_coefficient(float(u @ u))
    uxv = np.cross(u, v)
    return v + 0.5 * uxv + c * np.cross(u, uxv)


def _dexp_inv_coefficient(th2: float) -> float:
    """c(theta) = (1 - (theta/2) cot(theta/2)) / theta^2 of dexp^-1 = I + [u]x/2 + c [u]x^2
    (Taylor 1/12 + theta^2/720 for theta < 1e-4)."""
    if th2 < 1e-8:
        return 1.0 / 12.0 + th2 / 720.0
    th = np.sqrt(th2)
    return (1.0 - 0.5 * th / np.tan(0.5 * th)) / th2


def dexp_inv_coefficients(th2: ArrayLike) -> FloatArray:
    """c(theta) of :func:`dexp_inv` for an array of theta^2 (the batch RKMK4 stages): the
    closed form (1 - (theta/2) cot(theta/2)) / theta^2, or its Taylor series 1/12 +
    theta^2/720 where theta < 1e-4, chosen elementwise."""
    th2 = np.asarray(th2, dtype=float)
    small = th2 < 1e-8
    th = np.sqrt(np.where(small, 1.0, th2))
    c: FloatArray = np.where(
        small,
        1.0 / 12.0 + th2 / 720.0,
        (1.0 - 0.5 * th / np.tan(0.5 * th)) / np.where(small, 1.0, th2),
    )
    return c


def dexp_inv_matrix(u: ArrayLike) -> FloatArray:
    """Matrix of :func:`dexp_inv` for one u: ``dexp_inv(u, v)`` is this matrix times ``v``
    (the inverse right Jacobian J_r(u)^-1 = I + [u]x/2 + c(|u|) [u]x^2)."""
    u = np.asarray(u, dtype=float)
    W = hat(u)
    return np.eye(3) + 0.5 * W + _dexp_inv_coefficient(float(u @ u)) * (W @ W)


def right_jacobian(w: ArrayLike) -> FloatArray:
    """The right Jacobian J_r(w): ``exp(w + d) ~= exp(w) exp(J_r(w) d)``, batched over leading
    axes; ``J_r(w) = I - a [w]x + b [w]x^2`` with ``a = (1 - cos|w|) / |w|^2`` and
    ``b = (|w| - sin|w|) / |w|^3`` (their series below |w|^2 = 1e-8).  The inverse of one is
    :func:`dexp_inv_matrix`.

    Args:
        w: rotation vector(s), shape (..., 3).

    Returns:
        J_r(w), shape (..., 3, 3).
    """
    v = np.asarray(w, dtype=float)
    th2 = np.sum(v * v, axis=-1)[..., None, None]
    th = np.sqrt(th2)
    small = th2 < 1e-8
    safe = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    b = np.where(small, 1.0 / 6.0 - th2 / 120.0, (safe - np.sin(safe)) / (safe**3))
    W = hat(v)
    eye = np.broadcast_to(np.eye(3), W.shape)
    result: FloatArray = eye - a * W + b * (W @ W)
    return result


def rotation_about(axis: ArrayLike, angle: float) -> FloatArray:
    """exp(angle * [axis/|axis|]x)."""
    a = np.asarray(axis, dtype=float)
    return exp(a / np.linalg.norm(a) * angle)


def from_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Rotation from roll, pitch, yaw in radians, ROS fixed-axis convention
    ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    result: FloatArray = exp([0, 0, yaw]) @ exp([0, pitch, 0]) @ exp([roll, 0, 0])
    return result
