"""MuJoCo's base attitude as the independent reference of the replay and estimation tests, and
a MuJoCo run written as a bag with our writer.

:func:`write_sim_bag` writes what a recorded robot logs: robot_description (optional, 0.1 s
before the first sample), joint_states stamped with sim time (log time +0.2 ms; velocities
optional), ``/sim/ground_truth`` (optional, +0.3 ms) and a gyro on ``/imu`` (optional, +0.25
ms), each sample's header stamp ``T0_NS + t``.
"""

from __future__ import annotations

import numpy as np
from nav_msgs.msg import Odometry
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from gauge_ros.io import BagWriter
from gauge_ros.io import qos as qosmod

__all__ = ['T0_NS', 'relative_truth', 'relative_truth_quat', 'write_sim_bag']

T0_NS = 1_700_000_000_000_000_000
"""Header stamp (ns) of sim time 0 in :func:`write_sim_bag`."""


def relative_truth(rec):
    """MuJoCo's base attitude relative to the first sample, ``R_0^T R_k``: (N, 3, 3)."""
    R = rec.rotations()
    return np.einsum('ji,njk->nik', R[0], R)


def relative_truth_quat(rec):
    """:func:`relative_truth` as wxyz quaternions (N, 4)."""
    return Rotation.from_matrix(relative_truth(rec)).as_quat()[:, [3, 0, 1, 2]]


def write_sim_bag(path, rec, *, xml=None, root='', velocities=True, ground_truth=True, gyro=None):
    """Write the :class:`gauge_ros.sim.SimRecord` ``rec`` as a bag at ``path``.

    Args:
        path: bag directory to write.
        rec: the MuJoCo run.
        xml: URDF text logged as a latched robot_description (None: no such topic).
        root: the root link: the frame_id of the gyro and child frame of the ground truth.
        velocities: write the joint velocities (else positions only).
        ground_truth: write MuJoCo's base attitude on ``/sim/ground_truth``.
        gyro: (N, 3) gyro samples written on ``/imu`` (None: no IMU topic).
    """
    with BagWriter(path) as w:
        if xml is not None:
            w.add_topic(
                '/robot_description',
                'std_msgs/msg/String',
                qos_profiles=[qosmod.default_profile(durability='transient_local')],
            )
            w.write_message('/robot_description', String(data=xml), T0_NS - 10**8)
        js = JointState(name=list(rec.joint_names))
        gt = Odometry()
        gt.header.frame_id, gt.child_frame_id = 'world', root
        for k in range(len(rec.t)):
            ns = T0_NS + int(round(rec.t[k] * 1e9))
            js.header.stamp.sec, js.header.stamp.nanosec = divmod(ns, 10**9)
            js.position = rec.q[k].tolist()
            js.velocity = rec.qdot[k].tolist() if velocities else []
            w.write_message('/joint_states', js, ns + 200_000)
            if ground_truth:
                gt.header.stamp = js.header.stamp
                o = gt.pose.pose.orientation
                o.w, o.x, o.y, o.z = map(float, rec.base_quaternion[k])
                w.write_message('/sim/ground_truth', gt, ns + 300_000)
            if gyro is not None:
                m = Imu()
                m.header.stamp, m.header.frame_id = js.header.stamp, root
                av = m.angular_velocity
                av.x, av.y, av.z = map(float, gyro[k])
                w.write_message('/imu', m, ns + 250_000)
