"""Issue 3 "Done when": MuJoCo (independent physics) vs the gauge core along MEASURED joints.

A bundled robot floats in MuJoCo with zero gravity (RK4, 2e-4 s), its joints servo-driven
through two shape loops.  The joint positions and velocities MuJoCo reports at 500 Hz are fed
to the gauge core (``integrate_shape_path`` with the Pinocchio model's connection A(q)); the
predicted base attitude must match MuJoCo's base attitude to <= 1e-3 degrees.  The loops turn
the base by tens of degrees, so a sign, frame or inertia error fails by orders of magnitude.
"""

import numpy as np
import pytest

from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import AttitudeIntegrator, integrate_shape_path
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.sim import FreeFloatingSim, circle_loop

TOL_DEG = 1e-3
CASES = {
    # robot: (joint a, joint b, amplitude rad, period s)
    'falling_cat': ('spine_pitch', 'spine_yaw', 0.6, 1.0),
    'satellite_arm': ('arm_joint1', 'arm_joint2', 0.9, 2.0),
}
OMEGA0 = np.array([0.05, -0.1, 0.2])  # rad/s, an initial tumble (L != 0)

_cache = {}


def _run(robot, omega0):
    key = (robot, omega0 is not None)
    if key in _cache:
        return _cache[key]
    xml = resolve_robot(robot).read_text()
    model = FreeFloatingModel.from_urdf_string(xml)
    sim = FreeFloatingSim(xml, timestep=2e-4, gravity=(0, 0, 0), base_angular_velocity=omega0)
    assert sim.joint_names == model.joint_names
    ja, jb, amp, period = CASES[robot]
    traj = circle_loop(
        sim.joint_names,
        ja,
        jb,
        amplitude=amp,
        period=period,
        loops=2,
        q0=sim.joint_positions(),
        rate_hz=50.0,
    )
    sim.set_trajectory(traj)
    rec = sim.record(traj.duration + 0.2, rate_hz=500.0)
    _cache[key] = (model, sim, traj, rec)
    return _cache[key]


def _angles_deg(Ra, Rb):
    return np.degrees([so3.angle_between(a, b) for a, b in zip(Ra, Rb)])


@pytest.mark.parametrize('robot', sorted(CASES))
def test_zero_momentum_attitude_matches_mujoco(robot):
    model, sim, traj, rec = _run(robot, None)
    R_mj = rec.rotations()
    # the motion really turns the base (so the check has teeth) and L stayed ~0
    turned = np.degrees(so3.angle_between(R_mj[0], R_mj[-1]))
    assert turned > 2.0
    assert np.abs(rec.angular_momentum).max() < 1e-6
    # servo lag exists, but we predict along the measured joints, not the commanded ones
    R_core = integrate_shape_path(model.connection, rec.t, rec.q, rec.qdot, R0=R_mj[0])
    err = _angles_deg(R_core, R_mj)
    print(f'{robot}: turned {turned:.3f} deg, max mismatch {err.max():.2e} deg')
    assert err.max() <= TOL_DEG
    # and the prediction is not trivially zero: without the loop's geometric phase it would fail
    assert np.degrees(so3.angle_between(R_core[-1], np.eye(3))) > 0.5


@pytest.mark.parametrize('robot', sorted(CASES))
def test_nonzero_momentum_imu_start_matches_mujoco(robot):
    """L != 0 set IMU-style: L = R0 I^S (omega_measured + Omega) from the first sample."""
    model, sim, traj, rec = _run(robot, OMEGA0)
    R_mj = rec.rotations()
    g0 = model.gauge_terms(rec.q[0], rec.qdot[0])
    L_imu = R_mj[0] @ g0.locked_inertia @ (rec.base_angular_velocity[0] + g0.Omega)
    # MuJoCo's own angular momentum about the CoM agrees and is conserved
    np.testing.assert_allclose(L_imu, rec.angular_momentum[0], rtol=1e-9, atol=1e-12)
    drift = np.abs(rec.angular_momentum - rec.angular_momentum[0]).max()
    assert drift < 1e-6 * np.linalg.norm(L_imu) + 1e-9
    R_core = integrate_shape_path(
        model.connection,
        rec.t,
        rec.q,
        rec.qdot,
        inertia=model.locked_inertia,
        angular_momentum=L_imu,
        R0=R_mj[0],
    )
    err = _angles_deg(R_core, R_mj)
    turned = np.degrees(so3.angle_between(R_mj[0], R_mj[-1]))
    print(f'{robot} with L: turned {turned:.3f} deg, max mismatch {err.max():.2e} deg')
    assert turned > 5.0
    assert err.max() <= TOL_DEG


def test_streaming_integrator_tracks_mujoco_live():
    """The live path (AttitudeIntegrator.push per JointState sample, Omega and I^S only) against
    MuJoCo, to the same 1e-3 degrees (the issue-4 node target is 0.05 degrees)."""
    model, sim, traj, rec = _run('falling_cat', OMEGA0)
    R_mj = rec.rotations()
    integ = AttitudeIntegrator(R0=R_mj[0])
    g = model.gauge_terms(rec.q[0], rec.qdot[0])
    integ.set_angular_momentum_from_body_rate(
        rec.base_angular_velocity[0], g.locked_inertia, g.Omega
    )
    err = []
    for k in range(len(rec.t)):
        g = model.gauge_terms(rec.q[k], rec.qdot[k])
        R = integ.push(rec.t[k], g.Omega, g.locked_inertia)
        err.append(np.degrees(so3.angle_between(R, R_mj[k])))
    print(f'streaming falling_cat with L: max mismatch {max(err):.2e} deg')
    assert max(err) <= TOL_DEG
    np.testing.assert_allclose(integ.omega, rec.base_angular_velocity[-1], atol=1e-3)


def test_prediction_is_sensitive_to_the_joint_path():
    """Sanity: the predictor is sensitive to the joint path (a wrong path gives a wrong answer)."""
    model, sim, traj, rec = _run('falling_cat', None)
    R_mj = rec.rotations()
    q_bad = rec.q.copy()
    q_bad[:, 1] *= 0.98  # 2 % smaller loop in one joint
    R_bad = integrate_shape_path(model.connection, rec.t, q_bad, rec.qdot * [1.0, 0.98], R0=R_mj[0])
    assert _angles_deg(R_bad, R_mj).max() > 100 * TOL_DEG
