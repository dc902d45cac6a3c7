"""What a real robot stack sends the live nodes: extra joints and best-effort sensor topics.

* joint names the URDF lacks (a gripper, a lidar spinner) are skipped with one warning per
  name, as robot_state_publisher does, counted as ``ignored.unknown_joint``, and the sample is
  used; ``strict_joints`` refuses the message (``bad.unknown_joint``);
* ``joint_states`` / ``imu`` publishers with SensorDataQoS (best effort, REP 2003) and with
  reliable QoS are both answered (the subscriptions are best effort).
"""

from pathlib import Path

import numpy as np
import pytest
from helpers.node_inputs import Nodes, rigid_rotation_check
from helpers.ros import joint_state as js
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from gauge_ros.estimation.imu_stream import ImuStage
from gauge_ros.estimation.joints import JointStateMapper
from gauge_ros.estimation.stream import JointStateStream
from gauge_ros.io.qos import sensor_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.model.robots import resolve_robot
from gauge_ros.nodes.convert import array_to_vector3, ns_to_stamp, stamp_to_ns
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.shape_estimator import ShapeEstimatorNode
from gauge_ros_interfaces.msg import ShapeState
from gauge_ros_interfaces.srv import SetAngularMomentum

pytestmark = pytest.mark.ros

CAT = Path(resolve_robot('falling_cat')).read_text()
NAMES = ['spine_pitch', 'spine_yaw']


def _shape_states(probe):
    got = []
    probe.node.create_subscription(ShapeState, 'shape_state', got.append, sensor_qos())
    return got


def test_unknown_joints_are_ignored_counted_and_the_sample_used(ros_context):
    nodes = Nodes(
        ros_context,
        [GaugeNode, ShapeEstimatorNode],
        [('robot_description', CAT), ('use_imu', False)],
    )
    gauge, est = nodes.nodes
    probe = Observer(ros_context)
    got = _shape_states(probe)
    try:
        assert probe.wait(lambda: probe.pub_js.get_subscription_count() >= 2, timeout=10)
        assert probe.wait(lambda: gauge.models.model is not None and est.models.model is not None)
        layout = ['gripper', NAMES[0], 'lidar_spin', NAMES[1]]
        stamps = []
        for k in range(5):
            t = 1.0 + 0.01 * k
            q = [0.1 + 0.02 * k, -0.2]
            probe.pub_js.publish(js(layout, [9.0, q[0], 8.0, q[1]], [5.0, 2.0, 5.0, 0.0], t=t))
            stamps.append(int(round(t * 1e9)))
        assert probe.wait(lambda: all(s in probe.attitude for s in stamps)), probe.diag('gauge')
        assert probe.wait(lambda: len(got) == 5), probe.diag('shape_estimator')
        # the known joints were read at their places (the extra names did not shift them)
        assert got[-1].positions.tolist() == pytest.approx([0.18, -0.2])
        assert got[-1].velocities.tolist() == pytest.approx([2.0, 0.0])
        model = FreeFloatingModel.from_urdf_string(CAT)
        ref = model.gauge_terms(np.array([0.18, -0.2]), np.array([2.0, 0.0]))
        Ls = got[-1].shape_angular_momentum
        assert [Ls.x, Ls.y, Ls.z] == pytest.approx(ref.shape_momentum.tolist(), abs=1e-12)
        for name in ('gauge', 'shape_estimator'):
            assert probe.wait(
                lambda name=name: probe.diag(name).get('ignored.unknown_joint') == '5'
            ), probe.diag(name)
            d = probe.diag(name)
            assert 'bad.unknown_joint' not in d and d['ignored_joints'] == 'gripper lidar_spin'
        assert gauge.mapper.unknown_names == est.mapper.unknown_names == {'gripper', 'lidar_spin'}
        # a message with no joint of the model at all has nothing to use: bad
        probe.pub_js.publish(js(['gripper'], [1.0], t=2.0))
        assert probe.wait(lambda: probe.diag('gauge').get('bad.unknown_joint') == '1')
    finally:
        probe.close()
        nodes.close()


