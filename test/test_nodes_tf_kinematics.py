"""TF from our kinematics (gauge_ros.nodes.tf), no ROS: the URDF's joint tree, the link
transforms against Pinocchio forward kinematics and closed forms, world -> root with the CoM at
the origin (paper eq. (1) x = R s + c, c = 0)."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from gauge_ros.gauge import so3
from gauge_ros.model import FreeFloatingModel
from gauge_ros.model.robots import resolve_robot
from gauge_ros.nodes.tf import LinkTree, world_to_root

ROBOTS = ['falling_cat', 'satellite_arm', 'solo12']


def urdf_joints(robot):
    """(name, type, parent, child) of every URDF joint, read with ElementTree (independent)."""
    root = ET.parse(resolve_robot(robot)).getroot()
    return [
        (j.get('name'), j.get('type'), j.find('parent').get('link'), j.find('child').get('link'))
        for j in root.findall('joint')
    ]


def compose(edges, root):
    """Link poses relative to ``root`` by chaining parent -> child transforms."""
    poses = {root: (np.eye(3), np.zeros(3))}
    pending = list(edges)
    while pending:
        rest = []
        for t in pending:
            if t.parent in poses:
                R, p = poses[t.parent]
                Rc = so3.matrix_from_quat(t.rotation)
                poses[t.child] = (R @ Rc, p + R @ t.translation)
            else:
                rest.append(t)
        assert len(rest) < len(pending), 'transforms do not form a tree'
        pending = rest
    return poses


@pytest.mark.parametrize('robot', ROBOTS)
def test_tree_is_the_urdf_joint_tree(robot):
    model = FreeFloatingModel.from_robot(robot)
    tree = LinkTree(model)
    joints = urdf_joints(robot)
    fixed = {(n, p, c) for n, t, p, c in joints if t == 'fixed'}
    movable = {(n, p, c) for n, t, p, c in joints if t != 'fixed'}
    assert set(tree.fixed) == fixed
    assert set(tree.movable) == movable
    assert len(tree.fixed) + len(tree.movable) == len(joints)


@pytest.mark.parametrize('robot', ROBOTS)
def test_link_transforms_equal_pinocchio_forward_kinematics(robot):
    model = FreeFloatingModel.from_robot(robot)
    tree = LinkTree(model)
    rng = np.random.default_rng(3)
    pm = model.pin_model
    data = pm.createData()
    for _ in range(5):
        q = rng.uniform(np.maximum(model.lower, -2.0), np.minimum(model.upper, 2.0))
        poses = compose(tree.static_transforms() + tree.moving_transforms(q), model.root_link)
        pin.framesForwardKinematics(pm, data, model.pin_configuration(q))
        root = data.oMf[pm.getFrameId(model.root_link)]
        links = {c for _, _, c in tree.fixed + tree.movable}
        assert links and links <= poses.keys()
        for link in links:
            M = root.actInv(data.oMf[pm.getFrameId(link)])
            R, p = poses[link]
            np.testing.assert_allclose(R, M.rotation, atol=1e-12)
            np.testing.assert_allclose(p, M.translation, atol=1e-12)


def test_falling_cat_closed_form():
    """The links front -> waist at (-0.11, 0, 0) about y by spine_pitch; waist -> rear about z."""
    model = FreeFloatingModel.from_robot('falling_cat')
    tree = LinkTree(model)
    a, b = 0.4, -0.7
    q = np.zeros(model.n)
    q[model.joint_names.index('spine_pitch')] = a
    q[model.joint_names.index('spine_yaw')] = b
    tf = {(t.parent, t.child): t for t in tree.moving_transforms(q)}
    pitch = tf[('front', 'waist')]
    np.testing.assert_allclose(pitch.translation, [-0.11, 0, 0], atol=1e-15)
    np.testing.assert_allclose(so3.matrix_from_quat(pitch.rotation), so3.exp([0, a, 0]), atol=1e-14)
    yaw = tf[('waist', 'rear')]
    np.testing.assert_allclose(so3.matrix_from_quat(yaw.rotation), so3.exp([0, 0, b]), atol=1e-14)
    assert tree.static_transforms() == []


def test_held_joint_is_static():
    model = FreeFloatingModel.from_robot('falling_cat', locked_joints={'spine_yaw': 0.3})
    tree = LinkTree(model)
    assert [c for _, _, c in tree.movable] == ['waist']
    (st,) = tree.static_transforms()
    assert (st.parent, st.child) == ('waist', 'rear')
    assert math.isclose(so3.angle_between(so3.matrix_from_quat(st.rotation), np.eye(3)), 0.3)


@pytest.mark.parametrize(
    'robot,reference',
    [('falling_cat', None), ('satellite_arm', 'arm_link4'), ('solo12', 'FL_LOWER_LEG')],
)
def test_world_to_root_puts_the_com_at_the_origin(robot, reference):
    model = FreeFloatingModel.from_robot(robot, reference_frame=reference)
    tree = LinkTree(model)
    rng = np.random.default_rng(5)
    q = rng.uniform(np.maximum(model.lower, -1.0), np.minimum(model.upper, 1.0))
    R_ref = so3.exp(rng.normal(size=3))
    tree.moving_transforms(q)
    R_rr, p_rr = tree.root_in_reference()
    R_root, p_root = world_to_root(R_ref, model.com(q), R_rr, p_rr)
    # the reference link's attitude in the world is the estimate R_ref
    poses = compose(tree.static_transforms() + tree.moving_transforms(q), model.root_link)
    R_link, p_link = poses[model.reference_frame]
    np.testing.assert_allclose(R_root @ R_link, R_ref, atol=1e-12)
    # the total CoM (Pinocchio, root frame, base at identity) lands at the world origin

    pm = model.pin_model
    com_root = pin.centerOfMass(pm, pm.createData(), model.pin_configuration(q))
    np.testing.assert_allclose(R_root @ com_root + p_root, 0, atol=1e-12)
    if reference is None:
        np.testing.assert_allclose(R_root, R_ref)
