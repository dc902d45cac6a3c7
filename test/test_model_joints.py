"""JointState mapping, model construction and errors of gauge_ros.model, plus closed forms."""

import math
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from gauge_ros.errors import (
    BadInputError,
    DegenerateInertiaError,
    GaugeRosError,
    ModelError,
    UnknownJointError,
)
from gauge_ros.model import FreeFloatingModel, list_bundled, resolve_robot
from gauge_ros.model.robots import example_robot_data_dir

BUNDLED = ['drone_arm', 'falling_cat', 'planar_three_link', 'satellite_arm']


def test_bundled_robots_listed_and_resolved():
    assert list_bundled() == BUNDLED
    for name in BUNDLED:
        p = resolve_robot(name)
        assert p.is_file() and p.name == f'{name}.urdf'
        assert resolve_robot(str(p)) == p


@pytest.mark.parametrize('name', BUNDLED)
def test_bundled_urdfs_are_complete(name):
    """No meshes; every movable joint has velocity limits (and position limits unless
    continuous); every link has a positive mass and a positive-definite inertia."""
    root = ET.parse(resolve_robot(name)).getroot()
    assert root.find('.//mesh') is None
    for link in root.findall('link'):
        inertial = link.find('inertial')
        assert inertial is not None, link.get('name')
        assert float(inertial.find('mass').get('value')) > 0
        ii = inertial.find('inertia')
        d = [float(ii.get(k)) for k in ('ixx', 'iyy', 'izz')]
        assert min(d) > 0 and d[0] + d[1] >= d[2] and d[1] + d[2] >= d[0] and d[0] + d[2] >= d[1]
    for j in root.findall('joint'):
        if j.get('type') == 'fixed':
            continue
        lim = j.find('limit')
        assert float(lim.get('velocity')) > 0
        if j.get('type') != 'continuous':
            assert float(lim.get('lower')) < float(lim.get('upper'))
    m = FreeFloatingModel.from_robot(name)
    assert np.all(m.velocity_limit > 0) and np.all(np.isfinite(m.velocity_limit))
    # arm / other half not negligible: the attitude effect is visible
    A = m.connection(m.neutral() + 0.2)
    assert np.abs(A).max() > 0.05


def test_bundled_joint_sets():
    cat = FreeFloatingModel.from_robot('falling_cat')
    assert cat.joint_names == ['spine_pitch', 'spine_yaw'] and cat.root_link == 'front'
    sat = FreeFloatingModel.from_robot('satellite_arm')
    assert sat.joint_names == [f'arm_joint{k}' for k in range(1, 8)]
    assert 'left_panel' not in sat.body_names  # fixed links merge into the bus
    drone = FreeFloatingModel.from_robot('drone_arm')
    assert drone.joint_kinds == ['continuous', 'revolute']
    assert np.isinf(drone.lower[0]) and np.isinf(drone.upper[0])
    assert drone.upper[1] == pytest.approx(2.2) and drone.velocity_limit[0] == pytest.approx(6.0)


@pytest.mark.skipif(example_robot_data_dir() is None, reason='no example-robot-data')
def test_example_robot_data_names():
    assert resolve_robot('solo12').name == 'solo12.urdf'
    assert resolve_robot('g1').name == 'g1_29dof_rev_1_0.urdf'
    m = FreeFloatingModel.from_robot('g1')  # package:// meshes are ignored
    assert m.n == 29 and m.root_link == 'pelvis'


def test_unknown_robot_and_missing_file():
    with pytest.raises(ModelError, match='unknown robot'):
        resolve_robot('no_such_robot')
    with pytest.raises(ModelError, match='not found'):
        resolve_robot('/tmp/does/not/exist.urdf')
    with pytest.raises(ModelError, match='not found'):
        FreeFloatingModel.from_urdf_file('/tmp/does/not/exist.urdf')


