"""Attitude from sampled shape motion: integrate dR/dt = R [omega]x on SO(3).

Paper eqs. (31) and (35): ``R^-1 L = I^S (omega + Omega)``, so
``omega = (I^S)^-1 R^T L - Omega`` and, for L = 0, ``omega = -Omega`` (the falling-cat
equation).  ``R`` maps reference-frame coordinates to inertial ones (eq. (1) x = R s).

Scheme: Runge-Kutta-Munthe-Kaas of order 4 (RKMK4) on SO(3) -- the classical RK4 tableau in
the exponential coordinates ``R = R_k exp([u]x)`` with the exact ``dexp^-1`` -- using the
body rate at the step's start, midpoint (twice) and end.  Mid-step values come from a
smooth interpolant of the samples:

* batch ``integrate_attitude``: cubic Hermite when ``Omega_dot`` is given, else a not-a-knot
  cubic spline through the samples (both O(h^4));
* ``integrate_shape_path``: q(t) and qdot(t) from a cubic Hermite interpolant of (q, qdot), or,
  with positions only, from a quintic interpolating spline; Omega = A(q) qdot is then
  evaluated exactly at every node and mid-step;
* streaming ``AttitudeIntegrator``: no lag; the mid-step value of the newest interval is the
  cubic (Lagrange) interpolant through the last four samples (O(h^4), fewer samples at start).

``method="euler"`` (Lie-Euler, R_{k+1} = R_k exp(h [omega_k]x)) is there only to show what a
first-order scheme costs (test_gauge_attitude).

Everything here except :func:`holonomy`, :func:`rkmk4_increment`, :func:`path_ordered_rotation`
and :func:`compose_increments` is the 3-D fast path; SO(D) in any D, L != 0 included, is
:mod:`.attitude_nd`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gauge_ros._typing import ArrayLike, FloatArray

from ..errors import BadInputError, DegenerateInertiaError
from . import lie, so3

#: body rate (pair vector) at R_k exp(hat u), as a function of the increment u
RateAt = Callable[[FloatArray], FloatArray]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

__all__ = [
    "AttitudeIntegrator",
    "integrate_attitude",
    "integrate_shape_path",
    "integrate_sampled",
    "holonomy",
    "rkmk4_increments",
    "rkmk4_increment",
    "compose_increments",
    "path_ordered_rotation",
]


# ----------------------------------------------------------------------------------- helpers
def _check_times(t: ArrayLike) -> FloatArray:
    t = np.asarray(t, dtype=float).reshape(-1)
    if t.size < 2:
        raise BadInputError("need at least two samples")
    if not np.all(np.isfinite(t)):
        raise BadInputError("sample times contain NaN/inf")
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise BadInputError(
            f"sample times must increase strictly (t[{i + 1}] = {t[i + 1]!r} <= t[{i}] = {t[i]!r})"
        )
    return t


def _finite(name: str, a: FloatArray) -> FloatArray:
    if not np.all(np.isfinite(a)):
        raise BadInputError(f"{name} contains NaN/inf")
    return a


def _spline(t: FloatArray, Y: FloatArray) -> Any:
    """C^2 cubic spline through samples Y (N, ...) at t: not-a-knot, natural for N <= 3."""
    from scipy.interpolate import CubicSpline  # noqa: PLC0415 - scipy.interpolate: ~0.6 s import; the live path never interpolates

    return CubicSpline(t, Y) if t.size > 3 else CubicSpline(t, Y, bc_type="natural")


def _dexp_inv_batch(u: FloatArray, v: FloatArray) -> FloatArray:
    """Right-trivialised dexp^-1 for rows of u, v (see so3.dexp_inv)."""
    c = so3.dexp_inv_coefficients(np.sum(u * u, axis=-1))
    uxv = np.cross(u, v)
    return v + 0.5 * uxv + c[..., None] * np.cross(u, uxv)


def rkmk4_increments(h: ArrayLike, w0: FloatArray, wm: FloatArray, w1: FloatArray) -> FloatArray:
    """RKMK4 exponential-coordinate increments u_k (R_{k+1} = R_k exp([u_k]x)) for a body rate
    that does not depend on R, given at step start, midpoint and end (rows)."""
    h = np.asarray(h, dtype=float)[..., None]
    k1 = h * w0
    k2 = h * _dexp_inv_batch(0.5 * k1, wm)
    k3 = h * _dexp_inv_batch(0.5 * k2, wm)
    k4 = h * _dexp_inv_batch(k3, w1)
    return (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0


def compose_increments(R0: ArrayLike, u: ArrayLike) -> FloatArray:
    """R_k (N+1, D, D) from R_0 (D, D) and exponential-coordinate increments u (N, P):
    ``R_{k+1} = R_k exp(hat u_k)`` -- the product of step exponentials that closes every
    RKMK4 integration (re-projected onto SO(D) every 64 steps against round-off).  D = 3:
    Rodrigues (:func:`so3.exp`), else :func:`lie.expm`."""
    R = np.array(R0, dtype=float)
    D = R.shape[-1]
    u = np.asarray(u, dtype=float).reshape(-1, lie.n_pairs(D))
    steps = so3.exp(u) if D == 3 else lie.expm(u, D)
    out = np.empty((u.shape[0] + 1, D, D))
    out[0] = R
    for k in range(u.shape[0]):
        R = _advance(R, steps[k], k)
        out[k + 1] = R
    return out


def _advance(R: FloatArray, step: FloatArray, k: int) -> FloatArray:
    """R_{k+1} = R_k step_k, re-projected onto SO(D) every 64th step k against round-off."""
    Rn: FloatArray = R @ step
    return lie.project(Rn) if k % 64 == 63 else Rn


def _rkmk4_coupled(
    t: FloatArray,
    R0: FloatArray,
    Om0: FloatArray,
    Omm: FloatArray,
    Om1: FloatArray,
    Iinv0: FloatArray,
    Iinvm: FloatArray,
    Iinv1: FloatArray,
    L0: FloatArray,
    Lm: FloatArray,
    L1: FloatArray,
) -> FloatArray:
    """RKMK4 with omega = Iinv R^T L - Omega (R-dependent); quaternion state, float arithmetic."""
    N = t.size
    q = tuple(float(x) for x in so3.quat_from_matrix(R0))
    qs = np.empty((N, 4))
    qs[0] = q
    tl = t.tolist()
    om0, omm, om1 = Om0.tolist(), Omm.tolist(), Om1.tolist()
    iv0, ivm, iv1 = Iinv0.tolist(), Iinvm.tolist(), Iinv1.tolist()
    l0, lm, l1 = L0.tolist(), Lm.tolist(), L1.tolist()

    def rate(
        qq: Sequence[float], Iv: Sequence[Sequence[float]], L: Sequence[float], Om: Sequence[float]
    ) -> Vec3:
        b = _mv(Iv, _qrot_T(qq, L))
        return (b[0] - Om[0], b[1] - Om[1], b[2] - Om[2])

    for k in range(N - 1):
        h = tl[k + 1] - tl[k]
        f = rate(q, iv0[k], l0[k], om0[k])
        k1 = (h * f[0], h * f[1], h * f[2])
        u = (0.5 * k1[0], 0.5 * k1[1], 0.5 * k1[2])
        f = _dexpinv_f(u, rate(_qmul(q, _qexp(u)), ivm[k], lm[k], omm[k]))
        k2 = (h * f[0], h * f[1], h * f[2])
        u = (0.5 * k2[0], 0.5 * k2[1], 0.5 * k2[2])
        f = _dexpinv_f(u, rate(_qmul(q, _qexp(u)), ivm[k], lm[k], omm[k]))
        k3 = (h * f[0], h * f[1], h * f[2])
        f = _dexpinv_f(k3, rate(_qmul(q, _qexp(k3)), iv1[k], l1[k], om1[k]))
        k4 = (h * f[0], h * f[1], h * f[2])
        du = (
            (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]) / 6.0,
            (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]) / 6.0,
            (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]) / 6.0,
        )
        qn = _qmul(q, _qexp(du))
        nrm = math.sqrt(qn[0] * qn[0] + qn[1] * qn[1] + qn[2] * qn[2] + qn[3] * qn[3])
        q = (qn[0] / nrm, qn[1] / nrm, qn[2] / nrm, qn[3] / nrm)
        qs[k + 1] = q
    return so3.matrix_from_quat(qs)


def _inv_inertia(I_in: ArrayLike, what: str = "locked_inertia") -> FloatArray:
    """(I^S)^-1 of a batch of pair-form inertias; DegenerateInertiaError unless positive."""
    I = np.asarray(I_in, dtype=float)
    _finite(what, I)
    ev = np.linalg.eigvalsh(0.5 * (I + np.swapaxes(I, -1, -2)))
    if np.any(ev[..., 0] <= 1e-12 * np.abs(ev[..., -1])):
        raise DegenerateInertiaError(
            f"{what} is singular or not positive definite at some sample "
            f"(smallest eigenvalue {ev[..., 0].min():.3g})"
        )
    return np.linalg.inv(I)


def _L_series(angular_momentum: ArrayLike, N: int) -> FloatArray:
    L = np.asarray(angular_momentum, dtype=float)
    if L.shape == (3,):
        return np.broadcast_to(L, (N, 3)).copy()
    if L.shape != (N, 3):
        raise BadInputError(f"angular_momentum must be (3,) or ({N}, 3), got {L.shape}")
    return _finite("angular_momentum", L.copy())


def _R0(R0: ArrayLike | None) -> FloatArray:
    if R0 is None:
        return np.eye(3)
    R = np.asarray(R0, dtype=float)
    if R.shape == (4,):
        return so3.matrix_from_quat(R)
    if R.shape != (3, 3):
        raise BadInputError(f"R0 must be a 3x3 matrix or a wxyz quaternion, got shape {R.shape}")
    return so3.project_to_so3(R)


# ------------------------------------------------------------------------------ batch forms
def integrate_attitude(
    t: ArrayLike,
    Omega: ArrayLike,
    locked_inertia: ArrayLike | None = None,
    angular_momentum: ArrayLike | None = None,
    R0: ArrayLike | None = None,
    Omega_dot: ArrayLike | None = None,
    method: str = "rk4",
) -> FloatArray:
    """Attitude R(t_k) (N, 3, 3) from samples of the gauge potential Omega(t_k) (N, 3).

    L = 0 (None or zero): omega = -Omega (eq. (35)); else omega = (I^S)^-1 R^T L - Omega
    (eq. (31)).  Mid-step values: cubic Hermite with ``Omega_dot``, else a not-a-knot cubic
    spline through the samples.

    Args:
        t: sample times (N,), s, strictly increasing.
        Omega: Omega at the samples (N, 3), reference frame.
        locked_inertia: I^S (N, 3, 3) or (3, 3); needed when L != 0.
        angular_momentum: inertial L, (3,) constant or (N, 3) samples (e.g. L0 + int tau dt).
        R0: attitude at t[0] (3x3 or wxyz quaternion; identity by default).
        Omega_dot: exact time derivative of Omega (N, 3), if known.
        method: "rk4" (RKMK4, default) or "euler" (first order, for comparison only).

    Returns:
        R (N, 3, 3), reference frame -> inertial.

    Raises:
        BadInputError: stamps not increasing, NaN/inf, wrong shapes, L != 0 without I^S.
        DegenerateInertiaError: I^S singular at a sample (L != 0).
    """
    from scipy.interpolate import CubicHermiteSpline  # noqa: PLC0415 - scipy.interpolate: ~0.6 s import; the live path never interpolates

    t = _check_times(t)
    N = t.size
    Om = _finite("Omega", np.asarray(Omega, dtype=float).reshape(N, 3))
    Rs = _R0(R0)
    use_L = angular_momentum is not None and np.any(np.asarray(angular_momentum) != 0)
    if use_L:
        if locked_inertia is None:
            raise BadInputError("angular_momentum != 0 needs locked_inertia samples")
        I = np.asarray(locked_inertia, dtype=float)
        if I.shape == (3, 3):
            I = np.broadcast_to(I, (N, 3, 3)).copy()
        if I.shape != (N, 3, 3):
            raise BadInputError(f"locked_inertia must be (N, 3, 3), got {I.shape}")
        L = _L_series(np.asarray(angular_momentum, dtype=float), N)
    if method == "euler":
        R = np.array(Rs)
        out = [R]
        for k in range(N - 1):
            w = -Om[k] if not use_L else np.linalg.solve(I[k], R.T @ L[k]) - Om[k]
            R = R @ so3.exp((t[k + 1] - t[k]) * w)
            out.append(R)
        return np.array(out)
    if method != "rk4":
        raise ValueError(f"unknown method {method!r} (rk4 or euler)")
    tm = 0.5 * (t[1:] + t[:-1])
    if Omega_dot is not None:
        spl = CubicHermiteSpline(
            t, Om, _finite("Omega_dot", np.asarray(Omega_dot, float).reshape(N, 3))
        )
    else:
        spl = _spline(t, Om)
    Omm = spl(tm)
    if not use_L:
        u = rkmk4_increments(np.diff(t), -Om[:-1], -Omm, -Om[1:])
        return compose_increments(Rs, u)
    Iinv = _inv_inertia(I)
    Iinvm = _inv_inertia(_spline(t, I.reshape(N, 9))(tm).reshape(-1, 3, 3))
    Lm = _spline(t, L)(tm)
    return _rkmk4_coupled(
        t, Rs, Om[:-1], Omm, Om[1:], Iinv[:-1], Iinvm, Iinv[1:], L[:-1], Lm, L[1:]
    )


class _Hermite:
    """Cubic Hermite interpolant of samples (N, ...) with their slopes at increasing t, or its
    derivative: scipy's ``CubicHermiteSpline(t, y, dydx)`` (and ``.derivative()``) evaluated
    with the same float operations, so the same bits, without importing scipy.interpolate
    (~0.3-0.6 s, most of the start-up of ``gauge-ros plan`` after numba).

    Coefficients per interval as scipy builds them (``c[0] s^3 + c[1] s^2 + c[2] s + c[3]``,
    ``s = x - t_i``), the derivative's as ``PPoly.derivative`` does (``c[:-1] * [3, 2, 1]``),
    and the sum in scipy's order (``_ppoly.evaluate``: ``0 + c[3] + c[2] s + c[1] s^2 + ...``,
    powers by repeated products); interval ``i`` with ``t_i <= x < t_{i+1}``, the last one
    closed, the end intervals extended outside (``extrapolate=True``).
    ``test_gauge_attitude`` checks the bits against scipy.
    """

    def __init__(self, t: FloatArray, c: FloatArray) -> None:
        self.t = t
        self.c = c

    @classmethod
    def through(cls, t: FloatArray, y: FloatArray, dydx: FloatArray) -> _Hermite:
        dxr = np.diff(t).reshape((-1,) + (1,) * (y.ndim - 1))
        slope = np.diff(y, axis=0) / dxr
        tt = (dydx[:-1] + dydx[1:] - 2 * slope) / dxr
        c = np.stack((tt / dxr, (slope - dydx[:-1]) / dxr - tt, dydx[:-1], y[:-1]))
        return cls(t, c)

    def derivative(self) -> _Hermite:
        """The derivative (a quadratic per interval)."""
        k = self.c.shape[0]
        factor = np.arange(k - 1, 0, -1, dtype=float)
        return _Hermite(self.t, self.c[:-1] * factor.reshape((-1,) + (1,) * (self.c.ndim - 1)))

    def __call__(self, x: ArrayLike) -> FloatArray:
        xa = np.asarray(x, dtype=float)
        x = xa.reshape(-1)
        i = np.clip(np.searchsorted(self.t, x, side="right") - 1, 0, self.t.size - 2)
        s = (x - self.t[i]).reshape((-1,) + (1,) * (self.c.ndim - 2))
        k = self.c.shape[0]
        res = 0.0 + self.c[k - 1][i]
        z = s
        for kp in range(1, k):
            res = res + self.c[k - 1 - kp][i] * z
            if kp < k - 1:
                z = z * s
        out: FloatArray = res.reshape(xa.shape + self.c.shape[2:])
        return out


def _shape_interpolant(t: FloatArray, q: FloatArray, qdot: FloatArray | None) -> tuple[Any, Any]:
    """(position, velocity) interpolants of sampled coordinates q (N, n): cubic Hermite with
    qdot (mid-step values O(h^4), value and slope), else an interpolating quintic spline."""
    if qdot is not None:
        spl = _Hermite.through(t, q, qdot)
        return spl, spl.derivative()
    from scipy.interpolate import make_interp_spline  # noqa: PLC0415 - scipy.interpolate: ~0.6 s import; only for positions without rates

    k = 5 if t.size >= 6 else (3 if t.size >= 4 else 1)
    bspl = make_interp_spline(t, q, k=k)
    return bspl, bspl.derivative()


def integrate_shape_path(
    connection: Callable[[FloatArray], ArrayLike],
    t: ArrayLike,
    q: ArrayLike,
    qdot: ArrayLike | None = None,
    inertia: Callable[[FloatArray], ArrayLike] | None = None,
    angular_momentum: ArrayLike | None = None,
    R0: ArrayLike | None = None,
    method: str = "rk4",
    connection_batch: Callable[[FloatArray], ArrayLike] | None = None,
) -> FloatArray:
    """Attitude (N, 3, 3) along sampled joint coordinates, Omega = A(q) qdot.

    Omega is evaluated exactly at every sample and mid-step, on a cubic Hermite interpolant of
    (q, qdot), or, with positions only, on a quintic interpolating spline; then RKMK4
    (:func:`integrate_sampled`).

    Args:
        connection: ``A(q) -> (3, n)``.
        t: sample times (N,), s, strictly increasing.
        q: joint coordinates (N, n).
        qdot: their rates (N, n), or None (positions only: the spline's derivative).
        inertia: ``I^S(q) -> (3, 3)``; needed when L != 0.
        angular_momentum: inertial L, (3,) or (N, 3); None or 0: L = 0 (eq. (35)).
        R0: attitude at t[0] (identity by default).
        method: "rk4" (default) or "euler" (first order, for comparison only).
        connection_batch: ``A`` at many rows, ``(N, n) -> (N, 3, n)``, equal to ``connection``
            row by row; used instead where given (fewer calls, the same result).

    Returns:
        R (N, 3, 3), reference frame -> inertial.
    """
    t = _check_times(t)
    N = t.size
    q = _finite("q", np.asarray(q, dtype=float).reshape(N, -1))
    qdv = None if qdot is None else _finite("qdot", np.asarray(qdot, dtype=float).reshape(q.shape))
    pos, vel = _shape_interpolant(t, q, qdv)
    qd = qdv if qdv is not None else vel(t)
    tm = 0.5 * (t[1:] + t[:-1])
    qm, qdm = pos(tm), vel(tm)

    def Om_of(qs: FloatArray, qds: FloatArray) -> FloatArray:
        if connection_batch is not None:
            As = np.asarray(connection_batch(qs), dtype=float)
            return np.array([A @ b for A, b in zip(As, qds)])
        return np.array([np.asarray(connection(a), dtype=float) @ b for a, b in zip(qs, qds)])

    Om = Om_of(q, qd)
    Omm = Om_of(qm, qdm)
    use_L = angular_momentum is not None and np.any(np.asarray(angular_momentum) != 0)
    if method == "euler":
        if use_L:
            if inertia is None:
                raise BadInputError("angular_momentum != 0 needs inertia(q)")
            I = np.array([inertia(a) for a in q])
            return integrate_attitude(t, Om, I, angular_momentum, R0, method="euler")
        return integrate_attitude(t, Om, R0=R0, method="euler")
    if not use_L:
        return integrate_sampled(t, Om, Omm, R0=R0)
    if inertia is None:
        raise BadInputError("angular_momentum != 0 needs inertia(q)")
    return integrate_sampled(
        t,
        Om,
        Omm,
        np.array([inertia(a) for a in q]),
        np.array([inertia(a) for a in qm]),
        angular_momentum,
        R0,
    )


def integrate_sampled(
    t: ArrayLike,
    Omega: ArrayLike,
    Omega_mid: ArrayLike,
    locked_inertia: ArrayLike | None = None,
    locked_inertia_mid: ArrayLike | None = None,
    angular_momentum: ArrayLike | None = None,
    R0: ArrayLike | None = None,
) -> FloatArray:
    """RKMK4 attitude (N, 3, 3) from values already known at the samples and the mid-steps.

    L = 0 (eq. (35)): omega = -Omega does not depend on R, so the increments are computed for all
    steps at once (:func:`rkmk4_increments`) and composed; else omega = (I^S)^-1 R^T L - Omega
    (eq. (31)), stepped in quaternions.

    Args:
        t: sample times (N,), s, strictly increasing.
        Omega: Omega at the samples (N, 3).
        Omega_mid: Omega at the mid-steps ``(t_k + t_{k+1}) / 2`` (N-1, 3).
        locked_inertia: I^S at the samples (N, 3, 3); needed when L != 0.
        locked_inertia_mid: I^S at the mid-steps (N-1, 3, 3); needed when L != 0.
        angular_momentum: inertial L, (3,) or (N, 3) (a series is interpolated to the mid-steps
            by a cubic spline); None or 0: L = 0.
        R0: attitude at t[0] (identity by default).

    Returns:
        R (N, 3, 3), reference frame -> inertial.
    """
    t = _check_times(t)
    N = t.size
    Om = _finite("Omega", np.asarray(Omega, dtype=float).reshape(N, 3))
    Omm = _finite("Omega_mid", np.asarray(Omega_mid, dtype=float).reshape(N - 1, 3))
    Rs = _R0(R0)
    if angular_momentum is None or not np.any(np.asarray(angular_momentum) != 0):
        return compose_increments(Rs, rkmk4_increments(np.diff(t), -Om[:-1], -Omm, -Om[1:]))
    if locked_inertia is None or locked_inertia_mid is None:
        raise BadInputError("angular_momentum != 0 needs locked_inertia and locked_inertia_mid")
    Iinv = _inv_inertia(np.asarray(locked_inertia, dtype=float).reshape(N, 3, 3))
    Iinvm = _inv_inertia(np.asarray(locked_inertia_mid, dtype=float).reshape(N - 1, 3, 3))
    L = _L_series(angular_momentum, N)
    if np.asarray(angular_momentum).shape == (3,):
        Lm = L[:-1]
    else:
        Lm = _spline(t, L)(0.5 * (t[1:] + t[:-1]))
    return _rkmk4_coupled(
        t, Rs, Om[:-1], Omm, Om[1:], Iinv[:-1], Iinvm, Iinv[1:], L[:-1], Lm, L[1:]
    )


# ------------------------------------------------------------------------------ any-D loops
def rkmk4_increment(h: float, f0: RateAt, fm: RateAt, f1: RateAt, D: int) -> FloatArray:
    """One RKMK4 step on SO(D) in exponential coordinates (pair vectors):
    ``R_{k+1} = R_k exp(hat u)`` with ``u = (k1 + 2 k2 + 2 k3 + k4) / 6``,
    ``k1 = h f0(0)``, ``k2 = h dexp^-1_{k1/2} fm(k1/2)``, ``k3 = h dexp^-1_{k2/2} fm(k2/2)``,
    ``k4 = h dexp^-1_{k3} f1(k3)``; ``f(u)`` is the body rate omega at ``R_k exp(hat u)`` at the
    step's start (f0), midpoint (fm) and end (f1) -- constant functions when omega does not depend
    on R (L = 0, eq. (35)), ``(I^S)^-1 R^-1 L R^-T - Omega`` otherwise (eq. (31)).
    ``dexp^-1`` is :func:`lie.dexp_inv` (series to the fourth bracket)."""
    P = lie.n_pairs(D)
    k1 = h * np.asarray(f0(np.zeros(P)), dtype=float)
    k2 = h * lie.dexp_inv(0.5 * k1, fm(0.5 * k1), D)
    k3 = h * lie.dexp_inv(0.5 * k2, fm(0.5 * k2), D)
    k4 = h * lie.dexp_inv(k3, f1(k3), D)
    out: FloatArray = (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
    return out


def _constant(w: FloatArray) -> RateAt:
    return lambda u: w


def _increments(
    h: FloatArray, w0: FloatArray, wm: FloatArray, w1: FloatArray, D: int
) -> FloatArray:
    """RKMK4 increments u_k (N, P) for body rates that do not depend on R (any D; D = 3: the
    vectorised closed-form :func:`rkmk4_increments`)."""
    if D == 3:
        return rkmk4_increments(h, w0, wm, w1)
    return np.array(
        [
            rkmk4_increment(float(h[k]), _constant(w0[k]), _constant(wm[k]), _constant(w1[k]), D)
            for k in range(len(h))
        ]
    ).reshape(-1, lie.n_pairs(D))


def path_ordered_rotation(
    h: ArrayLike, w0: ArrayLike, wm: ArrayLike, w1: ArrayLike, D: int
) -> FloatArray:
    """prod_k exp(hat u_k) in SO(D) with RKMK4 increments from body rates (pair vectors) that do
    not depend on R, given at the steps' starts, midpoints and ends."""
    u = _increments(
        np.asarray(h, dtype=float).reshape(-1),
        np.asarray(w0, dtype=float),
        np.asarray(wm, dtype=float),
        np.asarray(w1, dtype=float),
        D,
    )
    return compose_increments(np.eye(D), u)[-1]


#: step of the finite differences of ``loop`` in :func:`holonomy`
_LOOP_FD_STEP = 1e-4


def _loop_derivative(
    loop: Callable[[float], ArrayLike], x: float, lo: float | None, hi: float | None
) -> FloatArray:
    """dq/dtau of ``loop`` at x by 4th-order differences with step 1e-4: central, or, with a
    piece [lo, hi] given, one-sided where a central stencil would leave the piece."""
    h = _LOOP_FD_STEP

    def f(y: float) -> FloatArray:
        return np.asarray(loop(y), dtype=float)

    if lo is not None and x - 2 * h < lo:  # forward
        return (
            -25 * f(x) + 48 * f(x + h) - 36 * f(x + 2 * h) + 16 * f(x + 3 * h) - 3 * f(x + 4 * h)
        ) / (12 * h)
    if hi is not None and x + 2 * h > hi:  # backward
        return (
            25 * f(x) - 48 * f(x - h) + 36 * f(x - 2 * h) - 16 * f(x - 3 * h) + 3 * f(x - 4 * h)
        ) / (12 * h)
    return (-f(x + 2 * h) + 8 * f(x + h) - 8 * f(x - h) + f(x - 2 * h)) / (12 * h)


def holonomy(
    connection: Callable[[FloatArray], ArrayLike],
    loop: Callable[[float], ArrayLike],
    n: int = 2000,
    dloop: Callable[[float], ArrayLike] | None = None,
    corners: Sequence[float] = (),
) -> FloatArray:
    """Net rotation H = R(0)^-1 R(1) (D x D) of a closed shape loop at zero angular momentum.

    omega = -A(q) dq/dtau (eq. (35)), RKMK4 with n uniform steps in tau in [0, 1]: H is the Wilson
    loop of the gauge potential Omega dt.  In 3D, H = exp([-area F]x) + O(eps^3) for a small
    counter-clockwise loop (C4).

    A corner (the loop continuous but not C^1, e.g. a polygon's vertex traversed at constant
    speed) costs one uniform grid its order: the rate jumps inside a step (or, on a node, a
    central difference averages the two sides), an O(1) error over one step, i.e. H is only
    O(1/n) accurate.  With ``corners`` the loop is split there (tau = 0 and 1 always bound a
    piece); each piece gets its own uniform grid (n steps shared in proportion to its length, at
    least one), dq/dtau is taken from inside the piece (one-sided differences near its ends;
    ``dloop`` is evaluated a relative 1e-12 inside them), and H is the ordered product of the
    pieces: O(n^-4) again.

    Args:
        connection: ``A(q) -> (P, n)`` (P = 3 for 3D, 1 for planar, D(D-1)/2 in general).
        loop: ``tau -> q`` (n,), closed: loop(0) = loop(1).
        n: number of RKMK4 steps (>= 1).
        dloop: ``tau -> dq/dtau`` if known, else 4th-order differences of ``loop``.
        corners: the tau values in [0, 1] where the loop is not C^1.

    Returns:
        H (D, D).

    Raises:
        BadInputError: n < 1 or a corner outside [0, 1].
    """
    cuts = sorted({0.0, 1.0, *(float(c) for c in corners)})
    if cuts[0] < 0.0 or cuts[-1] > 1.0 or not all(np.isfinite(cuts)):
        raise BadInputError(f"holonomy: corners must lie in [0, 1], got {list(corners)}")
    split = len(corners) > 0
    n = int(n)
    if n < 1:
        raise BadInputError(f"holonomy: n must be >= 1, got {n}")

    def w(x: float, lo: float, hi: float) -> FloatArray:
        q = np.asarray(loop(x), dtype=float)
        if dloop is None:
            dq = _loop_derivative(loop, x, lo if split else None, hi if split else None)
        else:
            inside = min(max(x, lo + 1e-12 * (hi - lo)), hi - 1e-12 * (hi - lo)) if split else x
            dq = np.asarray(dloop(inside), dtype=float)
        A = np.asarray(connection(q), dtype=float)
        return -(A @ dq)

    us = []
    D = 0
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        steps = max(1, int(round(n * (hi - lo))))
        tau = np.linspace(lo, hi, steps + 1)
        tm = 0.5 * (tau[1:] + tau[:-1])
        wn = np.array([w(x, lo, hi) for x in tau])
        wm = np.array([w(x, lo, hi) for x in tm])
        D = lie.dimension_from_pairs(wn.shape[1])
        us.append(_increments(np.diff(tau), wn[:-1], wm, wn[1:], D))
    return compose_increments(np.eye(D), np.concatenate(us))[-1]


# ------------------------------------------------------------------------------- streaming
def _cross(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dexpinv_f(u: Sequence[float], v: Sequence[float]) -> Vec3:
    th2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    if th2 < 1e-8:
        c = 1.0 / 12.0 + th2 / 720.0
    else:
        th = math.sqrt(th2)
        c = (1.0 - 0.5 * th / math.tan(0.5 * th)) / th2
    a = _cross(u, v)
    b = _cross(u, a)
    return (
        v[0] + 0.5 * a[0] + c * b[0],
        v[1] + 0.5 * a[1] + c * b[1],
        v[2] + 0.5 * a[2] + c * b[2],
    )


def _qexp(u: Sequence[float]) -> Quat:
    """Unit quaternion (w, x, y, z) of exp([u]x)."""
    th2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    if th2 < 1e-8:
        c = 0.5 - th2 / 48.0
        w = 1.0 - th2 / 8.0 + th2 * th2 / 384.0
    else:
        th = math.sqrt(th2)
        c = math.sin(0.5 * th) / th
        w = math.cos(0.5 * th)
    return (w, c * u[0], c * u[1], c * u[2])


def _qmul(p: Sequence[float], q: Sequence[float]) -> Quat:
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def _qrot_T(q: Sequence[float], v: Sequence[float]) -> Vec3:
    """R(q)^T v."""
    w, x, y, z = q
    # rotate by the conjugate: v + 2 r x (r x v + w' v) with r = -(x,y,z), w' = w
    rx, ry, rz = -x, -y, -z
    tx = 2.0 * (ry * v[2] - rz * v[1])
    ty = 2.0 * (rz * v[0] - rx * v[2])
    tz = 2.0 * (rx * v[1] - ry * v[0])
    return (
        v[0] + w * tx + (ry * tz - rz * ty),
        v[1] + w * ty + (rz * tx - rx * tz),
        v[2] + w * tz + (rx * ty - ry * tx),
    )


def _inv3(I: Sequence[Sequence[float]]) -> Mat3:
    a, b, c = I[0]
    d, e, f = I[1]
    g, h, i = I[2]
    A = e * i - f * h
    B = -(d * i - f * g)
    C = d * h - e * g
    det = a * A + b * B + c * C
    if not det > 0.0:
        raise DegenerateInertiaError(
            f"locked inertia is singular or not positive definite (det {det:.3g})"
        )
    r = 1.0 / det
    return (
        (A * r, -(b * i - c * h) * r, (b * f - c * e) * r),
        (B * r, (a * i - c * g) * r, -(a * f - c * d) * r),
        (C * r, -(a * h - b * g) * r, (a * e - b * d) * r),
    )


def _mv(M: Sequence[Sequence[float]], v: Sequence[float]) -> Vec3:
    return (
        M[0][0] * v[0] + M[0][1] * v[1] + M[0][2] * v[2],
        M[1][0] * v[0] + M[1][1] * v[1] + M[1][2] * v[2],
        M[2][0] * v[0] + M[2][1] * v[1] + M[2][2] * v[2],
    )


class AttitudeIntegrator:
    """Streaming attitude integrator (sample by sample, no lag), for live use at 0.5-1 kHz.

    ``push(t, Omega, locked_inertia=None) -> R``: Omega (3,) and I^S (3, 3) in the reference
    frame at sample time t (float s).  Each push advances R from the previous sample time to t
    with one RKMK4 step (see module docstring); the mid-step Omega (and I^S) is the cubic
    through the last four samples (O(h^4); quadratic/linear for the first two steps).
    The first push only sets the time (R stays R0).  A stamp equal to the previous one is
    ignored; an earlier stamp or NaN raises BadInputError and leaves the state untouched.

    With L != 0 (``angular_momentum`` or :meth:`set_angular_momentum`), omega =
    (I^S)^-1 R^T L - Omega (eq. (31)) and every push needs ``locked_inertia``.
    """

    def __init__(
        self, R0: ArrayLike | None = None, angular_momentum: ArrayLike | None = None
    ) -> None:
        self._L: Vec3 = (0.0, 0.0, 0.0)
        self.reset(R0)
        if angular_momentum is not None:
            self.set_angular_momentum(angular_momentum)

    # state -------------------------------------------------------------------------------
    def reset(self, R0: ArrayLike | None = None) -> None:
        """Forget the sample history; attitude back to R0 (identity by default).  L is kept."""
        q = so3.quat_from_matrix(_R0(R0))
        self._q: Quat = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
        self._hist: list[tuple[float, Vec3, Any]] = []  # (t, Omega, I rows or None)
        self._omega: Vec3 = (0.0, 0.0, 0.0)
        self._t: float | None = None
        self._n = 0
        self._Iinv_prev: Mat3 | None = None

    def set_angular_momentum(self, L_inertial: ArrayLike) -> None:
        """Set the inertial angular momentum L (conserved without torque)."""
        L = np.asarray(L_inertial, dtype=float).reshape(3)
        _finite("angular momentum", L)
        self._L = (float(L[0]), float(L[1]), float(L[2]))

    def set_angular_momentum_from_body_rate(
        self, omega_measured: ArrayLike, locked_inertia: ArrayLike, Omega: ArrayLike
    ) -> FloatArray:
        """IMU: L = R I^S (omega + Omega) with the measured body angular velocity (reference
        frame axes), the current I^S and Omega (eq. (31)).  Returns L."""
        w = _finite("omega_measured", np.asarray(omega_measured, dtype=float).reshape(3))
        I = _finite("locked_inertia", np.asarray(locked_inertia, dtype=float).reshape(3, 3))
        Om = _finite("Omega", np.asarray(Omega, dtype=float).reshape(3))
        L = self.R @ (I @ (w + Om))
        self.set_angular_momentum(L)
        return L

    @property
    def angular_momentum(self) -> FloatArray:
        """Inertial angular momentum L (3,)."""
        return np.array(self._L)

    @property
    def R(self) -> FloatArray:
        """Attitude R (3x3): reference-frame coordinates -> inertial ones (eq. (1))."""
        w, x, y, z = self._q
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )

    @property
    def quaternion(self) -> FloatArray:
        """Attitude as (w, x, y, z)."""
        q = np.array(self._q)
        return q if q[0] >= 0 else -q

    @property
    def omega(self) -> FloatArray:
        """Body angular velocity at the latest sample (reference-frame axes, rad/s)."""
        return np.array(self._omega)

    @property
    def t(self) -> float | None:
        """Time (s) of the latest sample; None before the first."""
        return self._t

    @property
    def n_samples(self) -> int:
        """Samples pushed since the last reset (repeated stamps not counted)."""
        return self._n

    # stepping ----------------------------------------------------------------------------
    def _rate(self, q: Sequence[float], Om: Sequence[float], Iinv: Mat3 | None) -> Vec3:
        if Iinv is None:
            return (-Om[0], -Om[1], -Om[2])
        b = _mv(Iinv, _qrot_T(q, self._L))
        return (b[0] - Om[0], b[1] - Om[1], b[2] - Om[2])

    def push(
        self, t: float, Omega: ArrayLike, locked_inertia: ArrayLike | None = None
    ) -> FloatArray:
        """Advance to sample time t with Omega (3,) and, when L != 0, I^S (3, 3); returns R."""
        t, Om, I = self._inputs(t, Omega, locked_inertia)
        if self._t is not None:
            if t == self._t:
                return self.R
            if t < self._t:
                raise BadInputError(
                    f"AttitudeIntegrator.push: time went backwards ({t!r} < {self._t!r})"
                )
        use_L = I is not None and self._L != (0.0, 0.0, 0.0)
        Iinv1 = _inv3(I) if use_L else None
        hist = self._hist
        hist.append((t, Om, I))
        if len(hist) > 4:
            del hist[0]
        self._n += 1
        if self._t is None:
            self._t = t
            self._omega = self._rate(self._q, Om, Iinv1)
            self._Iinv_prev = Iinv1
            return self.R
        t0 = self._t
        h = t - t0
        wts, Omm = _lagrange_midpoint(hist, t0 + 0.5 * h)
        Iprev, Iinvm = self._mid_inverses(wts, I) if use_L else (None, None)
        self._q = self._rkmk4_step(h, hist[-2][1], Omm, Om, Iprev, Iinvm, Iinv1)
        self._t = t
        self._Iinv_prev = Iinv1
        self._omega = self._rate(self._q, Om, Iinv1)
        return self.R

    def _inputs(
        self, t: float, Omega: ArrayLike, locked_inertia: ArrayLike | None
    ) -> tuple[float, Vec3, Any]:
        """:meth:`push`'s checked inputs: (t, Omega, I^S rows or None); I^S is required
        while L != 0.  BadInputError (state untouched) on a bad shape or NaN/inf."""
        t = float(t)
        Oml: Any = Omega.tolist() if isinstance(Omega, np.ndarray) else Omega
        if len(Oml) != 3:
            raise BadInputError(
                f"AttitudeIntegrator.push: Omega must have 3 components, got {len(Oml)}"
            )
        Om: Vec3 = (float(Oml[0]), float(Oml[1]), float(Oml[2]))
        if not (math.isfinite(t) and math.isfinite(Om[0] + Om[1] + Om[2])):
            raise BadInputError("AttitudeIntegrator.push: NaN/inf in t or Omega")
        if locked_inertia is None:
            if self._L != (0.0, 0.0, 0.0):
                raise BadInputError(
                    "AttitudeIntegrator.push: angular momentum is set, locked_inertia is required"
                )
            return t, Om, None
        Ia = (
            locked_inertia
            if isinstance(locked_inertia, np.ndarray)
            else np.asarray(locked_inertia, dtype=float)
        )
        if Ia.shape != (3, 3):
            raise BadInputError(
                f"AttitudeIntegrator.push: locked_inertia must be 3x3, got {Ia.shape}"
            )
        I: Any = Ia.tolist()
        if not math.isfinite(sum(I[0]) + sum(I[1]) + sum(I[2])):
            raise BadInputError("AttitudeIntegrator.push: NaN/inf in locked_inertia")
        return t, Om, I

    def _mid_inverses(self, wts: list[float], I: Any) -> tuple[Mat3, Mat3]:
        """L != 0: ((I^S)^-1 at the step's start, at its midpoint): the start's from the
        previous push, the midpoint's from the Lagrange weights ``wts`` of the stored samples
        (the mean of the two newest where a stored sample has no I^S)."""
        hist = self._hist
        Iprev = self._Iinv_prev
        if Iprev is None:
            if hist[-2][2] is None:
                raise BadInputError("locked_inertia required for every sample while L != 0")
            Iprev = _inv3(hist[-2][2])
        if any(s[2] is None for s in hist):
            Im = hist[-2][2] if hist[-2][2] is not None else I
            Im = tuple(tuple(0.5 * (Im[r][c] + I[r][c]) for c in range(3)) for r in range(3))
        else:
            Im = tuple(
                tuple(sum(wts[i] * hist[i][2][r][c] for i in range(len(hist))) for c in range(3))
                for r in range(3)
            )
        return Iprev, _inv3(Im)

    def _rkmk4_step(
        self,
        h: float,
        Om0: Sequence[float],
        Omm: Sequence[float],
        Om1: Sequence[float],
        Iprev: Mat3 | None,
        Iinvm: Mat3 | None,
        Iinv1: Mat3 | None,
    ) -> Quat:
        """The attitude quaternion after one RKMK4 step of length h from the current one, with
        Omega (and (I^S)^-1 where L != 0) at the step's start, midpoint and end."""
        q = self._q
        f0 = self._rate(q, Om0, Iprev)
        k1 = (h * f0[0], h * f0[1], h * f0[2])
        u = (0.5 * k1[0], 0.5 * k1[1], 0.5 * k1[2])
        f = _dexpinv_f(u, self._rate(_qmul(q, _qexp(u)), Omm, Iinvm))
        k2 = (h * f[0], h * f[1], h * f[2])
        u = (0.5 * k2[0], 0.5 * k2[1], 0.5 * k2[2])
        f = _dexpinv_f(u, self._rate(_qmul(q, _qexp(u)), Omm, Iinvm))
        k3 = (h * f[0], h * f[1], h * f[2])
        f = _dexpinv_f(k3, self._rate(_qmul(q, _qexp(k3)), Om1, Iinv1))
        k4 = (h * f[0], h * f[1], h * f[2])
        du = tuple((k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c]) / 6.0 for c in range(3))
        qn = _qmul(q, _qexp(du))
        nrm = math.sqrt(qn[0] ** 2 + qn[1] ** 2 + qn[2] ** 2 + qn[3] ** 2)
        return (qn[0] / nrm, qn[1] / nrm, qn[2] / nrm, qn[3] / nrm)


def _lagrange_midpoint(
    hist: Sequence[tuple[float, Vec3, Any]], tm: float
) -> tuple[list[float], list[float]]:
    """(Lagrange weights at ``tm`` through the stored samples' times (<= 4), Omega there)."""
    ts = [s[0] for s in hist]
    wts = []
    for i, ti in enumerate(ts):
        w = 1.0
        for j, tj in enumerate(ts):
            if j != i:
                w *= (tm - tj) / (ti - tj)
        wts.append(w)
    Omm = [0.0, 0.0, 0.0]
    for i, smp in enumerate(hist):
        wi, o = wts[i], smp[1]
        Omm[0] += wi * o[0]
        Omm[1] += wi * o[1]
        Omm[2] += wi * o[2]
    return wts, Omm
