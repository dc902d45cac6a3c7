"""Offline replay against independent physics: a MuJoCo run (FreeFloatingSim, zero gravity,
RK4) written into a bag with our writer -- robot_description, measured joint_states, IMU and
sim/ground_truth -- then ``gauge-ros replay``; the predicted attitude must match MuJoCo's base
attitude to <= 1e-3 degrees (velocities measured or positions only; L = 0 or set by the IMU)."""

import csv
import io

import numpy as np
import pytest
from helpers.sim_bags import cat_circle_sim
from helpers.sim_truth import relative_truth_quat, write_sim_bag
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from gauge_ros import cli
from gauge_ros import replay as rp
from gauge_ros.commands._progress import Progress
from gauge_ros.io import BagReader
from gauge_ros.model import FreeFloatingModel
from gauge_ros.replay import ReplayOptions
from gauge_ros.replay.integration import spline_midpoints

TOL_DEG = 1e-3
CONNECTION_TOL_DEG = 1e-6
_cache = {}


def _sim(omega0):
    key = omega0 is not None
    if key not in _cache:
        spin = None if omega0 is None else np.asarray(omega0)
        xml, sim, rec = cat_circle_sim(500.0, spin, loops=2, tail_s=0.2)
        _cache[key] = (xml, sim.root_link, rec)
    return _cache[key]


def sim_bag(path, omega0=None, velocities=True, imu=False, ground_truth=True):
    """Bag of a MuJoCo run; returns the SimRecord (the independent reference)."""
    xml, root, rec = _sim(omega0)
    write_sim_bag(
        path,
        rec,
        xml=xml,
        root=root,
        velocities=velocities,
        ground_truth=ground_truth,
        gyro=rec.base_angular_velocity if imu else None,
    )
    return rec


def _check(csv_path, rec):
    rows = list(csv.reader(open(csv_path)))
    assert rows[0][:11] == rp.CSV_HEADER
    data = np.array([[float(x) for x in r] for r in rows[1:]])
    assert np.isfinite(data).all()
    assert data.shape[0] == len(rec.t)
    assert np.all(np.diff(data[:, 0]) > 0)
    np.testing.assert_allclose(data[:, 0] - data[0, 0], rec.t - rec.t[0], atol=2e-6)
    err = rp.quaternion_angle_deg(data[:, 1:5], relative_truth_quat(rec))
    turned = rp.quaternion_angle_deg(relative_truth_quat(rec)[-1:], np.array([[1.0, 0, 0, 0]]))[0]
    return data, float(err.max()), float(turned)


@pytest.mark.parametrize('velocities', [True, False], ids=['measured', 'positions_only'])
def test_zero_momentum_matches_mujoco(tmp_path, velocities, capsys):
    bag = tmp_path / 'sim'
    rec = sim_bag(bag, velocities=velocities)
    out = tmp_path / 'a.csv'
    assert cli.main(['replay', str(bag), '--csv', str(out), '--imu-topic', '']) == 0
    data, err, turned = _check(out, rec)
    print(f'positions+velocities={velocities}: turned {turned:.2f} deg, max error {err:.2e} deg')
    assert turned > 20.0  # the check has teeth
    assert err <= TOL_DEG
    # Omega and omega columns: omega = -Omega at L = 0, and omega matches MuJoCo's body rate
    np.testing.assert_allclose(data[:, 8:11], -data[:, 5:8], atol=1e-12)
    np.testing.assert_allclose(data[:, 8:11], rec.base_angular_velocity, atol=2e-3)
    # ground truth columns from sim/ground_truth agree with the independent reference
    assert rec is not None and data.shape[1] == 16
    assert data[:, 15].max() <= TOL_DEG
    err_line = capsys.readouterr().err
    assert 'max error vs /sim/ground_truth' in err_line


def test_imu_sets_angular_momentum_and_matches_mujoco(tmp_path):
    bag = tmp_path / 'sim_imu'
    rec = sim_bag(bag, omega0=[0.05, -0.1, 0.2], imu=True)
    out = tmp_path / 'b.csv'
    result = rp.replay(
        bag, ReplayOptions(imu='latch'), progress=False
    )  # L from the first IMU sample
    assert result.imu_topic == '/imu' and np.linalg.norm(result.angular_momentum) > 1e-3
    rp.write_csv(result, out)
    data, err, turned = _check(out, rec)
    print(f'with L from the IMU: turned {turned:.2f} deg, max error {err:.2e} deg')
    assert turned > 20.0 and err <= TOL_DEG
    # with L != 0 the predicted body rate is the measured one (IMU) at every sample
    np.testing.assert_allclose(data[:, 8:11], rec.base_angular_velocity, atol=2e-3)
    # ignoring the IMU (L = 0) is visibly wrong: the IMU really matters here
    wrong = rp.replay(bag, ReplayOptions(imu_topic=''), progress=False)
    assert rp.quaternion_angle_deg(wrong.quaternion, relative_truth_quat(rec)).max() > 1.0


