"""Fleet replay: ``gauge-ros replay DIR`` over 22 generated bags (rosbag2 directories, loose
``.mcap`` files, one nested, one broken), with ``--jobs 1``, ``--jobs 2`` and ``--dask`` on a
two-worker LocalCluster.  Every row must equal the row built from a single-bag
``gauge_ros.replay.replay`` of that bag in this process, and the CSVs under ``--out-dir`` must
equal ``write_csv`` of the same result; the broken bag gives one ``error`` row with the reason
that single-bag replay prints, and the exit code is 1."""

import csv
import shutil

import numpy as np
import pytest
from helpers.joint_bags import make_bag

from gauge_ros import cli
from gauge_ros.errors import BadInputError
from gauge_ros.io import BagWriter, open_bag
from gauge_ros.replay import replay, write_csv
from gauge_ros.replay.fleet import (
    SUMMARY_HEADER,
    find_bags,
    run_serial,
    split_robots,
    summary_row,
)
from gauge_ros.replay.options import ReplayOptions

N_GOOD = 21


def _nan_every(step):
    def tamper(k, m):
        if k % step == 5:
            m.position = [float('nan')] + list(m.position[1:])
        return m

    return tamper


@pytest.fixture(scope='module')
def fleet(tmp_path_factory):
    """DIR with 21 good bags (varied length, some with NaN samples, some loose .mcap, one in
    a subdirectory) and one broken .mcap; a rosbag2 directory is not searched inside."""
    root = tmp_path_factory.mktemp('fleet')
    src = tmp_path_factory.mktemp('src')
    for i in range(N_GOOD):
        n = 40 + 13 * i
        tamper = _nan_every(17 + i) if i % 4 == 1 else None
        if i == 9:
            (root / 'site_b').mkdir()
            make_bag(root / 'site_b' / 'run09', n=n, tamper=tamper)
        elif i % 5 == 2:  # a loose single-file bag
            bag = make_bag(src / f'loose{i}', n=n, tamper=tamper)
            shutil.copy(bag / f'loose{i}_0.mcap', root / f'loose{i:02d}.mcap')
        else:
            make_bag(root / f'run{i:02d}', n=n, tamper=tamper)
    (root / 'broken.mcap').write_bytes(np.random.default_rng(1).bytes(4000))
    (root / 'notes.txt').write_text('not a bag')
    return root


@pytest.fixture(scope='module')
def expected(fleet):
    """Row and CSV text of every bag from single-bag replay, by path; the broken bag's error
    line from the single-bag CLI."""
    rows, csvs = {}, {}
    for b in find_bags([str(fleet)]):
        if b.path.endswith('broken.mcap'):
            continue
        r = replay(b.path)
        rows[b.path] = summary_row(b.path, r)
        out = fleet.parent / f'expected_{b.name}.csv'
        write_csv(r, out)
        csvs[b.name] = out.read_text()
    return rows, csvs


def _lines(err):
    return [x for x in err.strip().splitlines() if 'ROS_AUTOMATIC' not in x]


def _broken_reason(capsys, fleet):
    code = cli.main(['replay', str(fleet / 'broken.mcap'), '--no-progress'])
    err = _lines(capsys.readouterr().err)
    assert code == 1 and len(err) == 1
    return err[0].split('error: ', 1)[1]


def _check(capsys, fleet, expected, tmp_path, *extra):
    rows_exp, csvs_exp = expected
    summary = tmp_path / 'summary.csv'
    out_dir = tmp_path / 'out'
    code = cli.main(
        [
            'replay',
            str(fleet),
            '--summary',
            str(summary),
            '--out-dir',
            str(out_dir),
            '--no-progress',
            *extra,
        ]
    )
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    assert code == 1, err  # one bag failed
    rows = list(csv.DictReader(open(summary)))
    assert list(rows[0]) == SUMMARY_HEADER
    assert len(rows) == N_GOOD + 1
    by_bag = {r['bag']: r for r in rows}
    broken = by_bag.pop(str(fleet / 'broken.mcap'))
    assert broken['status'] == 'error'
    assert broken['message'] == _broken_reason(capsys, fleet)
    assert by_bag == rows_exp
    assert [r['bag'] for r in rows] == [b.path for b in find_bags([str(fleet)])]
    names = sorted(p.name for p in out_dir.glob('*.csv') if p.name != 'summary.csv')
    assert names == sorted(f'{n}.csv' for n in csvs_exp)
    for name, text in csvs_exp.items():
        assert (out_dir / f'{name}.csv').read_text() == text, name
    assert f'{N_GOOD + 1} bags' in err and f'{N_GOOD} ok, 1 failed' in err
    return summary.read_text()


def test_find_bags(fleet):
    bags = find_bags([str(fleet)])
    assert len(bags) == N_GOOD + 1
    paths = [b.path for b in bags]
    assert str(fleet / 'site_b' / 'run09') in paths
    assert str(fleet / 'loose02.mcap') in paths and str(fleet / 'broken.mcap') in paths
    assert not any('notes' in p or p.endswith('_0.mcap') for p in paths)
    assert len({b.name for b in bags}) == len(bags)
    assert 'site_b__run09' in {b.name for b in bags}


