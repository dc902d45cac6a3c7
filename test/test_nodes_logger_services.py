"""The logger's rosbag2 recorder services (``~/pause``, ``~/resume``, ``~/is_paused``,
``~/split_bagfile``) and ``events/write_split``, in process, against independent readers: the
bags are read by rosbags (the split bag as one bag) and each MCAP file alone by the ``mcap``
library, and the split bag replays to the attitude of the same samples in one file."""

import time

import numpy as np
import pytest
import rclpy
import yaml
from helpers.joint_bags import DT, T0, falling_cat, make_bag, motion
from mcap.reader import make_reader
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbag2_interfaces.msg import WriteSplitEvent
from rosbag2_interfaces.srv import IsPaused, Pause, Resume, SplitBagfile
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gauge_ros.nodes.logger import LoggerNode
from gauge_ros.replay import quaternion_angle_deg, replay

pytestmark = pytest.mark.ros

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
STORE = get_typestore(Stores.ROS2_KILTED)


class Rig:
    """A LoggerNode recording ``topics``, a talker and a service client on one executor."""

    def __init__(self, ctx, bag, topics):
        self.logger = LoggerNode(
            context=ctx,
            parameter_overrides=[
                Parameter('bag_path', value=str(bag)),
                Parameter('topics', value=topics),
                Parameter('discovery_period', value=0.1),
            ],
        )
        self.node = rclpy.create_node('recorder_client', context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.logger)
        self.ex.add_node(self.node)
        self.events = []
        self.node.create_subscription(WriteSplitEvent, 'events/write_split', self.events.append, 10)
        self.clients = {
            name: self.node.create_client(srv, f'/logger/{name}')
            for name, srv in (
                ('pause', Pause),
                ('resume', Resume),
                ('is_paused', IsPaused),
                ('split_bagfile', SplitBagfile),
            )
        }

    def spin_until(self, done, what, timeout_s=60.0):
        """Spin until ``done()``; fail with ``what`` after the (generous) deadline."""
        deadline = time.monotonic() + timeout_s
        while not done():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            self.ex.spin_once(timeout_sec=0.02)

    def call(self, name):
        """Call the logger's ``~/<name>`` service and return the response."""
        client = self.clients[name]
        self.spin_until(client.service_is_ready, f'service {name}')
        future = client.call_async(client.srv_type.Request())
        self.spin_until(future.done, f'{name} response')
        return future.result()

    def wait_taken(self, n):
        """Until the logger's callback has taken ``n`` messages in all: handed to the writer
        (its diagnostics count) or, while paused, not written."""
        self.spin_until(
            lambda: self.logger.diagnostics.good + self.logger.recorder.not_written >= n,
            f'the logger to take {n} messages',
        )

    def close(self):
        """Close the bag, deliver the close event, destroy the nodes."""
        self.logger.close()
        self.spin_until(
            lambda: any(e.opened_file == '' for e in self.events), 'the close event', 10.0
        )
        self.ex.remove_node(self.logger)
        self.logger.destroy_node()
        self.node.destroy_node()


def _matched(pub):
    return lambda: pub.get_subscription_count() > 0


def _strings(bag):
    """std_msgs/String data of /chatter, in order, read by rosbags."""
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == '/chatter']
        return [STORE.deserialize_cdr(raw, c.msgtype).data for c, _, raw in r.messages(conns)]


def test_pause_leaves_a_gap_and_bad_state_calls_do_nothing(ros_context, tmp_path):
    bag = tmp_path / 'paused'
    rig = Rig(ros_context, bag, ['chatter'])
    talker = rclpy.create_node('talker', context=ros_context)
    rig.ex.add_node(talker)
    pub = talker.create_publisher(String, 'chatter', RELIABLE)
    rig.spin_until(_matched(pub), 'the logger to subscribe')

    def send(first, last):
        for i in range(first, last):
            pub.publish(String(data=str(i)))

    assert rig.call('is_paused').paused is False
    rig.call('resume')  # not paused: nothing happens
    assert rig.call('is_paused').paused is False
    send(0, 30)
    rig.wait_taken(30)
    rig.call('pause')
    assert rig.call('is_paused').paused is True
    rig.call('pause')  # already paused: nothing happens
    assert rig.call('is_paused').paused is True
    send(30, 60)
    rig.wait_taken(60)  # taken by the logger while paused, and not written
    assert rig.logger.recorder.not_written == 30
    rig.call('resume')
    assert rig.call('is_paused').paused is False
    rig.call('resume')
    send(60, 90)
    rig.wait_taken(90)
    rig.close()
    talker.destroy_node()

    assert _strings(bag) == [str(i) for i in (*range(30), *range(60, 90))]
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == ['paused_0.mcap']  # resumed in the same file
    assert info['message_count'] == 60
    # no split: the one event is the close's
    assert [(e.closed_file, e.opened_file) for e in rig.events] == [
        (str(bag / 'paused_0.mcap'), '')
    ]


