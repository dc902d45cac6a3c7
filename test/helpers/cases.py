"""Closed-form test systems (../shared/notes/test-cases.md C1-C7) built from the core's objects,
plus timed loop helpers.  Used by the tests and benchmarks; handy for examples."""

from __future__ import annotations

import numpy as np
from scipy.integrate import quad
from scipy.optimize import brentq

from gauge_ros.gauge.assembly import RigidBodies
from gauge_ros.gauge.so3 import exp

__all__ = ["Turntable", "Rotors", "timed_polygon", "smoothstep5"]


def smoothstep5(x):
    """Quintic smoothstep on [0, 1] and its derivative (zero velocity and acceleration at ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x * x), 30 * x**2 * (1 - x) ** 2


def timed_polygon(corners, t, side_time=1.0):
    """Shape path through ``corners`` (K, n) (closed if last == first), each side traversed in
    ``side_time`` with a quintic smoothstep.  Returns q (N, n), qdot (N, n) at times t."""
    corners = np.asarray(corners, dtype=float)
    t = np.asarray(t, dtype=float)
    nside = corners.shape[0] - 1
    k = np.clip((t // side_time).astype(int), 0, nside - 1)
    x = (t - k * side_time) / side_time
    sg, dsg = smoothstep5(x)
    d = corners[k + 1] - corners[k]
    return corners[k] + d * sg[:, None], d * (dsg / side_time)[:, None]


class Turntable:
    """C1: base (inertia I_b about z, mass M_b, moments I_bxy about x, y) with two masses m at
    +-r (cos phi, sin phi, 0) in the base frame; shape q = (r, phi)."""

    def __init__(self, m=0.5, I_b=2.0, M_b=1.0, I_bxy=1.0):
        self.m, self.I_b, self.M_b, self.I_bxy = m, I_b, M_b, I_bxy

    def bodies(self, q, qdot=None):
        """The three bodies at shape ``q`` moving with ``qdot`` (None: at rest)."""
        r, phi = q
        rd, phid = (0.0, 0.0) if qdot is None else qdot
        u = np.array([np.cos(phi), np.sin(phi), 0.0])
        v = np.array([-np.sin(phi), np.cos(phi), 0.0])
        p = np.array([np.zeros(3), r * u, -r * u])
        pd = np.array([np.zeros(3), rd * u + r * phid * v, -(rd * u + r * phid * v)])
        inert = np.zeros((3, 3, 3))
        inert[0] = np.diag([self.I_bxy, self.I_bxy, self.I_b])
        return RigidBodies([self.M_b, self.m, self.m], p, pd, inert, None, ["base", "m1", "m2"])

    def connection(self, q):
        """A(q) (3, 2) from the core's formula, column k for qdot = e_k."""
        b0, b1 = self.bodies(q, (1.0, 0.0)), self.bodies(q, (0.0, 1.0))
        b0.check_invertible()
        return np.linalg.solve(
            b0.locked_inertia(), np.stack([b0.shape_momentum(), b1.shape_momentum()], axis=1)
        )

    def locked_inertia(self, q):
        """I^S(q)."""
        return self.bodies(q).locked_inertia()

    def A_phi(self, r):
        """Closed form A_phi = 2 m r^2 / (I_b + 2 m r^2) (z component)."""
        return 2 * self.m * r * r / (self.I_b + 2 * self.m * r * r)

    def F_rphi(self, r):
        """Closed form curvature F_rphi = d A_phi / dr (z component)."""
        return 4 * self.m * r * self.I_b / (self.I_b + 2 * self.m * r * r) ** 2

    def rectangle_rotation(self, r1, r2, Phi):
        """Exact Delta theta of the C1 rectangle loop."""
        return -Phi * (self.A_phi(r2) - self.A_phi(r1))


class Rotors:
    """C3: rigid body with locked inertia I and rotors J_a about body axes e_a:
    A = [J_a I^-1 e_a]."""

    def __init__(self, I=(2.0, 3.0, 4.0), J=(0.1, 0.2), axes=((1, 0, 0), (0, 1, 0))):
        self.I = np.diag(I) if np.ndim(I) == 1 else np.asarray(I, float)
        self.J = np.asarray(J, float)
        self.axes = np.asarray(axes, float)
        self.A = np.stack(
            [Ja * np.linalg.solve(self.I, e) for Ja, e in zip(self.J, self.axes)], axis=1
        )

    def connection(self, q):
        """The constant A = [J_a I^-1 e_a]."""
        return self.A

    def square_rotation(self, eps):
        """Exact rotation of the CCW square of side eps in (phi_1, phi_2)
        (product of exponentials)."""
        A1, A2 = self.A[:, 0], self.A[:, 1]
        return exp(-eps * A1) @ exp(-eps * A2) @ exp(eps * A1) @ exp(eps * A2)


def _Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


