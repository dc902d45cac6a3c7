"""Chunked replay (``gauge_ros.replay.stream.replay_chunks``) against the whole-bag
``replay``: with 64-sample chunks a clean bag streams in many chunks whose rows equal the
whole-bag rows bit for bit (attitude carried across chunks, SO(3) re-projection on the same
steps, quaternion sign continued); bags that need a whole-bag step fall back (RESTART, then
the whole-bag result); errors are the whole-bag errors."""

import numpy as np
import pytest
from helpers.joint_bags import make_bag

from gauge_ros.errors import GaugeRosError
from gauge_ros.replay import ReplayOptions, replay, write_csv
from gauge_ros.replay.csv_writer import write_csv_chunks
from gauge_ros.replay.fleet import RowStats, summary_row
from gauge_ros.replay.result import Restart
from gauge_ros.replay.stream import replay_chunks

FIELDS = ('stamp_ns', 'log_ns', 'quaternion', 'R', 'Omega', 'omega', 'locked_inertia')


def _concat(chunks):
    return {f: np.concatenate([getattr(c, f) for c in chunks]) for f in FIELDS}


@pytest.mark.parametrize('midpoints', ['connection', 'spline', 'exact'])
def test_clean_bag_streams_identically(tmp_path, midpoints):
    bag = make_bag(tmp_path / 'clean', n=1500)
    whole = replay(bag, ReplayOptions(midpoints=midpoints))
    chunks = list(replay_chunks(bag, ReplayOptions(midpoints=midpoints), chunk_steps=64))
    assert not any(isinstance(c, Restart) for c in chunks)
    assert len(chunks) == 1500 // 64 + 1
    assert [c.n_samples for c in chunks[:2]] == [65, 64]  # the first: one sample more
    got = _concat(chunks)
    for f in FIELDS:
        assert np.array_equal(got[f], getattr(whole, f)), f
    assert np.abs(whole.quaternion[-1] - [1, 0, 0, 0]).max() > 1e-3  # it did turn
    stats = RowStats()
    for c in chunks:
        stats.add(c)
    assert stats.row('b') == summary_row('b', whole)
    write_csv(whole, tmp_path / 'whole.csv')
    write_csv_chunks(
        replay_chunks(bag, ReplayOptions(midpoints=midpoints), chunk_steps=128),
        tmp_path / 'chunks.csv',
    )
    assert (tmp_path / 'chunks.csv').read_text() == (tmp_path / 'whole.csv').read_text()


def _nan_at(k0):
    def tamper(k, m):
        if k == k0:
            m.position = [float('nan')] + list(m.position[1:])
        return m

    return tamper


def _positions_only(k, m):
    m.velocity = []
    return m


@pytest.mark.parametrize(
    'tamper, restart',
    [(_nan_at(700), True), (_nan_at(3), False), (_positions_only, False)],
)
def test_fallback_to_whole_bag(tmp_path, tamper, restart):
    bag = make_bag(tmp_path / 'b', n=1000, tamper=tamper)
    whole = replay(bag)
    chunks = list(replay_chunks(bag, chunk_steps=64))
    marks = [i for i, c in enumerate(chunks) if isinstance(c, Restart)]
    assert (marks == [len(chunks) - 2]) if restart else not marks
    last = chunks[-1]
    for f in FIELDS:
        assert np.array_equal(getattr(last, f), getattr(whole, f)), f
    assert last.skipped == whole.skipped and last.warnings == whole.warnings
    write_csv(whole, tmp_path / 'whole.csv')
    write_csv_chunks(replay_chunks(bag, chunk_steps=64), tmp_path / 'chunks.csv')
    assert (tmp_path / 'chunks.csv').read_text() == (tmp_path / 'whole.csv').read_text()


def test_errors_are_the_whole_bag_errors(tmp_path):
    bad = tmp_path / 'random.mcap'
    bad.write_bytes(np.random.default_rng(3).bytes(5000))
    with pytest.raises(GaugeRosError) as whole:
        replay(bad)
    with pytest.raises(GaugeRosError) as streamed:
        list(replay_chunks(bad))
    assert str(streamed.value) == str(whole.value)
    out = tmp_path / 'o.csv'
    with pytest.raises(GaugeRosError):
        write_csv_chunks(replay_chunks(bad), out)
    assert not out.exists()


@pytest.mark.parametrize('midpoints', ['connection', 'spline'])
@pytest.mark.parametrize('n', [1500, 1474, 1473, 66, 3])
def test_cubic_midpoints_stream_identically(tmp_path, n, midpoints):
    """--midpoints connection (the default) and spline in chunks: the local cubic of each
    chunk's last step reads one sample ahead and its first steps use the carried samples, so
    every row equals the whole-bag row bit for bit -- with full chunks only (1473 = 65 + 22 *
    64), a last chunk of one sample (1474, 66) and a bag shorter than the cubic's four rows
    (3)."""
    bag = make_bag(tmp_path / 'clean', n=n)
    whole = replay(bag, ReplayOptions(midpoints=midpoints))
    exact = replay(bag, ReplayOptions(midpoints='exact'))
    opts = None if midpoints == 'connection' else ReplayOptions(midpoints=midpoints)
    chunks = list(replay_chunks(bag, opts, chunk_steps=64))  # None: the default
    assert not any(isinstance(c, Restart) for c in chunks)
    got = _concat(chunks)
    for f in FIELDS:
        assert np.array_equal(got[f], getattr(whole, f)), f
    if n > 3:
        assert not np.array_equal(whole.quaternion, exact.quaternion)  # spline really ran