def test_strict_joints_refuses_unknown_names(ros_context):
    nodes = Nodes(
        ros_context, [ShapeEstimatorNode], [('robot_description', CAT), ('strict_joints', True)]
    )
    probe = Observer(ros_context)
    got = _shape_states(probe)
    try:
        assert probe.wait(lambda: probe.pub_js.get_subscription_count() > 0, timeout=10)
        assert probe.wait(lambda: nodes.nodes[0].models.model is not None)
        probe.pub_js.publish(js(NAMES + ['gripper'], [0.1, 0.2, 0.0], t=1.0))
        probe.pub_js.publish(js(NAMES, [0.1, 0.2], t=1.1))
        assert probe.wait(lambda: probe.diag('shape_estimator').get('bad.unknown_joint') == '1')
        assert probe.wait(lambda: len(got) == 1)
        assert stamp_to_ns(got[0].header.stamp) == 1_100_000_000
        assert "['gripper']" in probe.diag('shape_estimator')['last.unknown_joint']
    finally:
        probe.close()
        nodes.close()


@pytest.mark.parametrize('reliability', ['best_effort', 'reliable'])
def test_best_effort_and_reliable_publishers_are_answered(ros_context, reliability):
    """A driver publishing SensorDataQoS (best effort) is heard: a reliable subscription would
    not match it at all (get_subscription_count stays 0)."""
    qos = QoSProfile(
        depth=1000,
        reliability=ReliabilityPolicy.BEST_EFFORT
        if reliability == 'best_effort'
        else ReliabilityPolicy.RELIABLE,
    )
    nodes = Nodes(
        ros_context,
        [GaugeNode, ShapeEstimatorNode],
        [('robot_description', CAT), ('imu_mode', 'fuse')],
    )
    probe = Observer(ros_context, commands=False)
    got = _shape_states(probe)
    pub_js = probe.node.create_publisher(JointState, 'joint_states', qos)
    pub_imu = probe.node.create_publisher(Imu, 'imu', qos)
    try:
        # at least: the readers of the previous case's nodes may still be listed on the domain
        # until discovery drops them (a clean clone saw 3 and 2); the answers below are the test
        assert probe.wait(
            lambda: pub_js.get_subscription_count() >= 2 and pub_imu.get_subscription_count() >= 1,
            timeout=10,
        ), (pub_js.get_subscription_count(), pub_imu.get_subscription_count())
        assert probe.wait(lambda: all(n.models.model is not None for n in nodes.nodes))
        stamps = []
        for k in range(20):
            t_ns = 1_000_000_000 + 10_000_000 * k
            msg = js(NAMES, [0.1 + 0.01 * k, 0.0], [1.0, 0.0], t=t_ns * 1e-9)
            imu = Imu()
            ns_to_stamp(t_ns, imu.header.stamp)
            imu.header.frame_id = 'front'
            pub_imu.publish(imu)
            pub_js.publish(msg)
            stamps.append(t_ns)
            probe.wait(lambda t_ns=t_ns: t_ns in probe.attitude, timeout=0.5)
        # best effort may drop a sample under load; most arrive, and the filter got the imu
        assert probe.wait(lambda: len(set(stamps) & probe.attitude.keys()) >= 10), len(
            probe.attitude
        )
        assert probe.wait(lambda: len(got) >= 10)
        assert nodes.nodes[0].fusion is not None and nodes.nodes[0].fusion.updates >= 5
    finally:
        probe.close()
        nodes.close()


def _offline_fusion(model, samples, imu_link):
    """The filter fed ``samples`` (('js', stamp ns) at the frozen zero shape, ('imu', stamp ns,
    omega)) offline, as ``gauge-ros replay --imu fuse`` runs it: JointStateStream and ImuStage
    of gauge_ros.estimation with the node's defaults; its GyroFusion."""
    L0 = np.zeros(3)
    stream = JointStateStream(lambda: 0, angular_momentum=L0)
    stream.set_model(model, JointStateMapper(model))
    stage = ImuStage(
        stream.integrator, 'fuse', lambda: True, angular_momentum=L0, imu_link=imu_link
    )
    stage.set_model(model)
    for item in samples:
        if item[0] == 'imu':
            stage.imu(item[1], np.asarray(item[2], dtype=float), '', lambda: 0)
        else:
            stream.push_imu_stage(stage, item[1], NAMES, [0.0, 0.0], [0.0, 0.0])
    return stage.fusion


