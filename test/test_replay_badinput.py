"""``gauge-ros replay`` on bad input: one-line errors or a warning with the count of skipped
samples; never a traceback, never NaN in the output (checked against a clean replay)."""

import csv
import errno
import os

import numpy as np
import pytest
from helpers.joint_bags import DT, T0, falling_cat, make_bag, motion
from mcap.reader import make_reader
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gauge_ros import cli
from gauge_ros.io import BagWriter


def _run(capsys, *args):
    code = cli.main(['replay', *map(str, args)])
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    return code, err


def _error_line(capsys, *args):
    code, err = _run(capsys, *args)
    lines = [x for x in err.strip().splitlines() if 'ROS_AUTOMATIC' not in x]
    assert code == 1 and len(lines) == 1 and 'error:' in lines[0], err
    return lines[0]


def _rows(path):
    rows = list(csv.reader(open(path)))
    data = np.array([[float(x) for x in r] for r in rows[1:]])
    assert np.isfinite(data).all()
    return data


def test_missing_unreadable_and_random(tmp_path, capsys, monkeypatch):
    assert 'no such file' in _error_line(capsys, tmp_path / 'nope', '--csv', tmp_path / 'o.csv')
    rnd = tmp_path / 'random.mcap'
    rnd.write_bytes(np.random.default_rng(5).bytes(20000))
    assert 'not an MCAP' in _error_line(capsys, rnd, '--csv', tmp_path / 'o.csv')
    d = tmp_path / 'notabag'
    d.mkdir()
    (d / 'notes.txt').write_text('hello')
    assert 'not a bag' in _error_line(capsys, d, '--csv', tmp_path / 'o.csv')
    # an unreadable file: the PermissionError the OS gives a user without read permission
    # (monkeypatched: CI runs as root, where file permissions do not bite)
    locked = make_bag(tmp_path / 'locked', n=20) / 'locked_0.mcap'
    real_open = os.open

    def deny(path, flags, *args, **kw):
        if os.fspath(path) == str(locked):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, flags, *args, **kw)

    monkeypatch.setattr(os, 'open', deny)
    line = _error_line(capsys, locked, '--csv', tmp_path / 'o.csv')
    assert f'cannot open {locked}: Permission denied' in line


