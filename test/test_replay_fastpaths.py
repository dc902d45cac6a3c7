"""The replay's batch fast paths against their reference implementations.

* ``free_increments`` (RKMK4 at L = 0, eq. (35), on component arrays) gives the bits of the
  gauge core's ``rkmk4_increments``; ``free_attitude`` is the sequential product of the step
  exponentials (``compose_increments``) to round-off, and splits at block boundaries bit for
  bit;
* ``cubic_midpoints`` on a window of rows gives the whole series' bits (the chunked replay
  relies on it) and is the cubic through the four samples (numpy's polyfit);
* ``BagReader.topic_batches`` gives what ``read_topic`` and the ``mcap`` library's reader
  give, and a topic lookup decompresses only the chunks whose index lists the topic;
* ``pinocchio_series`` reports progress after the first sample of every block.
"""

import numpy as np
from helpers.joint_bags import make_bag
from mcap.reader import make_reader

from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import compose_increments, rkmk4_increments
from gauge_ros.io import BagReader, mcapfile
from gauge_ros.model import FreeFloatingModel
from gauge_ros.replay.centroidal import pinocchio_series
from gauge_ros.replay.integration import cubic_midpoints, free_attitude, free_increments


def _bits(a):
    return np.ascontiguousarray(a, dtype=float).view(np.int64)


def _series(N, seed=0):
    """Uneven sample times and Omega rows of very different sizes (both dexp^-1 branches)."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 1.5, N)) * 1e-3
    scale = np.array([1e-5, 1.0, 30.0])[rng.integers(0, 3, N)][:, None]
    Om = rng.normal(size=(N, 3)) * scale
    Omm = 0.5 * (Om[:-1] + Om[1:]) + rng.normal(size=(N - 1, 3)) * 1e-3
    Om[3] = 0.0
    return t, Om, Omm


def test_free_increments_are_rkmk4_increments_bit_for_bit():
    t, Om, Omm = _series(4000)
    h = np.diff(t)
    ref = rkmk4_increments(h, -Om[:-1], -Omm, -Om[1:])
    got = free_increments(h, Om, Omm)
    assert got.shape == ref.shape == (3999, 3)
    assert np.array_equal(_bits(got), _bits(ref))
    th2 = np.sum((0.5 * h[:, None] * Om[:-1]) ** 2, axis=1)
    assert (th2 < 1e-8).any() and (th2 >= 1e-8).any()  # the Taylor and closed-form branches


def test_free_attitude_is_the_product_of_the_steps_and_splits_at_blocks():
    t, Om, Omm = _series(1000, seed=1)
    R0 = so3.exp([0.3, -0.2, 0.1])
    R = free_attitude(t, Om, Omm, R0)
    ref = compose_increments(R0, rkmk4_increments(np.diff(t), -Om[:-1], -Omm, -Om[1:]))
    assert R.shape == ref.shape == (1000, 3, 3)
    assert np.abs(R - ref).max() < 1e-12
    assert so3.angle_between(R[0], R[-1]) > 0.1  # it did turn
    k = 128  # two blocks of 64 steps, then the rest from the carried attitude
    head = free_attitude(t[: k + 1], Om[: k + 1], Omm[:k], R0)
    tail = free_attitude(t[k:], Om[k:], Omm[k:], head[-1])
    assert np.array_equal(_bits(np.concatenate([head, tail[1:]])), _bits(R))
    assert free_attitude(t[:1], Om[:1], Omm[:0], R0).shape == (1, 3, 3)


def test_cubic_midpoints_window_bits_and_polyfit():
    t, Om, _ = _series(300, seed=2)
    I = np.random.default_rng(3).normal(size=(300, 3, 3))
    whole, whole_I = cubic_midpoints(t, Om), cubic_midpoints(t, I)
    for j0, j1 in [(0, 5), (1, 64), (100, 164), (250, 299)]:
        lo, hi = max(0, j0 - 1), min(300, j1 + 2)
        win = cubic_midpoints(t[lo:hi], Om[lo:hi], j0 - lo, j1 - lo)
        assert np.array_equal(_bits(win), _bits(whole[j0:j1]))
        win_I = cubic_midpoints(t[lo:hi], I[lo:hi], j0 - lo, j1 - lo)
        assert np.array_equal(_bits(win_I), _bits(whole_I[j0:j1]))
    for j in (0, 1, 150, 298):  # the cubic through rows j-1 .. j+2 (clipped to the array)
        s = min(max(j - 1, 0), 296)
        tm = 0.5 * (t[j] + t[j + 1])
        for c in range(3):
            p = np.polyfit(t[s : s + 4] - tm, Om[s : s + 4, c], 3)
            assert abs(p[-1] - whole[j, c]) <= 1e-9 * (1.0 + np.abs(Om[s : s + 4, c]).max())


def test_topic_batches_and_chunk_skipping(tmp_path, monkeypatch):
    bag = make_bag(tmp_path / 'many_chunks', n=2000, chunk_size=8192)
    files = sorted(bag.glob('*.mcap'))
    with BagReader(bag) as r:
        t, datas = r.read_topic('/joint_states')
        parts = list(r.topic_batches('/joint_states'))
        assert len(parts) > 10 and len(t) == 2000
        assert np.array_equal(np.concatenate([p[0] for p in parts]), t)
        assert [d for p in parts for d in p[1]] == datas
        calls = []
        real = mcapfile._decompress

        def counting(*args):
            calls.append(1)
            return real(*args)

        monkeypatch.setattr(mcapfile, '_decompress', counting)
        assert len(list(r.messages('/robot_description'))) == 1
        assert len(calls) == 1  # the chunk that holds it, not the whole bag
        calls.clear()
        r.read_topic('/joint_states')
        assert len(calls) == len(parts)
    ref_t, ref_d = [], []
    for f in files:
        with open(f, 'rb') as fh:
            for _s, _c, m in make_reader(fh).iter_messages(topics=['/joint_states']):
                ref_t.append(m.log_time)
                ref_d.append(bytes(m.data))
    assert ref_t == t.tolist() and ref_d == datas


def test_pinocchio_series_progress_per_block():
    model = FreeFloatingModel.from_robot('g1')
    rng = np.random.default_rng(4)
    N = 230
    q = np.clip(rng.normal(size=(N, model.n)) * 0.2, model.lower, model.upper)
    qd = rng.normal(size=(N, model.n))
    seen = []
    got = pinocchio_series(model, q, qd, seen.append)
    assert got is not None
    assert seen == list(range(0, N, N // 50))
    Om, I, ok = got
    assert ok.all()
    for k in (0, 77, N - 1):  # the per-sample reference: FreeFloatingModel.gauge_terms
        g = model.gauge_terms(q[k], qd[k])
        assert np.abs(g.Omega - Om[k]).max() < 1e-12 * max(1.0, np.abs(g.Omega).max())
        assert np.abs(g.locked_inertia - I[k]).max() < 1e-12 * np.abs(I[k]).max()
