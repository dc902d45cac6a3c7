"""Managed (lifecycle) nodes (issue 24 item 3): gauge, shape_estimator and planner are rclpy
lifecycle nodes, driven here only through their standard services from a client node, as
``ros2 lifecycle get|set|list`` drives them.

The rule under test (gauge_ros.nodes.managed): inactive = no output, but the inputs are still
consumed, so on activate the gauge node resumes from the attitude the robot really has.  The
oracle is a second gauge node, never deactivated, on the very same joint_states (one publisher,
heard by both over DDS): after re-activation the managed node's ``gauge/attitude`` equals the
oracle's at every stamp to 1e-9 rad, although the robot (the falling cat, free floating, L = 0)
turned by degrees while the managed node was silent, so resuming from the attitude stored at
deactivation would miss by those degrees.
"""

from __future__ import annotations

import math
import sys
import time
import uuid

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from helpers.lifecycle_client import LifecycleClient
from helpers.ros import ChildProcess
from helpers.ros import joint_state as js
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos
from gauge_ros.nodes.convert import quat_msg_to_wxyz, stamp_to_ns
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.shape_estimator import ShapeEstimatorNode
from gauge_ros_interfaces.msg import GaugeState, ShapeState

pytestmark = pytest.mark.ros

DT = 0.005  # 200 Hz stamps
PHASE = 200  # samples per phase: active, inactive, active again


def _params(**extra):
    p = {'urdf_path': 'falling_cat', 'use_imu': False, 'diagnostics_period': 0.0, **extra}
    return [Parameter(k, value=v) for k, v in p.items()]


def _sample(names, k):
    """Joint sample k: each joint on its own sinusoid (large motion: the cat turns)."""
    t = 1.0 + DT * k
    w = 2.0 * math.pi * 0.7
    q = [0.8 * math.sin(w * t + 1.3 * i) for i in range(len(names))]
    qd = [0.8 * w * math.cos(w * t + 1.3 * i) for i in range(len(names))]
    return js(names, q, qd, t=t)


def _wait(cond, timeout=20.0):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.005)
    return cond()


class _Rig:
    """Nodes on one background executor, a probe that publishes /joint_states and records
    every output of the managed gauge node by topic (stamp ns -> message) and the oracle's
    attitude."""

    def __init__(self, ctx, nodes, joint_topic='/joint_states'):
        self.nodes = nodes
        self.probe = rclpy.create_node('lifecycle_probe', context=ctx)
        self.pub = self.probe.create_publisher(type(_sample(['a'], 0)), joint_topic, sensor_qos())
        self.got: dict[str, dict[int, object]] = {}
        for topic, cls in (
            ('/m/gauge/attitude', QuaternionStamped),
            ('/m/gauge/omega', Vector3Stamped),
            ('/m/gauge/odometry', Odometry),
            ('/m/gauge_state', GaugeState),
            ('/o/gauge/attitude', QuaternionStamped),
            ('/shape_state', ShapeState),
        ):
            self.got[topic] = {}
            self.probe.create_subscription(
                cls,
                topic,
                lambda m, d=self.got[topic]: d.__setitem__(stamp_to_ns(m.header.stamp), m),
                sensor_qos(),
            )
        self.ex = SingleThreadedExecutor(context=ctx)
        for n in [*nodes, self.probe]:
            self.ex.add_node(n)
        self.spin = BackgroundSpin(self.ex, 0.01)

    def close(self):
        self.spin.stop(3.0)
        for n in [*self.nodes, self.probe]:
            self.ex.remove_node(n)
            n.destroy_node()
        self.ex.shutdown(1.0)


def _attitude(msg) -> np.ndarray:
    return so3.matrix_from_quat(np.asarray(quat_msg_to_wxyz(msg.quaternion)))


def _remap(topic='/joint_states'):
    return ['--ros-args', '-r', f'joint_states:={topic}']


