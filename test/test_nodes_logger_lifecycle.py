"""The logger as a managed (lifecycle) node (issue 24 item 3), driven only through its standard
lifecycle services from a client node (``ros2 lifecycle set /logger ...``), its bags read back by
``rosbags`` as the independent reader.

A numbered ``/chatter`` stream: deactivate leaves a gap of exactly the messages taken while
inactive and activate resumes in the same bag and file; cleanup closes a complete bag; configure
+ activate again writes a second bag (``<bag>_1``) with the latched ``robot_description`` again,
and leaves the first bag's bytes as they were.  With ``autostart: false`` nothing exists before
configure, the recorder services come with configure and the bag with activate.
"""

from __future__ import annotations

import hashlib
import time

import pytest
import rclpy
import yaml
from helpers.lifecycle_client import LifecycleClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbag2_interfaces.srv import IsPaused, Pause, Resume, SplitBagfile
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String

from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.logger import LoggerNode

pytestmark = pytest.mark.ros

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
STORE = get_typestore(Stores.ROS2_KILTED)


def _wait(cond, what, timeout=30.0):
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, f'timed out waiting for {what}'
        time.sleep(0.005)


class _Rig:
    """A LoggerNode, a talker (numbered /chatter, latched /robot_description) and the client
    node, on one background executor."""

    def __init__(self, ctx, bag, **params):
        self.logger = LoggerNode(
            context=ctx,
            parameter_overrides=[
                Parameter('bag_path', value=str(bag)),
                Parameter('topics', value=['chatter', 'robot_description']),
                Parameter('discovery_period', value=0.1),
                *(Parameter(k, value=v) for k, v in params.items()),
            ],
        )
        self.probe = rclpy.create_node('logger_lifecycle_probe', context=ctx)
        self.chatter = self.probe.create_publisher(String, 'chatter', RELIABLE)
        self.rd = self.probe.create_publisher(String, 'robot_description', LATCHED)
        self.rd.publish(String(data='<robot name="r"/>'))
        self.life = LifecycleClient(self.probe, '/logger')
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.logger)
        self.ex.add_node(self.probe)
        self.spin = BackgroundSpin(self.ex, 0.01)

    def send(self, first, last):
        for i in range(first, last):
            self.chatter.publish(String(data=str(i)))

    def written(self, n):
        _wait(lambda: self.logger.writer.topic_count('/chatter') == n, f'{n} written')

    def subscribed(self, latched=True):
        _wait(lambda: self.chatter.get_subscription_count() == 1, 'the /chatter subscription')
        if latched:
            _wait(lambda: self.logger.writer.topic_count('/robot_description') == 1, 'the rd')

    def call(self, srv, name):
        client = self.probe.create_client(srv, f'/logger/{name}')
        try:
            assert client.wait_for_service(20.0), name
            fut = client.call_async(srv.Request())
            _wait(fut.done, f'{name} response')
            return fut.result()
        finally:
            self.probe.destroy_client(client)

    def close(self):
        self.spin.stop(3.0)
        for n in (self.logger, self.probe):
            self.ex.remove_node(n)
            n.destroy_node()
        self.ex.shutdown(1.0)


def _read(bag):
    """{topic: [String data, ...]} in log-time order, read by rosbags (needs metadata.yaml)."""
    out: dict[str, list[str]] = {}
    with Reader(bag) as r:
        for c, _, raw in r.messages():
            out.setdefault(c.topic, []).append(STORE.deserialize_cdr(raw, c.msgtype).data)
    return out


def _files(bag):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(bag.iterdir())}