@pytest.mark.parametrize(
    'xml,match',
    [
        ('', 'empty'),
        ('<robot name="x"><link name="a"></robot>', 'not valid XML'),
        ('<sdf/>', 'not a URDF'),
        ('<robot name="x"/>', 'no <link>'),
        ('<robot name="x"><link name="a"/><link name="b"/></robot>', 'exactly one root link'),
        ('<robot name="x"><link name="a"/></robot>', 'no mass'),
        (
            '<robot name="x"><link name="a"><inertial><mass value="1"/>'
            '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
            '<link name="b"/><joint name="j" type="revolute"><parent link="a"/>'
            '<child link="zzz"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>'
            '</robot>',
            'root link|Pinocchio',
        ),
        (
            '<robot name="x"><link name="a"><inertial><mass value="1"/>'
            '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
            '<link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
            '<limit lower="x" upper="1" velocity="1" effort="1"/></joint></robot>',
            'non-numeric',
        ),
    ],
)
def test_broken_urdf_gives_one_line_model_error(xml, match):
    with pytest.raises(ModelError, match=match) as info:
        FreeFloatingModel.from_urdf_string(xml)
    assert '\n' not in str(info.value)


def test_meshes_are_ignored():
    xml = (
        resolve_robot('drone_arm')
        .read_text()
        .replace(
            '<box size="0.18 0.18 0.06"/>', '<mesh filename="package://nowhere/meshes/base.stl"/>'
        )
    )
    assert 'package://' in xml
    m = FreeFloatingModel.from_urdf_string(xml)
    assert m.n == 2 and m.urdf_xml == xml


def test_bad_reference_frame():
    with pytest.raises(ModelError, match="reference frame 'nope' is not a link"):
        FreeFloatingModel.from_robot('falling_cat', reference_frame='nope')
    m = FreeFloatingModel.from_robot('falling_cat', reference_frame='rear')
    assert m.reference_frame == 'rear' and m.root_link == 'front'


def test_joint_state_mapping():
    m = FreeFloatingModel.from_robot('satellite_arm')
    q0 = np.arange(7) * 0.1
    q, qd = m.joint_state_to_q(['arm_joint3', 'arm_joint1'], [1.5, -0.5], [0.2, 0.3], q_default=q0)
    expect = q0.copy()
    expect[2], expect[0] = 1.5, -0.5
    assert np.array_equal(q, expect)
    assert np.array_equal(qd, [0.3, 0, 0.2, 0, 0, 0, 0])
    q, qd = m.joint_state_to_q(['arm_joint2'], [0.4], [])  # ROS: empty velocity list
    assert q[1] == 0.4 and not qd.any() and np.array_equal(np.delete(q, 1), np.zeros(6))
    # fixed joints in a message are ignored (robot_state_publisher may list them)
    q, _ = m.joint_state_to_q(['left_panel_mount', 'arm_joint7'], [0.0, 1.0])
    assert q[6] == 1.0
    with pytest.raises(UnknownJointError, match="'foo', 'bar'"):
        m.joint_state_to_q(['foo', 'arm_joint1', 'bar'], [0, 0, 0])
    with pytest.raises(BadInputError, match='2 names but 1 positions'):
        m.joint_state_to_q(['arm_joint1', 'arm_joint2'], [0.0])
    with pytest.raises(BadInputError, match='velocities'):
        m.joint_state_to_q(['arm_joint1', 'arm_joint2'], [0.0, 0.0], [1.0])
    with pytest.raises(BadInputError, match='non-finite position.*arm_joint2'):
        m.joint_state_to_q(['arm_joint1', 'arm_joint2'], [0.0, float('nan')])
    with pytest.raises(BadInputError, match='non-finite velocity'):
        m.joint_state_to_q(['arm_joint1'], [0.0], [float('inf')])
    with pytest.raises(BadInputError, match='twice'):
        m.joint_state_to_q(['arm_joint1', 'arm_joint1'], [0.0, 1.0])
    with pytest.raises(BadInputError):
        m.gauge_terms(np.zeros(6), np.zeros(7))
    assert issubclass(UnknownJointError, GaugeRosError)


def test_ignore_and_hold_joints_fixed():
    xml = resolve_robot('satellite_arm').read_text()
    m = FreeFloatingModel.from_urdf_string(
        xml, locked_joints={'arm_joint2': 0.7, 'arm_joint5': -0.3}, ignore_joints=['gripper_finger']
    )
    assert m.joint_names == ['arm_joint1', 'arm_joint3', 'arm_joint4', 'arm_joint6', 'arm_joint7']
    q, _ = m.joint_state_to_q(['gripper_finger', 'arm_joint2', 'arm_joint4'], [0.1, 0.2, 0.9])
    assert np.array_equal(q, [0, 0, 0.9, 0, 0])
    # the held joints' values are baked in: same I^S and A columns as the full model there
    full = FreeFloatingModel.from_urdf_string(xml)
    qf = np.array([0.1, 0.7, -0.4, 0.9, -0.3, 0.5, 0.2])
    qr = qf[[0, 2, 3, 5, 6]]
    assert np.allclose(m.locked_inertia(qr), full.locked_inertia(qf), atol=1e-12)
    assert np.allclose(m.connection(qr), full.connection(qf)[:, [0, 2, 3, 5, 6]], atol=1e-12)
    with pytest.raises(ModelError, match="no such joint"):
        FreeFloatingModel.from_urdf_string(xml, locked_joints={'nope': 0.0})


