"""TF on ROS: world -> root on /tf equals gauge/attitude stamp by stamp (CoM at the origin),
the links' /tf and /tf_static equal Pinocchio forward kinematics of the published joints,
tf_rate limits /tf by stamp, and a bag recorded by the logger of ``gauge-ros launch sim`` holds
/tf and /tf_static (estimate and truth/ side by side) and opens in rosbags."""

import math
import signal
import sys
import threading
import time

import numpy as np
import pinocchio as pin
import pytest
import rclpy
from geometry_msgs.msg import QuaternionStamped
from helpers.ros import ChildProcess
from helpers.ros import joint_state as js
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos, tf_qos, tf_static_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes.convert import quat_msg_to_wxyz, stamp_to_ns
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.shape_estimator import ShapeEstimatorNode

wait = Observer.wait

pytestmark = pytest.mark.ros


class TFProbe:
    """/tf (by (parent, child) and stamp), /tf_static, gauge/attitude (by stamp)."""

    def __init__(self, ctx):
        self.node = rclpy.create_node('tf_probe', context=ctx)
        self.lock = threading.Lock()
        self.tf: dict[tuple[str, str], dict[int, object]] = {}
        self.static: dict[tuple[str, str], object] = {}
        self.attitude: dict[int, np.ndarray] = {}
        n = self.node
        n.create_subscription(TFMessage, '/tf', self._on_tf, tf_qos())
        n.create_subscription(TFMessage, '/tf_static', self._on_static, tf_static_qos())
        n.create_subscription(QuaternionStamped, 'gauge/attitude', self._on_att, sensor_qos())
        self.pub_js = n.create_publisher(JointState, 'joint_states', sensor_qos())
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(n)
        self.spin = BackgroundSpin(self.ex)

    def _on_tf(self, m):
        with self.lock:
            for t in m.transforms:
                key = (t.header.frame_id, t.child_frame_id)
                self.tf.setdefault(key, {})[stamp_to_ns(t.header.stamp)] = t.transform

    def _on_static(self, m):
        with self.lock:
            for t in m.transforms:
                self.static[(t.header.frame_id, t.child_frame_id)] = t.transform

    def _on_att(self, m):
        with self.lock:
            self.attitude[stamp_to_ns(m.header.stamp)] = quat_msg_to_wxyz(m.quaternion)

    def close(self):
        """Stop spinning and destroy the probe node."""
        self.spin.stop(3.0)
        self.ex.remove_node(self.node)
        self.node.destroy_node()


def _pose(tr):
    R = so3.matrix_from_quat(quat_msg_to_wxyz(tr.rotation))
    p = np.array([tr.translation.x, tr.translation.y, tr.translation.z])
    return R, p


@pytest.fixture
def tf_nodes(ros_context):
    made = []

    def make(robot, tf_rate=0.0, extra=()):
        params = [
            Parameter('urdf_path', value=robot),
            Parameter('use_imu', value=False),
            Parameter('tf_rate', value=tf_rate),
            *(Parameter(k, value=v) for k, v in extra),
        ]
        nodes = [
            cls(context=ros_context, parameter_overrides=params)
            for cls in (GaugeNode, ShapeEstimatorNode)
        ]
        ex = SingleThreadedExecutor(context=ros_context)
        for n in nodes:
            ex.add_node(n)
        made.append((nodes, ex, BackgroundSpin(ex)))
        probe = TFProbe(ros_context)
        made.append(([probe], None, None))
        assert wait(lambda: probe.pub_js.get_subscription_count() >= 2)
        return nodes, probe

    yield make
    for nodes, ex, spin in reversed(made):
        if ex is None:
            nodes[0].close()
            continue
        spin.stop(3.0)
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()


def _loop(model, k, n=60):
    """A closed joint loop sampled at 100 Hz (stamps from 1 s)."""
    t = 1.0 + 0.01 * k
    a = 2 * math.pi * k / n
    q = np.zeros(model.n)
    q[0], q[1 % model.n] = 0.4 * math.sin(a), 0.4 * (1 - math.cos(a))
    qd = np.zeros(model.n)
    qd[0], qd[1 % model.n] = 0.4 * math.cos(a) * 2 * math.pi / (n * 0.01), 0.0
    return t, q, qd


