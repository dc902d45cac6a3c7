"""Dynamics with angular momentum and torque (paper eqs. (2), (22), (23), (31), (32), (64)).

* ``L`` (inertial) is conserved without torque; with torque ``dL/dt = tau`` (eq. (2)).
* ``omega = (I^S)^-1 R^T L - Omega`` (eq. (31)); L set directly or from one measured body
  angular velocity (IMU): ``L = R I^S (omega_meas + Omega)``.
* Reduced dynamical equation (any D, pair form; eqs. (22), (23)):
  ``R^-1 dL/dt = D/Dt [I^S (omega + Omega)]``, ``D/Dt X = dX/dt + [omega, X]``
  (3D: ``+ omega x X``, eq. (33)); ``R^-1 dL/dt`` of a pair quantity means
  ``rotate_pair(R^T, dL/dt)``.
* L^S = 0 (rigid body): Euler's equations ``I dw/dt + w x I w = tau_body`` (test C6).
"""

from __future__ import annotations

import numpy as np

from ..errors import BadInputError
from . import lie
from .assembly import _pair_form, center
from .attitude import integrate_attitude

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


def body_rate(R, locked_inertia, L, Omega):
    """omega = (I^S)^-1 R^T L - Omega (eq. (31))."""
    R = np.asarray(R, dtype=float)
    return np.linalg.solve(
        np.asarray(locked_inertia, float), R.T @ np.asarray(L, float)
    ) - np.asarray(Omega, float)


def angular_momentum_from_body_rate(R, locked_inertia, omega_measured, Omega):
    """Inertial L = R I^S (omega + Omega) from one measured body angular velocity (IMU)."""
    return np.asarray(R, float) @ (
        np.asarray(locked_inertia, float)
        @ (np.asarray(omega_measured, float) + np.asarray(Omega, float))
    )


def euler_rhs(I, L_body, tau_body=None):
    """Euler's equations in body angular momentum: dL_b/dt = L_b x omega + tau_b, omega = I^-1 L_b."""
    I = np.asarray(I, dtype=float)
    Lb = np.asarray(L_body, dtype=float)
    w = np.linalg.solve(I, Lb)
    out = np.cross(Lb, w)
    if tau_body is not None:
        out = out + np.asarray(tau_body, dtype=float)
    return out


def rigid_body_energy(I, omega):
    return 0.5 * float(np.asarray(omega) @ np.asarray(I) @ np.asarray(omega))


def _cumulative_torque(t, torque):
    """int_0^t tau dt for torque samples (N, 3) (cubic spline antiderivative) or a callable."""
    from scipy.integrate import quad_vec
    from scipy.interpolate import CubicSpline

    t = np.asarray(t, dtype=float)
    if callable(torque):
        out = np.zeros((t.size, 3))
        for k in range(1, t.size):
            out[k] = (
                out[k - 1]
                + quad_vec(
                    lambda x: np.asarray(torque(x), float),
                    t[k - 1],
                    t[k],
                    epsabs=1e-14,
                    epsrel=1e-12,
                )[0]
            )
        return out
    tau = np.asarray(torque, dtype=float).reshape(t.size, 3)
    spl = CubicSpline(t, tau) if t.size > 3 else CubicSpline(t, tau, bc_type="natural")
    return spl.antiderivative()(t)


def integrate_with_torque(t, Omega, locked_inertia, L0=None, torque=None, R0=None, omega0=None):
    """Attitude and inertial angular momentum under an inertial torque: dL/dt = tau (eq. (2)),
    omega = (I^S)^-1 R^T L - Omega.  L0 (inertial) or ``omega0`` (measured body rate at t[0],
    IMU) sets the momentum.  ``torque``: (N, 3) samples, callable tau(t) -> (3,), or None.
    Returns (R (N, 3, 3), L (N, 3))."""
    t = np.asarray(t, dtype=float)
    I = np.asarray(locked_inertia, dtype=float)
    if I.shape == (3, 3):
        I = np.broadcast_to(I, (t.size, 3, 3)).copy()
    Om = np.asarray(Omega, dtype=float).reshape(t.size, 3)
    R0m = np.eye(3) if R0 is None else np.asarray(R0, dtype=float)
    if (L0 is None) == (omega0 is None):
        raise BadInputError("give exactly one of L0 (inertial) and omega0 (measured body rate)")
    if L0 is None:
        L0 = angular_momentum_from_body_rate(R0m, I[0], omega0, Om[0])
    L = np.broadcast_to(np.asarray(L0, dtype=float), (t.size, 3)).copy()
    if torque is not None:
        L = L + _cumulative_torque(t, torque)
    if not np.any(L):
        return integrate_attitude(t, Om, R0=R0m), L
    return integrate_attitude(t, Om, I, L, R0m), L


def integrate_rigid_body(t, inertia, R0=None, L0=None, omega0=None, torque=None):
    """Rigid body (L^S = 0, Omega = 0): torque-free tumbling (C6) or with inertial torque.
    Returns (R (N, 3, 3), L_inertial (N, 3), omega_body (N, 3))."""
    t = np.asarray(t, dtype=float)
    I = np.asarray(inertia, dtype=float)
    R, L = integrate_with_torque(t, np.zeros((t.size, 3)), I, L0, torque, R0, omega0)
    w = np.linalg.solve(I, np.einsum("kji,kj->ki", R, L)[..., None])[..., 0]
    return R, L, w


def covariant_derivative(X, Xdot, omega):
    """D/Dt X = dX/dt + [omega, X] (pair vectors; 3D: + omega x X, eq. (33))."""
    X = np.asarray(X, dtype=float)
    return np.asarray(Xdot, dtype=float) + lie.bracket(omega, X, None)


def dynamical_equation_rhs(m, s, sdot, sddot, omega, omega_dot):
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


def dynamical_residual(m, s, sdot, sddot, omega, omega_dot, R, dL_dt):
    """R^-1 dL/dt - D/Dt [I^S (omega + Omega)] (pair vector; zero when eq. (22) holds)."""
    R = np.asarray(R, dtype=float)
    return lie.rotate_pair(R.T, dL_dt) - dynamical_equation_rhs(m, s, sdot, sddot, omega, omega_dot)
