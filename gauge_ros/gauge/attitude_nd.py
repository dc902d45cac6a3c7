"""Attitude on SO(D), any D >= 2, with or without angular momentum (paper eqs. (20)-(23), (31)).

The paper's kinematics hold in any dimension (conventions: :mod:`gauge_ros.gauge`):

* ``R^-1 L R^-T = M^S + L^S`` (eq. (4)); with ``M^S = I^S omega`` (eqs. (6), (10)) and
  ``Omega = (I^S)^-1 L^S`` (eq. (15)) this is ``R^T L R = pair_to_matrix(I^S (omega + Omega))``
  (eqs. (20), (21), (31)), pair form, ``I^S`` the P x P locked inertia
  (:func:`.assembly.locked_inertia`, P = D(D-1)/2) and ``L`` the inertial angular momentum
  ``L_ab = sum m (x_a xdot_b - x_b xdot_a)`` (eq. (3)) as a pair vector.
* Hence the body rate (:func:`body_rate`)
  ``omega = (I^S)^-1 pair(R^T L R) - Omega`` and the attitude ODE ``R^-1 dR/dt = hat(omega)``;
  at L = 0, ``omega = -Omega`` (eq. (35)).  Without torque L is constant (the first line of
  eq. (22) with dL/dt = 0); with torque pass the series ``L(t_k) = L_0 + int tau dt`` (eq. (2)).

Scheme: Runge-Kutta-Munthe-Kaas of order 4 on SO(D) (:func:`.attitude.rkmk4_increment`):
the classical RK4 tableau in the exponential coordinates ``R = R_k exp(hat u)``, with ``exp`` =
:func:`.lie.expm` and ``dexp^-1`` = :func:`.lie.dexp_inv` (Bernoulli series to the fourth
bracket).  Mid-step values of Omega, I^S (and a sampled L) come from a not-a-knot cubic spline
through the samples unless given (O(h^4)); from a point-mass path (:func:`integrate_point_masses`)
they come from the cubic Hermite interpolant of (s, sdot) (or a quintic spline of s), evaluated
exactly at each mid-step.

The 3-D functions of :mod:`.attitude` (quaternion arithmetic, closed-form dexp^-1) stay the fast
path for D = 3; these agree with them to round-off level (test_gauge_any_dimension).
"""

from __future__ import annotations

import numpy as np

from gauge_ros._typing import ArrayLike, FloatArray

from ..errors import BadInputError
from . import assembly, lie
from .attitude import (
    RateAt,
    _advance,
    _check_times,
    _finite,
    _increments,
    _inv_inertia,
    _shape_interpolant,
    _spline,
    compose_increments,
    rkmk4_increment,
)

__all__ = ["body_rate", "pair_momentum", "integrate_attitude_nd", "integrate_point_masses"]


def pair_momentum(L: ArrayLike, D: int) -> FloatArray:
    """Inertial angular momentum as a pair vector (..., P): from an antisymmetric (..., D, D)
    matrix ``L_ab`` (eq. (3)) or already a pair vector (..., P) (3D: the ordinary vector)."""
    La = np.asarray(L, dtype=float)
    P = lie.n_pairs(D)
    if La.ndim >= 2 and La.shape[-2:] == (D, D):
        if not np.allclose(La, -np.swapaxes(La, -1, -2), atol=1e-12 * max(1.0, np.abs(La).max())):
            raise BadInputError("angular_momentum as a D x D matrix must be antisymmetric")
        return lie.matrix_to_pair(La)
    if La.shape[-1:] != (P,):
        raise BadInputError(
            f"angular_momentum must be ({D}, {D}) antisymmetric or a pair vector ({P},), "
            f"got shape {La.shape}"
        )
    return La


def body_rate(
    R: ArrayLike, locked_inertia: ArrayLike, L: ArrayLike, Omega: ArrayLike
) -> FloatArray:
    """Body rate omega = (I^S)^-1 pair(R^T L R) - Omega (eq. (31), any D; pair vectors,
    I^S P x P).

    ``L`` inertial, a pair vector or an antisymmetric D x D matrix."""
    Rm = np.asarray(R, dtype=float)
    Lp = pair_momentum(L, Rm.shape[-1])
    out: FloatArray = np.linalg.solve(
        np.asarray(locked_inertia, dtype=float), lie.rotate_pair(Rm.T, Lp)
    ) - np.asarray(Omega, dtype=float)
    return out


