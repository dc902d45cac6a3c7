"""Replay reads every bag format: the same messages -- robot_description (the falling cat's
URDF), measured joint_states of a synthetic spine motion and sim/ground_truth -- written to
MCAP with our writer, then copied with rosbags' own writers (a third-party implementation),
each with its distribution's typestore: rosbag2 sqlite3 (version 8, no message definitions, as
Humble writes it; version 9 with Humble's and with Kilted's definitions), compressed rosbag2
(zstd, file and message mode; Humble), MCAP storage zstd-compressed with Kilted's definitions,
and a ROS 1 bag as Noetic's rosbag writes it (Noetic typestore: Header.seq, the ROS 1
definitions in the connection headers; :mod:`helpers.ros1_bags`); the replay of each must
equal the MCAP replay exactly.  Broken .db3 / .bag files give one line."""

import shutil
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from helpers.ros1_bags import write_noetic_bag
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags import interfaces as ri
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gauge_ros import cli
from gauge_ros import replay as rp
from gauge_ros.errors import BagError
from gauge_ros.io import BagReader, BagWriter, RosbagsReader, open_bag
from gauge_ros.io import qos as qosmod
from gauge_ros.io.serde import deserialize
from gauge_ros.model import resolve_robot
from gauge_ros.replay.fleet import find_bags
from gauge_ros.sim import FreeFloatingSim

T0 = 1_700_000_000_000_000_000
N = 120


@pytest.fixture(scope='module')
def mcap_bag(tmp_path_factory):
    """Our MCAP bag (the reference)."""
    xml = resolve_robot('falling_cat').read_text()
    sim = FreeFloatingSim(xml, timestep=2e-4, gravity=(0, 0, 0))
    names = list(sim.joint_names)
    q0 = np.asarray(sim.joint_positions(), dtype=float)
    path = tmp_path_factory.mktemp('fmt') / 'ref'
    with BagWriter(path) as w:
        w.add_topic(
            '/robot_description',
            'std_msgs/msg/String',
            qos_profiles=[qosmod.default_profile(durability='transient_local')],
        )
        w.write_message('/robot_description', String(data=xml), T0 - 10**8)
        js = JointState(name=names)
        gt = Odometry()
        gt.header.frame_id, gt.child_frame_id = 'world', sim.root_link
        for k in range(N):
            t = k / 100.0
            ns = T0 + k * 10_000_000
            phase = 2 * np.pi * t + np.arange(len(names))
            js.header.stamp.sec, js.header.stamp.nanosec = divmod(ns, 10**9)
            js.position = (q0 + 0.4 * np.sin(phase)).tolist()
            js.velocity = (0.8 * np.pi * np.cos(phase)).tolist()
            w.write_message('/joint_states', js, ns + 200_000)
            gt.header.stamp = js.header.stamp
            o = gt.pose.pose.orientation
            o.w, o.x, o.y, o.z = np.cos(0.1 * t), 0.0, 0.0, np.sin(0.1 * t)
            w.write_message('/sim/ground_truth', gt, ns + 300_000)
    return path


def _records(bag):
    with BagReader(bag) as r:
        return dict(r.topics), list(r.messages())


def _latched_qos(topic):
    """The QoS offer, as rosbags takes it, of the latched robot_description (others: none)."""
    if topic != '/robot_description':
        return []
    zero = ri.QosTime(0, 0)
    keep, reliable = ri.QosHistory.KEEP_LAST, ri.QosReliability.RELIABLE
    latched, auto = ri.QosDurability.TRANSIENT_LOCAL, ri.QosLiveliness.AUTOMATIC
    return [ri.Qos(keep, 1, reliable, latched, zero, zero, auto, zero, False)]


def _write_rosbag2(
    src, dst, version, storage='sqlite3', compression=None, defs=True, distro='HUMBLE'
):
    store = get_typestore(getattr(Stores, f'ROS2_{distro}'))
    topics, records = _records(src)
    plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP
    w = Rosbag2Writer(dst, version=version, storage_plugin=plugin)
    if compression:
        w.set_compression(getattr(CompressionMode, compression), CompressionFormat.ZSTD)
    with w:
        conns = {
            n: w.add_connection(n, t.type, typestore=store, offered_qos_profiles=_latched_qos(n))
            for n, t in topics.items()
        }
        for r in records:
            w.write(conns[r.topic], r.log_time, r.data)
    if not defs:  # as Humble writes it: no message definitions in the .db3
        (db3,) = dst.glob('*.db3')
        with sqlite3.connect(db3) as db:
            db.execute('DELETE FROM message_definitions')
        db.close()
    return dst


@pytest.fixture(scope='module')
def reference(mcap_bag):
    """The MCAP bag's default replay (the spine motion turns the body)."""
    res = rp.replay(mcap_bag, progress=False)
    angle = np.degrees(2 * np.arccos(np.clip(np.abs(res.quaternion[:, 0]), 0, 1)))
    assert angle.max() > 1.0  # the spine motion turns the body: a comparison that can fail
    return res