@pytest.mark.parametrize('robot,reference', [('falling_cat', ''), ('satellite_arm', 'arm_link3')])
def test_world_to_root_equals_gauge_attitude_and_links_equal_fk(tf_nodes, robot, reference):
    extra = [('reference_frame', reference)] if reference else []
    (gauge, est), probe = tf_nodes(robot, extra=extra)
    model = FreeFloatingModel.from_robot(robot, reference_frame=reference or None)
    root = model.root_link
    sent = {}
    for k in range(60):
        t, q, qd = _loop(model, k)
        msg = js(model.joint_names, q, qd, t=t)
        sent[stamp_to_ns(msg.header.stamp)] = q
        probe.pub_js.publish(msg)
        time.sleep(0.003)
    last = max(sent)
    assert wait(lambda: last in probe.attitude and last in probe.tf.get(('world', root), {}))
    world = probe.tf[('world', root)]
    assert set(world) == set(sent)  # tf_rate 0: every sample
    pm = model.pin_model
    data = pm.createData()
    fid_root = pm.getFrameId(root)
    fid_ref = pm.getFrameId(model.reference_frame)
    for stamp, q in sent.items():
        R_root, p_root = _pose(world[stamp])
        pin.framesForwardKinematics(pm, data, model.pin_configuration(q))
        M_ref = data.oMf[fid_root].actInv(data.oMf[fid_ref])
        # the reference link's attitude is gauge/attitude of the same stamp
        R_ref = so3.matrix_from_quat(probe.attitude[stamp])
        assert math.degrees(so3.angle_between(R_root @ M_ref.rotation, R_ref)) < 1e-6
        # the CoM sits at the world origin (paper eq. (1), c = 0)
        com = pin.centerOfMass(pm, data, model.pin_configuration(q))
        np.testing.assert_allclose(R_root @ com + p_root, 0, atol=1e-6)
        # every movable joint's transform is Pinocchio's parent -> child placement
        for (parent, child), by_stamp in probe.tf.items():
            if parent == 'world':
                continue
            M = data.oMf[pm.getFrameId(parent)].actInv(data.oMf[pm.getFrameId(child)])
            R, p = _pose(by_stamp[stamp])
            np.testing.assert_allclose(R, M.rotation, atol=1e-6)
            np.testing.assert_allclose(p, M.translation, atol=1e-9)
    movable = {(p, c) for _, p, c in est.tf.tree.movable}
    assert movable and movable <= set(probe.tf)
    # the rotation actually changed over the loop (the check above can fail)
    first = min(sent)
    turned = so3.angle_between(_pose(world[first])[0], _pose(world[last])[0])
    assert turned > 1e-4


def test_tf_static_fixed_joints_late_subscriber_and_tf_rate(tf_nodes, ros_context):
    (gauge, est), probe = tf_nodes('satellite_arm', tf_rate=20.0)
    model = FreeFloatingModel.from_robot('satellite_arm')
    fixed = {(p, c) for _, p, c in est.tf.tree.fixed}
    assert ('bus', 'left_panel') in fixed and ('arm_link7', 'arm_tool') in fixed
    assert wait(lambda: set(probe.static) == fixed)  # transient_local: a late joiner gets it
    pm = model.pin_model
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, model.pin_configuration(model.neutral()))
    for (parent, child), tr in probe.static.items():
        M = data.oMf[pm.getFrameId(parent)].actInv(data.oMf[pm.getFrameId(child)])
        R, p = _pose(tr)
        np.testing.assert_allclose(R, M.rotation, atol=1e-9)
        np.testing.assert_allclose(p, M.translation, atol=1e-12)
    # 100 Hz stamps, tf_rate 20: /tf every 50 ms of stamp time (from the first sample)
    for k in range(100):
        t, q, qd = _loop(model, k, n=100)
        probe.pub_js.publish(js(model.joint_names, q, qd, t=t))
        time.sleep(0.003)
    assert wait(lambda: 1_990_000_000 in probe.attitude)
    assert wait(lambda: len(probe.tf.get(('world', 'bus'), {})) >= 20)
    for key in [('world', 'bus'), ('bus', 'arm_link1')]:
        stamps = sorted(probe.tf[key])
        assert stamps[0] == 1_000_000_000
        assert np.all(np.diff(stamps) == 50_000_000), (key, np.diff(stamps))
    assert len(probe.tf[('world', 'bus')]) == 20


def test_links_left_to_robot_state_publisher(tf_nodes):
    """publish_tf false on the estimator: no link TF; the gauge node still gives world -> root."""
    (gauge, est), probe = tf_nodes('falling_cat')

    est.set_parameters([Parameter('publish_tf', value=False)])
    model = FreeFloatingModel.from_robot('falling_cat')
    for k in range(10):
        t, q, qd = _loop(model, k)
        probe.pub_js.publish(js(model.joint_names, q, qd, t=t))
        time.sleep(0.003)
    assert wait(lambda: len(probe.tf.get(('world', 'front'), {})) == 10)
    time.sleep(0.3)
    assert set(probe.tf) == {('world', 'front')}


@pytest.mark.slow
def test_logger_bag_has_tf_and_tf_static_and_opens_in_rosbags(tmp_path):
    bag = tmp_path / 'tfbag'
    proc = ChildProcess(
        [
            sys.executable,
            '-m',
            'gauge_ros.cli',
            'launch',
            'sim',
            '--robot',
            'satellite_arm',
            '--no-planner',
            '--set',
            f'logger.bag_path={bag}',
        ]
    )
    try:
        assert wait(lambda: any('recording /tf ' in x for x in proc.lines), 90), proc.output()
        assert wait(lambda: any('recording /tf_static' in x for x in proc.lines), 30)
        time.sleep(3.0)
    finally:
        rc = proc.stop(signal.SIGINT, timeout=60)
    assert rc == 0, proc.output()
    frames, static = set(), set()
    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics['/tf'] == 'tf2_msgs/msg/TFMessage'
        assert topics['/tf_static'] == 'tf2_msgs/msg/TFMessage'
        for conn, _t, raw in reader.messages():
            if conn.topic not in ('/tf', '/tf_static'):
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            for t in msg.transforms:
                pair = (t.header.frame_id, t.child_frame_id)
                (frames if conn.topic == '/tf' else static).add(pair)
    # estimate and truth side by side: world -> bus and world -> truth/bus, links under both
    assert {('world', 'bus'), ('world', 'truth/bus')} <= frames
    assert {('bus', 'arm_link1'), ('truth/bus', 'truth/arm_link1')} <= frames
    assert {('bus', 'left_panel'), ('truth/bus', 'truth/left_panel')} <= static
