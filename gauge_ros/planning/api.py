"""The planner's one entry point: :func:`plan_attitude` with a choice of objective.

* ``objective='velocity'`` (default): among the exact shape loops a short, slow one
  (:func:`~gauge_ros.planning.planner.plan_least_speed`; method in
  :mod:`gauge_ros.planning.planner`);
* ``objective='effort'``: the least servo effort int |tau|^2 dt among exact plans within the
  limits (:func:`~gauge_ros.planning.effort.plan_least_effort`; zero angular momentum).

Either objective plans for ideal tracking unless ``PlanOptions.servo`` gives the servo law the
trajectory is executed through; then the plan is aimed so that the rotation executed through
that servo hits the target (:mod:`gauge_ros.planning.servo_aim`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros.errors import BadInputError
from gauge_ros.planning.deadline import deadline
from gauge_ros.planning.effort import check_effort_request, plan_least_effort
from gauge_ros.planning.feasibility import check_effort_margin
from gauge_ros.planning.planner import plan_least_speed, replan_warm
from gauge_ros.planning.request import (
    PlanOptions,
    ShapeSpec,
    check_trajectory_size,
    read_request,
)
from gauge_ros.planning.result import AttitudePlan
from gauge_ros.planning.servo_aim import aim_through_servo
from gauge_ros.planning.servo_model import check_servo

#: the objectives :func:`plan_attitude` knows
OBJECTIVES = ('velocity', 'effort')


def plan_attitude(
    model: Any,
    target: ArrayLike,
    duration: float,
    start: ShapeSpec = None,
    joints: Sequence[str] | None = None,
    final: ShapeSpec = None,
    return_to_start: bool = True,
    angular_momentum: ArrayLike | None = None,
    *,
    trajectory_times: ArrayLike | None = None,
    objective: str = 'velocity',
    options: PlanOptions | None = None,
    **overrides: Any,
) -> AttitudePlan:
    """Plan a torque-free reorientation: a joint trajectory that turns the base by ``target``.

    Args:
        model: FreeFloatingModel (or, for the velocity objective, any object with
            ``joint_names, lower, upper, velocity_limit, neutral(), connection(q)`` and, for
            L != 0, ``locked_inertia(q)``).
        target: 3x3 rotation or (w, x, y, z) quaternion: base attitude at the end relative to
            the base attitude at the start, in the start base frame (R_end = R_start @ target).
        duration: s, > 0.
        start: (n,) start shape, or {joint: value} (missing joints: neutral); None: neutral.
        joints: names of the joints allowed to move (default: all).
        final: (n,) or {joint: value} final shape (only with ``return_to_start=False``); None
            with ``return_to_start=False`` leaves the final shape free.
        return_to_start: the joints end where they started (a closed loop).
        angular_momentum: (3,) L in the inertial frame = start base frame (default zero).
            With L != 0 the planner aims at the attitude reached at t = duration, drift
            included (velocity objective only).
        trajectory_times: the times of the returned trajectory (default: ``rate_hz``).
        objective: ``'velocity'`` or ``'effort'`` (module docstring).
        options: the planner's tuning (default :class:`PlanOptions`).
        **overrides: fields of :class:`PlanOptions` to replace (``rate_hz=20.0``,
            ``acceleration_limit=2.0``, ...).

    Returns:
        The plan: trajectory, predicted rotation and its error, limits used.

    Raises:
        BadInputError: a malformed request, an unknown objective, an effort margin outside
            (0, 1] (UnknownJointError for an unknown joint), a trajectory over
            ``max_trajectory_values`` (refused before planning), or a bad servo law, or a
            servo law with angular momentum or a model without Pinocchio dynamics.
        PlanningError: the request cannot be met within the limits
            (:class:`~gauge_ros.planning.deadline.PlanningTimeout`: not within
            ``max_planning_time``).
    """
    if objective not in OBJECTIVES:
        raise BadInputError(f'objective must be one of {", ".join(OBJECTIVES)}, got {objective!r}')
    opts = options if options is not None else PlanOptions()
    if overrides:
        opts = dataclasses.replace(opts, **overrides)
    check_effort_margin(opts.effort_margin)
    if objective == 'effort':
        check_effort_request(model, angular_momentum)
    req = read_request(model, target, duration, start, joints, final, return_to_start)
    check_trajectory_size(
        len(model.joint_names), req.T, opts.rate_hz, trajectory_times, opts.max_trajectory_values
    )
    if opts.servo is not None:
        _check_servo_request(model, opts, angular_momentum)
    solver = plan_least_effort if objective == 'effort' else plan_least_speed
    with deadline(opts.max_planning_time):
        if opts.servo is None:
            return solver(model, req, opts, angular_momentum, trajectory_times)
        servo, ideal = opts.servo, dataclasses.replace(opts, servo=None)
        return aim_through_servo(
            model,
            req,
            servo,
            opts.aim_tolerance,
            lambda r: solver(model, r, ideal, angular_momentum, trajectory_times),
            None
            if objective == 'effort'
            else lambda r, prev: replan_warm(model, r, ideal, prev, trajectory_times),
        )


def _check_servo_request(model: Any, opts: PlanOptions, angular_momentum: Any) -> None:
    """One-line refusals of a servo-aware request that cannot be aimed."""
    assert opts.servo is not None  # the caller checked
    check_servo(opts.servo, len(model.joint_names))
    if getattr(model, 'pin_model', None) is None:
        raise BadInputError('servo-aware aim needs a FreeFloatingModel (Pinocchio dynamics)')
    tol = opts.aim_tolerance
    if not (isinstance(tol, (int, float)) and tol > 0 and tol < float('inf')):
        raise BadInputError(f'aim_tolerance must be a positive number of rad, got {tol!r}')
    if angular_momentum is not None and np.any(np.asarray(angular_momentum, dtype=float)):
        raise BadInputError('servo-aware aim: zero angular momentum only (servo=None plans L)')
