"""Attitude on SO(D) (D = 2, 3, 4, 5), L = 0 and L != 0, against a brute-force Newtonian
integration of the point masses, and D = 3 against the 3-D fast path.

The reference knows nothing of the gauge machinery: N point masses with a prescribed shape
s^j(t) in the body frame, x^j = R s^j (about the CoM), no external torque, so the inertial
L_ab = sum m (x_a xdot_b - x_b xdot_a) (paper eq. (3)) is constant.  At each instant the body
rate W = R^-1 dR/dt (a D x D antisymmetric matrix) solves the linear system "L computed from
x = R s and xdot = R (W s + sdot) equals the given L" in its D(D-1)/2 upper-triangle unknowns,
built here from the point masses (no gauge_ros function); R' = R W by scipy DOP853, rtol 1e-12.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gauge_ros.errors import BadInputError, DegenerateInertiaError
from gauge_ros.gauge import assembly as asm
from gauge_ros.gauge import dynamics, lie
from gauge_ros.gauge.attitude import integrate_attitude
from gauge_ros.gauge.attitude_nd import (
    body_rate,
    integrate_attitude_nd,
    integrate_point_masses,
)

T = 2.0
HZ = 400


def _system(D, seed):
    """Masses and a driven shape s(t), sdot(t) (k = D + 2 masses, not centred)."""
    rng = np.random.default_rng(seed)
    k = D + 2
    m = rng.uniform(0.5, 2.0, k)
    a = rng.normal(size=(k, D))
    b, c = 0.4 * rng.normal(size=(2, k, D))

    def s(t):
        t = np.asarray(t, dtype=float)[..., None, None]
        return a + np.sin(2.1 * t) * b + np.sin(1.3 * t + 0.7) * c

    def sd(t):
        t = np.asarray(t, dtype=float)[..., None, None]
        return 2.1 * np.cos(2.1 * t) * b + 1.3 * np.cos(1.3 * t + 0.7) * c

    return m, s, sd


def _random_L(D, seed, scale):
    rng = np.random.default_rng(100 + seed)
    X = rng.normal(size=(D, D)) * scale
    return X - X.T


def _brute_force(m, s, sd, L, R0, t_eval):
    """R(t) from conservation of L computed directly from the point masses (module docstring).
    ``L``: the inertial D x D matrix, or a function of t (with an inertial torque)."""
    L_of_t = L if callable(L) else (lambda t: L)
    D = R0.shape[0]
    iu = np.triu_indices(D, 1)
    basis = []
    for a, b in zip(*iu):
        E = np.zeros((D, D))
        E[a, b], E[b, a] = 1.0, -1.0
        basis.append(E)
    M = m.sum()

    def L_upper(x, xd):
        X = (m[:, None] * x).T @ xd
        return (X - X.T)[iu]

    def rhs(t, y):
        R = y.reshape(D, D)
        sc, sdc = s(t), sd(t)
        sc = sc - m @ sc / M
        sdc = sdc - m @ sdc / M
        x = sc @ R.T
        A = np.stack([L_upper(x, (sc @ E.T) @ R.T) for E in basis], axis=1)
        coef = np.linalg.solve(A, L_of_t(t)[iu] - L_upper(x, sdc @ R.T))
        W = np.einsum("a,aij->ij", coef, np.array(basis))
        return (R @ W).ravel()

    sol = solve_ivp(
        rhs,
        (t_eval[0], t_eval[-1]),
        R0.ravel(),
        method="DOP853",
        rtol=1e-12,
        atol=1e-13,
        t_eval=t_eval,
    )
    assert sol.success
    return sol.y.T.reshape(-1, D, D)


def _R0(D, seed):
    rng = np.random.default_rng(200 + seed)
    return lie.expm(0.7 * rng.normal(size=lie.n_pairs(D)), D)


@pytest.mark.parametrize("D", [2, 3, 4, 5])
@pytest.mark.parametrize("with_L", [False, True])
def test_point_mass_attitude_matches_brute_force_newton(D, with_L):
    m, s, sd = _system(D, D)
    t = np.arange(0, int(T * HZ) + 1) / HZ
    L = _random_L(D, D, 1.5) if with_L else np.zeros((D, D))
    R0 = _R0(D, D)
    checks = t[:: HZ // 2]
    Rref = _brute_force(m, s, sd, L, R0, checks)
    # a sizeable rotation (so that the comparison means something) and the reference stays in SO(D)
    assert np.linalg.norm(Rref - R0, axis=(1, 2)).max() > 0.2
    assert np.abs(Rref[-1].T @ Rref[-1] - np.eye(D)).max() < 1e-9
    R = integrate_point_masses(m, t, s(t), sd(t), angular_momentum=L if with_L else None, R0=R0)
    err = np.linalg.norm(R[:: HZ // 2] - Rref, axis=(1, 2)).max()
    print(f"D={D} L={'yes' if with_L else 'no'}: max |R - R_newton|_F = {err:.2e}")
    assert err < 1e-8, err
    # L as a pair vector gives the same; positions only (quintic spline) is still accurate
    if with_L:
        Rv = integrate_point_masses(m, t, s(t), sd(t), lie.matrix_to_pair(L), R0)
        assert np.abs(Rv - R).max() < 1e-14
        Rp = integrate_point_masses(m, t, s(t), angular_momentum=L, R0=R0)
        assert np.linalg.norm(Rp[-1] - Rref[-1]) < 1e-6


@pytest.mark.parametrize("D", [2, 4, 5])
def test_batch_form_from_samples_and_inertial_momentum_is_conserved(D):
    """integrate_attitude_nd from (Omega, I^S) samples; then R I^S (omega + Omega) R^T == L,
    checked with L recomputed from x = R s, xdot = R (hat(omega) s + sdot) directly."""
    m, s, sd = _system(D, 10 + D)
    t = np.arange(0, int(T * HZ) + 1) / HZ
    L = _random_L(D, 10 + D, 1.0)
    st, sdt = s(t), sd(t)
    I = np.array([asm.locked_inertia(m, a) for a in st])
    Om = np.array([asm.gauge_potential(m, a, b) for a, b in zip(st, sdt)])
    R = integrate_attitude_nd(t, Om, I, L)
    Rref = _brute_force(m, s, sd, L, np.eye(D), t[[0, -1]])
    assert np.linalg.norm(R[-1] - Rref[-1]) < 1e-8
    for k in (0, 333, t.size - 1):
        w = body_rate(R[k], I[k], L, Om[k])
        sc, sdc = asm.center(m, st[k], sdt[k])
        x = sc @ R[k].T
        xd = (sc @ lie.hat(w, D).T + sdc) @ R[k].T
        X = (m[:, None] * x).T @ xd
        assert np.abs((X - X.T) - L).max() < 1e-10


def test_three_d_agrees_with_the_3d_fast_path():
    m, s, sd = _system(3, 7)
    t = np.arange(0, int(T * HZ) + 1) / HZ
    st, sdt = s(t), sd(t)
    I = np.array([asm.locked_inertia(m, a) for a in st])
    Om = np.array([asm.gauge_potential(m, a, b) for a, b in zip(st, sdt)])
    L = np.array([0.4, -0.9, 0.6])
    R0 = _R0(3, 7)
    for LL in (None, L):
        R3 = integrate_attitude(t, Om, I, LL, R0)
        Rn = integrate_attitude_nd(t, Om, I, LL, R0)
        assert np.linalg.norm(R3[-1] - R0) > 0.3
        assert np.abs(R3 - Rn).max() < 1e-12
    # the pair vector of the 3D matrix L_ab is the ordinary angular-momentum vector
    Rp = integrate_point_masses(m, t, st, sdt, lie.pair_to_matrix(L), R0)
    assert np.abs(Rp[-1] - integrate_attitude(t, Om, I, L, R0)[-1]).max() < 1e-9


@pytest.mark.parametrize("D", [2, 4])
def test_any_d_dynamics_body_rate_and_torque(D):
    """dynamics.body_rate (eq. (31)) in any D equals the brute-force rate; with an inertial
    torque, L(t) = L0 + tau t and the attitude matches the brute force with that L(t)."""
    m, s, sd = _system(D, 20 + D)
    L0 = _random_L(D, 20 + D, 1.0)
    R0 = _R0(D, 20 + D)
    st, sdt = s(0.3), sd(0.3)
    I, Om = asm.locked_inertia(m, st), asm.gauge_potential(m, st, sdt)
    w = dynamics.body_rate(R0, I, lie.matrix_to_pair(L0), Om)
    assert np.allclose(w, body_rate(R0, I, L0, Om), atol=1e-14)
    sc, sdc = asm.center(m, st, sdt)
    X = (m[:, None] * (sc @ R0.T)).T @ ((sc @ lie.hat(w, D).T + sdc) @ R0.T)
    assert np.abs(X - X.T - L0).max() < 1e-11
    assert np.allclose(
        dynamics.angular_momentum_from_body_rate(R0, I, w, Om), lie.matrix_to_pair(L0), atol=1e-12
    )
    # constant inertial torque: brute force with L(t) = L0 + tau t
    tau = _random_L(D, 30 + D, 0.3)
    t = np.arange(0, int(T * HZ) + 1) / HZ
    st, sdt = s(t), sd(t)
    Is = np.array([asm.locked_inertia(m, a) for a in st])
    Oms = np.array([asm.gauge_potential(m, a, b) for a, b in zip(st, sdt)])
    R, L = dynamics.integrate_with_torque(
        t, Oms, Is, L0=lie.matrix_to_pair(L0), torque=lambda x: lie.matrix_to_pair(tau), R0=R0
    )
    assert np.allclose(L[-1], lie.matrix_to_pair(L0 + tau * T), atol=1e-12)
    # reference: the brute-force rhs with a time-dependent L
    checks = np.array([0.0, T])
    Rref = _brute_force(m, s, sd, lambda x: L0 + tau * x, R0, checks)
    assert np.linalg.norm(R[-1] - Rref[-1]) < 1e-8


def test_bad_input_raises_one_line_errors():
    t = np.linspace(0, 1, 11)
    Om = np.zeros((11, 6))
    with pytest.raises(BadInputError, match="antisymmetric"):
        integrate_attitude_nd(t, Om, np.eye(6), np.ones((4, 4)))
    with pytest.raises(BadInputError, match="not D\\(D-1\\)/2"):
        integrate_attitude_nd(t, np.zeros((11, 4)))
    with pytest.raises(BadInputError, match="needs locked_inertia"):
        integrate_attitude_nd(t, Om, None, np.ones(6))
    with pytest.raises(BadInputError, match="increase"):
        integrate_attitude_nd(t[::-1], Om)
    with pytest.raises(BadInputError, match="NaN"):
        integrate_attitude_nd(t, np.full((11, 6), np.nan))
    with pytest.raises(BadInputError, match=r"\(N, k, D\)"):
        integrate_point_masses(np.ones(3), t, np.zeros((11, 4, 4)))
    # masses on a 2-plane of R^4: I^S singular, said so
    s = np.zeros((11, 4, 4))
    s[:, :, :2] = np.random.default_rng(0).normal(size=(4, 2))
    with pytest.raises(DegenerateInertiaError, match="2-dimensional subspace") as ei:
        integrate_point_masses(np.ones(4), t, s, np.zeros_like(s))
    assert "\n" not in str(ei.value)
