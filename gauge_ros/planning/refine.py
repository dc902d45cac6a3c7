"""The refinement: Newton / SQP on the path coefficients from a guess to an exact path.

Module docstring of :mod:`gauge_ros.planning.planner`, steps 2 and 3.  :func:`solve` refines a
guess (:mod:`gauge_ros.planning.guess`) or a warm path with :class:`Refinement`: the holonomy
error ``e = log(R_target^T H)`` is an equality constraint driven to ~1e-12 rad (Newton with
the exact derivative of the discrete holonomy,
:func:`~gauge_ros.planning.holonomy.holonomy_jacobian`), and among the exact solutions it
decreases ``sum (k_b c_bj / scale_j)^2`` plus penalties that keep the sampled positions,
speeds and servo-torque proxy (:func:`bounds`) inside the limits.  :func:`report` makes the
gauge core's prediction of the final trajectory exact (defect correction).
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from gauge_ros._typing import FloatArray
from gauge_ros.errors import PlanningError
from gauge_ros.gauge import so3
from gauge_ros.planning.deadline import check_deadline
from gauge_ros.planning.guess import Guess, bent_guess, bilinear_guess, pair_guess
from gauge_ros.planning.holonomy import holonomy_jacobian, predict
from gauge_ros.planning.path import LoopBasis, ShapePath
from gauge_ros.planning.problem import MAX_LOOPS, VEL_INTERNAL, Problem
from gauge_ros.planning.result import LoopSpec

_LOG = logging.getLogger(__name__)


class NoConvergence(PlanningError):
    """The refinement stalled with the guess's ``loops`` loops (a retry takes more)."""

    def __init__(self, loops: int, msg: str) -> None:
        super().__init__(msg)
        self.loops = loops


class Solution(NamedTuple):
    """What one refinement gives: the path, the loops of its guess, the Newton/regulariser
    iterations spent and the remaining internal holonomy error |e| (rad)."""

    path: ShapePath
    loops: list[LoopSpec]
    iterations: int
    error: float


class Bounds:
    """Linear bounds lo <= base + Mat @ C[:, j] <= hi on sample points (positions, speeds or
    the servo-torque proxy).  ``Mat`` is (N, nb), shared by the joints, or (N, nb, nj), one
    matrix per joint."""

    def __init__(
        self, Mat: FloatArray, base: FloatArray, lo: FloatArray, hi: FloatArray, weight: FloatArray
    ) -> None:
        self.Mat, self.base, self.lo, self.hi, self.w = Mat, base, lo, hi, weight

    def violation(self, C: FloatArray) -> FloatArray:
        """Signed violations (N, nj) of the bounds by the coefficients C (0 inside)."""
        if self.Mat.ndim == 3:
            v = self.base + np.einsum('sbj,bj->sj', self.Mat, C)
        else:
            v = self.base + self.Mat @ C
        out: FloatArray = np.maximum(v - self.hi, 0.0) + np.minimum(v - self.lo, 0.0)
        return out  # signed (N, nj)

    def gradient(self, viol_w: FloatArray) -> FloatArray:
        """Mat^T (weighted violation), (nb, nj)."""
        if self.Mat.ndim == 3:
            out: FloatArray = np.einsum('sbj,sj->bj', self.Mat, viol_w)
            return out
        out = self.Mat.T @ viol_w
        return out

    def rows(self, j: int, active: NDArray[np.bool_]) -> FloatArray:
        """The active rows of joint j's matrix, (m, nb)."""
        out: FloatArray = self.Mat[active, :, j] if self.Mat.ndim == 3 else self.Mat[active]
        return out


def bounds(prob: Problem, basis: LoopBasis) -> list[Bounds]:
    """Sampled position (with 1 % of the scale inside the effective limits) and velocity
    bounds of the path coefficients on ``basis``."""
    K = basis.K
    Ns = max(48, 24 * K)
    s = (np.arange(Ns + 1)) / Ns
    Bs = basis.eval(s, 0)
    d = prob.d_fixed if prob.d_fixed is not None else np.zeros(prob.nj)
    base_p = prob.q0[prob.idx][None, :] + s[:, None] * d[None, :]
    shrink = 0.01 * prob.scale
    pos = Bounds(Bs, base_p, prob.lo_eff + shrink, prob.hi_eff - shrink, 1.0 / prob.scale**2)
    u = (np.arange(Ns) + 0.5) / Ns
    sv, dsv, ddsv = prob.clock(u)
    rate = dsv / prob.T
    Bv = basis.eval(sv, 1) * rate[:, None]
    base_v = rate[:, None] * d[None, :]
    vs = np.where(np.isfinite(prob.v_int), prob.v_int, 1.0)
    vel = Bounds(Bv, base_v, -prob.v_int, prob.v_int, 1.0 / vs**2)
    return [pos, vel] + _servo_bounds(prob, basis, sv, dsv, ddsv, d)