def _joint_state(model, k):
    q, qd = motion(model, k)
    m = JointState(name=list(model.joint_names), position=q.tolist(), velocity=qd.tolist())
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(T0 + k * DT, 10**9)
    return m


def _file_stamps(path):
    """joint_states header stamps (ns) of one MCAP file, read alone by ``mcap``
    (which needs the summary: a file finished by the split), with its message count."""
    with open(path, 'rb') as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, path
        stamps = []
        for schema, _channel, message in reader.iter_messages(topics=['/joint_states']):
            msg = STORE.deserialize_cdr(message.data, schema.name)
            stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        return stamps, summary.statistics.message_count


def test_split_keeps_every_message_once_and_replays_as_one(ros_context, tmp_path):
    xml, model = falling_cat()
    n, first_part = 320, 200
    bag = tmp_path / 'split'
    rig = Rig(ros_context, bag, ['joint_states', 'robot_description'])
    talker = rclpy.create_node('cat', context=ros_context)
    rig.ex.add_node(talker)
    rd = talker.create_publisher(String, 'robot_description', LATCHED)
    rd.publish(String(data=xml))
    js = talker.create_publisher(JointState, 'joint_states', RELIABLE)
    rig.spin_until(_matched(js), 'the logger to subscribe')
    rig.spin_until(_matched(rd), 'the logger to take robot_description')
    rig.wait_taken(1)
    split_pub = rig.logger.recorder.event_publisher
    rig.spin_until(lambda: split_pub.get_subscription_count() > 0, 'the event subscription')

    for k in range(first_part):
        js.publish(_joint_state(model, k))
    rig.wait_taken(1 + 100)
    # messages 100..199 are on their way while the split is served: each must land in one file
    rig.call('split_bagfile')
    for k in range(first_part, n):
        js.publish(_joint_state(model, k))
    rig.wait_taken(1 + n)
    rig.close()
    talker.destroy_node()

    files = [bag / 'split_0.mcap', bag / 'split_1.mcap']
    assert [(e.closed_file, e.opened_file, e.node_name) for e in rig.events] == [
        (str(files[0]), str(files[1]), '/logger'),
        (str(files[1]), '', '/logger'),
    ]
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == ['split_0.mcap', 'split_1.mcap']
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', *info['relative_file_paths']]

    # each file alone: complete (summary), and together every sample exactly once, in order
    want = [T0 + k * DT for k in range(n)]
    parts = [_file_stamps(f) for f in files]
    assert 100 <= len(parts[0][0]) <= first_part and len(parts[1][0]) >= n - first_part
    assert parts[0][0] + parts[1][0] == want
    assert [count for _, count in parts] == [f['message_count'] for f in info['files']]
    assert sum(count for _, count in parts) == n + 1  # and the robot_description

    # rosbags opens the split bag as one bag
    with Reader(bag) as r:
        assert r.message_count == n + 1
        conns = [c for c in r.connections if c.topic == '/joint_states']
        got = [
            STORE.deserialize_cdr(raw, c.msgtype).header.stamp for c, _, raw in r.messages(conns)
        ]
    assert [s.sec * 10**9 + s.nanosec for s in got] == want

    # and replays back to back to the attitude of the same samples in one file
    one = make_bag(tmp_path / 'one', n=n)
    a, b = replay(bag, progress=False), replay(one, progress=False)
    assert a.warnings == [] and a.skipped == {}
    assert np.array_equal(a.stamp_ns, b.stamp_ns) and a.n_samples == n
    err = np.deg2rad(quaternion_angle_deg(a.quaternion, b.quaternion))
    assert float(np.max(err)) <= 1e-9
    assert np.deg2rad(quaternion_angle_deg(a.quaternion[-1:], a.quaternion[:1]))[0] > 1e-3
