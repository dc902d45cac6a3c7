"""Least-effort attitude plans: among the exact plans, one with a small servo effort.

The default planner (:func:`gauge_ros.planning.planner.plan_attitude`) returns an *exact* shape
loop (its holonomy is the target: paper eq. (cat_equation) ``omega dt = -A(q) dq`` integrated
around the loop) that is short and slow.  Slow is not cheap: the servo torque of a free-floating
robot (:mod:`gauge_ros.model.dynamics`: ``M [a_b; qdd] + h = [0; tau]``, base free, zero
momentum, zero gravity) depends on which joints move and how, and a coordinated motion of many
joints can turn the base for far less torque than two heavy joints looping.  This module
minimises the servo effort

    E(C) = int_0^T |tau(t) + b qdot(t)|^2 dt          (inverse dynamics + URDF damping)

over the coefficients C of the loop family of :mod:`gauge_ros.planning.path` (per moved joint
``sum_k x_k sin(2 pi k sigma) + y_k (1 - cos(2 pi k sigma))``, ``harmonics`` harmonics; closed
loops run on the uniform clock sigma = t/T, :class:`UniformClockPath`, a final shape on the
planner's minimum-jerk clock), subject to

* the holonomy ``e(C) = log(R_aim^T H(C)) = 0`` (H: midpoint rule in sigma, whose exact
  derivative is :func:`~gauge_ros.planning.holonomy.holonomy_jacobian`), and on the uniform
  clock rest at the ends, ``q'(0) = q''(0) = 0``; both are kept by Newton corrections after
  every step, so every accepted iterate is an exact plan;
* the position (the planner's margin), velocity, acceleration and effort limits, as quadratic
  penalties (positions, speeds, accelerations on a dense grid; torques on the quadrature
  nodes), then checked on a dense grid by the planner's
  :class:`~gauge_ros.planning.feasibility.DynamicLimits`: a plan over a limit is never returned.

Start (:func:`effort_guess`): in the small-loop limit the rotation is a quadratic form of the
coefficients (areas times the curvature F(q0), DESIGN.md body convention) and the effort is a
quadratic form too (the servo torque linearised at rest), so the cheapest loops are a
generalised eigenvector; amplitudes beyond the joint room are priced in.  That direction is
followed in the angle (continuation: alpha theta for alpha = 1/16 ... 1, loops scaled by
sqrt(alpha), each level made exact and improved).  Where this fails, the default plan is the
start (one more harmonic, its clock), and where that does not improve, the default plan is
returned.

Descent: Gauss-Newton SQP.  The residual is ``r_i = sqrt(w_i) (tau_i + b qdot_i)`` on
Gauss-Legendre nodes in time; its Jacobian is exact: Pinocchio's RNEA derivatives
``dF/dq, dF/dv`` of the whole free-floating system, with the base twist from momentum
conservation (``M_bb v_b = -M_bj qdot``; its q-derivative from ``d(M v)/dq``, the RNEA
derivative at zero velocity and acceleration v) and the base acceleration eliminated by the
unactuated rows (``dtau = dF_j - M_jb M_bb^-1 dF_b``); Pinocchio is called node by node, the
elimination runs on all nodes in one numpy batch.  The holonomy's Jacobian is exact for the
midpoint map, with the connection derivative analytic (``d_j Omega = (I^S)^-1 (d_j L^S -
d_j(I^S) Omega)`` from Pinocchio's centroidal momentum derivative: three calls per node where
differences take one per moved joint).  Each step solves the KKT system of
``min |r + J dC|^2`` under the linearised constraints, within a trust region; it is kept when
the objective of the Newton-corrected (exact) path decreases.  The reported prediction (the
gauge core's ``integrate_shape_path``, :func:`~gauge_ros.planning.holonomy.predict`) is then
made exact by defect correction, as the default planner does.

Only zero angular momentum: with L != 0 the holonomy depends on the timing.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gauge_ros.errors import BadInputError
from gauge_ros.gauge import so3
from gauge_ros.planning._lie import right_jacobian
from gauge_ros.planning.feasibility import (
    EFFORT_MARGIN,
    VELOCITY_MARGIN,
    DynamicLimits,
    DynamicProfile,
    acceleration_limits,
)
from gauge_ros.planning.holonomy import holonomy_jacobian, omegas, predict
from gauge_ros.planning.path import LoopBasis, ShapePath, warp
from gauge_ros.planning.planner import (
    POSITION_MARGIN,
    AttitudePlan,
    _make_trajectory,
    read_request,
)
from gauge_ros.planning.planner import plan_attitude as plan_attitude_velocity

FloatArray = NDArray[np.float64]

__all__ = [
    'OBJECTIVES',
    'EffortResult',
    'UniformClockPath',
    'effort_guess',
    'minimise_effort',
    'plan_attitude',
    'servo_effort',
    'uniform_clock',
]

#: the objectives :func:`plan_attitude` knows
OBJECTIVES = ('velocity', 'effort')
#: limits are kept inside this share of the (already margined) limit on the samples
_INSIDE = 0.97
#: a descent step whose holonomy misses by more than this (rad) before the Newton correction
#: is shortened at once
_STEP_MISS = 0.03
#: the descent stops once a step lowers the objective by less than this share
_REL_STOP = 1e-2
#: Gauss-Legendre nodes of the effort integral: _NODES_0 + _NODES_K * harmonics
_NODES_0, _NODES_K = 16, 16
#: midpoint steps of the internal holonomy: max(_HOL_MIN, _HOL_K * harmonics)
_HOL_MIN, _HOL_K = 40, 14
_DEBUG = bool(os.environ.get('GAUGE_ROS_PLAN_DEBUG'))


@dataclasses.dataclass
class EffortResult:
    """What :func:`minimise_effort` did: the final path, the effort of the start and final
    path (int |tau|^2 dt, internal quadrature) and the descent steps taken."""

    path: ShapePath
    effort_start: float
    effort_final: float
    steps: int


class _ServoDynamics:
    """Servo torque ``tau + b qdot`` of the free-floating robot (base free, zero momentum, zero
    gravity) and its exact derivatives with respect to the joint positions, velocities and
    accelerations (module docstring)."""

    def __init__(self, model: Any) -> None:
        import pinocchio as pin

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
        tt = np.asarray(t, dtype=float).reshape(-1)
        s = np.clip(tt / T, 0.0, 1.0)
        Q = np.tile(self.q0_full, (tt.shape[0], 1))
        V, A = np.zeros_like(Q), np.zeros_like(Q)
        Q[:, self.idx] = self.allowed(s, 0)
        V[:, self.idx] = self.allowed(s, 1) / T
        A[:, self.idx] = self.allowed(s, 2) / (T * T)
        return Q, V, A


class _Quadrature:
    """Gauss-Legendre nodes in time over [0, T] and the clock sigma(t/T) with its derivatives."""

    def __init__(self, T: float, N: int, clock: Clock) -> None:
        x, w = np.polynomial.legendre.leggauss(N)
        u = 0.5 * (x + 1.0)
        self.t = u * T
        self.w = 0.5 * w * T
        s, ds, dds = clock(u)
        self.s, self.ds, self.dds = s, ds / T, dds / (T * T)


def _effort_limits(model: Any, n: int) -> tuple[FloatArray, FloatArray]:
    eff = np.asarray(getattr(model, 'effort_limit', np.full(n, np.inf)), dtype=float).reshape(n)
    fric = np.asarray(getattr(model, 'joint_friction', np.zeros(n)), dtype=float).reshape(n)
    return eff, fric


class _EffortProblem:
    """The least-effort problem on one basis (module docstring)."""

    def __init__(
        self,
        model: Any,
        start: ShapePath,
        basis: LoopBasis,
        T: float,
        R_aim: FloatArray,
        position_margin: float,
        effort_margin: float,
        acc_limit: FloatArray,
        uniform: bool = False,
    ) -> None:
        self.model, self.T, self.basis = model, T, basis
        self.q0, self.idx, self.d = start.q0_full, start.idx, start.d
        self.nb, self.nj = basis.size, len(start.idx)
        n = len(self.q0)
        self.dyn = _ServoDynamics(model)
        # the uniform clock only for closed loops (rest at the ends from the coefficients)
        self.uniform = bool(uniform) and not basis.linear and not np.any(self.d)
        clock: Clock = uniform_clock if self.uniform else warp
        self.quad = _Quadrature(T, _NODES_0 + _NODES_K * basis.K, clock)
        qz = self.quad
        self.B0, self.B1, self.B2 = (basis.eval(qz.s, k) for k in range(3))
        self.R_aim = R_aim
        self.N_jac = max(_HOL_MIN, _HOL_K * basis.K)
        # limits of the moved joints (position with the planner's margin, never excluding q0)
        lo = np.asarray(model.lower, dtype=float).reshape(n)[self.idx]
        hi = np.asarray(model.upper, dtype=float).reshape(n)[self.idx]
        q0a = self.q0[self.idx]
        qfa = q0a + self.d
        m = np.where(np.isfinite(hi - lo), np.minimum(position_margin, 0.05 * (hi - lo)), 0.0)
        self.lo = np.minimum(lo + m, np.minimum(q0a, qfa))
        self.hi = np.maximum(hi - m, np.maximum(q0a, qfa))
        half = 0.5 * (self.hi - self.lo)
        self.pscale = np.where(np.isfinite(half), half, math.pi)
        # the samples stay 3 % of the half range inside (never excluding q0 and the end)
        self.lo_in = np.minimum(self.lo + 0.03 * self.pscale, np.minimum(q0a, qfa))
        self.hi_in = np.maximum(self.hi - 0.03 * self.pscale, np.maximum(q0a, qfa))
        vl = np.asarray(model.velocity_limit, dtype=float).reshape(n)[self.idx]
        self.vmax = np.where((vl > 0) & np.isfinite(vl), _INSIDE * VELOCITY_MARGIN * vl, np.inf)
        self.amax = _INSIDE * acc_limit[self.idx]
        eff, fric = _effort_limits(model, n)
        self.tmax = _INSIDE * (effort_margin * eff - fric)  # all joints (held ones react too)
        self.eff_scale = np.where(np.isfinite(eff), eff, 1.0)
        self.rho = 1e3
        # dense grid in time for the position, speed and acceleration limits (linear in C)
        ud = np.linspace(0.0, 1.0, 40 * basis.K + 41)
        sd, dsd, ddsd = clock(ud)
        dsd, ddsd = dsd / T, ddsd / (T * T)
        B1d = basis.eval(sd, 1)
        self.Pq = basis.eval(sd, 0)
        self.Pv = B1d * dsd[:, None]
        self.Pa = basis.eval(sd, 2) * (dsd**2)[:, None] + B1d * ddsd[:, None]
        self.off_q = q0a[None, :] + sd[:, None] * self.d[None, :]
        self.off_v = dsd[:, None] * self.d[None, :]
        self.off_a = ddsd[:, None] * self.d[None, :]
        self.E0 = 1.0  # effort scale of the penalty (set from the start path)
        # rest at the ends on the uniform clock: q'(0) = q''(0) = 0 for every moved joint
        rest = np.vstack([basis.eval(np.zeros(1), 1), basis.eval(np.zeros(1), 2)])  # (2, nb)
        self.rest = rest if self.uniform else np.zeros((0, self.nb))
        self.A_rest = np.kron(self.rest, np.eye(self.nj))  # (2 nj, nb nj) on C.ravel()

    def path(self, C: FloatArray) -> ShapePath:
        if self.uniform:
            return UniformClockPath(self.q0, self.idx, self.basis, C, self.d)
        return ShapePath(self.q0, self.idx, self.basis, C, self.d)

    def kinematics(self, C: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Full joint (q, qdot, qddot) at the nodes."""
        qz = self.quad
        n, N = len(self.q0), len(qz.t)
        qs = self.B0 @ C + self.q0[self.idx] + qz.s[:, None] * self.d
        q1 = self.B1 @ C + self.d
        q2 = self.B2 @ C
        Q = np.tile(self.q0, (N, 1))
        V, A = np.zeros((N, n)), np.zeros((N, n))
        Q[:, self.idx] = qs
        V[:, self.idx] = q1 * qz.ds[:, None]
        A[:, self.idx] = q2 * (qz.ds * qz.ds)[:, None] + q1 * qz.dds[:, None]
        return Q, V, A

    def _violations(
        self, C: FloatArray, tau: FloatArray
    ) -> list[tuple[FloatArray, FloatArray, str]]:
        """Signed violations (N, k) of the sampled limits, their normalisation, and which:
        positions, speeds and accelerations on the dense grid (linear in C), servo torques on
        the quadrature nodes."""
        out = []
        for X, lo, hi, sc, what in (
            (self.Pq @ C + self.off_q, self.lo_in, self.hi_in, self.pscale, 'q'),
            (self.Pv @ C + self.off_v, -self.vmax, self.vmax, self.vmax, 'v'),
            (self.Pa @ C + self.off_a, -self.amax, self.amax, self.amax, 'a'),
            (tau, -self.tmax, self.tmax, self.eff_scale, 't'),
        ):
            viol = np.maximum(X - hi, 0.0) + np.minimum(X - lo, 0.0)
            out.append((viol, np.where(np.isfinite(sc), sc, 1.0), what))
        return out

    def value(self, C: FloatArray) -> tuple[float, float]:
        """(objective with penalties, effort int |tau|^2 dt) of path C (no derivatives)."""
        Q, V, A = self.kinematics(C)
        tau = self.dyn.torques(Q, V, A)
        E = float(np.sum(self.quad.w * np.sum(tau * tau, axis=1)))
        pen = 0.0
        for viol, sc, _ in self._violations(C, tau):
            pen += float(np.sum((viol / sc) ** 2))
        return E + self.rho * self.E0 * pen, E

    def linearised(self, C: FloatArray) -> tuple[FloatArray, FloatArray, float]:
        """(r, Jr, effort): the stacked residual (effort rows sqrt(w) tau, penalty rows), its
        exact Jacobian with respect to C (flattened (nb, nj)) and the effort."""
        qz = self.quad
        Q, V, A = self.kinematics(C)
        N, nb, nj, idx = len(qz.t), self.nb, self.nj, self.idx
        n = len(self.q0)
        tau, Dq, Dqd, Dqdd = self.dyn.linearise_batch(Q, V, A)
        # d q_j / d C[b, j] = B0[i, b], and so on for the speeds and accelerations
        dqd = self.B1 * qz.ds[:, None]
        dqdd = self.B2 * (qz.ds**2)[:, None] + self.B1 * qz.dds[:, None]
        # Jt[i, r, b, j] = Dq[i, r, j] B0[i, b] + ... (outer products: no sum, broadcast)
        Jt = Dq[:, :, None, idx] * self.B0[:, None, :, None]
        Jt += Dqd[:, :, None, idx] * dqd[:, None, :, None]
        Jt += Dqdd[:, :, None, idx] * dqdd[:, None, :, None]
        sw = np.sqrt(qz.w)
        rows = [(sw[:, None] * tau).ravel()]
        jac = [(sw[:, None, None, None] * Jt).reshape(N * n, nb * nj)]
        E = float(np.sum(qz.w * np.sum(tau * tau, axis=1)))
        pw = math.sqrt(self.rho * self.E0)
        dense = {'q': self.Pq, 'v': self.Pv, 'a': self.Pa}  # linear in C, joint by joint
        for viol, sc, what in self._violations(C, tau):
            act = viol != 0.0
            if not act.any():
                continue
            ii, jj = np.nonzero(act)
            rows.append(pw * viol[ii, jj] / sc[jj])
            if what == 't':
                Jv = Jt[ii, jj].reshape(len(ii), nb * nj)
            else:
                Jv3 = np.zeros((len(ii), nb, nj))
                Jv3[np.arange(len(ii)), :, jj] = dense[what][ii]
                Jv = Jv3.reshape(len(ii), nb * nj)
            jac.append(pw * Jv / sc[jj, None])
        return np.concatenate(rows), np.vstack(jac), E

    def limit_weights(self, C: FloatArray, G: FloatArray) -> FloatArray:
        """(nb * nj,) diagonal weights that grow as a joint nears its position limit
        (``1 / (1 - p)^2 - 1`` times the joint's mean effort weight, p the share of the room
        to the limit it uses): added to the metric of the Newton corrections, which then move
        the joints that have room."""
        q = self.B0 @ C  # offsets from q0 at the nodes (closed loops; + s d for a final shape)
        q = q + self.quad.s[:, None] * self.d
        q0a = self.q0[self.idx]
        up = np.max(q, axis=0) / np.maximum(self.hi_in - q0a, 1e-12)
        dn = np.max(-q, axis=0) / np.maximum(q0a - self.lo_in, 1e-12)
        p = np.clip(np.maximum(up, dn), 0.0, 0.95)
        wj = np.diag(G).reshape(self.nb, self.nj).mean(axis=0)
        return np.tile((1.0 / (1.0 - p) ** 2 - 1.0) * wj, self.nb)

    def holonomy(self, path: ShapePath) -> FloatArray:
        """The internal holonomy: the midpoint rule on N_jac steps in sigma, the discrete map
        whose exact derivative :func:`~gauge_ros.planning.holonomy.holonomy_jacobian` gives
        (so Newton converges quadratically; the reported prediction is made exact at the end
        by defect correction).  Paper eq. (cat_equation): omega dt = -A(q) dq."""
        N = self.N_jac
        s = (np.arange(N) + 0.5) / N
        V = np.zeros((N, len(self.q0)))
        V[:, self.idx] = path.allowed(s, 1)
        w = -omegas(self.model, path.full(s), V) / N
        H = np.eye(3)
        for Ei in so3.exp(w):
            H = H @ Ei
        return H

    def holonomy_error(self, C: FloatArray) -> FloatArray:
        """The equality constraints: the holonomy error log(R_aim^T H) (3,), then (uniform
        clock) the rest conditions q'(0), q''(0) of every moved joint."""
        e = np.asarray(so3.log(self.R_aim.T @ self.holonomy(self.path(C))), dtype=float)
        if not self.uniform:
            return e
        return np.concatenate([e, self.A_rest @ C.ravel()])

    def holonomy_jac(self, C: FloatArray, e: FloatArray) -> FloatArray:
        """(k, nb * nj) derivative of :meth:`holonomy_error` (the holonomy rows in the body
        frame through dexp^-1)."""
        path = self.path(C)
        if self.dyn.analytic_connection:
            Jh = self._midpoint_holonomy_jacobian(path)
        else:
            _, Jh = holonomy_jacobian(self.model, path, self.N_jac)
        Je = np.einsum('ak,kbj->abj', so3.dexp_inv_matrix(e[:3]), Jh)
        Je = Je.reshape(3, self.nb * self.nj)
        return np.vstack([Je, self.A_rest]) if self.uniform else Je

    def _midpoint_holonomy_jacobian(self, path: ShapePath) -> FloatArray:
        """(3, nb, nj): the exact derivative of the midpoint holonomy :meth:`holonomy`
        ``H = prod_i exp(w_i)``, ``w_i = -A(q_i) q'_i / N`` (paper eq. (cat_equation)), as the
        body-frame vector H^-1 dH, with the connection derivative analytic
        (:meth:`FreeFloatingModel.omega_derivative_batch`) where
        :func:`~gauge_ros.planning.holonomy.holonomy_jacobian` differences A joint by joint:
        ``H^-1 dH = sum_i S_i^T J_r(w_i) dw_i``, S_i the product of the factors after i."""
        N = self.N_jac
        s = (np.arange(N) + 0.5) / N
        qs = path.allowed(s, 1)  # q' (N, nj)
        V = np.zeros((N, len(self.q0)))
        V[:, self.idx] = qs
        AG = self.model.omega_derivative_batch(path.full(s), V)
        assert AG is not None  # dyn.analytic_connection: root reference, no continuous joint
        A, G = AG[0][:, :, self.idx], AG[1][:, :, self.idx]
        w = -np.einsum('iaj,ij->ia', A, qs) / N
        E = so3.exp(w)
        after = np.empty((N, 3, 3))  # S_i = E_{i+1} ... E_{N-1}
        after[-1] = np.eye(3)
        for i in range(N - 1, 0, -1):
            after[i - 1] = E[i] @ after[i]
        Mi = np.einsum('iba,ibc->iac', after, right_jacobian(w)) / N
        B0, B1 = path.basis.eval(s, 0), path.basis.eval(s, 1)
        out: FloatArray = -(
            np.einsum('iaj,ib->abj', Mi @ G, B0) + np.einsum('iaj,ib->abj', Mi @ A, B1)
        )
        return out