def _servo_bounds(
    prob: Problem,
    basis: LoopBasis,
    sv: FloatArray,
    dsv: FloatArray,
    ddsv: FloatArray,
    d: FloatArray,
) -> list[Bounds]:
    """The servo-torque proxy ``|I_j qddot_j| + |b_j qdot_j| <= room_j`` at the velocity
    samples (``|x| + |y| <= c`` is ``|x + y| <= c`` and ``|x - y| <= c``): keeps the weak
    joints (low effort limit, friction, damping) inside what their servos can give."""
    room, damp, inertia = prob.servo
    if not np.any(np.isfinite(room) & ((damp > 0) | (inertia > 0))):
        return []
    T = prob.T
    rate, rate2 = dsv / T, ddsv / (T * T)
    B1 = basis.eval(sv, 1)
    Bv = B1 * rate[:, None]
    Ba = basis.eval(sv, 2) * (rate * rate)[:, None] + B1 * rate2[:, None]
    base_v, base_a = rate[:, None] * d[None, :], rate2[:, None] * d[None, :]
    lim = np.where(np.isfinite(room), VEL_INTERNAL * room, np.inf)
    w = 1.0 / np.where(np.isfinite(room) & (room > 0), room, 1.0) ** 2
    out = []
    for sgn in (1.0, -1.0):
        Mat = damp * Bv[:, :, None] + sgn * inertia * Ba[:, :, None]
        base = damp[None, :] * base_v + sgn * inertia[None, :] * base_a
        out.append(Bounds(Mat, base, -lim, lim, w))
    return out


def solve_retrying(
    prob: Problem,
    R_target: FloatArray,
    tol: float,
    max_iter: int,
    retries: int = 2,
    guess: str = 'pairs',
) -> Solution:
    """:func:`solve`; if the refinement stalls, retry with more (smaller) loops.  ``guess``:
    'pairs' (:func:`~gauge_ros.planning.guess.pair_guess`), 'all'
    (:func:`~gauge_ros.planning.guess.bilinear_guess`) or 'bent'
    (:func:`~gauge_ros.planning.guess.bent_guess`)."""
    min_loops, last = 1, None
    for _ in range(retries + 1):
        try:
            return solve(prob, R_target, tol, max_iter, min_loops=min_loops, guess=guess)
        except NoConvergence as exc:
            last = exc
            min_loops = exc.loops + 1
            if min_loops > MAX_LOOPS:
                break
    raise PlanningError(str(last))


def loop_target(prob: Problem, R_target: FloatArray) -> FloatArray:
    """The rotation the loops must supply: with L != 0 or a final shape, what remains after
    the straight path to the final shape and the drift of the frozen shape (rigid body
    tumbling, paper: Euler's equations as the L^S = 0 limit) over T."""
    if prob.L is None and not (prob.d_fixed is not None and np.any(prob.d_fixed)):
        return R_target
    b0 = LoopBasis(1, prob.free_end)
    R_drift = prob.end_rotation(
        ShapePath(prob.q0, prob.idx, b0, np.zeros((b0.size, prob.nj)), prob.d_fixed, prob.clock)
    )
    return R_drift.T @ R_target


