"""Conversions between ROS messages and numpy.  One place for the two quaternion orders.

Inside gauge_ros quaternions are numpy arrays in (w, x, y, z) order; ROS messages store
(x, y, z, w).  Stamps are integer nanoseconds inside, builtin_interfaces/Time outside;
durations (``time_from_start``) float seconds inside.  Joint trajectories:
:class:`gauge_ros.trajectory.JointTrajectory` inside, trajectory_msgs/JointTrajectory outside.
A function that takes a message ``msg``/``stamp`` writes into it (no allocation, for the
per-sample paths); without one it builds a new message.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration, Time
from control_msgs.action import FollowJointTrajectory as FJT
from control_msgs.msg import JointTolerance
from geometry_msgs.msg import Point, Quaternion, Vector3
from trajectory_msgs.msg import JointTrajectory as JT
from trajectory_msgs.msg import JointTrajectoryPoint

from gauge_ros.errors import BadInputError, UnknownJointError
from gauge_ros.trajectory import JointTrajectory


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> int nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp: Time | None = None) -> Time:
    """Integer nanoseconds -> builtin_interfaces/Time (written into ``stamp`` when given)."""
    if stamp is None:
        stamp = Time()
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
    return stamp


def duration_to_seconds(d: Duration) -> float:
    """builtin_interfaces/Duration -> float seconds."""
    return d.sec + d.nanosec * 1e-9


def seconds_to_duration(t: float, msg: Duration | None = None) -> Duration:
    """Seconds -> builtin_interfaces/Duration (rounded to the nanosecond)."""
    if msg is None:
        msg = Duration()
    msg.sec, msg.nanosec = divmod(int(round(float(t) * 1e9)), 1_000_000_000)
    return msg


def quat_msg_to_wxyz(q: Quaternion) -> np.ndarray:
    """geometry_msgs/Quaternion (x, y, z, w) -> array (w, x, y, z)."""
    return np.array([q.w, q.x, q.y, q.z], dtype=float)


def wxyz_to_quat_msg(wxyz: Iterable[float], msg: Quaternion | None = None) -> Quaternion:
    """Quaternion (w, x, y, z) -> geometry_msgs/Quaternion (written into ``msg`` when given)."""
    msg = Quaternion() if msg is None else msg
    msg.w, msg.x, msg.y, msg.z = (float(v) for v in wxyz)
    return msg


def fill_transform(msg: Any, translation: Iterable[float], rotation_wxyz: Iterable[float]) -> None:
    """geometry_msgs/Transform <- translation (3,) and quaternion wxyz (stored x, y, z, w)."""
    x, y, z = (float(v) for v in translation)
    tr = msg.translation
    tr.x, tr.y, tr.z = x, y, z
    w, qx, qy, qz = (float(v) for v in rotation_wxyz)
    r = msg.rotation
    r.x, r.y, r.z, r.w = qx, qy, qz, w


def vector3_to_array(v: Vector3) -> np.ndarray:
    """geometry_msgs/Vector3 -> array (3,)."""
    return np.array([v.x, v.y, v.z], dtype=float)


def array_to_vector3(a: Iterable[float], msg: Vector3 | None = None) -> Vector3:
    """Array (3,) -> geometry_msgs/Vector3 (written into ``msg`` when given)."""
    msg = Vector3() if msg is None else msg
    msg.x, msg.y, msg.z = (float(v) for v in a)
    return msg


def array_to_point(a: Iterable[float], msg: Point | None = None) -> Point:
    """Array (3,) -> geometry_msgs/Point (written into ``msg`` when given)."""
    msg = Point() if msg is None else msg
    msg.x, msg.y, msg.z = (float(v) for v in a)
    return msg


def trajectory_to_msg(traj: JointTrajectory, msg: JT | None = None, effort: bool = True) -> JT:
    """gauge_ros JointTrajectory -> trajectory_msgs/JointTrajectory (stamp 0: start now).

    Every field the trajectory has goes into its points: positions, velocities, accelerations
    and (``effort`` true) the effort feed-forward.  joint_trajectory_controller accepts
    ``effort`` only with an effort command interface (and adds it to its PID's command
    there); for a position or velocity controller pass ``effort=False``."""
    msg = JT() if msg is None else msg
    msg.joint_names = list(traj.joint_names)
    pts = []
    for k in range(traj.num_points):
        p = JointTrajectoryPoint()
        p.positions = [float(x) for x in traj.positions[k]]
        if traj.velocities is not None:
            p.velocities = [float(x) for x in traj.velocities[k]]
        if traj.accelerations is not None:
            p.accelerations = [float(x) for x in traj.accelerations[k]]
        if effort and traj.efforts is not None:
            p.effort = [float(x) for x in traj.efforts[k]]
        seconds_to_duration(traj.times[k], p.time_from_start)
        pts.append(p)
    msg.points = pts
    return msg


def trajectory_from_msg(
    msg: JT, joint_names: Sequence[str], current_q: Sequence[float] | np.ndarray
) -> tuple[JointTrajectory, int]:
    """trajectory_msgs/JointTrajectory -> (gauge_ros.trajectory.JointTrajectory, start stamp ns).

    ``joint_names``: the robot's joints (``current_q`` in that order).  Like
    joint_trajectory_controller: a trajectory whose first point lies after t = 0 starts from
    the current position (prepended at t = 0 with zero velocity).  Raises
    :class:`~gauge_ros.errors.BadInputError` / :class:`~gauge_ros.errors.UnknownJointError`.
    """
    names = list(msg.joint_names)
    if not names:
        raise BadInputError('joint_trajectory without joint_names')
    index = {n: i for i, n in enumerate(joint_names)}
    unknown = [n for n in names if n not in index]
    if unknown:
        raise UnknownJointError(f'joint_trajectory names joints the robot does not have: {unknown}')
    pts = list(msg.points)
    if not pts:
        raise BadInputError('joint_trajectory without points')
    n = len(names)
    times = [duration_to_seconds(p.time_from_start) for p in pts]
    pos = [list(p.positions) for p in pts]
    if any(len(p) != n for p in pos):
        raise BadInputError(f'joint_trajectory: every point needs {n} positions')
    has_v = all(len(p.velocities) == n for p in pts)
    has_a = has_v and all(len(p.accelerations) == n for p in pts)
    if not has_v and any(len(p.velocities) for p in pts):
        raise BadInputError(
            f'joint_trajectory: velocities must be given for every point ({n} each) or none'
        )
    has_e = all(len(p.effort) == n for p in pts)
    vel = [list(p.velocities) for p in pts] if has_v else None
    acc = [list(p.accelerations) for p in pts] if has_a else None
    eff = [list(p.effort) for p in pts] if has_e else None
    if times[0] > 0.0:
        q0 = [float(current_q[index[nm]]) for nm in names]
        times.insert(0, 0.0)
        pos.insert(0, q0)
        if vel is not None:
            vel.insert(0, [0.0] * n)
        if acc is not None:
            acc.insert(0, [0.0] * n)
        if eff is not None:
            eff.insert(0, [0.0] * n)
    traj = JointTrajectory(
        names,
        np.array(times),
        np.array(pos, dtype=float),
        None if vel is None else np.array(vel, dtype=float),
        None if acc is None else np.array(acc, dtype=float),
        None if eff is None else np.array(eff, dtype=float),
    )
    return traj, stamp_to_ns(msg.header.stamp)


# --------------------------------------------------------------------------------------------
# control_msgs/action/FollowJointTrajectory (ros2_control's joint_trajectory_controller route)


class TrajectoryGoalError(ValueError):
    """A FollowJointTrajectory goal that joint_trajectory_controller would not execute:
    ``code`` is the FollowJointTrajectory.Result error code (INVALID_JOINTS, INVALID_GOAL,
    OLD_HEADER_TIMESTAMP), the message the one-line ``error_string``."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = int(code)


