"""Gauge covariance (paper eqs. (12)-(14)) and reference-frame choices (body, principal axes,
Eckart)."""

import numpy as np
import pytest

from gauge_ros.gauge import RigidBodies, holonomy, lie, so3
from gauge_ros.gauge import assembly as asm
from gauge_ros.gauge import gauge as G

rng = np.random.default_rng(7)
M = np.array([1.0, 1.5, 0.7, 1.2, 0.9])
S0 = rng.normal(size=(5, 3))
B1, B2 = rng.normal(size=(5, 3)) * 0.4, rng.normal(size=(5, 3)) * 0.4


def shape3(q):
    """A 2-parameter family of 3D shapes of 5 masses."""
    q = np.asarray(q, float)
    return S0 + np.sin(q[0]) * B1 + np.sin(q[1]) * B2 + 0.3 * q[0] * q[1] * np.roll(S0, 1, axis=0)


def Ufn(q):
    """A shape-dependent gauge transformation U(q)."""
    q = np.asarray(q, float)
    return so3.exp([0.7 * np.sin(q[0]) + 0.2, 0.4 * q[1] * q[0], -0.9 * np.cos(q[1])])


def d_dt(f, t, h=1e-4):
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)


def qpath(t):
    return np.array([0.4 + 0.5 * np.sin(1.3 * t), -0.2 + 0.6 * np.cos(0.8 * t)])


def Rpath(t):
    return so3.exp([0.3 * t, -0.5 * np.sin(t), 0.2 + 0.1 * t * t])


@pytest.mark.parametrize("t", [0.0, 0.7, 2.1])
def test_gauge_covariance(t):
    def s(tt):
        return asm.center(M, shape3(qpath(tt)))

    def U(tt):
        return Ufn(qpath(tt))

    st, sdt = s(t), d_dt(s, t)
    Ut, Udt = U(t), d_dt(U, t)
    R, Rd = Rpath(t), d_dt(Rpath, t)
    w = so3.vee(R.T @ Rd)
    Om = asm.gauge_potential(M, st, sdt)
    I = asm.locked_inertia(M, st)
    L = R @ (I @ (w + Om))

    # new gauge, everything recomputed directly from s' = U^-1 s and R' = R U
    def s2(tt):
        return G.transform_shape(s(tt), U(tt))

    def R2(tt):
        return G.transform_attitude(Rpath(tt), U(tt))

    st2, sdt2 = s2(t), d_dt(s2, t)
    assert np.allclose(sdt2, G.transform_shape_velocity(st, sdt, Ut, Udt), atol=1e-9)
    w2_direct = so3.vee(R2(t).T @ d_dt(R2, t))
    Om2_direct = asm.gauge_potential(M, st2, sdt2)
    I2 = asm.locked_inertia(M, st2)
    assert np.allclose(I2, G.transform_locked_inertia(I, Ut), atol=1e-12)
    # L unchanged
    assert np.allclose(R2(t) @ (I2 @ (w2_direct + Om2_direct)), L, atol=1e-8)
    # omega and Omega pick up +k and -k; their sum is covariant
    k = G.frame_rate(Ut, Udt)
    assert np.linalg.norm(k) > 0.05
    assert np.allclose(w2_direct, G.transform_omega(w, Ut, Udt), atol=1e-8)
    assert np.allclose(Om2_direct, G.transform_gauge_potential(Om, Ut, Udt), atol=1e-8)
    assert not np.allclose(Om2_direct, Ut.T @ Om, atol=1e-3)  # the inhomogeneous term is there
    assert np.allclose(w2_direct + Om2_direct, Ut.T @ (w + Om), atol=1e-8)


def test_gauge_covariance_4d():
    D = 4
    m = rng.uniform(0.5, 2, 6)
    base = rng.normal(size=(6, D))
    dirs = rng.normal(size=(6, D))

    def s(t):
        return asm.center(m, base + np.sin(t) * dirs)

    def U(t):
        return lie.expm(np.array([0.3, -0.2, 0.5, 0.1, 0.4, -0.6]) * np.sin(0.7 * t + 0.2), D)

    t = 0.4
    st, sdt, Ut, Udt = s(t), d_dt(s, t), U(t), d_dt(U, t)
    Om = asm.gauge_potential(m, st, sdt)

    def s2(tt):
        return G.transform_shape(s(tt), U(tt))

    Om2 = asm.gauge_potential(m, s2(t), d_dt(s2, t))
    assert np.allclose(Om2, G.transform_gauge_potential(Om, Ut, Udt), atol=1e-8)
    I2 = asm.locked_inertia(m, s2(t))
    assert np.allclose(I2, G.transform_locked_inertia(asm.locked_inertia(m, st), Ut), atol=1e-12)


def test_body_frame_of_rigid_bodies_keeps_L():
    N = 3
    m = np.array([2.0, 1.0, 1.5])
    p = rng.normal(size=(N, 3))
    v = rng.normal(size=(N, 3))
    inert = np.array([np.diag(rng.uniform(0.1, 0.5, 3)) for _ in range(N)])
    orient = so3.exp(rng.normal(size=(N, 3)))
    inert = np.einsum("jab,jbc,jdc->jad", orient, inert, orient)  # in reference axes
    nu = rng.normal(size=(N, 3))
    b = RigidBodies(m, p, v, inert, nu)
    w = rng.normal(size=3)
    Lb = b.angular_momentum_body(w)
    U, k = G.body_frame(orient, 1, nu)
    b2 = G.transform_bodies(b, U, k)
    assert np.allclose(b2.spins[1], 0, atol=1e-14)  # body 1 is at rest in its own frame
    w2 = U.T @ w + k
    assert np.allclose(b2.angular_momentum_body(w2), U.T @ Lb, atol=1e-12)
    assert np.allclose(w2 + b2.gauge_potential(), U.T @ (w + b.gauge_potential()), atol=1e-12)
    assert abs(b2.kinetic_energy(w2) - b.kinetic_energy(w)) < 1e-12