def _initial_rotation(R0: ArrayLike | None, D: int) -> FloatArray:
    if R0 is None:
        return np.eye(D)
    R = np.asarray(R0, dtype=float)
    if R.shape != (D, D):
        raise BadInputError(f"R0 must be a {D}x{D} rotation matrix, got shape {R.shape}")
    _finite("R0", R)
    return lie.project(R)


def integrate_attitude_nd(
    t: ArrayLike,
    Omega: ArrayLike,
    locked_inertia: ArrayLike | None = None,
    angular_momentum: ArrayLike | None = None,
    R0: ArrayLike | None = None,
    Omega_mid: ArrayLike | None = None,
    locked_inertia_mid: ArrayLike | None = None,
) -> FloatArray:
    """Attitude R(t_k) (N, D, D) in SO(D) from samples of the gauge potential (RKMK4).

    L = 0 (None or 0): omega = -Omega (eq. (35)); else omega = (I^S)^-1 pair(R^T L R) - Omega
    (eq. (31)).  D follows from P = D(D-1)/2.

    Args:
        t: sample times (N,), strictly increasing.
        Omega: Omega at the samples (N, P), pair vectors.
        locked_inertia: the pair-form I^S, (N, P, P) or (P, P); needed when L != 0.
        angular_momentum: inertial L, constant ((D, D) antisymmetric or (P,) pair vector) or a
            series (N, P) (e.g. L_0 + int tau dt, eq. (2)).
        R0: the attitude at t[0] (D, D), identity by default.
        Omega_mid: exact Omega at the mid-steps (t_k + t_{k+1})/2 (N-1, P) if known, else a
            cubic spline through the samples.
        locked_inertia_mid: the same for I^S (N-1, P, P) (a sampled L: always the spline).

    Returns:
        R (N, D, D).

    Raises:
        BadInputError: shapes, NaN, times.
        DegenerateInertiaError: I^S not positive.
    """
    tt = _check_times(t)
    N = tt.size
    Om = _finite("Omega", np.asarray(Omega, dtype=float))
    if Om.ndim == 1 and N > 1 and Om.size == N:
        Om = Om.reshape(N, 1)
    if Om.ndim != 2 or Om.shape[0] != N:
        raise BadInputError(f"Omega must be (N, P) with N = {N} samples, got shape {Om.shape}")
    P = Om.shape[1]
    try:
        D = lie.dimension_from_pairs(P)
    except ValueError:
        raise BadInputError(f"Omega has {P} components: not D(D-1)/2 for any D") from None
    R = _initial_rotation(R0, D)
    tm = 0.5 * (tt[1:] + tt[:-1])
    h = np.diff(tt)
    if Omega_mid is None:
        Omm = _spline(tt, Om)(tm)
    else:
        Omm = _finite("Omega_mid", np.asarray(Omega_mid, dtype=float).reshape(N - 1, P))
    L = None if angular_momentum is None else np.asarray(angular_momentum, dtype=float)
    if L is None or not np.any(L != 0):
        return compose_increments(R, _increments(h, -Om[:-1], -Omm, -Om[1:], D))
    # L != 0: the rate depends on R
    if locked_inertia is None:
        raise BadInputError("angular_momentum != 0 needs locked_inertia samples")
    I = _finite("locked_inertia", np.asarray(locked_inertia, dtype=float))
    if I.shape == (P, P):
        I = np.broadcast_to(I, (N, P, P)).copy()
    if I.shape != (N, P, P):
        raise BadInputError(f"locked_inertia must be ({N}, {P}, {P}) or ({P}, {P}), got {I.shape}")
    if locked_inertia_mid is None:
        Im = _spline(tt, I.reshape(N, P * P))(tm).reshape(N - 1, P, P)
    else:
        Im = _finite(
            "locked_inertia_mid", np.asarray(locked_inertia_mid, dtype=float).reshape(N - 1, P, P)
        )
    Iinv, Iinvm = _inv_inertia(I), _inv_inertia(Im)
    Lp = _finite("angular_momentum", pair_momentum(L, D))
    if Lp.shape == (P,):
        Ls = np.broadcast_to(Lp, (N, P))
        Lm = Ls[:-1]
    elif Lp.shape == (N, P):
        Ls = Lp
        Lm = _spline(tt, Lp)(tm)
    else:
        raise BadInputError(f"angular_momentum series must be ({N}, {P}), got {Lp.shape}")

    def rate_at(Rk: FloatArray, Iv: FloatArray, Lk: FloatArray, Omk: FloatArray) -> RateAt:
        """omega(u) at R_k exp(hat u): (I^S)^-1 pair(R^T L R) - Omega (eq. (31))."""
        return lambda u: Iv @ lie.rotate_pair((Rk @ lie.expm(u, D)).T, Lk) - Omk

    out = np.empty((N, D, D))
    out[0] = R
    for k in range(N - 1):
        u = rkmk4_increment(
            float(h[k]),
            rate_at(R, Iinv[k], Ls[k], Om[k]),
            rate_at(R, Iinvm[k], Lm[k], Omm[k]),
            rate_at(R, Iinv[k + 1], Ls[k + 1], Om[k + 1]),
            D,
        )
        R = _advance(R, lie.expm(u, D), k)
        out[k + 1] = R
    return out