class _Metric:
    """A positive definite metric Hm, factored once (Cholesky), for the KKT steps
    ``argmin 1/2 dx^T Hm dx + g^T dx subject to Je dx = -e``; the last constraint Jacobian's
    ``Hm^-1 Je^T`` and Schur complement are kept (the Newton corrections reuse a chord
    Jacobian)."""

    def __init__(self, Hm: FloatArray) -> None:
        from scipy.linalg import cho_factor

        self.factor = cho_factor(Hm, lower=True, check_finite=False)
        self._je: FloatArray | None = None
        self._hj = self._schur = np.zeros((0, 0))

    def solve(self, b: FloatArray) -> FloatArray:
        from scipy.linalg import cho_solve

        out: FloatArray = cho_solve(self.factor, b, check_finite=False)
        return out

    def step(self, g: FloatArray | None, Je: FloatArray, e: FloatArray) -> FloatArray:
        """The KKT step; ``g`` None: zero (the minimum-norm correction)."""
        if Je is not self._je:
            self._je, self._hj = Je, self.solve(Je.T)
            self._schur = Je @ self._hj
        if g is None:
            out: FloatArray = -self._hj @ np.linalg.solve(self._schur, e)
            return out
        Hg = self.solve(g)
        mu = np.linalg.solve(self._schur, e - Je @ Hg)
        out = -Hg - self._hj @ mu
        return out


