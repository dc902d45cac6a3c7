"""Attitude integration accuracy on closed-form cases (C1, C3) at 500 Hz, streaming and batch."""

import numpy as np
import pytest
from helpers.cases import Rotors, Turntable, timed_polygon
from scipy.integrate import quad, solve_ivp

from gauge_ros.errors import BadInputError
from gauge_ros.gauge import (
    AttitudeIntegrator,
    holonomy,
    integrate_attitude,
    integrate_shape_path,
    so3,
)

HZ = 500


def _c1_loop(hz=HZ, side=1.0):
    tt = Turntable()
    corners = [[0.3, 0.0], [0.9, 0.0], [0.9, 1.5], [0.3, 1.5], [0.3, 0.0]]
    t = np.arange(0, int(4 * side * hz) + 1) / hz
    q, qd = timed_polygon(corners, t, side)
    return tt, t, q, qd


def _c3_loop(eps, hz=HZ, side=1.0):
    rot = Rotors()
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]) * eps
    t = np.arange(0, int(4 * side * hz) + 1) / hz
    q, qd = timed_polygon(corners, t, side)
    return rot, t, q, qd


def test_c1_exact_number_with_and_without_velocities():
    tt, t, q, qd = _c1_loop()
    exact = tt.rectangle_rotation(0.3, 0.9, 1.5)
    assert round(exact, 5) == -0.36779
    R = integrate_shape_path(tt.connection, t, q, qd)
    Rp = integrate_shape_path(tt.connection, t, q)
    Rx = so3.exp([0, 0, exact])
    assert so3.angle_between(R[-1], Rx) <= 1e-6
    assert so3.angle_between(Rp[-1], Rx) <= 1e-4
    # rotation is about +z, negative (sign check against the closed form)
    assert so3.log(R[-1])[2] < 0


def test_c3_nonabelian_exact_product_of_exponentials():
    for eps in (0.05, 1.0):
        rot, t, q, qd = _c3_loop(eps)
        Rex = rot.square_rotation(eps)
        R = integrate_shape_path(rot.connection, t, q, qd)
        Rp = integrate_shape_path(rot.connection, t, q)
        assert so3.angle_between(R[-1], Rex) <= 1e-6
        assert so3.angle_between(Rp[-1], Rex) <= 1e-4
    # test-cases.md: leading order eps^2 J1 J2/(I1 I2) about +z; J1 J2/(I1 I2) = 3.3333e-3
    rot = Rotors()
    assert abs(rot.J[0] * rot.J[1] / (2.0 * 3.0) - 3.3333e-3) < 1e-7
    eps = 0.05
    w = so3.log(rot.square_rotation(eps))
    assert abs(w[2] - eps**2 * 3.33333333e-3) < 1e-3 * eps**2 * 3.3333e-3
    assert abs(w[0]) + abs(w[1]) < 0.01 * abs(w[2])


def _generic_c1(hz=HZ, T=3.0):
    """Open, non-periodic path (nonzero rates at both ends):
    exact theta(T) = -int A_phi(r) phidot dt."""
    tt = Turntable()

    def r(t):
        return 0.6 + 0.3 * np.sin(1.3 * t)

    def rd(t):
        return 0.39 * np.cos(1.3 * t)

    def ph(t):
        return 1.2 * np.sin(0.9 * t + 0.4) + 0.5 * t

    def phd(t):
        return 1.08 * np.cos(0.9 * t + 0.4) + 0.5

    exact = -quad(lambda t: tt.A_phi(r(t)) * phd(t), 0, T, epsabs=1e-14, epsrel=1e-14)[0]
    t = np.arange(0, int(T * hz) + 1) / hz
    return tt, t, np.stack([r(t), ph(t)], 1), np.stack([rd(t), phd(t)], 1), so3.exp([0, 0, exact])


def _generic_c3(hz=HZ, T=3.0):
    """Non-abelian rotors, generic path; reference: quaternion ODE by scipy DOP853 (rtol 1e-13)."""
    rot = Rotors(J=(0.8, 1.1))

    def qf(t):
        return np.stack([1.5 * np.sin(2 * t), 1.2 * np.sin(1.7 * t + 1) + 0.3 * t], -1)

    def qdf(t):
        return np.stack([3 * np.cos(2 * t), 2.04 * np.cos(1.7 * t + 1) + 0.3 + 0 * t], -1)

    def f(t, y):
        w = -rot.A @ qdf(t)
        return 0.5 * so3.quat_multiply(y / np.linalg.norm(y), np.r_[0.0, w])

    sol = solve_ivp(f, (0, T), [1.0, 0, 0, 0], method="DOP853", rtol=1e-13, atol=1e-14)
    t = np.arange(0, int(T * hz) + 1) / hz
    return rot, t, qf(t), qdf(t), so3.matrix_from_quat(sol.y[:, -1])


