"""Curvature F_ab = d_a A_b - d_b A_a - A_a x A_b: closed forms (C1, C3), small loops (C4),
holonomic negatives and Stokes (C5)."""

import numpy as np
from helpers.cases import Rotors, Turntable, smoothstep5

from gauge_ros.gauge import assembly as asm
from gauge_ros.gauge import holonomy, so3
from gauge_ros.gauge.curvature import curvature, curvature_matrix

rng = np.random.default_rng(3)
M = np.array([1.0, 1.5, 0.7, 1.2, 0.9])
S0 = rng.normal(size=(5, 3))
B1, B2, B3 = (rng.normal(size=(5, 3)) * 0.4 for _ in range(3))


def shape3(q):
    return S0 + np.sin(q[0]) * B1 + np.sin(q[1]) * B2 + 0.3 * q[0] * q[1] * B3


CONN = asm.connection_from_shape(M, shape3)


def square(q0, eps, a=0, b=1, n=2):
    """CCW square of side eps with corner q0 in the (q_a, q_b) plane (and its tau-derivative)."""
    e_a = np.zeros(n)
    e_a[a] = 1
    e_b = np.zeros(n)
    e_b[b] = 1
    corners = [q0, q0 + eps * e_a, q0 + eps * (e_a + e_b), q0 + eps * e_b, q0]

    # each side with a quintic smoothstep: the loop is C^2 in tau, corners included
    def loop(tau):
        k = min(int(tau * 4), 3)
        return corners[k] + (corners[k + 1] - corners[k]) * smoothstep5(tau * 4 - k)[0]

    def dloop(tau):
        k = min(int(tau * 4), 3)
        return 4 * (corners[k + 1] - corners[k]) * smoothstep5(tau * 4 - k)[1]

    return loop, dloop


def test_c1_curvature_closed_form():
    tt = Turntable()
    for r in (0.3, 0.6, 0.9):
        F = curvature(tt.connection, np.array([r, 0.4]), 0, 1)
        assert abs(F[2] - tt.F_rphi(r)) < 1e-9 * tt.F_rphi(r)
        assert np.abs(F[:2]).max() < 1e-12


def test_c3_constant_connection_has_commutator_curvature():
    rot = Rotors()
    F = curvature(rot.connection, np.zeros(2), 0, 1)
    assert np.allclose(F, -np.cross(rot.A[:, 0], rot.A[:, 1]), atol=1e-15)
    Fm = curvature_matrix(rot.connection, np.zeros(2))
    assert np.allclose(Fm[0, 1], F) and np.allclose(Fm[1, 0], -F) and np.allclose(Fm[0, 0], 0)


def test_c4_small_loops_give_minus_area_F_with_O_eps_error():
    q0 = np.array([0.3, -0.4])
    F = curvature(CONN, q0, 0, 1)
    assert np.linalg.norm(F) > 0.05
    errs = []
    for eps in (0.04, 0.02, 0.01):
        loop, dloop = square(q0, eps)
        Phi = so3.log(holonomy(CONN, loop, n=64, dloop=dloop))
        errs.append(np.linalg.norm(Phi + eps * eps * F) / np.linalg.norm(eps * eps * F))
    print("C4 relative errors at eps = 0.04, 0.02, 0.01:", errs)
    assert errs[2] < 0.03  # ~1 % at eps = 0.01
    r1, r2 = errs[0] / errs[1], errs[1] / errs[2]
    assert 1.7 < r1 < 2.3 and 1.7 < r2 < 2.3  # relative error falls as O(eps)
    # the sign: a clockwise loop gives +area F
    loop, dloop = square(q0, 0.01)
    Phi_cw = so3.log(holonomy(CONN, lambda t: loop(1 - t), n=64, dloop=lambda t: -dloop(1 - t)))
    assert np.linalg.norm(Phi_cw - 1e-4 * F) < 0.03 * np.linalg.norm(1e-4 * F)


def test_c4_commutator_sign_distinguishes_body_convention():
    """For a constant connection only the -A_a x A_b term survives: the small loop picks the
    body-convention sign; the spatial-convention F would have the opposite sign."""
    rot = Rotors(J=(0.5, 0.7))
    F_body = curvature(rot.connection, np.zeros(2), 0, 1)
    eps = 0.01
    loop, dloop = square(np.zeros(2), eps)
    Phi = so3.log(holonomy(rot.connection, loop, n=64, dloop=dloop))
    assert np.linalg.norm(Phi + eps**2 * F_body) < 0.02 * np.linalg.norm(eps**2 * F_body)
    assert np.linalg.norm(Phi - eps**2 * F_body) > 1.5 * np.linalg.norm(eps**2 * F_body)


def test_c5_one_joint_loop_gives_no_rotation_and_rotor_open_path():
    # one-dimensional shape space: any closed loop (there and back) -> identity
    conn1 = asm.connection_from_shape(M, lambda q: shape3(np.array([q[0], 0.7 * q[0] ** 2])))
    H = holonomy(
        conn1,
        lambda tau: np.array([0.8 * np.sin(2 * np.pi * tau) + 0.3 * np.sin(6 * np.pi * tau)]),
        n=600,
    )
    assert so3.angle_between(H, np.eye(3)) < 1e-10
    # single rotor about a principal axis: open path Delta theta = -(J/I) Delta phi
    rot = Rotors(I=(2.0, 3.0, 4.0), J=(0.3,), axes=((0, 0, 1),))
    dphi = 2.5
    H = holonomy(rot.connection, lambda tau: np.array([dphi * tau**2]), n=50)
    assert np.allclose(so3.log(H), [0, 0, -(0.3 / 4.0) * dphi], atol=1e-13)
    # moving one rotor of C3 out and back alone: no net rotation
    rot3 = Rotors()
    H = holonomy(rot3.connection, lambda tau: np.array([np.sin(2 * np.pi * tau), 0.0]), n=100)
    assert so3.angle_between(H, np.eye(3)) < 1e-14


def test_c5_stokes_planar_loop_integral_equals_area_integral_of_curl():
    tt = Turntable()
    c, rad = np.array([0.6, 0.5]), 0.25

    def loop(tau):
        return c + rad * np.array([np.cos(2 * np.pi * tau), np.sin(2 * np.pi * tau)])

    def dloop(tau):
        return 2 * np.pi * rad * np.array([-np.sin(2 * np.pi * tau), np.cos(2 * np.pi * tau)])

    theta = so3.log(holonomy(tt.connection, loop, n=400, dloop=dloop))[2]
    # area integral of F_r,phi with F from the finite-difference curvature (not the closed form)
    # (Gauss-Legendre in rho, trapezoid in angle: both spectrally accurate here)
    x, wx = np.polynomial.legendre.leggauss(10)
    rhos, wr = 0.5 * rad * (x + 1), 0.5 * rad * wx
    angs = np.arange(24) * 2 * np.pi / 24
    area = sum(
        wr[i]
        * rhos[i]
        * (2 * np.pi / 24)
        * curvature(tt.connection, c + rhos[i] * np.array([np.cos(a), np.sin(a)]), 0, 1)[2]
        for i in range(len(rhos))
        for a in angs
    )
    assert abs(theta + area) < 1e-8 * abs(area)
    assert abs(theta) > 0.01
