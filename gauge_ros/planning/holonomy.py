"""Holonomy of a shape path: the base rotation a joint path produces with no external torque.

Paper eq. (cat_equation): with zero angular momentum ``omega dt = -Omega dt = -A(q) dq``, with
``dR = R [omega]x dt`` (body frame).  The rotation after a closed loop is the holonomy (Wilson
loop) of the gauge potential; for small loops it is ``-area * F_ab`` (test-cases C4).  With
angular momentum L != 0 (paper eq. ``R^-1 L = I^S (omega + Omega)``)
``omega = (I^S)^-1 R^T L - A(q) qdot``, and the rotation depends on the timing too.

Three integrators live here:

* :func:`holonomy_sigma` -- 4th-order Magnus (two Gauss-Legendre nodes per step) in the path
  parameter sigma, for L = 0.  Fast, used for the residual inside the optimiser.
* :func:`holonomy_jacobian` -- midpoint-rule holonomy and its exact derivative with respect to
  the path coefficients (discrete variational equation: ``H^-1 dH = sum_i S_i^T J_r(w_i) dw_i``
  with ``S_i`` the product of the steps after step i).
* :func:`attitude_in_time` -- 4th-order Runge-Kutta-Munthe-Kaas on SO(3) in time, for L != 0.

The prediction a plan *reports* comes from :func:`predict` which uses the gauge core's
``integrate_shape_path`` (high-order scheme) along the final trajectory when the core is
available, and the RKMK4 integrator on a fine grid otherwise.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray
from gauge_ros.gauge import so3
from gauge_ros.planning.path import ShapePath

_GL = np.sqrt(3.0) / 6.0

_integrate_shape_path: Callable[..., Any] | None
try:  # the gauge core's high-order integrator (numpy only along (q, qdot): no scipy.interpolate)
    from gauge_ros.gauge.attitude import integrate_shape_path as _integrate_shape_path
except ImportError:  # pragma: no cover - core not installed
    _integrate_shape_path = None


class ShapeModel(Protocol):
    """What the planner needs of a robot (:class:`gauge_ros.model.FreeFloatingModel` is one):
    joint names and limits, the neutral shape, the connection A(q) (3, n) and, for L != 0, the
    locked inertia I^S(q) (3, 3).  ``connection_batch(Q)``, ``omega_batch(Q, Qdot)`` and
    ``gauge_terms(q, qdot)`` are used when present (faster)."""

    @property
    def joint_names(self) -> Sequence[str]:
        """The n joint names, in the order of the shape vectors."""

    @property
    def lower(self) -> ArrayLike:
        """(n,) lower position limits."""

    @property
    def upper(self) -> ArrayLike:
        """(n,) upper position limits."""

    @property
    def velocity_limit(self) -> ArrayLike:
        """(n,) velocity limits (0 or inf: none)."""

    def neutral(self) -> ArrayLike:
        """(n,) the neutral shape."""

    def connection(self, q: FloatArray) -> ArrayLike:
        """(3, n) the connection A(q): omega = -A(q) qdot (paper eq. (cat_equation))."""

    def locked_inertia(self, q: FloatArray) -> ArrayLike:
        """(3, 3) the locked inertia I^S(q)."""


def connections(model: ShapeModel, Q: FloatArray) -> FloatArray:
    """(N, 3, n) connection A(q) at each row of Q (full joint vectors)."""
    batch = getattr(model, 'connection_batch', None)
    if batch is not None:
        return np.asarray(batch(Q), dtype=float)
    return np.stack([np.asarray(model.connection(q), dtype=float) for q in Q])


def omegas(model: ShapeModel, Q: FloatArray, Qdot: FloatArray) -> FloatArray:
    """(N, 3) Omega = A(q) qdot (paper: Omega = (I^S)^-1 L^S), one centroidal pass per sample."""
    batch = getattr(model, 'omega_batch', None)
    if batch is not None:
        return np.asarray(batch(Q, Qdot), dtype=float)
    gt = getattr(model, 'gauge_terms', None)
    if gt is not None:
        return np.stack([np.asarray(gt(q, v).Omega, dtype=float) for q, v in zip(Q, Qdot)])
    return np.stack([np.asarray(model.connection(q), dtype=float) @ v for q, v in zip(Q, Qdot)])


def _full_velocity(path: ShapePath, V_allowed: FloatArray) -> FloatArray:
    V = np.zeros((V_allowed.shape[0], path.q0_full.shape[0]))
    V[:, path.idx] = V_allowed
    return V


def inertias(model: ShapeModel, Q: FloatArray) -> FloatArray:
    """(N, 3, 3) locked inertia I^S(q) at each row of Q."""
    return np.stack([np.asarray(model.locked_inertia(q), dtype=float) for q in Q])


def _product(E: FloatArray) -> FloatArray:
    H = np.eye(3)
    for Ei in E:
        H = H @ Ei
    return H


def holonomy_sigma(model: ShapeModel, path: ShapePath, N: int) -> FloatArray:
    """Base rotation after the whole path, L = 0: Magnus-4 in sigma with N steps."""
    h = 1.0 / N
    s0 = np.arange(N) * h
    s = np.concatenate([s0 + h * (0.5 - _GL), s0 + h * (0.5 + _GL)])
    w = -omegas(model, path.full(s), _full_velocity(path, path.allowed(s, 1)))
    w1, w2 = w[:N], w[N:]
    theta = 0.5 * h * (w1 + w2) + (np.sqrt(3.0) / 12.0) * h * h * np.cross(w1, w2)
    return _product(np.asarray(so3.exp(theta), dtype=float))


def holonomy_jacobian(
    model: ShapeModel, path: ShapePath, N: int, eps: float = 1e-6
) -> tuple[FloatArray, FloatArray]:
    """Midpoint holonomy H and dH as the body-frame vector H^-1 dH per coefficient.

    Returns ``(H, J)`` with J of shape (3, nb, nj): the derivative with respect to
    ``path.C[b, j]``.  The connection derivative dA/dq_j is a forward difference (the
    Jacobian steers a Newton iteration; the residual is computed with the 4th-order scheme).
    """
    h = 1.0 / N
    s = (np.arange(N) + 0.5) * h
    Q = path.full(s)
    qp = path.allowed(s, 1)  # (N, nj)
    idx = path.idx
    nj = len(idx)
    A = connections(model, Q)[:, :, idx]  # (N, 3, nj)
    Aq = np.einsum('iaj,ij->ia', A, qp)  # (N, 3)
    Vf = _full_velocity(path, qp)
    # every joint's perturbed samples in one batch (one call, the same values per row)
    Qe = np.repeat(Q[None], nj, axis=0)  # (nj, N, n)
    for j in range(nj):
        Qe[j, :, idx[j]] += eps
    Om = omegas(model, Qe.reshape(nj * N, -1), np.tile(Vf, (nj, 1))).reshape(nj, N, 3)
    G = np.ascontiguousarray(((Om - Aq[None]) / eps).transpose(1, 2, 0))  # (N, 3, nj)
    w = -h * Aq
    E = so3.exp(w)
    Jr = so3.right_jacobian(w)
    # suffix products S_i = E_{i+1} ... E_{N-1}
    S = np.empty((N, 3, 3))
    acc = np.eye(3)
    for i in range(N - 1, -1, -1):
        S[i] = acc
        acc = E[i] @ acc
    H = acc
    M = np.einsum('iba,ibc->iac', S, Jr)  # S_i^T J_r(w_i)
    B = path.basis.eval(s, 0)
    Bp = path.basis.eval(s, 1)
    MG = np.einsum('iab,ibj->iaj', M, G)
    MA = np.einsum('iab,ibj->iaj', M, A)
    J = -h * (np.einsum('iaj,ib->abj', MG, B) + np.einsum('iaj,ib->abj', MA, Bp))
    return H, J


def _dexp_inv_rkmk4(u: FloatArray, v: FloatArray) -> FloatArray:
    """dexp^-1_u(v) to the order RKMK4 needs: ``v + [u, v]/2 + [u, [u, v]]/12`` (the series of
    :func:`gauge_ros.gauge.so3.dexp_inv` cut after the Bernoulli term B2)."""
    c = np.cross(u, v)
    return v + 0.5 * c + np.cross(u, c) / 12.0


def attitude_in_time(
    model: ShapeModel, path: ShapePath, T: float, L: ArrayLike, N: int
) -> FloatArray:
    """R(T) for angular momentum L (inertial = start base frame): RKMK4 with N steps.

    omega(t, R) = (I^S)^-1 R^T L - A(q) qdot   (paper eq. R^-1 L = I^S (omega + Omega)).
    """
    Lv = np.asarray(L, dtype=float)
    h = T / N
    t = np.arange(2 * N + 1) * (h / 2)
    Q, V, _ = path.in_time(t, T)
    Om = omegas(model, Q, V)
    spinning = bool(np.any(Lv))
    Iinv = np.linalg.inv(inertias(model, Q)) if spinning else None

    def f(k: int, R: FloatArray) -> FloatArray:
        if Iinv is None:
            return -Om[k]
        return Iinv[k] @ (R.T @ Lv) - Om[k]

    R = np.eye(3)
    for n in range(N):
        k0, km, k1 = 2 * n, 2 * n + 1, 2 * n + 2
        k1v = h * f(k0, R)
        u = 0.5 * k1v
        k2v = h * _dexp_inv_rkmk4(u, f(km, R @ so3.exp(u)))
        u = 0.5 * k2v
        k3v = h * _dexp_inv_rkmk4(u, f(km, R @ so3.exp(u)))
        u = k3v
        k4v = h * _dexp_inv_rkmk4(u, f(k1, R @ so3.exp(u)))
        R = R @ so3.exp((k1v + 2 * k2v + 2 * k3v + k4v) / 6.0)
    return R


def predict(
    model: ShapeModel, path: ShapePath, T: float, L: ArrayLike | None = None, N: int = 600
) -> tuple[FloatArray, str]:
    """Reported prediction: (R_end, integrator name) along the final trajectory q(t), qdot(t).

    Uses the gauge core's high-order ``integrate_shape_path`` when it is importable; otherwise
    the RKMK4 integrator above on N steps.
    """
    Lv = None if L is None or not np.any(np.asarray(L, dtype=float)) else np.asarray(L, float)
    if _integrate_shape_path is not None:
        t = np.linspace(0.0, T, N + 1)
        Q, V, _ = path.in_time(t, T)
        kw: dict[str, Any] = {}
        if Lv is not None:
            kw = dict(inertia=model.locked_inertia, angular_momentum=Lv)
        kw['connection_batch'] = getattr(model, 'connection_batch', None)
        Rs = _integrate_shape_path(model.connection, t, Q, V, **kw)
        return np.asarray(Rs)[-1], 'gauge.attitude.integrate_shape_path'
    if Lv is None:
        Lv = np.zeros(3)
    return attitude_in_time(model, path, T, Lv, N), 'planning.holonomy.attitude_in_time (RKMK4)'


def base_rotations(
    model: ShapeModel, t: FloatArray, Q: FloatArray, V: FloatArray, L: ArrayLike
) -> FloatArray:
    """(N, 3, 3) base rotations R(t) along sampled q(t), qdot(t) with angular momentum L
    (inertial = start base frame): the gauge core's ``integrate_shape_path`` when importable,
    else RKMK4 on the samples (midpoints interpolated linearly)."""
    Lv = np.asarray(L, dtype=float)
    if _integrate_shape_path is not None:
        Rs = _integrate_shape_path(
            model.connection,
            t,
            Q,
            V,
            inertia=model.locked_inertia,
            angular_momentum=Lv,
            connection_batch=getattr(model, 'connection_batch', None),
        )
        return np.asarray(Rs, dtype=float)
    Om = omegas(model, Q, V)
    Iinv = np.linalg.inv(inertias(model, Q))
    out = np.empty((len(t), 3, 3))
    R = np.eye(3)
    out[0] = R
    for k in range(len(t) - 1):
        h = float(t[k + 1] - t[k])
        w0 = Iinv[k] @ (R.T @ Lv) - Om[k]
        w1 = Iinv[k + 1] @ (R.T @ Lv) - Om[k + 1]
        R = R @ so3.exp(0.5 * h * (w0 + w1))
        out[k + 1] = R
    return out