def test_rows_are_single_bag_results(expected):
    rows, _ = expected
    assert len(rows) == N_GOOD
    tampered = [r for r in rows.values() if int(r['bad_samples'])]
    assert tampered and all('nan=' in r['message'] for r in tampered)
    for path, r in rows.items():
        assert r['status'] == 'ok'
        res = replay(path)
        q = res.quaternion[-1]
        assert float(r['qw']) == q[0] and int(r['samples']) == res.n_samples
        angle = np.degrees(2 * np.arccos(min(1.0, abs(q[0]))))
        assert abs(float(r['final_rotation_deg']) - angle) < 1e-6
        assert float(r['max_gap_s']) >= 0.002 - 1e-12  # a NaN sample dropped: a 4 ms gap
        assert float(r['max_omega']) == np.linalg.norm(res.omega, axis=1).max()


def test_jobs_1_2_and_dask_agree(capsys, fleet, expected, tmp_path):
    one = _check(capsys, fleet, expected, tmp_path / 'j1', '--jobs', '1')
    two = _check(capsys, fleet, expected, tmp_path / 'j2', '--jobs', '2')
    assert one == two
    from distributed import LocalCluster  # noqa: PLC0415 - optional heavy dependency

    with LocalCluster(
        host='127.0.0.1',
        n_workers=2,
        processes=True,
        threads_per_worker=1,
        dashboard_address=None,
    ) as cluster:
        dask = _check(
            capsys, fleet, expected, tmp_path / 'dask', '--dask', cluster.scheduler_address
        )
    assert dask == one


def test_summary_to_stdout_and_all_ok(capsys, fleet, tmp_path):
    good = [str(fleet / 'run00'), str(fleet / 'loose02.mcap')]
    code = cli.main(['replay', *good, '--jobs', '1', '--no-progress'])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    rows = list(csv.DictReader(cap.out.splitlines()))
    assert [r['bag'] for r in rows] == good and {r['status'] for r in rows} == {'ok'}


def test_fleet_bad_options(capsys, fleet, tmp_path):
    import dask  # noqa: PLC0415 - optional heavy dependency

    for args, want in (
        ([str(fleet), '--csv', str(tmp_path / 'x.csv')], 'use --out-dir'),
        ([str(fleet), '--jobs', '0'], '--jobs must be at least 1'),
        ([str(tmp_path), '--jobs', '1'], 'no bags in'),
        ([str(fleet), '--dask', 'tcp://127.0.0.1:9'], 'cannot reach the Dask scheduler'),
    ):
        with dask.config.set({'distributed.comm.timeouts.connect': '2s'}):
            code = cli.main(['replay', *args, '--no-progress'])
        err = _lines(capsys.readouterr().err)
        assert code == 1 and len(err) == 1 and want in err[0], err


def _half(k, m):
    """The second robot: the same joints at half the amplitude about the neutral pose."""
    m.position = [0.5 * p for p in m.position]
    m.velocity = [0.5 * v for v in m.velocity]
    return m


def _two_robot_bag(path, robots):
    """One bag holding the bags ``robots`` ({namespace: one-robot bag}) under /<namespace>."""
    with BagWriter(path) as w:
        for ns, src in robots.items():
            with open_bag(src) as r:
                for name, t in r.topics.items():
                    w.add_topic(f'/{ns}{name}', t.type)
                    for rec in r.messages(name):
                        w.write(f'/{ns}{name}', rec.data, rec.log_time)
    return path


def test_two_robot_bag_replays_each_robot_and_gives_a_row_each(tmp_path):
    """A bag of /r1/* and /r2/* (the same URDF twice): ``namespace`` replays each robot as its
    own one-robot bag does; a fleet replay gives one row per robot; without a namespace the
    replay names both."""
    single = {
        'r1': make_bag(tmp_path / 'one_r1', n=200),
        'r2': make_bag(tmp_path / 'one_r2', n=150, tamper=_half),
    }
    both = _two_robot_bag(tmp_path / 'both', single)
    rows = {}
    for ns, src in single.items():
        alone = replay(src)
        picked = replay(both, ReplayOptions(namespace=ns))
        assert picked.joint_states_topic == f'/{ns}/joint_states'
        np.testing.assert_array_equal(picked.stamp_ns, alone.stamp_ns)
        np.testing.assert_array_equal(picked.quaternion, alone.quaternion)
        rows[ns] = summary_row(str(both), alone)
    # the two robots differ: picking the wrong one would show
    assert rows['r1']['final_rotation_deg'] != rows['r2']['final_rotation_deg']
    with pytest.raises(BadInputError, match=r'2 robots \(/r1, /r2\).*--namespace'):
        replay(both)
    with pytest.raises(BadInputError, match='under /r3'):
        replay(both, ReplayOptions(namespace='r3'))
    bags = split_robots(find_bags([str(both)]))
    assert [(b.namespace, b.name) for b in bags] == [('/r1', 'both__r1'), ('/r2', 'both__r2')]
    got = run_serial(bags, ReplayOptions()).rows
    for row, ns in zip(got, ('r1', 'r2')):
        want = dict(rows[ns], namespace=f'/{ns}')
        assert row == want
