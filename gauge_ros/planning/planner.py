"""The velocity objective: the shortest, slowest exact shape loop that turns the base.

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
   **All-joint guess** (:func:`~gauge_ros.planning.guess.bilinear_guess`, tried first with
   >= 3 joints): one loop ``alpha sin + beta (1 - cos)`` of every joint at once turns the
   base by ``theta_i ~= -k pi alpha^T F^(i) beta``; the smallest such loop in units of each joint's
   scale (position room, speed limit, and the servo headroom: effort limit minus friction
   over the damping and the free-floating joint inertia, so weak joints get small scales) is
   a small bilinear problem (:func:`~gauge_ros.planning.guess.min_norm_bilinear`).  With more
   than ``SUBSET`` joints
   the refinement runs on the ``SUBSET`` joints that carry most of that rotation (G1: 8 of
   29).  Where the curvature at the start shape is weak about the target axis (a straight
   arm), :func:`~gauge_ros.planning.guess.bent_guess` lets the loops ride on an excursion of
   one joint.  (:mod:`gauge_ros.planning.guess`)
2. **Refinement.**  Sequential quadratic programming on the coefficients of
   :class:`~gauge_ros.planning.path.ShapePath`: the holonomy error ``e = log(R_target^T H)`` is
   an equality constraint (driven to ~1e-12 rad, Newton steps with the exact derivative of the
   discrete holonomy, :func:`~gauge_ros.planning.holonomy.holonomy_jacobian`), and among the
   exact solutions the planner decreases ``sum (k_b c_bj / scale_j)^2`` (short paths, low
   speed) plus penalties that keep sampled positions, velocities and a servo-torque proxy
   (``|M_red[j, j] qddot_j| + |b_j qdot_j| <= effort margin - friction``) inside the limits.
   Everything is deterministic (no random starts).  (:mod:`gauge_ros.planning.refine`)
3. **Report.**  The final trajectory is integrated with the gauge core's high-order scheme
   (:func:`~gauge_ros.planning.holonomy.predict`); that prediction and its error are reported.
   If it disagrees with the internal integrator the target is corrected and re-solved (defect
   correction) so that the *reported* error is small.  Limits are checked on a dense grid; a
   violating plan is never returned.  (:func:`~gauge_ros.planning.refine.report`,
   :class:`~gauge_ros.planning.problem.Problem`)
4. **Duration search** (:class:`~gauge_ros.planning.search.DurationSearch`): at each design
   duration the guesses are tried in a fixed order (:meth:`~gauge_ros.planning.search.
   DurationSearch.attempts`); a path that the exact effort check
   (:mod:`gauge_ros.planning.feasibility`) finds over a limit is re-planned up to
   ``EFFORT_RETRIES`` times with smaller loops on the joints that bind, so the others take
   over; the first path that fits at the requested duration is returned, except that where
   the all-joint guess's plan (on every moved joint) fits, the pair guess's is refined too
   and the one further inside its limits at T (the larger time-scaling factor) is returned.
5. **Re-timing** (:meth:`~gauge_ros.planning.search.DurationSearch.retime`): the design
   durations are searched in two groups, T and those below it first (slower at T, so less
   effort), then those above.
   In a group where no path fits on the minimum-jerk clock (peak rate 1.875 times the mean),
   the paths found are run on :data:`~gauge_ros.planning.search.RETIME_CLOCKS` (constant rate
   between short ramps, :class:`~gauge_ros.planning.path.PlateauClock`; zero momentum only,
   where the holonomy is the path's alone).  A path held back by its speed (a velocity limit, or
   URDF damping against a weak servo) then fits in up to 1.7x less time; the first that fits at the
   requested duration is returned.  Where none does, step 4 runs again on the group's
   designs on :data:`~gauge_ros.planning.search.REPLAN_CLOCK`: the guesses' loop amplitudes are
   sized by its peak rate and acceleration (:func:`~gauge_ros.planning.path.clock_peaks`) and
   the refinement samples its speed and servo-torque penalties on it.  Every design and clock
   is tried before a refusal, so whether a request plans does not depend on the order.  A refusal
   states the shortest duration over all clocks and names the clock.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray, IndexArray
from gauge_ros.errors import PlanningError
from gauge_ros.planning.feasibility import DynamicLimits, acceleration_limits
from gauge_ros.planning.holonomy import ShapeModel
from gauge_ros.planning.path import Clock
from gauge_ros.planning.problem import Problem
from gauge_ros.planning.refine import report, solve
from gauge_ros.planning.request import (
    PlanOptions,
    Request,
    make_trajectory,
    read_angular_momentum,
)
from gauge_ros.planning.result import AttitudePlan
from gauge_ros.planning.search import DurationSearch, _Found


def plan_least_speed(
    model: ShapeModel,
    req: Request,
    options: PlanOptions,
    angular_momentum: ArrayLike | None = None,
    trajectory_times: ArrayLike | None = None,
) -> AttitudePlan:
    """The velocity objective's plan (module docstring): among the exact loops, a short, slow one.

    Args:
        model: FreeFloatingModel (or any object with ``joint_names, lower, upper,
            velocity_limit, neutral(), connection(q)`` and, for L != 0,
            ``locked_inertia(q)``).
        req: the request, read by :func:`~gauge_ros.planning.request.read_request`.
        options: the planner's tuning.
        angular_momentum: (3,) L in the inertial frame = start base frame (None: zero).  With
            L != 0 the planner aims at the attitude reached at t = duration, drift included.
        trajectory_times: the times of the returned trajectory (None: ``options.rate_hz``).

    Returns:
        The plan.

    Raises:
        BadInputError: a malformed angular momentum.
        PlanningError: the request cannot be met within the limits.
    """
    t_start = time.perf_counter()
    names, idx, L, limits, problem = _setup(model, req, options, angular_momentum)
    search = DurationSearch(
        problem, limits, req.T, L, req.R_target, options.tolerance, options.max_iterations
    )
    found = search.run()
    return _plan_of(model, req, options, found, L, trajectory_times, t_start)


def replan_warm(
    model: ShapeModel,
    req: Request,
    options: PlanOptions,
    previous: AttitudePlan,
    trajectory_times: ArrayLike | None = None,
) -> AttitudePlan:
    """The velocity objective's ``previous`` plan re-solved at ``req.R_target`` from its own
    path: the same moved joints, loops, design duration and clock, Newton steps on the path's
    coefficients only (:func:`~gauge_ros.planning.refine.solve` with ``warm``), so that a
    small change of target gives a small change of path (the servo-aware aim,
    :mod:`gauge_ros.planning.servo_aim`, needs that continuity).  Zero angular momentum.

    Args:
        model: the model ``previous`` was planned on.
        req: the request with the new target (otherwise ``previous``'s).
        options: the planner's tuning (``previous``'s).
        previous: a plan of :func:`plan_least_speed`.
        trajectory_times: the times of the returned trajectory (None: ``options.rate_hz``).

    Returns:
        The plan.

    Raises:
        PlanningError: the refinement does not converge, or the path is over a limit at T.
    """
    t_start = time.perf_counter()
    names, idx, L, limits, problem = _setup(model, req, options, None)
    assert previous.path is not None  # plan_least_speed sets it
    pos = {int(i): k for k, i in enumerate(idx)}
    sel = np.array([pos[names.index(j)] for j in previous.moved_joints], dtype=int)
    prob = problem(previous.design_duration, sel, None, previous.path.clock)
    tol, it = options.tolerance, options.max_iterations
    sol = solve(
        prob,
        req.R_target,
        tol,
        it,
        warm=previous.path,
        loops=[copy.copy(lp) for lp in previous.loops],
        reg_steps=0,
    )
    sol, R_pred, integrator, err = report(prob, sol, req.R_target, tol, it)
    prof = limits.profile(sol.path, req.T, None)
    if not prof.feasible:
        raise PlanningError(f'the re-solved path is over a limit at {req.T:g} s ({prof.limiting})')
    found = _Found(sol, prof, prob, R_pred, integrator, err, sol.iterations)
    return _plan_of(model, req, options, found, None, trajectory_times, t_start)


def _setup(
    model: ShapeModel, req: Request, options: PlanOptions, angular_momentum: ArrayLike | None
) -> tuple[list[str], IndexArray, FloatArray | None, DynamicLimits, Callable[..., Problem]]:
    """The joint names, moved joints, angular momentum, limits and problem factory of a
    request."""
    names = list(model.joint_names)
    n = len(names)
    R_target, T, q0, idx, d_fixed, free_end = req
    lower = np.asarray(model.lower, dtype=float).reshape(n)
    upper = np.asarray(model.upper, dtype=float).reshape(n)
    vlim = np.asarray(model.velocity_limit, dtype=float).reshape(n)
    L = read_angular_momentum(angular_momentum)
    limits = DynamicLimits(
        model, names, idx, vlim, acceleration_limits(options.acceleration_limit, n),
        options.effort_margin,
    )  # fmt: skip

    acc_cap = limits.acceleration_capability(q0)
    servo = limits.servo_model(q0)

    def problem(
        T_design: float,
        sel: IndexArray | None = None,
        tighten: FloatArray | None = None,
        clock: Clock | None = None,
    ) -> Problem:
        """The request at design duration T_design, on the moved joints ``idx[sel]``, its
        paths on ``clock`` (None: minimum jerk)."""
        s = np.arange(len(idx)) if sel is None else sel
        return Problem(
            model, names, idx[s], q0, T_design, lower, upper, vlim, options.position_margin,
            None if d_fixed is None else d_fixed[s], free_end, L, acc_cap[s],
            (servo[0][s], servo[1][s], servo[2][s]), tighten, clock, options.effort_margin,
        )  # fmt: skip

    return names, idx, L, limits, problem


def _plan_of(
    model: ShapeModel,
    req: Request,
    options: PlanOptions,
    found: _Found,
    L: FloatArray | None,
    trajectory_times: ArrayLike | None,
    t_start: float,
) -> AttitudePlan:
    """The plan of a path found (positions verified, the trajectory sampled)."""
    names = list(model.joint_names)
    R_target, T = req.R_target, req.T
    sol, prof, prob = found.solution, found.profile, found.problem
    closure = prob.verify(sol.path)  # positions; raises PlanningError if a limit is violated
    for lp in sol.loops:
        lp.achieved_area = prob.enclosed_area(sol.path, lp.joints)
    return AttitudePlan(
        trajectory=make_trajectory(names, sol.path, T, options.rate_hz, trajectory_times, model, L),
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
