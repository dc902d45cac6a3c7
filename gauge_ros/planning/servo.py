"""The servo torque of a free-floating robot and its derivatives, on a path's time nodes.

``M [a_b; qdd] + h = [0; tau]`` (:mod:`gauge_ros.model.dynamics`: base free, zero momentum,
zero gravity) plus the URDF damping ``b qdot``: :class:`ServoDynamics` evaluates it with
Pinocchio node by node and eliminates the base in one numpy batch, with the exact
derivatives the least-effort descent (:mod:`gauge_ros.planning.effort`) needs.  Closed loops
of that objective run on the uniform clock (:class:`UniformClockPath`); the effort integral
``int |tau + b qdot|^2 dt`` is a Gauss-Legendre sum (:class:`Quadrature`, :func:`servo_effort`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gauge_ros._typing import FloatArray
from gauge_ros.planning.path import ShapePath


class ServoDynamics:
    """Servo torque ``tau + b qdot`` of the free-floating robot (base free, zero momentum, zero
    gravity) and its exact derivatives with respect to the joint positions, velocities and
    accelerations (:mod:`gauge_ros.planning.effort`, module docstring)."""

    def __init__(self, model: Any) -> None:
        import pinocchio as pin  # noqa: PLC0415 - heavy; loaded by the effort objective only

        self._pin = pin
        self.model = model
        pm = pin.Model(model.pin_model)
        pm.gravity.linear = np.zeros(3)
        self.pm, self.data = pm, pm.createData()
        self.n = int(model.n)
        self.damping = np.asarray(model.joint_damping, dtype=float).reshape(self.n)
        # joint j is the velocity coordinate 6 + j and Omega is the root's (FreeFloatingModel)
        self.analytic_connection = bool(
            getattr(model, '_ref_plain', False) and getattr(model, '_q_tail', False)
        )

    def configurations(self, Q: FloatArray) -> FloatArray:
        """Pinocchio configurations (N, nq) of the rows of Q, base at the identity."""
        if self.analytic_connection:  # joint j is configuration 7 + j
            QP = np.zeros((len(Q), 7 + self.n))
            QP[:, 6] = 1.0
            QP[:, 7:] = Q
            return QP
        return np.stack([self.model.pin_configuration(q) for q in Q])

    def _mass_matrices(self, Q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Pinocchio configurations (N, nq) and joint-space inertia M (N, nv, nv) at the rows
        of Q (one ``crba`` per row; the batch algebra afterwards is numpy's)."""
        pin, pm, d = self._pin, self.pm, self.data
        QP = self.configurations(Q)
        M = np.empty((len(Q), pm.nv, pm.nv))
        for i, qp in enumerate(QP):
            M[i] = pin.crba(pm, d, qp)
        iu = np.triu_indices(pm.nv, 1)
        M[:, iu[1], iu[0]] = M[:, iu[0], iu[1]]
        return QP, M

    def torques(self, Q: FloatArray, Qd: FloatArray, Qdd: FloatArray) -> FloatArray:
        """(N, n) servo torque at the rows of (Q, Qd, Qdd), no derivatives."""
        pin, pm, d = self._pin, self.pm, self.data
        QP, M = self._mass_matrices(Q)
        Mbb, Mbj, Mjb, Mjj = M[:, :6, :6], M[:, :6, 6:], M[:, 6:, :6], M[:, 6:, 6:]
        V = np.concatenate([-np.linalg.solve(Mbb, (Mbj @ Qd[:, :, None]))[..., 0], Qd], axis=1)
        h = np.empty((len(Q), pm.nv))
        for i in range(len(Q)):
            h[i] = pin.nonLinearEffects(pm, d, QP[i], V[i])
        rhs = h[:, :6] + (Mbj @ Qdd[:, :, None])[..., 0]
        a_b = -np.linalg.solve(Mbb, rhs[:, :, None])
        out: FloatArray = (
            (Mjb @ a_b)[..., 0] + (Mjj @ Qdd[:, :, None])[..., 0] + h[:, 6:] + self.damping * Qd
        )
        return out

    def torque(self, q: FloatArray, qd: FloatArray, qdd: FloatArray) -> FloatArray:
        """(n,) servo torque only (no derivatives)."""
        out: FloatArray = self.torques(q[None], qd[None], qdd[None])[0]
        return out

    def linearise_batch(
        self, Q: FloatArray, Qd: FloatArray, Qdd: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """At the rows of (Q, Qd, Qdd): (tau (N, n), dtau/dq, dtau/dqdot, dtau/dqddot, each
        (N, n, n)): the Pinocchio calls per row, the elimination of the base in one batch."""
        pin, pm, d = self._pin, self.pm, self.data
        N, nv = len(Q), pm.nv
        QP, M = self._mass_matrices(Q)
        Mbb_inv = np.linalg.inv(M[:, :6, :6])
        Mbj, Mjb = M[:, :6, 6:], M[:, 6:, :6]
        vb = -(Mbb_inv @ (Mbj @ Qd[:, :, None]))[..., 0]  # zero momentum: the base rows of M v
        V = np.concatenate([vb, Qd], axis=1)
        h = np.empty((N, nv))
        for i in range(N):
            h[i] = pin.nonLinearEffects(pm, d, QP[i], V[i])
        ab = -(Mbb_inv @ (h[:, :6] + (Mbj @ Qdd[:, :, None])[..., 0])[:, :, None])[..., 0]
        Acc = np.concatenate([ab, Qdd], axis=1)  # unactuated base rows
        dMv_dq = np.empty((N, 6, self.n))
        Fq, Fv = np.empty((N, nv, nv)), np.empty((N, nv, nv))
        tau_full = np.empty((N, nv))
        zero = np.zeros(nv)
        for i in range(N):
            # d(M v)/dq at fixed v = RNEA derivative at zero velocity, acceleration v (no gravity)
            pin.computeRNEADerivatives(pm, d, QP[i], zero, V[i])
            dMv_dq[i] = d.dtau_dq[:6, 6:]
            pin.computeRNEADerivatives(pm, d, QP[i], V[i], Acc[i])
            Fq[i], Fv[i], tau_full[i] = d.dtau_dq, d.dtau_dv, d.tau
        dvb_dq = -Mbb_inv @ dMv_dq
        dvb_dqd = -Mbb_inv @ Mbj
        Xq = Fq[:, :, 6:] + Fv[:, :, :6] @ dvb_dq
        Xqd = Fv[:, :, 6:] + Fv[:, :, :6] @ dvb_dqd
        elim = Mjb @ Mbb_inv  # the base acceleration absorbs the base rows

        def red(X: FloatArray) -> FloatArray:
            out: FloatArray = X[:, 6:] - elim @ X[:, :6]
            return out

        tau = tau_full[:, 6:] - (elim @ tau_full[:, :6, None])[..., 0] + self.damping * Qd
        Dqd = red(Xqd) + np.diag(self.damping)
        return tau, red(Xq), Dqd, red(M[:, :, 6:])

    def linearise(
        self, q: FloatArray, qd: FloatArray, qdd: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(tau, dtau/dq, dtau/dqdot, dtau/dqddot), each derivative (n, n)."""
        tau, Dq, Dqd, Dqdd = self.linearise_batch(q[None], qd[None], qdd[None])
        return tau[0], Dq[0], Dqd[0], Dqdd[0]


Clock = Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]]


def uniform_clock(u: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """sigma(u) = u: the loop runs at a constant rate (sigma, dsigma/du, d2sigma/du2)."""
    uu = np.asarray(u, dtype=float)
    return uu, np.ones_like(uu), np.zeros_like(uu)


class UniformClockPath(ShapePath):
    """A closed :class:`~gauge_ros.planning.path.ShapePath` run on the clock sigma = t/T.

    The minimum-jerk clock of the default planner brings every joint to rest at the ends by
    slowing the clock (its peak rate is 1.875 times the mean, which costs torque); here the
    loop's own coefficients do it: ``q'(0) = q''(0) = 0`` per joint, linear constraints that
    :func:`minimise_effort` keeps (the derivatives at sigma = 1 equal those at 0)."""

    def in_time(
        self, t: ArrayLike, T: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Positions, velocities and accelerations (N, n) at the times ``t`` of [0, T]."""
        tt = np.asarray(t, dtype=float).reshape(-1)
        s = np.clip(tt / T, 0.0, 1.0)
        Q = np.tile(self.q0_full, (tt.shape[0], 1))
        V, A = np.zeros_like(Q), np.zeros_like(Q)
        Q[:, self.idx] = self.allowed(s, 0)
        V[:, self.idx] = self.allowed(s, 1) / T
        A[:, self.idx] = self.allowed(s, 2) / (T * T)
        return Q, V, A


class Quadrature:
    """Gauss-Legendre nodes in time over [0, T] and the clock sigma(t/T) with its derivatives."""

    def __init__(self, T: float, N: int, clock: Clock) -> None:
        x, w = np.polynomial.legendre.leggauss(N)
        u = 0.5 * (x + 1.0)
        self.t = u * T
        self.w = 0.5 * w * T
        s, ds, dds = clock(u)
        self.s, self.ds, self.dds = s, ds / T, dds / (T * T)


def effort_limits(model: Any, n: int) -> tuple[FloatArray, FloatArray]:
    """The URDF effort limits and joint friction (n,) (inf and 0 where the model has none)."""
    eff = np.asarray(getattr(model, 'effort_limit', np.full(n, np.inf)), dtype=float).reshape(n)
    fric = np.asarray(getattr(model, 'joint_friction', np.zeros(n)), dtype=float).reshape(n)
    return eff, fric


def servo_effort(model: Any, path: ShapePath, T: float, N: int = 64) -> float:
    """The servo effort int |tau + b qdot|^2 dt of ``path`` at duration T (Gauss-Legendre, N
    nodes)."""
    qz = Quadrature(T, N, uniform_clock)  # nodes and weights in t only: path.in_time clocks
    Q, V, A = path.in_time(qz.t, T)
    dyn = ServoDynamics(model)
    tau = dyn.torques(Q, V, A)
    return float(np.sum(qz.w * np.sum(tau * tau, axis=1)))
