"""Payload calibration (gauge_ros.estimation.calibration) against MuJoCo, zero gravity.

MuJoCo simulates the Panda with a 1 kg payload fixed to panda_hand (a link the nominal URDF
lacks).  From one 5 s run (gyro noise 0.002 rad/s per sample at 500 Hz, bias 0.003 rad/s per
axis, unknown to the calibration) the payload and the bias are identified by momentum
conservation (paper eqs. (22), (31)); the calibrated URDF then replays a different run
(L = 0: omega = -Omega, eq. (35)) against MuJoCo's attitude, next to the nominal.  Link
corrections: the same on a Panda whose links are all a little off.
"""

import csv

import numpy as np
import pinocchio as pin
import pytest
from helpers.sim_truth import relative_truth, write_sim_bag

from gauge_ros import urdf
from gauge_ros.cli import main
from gauge_ros.estimation.calibration import (
    CalibrationData,
    NotExcitedError,
    identify_links,
    identify_payload,
    momentum_regressor,
    momentum_residual,
    urdf_with_link_corrections,
    urdf_with_payload,
)
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import integrate_shape_path
from gauge_ros.model import FreeFloatingModel
from gauge_ros.model.robots import resolve_robot
from gauge_ros.sim import FreeFloatingSim
from gauge_ros.trajectory import JointTrajectory

MASS, COM = 1.0, np.array([0.02, -0.01, 0.08])
BIAS = np.array([0.003, -0.003, 0.003])  # gyro bias, rad/s per axis
PAYLOAD = f"""<link name="true_payload"><inertial><origin xyz="{COM[0]} {COM[1]} {COM[2]}"
 rpy="0 0 0"/><mass value="{MASS}"/><inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003" iyz="0"
 izz="0.0015"/></inertial></link><joint name="true_payload_joint" type="fixed">
 <parent link="panda_hand"/><child link="true_payload"/><origin xyz="0 0 0"/></joint></robot>"""


@pytest.fixture(scope='module')
def panda():
    nominal = open(resolve_robot('panda'), encoding='utf-8').read()
    return (
        nominal,
        nominal.replace('</robot>', PAYLOAD),
        FreeFloatingModel.from_urdf_string(nominal),
    )


_RUNS = {}


def simulate(xml, arm, seed, T, rate=500.0, still=False):
    """(SimRecord, gyro samples) of the Panda arm ``arm`` moving (or ``still``) for ``T`` s;
    one MuJoCo run per set of arguments in this module (the callers only read it)."""
    key = (xml, tuple(arm), seed, T, rate, still)
    if key not in _RUNS:
        _RUNS[key] = _simulate(xml, arm, seed, T, rate, still)
    return _RUNS[key]


def _simulate(xml, arm, seed, T, rate, still):
    rng = np.random.default_rng(seed)
    tt = np.linspace(0, T, 121)
    f, ph, amp = rng.uniform(0.3, 0.8, 7), rng.uniform(0, 2 * np.pi, 7), rng.uniform(0.4, 0.8, 7)
    c = np.array([0, 0, 0, -1.5, 0, 1.5, 0])
    env = 0.0 if still else np.sin(np.pi * tt / T)[:, None]  # start and end at rest
    q = c + amp * env * np.sin(2 * np.pi * f * tt[:, None] + ph)
    qd = np.gradient(q, tt, axis=0)
    sim = FreeFloatingSim(xml, timestep=1e-3, initial_positions=dict(zip(arm, q[0])))
    sim.set_trajectory(JointTrajectory(arm, tt, q, qd))
    rec = sim.record(T, rate)
    gyro = rec.base_angular_velocity + BIAS + 0.002 * rng.standard_normal((len(rec.t), 3))
    return rec, gyro


def test_momentum_regressor_matches_pinocchio():
    rng = np.random.default_rng(3)
    Y = pin.Inertia.Random()
    v, w = rng.standard_normal(3), rng.standard_normal(3)
    h = Y * pin.Motion(v, w)
    got = momentum_regressor(v, w) @ np.asarray(Y.toDynamicParameters())
    assert np.allclose(got, np.concatenate([h.linear, h.angular]), atol=1e-12)


