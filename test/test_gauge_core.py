"""gauge core basics: SO(3), so(D) pair labels, assemblies in D = 2, 3, 4, rigid bodies."""

import numpy as np
import pytest
import scipy.linalg

from gauge_ros.errors import DegenerateInertiaError, GaugeRosError
from gauge_ros.gauge import RigidBodies, lie, so3
from gauge_ros.gauge import assembly as asm

rng = np.random.default_rng(42)


@pytest.mark.parametrize("theta", [0.0, 1e-12, 1e-7, 1e-3, 0.7, 2.5, np.pi - 1e-7, np.pi])
def test_exp_log_roundtrip_near_0_and_pi(theta):
    for _ in range(5):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        R = so3.exp(theta * a)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-15)
        w = so3.log(R)
        assert abs(np.linalg.norm(w) - theta) < 1e-12
        if theta < np.pi - 1e-6:
            assert np.allclose(w, theta * a, atol=1e-12 * max(theta, 1e-300) + 1e-300)
        assert np.abs(so3.exp(w) - R).max() < 1e-14


def test_exp_matches_scipy_expm_and_hat_is_cross():
    w = rng.normal(size=3)
    v = rng.normal(size=3)
    assert np.allclose(so3.hat(w) @ v, np.cross(w, v))
    assert np.allclose(so3.exp(w), scipy.linalg.expm(so3.hat(w)), atol=1e-14)
    assert np.allclose(so3.vee(so3.hat(w)), w)
    # the documented hat matrix literally
    assert np.array_equal(so3.hat([1.0, 2.0, 3.0]), [[0, -3, 2], [3, 0, -1], [-2, 1, 0]])


def test_quaternions_wxyz():
    R = so3.exp([0, 0, np.pi / 2])
    q = so3.quat_from_matrix(R)
    assert np.allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    for _ in range(20):
        R1, R2 = so3.exp(rng.normal(size=3) * 2), so3.exp(rng.normal(size=3) * 2)
        q1, q2 = so3.quat_from_matrix(R1), so3.quat_from_matrix(R2)
        assert np.allclose(so3.matrix_from_quat(q1), R1, atol=1e-14)
        assert np.allclose(so3.matrix_from_quat(so3.quat_multiply(q1, q2)), R1 @ R2, atol=1e-14)
    # near pi all four Shepperd branches
    for ax in np.eye(3):
        R = so3.exp(ax * (np.pi - 1e-9))
        assert np.allclose(so3.matrix_from_quat(so3.quat_from_matrix(R)), R, atol=1e-14)


def test_angle_between_small_and_large():
    R = so3.exp([0.3, -0.2, 0.1])
    assert abs(so3.angle_between(R, R @ so3.exp([0, 0, 1e-9])) - 1e-9) < 1e-16
    assert abs(so3.angle_between(np.eye(3), so3.exp([0, np.pi, 0])) - np.pi) < 1e-12


def test_dexp_inv_is_inverse_of_dexp():
    u = np.array([0.4, -0.9, 1.3])
    v = np.array([0.2, 0.5, -0.7])
    # R(t) = exp(u + t du): R^-1 dR/dt at t=0 by central differences; du = dexp_inv(u, that)
    du = np.array([0.3, 0.1, -0.2])
    h = 1e-5
    W = so3.exp(u).T @ (so3.exp(u + h * du) - so3.exp(u - h * du)) / (2 * h)
    assert np.allclose(so3.dexp_inv(u, so3.vee(W)), du, atol=1e-9)
    assert np.allclose(so3.dexp_inv(np.zeros(3), v), v)


@pytest.mark.parametrize("D", [2, 3, 4, 5])
def test_pair_labels(D):
    p = lie.pairs(D)
    assert len(p) == D * (D - 1) // 2 == lie.n_pairs(D)
    v = rng.normal(size=len(p))
    X = lie.pair_to_matrix(v, D)
    assert np.allclose(X, -X.T)
    assert np.allclose(lie.matrix_to_pair(X), v)
    assert np.allclose(lie.vee(lie.hat(v, D)), v)
    # exp of a generator is a rotation
    R = lie.expm(v, D)
    assert np.allclose(R.T @ R, np.eye(D)) and abs(np.linalg.det(R) - 1) < 1e-12


