"""Monitoring: conservation law (eq. (36)) with L != 0, kinetic-energy split (eqs. (37)-(39))
against 1/2 sum m |xdot|^2 computed directly, adiabatic limit (eqs. (40), (41)): the discrepant
second-order terms integrate to ~ 1/T, the adiabatic residual (linear in sdot) does not."""

import numpy as np
import pytest
from helpers.cases import Turntable

from gauge_ros.gauge import assembly as asm
from gauge_ros.gauge import gauge as G
from gauge_ros.gauge import integrate_attitude, lie, so3
from gauge_ros.gauge.monitor import (
    adiabatic_residual,
    conserved_quantity,
    discrepant_action,
    kinetic_energy_split,
    kinetic_energy_split_bodies,
    vibrational_energy,
)

rng = np.random.default_rng(11)
M = np.array([1.0, 1.5, 0.7, 1.2, 0.9])
S0 = rng.normal(size=(5, 3))
B1, B2 = rng.normal(size=(5, 3)) * 0.4, rng.normal(size=(5, 3)) * 0.4


def s_of_tau(tau):
    return asm.center(M, S0 + np.sin(2 * np.pi * tau) * B1 + (1 - np.cos(2 * np.pi * tau)) * B2)


def sd_of_tau(tau):
    return asm.center(M, 2 * np.pi * (np.cos(2 * np.pi * tau) * B1 + np.sin(2 * np.pi * tau) * B2))


def test_conservation_law_with_L_nonzero_in_two_gauges():
    T, hz = 2.0, 500
    t = np.arange(0, int(T * hz) + 1) / hz
    s = np.array([s_of_tau(x / T) for x in t])
    sd = np.array([sd_of_tau(x / T) / T for x in t])
    I = np.array([asm.locked_inertia(M, a) for a in s])
    Om = np.array([asm.gauge_potential(M, a, b) for a, b in zip(s, sd)])
    L = np.array([0.4, -1.0, 0.6])
    R = integrate_attitude(t, Om, I, L)
    w = np.array([np.linalg.solve(I[k], R[k].T @ L) - Om[k] for k in range(t.size)])
    c = np.array([conserved_quantity(I[k], w[k], Om[k]) for k in range(t.size)])
    assert np.abs(c - L @ L).max() < 1e-12 * (L @ L)
    # the paper's left side (all ordered index pairs) is twice the pair-form square
    assert abs(conserved_quantity(I[5], w[5], Om[5], full_index_sum=True) - 2 * L @ L) < 1e-10

    # as computed from M^S + L^S directly, in another gauge (time-dependent U)
    def Uf(x):
        return so3.exp([0.5 * np.sin(x), 0.2 * x, -0.4])

    for k in (0, 300, 777):
        h = 1e-5
        U, Ud = Uf(t[k]), (Uf(t[k] + h) - Uf(t[k] - h)) / (2 * h)
        s2 = G.transform_shape(s[k], U)
        sd2 = G.transform_shape_velocity(s[k], sd[k], U, Ud)
        w2 = G.transform_omega(w[k], U, Ud)
        X = asm.rotational_momentum(M, s2, w2) + asm.shape_momentum(M, s2, sd2)
        assert abs(X @ X - L @ L) < 1e-8


@pytest.mark.parametrize("D", [3, 4])
def test_kinetic_energy_split_sums_to_direct_energy(D):
    m = rng.uniform(0.5, 2, 6)
    a, b = rng.normal(size=(2, 6, D))
    P = lie.n_pairs(D)
    v = rng.normal(size=P)

    def s(t):
        return asm.center(m, a + np.sin(t) * b)

    def sd(t):
        return asm.center(m, np.cos(t) * b)

    def R(t):
        return lie.expm(v * t, D)

    t, h = 0.3, 1e-4

    def x(tt):
        return s(tt) @ R(tt).T

    xd = (-x(t + 2 * h) + 8 * x(t + h) - 8 * x(t - h) + x(t - 2 * h)) / (12 * h)
    E_direct = 0.5 * np.sum(m * np.sum(xd * xd, axis=1))
    w = v  # R = exp(hat(v) t): R^-1 dR/dt = hat(v)
    sp = kinetic_energy_split(m, s(t), sd(t), w)
    assert abs(sp["total"] - E_direct) < 1e-9 * E_direct
    assert abs(sp["rotational"] + sp["cross"] + sp["shape"] - E_direct) < 1e-9 * E_direct
    assert abs(sp["covariant"] + sp["vibrational"] - E_direct) < 1e-9 * E_direct
    assert sp["vibrational"] >= 0 and abs(sp["cross"]) > 1e-3

    # the split depends on the gauge, the total and E_vib do not
    def Uf(tt):
        return lie.expm(np.linspace(0.2, 0.9, P) * np.sin(tt), D)

    U, Ud = Uf(t), (-Uf(t + 2 * h) + 8 * Uf(t + h) - 8 * Uf(t - h) + Uf(t - 2 * h)) / (12 * h)
    s2 = G.transform_shape(s(t), U)
    sd2 = G.transform_shape_velocity(s(t), sd(t), U, Ud)
    sp2 = kinetic_energy_split(m, s2, sd2, G.transform_omega(w, U, Ud))
    assert (
        abs(sp2["total"] - sp["total"]) < 1e-8
        and abs(sp2["vibrational"] - sp["vibrational"]) < 1e-8
    )
    assert abs(sp2["rotational"] - sp["rotational"]) > 1e-3


def test_kinetic_energy_split_rigid_bodies():
    tt = Turntable()
    b = tt.bodies([0.7, 0.3], [0.4, -1.2])
    w = np.array([0.3, -0.2, 0.9])
    sp = kinetic_energy_split_bodies(b, w)
    assert abs(sp["total"] - b.kinetic_energy(w)) < 1e-12
    Om = b.gauge_potential()
    assert (
        abs(
            vibrational_energy(b.locked_inertia(), Om, b.shape_kinetic_energy()) - sp["vibrational"]
        )
        < 1e-14
    )


