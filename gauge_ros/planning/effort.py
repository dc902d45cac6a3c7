"""Least-effort attitude plans: among the exact plans, one with a small servo effort.

The default planner (objective ``velocity``, :mod:`gauge_ros.planning.planner`) returns an
*exact* shape loop (its holonomy is the target: paper eq. (cat_equation) ``omega dt = -A(q) dq``
integrated around the loop) that is short and slow.  Slow is not cheap: the servo torque of a
free-floating robot (:mod:`gauge_ros.model.dynamics`: ``M [a_b; qdd] + h = [0; tau]``, base free,
zero momentum, zero gravity) depends on which joints move and how, and a coordinated motion of many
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
import logging
import math
import time
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import cho_factor, cho_solve, eigh, null_space

from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError
from gauge_ros.gauge import so3
from gauge_ros.planning.deadline import check_deadline
from gauge_ros.planning.effort_problem import EffortProblem, dense_positions_ok
from gauge_ros.planning.feasibility import (
    EFFORT_MARGIN,
    DynamicLimits,
    DynamicProfile,
    acceleration_limits,
)
from gauge_ros.planning.holonomy import predict
from gauge_ros.planning.path import LoopBasis, ShapePath
from gauge_ros.planning.planner import plan_least_speed
from gauge_ros.planning.request import (
    POSITION_MARGIN,
    PlanOptions,
    Request,
    make_trajectory,
)
from gauge_ros.planning.result import AttitudePlan
from gauge_ros.planning.servo import UniformClockPath, servo_effort, uniform_clock

__all__ = [
    'EffortResult',
    'UniformClockPath',
    'check_effort_request',
    'effort_guess',
    'minimise_effort',
    'plan_least_effort',
    'servo_effort',
    'uniform_clock',
]

_LOG = logging.getLogger(__name__)

#: a descent step whose holonomy misses by more than this (rad) before the Newton correction
#: is shortened at once
_STEP_MISS = 0.03
#: the descent stops once a step lowers the objective by less than this share
_REL_STOP = 1e-2
#: the holonomy of the accepted descent steps (rad)
_STEP_TOL = 1e-9
#: the guess prices the joint amplitudes beyond their room at most this many rounds
_GUESS_ROUNDS = 30
#: the continuation in the angle: the shares of the target angle made exact in turn
_HOMOTOPY = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)
#: descent steps at each level of the continuation below the full angle
_HOMOTOPY_STEPS = 2
#: closed loops run on the uniform clock (:class:`~gauge_ros.planning.servo.UniformClockPath`)
_UNIFORM = True


@dataclasses.dataclass
class EffortResult:
    """What :func:`minimise_effort` did: the final path, the effort of the start and final
    path (int |tau|^2 dt, internal quadrature) and the descent steps taken."""

    path: ShapePath
    effort_start: float
    effort_final: float
    steps: int


class _Metric:
    """A positive definite metric Hm, factored once (Cholesky), for the KKT steps
    ``argmin 1/2 dx^T Hm dx + g^T dx subject to Je dx = -e``; the last constraint Jacobian's
    ``Hm^-1 Je^T`` and Schur complement are kept (the Newton corrections reuse a chord
    Jacobian)."""

    def __init__(self, Hm: FloatArray) -> None:
        self.factor = cho_factor(Hm, lower=True, check_finite=False)
        self._je: FloatArray | None = None
        self._hj = self._schur = np.zeros((0, 0))

    def solve(self, b: FloatArray) -> FloatArray:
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
    prob: EffortProblem,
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
        check_deadline()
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
    prob: EffortProblem, C: FloatArray, tol: float, max_steps: int
) -> tuple[FloatArray, float, int]:
    """Gauss-Newton SQP with a trust region on |dC| from the exact path C (module docstring);
    returns (C, objective, steps).  Every accepted C is exact to ``tol``."""
    f = prob.value(C)[0]
    radius = 0.3 * max(float(np.linalg.norm(C)), 1e-3)
    steps = 0
    e = prob.holonomy_error(C)  # then carried from the accepted corrections
    for _ in range(max_steps):
        check_deadline()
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
            if _LOG.isEnabledFor(logging.DEBUG):
                _LOG.debug(
                    '  effort step: radius %.3g |dx| %.3g exact %s |e| %.2e f %.6g -> %.6g',
                    radius, nrm, ok, np.linalg.norm(e_try), f, f_try,
                )  # fmt: skip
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
) -> tuple[EffortProblem, FloatArray]:
    """The problem on ``start``'s basis with ``extra_harmonics`` more harmonics, and start's
    coefficients in it."""
    basis = LoopBasis(start.basis.K + max(int(extra_harmonics), 0), start.basis.linear)
    C = np.zeros((basis.size, len(start.idx)))
    old = {kind: b for b, kind in enumerate(start.basis.kinds)}
    for b, kind in enumerate(basis.kinds):
        if kind in old:
            C[b] = start.C[old[kind]]
    acc = acceleration_limits(acceleration_limit, len(start.q0_full))
    prob = EffortProblem(
        model, start, basis, T, R_aim, position_margin, effort_margin, acc, uniform
    )
    return prob, C


def effort_guess(
    prob: EffortProblem, theta: FloatArray, rounds: int = 30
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
        if _LOG.isEnabledFor(logging.DEBUG):
            _LOG.debug('  guess: max use %.3g miss %.3g effort %.3g', np.max(need),
                       np.linalg.norm(miss) / ang, ang / -mu[0] / math.pi)  # fmt: skip
        if np.max(need) <= 1.0:
            break
        extra = np.where(need > 1.0, (1.0 + extra) * need**2 - 1.0, extra)
    C[: 2 * K] = Z
    return C, np.tile(extra * wdiag, nb)


class _Refined(NamedTuple):
    path: ShapePath
    profile: DynamicProfile
    R_pred: FloatArray
    error: float
    integrator: str
    steps: int
    internal_error: float


def _refine(
    model: Any, start: ShapePath, T: float, R_target: FloatArray, opts: PlanOptions, guess: bool
) -> _Refined | None:
    """Least-effort exact path from the small-amplitude guess (``guess``; ``start`` gives the
    request and the basis) or from the exact path ``start`` (one more harmonic), then the
    reported prediction made exact (defect correction, as the default planner does) and every
    limit checked densely.  None when that gives no exact plan within the limits (or, from a
    given path, none with less effort)."""
    if guess:
        prob, _ = _embedded(model, start, T, R_target, 0, float(opts.position_margin),
                            float(opts.effort_margin), opts.acceleration_limit,
                            _UNIFORM)  # fmt: skip
        found = _continuation(prob, start, R_target, opts)
        if found is None:
            return None
        C, level_steps = found
        E_start = math.inf
    else:
        prob, C = _embedded(model, start, T, R_target, 1, float(opts.position_margin),
                            float(opts.effort_margin), opts.acceleration_limit)  # fmt: skip
        E_start = prob.value(C)[1]
        prob.R_aim = prob.holonomy(start)  # start is exact: keep it so
        level_steps = 0
    prob.E0 = max(prob.value(C)[1], 1e-300)
    C, _, steps = _descend(prob, C, _STEP_TOL, int(opts.max_effort_steps))
    steps += level_steps
    for _ in range(3):  # penalty continuation while a sampled limit is still violated
        f_pen, E_now = prob.value(C)
        if not dense_positions_ok(prob, prob.path(C)) or f_pen > 1.001 * E_now:
            prob.rho *= 30.0
            C, _, more = _descend(prob, C, _STEP_TOL, int(opts.max_effort_steps) // 2)
            steps += more
    return _finish(prob, C, R_target, opts, E_start, steps)


def _continuation(
    prob: EffortProblem, start: ShapePath, R_target: FloatArray, opts: PlanOptions
) -> tuple[FloatArray, int] | None:
    """The guess (:func:`effort_guess`) followed in the angle: at each ``alpha`` of
    ``_HOMOTOPY`` the loops are scaled by sqrt (areas ~ angle), made exact for the rotation
    ``alpha theta`` (Newton in the effort metric with the guess's amplitude prices) and, below
    the full angle, improved by a few descent steps.  Returns (C, descent steps), or None when
    a level does not converge."""
    H0 = prob.holonomy(start)  # the straight path to a final shape
    theta = np.asarray(so3.log(H0.T @ R_target), dtype=float)
    C_full, price = effort_guess(prob, theta, rounds=_GUESS_ROUNDS)
    prob.E0 = max(prob.value(C_full)[1], 1e-300)
    C, alpha_prev, steps = C_full, 0.0, 0
    for alpha in _HOMOTOPY:
        check_deadline()
        prob.R_aim = H0 @ so3.exp(alpha * theta)
        scale = alpha if alpha_prev == 0.0 else alpha / alpha_prev
        C, alpha_prev = C * math.sqrt(scale), alpha
        _, Jr, _ = prob.linearised(C)
        G = Jr.T @ Jr
        metric = G + np.diag(price + prob.limit_weights(C, G))
        metric = metric + 1e-9 * float(np.trace(G)) / G.shape[0] * np.eye(len(G))
        last = alpha >= 1.0
        C, e, ok = _correct(prob, C, metric, None, _STEP_TOL if last else 1e-7, n_max=30)
        if _LOG.isEnabledFor(logging.DEBUG):
            _LOG.debug('effort continuation %.3g: exact %s |e| %.2e objective %.4g', alpha, ok,
                       np.linalg.norm(e), prob.value(C)[0])  # fmt: skip
        if not ok:
            return None
        if not last:
            C, _, more = _descend(prob, C, 1e-7, _HOMOTOPY_STEPS)
            steps += more
    return C, steps


def _log_finish(
    prob: EffortProblem,
    path: ShapePath,
    E: float,
    E_start: float,
    err: float,
    prof: DynamicProfile,
    inside: bool,
) -> None:
    """Debug log of :func:`_finish`: the worst position overshoots, the effort and the error."""
    Qd = path.allowed(np.linspace(0.0, 1.0, 2001), 0)
    over = np.maximum(np.max(Qd - prob.hi, axis=0), np.max(prob.lo - Qd, axis=0))
    worst = [(prob.model.joint_names[prob.idx[j]], round(float(over[j]), 4))
             for j in np.argsort(-over)[:3]]  # fmt: skip
    _LOG.debug('  worst position overshoot (rad) %s', worst)
    _LOG.debug(
        'effort: int tau^2 dt %.4g (start %.4g), error %.2e rad, scale %.3g (%s), '
        'positions inside %s', E, E_start, err, prof.scale, prof.limiting, inside,
    )  # fmt: skip


def _finish(
    prob: EffortProblem,
    C: FloatArray,
    R_target: FloatArray,
    opts: PlanOptions,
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
    C, _, _ = _correct(prob, C, metric, None, 1e-2 * float(opts.tolerance))
    path = prob.path(C)
    R_pred, integrator = predict(model, path, T)
    err = float(so3.angle_between(R_target, R_pred))
    for _ in range(2):
        if err < 1e-8:
            break
        prob.R_aim = R_target @ R_pred.T @ prob.holonomy(path)
        C, _, _ = _correct(prob, C, metric, None, 1e-2 * float(opts.tolerance))
        path = prob.path(C)
        R_pred, integrator = predict(model, path, T)
        err = float(so3.angle_between(R_target, R_pred))
    names = list(model.joint_names)
    n = len(names)
    vlim = np.asarray(model.velocity_limit, dtype=float).reshape(n)
    acc = acceleration_limits(opts.acceleration_limit, n)
    margin = float(opts.effort_margin)
    prof = DynamicLimits(model, names, path.idx, vlim, acc, margin).profile(path, T)
    E = prob.value(C)[1]
    inside = dense_positions_ok(prob, path)
    if _LOG.isEnabledFor(logging.DEBUG):
        _log_finish(prob, path, E, E_start, err, prof, inside)
    if not (err < 1e-7 and prof.feasible and inside and E < E_start):
        return None
    internal = float(np.linalg.norm(prob.holonomy_error(C)))
    return _Refined(path, prof, R_pred, err, integrator, steps, internal)


def check_effort_request(model: Any, angular_momentum: ArrayLike | None) -> None:
    """Raise :class:`BadInputError` where the effort objective cannot plan: angular momentum
    (the holonomy then depends on the timing) or a model without inverse dynamics."""
    L = angular_momentum
    if L is not None and np.any(np.asarray(L, dtype=float)):
        raise BadInputError(
            "objective 'effort' needs zero angular momentum (with L != 0 the holonomy "
            'depends on the timing); use the velocity objective'
        )
    if not callable(getattr(model, 'inverse_dynamics', None)):
        raise BadInputError("objective 'effort' needs a robot model with inverse dynamics")


def plan_least_effort(
    model: Any,
    req: Request,
    options: PlanOptions,
    angular_momentum: ArrayLike | None = None,
    trajectory_times: ArrayLike | None = None,
) -> AttitudePlan:
    """The effort objective's plan: the least int |tau|^2 dt plan among exact plans within the
    limits (module docstring).

    The small-amplitude least-effort loop (:func:`effort_guess`) on ``options.harmonics``
    harmonics, made exact and refined by the descent; where that does not give an exact plan
    within every limit, the velocity objective's plan
    (:func:`~gauge_ros.planning.planner.plan_least_speed`) refined the same way (never worse
    than that plan).

    Args:
        model: a robot model with inverse dynamics (FreeFloatingModel).
        req: the request, read by :func:`~gauge_ros.planning.request.read_request`.
        options: the planner's tuning (``harmonics`` and ``max_effort_steps`` are this
            objective's).
        angular_momentum: zero or None (:func:`check_effort_request`).
        trajectory_times: the times of the returned trajectory (None: ``options.rate_hz``).

    Returns:
        The plan.

    Raises:
        PlanningError: the request cannot be met within the limits.
    """
    t0 = time.perf_counter()
    R_target, T, q0, idx, d_fixed, free_end = req
    basis = LoopBasis(max(int(options.harmonics), 1), free_end)
    start_path = ShapePath(q0, idx, basis, np.zeros((basis.size, len(idx))), d_fixed)
    found = _refine(model, start_path, T, R_target, options, guess=True)
    if found is None:
        base = plan_least_speed(model, req, options, angular_momentum, trajectory_times)
        assert base.path is not None
        found = _refine(model, base.path, T, R_target, options, guess=False)
        if found is None:
            return dataclasses.replace(base, planning_time=time.perf_counter() - t0)
    path, prof, R_pred, err, integrator, steps, internal = found
    names = list(model.joint_names)
    rate = float(options.rate_hz)
    return AttitudePlan(
        trajectory=make_trajectory(names, path, T, rate, trajectory_times, model),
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
