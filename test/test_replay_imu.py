"""``gauge-ros replay --imu fuse|latch|off`` against MuJoCo: a spinning falling cat (L != 0)
whose shape oscillates, recorded at 500 Hz into a bag with our writer (robot_description,
measured joint_states, sim/ground_truth and a noisy, biased gyro: MuJoCo's body rate + white
noise 0.002 rad/s per sample + a bias of 0.003 rad/s per axis).  The truth is MuJoCo's base
attitude.  ``fuse`` (the default with an IMU topic; gauge_ros.estimation.fusion.GyroFusion)
must beat ``latch`` (L from the first, noisy and biased, gyro sample; paper eq. (31)) by the
truth and find the bias; ``latch`` and ``off`` give the numbers of the replay before --imu
existed (the latch computed here from the same pieces, off = ``--imu-topic ''``)."""

import csv

import numpy as np
import pytest
from helpers.sim_truth import relative_truth_quat, write_sim_bag
from helpers.spinning_cat import spinning_cat_run

from gauge_ros import cli
from gauge_ros import replay as rp
from gauge_ros.io import BagReader
from gauge_ros.replay import ReplayOptions
from gauge_ros.replay.imu import imu_angular_momentum
from gauge_ros.replay.pipeline import sample_gauge

RATE = 500.0
SIGMA = 0.002  # rad/s per sample
BIAS = np.array([0.003, -0.003, 0.003])
_cache = {}


def _run():
    if 'run' not in _cache:
        m, sim, rec = spinning_cat_run(8.0, 161, RATE)
        rng = np.random.default_rng(7)
        z = rec.base_angular_velocity + BIAS + SIGMA * rng.standard_normal((len(rec.t), 3))
        _cache['run'] = (m.urdf_xml, sim.root_link, rec, z)
    return _cache['run']


def imu_bag(path):
    """The bag of the run; returns (SimRecord, gyro samples)."""
    xml, root, rec, z = _run()
    write_sim_bag(path, rec, xml=xml, root=root, gyro=z)
    return rec, z


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('imu') / 'spin'
    rec, z = imu_bag(path)
    return path, rec, z


def _errors(result, rec):
    e = rp.quaternion_angle_deg(result.quaternion, relative_truth_quat(rec))
    return float(np.sqrt(np.mean(e**2))), float(e[-1])


def test_fuse_beats_latch_by_the_truth(bag):
    path, rec, _z = bag
    fused = rp.replay(path, progress=False)  # the default with an IMU topic
    latch = rp.replay(path, ReplayOptions(imu='latch'), progress=False)
    assert fused.imu_mode == 'fuse' and latch.imu_mode == 'latch'
    f, lat = _errors(fused, rec), _errors(latch, rec)
    turned = rp.quaternion_angle_deg(relative_truth_quat(rec)[-1:], np.array([[1.0, 0, 0, 0]]))[0]
    print(
        f'\nturned {turned:.1f} deg; attitude error rms / final [deg]: '
        f'latch {lat[0]:.4f} / {lat[1]:.4f}, fuse {f[0]:.4f} / {f[1]:.4f}; '
        f'bias {fused.fusion.bias[-1]}, |L| {np.linalg.norm(fused.angular_momentum):.5f} '
        f'(true {np.linalg.norm(rec.angular_momentum[0]):.5f})'
    )
    assert turned > 90.0  # the check has teeth
    for i in (0, 1):
        assert f[i] <= lat[i] / 5
    # the recorded ground truth gives the same verdict as the independent reference
    assert fused.error_deg[-1] == pytest.approx(f[1], abs=1e-6)
    assert np.allclose(fused.fusion.bias[-1], BIAS, atol=5e-4)
    L_true = rec.angular_momentum[0]
    assert np.linalg.norm(fused.angular_momentum - L_true) < 0.01 * np.linalg.norm(L_true)
    fu = fused.fusion
    assert fu.method == 'smoother' and not fu.model_error
    assert fu.updates == len(rec.t) and fu.rejected == 0 and fu.dropped == 0


