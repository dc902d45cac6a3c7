"""ROS 1 bags as Noetic's ``rosbag`` writes them replay like the same run as MCAP.

Each case is drawn from a seed (:func:`helpers.ros1_bags.scenario`: robot and joints, rate,
loop, an ideal gyro or none, L = 0 or a spin, chunk compression), simulated in MuJoCo and
written as MCAP by ``rosbags``; :func:`helpers.ros1_bags.write_noetic_bag` copies it to a ROS 1
bag with the Noetic typestore (``Header.seq``, definitions and md5sums in the connection
headers).  Both are replayed with the defaults: they agree within 1e-3 deg (issue 22; in fact
bit for bit) and both follow MuJoCo.  A bag cut short or never indexed gives every whole
message with a warning, one with none is one line; a damaged message is lost alone.
"""

import numpy as np
import pytest
from helpers.ros1_bags import (
    JOINT_STATE_FULL_TEXT,
    NOETIC,
    ROBOTS,
    scenario,
    sim_case_bag,
    unindex,
    write_noetic_bag,
)
from rosbags.rosbag1 import Reader as Ros1Reader
from scipy.spatial.transform import Rotation

from gauge_ros import cli
from gauge_ros import replay as rp
from gauge_ros.errors import BagError
from gauge_ros.io import RosbagsReader, open_bag
from gauge_ros.io.serde import deserialize
from gauge_ros.replay.options import ReplayOptions

SEEDS = range(12)
CASES = {s: scenario(s) for s in SEEDS}
SAME_RUN_DEG = 1e-3  # issue 22: the ROS 1 bag replays within this of the MCAP one
TRUTH_DEG = 0.05  # both against MuJoCo (the causal replay test's bound)
JOINT_STATE_MD5 = '3066dcd76a6cfaef579bd0f34173e9fd'  # sensor_msgs/JointState in ROS 1
IMU_MD5 = '6a62c6daae103f4ff57a132d6f95cec2'  # sensor_msgs/Imu in ROS 1


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """A function: seed -> (MCAP bag, Noetic bag, SimRecord), each made on first use."""
    root = tmp_path_factory.mktemp('ros1')
    made = {}

    def get(seed):
        if seed not in made:
            case = CASES[seed]
            mcap = root / f'case{seed}'
            rec, _xml = sim_case_bag(case, mcap)
            made[seed] = (
                mcap,
                write_noetic_bag(mcap, root / f'case{seed}.bag', case.compression),
                rec,
            )
        return made[seed]

    return get


def _truth(rec):
    """MuJoCo's base attitude relative to the first sample, wxyz."""
    R = rec.rotations()
    return Rotation.from_matrix(np.einsum('ji,njk->nik', R[0], R)).as_quat()[:, [3, 0, 1, 2]]


def test_the_seeds_cover_the_matrix():
    """Every robot, at least three rates, gyro and none, a spin, each chunk compression."""
    cases = CASES.values()
    assert {c.robot for c in cases} == set(ROBOTS)
    assert len({c.rate_hz for c in cases}) >= 3
    assert {c.imu for c in cases} == {True, False}
    assert any(c.spin for c in cases) and any(c.spin is None for c in cases)
    assert {c.compression for c in cases} == {'none', 'bz2', 'lz4'}


def test_the_bag_is_as_noetic_writes_it(runs):
    """Connection headers with the ROS 1 definitions (Header.seq) and md5sums, callerid and
    latching; every Header's seq counts per connection."""
    seed = next(s for s, c in CASES.items() if c.imu)
    _mcap, bag, rec = runs(seed)
    with Ros1Reader(bag) as r:
        conns = {c.topic: c for c in r.connections}
        js = conns['/joint_states']
        assert js.msgdef.data == JOINT_STATE_FULL_TEXT  # with comments, 'Header header'
        assert js.digest == JOINT_STATE_MD5
        assert conns['/imu'].digest == IMU_MD5
        assert 'MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id' in (
            conns['/imu'].msgdef.data
        )
        assert js.ext.callerid and conns['/robot_description'].ext.latching == 1
        assert js.ext.latching == 0 and conns['/imu'].ext.latching == 0
        for topic in ('/joint_states', '/imu'):
            seqs = [
                NOETIC.deserialize_ros1(raw, c.msgtype).header.seq
                for c, _t, raw in r.messages(connections=[conns[topic]])
            ]
            assert seqs == list(range(len(rec.t)))