def test_discrepant_action_scales_as_one_over_T_while_rotation_does_not():
    res, res_s, rot = [], [], []
    for T in (1.0, 2.0, 4.0):
        t = np.linspace(0, T, 801)
        s = np.array([s_of_tau(x / T) for x in t])
        sd = np.array([sd_of_tau(x / T) / T for x in t])
        Om = np.array([asm.gauge_potential(M, a, b) for a, b in zip(s, sd)])
        I = np.array([asm.locked_inertia(M, a) for a in s])
        Es = np.array([asm.shape_kinetic_energy(M, a, b) for a, b in zip(s, sd)])
        res.append(discrepant_action(t, Es, Om, I))
        res_s.append(discrepant_action(t, Es))
        rot.append(so3.log(integrate_attitude(t, Om)[-1]))
    res, res_s = np.array(res), np.array(res_s)
    assert res[0] > 0
    assert np.allclose(res * [1, 2, 4], res[0], rtol=1e-6)
    assert np.allclose(res_s * [1, 2, 4], res_s[0], rtol=1e-6)
    assert np.linalg.norm(rot[0]) > 1e-2
    assert np.allclose(rot[1], rot[0], atol=1e-8) and np.allclose(rot[2], rot[0], atol=1e-8)


def test_adiabatic_residual_is_the_linear_term_and_survives_slowing_down():
    """int omega.L^S dt (eq. (40)) for an angular velocity held on the same tau path: L^S equal
    to sum m s x sdot by np.cross (independent of the core), the residual the same for T = 1,
    2, 4, while the discrepant action falls as 1/T (eq. (41)).  Its value against a closed
    form: :func:`test_adiabatic_residual_closed_form`."""
    res, disc = [], []

    def w_of_tau(tau):
        return np.array([0.8, -0.3 + np.sin(2 * np.pi * tau), 0.5])

    for T in (1.0, 2.0, 4.0):
        t = np.linspace(0, T, 801)
        s = np.array([s_of_tau(x / T) for x in t])
        sd = np.array([sd_of_tau(x / T) / T for x in t])
        w = np.array([w_of_tau(x / T) for x in t])
        Ls = np.array([asm.shape_momentum(M, a, b) for a, b in zip(s, sd)])
        Ls_cross = np.einsum("j,kja->ka", M, np.cross(s, sd))  # s, sd already about the CoM
        assert np.allclose(Ls, Ls_cross, atol=1e-12)
        res.append(adiabatic_residual(t, w, Ls))
        Es = np.array([asm.shape_kinetic_energy(M, a, b) for a, b in zip(s, sd)])
        Om = np.array([asm.gauge_potential(M, a, b) for a, b in zip(s, sd)])
        I = np.array([asm.locked_inertia(M, a) for a in s])
        disc.append(discrepant_action(t, Es, Om, I))
    assert abs(res[0]) > 1e-2
    assert np.allclose(res, res[0], rtol=1e-6)
    assert np.allclose(np.array(disc) * [1, 2, 4], disc[0], rtol=1e-6)
    with pytest.raises(ValueError, match="differ in shape"):
        adiabatic_residual(t, w[:, :2], Ls)


def test_adiabatic_residual_closed_form():
    """Two pairs of point masses, each pair symmetric about the CoM: pair 1 (m1 each, radius
    r1) turns in the xy plane by phi = a sin(2 pi t/T), pair 2 (m2, r2) in the yz plane by
    psi = b (1 - cos(2 pi t/T)).  Then L^S = (2 m2 r2^2 psi', 0, 2 m1 r1^2 phi') and, with
    omega = (d sin(2 pi t/T), 0, c cos(2 pi t/T)), int_0^T omega.L^S dt = 2 pi (m1 r1^2 a c
    + m2 r2^2 b d) for every T (eq. (40): the term linear in sdot survives slowing down)."""
    m1, r1, a, c = 1.3, 0.4, 0.7, 0.9
    m2, r2, b, d = 0.8, 0.25, 0.5, -1.4
    closed = 2 * np.pi * (m1 * r1**2 * a * c + m2 * r2**2 * b * d)
    m = np.array([m1, m1, m2, m2])
    for T in (1.0, 3.0):
        t = np.linspace(0, T, 801)
        x = 2 * np.pi * t / T
        phi, phid = a * np.sin(x), a * (2 * np.pi / T) * np.cos(x)
        psi, psid = b * (1 - np.cos(x)), b * (2 * np.pi / T) * np.sin(x)
        e1 = np.stack([np.cos(phi), np.sin(phi), 0 * t], axis=1)  # pair 1 direction
        e1d = np.stack([-np.sin(phi), np.cos(phi), 0 * t], axis=1) * phid[:, None]
        e2 = np.stack([0 * t, np.cos(psi), np.sin(psi)], axis=1)  # pair 2 direction
        e2d = np.stack([0 * t, -np.sin(psi), np.cos(psi)], axis=1) * psid[:, None]
        s = np.stack([r1 * e1, -r1 * e1, r2 * e2, -r2 * e2], axis=1)
        sd = np.stack([r1 * e1d, -r1 * e1d, r2 * e2d, -r2 * e2d], axis=1)
        w = np.stack([d * np.sin(x), 0 * t, c * np.cos(x)], axis=1)
        Ls = np.array([asm.shape_momentum(m, p, v) for p, v in zip(s, sd)])
        r = adiabatic_residual(t, w, Ls)
        assert abs(r - closed) < 1e-9 * abs(closed), (T, r, closed)