def validate_trajectory_goal(
    msg: JT,
    controller_joints: Sequence[str],
    now_ns: int,
    allow_partial: bool = False,
    effort_interface: bool = False,
) -> int:
    """Check a trajectory_msgs/JointTrajectory of a FollowJointTrajectory goal by
    joint_trajectory_controller's rules (``validate_trajectory_msg``); raise
    :class:`TrajectoryGoalError` with the JTC error code, else return the start stamp (ns,
    0 = start now).

    * joint names: not empty, none repeated, all the controller's (INVALID_JOINTS); all of
      them unless ``allow_partial`` (``allow_partial_joints_goal``, INVALID_JOINTS);
    * points: at least one, ``time_from_start`` strictly increasing, ``positions`` as many as
      joints, ``velocities`` / ``accelerations`` empty or as many, ``effort`` empty (or, with
      ``effort_interface``: a controller with an effort command interface, empty or as
      many), all finite (INVALID_GOAL);
    * a non-zero header stamp whose last point lies before ``now_ns`` (OLD_HEADER_TIMESTAMP).
    """
    bad_joints, bad_goal = FJT.Result.INVALID_JOINTS, FJT.Result.INVALID_GOAL
    names = list(msg.joint_names)
    if not names:
        raise TrajectoryGoalError(bad_joints, 'empty joint_names')
    known = set(controller_joints)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise TrajectoryGoalError(
            bad_joints, f"joints {unknown} are not the controller's {list(controller_joints)}"
        )
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise TrajectoryGoalError(bad_joints, f'joints {repeated} named more than once')
    if not allow_partial and len(names) != len(known):
        missing = [j for j in controller_joints if j not in set(names)]
        raise TrajectoryGoalError(
            bad_joints, f'joints {missing} missing (allow_partial_joints_goal is false)'
        )
    pts = list(msg.points)
    if not pts:
        raise TrajectoryGoalError(bad_goal, 'empty trajectory (no points)')
    n = len(names)
    fields = ('velocities', 'accelerations', 'effort')
    prev = -1.0
    for i, p in enumerate(pts):
        t = duration_to_seconds(p.time_from_start)
        if i > 0 and not t > prev:
            raise TrajectoryGoalError(
                bad_goal, f'time_from_start of points {i - 1} and {i} is not strictly increasing'
            )
        prev = t
        if len(p.positions) != n:
            raise TrajectoryGoalError(
                bad_goal, f'point {i}: {len(p.positions)} positions for {n} joints'
            )
        if len(p.effort) and not effort_interface:
            raise TrajectoryGoalError(
                bad_goal,
                f'point {i}: effort is only supported for controllers using the effort '
                f'command interface',
            )
        for field in fields:
            k = len(getattr(p, field))
            if k not in (0, n):
                raise TrajectoryGoalError(bad_goal, f'point {i}: {k} {field} for {n} joints')
        vals = [*p.positions, *p.velocities, *p.accelerations, *p.effort]
        if not all(np.isfinite(vals)):
            raise TrajectoryGoalError(bad_goal, f'point {i}: values not finite')
    for field in fields:
        given = [len(getattr(p, field)) > 0 for p in pts]
        if any(given) and not all(given):
            raise TrajectoryGoalError(bad_goal, f'{field} given for some points but not all')
    start_ns = stamp_to_ns(msg.header.stamp)
    end_ns = start_ns + int(round(prev * 1e9))
    if start_ns != 0 and end_ns < now_ns:
        raise TrajectoryGoalError(
            FJT.Result.OLD_HEADER_TIMESTAMP,
            f'trajectory ends in the past ({(now_ns - end_ns) * 1e-9:.3f} s ago)',
        )
    return start_ns


