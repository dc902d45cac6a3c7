"""The servo-aware aim: plan at an aimed target so that the rotation a servo executes hits it.

A servo that tracks with a lag (a PD with velocity feed-forward and no torque feed-forward lags
by about ``M qddot / kp``) drives a slightly different shape loop than the planned one, and the
base ends where that loop's holonomy takes it: G1, 45 deg of pitch in 4 s through the sim's
20 Hz PD servos lands 4.3 deg off.  Where the servo law is known
(:class:`~gauge_ros.planning.servo_model.ServoModel`), :func:`aim_through_servo`:

1. plans the request as for ideal tracking;
2. predicts the executed rotation ``R_exec`` of that plan through the servo
   (:func:`~gauge_ros.planning.tracking.predict_tracking`: the planner's Pinocchio model,
   gauge-core integration along the executed joints);
3. replans at an aimed target ``R_aim = R_target exp(x)``, where x solves
   ``f(x) = log(R_target^T R_exec(x)) = 0`` by Broyden's method (first step the fixed point
   ``x <- x - f``, the Jacobian then updated from the steps taken);
4. a step that makes ``|f|`` no smaller is not taken (its secant still updates the Jacobian)
   and the next is half as long; the aim stops when ``|f|`` is below
   :attr:`~gauge_ros.planning.PlanOptions.aim_tolerance`, after ``servo.max_iterations``
   replans, when a replan is refused (the aimed target does not fit), or after
   ``MAX_REJECTED + 1`` steps in a row that did not help; the plan with the smallest ``|f|``
   is returned, with its executed rotation and error, the iterations and whether it
   converged (``aim_converged``; the note says why it stopped).

Each iteration costs one plan and one prediction.  The velocity objective's replans are
warm-started (:func:`~gauge_ros.planning.planner.replan_warm`: Newton on the last path's
coefficients, same joints, loops and clock): a fresh search may pick another loop structure
at a nearby target (G1 near 43 deg of pitch: 2 loops or 3), and the executed rotation jumps
with it, so a cold aim can have no root to converge to.  Where the warm re-solve is refused
(a limit), the aim plans anew.  The effort objective's replans are cold (full solves).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from gauge_ros._typing import FloatArray
from gauge_ros.errors import PlanningError
from gauge_ros.gauge import so3
from gauge_ros.planning.request import Request
from gauge_ros.planning.result import AttitudePlan
from gauge_ros.planning.servo_model import ServoModel
from gauge_ros.planning.tracking import Tracking, predict_tracking

#: aim steps in a row that do not reduce the executed error before the aim stops (each
#: rejected step still updates the Jacobian, and the next is half as long)
MAX_REJECTED = 2


def _residual(R_target: FloatArray, tr: Tracking) -> FloatArray:
    out: FloatArray = np.asarray(so3.log(R_target.T @ tr.rotation), dtype=float)
    return out


def _replan(
    aimed: Request,
    last: AttitudePlan,
    plan: Callable[[Request], AttitudePlan],
    replan: Callable[[Request, AttitudePlan], AttitudePlan] | None,
) -> AttitudePlan:
    """The plan at the aimed target: warm from ``last`` where possible, else anew."""
    if replan is not None:
        try:
            return replan(aimed, last)
        except PlanningError:
            pass
    return plan(aimed)


def aim_through_servo(
    model: Any,
    req: Request,
    servo: ServoModel,
    tolerance: float,
    plan: Callable[[Request], AttitudePlan],
    replan: Callable[[Request, AttitudePlan], AttitudePlan] | None = None,
) -> AttitudePlan:
    """The plan whose execution through ``servo`` is predicted to land on ``req.R_target``.

    Args:
        model: the FreeFloatingModel the plans are made on.
        req: the request (its target is the rotation the execution should reach).
        servo: the servo law the trajectory is executed through.
        tolerance: rad: the predicted executed error to stop at.
        plan: plans a request for ideal tracking (the objective's solver).
        replan: re-solves the last plan's path at a new target (warm start,
            :func:`~gauge_ros.planning.planner.replan_warm`), or None: each aim plans anew
            with ``plan``; where it is refused, ``plan`` is tried.

    Returns:
        The best plan found (module docstring), ``target_rotation`` the requested one; its
        ``predicted_*`` fields are the ideal-tracking prediction of its own trajectory, the
        ``executed_*`` ones the prediction through the servo.

    Raises:
        PlanningError: the request itself cannot be planned (the unaimed plan is refused).
    """
    t_start = time.perf_counter()
    R_target = req.R_target
    best = last = plan(req)
    tr = predict_tracking(model, best.trajectory, servo)
    f = _residual(R_target, tr)
    ideal_err = float(np.linalg.norm(f))
    best_f, best_tr = f, tr
    x = np.zeros(3)
    J = np.eye(3)
    iterations, note = 0, ''
    rejected = 0
    while float(np.linalg.norm(best_f)) > tolerance:
        if iterations >= int(servo.max_iterations):
            note = f'stopped after {iterations} aim iterations'
            break
        dx = -np.linalg.solve(J, f) * 0.5**rejected
        x_new = x + dx
        iterations += 1
        aimed = req._replace(R_target=R_target @ so3.exp(x_new))
        try:
            cand = _replan(aimed, last, plan, replan)
        except PlanningError as exc:
            note = f'the aimed target does not plan ({str(exc).splitlines()[0]})'
            break
        tr_new = predict_tracking(model, cand.trajectory, servo)
        f_new = _residual(R_target, tr_new)
        # the secant of this step, taken or not, updates the Jacobian (Broyden)
        J = J + np.outer(f_new - f - J @ dx, dx) / float(dx @ dx)
        if float(np.linalg.norm(f_new)) < float(np.linalg.norm(f)):
            x, f, last, rejected = x_new, f_new, cand, 0
            if float(np.linalg.norm(f_new)) < float(np.linalg.norm(best_f)):
                best, best_f, best_tr = cand, f_new, tr_new
            continue
        rejected += 1  # a step that did not help: the next one is shorter
        if rejected > MAX_REJECTED:
            note = (
                f'{rejected} aim steps in a row did not reduce the executed error '
                f'(last {math.degrees(float(np.linalg.norm(f_new))):.3g} deg)'
            )
            break
    err = float(np.linalg.norm(best_f))
    converged = err <= tolerance
    if converged:
        note = f'converged in {iterations} aim iteration(s)'
    return dataclasses.replace(
        best,
        target_rotation=R_target,
        predicted_error=float(so3.angle_between(best.predicted_rotation, R_target)),
        planning_time=time.perf_counter() - t_start,
        servo=servo.describe(),
        executed_rotation=best_tr.rotation,
        executed_error=err,
        unaimed_executed_error=ideal_err,
        aim_iterations=iterations,
        aim_converged=converged,
        aim_note=note,
        peak_tracking_error=best_tr.peak_tracking_error,
        peak_tracking_joint=best_tr.peak_tracking_joint,
    )