@pytest.mark.parametrize("case", [_generic_c1, _generic_c3])
def test_generic_paths_500hz_accuracy_and_naive_euler(case):
    sys_, t, q, qd, Rref = case()
    assert np.linalg.norm(so3.log(Rref)) > 0.1  # a sizeable rotation
    e_rk = so3.angle_between(integrate_shape_path(sys_.connection, t, q, qd)[-1], Rref)
    e_pos = so3.angle_between(integrate_shape_path(sys_.connection, t, q)[-1], Rref)
    e_eu = so3.angle_between(
        integrate_shape_path(sys_.connection, t, q, qd, method="euler")[-1], Rref
    )
    Om = np.array([sys_.connection(a) @ b for a, b in zip(q, qd)])
    it = AttitudeIntegrator()
    for k in range(t.size):
        it.push(t[k], Om[k])
    e_st = so3.angle_between(it.R, Rref)
    e_batch = so3.angle_between(integrate_attitude(t, Om)[-1], Rref)
    assert e_rk <= 1e-6 and e_batch <= 1e-6 and e_st <= 1e-6
    assert e_pos <= 1e-4
    assert e_eu > 1e-5 and e_eu > 1e3 * max(
        e_rk, e_st
    )  # naive first order: orders of magnitude worse


def test_batch_integrate_attitude_from_Omega_samples():
    tt, t, q, qd = _c1_loop()
    Om = np.array([tt.connection(a) @ b for a, b in zip(q, qd)])
    Rx = so3.exp([0, 0, tt.rectangle_rotation(0.3, 0.9, 1.5)])
    assert so3.angle_between(integrate_attitude(t, Om)[-1], Rx) <= 1e-6
    # with the exact derivative dOmega/dt = A_phi'(r) rdot phidot + A_phi phiddot (numerical here)
    R0 = so3.exp([0.1, 0.2, 0.3])
    R = integrate_attitude(t, Om, R0=R0)
    assert so3.angle_between(R[-1], R0 @ Rx) <= 1e-6


def test_streaming_integrator_accuracy_and_state():
    tt, t, q, qd = _c1_loop()
    Om = np.array([tt.connection(a) @ b for a, b in zip(q, qd)])
    Rx = so3.exp([0, 0, tt.rectangle_rotation(0.3, 0.9, 1.5)])
    it = AttitudeIntegrator()
    for k in range(t.size):
        R = it.push(t[k], Om[k])
    assert so3.angle_between(R, Rx) <= 1e-6
    assert np.allclose(it.R, R) and it.t == t[-1] and it.n_samples == t.size
    assert np.allclose(so3.matrix_from_quat(it.quaternion), R)
    assert np.allclose(it.omega, -Om[-1])
    # C3 at eps = 1 (non-abelian)
    rot, t3, q3, qd3 = _c3_loop(1.0)
    Om3 = (rot.A @ qd3.T).T
    it.reset()
    for k in range(t3.size):
        it.push(t3[k], Om3[k])
    assert so3.angle_between(it.R, rot.square_rotation(1.0)) <= 1e-6


def test_streaming_bad_input():
    it = AttitudeIntegrator()
    it.push(0.0, [0, 0, 1.0])
    it.push(0.01, [0, 0, 1.0])
    R = it.R
    with pytest.raises(BadInputError, match="backwards"):
        it.push(0.005, [0, 0, 1.0])
    with pytest.raises(BadInputError, match="NaN"):
        it.push(0.02, [np.nan, 0, 1.0])
    assert np.allclose(it.R, R) and it.t == 0.01
    it.push(0.01, [0, 0, 5.0])  # duplicate stamp ignored
    assert np.allclose(it.R, R)
    with pytest.raises(BadInputError):
        integrate_attitude([0.0, 0.0, 1.0], np.zeros((3, 3)))


def test_holonomy_c1_and_c3():
    tt = Turntable()
    corners = np.array([[0.3, 0.0], [0.9, 0.0], [0.9, 1.5], [0.3, 1.5], [0.3, 0.0]])

    def loop(tau):
        q, _ = timed_polygon(corners, np.atleast_1d(tau * 4.0))
        return q[0]

    H = holonomy(tt.connection, loop, n=400)
    assert abs(so3.log(H)[2] - tt.rectangle_rotation(0.3, 0.9, 1.5)) < 1e-8
    rot = Rotors()
    H3 = holonomy(
        rot.connection,
        lambda tau: timed_polygon(
            corners * 0 + np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]) * 0.5,
            np.atleast_1d(tau * 4.0),
        )[0][0],
        n=400,
    )
    assert so3.angle_between(H3, rot.square_rotation(0.5)) < 1e-9