def test_continuous_joint_is_an_angle():
    """Pinocchio stores arm_yaw as (cos, sin); our q is the angle, 2 pi periodic."""
    m = FreeFloatingModel.from_robot('drone_arm')
    qp = m.pin_configuration([math.pi / 3, 0.4])
    assert qp.shape == (10,)
    assert qp[7:9] == pytest.approx([0.5, math.sqrt(3) / 2]) and qp[9] == pytest.approx(0.4)
    assert m.q_from_pin_configuration(qp) == pytest.approx([math.pi / 3, 0.4])
    A1 = m.connection([0.3, 0.4])
    A2 = m.connection([0.3 + 2 * math.pi, 0.4])
    assert np.allclose(A1, A2, atol=1e-13)
    # at q = 0 the robot is mirror-symmetric in y; yawing the arm moves it along y only, so
    # L^S and Omega have no y component (but an x one: the arm hangs below the CoM)
    A0 = m.connection([0.0, 0.0])
    assert A0[2, 0] > 0.1 and abs(A0[0, 0]) > 0.01 and abs(A0[1, 0]) < 1e-13


def _planar_closed_form(q1, q2):
    """Planar three-link body (middle link root, x axis along it), z-row of the connection,
    derived by hand with 2D point masses + rod inertias: no Pinocchio."""
    m, lx, w = 1.0, 0.4, 0.05
    Ic = m * (lx * lx + w * w) / 12  # each link's inertia about its CoM (z)
    # link CoMs in the middle-link frame and their derivatives wrt (q1, q2)
    c_mid = np.array([0.0, 0.0])
    pj_l, pj_r = np.array([-lx / 2, 0]), np.array([lx / 2, 0])
    c_l = pj_l + lx / 2 * np.array([-math.cos(q1), -math.sin(q1)])
    c_r = pj_r + lx / 2 * np.array([math.cos(q2), math.sin(q2)])
    dl = lx / 2 * np.array([math.sin(q1), -math.cos(q1)])  # d c_l / d q1
    dr = lx / 2 * np.array([-math.sin(q2), math.cos(q2)])  # d c_r / d q2
    cs = np.array([c_mid, c_l, c_r])
    com = cs.mean(axis=0)
    s = cs - com
    I = 3 * Ic + m * float(np.sum(s * s))

    def Lz(ds):  # shape angular momentum for CoM velocities ds (3,2)
        ds = ds - ds.mean(axis=0)
        return m * float(np.sum(s[:, 0] * ds[:, 1] - s[:, 1] * ds[:, 0]))

    L1 = Lz(np.array([[0, 0], dl, [0, 0]])) + Ic  # left link spins with q1
    L2 = Lz(np.array([[0, 0], [0, 0], dr])) + Ic
    return np.array([L1 / I, L2 / I]), I


def test_planar_three_link_matches_hand_derivation():
    m = FreeFloatingModel.from_robot('planar_three_link')
    for q in ([0.0, 0.0], [0.7, -1.1], [2.0, 1.5]):
        A = m.connection(q)
        Az, Izz = _planar_closed_form(*q)
        assert np.allclose(A[2], Az, atol=1e-13, rtol=1e-12)
        assert np.allclose(A[:2], 0, atol=1e-14)  # planar: turns about z only
        assert m.locked_inertia(q)[2, 2] == pytest.approx(Izz, rel=1e-12)
    # curvature: the z component is the curl of A_z (abelian in the plane); check vs the closed
    # form by finite differences of the hand formula
    q = np.array([0.4, -0.8])
    h = 1e-5
    d1 = (_planar_closed_form(q[0] + h, q[1])[0][1] - _planar_closed_form(q[0] - h, q[1])[0][1]) / (
        2 * h
    )
    d2 = (_planar_closed_form(q[0], q[1] + h)[0][0] - _planar_closed_form(q[0], q[1] - h)[0][0]) / (
        2 * h
    )
    F = m.curvature(q, 0, 1, method='analytic')
    assert F[2] == pytest.approx(d1 - d2, rel=1e-7) and abs(F[2]) > 1e-2