def test_deactivated_gauge_is_silent_and_resumes_from_the_true_attitude(ros_context):
    managed = GaugeNode(
        context=ros_context, namespace='/m', cli_args=_remap(), parameter_overrides=_params()
    )
    oracle = GaugeNode(
        context=ros_context, namespace='/o', cli_args=_remap(), parameter_overrides=_params()
    )
    rig = _Rig(ros_context, [managed, oracle])
    try:
        life = LifecycleClient(rig.probe, '/m/gauge')
        assert life.wait()
        assert life.state() == 'active'
        assert set(life.transitions()) == {'deactivate', 'shutdown'}
        names = managed.joint_names
        assert names and names == oracle.joint_names
        # both nodes hear the probe before anything is sent (reliable: nothing lost after)
        assert _wait(lambda: rig.pub.get_subscription_count() >= 2)
        assert _wait(lambda: rig.probe.count_publishers('/m/gauge/attitude') >= 1)
        k = 0

        def phase(n_samples):
            nonlocal k
            for _ in range(n_samples):
                rig.pub.publish(_sample(names, k))
                k += 1
            assert _wait(lambda: managed.diag.good == oracle.diag.good == k), (
                managed.diag.good,
                oracle.diag.good,
                k,
                managed.diag.counts,
            )

        phase(PHASE)  # 1: active
        assert _wait(lambda: len(rig.got['/o/gauge/attitude']) == k)
        assert _wait(lambda: len(rig.got['/m/gauge/attitude']) == k)
        R_before = _attitude(rig.got['/m/gauge/attitude'][max(rig.got['/m/gauge/attitude'])])

        assert life.set('deactivate')  # ros2 lifecycle set /m/gauge deactivate
        assert life.state() == 'inactive'
        assert set(life.transitions()) == {'activate', 'cleanup', 'shutdown'}
        quiet_from = stamp_to_ns(_sample(names, k).header.stamp)
        phase(PHASE)  # 2: inactive -- every sample consumed (diag.good counts it)
        quiet_to = stamp_to_ns(_sample(names, k - 1).header.stamp)
        assert life.set('activate')
        assert life.state() == 'active'
        phase(PHASE)  # 3: active again
        assert _wait(lambda: len(rig.got['/o/gauge/attitude']) == k)
        assert _wait(lambda: len(rig.got['/m/gauge/attitude']) == 2 * PHASE)

        # inactive: no output at all (the oracle published every one of those samples)
        for topic in ('/m/gauge/attitude', '/m/gauge/omega', '/m/gauge/odometry', '/m/gauge_state'):
            silent = [t for t in rig.got[topic] if quiet_from <= t <= quiet_to]
            assert not silent, f'{topic}: {len(silent)} messages while inactive'
        assert sum(quiet_from <= t <= quiet_to for t in rig.got['/o/gauge/attitude']) == PHASE

        # the robot turned while the node was inactive: resuming from R_before would be wrong
        first_after = min(t for t in rig.got['/m/gauge/attitude'] if t > quiet_to)
        R_after = _attitude(rig.got['/m/gauge/attitude'][first_after])
        assert so3.angle_between(R_before, R_after) > math.radians(2.0)
        # ... and every estimate after re-activation is the always-active oracle's
        err = max(
            so3.angle_between(_attitude(m), _attitude(rig.got['/o/gauge/attitude'][t]))
            for t, m in rig.got['/m/gauge/attitude'].items()
        )
        turned = math.degrees(so3.angle_between(R_before, R_after))
        print(
            f'turned {turned:.3g} deg while inactive; after re-activation vs oracle {err:.3g} rad'
        )
        assert err < 1e-9, err
    finally:
        rig.close()