def _c1_polygon_exact(tt, verts):
    """theta of a closed polygon in (r, phi) for C1: -sum over sides of int A_phi(r) dphi
    along the straight side (40-point Gauss-Legendre, spectrally accurate for this smooth
    rational integrand; the closed form A_phi = 2 m r^2 / (I_b + 2 m r^2))."""
    x, wx = np.polynomial.legendre.leggauss(40)
    x, wx = 0.5 * (x + 1), 0.5 * wx
    total = 0.0
    for p, q in zip(verts[:-1], verts[1:]):
        d = q - p
        total -= float(wx @ tt.A_phi(p[0] + x * d[0])) * d[1]
    return total


def test_holonomy_of_a_polygon_needs_its_corners_and_then_converges_at_fourth_order():
    """A polygon traversed at constant speed per side is not C^1 at its vertices.  On one
    uniform grid the error stays ~1e-3 (O(1/n) at best); split at the corners (``corners=``) it
    is O(n^-4), with finite differences or with the exact dloop."""
    tt = Turntable()
    verts = np.array([[0.3, 0.0], [0.9, 0.2], [0.8, 1.5], [0.4, 1.1], [0.3, 0.0]])
    knots = np.array([0.0, 0.19, 0.47, 0.8, 1.0])  # vertex times, off any uniform grid

    def loop(tau):
        k = min(int(np.searchsorted(knots, tau, side="right")) - 1, 3)
        x = (tau - knots[k]) / (knots[k + 1] - knots[k])
        return verts[k] + x * (verts[k + 1] - verts[k])

    def dloop(tau):
        k = min(int(np.searchsorted(knots, tau, side="right")) - 1, 3)
        return (verts[k + 1] - verts[k]) / (knots[k + 1] - knots[k])

    exact = _c1_polygon_exact(tt, verts)
    assert abs(exact) > 0.1
    plain, split, split_d = [], [], []
    for n in (40, 80, 160):
        plain.append(abs(so3.log(holonomy(tt.connection, loop, n=n))[2] - exact))
        H = holonomy(tt.connection, loop, n=n, corners=knots[1:-1])
        split.append(abs(so3.log(H)[2] - exact))
        Hd = holonomy(tt.connection, loop, n=n, dloop=dloop, corners=knots[1:-1])
        split_d.append(abs(so3.log(Hd)[2] - exact))
    print("polygon errors plain / corners / corners+dloop:", plain, split, split_d)
    # one grid across the kinks: at best first order (irregular, the kinks sit anywhere in a step)
    assert min(plain) > 1e-4 and plain[-1] > 1e5 * split[-1]
    assert split[-1] < 1e-9 and split_d[-1] < 1e-9
    assert split[0] / split[1] > 10 and split[1] / split[2] > 10  # 12, 16: fourth order
    assert split_d[0] / split_d[1] > 10 and split_d[1] / split_d[2] > 10
    with pytest.raises(BadInputError, match="corners"):
        holonomy(tt.connection, loop, n=10, corners=[1.5])


@pytest.mark.parametrize('seed', range(6))
def test_hermite_interpolant_has_the_bits_of_scipys(seed):
    """The shape interpolant along (q, qdot) is computed without scipy.interpolate (start-up of
    ``gauge-ros plan``) but must give scipy's ``CubicHermiteSpline`` values and derivative bit
    for bit: at the samples, the mid-steps, random points and outside the samples, with -0.0
    in the data, for (N, n) and (N,) samples."""
    from scipy.interpolate import CubicHermiteSpline  # noqa: PLC0415 - the oracle only

    from gauge_ros.gauge.attitude import _shape_interpolant  # noqa: PLC0415 - private helper

    rng = np.random.default_rng(seed)
    N, n = int(rng.integers(2, 400)), int(rng.integers(1, 13))
    t = np.cumsum(rng.uniform(1e-3, 0.2, N)) - 3.0 if seed % 2 else np.linspace(0, 6, N)
    q = rng.normal(size=(N, n)) * 10.0 ** rng.uniform(-2, 2)
    qd = rng.normal(size=(N, n)) * 10.0 ** rng.uniform(-2, 2)
    q[rng.random((N, n)) < 0.2], qd[rng.random((N, n)) < 0.2] = -0.0, 0.0
    x = np.concatenate([t, 0.5 * (t[1:] + t[:-1]), rng.uniform(t[0] - 1, t[-1] + 1, 64)])
    for y, dy in ((q, qd), (q[:, 0], qd[:, 0])):
        ref = CubicHermiteSpline(t, y, dy)
        pos, vel = _shape_interpolant(t, y, dy)
        for a, b in ((ref(x), pos(x)), (ref.derivative()(x), vel(x)), (ref(x[1]), pos(x[1]))):
            b = np.asarray(b)
            assert b.shape == a.shape and b.dtype == a.dtype
            assert a.tobytes() == b.tobytes()