@pytest.fixture(scope='module')
def bags(mcap_bag):
    """Format name -> the MCAP bag copied by rosbags into that format."""
    d = mcap_bag.parent
    return {
        'db3-v8-humble': _write_rosbag2(mcap_bag, d / 'db3v8', 8, defs=False),
        'db3-v9': _write_rosbag2(mcap_bag, d / 'db3v9', 9),
        'db3-v9-kilted': _write_rosbag2(mcap_bag, d / 'db3v9k', 9, distro='KILTED'),
        'zstd-file': _write_rosbag2(mcap_bag, d / 'zfile', 9, compression='FILE'),
        'zstd-message': _write_rosbag2(mcap_bag, d / 'zmsg', 9, compression='MESSAGE'),
        'mcap-zstd-file-kilted': _write_rosbag2(
            mcap_bag, d / 'mzfile', 9, storage='mcap', compression='FILE', distro='KILTED'
        ),
        'ros1': write_noetic_bag(mcap_bag, d / 'cat.bag'),
        'ros1-bz2': write_noetic_bag(mcap_bag, d / 'cat_bz2.bag', compression='bz2'),
    }


FORMATS = [
    'db3-v8-humble',
    'db3-v9',
    'db3-v9-kilted',
    'zstd-file',
    'zstd-message',
    'mcap-zstd-file-kilted',
    'ros1',
    'ros1-bz2',
]


@pytest.mark.parametrize('fmt', FORMATS)
def test_latched_topic_offers_transient_local(bags, fmt):
    """The latched robot_description offers transient_local; joint_states offers none."""
    with open_bag(bags[fmt]) as r:
        (offer,) = r.topics['/robot_description'].offered_qos_profiles
        assert offer['durability'] == 'transient_local'
        assert r.topics['/joint_states'].offered_qos_profiles == []


def test_open_bag_picks_the_reader(mcap_bag, bags):
    """MCAP: our reader (directory or file); every other format: RosbagsReader."""
    assert type(open_bag(mcap_bag)) is BagReader
    assert type(open_bag(next(mcap_bag.glob('*.mcap')))) is BagReader
    for name in FORMATS:
        with open_bag(bags[name]) as r:
            assert isinstance(r, RosbagsReader), name


@pytest.mark.parametrize('fmt', FORMATS)
def test_same_messages(mcap_bag, bags, fmt):
    """Every topic, type, count, log time and CDR payload as in the MCAP bag (the ROS 1 bag's
    messages converted back to CDR)."""
    topics, ref = _records(mcap_bag)
    with open_bag(bags[fmt]) as r:
        assert {n: (t.type, t.message_count) for n, t in r.topics.items()} == {
            n: (t.type, t.message_count) for n, t in topics.items()
        }
        got = list(r.messages())
        t, datas = r.read_topic('/joint_states')
    assert [(g.topic, g.msgtype, g.log_time) for g in got] == [
        (m.topic, m.msgtype, m.log_time) for m in ref
    ]
    js = [m for m in ref if m.topic == '/joint_states']
    assert t.tolist() == [m.log_time for m in js]
    if not fmt.startswith('ros1'):
        assert [g.data for g in got] == [m.data for m in ref]
        assert datas == [m.data for m in js]
    else:  # rclpy leaves CDR padding bytes undefined, rosbags writes zeros (and the ROS 1
        # bag has Header.seq, which its CDR lacks): compare messages
        for g, m in zip(got, ref, strict=True):
            assert deserialize(g.data, g.msgtype) == deserialize(m.data, m.msgtype)
        assert len(datas) == len(js)


@pytest.mark.parametrize('fmt', FORMATS)
def test_replay_equals_mcap_replay(reference, bags, fmt):
    """The default replay of each format equals the MCAP bag's, bit for bit."""
    res = rp.replay(bags[fmt], progress=False)
    np.testing.assert_array_equal(res.quaternion, reference.quaternion)
    np.testing.assert_array_equal(res.stamp_ns, reference.stamp_ns)
    np.testing.assert_array_equal(res.log_ns, reference.log_ns)
    assert res.joint_names == reference.joint_names
    assert N == res.quaternion.shape[0]
    assert abs(np.linalg.norm(res.quaternion[-1]) - 1) < 1e-12


@pytest.mark.parametrize('fmt', ['db3-v8-humble', 'ros1'])
def test_cli_csv_equals_mcap_csv(mcap_bag, bags, tmp_path, fmt):
    """``gauge-ros replay --csv`` (the chunked, streamed path) writes the same file."""
    ref, out = tmp_path / 'ref.csv', tmp_path / 'out.csv'
    assert cli.main(['replay', str(mcap_bag), '--csv', str(ref)]) == 0
    assert cli.main(['replay', str(bags[fmt]), '--csv', str(out)]) == 0
    assert out.read_text() == ref.read_text()


def _truncate(path, keep):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


