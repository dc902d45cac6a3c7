"""C2 (planar three-body problem, D = 2, shape sphere) and C7 (Kane-Scher falling cat)."""

import numpy as np
import pytest
from helpers.cases import KaneScherCat, smoothstep5

from gauge_ros.gauge import assembly as asm
from gauge_ros.gauge import holonomy, integrate_shape_path, so3

# ------------------------------------------------------------------------------------ C2
MASSES = np.array([1.0, 2.0, 1.5])


def positions_from_shape_sphere(w, m=MASSES):
    """Planar positions (3, 2) about the CoM for shape-sphere point w (gauge: z1 real > 0)."""
    m1, m2, m3 = m
    M = m.sum()
    mu1 = m1 * m2 / (m1 + m2)
    mu2 = m3 * (m1 + m2) / M
    I = np.linalg.norm(w)
    z1 = np.sqrt((I + w[0]) / 2)
    z2 = (w[1] + 1j * w[2]) / (2 * z1)
    c12 = -z2 / np.sqrt(mu2) * m3 / M
    r3 = c12 + z2 / np.sqrt(mu2)
    r1 = c12 - m2 / (m1 + m2) * z1 / np.sqrt(mu1)
    r2 = c12 + m1 / (m1 + m2) * z1 / np.sqrt(mu1)
    r = np.array([r1, r2, r3])
    return np.stack([r.real, r.imag], axis=1)


def shape_sphere_point(x, m=MASSES):
    """w = (|z1|^2 - |z2|^2, 2 Re(conj(z1) z2), 2 Im(conj(z1) z2)) from positions (3, 2)."""
    m1, m2, m3 = m
    M = m.sum()
    r = x[:, 0] + 1j * x[:, 1]
    z1 = np.sqrt(m1 * m2 / (m1 + m2)) * (r[1] - r[0])
    z2 = np.sqrt(m3 * (m1 + m2) / M) * (r[2] - (m1 * r[0] + m2 * r[1]) / (m1 + m2))
    p = np.conj(z1) * z2
    return np.array([abs(z1) ** 2 - abs(z2) ** 2, 2 * p.real, 2 * p.imag])


def _planar_angle(H):
    return np.arctan2(H[1, 0], H[0, 0])


def _wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


def test_c2_shape_map_roundtrip_and_inertia():
    w = np.array([0.3, -0.5, 0.7])
    x = positions_from_shape_sphere(w)
    assert np.allclose(MASSES @ x, 0, atol=1e-14)
    assert np.allclose(shape_sphere_point(x), w, atol=1e-13)
    # |w| = I = sum m |s|^2 (the D = 2 locked inertia, 1 x 1)
    assert abs(asm.locked_inertia(MASSES, x)[0, 0] - np.linalg.norm(w)) < 1e-13


