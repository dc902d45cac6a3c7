"""``gauge-ros plan``: plan joint motions that turn the base by a rotation, with no external torque.

Example::

    gauge-ros plan --urdf solo12 --rotation-rpy 0 0 30 --duration 6 --out plan.json

Angles in degrees, ROS fixed-axis convention R = Rz(yaw) Ry(pitch) Rx(roll), relative to the
base attitude at the start, in the base frame.  The default start is the model's neutral shape
clipped into the limits; joints the plan does not move stay there.  Prints the loops, the
predicted rotation (gauge core, high-order integration of the trajectory), its error and the
planning time, the peak velocity, effort and acceleration ratios (effort: free-floating
inverse dynamics plus URDF damping and friction, against the URDF effort limits), int tau^2 dt
and the shortest duration of the path (exact time scaling).  ``--objective effort`` picks,
among exact plans within the limits, one with the least servo effort int tau^2 dt
(:mod:`gauge_ros.planning.effort`, through :func:`gauge_ros.planning.plan_attitude`) instead
of the short, slow default.  ``--out`` writes plan.json (points + predicted_rotation_wxyz,
predicted_error_deg, planning_time_s, duration_s, peak_velocity_ratio, peak_acceleration_ratio,
peak_effort_ratio, peak_effort_joint, effort_integral, shortest_duration_s).
Every point of plan.json carries ``accelerations`` and ``effort``, the joint torques of the
free-floating inverse dynamics along the plan plus the URDF damping (the feed-forward for an
effort-capable joint_trajectory_controller).  ``--effort-margin`` is the share of each joint's
URDF effort limit the plan may use (:class:`~gauge_ros.planning.PlanOptions`); a request that
does not fit within it is refused in one line naming it.
``--servo sim`` (or ``sim-torque-ff``, ``pid`` with ``--servo-kp``/``--servo-kd``) aims the
plan through that servo law (:mod:`gauge_ros.planning.servo_aim`): the planner predicts the
executed rotation and replans at an aimed target until it hits; the summary and plan.json then
give the executed error predicted (``executed_error_deg``, ``aim_iterations``,
``aim_converged``).  Default ``none``: ideal tracking.
``--max-trajectory-values`` and ``--max-planning-time`` cap what a request may cost
(:class:`~gauge_ros.planning.PlanOptions`); over a cap the command prints one line that names
it and exits 1.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gauge_ros.commands._common import (
    add_reference_frame_argument,
    add_robot_argument,
    load_model,
    parse_name_values,
)
from gauge_ros.errors import BadInputError
from gauge_ros.gauge import so3

if TYPE_CHECKING:
    from gauge_ros.planning.servo_model import ServoModel

NAME = 'plan'
HELP = 'plan a torque-free reorientation (joint loops that turn the base by a rotation)'


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The subcommand's arguments (module docstring)."""
    add_robot_argument(
        p,
        'URDF file, bundled robot name (falling_cat, satellite_arm, ...) or '
        'example-robot-data name (solo12, g1, ...)',
    )
    p.add_argument(
        '--rotation-rpy',
        required=True,
        nargs=3,
        type=float,
        metavar=('ROLL', 'PITCH', 'YAW'),
        help='target rotation in degrees, R = Rz(yaw) Ry(pitch) Rx(roll), base frame at the start',
    )
    p.add_argument('--duration', type=float, default=6.0, help='duration in s (default 6)')
    p.add_argument(
        '--joints',
        nargs='+',
        default=None,
        metavar='NAME',
        help='joints allowed to move (default: all movable joints)',
    )
    p.add_argument(
        '--start',
        nargs='+',
        default=[],
        metavar='NAME=VALUE',
        help='start shape (rad or m); joints not given are at their neutral value',
    )
    p.add_argument(
        '--final',
        nargs='+',
        default=None,
        metavar='NAME=VALUE',
        help='end in this shape instead of returning to the start (joints not given: start value)',
    )
    p.add_argument(
        '--acceleration-limit',
        type=float,
        default=None,
        metavar='RAD_S2',
        help='joint acceleration limit in rad/s^2 (m/s^2), all joints (default: none)',
    )
    p.add_argument(
        '--effort-margin',
        type=float,
        default=None,
        metavar='SHARE',
        help='share of each joint\'s URDF effort limit the plan may use, in (0, 1] (default: '
        'PlanOptions.effort_margin; the rest is the servo\'s authority for feedback)',
    )
    p.add_argument(
        '--objective',
        choices=['velocity', 'effort'],
        default='velocity',
        help='among exact plans prefer short, slow loops (velocity, default) or the least '
        'servo effort int tau^2 dt (effort; zero angular momentum)',
    )
    add_reference_frame_argument(p, 'link whose attitude is planned (default: the URDF root link)')
    p.add_argument(
        '--rate', type=float, default=50.0, help='trajectory points per second (default 50)'
    )
    p.add_argument(
        '--max-trajectory-values',
        type=float,
        default=None,
        metavar='N',
        help='refuse a trajectory of more points x joints (duration x rate; default 1e7)',
    )
    p.add_argument(
        '--max-planning-time',
        type=float,
        default=None,
        metavar='S',
        help='refuse a plan still running after S s of planning (default 60; 0 = no cap)',
    )
    p.add_argument(
        '--servo',
        choices=['none', 'sim', 'sim-torque-ff', 'pid'],
        default='none',
        help='the servo law to aim the plan through (gauge_ros.planning.servo_aim): none '
        "(ideal tracking, default), sim (the gauge_ros sim's PD + velocity feed-forward, "
        'gains from the joint-space inertia), sim-torque-ff (the same plus the trajectory\'s '
        'effort, as the sim by default), pid (--servo-kp/--servo-kd per joint)',
    )
    p.add_argument(
        '--servo-frequency',
        type=float,
        default=20.0,
        metavar='HZ',
        help='--servo sim: natural frequency of the gain rule (default 20)',
    )
    p.add_argument(
        '--servo-damping-ratio',
        type=float,
        default=1.0,
        metavar='ZETA',
        help='--servo sim: damping ratio of the gain rule (default 1)',
    )
    p.add_argument(
        '--servo-kp',
        nargs='+',
        type=float,
        default=None,
        metavar='KP',
        help='--servo pid: p gain per joint (model joint order) or one for all',
    )
    p.add_argument(
        '--servo-kd',
        nargs='+',
        type=float,
        default=None,
        metavar='KD',
        help='--servo pid: d gain per joint or one for all (default: critical damping)',
    )
    p.add_argument('--out', metavar='plan.json', default=None, help='write the plan as JSON')