def solve(
    prob: Problem,
    R_target: FloatArray,
    tol: float,
    max_iter: int,
    warm: ShapePath | None = None,
    loops: list[LoopSpec] | None = None,
    reg_steps: int = 4,
    min_loops: int = 1,
    guess: str = 'pairs',
) -> Solution:
    """SQP on the path coefficients (:class:`Refinement`), from the curvature guess or
    from the ``warm`` path (whose guess gave ``loops``): Newton on the holonomy error
    with the limit penalty, then ``reg_steps`` steps towards shorter, slower paths.
    Raises NoConvergence when the error stays above 1e-5 rad."""
    if warm is None:
        make = {'all': bilinear_guess, 'bent': bent_guess}.get(guess, pair_guess)
        g: Guess = make(prob, loop_target(prob, R_target), min_loops)
        basis, C, loops = g.basis, g.C, g.loops
    else:
        basis, C = warm.basis, warm.C.copy()
    loops = [] if loops is None else loops
    sqp = Refinement(prob, basis, R_target, tol)
    path, e = sqp.residual(C)
    C, path, e, ok = sqp.newton(C, path, e, max_iter)
    if float(np.linalg.norm(e)) >= 1e-6:
        # Newton stalled against the limit penalty: restart from there on the holonomy
        # error alone (the dense limit check still decides), then try the penalty again
        C, path, e, ok = sqp.polish(C, path, e, 12)
    if ok and float(np.linalg.norm(e)) < 1e-6:
        C, path, e = sqp.shorten(C, path, e, reg_steps)
    err = float(np.linalg.norm(e))
    if err > 1e-5:
        raise NoConvergence(
            max((lp.loops for lp in loops), default=1),
            f'refinement did not converge (remaining error {math.degrees(err):.3g} deg '
            f'after {sqp.iters} iterations); try a longer duration or more joints',
        )
    return Solution(path, loops, sqp.iters, err)


def report(
    prob: Problem, sol: Solution, R_target: FloatArray, tol: float, max_iter: int
) -> tuple[Solution, FloatArray, str, float]:
    """:mod:`gauge_ros.planning.planner`, step 3: the gauge core's prediction along the final
    trajectory and its error; while it misses by 1e-7 rad or more (at most 3 times), aim the
    internal integrator at the rotation that makes the reported one exact and re-solve (defect
    correction).  Returns (solution, R_predicted, integrator name, error rad)."""
    R_pred, integrator = predict(prob.model, sol.path, prob.T, prob.L)
    err = float(so3.angle_between(R_target, R_pred))
    iters = sol.iterations
    for _ in range(3):  # aim corrections, each ~10x: 4.5e-6 -> 5e-7 -> 7e-10 rad
        if err < 1e-7:
            break
        R_aim = R_target @ R_pred.T @ prob.end_rotation(sol.path)
        # a tiny change of aim: Newton only (the path was shortened already)
        sol = solve(prob, R_aim, tol, max_iter, warm=sol.path, loops=sol.loops, reg_steps=0)
        iters += sol.iterations
        R_pred, integrator = predict(prob.model, sol.path, prob.T, prob.L)
        err = float(so3.angle_between(R_target, R_pred))
    return sol._replace(iterations=iters), R_pred, integrator, err