def test_truncated_mcap_recovers_with_warning(tmp_path, capsys):
    """A bag cut in half replays (with a warning) every joint state of the chunks wholly
    before the cut -- counted from the intact file's chunk index as the ``mcap`` library reads
    it -- about half of the 3000 (at most two chunks fewer, a little more as the summary
    section at the end goes first)."""
    bag = make_bag(tmp_path / 'b', n=3000, chunk_size=16 * 1024)
    data = (bag / 'b_0.mcap').read_bytes()
    n_bytes = len(data) // 2
    with open(bag / 'b_0.mcap', 'rb') as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    whole = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= n_bytes]
    last = max(c.message_end_time for c in whole)
    expected = sum(T0 + k * DT + 1000 <= last for k in range(3000))
    per_chunk = max((c.message_end_time - c.message_start_time) // DT + 1 for c in whole[1:])
    torn = tmp_path / 'torn.mcap'
    torn.write_bytes(data[:n_bytes])
    code, err = _run(capsys, torn, '--csv', tmp_path / 'o.csv')
    assert code == 0 and 'recovered' in err
    rows = _rows(tmp_path / 'o.csv')
    assert len(rows) == expected
    assert 1500 - 2 * per_chunk <= len(rows) < 1500 * 1.1, (len(rows), per_chunk)


def test_no_joint_states_and_broken_description(tmp_path, capsys):
    bag = make_bag(tmp_path / 'other', n=20, topic='/not_joints_but_js')
    # a JointState topic with another name is still found
    code, _ = _run(capsys, bag, '--csv', tmp_path / 'o.csv')
    assert code == 0
    # a bag with no JointState at all

    empty = tmp_path / 'nojs'
    with BagWriter(empty) as w:
        w.write_message('/chatter', String(data='x'), 5)
    assert 'no joint-state' in _error_line(capsys, empty, '--csv', tmp_path / 'o.csv')
    assert 'no topic /nope' in _error_line(capsys, bag, '--joint-states-topic', '/nope')
    broken = make_bag(tmp_path / 'broken', n=20, description='<robot name="x"><link name=')
    line = _error_line(capsys, broken, '--csv', tmp_path / 'o.csv')
    assert 'robot_description' in line and '--urdf' in line
    # ... and --urdf rescues it
    code, _ = _run(capsys, broken, '--urdf', 'falling_cat', '--csv', tmp_path / 'o.csv')
    assert code == 0
    nodesc = make_bag(tmp_path / 'nodesc', n=20, description=None)
    assert '--urdf' in _error_line(capsys, nodesc, '--csv', tmp_path / 'o.csv')
    assert 'not found' in _error_line(capsys, nodesc, '--urdf', tmp_path / 'missing.urdf')


def _clean(tmp_path, capsys):
    if not hasattr(_clean, 'rows'):
        bag = make_bag(tmp_path / 'clean')
        code, _ = _run(capsys, bag, '--csv', tmp_path / 'clean.csv')
        assert code == 0
        _clean.rows = _rows(tmp_path / 'clean.csv')
    return _clean.rows


def _nan(k, m):
    if k % 50 == 7:
        m.position[1] = float('nan')
    if k % 50 == 9:
        m.velocity[0] = float('inf')
    return m


def _mismatch(k, m):
    if k % 40 == 3:
        m.position = m.position[:-1]
    if k % 40 == 5:
        m.velocity = m.velocity[:1]
    return m


def _unknown(k, m):
    if k % 30 == 4:
        m.name = list(m.name[:-1]) + ['tail_wag']
    return m


@pytest.mark.parametrize(
    'tamper, kind, count',
    [(_nan, 'nan', 12), (_mismatch, 'length_mismatch', 16), (_unknown, 'unknown_joint', 10)],
)
def test_bad_samples_are_skipped_and_counted(tmp_path, capsys, tamper, kind, count):
    clean = _clean(tmp_path, capsys)
    bag = make_bag(tmp_path / 'bad', tamper=tamper)
    code, err = _run(capsys, bag, '--csv', tmp_path / 'o.csv')
    assert code == 0
    assert f'skipped {count} joint-state samples ({kind}={count})' in err, err
    rows = _rows(tmp_path / 'o.csv')
    assert len(rows) == 300 - count
    # the good samples still give the clean answer (dropped samples are interpolated over)
    idx = np.searchsorted(clean[:, 0], rows[:, 0])
    assert np.abs(rows[:, 1:5] - clean[idx, 1:5]).max() < 1e-4


def test_all_unknown_joints_is_an_error(tmp_path, capsys):
    def rename(k, m):
        m.name = [f'other_{i}' for i in range(len(m.name))]
        return m

    line = _error_line(
        capsys, make_bag(tmp_path / 'u', n=10, tamper=rename), '--csv', tmp_path / 'o.csv'
    )
    assert 'unknown joints' in line and 'other_0' in line


def test_duplicate_and_out_of_order_stamps(tmp_path, capsys):
    clean = _clean(tmp_path, capsys)
    order = {}

    def shuffle(k, m):
        if k % 25 == 10:  # this one carries the stamp of the previous sample: a duplicate
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(T0 + (k - 1) * DT, 10**9)
        return m

    bag = make_bag(tmp_path / 'dup', tamper=shuffle)
    code, err = _run(capsys, bag, '--csv', tmp_path / 'o.csv')
    assert code == 0 and 'duplicate_stamp=12' in err
    rows = _rows(tmp_path / 'o.csv')
    assert len(rows) == 288 and np.all(np.diff(rows[:, 0]) > 0)

    # messages logged out of stamp order: sorted by stamp, counted in a warning
    xml, model = falling_cat()
    swapped = tmp_path / 'swap'
    with BagWriter(swapped) as w:
        w.write_message('/robot_description', String(data=xml), T0 - 1)
        for k in range(300):
            j = k + 1 if k % 20 == 5 else (k - 1 if k % 20 == 6 else k)
            q, qd = motion(model, j)
            m = JointState(name=list(model.joint_names), position=q.tolist(), velocity=qd.tolist())
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(T0 + j * DT, 10**9)
            w.write_message('/joint_states', m, T0 + k * DT + 1000)
            order[k] = j
    code, err = _run(capsys, swapped, '--csv', tmp_path / 's.csv')
    assert code == 0 and 'out of stamp order' in err
    rows = _rows(tmp_path / 's.csv')
    np.testing.assert_allclose(rows[:, 1:], clean[:, 1:], atol=1e-12)


def test_joints_split_over_two_messages(tmp_path, capsys):
    """A robot that publishes its joints in two messages per stamp gives the clean answer."""
    clean = _clean(tmp_path, capsys)
    xml, model = falling_cat()
    names = list(model.joint_names)
    bag = tmp_path / 'split'
    with BagWriter(bag) as w:
        w.write_message('/robot_description', String(data=xml), T0 - 1)
        for k in range(300):
            q, qd = motion(model, k)
            for part in (slice(0, 1), slice(1, None)):
                m = JointState(
                    name=names[part], position=q[part].tolist(), velocity=qd[part].tolist()
                )
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(T0 + k * DT, 10**9)
                w.write_message('/joint_states', m, T0 + k * DT + 1000 + part.start)
    code, err = _run(capsys, bag, '--csv', tmp_path / 'o.csv')
    assert code == 0 and 'skipped' not in err and 'merged' in err
    rows = _rows(tmp_path / 'o.csv')
    np.testing.assert_allclose(rows[:, 1:], clean[:, 1:], atol=1e-12)


def _extra_joint(k, m):
    """Every message also names a joint the URDF lacks (a gripper the model leaves out)."""
    m.name = list(m.name) + ['no_such_joint']
    m.position = list(m.position) + [0.7 + 0.01 * k]
    m.velocity = list(m.velocity) + [1.0]
    return m


def test_extra_unknown_joint_is_ignored_with_a_warning(tmp_path, capsys):
    """As robot_state_publisher: the extra name is dropped (one warning naming it, with the
    count), the attitude equals the replay of the same bag without it; --strict-joints
    refuses the bag as before."""
    clean = _clean(tmp_path, capsys)
    bag = make_bag(tmp_path / 'extra', tamper=_extra_joint)
    code, err = _run(capsys, bag, '--csv', tmp_path / 'o.csv')
    assert code == 0, err
    warn = [x for x in err.splitlines() if 'no_such_joint' in x]
    assert len(warn) == 1 and 'warning:' in warn[0], err
    assert 'ignoring 1 joint not in the robot model (in 300 samples' in warn[0], warn
    assert 'skipped' not in err
    rows = _rows(tmp_path / 'o.csv')
    assert rows.shape == clean.shape
    np.testing.assert_array_equal(rows[:, 1:], clean[:, 1:])
    line = _error_line(capsys, bag, '--strict-joints', '--csv', tmp_path / 's.csv')
    assert 'no usable joint-state sample on /joint_states (300 unknown_joint)' in line, line
    assert 'unknown joints: no_such_joint' in line


def test_extra_unknown_joint_in_a_fleet_row(tmp_path, capsys):
    """The fleet row carries the same warning; with --strict-joints the row is an error."""
    bag = make_bag(tmp_path / 'bags' / 'extra', n=50, tamper=_extra_joint)
    code = cli.main(['replay', str(bag.parent), '--jobs', '1', '--no-progress'])
    out = capsys.readouterr().out
    assert code == 0 and 'ignoring 1 joint not in the robot model' in out, out
    code = cli.main(['replay', str(bag.parent), '--jobs', '1', '--no-progress', '--strict-joints'])
    out = capsys.readouterr().out
    assert code == 1 and 'unknown joints: no_such_joint' in out, out