def _correct(
    prob: _EffortProblem,
    C: FloatArray,
    Hm: FloatArray | _Metric,
    Je: FloatArray | None,
    tol: float,
    n_max: int = 12,
    e: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, bool]:
    """Newton corrections of the holonomy constraint, minimum-norm in the Hm metric (chord:
    ``Je`` is refreshed only when a step contracts |e| by less than 10x; None: fresh), with
    backtracking on |e|; ``e``: the constraint at C where known; returns (C, e, converged to
    tol)."""
    if e is None:
        e = prob.holonomy_error(C)
    metric = Hm if isinstance(Hm, _Metric) else _Metric(Hm)
    err = float(np.linalg.norm(e))
    for _ in range(n_max):
        if err < tol:
            return C, e, True
        if Je is None:
            Je = prob.holonomy_jac(C, e)
        dx = metric.step(None, Je, e).reshape(C.shape)
        lam = 1.0
        for _ in range(6):
            C_new = C + lam * dx
            e_new = prob.holonomy_error(C_new)
            err_new = float(np.linalg.norm(e_new))
            if err_new < err:
                break
            lam *= 0.5
        else:
            return C, e, False
        if err_new > 0.1 * err:  # the chord Jacobian is too far off: a fresh one
            Je = None
        C, e, err = C_new, e_new, err_new
    return C, e, err < tol


