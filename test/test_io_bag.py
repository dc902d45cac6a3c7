"""Bag writer/reader: round trip, rosbag2 layout, third-party readers (rosbags, mcap +
mcap-ros2-support) both ways, torn-file recovery, bad input, splitting, CDR decoding."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import yaml
from helpers.distro import venv_distro
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gauge_ros.errors import BagError
from gauge_ros.io import BagReader, BagWriter
from gauge_ros.io import qos as qosmod
from gauge_ros.io.cdr import cdr_size, decode_joint_states
from gauge_ros.io.msgdefs import message_definition, type_hash
from gauge_ros.io.serde import deserialize, serialize
from gauge_ros_interfaces.msg import BodyState, GaugeState, ShapeState


def _js(i, n=3, names=None):
    m = JointState(
        name=names or [f'joint_{k}' for k in range(n)],
        position=[0.001 * i + k for k in range(n)],
        velocity=[-0.5 * i - k for k in range(n)],
    )
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(
        1_000_000_000 + i * 1_000_000, 1_000_000_000
    )
    m.header.frame_id = 'base'
    return m


def _gauge_state(i):
    g = GaugeState(reference_frame='torso', joint_names=['a', 'b'], connection=[float(i)] * 6)
    g.omega_gauge.x = 0.1 * i
    g.attitude.w = 1.0
    return g


def _make_bag(path, n=200, **kw):
    with BagWriter(path, **kw) as w:
        w.add_topic(
            '/joint_states', 'sensor_msgs/msg/JointState', qos_profiles=[qosmod.default_profile()]
        )
        w.add_topic(
            '/robot_description',
            'std_msgs/msg/String',
            qos_profiles=[qosmod.default_profile(durability='transient_local')],
        )
        w.add_topic(
            '/gauge_state',
            'gauge_ros_interfaces/msg/GaugeState',
            qos_profiles=[qosmod.default_profile()],
        )

        w.write_message('/robot_description', String(data='<robot name="r"/>'), 999_000_000)
        for i in range(n):
            t = 1_000_000_000 + i * 1_000_000
            w.write('/joint_states', serialize(_js(i)), t)
            w.write_message('/gauge_state', _gauge_state(i), t + 10)
    return path


def test_schema_text_has_full_dependencies():
    text = message_definition('gauge_ros_interfaces/msg/GaugeState')
    sep = '=' * 80 + '\n'
    assert text.startswith(
        open(os.path.join(sys.prefix, 'share/gauge_ros_interfaces/msg/GaugeState.msg')).read()
    )
    deps = [blk.split('\n', 1)[0] for blk in text.split(sep)[1:]]
    assert deps == [
        'MSG: geometry_msgs/Quaternion',
        'MSG: geometry_msgs/Vector3',
        'MSG: std_msgs/Header',
        'MSG: builtin_interfaces/Time',
    ]
    assert type_hash('sensor_msgs/msg/JointState').startswith('RIHS01_')


def test_roundtrip_layout_and_metadata(tmp_path):
    bag = _make_bag(tmp_path / 'run')
    assert sorted(os.listdir(bag)) == ['metadata.yaml', 'run_0.mcap']
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == venv_distro() and info['relative_file_paths'] == ['run_0.mcap']
    assert info['message_count'] == 401 and info['files'][0]['message_count'] == 401
    assert info['starting_time']['nanoseconds_since_epoch'] == 999_000_000
    assert info['duration']['nanoseconds'] == 1_000_000_000 + 199_000_000 + 10 - 999_000_000
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    rd = topics['/robot_description']['topic_metadata']
    assert rd['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert rd['serialization_format'] == 'cdr' and rd['type_description_hash'].startswith('RIHS01_')
    assert topics['/joint_states']['message_count'] == 200

    with BagReader(bag) as r:
        assert r.warnings == []
        assert r.message_count == 401
        assert r.topics['/gauge_state'].type == 'gauge_ros_interfaces/msg/GaugeState'
        assert (
            r.topics['/robot_description'].offered_qos_profiles[0]['durability']
            == 'transient_local'
        )
        recs = list(r.messages())
        times = [x.log_time for x in recs]
        assert times == sorted(times) and recs[0].topic == '/robot_description'
        js = [x for x in recs if x.topic == '/joint_states']
        m = deserialize(js[7].data, js[7].msgtype)
        assert list(m.position) == pytest.approx([0.007, 1.007, 2.007])
        t, datas = r.read_topic('/gauge_state')
        assert len(datas) == 200 and t[0] == 1_000_000_010
        # batches of a given size cover everything in order
        sizes = [len(b) for b in r.batches(size=64)]
        assert sum(sizes) == 401


def test_rosbags_reads_our_bag(tmp_path):
    bag = _make_bag(tmp_path / 'b', n=50)
    ts = get_typestore(Stores.ROS2_KILTED)
    seen = {}
    with Reader(bag) as r:
        assert r.message_count == 101
        for c in r.connections:
            if c.msgtype not in ts.types:  # our own types: from the schema text in the bag
                ts.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        for c, _t, raw in r.messages():
            msg = ts.deserialize_cdr(raw, c.msgtype)
            seen.setdefault(c.topic, []).append(msg)
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert len(seen['/joint_states']) == 50
    assert list(seen['/joint_states'][3].position) == pytest.approx([0.003, 1.003, 2.003])
    assert seen['/gauge_state'][5].omega_gauge.x == pytest.approx(0.5)
    assert seen['/robot_description'][0].data == '<robot name="r"/>'
    assert qos['/robot_description'][0].durability.name == 'TRANSIENT_LOCAL'


def test_mcap_ros2_decodes_every_message(tmp_path):
    bag = _make_bag(tmp_path / 'b', n=50)
    n = 0
    with open(bag / 'b_0.mcap', 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        for c in summary.channels.values():
            assert qosmod.parse(c.metadata['offered_qos_profiles'])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            n += 1
            if channel.topic == '/gauge_state':
                assert list(decoded.joint_names) == ['a', 'b']
    assert n == 101


def test_our_reader_reads_rosbags_bag(tmp_path):
    ts = get_typestore(Stores.ROS2_KILTED)
    JS = ts.types['sensor_msgs/msg/JointState']
    Header = ts.types['std_msgs/msg/Header']
    Time = ts.types['builtin_interfaces/msg/Time']
    inf = QosTime(9223372036, 854775807)
    q = Qos(
        QosHistory.KEEP_LAST,
        10,
        QosReliability.RELIABLE,
        QosDurability.VOLATILE,
        inf,
        inf,
        QosLiveliness.AUTOMATIC,
        inf,
        False,
    )
    path = tmp_path / 'rb'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(
            '/joint_states', JS.__msgtype__, typestore=ts, offered_qos_profiles=[q]
        )
        for i in range(30):
            msg = JS(
                Header(Time(1, i), 'base'),
                ['a', 'b'],
                np.array([i, -i], float),
                np.array([], float),
                np.array([], float),
            )
            w.write(conn, 5_000 + i, ts.serialize_cdr(msg, JS.__msgtype__))
    with BagReader(path) as r:
        assert r.warnings == []
        assert r.topics['/joint_states'].offered_qos_profiles[0]['reliability'] == 'reliable'
        recs = list(r.messages())
        assert len(recs) == 30
        m = deserialize(recs[4].data, recs[4].msgtype)
        assert list(m.position) == [4.0, -4.0] and m.header.stamp.nanosec == 4


def test_single_mcap_file_and_no_metadata(tmp_path):
    bag = _make_bag(tmp_path / 'b', n=20)
    with BagReader(bag / 'b_0.mcap') as r:
        assert r.message_count == 41 and r.warnings == []
    (bag / 'metadata.yaml').unlink()
    with BagReader(bag) as r:
        assert r.message_count == 41
        assert len(r.warnings) == 1 and 'no metadata.yaml' in r.warnings[0]


@pytest.mark.parametrize('cut', [0.999, 0.7, 0.35])
def test_truncated_mcap_recovers_prefix(tmp_path, cut):
    """A file cut at ``cut`` of its bytes gives back every joint state of the chunks that lie
    wholly before the cut -- counted from the intact file's chunk index as the ``mcap``
    library reads it -- and no other: a prefix in order, about ``cut`` of the 3000 (at most
    two chunks of about 31 samples fewer; more, as the summary section at the end goes
    first)."""
    bag = _make_bag(tmp_path / 'b', n=3000, chunk_size=16 * 1024)
    data = (bag / 'b_0.mcap').read_bytes()
    n_bytes = int(len(data) * cut)
    with open(bag / 'b_0.mcap', 'rb') as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    whole = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= n_bytes]
    last = max((c.message_end_time for c in whole), default=-1)
    expected = sum(1_000_000_000 + i * 1_000_000 <= last for i in range(3000))
    torn = tmp_path / 'torn.mcap'
    torn.write_bytes(data[:n_bytes])
    with BagReader(torn) as r:
        assert len(r.warnings) == 1 and 'recovered' in r.warnings[0] and '\n' not in r.warnings[0]
        recs = list(r.messages('/joint_states'))
        assert len(recs) == expected
        assert 3000 * cut - 62 <= len(recs) <= 3000
        # a prefix, intact and in order
        for k, rec in enumerate(recs):
            assert rec.log_time == 1_000_000_000 + k * 1_000_000
        m = deserialize(recs[-1].data, recs[-1].msgtype)
        assert m.position[0] == pytest.approx(0.001 * (len(recs) - 1))


def test_bad_paths_are_one_line_bag_errors(tmp_path):
    with pytest.raises(BagError, match='no such file'):
        BagReader(tmp_path / 'missing')
    rnd = tmp_path / 'random.mcap'
    rnd.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(BagError, match='not an MCAP'):
        BagReader(rnd)
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='not a bag'):
        BagReader(tmp_path / 'empty')
    d = tmp_path / 'badmeta'
    d.mkdir()
    (d / 'metadata.yaml').write_text(': : :\n\t[')
    with pytest.raises(BagError) as exc:
        BagReader(d)
    assert '\n' not in str(exc.value)
    # garbage after a valid magic + header: recovered as an empty bag with a warning
    good = (_make_bag(tmp_path / 'g', n=5) / 'g_0.mcap').read_bytes()
    bad = tmp_path / 'garbage.mcap'
    bad.write_bytes(good[:40] + np.random.default_rng(1).bytes(3000))
    with BagReader(bad) as r:
        assert r.warnings and 'recovered' in r.warnings[0]


def test_writer_refuses_existing_bag(tmp_path):
    _make_bag(tmp_path / 'b', n=2)
    with pytest.raises(BagError, match='exists'):
        BagWriter(tmp_path / 'b')


def test_split_by_size_and_duration(tmp_path):
    bag = _make_bag(tmp_path / 's', n=2000, max_bag_size=40_000, chunk_size=8 * 1024)
    files = sorted(p.name for p in bag.glob('*.mcap'))
    assert len(files) >= 3
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == [f'{bag.name}_{i}.mcap' for i in range(len(files))]
    assert sum(f['message_count'] for f in info['files']) == info['message_count'] == 4001
    with BagReader(bag) as r:
        recs = list(r.messages('/joint_states'))
        assert [x.log_time for x in recs] == [1_000_000_000 + k * 1_000_000 for k in range(2000)]

    with Reader(bag) as r:
        assert sum(1 for _ in r.messages()) == 4001

    bag = _make_bag(tmp_path / 'd', n=1000, max_bag_duration=0.25)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert len(info['files']) == 5
    assert all(f['duration']['nanoseconds'] < 250_000_000 for f in info['files'])
    with BagReader(bag) as r:
        assert r.message_count == 2001


def test_on_split_reports_every_split_and_the_close(tmp_path):
    """``on_split(closed, opened)`` after a split by duration and one asked for, then
    ``(last, None)`` at close (rosbag2's write-split events); a closed writer refuses to split."""
    bag = tmp_path / 'ev'
    events = []
    with BagWriter(bag, max_bag_duration=0.5) as w:
        w.on_split = lambda closed, opened: events.append((closed, opened))
        w.add_topic('/chatter', 'std_msgs/msg/String')
        for i in range(8):  # 0.2 s apart: a new file at 0.6 s
            w.write_message('/chatter', String(data=str(i)), 1_000_000_000 + i * 200_000_000)
            if i == 4:
                w.split()
    f = [bag / f'ev_{i}.mcap' for i in range(3)]
    assert events == [(f[0], f[1]), (f[1], f[2]), (f[2], None)]
    with pytest.raises(BagError, match='closed'):
        w.split()
    with Reader(bag) as r:
        assert [deserialize(raw, c.msgtype).data for c, _, raw in r.messages()] == [
            str(i) for i in range(8)
        ]
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert [x['message_count'] for x in info['files']] == [3, 2, 3]


WRITER_N = 2500
"""Messages the child writes, one per millisecond of the writer's (driven) clock."""

WRITER_CHILD = textwrap.dedent('''
    import sys
    from gauge_ros.io import BagWriter, writer
    from std_msgs.msg import String
    clock = [0.0]
    writer._monotonic = lambda: clock[0]  # the periodic flush's clock, driven by the messages
    w = BagWriter(sys.argv[1], flush_interval=0.2)
    w.add_topic('/chatter', 'std_msgs/msg/String')
    n = int(sys.argv[2])
    for i in range(n):
        clock[0] = i * 0.001
        w.write_message('/chatter', String(data=str(i)), 1_000_000_000 + i * 1_000_000)
    print(n, flush=True)
    sys.stdin.readline()  # SIGKILLed here: no close, no metadata.yaml
''')


def test_sigkill_leaves_everything_older_than_the_flush_interval(tmp_path):
    """A writer SIGKILLed after WRITER_N messages (1 ms apart on its flush clock, 0.2 s flush
    interval) leaves a gap-free prefix with every message older than 0.2 s -- at least
    WRITER_N - 201 (one message of rounding) -- and loses the unflushed rest (fewer than
    WRITER_N).  The writer's clock is driven by the messages, so the count does not depend on
    the machine's speed."""
    bag = tmp_path / 'k'
    proc = subprocess.Popen(
        [sys.executable, '-c', WRITER_CHILD, str(bag), str(WRITER_N)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().split() == [str(WRITER_N)]
    finally:
        proc.kill()
        proc.wait()
    assert not (bag / 'metadata.yaml').exists()
    with BagReader(bag) as r:
        assert any('recovered' in w or 'no metadata' in w for w in r.warnings)
        recs = list(r.messages())
    got = [int(deserialize(x.data, x.msgtype).data) for x in recs]
    assert got == list(range(len(got)))  # a gap-free prefix
    assert WRITER_N - 201 <= len(got) < WRITER_N, len(got)


def test_joint_state_batch_decoder_matches_rclpy():
    rng = np.random.default_rng(3)
    msgs = [_js(i, n=29) for i in range(300)]
    msgs += [_js(i, n=2, names=['x', 'yy']) for i in range(5)]  # other names/length
    odd = JointState(name=['a', 'b'], position=[1.0, 2.0])  # no velocities
    odd.header.frame_id = 'a_much_longer_frame_id'
    msgs.append(odd)
    for m in msgs[:300]:
        m.position = list(rng.normal(size=29))
    datas = [serialize_message(m) for m in msgs] + [b'\x00\x01\x00\x00\xff']

    batch = decode_joint_states(datas)
    assert [i for i, _ in batch.bad] == [len(datas) - 1]
    covered = set()
    for g in batch.groups:
        for row, i in enumerate(g.index):
            ref = deserialize_message(datas[i], JointState)
            assert g.names == tuple(ref.name)
            assert np.array_equal(g.position[row], np.asarray(ref.position))
            assert np.array_equal(g.velocity[row], np.asarray(ref.velocity))
            assert g.stamp_ns[row] == ref.header.stamp.sec * 10**9 + ref.header.stamp.nanosec
            covered.add(int(i))
    assert covered == set(range(len(msgs)))


def test_exact_serialize_matches_wire_length():
    m = ShapeState(
        joint_names=['a', 'bb'], positions=[1.0, 2.0], bodies=[BodyState(name='x', mass=2.0)]
    )
    raw = serialize_message(m)
    exact = serialize(m)
    assert len(exact) <= len(raw) and cdr_size(raw, 'gauge_ros_interfaces/msg/ShapeState') == len(
        exact
    )
    back = deserialize_message(exact, ShapeState)
    assert back.bodies[0].mass == 2.0 and list(back.positions) == [1.0, 2.0]
    # a message cut short does not measure
    with pytest.raises(BagError):
        cdr_size(exact[: len(exact) - 9], 'gauge_ros_interfaces/msg/ShapeState')


def test_empty_bag_reads_clean(tmp_path):
    BagWriter(tmp_path / 'e').close()
    with BagReader(tmp_path / 'e') as r:
        assert r.warnings == [] and r.message_count == 0 and list(r.messages()) == []

    with Reader(tmp_path / 'e') as r:
        assert r.message_count == 0
