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
   **All-joint guess** (:meth:`_Problem.bilinear_guess`, tried first with >= 3 joints): one
   loop ``alpha sin + beta (1 - cos)`` of every joint at once turns the base by
   ``theta_i ~= -k pi alpha^T F^(i) beta``; the smallest such loop in units of each joint's
   scale (position room, speed limit, and the servo headroom: effort limit minus friction
   over the damping and the free-floating joint inertia, so weak joints get small scales) is
   a small bilinear problem (:func:`_min_norm_bilinear`).  With more than ``SUBSET`` joints
   the refinement runs on the ``SUBSET`` joints that carry most of that rotation (G1: 8 of
   29).  Where the curvature at the start shape is weak about the target axis (a straight
   arm), :meth:`_Problem.bent_guess` lets the loops ride on an excursion of one joint.
2. **Refinement.**  Sequential quadratic programming on the coefficients of
   :class:`~gauge_ros.planning.path.ShapePath`: the holonomy error ``e = log(R_target^T H)`` is
   an equality constraint (driven to ~1e-12 rad, Newton steps with the exact derivative of the
   discrete holonomy, :func:`~gauge_ros.planning.holonomy.holonomy_jacobian`), and among the
   exact solutions the planner decreases ``sum (k_b c_bj / scale_j)^2`` (short paths, low
   speed) plus penalties that keep sampled positions, velocities and a servo-torque proxy
   (``|M_red[j, j] qddot_j| + |b_j qdot_j| <= effort margin - friction``) inside the limits.
   Everything is deterministic (no random starts).
3. **Report.**  The final trajectory is integrated with the gauge core's high-order scheme
   (:func:`~gauge_ros.planning.holonomy.predict`); that prediction and its error are reported.
   If it disagrees with the internal integrator the target is corrected and re-solved (defect
   correction) so that the *reported* error is small.  Limits are checked on a dense grid; a
   violating plan is never returned.
4. **Duration search** (:class:`_DurationSearch`): at each design duration the guesses are
   tried in a fixed order (:meth:`_DurationSearch.attempts`); a path that the exact effort
   check (:mod:`gauge_ros.planning.feasibility`) finds over a limit is re-planned up to
   ``EFFORT_RETRIES`` times with smaller loops on the joints that bind, so the others take
   over; the first path that fits at the requested duration is returned.
5. **Re-timing** (:meth:`_DurationSearch.retime`): the design durations are searched in
   two groups, T and those below it first (slower at T, so less effort), then those above.
   In a group where no path fits on the minimum-jerk clock (peak rate 1.875 times the mean),
   the paths found are run on :data:`RETIME_CLOCKS` (constant rate between short ramps,
   :class:`~gauge_ros.planning.path.PlateauClock`; zero momentum only, where the holonomy is
   the path's alone).  A path held back by its speed (a velocity limit, or URDF damping
   against a weak servo) then fits in up to 1.7x less time; the first that fits at the
   requested duration is returned.  Where none does, step 4 runs again on the group's
   designs on :data:`REPLAN_CLOCK`: the guesses' loop amplitudes are sized by its peak rate
   and acceleration (:func:`~gauge_ros.planning.path.clock_peaks`) and the refinement
   samples its speed and servo-torque penalties on it.  Every design and clock is tried
   before a refusal, so whether a request plans does not depend on the order.  A refusal
   states the shortest duration over all clocks and names the clock.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, NoReturn

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gauge_ros.errors import BadInputError, PlanningError, UnknownJointError
from gauge_ros.gauge import so3
from gauge_ros.planning.feasibility import (
    EFFORT_MARGIN,
    DynamicLimits,
    DynamicProfile,
    acceleration_limits,
)
from gauge_ros.planning.holonomy import (
    ShapeModel,
    attitude_in_time,
    base_rotations,
    connections,
    holonomy_jacobian,
    holonomy_sigma,
    predict,
)
from gauge_ros.planning.path import (
    TWO_PI,
    WARP_PEAK_RATE,
    Clock,
    LoopBasis,
    PlateauClock,
    ShapePath,
    clock_peaks,
    warp,
)
from gauge_ros.trajectory import JointTrajectory

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: position margin: min(POSITION_MARGIN rad (or m), 5 % of the joint range)
POSITION_MARGIN = 0.05
_VEL_INTERNAL = 0.90
#: joint scale used when a joint has no finite limit
_UNBOUNDED_SCALE = math.pi
MAX_LOOPS = 12
#: the all-joint guess stops raising the number of loops k after this many k in a row that
#: rank worse than the k before (past the joints' peak scale sqrt(k) * min(room, speed or
#: acceleration amplitude at k), larger k only needs larger loops)
K_STOP = 2
#: the all-joint guess refines on at most this many joints (those that carry most of the
#: rotation); the pair guess on every joint follows if that fails
SUBSET = 8
#: retries of the all-joint guess with smaller loops on the joints that bind an effort limit
EFFORT_RETRIES = 2
#: clocks a path found over a limit is re-timed on (:meth:`_DurationSearch.retime`), in order
RETIME_CLOCKS = (PlateauClock(0.25), PlateauClock(0.15), PlateauClock(0.1))
#: the clock of the second search (paths refined for it), where nothing else fits (None: no
#: second search)
REPLAN_CLOCK: Clock | None = PlateauClock(0.15)
#: paths re-timed: those whose minimum-jerk duration is at most this times the request
_RETIME_REACH = 2.5
_DEBUG = bool(os.environ.get('GAUGE_ROS_PLAN_DEBUG'))


def _as_rotation(target: ArrayLike) -> FloatArray:
    """3x3 rotation matrix from a 3x3 matrix or a (w, x, y, z) quaternion (normalised)."""
    arr = np.asarray(target, dtype=float)
    if arr.shape == (3, 3):
        if not np.all(np.isfinite(arr)):
            raise BadInputError('target rotation: NaN or infinite entry')
        U, _, Vt = np.linalg.svd(arr)
        R: FloatArray = U @ Vt
        if np.linalg.det(R) < 0 or np.linalg.norm(R - arr) > 1e-3:
            raise BadInputError('target rotation: not a rotation matrix')
        return R
    if arr.shape == (4,):
        if not np.all(np.isfinite(arr)):
            raise BadInputError('target rotation: quaternion has NaN or infinite components')
        nrm = float(np.linalg.norm(arr))
        if nrm < 1e-6:
            raise BadInputError('target rotation: zero quaternion')
        return np.asarray(so3.matrix_from_quat(arr / nrm), dtype=float)
    raise BadInputError(
        f'target rotation: expected a 3x3 matrix or a (w,x,y,z) quaternion, got shape {arr.shape}'
    )


@dataclass
class LoopSpec:
    """A loop of the curvature guess: pair of joints, how many loops, signed area each."""

    joints: tuple[str, str]
    loops: int
    area: float  # signed area per loop in (q_a, q_b), rad^2 (CCW > 0)
    curvature: tuple[float, ...]  # F_ab at the start shape (3,)
    achieved_area: float = float('nan')  # signed area enclosed by the final plan (all loops)

    def describe(self) -> str:
        a, b = self.joints
        return (
            f'{self.loops} loop(s) in ({a}, {b}), area {self.area:+.4g} rad^2 each '
            f'(final path {self.achieved_area:+.4g} rad^2 total), '
            f'|F| = {np.linalg.norm(self.curvature):.3g}'
        )


