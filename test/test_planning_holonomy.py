"""The planner's internal integrators and Jacobian against closed forms and the gauge core."""

import importlib.util
import math

import numpy as np
import pytest
from scipy.optimize import minimize

from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import holonomy as core_holonomy
from gauge_ros.gauge.attitude import integrate_shape_path
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.planning import plan_attitude
from gauge_ros.planning.guess import bilinear_guess, min_norm_bilinear, top_plane_pair
from gauge_ros.planning.holonomy import holonomy_jacobian, holonomy_sigma
from gauge_ros.planning.path import WARP_PEAK_RATE, LoopBasis, ShapePath, warp
from gauge_ros.planning.problem import Problem
from gauge_ros.trajectory import minimum_jerk


class Rotors:
    """test-cases C3: two rotors in a rigid body, constant A_i = J_i I^-1 e_i (zero curl,
    F = -A1 x A2)."""

    joint_names = ['r1', 'r2']
    lower = np.array([-np.inf, -np.inf])
    upper = np.array([np.inf, np.inf])
    velocity_limit = np.array([10.0, 10.0])

    def __init__(self, I=(2.0, 3.0, 4.0), J=(0.1, 0.2)):
        Iinv = np.diag(1.0 / np.asarray(I))
        self.A = np.column_stack([J[0] * Iinv @ [1, 0, 0], J[1] * Iinv @ [0, 1, 0]])

    def neutral(self):
        return np.zeros(2)

    def connection(self, q):
        return self.A.copy()


class Bent(Rotors):
    """A q-dependent connection (nonzero curl) for derivative checks."""

    def connection(self, q):
        a, b = q
        return self.A + 0.05 * np.array(
            [[math.sin(b), 0.3 * a], [a * b, math.cos(a)], [0.2 * b, a * a]]
        )


def ellipse(model, eps, K=1):
    basis = LoopBasis(K)
    C = np.zeros((basis.size, 2))
    C[0, 0] = eps  # q1 = eps sin(2 pi s)
    C[1, 1] = eps  # q2 = eps (1 - cos(2 pi s)) -> CCW circle of radius eps, area pi eps^2
    return ShapePath(model.neutral(), [0, 1], basis, C)


def test_small_loop_rotates_by_minus_area_times_curvature():
    m = Rotors()
    F = -np.cross(m.A[:, 0], m.A[:, 1])  # body convention, constant A
    for eps in (0.02, 0.01):
        H = holonomy_sigma(m, ellipse(m, eps), 64)
        rv = so3.log(H)
        want = -math.pi * eps**2 * F
        assert np.linalg.norm(rv - want) < 3 * eps * np.linalg.norm(want)
    # C3 sign: +z for I = diag(2,3,4), J = (0.1, 0.2)
    assert rv[2] > 0


def test_magnus_matches_the_gauge_core_holonomy():
    m = Bent()
    p = ellipse(m, 0.8, K=2)
    p.C[2, 0] = 0.3
    H = holonomy_sigma(m, p, 128)
    Hc = core_holonomy(
        m.connection,
        lambda s: p.allowed(np.array([s]))[0],
        n=4000,
        dloop=lambda s: p.allowed(np.array([s]), 1)[0],
    )
    assert so3.angle_between(H, Hc) < 1e-9


def test_jacobian_matches_finite_differences():
    m = Bent()
    p = ellipse(m, 0.6, K=2)
    p.C[3, 0] = -0.2
    H, J = holonomy_jacobian(m, p, 400)
    for b in range(p.basis.size):
        for j in range(2):
            d = 1e-6
            C2 = p.C.copy()
            C2[b, j] += d
            p2 = ShapePath(p.q0_full, p.idx, p.basis, C2)
            fd = so3.log(H.T @ holonomy_jacobian(m, p2, 400)[0]) / d
            assert np.allclose(J[:, b, j], fd, atol=2e-5 * max(1.0, np.abs(fd).max())), (b, j)


