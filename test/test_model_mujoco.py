"""Independent physics: MuJoCo (zero gravity, RK4, 1e-4 s) vs the model's connection.

The robot floats freely with zero total angular momentum (base angular velocity set to
-A(q0) qdot0, base linear velocity so that the CoM is still); its unactuated joints swing
by the internal dynamics.  Integrating omega = -A(q) qdot (paper's cat equation) along
MuJoCo's *measured* joint trajectory must reproduce MuJoCo's base attitude.  MuJoCo is built
straight from the URDF (its own parser and its own inertia handling), so the test fails if the
model's masses, frames, signs or reference-frame conventions are wrong.
"""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from gauge_ros.gauge import attitude, so3
from gauge_ros.model import FreeFloatingModel


def mujoco_model(urdf_xml):
    spec = mujoco.MjSpec.from_string(urdf_xml)
    spec.worldbody.first_body().add_freejoint()
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.timestep = 1e-4
    spec.option.gravity = [0, 0, 0]
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return spec.compile()


@pytest.mark.parametrize(
    'name,qdot0,ref',
    [
        ('falling_cat', [2.0, -3.0], None),
        ('drone_arm', [3.0, 2.0], 'arm_link1'),
        ('satellite_arm', [0.8, -0.6, 0.9, 0.7, -1.0, 1.2, 1.5], None),
    ],
)
def test_free_floating_attitude_matches_mujoco(name, qdot0, ref):
    m = FreeFloatingModel.from_robot(name)
    mj = mujoco_model(m.urdf_xml)
    d = mujoco.MjData(mj)
    adr_q = [mj.joint(nm).qposadr[0] for nm in m.joint_names]
    adr_v = [mj.joint(nm).dofadr[0] for nm in m.joint_names]
    q0 = np.clip(m.neutral() + 0.3, m.lower * 0.8, m.upper * 0.8)
    qd0 = np.array(qdot0, dtype=float)
    w0 = -m.connection(q0) @ qd0
    # base linear velocity (root axes = world axes at t = 0) for zero linear momentum
    Ag = pin.computeCentroidalMap(m.pin_model, m.pin_model.createData(), m.pin_configuration(q0))
    vlin = -(Ag[0:3, 3:6] @ w0 + Ag[0:3, 6:] @ qd0) / m.total_mass
    d.qpos[:] = 0
    d.qpos[3] = 1.0
    d.qpos[adr_q] = q0
    d.qvel[:] = 0
    d.qvel[0:3] = vlin  # MuJoCo free joint: linear velocity in world axes
    d.qvel[3:6] = w0  # angular velocity in body axes
    d.qvel[adr_v] = qd0
    mujoco.mj_forward(mj, d)
    T, every = 0.6, 10  # samples at 1 kHz
    ts, qs, qds, Rs = [], [], [], []
    for k in range(int(round(T / mj.opt.timestep)) + 1):
        if k % every == 0:
            ts.append(d.time)
            qs.append(d.qpos[adr_q].copy())
            qds.append(d.qvel[adr_v].copy())
            Rs.append(so3.matrix_from_quat(d.qpos[3:7].copy()))
        mujoco.mj_step(mj, d)
    t, q, qd, R_mj = np.array(ts), np.array(qs), np.array(qds), np.array(Rs)
    assert np.ptp(q, axis=0).max() > 0.2  # the shape really moved
    R = attitude.integrate_shape_path(m.connection, t, q, qd)
    err = max(so3.angle_between(a, b) for a, b in zip(R, R_mj))
    turned = so3.angle_between(R_mj[-1], np.eye(3))
    assert turned > np.radians(5), np.degrees(turned)
    print(f"{name}: turned {np.degrees(turned):.3f} deg, max error {np.degrees(err):.2e} deg")
    assert np.degrees(err) < 1e-3, (np.degrees(err), np.degrees(turned))
    # the streaming hot path gives the same
    integ = attitude.AttitudeIntegrator()
    for tk, qk, qdk in zip(t, q, qd):
        integ.push(tk, m.gauge_terms(qk, qdk).Omega)
    assert np.degrees(so3.angle_between(integ.R, R_mj[-1])) < 1e-3
    if ref:  # another reference link: R_ref = R_root U(q)
        mr = m.with_reference_frame(ref)
        Rr = attitude.integrate_shape_path(mr.connection, t, q, qd, R0=mr.reference_rotation(q[0]))
        err_r = max(
            so3.angle_between(Rr[k], R_mj[k] @ mr.reference_rotation(q[k]))
            for k in range(0, len(t), 50)
        )
        assert np.degrees(err_r) < 1e-3
