"""FreeFloatingSim as honest hardware: servo torques clamped at the URDF effort limits, URDF
joint damping and friction kept, an optional payload the URDF does not know about.  Checked
against the URDF text, Pinocchio's reading of it and closed forms (momentum, mass, CoM)."""

import numpy as np
import pytest
from helpers.robots import urdf_text

from gauge_ros.errors import BadInputError
from gauge_ros.gauge import so3
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.sim import FreeFloatingSim, circle_loop


def test_urdf_effort_damping_friction_are_kept():
    """hextilt: <limit effort> 1, 1, 0.3, 0.3, 0.3 N m and <dynamics damping=0.1 friction=0.1>
    (URDF text), as Pinocchio reads them too."""
    sim = FreeFloatingSim(urdf_text('hextilt'))
    m = FreeFloatingModel.from_urdf_file(resolve_robot('hextilt'))
    np.testing.assert_array_equal(sim.effort_limit, [1.0, 1.0, 0.3, 0.3, 0.3])
    np.testing.assert_array_equal(sim.joint_damping, 0.1)
    np.testing.assert_array_equal(sim.joint_friction, 0.1)
    np.testing.assert_array_equal(m.effort_limit, sim.effort_limit)
    np.testing.assert_array_equal(m.joint_damping, sim.joint_damping)
    np.testing.assert_array_equal(m.joint_friction, sim.joint_friction)
    ideal = FreeFloatingSim(
        urdf_text('hextilt'), effort_limits=False, joint_damping=0, joint_friction=0
    )
    assert np.all(np.isinf(ideal.effort_limit))
    assert not ideal.joint_damping.any() and not ideal.joint_friction.any()
    with pytest.raises(BadInputError, match='joint_damping'):
        FreeFloatingSim(urdf_text('hextilt'), joint_damping=-1.0)


def test_effort_clamp_bounds_the_servo_torque():
    """The satellite-arm loop needs 167 N m at arm_joint2 (unclamped run); clamped, no joint
    torque exceeds its 100 N m URDF limit, the joint lags, and momentum stays zero (the clamp is
    on internal torques)."""
    traj_args = dict(amplitude=0.8, period=2.0, loops=1)
    peak = {}
    for clamp in (False, True):
        sim = FreeFloatingSim(urdf_text('satellite_arm'), effort_limits=clamp)
        traj = circle_loop(
            sim.joint_names, 'arm_joint1', 'arm_joint2', q0=sim.joint_positions(), **traj_args
        )
        sim.set_trajectory(traj)
        tau_max, err = np.zeros(sim.num_joints), 0.0
        while sim.time < traj.duration:
            sim.step(25)
            tau_max = np.maximum(tau_max, np.abs(sim.joint_efforts()))
            lag = sim.joint_positions() - sim.targets_at(sim.time)[0]
            err = max(err, float(np.abs(lag).max()))
        peak[clamp] = (tau_max, err)
        # the arm's own angular momentum is O(100) N m s; the total stays zero (RK4 drift, and
        # the clamp's kinks in the torque)
        assert np.abs(sim.angular_momentum()).max() < 1e-6
    j2 = 1  # arm_joint2
    assert peak[False][0][j2] > 150.0
    assert np.all(peak[True][0] <= 100.0 + 1e-9)
    assert peak[True][1] > 10 * peak[False][1]


def test_friction_holds_a_joint_against_small_torques():
    """Coulomb friction 0.1 N m (URDF): with the servos off, a joint spun up slowly stops
    (frictionloss), while without friction and damping it keeps its speed."""
    for friction, stops in ((None, True), (0.0, False)):
        sim = FreeFloatingSim(urdf_text('hextilt'), joint_friction=friction, joint_damping=0.0)
        qd = np.zeros(sim.num_joints)
        qd[0] = 0.05
        sim.reset(sim.joint_positions(), qd)
        sim.set_servo_enabled(False)
        sim.run_until(1.0)
        speed = abs(float(sim.joint_velocities()[0]))
        assert (speed < 1e-4) == stops, (friction, speed)


def test_payload_adds_mass_at_the_point():
    """payload=(link, m, p): total mass +m, CoM moves by m (x_p - c) / (M + m) (closed form
    from the link pose), the URDF text is unchanged, bad payloads are one-line errors."""
    xml = urdf_text('hextilt')
    link = 'flying_arm_5__link_5'
    plain = FreeFloatingSim(xml)
    loaded = FreeFloatingSim(xml, payload=(link, 0.2, (0.0, 0.0, 0.1)))
    assert loaded.total_mass == pytest.approx(plain.total_mass + 0.2, abs=1e-12)
    p_link, q_link = plain.link_pose(link)

    x_p = p_link + so3.matrix_from_quat(q_link) @ np.array([0.0, 0.0, 0.1])
    M = plain.total_mass
    c_expect = (M * plain.com() + 0.2 * x_p) / (M + 0.2)
    # both sims start with the base at the origin, joints at the same shape
    np.testing.assert_allclose(loaded.com(), c_expect, atol=1e-9)
    assert loaded.urdf_xml == xml
    with pytest.raises(BadInputError, match='no link'):
        FreeFloatingSim(xml, payload=('nope', 0.2, (0, 0, 0)))
    with pytest.raises(BadInputError, match='mass'):
        FreeFloatingSim(xml, payload=(link, -1.0, (0, 0, 0)))
    with pytest.raises(BadInputError, match='payload'):
        FreeFloatingSim(xml, payload=(link, 0.2))
