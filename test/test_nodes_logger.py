"""``gauge-ros record`` / LoggerNode: zero loss at 1 kHz counted against the publisher, latched
robot_description, topics that appear later, SIGINT/SIGTERM close the bag, SIGKILL leaves a
readable bag, splitting; our bags are read back by rosbags as the independent reader."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import rclpy
import yaml
from domain_coordinator import domain_id
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosbags.rosbag2 import Reader
from std_msgs.msg import String

from gauge_ros.io import BagReader
from gauge_ros.io.serde import deserialize
from gauge_ros.nodes.logger import LoggerNode

pytestmark = pytest.mark.ros

PUBLISHER = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from geometry_msgs.msg import Vector3Stamped, QuaternionStamped
    from nav_msgs.msg import Odometry
    from gauge_ros_interfaces.msg import GaugeState, ShapeState

    duration, rate, expect = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node('test_publisher')
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    rd = node.create_publisher(String, 'robot_description', latched)
    rd.publish(String(data='<robot name="test"/>'))
    q = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    js = JointState(
        name=[f'joint_{k}' for k in range(29)], position=[0.0] * 29, velocity=[0.0] * 29
    )
    gs = GaugeState(reference_frame='pelvis', joint_names=list(js.name), connection=[0.0] * 87)
    ss = ShapeState(joint_names=list(js.name), positions=[0.0] * 29, velocities=[0.0] * 29)
    streams = {
        'joint_states': (JointState, js), 'gauge_state': (GaugeState, gs),
        'gauge/omega': (Vector3Stamped, Vector3Stamped()),
        'gauge/attitude': (QuaternionStamped, QuaternionStamped()),
        'gauge/odometry': (Odometry, Odometry()), 'shape_state': (ShapeState, ss),
    }
    pubs = {name: node.create_publisher(cls, name, q) for name, (cls, _) in streams.items()}
    waited = [pubs[n] for n in (sys.argv[4].split(',') if len(sys.argv) > 4 else pubs)]
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and min(p.get_subscription_count() for p in waited) < expect:
        rclpy.spin_once(node, timeout_sec=0.05)
    print('matched', flush=True)
    counts = {name: 0 for name in streams}
    late = None
    total = int(round(duration * rate))  # a count, paced at rate (bursts catch up when late)
    t0 = time.monotonic()
    i = 0
    while i < total:
        now = time.monotonic() - t0
        due = min(int(now * rate) + 1, total)
        while i < due:
            stamp = node.get_clock().now().to_msg()
            for name, (cls, msg) in streams.items():
                if hasattr(msg, 'header'):
                    msg.header.stamp = stamp
                if name == 'joint_states':
                    msg.position[0] = float(i)
                pubs[name].publish(msg)
                counts[name] += 1
            if i % 100 == 0:
                print(json.dumps({'i': i, 't': time.time_ns()}), flush=True)
            i += 1
        if late is None and i > total // 2:
            late = node.create_publisher(String, 'late_topic', q)
        if late is not None:
            late.publish(String(data='late'))
        time.sleep(0.0005)
    # let the reliable protocol deliver the tail
    t1 = time.monotonic()
    while time.monotonic() - t1 < 1.0:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({'counts': counts}), flush=True)
''')

_CHILDREN = []


@pytest.fixture(autouse=True)
def _reap():
    yield
    while _CHILDREN:
        p = _CHILDREN.pop()
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)


def _record(bag, *extra, env=None):
    return _spawn(
        [
            sys.executable,
            '-m',
            'gauge_ros.cli',
            'record',
            '-o',
            str(bag),
            '--discovery-period',
            '0.2',
            *extra,
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _shm_env():
    """Fast DDS default transports (shared memory + UDP), as a real deployment has them.
    test/conftest.py restricts children to UDPv4 (a SIGKILLed process leaves shared-memory
    segments behind); over UDP only, a loaded machine overflows socket buffers and the reliable
    protocol's retransmissions can come after a depth-1000 publisher has moved on."""
    env = dict(os.environ)
    env.pop('FASTDDS_BUILTIN_TRANSPORTS', None)
    return env


def _spawn(*args, **kw):
    p = subprocess.Popen(*args, **kw)
    _CHILDREN.append(p)
    return p


def _wait_ready(proc, timeout=30):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        line = proc.stderr.readline()
        if 'writing' in line:
            return
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f'recorder did not start: {proc.stderr.read()}')


def _publish(duration, rate=1000.0, expect=1, wait_for=(), env=None):
    extra = [','.join(wait_for)] if wait_for else []
    return _spawn(
        [sys.executable, '-c', PUBLISHER, str(duration), str(rate), str(expect), *extra],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )


def _finish_publisher(pub):
    out, _ = pub.communicate(timeout=120)
    lines = [json.loads(x) for x in out.splitlines() if x.startswith('{')]
    counts = [x['counts'] for x in lines if 'counts' in x]
    assert pub.returncode == 0 and counts, out[-2000:]
    return counts[0], [x for x in lines if 'i' in x]


def _stop(proc, sig):
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-3000:]
    assert 'Traceback' not in err, err[-3000:]
    return err