def test_payload_identified_and_replay(panda):
    nominal, true_xml, m = panda
    arm = m.joint_names[:7]
    rec, gyro = simulate(true_xml, arm, seed=1, T=5.0)
    fit = identify_payload(m, [CalibrationData(rec.t, rec.q, rec.qdot, gyro)], 'panda_hand')
    print('\n' + '\n'.join(fit.lines()))
    assert abs(fit.mass - MASS) <= 0.05 * MASS
    assert np.linalg.norm(fit.com - COM) <= 0.01
    assert fit.residual_after < 0.2 * fit.residual_before
    # the gyro bias is identified with the payload (the attitude re-integrated with it)
    assert np.all(np.abs(fit.gyro_bias[0] - BIAS) < np.maximum(4 * fit.gyro_bias_std[0], 1e-4))
    assert np.all(np.abs(fit.gyro_bias[0] - BIAS) < 5e-4)
    calibrated = FreeFloatingModel.from_urdf_string(urdf_with_payload(nominal, fit))
    assert abs(calibrated.total_mass - m.total_mass - fit.mass) < 1e-9
    rec2, _ = simulate(true_xml, arm, seed=7, T=3.0)  # a different run
    Rt = rec2.rotations()
    err = {}
    for name, model in (('nominal', m), ('calibrated', calibrated)):
        R = integrate_shape_path(model.connection, rec2.t, rec2.q, rec2.qdot, R0=Rt[0])
        err[name] = float(np.degrees(so3.angle_between(R, Rt)).max())
    turned = np.degrees(so3.angle_between(Rt, Rt[0])).max()
    print(
        f'replay of another run (base turned up to {turned:.1f} deg): max error '
        f'calibrated {err["calibrated"]:.4f} deg, nominal {err["nominal"]:.4f} deg'
    )
    assert err['calibrated'] <= 0.05
    assert err['nominal'] > 10 * err['calibrated']
    # the calibrated URDF runs in the simulator too
    FreeFloatingSim(urdf_with_payload(nominal, fit)).step(5)


def test_refuses_without_excitation(panda):
    nominal, true_xml, m = panda
    arm = m.joint_names[:7]
    rec, gyro = simulate(true_xml, arm, seed=1, T=0.5, still=True)
    data = CalibrationData(rec.t, rec.q, rec.qdot, gyro)
    with pytest.raises(NotExcitedError, match='do not move'):
        identify_payload(m, [data], 'panda_hand')
    with pytest.raises(NotExcitedError):
        identify_links(m, [data])


def _write_bag(path, rec, gyro, imu=True):
    """joint_states (no velocity field: the fit makes qdot) and, with ``imu``, the gyro."""
    write_sim_bag(path, rec, velocities=False, ground_truth=False, gyro=gyro if imu else None)


def _replay_error_deg(main, bag, urdf, rec, tmp_path):
    """``gauge-ros replay BAG --urdf URDF`` (L = 0, no IMU in the bag): the max angle between
    its CSV attitude and MuJoCo's, both relative to the first sample."""
    out = tmp_path / 'replay.csv'
    assert main(['replay', str(bag), '--urdf', str(urdf), '--no-progress', '--csv', str(out)]) == 0
    rows = list(csv.reader(open(out, encoding='utf-8')))
    col = {n: i for i, n in enumerate(rows[0])}
    qs = np.array([[float(r[col[c]]) for c in ('qw', 'qx', 'qy', 'qz')] for r in rows[1:]])
    R = so3.matrix_from_quat(qs)
    Rt = relative_truth(rec)
    return float(np.degrees(so3.angle_between(R, Rt)).max())


