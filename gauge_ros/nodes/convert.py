"""Conversions between ROS messages and numpy.  One place for the two quaternion orders.

Inside gauge_ros quaternions are numpy arrays in (w, x, y, z) order; ROS messages store
(x, y, z, w).  Stamps are integer nanoseconds inside, builtin_interfaces/Time outside.
"""

from __future__ import annotations

import numpy as np


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp=None):
    from builtin_interfaces.msg import Time

    stamp = Time() if stamp is None else stamp
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
    return stamp


def quat_msg_to_wxyz(q) -> np.ndarray:
    return np.array([q.w, q.x, q.y, q.z], dtype=float)


def wxyz_to_quat_msg(wxyz, msg=None):
    from geometry_msgs.msg import Quaternion

    msg = Quaternion() if msg is None else msg
    msg.w, msg.x, msg.y, msg.z = (float(v) for v in wxyz)
    return msg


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
