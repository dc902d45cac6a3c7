"""The compiled row loop of :mod:`gauge_ros.model.composite` (numba; imported on first use).

Row k of (Q, Qd), one pass over the tree per step: :func:`_kinematics` (placements, angular
and origin velocities, world axes), :func:`_world_bodies` (CoMs, their velocities, the bodies'
inertias in world axes, the total CoM), :func:`_shares` (each body's share of I^S and its
L^S about the CoM), :func:`_subtree_sums` and :func:`_momentum_map` (dL^S/dqdot).  The
formulas are those of :mod:`gauge_ros.model.composite`; every helper does its float
operations in the order of the single loop it was cut from, so the outputs are the same bits.
Tree index 0 is the root body; body b > 0 has parent[b] < b and coordinate b - 1 of Q.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

_jit = numba.njit(cache=True, nogil=True)


@_jit
def rows(  # pragma: no cover - runs compiled; the test compares it with Pinocchio
    parent: NDArray[np.int64],
    prismatic: NDArray[np.bool_],
    axis: NDArray[np.float64],
    R0: NDArray[np.float64],
    p0: NDArray[np.float64],
    mass: NDArray[np.float64],
    lever: NDArray[np.float64],
    J: NDArray[np.float64],
    Q: NDArray[np.float64],
    Qd: NDArray[np.float64],
    want_map: bool,
    I_out: NDArray[np.float64],
    L_out: NDArray[np.float64],
    M_out: NDArray[np.float64],
) -> None:
    """Every row k of (Q, Qd): I^S into I_out[k], L^S into L_out[k] and, if want_map,
    dL^S/dqdot into M_out[k] (3 x n)."""
    nb = parent.shape[0]
    R = np.empty((nb, 3, 3))
    p = np.empty((nb, 3))
    w = np.empty((nb, 3))
    pd = np.empty((nb, 3))
    aw = np.empty((nb, 3))
    x = np.empty((nb, 3))
    xd = np.empty((nb, 3))
    Iw = np.empty((nb, 3, 3))
    SI = np.empty((nb, 3, 3))
    Sh = np.empty((nb, 3))
    Rpl = np.empty((3, 3))  # scratch of the helpers
    Rj = np.empty((3, 3))
    RJ = np.empty((3, 3))
    mtot = 0.0
    for b in range(nb):
        mtot += mass[b]
    for k in range(Q.shape[0]):
        _kinematics(parent, prismatic, axis, R0, p0, Q[k], Qd[k], R, p, w, pd, aw, Rpl, Rj)
        com0, com1, com2 = _world_bodies(R, p, w, pd, mass, lever, J, mtot, x, xd, Iw, RJ)
        L0, L1, L2 = _shares(mass, x, xd, w, Iw, com0, com1, com2, SI, Sh)
        L_out[k, 0] = L0
        L_out[k, 1] = L1
        L_out[k, 2] = L2
        _subtree_sums(parent, SI, Sh)
        for i in range(3):
            for j in range(3):
                I_out[k, i, j] = SI[0, i, j]
        if want_map:
            _momentum_map(prismatic, aw, p, SI, Sh, com0, com1, com2, M_out[k])


@_jit
def _kinematics(  # pragma: no cover - runs compiled
    parent: NDArray[np.int64],
    prismatic: NDArray[np.bool_],
    axis: NDArray[np.float64],
    R0: NDArray[np.float64],
    p0: NDArray[np.float64],
    q: NDArray[np.float64],
    qd: NDArray[np.float64],
    R: NDArray[np.float64],
    p: NDArray[np.float64],
    w: NDArray[np.float64],
    pd: NDArray[np.float64],
    aw: NDArray[np.float64],
    Rpl: NDArray[np.float64],
    Rj: NDArray[np.float64],
) -> None:
    """Placements (R, p), angular velocities w, origin velocities pd and joint axes aw of all
    bodies, world axes, at the shape q with rates qd (the root at R0[0], p0[0], held still);
    Rpl, Rj: 3 x 3 scratch."""
    for i in range(3):
        p[0, i] = p0[0, i]
        w[0, i] = 0.0
        pd[0, i] = 0.0
        for j in range(3):
            R[0, i, j] = R0[0, i, j]
    for b in range(1, parent.shape[0]):
        a = parent[b]
        _place(b, a, q[b - 1], prismatic[b], axis, R0, p0, R, p, aw, Rpl, Rj)
        qdb = qd[b - 1]
        d0 = p[b, 0] - p[a, 0]
        d1 = p[b, 1] - p[a, 1]
        d2 = p[b, 2] - p[a, 2]
        wa0, wa1, wa2 = w[a, 0], w[a, 1], w[a, 2]
        pd[b, 0] = pd[a, 0] + wa1 * d2 - wa2 * d1
        pd[b, 1] = pd[a, 1] + wa2 * d0 - wa0 * d2
        pd[b, 2] = pd[a, 2] + wa0 * d1 - wa1 * d0
        for i in range(3):
            if prismatic[b]:
                w[b, i] = w[a, i]
                pd[b, i] += aw[b, i] * qdb
            else:
                w[b, i] = w[a, i] + aw[b, i] * qdb


@_jit
def _place(  # pragma: no cover - runs compiled
    b: int,
    a: int,
    qb: float,
    prismatic: bool,
    axis: NDArray[np.float64],
    R0: NDArray[np.float64],
    p0: NDArray[np.float64],
    R: NDArray[np.float64],
    p: NDArray[np.float64],
    aw: NDArray[np.float64],
    Rpl: NDArray[np.float64],
    Rj: NDArray[np.float64],
) -> None:
    """Body b's placement (R[b], p[b]) and world joint axis aw[b] from its parent a's and the
    joint coordinate qb: the fixed placement (R0[b], p0[b]), then the joint's rotation about
    (Rodrigues) or translation along its axis."""
    for i in range(3):
        s = p[a, i]
        for j in range(3):
            s += R[a, i, j] * p0[b, j]
            t = 0.0
            for l in range(3):
                t += R[a, i, l] * R0[b, l, j]
            Rpl[i, j] = t
        p[b, i] = s
    for i in range(3):
        t = 0.0
        for j in range(3):
            t += Rpl[i, j] * axis[b, j]
        aw[b, i] = t
    if prismatic:
        for i in range(3):
            p[b, i] += aw[b, i] * qb
            for j in range(3):
                R[b, i, j] = Rpl[i, j]
        return
    ux, uy, uz = axis[b, 0], axis[b, 1], axis[b, 2]
    c, s_ = np.cos(qb), np.sin(qb)
    v = 1.0 - c
    Rj[0, 0] = c + v * ux * ux
    Rj[0, 1] = v * ux * uy - s_ * uz
    Rj[0, 2] = v * ux * uz + s_ * uy
    Rj[1, 0] = v * ux * uy + s_ * uz
    Rj[1, 1] = c + v * uy * uy
    Rj[1, 2] = v * uy * uz - s_ * ux
    Rj[2, 0] = v * ux * uz - s_ * uy
    Rj[2, 1] = v * uy * uz + s_ * ux
    Rj[2, 2] = c + v * uz * uz
    for i in range(3):
        for j in range(3):
            t = 0.0
            for l in range(3):
                t += Rpl[i, l] * Rj[l, j]
            R[b, i, j] = t


@_jit
def _world_bodies(  # pragma: no cover - runs compiled
    R: NDArray[np.float64],
    p: NDArray[np.float64],
    w: NDArray[np.float64],
    pd: NDArray[np.float64],
    mass: NDArray[np.float64],
    lever: NDArray[np.float64],
    J: NDArray[np.float64],
    mtot: float,
    x: NDArray[np.float64],
    xd: NDArray[np.float64],
    Iw: NDArray[np.float64],
    RJ: NDArray[np.float64],
) -> tuple[float, float, float]:
    """The bodies' CoMs x, their velocities xd and inertias Iw = R J R^T (world axes);
    returns the total CoM.  RJ: 3 x 3 scratch."""
    com0 = 0.0
    com1 = 0.0
    com2 = 0.0
    for b in range(R.shape[0]):
        for i in range(3):
            t = p[b, i]
            for j in range(3):
                t += R[b, i, j] * lever[b, j]
            x[b, i] = t
        rc0 = x[b, 0] - p[b, 0]
        rc1 = x[b, 1] - p[b, 1]
        rc2 = x[b, 2] - p[b, 2]
        xd[b, 0] = pd[b, 0] + w[b, 1] * rc2 - w[b, 2] * rc1
        xd[b, 1] = pd[b, 1] + w[b, 2] * rc0 - w[b, 0] * rc2
        xd[b, 2] = pd[b, 2] + w[b, 0] * rc1 - w[b, 1] * rc0
        com0 += mass[b] * x[b, 0]
        com1 += mass[b] * x[b, 1]
        com2 += mass[b] * x[b, 2]
        for i in range(3):  # RJ = R_b J_b
            for j in range(3):
                RJ[i, j] = (
                    R[b, i, 0] * J[b, 0, j] + R[b, i, 1] * J[b, 1, j] + R[b, i, 2] * J[b, 2, j]
                )
        for i in range(3):  # Iw = RJ R_b^T, symmetric
            for j in range(i, 3):
                t = RJ[i, 0] * R[b, j, 0] + RJ[i, 1] * R[b, j, 1] + RJ[i, 2] * R[b, j, 2]
                Iw[b, i, j] = t
                Iw[b, j, i] = t
    com0 /= mtot
    com1 /= mtot
    com2 /= mtot
    return com0, com1, com2


@_jit
def _shares(  # pragma: no cover - runs compiled
    mass: NDArray[np.float64],
    x: NDArray[np.float64],
    xd: NDArray[np.float64],
    w: NDArray[np.float64],
    Iw: NDArray[np.float64],
    com0: float,
    com1: float,
    com2: float,
    SI: NDArray[np.float64],
    Sh: NDArray[np.float64],
) -> tuple[float, float, float]:
    """Each body's share of I^S about the CoM into SI and its first moment m r into Sh;
    returns L^S about the CoM."""
    L0 = 0.0
    L1 = 0.0
    L2 = 0.0
    for b in range(mass.shape[0]):
        m = mass[b]
        r0 = x[b, 0] - com0
        r1 = x[b, 1] - com1
        r2 = x[b, 2] - com2
        rr = r0 * r0 + r1 * r1 + r2 * r2
        r = (r0, r1, r2)
        for i in range(3):
            for j in range(3):
                SI[b, i, j] = Iw[b, i, j] - m * r[i] * r[j]
            SI[b, i, i] += m * rr
        Sh[b, 0] = m * r0
        Sh[b, 1] = m * r1
        Sh[b, 2] = m * r2
        L0 += Iw[b, 0, 0] * w[b, 0] + Iw[b, 0, 1] * w[b, 1] + Iw[b, 0, 2] * w[b, 2]
        L1 += Iw[b, 1, 0] * w[b, 0] + Iw[b, 1, 1] * w[b, 1] + Iw[b, 1, 2] * w[b, 2]
        L2 += Iw[b, 2, 0] * w[b, 0] + Iw[b, 2, 1] * w[b, 1] + Iw[b, 2, 2] * w[b, 2]
        L0 += m * (r1 * xd[b, 2] - r2 * xd[b, 1])
        L1 += m * (r2 * xd[b, 0] - r0 * xd[b, 2])
        L2 += m * (r0 * xd[b, 1] - r1 * xd[b, 0])
    return L0, L1, L2


@_jit
def _subtree_sums(  # pragma: no cover - runs compiled
    parent: NDArray[np.int64], SI: NDArray[np.float64], Sh: NDArray[np.float64]
) -> None:
    """SI, Sh of each body -> the sums over its subtree, leaves first (parent[b] < b)."""
    for b in range(parent.shape[0] - 1, 0, -1):
        a = parent[b]
        for i in range(3):
            Sh[a, i] += Sh[b, i]
            for j in range(3):
                SI[a, i, j] += SI[b, i, j]


@_jit
def _momentum_map(  # pragma: no cover - runs compiled
    prismatic: NDArray[np.bool_],
    aw: NDArray[np.float64],
    p: NDArray[np.float64],
    SI: NDArray[np.float64],
    Sh: NDArray[np.float64],
    com0: float,
    com1: float,
    com2: float,
    M: NDArray[np.float64],
) -> None:
    """dL^S/dqdot (3 x n) into M: ``I_j a + h_j x (a x (x_com - p_j))`` for a revolute joint,
    ``h_j x a`` for a prismatic one (subtree sums I_j, h_j; world axis a)."""
    for b in range(1, prismatic.shape[0]):
        a0, a1, a2 = aw[b, 0], aw[b, 1], aw[b, 2]
        h0, h1, h2 = Sh[b, 0], Sh[b, 1], Sh[b, 2]
        if prismatic[b]:
            M[0, b - 1] = h1 * a2 - h2 * a1
            M[1, b - 1] = h2 * a0 - h0 * a2
            M[2, b - 1] = h0 * a1 - h1 * a0
            continue
        e0 = com0 - p[b, 0]
        e1 = com1 - p[b, 1]
        e2 = com2 - p[b, 2]
        c0 = a1 * e2 - a2 * e1
        c1 = a2 * e0 - a0 * e2
        c2 = a0 * e1 - a1 * e0
        for i in range(3):
            M[i, b - 1] = SI[b, i, 0] * a0 + SI[b, i, 1] * a1 + SI[b, i, 2] * a2
        M[0, b - 1] += h1 * c2 - h2 * c1
        M[1, b - 1] += h2 * c0 - h0 * c2
        M[2, b - 1] += h0 * c1 - h1 * c0
