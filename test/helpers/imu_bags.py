"""A MuJoCo run with a noisy, biased gyro written as a bag (causal imu replay and play tests)."""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from gauge_ros.io import BagWriter
from gauge_ros.io import qos as qosmod
from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes.convert import ns_to_stamp

from .sim_bags import cat_circle_record

T0_NS = 1_700_000_000_000_000_000
"""First joint-state stamp of :func:`sim_imu_bag`."""

NOISE = 0.002  # rad/s per gyro sample (white)
BIAS = np.array([0.003, -0.003, 0.003])  # rad/s, imu (root link) axes


def sim_imu_bag(path, seed=3, spin=(0.3, -0.2, 0.15), gap_s=1.5, bad=False):
    """Falling cat, zero gravity, the base tumbling (``spin``, root-link axes: L != 0) while
    the spine runs one circle: MuJoCo sampled at 1 kHz; the even samples are 500 Hz
    joint_states, the odd ones 500 Hz imu (gyro = MuJoCo's root-link rate + white noise
    ``NOISE`` + bias ``BIAS``, frame_id the root link), so each imu sample lies half way
    between two joint samples.  Log time = stamp + 0.1 ms; robot_description 1.5 s before.
    Returns (the :class:`gauge_ros.sim.SimRecord` of the joint samples' times, and the
    record's rotations at those samples)."""
    xml, rec = cat_circle_record(1000.0, spin=spin)
    rng = np.random.default_rng(seed)
    root = FreeFloatingModel.from_urdf_string(xml).root_link
    with BagWriter(path) as w:
        w.add_topic(
            '/robot_description',
            'std_msgs/msg/String',
            qos_profiles=[qosmod.default_profile(durability='transient_local')],
        )
        w.add_topic(
            '/joint_states', 'sensor_msgs/msg/JointState', qos_profiles=[qosmod.default_profile()]
        )
        w.add_topic('/imu', 'sensor_msgs/msg/Imu', qos_profiles=[qosmod.default_profile()])
        w.write_message('/robot_description', String(data=xml), T0_NS - int(gap_s * 1e9))
        names = list(rec.joint_names)
        js = JointState(name=names)
        imu = Imu()
        imu.header.frame_id = root
        for k in range(len(rec.t)):
            ns = T0_NS + int(round(rec.t[k] * 1e9))
            if k % 2 == 0:
                ns_to_stamp(ns, js.header.stamp)
                js.position = rec.q[k].tolist()
                js.velocity = rec.qdot[k].tolist()
                w.write_message('/joint_states', js, ns + 100_000)
                if bad and k == 300:
                    w.write_message('/joint_states', js, ns + 200_000)
            else:
                ns_to_stamp(ns, imu.header.stamp)
                g = rec.base_angular_velocity[k] + BIAS + NOISE * rng.standard_normal(3)
                a = imu.angular_velocity
                a.x, a.y, a.z = (float(v) for v in g)
                if bad and k == 201:
                    a.y = float('nan')
                w.write_message('/imu', imu, ns + 100_000)
    joint = slice(0, None, 2)
    stamps = T0_NS + np.round(rec.t[joint] * 1e9).astype(np.int64)
    return stamps, rec.rotations()[joint]