def _cap_loop(axis, half_angle, size=lambda tau: 1.0):
    c = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(c, [0.0, 0.0, 1.0]) if abs(c[2]) < 0.9 else np.cross(c, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(c, e1)

    def loop(tau):
        ph = 2 * np.pi * tau
        return size(tau) * (
            np.cos(half_angle) * c + np.sin(half_angle) * (np.cos(ph) * e1 + np.sin(ph) * e2)
        )

    return loop


@pytest.mark.parametrize(
    "axis,half_angle", [((0, 0, 1), 1.0), ((0.3, -0.4, 0.8), 0.6), ((0.2, 0.9, 0.3), 1.2)]
)
def test_c2_three_body_loop_rotates_by_minus_half_solid_angle(axis, half_angle):
    conn = asm.connection_from_shape(MASSES, positions_from_shape_sphere)
    assert conn(np.array([0.3, -0.5, 0.7])).shape == (1, 3)  # so(2): one pair label
    # the loop on the shape sphere with its overall size changing (must not matter)
    loop = _cap_loop(axis, half_angle, size=lambda tau: 1.0 + 0.3 * np.sin(6 * np.pi * tau))
    H = holonomy(conn, loop, n=300)
    np.asarray(axis, float) / np.linalg.norm(axis)
    solid = 2 * np.pi * (1 - np.cos(half_angle))  # cap, counter-clockwise about c
    # the core's connection on the loop is the closed-form monopole potential of the shape
    # sphere in the gauge z1 real > 0 (Dirac string along -w1; I^S = |w|, L^S = Im(z2* dz2)):
    # A(w) dw = (w2 dw3 - w3 dw2) / (2 |w| (|w| + w1))
    for tau in np.linspace(0, 1, 7):
        w = loop(tau)
        r = np.linalg.norm(w)
        monopole = np.array([0.0, -w[2], w[1]]) / (2 * r * (r + w[0]))
        assert np.allclose(conn(w)[0], monopole, atol=1e-9)
    assert abs(_wrap(_planar_angle(H) + solid / 2)) < 1e-9
    # fixed size gives the same rotation
    H1 = holonomy(conn, _cap_loop(axis, half_angle), n=300)
    assert abs(_wrap(_planar_angle(H1) - _planar_angle(H))) < 1e-9


def test_c2_spherical_triangle_solid_angle_independent_formula():
    conn = asm.connection_from_shape(MASSES, positions_from_shape_sphere)
    P = [
        np.array(v, float) / np.linalg.norm(v)
        for v in ([0.2, 0.1, 1.0], [0.9, 0.2, 0.4], [0.1, 0.9, 0.5])
    ]
    a, b, c = P
    # Van Oosterom-Strackee: tan(Omega/2) = a.(b x c) / (1 + a.b + b.c + c.a)
    solid = 2 * np.arctan2(a @ np.cross(b, c), 1 + a @ b + b @ c + c @ a)
    assert solid > 0  # a -> b -> c counter-clockwise about +w3 side

    def slerp(p, q, x):
        om = np.arccos(np.clip(p @ q, -1, 1))
        return (np.sin((1 - x) * om) * p + np.sin(x * om) * q) / np.sin(om)

    def loop(tau):
        k = min(int(tau * 3), 2)
        x = smoothstep5(tau * 3 - k)[0]
        return slerp(P[k], P[(k + 1) % 3], x) * (2.0 + np.cos(2 * np.pi * tau))

    H = holonomy(conn, loop, n=450)
    assert abs(_wrap(_planar_angle(H) + solid / 2)) < 1e-8


def test_c2_gauge_choice_does_not_change_planar_holonomy():
    """A different reference shape per shape (rotate every configuration by a shape-dependent
    angle) leaves the closed-loop rotation unchanged (so(2) is abelian)."""

    def shape_b(w):
        x = positions_from_shape_sphere(w)
        a = 0.7 * np.sin(w[1]) + w[2] ** 2
        Rm = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return x @ Rm

    loop = _cap_loop((0.3, -0.4, 0.8), 0.6)
    Ha = holonomy(asm.connection_from_shape(MASSES, positions_from_shape_sphere), loop, n=400)
    Hb = holonomy(asm.connection_from_shape(MASSES, shape_b), loop, n=400)
    assert abs(_wrap(_planar_angle(Ha) - _planar_angle(Hb))) < 1e-9


# ------------------------------------------------------------------------------------ C7
def test_c7_rigid_body_cat_matches_transcribed_kane_scher_equation():
    """Core (RigidBodies cat, no-twist joint) vs the transcribed eq. (5), several parameters."""
    for alpha, beta, JI in [(0.3, 0.9, 0.25), (0.5, 1.1, 0.6), (np.radians(30), 1.2, 0.25)]:
        cat = KaneScherCat(J_over_I=JI, d=0.4)

        def loop(tau, alpha=alpha, beta=beta):
            return KaneScherCat.shape_of_theta(2 * np.pi * tau, alpha, beta)[0]

        H = holonomy(cat.connection, loop, n=300)
        w = so3.log(H)
        assert abs(w[0]) + abs(w[2]) < 1e-10  # turns about the spine chord y only
        psi = KaneScherCat.ks_turn(alpha, beta, JI)
        assert abs(_wrap(w[1] - psi)) < 1e-8


def test_c7_cat_turns_over_by_pi_at_500hz():
    alpha, JI = np.radians(30), 0.25
    beta = KaneScherCat.beta_for_flip(alpha, JI)
    assert abs(KaneScherCat.ks_turn(alpha, beta, JI) - np.pi) < 1e-10
    cat = KaneScherCat(J_over_I=JI, d=0.5)
    T, hz = 1.5, 500
    t = np.arange(0, int(T * hz) + 1) / hz
    sg, dsg = smoothstep5(t / T)
    th, thd = 2 * np.pi * sg, 2 * np.pi * dsg / T
    q = KaneScherCat.shape_of_theta(th, alpha, beta)
    h = 1e-5
    dq = (
        -KaneScherCat.shape_of_theta(th + 2 * h, alpha, beta)
        + 8 * KaneScherCat.shape_of_theta(th + h, alpha, beta)
        - 8 * KaneScherCat.shape_of_theta(th - h, alpha, beta)
        + KaneScherCat.shape_of_theta(th - 2 * h, alpha, beta)
    ) / (12 * h)
    qd = dq * thd[:, None]
    flip = so3.exp([0.0, np.pi, 0.0])
    R = integrate_shape_path(cat.connection, t, q, qd)
    assert so3.angle_between(R[-1], flip) <= 1e-6
    Rp = integrate_shape_path(cat.connection, t, q)
    assert so3.angle_between(Rp[-1], flip) <= 1e-4
    # zero angular momentum along the way (brute force from the bodies, inertial frame)
    for k in (100, 400):
        b = cat.bodies(q[k], qd[k])
        w = -b.gauge_potential()
        assert np.allclose(R[k] @ b.angular_momentum_body(w), 0, atol=1e-12)


def test_c7_cat_angular_velocities_match_finite_differences():
    cat = KaneScherCat()
    q, qd = np.array([0.7, 0.9]), np.array([0.3, -0.8])
    h = 1e-6
    RAp, RBp = cat.orientations(q + h * qd)
    RAm, RBm = cat.orientations(q - h * qd)
    RA, RB = cat.orientations(q)
    b = cat.bodies(q, qd)
    assert np.allclose(b.spins[0], so3.vee((RAp - RAm) / (2 * h) @ RA.T), atol=1e-8)
    assert np.allclose(b.spins[1], so3.vee((RBp - RBm) / (2 * h) @ RB.T), atol=1e-8)
    # no twist: relative rotation is about an axis normal to both halves
    rel = so3.log(RB @ RA.T)
    a, bb = RA @ [0, -1, 0], RB @ [0, 1, 0]
    assert abs(rel @ a) < 1e-12 and abs(rel @ bb) < 1e-12
