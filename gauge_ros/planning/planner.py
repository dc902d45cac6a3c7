"""Attitude planner: a joint trajectory that turns the free-floating base by a target rotation.

Physics (paper eq. (cat_equation)): with no external torque and zero angular momentum the base
turns by ``omega dt = -A(q) dq``; a closed loop in shape space rotates it by the holonomy of the
gauge potential, ``-area * F_ab`` for a small loop in the (q_a, q_b) plane, F the curvature
(DESIGN.md body convention, test-cases C4).

Method
------
1. **Curvature guess.**  ``F_ab(q0)`` for every pair of allowed joints (forward differences of
   A(q) at the start shape).  An elliptic loop ``q_a = alpha sin(2 pi k s)``,
   ``q_b = beta (1 - cos(2 pi k s))`` encloses k times the area ``pi alpha beta`` and turns the
   base by ``~ -k pi alpha beta F_ab``.  Up to three pairs are chosen to match the target
   rotation vector (3-axis targets), each on its own frequency k so that their mutual areas
   vanish; k (the number of loops) is the smallest that fits the joint ranges, and amplitudes
   respect the velocity limits.  A target that needs more than the limits allow is refused
   here with "needs N loops ...".
2. **Refinement.**  Sequential quadratic programming on the coefficients of
   :class:`~gauge_ros.planning.path.ShapePath`: the holonomy error ``e = log(R_target^T H)`` is
   an equality constraint (driven to ~1e-12 rad, Newton steps with the exact derivative of the
   discrete holonomy, :func:`~gauge_ros.planning.holonomy.holonomy_jacobian`), and among the
   exact solutions the planner decreases ``sum (k_b c_bj / scale_j)^2`` (short paths, low
   speed) plus penalties that keep sampled positions and velocities inside the limits.
   Everything is deterministic (no random starts).
3. **Report.**  The final trajectory is integrated with the gauge core's high-order scheme
   (:func:`~gauge_ros.planning.holonomy.predict`); that prediction and its error are reported.
   If it disagrees with the internal integrator the target is corrected and re-solved (defect
   correction) so that the *reported* error is small.  Limits are checked on a dense grid; a
   violating plan is never returned.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from gauge_ros.errors import BadInputError, PlanningError, UnknownJointError
from gauge_ros.planning import _lie
from gauge_ros.planning.holonomy import (
    attitude_in_time,
    connections,
    holonomy_jacobian,
    holonomy_sigma,
    predict,
)
from gauge_ros.planning.path import TWO_PI, WARP_PEAK_RATE, LoopBasis, ShapePath, warp

#: position margin: min(POSITION_MARGIN rad (or m), 5 % of the joint range)
POSITION_MARGIN = 0.05
#: the plan keeps |qdot| <= VELOCITY_MARGIN * URDF velocity limit
VELOCITY_MARGIN = 0.95
_VEL_INTERNAL = 0.90
#: joint scale used when a joint has no finite limit
_UNBOUNDED_SCALE = math.pi
MAX_LOOPS = 12
_DEBUG = bool(__import__('os').environ.get('GAUGE_ROS_PLAN_DEBUG'))


def _as_rotation(target) -> np.ndarray:
    """3x3 rotation matrix from a 3x3 matrix or a (w, x, y, z) quaternion (normalised)."""
    arr = np.asarray(target, dtype=float)
    if arr.shape == (3, 3):
        if not np.all(np.isfinite(arr)):
            raise BadInputError('target rotation: NaN or infinite entry')
        U, _, Vt = np.linalg.svd(arr)
        R = U @ Vt
        if np.linalg.det(R) < 0 or np.linalg.norm(R - arr) > 1e-3:
            raise BadInputError('target rotation: not a rotation matrix')
        return R
    if arr.shape == (4,):
        if not np.all(np.isfinite(arr)):
            raise BadInputError('target rotation: quaternion has NaN or infinite components')
        nrm = float(np.linalg.norm(arr))
        if nrm < 1e-6:
            raise BadInputError('target rotation: zero quaternion')
        return _lie.matrix_from_quat(arr / nrm)
    raise BadInputError(
        f'target rotation: expected a 3x3 matrix or a (w,x,y,z) quaternion, got shape {arr.shape}'
    )


@dataclass
class LoopSpec:
    """A loop of the curvature guess: pair of joints, how many loops, signed area each."""

    joints: tuple
    loops: int
    area: float  # signed area per loop in (q_a, q_b), rad^2 (CCW > 0)
    curvature: tuple  # F_ab at the start shape (3,)
    achieved_area: float = float('nan')  # signed area enclosed by the final plan (all loops)

    def describe(self) -> str:
        a, b = self.joints
        return (
            f'{self.loops} loop(s) in ({a}, {b}), area {self.area:+.4g} rad^2 each '
            f'(final path {self.achieved_area:+.4g} rad^2 total), |F| = {np.linalg.norm(self.curvature):.3g}'
        )


@dataclass
class AttitudePlan:
    """Result of :func:`plan_attitude`."""

    trajectory: object  # gauge_ros.trajectory.JointTrajectory (all model joints)
    target_rotation: np.ndarray  # 3x3
    predicted_rotation: np.ndarray  # 3x3, gauge core along the trajectory
    predicted_error: float  # rad
    planning_time: float  # s
    moved_joints: list
    loops: list = field(default_factory=list)
    iterations: int = 0
    integrator: str = ''
    internal_error: float = float('nan')
    peak_velocity_ratio: float = 0.0  # max |qdot| / velocity limit over moved joints
    loop_closure: float = 0.0  # max |q(T) - q(0)| (return to start) or |q(T) - q_final|
    path: ShapePath = None
    duration: float = 0.0

    @property
    def predicted_quaternion(self) -> np.ndarray:
        return _lie.quat_from_matrix(self.predicted_rotation)

    @property
    def predicted_error_deg(self) -> float:
        return math.degrees(self.predicted_error)

    def to_dict(self) -> dict:
        """plan.json layout."""
        d = self.trajectory.to_dict()
        d['predicted_rotation_wxyz'] = [float(x) for x in self.predicted_quaternion]
        d['predicted_error_deg'] = float(self.predicted_error_deg)
        d['planning_time_s'] = float(self.planning_time)
        return d

    def summary(self) -> str:
        lines = [f'moved joints: {", ".join(self.moved_joints)}']
        lines += ['  ' + lp.describe() for lp in self.loops]
        rv = _lie.log(self.predicted_rotation)
        lines.append(
            f'predicted rotation (wxyz): {np.array2string(self.predicted_quaternion, precision=6)} '
            f'= {math.degrees(np.linalg.norm(rv)):.4f} deg about '
            f'{np.array2string(rv / max(np.linalg.norm(rv), 1e-300), precision=4)}'
        )
        lines.append(f'predicted error: {self.predicted_error_deg:.3g} deg ({self.integrator})')
        lines.append(
            f'peak joint velocity: {100 * self.peak_velocity_ratio:.1f} % of the limit, '
            f'loop closure {self.loop_closure:.1e}'
        )
        lines.append(f'planning time: {self.planning_time:.3f} s ({self.iterations} iterations)')
        return '\n'.join(lines)


class _NoConvergence(PlanningError):
    def __init__(self, loops, msg):
        super().__init__(msg)
        self.loops = loops


class _Bounds:
    """Linear bounds lo <= base + Mat @ C[:, j] <= hi on sample points (positions or speeds)."""

    def __init__(self, Mat, base, lo, hi, weight):
        self.Mat, self.base, self.lo, self.hi, self.w = Mat, base, lo, hi, weight

    def violation(self, C):
        v = self.base + self.Mat @ C
        return np.maximum(v - self.hi, 0.0) + np.minimum(v - self.lo, 0.0)  # signed (N, nj)


def plan_attitude(
    model,
    target,
    duration,
    start=None,
    joints=None,
    final=None,
    return_to_start=True,
    angular_momentum=None,
    position_margin=POSITION_MARGIN,
    tolerance=1e-9,
    rate_hz=50.0,
    max_iterations=40,
    trajectory_times=None,
):
    """Plan a torque-free reorientation.

    Parameters
    ----------
    model : FreeFloatingModel (or any object with ``joint_names, lower, upper, velocity_limit,
        neutral(), connection(q)`` and, for L != 0, ``locked_inertia(q)``).
    target : 3x3 rotation or (w, x, y, z) quaternion: base attitude at the end relative to the
        base attitude at the start, in the start base frame (R_end = R_start @ target).
    duration : s, > 0.
    start : (n,) start shape, or dict {joint: value} (missing joints: neutral); None = neutral.
    joints : names of the joints allowed to move (default: all).
    final : (n,) or dict final shape (only with ``return_to_start=False``); None with
        ``return_to_start=False`` leaves the final shape free.
    angular_momentum : (3,) L in the inertial frame = start base frame (default zero).  With L != 0
        the planner aims at the attitude reached at t = duration, drift included.
    Raises :class:`BadInputError` / :class:`UnknownJointError` for malformed requests and
    :class:`PlanningError` for requests that cannot be met within the limits.
    """
    t_start = time.perf_counter()
    names = list(model.joint_names)
    n = len(names)
    R_target = _as_rotation(target)
    try:
        T = float(duration)
    except (TypeError, ValueError):
        raise BadInputError(f'duration: not a number ({duration!r})') from None
    if not math.isfinite(T) or T <= 0:
        raise BadInputError(f'duration must be > 0 s, got {duration!r}')
    lower = np.asarray(model.lower, dtype=float).reshape(n)
    upper = np.asarray(model.upper, dtype=float).reshape(n)
    vlim = np.asarray(model.velocity_limit, dtype=float).reshape(n)
    q0 = _shape_vector(model, start, 'start')
    _check_inside(names, q0, lower, upper, 'start')

    if joints is None or len(joints) == 0:
        idx = np.array(
            [
                i
                for i in range(n)
                if upper[i] - lower[i] > 1e-9 or not np.isfinite(upper[i] - lower[i])
            ],
            dtype=int,
        )
    else:
        unknown = [j for j in joints if j not in names]
        if unknown:
            raise UnknownJointError(f'unknown joint(s) {unknown}; the model has {names}')
        idx = np.array(sorted({names.index(j) for j in joints}), dtype=int)
    if len(idx) < 2 and return_to_start:
        raise PlanningError(
            f'a closed shape loop needs at least 2 movable joints, got {[names[i] for i in idx]} '
            f'(one joint alone cannot turn the base and come back: the loop encloses no area)'
        )
    if len(idx) == 0:
        raise PlanningError('no joints allowed to move')

    d_fixed = None
    free_end = False
    if not return_to_start:
        if final is None:
            free_end = True
        else:
            qf = _shape_vector(model, final, 'final', default=q0)
            _check_inside(names, qf, lower, upper, 'final')
            still = [
                names[i]
                for i in range(n)
                if i not in set(idx.tolist()) and abs(qf[i] - q0[i]) > 1e-12
            ]
            if still:
                raise BadInputError(
                    f'final shape moves joint(s) {still} that are not allowed to move'
                )
            d_fixed = (qf - q0)[idx]

    L = (
        np.zeros(3)
        if angular_momentum is None
        else np.asarray(angular_momentum, dtype=float).reshape(3)
    )
    if not np.all(np.isfinite(L)):
        raise BadInputError('angular momentum: NaN or infinite')
    spinning = bool(np.any(L))

    prob = _Problem(
        model,
        names,
        idx,
        q0,
        T,
        lower,
        upper,
        vlim,
        position_margin,
        d_fixed,
        free_end,
        L if spinning else None,
    )
    plan_path, loops, iters, e_int = prob.solve_retrying(R_target, tolerance, max_iterations)

    # ---- report: high-order integration of the final trajectory (defect correction if needed)
    R_pred, integrator = predict(model, plan_path, T, L if spinning else None)
    err = _lie.angle_between(R_target, R_pred)
    for _ in range(2):
        if err < 1e-7:
            break
        # aim the internal integrator at the rotation that makes the reported one exact
        R_int = prob.end_rotation(plan_path)
        R_aim = R_target @ R_pred.T @ R_int
        plan_path, loops, it2, e_int = prob.solve(
            R_aim, tolerance, max_iterations, warm=plan_path, loops=loops
        )
        iters += it2
        R_pred, integrator = predict(model, plan_path, T, L if spinning else None)
        err = _lie.angle_between(R_target, R_pred)

    ratio, closure = prob.verify(plan_path)  # raises PlanningError if a limit is violated
    for lp in loops:
        lp.achieved_area = prob.enclosed_area(plan_path, lp.joints)
    traj = _make_trajectory(names, plan_path, T, rate_hz, trajectory_times)
    return AttitudePlan(
        trajectory=traj,
        target_rotation=R_target,
        predicted_rotation=R_pred,
        predicted_error=err,
        planning_time=time.perf_counter() - t_start,
        moved_joints=[names[i] for i in idx],
        loops=loops,
        iterations=iters,
        integrator=integrator,
        internal_error=e_int,
        peak_velocity_ratio=ratio,
        loop_closure=closure,
        path=plan_path,
        duration=T,
    )


def _make_trajectory(names, path, T, rate_hz, times=None):
    from gauge_ros.trajectory import JointTrajectory

    if times is None:
        K = max(int(math.ceil(T * rate_hz)), 20)
        times = np.linspace(0.0, T, K + 1)
    Q, V, Acc = path.in_time(times, T)
    if path.d is not None and not np.any(path.d) and not path.basis.linear:
        Q[-1] = Q[0]  # closed loop: identical to the last bit
    V[0] = V[-1] = 0.0
    Acc[0] = Acc[-1] = 0.0
    return JointTrajectory(names, times, Q, V, Acc)


def _shape_vector(model, value, what, default=None):
    names = list(model.joint_names)
    n = len(names)
    if default is None:
        default = np.asarray(model.neutral(), dtype=float).reshape(n)
    if value is None:
        q = np.array(default, dtype=float)
    elif isinstance(value, dict):
        q = np.array(default, dtype=float)
        for k, v in value.items():
            if k not in names:
                raise UnknownJointError(f'{what} shape: unknown joint {k!r}; the model has {names}')
            q[names.index(k)] = float(v)
    else:
        q = np.asarray(value, dtype=float).reshape(-1)
        if q.shape[0] != n:
            raise BadInputError(f'{what} shape: {q.shape[0]} values for {n} joints')
    if not np.all(np.isfinite(q)):
        raise BadInputError(f'{what} shape: NaN or infinite value')
    return q


def _check_inside(names, q, lower, upper, what):
    bad = [
        f'{names[i]}={q[i]:.4g} not in [{lower[i]:.4g}, {upper[i]:.4g}]'
        for i in range(len(q))
        if q[i] < lower[i] - 1e-9 or q[i] > upper[i] + 1e-9
    ]
    if bad:
        raise BadInputError(f'{what} shape outside the joint limits: ' + '; '.join(bad))


class _Problem:
    def __init__(self, model, names, idx, q0, T, lower, upper, vlim, margin, d_fixed, free_end, L):
        self.model, self.names, self.idx, self.q0, self.T = model, names, idx, q0, T
        self.L = L
        self.free_end = free_end
        self.d_fixed = d_fixed
        nj = len(idx)
        lo, hi = lower[idx], upper[idx]
        rng = hi - lo
        m = np.where(np.isfinite(rng), np.minimum(margin, 0.05 * rng), margin)
        q0a = q0[idx]
        qfa = q0a + (d_fixed if d_fixed is not None else 0.0)
        # effective bounds: limits with margin, but never excluding the start/final shape
        self.lo_eff = np.minimum(lo + m, np.minimum(q0a, qfa))
        self.hi_eff = np.maximum(hi - m, np.maximum(q0a, qfa))
        v = np.where((vlim[idx] > 0) & np.isfinite(vlim[idx]), vlim[idx], np.inf)
        self.vlim = v
        self.v_check = VELOCITY_MARGIN * v
        self.v_int = _VEL_INTERNAL * v
        half = 0.5 * (self.hi_eff - self.lo_eff)
        half = np.where(np.isfinite(half), half, _UNBOUNDED_SCALE)
        self.room_up = np.where(np.isfinite(self.hi_eff), self.hi_eff - q0a, _UNBOUNDED_SCALE)
        self.room_dn = np.where(np.isfinite(self.lo_eff), q0a - self.lo_eff, _UNBOUNDED_SCALE)
        # amplitude a joint may use at frequency 1 without exceeding the speed limit
        self.vel_amp = self.v_int * T / (TWO_PI * WARP_PEAK_RATE)
        self.scale = np.maximum(np.minimum(half, self.vel_amp), 1e-6)
        self.nj = nj

    # ------------------------------------------------------------------ helpers
    def end_rotation(self, path):
        if self.L is None:
            return holonomy_sigma(self.model, path, self._n_res(path.basis.K))
        return attitude_in_time(self.model, path, self.T, self.L, max(200, 40 * path.basis.K))

    @staticmethod
    def _n_res(K):
        return max(64, 24 * K)

    @staticmethod
    def _n_jac(K):
        return max(40, 14 * K)

    def enclosed_area(self, path, pair):
        a, b = (self.names.index(j) for j in pair)
        ia, ib = (int(np.where(self.idx == a)[0][0]), int(np.where(self.idx == b)[0][0]))
        s = (np.arange(2000) + 0.5) / 2000
        q = path.allowed(s, 0)
        qp = path.allowed(s, 1)
        return float(np.mean((q[:, ia] - self.q0[a]) * qp[:, ib]))

    # ------------------------------------------------------------------ curvature guess
    def curvature_at_start(self):
        """F_ab(q0) for all allowed pairs (DESIGN.md body convention), (nj, nj, 3)."""
        model, idx = self.model, self.idx
        h = 1e-5
        Q = np.tile(self.q0, (2 * len(idx), 1))
        for j, i in enumerate(idx):
            Q[2 * j, i] += h
            Q[2 * j + 1, i] -= h
        A_all = connections(model, np.vstack([self.q0[None], Q]))
        A0 = A_all[0][:, idx]  # (3, nj)
        dA = (A_all[1::2][:, :, idx] - A_all[2::2][:, :, idx]) / (
            2 * h
        )  # (nj[a], 3, nj[b]) = d_a A_b
        F = np.einsum('akb->abk', dA)  # d_a A_b as [a, b, :]
        F = F - np.einsum('abk->bak', F)
        F = F - np.cross(A0.T[:, None, :], A0.T[None, :, :])
        return F

    def _loop_geometry(self, a, b, k):
        """Best elliptic loop of frequency k for the pair (a, b) inside the limits.

        Returns (x, y, ax, ay): joint x carries ``sin`` (needs symmetric room), joint y carries
        ``1 - cos`` (room on one side), amplitudes limited by the room and by the speed
        limit at frequency k.  One loop encloses ``pi ax ay``."""
        best = None
        for x, y in ((a, b), (b, a)):
            ax = min(min(self.room_up[x], self.room_dn[x]), self.vel_amp[x] / k)
            ay = min(0.5 * max(self.room_up[y], self.room_dn[y]), self.vel_amp[y] / k)
            if best is None or ax * ay > best[2] * best[3]:
                best = (x, y, ax, ay)
        return best

    def _time_needed(self, chosen, pairs, Fp, u, target):
        """Shortest duration for which the chosen pairs' loops carry ``target`` rad (same guess
        model as :meth:`initial_guess`: speed amplitudes scale with the duration)."""
        vel_amp0 = self.vel_amp

        def carries(scale):
            self.vel_amp = vel_amp0 * scale
            try:
                for k in range(1, MAX_LOOPS + 1):
                    tot = 0.0
                    for p in chosen:
                        a, b = pairs[p]
                        _, _, ax, ay = self._loop_geometry(a, b, k)
                        tot += k * math.pi * ax * ay * abs(float(Fp[p] @ u))
                    if tot >= target:
                        return True
                return False
            finally:
                self.vel_amp = vel_amp0

        hi = 1.0
        while not carries(hi):
            hi *= 2.0
            if hi > 1e6:
                return float('inf')
        lo = hi / 2.0 if hi > 1.0 else 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if carries(mid):
                hi = mid
            else:
                lo = mid
        return self.T * hi

    def initial_guess(self, R_target, min_loops=1):
        """Curvature guess (module docstring, step 1).  Returns (basis, C, loops)."""
        theta = _lie.log(R_target)
        ang = float(np.linalg.norm(theta))
        nj = self.nj
        if ang < 1e-12:
            basis = LoopBasis(1, self.free_end)
            return basis, np.zeros((basis.size, nj)), []
        u = theta / ang
        F = self.curvature_at_start()
        pairs = [(a, b) for a in range(nj) for b in range(a + 1, nj)]
        Fp = np.array([F[a, b] for a, b in pairs])  # (P, 3)
        nm = lambda j: self.names[self.idx[j]]

        def capacity(p, k):
            """|rotation about u| of k loops of pair p at the largest allowed ellipse."""
            a, b = pairs[p]
            _, _, ax, ay = self._loop_geometry(a, b, k)
            return k * math.pi * ax * ay * abs(float(Fp[p] @ u))

        cap1 = np.array([capacity(p, 1) for p in range(len(pairs))])
        if not np.any(cap1 > 1e-12 * max(ang, 1.0)):
            raise PlanningError(
                'the curvature of the allowed joints has no component about the target axis at '
                'the start shape: closed loops there cannot turn the base about it; '
                'choose another start shape, more joints or another axis'
            )
        # greedy: pairs on disjoint joints, best first, until the loops can carry the rotation
        order = [int(p) for p in np.argsort(-cap1, kind='stable')]
        chosen, used = [], set()
        k_best, tot_best = 1, 0.0
        found = False
        for p in order:
            a, b = pairs[p]
            if a in used or b in used or cap1[p] <= 1e-9 * cap1.max():
                continue
            chosen.append(p)
            used.update((a, b))
            for k in range(min_loops, MAX_LOOPS + 1):
                tot = sum(capacity(q, k) for q in chosen)
                if tot > tot_best:
                    k_best, tot_best = k, tot
                if tot >= 1.3 * ang:
                    k_best, tot_best, found = k, tot, True
                    break
            if found:
                break
        if not found:
            p0 = chosen[0]
            a, b = pairs[p0]
            x, y, _, _ = self._loop_geometry(a, b, 1)
            pos_x = min(self.room_up[x], self.room_dn[x])
            pos_y = 0.5 * max(self.room_up[y], self.room_dn[y])
            per_loop = math.pi * pos_x * pos_y * abs(float(Fp[p0] @ u))
            share = ang * cap1[p0] / max(sum(cap1[q] for q in chosen), 1e-300)
            n_loops = int(math.ceil(1.3 * share / max(per_loop, 1e-300)))
            t_need = self._time_needed(chosen, pairs, Fp, u, 1.3 * ang)
            if n_loops > 10**6:
                raise PlanningError(
                    f'{math.degrees(ang):.1f} deg: the curvature about the target axis is too small at the start shape '
                    f'(one loop of ({nm(a)}, {nm(b)}) at the position limits turns the base by only '
                    f'{math.degrees(per_loop):.2g} deg); choose another start shape (e.g. away from a straight arm) or axis'
                )
            raise PlanningError(
                f'{math.degrees(ang):.1f} deg needs {n_loops} loop(s) of ({nm(a)}, {nm(b)}) at the position limits '
                f'(with {len(chosen)} joint pair(s) looping together), does not fit in {self.T:.3g} s at the '
                f'velocity limit (needs about {t_need:.3g} s; at most {math.degrees(tot_best):.1f} deg fit)'
            )
        k = k_best
        # signed area multipliers: theta ~= sum_p w_p * (-F_p k pi ax ay), |w_p| = amplitude ratio^2
        geo = [self._loop_geometry(*pairs[p], k) for p in chosen]
        V = np.array([-Fp[p] * k * math.pi * g[2] * g[3] for p, g in zip(chosen, geo)])  # (m, 3)
        w, *_ = np.linalg.lstsq(V.T, theta, rcond=None)
        res = float(np.linalg.norm(V.T @ w - theta))
        if res > 0.3 * ang:
            # add the pairs best aligned with what is missing (3-axis targets)
            r = theta - V.T @ w
            rn = r / np.linalg.norm(r)
            extra = [
                int(p)
                for p in np.argsort(
                    -np.abs(Fp @ rn) * cap1 / np.maximum(np.abs(Fp @ u), 1e-300), kind='stable'
                )
                if int(p) not in chosen
            ][:3]
            chosen += extra
            geo += [self._loop_geometry(*pairs[p], k) for p in extra]
            V = np.array([-Fp[p] * k * math.pi * g[2] * g[3] for p, g in zip(chosen, geo)])
            w, *_ = np.linalg.lstsq(V.T, theta, rcond=None)
        basis = LoopBasis(min(k + 1, MAX_LOOPS + 1), self.free_end)
        C = np.zeros((basis.size, nj))
        loops = []
        for p, (x, y, ax, ay), wp in zip(chosen, geo, w):
            a, b = pairs[p]
            ratio = min(math.sqrt(abs(wp)), 1.0)
            if ratio < 1e-9:
                continue
            beta_sign = 1.0 if self.room_up[y] >= self.room_dn[y] else -1.0
            want_xy = float(np.sign(wp)) * (1.0 if x == a else -1.0)  # area sign in (x, y)
            C[2 * (k - 1), x] += want_xy * beta_sign * ax * ratio
            C[2 * (k - 1) + 1, y] += beta_sign * ay * ratio
            area = float(np.sign(wp)) * math.pi * ax * ay * ratio * ratio
            loops.append(
                LoopSpec(
                    joints=(nm(a), nm(b)),
                    loops=k,
                    area=area,
                    curvature=tuple(float(v) for v in Fp[p]),
                )
            )
        return basis, C, loops

    # ------------------------------------------------------------------ refinement
    def _bounds(self, basis):
        K = basis.K
        Ns = max(48, 24 * K)
        s = (np.arange(Ns + 1)) / Ns
        Bs = basis.eval(s, 0)
        d = self.d_fixed if self.d_fixed is not None else np.zeros(self.nj)
        base_p = self.q0[self.idx][None, :] + s[:, None] * d[None, :]
        shrink = 0.01 * self.scale
        pos = _Bounds(Bs, base_p, self.lo_eff + shrink, self.hi_eff - shrink, 1.0 / self.scale**2)
        u = (np.arange(Ns) + 0.5) / Ns
        sv, dsv, _ = warp(u)
        dsv = dsv / self.T
        Bv = basis.eval(sv, 1) * dsv[:, None]
        base_v = dsv[:, None] * d[None, :]
        vs = np.where(np.isfinite(self.v_int), self.v_int, 1.0)
        vel = _Bounds(Bv, base_v, -self.v_int, self.v_int, 1.0 / vs**2)
        return [pos, vel]

    def solve_retrying(self, R_target, tol, max_iter, retries=2):
        """solve(); if the refinement stalls, retry with more (smaller) loops."""
        min_loops, last = 1, None
        for _ in range(retries + 1):
            try:
                return self.solve(R_target, tol, max_iter, min_loops=min_loops)
            except _NoConvergence as exc:
                last = exc
                min_loops = exc.loops + 1
                if min_loops > MAX_LOOPS:
                    break
        raise PlanningError(str(last))

    def solve(self, R_target, tol, max_iter, warm=None, loops=None, reg_steps=4, min_loops=1):
        """SQP on the path coefficients: e(C) = log(R_target^T H(C)) = 0 (hard), soft objective
        phi(C) = reg * sum_bj (k_b C_bj / scale_j)^2 + rho * (limit violations)^2.

        Phase 1: Newton steps on e with the phi-metric minimum-norm correction, plus the
        null-space descent of the limit penalty (only while a sampled limit is violated).
        Phase 2: ``reg_steps`` null-space steps on phi (shorter, slower paths), each followed
        by Newton corrections.  Deterministic."""
        if warm is None:
            R_guess = R_target
            if self.L is not None or (self.d_fixed is not None and np.any(self.d_fixed)):
                # the straight path to the final shape and the drift of the frozen shape (rigid body tumbling, paper: Euler's equations as the
                # L^S = 0 limit) over T; the loops must supply the rest
                b0 = LoopBasis(1, self.free_end)
                R_drift = self.end_rotation(
                    ShapePath(self.q0, self.idx, b0, np.zeros((b0.size, self.nj)), self.d_fixed)
                )
                R_guess = R_drift.T @ R_target
            basis, C, loops = self.initial_guess(R_guess, min_loops)
        else:
            basis, C = warm.basis, warm.C.copy()
        nb, nj = basis.size, self.nj
        Wd = (np.maximum(basis.freq, 0.5)[:, None] / self.scale[None, :]) ** 2  # (nb, nj)
        reg = 1.0
        bounds = self._bounds(basis)
        rho = 1e4
        mk = lambda C_: ShapePath(self.q0, self.idx, basis, C_, self.d_fixed)
        N_j = self._n_jac(basis.K)

        def residual(C_):
            p = mk(C_)
            return p, _lie.log(R_target.T @ self.end_rotation(p))

        def soft(C_, with_bounds=True):
            """phi, its gradient (nb, nj) and its Gauss-Newton Hessian as per-joint (nj, nb, nb)
            blocks (the limits act joint by joint, so the Hessian is block diagonal)."""
            g = reg * (Wd * C_)
            Hb = np.zeros((nj, nb, nb))
            Hb[:, np.arange(nb), np.arange(nb)] = (reg * Wd).T
            val = 0.5 * reg * float(np.sum(Wd * C_ * C_))
            viol_any = False
            if with_bounds:
                for bd in bounds:
                    viol = bd.violation(C_)
                    if not viol.any():
                        continue
                    viol_any = True
                    val += 0.5 * rho * float(np.sum(viol * viol * bd.w[None, :]))
                    g = g + rho * bd.Mat.T @ (viol * bd.w[None, :])
                    act = viol != 0.0
                    for j in range(nj):
                        if act[:, j].any():
                            Mj = bd.Mat[act[:, j]]
                            Hb[j] += rho * bd.w[j] * (Mj.T @ Mj)
            return val, g, Hb, viol_any

        def hsolve(Hb, X):
            """Solve H Y = X for X (nb, nj, m) with the block-diagonal H."""
            return np.einsum('jbc,cjm->bjm', np.linalg.inv(Hb), X)

        def steps(C_, e_):
            _, Jh = holonomy_jacobian(self.model, mk(C_), N_j)
            Je = np.einsum('ak,kbj->abj', _lie.right_jacobian_inv(e_), Jh)  # (3, nb, nj)
            val, g, Hb, viol_any = soft(C_)
            Hinv_Jt = hsolve(Hb, np.moveaxis(Je, 0, -1))  # (nb, nj, 3)
            Hinv_g = hsolve(Hb, g[:, :, None])[:, :, 0]
            Jf = Je.reshape(3, nb * nj)
            Zf = Hinv_Jt.reshape(nb * nj, 3)
            S = Jf @ Zf
            S = S + 1e-13 * np.trace(S) * np.eye(3)
            dx_e = -Zf @ np.linalg.solve(S, e_)
            dx_n = -(Hinv_g.ravel() - Zf @ np.linalg.solve(S, Jf @ Hinv_g.ravel()))
            return dx_e.reshape(nb, nj), dx_n.reshape(nb, nj), viol_any

        path, e = residual(C)
        iters = 0

        def infeasibility(C_):
            return math.sqrt(
                sum(float(np.sum(bd.violation(C_) ** 2 * bd.w[None, :])) for bd in bounds)
            )

        def newton(C_, path_, e_, n_max, use_null):
            """Newton on e = 0 (+ null-space steps out of limit violations); merit |e| + P,
            P = weighted distance of the sampled path from the limits."""
            nonlocal iters
            for _ in range(n_max):
                err = float(np.linalg.norm(e_))
                P0 = infeasibility(C_) if use_null else 0.0
                if err < tol and P0 == 0.0:
                    break
                iters += 1
                dx_e, dx_n, viol_any = steps(C_, e_)
                if not (use_null and viol_any):
                    dx_n = np.zeros_like(dx_n)
                cn = max(np.linalg.norm(C_), 0.2 * float(np.mean(self.scale)))
                lam = min(1.0, 0.5 * cn / max(np.linalg.norm(dx_e), 1e-300))
                gam = min(1.0, 0.1 * cn / max(np.linalg.norm(dx_n), 1e-300))
                M0 = err + 0.1 * P0
                for _ in range(10):
                    C_new = C_ + lam * dx_e + gam * dx_n
                    p_new, e_new = residual(C_new)
                    en = float(np.linalg.norm(e_new))
                    Pn = infeasibility(C_new) if use_null else 0.0
                    if en + 0.1 * Pn < M0 - 1e-4 * lam * err or (
                        en < tol and Pn <= P0 and err < tol
                    ):
                        break
                    if _DEBUG:
                        print(
                            f'    backtrack: |e| {err:.3e} -> {en:.3e}, P {P0:.3e} -> {Pn:.3e} at lam={lam:.3g} gam={gam:.3g}'
                        )
                    lam *= 0.5
                    gam *= 0.5
                else:
                    # no progress: fine if e is already solved (limits are re-checked on a dense grid)
                    return C_, path_, e_, err < 1e-5
                C_, path_, e_ = C_new, p_new, e_new
                if _DEBUG:
                    print(f'  newton: |e|={en:.3e} P={Pn:.3e} lam={lam:.3g} gam={gam:.3g}')
            return C_, path_, e_, True

        C, path, e, ok = newton(C, path, e, max_iter, use_null=True)
        if ok and float(np.linalg.norm(e)) < 1e-6:
            for _ in range(reg_steps):
                val0, _, _, _ = soft(C)
                iters += 1
                dx_e, dx_n, _ = steps(C, e)
                cap = 0.2 * max(np.linalg.norm(C), 1e-3)
                lam = min(1.0, cap / max(np.linalg.norm(dx_n), 1e-300))
                C_try, path_try, e_try = C + lam * dx_n + dx_e, None, None
                path_try, e_try = residual(C_try)
                C_try, path_try, e_try, ok2 = newton(C_try, path_try, e_try, 6, use_null=True)
                val1, _, _, _ = soft(C_try)
                if _DEBUG:
                    print(
                        f'  reg step: phi {val0:.4g} -> {val1:.4g}, |e|={np.linalg.norm(e_try):.2e}'
                    )
                if ok2 and float(np.linalg.norm(e_try)) < tol and val1 < val0 * (1 - 1e-3):
                    C, path, e = C_try, path_try, e_try
                    if val1 > val0 * 0.98:
                        break
                else:
                    break
        err = float(np.linalg.norm(e))
        if err > 1e-5:
            raise _NoConvergence(
                max((lp.loops for lp in loops), default=1),
                f'refinement did not converge (remaining error {math.degrees(err):.3g} deg '
                f'after {iters} iterations); try a longer duration or more joints',
            )
        return path, loops, iters, err

    # ------------------------------------------------------------------ verification
    def verify(self, path):
        """Dense check of position and velocity limits; returns (peak speed ratio, closure)."""
        M = max(2000, 200 * path.basis.K)
        t = np.linspace(0.0, self.T, M + 1)
        Q, V, _ = path.in_time(t, self.T)
        qa = Q[:, self.idx]
        va = V[:, self.idx]
        tol = 1e-9
        over = np.max(qa - self.hi_eff[None, :], axis=0)
        under = np.max(self.lo_eff[None, :] - qa, axis=0)
        bad = [
            f'{self.names[self.idx[j]]} reaches {qa[:, j].max() if over[j] > 0 else qa[:, j].min():.4g}'
            for j in range(self.nj)
            if over[j] > tol or under[j] > tol
        ]
        if bad:
            raise PlanningError(
                'no plan inside the position limits (with margin) found: '
                + '; '.join(bad)
                + '; try a longer duration, other joints or a smaller rotation'
            )
        ratio_j = np.max(np.abs(va), axis=0) / self.vlim
        badv = [
            f'{self.names[self.idx[j]]} at {100 * ratio_j[j]:.0f} % of its velocity limit'
            for j in range(self.nj)
            if np.max(np.abs(va[:, j])) > self.v_check[j] + tol
        ]
        if badv:
            raise PlanningError(
                'no plan inside the velocity limits found: '
                + '; '.join(badv)
                + f'; does not fit in {self.T:.3g} s, try a longer duration'
            )
        qend = path.allowed(np.array([1.0]), 0)[0]
        qaim = self.q0[self.idx] + (self.d_fixed if self.d_fixed is not None else 0.0)
        closure = 0.0 if self.free_end else float(np.max(np.abs(qend - qaim)))
        ratio = float(np.max(np.where(np.isfinite(ratio_j), ratio_j, 0.0))) if self.nj else 0.0
        return ratio, closure