@pytest.mark.parametrize("D", [4, 5, 6])
def test_expm_and_dexp_inv_any_d(D):
    """lie.expm (Taylor + scaling and squaring) against scipy's expm, small to large angles;
    lie.dexp_inv inverts the derivative of exp (central differences), as so3.dexp_inv in 3D."""
    P = lie.n_pairs(D)
    for scale in (1e-6, 0.05, 1.0, 4.0, 20.0):
        v = rng.normal(size=P) * scale
        R = lie.expm(v, D)
        assert np.abs(R - scipy.linalg.expm(lie.hat(v, D))).max() < 1e-13 * max(1.0, scale)
        assert np.abs(R.T @ R - np.eye(D)).max() < 1e-13 * max(1.0, scale)
    V = rng.normal(size=(3, P))
    assert np.allclose(lie.expm(V, D), [lie.expm(x, D) for x in V], atol=1e-14)
    u, du = 0.05 * rng.normal(size=P), rng.normal(size=P)
    h = 1e-5
    W = lie.expm(u, D).T @ (lie.expm(u + h * du, D) - lie.expm(u - h * du, D)) / (2 * h)
    # truncated after ad^4: error O(|u|^6) |v|, here ~1e-9
    assert np.allclose(lie.dexp_inv(u, lie.vee(W), D), du, atol=1e-8)
    assert np.allclose(lie.dexp_inv(np.zeros(P), du, D), du)
    # 3D: the series equals the closed form to its truncation order
    u3, v3 = 0.05 * rng.normal(size=3), rng.normal(size=3)
    assert np.allclose(lie.dexp_inv(u3, v3, 3), so3.dexp_inv(u3, v3), atol=1e-10)


def test_3d_pairs_are_vectors():
    w = rng.normal(size=3)
    assert np.allclose(lie.hat(w), so3.hat(w))
    eps = np.zeros((3, 3, 3))
    for a, b, c in [(0, 1, 2), (1, 2, 0), (2, 0, 1)]:
        eps[a, b, c], eps[b, a, c] = 1, -1
    # pair matrix X_ab = eps_abc x_c (paper eqs. (27)-(29))
    assert np.allclose(lie.pair_to_matrix(w), np.einsum("abc,c->ab", eps, w))
    assert np.allclose(lie.bracket(w, [1.0, 2.0, 3.0]), np.cross(w, [1.0, 2.0, 3.0]))


def _eps3():
    e = np.zeros((3, 3, 3))
    for a, b, c in [(0, 1, 2), (1, 2, 0), (2, 0, 1)]:
        e[a, b, c] = 1
        e[b, a, c] = -1
    return e


def test_pair_form_inertia_equals_3d_tensor_and_paper_four_index_form():
    m = rng.uniform(0.5, 2, 6)
    s = rng.normal(size=(6, 3))
    I3 = asm.inertia_tensor(m, s)
    Ip = asm.locked_inertia(m, s)
    assert np.allclose(Ip, I3, atol=1e-13)
    # paper eq. (7) four-index I with its 1/2, and eq. (27): I_ab = 1/2 eps eps I_{..;..}
    It = asm.locked_inertia_tilde(m, s)
    d = np.eye(3)
    I4 = 0.5 * (
        np.einsum("ac,be->abce", It, d)
        - np.einsum("ae,bc->abce", It, d)
        - np.einsum("bc,ae->abce", It, d)
        + np.einsum("be,ac->abce", It, d)
    )
    e = _eps3()
    assert np.allclose(0.5 * np.einsum("aij,bkl,ijkl->ab", e, e, I4), I3, atol=1e-13)
    # M^S = I^S omega, with M^S_ab = sum over ALL ordered (c, e) of I_{ab;ce} omega_ce (eq. (6))
    w = rng.normal(size=3)
    Wm = lie.pair_to_matrix(w)
    assert np.allclose(lie.matrix_to_pair(np.einsum("abce,ce->ab", I4, Wm)), Ip @ w, atol=1e-13)


@pytest.mark.parametrize("D", [2, 3, 4])
def test_positivity_identity_eq11(D):
    m = rng.uniform(0.5, 2, 7)
    s = asm.center(m, rng.normal(size=(7, D)))
    I = asm.locked_inertia(m, s, centered=True)
    assert np.allclose(I, I.T)
    z = rng.normal(size=lie.n_pairs(D))
    Z = lie.pair_to_matrix(z, D)
    # pair form: z.I.z = sum m |Z s|^2  (eq. (11) has 2x with the four-index I and ordered sums)
    lhs = z @ I @ z
    rhs = np.sum(m * np.sum((s @ Z.T) ** 2, axis=1))
    assert abs(lhs - rhs) < 1e-12 * abs(rhs)
    assert np.linalg.eigvalsh(I)[0] > 0