def test_latch_and_off_give_the_previous_numbers(bag):
    """latch: L from the first IMU sample (imu_angular_momentum), then the RKMK4 gauge
    attitude -- computed here from those pieces, as the replay did before --imu; off: the
    replay without the IMU topic."""
    path, _rec, _z = bag
    latch = rp.replay(path, ReplayOptions(imu='latch'), progress=False)
    with BagReader(path) as reader:
        model, _ = rp.load_model(reader)
        s = rp.joint_samples(reader, '/joint_states', model)
        gauge, s = sample_gauge(model, s)
        L = imu_angular_momentum(reader, '/imu', model, s.stamp_ns, s.q, gauge, [])
    R = gauge.attitude(L)
    np.testing.assert_array_equal(latch.angular_momentum, L)
    np.testing.assert_array_equal(latch.R, R)
    np.testing.assert_array_equal(latch.omega, gauge.body_rate(R, L))
    assert latch.fusion is None
    off = rp.replay(path, ReplayOptions(imu='off'), progress=False)
    none = rp.replay(path, ReplayOptions(imu_topic=''), progress=False)
    assert off.imu_mode == none.imu_mode == 'off' and off.imu_topic == ''
    np.testing.assert_array_equal(off.quaternion, none.quaternion)
    np.testing.assert_array_equal(off.R, gauge.attitude(None))
    assert not np.any(off.angular_momentum)


def test_cli_fuse_columns_summary_and_fleet(bag, tmp_path, capsys):
    path, rec, _z = bag
    out = tmp_path / 'f.csv'
    assert cli.main(['replay', str(path), '--csv', str(out), '--no-progress']) == 0
    err = capsys.readouterr().err
    assert 'fused 4001 gyro samples (whole-bag fit of L and bias [' in err, err
    assert 'the URDF agrees with the gyro' in err, err
    rows = list(csv.reader(open(out)))
    assert rows[0][-6:] == ['bias_x', 'bias_y', 'bias_z', 'L_x', 'L_y', 'L_z']
    last = np.array([float(x) for x in rows[-1]])
    assert np.allclose(last[-6:-3], BIAS, atol=5e-4)
    # latch from the CLI: no fusion columns, the summary as before --imu
    assert cli.main(['replay', str(path), '--imu', 'latch', '--csv', str(out)]) == 0
    err = capsys.readouterr().err
    assert 'fused' not in err and '|L| ' in err
    assert len(next(csv.reader(open(out)))) == 16
    # options reach the filter: a negative noise density is a one-line error
    assert cli.main(['replay', str(path), '--gyro-noise-density', '-1', '--csv', str(out)]) == 1
    err = capsys.readouterr().err
    assert 'gyro_noise_density must be a finite number >= 0' in err and 'Traceback' not in err
    assert cli.main(['replay', str(path), '--imu-link', 'nope', '--csv', str(out)]) == 1
    err = capsys.readouterr().err
    assert "IMU link 'nope' is not a link" in err and 'Traceback' not in err
    # the fleet row carries the fusion figures
    summary = tmp_path / 'summary.csv'
    assert cli.main(['replay', str(path), '--jobs', '1', '--summary', str(summary)]) == 0
    capsys.readouterr()
    (row,) = list(csv.DictReader(open(summary)))
    assert row['imu'] == 'fuse' and row['gyro_rejected'] == '0'
    assert float(row['L_norm']) == pytest.approx(np.linalg.norm(rec.angular_momentum[0]), rel=0.01)
    assert abs(float(row['bias_y']) - BIAS[1]) < 5e-4
    fleet_off = ['replay', str(path), '--jobs', '1', '--summary', str(summary), '--imu', 'off']
    assert cli.main(fleet_off) == 0
    capsys.readouterr()
    (row,) = list(csv.DictReader(open(summary)))
    assert row['imu'] == 'off' and row['L_norm'] == '0.0' and row['bias_x'] == ''


def test_fuse_without_an_imu_topic_is_an_error(bag, tmp_path, capsys):
    path, _rec, _z = bag
    out = str(tmp_path / 'o.csv')
    assert cli.main(['replay', str(path), '--imu', 'fuse', '--imu-topic', '', '--csv', out]) == 1
    err = capsys.readouterr().err
    assert '--imu fuse needs an IMU topic' in err and 'Traceback' not in err
