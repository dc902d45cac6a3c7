"""IMU fusion (gauge_ros.estimation.fusion) against MuJoCo: a spinning falling cat, noisy IMU.

The robot spins (L != 0) while its shape oscillates, so I^S changes and the gyro bias can be
told from L (docs/estimation.md, observability).  Truth: MuJoCo's base attitude.  The gyro is
MuJoCo's body rate rotated into a tilted IMU frame, plus white noise 0.002 rad/s per sample at
500 Hz and a bias of 0.003 rad/s per axis.  Compared: pure gyro integration, the single-sample
latch (L from the first IMU sample, then the gauge prediction, eq. (31)) and the fused filter.
"""

import numpy as np
import pytest
from helpers.attitude_errors import errors_deg, gyro_integration
from helpers.spinning_cat import spinning_cat_run

from gauge_ros.errors import BadInputError, ModelError
from gauge_ros.estimation.fusion import GyroFusion, imu_rotation
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import AttitudeIntegrator
from gauge_ros.model import FreeFloatingModel

RATE = 500.0
SIGMA = 0.002  # rad/s per sample
BIAS = np.array([0.003, -0.003, 0.003])


@pytest.fixture(scope='module')
def spinning_run():
    m, _sim, rec = spinning_cat_run(10.0, 201, RATE)
    N = len(rec.t)
    Om = np.empty((N, 3))
    I = np.empty((N, 3, 3))
    for k in range(N):
        g = m.gauge_terms(rec.q[k], rec.qdot[k])
        Om[k], I[k] = g.Omega, g.locked_inertia
    rng = np.random.default_rng(1)
    R_ri = so3.exp([0.3, -0.5, 0.8])  # IMU frame -> reference frame
    z = rec.base_angular_velocity @ R_ri + BIAS + SIGMA * rng.standard_normal((N, 3))
    return rec, Om, I, z, R_ri


def test_fused_beats_gyro_and_latch(spinning_run):
    rec, Om, I, z, R_ri = spinning_run
    Rtrue = rec.rotations()
    R0, N = Rtrue[0], len(rec.t)
    w = z @ R_ri.T  # body rate in the reference frame
    Rg = gyro_integration(rec.t, w, R0)
    latch = AttitudeIntegrator(R0)
    latch.set_angular_momentum_from_body_rate(w[0], I[0], Om[0])
    Rl = np.array([latch.push(rec.t[k], Om[k], I[k]) for k in range(N)])
    fu = GyroFusion(SIGMA / np.sqrt(RATE), 1e-5, imu_rate=RATE, imu_rotation=R_ri, R0=R0)
    Rf = np.array([fu.step(rec.t[k], Om[k], I[k], z[k]) for k in range(N)])
    gyro, lat, fused = (errors_deg(R, Rtrue) for R in (Rg, Rl, Rf))
    print(
        '\nattitude error [deg] rms / final / max over 10 s:'
        f'\n  gyro integration {gyro[0]:.4f} / {gyro[1]:.4f} / {gyro[2]:.4f}'
        f'\n  single-sample latch {lat[0]:.4f} / {lat[1]:.4f} / {lat[2]:.4f}'
        f'\n  fused {fused[0]:.4f} / {fused[1]:.4f} / {fused[2]:.4f}'
    )
    for i in (0, 1):  # rms and final error
        assert fused[i] <= gyro[i] / 5
        assert fused[i] <= lat[i] / 5
    L_true = rec.angular_momentum[0]
    assert np.linalg.norm(fu.angular_momentum - L_true) < 0.01 * np.linalg.norm(L_true)
    assert np.allclose(fu.bias, BIAS, atol=5e-4)
    # the covariance is honest: errors within 4 sigma
    sd_b = np.sqrt(np.diag(fu.bias_covariance))
    assert np.all(np.abs(fu.bias - BIAS) < 4 * sd_b)
    sd_L = np.sqrt(np.diag(fu.angular_momentum_covariance))
    assert np.all(np.abs(fu.angular_momentum - L_true) < 4 * sd_L)
    assert fu.omega_covariance.shape == (3, 3)
    assert np.all(np.linalg.eigvalsh(fu.covariance) > 0)
    pose, twist = fu.odometry_covariance()
    assert np.allclose(pose[3:, 3:], fu.R @ fu.attitude_covariance @ fu.R.T)
    assert np.allclose(twist, twist.T) and np.all(np.linalg.eigvalsh(twist[3:, 3:]) >= 0)


def test_outliers_rejected(spinning_run):
    """Gross gyro spikes (1 rad/s on 10 samples) are rejected by the innovation gate."""
    rec, Om, I, z, R_ri = spinning_run
    Rtrue = rec.rotations()
    bad = np.arange(200, 4200, 400)
    zb = z.copy()
    zb[bad] += 1.0
    errs = {}
    for gate in (None, 30.0):
        fu = GyroFusion(
            SIGMA / np.sqrt(RATE),
            1e-5,
            imu_rate=RATE,
            imu_rotation=R_ri,
            R0=Rtrue[0],
            outlier_nis=gate,
        )
        R = np.array([fu.step(rec.t[k], Om[k], I[k], zb[k]) for k in range(len(rec.t))])
        errs[gate] = errors_deg(R, Rtrue)[0]
        if gate is not None:
            assert fu.rejected == bad.size
    print(f'\nrms error with 10 spikes: ungated {errs[None]:.3f} deg, gated {errs[30.0]:.3f} deg')
    assert errs[30.0] < 0.1 < errs[None]


