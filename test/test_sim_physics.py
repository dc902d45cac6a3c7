"""FreeFloatingSim physics: the MuJoCo model equals the URDF (against Pinocchio and closed
forms), momentum is conserved, energy too when passive, servos track, IMU reads what it should."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from helpers.robots import urdf_text

from gauge_ros.errors import BadInputError, GaugeRosError, ModelError, UnknownJointError
from gauge_ros.model import FreeFloatingModel
from gauge_ros.sim import FreeFloatingSim, circle_loop, strip_urdf, urdf_joint_order
from gauge_ros.trajectory import JointTrajectory

ROBOTS = ['falling_cat', 'planar_three_link', 'satellite_arm', 'drone_arm', 'solo12']


def _random_q(sim, rng):
    lo = np.where(np.isfinite(sim.lower), sim.lower, -np.pi)
    hi = np.where(np.isfinite(sim.upper), sim.upper, np.pi)
    return rng.uniform(np.maximum(lo, -1.2), np.minimum(hi, 1.2))


# --------------------------------------------------------------------------- the model itself
@pytest.mark.parametrize('robot', ROBOTS)
def test_mujoco_model_matches_pinocchio(robot):
    """Joint order, total mass, CoM, I^S and every link frame agree with Pinocchio's reading of
    the same URDF (two independent URDF parsers and rigid-body libraries)."""
    xml = urdf_text(robot)
    sim = FreeFloatingSim(xml)
    model = FreeFloatingModel.from_urdf_string(xml)
    assert sim.joint_names == model.joint_names
    assert sim.root_link == model.root_link
    assert sim.total_mass == pytest.approx(model.total_mass, rel=1e-12, abs=1e-8)
    pm = pin.buildModelFromXML(strip_urdf(xml), pin.JointModelFreeFlyer())
    pd = pm.createData()
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = _random_q(sim, rng)
        sim.reset(q)
        np.testing.assert_allclose(sim.joint_positions(), q)
        scale = np.abs(model.locked_inertia(q)).max()
        np.testing.assert_allclose(
            sim.locked_inertia(), model.locked_inertia(q), rtol=0, atol=1e-12 * scale
        )
        np.testing.assert_allclose(sim.com() - sim.base_pose()[0], model.com(q), atol=1e-12)
        qp = model.pin_configuration(q)
        pin.framesForwardKinematics(pm, pd, qp)
        for link in sim.body_names:
            fid = pm.getFrameId(link, pin.FrameType.BODY)
            p, quat = sim.link_pose(link)
            M = pd.oMf[fid]
            np.testing.assert_allclose(p, M.translation, atol=1e-12)
            R = np.empty(9)

            mujoco.mju_quat2Mat(R, quat)
            np.testing.assert_allclose(R.reshape(3, 3), M.rotation, atol=1e-12)


def test_joint_order_rule_depth_first_children_sorted():
    xml = """<robot name="t">
      <link name="b"><inertial><mass value="1"/>
        <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <link name="l1"><inertial><mass value="1"/>
        <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <link name="l2"><inertial><mass value="1"/>
        <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <link name="l3"/>
      <link name="l4"><inertial><mass value="1"/>
        <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="z_first_in_file" type="revolute"><parent link="b"/><child link="l1"/>
        <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="a_second" type="continuous"><parent link="b"/><child link="l2"/>
        <origin xyz="0.1 0 0"/><axis xyz="0 1 0"/></joint>
      <joint name="fix" type="fixed"><parent link="l2"/><child link="l3"/></joint>
      <joint name="m_prismatic" type="prismatic"><parent link="l3"/><child link="l4"/>
        <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
    </robot>"""
    root, order = urdf_joint_order(xml)
    assert root == 'b'
    assert order == ['a_second', 'm_prismatic', 'z_first_in_file']
    pm = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
    assert list(pm.names)[2:] == order
    sim = FreeFloatingSim(xml)
    assert sim.joint_names == order
    # continuous joint: no limits; massless link l3 kept as a body
    assert np.isinf(sim.lower[0]) and np.isinf(sim.upper[0])
    assert 'l3' in sim.body_names
    # an explicit order is honoured
    sim2 = FreeFloatingSim(xml, joint_order=order[::-1])
    assert sim2.joint_names == order[::-1]
    with pytest.raises(BadInputError):
        FreeFloatingSim(xml, joint_order=['a_second'])


def test_physics_options_are_what_the_model_assumes():
    sim = FreeFloatingSim(urdf_text('satellite_arm'))
    m = sim.model

    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.timestep == 2e-4
    np.testing.assert_array_equal(m.opt.gravity, 0.0)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert m.ngeom == 0  # meshes/visuals/collisions stripped
    np.testing.assert_array_equal(m.dof_armature, 0.0)
    np.testing.assert_array_equal(m.dof_damping, 0.0)
    np.testing.assert_array_equal(m.dof_frictionloss, 0.0)
    assert m.nu == sim.num_joints
    # the root body frame is the URDF root link frame (not its inertial frame)
    p, quat = sim.base_pose()
    np.testing.assert_array_equal(p, 0.0)
    np.testing.assert_array_equal(quat, [1, 0, 0, 0])


# --------------------------------------------------------------------------- closed form
ROTOR = """<robot name="rotor_sat">
  <link name="bus"><inertial><origin xyz="0 0 0"/><mass value="10"/>
    <inertia ixx="1.0" iyy="1.5" izz="2.0" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="wheel"><inertial><origin xyz="0 0 0"/><mass value="1"/>
    <inertia ixx="0.05" iyy="0.05" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="wheel_joint" type="continuous"><parent link="bus"/><child link="wheel"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/></joint>
