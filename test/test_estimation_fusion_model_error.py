"""IMU fusion (gauge_ros.estimation.fusion.GyroFusion) when the URDF is wrong, against MuJoCo.

MuJoCo simulates a payload that the URDF given to the filter does not have: 1 kg on the Panda
hand (the payload of test_estimation_calibration.py) and 0.4 kg on the Solo12 base at
(0.12, 0.06, 0.04) m (the payload of test_nodes_reorient_closed_loop.py).  Zero gravity; the robot
rests for 2 s (L = 0, known: the filter is given it), then its joints move for 4-5 s and it
ends at rest.  The gyro is MuJoCo's body rate plus white noise 0.002 rad/s per sample at 500 Hz
and a bias of 0.003 rad/s per axis.  Truth: MuJoCo's base attitude.

Compared, by the truth: gyro integration (raw, and bias-corrected with the mean gyro of the
rest), the single-sample latch (L from the first gyro sample, then the gauge prediction, eq.
(31)), the filter with one hypothesis (``shape_rate_noise=0``, the filter before the model-error
hypothesis: it absorbs the model error into L and the bias and then turns the attitude with the
wrong L, 20-40 deg, both with L known and with L from the first gyro sample) and the filter with
its defaults.  With the right URDF the defaults give the one-hypothesis filter, bit for bit,
once its URDF hypothesis has passed its test (a quarter of a second into the motion).
"""

import numpy as np
import pytest
from helpers.attitude_errors import errors_deg, gyro_integration

from gauge_ros.estimation.fusion import GyroFusion
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import AttitudeIntegrator
from gauge_ros.model import FreeFloatingModel
from gauge_ros.model.robots import resolve_robot
from gauge_ros.sim import FreeFloatingSim
from gauge_ros.trajectory import JointTrajectory

RATE = 500.0
SIGMA = 0.002  # rad/s per sample
BIAS = np.array([0.003, -0.003, 0.003])  # rad/s, IMU (root link) axes
REST = 2.0  # s at rest before the motion
HAND_PAYLOAD = """<link name="true_payload"><inertial><origin xyz="0.02 -0.01 0.08"
 rpy="0 0 0"/><mass value="1.0"/><inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003" iyz="0"
 izz="0.0015"/></inertial></link><joint name="true_payload_joint" type="fixed">
 <parent link="panda_hand"/><child link="true_payload"/><origin xyz="0 0 0"/></joint></robot>"""
CASES = {
    # robot: (true URDF edit, sim payload, joints moved, centre of the motion, duration)
    'panda': (HAND_PAYLOAD, None, 7, [0, 0, 0, -1.5, 0, 1.5, 0], 7.0),
    'solo12': (None, ('base_link', 0.4, (0.12, 0.06, 0.04)), 12, 0.0, 6.0),
}
_runs = {}


def _run(robot, payload=True):
    """(nominal model, SimRecord, gyro samples, Omega, I^S) of the robot with (or without) the
    payload the nominal URDF lacks."""
    key = (robot, payload)
    if key in _runs:
        return _runs[key]

    edit, sim_payload, n, centre, T = CASES[robot]
    nominal = open(resolve_robot(robot), encoding='utf-8').read()
    m = FreeFloatingModel.from_urdf_string(nominal)
    joints = m.joint_names[:n]
    rng = np.random.default_rng(1)
    tt = np.linspace(0, T, 141)
    f, ph = rng.uniform(0.3, 0.8, n), rng.uniform(0, 2 * np.pi, n)
    amp = rng.uniform(0.4, 0.8, n) if robot == 'panda' else rng.uniform(0.3, 0.6, n)
    s = np.clip(tt - REST, 0.0, None) / (T - REST)
    env = np.where(tt < REST, 0.0, np.sin(np.pi * s))[:, None]  # rest, move, rest
    q = centre + amp * env * np.sin(2 * np.pi * f * tt[:, None] + ph)
    qd = np.gradient(q, tt, axis=0)
    xml = nominal.replace('</robot>', edit) if payload and edit else nominal
    sim = FreeFloatingSim(
        xml,
        timestep=1e-3,
        initial_positions=dict(zip(joints, q[0])),
        payload=sim_payload if payload else None,
    )
    sim.set_trajectory(JointTrajectory(joints, tt, q, qd))
    rec = sim.record(T, RATE)
    z = rec.base_angular_velocity + BIAS + SIGMA * rng.standard_normal((len(rec.t), 3))
    N = len(rec.t)
    Om, I = np.empty((N, 3)), np.empty((N, 3, 3))
    for k in range(N):
        g = m.gauge_terms(rec.q[k], rec.qdot[k])
        Om[k], I[k] = g.Omega, g.locked_inertia
    _runs[key] = (m, rec, z, Om, I)
    return _runs[key]


# the robot is at rest at the start: L = 0, known (the closed loop tells the gauge node so)
AT_REST = dict(angular_momentum=np.zeros(3), momentum_std=1e-6, momentum_random_walk=1e-7)


def _fuse(rec, z, Om, I, **kw):
    fu = GyroFusion(SIGMA / np.sqrt(RATE), 1e-5, imu_rate=RATE, R0=rec.rotations()[0], **kw)
    R = np.array([fu.step(rec.t[k], Om[k], I[k], z[k]) for k in range(len(rec.t))])
    return fu, R