class KaneScherCat:
    """C7: two identical axisymmetric cylinders (mass m, axial inertia J, transverse inertia I
    about their own CoM, CoM at distance d from the joint) joined by a no-twist joint.

    Reference frame: the "spine frame", y along the chord from the front CoM to the rear CoM.
    Shape q = (chi, gamma): the halves' axes are a = -cos(g/2) y + sin(g/2) n and
    b = cos(g/2) y + sin(g/2) n with bend direction n = (sin chi, 0, cos chi); each half is
    turned from the straight cat by the minimal rotation about e = y x n (angles -g/2, +g/2), so
    the relative rotation is a pure bend about an axis normal to both halves (no twist).

    Kane & Scher's maneuver (their eq. (5), as transcribed in test-cases.md) uses the angle
    theta: the halves' axes A1, B1 make fixed angles alpha, beta with a line K, B1 at azimuth
    theta + pi about K relative to A1, so cos(gamma) = T(theta); chi(theta) is the azimuth of B1
    about A1 measured from K's projection.  The net turn of a full theta loop, computed by the
    core from these rigid bodies, equals int_0^2pi dpsi/dtheta dtheta of the transcription
    modulo 2 pi (test_gauge_cases), about +y.
    """

    def __init__(self, J_over_I=0.25, I=1.0, m=1.0, d=0.5):
        self.JI, self.I, self.m, self.d = J_over_I, I, m, d

    # kinematics ---------------------------------------------------------------------------
    def orientations(self, q):
        chi, g = q
        return (_Ry(chi) @ _Rx(-g / 2) @ _Ry(-chi), _Ry(chi) @ _Rx(g / 2) @ _Ry(-chi))

    def bodies(self, q, qdot=(0.0, 0.0)):
        chi, g = q
        chid, gd = qdot
        y = np.array([0.0, 1.0, 0.0])
        e = np.array([np.cos(chi), 0.0, -np.sin(chi)])
        RA, RB = self.orientations(q)
        # angular velocities relative to the spine frame (its axes)
        nuA = chid * (y - _Ry(chi) @ _Rx(-g / 2) @ y) - 0.5 * gd * e
        nuB = chid * (y - _Ry(chi) @ _Rx(g / 2) @ y) + 0.5 * gd * e
        a, b = RA @ -y, RB @ y
        Ib = np.diag([self.I, self.JI * self.I, self.I])  # axis along body y
        return RigidBodies(
            [self.m, self.m],
            [self.d * a, self.d * b],
            [self.d * np.cross(nuA, a), self.d * np.cross(nuB, b)],
            [RA @ Ib @ RA.T, RB @ Ib @ RB.T],
            [nuA, nuB],
            ["front", "rear"],
        )

    def connection(self, q):
        b0, b1 = self.bodies(q, (1.0, 0.0)), self.bodies(q, (0.0, 1.0))
        return np.linalg.solve(
            b0.locked_inertia(), np.stack([b0.shape_momentum(), b1.shape_momentum()], axis=1)
        )

    # Kane & Scher's parametrisation --------------------------------------------------------
    @staticmethod
    def shape_of_theta(theta, alpha, beta):
        """(chi, gamma) of KS's angle theta (chi continuous from 0 at theta = 0)."""
        th = np.atleast_1d(np.asarray(theta, dtype=float))
        turns = np.floor(th / (2 * np.pi))
        A1 = np.array([np.sin(alpha), 0.0, np.cos(alpha)])
        K = np.array([0.0, 0.0, 1.0])
        u = K - (K @ A1) * A1
        u /= np.linalg.norm(u)
        v = np.cross(A1, u)
        B1 = np.stack(
            [
                -np.sin(beta) * np.cos(th),
                -np.sin(beta) * np.sin(th),
                np.full_like(th, np.cos(beta)),
            ],
            -1,
        )
        p = B1 - np.outer(B1 @ A1, A1)
        chi = np.arctan2(p @ v, p @ u)  # in (-pi, pi]
        # continuous lift (beta > alpha: chi winds once, chi(0) = 0, chi(pi) = pi, +2 pi per turn)
        thm = th - 2 * np.pi * turns
        chi = np.where((thm > np.pi) & (chi <= 0), chi + 2 * np.pi, chi) + 2 * np.pi * turns
        g = np.arccos(np.clip(B1 @ A1, -1.0, 1.0))
        return np.stack([chi, g], -1)

    @staticmethod
    def ks_rate(theta, alpha, beta, JI):
        """Transcribed Kane-Scher eq. (5): dpsi/dtheta."""
        ca, sa, cb, sb, ct = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta), np.cos(theta)
        S = np.sqrt(2.0) * (ca * sb + sa * cb * ct) * sb
        T = ca * cb - sa * sb * ct
        return JI * S / ((1 - T) * ((1 - T) + JI * (1 + T)) * np.sqrt(1 + T))

    @classmethod
    def ks_turn(cls, alpha, beta, JI):
        return quad(
            cls.ks_rate,
            0.0,
            2 * np.pi,
            args=(alpha, beta, JI),
            epsabs=1e-13,
            epsrel=1e-13,
            limit=400,
        )[0]

    @classmethod
    def beta_for_flip(cls, alpha, JI, bracket=None):
        """Beta for which the transcribed eq. (5) gives psi(2 pi) = pi (KS's boundary condition)."""
        lo, hi = bracket if bracket is not None else (alpha + 0.05, 1.55)
        return brentq(lambda b: cls.ks_turn(alpha, b, JI) - np.pi, lo, hi, xtol=1e-14)
