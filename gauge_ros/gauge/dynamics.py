"""Dynamics with angular momentum and torque (paper eqs. (2), (22), (23), (31), (32), (64)).

All of it holds in any D (pair form, P = D(D-1)/2 components; 3D: ordinary vectors), as the
paper's equations do:

* ``L`` (inertial) is conserved without torque; with torque ``dL/dt = tau`` (eq. (2)).
* ``omega = (I^S)^-1 R^-1 L R^-T - Omega`` (eq. (31); 3D: ``(I^S)^-1 R^T L - Omega``); L set
  directly or from one measured body angular velocity (IMU): ``L = R I^S (omega_meas + Omega)
  R^T`` (3D: ``R I^S (omega_meas + Omega)``).
* Reduced dynamical equation (any D, pair form; eqs. (22), (23)):
  ``R^-1 dL/dt = D/Dt [I^S (omega + Omega)]``, ``D/Dt X = dX/dt + [omega, X]``
  (3D: ``+ omega x X``, eq. (33)); ``R^-1 dL/dt`` of a pair quantity means
  ``rotate_pair(R^T, dL/dt)``.
* L^S = 0 (rigid body): Euler's equations ``d(I omega)/dt = [I omega, omega] + tau_body``
  (3D: ``I dw/dt + w x I w = tau_body``, test C6).

D = 3 runs the 3-D fast path of :mod:`.attitude` (same numbers as before); other D the SO(D)
integrator of :mod:`.attitude_nd`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gauge_ros._typing import ArrayLike, FloatArray

from ..errors import BadInputError
from . import lie
from .assembly import _pair_form, center
from .attitude import _spline, integrate_attitude
from .attitude_nd import body_rate as _body_rate_nd
from .attitude_nd import integrate_attitude_nd

__all__ = [
    "body_rate",
    "angular_momentum_from_body_rate",
    "euler_rhs",
    "integrate_rigid_body",
    "integrate_with_torque",
    "covariant_derivative",
    "dynamical_equation_rhs",
    "dynamical_residual",
    "rigid_body_energy",
]

Torque = ArrayLike | Callable[[float], ArrayLike]


def body_rate(
    R: ArrayLike, locked_inertia: ArrayLike, L: ArrayLike, Omega: ArrayLike
) -> FloatArray:
    """Body rate omega = (I^S)^-1 R^-1 L R^-T - Omega (eq. (31)); any D (pair vectors), 3D:
    R^T L."""
    Rm = np.asarray(R, dtype=float)
    if Rm.shape != (3, 3):
        return _body_rate_nd(Rm, locked_inertia, L, Omega)
    out: FloatArray = np.linalg.solve(
        np.asarray(locked_inertia, float), Rm.T @ np.asarray(L, float)
    ) - np.asarray(Omega, float)
    return out


def angular_momentum_from_body_rate(
    R: ArrayLike, locked_inertia: ArrayLike, omega_measured: ArrayLike, Omega: ArrayLike
) -> FloatArray:
    """Inertial L = R I^S (omega + Omega) R^T (pair vector; 3D: R I^S (omega + Omega)) from one
    measured body angular velocity (IMU), eq. (31)."""
    Rm = np.asarray(R, float)
    body = np.asarray(locked_inertia, float) @ (
        np.asarray(omega_measured, float) + np.asarray(Omega, float)
    )
    if Rm.shape == (3, 3):
        out: FloatArray = Rm @ body
        return out
    return lie.rotate_pair(Rm, body)


def euler_rhs(I: ArrayLike, L_body: ArrayLike, tau_body: ArrayLike | None = None) -> FloatArray:
    """Euler's equations in body angular momentum (the L^S = 0 limit of eq. (23)):
    dL_b/dt = [L_b, omega] + tau_b, omega = I^-1 L_b (3D: L_b x omega + tau_b)."""
    Im = np.asarray(I, dtype=float)
    Lb = np.asarray(L_body, dtype=float)
    w = np.linalg.solve(Im, Lb)
    out: FloatArray = np.cross(Lb, w) if Lb.shape == (3,) else lie.bracket(Lb, w)
    if tau_body is not None:
        out = out + np.asarray(tau_body, dtype=float)
    return out


def rigid_body_energy(I: ArrayLike, omega: ArrayLike) -> float:
    """1/2 omega.I.omega (pair form, any D)."""
    return 0.5 * float(np.asarray(omega) @ np.asarray(I) @ np.asarray(omega))


def _cumulative_torque(t: FloatArray, torque: Torque, P: int) -> FloatArray:
    """int_0^t tau dt for torque samples (N, P) (cubic spline antiderivative) or a callable."""
    from scipy.integrate import quad_vec  # noqa: PLC0415 - scipy.integrate: ~0.9 s import, kept off the live path

    if callable(torque):
        f = torque
        out = np.zeros((t.size, P))
        for k in range(1, t.size):
            out[k] = (
                out[k - 1]
                + quad_vec(
                    lambda x: np.asarray(f(x), float),
                    t[k - 1],
                    t[k],
                    epsabs=1e-14,
                    epsrel=1e-12,
                )[0]
            )
        return out
    tau = np.asarray(torque, dtype=float).reshape(t.size, P)
    cum: FloatArray = _spline(t, tau).antiderivative()(t)
    return cum


def integrate_with_torque(
    t: ArrayLike,
    Omega: ArrayLike,
    locked_inertia: ArrayLike,
    L0: ArrayLike | None = None,
    torque: Torque | None = None,
    R0: ArrayLike | None = None,
    omega0: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Attitude and inertial angular momentum under an inertial torque, any D (pair vectors).

    dL/dt = tau (eq. (2)), omega = (I^S)^-1 R^-1 L R^-T - Omega (eq. (31)).

    Args:
        t: sample times (N,).
        Omega: Omega at the samples (N, P).
        locked_inertia: I^S (N, P, P) or (P, P).
        L0: inertial L at t[0]; give exactly one of ``L0`` and ``omega0``.
        torque: inertial torque, (N, P) samples or a callable ``tau(t) -> (P,)``; None: none.
        R0: attitude at t[0] (identity by default).
        omega0: measured body rate at t[0] (an IMU), which sets L0 by eq. (31).

    Returns:
        (R (N, D, D), L (N, P)).

    Raises:
        BadInputError: neither or both of ``L0`` and ``omega0``.
    """
    tt = np.asarray(t, dtype=float)
    Om = np.asarray(Omega, dtype=float).reshape(tt.size, -1)
    P = Om.shape[1]
    D = lie.dimension_from_pairs(P)
    I = np.asarray(locked_inertia, dtype=float)
    if I.shape == (P, P):
        I = np.broadcast_to(I, (tt.size, P, P)).copy()
    R0m = np.eye(D) if R0 is None else np.asarray(R0, dtype=float)
    if (L0 is None) == (omega0 is None):
        raise BadInputError("give exactly one of L0 (inertial) and omega0 (measured body rate)")
    if L0 is None:
        assert omega0 is not None
        L0 = angular_momentum_from_body_rate(R0m, I[0], omega0, Om[0])
    L = np.broadcast_to(np.asarray(L0, dtype=float), (tt.size, P)).copy()
    if torque is not None:
        L = L + _cumulative_torque(tt, torque, P)
    integrate = integrate_attitude if D == 3 else integrate_attitude_nd  # 3D: the fast path
    if not np.any(L):
        return integrate(tt, Om, R0=R0m), L
    return integrate(tt, Om, I, L, R0m), L


