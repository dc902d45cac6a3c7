"""Dynamics with angular momentum: C6 (Euler, Dzhanibekov), torque, IMU-set L, and the any-D
dynamical equation R^-1 dL/dt = D/Dt I^S (omega + Omega) against brute-force L from x = R s."""

import numpy as np
import pytest
from helpers.cases import Turntable
from scipy.integrate import solve_ivp

from gauge_ros.gauge import AttitudeIntegrator, integrate_shape_path, lie, so3
from gauge_ros.gauge import assembly as asm
from gauge_ros.gauge.dynamics import (
    dynamical_equation_rhs,
    dynamical_residual,
    euler_rhs,
    integrate_rigid_body,
    integrate_with_torque,
)

I_BODY = np.diag([1.0, 2.0, 3.0])
HZ = 500


def euler_reference(w0, T, t_eval):
    """Euler's equations I dw/dt = (I w) x w by scipy DOP853 (independent of the core)."""
    Id = np.diag(I_BODY)
    sol = solve_ivp(
        lambda t, w: np.cross(Id * w, w) / Id,
        (0, T),
        w0,
        t_eval=t_eval,
        method="DOP853",
        rtol=1e-12,
        atol=1e-13,
    )
    return sol.y.T


def test_c6_rigid_body_matches_euler_equations_and_conserves_energy_and_L():
    T = 10.0
    t = np.arange(0, int(T * HZ) + 1) / HZ
    w0 = np.array([0.4, 1.0, -0.7])
    R0 = so3.exp([0.2, 0.1, -0.3])
    R, L, w = integrate_rigid_body(t, I_BODY, R0=R0, omega0=w0)
    wref = euler_reference(w0, T, t)
    assert np.abs(w - wref).max() < 1e-7
    E = 0.5 * np.einsum("ka,ab,kb->k", w, I_BODY, w)
    Lb = w @ I_BODY
    assert np.abs(E - E[0]).max() < 1e-9 * E[0]
    assert np.abs(np.linalg.norm(Lb, axis=1) - np.linalg.norm(L[0])).max() < 1e-9
    assert np.abs(np.einsum("kji,kj->ki", R, L) - Lb).max() < 1e-12  # R^-1 L = I omega
    assert np.allclose(L, R0 @ I_BODY @ w0)
    # the dynamical equation with L^S = 0 (rigid point-mass body, sdot = 0) reduces to Euler's
    # equations: on an Euler solution, D/Dt (I^S omega) = 0
    rng = np.random.default_rng(0)
    mp = rng.uniform(0.5, 2, 6)
    sp = asm.center(mp, rng.normal(size=(6, 3)))
    Ip = asm.locked_inertia(mp, sp)
    for wk in w[::1000]:
        # euler_rhs gives dL_b/dt = L_b x omega, so I dw/dt = that for constant I
        wd = np.linalg.solve(Ip, euler_rhs(Ip, Ip @ wk))
        rhs = dynamical_equation_rhs(mp, sp, np.zeros_like(sp), np.zeros_like(sp), wk, wd)
        assert np.abs(rhs).max() < 1e-12 * max(1.0, np.abs(Ip @ wk).max())
        assert np.allclose(Ip @ wd + np.cross(wk, Ip @ wk), 0, atol=1e-12)


def _axis_excursion(axis, eps=1e-3, T=30.0):
    t = np.arange(0, int(T * 200) + 1) / 200
    w0 = np.full(3, eps)
    w0[axis] = 1.0
    _, _, w = integrate_rigid_body(t, I_BODY, omega0=w0)
    return np.max(np.linalg.norm(np.delete(w, axis, axis=1), axis=1)), np.min(w[:, axis])


def test_c6_dzhanibekov_intermediate_axis_unstable_major_minor_stable():
    ex_mid, min_mid = _axis_excursion(1)
    ex_min, min_min = _axis_excursion(0)
    ex_max, min_max = _axis_excursion(2)
    assert ex_mid > 0.5 and min_mid < -0.9  # grows from 1e-3 to O(1): the flip
    assert ex_min < 5e-3 and ex_max < 5e-3 and min_min > 0.99 and min_max > 0.99


