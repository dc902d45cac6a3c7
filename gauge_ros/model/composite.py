"""The locked inertia, the shape momentum and the connection's momentum map at many shapes,
compiled: one pass over the kinematic tree per row, no Python per row.

The planner evaluates ``Omega = (I^S)^-1 L^S`` at thousands of shapes per plan (its
holonomies and their forward-difference Jacobians).  Pinocchio's ``ccrba`` computes the same
quantities per row, but from Python each row costs a call and three array reads, which is
twice the C++ work.  :class:`CompositeKernel` reads the tree out of the Pinocchio model once
and evaluates the rows in a loop compiled by numba (:mod:`gauge_ros.model._composite_rows`,
imported on first use).  It agrees with ``ccrba`` to rounding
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

from gauge_ros._typing import FloatArray

_REVOLUTE = {'JointModelRX': (1.0, 0.0, 0.0), 'JointModelRY': (0.0, 1.0, 0.0)}
_REVOLUTE['JointModelRZ'] = (0.0, 0.0, 1.0)
_PRISMATIC = {'JointModelPX': (1.0, 0.0, 0.0), 'JointModelPY': (0.0, 1.0, 0.0)}
_PRISMATIC['JointModelPZ'] = (0.0, 0.0, 1.0)


def _kernel() -> Callable[..., Any]:
    """The compiled row loop (:func:`gauge_ros.model._composite_rows.rows`; numba, cached on
    disk after the first compilation)."""
    from gauge_ros.model import _composite_rows  # noqa: PLC0415 - numba: optional, slow import

    return _composite_rows.rows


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
            import numba  # noqa: F401, PLC0415 - numba: optional, ~1 s import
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
        """Number of shape coordinates (the bodies after the root)."""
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