def integrate_point_masses(
    m: ArrayLike,
    t: ArrayLike,
    s: ArrayLike,
    sdot: ArrayLike | None = None,
    angular_momentum: ArrayLike | None = None,
    R0: ArrayLike | None = None,
) -> FloatArray:
    """Attitude R(t_k) (N, D, D) of a free point-mass assembly whose shape is prescribed.

    I^S (eq. (7), pair form) and Omega = (I^S)^-1 L^S (eqs. (4), (15)) are evaluated at every
    sample and, from the cubic Hermite interpolant of (s, sdot), at every mid-step; then
    :func:`integrate_attitude_nd`.

    Args:
        m: masses (k,).
        t: sample times (N,), strictly increasing.
        s: positions (N, k, D) in the reference frame (any origin: the CoM is subtracted,
            eq. (1)).
        sdot: their time derivatives (N, k, D), or None (derivative of an interpolating quintic
            spline of s).
        angular_momentum: inertial L ((D, D) antisymmetric, (P,) pair vector or (N, P) series);
            None = 0.
        R0: the attitude at t[0] (D, D), identity by default.

    Returns:
        R (N, D, D).

    Raises:
        DegenerateInertiaError: I^S singular (masses spanning k <= D - 2 dimensions about the
            CoM).
    """
    tt = _check_times(t)
    N = tt.size
    ma = np.asarray(m, dtype=float).reshape(-1)
    sa = _finite("s", np.asarray(s, dtype=float))
    if sa.ndim != 3 or sa.shape[0] != N or sa.shape[1] != ma.size:
        raise BadInputError(
            f"s must be (N, k, D) = ({N}, {ma.size}, D) for {N} samples of {ma.size} masses, "
            f"got shape {sa.shape}"
        )
    D = sa.shape[2]
    flat = sa.reshape(N, -1)
    sdv = None
    if sdot is not None:
        sdv = _finite("sdot", np.asarray(sdot, dtype=float))
        if sdv.shape != sa.shape:
            raise BadInputError(f"sdot must have the shape of s {sa.shape}, got {sdv.shape}")
        sdv = sdv.reshape(N, -1)
    pos, vel = _shape_interpolant(tt, flat, sdv)
    tm = 0.5 * (tt[1:] + tt[:-1])
    sd = sdv if sdv is not None else vel(tt)

    def terms(S: FloatArray, Sd: FloatArray) -> tuple[FloatArray, FloatArray]:
        shp = (S.shape[0], ma.size, D)
        S3, Sd3 = S.reshape(shp), Sd.reshape(shp)
        I = np.array([assembly.locked_inertia(ma, a) for a in S3])
        Om = np.array([assembly.gauge_potential(ma, a, b) for a, b in zip(S3, Sd3)])
        return I, Om

    I, Om = terms(flat, sd)
    Im, Omm = terms(pos(tm), vel(tm))
    return integrate_attitude_nd(tt, Om, I, angular_momentum, R0, Omm, Im)