def integrate_rigid_body(
    t: ArrayLike,
    inertia: ArrayLike,
    R0: ArrayLike | None = None,
    L0: ArrayLike | None = None,
    omega0: ArrayLike | None = None,
    torque: Torque | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rigid body (L^S = 0, Omega = 0): torque-free tumbling (C6) or with inertial torque, any D.

    Args:
        t: sample times (N,).
        inertia: the body's inertia, P x P (pair form).
        R0: attitude at t[0] (identity by default).
        L0: inertial L at t[0]; give exactly one of ``L0`` and ``omega0``.
        omega0: body rate at t[0].
        torque: inertial torque, (N, P) samples or a callable ``tau(t) -> (P,)``; None: none.

    Returns:
        (R (N, D, D), L_inertial (N, P), omega_body (N, P)).
    """
    tt = np.asarray(t, dtype=float)
    I = np.asarray(inertia, dtype=float)
    P = I.shape[-1]
    R, L = integrate_with_torque(tt, np.zeros((tt.size, P)), I, L0, torque, R0, omega0)
    if P == 3:
        Lb = np.einsum("kji,kj->ki", R, L)
    else:
        Lb = lie.rotate_pair(np.swapaxes(R, -1, -2), L)
    w = np.linalg.solve(I, Lb[..., None])[..., 0]
    return R, L, w


def covariant_derivative(X: ArrayLike, Xdot: ArrayLike, omega: ArrayLike) -> FloatArray:
    """D/Dt X = dX/dt + [omega, X] (pair vectors; 3D: + omega x X, eq. (33))."""
    Xa = np.asarray(X, dtype=float)
    out: FloatArray = np.asarray(Xdot, dtype=float) + lie.bracket(omega, Xa, None)
    return out


def dynamical_equation_rhs(
    m: ArrayLike,
    s: ArrayLike,
    sdot: ArrayLike,
    sddot: ArrayLike,
    omega: ArrayLike,
    omega_dot: ArrayLike,
) -> FloatArray:
    """Right-hand side of eqs. (22)/(23), any D: D/Dt [I^S (omega + Omega)] (pair vector),
    with I^S (omega + Omega) = I^S omega + L^S and d/dt computed analytically from
    (s, sdot, sddot) and (omega, domega/dt)."""
    m = np.asarray(m, dtype=float)
    s, sd = center(m, s, sdot)
    sdd = np.asarray(sddot, dtype=float)
    sdd = sdd - m @ sdd / m.sum()
    w = np.asarray(omega, dtype=float)
    wd = np.asarray(omega_dot, dtype=float)
    It = (s * m[:, None]).T @ s
    Itd = (sd * m[:, None]).T @ s
    Itd = Itd + Itd.T
    I = _pair_form(It)
    Id = _pair_form(Itd)
    X = (s * m[:, None]).T @ sd
    Ls = lie.matrix_to_pair(X - X.T)
    Xd = (s * m[:, None]).T @ sdd
    Lsd = lie.matrix_to_pair(Xd - Xd.T)
    body_L = I @ w + Ls
    body_Ld = Id @ w + I @ wd + Lsd
    return covariant_derivative(body_L, body_Ld, w)


def dynamical_residual(
    m: ArrayLike,
    s: ArrayLike,
    sdot: ArrayLike,
    sddot: ArrayLike,
    omega: ArrayLike,
    omega_dot: ArrayLike,
    R: ArrayLike,
    dL_dt: ArrayLike,
) -> FloatArray:
    """R^-1 dL/dt - D/Dt [I^S (omega + Omega)] (pair vector; zero when eq. (22) holds)."""
    Rm = np.asarray(R, dtype=float)
    out: FloatArray = lie.rotate_pair(Rm.T, dL_dt) - dynamical_equation_rhs(
        m, s, sdot, sddot, omega, omega_dot
    )
    return out