def _descend(
    prob: _EffortProblem, C: FloatArray, tol: float, max_steps: int
) -> tuple[FloatArray, float, int]:
    """Gauss-Newton SQP with a trust region on |dC| from the exact path C (module docstring);
    returns (C, objective, steps).  Every accepted C is exact to ``tol``."""
    f = prob.value(C)[0]
    radius = 0.3 * max(float(np.linalg.norm(C)), 1e-3)
    steps = 0
    e = prob.holonomy_error(C)  # then carried from the accepted corrections
    for _ in range(max_steps):
        steps += 1
        r, Jr, _ = prob.linearised(C)
        Je = prob.holonomy_jac(C, e)
        G = Jr.T @ Jr
        Hm = G + 1e-6 * np.diag(np.maximum(np.diag(G), 1e-12 * max(float(np.trace(G)), 1e-300)))
        # corrections: move joints with room
        Hc = _Metric(Hm + np.diag(prob.limit_weights(C, G)))
        dx_full = _Metric(Hm).step(Jr.T @ r, Je, e).reshape(C.shape)
        improved, rel = False, 0.0
        for _ in range(8):
            nrm = float(np.linalg.norm(dx_full))
            dx = dx_full * min(1.0, radius / max(nrm, 1e-300))
            e_dx = prob.holonomy_error(C + dx)
            e_lin = float(np.linalg.norm(e_dx))
            if e_lin > _STEP_MISS:  # the linearised constraint is far off: a smaller step
                radius = 0.3 * min(radius, nrm)
                continue
            C_try, e_try, ok = _correct(prob, C + dx, Hc, Je, tol, e=e_dx)
            f_try = prob.value(C_try)[0] if ok else math.inf
            if _DEBUG:
                print(
                    f'  effort step: radius {radius:.3g} |dx| {nrm:.3g} exact {ok} '
                    f'|e| {np.linalg.norm(e_try):.2e} f {f:.6g} -> {f_try:.6g}'
                )
            if f_try < f:
                rel = (f - f_try) / f
                C, f, e = C_try, f_try, e_try
                improved = True
                if nrm > radius:
                    radius *= 2.0
                break
            radius = 0.3 * min(radius, nrm)
        if not improved or rel < _REL_STOP:
            break
    return C, f, steps