def test_path_closes_and_rests_at_both_ends():
    m = Bent()
    p = ellipse(m, 0.7, K=3)
    p.C[:] = np.arange(p.C.size).reshape(p.C.shape) * 0.01
    Q, V, A = p.in_time(np.array([0.0, 2.0]), 2.0)
    assert np.allclose(Q[0], Q[1], atol=1e-15)
    assert np.all(V == 0) and np.allclose(A, 0, atol=1e-12)
    s, ds, dds = warp(np.linspace(0, 1, 11))
    assert s[0] == 0 and s[-1] == 1 and ds[0] == ds[-1] == 0


def test_warp_is_the_minimum_jerk_profile():
    # one minimum-jerk profile for the planner and the simulator's loops (gauge_ros.trajectory)
    assert warp is minimum_jerk
    s, ds, dds = warp(np.array([0.5, 0.25, -1.0, 2.0]))
    assert s[0] == 0.5 and ds[0] == WARP_PEAK_RATE and dds[0] == 0.0
    u = 0.25
    assert math.isclose(s[1], 10 * u**3 - 15 * u**4 + 6 * u**5, rel_tol=1e-15)
    assert math.isclose(dds[1], 60 * u - 180 * u**2 + 120 * u**3, rel_tol=1e-15)
    assert s[2] == 0.0 and s[3] == 1.0 and ds[2] == ds[3] == 0.0  # clipped outside [0, 1]


def test_lie_helpers_are_the_gauge_cores():
    # one implementation of each SO(3) formula: the planner has no SO(3) module of its own
    assert importlib.util.find_spec('gauge_ros.planning._lie') is None
    u = np.array([0.4, -0.9, 1.3])
    v = np.array([0.2, 0.5, -0.7])
    assert np.allclose(so3.dexp_inv_matrix(u) @ v, so3.dexp_inv(u, v), rtol=0, atol=1e-15)
    assert np.allclose(so3.dexp_inv_matrix(u) @ so3.right_jacobian(u), np.eye(3), atol=1e-12)
    # log near pi: |log(exp(w))| = |w| (the planner's former own log returned sqrt(2) |w| there)
    w = np.array([0.3, -0.5, 0.8])
    w *= (math.pi - 1e-7) / np.linalg.norm(w)
    assert np.allclose(so3.log(so3.exp(w)), w, atol=1e-6)
    assert abs(so3.angle_between(np.eye(3), so3.exp(w)) - (math.pi - 1e-7)) < 1e-9


def testmin_norm_bilinear_loop_closed_form():
    """One constraint a^T G b = tau: the smallest |a|^2 + |b|^2 is 2 tau / sigma_1 (the top
    singular value of G) with |a| = |b|; three constraints are met to 1e-6 (the guess needs
    1e-2), with a norm within 2 % of the smallest scipy's SLSQP finds from 10 starts."""
    rng = np.random.default_rng(3)
    m = 6
    G = rng.normal(size=(3, m, m))
    G = G - np.transpose(G, (0, 2, 1))  # each G_i antisymmetric, like F^(i)_ab
    u = np.array([0.0, 0.0, 1.0])
    G1 = np.stack([G[2] * 0, G[2] * 0, G[2]])  # only the u component constrains
    a, b, res = min_norm_bilinear(G1, 0.7 * u)
    sigma1 = np.linalg.svd(G[2], compute_uv=False)[0]
    assert res < 1e-10
    assert float(a @ a + b @ b) == pytest.approx(2 * 0.7 / sigma1, rel=1e-9)
    t = np.array([0.3, -0.5, 0.2])
    a, b, res = min_norm_bilinear(G, t)
    assert res < 1e-6
    np.testing.assert_allclose(np.einsum('a,iab,b->i', a, G, b), t, atol=1e-6)
    cons = {'type': 'eq', 'fun': lambda x: np.einsum('a,iab,b->i', x[:m], G, x[m:]) - t}
    best = min(
        float(r.fun)
        for r in (
            minimize(lambda x: x @ x, rng.normal(size=2 * m), constraints=[cons], method='SLSQP')
            for _ in range(10)
        )
        if r.success
    )
    assert float(a @ a + b @ b) <= 1.02 * best


