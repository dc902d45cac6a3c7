"""MuJoCo runs written as bags, with bad messages put in on purpose (play and replay tests)."""

from __future__ import annotations

from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gauge_ros.io import BagWriter
from gauge_ros.io import qos as qosmod
from gauge_ros.model import resolve_robot
from gauge_ros.nodes.convert import ns_to_stamp
from gauge_ros.sim import FreeFloatingSim, circle_loop

T0_NS = 1_700_000_000_000_000_000
"""First joint-state stamp of :func:`sim_joint_bag`."""


def cat_circle_sim(rate_hz, spin=None, loops=1, tail_s=0.1):
    """The falling cat in MuJoCo (zero gravity, 0.2 ms steps; ``spin``: initial base rate,
    root-link axes) running ``loops`` circles of the spine (pitch/yaw, 0.6 rad, 1 s each),
    recorded at ``rate_hz`` until ``tail_s`` after they end: (URDF text, the
    :class:`gauge_ros.sim.FreeFloatingSim`, its :class:`gauge_ros.sim.SimRecord`)."""
    xml = resolve_robot('falling_cat').read_text()
    sim = FreeFloatingSim(xml, timestep=2e-4, gravity=(0, 0, 0), base_angular_velocity=spin)
    traj = circle_loop(
        sim.joint_names,
        'spine_pitch',
        'spine_yaw',
        amplitude=0.6,
        period=1.0,
        loops=loops,
        q0=sim.joint_positions(),
        rate_hz=50.0,
    )
    sim.set_trajectory(traj)
    return xml, sim, sim.record(traj.duration + tail_s, rate_hz=rate_hz)


def cat_circle_record(rate_hz, spin=None):
    """One circle of :func:`cat_circle_sim`, recorded until 0.1 s after it ends: (URDF text,
    the :class:`gauge_ros.sim.SimRecord`)."""
    xml, _sim, rec = cat_circle_sim(rate_hz, spin)
    return xml, rec


def sim_joint_bag(path, gap_s=1.5, bad=False, more_bad=False):
    """A MuJoCo run as a bag: robot_description, then (after ``gap_s``) 500 Hz joint_states
    (falling cat, zero gravity, one circle of the spine; header stamp = sim time, log time
    0.1 ms later).  Returns the :class:`gauge_ros.sim.SimRecord`.

    ``bad``: also a NaN sample after sample 100, sample 200 with an extra joint the URDF lacks
    (``tail``) and a sample stamped 5 periods back after sample 300.
    ``more_bad``: also a repeat of sample 150's stamp after it, a message after sample 250 with
    one position fewer than names, a message after sample 260 with no joint of the model, and
    sample 350 with no header stamp (its log time is its stamp offline)."""
    xml, rec = cat_circle_record(500.0)
    t0 = T0_NS
    with BagWriter(path) as w:
        w.add_topic(
            '/robot_description',
            'std_msgs/msg/String',
            qos_profiles=[qosmod.default_profile(durability='transient_local')],
        )
        w.add_topic(
            '/joint_states', 'sensor_msgs/msg/JointState', qos_profiles=[qosmod.default_profile()]
        )
        w.write_message('/robot_description', String(data=xml), t0 - int(gap_s * 1e9))
        names = list(rec.joint_names)
        js = JointState(name=names)
        for k in range(len(rec.t)):
            ns = t0 + int(round(rec.t[k] * 1e9))
            ns_to_stamp(ns, js.header.stamp)
            if more_bad and k == 350:
                js.header.stamp.sec, js.header.stamp.nanosec = 0, 0
            js.name = names + ['tail'] if bad and k == 200 else names
            extra = [0.0] if bad and k == 200 else []
            js.position = rec.q[k].tolist() + extra
            js.velocity = rec.qdot[k].tolist() + extra
            w.write_message('/joint_states', js, ns + 100_000)
            if bad and k in (100, 300):
                off = 1_000_000 if k == 100 else -5 * 2_000_000
                m = JointState(name=names, position=[float('nan')] * len(names))
                if k == 300:
                    m.position = rec.q[k - 5].tolist()
                ns_to_stamp(ns + off, m.header.stamp)
                w.write_message('/joint_states', m, ns + 200_000)
            if more_bad and k in (150, 250, 260):
                m = JointState(name=names, position=rec.q[k].tolist())
                if k == 250:
                    m.position = rec.q[k].tolist()[:-1]
                if k == 260:
                    m.name = ['no_such_joint']
                    m.position = [0.0]
                ns_to_stamp(ns if k == 150 else ns + 1_000_000, m.header.stamp)
                w.write_message('/joint_states', m, ns + 200_000)
    return rec
