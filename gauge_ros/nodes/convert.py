"""Conversions between ROS messages and numpy.  One place for the two quaternion orders.

Inside gauge_ros quaternions are numpy arrays in (w, x, y, z) order; ROS messages store
(x, y, z, w).  Stamps are integer nanoseconds inside, builtin_interfaces/Time outside;
durations (``time_from_start``) float seconds inside.  Joint trajectories:
:class:`gauge_ros.trajectory.JointTrajectory` inside, trajectory_msgs/JointTrajectory outside.
A function that takes a message ``msg``/``stamp`` writes into it (no allocation, for the
per-sample paths); without one it builds a new message.
"""

from __future__ import annotations

import numpy as np


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> int nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp=None):
    """int nanoseconds -> builtin_interfaces/Time (written into ``stamp`` when given)."""
    if stamp is None:
        from builtin_interfaces.msg import Time

        stamp = Time()
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
    return stamp


def duration_to_seconds(d) -> float:
    """builtin_interfaces/Duration -> float seconds."""
    return d.sec + d.nanosec * 1e-9


def seconds_to_duration(t: float, msg=None):
    """float seconds -> builtin_interfaces/Duration (rounded to the nanosecond)."""
    if msg is None:
        from builtin_interfaces.msg import Duration

        msg = Duration()
    msg.sec, msg.nanosec = divmod(int(round(float(t) * 1e9)), 1_000_000_000)
    return msg


def quat_msg_to_wxyz(q) -> np.ndarray:
    return np.array([q.w, q.x, q.y, q.z], dtype=float)


def wxyz_to_quat_msg(wxyz, msg=None):
    from geometry_msgs.msg import Quaternion

    msg = Quaternion() if msg is None else msg
    msg.w, msg.x, msg.y, msg.z = (float(v) for v in wxyz)
    return msg


def fill_transform(msg, translation, rotation_wxyz) -> None:
    """geometry_msgs/Transform <- translation (3,) and quaternion wxyz (stored x, y, z, w)."""
    x, y, z = (float(v) for v in translation)
    tr = msg.translation
    tr.x, tr.y, tr.z = x, y, z
    w, qx, qy, qz = (float(v) for v in rotation_wxyz)
    r = msg.rotation
    r.x, r.y, r.z, r.w = qx, qy, qz, w


def vector3_to_array(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


def array_to_vector3(a, msg=None):
    from geometry_msgs.msg import Vector3

    msg = Vector3() if msg is None else msg
    msg.x, msg.y, msg.z = (float(v) for v in a)
    return msg


def array_to_point(a, msg=None):
    from geometry_msgs.msg import Point

    msg = Point() if msg is None else msg
    msg.x, msg.y, msg.z = (float(v) for v in a)
    return msg


def trajectory_to_msg(traj, msg=None):
    """gauge_ros JointTrajectory -> trajectory_msgs/JointTrajectory (stamp 0: start now)."""
    from trajectory_msgs.msg import JointTrajectory as JT
    from trajectory_msgs.msg import JointTrajectoryPoint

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
        seconds_to_duration(traj.times[k], p.time_from_start)
        pts.append(p)
    msg.points = pts
    return msg


def trajectory_from_msg(msg, joint_names, current_q):
    """trajectory_msgs/JointTrajectory -> (gauge_ros.trajectory.JointTrajectory, start stamp ns).

    ``joint_names``: the robot's joints (``current_q`` in that order).  Like
    joint_trajectory_controller: a trajectory whose first point lies after t = 0 starts from
    the current position (prepended at t = 0 with zero velocity).  Raises
    :class:`~gauge_ros.errors.BadInputError` / :class:`~gauge_ros.errors.UnknownJointError`.
    """
    from gauge_ros.errors import BadInputError, UnknownJointError
    from gauge_ros.trajectory import JointTrajectory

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
    vel = [list(p.velocities) for p in pts] if has_v else None
    acc = [list(p.accelerations) for p in pts] if has_a else None
    if times[0] > 0.0:
        q0 = [float(current_q[index[nm]]) for nm in names]
        times.insert(0, 0.0)
        pos.insert(0, q0)
        if vel is not None:
            vel.insert(0, [0.0] * n)
        if acc is not None:
            acc.insert(0, [0.0] * n)
    traj = JointTrajectory(
        names,
        np.array(times),
        np.array(pos, dtype=float),
        None if vel is None else np.array(vel, dtype=float),
        None if acc is None else np.array(acc, dtype=float),
    )
    return traj, stamp_to_ns(msg.header.stamp)
