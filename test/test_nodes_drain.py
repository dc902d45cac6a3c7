"""A stop loses nothing that arrived: :func:`gauge_ros.nodes.lifecycle.drain`.

A composed launch that falls behind real time (2 cores, the sim, gauge and logger on one
executor) still holds seconds of samples in its subscriptions' queues when SIGINT comes; the
demo's bag used to end 3.6 s of sim time before the motion did (offline vs live 41 deg).  Here
the backlog is made on purpose: 2,000 messages published while the executor does not spin, then
the stop.  The bag, read by the third-party ``rosbags``, must hold every one of them.
"""

import time

import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String

from gauge_ros.nodes.lifecycle import drain, node_executor
from gauge_ros.nodes.logger import LoggerNode

pytestmark = pytest.mark.ros

QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
STORE = get_typestore(Stores.ROS2_KILTED)
BACKLOG = 2000


def _spin_until(ex, done, what, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        ex.spin_once(timeout_sec=0.02)


def test_drain_runs_the_backlog_and_stops_when_quiet(ros_context):
    node = rclpy.create_node('drain_probe', context=ros_context)
    got = []
    node.create_subscription(String, 'backlog', got.append, QOS)
    node.create_timer(0.25, lambda: None)  # a timer alone must not keep the drain going
    pub = node.create_publisher(String, 'backlog', QOS)
    ex = node_executor(context=ros_context)
    ex.add_node(node)
    try:
        _spin_until(ex, lambda: pub.get_subscription_count() > 0, 'the match')
        for i in range(BACKLOG):
            pub.publish(String(data=str(i)))
        t0 = time.monotonic()
        drain(ex)
        took = time.monotonic() - t0
        assert [m.data for m in got] == [str(i) for i in range(BACKLOG)]
        assert took < 9.0, f'the drain ran to its budget ({took:.1f} s): never quiet'
    finally:
        ex.remove_node(node)
        node.destroy_node()


def test_the_logger_records_its_backlog_at_the_stop(ros_context, tmp_path):
    bag = tmp_path / 'late'
    logger = LoggerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('bag_path', value=str(bag)),
            Parameter('topics', value=['chatter']),
            Parameter('discovery_period', value=0.1),
        ],
    )
    talker = rclpy.create_node('talker', context=ros_context)
    pub = talker.create_publisher(String, 'chatter', QOS)
    ex = node_executor(context=ros_context)
    ex.add_node(logger)
    ex.add_node(talker)
    try:
        _spin_until(ex, lambda: pub.get_subscription_count() > 0, 'the logger to subscribe')
        for i in range(BACKLOG):  # the executor is "behind": nothing is taken yet
            pub.publish(String(data=str(i)))
        drain(ex)  # what the launchers do after the stop, before the nodes are destroyed
        logger.close()
    finally:
        ex.remove_node(logger)
        ex.remove_node(talker)
        logger.destroy_node()
        talker.destroy_node()
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == '/chatter']
        data = [STORE.deserialize_cdr(raw, c.msgtype).data for c, _, raw in r.messages(conns)]
    assert data == [str(i) for i in range(BACKLOG)]
