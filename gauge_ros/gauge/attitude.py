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
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import BadInputError, DegenerateInertiaError
from . import lie, so3

__all__ = [
    "AttitudeIntegrator",
    "integrate_attitude",
    "integrate_shape_path",
    "integrate_sampled",
    "holonomy",
    "rkmk4_increments",
    "compose_increments",
    "path_ordered_rotation",
]


# ----------------------------------------------------------------------------------- helpers
def _check_times(t):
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


def _finite(name, a):
    if not np.all(np.isfinite(a)):
        raise BadInputError(f"{name} contains NaN/inf")
    return a


def _dexp_inv_batch(u, v):
    """Right-trivialised dexp^-1 for rows of u, v (see so3.dexp_inv)."""
    th2 = np.sum(u * u, axis=-1)
    small = th2 < 1e-8
    th = np.sqrt(np.where(small, 1.0, th2))
    c = np.where(
        small,
        1.0 / 12.0 + th2 / 720.0,
        (1.0 - 0.5 * th / np.tan(0.5 * np.where(small, 1.0, th))) / np.where(small, 1.0, th2),
    )
    uxv = np.cross(u, v)
    return v + 0.5 * uxv + c[..., None] * np.cross(u, uxv)


def rkmk4_increments(h, w0, wm, w1):
    """RKMK4 exponential-coordinate increments u_k (R_{k+1} = R_k exp([u_k]x)) for a body rate
    that does not depend on R, given at step start, midpoint and end (rows)."""
    h = np.asarray(h, dtype=float)[..., None]
    k1 = h * w0
    k2 = h * _dexp_inv_batch(0.5 * k1, wm)
    k3 = h * _dexp_inv_batch(0.5 * k2, wm)
    k4 = h * _dexp_inv_batch(k3, w1)
    return (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0


def compose_increments(R0, u):
    """R_k (N+1, 3, 3) from R_0 and exponential-coordinate increments u (N, 3):
    ``R_{k+1} = R_k exp([u_k]x)`` -- the product of step exponentials that closes every
    RKMK4 integration at L = 0 (re-projected onto SO(3) every 64 steps against round-off)."""
    u = np.asarray(u, dtype=float).reshape(-1, 3)
    steps = so3.exp(u)
    out = np.empty((u.shape[0] + 1, 3, 3))
    R = np.array(R0, dtype=float)
    out[0] = R
    for k in range(u.shape[0]):
        R = R @ steps[k]
        if k % 64 == 63:
            R = so3.project_to_so3(R)
        out[k + 1] = R
    return out


def _rkmk4_coupled(t, R0, Om0, Omm, Om1, Iinv0, Iinvm, Iinv1, L0, Lm, L1):
    """RKMK4 with omega = Iinv R^T L - Omega (R-dependent); quaternion state, float arithmetic."""
    N = t.size
    q = tuple(float(x) for x in so3.quat_from_matrix(R0))
    qs = np.empty((N, 4))
    qs[0] = q
    tl = t.tolist()
    Om0, Omm, Om1 = Om0.tolist(), Omm.tolist(), Om1.tolist()
    Iinv0, Iinvm, Iinv1 = Iinv0.tolist(), Iinvm.tolist(), Iinv1.tolist()
    L0, Lm, L1 = L0.tolist(), Lm.tolist(), L1.tolist()

    def rate(qq, Iv, L, Om):
        b = _mv(Iv, _qrot_T(qq, L))
        return (b[0] - Om[0], b[1] - Om[1], b[2] - Om[2])

    for k in range(N - 1):
        h = tl[k + 1] - tl[k]
        f = rate(q, Iinv0[k], L0[k], Om0[k])
        k1 = (h * f[0], h * f[1], h * f[2])
        u = (0.5 * k1[0], 0.5 * k1[1], 0.5 * k1[2])
        f = _dexpinv_f(u, rate(_qmul(q, _qexp(u)), Iinvm[k], Lm[k], Omm[k]))
        k2 = (h * f[0], h * f[1], h * f[2])
        u = (0.5 * k2[0], 0.5 * k2[1], 0.5 * k2[2])
        f = _dexpinv_f(u, rate(_qmul(q, _qexp(u)), Iinvm[k], Lm[k], Omm[k]))
        k3 = (h * f[0], h * f[1], h * f[2])
        f = _dexpinv_f(k3, rate(_qmul(q, _qexp(k3)), Iinv1[k], L1[k], Om1[k]))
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


def _inv_inertia(I, what="locked_inertia"):
    I = np.asarray(I, dtype=float)
    _finite(what, I)
    ev = np.linalg.eigvalsh(0.5 * (I + np.swapaxes(I, -1, -2)))
    if np.any(ev[..., 0] <= 1e-12 * np.abs(ev[..., -1])):
        raise DegenerateInertiaError(
            f"{what} is singular or not positive definite at some sample "
            f"(smallest eigenvalue {ev[..., 0].min():.3g})"
        )
    return np.linalg.inv(I)


def _L_series(angular_momentum, N):
    L = np.asarray(angular_momentum, dtype=float)
    if L.shape == (3,):
        return np.broadcast_to(L, (N, 3)).copy()
    if L.shape != (N, 3):
        raise BadInputError(f"angular_momentum must be (3,) or ({N}, 3), got {L.shape}")
    return _finite("angular_momentum", L.copy())


def _R0(R0):
    if R0 is None:
        return np.eye(3)
    R0 = np.asarray(R0, dtype=float)
    if R0.shape == (4,):
        return so3.matrix_from_quat(R0)
    if R0.shape != (3, 3):
        raise BadInputError(f"R0 must be a 3x3 matrix or a wxyz quaternion, got shape {R0.shape}")
    return so3.project_to_so3(R0)


# ------------------------------------------------------------------------------ batch forms
def integrate_attitude(
    t, Omega, locked_inertia=None, angular_momentum=None, R0=None, Omega_dot=None, method="rk4"
):
    """Attitude R(t_k) (N, 3, 3) from samples of the gauge potential Omega(t_k) (N, 3).

    ``angular_momentum``: inertial L, (3,) constant or (N, 3) samples (e.g. L0 + int tau dt);
    None or zero means L = 0 (omega = -Omega, eq. (35)).  ``locked_inertia`` (N, 3, 3) is
    needed when L != 0 (omega = (I^S)^-1 R^T L - Omega, eq. (31)).  ``Omega_dot`` (N, 3):
    exact time derivative if known (cubic Hermite), else a not-a-knot cubic spline.
    ``method``: "rk4" (RKMK4, default) or "euler" (first order, for comparison only).
    """
    from scipy.interpolate import CubicHermiteSpline, CubicSpline

    t = _check_times(t)
    N = t.size
    Om = _finite("Omega", np.asarray(Omega, dtype=float).reshape(N, 3))
    R0 = _R0(R0)
    use_L = angular_momentum is not None and np.any(np.asarray(angular_momentum) != 0)
    if use_L:
        if locked_inertia is None:
            raise BadInputError("angular_momentum != 0 needs locked_inertia samples")
        I = np.asarray(locked_inertia, dtype=float)
        if I.shape == (3, 3):
            I = np.broadcast_to(I, (N, 3, 3)).copy()
        if I.shape != (N, 3, 3):
            raise BadInputError(f"locked_inertia must be (N, 3, 3), got {I.shape}")
        L = _L_series(angular_momentum, N)
    if method == "euler":
        R = np.array(R0)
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
        spl = CubicSpline(t, Om) if N > 3 else CubicSpline(t, Om, bc_type="natural")
    Omm = spl(tm)
    if not use_L:
        u = rkmk4_increments(np.diff(t), -Om[:-1], -Omm, -Om[1:])
        return compose_increments(R0, u)
    Iinv = _inv_inertia(I)
    Ispl = (
        CubicSpline(t, I.reshape(N, 9))
        if N > 3
        else CubicSpline(t, I.reshape(N, 9), bc_type="natural")
    )
    Iinvm = _inv_inertia(Ispl(tm).reshape(-1, 3, 3))
    Lm = (CubicSpline(t, L) if N > 3 else CubicSpline(t, L, bc_type="natural"))(tm)
    return _rkmk4_coupled(
        t, R0, Om[:-1], Omm, Om[1:], Iinv[:-1], Iinvm, Iinv[1:], L[:-1], Lm, L[1:]
    )


def _shape_interpolant(t, q, qdot):
    from scipy.interpolate import CubicHermiteSpline, make_interp_spline

    if qdot is not None:
        spl = CubicHermiteSpline(t, q, qdot)
        return spl, spl.derivative()
    k = 5 if t.size >= 6 else (3 if t.size >= 4 else 1)
    spl = make_interp_spline(t, q, k=k)
    return spl, spl.derivative()


def integrate_shape_path(
    connection, t, q, qdot=None, inertia=None, angular_momentum=None, R0=None, method="rk4"
):
    """Attitude (N, 3, 3) along sampled joint coordinates q (N, n), with ``connection(q) -> (3, n)``
    (Omega = A(q) qdot).  ``qdot`` (N, n) or None (positions only: quintic spline derivative).
    With L != 0 pass ``inertia(q) -> (3, 3)`` and ``angular_momentum`` ((3,) or (N, 3))."""
    t = _check_times(t)
    N = t.size
    q = _finite("q", np.asarray(q, dtype=float).reshape(N, -1))
    if qdot is not None:
        qdot = _finite("qdot", np.asarray(qdot, dtype=float).reshape(q.shape))
    pos, vel = _shape_interpolant(t, q, qdot)
    qd = qdot if qdot is not None else vel(t)
    tm = 0.5 * (t[1:] + t[:-1])
    qm, qdm = pos(tm), vel(tm)

    def Om_of(qs, qds):
        return np.array([np.asarray(connection(a), dtype=float) @ b for a, b in zip(qs, qds)])

    Om = Om_of(q, qd)
    Omm = Om_of(qm, qdm)
    use_L = angular_momentum is not None and np.any(np.asarray(angular_momentum) != 0)
    if method == "euler":
        if use_L:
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
    t,
    Omega,
    Omega_mid,
    locked_inertia=None,
    locked_inertia_mid=None,
    angular_momentum=None,
    R0=None,
):
    """RKMK4 attitude (N, 3, 3) from values already known at the samples and the mid-steps.

    ``Omega`` (N, 3) at the sample times t (N,), ``Omega_mid`` (N-1, 3) at
    ``(t_k + t_{k+1}) / 2``; with L != 0 (eq. (31), omega = (I^S)^-1 R^T L - Omega) also
    ``locked_inertia`` (N, 3, 3) and ``locked_inertia_mid`` (N-1, 3, 3) and the inertial
    ``angular_momentum`` ((3,) or (N, 3): a series is interpolated to the mid-steps by a cubic
    spline).  L = 0 (eq. (35)): omega = -Omega does not depend on R, so the increments are
    computed for all steps at once (:func:`rkmk4_increments`) and composed.
    """
    t = _check_times(t)
    N = t.size
    Om = _finite("Omega", np.asarray(Omega, dtype=float).reshape(N, 3))
    Omm = _finite("Omega_mid", np.asarray(Omega_mid, dtype=float).reshape(N - 1, 3))
    R0 = _R0(R0)
    if angular_momentum is None or not np.any(np.asarray(angular_momentum) != 0):
        return compose_increments(R0, rkmk4_increments(np.diff(t), -Om[:-1], -Omm, -Om[1:]))
    if locked_inertia is None or locked_inertia_mid is None:
        raise BadInputError("angular_momentum != 0 needs locked_inertia and locked_inertia_mid")
    Iinv = _inv_inertia(np.asarray(locked_inertia, dtype=float).reshape(N, 3, 3))
    Iinvm = _inv_inertia(np.asarray(locked_inertia_mid, dtype=float).reshape(N - 1, 3, 3))
    L = _L_series(angular_momentum, N)
    if np.asarray(angular_momentum).shape == (3,):
        Lm = L[:-1]
    else:
        from scipy.interpolate import CubicSpline

        Lm = (CubicSpline(t, L) if N > 3 else CubicSpline(t, L, bc_type="natural"))(
            0.5 * (t[1:] + t[:-1])
        )
    return _rkmk4_coupled(
        t, R0, Om[:-1], Omm, Om[1:], Iinv[:-1], Iinvm, Iinv[1:], L[:-1], Lm, L[1:]
    )