def test_deactivate_gaps_activate_resumes_cleanup_closes_and_a_second_bag(ros_context, tmp_path):
    bag = tmp_path / 'run'
    rig = _Rig(ros_context, bag)
    life, logger = rig.life, rig.logger
    try:
        assert life.wait()
        assert life.state() == 'active'  # autostart: recording from the start
        rig.subscribed()
        rig.send(0, 30)
        rig.written(30)

        assert life.set('deactivate')
        assert life.state() == 'inactive'
        rig.send(30, 60)  # taken (the subscription stays) and not written
        _wait(lambda: logger.not_written_inactive == 30, 'the inactive messages taken')
        assert logger.writer.topic_count('/chatter') == 30
        assert rig.call(IsPaused, 'is_paused').paused is False  # inactive is not paused

        assert life.set('activate')
        rig.send(60, 90)
        rig.written(60)
        assert life.set('deactivate') and life.set('cleanup')
        assert life.state() == 'unconfigured'
        assert logger.closed

        first = _read(bag)
        assert first['/chatter'] == [str(i) for i in (*range(30), *range(60, 90))]
        assert first['/robot_description'] == ['<robot name="r"/>']  # once: not re-delivered
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        assert info['relative_file_paths'] == ['run_0.mcap']  # resumed in the same file
        assert info['message_count'] == 61
        before = _files(bag)

        # a second life: a new bag beside the first, the latched sample recorded in it again
        assert life.set('configure') and life.set('activate')
        assert logger.bag_path == str(tmp_path / 'run_1')
        rig.subscribed()
        rig.send(90, 100)
        rig.written(10)
        assert life.set('deactivate') and life.set('cleanup')
        second = _read(tmp_path / 'run_1')
        assert second['/chatter'] == [str(i) for i in range(90, 100)]
        assert second['/robot_description'] == ['<robot name="r"/>']
        assert _files(bag) == before  # the first bag untouched
        assert sorted(p.name for p in tmp_path.iterdir()) == ['run', 'run_1']
        assert logger.diagnostics.values['lifecycle_state'] == 'unconfigured'
    finally:
        rig.close()


def test_no_autostart_services_on_configure_bag_on_activate(ros_context, tmp_path):
    bag = tmp_path / 'later'
    rig = _Rig(ros_context, bag, autostart=False)
    life, logger = rig.life, rig.logger
    try:
        assert life.wait()
        assert life.state() == 'unconfigured'
        assert logger.recorder.services == [] and logger.writer is None
        names = {n for n, _ in rig.probe.get_service_names_and_types()}
        assert '/logger/get_state' in names and '/logger/pause' not in names
        assert rig.chatter.get_subscription_count() == 0

        assert life.set('configure')
        assert not bag.exists()  # configured: path checked, nothing created
        assert rig.call(SplitBagfile, 'split_bagfile') is not None  # no bag to split: nothing
        rig.call(Pause, 'pause')
        assert rig.call(IsPaused, 'is_paused').paused is True
        assert not bag.exists() and rig.chatter.get_subscription_count() == 0

        assert life.set('activate')  # the bag and the subscriptions; still paused
        rig.subscribed(latched=False)
        rig.send(0, 10)
        # taken while paused and not written: the 10 and the latched robot_description
        _wait(lambda: logger.recorder.not_written == 11, 'the paused messages taken')
        rig.call(Resume, 'resume')
        rig.send(10, 20)
        rig.written(10)
        assert life.set('deactivate') and life.set('cleanup')
        assert logger.recorder.services == []
        assert _read(bag) == {'/chatter': [str(i) for i in range(10, 20)]}
        assert sorted(p.name for p in bag.iterdir()) == ['later_0.mcap', 'metadata.yaml']
    finally:
        rig.close()


def test_configure_refuses_an_existing_bag_in_one_line(ros_context, tmp_path):
    bag = tmp_path / 'taken'
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('old')
    rig = _Rig(ros_context, bag, autostart=False)
    try:
        assert rig.life.wait()
        assert rig.life.set('configure') is False
        assert rig.life.state() == 'unconfigured'
        error = rig.logger.lifecycle_error
        assert error.startswith('configure failed: ') and '\n' not in error
        assert error.endswith(f'{bag} exists already; not overwriting a bag')
        assert (bag / 'metadata.yaml').read_text() == 'old'
    finally:
        rig.close()