@pytest.mark.parametrize('seed', SEEDS, ids=[CASES[s].label for s in SEEDS])
def test_noetic_bag_replays_as_the_mcap_run_and_follows_mujoco(runs, seed):
    """The default replay of the ROS 1 bag equals the MCAP one (within 1e-3 deg, in fact bit
    for bit); both follow MuJoCo within 0.05 deg; every joint state and gyro sample reads
    back as in the MCAP bag."""
    mcap, bag, rec = runs(seed)
    with open_bag(mcap) as a, open_bag(bag) as b:
        assert isinstance(b, RosbagsReader)
        assert {n: (t.type, t.message_count) for n, t in a.topics.items()} == {
            n: (t.type, t.message_count) for n, t in b.topics.items()
        }
        for topic in a.topics:
            ta, da = a.read_topic(topic)
            tb, db = b.read_topic(topic)
            assert ta.tolist() == tb.tolist()
            msgtype = a.topics[topic].type
            assert [deserialize(x, msgtype) for x in da] == [deserialize(x, msgtype) for x in db]
    ref = rp.replay(mcap, progress=False)
    res = rp.replay(bag, progress=False)
    assert res.imu_mode == ref.imu_mode == ('fuse' if CASES[seed].imu else 'off')
    assert res.stamp_ns.tolist() == ref.stamp_ns.tolist()
    assert len(res.stamp_ns) == len(rec.t)
    assert rp.quaternion_angle_deg(res.quaternion, ref.quaternion).max() < SAME_RUN_DEG
    np.testing.assert_array_equal(res.quaternion, ref.quaternion)
    truth = _truth(rec)
    assert rp.quaternion_angle_deg(truth, truth[:1]).max() > 0.5  # it really turned
    for r in (ref, res):
        assert rp.quaternion_angle_deg(r.quaternion, truth).max() < TRUTH_DEG


def test_cli_replays_the_noetic_bag_as_the_mcap_bag(runs, tmp_path):
    """``gauge-ros replay BAG.bag --csv`` writes the MCAP run's file."""
    seed = next(s for s, c in CASES.items() if c.imu and c.spin)
    mcap, bag, _rec = runs(seed)
    ref, out = tmp_path / 'ref.csv', tmp_path / 'out.csv'
    assert cli.main(['replay', str(mcap), '--csv', str(ref)]) == 0
    assert cli.main(['replay', str(bag), '--csv', str(out)]) == 0
    assert out.read_text() == ref.read_text()


def _cut(bag, path, keep):
    data = bag.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    return path


@pytest.fixture(scope='module')
def small_chunks(runs, tmp_path_factory):
    """An imu case: (its MCAP bag, {compression: its Noetic bag in 16 KiB chunks}, the MCAP
    bag's causal replay)."""
    seed = next(s for s, c in CASES.items() if c.imu and c.rate_hz >= 500)
    mcap, _bag, _rec = runs(seed)
    root = tmp_path_factory.mktemp('chunks')
    bags = {
        comp: write_noetic_bag(mcap, root / f'{comp}.bag', comp, chunk_bytes=16 * 1024)
        for comp in ('none', 'bz2', 'lz4')
    }
    return mcap, bags, rp.replay(mcap, ReplayOptions(midpoints='causal'), progress=False)


@pytest.mark.parametrize('compression', ['none', 'bz2', 'lz4'])
def test_torn_noetic_bag_keeps_every_whole_message(small_chunks, tmp_path, compression):
    """A bag cut at 60 % (no index): every message of the whole chunks (and, uncompressed or
    lz4, of the chunk cut off) is read, with a one-line warning; the causal replay is the
    whole run's up to there, bit for bit."""
    mcap, bags, full = small_chunks
    torn = _cut(bags[compression], tmp_path / 'torn.bag', 0.6)
    with open_bag(mcap) as a:
        want_t, want = a.read_topic('/joint_states')
        n_all = len(want_t)
    with open_bag(torn) as b:
        (warning,) = b.warnings
        got_t, got = b.read_topic('/joint_states')
    assert 'without a usable index' in warning and '\n' not in warning
    n = len(got_t)
    assert 0.4 * n_all < n < 0.7 * n_all
    assert got_t.tolist() == want_t[:n].tolist()
    msgtype = 'sensor_msgs/msg/JointState'
    assert [deserialize(x, msgtype) for x in got] == [deserialize(x, msgtype) for x in want[:n]]
    res = rp.replay(torn, ReplayOptions(midpoints='causal'), progress=False)
    assert any('without a usable index' in w for w in res.warnings)
    m = len(res.stamp_ns)
    assert m >= n - 2  # the last joint state may wait for its gyro sample
    np.testing.assert_array_equal(res.quaternion, full.quaternion[:m])


def test_unindexed_noetic_bag_reads_whole(small_chunks, tmp_path):
    """index_pos 0 (a recorder killed before it closed the bag): every message, one warning,
    the same replay as the MCAP bag."""
    mcap, bags, _full = small_chunks
    bag = tmp_path / 'killed.bag'
    bag.write_bytes(bags['lz4'].read_bytes())
    unindex(bag)
    with open_bag(bag) as b:
        (warning,) = b.warnings
        assert 'not indexed' in warning and 'no whole record' not in warning
    np.testing.assert_array_equal(
        rp.replay(bag, progress=False).quaternion, rp.replay(mcap, progress=False).quaternion
    )