@dataclass
class AttitudePlan:
    """Result of :func:`plan_attitude`."""

    trajectory: JointTrajectory  # all model joints
    target_rotation: FloatArray  # 3x3
    predicted_rotation: FloatArray  # 3x3, gauge core along the trajectory
    predicted_error: float  # rad
    planning_time: float  # s
    moved_joints: list[str]
    loops: list[LoopSpec] = field(default_factory=list)
    iterations: int = 0
    integrator: str = ''
    internal_error: float = float('nan')
    peak_velocity_ratio: float = 0.0  # max |qdot| / velocity limit over moved joints
    loop_closure: float = 0.0  # max |q(T) - q(0)| (return to start) or |q(T) - q_final|
    path: ShapePath | None = None
    duration: float = 0.0
    peak_acceleration_ratio: float = 0.0  # max |qddot| / acceleration limit (0: no limit)
    peak_effort_ratio: float = 0.0  # max servo torque / URDF effort limit over moved joints
    peak_effort: float = 0.0  # N m (N): the servo torque of that peak
    peak_effort_joint: str = ''
    effort_integral: float = 0.0  # int |tau|^2 dt of the servo torques, N^2 m^2 s
    shortest_duration: float = 0.0  # s: this path meets every limit at any duration >= this
    design_duration: float = 0.0  # s: the duration the path was refined at (time scaling)
    limiting: str = ''  # the limit that fixes shortest_duration

    @property
    def predicted_quaternion(self) -> FloatArray:
        return np.asarray(so3.quat_from_matrix(self.predicted_rotation), dtype=float)

    @property
    def predicted_error_deg(self) -> float:
        return math.degrees(self.predicted_error)

    def to_dict(self) -> dict[str, Any]:
        """plan.json layout."""
        d = self.trajectory.to_dict()
        d['predicted_rotation_wxyz'] = [float(x) for x in self.predicted_quaternion]
        d['predicted_error_deg'] = float(self.predicted_error_deg)
        d['planning_time_s'] = float(self.planning_time)
        d['duration_s'] = float(self.duration)
        d['peak_velocity_ratio'] = float(self.peak_velocity_ratio)
        d['peak_acceleration_ratio'] = float(self.peak_acceleration_ratio)
        d['peak_effort_ratio'] = float(self.peak_effort_ratio)
        d['peak_effort_joint'] = self.peak_effort_joint
        d['effort_integral'] = float(self.effort_integral)
        d['shortest_duration_s'] = float(self.shortest_duration)
        d['clock'] = self.clock
        return d

    @property
    def clock(self) -> str:
        """The clock the path runs on: ``minimum jerk``, or ``plateau (ramp r)`` where the
        planner re-timed the path or refined it for that clock (module docstring, step 5)."""
        return self.path.clock_name if self.path is not None else 'minimum jerk'

    def summary(self) -> str:
        lines = [f'moved joints: {", ".join(self.moved_joints)}']
        lines += ['  ' + lp.describe() for lp in self.loops]
        rv = so3.log(self.predicted_rotation)
        lines.append(
            f'predicted rotation (wxyz): {np.array2string(self.predicted_quaternion, precision=6)} '
            f'= {math.degrees(np.linalg.norm(rv)):.4f} deg about '
            f'{np.array2string(rv / max(float(np.linalg.norm(rv)), 1e-300), precision=4)}'
        )
        lines.append(f'predicted error: {self.predicted_error_deg:.3g} deg ({self.integrator})')
        lines.append(
            f'peak joint velocity: {100 * self.peak_velocity_ratio:.1f} % of the limit, '
            f'loop closure {self.loop_closure:.1e}'
        )
        if self.peak_effort_joint:
            lines.append(
                f'peak effort: {100 * self.peak_effort_ratio:.1f} % of the limit '
                f'({self.peak_effort_joint}, {self.peak_effort:.3g} N m incl. damping, friction); '
                f'int tau^2 dt = {self.effort_integral:.4g} N^2 m^2 s'
            )
        if self.peak_acceleration_ratio > 0:
            lines.append(
                f'peak acceleration: {100 * self.peak_acceleration_ratio:.1f} % of the limit'
            )
        if self.shortest_duration > 0 and math.isfinite(self.shortest_duration):
            scaled = (
                f'; refined at {self.design_duration:.3g} s and time-scaled'
                if abs(self.design_duration - self.duration) > 1e-12
                else ''
            )
            lines.append(
                f'shortest duration of this path: {self.shortest_duration:.3g} s '
                f'(limit: {self.limiting}){scaled}; clock: {self.clock}'
            )
        lines.append(f'planning time: {self.planning_time:.3f} s ({self.iterations} iterations)')
        return '\n'.join(lines)


class _NoConvergence(PlanningError):
    def __init__(self, loops: int, msg: str) -> None:
        super().__init__(msg)
        self.loops = loops


class _Solution(NamedTuple):
    """What one refinement gives: the path, the loops of its guess, the Newton/regulariser
    iterations spent and the remaining internal holonomy error |e| (rad)."""

    path: ShapePath
    loops: list[LoopSpec]
    iterations: int
    error: float


class _Bounds:
    """Linear bounds lo <= base + Mat @ C[:, j] <= hi on sample points (positions, speeds or
    the servo-torque proxy).  ``Mat`` is (N, nb), shared by the joints, or (N, nb, nj), one
    matrix per joint."""

    def __init__(
        self, Mat: FloatArray, base: FloatArray, lo: FloatArray, hi: FloatArray, weight: FloatArray
    ) -> None:
        self.Mat, self.base, self.lo, self.hi, self.w = Mat, base, lo, hi, weight

    def violation(self, C: FloatArray) -> FloatArray:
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


ShapeSpec = ArrayLike | Mapping[str, float] | None


@dataclass
class _PairTable:
    """The curvature guess's view of the request: the moved-joint pairs (a < b), their
    curvature F_ab at the start shape (P, 3), the target rotation vector ``theta`` with angle
    ``ang`` and axis ``u``, and ``cap1``: what one loop of each pair turns about ``u`` at most."""

    pairs: list[tuple[int, int]]
    F: FloatArray
    theta: FloatArray
    ang: float
    u: FloatArray
    cap1: FloatArray