def joint_tolerances(
    entries: Iterable[JointTolerance],
    joint_names: Sequence[str],
    default: tuple[float, float, float],
) -> np.ndarray:
    """control_msgs/JointTolerance[] -> (n, 3) array (position, velocity, acceleration) per
    joint of ``joint_names``, JTC's rule: a joint without an entry, or an entry value 0, takes
    ``default``; a negative value is no tolerance (stored as 0 = not checked).  Raises
    :class:`TrajectoryGoalError` (INVALID_JOINTS) for an entry naming an unknown joint."""
    index = {n: i for i, n in enumerate(joint_names)}
    tol = np.tile(np.asarray(default, dtype=float), (len(joint_names), 1))
    for e in entries:
        if e.name not in index:
            raise TrajectoryGoalError(
                FJT.Result.INVALID_JOINTS, f'tolerance for unknown joint {e.name!r}'
            )
        for k, v in enumerate((e.position, e.velocity, e.acceleration)):
            if v < 0:
                tol[index[e.name], k] = 0.0
            elif v > 0:
                tol[index[e.name], k] = float(v)
    return tol


def trajectory_goals(
    traj: JointTrajectory,
    controllers: Mapping[str, Sequence[str]],
    path_tolerance: float = 0.0,
    goal_tolerance: float = 0.0,
    goal_time: float = 0.0,
    effort: bool = False,
) -> dict[str, Any]:
    """gauge_ros JointTrajectory -> {controller: FollowJointTrajectory.Goal}, one goal per
    controller with its joints (as MoveIt splits a plan); ``controllers``: {name: [joints]}.
    Joints of no controller are left out; a controller with none of the trajectory's joints
    gets no goal.  Position tolerances (rad or m) on every joint; 0 = the controller's
    default.  ``effort``: send the trajectory's effort feed-forward too (controllers with an
    effort command interface only: joint_trajectory_controller rejects it otherwise)."""
    col = {n: i for i, n in enumerate(traj.joint_names)}
    goals = {}
    for name, joints in controllers.items():
        js = [j for j in joints if j in col]
        if not js:
            continue
        c = [col[j] for j in js]
        part = JointTrajectory(
            js,
            traj.times,
            traj.positions[:, c],
            None if traj.velocities is None else traj.velocities[:, c],
            None if traj.accelerations is None else traj.accelerations[:, c],
            None if traj.efforts is None else traj.efforts[:, c],
        )
        g = FJT.Goal()
        trajectory_to_msg(part, g.trajectory, effort=effort)
        if path_tolerance > 0:
            g.path_tolerance = [JointTolerance(name=j, position=float(path_tolerance)) for j in js]
        if goal_tolerance > 0:
            g.goal_tolerance = [JointTolerance(name=j, position=float(goal_tolerance)) for j in js]
        seconds_to_duration(goal_time, g.goal_time_tolerance)
        goals[name] = g
    return goals
