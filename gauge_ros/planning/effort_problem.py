"""The least-effort problem on one loop basis: the servo effort, its limits and the holonomy.

:class:`EffortProblem` is what the descent of :mod:`gauge_ros.planning.effort` works on: the
objective ``int |tau + b qdot|^2 dt`` on Gauss-Legendre nodes with its exact Gauss-Newton
residual and Jacobian (:class:`~gauge_ros.planning.servo.ServoDynamics`), the sampled position,
speed, acceleration and torque limits as quadratic penalties, and the equality constraints:
the internal (midpoint) holonomy error, paper eq. (cat_equation) ``omega dt = -A(q) dq``, and
on the uniform clock the rest conditions ``q'(0) = q''(0) = 0``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gauge_ros._typing import FloatArray
from gauge_ros.gauge import so3
from gauge_ros.planning.feasibility import VELOCITY_MARGIN
from gauge_ros.planning.holonomy import holonomy_jacobian, omegas
from gauge_ros.planning.path import LoopBasis, ShapePath, warp
from gauge_ros.planning.servo import (
    Clock,
    Quadrature,
    ServoDynamics,
    UniformClockPath,
    effort_limits,
    uniform_clock,
)

#: limits are kept inside this share of the (already margined) limit on the samples
_INSIDE = 0.97
#: Gauss-Legendre nodes of the effort integral: _NODES_0 + _NODES_K * harmonics
_NODES_0, _NODES_K = 16, 16
#: midpoint steps of the internal holonomy: max(_HOL_MIN, _HOL_K * harmonics)
_HOL_MIN, _HOL_K = 40, 14


class EffortProblem:
    """The least-effort problem on one basis (module docstring, :mod:`gauge_ros.planning.effort`).

    Args:
        model: the robot model (inverse dynamics through Pinocchio).
        start: a path of the request (its start shape, moved joints and final offset).
        basis: the loop basis of the coefficients.
        T: the duration (s).
        R_aim: the internal holonomy the constraint aims at.
        position_margin: the planner's position margin (rad or m).
        effort_margin: the share of the URDF effort limit the servo torque may use.
        acc_limit: (n,) joint acceleration limits (inf: none).
        uniform: closed loops on the uniform clock (:class:`~gauge_ros.planning.servo.
            UniformClockPath`).
    """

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
        self.dyn = ServoDynamics(model)
        # the uniform clock only for closed loops (rest at the ends from the coefficients)
        self.uniform = bool(uniform) and not basis.linear and not np.any(self.d)
        clock: Clock = uniform_clock if self.uniform else warp
        self.quad = Quadrature(T, _NODES_0 + _NODES_K * basis.K, clock)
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
        eff, fric = effort_limits(model, n)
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
        """The path with coefficients C."""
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
        Mi = np.einsum('iba,ibc->iac', after, so3.right_jacobian(w)) / N
        B0, B1 = path.basis.eval(s, 0), path.basis.eval(s, 1)
        out: FloatArray = -(
            np.einsum('iaj,ib->abj', Mi @ G, B0) + np.einsum('iaj,ib->abj', Mi @ A, B1)
        )
        return out


def dense_positions_ok(prob: EffortProblem, path: ShapePath) -> bool:
    """Whether ``path`` keeps the moved joints within the problem's position limits, checked
    on max(2000, 200 K) + 1 points."""
    M = max(2000, 200 * path.basis.K)
    Q = path.allowed((np.arange(M + 1)) / M, 0)
    return bool(np.all(Q >= prob.lo - 1e-9) and np.all(Q <= prob.hi + 1e-9))