def test_falling_cat_straight_closed_form():
    """Straight cat: CoM at the waist; I^S and A from the cylinder formulas by hand."""
    m = FreeFloatingModel.from_robot('falling_cat')
    mc, r, length, mw, rw = 1.6, 0.06, 0.22, 0.01, 0.01
    It = mc * (3 * r * r + length * length) / 12
    Ia = mc * r * r / 2
    Iw = 2 * mw * rw * rw / 5
    gt = m.gauge_terms([0.0, 0.0], [1.0, 0.0])
    assert gt.com == pytest.approx([-length / 2, 0, 0], abs=1e-14)
    Iy = 2 * (It + mc * length * length / 4) + Iw
    assert np.allclose(gt.locked_inertia, np.diag([2 * Ia + Iw, Iy, Iy]), atol=1e-14)
    # bending the rear half (and the waist ring) about y through the CoM at unit rate
    assert gt.shape_momentum == pytest.approx([0, It + mc * length * length / 4 + Iw, 0], abs=1e-14)
    assert gt.connection[:, 0] == pytest.approx(
        [0, (It + mc * length**2 / 4 + Iw) / Iy, 0], abs=1e-14
    )
    assert gt.connection[:, 1] == pytest.approx([0, 0, (It + mc * length**2 / 4) / Iy], abs=1e-14)


def test_degenerate_inertia():
    """Two point masses (no rotational inertia) on a line: I^S is singular about the line."""
    xml = (
        '<robot name="dumbbell"><link name="a"><inertial><mass value="1"/>'
        '<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        '<link name="b"><inertial><origin xyz="1 0 0"/><mass value="1"/>'
        '<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        '<joint name="slide" type="prismatic"><parent link="a"/><child link="b"/>'
        '<axis xyz="1 0 0"/>'
        '<limit lower="-0.5" upper="0.5" velocity="1" effort="1"/></joint></robot>'
    )
    m = FreeFloatingModel.from_urdf_string(xml)
    assert m.joint_kinds == ['prismatic']
    with pytest.raises(DegenerateInertiaError, match='singular'):
        m.gauge_terms([0.1], [1.0])


def test_model_importable_without_ros():
    code = (
        'import sys; import gauge_ros.model as gm; '
        'm = gm.FreeFloatingModel.from_robot("falling_cat");'
        'print(m.n); assert "rclpy" not in sys.modules'
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == '2'


def test_gauge_terms_results_survive_the_next_call():
    """gauge_terms reuses Pinocchio's data: earlier results (also lazy A and CoM) must not
    change when the next sample is computed."""
    m = FreeFloatingModel.from_robot('satellite_arm')
    q1, q2 = m.neutral() + 0.2, m.neutral() - 0.5
    g1 = m.gauge_terms(q1, np.ones(m.n))
    snap = (g1.locked_inertia.copy(), g1.shape_momentum.copy(), g1.Omega.copy())
    m.gauge_terms(q2, -np.ones(m.n))
    m.bodies(q2, np.ones(m.n))
    assert np.array_equal(g1.locked_inertia, snap[0]) and np.array_equal(g1.shape_momentum, snap[1])
    assert np.array_equal(g1.Omega, snap[2])
    fresh = FreeFloatingModel.from_robot('satellite_arm')
    assert np.allclose(g1.connection, fresh.connection(q1), atol=1e-15)
    assert np.allclose(g1.com, fresh.com(q1), atol=1e-15)


def test_multi_dof_urdf_joint_is_refused():
    xml = (
        '<robot name="p"><link name="a"><inertial><mass value="1"/>'
        '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        '<link name="b"><inertial><mass value="1"/>'
        '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        '<joint name="slider" type="planar"><parent link="a"/><child link="b"/>'
        '<axis xyz="0 0 1"/></joint></robot>'
    )
    with pytest.raises(ModelError, match="joint 'slider' has 3 degrees of freedom"):
        FreeFloatingModel.from_urdf_string(xml)