# ------------------------------------------------------------------------------ any-D loops
def _dexp_inv_pairs(u, v, D):
    """Right-trivialised dexp^-1 in so(D) (series to 4th bracket order)."""
    b1 = lie.bracket(u, v, D)
    b2 = lie.bracket(u, b1, D)
    b4 = lie.bracket(u, lie.bracket(u, b2, D), D)
    return v + 0.5 * b1 + b2 / 12.0 - b4 / 720.0


def path_ordered_rotation(h, w0, wm, w1, D):
    """prod_k exp(hat u_k) in SO(D) with RKMK4 increments from body rates (pair vectors)."""
    R = np.eye(D)
    for k in range(len(h)):
        k1 = h[k] * w0[k]
        k2 = h[k] * _dexp_inv_pairs(0.5 * k1, wm[k], D)
        k3 = h[k] * _dexp_inv_pairs(0.5 * k2, wm[k], D)
        k4 = h[k] * _dexp_inv_pairs(k3, w1[k], D)
        R = R @ lie.expm((k1 + 2 * k2 + 2 * k3 + k4) / 6.0, D)
    return R


def holonomy(connection, loop, n=2000, dloop=None):
    """Net rotation H = R(0)^-1 R(1) (D x D) of the closed shape loop ``loop(tau) -> q``,
    tau in [0, 1], at zero angular momentum (omega = -A(q) dq/dtau, eq. (35)).

    ``connection(q) -> (P, n)`` (P = 3 for 3D, 1 for planar, D(D-1)/2 in general).
    ``dloop(tau) -> dq/dtau`` if known, else 4th-order central differences of ``loop``.
    RKMK4 with n uniform steps; H is the Wilson loop of the gauge potential Omega dt.
    In 3D, H = exp([-area F]x) + O(eps^3) for a small counter-clockwise loop (C4).
    """
    tau = np.linspace(0.0, 1.0, int(n) + 1)
    tm = 0.5 * (tau[1:] + tau[:-1])
    hstep = 1e-4

    def dq(x):
        if dloop is not None:
            return np.asarray(dloop(x), dtype=float)
        return (
            -np.asarray(loop(x + 2 * hstep), float)
            + 8 * np.asarray(loop(x + hstep), float)
            - 8 * np.asarray(loop(x - hstep), float)
            + np.asarray(loop(x - 2 * hstep), float)
        ) / (12 * hstep)

    def w(x):
        A = np.asarray(connection(np.asarray(loop(x), dtype=float)), dtype=float)
        return -(A @ dq(x))

    wn = np.array([w(x) for x in tau])
    wm = np.array([w(x) for x in tm])
    P = wn.shape[1]
    D = lie.dimension_from_pairs(P)
    h = np.diff(tau)
    if D == 3:
        u = rkmk4_increments(h, wn[:-1], wm, wn[1:])
        return compose_increments(np.eye(3), u)[-1]
    return path_ordered_rotation(h, wn[:-1], wm, wn[1:], D)