def test_calibrate_command(panda, tmp_path, capsys):
    nominal, true_xml, m = panda
    rec, gyro = simulate(true_xml, m.joint_names[:7], seed=1, T=5.0)
    _write_bag(tmp_path / 'run', rec, gyro)
    out = tmp_path / 'cal.urdf'
    argv = ['calibrate', str(tmp_path / 'run'), '--urdf', 'panda', '--out', str(out)]
    assert main(argv + ['--payload-link', 'panda_hand']) == 0
    text = capsys.readouterr().out
    print(text)
    assert 'payload on panda_hand: mass' in text and 'momentum residual RMS' in text
    cal = FreeFloatingModel.from_urdf_file(out)
    assert abs(cal.total_mass - m.total_mass - MASS) < 0.05 * MASS
    assert main(['inspect', '--urdf', str(out)]) == 0  # the written URDF works elsewhere
    assert 'mass' in capsys.readouterr().out
    # gauge-ros replay of a different run: calibrated vs nominal URDF
    rec2, gyro2 = simulate(true_xml, m.joint_names[:7], seed=7, T=3.0)
    _write_bag(tmp_path / 'run2', rec2, gyro2, imu=False)
    err_cal = _replay_error_deg(main, tmp_path / 'run2', out, rec2, tmp_path)
    err_nom = _replay_error_deg(main, tmp_path / 'run2', 'panda', rec2, tmp_path)
    capsys.readouterr()
    with capsys.disabled():
        print(
            f'\ngauge-ros replay of another run: calibrated {err_cal:.4f} deg, '
            f'nominal {err_nom:.4f} deg'
        )
    assert err_cal <= 0.05 < err_nom
    _write_bag(tmp_path / 'noimu', rec, gyro, imu=False)
    argv[1] = str(tmp_path / 'noimu')
    assert main(argv + ['--payload-link', 'panda_hand']) == 1
    err = capsys.readouterr().err.strip()
    assert 'no IMU' in err and len(err.splitlines()) == 1


def _perturbed_links(nominal, seed=5):
    """The nominal Panda with every link's mass scaled by U(0.85, 1.15) and its CoM moved by
    up to 2 cm per axis (the 'true' robot of the link-corrections case)."""
    root = urdf.parse(nominal)
    rng = np.random.default_rng(seed)
    for el in root.findall('link'):
        ms = el.find('inertial/mass')
        if ms is None or float(ms.get('value')) == 0:
            continue
        ms.set('value', str(float(ms.get('value')) * rng.uniform(0.85, 1.15)))
        org = el.find('inertial/origin')
        xyz = np.array([float(v) for v in org.get('xyz').split()]) + rng.uniform(-0.02, 0.02, 3)
        org.set('xyz', ' '.join(str(float(v)) for v in xyz))
    return urdf.to_string(root)


def test_link_corrections_reduce_residual(panda):
    nominal, _, m = panda
    true_xml = _perturbed_links(nominal)
    arm = m.joint_names[:7]
    rec, gyro = simulate(true_xml, arm, seed=1, T=5.0)
    data = CalibrationData(rec.t, rec.q, rec.qdot, gyro)
    fit = identify_links(m, [data])
    # the noise floor: the true URDF (the one MuJoCo ran) with the true gyro bias
    floor = momentum_residual(
        FreeFloatingModel.from_urdf_string(true_xml),
        CalibrationData(rec.t, rec.q, rec.qdot, gyro, gyro_bias=BIAS),
    )
    print('\n' + fit.lines()[-1] + f' (true URDF: {floor:.3e} N m s)')
    assert fit.residual_after < fit.residual_before / 3
    assert fit.residual_after < 1.5 * floor  # the corrections explain the data to the noise
    xml = urdf_with_link_corrections(nominal, fit)
    corrected = FreeFloatingModel.from_urdf_string(xml)
    # the written URDF, with the gyro bias fitted beside it, explains the same data
    fitted_bias = CalibrationData(rec.t, rec.q, rec.qdot, gyro, gyro_bias=fit.gyro_bias[0])
    assert momentum_residual(corrected, fitted_bias) < fit.residual_before / 3
    FreeFloatingSim(xml).step(5)  # physical inertias: MuJoCo compiles it
    rec2, _ = simulate(true_xml, arm, seed=7, T=3.0)
    Rt = rec2.rotations()
    err = {}
    for name, model in (('nominal', m), ('corrected', corrected)):
        R = integrate_shape_path(model.connection, rec2.t, rec2.q, rec2.qdot, R0=Rt[0])
        err[name] = float(np.degrees(so3.angle_between(R, Rt)).max())
    print(
        f'replay of another run: corrected {err["corrected"]:.3f} deg, '
        f'nominal {err["nominal"]:.3f} deg'
    )
    assert err['corrected'] < err['nominal']