def minimise_effort(
    model: Any,
    start: ShapePath,
    T: float,
    R_aim: FloatArray,
    extra_harmonics: int = 1,
    max_steps: int = 25,
    tol: float = 1e-10,
    position_margin: float = POSITION_MARGIN,
    effort_margin: float = EFFORT_MARGIN,
    acceleration_limit: ArrayLike | None = None,
) -> EffortResult:
    """Least-effort path near the exact path ``start`` (internal holonomy ``R_aim``; module
    docstring), its loops embedded in a basis with ``extra_harmonics`` more harmonics.
    Every accepted step is an exact path; the sampled limits are penalties (check the result
    with :class:`~gauge_ros.planning.feasibility.DynamicLimits`)."""
    prob, C = _embedded(model, start, T, R_aim, extra_harmonics, position_margin, effort_margin,
                        acceleration_limit)  # fmt: skip
    E0 = prob.value(C)[1]
    prob.E0 = max(E0, 1e-300)
    C, _, steps = _descend(prob, C, tol, max_steps)
    return EffortResult(prob.path(C), E0, prob.value(C)[1], steps)


def _embedded(
    model: Any,
    start: ShapePath,
    T: float,
    R_aim: FloatArray,
    extra_harmonics: int,
    position_margin: float,
    effort_margin: float,
    acceleration_limit: ArrayLike | None,
    uniform: bool = False,
) -> tuple[_EffortProblem, FloatArray]:
    """The problem on ``start``'s basis with ``extra_harmonics`` more harmonics, and start's
    coefficients in it."""
    basis = LoopBasis(start.basis.K + max(int(extra_harmonics), 0), start.basis.linear)
    C = np.zeros((basis.size, len(start.idx)))
    old = {kind: b for b, kind in enumerate(start.basis.kinds)}
    for b, kind in enumerate(basis.kinds):
        if kind in old:
            C[b] = start.C[old[kind]]
    acc = acceleration_limits(acceleration_limit, len(start.q0_full))
    prob = _EffortProblem(
        model, start, basis, T, R_aim, position_margin, effort_margin, acc, uniform
    )
    return prob, C