def test_the_guess_start_does_not_depend_on_rounding():
    """The top singular pair of an antisymmetric matrix is a plane of pairs (equal singular
    values): LAPACK's pick within it moves by O(1) when the matrix moves by 1e-14, and the
    guess (and what plans) moved with it.  top_plane_pair is a top pair (x^T G y = sigma_1,
    unit x, y) that moves by O(1e-14), and so does the bilinear loop built on it."""
    rng = np.random.default_rng(5)
    m = 6
    G = rng.normal(size=(3, m, m))
    G = G - np.transpose(G, (0, 2, 1))
    E = rng.normal(size=(3, m, m))
    G2 = G + 1e-14 * (E - np.transpose(E, (0, 2, 1)))
    t = np.array([0.3, -0.5, 0.2])
    Gu = np.einsum('i,iab->ab', t / np.linalg.norm(t), G)
    Gu2 = np.einsum('i,iab->ab', t / np.linalg.norm(t), G2)
    sig = np.linalg.svd(Gu, compute_uv=False)
    assert sig[1] == pytest.approx(sig[0], rel=1e-12)  # the pair: the pick is not unique
    x, y, s = top_plane_pair(Gu)
    assert s == pytest.approx(sig[0], rel=1e-14)
    assert float(x @ Gu @ y) == pytest.approx(sig[0], rel=1e-12)
    assert np.linalg.norm(x) == pytest.approx(1.0) and np.linalg.norm(y) == pytest.approx(1.0)
    x2, y2, _ = top_plane_pair(Gu2)
    assert np.abs(x2 - x).max() < 1e-12 and np.abs(y2 - y).max() < 1e-12
    a, b, _ = min_norm_bilinear(G, t)
    a2, b2, _ = min_norm_bilinear(G2, t)
    assert np.abs(a2 - a).max() < 1e-9 and np.abs(b2 - b).max() < 1e-9


@pytest.mark.parametrize(
    'name, rpy, T',
    [('solo12', (0, 0, 30), 6.0), ('g1', (0, 45, 0), 10.0), ('hextilt', (0, 0, 10), 8.0)],
)
def test_plans_do_not_depend_on_how_the_model_is_evaluated(name, rpy, T):
    """The same request planned with the compiled kernel and with Pinocchio's per-row ccrba
    (values equal to 1e-15) gives the same path to 1e-7 (measured 1e-10 to 4e-9); with
    LAPACK's own pick of the guess's start the paths differed by 1.1-1.4 here."""
    paths = []
    for compiled in (True, False):
        m = FreeFloatingModel.from_urdf_file(resolve_robot(name))
        if not compiled:
            m._composite = None
        else:
            assert m._composite is not None
        paths.append(plan_attitude(m, so3.from_rpy(*np.radians(rpy)), T).path.C)
    assert paths[0].shape == paths[1].shape
    assert np.abs(paths[0] - paths[1]).max() < 1e-7


def test_all_joint_guess_turns_the_base_by_the_small_loop_holonomy():
    """Solo12 (bent knees), a 3-axis target: the all-joint loop of the guess, integrated by
    the gauge core along the path (not the small-loop formula), turns the base by the target
    up to the next order: the relative miss is under 1 % at 0.005 deg and grows like the loop
    amplitude, sqrt(angle) (x 10 for 100 x the angle; 8 % at 0.5 deg)."""
    m = FreeFloatingModel.from_urdf_file(resolve_robot('solo12'))
    n = len(m.joint_names)
    q0 = np.array(m.neutral(), dtype=float)
    q0[[2, 5, 8, 11]] = [0.8, -0.8, 0.8, -0.8]  # bent knees
    prob = Problem(m, list(m.joint_names), np.arange(n), q0, 6.0, np.asarray(m.lower),
                    np.asarray(m.upper), np.asarray(m.velocity_limit), 0.05, None, False,
                    None)  # fmt: skip
    miss = {}
    for deg in (0.5, 0.005):
        theta = np.radians(deg) * np.array([0.6, -0.48, 0.64])
        basis, C = bilinear_guess(prob, so3.exp(theta))[:2]
        path = ShapePath(q0, np.arange(n), basis, C)
        t = np.linspace(0.0, 1.0, 4001)
        R = integrate_shape_path(m.connection, t, path.full(t), path.allowed(t, 1))[-1]
        miss[deg] = np.linalg.norm(so3.log(R) - theta) / np.linalg.norm(theta)
    assert miss[0.005] < 0.01, miss
    assert 5.0 < miss[0.5] / miss[0.005] < 20.0, miss