def _conn(shape_fn):
    return asm.connection_from_shape(M, shape_fn)


def test_holonomy_independent_of_reference_frame_up_to_conjugation():
    def loop(tau):
        return np.array([0.3 + 0.5 * np.cos(2 * np.pi * tau), 0.1 + 0.4 * np.sin(2 * np.pi * tau)])

    H = holonomy(_conn(shape3), loop, n=200)
    assert np.linalg.norm(so3.log(H)) > 1e-3
    q0 = loop(0.0)

    # (a) an arbitrary shape-dependent gauge
    def sh_a(q):
        return shape3(q) @ Ufn(q)

    Ha = holonomy(_conn(sh_a), loop, n=200)
    Ua = Ufn(q0)
    assert np.allclose(Ha, Ua.T @ H @ Ua, atol=1e-9)
    # (b) Eckart frame about the starting shape
    ref = asm.center(M, shape3(q0))

    def Ue(q):
        return G.eckart_frame(M, shape3(q), ref)

    He = holonomy(_conn(lambda q: asm.center(M, shape3(q)) @ Ue(q)), loop, n=200)
    assert np.allclose(He, Ue(q0).T @ H @ Ue(q0), atol=1e-9)
    # (c) principal axes (eigenvalues stay separated on this loop)
    # (the canonical sign rule alone can flip an axis where two components tie: follow a fixed
    # nearby frame with `previous` to stay on one continuous branch)
    Uref = G.principal_axes_frame(asm.inertia_tensor(M, shape3(q0)))[0]

    def Up(q):
        return G.principal_axes_frame(asm.inertia_tensor(M, shape3(q)), previous=Uref)[0]

    # (on a smaller loop: the frame must stay within 90 degrees of Uref for the matching)
    def small(tau):
        return np.array([0.5 + 0.2 * np.cos(2 * np.pi * tau), 0.1 + 0.2 * np.sin(2 * np.pi * tau)])

    Hs = holonomy(_conn(shape3), small, n=200)
    Uref = G.principal_axes_frame(asm.inertia_tensor(M, shape3(small(0.0))))[0]
    Hp = holonomy(_conn(lambda q: asm.center(M, shape3(q)) @ Up(q)), small, n=200)
    U0 = Up(small(0.0))
    assert np.allclose(Hp, U0.T @ Hs @ U0, atol=1e-9)
    assert abs(np.linalg.norm(so3.log(Hp)) - np.linalg.norm(so3.log(Hs))) < 1e-9
    # rotation angle itself is gauge invariant
    for Hx in (Ha, He):
        assert abs(np.linalg.norm(so3.log(Hx)) - np.linalg.norm(so3.log(H))) < 1e-9


def test_eckart_frame_condition_and_zero_potential_at_reference():
    ref = asm.center(M, shape3([0.2, 0.3]))
    Rtrue = so3.exp([0.4, -1.1, 2.0])
    s = ref @ Rtrue.T + 1e-3 * rng.normal(size=ref.shape)
    U = G.eckart_frame(M, s, ref)
    s2 = G.transform_shape(asm.center(M, s), U)
    X = (ref * M[:, None]).T @ s2
    assert np.allclose(X - X.T, 0, atol=1e-12)  # Eckart condition sum m r x s' = 0
    assert so3.angle_between(U, Rtrue) < 1e-2
    assert abs(np.linalg.det(U) - 1) < 1e-12

    # Omega in the Eckart gauge vanishes at the reference shape (paper Sec. 3.2)
    def sh(q):
        return asm.center(M, shape3(q)) @ G.eckart_frame(M, shape3(q), ref)

    A = _conn(sh)(np.array([0.2, 0.3]))
    assert np.abs(A).max() < 1e-8
    assert np.abs(_conn(shape3)(np.array([0.2, 0.3]))).max() > 1e-2
    # any D: 4D Kabsch recovers a rotation
    m4 = rng.uniform(0.5, 2, 7)
    r4 = asm.center(m4, rng.normal(size=(7, 4)))
    Q = lie.expm(rng.normal(size=6), 4)
    assert np.allclose(G.eckart_frame(m4, r4 @ Q.T, r4), Q, atol=1e-10)


def test_principal_axes_continuity_and_ordering():
    q = np.linspace(0, 2, 200)
    Is = np.array([asm.inertia_tensor(M, shape3([a, 0.5 * a])) for a in q])
    Us, ev = G.principal_axes_path(Is)
    assert np.all(np.diff(ev, axis=1)[0] > 0)
    for k in range(len(q)):
        assert np.allclose(Us[k].T @ Is[k] @ Us[k], np.diag(ev[k]), atol=1e-10)
        assert abs(np.linalg.det(Us[k]) - 1) < 1e-12
    steps = [so3.angle_between(Us[k], Us[k + 1]) for k in range(len(q) - 1)]
    assert max(steps) < 0.1  # no 180-degree flips or axis swaps
    # `previous` fixes the branch: signs and order follow it (det stays +1)
    U0, ev0 = G.principal_axes_frame(Is[0])
    flipped = U0 @ np.diag([-1.0, 1.0, 1.0])
    U1, ev1 = G.principal_axes_frame(Is[0], previous=flipped[:, [1, 0, 2]])
    assert np.allclose(U1, flipped[:, [1, 0, 2]], atol=1e-12) and np.allclose(ev1, ev0[[1, 0, 2]])