def servo_effort(model: Any, path: ShapePath, T: float, N: int = 64) -> float:
    """int |tau + b qdot|^2 dt of ``path`` at duration T (Gauss-Legendre, N nodes)."""
    qz = _Quadrature(T, N, uniform_clock)  # nodes and weights in t only: path.in_time clocks
    Q, V, A = path.in_time(qz.t, T)
    dyn = _ServoDynamics(model)
    tau = dyn.torques(Q, V, A)
    return float(np.sum(qz.w * np.sum(tau * tau, axis=1)))


def _dense_positions_ok(prob: _EffortProblem, path: ShapePath) -> bool:
    M = max(2000, 200 * path.basis.K)
    Q = path.allowed((np.arange(M + 1)) / M, 0)
    return bool(np.all(Q >= prob.lo - 1e-9) and np.all(Q <= prob.hi + 1e-9))


def effort_guess(
    prob: _EffortProblem, theta: FloatArray, rounds: int = 30
) -> tuple[FloatArray, FloatArray]:
    """Least-effort loops in the small-amplitude limit (the start of the effort-objective plan).

    With ``q_j = q0_j + sum_k x_jk sin(2 pi k sigma) + y_jk (1 - cos(2 pi k sigma))`` the
    harmonic k encloses the areas ``pi k (x_ak y_bk - y_ak x_bk)`` and the base turns by
    ``-sum_{a<b} area_ab F_ab(q0)`` (small-loop holonomy, DESIGN.md body convention,
    test-cases C4), about the target axis u: ``-pi sum_k k x_k^T S y_k``, ``S = sum_i u_i F^i``
    antisymmetric.  The effort is the quadratic form ``z^T W z`` of the servo torque
    linearised at rest (``W = Jr^T Jr`` at C = 0), so the cheapest loops turning the base by
    ``theta`` are the generalised eigenvector of ``(Q, W)`` with the most negative eigenvalue,
    scaled to the angle.  Joint amplitudes beyond the position or speed room are priced in
    (a diagonal weight grows on those joints, ``rounds`` times at most), which moves the loops
    to other joints and to higher harmonics; the aim axis is corrected so that the whole
    small-loop rotation points at theta.  The result is a direction for the continuation in
    the angle (:func:`_refine`), not an exact path.  Returns (C, price): ``price`` (nb * nj,)
    the diagonal weight that priced the amplitudes, for the Newton corrections' metric."""
    from scipy.linalg import eigh, null_space

    nj, nb = prob.nj, prob.nb
    K = prob.basis.K
    C = np.zeros((nb, nj))
    ang = float(np.linalg.norm(theta))
    if ang < 1e-12:
        return C, np.zeros(C.size)
    _, Jr, _ = prob.linearised(C)
    m = 2 * K * nj  # variables: the (sin, 1 - cos) coefficients of every harmonic
    W = (Jr.T @ Jr)[:m, :m]
    W = 0.5 * (W + W.T) + 1e-12 * np.trace(W) / m * np.eye(m)
    wdiag = np.diag(W).reshape(2 * K, nj).mean(axis=0)
    F = np.asarray(prob.model.curvature_matrix(prob.q0), dtype=float)[np.ix_(prob.idx, prob.idx)]
    q0a = prob.q0[prob.idx]
    up, dn = prob.hi_in - q0a, q0a - prob.lo_in
    amp_v = prob.vmax * prob.T / (2.0 * math.pi * 1.875)  # speed room of a 1-loop amplitude

    def rotation(Z: FloatArray) -> FloatArray:
        """Small-loop rotation (3,) of coefficients Z (2K, nj)."""
        return -math.pi * sum(
            k * np.einsum('a,abi,b->i', Z[2 * k - 2], F, Z[2 * k - 1]) for k in range(1, K + 1)
        )

    def use(Z: FloatArray) -> FloatArray:
        """Per joint: the share of the position / speed room the loops take (<= 1 fits)."""
        r = np.hypot(Z[0::2], Z[1::2])  # (K, nj)
        y = np.sum(Z[1::2], axis=0)
        rs = np.sum(r, axis=0)
        speed = np.sum(r * np.arange(1, K + 1)[:, None], axis=0)
        return np.maximum.reduce(
            [
                (rs + y) / np.maximum(up, 1e-12),
                (rs - y) / np.maximum(dn, 1e-12),
                speed / np.maximum(amp_v, 1e-300),
            ]
        )

    # on the uniform clock the loops keep q'(0) = q''(0) = 0: their null space
    rest = prob.rest[:, : 2 * K]
    N1 = null_space(rest) if rest.shape[0] else np.eye(2 * K)
    P = np.kron(N1, np.eye(nj))  # Z.ravel() = P y
    u = theta / ang
    aim = u.copy()
    extra = np.zeros(nj)
    Z = np.zeros((2 * K, nj))
    for _ in range(rounds):
        S = np.einsum('abi,i->ab', F, aim)
        Q = np.zeros((2 * K, nj, 2 * K, nj))
        for k in range(1, K + 1):
            Q[2 * k - 2, :, 2 * k - 1, :] = 0.5 * k * S
            Q[2 * k - 1, :, 2 * k - 2, :] = 0.5 * k * S.T
        Wx = P.T @ (W + np.diag(np.tile(extra * wdiag, 2 * K))) @ P
        mu, vec = eigh(P.T @ Q.reshape(m, m) @ P, Wx)
        V = (P @ vec[:, 0]).reshape(2 * K, nj)
        rot = rotation(V)
        along = float(rot @ u)
        if mu[0] >= 0.0 or along <= 0.0:
            break
        Z = V * math.sqrt(ang / along)
        miss = theta - rot * (ang / along)
        need = use(Z)
        if _DEBUG:
            print(f'  guess: max use {np.max(need):.3g} miss {np.linalg.norm(miss) / ang:.3g} '
                  f'effort {ang / -mu[0] / math.pi:.3g}')  # fmt: skip
        if np.max(need) <= 1.0:
            break
        extra = np.where(need > 1.0, (1.0 + extra) * need**2 - 1.0, extra)
    C[: 2 * K] = Z
    return C, np.tile(extra * wdiag, nb)