def _servo(args: argparse.Namespace, n: int) -> ServoModel | None:
    """The ``--servo`` law for a model of ``n`` joints (checked by plan_attitude)."""
    from gauge_ros.planning.servo_model import ServoModel  # noqa: PLC0415 - loaded when run

    if args.servo == 'none':
        return None
    kp = kd = None
    if args.servo == 'pid':
        if not args.servo_kp:
            raise BadInputError('--servo pid needs --servo-kp')
        kp = list(args.servo_kp) * (n if len(args.servo_kp) == 1 else 1)
        if args.servo_kd:
            kd = list(args.servo_kd) * (n if len(args.servo_kd) == 1 else 1)
    return ServoModel(
        frequency=args.servo_frequency,
        damping_ratio=args.servo_damping_ratio,
        kp=kp,
        kd=kd,
        torque_feedforward=args.servo == 'sim-torque-ff',
    )


def _pairs(items: list[str] | None, what: str) -> dict[str, float]:
    return dict(parse_name_values(items, what))


def _caps(args: argparse.Namespace) -> dict[str, float]:
    """The caps given on the command line (and the effort margin), as
    :class:`~gauge_ros.planning.PlanOptions` fields (one not given keeps the planner's
    default)."""
    caps: dict[str, float] = {}
    values, seconds = args.max_trajectory_values, args.max_planning_time
    if values is not None:
        if not (values > 0 and math.isfinite(values)):
            raise BadInputError('--max-trajectory-values must be a positive number')
        caps['max_trajectory_values'] = values
    if seconds is not None:
        if not seconds >= 0:
            raise BadInputError('--max-planning-time must be >= 0 s (0: no cap)')
        caps['max_planning_time'] = seconds
    if args.effort_margin is not None:
        caps['effort_margin'] = args.effort_margin  # checked by plan_attitude
    return caps


def run(args: argparse.Namespace) -> int:
    """Plan the request, print the plan's summary and write plan.json; returns 0."""
    from gauge_ros.planning import plan_attitude  # noqa: PLC0415 - CLI subcommand: loaded when run

    rpy = np.radians(np.asarray(args.rotation_rpy, dtype=float))
    if not np.all(np.isfinite(rpy)):
        raise BadInputError('--rotation-rpy: angles must be finite')
    if not (args.rate > 0 and math.isfinite(args.rate)):
        raise BadInputError('--rate must be positive')
    acc = args.acceleration_limit
    if acc is not None and not (acc > 0 and math.isfinite(acc)):
        raise BadInputError('--acceleration-limit must be a positive number')
    caps = _caps(args)
    model, path = load_model(args.urdf, args.reference_frame)
    start = _pairs(args.start, 'start')
    final = None
    if args.final is not None:
        q0 = model.neutral()
        for k, v in start.items():
            if k in model.joint_names:
                q0[model.joint_names.index(k)] = v
        final = dict(zip(model.joint_names, q0))
        final.update(_pairs(args.final, 'final'))
    plan = plan_attitude(
        model,
        so3.from_rpy(*rpy),
        args.duration,
        start=start or None,
        joints=args.joints,
        final=final,
        return_to_start=final is None,
        rate_hz=args.rate,
        acceleration_limit=acc,
        objective=args.objective,
        servo=_servo(args, model.n),
        **caps,
    )
    roll, pitch, yaw = args.rotation_rpy
    print(
        f'robot: {path.name}  target rpy {roll:g} {pitch:g} {yaw:g} deg  '
        f'duration {args.duration:g} s'
        + ('' if args.objective == 'velocity' else f'  objective {args.objective}')
    )
    print(plan.summary())
    if args.out:
        out = Path(args.out)
        try:
            out.write_text(json.dumps(plan.to_dict(), indent=1))
        except OSError as exc:
            raise BadInputError(f'--out {out}: cannot write ({exc.strerror})') from None
        print(f'wrote {out} ({plan.trajectory.num_points} points)')
    return 0