class Refinement:
    """One SQP run on a fixed loop basis (:mod:`gauge_ros.planning.planner`, step 2).

    Hard constraint ``e(C) = log(R_target^T H(C)) = 0``; soft objective
    ``phi(C) = reg * sum_bj (k_b C_bj / scale_j)^2 + rho * (limit violations)^2``.
    Phase 1 (:meth:`newton`): Newton steps on e with the phi-metric minimum-norm correction,
    plus the null-space descent of the limit penalty (only while a sampled limit is violated).
    Phase 2 (:meth:`shorten`): null-space steps on phi (shorter, slower paths), each followed
    by Newton corrections.  Deterministic.  ``iters`` counts the steps of both phases.
    """

    reg = 1.0
    rho = 1e4
    #: Newton steps over which the merit must fall by 5 %
    STALL = 6

    def __init__(self, prob: Problem, basis: LoopBasis, R_target: FloatArray, tol: float) -> None:
        self.prob, self.basis, self.R_target, self.tol = prob, basis, R_target, tol
        self.nb, self.nj = basis.size, prob.nj
        self.Wd = (np.maximum(basis.freq, 0.5)[:, None] / prob.scale[None, :]) ** 2  # (nb, nj)
        self.bounds = bounds(prob, basis)
        self.N_j = prob.n_jac(basis.K)
        self.iters = 0

    def path(self, C: FloatArray) -> ShapePath:
        """The path with coefficients C on this basis."""
        p = self.prob
        return ShapePath(p.q0, p.idx, self.basis, C, p.d_fixed, p.clock)

    def residual(self, C: FloatArray) -> tuple[ShapePath, FloatArray]:
        """(path, e): the holonomy error e = log(R_target^T H) of the path with coefficients C."""
        p = self.path(C)
        return p, np.asarray(so3.log(self.R_target.T @ self.prob.end_rotation(p)), dtype=float)

    def objective(self, C: FloatArray) -> tuple[float, FloatArray, FloatArray, bool]:
        """phi, its gradient (nb, nj), its Gauss-Newton Hessian as per-joint (nj, nb, nb)
        blocks (the limits act joint by joint, so the Hessian is block diagonal) and whether a
        sampled limit is violated."""
        reg, rho, Wd, nb, nj = self.reg, self.rho, self.Wd, self.nb, self.nj
        g = reg * (Wd * C)
        Hb = np.zeros((nj, nb, nb))
        Hb[:, np.arange(nb), np.arange(nb)] = (reg * Wd).T
        val = 0.5 * reg * float(np.sum(Wd * C * C))
        viol_any = False
        for bd in self.bounds:
            viol = bd.violation(C)
            if not viol.any():
                continue
            viol_any = True
            val += 0.5 * rho * float(np.sum(viol * viol * bd.w[None, :]))
            g = g + rho * bd.gradient(viol * bd.w[None, :])
            act = viol != 0.0
            for j in range(nj):
                if act[:, j].any():
                    Mj = bd.rows(j, act[:, j])
                    Hb[j] += rho * bd.w[j] * (Mj.T @ Mj)
        return val, g, Hb, viol_any

    def infeasibility(self, C: FloatArray) -> float:
        """P: weighted distance of the sampled path from the limits."""
        return math.sqrt(
            sum(float(np.sum(bd.violation(C) ** 2 * bd.w[None, :])) for bd in self.bounds)
        )

    @staticmethod
    def _hsolve(Hb: FloatArray, X: FloatArray) -> FloatArray:
        """Solve H Y = X for X (nb, nj, m) with the block-diagonal H."""
        return np.einsum('jbc,cjm->bjm', np.linalg.inv(Hb), X)

    def steps(self, C: FloatArray, e: FloatArray) -> tuple[FloatArray, FloatArray, bool]:
        """(dx_e, dx_n, violated): the phi-metric minimum-norm Newton step on e, the
        null-space descent step of phi, and whether a sampled limit is violated."""
        nb, nj = self.nb, self.nj
        _, Jh = holonomy_jacobian(self.prob.model, self.path(C), self.N_j)
        Je = np.einsum('ak,kbj->abj', so3.dexp_inv_matrix(e), Jh)  # (3, nb, nj)
        _, g, Hb, viol_any = self.objective(C)
        Hinv_Jt = self._hsolve(Hb, np.moveaxis(Je, 0, -1))  # (nb, nj, 3)
        Hinv_g = self._hsolve(Hb, g[:, :, None])[:, :, 0]
        Jf = Je.reshape(3, nb * nj)
        Zf = Hinv_Jt.reshape(nb * nj, 3)
        S = Jf @ Zf
        S = S + 1e-13 * np.trace(S) * np.eye(3)
        dx_e = -Zf @ np.linalg.solve(S, e)
        dx_n = -(Hinv_g.ravel() - Zf @ np.linalg.solve(S, Jf @ Hinv_g.ravel()))
        return dx_e.reshape(nb, nj), dx_n.reshape(nb, nj), viol_any

    def newton(
        self, C: FloatArray, path: ShapePath, e: FloatArray, n_max: int
    ) -> tuple[FloatArray, ShapePath, FloatArray, bool]:
        """Phase 1: Newton on e = 0 (+ null-space steps out of limit violations), at most
        ``n_max`` steps, merit |e| + 0.1 P.  Returns (C, path, e, ok); not ok when a step makes
        no progress while |e| >= 1e-5, and it stops early when the merit falls by less than
        5 % in ``STALL`` steps (grinding against the limit penalty: :meth:`polish` and the
        dense limit checks take over)."""
        merits: list[float] = []
        for _ in range(n_max):
            err = float(np.linalg.norm(e))
            P0 = self.infeasibility(C)
            if err < self.tol and P0 == 0.0:
                break
            merits.append(err + 0.1 * P0)
            if len(merits) > self.STALL and merits[-1] > 0.95 * merits[-1 - self.STALL]:
                return C, path, e, err < 1e-5
            check_deadline()
            self.iters += 1
            dx_e, dx_n, viol_any = self.steps(C, e)
            if not viol_any:
                dx_n = np.zeros_like(dx_n)
            step = self._line_search(C, dx_e, dx_n, err, P0)
            if step is None:
                # no progress: fine if e is already solved (limits are re-checked on a dense grid)
                return C, path, e, err < 1e-5
            C, path, e = step
        return C, path, e, True

    def polish(
        self, C: FloatArray, path: ShapePath, e: FloatArray, n_max: int
    ) -> tuple[FloatArray, ShapePath, FloatArray, bool]:
        """Newton on e = 0 alone (merit |e|, no limit penalty), at most ``n_max`` steps; a
        restart where :meth:`newton` stalls between the holonomy and the limit penalty."""
        for _ in range(n_max):
            err = float(np.linalg.norm(e))
            if err < self.tol:
                break
            check_deadline()
            self.iters += 1
            dx_e, _, _ = self.steps(C, e)
            lam, step = 1.0, None
            for _ in range(10):
                p_new, e_new = self.residual(C + lam * dx_e)
                if float(np.linalg.norm(e_new)) < (1 - 1e-4 * lam) * err:
                    step = (C + lam * dx_e, p_new, e_new)
                    break
                lam *= 0.5
            if step is None:
                break
            C, path, e = step
        return C, path, e, float(np.linalg.norm(e)) < 1e-5

    def _line_search(
        self, C: FloatArray, dx_e: FloatArray, dx_n: FloatArray, err: float, P0: float
    ) -> tuple[FloatArray, ShapePath, FloatArray] | None:
        """Backtracking (10 halvings) from steps capped relative to |C| until the merit
        |e| + 0.1 P decreases; None when it never does."""
        cn = max(float(np.linalg.norm(C)), 0.2 * float(np.mean(self.prob.scale)))
        lam = min(1.0, 0.5 * cn / max(float(np.linalg.norm(dx_e)), 1e-300))
        gam = min(1.0, 0.1 * cn / max(float(np.linalg.norm(dx_n)), 1e-300))
        M0 = err + 0.1 * P0
        tol = self.tol
        for _ in range(10):
            C_new = C + lam * dx_e + gam * dx_n
            p_new, e_new = self.residual(C_new)
            en = float(np.linalg.norm(e_new))
            Pn = self.infeasibility(C_new)
            if en + 0.1 * Pn < M0 - 1e-4 * lam * err or (en < tol and Pn <= P0 and err < tol):
                _LOG.debug('  newton: |e|=%.3e P=%.3e lam=%.3g gam=%.3g', en, Pn, lam, gam)
                return C_new, p_new, e_new
            _LOG.debug(
                '    backtrack: |e| %.3e -> %.3e, P %.3e -> %.3e at lam=%.3g gam=%.3g',
                err, en, P0, Pn, lam, gam,
            )  # fmt: skip
            lam *= 0.5
            gam *= 0.5
        return None

    def shorten(
        self, C: FloatArray, path: ShapePath, e: FloatArray, reg_steps: int
    ) -> tuple[FloatArray, ShapePath, FloatArray]:
        """Phase 2: up to ``reg_steps`` null-space steps on phi, each re-solved by
        :meth:`newton`; a step is kept while it solves e to ``tol`` and lowers phi by 0.1 %,
        and the phase ends once phi falls by less than 2 %."""
        for _ in range(reg_steps):
            check_deadline()
            val0 = self.objective(C)[0]
            self.iters += 1
            dx_e, dx_n, _ = self.steps(C, e)
            cap = 0.2 * max(float(np.linalg.norm(C)), 1e-3)
            lam = min(1.0, cap / max(float(np.linalg.norm(dx_n)), 1e-300))
            C_try = C + lam * dx_n + dx_e
            path_try, e_try = self.residual(C_try)
            C_try, path_try, e_try, ok = self.newton(C_try, path_try, e_try, 6)
            val1 = self.objective(C_try)[0]
            if _LOG.isEnabledFor(logging.DEBUG):
                _LOG.debug(
                    '  reg step: phi %.4g -> %.4g, |e|=%.2e', val0, val1, np.linalg.norm(e_try)
                )
            if not (ok and float(np.linalg.norm(e_try)) < self.tol and val1 < val0 * (1 - 1e-3)):
                break
            C, path, e = C_try, path_try, e_try
            if val1 > val0 * 0.98:
                break
        return C, path, e