@pytest.mark.parametrize('keep', [0.5, 0.02])
def test_truncated_db3_is_one_line(bags, tmp_path, capsys, keep):
    """A .db3 cut short: BagError naming the bag, and one line from the CLI."""
    bag = tmp_path / 'torn'
    shutil.copytree(bags['db3-v9'], bag)
    (db3,) = bag.glob('*.db3')
    _truncate(db3, keep)
    with pytest.raises(BagError) as exc:
        rp.replay(bag, progress=False)
    assert '\n' not in str(exc.value) and str(bag) in str(exc.value)
    rc = cli.main(['replay', str(bag), '--csv', str(tmp_path / 'out.csv')])
    err = capsys.readouterr().err
    assert rc != 0
    assert len(err.strip().splitlines()) == 1, err
    assert 'Traceback' not in err


@pytest.mark.parametrize('fmt', ['ros1', 'ros1-bz2'])
def test_truncated_ros1_bag_replays_what_is_there_or_is_one_line(bags, tmp_path, capsys, fmt):
    """Cut at 50 %: the joint states that are whole replay, with the warning in one line (the
    cat's bag is one chunk, whose bz2 block does not decompress cut off: one line, rc 1);
    cut at 2 %: no whole message, one line."""
    bag = tmp_path / 'torn.bag'
    bag.write_bytes(bags[fmt].read_bytes())
    _truncate(bag, 0.5)
    out = tmp_path / 'out.csv'
    rc = cli.main(['replay', str(bag), '--csv', str(out)])
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    if fmt == 'ros1':
        assert rc == 0, err
        assert any('without a usable index' in line for line in err.splitlines()), err
        rows = out.read_text().splitlines()
        assert N // 4 < len(rows) - 1 < N
    else:
        assert rc != 0
        assert len(err.strip().splitlines()) == 1, err
    _truncate(bag, 0.04)
    rc = cli.main(['replay', str(bag), '--csv', str(out)])
    err = capsys.readouterr().err
    assert rc != 0
    assert len(err.strip().splitlines()) == 1, err
    assert 'Traceback' not in err and 'cannot read the bag' in err


def test_loose_db3_without_metadata_is_one_line(bags, tmp_path):
    """A .db3 away from its metadata.yaml is one line; inside its directory it reads."""
    (db3,) = bags['db3-v9'].glob('*.db3')
    loose = tmp_path / 'loose.db3'
    loose.write_bytes(db3.read_bytes())
    with pytest.raises(BagError, match='needs its bag directory'):
        open_bag(loose)
    with open_bag(db3) as r:  # inside its bag directory: read through metadata.yaml
        assert isinstance(r, RosbagsReader) and r.message_count == 2 * N + 1


def test_fleet_finds_db3_dirs_and_bag_files(bags, tmp_path):
    """The fleet replay finds .db3 bag directories and ROS 1 .bag files."""
    root = tmp_path / 'fleet'
    root.mkdir()
    shutil.copytree(bags['db3-v8-humble'], root / 'a_db3')
    shutil.copy(bags['ros1'], root / 'b.bag')
    found = find_bags([str(root)])
    assert [b.name for b in found] == ['a_db3', 'b']


@pytest.mark.ros
@pytest.mark.parametrize('fmt', ['db3-v8-humble', 'ros1'])
def test_play_publishes_every_joint_state_in_order(ros_context, bags, fmt):
    """``gauge-ros play`` of a .db3 / ROS 1 bag: every joint state arrives, in order, equal to
    the recorded message; the latched robot_description reaches a late subscriber."""
    with open_bag(bags[fmt]) as r:
        _t, datas = r.read_topic('/joint_states')
        _t, (desc,) = r.read_topic('/robot_description')

    want = [deserialize(d, 'sensor_msgs/msg/JointState') for d in datas]
    node = rclpy.create_node('io_formats_listener', context=ros_context)
    got, latched, late = [], [], None
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(JointState, 'joint_states', got.append, reliable)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    cmd = [sys.executable, '-m', 'gauge_ros.cli', 'play', str(bags[fmt]), '--rate', '2']
    proc = subprocess.Popen(
        [*cmd, '--wait-for-subscribers', '--topics', '/joint_states', '/robot_description'],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.02)
        if late is None and len(got) > N // 2:
            latched_qos = QoSProfile(
                depth=1,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL,
            )
            late = node.create_subscription(
                String, 'robot_description', latched.append, latched_qos
            )
    for _ in range(20):
        ex.spin_once(timeout_sec=0.02)
    _out, err = proc.communicate(timeout=30)
    node.destroy_node()
    assert proc.returncode == 0, err
    assert got == want
    assert latched == [deserialize(desc, 'std_msgs/msg/String')]
    assert latched[0].data.startswith('<?xml') and '</robot>' in latched[0].data


def test_play_torn_db3_is_one_line(bags, tmp_path):
    """``gauge-ros play`` of a torn .db3: exit 1 and one line, no traceback."""
    bag = tmp_path / 'torn'
    shutil.copytree(bags['db3-v9'], bag)
    (db3,) = bag.glob('*.db3')
    _truncate(db3, 0.5)
    r = subprocess.run(
        [sys.executable, '-m', 'gauge_ros.cli', 'play', str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1 and 'Traceback' not in r.stderr
    assert r.stderr.strip().count('\n') == 0 and 'cannot read the bag' in r.stderr
