"""Live nodes composed in the test process, and independent references for what they publish:
MuJoCo's locked inertia of a URDF and the closed form of a torque-free rigid rotation about a
principal axis.  Shared by the node input tests."""

from __future__ import annotations

import math

import mujoco
import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from gauge_ros.gauge import so3
from gauge_ros.nodes.convert import stamp_to_ns
from gauge_ros.nodes.lifecycle import BackgroundSpin
from helpers.ros import angle_deg
from helpers.ros import joint_state as js

__all__ = ["Nodes", "expm", "mujoco_locked_inertia", "rigid_rotation_check"]


class Nodes:
    """Our nodes composed in this process on one executor spun in a thread.

    Args:
        ctx: the rclpy context.
        classes: the node classes, each built once.
        overrides: ``(name, value)`` parameter overrides given to every node (after
            ``diagnostics_period = 0.1``).
    """

    def __init__(self, ctx, classes, overrides=()):
        params = [Parameter('diagnostics_period', value=0.1)] + [
            Parameter(k, value=v) for k, v in overrides
        ]
        self.nodes = [cls(context=ctx, parameter_overrides=params) for cls in classes]
        self.ex = SingleThreadedExecutor(context=ctx)
        for n in self.nodes:
            self.ex.add_node(n)
        self.spinner = BackgroundSpin(self.ex)

    def close(self):
        """Stop spinning and destroy the nodes."""
        self.spinner.stop(3.0)
        for n in self.nodes:
            self.ex.remove_node(n)
            n.destroy_node()


def mujoco_locked_inertia(urdf_xml, names, q):
    """(I^S about the total CoM in the root-link axes, total mass) by MuJoCo at joints ``q``
    (paper eq. (27): the bodies' inertias plus their point-mass parts about the CoM)."""
    spec = mujoco.MjSpec.from_string(urdf_xml)
    spec.worldbody.first_body().add_freejoint()
    mj = spec.compile()
    d = mujoco.MjData(mj)
    d.qpos[:] = 0.0
    d.qpos[3] = 1.0  # base at the identity: world axes are the root link's
    for name, v in zip(names, q):
        d.qpos[mj.joint(name).qposadr[0]] = v
    mujoco.mj_forward(mj, d)
    mass, x = mj.body_mass[1:], d.xipos[1:]
    c = mass @ x / mass.sum()
    I = np.zeros((3, 3))
    for mb, xb, Rb, Ib in zip(mass, x, d.ximat[1:], mj.body_inertia[1:]):
        R, r = Rb.reshape(3, 3), xb - c
        I += R @ np.diag(Ib) @ R.T + mb * (r @ r * np.eye(3) - np.outer(r, r))
    return I, float(mass.sum())


def expm(w):
    """exp([w]x), Rodrigues written out here (independent of the gauge core's so3.exp)."""
    th = np.linalg.norm(w)
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def rigid_rotation_check(node, probe, t_start, omega_expected, duration=1.0, rate=200.0):
    """Frozen shape, L on a principal axis: R(t) = R(t0) exp(t [omega]x) with omega = I^-1 L.

    Publishes the falling cat's joints at rest from ``t_start`` for ``duration`` s at ``rate``
    Hz and compares the attitudes the node published for the first and last stamps.

    Args:
        node: the gauge node under test (unused; kept for the callers' symmetry).
        probe: the :class:`gauge_ros.nodes.observer.Observer` that publishes and listens.
        t_start: the first stamp (s).
        omega_expected: the body rate (rad/s) the closed form predicts.
        duration: seconds of stamps published.
        rate: stamps per second.

    Returns:
        The angle (deg) between the node's end attitude and the closed form's.
    """
    names = ['spine_pitch', 'spine_yaw']
    stamps = []
    for k in range(int(duration * rate) + 1):
        m = js(names, [0.0, 0.0], [0.0, 0.0], t=t_start + k / rate)
        stamps.append(stamp_to_ns(m.header.stamp))
        probe.pub_js.publish(m)
    assert probe.wait(lambda: stamps[-1] in probe.attitude, timeout=20)
    R0 = so3.matrix_from_quat(probe.attitude[stamps[0]])
    R1 = so3.matrix_from_quat(probe.attitude[stamps[-1]])
    return angle_deg(R1, R0 @ expm(np.asarray(omega_expected) * duration))
