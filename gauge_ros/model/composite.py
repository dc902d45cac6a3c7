"""The locked inertia, the shape momentum and the connection's momentum map at many shapes,
compiled: one pass over the kinematic tree per row, no Python per row.

The planner evaluates ``Omega = (I^S)^-1 L^S`` at thousands of shapes per plan (its
holonomies and their forward-difference Jacobians).  Pinocchio's ``ccrba`` computes the same
quantities per row, but from Python each row costs a call and three array reads, which is
twice the C++ work.  :class:`CompositeKernel` reads the tree out of the Pinocchio model once
and evaluates the rows in a loop compiled by numba.  It agrees with ``ccrba`` to rounding
(``test/test_model_composite.py``: 1e-12 relative, every bundled robot); it is not bit for
bit the same, so :meth:`~gauge_ros.model.robot.FreeFloatingModel.gauge_terms`, which the
estimation shares between the live node and replay, keeps using Pinocchio.

Frames and conventions (those of :mod:`gauge_ros.model.robot`): the free flyer is at the
identity pose and held still, so world axes are the root link's axes.  Pinocchio joint ``i``
has placement ``(R_i, p_i)`` in world, its body mass ``m_i``, CoM lever ``c_i`` and rotational
inertia ``J_i`` about that CoM in joint-``i`` axes (``model.inertias[i]``, fixed links merged).
With ``x_i = p_i + R_i c_i``, ``r_i = x_i - x_com``, ``w_i`` the body's angular velocity and
``xdot_i`` its CoM velocity (world axes):

* locked inertia (paper: ``I^S_ab = sum m (s^2 delta_ab - s_a s_b)``, plus the bodies' own
  inertias) ``I^S = sum_i R_i J_i R_i^T + m_i (|r_i|^2 1 - r_i r_i^T)``;
* shape momentum about the CoM ``L^S = sum_i R_i J_i R_i^T w_i + m_i r_i x xdot_i``;
* the momentum map ``dL^S/dqdot_j``: with ``S_j`` the subtree of joint j, its composite
  ``I_j = sum_{S_j} (R J R^T + m (|r|^2 1 - r r^T))`` and first moment ``h_j = sum_{S_j} m r``,
  a revolute joint with world axis ``a`` through ``p_j`` gives ``I_j a + h_j x (a x (x_com -
  p_j))`` and a prismatic one ``h_j x a``.  Its columns are Pinocchio's ``Ag[3:6, 6:]``.

Joint kinds compiled: revolute (RX, RY, RZ, unaligned) and prismatic (PX, PY, PZ, unaligned),
one coordinate each; other trees (continuous joints, spherical, planar) return None from
:meth:`CompositeKernel.from_pinocchio`, and the caller keeps Pinocchio's per-row calls.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

_REVOLUTE = {'JointModelRX': (1.0, 0.0, 0.0), 'JointModelRY': (0.0, 1.0, 0.0)}
_REVOLUTE['JointModelRZ'] = (0.0, 0.0, 1.0)
_PRISMATIC = {'JointModelPX': (1.0, 0.0, 0.0), 'JointModelPY': (0.0, 1.0, 0.0)}
_PRISMATIC['JointModelPZ'] = (0.0, 0.0, 1.0)

_compiled: dict[str, Callable[..., Any]] = {}


def _kernel() -> Callable[..., Any]:
    """The compiled row loop (numba, cached on disk after the first compilation)."""
    if 'rows' not in _compiled:
        import numba

        _compiled['rows'] = numba.njit(cache=True, nogil=True)(_rows)
    return _compiled['rows']


def _rows(  # pragma: no cover - runs compiled; the test compares it with Pinocchio
    parent: NDArray[np.int64],
    prismatic: NDArray[np.bool_],
    axis: FloatArray,
    R0: FloatArray,
    p0: FloatArray,
    mass: FloatArray,
    lever: FloatArray,
    J: FloatArray,
    Q: FloatArray,
    Qd: FloatArray,
    want_map: bool,
    I_out: FloatArray,
    L_out: FloatArray,
    M_out: FloatArray,
) -> None:
    """Row k of (Q, Qd): I^S into I_out[k], L^S into L_out[k] and, if want_map, dL^S/dqdot
    into M_out[k] (3 x n).  Tree index 0 is the root body; body b > 0 has parent[b] < b and
    coordinate b - 1 of Q."""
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
    Rpl = np.empty((3, 3))
    Rj = np.empty((3, 3))
    RJ = np.empty((3, 3))
    mtot = 0.0
    for b in range(nb):
        mtot += mass[b]
    for k in range(Q.shape[0]):
        # kinematics: placements, angular velocities, origin velocities (world axes)
        for b in range(nb):
            if b == 0:
                for i in range(3):
                    p[0, i] = p0[0, i]
                    w[0, i] = 0.0
                    pd[0, i] = 0.0
                    for j in range(3):
                        R[0, i, j] = R0[0, i, j]
                continue
            a = parent[b]
            qb = Q[k, b - 1]
            qdb = Qd[k, b - 1]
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
            if prismatic[b]:
                for i in range(3):
                    p[b, i] += aw[b, i] * qb
                    for j in range(3):
                        R[b, i, j] = Rpl[i, j]
            else:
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
        # CoMs, their velocities, the bodies' inertias in world axes
        com0 = 0.0
        com1 = 0.0
        com2 = 0.0
        for b in range(nb):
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
        # each body's share of I^S and L^S about the CoM
        L0 = 0.0
        L1 = 0.0
        L2 = 0.0
        for b in range(nb):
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
        L_out[k, 0] = L0
        L_out[k, 1] = L1
        L_out[k, 2] = L2
        # subtree sums, leaves first (parent[b] < b)
        for b in range(nb - 1, 0, -1):
            a = parent[b]
            for i in range(3):
                Sh[a, i] += Sh[b, i]
                for j in range(3):
                    SI[a, i, j] += SI[b, i, j]
        for i in range(3):
            for j in range(3):
                I_out[k, i, j] = SI[0, i, j]
        if not want_map:
            continue
        for b in range(1, nb):
            a0, a1, a2 = aw[b, 0], aw[b, 1], aw[b, 2]
            h0, h1, h2 = Sh[b, 0], Sh[b, 1], Sh[b, 2]
            if prismatic[b]:
                M_out[k, 0, b - 1] = h1 * a2 - h2 * a1
                M_out[k, 1, b - 1] = h2 * a0 - h0 * a2
                M_out[k, 2, b - 1] = h0 * a1 - h1 * a0
                continue
            e0 = com0 - p[b, 0]
            e1 = com1 - p[b, 1]
            e2 = com2 - p[b, 2]
            c0 = a1 * e2 - a2 * e1
            c1 = a2 * e0 - a0 * e2
            c2 = a0 * e1 - a1 * e0
            for i in range(3):
                M_out[k, i, b - 1] = SI[b, i, 0] * a0 + SI[b, i, 1] * a1 + SI[b, i, 2] * a2
            M_out[k, 0, b - 1] += h1 * c2 - h2 * c1
            M_out[k, 1, b - 1] += h2 * c0 - h0 * c2
            M_out[k, 2, b - 1] += h0 * c1 - h1 * c0


@dataclass(frozen=True)
class CompositeKernel:
    """The kinematic tree of a free-flyer Pinocchio model whose joints after the free flyer
    are one-coordinate revolute or prismatic joints, in Pinocchio's order (``q[7:]``): tree
    index 0 is the root body (joint 1, the free flyer at the identity), index b > 0 is
    Pinocchio joint b + 1 with coordinate b - 1."""

    parent: NDArray[np.int64]
    prismatic: NDArray[np.bool_]
    axis: FloatArray
    R0: FloatArray
    p0: FloatArray
    mass: FloatArray
    lever: FloatArray
    J: FloatArray

    @classmethod
    def from_pinocchio(cls, pm: Any) -> CompositeKernel | None:
        """The tree of ``pm`` (joint 1 a free flyer), or None if a joint kind is not compiled
        or numba is missing."""
        try:
            import numba  # noqa: F401
        except ImportError:
            return None
        nb = pm.njoints - 1
        if nb < 1 or pm.joints[1].shortname() != 'JointModelFreeFlyer':
            return None
        parent = np.zeros(nb, dtype=np.int64)
        prismatic = np.zeros(nb, dtype=bool)
        axis = np.zeros((nb, 3))
        R0 = np.empty((nb, 3, 3))
        p0 = np.empty((nb, 3))
        mass = np.empty(nb)
        lever = np.empty((nb, 3))
        J = np.empty((nb, 3, 3))
        for b in range(nb):
            jid = b + 1
            jm = pm.joints[jid]
            M = pm.jointPlacements[jid]
            R0[b], p0[b] = M.rotation, M.translation
            Y = pm.inertias[jid]
            mass[b], lever[b], J[b] = Y.mass, Y.lever, Y.inertia
            if b == 0:
                continue
            if jm.nq != 1 or jm.nv != 1 or jm.idx_q != 7 + b - 1 or jm.idx_v != 6 + b - 1:
                return None
            parent[b] = pm.parents[jid] - 1
            kind = jm.shortname()
            if kind in _REVOLUTE:
                axis[b] = _REVOLUTE[kind]
            elif kind in _PRISMATIC:
                axis[b], prismatic[b] = _PRISMATIC[kind], True
            elif kind in ('JointModelRevoluteUnaligned', 'JointModelPrismaticUnaligned'):
                axis[b] = np.asarray(jm.extract().axis, dtype=float).ravel()
                prismatic[b] = kind == 'JointModelPrismaticUnaligned'
            else:
                return None
            if not 0 <= parent[b] < b:
                return None
        return cls(parent, prismatic, axis, R0, p0, mass, lever, J)

    @property
    def n(self) -> int:
        return len(self.parent) - 1

    def inertia_momentum(self, Q: FloatArray, Qd: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(I^S (N, 3, 3), L^S (N, 3)) at the rows of (Q, Qd), root axes, about the CoM."""
        N = len(Q)
        I, L = np.empty((N, 3, 3)), np.empty((N, 3))
        self._run(Q, Qd, False, I, L, np.empty((0, 3, self.n)))
        return I, L

    def inertia_map(self, Q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(I^S (N, 3, 3), dL^S/dqdot (N, 3, n)) at the rows of Q: Pinocchio's ``Ag[3:6, 3:6]``
        and ``Ag[3:6, 6:]`` with the free flyer at the identity."""
        N = len(Q)
        I, M = np.empty((N, 3, 3)), np.empty((N, 3, self.n))
        self._run(Q, np.zeros_like(Q), True, I, np.empty((N, 3)), M)
        return I, M

    def _run(
        self,
        Q: FloatArray,
        Qd: FloatArray,
        want_map: bool,
        I: FloatArray,
        L: FloatArray,
        M: FloatArray,
    ) -> None:
        _kernel()(
            self.parent,
            self.prismatic,
            self.axis,
            self.R0,
            self.p0,
            self.mass,
            self.lever,
            self.J,
            np.ascontiguousarray(Q, dtype=float),
            np.ascontiguousarray(Qd, dtype=float),
            want_map,
            I,
            L,
            M,
        )