class _Options:
    """The planner keyword arguments the effort stage uses, and its own."""

    def __init__(self, kwargs: dict[str, Any], harmonics: int, max_steps: int) -> None:
        self.tol = 1e-2 * float(kwargs.get('tolerance', 1e-9))
        self.step_tol = 1e-9  # the holonomy of the accepted descent steps (rad)
        self.position_margin = float(kwargs.get('position_margin', POSITION_MARGIN))
        self.effort_margin = float(kwargs.get('effort_margin', EFFORT_MARGIN))
        self.acceleration_limit = kwargs.get('acceleration_limit')
        self.harmonics = max(int(harmonics), 1)
        self.max_steps = int(max_steps)
        self.rounds = 30
        self.homotopy = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)
        self.homotopy_steps = 2
        self.uniform = True  # closed loops on the uniform clock (UniformClockPath)


class _Refined(NamedTuple):
    path: ShapePath
    profile: DynamicProfile
    R_pred: FloatArray
    error: float
    integrator: str
    steps: int
    internal_error: float


def _refine(
    model: Any, start: ShapePath, T: float, R_target: FloatArray, opts: _Options, guess: bool
) -> _Refined | None:
    """Least-effort exact path from the small-amplitude guess (``guess``; ``start`` gives the
    request and the basis) or from the exact path ``start`` (one more harmonic), then the
    reported prediction made exact (defect correction, as the default planner does) and every
    limit checked densely.  None when that gives no exact plan within the limits (or, from a
    given path, none with less effort)."""
    if guess:
        prob, _ = _embedded(model, start, T, R_target, 0, opts.position_margin,
                            opts.effort_margin, opts.acceleration_limit, opts.uniform)  # fmt: skip
        found = _continuation(prob, start, R_target, opts)
        if found is None:
            return None
        C, level_steps = found
        E_start = math.inf
    else:
        prob, C = _embedded(model, start, T, R_target, 1, opts.position_margin,
                            opts.effort_margin, opts.acceleration_limit)  # fmt: skip
        E_start = prob.value(C)[1]
        prob.R_aim = prob.holonomy(start)  # start is exact: keep it so
        level_steps = 0
    prob.E0 = max(prob.value(C)[1], 1e-300)
    C, _, steps = _descend(prob, C, opts.step_tol, opts.max_steps)
    steps += level_steps
    for _ in range(3):  # penalty continuation while a sampled limit is still violated
        f_pen, E_now = prob.value(C)
        if not _dense_positions_ok(prob, prob.path(C)) or f_pen > 1.001 * E_now:
            prob.rho *= 30.0
            C, _, more = _descend(prob, C, opts.step_tol, opts.max_steps // 2)
            steps += more
    return _finish(prob, C, R_target, opts, E_start, steps)


def _continuation(
    prob: _EffortProblem, start: ShapePath, R_target: FloatArray, opts: _Options
) -> tuple[FloatArray, int] | None:
    """The guess (:func:`effort_guess`) followed in the angle: at each ``alpha`` of
    ``opts.homotopy`` the loops are scaled by sqrt (areas ~ angle), made exact for the rotation
    ``alpha theta`` (Newton in the effort metric with the guess's amplitude prices) and, below
    the full angle, improved by a few descent steps.  Returns (C, descent steps), or None when
    a level does not converge."""
    H0 = prob.holonomy(start)  # the straight path to a final shape
    theta = np.asarray(so3.log(H0.T @ R_target), dtype=float)
    C_full, price = effort_guess(prob, theta, rounds=opts.rounds)
    prob.E0 = max(prob.value(C_full)[1], 1e-300)
    C, alpha_prev, steps = C_full, 0.0, 0
    for alpha in opts.homotopy:
        prob.R_aim = H0 @ so3.exp(alpha * theta)
        scale = alpha if alpha_prev == 0.0 else alpha / alpha_prev
        C, alpha_prev = C * math.sqrt(scale), alpha
        _, Jr, _ = prob.linearised(C)
        G = Jr.T @ Jr
        metric = G + np.diag(price + prob.limit_weights(C, G))
        metric = metric + 1e-9 * float(np.trace(G)) / G.shape[0] * np.eye(len(G))
        last = alpha >= 1.0
        C, e, ok = _correct(prob, C, metric, None, opts.step_tol if last else 1e-7, n_max=30)
        if _DEBUG:
            print(f'effort continuation {alpha:.3g}: exact {ok} |e| {np.linalg.norm(e):.2e} '
                  f'objective {prob.value(C)[0]:.4g}')  # fmt: skip
        if not ok:
            return None
        if not last:
            C, _, more = _descend(prob, C, 1e-7, opts.homotopy_steps)
            steps += more
    return C, steps


def _finish(
    prob: _EffortProblem,
    C: FloatArray,
    R_target: FloatArray,
    opts: _Options,
    E_start: float,
    steps: int,
) -> _Refined | None:
    """Defect correction of the reported prediction (the gauge core's integrator, as the
    default planner does), then the dense checks; None when the path misses or is over a
    limit, or does not beat ``E_start``."""
    model, T = prob.model, prob.T
    _, Jr, _ = prob.linearised(C)
    G = Jr.T @ Jr
    metric = _Metric(G + 1e-9 * float(np.trace(G)) / G.shape[0] * np.eye(len(G)))
    C, _, _ = _correct(prob, C, metric, None, opts.tol)
    path = prob.path(C)
    R_pred, integrator = predict(model, path, T)
    err = float(so3.angle_between(R_target, R_pred))
    for _ in range(2):
        if err < 1e-8:
            break
        prob.R_aim = R_target @ R_pred.T @ prob.holonomy(path)
        C, _, _ = _correct(prob, C, metric, None, opts.tol)
        path = prob.path(C)
        R_pred, integrator = predict(model, path, T)
        err = float(so3.angle_between(R_target, R_pred))
    names = list(model.joint_names)
    n = len(names)
    vlim = np.asarray(model.velocity_limit, dtype=float).reshape(n)
    acc = acceleration_limits(opts.acceleration_limit, n)
    prof = DynamicLimits(model, names, path.idx, vlim, acc, opts.effort_margin).profile(path, T)
    E = prob.value(C)[1]
    inside = _dense_positions_ok(prob, path)
    if _DEBUG:
        Qd = path.allowed(np.linspace(0.0, 1.0, 2001), 0)
        over = np.maximum(np.max(Qd - prob.hi, axis=0), np.max(prob.lo - Qd, axis=0))
        worst = [(prob.model.joint_names[prob.idx[j]], round(float(over[j]), 4))
                 for j in np.argsort(-over)[:3]]  # fmt: skip
        print(f'  worst position overshoot (rad) {worst}')
        print(f'effort: int tau^2 dt {E:.4g} (start {E_start:.4g}), error {err:.2e} rad, '
              f'scale {prof.scale:.3g} ({prof.limiting}), positions inside {inside}')  # fmt: skip
    if not (err < 1e-7 and prof.feasible and inside and E < E_start):
        return None
    internal = float(np.linalg.norm(prob.holonomy_error(C)))
    return _Refined(path, prof, R_pred, err, integrator, steps, internal)


def plan_attitude(
    model: Any,
    target: ArrayLike,
    duration: float,
    start: Any = None,
    joints: Sequence[str] | None = None,
    final: Any = None,
    return_to_start: bool = True,
    *,
    objective: str = 'velocity',
    harmonics: int = 4,
    max_effort_steps: int = 50,
    **kwargs: Any,
) -> AttitudePlan:
    """:func:`gauge_ros.planning.planner.plan_attitude` with a choice of objective.

    ``objective='velocity'`` (default): the planner's plan (short, slow loops), unchanged.
    ``objective='effort'``: the least int |tau|^2 dt plan among exact plans within the limits
    (module docstring): the small-amplitude least-effort loop (:func:`effort_guess`) on
    ``harmonics`` harmonics, made exact and refined by :func:`minimise_effort`; where that
    does not give an exact plan within every limit, the default plan refined the same way
    (never worse than the default plan).  ``max_effort_steps``: descent steps at the full
    angle (the descent stops earlier below 1 % per step; G1 45 deg of pitch in 10 s takes 45:
    int tau^2 dt 0.43, at 25 it stopped at 0.55).  Other keyword arguments are the planner's.
    Raises :class:`BadInputError` for an unknown objective or for the effort objective with angular
    momentum."""
    if objective not in OBJECTIVES:
        raise BadInputError(f'objective must be one of {", ".join(OBJECTIVES)}, got {objective!r}')
    req = dict(start=start, joints=joints, final=final, return_to_start=return_to_start)
    if objective == 'velocity':
        return plan_attitude_velocity(model, target, duration, **req, **kwargs)
    t0 = time.perf_counter()
    L = kwargs.get('angular_momentum')
    if L is not None and np.any(np.asarray(L, dtype=float)):
        raise BadInputError(
            "objective 'effort' needs zero angular momentum (with L != 0 the holonomy "
            'depends on the timing); use the velocity objective'
        )
    if not callable(getattr(model, 'inverse_dynamics', None)):
        raise BadInputError("objective 'effort' needs a robot model with inverse dynamics")
    R_target, T, q0, idx, d_fixed, free_end = read_request(model, target, duration, **req)
    opts = _Options(kwargs, harmonics, max_effort_steps)
    basis = LoopBasis(max(int(harmonics), 1), free_end)
    start_path = ShapePath(q0, idx, basis, np.zeros((basis.size, len(idx))), d_fixed)
    found = _refine(model, start_path, T, R_target, opts, guess=True)
    if found is None:
        base = plan_attitude_velocity(model, target, duration, **req, **kwargs)
        assert base.path is not None
        found = _refine(model, base.path, T, R_target, opts, guess=False)
        if found is None:
            return dataclasses.replace(base, planning_time=time.perf_counter() - t0)
    path, prof, R_pred, err, integrator, steps, internal = found
    names = list(model.joint_names)
    times = kwargs.get('trajectory_times')
    return AttitudePlan(
        trajectory=_make_trajectory(names, path, T, float(kwargs.get('rate_hz', 50.0)), times),
        target_rotation=R_target,
        predicted_rotation=R_pred,
        predicted_error=err,
        planning_time=time.perf_counter() - t0,
        moved_joints=[names[i] for i in idx],
        loops=[],
        iterations=steps,
        integrator=integrator,
        internal_error=internal,
        peak_velocity_ratio=prof.peak_velocity_ratio,
        loop_closure=float(np.max(np.abs(path.allowed(np.ones(1), 0)[0] - q0[idx] - path.d))),
        path=path,
        duration=T,
        peak_acceleration_ratio=prof.peak_acceleration_ratio,
        peak_effort_ratio=prof.peak_effort_ratio,
        peak_effort=prof.peak_effort,
        peak_effort_joint=prof.peak_effort_joint,
        effort_integral=prof.effort_integral,
        shortest_duration=prof.shortest_duration,
        design_duration=T,
        limiting=prof.limiting,
    )