@pytest.mark.parametrize('keep', [0.01, 0.0])
def test_torn_noetic_bag_without_a_message_is_one_line(runs, tmp_path, capsys, keep):
    """Cut before its first whole message: one line, no traceback."""
    _mcap, bag, _rec = runs(1)
    torn = _cut(bag, tmp_path / 'torn.bag', keep)
    with pytest.raises(BagError) as exc:
        rp.replay(torn, progress=False)
    assert '\n' not in str(exc.value) and str(torn) in str(exc.value)
    rc = cli.main(['replay', str(torn), '--csv', str(tmp_path / 'out.csv')])
    err = capsys.readouterr().err
    assert rc != 0 and 'Traceback' not in err
    assert len(err.strip().splitlines()) == 1, err


def _corrupt_joint_state(bag, path, k):
    """``bag`` (uncompressed chunks) with joint state ``k``'s name count set to 2^31 - 1 (the
    uint32 after seq, stamp and the empty frame_id), edited in place."""
    data = bytearray(bag.read_bytes())
    with Ros1Reader(bag) as r:
        conn = next(c for c in r.connections if c.topic == '/joint_states')
        raws = [raw for _c, _t, raw in r.messages(connections=[conn])]
    at = bytes(data).index(bytes(raws[k]))
    data[at + 16 : at + 20] = (0x7FFFFFFF).to_bytes(4, 'little')
    path.write_bytes(bytes(data))
    return path


def test_corrupt_first_message_in_a_noetic_bag_is_one_line(runs, tmp_path, capsys):
    """The first joint state does not convert (as with a definition rosbags cannot convert):
    one line, no traceback."""
    seed = next(s for s, c in CASES.items() if c.compression == 'none')
    _mcap, bag, _rec = runs(seed)
    bad = _corrupt_joint_state(bag, tmp_path / 'bad.bag', 0)
    with pytest.raises(BagError, match='cannot read the bag') as exc:
        rp.replay(bad, progress=False)
    assert '\n' not in str(exc.value)
    rc = cli.main(['replay', str(bad), '--csv', str(tmp_path / 'out.csv')])
    err = capsys.readouterr().err
    assert rc != 0 and 'Traceback' not in err
    assert len(err.strip().splitlines()) == 1, err


def test_corrupt_message_in_a_noetic_bag_loses_only_itself(runs, tmp_path):
    """Joint state 40 damaged: it is counted undecodable, the others replay and follow MuJoCo;
    the reader warns once."""
    seed = next(s for s, c in CASES.items() if c.compression == 'none' and not c.imu)
    mcap, bag, rec = runs(seed)
    bad = _corrupt_joint_state(bag, tmp_path / 'bad.bag', 40)
    with open_bag(bad) as r:
        _t, datas = r.read_topic('/joint_states')
        assert [i for i, d in enumerate(datas) if d == b''] == [40]
        (warning,) = r.warnings
        assert 'topic /joint_states' in warning and '\n' not in warning
    res = rp.replay(bad, progress=False)
    ref = rp.replay(mcap, progress=False)
    assert res.skipped.get('undecodable') == 1
    assert res.stamp_ns.tolist() == [s for i, s in enumerate(ref.stamp_ns) if i != 40]
    keep = np.arange(len(rec.t)) != 40
    assert rp.quaternion_angle_deg(res.quaternion, _truth(rec)[keep]).max() < TRUTH_DEG


@pytest.mark.parametrize('content', [b'', b'#ROSBAG V2.0\n', b'not a bag at all\n' * 100])
def test_empty_or_foreign_bag_file_is_one_line(tmp_path, content):
    """An empty file, a bare magic line, or text named .bag / .bag.active: one line."""
    for name in ('x.bag', 'x.bag.active'):
        bag = tmp_path / name
        bag.write_bytes(content)
        with pytest.raises(BagError, match='cannot read the bag') as exc:
            open_bag(bag)
        assert '\n' not in str(exc.value) and str(bag) in str(exc.value)


def test_active_bag_of_a_killed_recorder_reads_whole(small_chunks, tmp_path):
    """``rosbag record`` names the bag .bag.active until it closes it: read from the front."""
    mcap, bags, _full = small_chunks
    bag = tmp_path / 'run.bag.active'
    bag.write_bytes(bags['bz2'].read_bytes())
    unindex(bag)
    with open_bag(bag) as b, open_bag(mcap) as a:
        assert isinstance(b, RosbagsReader) and len(b.warnings) == 1
        assert b.read_topic('/imu')[0].tolist() == a.read_topic('/imu')[0].tolist()