def test_fuse_mode_services_and_covariance(ros_context):
    """imu_mode fuse: the first gyro sample sets L = R I^S (omega + Omega) (eq. (31)); a frozen
    shape then turns rigidly, R(t) = R(t0) exp(t [I^-1 L]x); set_angular_momentum restarts the
    filter with that L, reset with a new filter; the odometry carries the filter's covariance;
    an imu_link the model lacks is counted (bad_imu_link)."""
    model = FreeFloatingModel.from_urdf_string(CAT)
    I = model.locked_inertia(np.zeros(2))
    evals, evecs = np.linalg.eigh(I)
    axis = evecs[:, 0]
    nodes = Nodes(
        ros_context,
        [GaugeNode],
        [('robot_description', CAT), ('imu_mode', 'fuse'), ('imu_link', 'no_such_link')],
    )
    node = nodes.nodes[0]
    probe = Observer(ros_context)
    odom = []
    probe.node.create_subscription(Odometry, 'gauge/odometry', odom.append, sensor_qos())
    imu_pub = probe.node.create_publisher(Imu, 'imu', 10)
    try:
        assert probe.wait(
            lambda: (
                probe.pub_js.get_subscription_count() > 0 and imu_pub.get_subscription_count() > 0
            ),
            timeout=10,
        )
        assert probe.wait(lambda: node.models.model is not None)
        w0 = 0.8 * axis
        imu = Imu()
        ns_to_stamp(1_000_000_000, imu.header.stamp)
        array_to_vector3(w0, imu.angular_velocity)
        # the joint sample first (the filter needs a gauge prediction), then the gyro
        probe.pub_js.publish(js(NAMES, [0.0, 0.0], [0.0, 0.0], t=0.995))
        assert probe.wait(lambda: node.fusion is not None and node.fusion.t is not None)
        assert not probe.attitude  # an imu publisher exists: nothing before L is known
        imu_pub.publish(imu)  # newer than the joint sample: held for the one stamped like it
        assert probe.wait(lambda: len(node._pending_imu) == 1)
        assert not node.fusion.initialized
        err = rigid_rotation_check(node, probe, 1.0, w0)
        assert err < 1e-6, err
        assert np.allclose(node.fusion.angular_momentum, I @ w0, rtol=1e-9)
        assert probe.wait(lambda: probe.diag('gauge').get('bad.bad_imu_link') == '1')
        assert probe.wait(lambda: probe.diag('gauge').get('imu_latched') == 'True')
        # the published covariance of the last sample (t = 2 s) is the filter's for exactly the
        # samples the node was sent: the same samples through estimation's pure stages offline
        last_ns = 2_000_000_000
        assert probe.wait(lambda: odom and stamp_to_ns(odom[-1].header.stamp) == last_ns)
        samples = [('js', 995_000_000), ('imu', 1_000_000_000, w0)]
        samples += [('js', 1_000_000_000 + k * 5_000_000) for k in range(201)]
        P_pose, P_twist = _offline_fusion(model, samples, 'no_such_link').odometry_covariance(1e6)
        assert odom[-1].pose.covariance.tolist() == P_pose.ravel().tolist()
        assert odom[-1].twist.covariance.tolist() == P_twist.ravel().tolist()
        pose = np.array(odom[-1].pose.covariance).reshape(6, 6)
        assert np.all(np.linalg.eigvalsh(pose[3:, 3:]) > 0)

        cli = probe.node.create_client(SetAngularMomentum, 'gauge/set_angular_momentum')
        assert cli.wait_for_service(timeout_sec=10)
        L = 0.05 * (node.attitude @ axis)
        fut = cli.call_async(SetAngularMomentum.Request(angular_momentum=array_to_vector3(L)))
        assert probe.wait(lambda: fut.done(), timeout=10) and fut.result().success
        assert np.allclose(node.fusion.angular_momentum, L, rtol=1e-12)
        err = rigid_rotation_check(node, probe, 3.0, 0.05 * axis / evals[0])
        assert err < 1e-6, err

        rcli = probe.node.create_client(Trigger, 'gauge/reset')
        assert rcli.wait_for_service(timeout_sec=10)
        fut = rcli.call_async(Trigger.Request())
        assert probe.wait(lambda: fut.done(), timeout=10) and fut.result().success
        assert 'estimated again from the imu' in fut.result().message
        assert node.fusion is None
    finally:
        probe.close()
        nodes.close()