def test_zero_loss_at_1khz_sigint_latched_and_late_topics(tmp_path):
    bag = tmp_path / 'run'
    rec = _record(bag, env=_shm_env())
    _wait_ready(rec)
    pub = _publish(duration=4.0, env=_shm_env())
    counts, _ = _finish_publisher(pub)
    err = _stop(rec, signal.SIGINT)
    assert 'closed' in err
    assert (bag / 'metadata.yaml').is_file()

    with BagReader(bag) as r:
        assert r.warnings == []
        got = {name.lstrip('/'): t.message_count for name, t in r.topics.items()}
        for name, n in counts.items():
            assert got.get(name) == n, (name, got.get(name), n)  # zero lost messages
        assert counts['joint_states'] == 4000  # the publisher sends a count, not a duration
        assert got.get('robot_description') == 1  # latched, published before
        assert got.get('late_topic', 0) > 0  # appeared later
        rd = r.topics['/robot_description']
        assert rd.offered_qos_profiles[0]['durability'] == 'transient_local'
        positions = [
            deserialize(x.data, x.msgtype).position[0] for x in r.messages('/joint_states')
        ]
    assert positions == [float(i) for i in range(counts['joint_states'])]

    with Reader(bag) as rb:  # the independent reader agrees
        per = {}
        for c in rb.connections:
            per[c.topic] = per.get(c.topic, 0) + c.msgcount
        assert per['/joint_states'] == counts['joint_states']


def test_sigterm_closes_and_splits(tmp_path):
    bag = tmp_path / 'split'
    # a domain of its own, as the SIGKILL test: another subscriber of joint_states in the
    # suite's domain would count as matched, and the publisher could start before the
    # recorder matched (the suspect when a clean clone's run recorded 799 of 800)
    with domain_id() as did:
        env = dict(os.environ, ROS_DOMAIN_ID=str(did))
        args = ('--topics', 'joint_states', 'gauge_state', '--max-bag-duration', '0.5')
        rec = _record(bag, *args, env=env)
        _wait_ready(rec)
        pub = _publish(duration=2.0, rate=200.0, wait_for=('joint_states', 'gauge_state'), env=env)
        counts, _ = _finish_publisher(pub)
        _stop(rec, signal.SIGTERM)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert len(info['relative_file_paths']) >= 3
    assert {t['topic_metadata']['name'] for t in info['topics_with_message_count']} == {
        '/joint_states',
        '/gauge_state',
    }
    assert (
        sum(f['message_count'] for f in info['files'])
        == counts['joint_states'] + counts['gauge_state']
    )
    with BagReader(bag) as r:
        assert r.warnings == []
        assert r.topics['/joint_states'].message_count == counts['joint_states']


def _recorded_positions(bag):
    """joint_states positions[0] in the bag on disk, in order (the bag may be open)."""
    with BagReader(bag) as r:
        return [deserialize(x.data, x.msgtype).position[0] for x in r.messages('/joint_states')]


def test_sigkill_keeps_everything_flushed(tmp_path):
    """SIGKILL leaves a readable bag with every message the recorder flushed (it flushes every
    0.25 s): a counted stream, all of it on disk before the kill, all of it read back after."""
    bag = tmp_path / 'killed'
    # a domain of its own: a killed participant stays in the graph until its lease ends, and
    # would count as a matched subscriber of the next test's publisher (and this test's
    # publisher must not match one left by an earlier test)
    with domain_id() as did:
        env = dict(os.environ, ROS_DOMAIN_ID=str(did))
        rec = _record(bag, '--topics', 'joint_states', env=env)
        _wait_ready(rec)
        pub = _publish(duration=2.0, rate=500.0, wait_for=('joint_states',), env=env)
        counts, _ = _finish_publisher(pub)
        _flush_and_kill(rec, bag, counts)


def _flush_and_kill(rec, bag, counts):
    """Wait until the recorder has every message of ``counts`` on disk, SIGKILL it, and read
    exactly those back (test_sigkill_keeps_everything_flushed)."""
    n = counts['joint_states']
    assert n == 1000

    def flushed():
        try:
            return len(_recorded_positions(bag)) == n
        except Exception:  # a chunk being written: read again
            return False

    deadline = time.monotonic() + 30.0
    while not flushed() and time.monotonic() < deadline:
        time.sleep(0.1)
    rec.kill()
    rec.wait(timeout=10)
    assert not (bag / 'metadata.yaml').exists()
    assert _recorded_positions(bag) == [float(i) for i in range(n)]


def test_logger_node_in_process_contract(ros_context, tmp_path):
    bag = tmp_path / 'inproc'
    node = LoggerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('bag_path', value=str(bag)),
            Parameter('topics', value=['chatter']),
            Parameter('discovery_period', value=0.1),
        ],
    )
    assert node.get_name() == 'logger'
    talker = rclpy.create_node('talker', context=ros_context)
    pub = talker.create_publisher(String, 'chatter', 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(talker)
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    for i in range(20):
        pub.publish(String(data=str(i)))
        ex.spin_once(timeout_sec=0.01)
    t1 = time.monotonic()
    while node.message_counts.get('/chatter', 0) < 20 and time.monotonic() - t1 < 10:
        ex.spin_once(timeout_sec=0.05)
    ex.remove_node(node)
    node.destroy_node()  # closes the bag
    talker.destroy_node()
    with BagReader(bag) as r:
        assert r.warnings == []
        assert [deserialize(x.data, x.msgtype).data for x in r.messages()] == [
            str(i) for i in range(20)
        ]


@pytest.mark.slow
def test_zero_loss_60s(tmp_path):
    bag = tmp_path / 'long'
    rec = _record(bag, env=_shm_env())
    _wait_ready(rec)
    counts, _ = _finish_publisher(_publish(duration=60.0, env=_shm_env()))
    _stop(rec, signal.SIGINT)
    with BagReader(bag) as r:
        got = {name.lstrip('/'): t.message_count for name, t in r.topics.items()}
    for name, n in counts.items():
        assert got.get(name) == n, (name, got.get(name), n)
