"""Synthetic joint_states bags of the falling cat (replay tests): a smooth closed-form motion,
optionally tampered with message by message.

Stamps are ``T0 + k DT`` (500 Hz), log times 1 us later; the robot_description is logged at
``T0 - 1``.
"""

from __future__ import annotations

import functools

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gauge_ros.io import BagWriter
from gauge_ros.io import qos as qosmod
from gauge_ros.model import FreeFloatingModel, resolve_robot

__all__ = ['DT', 'T0', 'falling_cat', 'make_bag', 'motion']

T0 = 1_700_000_000_000_000_000
"""Header stamp (ns) of the first joint sample."""
DT = 2_000_000
"""Sample period (ns)."""


@functools.cache
def falling_cat() -> tuple[str, FreeFloatingModel]:
    """(URDF text, model) of the falling cat, built once per session (only read by callers)."""
    xml = resolve_robot('falling_cat').read_text()
    return xml, FreeFloatingModel.from_urdf_string(xml)


def motion(model, k):
    """(q, qdot) of sample ``k``: every joint ``0.3 sin(2 pi 0.8 t + j)``, t = k DT."""
    t = k * DT * 1e-9
    n = model.n
    q = model.neutral() + 0.3 * np.sin(2 * np.pi * 0.8 * t + np.arange(n))
    qd = 0.3 * 2 * np.pi * 0.8 * np.cos(2 * np.pi * 0.8 * t + np.arange(n))
    return q, qd


def make_bag(
    path, n=300, description='good', tamper=None, topic='/joint_states', chunk_size=768 * 1024
):
    """A synthetic log of ``n`` samples of :func:`motion` on ``topic``.

    Args:
        path: bag directory to write.
        n: number of joint samples.
        description: ``'good'`` (the cat's URDF), other text to log as the robot_description,
            or None for no robot_description topic.
        tamper: ``tamper(k, msg) -> msg | None`` edits or drops message k.
        topic: the JointState topic.
        chunk_size: MCAP chunk size (bytes).

    Returns:
        ``path``.
    """
    xml, model = falling_cat()
    with BagWriter(path, chunk_size=chunk_size) as w:
        if description is not None:
            w.add_topic(
                '/robot_description',
                'std_msgs/msg/String',
                qos_profiles=[qosmod.default_profile(durability='transient_local')],
            )
            w.write_message(
                '/robot_description',
                String(data=xml if description == 'good' else description),
                T0 - 1,
            )
        w.add_topic(topic, 'sensor_msgs/msg/JointState')
        for k in range(n):
            q, qd = motion(model, k)
            m = JointState(name=list(model.joint_names), position=q.tolist(), velocity=qd.tolist())
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(T0 + k * DT, 10**9)
            if tamper is not None:
                m = tamper(k, m)
                if m is None:
                    continue
            w.write_message(topic, m, T0 + k * DT + 1000)
    return path