def test_unconfigured_until_configured_and_cleanup_releases_the_model(ros_context):
    """autostart false (launcher --no-autostart): no model, no input, no output until
    configure and activate; cleanup releases the model and the attitude."""
    # a topic of its own: the subscription count below must not see another test's nodes
    topic = f'/joint_states_{uuid.uuid4().hex[:8]}'
    node = GaugeNode(
        context=ros_context,
        namespace='/m',
        cli_args=_remap(topic),
        parameter_overrides=_params(autostart=False),
    )
    est = ShapeEstimatorNode(
        context=ros_context, cli_args=_remap(topic), parameter_overrides=_params(autostart=False)
    )
    rig = _Rig(ros_context, [node, est], topic)
    try:
        life, est_life = (
            LifecycleClient(rig.probe, '/m/gauge'),
            LifecycleClient(rig.probe, '/shape_estimator'),
        )
        assert life.wait() and est_life.wait()
        assert life.state() == est_life.state() == 'unconfigured'
        assert set(life.transitions()) == {'configure', 'shutdown'}
        assert node.models.model is None and est.models.model is None
        assert rig.pub.get_subscription_count() == 0  # no joint_states subscription yet

        assert life.set('configure') and est_life.set('configure')
        assert life.state() == 'inactive' and node.models.model is not None
        names = node.joint_names
        assert _wait(lambda: rig.pub.get_subscription_count() >= 2)
        assert life.set('activate') and est_life.set('activate')
        assert _wait(lambda: rig.probe.count_publishers('/m/gauge/attitude') >= 1)
        assert _wait(lambda: est.pub.get_subscription_count() >= 1)
        for k in range(20):
            rig.pub.publish(_sample(names, k))
        assert _wait(lambda: len(rig.got['/m/gauge/attitude']) == 20)
        assert _wait(lambda: len(rig.got['/shape_state']) == 20)
        assert so3.angle_between(node.attitude, np.eye(3)) > 0.0
        assert node.diag.values['lifecycle_state'] == 'active'

        assert life.set('deactivate') and life.set('cleanup')
        assert life.state() == 'unconfigured'
        assert node.models.model is None and node.mapper is None
        assert so3.angle_between(node.attitude, np.eye(3)) == 0.0  # released with the model
        assert node.diag.values['lifecycle_state'] == 'unconfigured'
        # and it comes back: configure builds (and warms) the model again
        assert life.set('configure') and node.models.model is not None
    finally:
        rig.close()


@pytest.mark.parametrize('mode', ['--composed', '--processes'])
def test_launcher_no_autostart_leaves_the_managed_nodes_unconfigured(ros_context, mode, tmp_path):
    """``gauge-ros launch estimator --record --no-autostart``: shape_estimator, gauge and the
    logger wait unconfigured (no bag made); ``ros2 lifecycle set /gauge configure`` /
    ``activate`` bring gauge up."""
    bag = tmp_path / 'bag'
    launcher = ChildProcess(
        [
            sys.executable,
            '-m',
            'gauge_ros.cli',
            'launch',
            'estimator',
            '--urdf',
            'falling_cat',
            '--no-planner',
            '--record',
            '--set',
            f'logger.bag_path={bag}',
            '--no-autostart',
            mode,
        ]
    )
    probe = rclpy.create_node('lifecycle_cli', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    spin = BackgroundSpin(ex, 0.01)
    try:
        gauge, est = LifecycleClient(probe, '/gauge'), LifecycleClient(probe, '/shape_estimator')
        logger = LifecycleClient(probe, '/logger')
        assert gauge.wait() and est.wait() and logger.wait(), launcher.output()
        assert gauge.state() == est.state() == logger.state() == 'unconfigured'
        assert not bag.exists(), launcher.output()
        assert gauge.set('configure') and gauge.set('activate'), launcher.output()
        assert gauge.state() == 'active' and est.state() == 'unconfigured'
        assert _wait(lambda: probe.count_publishers('/gauge/attitude') >= 1)
    finally:
        spin.stop(3.0)
        ex.remove_node(probe)
        probe.destroy_node()
        ex.shutdown(1.0)
        rc = launcher.stop()
    assert rc == 0, launcher.output()