def test_constant_torque_against_scipy():
    T = 3.0
    t = np.arange(0, int(T * HZ) + 1) / HZ
    tau = np.array([0.3, -0.2, 0.5])
    L0 = np.array([0.5, 1.0, 0.2])
    R, L = integrate_with_torque(t, np.zeros((t.size, 3)), I_BODY, L0=L0, torque=lambda x: tau)
    assert np.allclose(L, L0 + np.outer(t, tau), atol=1e-12)
    R2, L2 = integrate_with_torque(
        t, np.zeros((t.size, 3)), I_BODY, L0=L0, torque=np.tile(tau, (t.size, 1))
    )
    assert np.allclose(L2, L, atol=1e-12)

    def f(x, y):
        q = y / np.linalg.norm(y)
        Lx = L0 + tau * x
        w = np.linalg.solve(I_BODY, so3.matrix_from_quat(q).T @ Lx)
        return 0.5 * so3.quat_multiply(q, np.r_[0.0, w])

    sol = solve_ivp(f, (0, T), [1.0, 0, 0, 0], method="DOP853", rtol=1e-13, atol=1e-14)
    assert so3.angle_between(R[-1], so3.matrix_from_quat(sol.y[:, -1])) < 1e-7
    assert so3.angle_between(R2[-1], so3.matrix_from_quat(sol.y[:, -1])) < 1e-7


def _turntable_I_closed(tt, q):
    u = np.array([np.cos(q[1]), np.sin(q[1]), 0.0])
    return np.diag([tt.I_bxy, tt.I_bxy, tt.I_b]) + 2 * tt.m * q[0] ** 2 * (
        np.eye(3) - np.outer(u, u)
    )


def _turntable_with_L(T=3.0):
    tt = Turntable()

    def qf(t):
        return np.stack([0.6 + 0.3 * np.sin(1.3 * t), 1.2 * np.sin(0.9 * t + 0.4)], -1)

    def qdf(t):
        return np.stack([0.39 * np.cos(1.3 * t), 1.08 * np.cos(0.9 * t + 0.4)], -1)

    L = np.array([0.3, -0.5, 0.8])

    def I_closed(q):
        return _turntable_I_closed(tt, q)  # base + two masses at +-r u

    def f(x, y):
        q = y / np.linalg.norm(y)
        R = so3.matrix_from_quat(q)
        qq, qqd = qf(x), qdf(x)
        Om = np.array([0.0, 0.0, tt.A_phi(qq[0]) * qqd[1]])  # closed form (C1), not RigidBodies
        w = np.linalg.solve(I_closed(qq), R.T @ L) - Om
        return 0.5 * so3.quat_multiply(q, np.r_[0.0, w])

    sol = solve_ivp(f, (0, T), [1.0, 0, 0, 0], method="DOP853", rtol=1e-12, atol=1e-13)
    return tt, qf, qdf, L, so3.matrix_from_quat(sol.y[:, -1]), T


def test_L_nonzero_shape_change_batch_and_streaming_and_imu():
    tt, qf, qdf, L, Rref, T = _turntable_with_L()
    t = np.arange(0, int(T * HZ) + 1) / HZ
    q, qd = qf(t), qdf(t)
    R = integrate_shape_path(tt.connection, t, q, qd, inertia=tt.locked_inertia, angular_momentum=L)
    assert so3.angle_between(R[-1], Rref) < 1e-6
    Rp = integrate_shape_path(tt.connection, t, q, inertia=tt.locked_inertia, angular_momentum=L)
    assert so3.angle_between(Rp[-1], Rref) < 1e-4
    Om = np.array([tt.connection(a) @ b for a, b in zip(q, qd)])
    Is = np.array([tt.locked_inertia(a) for a in q])
    assert np.allclose(Is[7], _turntable_I_closed(tt, q[7]), atol=1e-14)
    it = AttitudeIntegrator(angular_momentum=L)
    for k in range(t.size):
        it.push(t[k], Om[k], Is[k])
    assert so3.angle_between(it.R, Rref) < 1e-6
    # conservation: R I (omega + Omega) stays L
    assert np.allclose(it.R @ Is[-1] @ (it.omega + Om[-1]), L, atol=1e-6)
    # IMU: the body rate measured at t0 sets the same L
    w_meas = np.linalg.solve(Is[0], L) - Om[0]
    it2 = AttitudeIntegrator()
    L2 = it2.set_angular_momentum_from_body_rate(w_meas, Is[0], Om[0])
    assert np.allclose(L2, L, atol=1e-12)
    for k in range(t.size):
        it2.push(t[k], Om[k], Is[k])
    assert so3.angle_between(it2.R, Rref) < 1e-6