@pytest.mark.parametrize("D", [2, 3, 4])
def test_momentum_decomposition_from_x_equals_R_I_omega_plus_Omega(D):
    """L computed directly from x = R s (eq. (3)) equals R I^S (omega + Omega) (eqs. (4), (20))."""
    N = 6
    m = rng.uniform(0.5, 2, N)
    s, sd = asm.center(m, rng.normal(size=(N, D)), rng.normal(size=(N, D)))
    R = lie.expm(rng.normal(size=lie.n_pairs(D)), D)
    w = rng.normal(size=lie.n_pairs(D))
    Rdot = R @ lie.hat(w, D)
    x = s @ R.T
    xd = s @ Rdot.T + sd @ R.T
    X = (x * m[:, None]).T @ xd
    L_direct = lie.matrix_to_pair(X - X.T)
    Om = asm.gauge_potential(m, s, sd)
    I = asm.locked_inertia(m, s)
    L_gauge = lie.rotate_pair(R, I @ (w + Om))
    assert np.allclose(L_direct, L_gauge, atol=1e-12)
    # body-frame R^-1 L R^-T of the directly computed L (eq. (4)), not I (w + Om) re-derived
    assert np.allclose(
        asm.angular_momentum(m, s, sd, w), lie.rotate_pair(R.T, L_direct), atol=1e-12
    )
    # kinetic energy 1/2 sum m |xdot|^2 (eq. (37))
    assert abs(asm.kinetic_energy(m, s, sd, w) - 0.5 * np.sum(m * np.sum(xd * xd, axis=1))) < 1e-12


@pytest.mark.parametrize("D", [2, 3, 4, 5])
def test_gauge_potential_closed_forms(D):
    """Omega = (I^S)^-1 L^S against closed forms: a shape that only turns rigidly,
    sdot = hat(nu) s (plus a dilation lambda s and a CoM drift, which carry no angular
    momentum), has Omega = nu exactly; a shape whose pieces only move radially in the plane
    (D = 2: L^S = sum m (s_0 sdot_1 - s_1 sdot_0), I^S = sum m |s|^2) has the planar formula;
    and omega = -Omega (eq. (35)) makes L computed directly from x = R s vanish."""
    N = 6
    m = rng.uniform(0.5, 2, N)
    s = rng.normal(size=(N, D))
    nu = rng.normal(size=lie.n_pairs(D))
    # hat(nu) written out from the convention (R^-1 dR/dt = hat(omega), hat = -pair_to_matrix)
    W = np.zeros((D, D))
    for A, (a, b) in enumerate(lie.pairs(D)):
        W[a, b], W[b, a] = -nu[A], nu[A]
    c = m @ s / m.sum()
    sd = (s - c) @ W.T + 0.7 * (s - c) + rng.normal(size=D)  # rotation + dilation + drift
    assert np.allclose(asm.gauge_potential(m, s, sd), nu, atol=1e-12)
    assert np.allclose(asm.gauge_potential(m, s, 0.3 * (s - c)), 0, atol=1e-13)
    if D == 2:
        sc, sdc = s - c, rng.normal(size=(N, 2))
        sdc -= m @ sdc / m.sum()
        planar = np.sum(m * (sc[:, 0] * sdc[:, 1] - sc[:, 1] * sdc[:, 0])) / np.sum(
            m[:, None] * sc * sc
        )
        assert abs(asm.gauge_potential(m, sc, sdc)[0] - planar) < 1e-13
    # eq. (35): omega = -Omega gives L = 0, L computed directly from x = R s (eq. (3))
    sd = rng.normal(size=(N, D))
    w = -asm.gauge_potential(m, s, sd)
    R = lie.expm(rng.normal(size=lie.n_pairs(D)), D)
    sc, sdc = asm.center(m, s, sd)
    Wm = np.zeros((D, D))
    for A, (a, b) in enumerate(lie.pairs(D)):
        Wm[a, b], Wm[b, a] = -w[A], w[A]
    x, xd = sc @ R.T, (sc @ Wm.T + sdc) @ R.T
    X = (m[:, None] * x).T @ xd
    assert np.abs(X - X.T).max() < 1e-12