</robot>"""


def test_reaction_wheel_closed_form():
    """Test case C5: a rotor of inertia J about the bus z axis through the CoM: the bus turns by
    exactly -J/(I_z + J) * delta_phi (any path, continuous joint, several turns)."""
    sim = FreeFloatingSim(ROTOR)
    dphi = 4.0 * np.pi + 1.0
    traj = JointTrajectory(
        ['wheel_joint'], [0.0, 1.0, 2.0], [[0.0], [dphi / 2], [dphi]], [[0.0], [dphi / 1.5], [0.0]]
    )
    sim.set_trajectory(traj)
    sim.run_until(2.5)
    phi = sim.joint_positions()[0]
    assert phi == pytest.approx(dphi, abs=1e-6)
    R = sim.base_rotation()
    yaw = np.arctan2(R[1, 0], R[0, 0])
    expected = -0.1 / (2.0 + 0.1) * phi
    assert yaw == pytest.approx(expected, abs=1e-9)
    np.testing.assert_allclose(R[2], [0, 0, 1], atol=1e-12)


# --------------------------------------------------------------------------- conservation
@pytest.mark.parametrize('omega0', [None, (0.3, -0.2, 0.5)])
def test_momentum_conserved_while_servos_drive_a_loop(omega0):
    sim = FreeFloatingSim(urdf_text('drone_arm'), base_angular_velocity=omega0)
    a, b = sim.joint_names[:2]
    traj = circle_loop(
        sim.joint_names, a, b, amplitude=0.5, period=1.0, loops=2, q0=sim.joint_positions()
    )
    sim.set_trajectory(traj)
    L0 = sim.angular_momentum()
    P0 = sim.linear_momentum()
    c0 = sim.com()
    rec = sim.record(traj.duration, rate_hz=250.0)
    if omega0 is None:
        assert np.abs(L0).max() < 1e-12
    else:
        # L = R I^S (omega + Omega), Omega = 0 at rest: L0 = I^S omega0
        np.testing.assert_allclose(L0, sim_locked0(sim, omega0), rtol=1e-12)
    # scale: the shape momentum L^S the joints carry (what would leak if the servos pushed
    # on the base), from the Pinocchio model
    model = FreeFloatingModel.from_urdf_string(sim.urdf_xml)
    Ls = max(np.linalg.norm(model.shape_momentum(q, qd)) for q, qd in zip(rec.q, rec.qdot))
    scale = max(np.linalg.norm(L0), Ls)
    drift = np.abs(rec.angular_momentum - L0).max()
    print(
        f'omega0={omega0}: |L0|={np.linalg.norm(L0):.3g}, max |L^S| {Ls:.3g}, max drift {drift:.2e}'
    )
    assert Ls > 1e-2
    assert drift < 1e-9 * scale
    # RK4 keeps the linear momentum to its truncation error (P is nonlinear in qpos, qvel)
    np.testing.assert_allclose(sim.linear_momentum(), P0, atol=1e-7 * scale)
    np.testing.assert_allclose(sim.com(), c0, atol=1e-8)
    # the joints really moved a lot
    assert np.ptp(rec.q[:, 0]) > 0.9


def sim_locked0(sim, omega0):
    s2 = FreeFloatingSim(sim.urdf_xml)
    return s2.locked_inertia() @ np.asarray(omega0)


def test_angular_momentum_accessor_against_independent_sum():
    """subtree_angmom vs sum over bodies of m (x-c) x v + R_b I_b R_b^T w_b (MuJoCo's body
    velocities) and vs the base rows of M qvel (momentum conjugate to the base rotation)."""
    sim = FreeFloatingSim(urdf_text('satellite_arm'))
    rng = np.random.default_rng(3)
    sim.reset(
        _random_q(sim, rng),
        qdot0=rng.normal(size=sim.num_joints),
        base_angular_velocity=[0.1, 0.2, -0.3],
    )
    sim.step(50)
    L = sim.angular_momentum()
    m, d = sim.model, sim.data
    mujoco.mj_forward(m, d)
    c = sim.com()
    total = np.zeros(3)
    v6 = np.zeros(6)
    for b in range(1, m.nbody):
        # [w, v] in world axes, v at the body's CoM (mjOBJ_BODY uses the inertial frame)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, v6, 0)
        w, v_com = v6[:3], v6[3:]
        Rb = d.ximat[b].reshape(3, 3)
        total += (
            m.body_mass[b] * np.cross(d.xipos[b] - c, v_com)
            + Rb @ np.diag(m.body_inertia[b]) @ Rb.T @ w
        )
    np.testing.assert_allclose(L, total, rtol=1e-10, atol=1e-12)
    Mq = np.empty(m.nv)
    mujoco.mj_mulM(m, d, Mq, d.qvel)
    P = Mq[0:3]
    L_origin = sim.base_rotation() @ Mq[3:6]  # about the base origin, world axes
    np.testing.assert_allclose(P, sim.linear_momentum(), atol=1e-10)
    np.testing.assert_allclose(
        L_origin, L + np.cross(c - sim.base_pose()[0], P), rtol=1e-10, atol=1e-10
    )


def test_passive_energy_and_momentum_conserved():
    """Servos off, joints thrown with random velocities, no limits: RK4 keeps the kinetic energy
    and the momentum (both exact invariants of the free system)."""
    sim = FreeFloatingSim(urdf_text('satellite_arm'), joint_limits=False)
    rng = np.random.default_rng(11)
    sim.reset(
        _random_q(sim, rng),
        qdot0=0.5 * rng.normal(size=sim.num_joints),
        base_angular_velocity=[0.05, 0.0, -0.1],
    )
    sim.set_servo_enabled(False)
    E0, L0 = sim.kinetic_energy(), sim.angular_momentum()
    q_start = sim.joint_positions()
    sim.run_until(1.0)
    assert np.abs(sim.joint_positions() - q_start).max() > 0.05
    assert sim.kinetic_energy() == pytest.approx(E0, rel=1e-9)
    np.testing.assert_allclose(sim.angular_momentum(), L0, rtol=0, atol=1e-9 * np.linalg.norm(L0))


def test_zero_momentum_reset_with_joint_velocities():
    sim = FreeFloatingSim(urdf_text('falling_cat'))
    sim.reset(qdot0=[1.0, -2.0])
    assert np.abs(sim.angular_momentum()).max() < 1e-12
    assert np.abs(sim.linear_momentum()).max() < 1e-12
    assert np.linalg.norm(sim.base_angular_velocity()) > 1e-2  # the base counter-rotates


# --------------------------------------------------------------------------- servos
def test_trajectory_tracking_and_hold():
    # the honest sim (servos clamped at the URDF effort, damping and friction kept): at a 4 s
    # period the loop needs about a quarter of the 167 N m the 2 s loop needs at arm_joint2
    # (URDF limit 100 N m); test_effort_clamp_bounds_the_servo_torque runs the 2 s loop clamped
    sim = FreeFloatingSim(urdf_text('satellite_arm'))
    traj = circle_loop(
        sim.joint_names,
        'arm_joint1',
        'arm_joint2',
        amplitude=0.8,
        period=4.0,
        loops=1,
        q0=sim.joint_positions(),
    )
    sim.set_trajectory(traj)
    rec = sim.record(traj.duration, rate_hz=100.0)
    q_ref, _ = traj.sample(rec.t)
    err_ff = np.abs(rec.q - q_ref).max()
    # PD alone (no inverse-dynamics feedforward) lags more; both are bounded
    sim_pd = FreeFloatingSim(urdf_text('satellite_arm'), feedforward='none')
    sim_pd.set_trajectory(traj)
    rec_pd = sim_pd.record(traj.duration, rate_hz=100.0)
    err_pd = np.abs(rec_pd.q - q_ref).max()
    print(f'tracking error: feedforward {err_ff:.2e} rad, PD only {err_pd:.2e} rad')
    assert err_ff < 1e-4
    assert err_ff < err_pd < 0.1
    # hold the last point
    sim.run_until(traj.end_time + 1.0)
    np.testing.assert_allclose(sim.joint_positions(), traj.positions[-1], atol=1e-6)
    np.testing.assert_allclose(sim.joint_velocities(), 0.0, atol=1e-5)
    # set_joint_targets: partial mapping keeps the other targets
    sim.set_joint_targets({'arm_joint3': 0.3})
    sim.run_until(sim.time + 1.5)
    q = sim.joint_positions()
    assert q[sim.joint_names.index('arm_joint3')] == pytest.approx(0.3, abs=1e-5)
    assert q[sim.joint_names.index('arm_joint1')] == pytest.approx(traj.positions[-1][0], abs=1e-5)


def test_servo_gains_from_apparent_inertia():
    sim = FreeFloatingSim(urdf_text('falling_cat'), servo_frequency=10.0, servo_damping_ratio=0.7)

    M = np.zeros((sim.model.nv, sim.model.nv))
    mujoco.mj_fullM(sim.model, sim.data, M)
    # joint pushed with the base and the other joints free
    m_app = 1.0 / np.diag(np.linalg.inv(M))[6:]
    wn = 2 * np.pi * 10.0
    np.testing.assert_allclose(sim.apparent_inertia, m_app)
    np.testing.assert_allclose(sim.kp, m_app * wn**2)
    np.testing.assert_allclose(sim.kd, 2 * 0.7 * m_app * wn)
    # step response of the PD alone has the designed natural frequency: settle time ~ 4/(zeta wn)
    sim2 = FreeFloatingSim(urdf_text('falling_cat'), servo_frequency=10.0, feedforward='none')
    sim2.set_joint_targets([0.01, 0.0])
    sim2.run_until(0.1)
    x1 = sim2.joint_positions()[0]
    sim2.run_until(1.0)
    assert sim2.joint_positions()[0] == pytest.approx(0.01, rel=1e-4)
    # critically damped 2nd order at t = 0.1 s: 1 - (1 + wn t) e^{-wn t}
    expected = 0.01 * (1 - (1 + wn * 0.1) * np.exp(-wn * 0.1))
    assert x1 == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize('robot', ['satellite_arm', 'solo12'])
def test_servo_modes_bounded_in_every_configuration(robot):
    """With kp_i = wn^2 / (M^-1)_ii the fastest servo mode is <= sqrt(n) wn, also where the
    joint-space inertia is near singular (straight arm: aligned joint axes)."""
    sim = FreeFloatingSim(urdf_text(robot))
    n, wn = sim.num_joints, 2 * np.pi * 20.0
    rng = np.random.default_rng(5)
    configs = [np.zeros(n), np.full(n, 1e-3)] + [_random_q(sim, rng) for _ in range(4)]
    worst = 0.0
    for q in configs:
        sim.reset(q)
        M = np.zeros((sim.model.nv, sim.model.nv))
        mujoco.mj_fullM(sim.model, sim.data, M)
        Mred_inv = np.linalg.inv(M)[6:, 6:]  # joint block of M^-1
        w2 = np.linalg.eigvals(Mred_inv @ np.diag(sim.kp)).real
        assert w2.min() > 0
        worst = max(worst, np.sqrt(w2.max()) / wn)
    assert worst <= np.sqrt(n) * (1 + 1e-9)


def test_divergence_raises_instead_of_silently_resetting():
    # wn dt = 6.3: unstable (unclamped: the effort limit would bound the blow-up)
    sim = FreeFloatingSim(urdf_text('falling_cat'), servo_frequency=5000.0, effort_limits=False)
    sim.set_joint_targets([0.5, 0.5])
    with pytest.raises(BadInputError, match='diverged'):
        sim.run_until(0.05)


# --------------------------------------------------------------------------- IMU
@pytest.mark.parametrize('gravity', [(0.0, 0.0, 0.0), (0.0, 0.0, -9.81)])
def test_imu_reads_body_rate_and_specific_force(gravity):
    sim = FreeFloatingSim(
        urdf_text('drone_arm'), gravity=gravity, base_angular_velocity=[0.4, -0.3, 0.6]
    )
    a, b = sim.joint_names[:2]
    sim.set_trajectory(circle_loop(sim.joint_names, a, b, amplitude=0.4, period=1.0, loops=1))
    sim.run_until(0.3)
    # accelerometer = R^T (dv/dt - g) at the root-link origin; dv/dt by a central difference
    # (the feedforward is piecewise linear in time, so the acceleration is only C0: 1e-4)
    h = 2
    v0 = sim.base_linear_velocity()
    sim.step(h)
    gyro, acc = sim.imu()
    np.testing.assert_allclose(gyro, sim.base_angular_velocity(), atol=1e-12)
    R_mid = sim.base_rotation()
    sim.step(h)
    v2 = sim.base_linear_velocity()
    a_world = (v2 - v0) / (2 * h * sim.timestep)
    expected = R_mid.T @ (a_world - np.asarray(gravity))
    assert np.linalg.norm(a_world - np.asarray(gravity)) > 1e-2  # the origin really accelerates
    np.testing.assert_allclose(acc, expected, atol=1e-4 * max(1.0, np.linalg.norm(expected)))


# --------------------------------------------------------------------------- other robots, input
def test_solo12_loads_without_meshes_and_runs():
    xml = urdf_text('solo12')
    assert 'package://' in xml and '.stl' in xml.lower()  # the original refers to meshes
    sim = FreeFloatingSim(xml)
    assert sim.num_joints == 12 and sim.model.nmesh == 0
    q0 = sim.joint_positions()
    traj = circle_loop(
        sim.joint_names, 'FL_HFE', 'FL_KFE', amplitude=0.4, period=0.5, loops=2, q0=q0
    )
    sim.set_trajectory(traj)
    rec = sim.record(traj.duration, rate_hz=100.0)
    assert np.abs(rec.angular_momentum).max() < 1e-9
    assert np.abs(rec.q - traj.sample(rec.t)[0]).max() < 1e-3
    assert np.degrees(np.linalg.norm(rec.base_angular_velocity, axis=1)).max() > 1.0


def test_world_root_link_urdf_floats():
    """Fixed-base descriptions (root link named 'world', as ur5's) float too."""
    xml = urdf_text('ur5')
    sim = FreeFloatingSim(xml)
    model = FreeFloatingModel.from_urdf_string(xml)
    assert sim.root_link == 'world' and 'world' in sim.body_names
    assert sim.joint_names == model.joint_names
    sim.set_trajectory(
        circle_loop(
            sim.joint_names,
            sim.joint_names[1],
            sim.joint_names[2],
            amplitude=0.3,
            period=0.5,
            loops=1,
        )
    )
    rec = sim.record(0.6, rate_hz=100.0)
    Ls = max(np.linalg.norm(model.shape_momentum(q, qd)) for q, qd in zip(rec.q, rec.qdot))
    assert Ls > 0.05
    assert np.abs(rec.angular_momentum).max() < 1e-7 * Ls


@pytest.mark.parametrize(
    'xml, err, needle',
    [
        ('', ModelError, 'empty'),
        ('<robot name="x"><link name="a"/>', ModelError, 'XML'),
        ('<sdf/>', ModelError, '<robot>'),
        ('<robot name="x"><link name="a"/><link name="b"/></robot>', ModelError, 'one root'),
        (
            '<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="floating">'
            '<parent link="a"/><child link="b"/></joint></robot>',
            ModelError,
            'floating',
        ),
    ],
)
def test_bad_urdf_is_one_line_model_error(xml, err, needle):
    with pytest.raises(err) as exc:
        FreeFloatingSim(xml)
    assert needle in str(exc.value) and '\n' not in str(exc.value)


def test_xml_declaration_and_leading_whitespace_accepted():
    xml = urdf_text('falling_cat')
    assert xml.lstrip().startswith('<?xml')
    assert FreeFloatingSim('\n  ' + xml + '\n').joint_names == ['spine_pitch', 'spine_yaw']


def test_bad_inputs():
    sim = FreeFloatingSim(urdf_text('falling_cat'))
    with pytest.raises(UnknownJointError):
        sim.set_trajectory(JointTrajectory(['nope'], [0.0], [[0.0]]))
    with pytest.raises(UnknownJointError):
        sim.set_joint_targets({'nope': 1.0})
    with pytest.raises(BadInputError):
        sim.set_joint_targets([1.0, 2.0, 3.0])
    with pytest.raises(BadInputError):
        sim.reset([np.nan, 0.0])
    with pytest.raises(BadInputError):
        sim.record(0.1, rate_hz=3000.0)  # 1/3000 s is not a whole number of steps
    with pytest.raises(BadInputError):
        FreeFloatingSim(urdf_text('falling_cat'), timestep=0.0)
    with pytest.raises(BadInputError):
        FreeFloatingSim(urdf_text('falling_cat'), gravity=(0, 0))
    with pytest.raises(BadInputError):
        FreeFloatingSim(urdf_text('falling_cat'), integrator='leapfrog')
    with pytest.raises(GaugeRosError):
        sim.set_trajectory('not a trajectory')


def test_run_until_callbacks_and_time_grid():
    sim = FreeFloatingSim(urdf_text('falling_cat'))
    seen = []
    sim.run_until(0.1, callback=lambda s: seen.append(s.time), callback_every=0.002)
    assert len(seen) == 50
    np.testing.assert_allclose(seen, 0.002 * np.arange(1, 51), atol=1e-12)
    assert sim.time == pytest.approx(0.1, abs=1e-15)
    sim.reset()
    assert sim.time == 0.0