def _trajectory(D, seed):
    """Analytic s(t), R(t) = expm(hat(v1) t) expm(hat(v2) sin t) with exact omega, omega_dot."""
    rng = np.random.default_rng(seed)
    P = lie.n_pairs(D)
    N = 5
    m = rng.uniform(0.5, 2, N)
    a, b, c = rng.normal(size=(3, N, D))
    v1, v2 = rng.normal(size=(2, P))

    def s(t):
        return a + b * np.sin(1.1 * t) + c * t * t * 0.3

    def sd(t):
        return b * 1.1 * np.cos(1.1 * t) + c * t * 0.6

    def sdd(t):
        return -b * 1.21 * np.sin(1.1 * t) + c * 0.6

    def R(t):
        return lie.expm(v1 * t, D) @ lie.expm(v2 * np.sin(t), D)

    def Rd(t):
        return lie.expm(v1 * t, D) @ lie.hat(v1, D) @ lie.expm(v2 * np.sin(t), D) + R(t) @ lie.hat(
            v2, D
        ) * np.cos(t)

    def omega(t):
        return lie.rotate_pair(lie.expm(v2 * np.sin(t), D).T, v1) + v2 * np.cos(t)

    def omega_dot(t):
        Adv1 = lie.rotate_pair(lie.expm(v2 * np.sin(t), D).T, v1)
        return lie.bracket(Adv1, v2, D) * np.cos(t) - v2 * np.sin(t)

    def L_brute(t):
        """L_ab = sum m (x_a xdot_b - x_b xdot_a) from x = R s directly (paper eq. (3))."""
        x = asm.center(m, s(t)) @ R(t).T
        xd = asm.center(m, s(t), sd(t))[1] @ R(t).T + asm.center(m, s(t)) @ Rd(t).T
        X = (x * m[:, None]).T @ xd
        return lie.matrix_to_pair(X - X.T)

    return m, s, sd, sdd, R, Rd, omega, omega_dot, L_brute


@pytest.mark.parametrize("D", [2, 3, 4])
def test_dynamical_equation_any_D_against_brute_force(D):
    m, s, sd, sdd, R, Rd, omega, omega_dot, L_brute = _trajectory(D, D)
    t, h = 0.7, 1e-3
    # check the analytic omega first
    assert np.allclose(lie.hat(omega(t), D), R(t).T @ Rd(t), atol=1e-12)
    assert np.allclose(
        omega_dot(t),
        (-omega(t + 2 * h) + 8 * omega(t + h) - 8 * omega(t - h) + omega(t - 2 * h)) / (12 * h),
        atol=1e-9,
    )
    # L from x = R s equals R I^S (omega + Omega) (pair form)
    Om = asm.gauge_potential(m, s(t), sd(t))
    assert np.allclose(
        L_brute(t), lie.rotate_pair(R(t), asm.locked_inertia(m, s(t)) @ (omega(t) + Om)), atol=1e-11
    )
    # dL/dt by 6th-order central differences of the brute-force L
    dL = (
        L_brute(t + 3 * h)
        - 9 * L_brute(t + 2 * h)
        + 45 * L_brute(t + h)
        - 45 * L_brute(t - h)
        + 9 * L_brute(t - 2 * h)
        - L_brute(t - 3 * h)
    ) / (60 * h)
    res = dynamical_residual(m, s(t), sd(t), sdd(t), omega(t), omega_dot(t), R(t), dL)
    rhs = dynamical_equation_rhs(m, s(t), sd(t), sdd(t), omega(t), omega_dot(t))
    assert np.linalg.norm(rhs) > 0.1
    assert np.abs(res).max() < 1e-8 * max(1.0, np.abs(rhs).max())
    # a wrong sign in the covariant term would be caught
    wrong = rhs - 2 * lie.bracket(omega(t), asm.angular_momentum(m, s(t), sd(t), omega(t)), D)
    if D > 2:
        assert np.abs(lie.rotate_pair(R(t).T, dL) - wrong).max() > 1e-3