def test_bad_input_and_order():
    fu = GyroFusion(1e-4, 1e-5, imu_rate=500.0)
    with pytest.raises(BadInputError):
        fu.gyro(0.0, [0, 0, 1])  # no gauge sample yet
    fu.gauge(0.0, np.zeros(3), np.eye(3))
    with pytest.raises(BadInputError):
        fu.gauge(-1.0, np.zeros(3), np.eye(3))
    fu.gyro(-0.005, [0, 0, 1])  # 5 ms late (streams interleave): used at the filter time
    assert fu.late == 1 and fu.t == 0.0 and fu.initialized
    with pytest.raises(BadInputError):
        fu.gyro(0.1, [np.nan, 0, 0])
    with pytest.raises(BadInputError):
        GyroFusion(-1.0, 1e-5, imu_rate=500.0)
    with pytest.raises(BadInputError):
        GyroFusion(1e-4, 1e-5, imu_rate=500.0, imu_rotation=2 * np.eye(3))


URDF_IMU = """<robot name="imu_bot">
  <link name="base"><inertial><mass value="2"/><inertia ixx="0.1" iyy="0.2" izz="0.3"
    ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="mount"/>
  <link name="imu_link"/>
  <link name="arm"><inertial><origin xyz="0.2 0 0"/><mass value="1"/><inertia ixx="0.01"
    iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="m" type="fixed"><parent link="base"/><child link="mount"/>
    <origin xyz="0.1 0 0" rpy="0.1 0.2 0.3"/></joint>
  <joint name="i" type="fixed"><parent link="mount"/><child link="imu_link"/>
    <origin xyz="0 0.1 0" rpy="0 0 0.5"/></joint>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
</robot>"""


def _rpy(r, p, y):
    return so3.exp([0, 0, y]) @ so3.exp([0, p, 0]) @ so3.exp([r, 0, 0])


def test_imu_rotation_from_fixed_chain():
    m = FreeFloatingModel.from_urdf_string(URDF_IMU)
    R = imu_rotation(m, 'imu_link')
    assert np.allclose(R, _rpy(0.1, 0.2, 0.3) @ _rpy(0, 0, 0.5), atol=1e-12)
    with pytest.raises(ModelError, match='not rigidly attached'):
        imu_rotation(m, 'arm')
    with pytest.raises(ModelError, match='not a link'):
        imu_rotation(m, 'nope')


def _synthetic(inertia_of_t, L, T=20.0, rate=200.0, sub=4):
    """Truth R(t) of omega = I(t)^-1 R^T L (Omega = 0), fine midpoint steps."""
    n = int(T * rate)
    h = 1.0 / rate / sub
    R = np.eye(3)
    Rs, ws = [], []
    for k in range(n + 1):
        t = k / rate
        w = np.linalg.solve(inertia_of_t(t), R.T @ L)
        Rs.append(R.copy())
        ws.append(w)
        for j in range(sub):
            tm = t + (j + 0.5) * h
            Rm = R @ so3.exp(0.5 * h * np.linalg.solve(inertia_of_t(tm - 0.5 * h), R.T @ L))
            R = R @ so3.exp(h * np.linalg.solve(inertia_of_t(tm), Rm.T @ L))
    return np.arange(n + 1) / rate, np.array(Rs), np.array(ws)


@pytest.mark.parametrize('shape_motion', [False, True])
def test_bias_along_L_needs_shape_motion(shape_motion):
    """Steady spin about a principal axis with a frozen shape: the bias component along the
    spin axis cannot be told from |L| (its std stays near the prior).  A shape that changes
    I^S separates them (docs/estimation.md, observability)."""

    def inertia(t):
        return np.diag([1.0, 2.0, 3.0 + (0.8 * np.sin(1.3 * t) if shape_motion else 0.0)])

    L = np.array([0.0, 0.0, 3.0])  # spin 1 rad/s about the principal z axis
    t, _, w = _synthetic(inertia, L)
    rng = np.random.default_rng(0)
    bias = np.array([0.003, -0.003, 0.003])
    z = w + bias + 0.002 * rng.standard_normal(w.shape)
    fu = GyroFusion(0.002 / np.sqrt(200.0), 1e-6, imu_rate=200.0, bias_std=0.01)
    for k in range(t.size):
        fu.step(t[k], np.zeros(3), inertia(t[k]), z[k])
    sd_bz = float(np.sqrt(fu.bias_covariance[2, 2]))
    print(
        f'\nshape motion {shape_motion}: bias std along L {sd_bz:.2e} rad/s, err '
        f'{fu.bias[2] - bias[2]:+.2e}'
    )
    if shape_motion:
        assert sd_bz < 5e-4 and abs(fu.bias[2] - bias[2]) < 4 * sd_bz
    else:
        assert sd_bz > 3e-3  # stays near the 0.01 rad/s prior