def test_out_bag_and_plot(tmp_path):
    bag = tmp_path / 'sim'
    sim_bag(bag)
    out, png = tmp_path / 'replayed', tmp_path / 'plot.png'
    assert cli.main(['replay', str(bag), '--out', str(out), '--plot', str(png)]) == 0
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    with BagReader(bag) as a, BagReader(out) as b:
        for name, t in a.topics.items():
            assert b.topics[name].message_count == t.message_count
        n = a.topics['/joint_states'].message_count
        for name in ('/replay/gauge/attitude', '/replay/gauge/omega', '/replay/gauge_state'):
            assert b.topics[name].message_count == n
        times = [r.log_time for r in b.messages()]
        assert times == sorted(times)
    # an independent reader decodes the recomputed topics
    ts = get_typestore(Stores.ROS2_KILTED)
    res = rp.replay(bag, progress=False)
    with Reader(out) as r:
        for c in r.connections:
            if c.msgtype not in ts.types:
                ts.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        att = [
            ts.deserialize_cdr(raw, c.msgtype)
            for c, _, raw in r.messages()
            if c.topic == '/replay/gauge/attitude'
        ]
        st = [
            ts.deserialize_cdr(raw, c.msgtype)
            for c, _, raw in r.messages()
            if c.topic == '/replay/gauge_state'
        ]
    q = np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z] for m in att])
    np.testing.assert_allclose(q, res.quaternion, atol=1e-15)
    assert st[-1].attitude.w == pytest.approx(res.quaternion[-1, 0])
    assert st[10].omega_gauge.z == pytest.approx(res.Omega[10, 2])


def test_progress_bar_on_a_terminal():
    buf = io.StringIO()
    bar = Progress('replay', stream=buf, enabled=True)
    for k in range(0, 200, 10):
        bar(k, 200)
    bar.close()
    text = buf.getvalue()
    assert '\r' in text and '100%' in text and text.endswith('\n')
    assert text.count('\n') == 1
    silent = io.StringIO()
    Progress('x', stream=silent)(5, 10)  # not a TTY: nothing
    assert silent.getvalue() == ''
    # a pass that reaches its total ends its line; close() then adds nothing, and a second
    # pass (fewer samples after dropping singular ones) starts a new line
    two = io.StringIO()
    bar = Progress('p', stream=two, enabled=True)
    bar(0, 9)
    bar(9, 9)
    bar(0, 7)
    bar(7, 7)
    bar.close()
    assert two.getvalue().count('\n') == 2 and two.getvalue().count('100%') == 2
    quiet = io.StringIO()
    Progress('q', stream=quiet, enabled=True).close()  # nothing drawn: nothing to finish
    assert quiet.getvalue() == ''


@pytest.mark.parametrize('midpoints', ['exact', 'spline'])
def test_pipeline_reports_progress_and_prints_nothing(tmp_path, capsys, midpoints):
    """replay() calls progress(done, total) with done rising to total = 2N - 1 (samples and
    mid-steps; N with --midpoints spline, the default) and writes nothing itself; the CLI's
    bar is off when stderr is not a TTY."""
    bag = tmp_path / 'sim'
    sim_bag(bag)
    calls = []
    res = rp.replay(
        bag,
        ReplayOptions(midpoints=midpoints),
        progress=lambda done, total: calls.append((done, total)),
    )
    assert capsys.readouterr() == ('', '')
    total = 2 * res.n_samples - 1 if midpoints == 'exact' else res.n_samples
    assert calls and all(t == total for _, t in calls)
    done = [d for d, _ in calls]
    assert done == sorted(done) and done[0] == 0 and done[-1] == total
    assert rp.replay(bag, progress=None).n_samples == res.n_samples
    assert capsys.readouterr() == ('', '')