@pytest.mark.parametrize('robot', sorted(CASES))
def test_fused_no_worse_than_gyro_with_an_unknown_payload(robot):
    _, rec, z, Om, I = _run(robot)
    Rt = rec.rotations()
    rest = rec.t < REST
    b_rest = z[rest].mean(axis=0)  # at rest the body does not turn: the gyro reads its bias
    latch = AttitudeIntegrator(Rt[0])
    latch.set_angular_momentum_from_body_rate(z[0], I[0], Om[0])
    R_latch = np.array([latch.push(rec.t[k], Om[k], I[k]) for k in range(len(rec.t))])
    fu, R_fused = _fuse(rec, z, Om, I, **AT_REST)
    fu1, R_one = _fuse(rec, z, Om, I, shape_rate_noise=0.0, **AT_REST)
    _, R_one_first = _fuse(rec, z, Om, I, shape_rate_noise=0.0)
    _, R_fused_first = _fuse(rec, z, Om, I)
    e = {
        'gyro integration': errors_deg(gyro_integration(rec.t, z, Rt[0]), Rt),
        'gyro integration, bias from the rest': errors_deg(
            gyro_integration(rec.t, z - b_rest, Rt[0]), Rt
        ),
        'single-sample latch': errors_deg(R_latch, Rt),
        'one hypothesis (before), L known': errors_deg(R_one, Rt),
        'one hypothesis (before), L from the 1st gyro sample': errors_deg(R_one_first, Rt),
        'fused, L known': errors_deg(R_fused, Rt),
        'fused, L from the 1st gyro sample': errors_deg(R_fused_first, Rt),
    }
    turned = float(np.degrees(so3.angle_between(Rt, Rt[0])).max())
    print(f'\n{robot}, unknown payload, base turned up to {turned:.1f} deg; attitude error [deg]')
    print('  rms / final / max:')
    for name, (rms, fin, mx) in e.items():
        print(f'  {name:52s} {rms:8.4f} / {fin:8.4f} / {mx:8.4f}')
    print(f'  fused bias {np.round(fu.bias, 5).tolist()} (true {BIAS.tolist()})')
    fused, gyro_b = e['fused, L known'], e['gyro integration, bias from the rest']
    for i in (0, 1):  # rms and final
        assert fused[i] <= gyro_b[i]
        assert fused[i] <= e['gyro integration'][i] / 10
    for i in (0, 2):  # rms and max (the final error of the old filter can be lucky)
        assert fused[i] <= e['one hypothesis (before), L known'][i] / 10
        assert fused[i] <= e['single-sample latch'][i] / 10
    assert e['one hypothesis (before), L from the 1st gyro sample'][1] > 10.0  # the old failure
    assert fu.model_error and not fu1.model_error
    assert np.allclose(fu.bias, BIAS, atol=3e-4)
    # the covariance is honest about the attitude: the final error within 4 sigma
    sd = float(np.sqrt(np.trace(fu.attitude_covariance)))
    assert np.radians(fused[1]) < 4 * sd, (np.radians(fused[1]), sd)


def test_right_urdf_keeps_the_one_hypothesis_filter():
    """Without the payload the URDF hypothesis passes its test early in the motion and is
    reported from then on: the attitude is the one-hypothesis filter's, bit for bit.  The
    fallback is reported only from the first shape motion until that test is passed."""
    _, rec, z, Om, I = _run('panda', payload=False)
    Rt = rec.rotations()
    fu = GyroFusion(SIGMA / np.sqrt(RATE), 1e-5, imu_rate=RATE, R0=Rt[0], **AT_REST)
    R, off = np.empty_like(Rt), np.empty(len(rec.t), dtype=bool)
    for k in range(len(rec.t)):
        R[k] = fu.step(rec.t[k], Om[k], I[k], z[k])
        off[k] = fu.model_error
    _, R1 = _fuse(rec, z, Om, I, shape_rate_noise=0.0, **AT_REST)
    fallback = np.flatnonzero(off)
    assert fallback.size and fallback[-1] - fallback[0] + 1 == fallback.size  # one stretch
    t_on, t_off = rec.t[fallback[0]], rec.t[fallback[-1]]
    # the first shape motion: the sampled joints leave the rest pose (MuJoCo's joint rates at
    # rest are round-off, 1e-16 rad/s, and are not a motion)
    t_move = rec.t[np.argmax(np.abs(rec.q - rec.q[0]).max(axis=1) > 1e-9)]
    print(
        f'\npanda, right URDF: the fallback reported {t_on:.3f}-{t_off:.3f} s (shape motion '
        f'from {t_move:.3f} s); rms error fused {errors_deg(R, Rt)[0]:.5f} deg, one '
        f'hypothesis {errors_deg(R1, Rt)[0]:.5f} deg; mean NIS {fu.model_nis:.2f}'
    )
    assert REST - 0.1 < t_move <= REST  # the recorded motion starts where the plan puts it
    assert t_move <= t_on < t_move + 0.05  # from the first shape motion, not before
    assert t_off < REST + 1.0
    k = fallback[-1] + 1
    assert np.array_equal(R[k:], R1[k:])
    assert errors_deg(R, Rt)[2] < 0.01