def plan_attitude(
    model: ShapeModel,
    target: ArrayLike,
    duration: float,
    start: ShapeSpec = None,
    joints: Sequence[str] | None = None,
    final: ShapeSpec = None,
    return_to_start: bool = True,
    angular_momentum: ArrayLike | None = None,
    position_margin: float = POSITION_MARGIN,
    tolerance: float = 1e-9,
    rate_hz: float = 50.0,
    max_iterations: int = 40,
    trajectory_times: ArrayLike | None = None,
    acceleration_limit: ArrayLike | None = None,
    effort_margin: float = EFFORT_MARGIN,
) -> AttitudePlan:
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
    acceleration_limit : joint acceleration limit(s), one number or (n,) (default none).
    effort_margin : the servo torque a plan needs (free-floating inverse dynamics + URDF damping
        and friction) stays at or below this share of the URDF effort limit (default 0.9).
    Raises :class:`BadInputError` / :class:`UnknownJointError` for malformed requests and
    :class:`PlanningError` for requests that cannot be met within the limits.
    """
    t_start = time.perf_counter()
    names = list(model.joint_names)
    n = len(names)
    req = read_request(model, target, duration, start, joints, final, return_to_start)
    R_target, T, q0, idx, d_fixed, free_end = req
    lower = np.asarray(model.lower, dtype=float).reshape(n)
    upper = np.asarray(model.upper, dtype=float).reshape(n)
    vlim = np.asarray(model.velocity_limit, dtype=float).reshape(n)
    L = _angular_momentum(angular_momentum)
    limits = DynamicLimits(
        model, names, idx, vlim, acceleration_limits(acceleration_limit, n), effort_margin
    )

    acc_cap = limits.acceleration_capability(q0)
    servo = limits.servo_model(q0)

    def problem(
        T_design: float,
        sel: IntArray | None = None,
        tighten: FloatArray | None = None,
        clock: Clock | None = None,
    ) -> _Problem:
        """The request at design duration T_design, on the moved joints ``idx[sel]``, its
        paths on ``clock`` (None: minimum jerk)."""
        s = np.arange(len(idx)) if sel is None else sel
        return _Problem(
            model, names, idx[s], q0, T_design, lower, upper, vlim, position_margin,
            None if d_fixed is None else d_fixed[s], free_end, L, acc_cap[s],
            (servo[0][s], servo[1][s], servo[2][s]), tighten, clock,
        )  # fmt: skip

    found = _DurationSearch(problem, limits, T, L, R_target, tolerance, max_iterations).run()
    sol, prof, prob = found.solution, found.profile, found.problem
    closure = prob.verify(sol.path)  # positions; raises PlanningError if a limit is violated
    for lp in sol.loops:
        lp.achieved_area = prob.enclosed_area(sol.path, lp.joints)
    return AttitudePlan(
        trajectory=_make_trajectory(names, sol.path, T, rate_hz, trajectory_times),
        target_rotation=R_target,
        predicted_rotation=found.R_pred,
        predicted_error=found.error,
        planning_time=time.perf_counter() - t_start,
        moved_joints=[names[i] for i in prob.idx],
        loops=sol.loops,
        iterations=found.iterations,
        integrator=found.integrator,
        internal_error=sol.error,
        peak_velocity_ratio=prof.peak_velocity_ratio,
        loop_closure=closure,
        path=sol.path,
        duration=T,
        peak_acceleration_ratio=prof.peak_acceleration_ratio,
        peak_effort_ratio=prof.peak_effort_ratio,
        peak_effort=prof.peak_effort,
        peak_effort_joint=prof.peak_effort_joint,
        effort_integral=prof.effort_integral,
        shortest_duration=prof.shortest_duration,
        design_duration=prob.T,
        limiting=prof.limiting,
    )


class Request(NamedTuple):
    """A plan request as the planner reads it (:func:`read_request`)."""

    R_target: FloatArray  # the target rotation (base frame at the start)
    T: float  # the duration (s)
    q0: FloatArray  # the start shape
    idx: IntArray  # the moved joints (model indices)
    d_fixed: FloatArray | None  # a given final shape's offset from the start, or None
    free_end: bool  # the final shape is free (return_to_start false, no final)


def read_request(
    model: Any,
    target: ArrayLike,
    duration: Any,
    start: Any = None,
    joints: Sequence[str] | None = None,
    final: Any = None,
    return_to_start: bool = True,
) -> Request:
    """The request of :func:`plan_attitude` checked and read (its one-line errors: a bad
    rotation, duration, start or final shape, unknown or fixed joints)."""
    names = list(model.joint_names)
    n = len(names)
    R_target = _as_rotation(target)
    T = _duration(duration)
    lower = np.asarray(model.lower, dtype=float).reshape(n)
    upper = np.asarray(model.upper, dtype=float).reshape(n)
    q0 = _shape_vector(model, start, 'start')
    _check_inside(names, q0, lower, upper, 'start')
    idx = _moving_joints(names, lower, upper, joints, return_to_start)
    d_fixed, free_end = _end_shape(model, names, idx, q0, lower, upper, final, return_to_start)
    return Request(R_target, T, q0, idx, d_fixed, free_end)


#: design durations the search falls back to (s): 1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8 x 10^k.
#: Fixed values (not relative to the request), so a path refined at one of them for a request
#: T is refined identically for every longer request: the planner is monotone in T.
_LADDER = tuple(
    round(m * 10.0**e, 10) for e in range(-1, 3) for m in (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8)
)


@dataclass
class _Tried:
    """What the duration search has found on one clock so far (:meth:`_DurationSearch.
    _at_design`): the shortest-duration refusal candidates (on the ladder, any), every path
    found with its profile at its design duration, and the first refusal of each guess."""

    best: tuple[float, DynamicProfile, float, Any] | None = None
    best_any: tuple[float, DynamicProfile, float, Any] | None = None
    paths: list[tuple[_Solution, FloatArray, str, float, _Problem, DynamicProfile]] = field(
        default_factory=list
    )
    errors: dict[str, PlanningError] = field(default_factory=dict)


class _Found(NamedTuple):
    solution: _Solution
    profile: DynamicProfile
    problem: _Problem
    R_pred: FloatArray
    integrator: str
    error: float
    iterations: int


class _DurationSearch:
    """Module docstring, step 4: refine at the requested duration T; if that fails (no
    convergence, or a dynamic limit at T), refine at the design durations of ``_LADDER`` below
    T (down to T/2) and then above it (up to 2T), and time-scale the first path that meets
    every limit at T (:mod:`gauge_ros.planning.feasibility`; exact at L = 0 only, so with
    angular momentum only T itself is tried).  Refusals name the limit and the shortest
    duration at which a path found fits."""

    def __init__(
        self,
        problem: Any,
        limits: DynamicLimits,
        T: float,
        L: FloatArray | None,
        R_target: FloatArray,
        tol: float,
        max_iter: int,
    ) -> None:
        self.problem, self.limits, self.T, self.L = problem, limits, T, L
        self.R_target, self.tol, self.max_iter = R_target, tol, max_iter

    def designs(self) -> list[float]:
        T = self.T
        if self.L is not None:
            return [T]
        below = [d for d in reversed(_LADDER) if 0.5 * T <= d < T * (1 - 1e-9)]
        above = [d for d in _LADDER if T * (1 + 1e-9) < d <= 2.0 * T]
        return [T] + below + above

    def _rotations(self) -> Any:
        if self.L is None:
            return None
        L = self.L
        model = self.problem(self.T).model

        def rotations(t: FloatArray, Q: FloatArray, V: FloatArray) -> FloatArray:
            return base_rotations(model, t, Q, V, L)

        return rotations

    def attempts(self, prob: _Problem) -> list[tuple[IntArray | None, str]]:
        """What to try at one design duration, in order: the all-joint guess
        (:meth:`_Problem.bilinear_guess`; with more than ``SUBSET`` moved joints on the
        ``SUBSET`` joints that carry most of its rotation: the holonomy Jacobian then costs
        ``SUBSET`` columns), the pair guess on all joints (:meth:`_Problem.initial_guess`)
        and, with at most ``SUBSET`` joints, the all-joint guess on a bent shape
        (:meth:`_Problem.bent_guess`).  The all-joint guesses are for return-to-start loops
        at zero momentum with at least 3 joints."""
        plain = self.L is None and prob.d_fixed is None and not prob.free_end and prob.nj >= 3
        if not plain:
            return [(None, 'pairs')]
        if prob.nj <= SUBSET:
            return [(None, 'all'), (None, 'pairs'), (None, 'bent')]
        try:
            prob.bilinear_guess(self.R_target)
        except PlanningError:
            return [(None, 'pairs')]
        order = np.argsort(-prob.guess_weight, kind='stable')
        return [(np.sort(order[:SUBSET]), 'all'), (None, 'pairs')]

    def _attempt(
        self, prob: _Problem, guess: str, rotations: Any
    ) -> tuple[_Solution, FloatArray, str, float, DynamicProfile]:
        sol = prob.solve_retrying(self.R_target, self.tol, self.max_iter, guess=guess)
        sol, R_pred, integrator, err = prob.report(sol, self.R_target, self.tol, self.max_iter)
        prob.verify(sol.path)
        # the profile at the design duration: what follows from it (retries, the refusal's
        # duration) is then the same for every request T, to the last bit
        prof = self.limits.profile(sol.path, prob.T, self.L, rotations)
        return sol, R_pred, integrator, err, prof

    def run(self) -> _Found:
        """Steps 4 and 5 of the module docstring, in two groups of design durations: first T
        and the designs below it (their paths run slower at T, so with less effort), then
        the designs above it.  In each group: the attempts on the minimum-jerk clock, the
        re-timing of the paths they found, then (zero momentum) the attempts refined on
        :data:`REPLAN_CLOCK`.  The first plan that fits at T is returned, else the refusal
        with the shortest duration any of them found.  Every design and clock is tried
        before a refusal, so what plans does not depend on the order; the order decides
        which plan comes first (and how soon)."""
        clocks: list[Clock | None] = [None]
        if self.L is None and REPLAN_CLOCK is not None:
            clocks.append(REPLAN_CLOCK)
        tried = {id(c): _Tried() for c in clocks}
        best_retimed: tuple[float, DynamicProfile, float, Any] | None = None
        rotations = self._rotations()
        designs = self.designs()
        above = [d for d in designs if d > self.T * (1 + 1e-9)]
        for group in ([d for d in designs if d not in above], above):
            for clock in clocks:
                acc = tried[id(clock)]
                n_before = len(acc.paths)
                for Td in group:
                    found = self._at_design(Td, clock, acc, rotations)
                    if found is not None:
                        return found
                if clock is None:
                    found, retimed = self.retime(acc.paths[n_before:])
                    if found is not None:
                        return found
                    if retimed is not None and (
                        best_retimed is None or retimed[0] < best_retimed[0]
                    ):
                        best_retimed = retimed
        first = tried[id(None)]
        picks = [first.best if first.best is not None else first.best_any, best_retimed]
        picks += [tried[id(c)].best for c in clocks[1:]]
        pick = min((p for p in picks if p is not None), key=lambda p: p[0], default=None)
        errors = first.errors
        self._refuse(errors.get('pairs', errors.get('all')), pick)

    def _at_design(
        self, Td: float, clock: Clock | None, acc: _Tried, rotations: Any
    ) -> _Found | None:
        """Step 4 at the design duration ``Td`` on ``clock`` (None: minimum jerk): the guesses
        in order and the effort retries; the first path that fits at T, else None (what was
        found is added to ``acc``; ``rotations``: :meth:`_rotations`)."""
        full = self.problem(Td, None, None, clock)
        for sel, guess in self.attempts(full):
            tighten = None
            for _ in range(1 + EFFORT_RETRIES * (guess != 'pairs')):
                plain = sel is None and tighten is None
                prob = full if plain else self.problem(Td, sel, tighten, clock)
                try:
                    sol, R_pred, integrator, err, prof = self._attempt(prob, guess, rotations)
                except PlanningError as exc:
                    if _DEBUG:
                        print(f'design {Td:g} s, {guess} guess: {exc}')
                    acc.errors.setdefault(guess, exc)
                    break
                if _DEBUG:
                    print(f'design {Td:g} s, {guess}: scale {prof.scale:.3g} ({prof.limiting})')
                if prof.scale * (self.T / Td) >= 1.0 - 1e-9:  # fits at T: check there
                    same = Td == self.T  # the profile at Td is the one at T
                    prof_T = (
                        prof if same else self.limits.profile(sol.path, self.T, self.L, rotations)
                    )
                    if prof_T.feasible:
                        return _Found(sol, prof_T, prob, R_pred, integrator, err, sol.iterations)
                acc.paths.append((sol, R_pred, integrator, err, prob, prof))
                entry = (prof.shortest_duration, prof, Td, sol.path)
                if acc.best_any is None or entry[0] < acc.best_any[0]:
                    acc.best_any = entry
                if _retried_at(Td, entry[0]) and (acc.best is None or entry[0] < acc.best[0]):
                    acc.best = entry
                # effort retry: shrink the loops of the joints that bind, the others take
                # over.  r: each joint's scale at the design duration Td (the profile's), so
                # the retries at Td are the same for every request T, and a refusal's
                # duration then plans
                js = prof.joint_scale
                if js is None:
                    break
                r = np.asarray(js, dtype=float)[prob.idx]
                if not np.any(r < 1.0):
                    break
                tighten = prob.tighten * np.where(r < 1.0, np.maximum(r, 0.2), 1.0)
        return None

    def retime(
        self, paths: list[tuple[_Solution, FloatArray, str, float, _Problem, DynamicProfile]]
    ) -> tuple[_Found | None, tuple[float, DynamicProfile, float, Any] | None]:
        """Module docstring, step 5: the first of ``paths`` (in the order found) that fits at
        T on one of :data:`RETIME_CLOCKS`, as a :class:`_Found` with its prediction re-taken
        along the re-timed trajectory; else the re-timed path with the shortest duration (for
        the refusal).  Only at zero momentum, and only paths that the best clock could bring
        within reach (minimum-jerk duration <= ``_RETIME_REACH`` T).  The refusal's path is
        one whose design duration the search at its stated duration tries again
        (:func:`_retried_at`), so that duration plans."""
        if self.L is not None:
            return None, None
        best: tuple[float, DynamicProfile, float, Any] | None = None
        for sol, _, _, _, prob, prof in paths:
            if not prof.shortest_duration <= _RETIME_REACH * self.T * (1 + 1e-9):
                continue
            for clock in RETIME_CLOCKS:
                path = sol.path.with_clock(clock)
                prof_c = self.limits.profile(path, prob.T)
                t_fit = prof_c.shortest_duration
                reach = prof.shortest_duration <= _RETIME_REACH * _round_up(t_fit)
                if reach and _retried_at(prob.T, t_fit) and (best is None or t_fit < best[0]):
                    best = (t_fit, prof_c, prob.T, path)
                if prof_c.scale * (self.T / prob.T) < 1.0 - 1e-9:
                    continue
                prof_T = self.limits.profile(path, self.T)
                if not prof_T.feasible:
                    continue
                R_pred, integrator = predict(prob.model, path, self.T)
                err = float(so3.angle_between(R_pred, self.R_target))
                retimed = sol._replace(path=path)
                return _Found(retimed, prof_T, prob, R_pred, integrator, err, sol.iterations), best
        return None, best

    def _refuse(
        self,
        first_error: PlanningError | None,
        best: tuple[float, DynamicProfile, float, Any] | None,
    ) -> NoReturn:
        if best is None:
            raise first_error if first_error is not None else PlanningError('no plan found')
        t_fit, prof, _, path = best
        prof_T = self.limits.profile(path, self.T, self.L, self._rotations())  # the peaks at T
        ang = math.degrees(so3.angle_between(np.eye(3), self.R_target))
        fit = _round_up(t_fit)
        how = 'exact: the same path time-scaled' if prof.exact else 'approximate with L != 0'
        if path.clock is not warp:
            how += f', on the {path.clock_name} clock'
        raise PlanningError(
            f'{ang:.1f} deg does not fit in {self.T:.3g} s within the limits: '
            f'{prof.limiting} (peak effort {100 * prof_T.peak_effort_ratio:.0f} % of the limit '
            f'at {prof_T.peak_effort_joint or "-"}, peak speed '
            f'{100 * prof_T.peak_velocity_ratio:.0f} % of the limit); shortest duration that '
            f'fits: {fit:.2f} s ({how})'
        )


def _retried_at(T_design: float, t_fit: float) -> bool:
    """Whether a refusal may report a path refined at ``T_design`` that fits from ``t_fit``
    on: the search at the duration it states (``t_fit`` rounded up) must refine at that
    design again, so it must be on the ladder and at least half the stated duration (the
    designs go down to half the request)."""
    on_ladder = any(abs(T_design - d) < 1e-9 * d for d in _LADDER)
    return on_ladder and T_design >= 0.5 * _round_up(t_fit) * (1 - 1e-9)


def _round_up(t: float) -> float:
    """A shortest duration as a refusal states it: rounded up to 0.01 s."""
    return math.ceil(t * 100.0 - 1e-6) / 100.0


# ---------------------------------------------------------------------- request checks
def _duration(duration: Any) -> float:
    """The plan duration T in s: a finite number > 0 (anything ``float()`` takes)."""
    try:
        T = float(duration)
    except (TypeError, ValueError):
        raise BadInputError(f'duration: not a number ({duration!r})') from None
    if not math.isfinite(T) or T <= 0:
        raise BadInputError(f'duration must be > 0 s, got {duration!r}')
    return T


def _moving_joints(
    names: list[str],
    lower: FloatArray,
    upper: FloatArray,
    joints: Sequence[str] | None,
    return_to_start: bool,
) -> IntArray:
    """Indices of the joints allowed to move (default: every joint with a range)."""
    n = len(names)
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
    return idx


def _end_shape(
    model: ShapeModel,
    names: list[str],
    idx: IntArray,
    q0: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    final: ShapeSpec,
    return_to_start: bool,
) -> tuple[FloatArray | None, bool]:
    """``(d_fixed, free_end)``: the moved joints' displacement q_final - q0 (None: back to the
    start, or a free end) and whether the final shape is left free."""
    if return_to_start:
        return None, False
    if final is None:
        return None, True
    qf = _shape_vector(model, final, 'final', default=q0)
    _check_inside(names, qf, lower, upper, 'final')
    moved = set(idx.tolist())
    still = [names[i] for i in range(len(names)) if i not in moved and abs(qf[i] - q0[i]) > 1e-12]
    if still:
        raise BadInputError(f'final shape moves joint(s) {still} that are not allowed to move')
    return (qf - q0)[idx], False


def _angular_momentum(angular_momentum: ArrayLike | None) -> FloatArray | None:
    """L (3,) in the inertial frame, or None when it is zero (paper: L = R I^S (omega + Omega))."""
    L = (
        np.zeros(3)
        if angular_momentum is None
        else np.asarray(angular_momentum, dtype=float).reshape(3)
    )
    if not np.all(np.isfinite(L)):
        raise BadInputError('angular momentum: NaN or infinite')
    return L if np.any(L) else None


def _make_trajectory(
    names: list[str],
    path: ShapePath,
    T: float,
    rate_hz: float,
    times: ArrayLike | None = None,
) -> JointTrajectory:
    t = np.linspace(0.0, T, max(int(math.ceil(T * rate_hz)), 20) + 1) if times is None else times
    Q, V, Acc = path.in_time(t, T)
    if path.d is not None and not np.any(path.d) and not path.basis.linear:
        Q[-1] = Q[0]  # closed loop: identical to the last bit
    V[0] = V[-1] = 0.0
    Acc[0] = Acc[-1] = 0.0
    return JointTrajectory(names, t, Q, V, Acc)


def _shape_vector(
    model: ShapeModel, value: ShapeSpec, what: str, default: ArrayLike | None = None
) -> FloatArray:
    names = list(model.joint_names)
    n = len(names)
    if default is None:
        default = np.asarray(model.neutral(), dtype=float).reshape(n)
    if value is None:
        q = np.array(default, dtype=float)
    elif isinstance(value, Mapping):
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


def _check_inside(
    names: list[str], q: FloatArray, lower: FloatArray, upper: FloatArray, what: str
) -> None:
    bad = [
        f'{names[i]}={q[i]:.4g} not in [{lower[i]:.4g}, {upper[i]:.4g}]'
        for i in range(len(q))
        if q[i] < lower[i] - 1e-9 or q[i] > upper[i] + 1e-9
    ]
    if bad:
        raise BadInputError(f'{what} shape outside the joint limits: ' + '; '.join(bad))


def _norm(x: FloatArray) -> float:
    """|x| of a 1-D array, as ``np.linalg.norm`` computes it (sqrt of x.x), without its
    overhead (the bilinear guess takes it tens of thousands of times per plan)."""
    return math.sqrt(float(x.dot(x)))


def _top_plane_pair(Gu: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """Unit ``(x, y)`` with ``x^T Gu y = sigma``, the largest singular value of the
    antisymmetric ``Gu``, chosen independently of rounding.

    An antisymmetric matrix has its singular values in equal pairs: the top pair spans a plane
    P that ``Gu`` turns by 90 degrees, and every unit ``x`` in P with ``y = Gu^T x / sigma``
    is a top singular pair (the loop ``x sin + y (1 - cos)`` turned about q0 within P).  The
    SVD returns one of them, picked by rounding, and so from one BLAS (or one model
    evaluation) to the next the guess, and what plans, changed.  Here ``x`` is the unit
    projection onto P of the joint axis that lies most in P (ties, within 1e-9, go to the
    lowest joint index)."""
    U, sig, _ = np.linalg.svd(Gu)
    if sig[0] <= 0.0:
        return U[:, 0], U[:, 0], 0.0
    P = U[:, :2]  # P's basis (sig[1] == sig[0] up to rounding)
    w = np.einsum('ja,ja->j', P, P)  # |projection of e_j onto P|^2
    j = int(np.flatnonzero(w >= w.max() * (1.0 - 1e-9))[0])
    x = P @ P[j]
    x = x / _norm(x)
    y = Gu.T @ x / sig[0]
    return x, y, float(sig[0])


def _min_norm_bilinear(G: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """The smallest ``(a, b)`` (|a|^2 + |b|^2) with ``a^T G_i b = t_i`` (i = 0..2; G (3, m, m),
    each G_i antisymmetric): the loop ``a sin + b (1 - cos)`` of all joints at once whose
    small-loop holonomy is t.  Starts from the top singular pair of ``G . t/|t|`` (the best
    single plane for the axis; :func:`_top_plane_pair`) and iterates the minimum-norm
    Gauss-Newton step ``x <- J^+ (J x - g(x))``.  Returns (a, b, |g| / |t|)."""
    tn = _norm(t)
    m = G.shape[1]
    Gu = np.einsum('i,iab->ab', t / tn, G)
    a, b, sig = _top_plane_pair(Gu)
    if sig <= 0.0:
        return np.zeros(m), np.zeros(m), 1.0
    c = math.sqrt(tn / sig)
    a, b = c * a, c * b

    def resid(a: FloatArray, b: FloatArray) -> FloatArray:
        out: FloatArray = np.einsum('a,iab,b->i', a, G, b) - t
        return out

    g = resid(a, b)
    polish = 0  # after the minimum-norm steps stall: plain corrections x - J^+ g (quadratic)
    for it in range(50):
        gn = _norm(g)
        if gn < 1e-10 * tn or polish > 10:
            break
        J = np.concatenate([np.einsum('iab,b->ia', G, b), np.einsum('iab,a->ib', G, a)], axis=1)
        x = np.concatenate([a, b])
        JJ = J @ J.T
        JJ = JJ + 1e-12 * max(float(np.trace(JJ)), 1e-300) * np.eye(3)
        if polish or it >= 39:
            polish += 1
            x_new = x - J.T @ np.linalg.solve(JJ, g)
        else:
            x_new = J.T @ np.linalg.solve(JJ, J @ x - g)
        lam, ok = 1.0, False
        for _ in range(8):
            xt = x + lam * (x_new - x)
            gt = resid(xt[:m], xt[m:])
            if _norm(gt) < gn or _norm(gt) < 1e-10 * tn:
                a, b, g, ok = xt[:m], xt[m:], gt, True
                break
            lam *= 0.5
        if not ok:
            if polish:
                break
            polish = 1
    return a, b, _norm(g) / tn


def _acc_peak(
    k: int, peaks: tuple[float, float] = (WARP_PEAK_RATE, 10.0 / math.sqrt(3.0))
) -> float:
    """Bound on max |d^2/du^2 sin(2 pi k s(u))| for a clock s (u = t/T) with the peaks
    ``(s'_max, s''_max)`` (default: the minimum-jerk warp, 1.875 and 10/sqrt(3)):
    ``(2 pi k s'_max)^2 + 2 pi k s''_max``."""
    w = TWO_PI * k
    return (w * peaks[0]) ** 2 + w * peaks[1]


class _Problem:
    """One planning request on the moved joints ``idx``: effective limits (margins, never
    excluding the start/final shape), joint scales, the curvature guess, the refinement and
    the dense limit check."""

    def __init__(
        self,
        model: ShapeModel,
        names: list[str],
        idx: IntArray,
        q0: FloatArray,
        T: float,
        lower: FloatArray,
        upper: FloatArray,
        vlim: FloatArray,
        margin: float,
        d_fixed: FloatArray | None,
        free_end: bool,
        L: FloatArray | None,
        acc_capability: FloatArray | None = None,
        servo: tuple[FloatArray, FloatArray, FloatArray] | None = None,
        tighten: FloatArray | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.model, self.names, self.idx, self.q0, self.T = model, names, idx, q0, T
        self.clock: Clock = warp if clock is None else clock
        self.peaks = clock_peaks(self.clock)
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
        self.v_int = _VEL_INTERNAL * v
        # servo-torque proxy |I_j qddot_j + b_j qdot_j| <= room_j (feasibility.servo_model);
        # the damping alone caps the speed at room_j / b_j
        none = (np.full(nj, np.inf), np.zeros(nj), np.zeros(nj))
        self.servo = servo if servo is not None else none
        room, damp, _ = self.servo
        with np.errstate(divide='ignore', invalid='ignore'):
            v_damp = np.where(damp > 0, room / np.where(damp > 0, damp, 1.0), np.inf)
        self.v_int = np.minimum(self.v_int, _VEL_INTERNAL * v_damp)
        #: per-joint factor (<= 1) on the loop amplitudes: a retry after an effort refusal
        self.tighten = np.ones(nj) if tighten is None else np.asarray(tighten, dtype=float)
        half = 0.5 * (self.hi_eff - self.lo_eff)
        half = np.where(np.isfinite(half), half, _UNBOUNDED_SCALE)
        self.room_up = np.where(np.isfinite(self.hi_eff), self.hi_eff - q0a, _UNBOUNDED_SCALE)
        self.room_dn = np.where(np.isfinite(self.lo_eff), q0a - self.lo_eff, _UNBOUNDED_SCALE)
        # amplitude a joint may use at frequency 1 without exceeding the speed limit
        self.vel_amp = self.v_int * T / (TWO_PI * self.peaks[0])
        # amplitude a joint may use at frequency 1 within its acceleration capability (effort
        # limits through the inverse dynamics at the start shape, and acceleration limits)
        cap = np.full(nj, np.inf) if acc_capability is None else acc_capability
        self.acc_amp = cap * T * T / _acc_peak(1, self.peaks)
        self.scale = np.maximum(np.minimum(np.minimum(half, self.vel_amp), self.acc_amp), 1e-6)
        self.scale = np.maximum(self.scale * self.tighten, 1e-6)
        self.nj = nj
        #: (nj,) what each joint carries of the rotation in the last all-joint guess, and the
        #: largest loop amplitude of that guess in units of the joint scales
        self.guess_weight = np.zeros(nj)
        self.guess_fit = math.inf

    # ------------------------------------------------------------------ helpers
    def end_rotation(self, path: ShapePath) -> FloatArray:
        """The internal integrators' base rotation at the end of ``path``."""
        if self.L is None:
            return holonomy_sigma(self.model, path, self._n_res(path.basis.K))
        return attitude_in_time(self.model, path, self.T, self.L, max(200, 40 * path.basis.K))

    @staticmethod
    def _n_res(K: int) -> int:
        return max(64, 24 * K)

    @staticmethod
    def _n_jac(K: int) -> int:
        return max(40, 14 * K)

    def _joint_name(self, j: int) -> str:
        """Name of moved joint j (index into ``idx``)."""
        return self.names[self.idx[j]]

    def enclosed_area(self, path: ShapePath, pair: tuple[str, str]) -> float:
        """Signed area the path encloses in the plane of the named pair (all loops)."""
        a, b = (self.names.index(j) for j in pair)
        ia, ib = (int(np.where(self.idx == a)[0][0]), int(np.where(self.idx == b)[0][0]))
        s = (np.arange(2000) + 0.5) / 2000
        q = path.allowed(s, 0)
        qp = path.allowed(s, 1)
        return float(np.mean((q[:, ia] - self.q0[a]) * qp[:, ib]))

    # ------------------------------------------------------------------ curvature guess
    def curvature_at_start(self) -> FloatArray:
        """F_ab(q0) for all allowed pairs (DESIGN.md body convention), (nj, nj, 3)."""
        return self.curvature_at(self.q0)

    def curvature_at(self, q: FloatArray) -> FloatArray:
        """F_ab(q) for all allowed pairs (DESIGN.md body convention), (nj, nj, 3): central
        differences of A(q)."""
        model, idx = self.model, self.idx
        h = 1e-5
        Q = np.tile(q, (2 * len(idx), 1))
        for j, i in enumerate(idx):
            Q[2 * j, i] += h
            Q[2 * j + 1, i] -= h
        A_all = connections(model, np.vstack([q[None], Q]))
        A0 = A_all[0][:, idx]  # (3, nj)
        # (nj[a], 3, nj[b]) = d_a A_b
        dA = (A_all[1::2][:, :, idx] - A_all[2::2][:, :, idx]) / (2 * h)
        F = np.einsum('akb->abk', dA)  # d_a A_b as [a, b, :]
        F = F - np.einsum('abk->bak', F)
        F = F - np.cross(A0.T[:, None, :], A0.T[None, :, :])
        return F

    def _loop_geometry(
        self, a: int, b: int, k: int, tscale: float = 1.0
    ) -> tuple[int, int, float, float]:
        """Best elliptic loop of frequency k for the pair (a, b) inside the limits.

        Returns (x, y, ax, ay): joint x carries ``sin`` (needs symmetric room), joint y carries
        ``1 - cos`` (room on one side), amplitudes limited by the room, by the speed limit at
        frequency k (amplitude ~ T / k) and by the acceleration capability (amplitude ~ T^2 /
        k^2), for the duration ``tscale * T``.  One loop encloses ``pi ax ay``."""
        amp = self.loop_amplitude(k, tscale)
        best: tuple[int, int, float, float] | None = None
        for x, y in ((a, b), (b, a)):
            ax = min(min(self.room_up[x], self.room_dn[x]), amp[x])
            ay = min(0.5 * max(self.room_up[y], self.room_dn[y]), amp[y])
            if best is None or ax * ay > best[2] * best[3]:
                best = (x, y, ax, ay)
        assert best is not None
        return best

    def loop_amplitude(self, k: int, tscale: float = 1.0) -> FloatArray:
        """(nj,) the amplitude each joint may use in k loops of ``tscale * T`` on this clock:
        its speed limit (amplitude ~ T / k) and its acceleration capability (~ T^2 / k^2)."""
        out: FloatArray = np.minimum(
            self.vel_amp * tscale / k,
            self.acc_amp * tscale * tscale * _acc_peak(1, self.peaks) / _acc_peak(k, self.peaks),
        )
        return out

    def _capacity(
        self,
        pair: tuple[int, int],
        F_ab: FloatArray,
        u: FloatArray,
        k: int,
        tscale: float = 1.0,
    ) -> float:
        """|rotation about u| of k loops of ``pair`` at the largest allowed ellipse:
        ``k pi ax ay |F_ab . u|`` (small-loop holonomy -area F_ab)."""
        _, _, ax, ay = self._loop_geometry(pair[0], pair[1], k, tscale)
        return k * math.pi * ax * ay * abs(float(F_ab @ u))

    def _time_needed(self, tab: _PairTable, chosen: list[int], target: float) -> float:
        """Shortest duration for which the chosen pairs' loops carry ``target`` rad (same guess
        model as :meth:`initial_guess`: speed amplitudes scale with the duration)."""

        def carries(scale: float) -> bool:
            for k in range(1, MAX_LOOPS + 1):
                tot = 0.0
                for p in chosen:
                    tot += self._capacity(tab.pairs[p], tab.F[p], tab.u, k, scale)
                if tot >= target:
                    return True
            return False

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

    def _rotation_vector(
        self, R_target: FloatArray
    ) -> tuple[FloatArray, float, tuple[LoopBasis, FloatArray, list[LoopSpec]] | None]:
        """(theta = log R_target, |theta|, the guess that stands still when theta ~ 0)."""
        theta = np.asarray(so3.log(R_target), dtype=float)
        ang = float(np.linalg.norm(theta))
        if ang >= 1e-12:
            return theta, ang, None
        basis = LoopBasis(1, self.free_end)
        return theta, ang, (basis, np.zeros((basis.size, self.nj)), [])

    def bilinear_guess(
        self, R_target: FloatArray, min_loops: int = 1, bend: FloatArray | None = None
    ) -> tuple[LoopBasis, FloatArray, list[LoopSpec]]:
        """All-joint curvature guess: one loop ``q = q0 + alpha sin(2 pi k s) + beta (1 - cos(2
        pi k s))`` of every moved joint at once.  It encloses ``k pi (alpha_a beta_b - alpha_b
        beta_a)`` in each plane (a, b), so the small-loop holonomy is ``theta_i ~= -k pi
        alpha^T F^(i) beta`` (F_ab(q0), DESIGN.md body convention, test-cases C4).  In units of
        each joint's scale (position room, speed and effort headroom at frequency k: strong
        joints get large scales, weak ones small) the smallest such loop is
        :func:`_min_norm_bilinear`; k is the smallest number of loops (>= ``min_loops``) that
        keeps every joint inside its scale, else the best k seen (the scan stops after
        :data:`K_STOP` k in a row that rank worse than the one before).

        ``bend`` (nj,): the loops ride on the excursion ``bend (1 - cos(2 pi s)) / 2`` (out to
        ``q0 + bend`` and back, no area of its own), k >= 2, and F is taken at ``q0 + bend/2``:
        for start shapes where the curvature is weak (a straight arm).  Raises PlanningError
        when no k fits."""
        theta, ang, still = self._rotation_vector(R_target)
        if still is not None:
            return still
        nj = self.nj
        if bend is None:
            D = np.zeros(nj)
            F = self.curvature_at_start()  # (nj, nj, 3)
        else:
            D = np.asarray(bend, dtype=float)
            qc = self.q0.copy()
            qc[self.idx] += 0.5 * D
            F = self.curvature_at(qc)
            min_loops = max(min_loops, 2)
        Fi = np.moveaxis(F, 2, 0)  # (3, nj, nj)
        pos = 0.6 * np.minimum(self.room_up - np.maximum(D, 0), self.room_dn - np.maximum(-D, 0))
        qc0 = self.q0.copy()
        qc0[self.idx] += 0.5 * D

        def solve_at(Fi: FloatArray, k: int) -> tuple[float, float, FloatArray, FloatArray]:
            """(largest scaled amplitude, relative residual, alpha, beta) of k loops."""
            amp = self.loop_amplitude(k)
            sc = np.maximum(np.minimum(pos, amp) * self.tighten, 0.0)
            if not np.any(sc > 1e-9):
                return math.inf, math.inf, np.zeros(nj), np.zeros(nj)
            G = Fi * sc[None, :, None] * sc[None, None, :]
            a, b, res = _min_norm_bilinear(G, -theta / (math.pi * k))
            return float(np.max(np.hypot(a, b))), res, a * sc, b * sc

        def rank(c: tuple[float, float, FloatArray, FloatArray]) -> tuple[bool, float]:
            return (c[1] > 0.05, c[0] if c[1] <= 0.05 else c[1])

        best: tuple[float, int, FloatArray, FloatArray] | None = None
        cand: tuple[int, tuple[float, float, FloatArray, FloatArray]] | None = None
        worse, prev = 0, None
        for k in range(min_loops, MAX_LOOPS + 1):
            c = solve_at(Fi, k)
            if cand is None or rank(c) < rank(cand[1]):
                cand = (k, c)
            if c[1] <= 0.05 and c[0] <= 0.8:
                break
            worse = worse + 1 if prev is not None and rank(c) > rank(prev) else 0
            prev = c
            if worse >= K_STOP:
                break
        if cand is not None and (cand[1][1] > 0.05 or cand[1][0] > 0.8):
            # the loops do not fit (or cannot turn about every axis) with F at their start:
            # take F at the centre of the loops found (q0 + beta, the mean of beta (1 - cos)),
            # where the curvature may be stronger, and solve again (up to 3 times)
            k = cand[0]
            for _ in range(3):
                qc = qc0.copy()
                qc[self.idx] += cand[1][3]
                F_c = self.curvature_at(qc)
                c = solve_at(np.moveaxis(F_c, 2, 0), k)
                if not rank(c) < rank(cand[1]):
                    break
                cand, F = (k, c), F_c
        if cand is not None and cand[1][1] <= 0.05 and math.isfinite(cand[1][0]):
            k, (r_max, _, alpha, beta) = cand
            best = (r_max, k, alpha, beta)
        self.guess_fit = math.inf if best is None else best[0]
        if best is None or best[0] > 1.5:
            raise PlanningError(
                f'{math.degrees(ang):.1f} deg: no loop of all joints fits the limits in '
                f'{self.T:.3g} s (curvature guess)'
            )
        _, k, alpha, beta = best
        basis = LoopBasis(min(k + 1, MAX_LOOPS + 1), self.free_end)
        C = np.zeros((basis.size, nj))
        C[2 * (k - 1)] = alpha
        C[2 * (k - 1) + 1] = beta
        C[1] += 0.5 * D
        # report the planes that carry most of the rotation
        area = math.pi * (np.outer(alpha, beta) - np.outer(beta, alpha))  # per loop
        share = np.abs(np.einsum('abi,i->ab', F, theta / ang) * area)
        loops = []
        for flat in np.argsort(-np.triu(share, 1), axis=None, kind='stable')[:3]:
            ia, ib = divmod(int(flat), nj)
            if ib <= ia or share[ia, ib] < 0.05 * share.max():
                continue
            loops.append(
                LoopSpec(
                    joints=(self._joint_name(ia), self._joint_name(ib)),
                    loops=k,
                    area=float(area[ia, ib]),
                    curvature=tuple(float(v) for v in F[ia, ib]),
                )
            )
        self.guess_weight = share.sum(axis=1)
        return basis, C, loops

    def bent_guess(
        self, R_target: FloatArray, min_loops: int = 1
    ) -> tuple[LoopBasis, FloatArray, list[LoopSpec]]:
        """:meth:`bilinear_guess` riding on the best excursion of one joint (each joint, either
        way, to 50 % or 90 % of its room): where the curvature at the start shape is too weak
        about the target axis, the loops go where it is strong.  The excursion whose loops fit
        with the most headroom wins (deterministic order)."""
        best: tuple[float, FloatArray] | None = None
        for j in range(self.nj):
            for frac in (0.5, 0.9):
                for room, sgn in ((self.room_up[j], 1.0), (self.room_dn[j], -1.0)):
                    D = np.zeros(self.nj)
                    D[j] = sgn * frac * min(float(room), _UNBOUNDED_SCALE)
                    if abs(D[j]) < 1e-6:
                        continue
                    try:
                        self.bilinear_guess(R_target, min_loops, bend=D)
                    except PlanningError:
                        continue
                    if best is None or self.guess_fit < best[0]:
                        best = (self.guess_fit, D)
        if best is None or best[0] > 1.0:
            # a bent shape is the last resort: refine it only when its loops fit the scales
            raise PlanningError('no bent loop of all joints fits the limits (curvature guess)')
        return self.bilinear_guess(R_target, min_loops, bend=best[1])

    def initial_guess(
        self, R_target: FloatArray, min_loops: int = 1
    ) -> tuple[LoopBasis, FloatArray, list[LoopSpec]]:
        """Curvature guess (module docstring, step 1).  Returns (basis, C, loops)."""
        theta, ang, still = self._rotation_vector(R_target)
        if still is not None:
            return still
        nj = self.nj
        u = theta / ang
        F = self.curvature_at_start()
        pairs = [(a, b) for a in range(nj) for b in range(a + 1, nj)]
        Fp = np.array([F[a, b] for a, b in pairs])  # (P, 3)
        cap1 = np.array([self._capacity(pairs[p], Fp[p], u, 1) for p in range(len(pairs))])
        tab = _PairTable(pairs, Fp, theta, ang, u, cap1)
        if not np.any(cap1 > 1e-12 * max(ang, 1.0)):
            raise PlanningError(
                'the curvature of the allowed joints has no component about the target axis at '
                'the start shape: closed loops there cannot turn the base about it; '
                'choose another start shape, more joints or another axis'
            )
        chosen, k = self._choose_pairs(tab, min_loops)
        chosen, geo, w = self._loop_weights(tab, chosen, k)
        return self._guess_coefficients(tab, chosen, geo, w, k)

    def _choose_pairs(self, tab: _PairTable, min_loops: int) -> tuple[list[int], int]:
        """Greedy: pairs on disjoint joints, best first, until k loops of them can carry 1.3x
        the rotation; returns (chosen pair indices, k) or refuses (:meth:`_refuse`)."""
        pairs, Fp, u, cap1 = tab.pairs, tab.F, tab.u, tab.cap1
        chosen: list[int] = []
        used: set[int] = set()
        tot_best = 0.0
        for p in (int(p) for p in np.argsort(-cap1, kind='stable')):
            a, b = pairs[p]
            if a in used or b in used or cap1[p] <= 1e-9 * cap1.max():
                continue
            chosen.append(p)
            used.update((a, b))
            for k in range(min_loops, MAX_LOOPS + 1):
                tot = sum(self._capacity(pairs[q], Fp[q], u, k) for q in chosen)
                tot_best = max(tot_best, tot)
                if tot >= 1.3 * tab.ang:
                    return chosen, k
        self._refuse(tab, chosen, tot_best)

    def _refuse(self, tab: _PairTable, chosen: list[int], tot_best: float) -> NoReturn:
        """The target needs more loops than fit in the duration: say how many, and how long."""
        pairs, Fp, u, cap1, ang = tab.pairs, tab.F, tab.u, tab.cap1, tab.ang
        p0 = chosen[0]
        a, b = pairs[p0]
        x, y, _, _ = self._loop_geometry(a, b, 1)
        pos_x = min(self.room_up[x], self.room_dn[x])
        pos_y = 0.5 * max(self.room_up[y], self.room_dn[y])
        per_loop = math.pi * pos_x * pos_y * abs(float(Fp[p0] @ u))
        share = ang * cap1[p0] / max(sum(cap1[q] for q in chosen), 1e-300)
        n_loops = int(math.ceil(1.3 * share / max(per_loop, 1e-300)))
        t_need = self._time_needed(tab, chosen, 1.3 * ang)
        na, nb = self._joint_name(a), self._joint_name(b)
        if n_loops > 10**6:
            raise PlanningError(
                f'{math.degrees(ang):.1f} deg: the curvature about the target axis is too small '
                f'at the start shape (one loop of ({na}, {nb}) at the position limits turns the '
                f'base by only {math.degrees(per_loop):.2g} deg); choose another start shape '
                f'(e.g. away from a straight arm) or axis'
            )
        raise PlanningError(
            f'{math.degrees(ang):.1f} deg needs {n_loops} loop(s) of ({na}, {nb}) at the '
            f'position limits (with {len(chosen)} joint pair(s) looping together), does not '
            f'fit in {self.T:.3g} s at the velocity limit and the effort limits (needs about '
            f'{t_need:.3g} s; at most {math.degrees(tot_best):.1f} deg fit)'
        )

    def _loop_weights(
        self, tab: _PairTable, chosen: list[int], k: int
    ) -> tuple[list[int], list[tuple[int, int, float, float]], FloatArray]:
        """Signed area multipliers w_p of the chosen loops (least squares on
        theta ~= sum_p w_p (-F_p k pi ax ay), |w_p| = amplitude ratio^2); for a 3-axis target
        the pairs best aligned with what is still missing join.  Returns (chosen, geo, w)."""
        pairs, Fp, u, cap1, theta = tab.pairs, tab.F, tab.u, tab.cap1, tab.theta

        def response(
            chosen: list[int], geo: list[tuple[int, int, float, float]]
        ) -> FloatArray:  # (m, 3)
            return np.array([-Fp[p] * k * math.pi * g[2] * g[3] for p, g in zip(chosen, geo)])

        geo = [self._loop_geometry(*pairs[p], k) for p in chosen]
        V = response(chosen, geo)
        w, *_ = np.linalg.lstsq(V.T, theta, rcond=None)
        res = float(np.linalg.norm(V.T @ w - theta))
        if res > 0.3 * tab.ang:
            # add the pairs best aligned with what is missing (3-axis targets)
            r = theta - V.T @ w
            rn = r / np.linalg.norm(r)
            order = np.argsort(
                -np.abs(Fp @ rn) * cap1 / np.maximum(np.abs(Fp @ u), 1e-300), kind='stable'
            )
            extra = [int(p) for p in order if int(p) not in chosen][:3]
            chosen = chosen + extra
            geo += [self._loop_geometry(*pairs[p], k) for p in extra]
            w, *_ = np.linalg.lstsq(response(chosen, geo).T, theta, rcond=None)
        return chosen, geo, np.asarray(w, dtype=float)

    def _guess_coefficients(
        self,
        tab: _PairTable,
        chosen: list[int],
        geo: list[tuple[int, int, float, float]],
        w: FloatArray,
        k: int,
    ) -> tuple[LoopBasis, FloatArray, list[LoopSpec]]:
        """Path coefficients of the guess: each pair's ellipse on frequency k, scaled to
        |w_p|, its sign giving the sense of the loop; and the loops as :class:`LoopSpec`."""
        basis = LoopBasis(min(k + 1, MAX_LOOPS + 1), self.free_end)
        C = np.zeros((basis.size, self.nj))
        loops = []
        for p, (x, y, ax, ay), wp in zip(chosen, geo, w):
            a, b = tab.pairs[p]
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
                    joints=(self._joint_name(a), self._joint_name(b)),
                    loops=k,
                    area=area,
                    curvature=tuple(float(v) for v in tab.F[p]),
                )
            )
        return basis, C, loops

    # ------------------------------------------------------------------ refinement
    def bounds(self, basis: LoopBasis) -> list[_Bounds]:
        """Sampled position (with 1 % of the scale inside the effective limits) and velocity
        bounds of the path coefficients on ``basis``."""
        K = basis.K
        Ns = max(48, 24 * K)
        s = (np.arange(Ns + 1)) / Ns
        Bs = basis.eval(s, 0)
        d = self.d_fixed if self.d_fixed is not None else np.zeros(self.nj)
        base_p = self.q0[self.idx][None, :] + s[:, None] * d[None, :]
        shrink = 0.01 * self.scale
        pos = _Bounds(Bs, base_p, self.lo_eff + shrink, self.hi_eff - shrink, 1.0 / self.scale**2)
        u = (np.arange(Ns) + 0.5) / Ns
        sv, dsv, ddsv = self.clock(u)
        rate = dsv / self.T
        Bv = basis.eval(sv, 1) * rate[:, None]
        base_v = rate[:, None] * d[None, :]
        vs = np.where(np.isfinite(self.v_int), self.v_int, 1.0)
        vel = _Bounds(Bv, base_v, -self.v_int, self.v_int, 1.0 / vs**2)
        return [pos, vel] + self._servo_bounds(basis, sv, dsv, ddsv, d)

    def _servo_bounds(
        self, basis: LoopBasis, sv: FloatArray, dsv: FloatArray, ddsv: FloatArray, d: FloatArray
    ) -> list[_Bounds]:
        """The servo-torque proxy ``|I_j qddot_j| + |b_j qdot_j| <= room_j`` at the velocity
        samples (``|x| + |y| <= c`` is ``|x + y| <= c`` and ``|x - y| <= c``): keeps the weak
        joints (low effort limit, friction, damping) inside what their servos can give."""
        room, damp, inertia = self.servo
        if not np.any(np.isfinite(room) & ((damp > 0) | (inertia > 0))):
            return []
        T = self.T
        rate, rate2 = dsv / T, ddsv / (T * T)
        B1 = basis.eval(sv, 1)
        Bv = B1 * rate[:, None]
        Ba = basis.eval(sv, 2) * (rate * rate)[:, None] + B1 * rate2[:, None]
        base_v, base_a = rate[:, None] * d[None, :], rate2[:, None] * d[None, :]
        lim = np.where(np.isfinite(room), _VEL_INTERNAL * room, np.inf)
        w = 1.0 / np.where(np.isfinite(room) & (room > 0), room, 1.0) ** 2
        out = []
        for sgn in (1.0, -1.0):
            Mat = damp * Bv[:, :, None] + sgn * inertia * Ba[:, :, None]
            base = damp[None, :] * base_v + sgn * inertia[None, :] * base_a
            out.append(_Bounds(Mat, base, -lim, lim, w))
        return out

    def solve_retrying(
        self,
        R_target: FloatArray,
        tol: float,
        max_iter: int,
        retries: int = 2,
        guess: str = 'pairs',
    ) -> _Solution:
        """solve(); if the refinement stalls, retry with more (smaller) loops.  ``guess``:
        'pairs' (:meth:`initial_guess`), 'all' (:meth:`bilinear_guess`) or 'bent'
        (:meth:`bent_guess`)."""
        min_loops, last = 1, None
        for _ in range(retries + 1):
            try:
                return self.solve(R_target, tol, max_iter, min_loops=min_loops, guess=guess)
            except _NoConvergence as exc:
                last = exc
                min_loops = exc.loops + 1
                if min_loops > MAX_LOOPS:
                    break
        raise PlanningError(str(last))

    def _loop_target(self, R_target: FloatArray) -> FloatArray:
        """The rotation the loops must supply: with L != 0 or a final shape, what remains after
        the straight path to the final shape and the drift of the frozen shape (rigid body
        tumbling, paper: Euler's equations as the L^S = 0 limit) over T."""
        if self.L is None and not (self.d_fixed is not None and np.any(self.d_fixed)):
            return R_target
        b0 = LoopBasis(1, self.free_end)
        R_drift = self.end_rotation(
            ShapePath(self.q0, self.idx, b0, np.zeros((b0.size, self.nj)), self.d_fixed, self.clock)
        )
        return R_drift.T @ R_target

    def solve(
        self,
        R_target: FloatArray,
        tol: float,
        max_iter: int,
        warm: ShapePath | None = None,
        loops: list[LoopSpec] | None = None,
        reg_steps: int = 4,
        min_loops: int = 1,
        guess: str = 'pairs',
    ) -> _Solution:
        """SQP on the path coefficients (:class:`_Refinement`), from the curvature guess or
        from the ``warm`` path (whose guess gave ``loops``): Newton on the holonomy error
        with the limit penalty, then ``reg_steps`` steps towards shorter, slower paths.
        Raises _NoConvergence when the error stays above 1e-5 rad."""
        if warm is None:
            make = {'all': self.bilinear_guess, 'bent': self.bent_guess}.get(
                guess, self.initial_guess
            )
            basis, C, loops = make(self._loop_target(R_target), min_loops)
        else:
            basis, C = warm.basis, warm.C.copy()
        loops = [] if loops is None else loops
        sqp = _Refinement(self, basis, R_target, tol)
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
            raise _NoConvergence(
                max((lp.loops for lp in loops), default=1),
                f'refinement did not converge (remaining error {math.degrees(err):.3g} deg '
                f'after {sqp.iters} iterations); try a longer duration or more joints',
            )
        return _Solution(path, loops, sqp.iters, err)

    # ------------------------------------------------------------------ report
    def report(
        self, sol: _Solution, R_target: FloatArray, tol: float, max_iter: int
    ) -> tuple[_Solution, FloatArray, str, float]:
        """Module docstring, step 3: the gauge core's prediction along the final trajectory
        and its error; while it misses by 1e-7 rad or more (at most 3 times), aim the internal
        integrator at the rotation that makes the reported one exact and re-solve (defect
        correction).  Returns (solution, R_predicted, integrator name, error rad)."""
        R_pred, integrator = predict(self.model, sol.path, self.T, self.L)
        err = float(so3.angle_between(R_target, R_pred))
        iters = sol.iterations
        for _ in range(3):  # aim corrections, each ~10x: 4.5e-6 -> 5e-7 -> 7e-10 rad
            if err < 1e-7:
                break
            R_aim = R_target @ R_pred.T @ self.end_rotation(sol.path)
            # a tiny change of aim: Newton only (the path was shortened already)
            sol = self.solve(R_aim, tol, max_iter, warm=sol.path, loops=sol.loops, reg_steps=0)
            iters += sol.iterations
            R_pred, integrator = predict(self.model, sol.path, self.T, self.L)
            err = float(so3.angle_between(R_target, R_pred))
        return sol._replace(iterations=iters), R_pred, integrator, err

    # ------------------------------------------------------------------ verification
    def verify(self, path: ShapePath) -> float:
        """Dense check of the position limits (with margin); returns the loop closure.  Speed,
        acceleration and effort limits are checked at the requested duration by
        :class:`~gauge_ros.planning.feasibility.DynamicLimits`."""
        M = max(2000, 200 * path.basis.K)
        t = np.linspace(0.0, self.T, M + 1)
        Q, _, _ = path.in_time(t, self.T)
        qa = Q[:, self.idx]
        tol = 1e-9
        over = np.max(qa - self.hi_eff[None, :], axis=0)
        under = np.max(self.lo_eff[None, :] - qa, axis=0)
        bad = [
            f'{self._joint_name(j)} reaches {qa[:, j].max() if over[j] > 0 else qa[:, j].min():.4g}'
            for j in range(self.nj)
            if over[j] > tol or under[j] > tol
        ]
        if bad:
            raise PlanningError(
                'no plan inside the position limits (with margin) found: '
                + '; '.join(bad)
                + '; try a longer duration, other joints or a smaller rotation'
            )
        qend = path.allowed(np.array([1.0]), 0)[0]
        qaim = self.q0[self.idx] + (self.d_fixed if self.d_fixed is not None else 0.0)
        return 0.0 if self.free_end else float(np.max(np.abs(qend - qaim)))


class _Refinement:
    """One SQP run on a fixed loop basis (module docstring, step 2).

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

    def __init__(self, prob: _Problem, basis: LoopBasis, R_target: FloatArray, tol: float) -> None:
        self.prob, self.basis, self.R_target, self.tol = prob, basis, R_target, tol
        self.nb, self.nj = basis.size, prob.nj
        self.Wd = (np.maximum(basis.freq, 0.5)[:, None] / prob.scale[None, :]) ** 2  # (nb, nj)
        self.bounds = prob.bounds(basis)
        self.N_j = prob._n_jac(basis.K)
        self.iters = 0

    def path(self, C: FloatArray) -> ShapePath:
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
                if _DEBUG:
                    print(f'  newton: |e|={en:.3e} P={Pn:.3e} lam={lam:.3g} gam={gam:.3g}')
                return C_new, p_new, e_new
            if _DEBUG:
                print(
                    f'    backtrack: |e| {err:.3e} -> {en:.3e}, P {P0:.3e} -> {Pn:.3e} '
                    f'at lam={lam:.3g} gam={gam:.3g}'
                )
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
            val0 = self.objective(C)[0]
            self.iters += 1
            dx_e, dx_n, _ = self.steps(C, e)
            cap = 0.2 * max(float(np.linalg.norm(C)), 1e-3)
            lam = min(1.0, cap / max(float(np.linalg.norm(dx_n)), 1e-300))
            C_try = C + lam * dx_n + dx_e
            path_try, e_try = self.residual(C_try)
            C_try, path_try, e_try, ok = self.newton(C_try, path_try, e_try, 6)
            val1 = self.objective(C_try)[0]
            if _DEBUG:
                print(f'  reg step: phi {val0:.4g} -> {val1:.4g}, |e|={np.linalg.norm(e_try):.2e}')
            if not (ok and float(np.linalg.norm(e_try)) < self.tol and val1 < val0 * (1 - 1e-3)):
                break
            C, path, e = C_try, path_try, e_try
            if val1 > val0 * 0.98:
                break
        return C, path, e