def test_batch_fast_path_equals_gauge_terms():
    """The replay's batch ccrba loop gives what FreeFloatingModel.gauge_terms gives (G1, 29
    joints), and steps aside for a reference link other than the root."""
    model = FreeFloatingModel.from_robot('g1')
    rng = np.random.default_rng(2)
    lo = np.where(np.isfinite(model.lower), model.lower, -1.0)
    hi = np.where(np.isfinite(model.upper), model.upper, 1.0)
    q = rng.uniform(lo, hi, size=(40, model.n))
    qd = rng.normal(size=(40, model.n))
    fast = rp.pinocchio_series(model, q, qd)
    assert fast is not None
    Om, I, ok = fast
    assert ok.all()
    for k in range(40):
        g = model.gauge_terms(q[k], qd[k])
        np.testing.assert_allclose(Om[k], g.Omega, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(I[k], g.locked_inertia, rtol=1e-12, atol=1e-14)
    other = model.with_reference_frame('torso_link')
    assert rp.pinocchio_series(other, q, qd) is None
    Om2, I2, ok2 = rp.gauge_series(other, q[:3], qd[:3])
    np.testing.assert_allclose(Om2[1], other.gauge_terms(q[1], qd[1]).Omega, rtol=1e-12)


def test_other_reference_link_with_imu(tmp_path, capsys):
    """--reference-frame rear: the IMU (on the root link 'front') is rotated into the rear
    link's axes; the ground truth (root pose from MuJoCo composed with the link placement)
    still matches to <= 1e-3 deg, and a bad link name is a one-line error."""
    bag = tmp_path / 'sim_imu'
    sim_bag(bag, omega0=[0.05, -0.1, 0.2], imu=True)
    res = rp.replay(bag, ReplayOptions(reference_frame='rear'), progress=False)
    assert res.reference_frame == 'rear' and res.error_deg.max() <= TOL_DEG
    front = rp.replay(bag, progress=False)
    assert (
        rp.quaternion_angle_deg(res.quaternion, front.quaternion).max() > 1.0
    )  # a different frame
    assert (
        cli.main(
            ['replay', str(bag), '--reference-frame', 'tail', '--csv', str(tmp_path / 'x.csv')]
        )
        == 1
    )
    err = capsys.readouterr().err
    assert "reference frame 'tail' is not a link" in err and 'Traceback' not in err


SPLINE_TOL_DEG = 1e-4


@pytest.mark.parametrize(
    'setting',
    [
        dict(velocities=True),
        dict(velocities=False),
        dict(omega0=[0.05, -0.1, 0.2], imu=True),
    ],
    ids=['measured', 'positions_only', 'imu_latch'],
)
def test_midpoint_rules_match_mujoco(tmp_path, setting):
    """The three whole-bag mid-step rules against MuJoCo at 500 Hz: ``connection`` (the
    default, bit for bit: the connection's cubic times the interpolated joint velocity) within
    1e-6 deg (here 4.7e-7; ``exact`` 1e-8 .. 4e-8), ``spline`` (Omega's cubic) within 1e-4 deg
    (here 3e-7 .. 6e-6); the sample values are the same in all three.  G1 and rough joint data:
    test_replay_midpoints.py."""
    bag = tmp_path / 'sim'
    rec = sim_bag(bag, **setting)
    imu = 'latch' if setting.get('imu') else None
    runs = {
        m: rp.replay(bag, ReplayOptions(imu=imu, midpoints=m), progress=False)
        for m in ('exact', 'connection', 'spline')
    }
    default = rp.replay(bag, ReplayOptions(imu=imu), progress=False)
    np.testing.assert_array_equal(default.quaternion, runs['connection'].quaternion)
    ref = relative_truth_quat(rec)
    err = {m: rp.quaternion_angle_deg(r.quaternion, ref).max() for m, r in runs.items()}
    print('\nmax error vs MuJoCo: ' + ', '.join(f'{m} {e:.2e} deg' for m, e in err.items()))
    assert err['exact'] <= TOL_DEG and err['spline'] <= SPLINE_TOL_DEG
    assert err['connection'] <= CONNECTION_TOL_DEG
    for m in ('connection', 'spline'):
        np.testing.assert_array_equal(runs[m].Omega, runs['exact'].Omega)  # samples: exact
        assert not np.array_equal(runs[m].quaternion, runs['exact'].quaternion)  # it ran


def test_spline_midpoints_cli(tmp_path, capsys):
    bag = tmp_path / 'sim'
    rec = sim_bag(bag)
    out = tmp_path / 's.csv'
    assert cli.main(['replay', str(bag), '--midpoints', 'spline', '--csv', str(out)]) == 0
    _data, err, _turned = _check(out, rec)
    assert err <= SPLINE_TOL_DEG
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        cli.main(['replay', str(bag), '--midpoints', 'cubic', '--csv', str(out)])
    assert exc.value.code == 2
    assert "invalid choice: 'cubic'" in capsys.readouterr().err


def test_spline_midpoints_reproduce_cubics():
    """The mid-step interpolant is exact for cubics in time (any steps), and 4th order."""
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 40))
    c = rng.standard_normal((4, 12))

    def f(x):
        return c[0] + c[1] * x[:, None] + c[2] * x[:, None] ** 2 + c[3] * x[:, None] ** 3

    tm = 0.5 * (t[1:] + t[:-1])
    Y, Ym = f(t), f(tm)
    Om, I = spline_midpoints(t, Y[:, :3], Y[:, 3:].reshape(-1, 3, 3))
    np.testing.assert_allclose(Om, Ym[:, :3], atol=1e-12)
    np.testing.assert_allclose(I.reshape(-1, 9), Ym[:, 3:], atol=1e-12)
    errs = []
    for h in (1e-2, 5e-3):  # sin: error ~ h^4 -> halving h divides it by ~16
        t = np.arange(0, 1, h)
        Om, _I = spline_midpoints(t, np.sin(t)[:, None] * np.ones(3), np.ones((t.size, 3, 3)))
        errs.append(np.abs(Om[:, 0] - np.sin(0.5 * (t[1:] + t[:-1]))).max())
    assert 12 < errs[0] / errs[1] < 20