def test_degenerate_line_raises_with_reason():
    m = [1.0, 2.0, 3.0]
    s = np.outer([0.0, 1.0, -2.0], [1.0, 0.0, 0.0])
    with pytest.raises(DegenerateInertiaError, match="line") as ei:
        asm.gauge_potential(m, s, np.ones((3, 3)))
    assert isinstance(ei.value, GaugeRosError)
    assert "\n" not in str(ei.value) and "rank" in str(ei.value)


def test_degenerate_plane_in_4d_and_point_in_2d():
    m = np.ones(4)
    s = np.zeros((4, 4))
    s[:, :2] = rng.normal(size=(4, 2))
    with pytest.raises(DegenerateInertiaError, match="2-dimensional subspace"):
        asm.gauge_potential(m, s, rng.normal(size=(4, 4)))
    with pytest.raises(DegenerateInertiaError, match="centre of mass"):
        asm.gauge_potential([1.0, 1.0], np.zeros((2, 2)), np.ones((2, 2)))
    # three points in general position in 4D span 2 dims about the CoM -> singular;
    # 4 generic: k = 3, fine
    s4 = rng.normal(size=(4, 4))
    assert np.all(np.isfinite(asm.gauge_potential(m, s4, rng.normal(size=(4, 4)))))


def test_rigid_bodies_point_masses_match_assembly_and_extended_terms():
    N = 4
    m = rng.uniform(0.5, 2, N)
    p = rng.normal(size=(N, 3)) + 5.0  # arbitrary origin
    v = rng.normal(size=(N, 3))
    b = RigidBodies(m, p, v)
    assert abs(b.total_mass - m.sum()) < 1e-15
    assert np.allclose(b.com, m @ p / m.sum())
    assert np.allclose(b.locked_inertia(), asm.inertia_tensor(m, p))
    assert np.allclose(b.shape_momentum(), asm.shape_momentum(m, p, v))
    assert np.allclose(b.gauge_potential(), asm.gauge_potential(m, p, v))
    # extended bodies: replace each rigid body by a cloud of point masses with the same inertia
    Ij = []
    nu = rng.normal(size=(N, 3))
    cloud_m, cloud_s, cloud_v = [], [], []
    for j in range(N):
        offs = rng.normal(size=(6, 3)) * 0.2
        offs -= offs.mean(axis=0)
        mj = np.full(6, m[j] / 6)
        Ij.append(asm.inertia_tensor(mj, offs, centered=True))
        cloud_m += list(mj)
        cloud_s += list(p[j] + offs)
        cloud_v += list(v[j] + np.cross(nu[j], offs))
    be = RigidBodies(m, p, v, np.array(Ij), nu)
    assert np.allclose(
        be.locked_inertia(), asm.inertia_tensor(cloud_m, np.array(cloud_s)), atol=1e-12
    )
    assert np.allclose(
        be.shape_momentum(),
        asm.shape_momentum(cloud_m, np.array(cloud_s), np.array(cloud_v)),
        atol=1e-12,
    )
    w = rng.normal(size=3)
    assert (
        abs(
            be.kinetic_energy(w)
            - asm.kinetic_energy(cloud_m, np.array(cloud_s), np.array(cloud_v), w)
        )
        < 1e-12
    )
    assert (
        abs(
            be.shape_kinetic_energy()
            - asm.shape_kinetic_energy(cloud_m, np.array(cloud_s), np.array(cloud_v))
        )
        < 1e-12
    )


def test_rigid_bodies_degenerate():
    b = RigidBodies([1.0, 1.0], [[0, 0, 0], [1, 0, 0]], [[0, 0, 0], [0, 1, 0]])
    with pytest.raises(DegenerateInertiaError, match="line"):
        b.gauge_potential()
    # a body's own inertia about the line's axis removes the degeneracy
    b2 = RigidBodies(
        [1.0, 1.0],
        [[0, 0, 0], [1, 0, 0]],
        [[0, 0, 0], [0, 1, 0]],
        [np.eye(3) * 0.1, np.zeros((3, 3))],
    )
    assert np.all(np.isfinite(b2.gauge_potential()))