# ------------------------------------------------------------------------------- streaming
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dexpinv_f(u, v):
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


def _qexp(u):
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


def _qmul(p, q):
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def _qrot_T(q, v):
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


def _inv3(I):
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


def _mv(M, v):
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

    def __init__(self, R0=None, angular_momentum=None):
        self._L = (0.0, 0.0, 0.0)
        self.reset(R0)
        if angular_momentum is not None:
            self.set_angular_momentum(angular_momentum)

    # state -------------------------------------------------------------------------------
    def reset(self, R0=None):
        """Forget the sample history; attitude back to R0 (identity by default).  L is kept."""
        q = so3.quat_from_matrix(_R0(R0))
        self._q = tuple(float(x) for x in q)
        self._hist = []  # (t, Omega tuple, I tuple-of-tuples or None)
        self._omega = (0.0, 0.0, 0.0)
        self._t = None
        self._n = 0

    def set_angular_momentum(self, L_inertial):
        """Set the inertial angular momentum L (conserved without torque)."""
        L = np.asarray(L_inertial, dtype=float).reshape(3)
        _finite("angular momentum", L)
        self._L = tuple(float(x) for x in L)

    def set_angular_momentum_from_body_rate(self, omega_measured, locked_inertia, Omega):
        """IMU: L = R I^S (omega + Omega) with the measured body angular velocity (reference
        frame axes), the current I^S and Omega (eq. (31)).  Returns L."""
        w = _finite("omega_measured", np.asarray(omega_measured, dtype=float).reshape(3))
        I = _finite("locked_inertia", np.asarray(locked_inertia, dtype=float).reshape(3, 3))
        Om = _finite("Omega", np.asarray(Omega, dtype=float).reshape(3))
        L = self.R @ (I @ (w + Om))
        self.set_angular_momentum(L)
        return L

    @property
    def angular_momentum(self):
        return np.array(self._L)

    @property
    def R(self):
        w, x, y, z = self._q
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )

    @property
    def quaternion(self):
        """Attitude as (w, x, y, z)."""
        q = np.array(self._q)
        return q if q[0] >= 0 else -q

    @property
    def omega(self):
        """Body angular velocity at the latest sample (reference-frame axes, rad/s)."""
        return np.array(self._omega)

    @property
    def t(self):
        return self._t

    @property
    def n_samples(self):
        return self._n

    # stepping ----------------------------------------------------------------------------
    def _rate(self, q, Om, Iinv):
        if Iinv is None:
            return (-Om[0], -Om[1], -Om[2])
        b = _mv(Iinv, _qrot_T(q, self._L))
        return (b[0] - Om[0], b[1] - Om[1], b[2] - Om[2])

    def push(self, t, Omega, locked_inertia=None):
        t = float(t)
        Om = Omega.tolist() if isinstance(Omega, np.ndarray) else Omega
        if len(Om) != 3:
            raise BadInputError(
                f"AttitudeIntegrator.push: Omega must have 3 components, got {len(Om)}"
            )
        Om = (float(Om[0]), float(Om[1]), float(Om[2]))
        if not (math.isfinite(t) and math.isfinite(Om[0] + Om[1] + Om[2])):
            raise BadInputError("AttitudeIntegrator.push: NaN/inf in t or Omega")
        use_L = self._L != (0.0, 0.0, 0.0)
        if locked_inertia is not None:
            Ia = (
                locked_inertia
                if isinstance(locked_inertia, np.ndarray)
                else np.asarray(locked_inertia, dtype=float)
            )
            if Ia.shape != (3, 3):
                raise BadInputError(
                    f"AttitudeIntegrator.push: locked_inertia must be 3x3, got {Ia.shape}"
                )
            I = Ia.tolist()
            if not math.isfinite(sum(I[0]) + sum(I[1]) + sum(I[2])):
                raise BadInputError("AttitudeIntegrator.push: NaN/inf in locked_inertia")
        elif use_L:
            raise BadInputError(
                "AttitudeIntegrator.push: angular momentum is set, locked_inertia is required"
            )
        else:
            I = None
        if self._t is not None:
            if t == self._t:
                return self.R
            if t < self._t:
                raise BadInputError(
                    f"AttitudeIntegrator.push: time went backwards ({t!r} < {self._t!r})"
                )
        if use_L and I is None:
            raise BadInputError("locked_inertia required")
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
        tm = t0 + 0.5 * h
        # Lagrange weights at tm through the stored samples (<= 4)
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
        Om0 = hist[-2][1]
        if use_L:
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
                    tuple(
                        sum(wts[i] * hist[i][2][r][c] for i in range(len(hist))) for c in range(3)
                    )
                    for r in range(3)
                )
            Iinvm = _inv3(Im)
        else:
            Iprev = Iinvm = None
        q = self._q
        f0 = self._rate(q, Om0, Iprev)
        k1 = (h * f0[0], h * f0[1], h * f0[2])
        u = (0.5 * k1[0], 0.5 * k1[1], 0.5 * k1[2])
        f = _dexpinv_f(u, self._rate(_qmul(q, _qexp(u)), Omm, Iinvm))
        k2 = (h * f[0], h * f[1], h * f[2])
        u = (0.5 * k2[0], 0.5 * k2[1], 0.5 * k2[2])
        f = _dexpinv_f(u, self._rate(_qmul(q, _qexp(u)), Omm, Iinvm))
        k3 = (h * f[0], h * f[1], h * f[2])
        f = _dexpinv_f(k3, self._rate(_qmul(q, _qexp(k3)), Om, Iinv1))
        k4 = (h * f[0], h * f[1], h * f[2])
        du = tuple((k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c]) / 6.0 for c in range(3))
        qn = _qmul(q, _qexp(du))
        nrm = math.sqrt(qn[0] ** 2 + qn[1] ** 2 + qn[2] ** 2 + qn[3] ** 2)
        self._q = (qn[0] / nrm, qn[1] / nrm, qn[2] / nrm, qn[3] / nrm)
        self._t = t
        self._Iinv_prev = Iinv1
        self._omega = self._rate(self._q, Om, Iinv1)
        return self.R
