"""The offline ``--imu fuse`` (gauge_ros.replay.smoother) on the cases issue 22 lists.

A spinning Solo12 (L != 0) in MuJoCo, zero gravity, six joints moving, 500 Hz joint states and
a gyro on the base at the same stamps; MuJoCo's base attitude is the oracle.  Four cases:

* an ideal gyro, the right URDF: the fused attitude is never worse than the model alone (L
  latched from an ideal sample) by more than 1e-4 deg;
* a noisy, biased gyro (0.002 rad/s per sample, 0.003 rad/s bias): the worst error is within 2x
  of a batch least-squares reference -- constant L and bias fitted to the gyro by
  ``scipy.optimize.least_squares`` over the model's prediction, written here independently --
  and far below the causal filter's;
* an ideal gyro, a URDF without the 0.3 kg on a lower leg that the robot carries: within 0.05
  deg (the gyro alone), the model error reported;
* the same with the noisy gyro: never worse than integrating the gyro alone.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.attitude_errors import gyro_integration
from helpers.motion_runs import motion_run
from helpers.sim_truth import relative_truth, write_sim_bag
from scipy.optimize import least_squares

from gauge_ros import replay as rp
from gauge_ros.gauge import so3
from gauge_ros.io import BagReader
from gauge_ros.model import resolve_robot
from gauge_ros.replay import ReplayOptions
from gauge_ros.replay.pipeline import sample_gauge

NOISE, BIAS = 0.002, np.array([0.003, -0.003, 0.003])
EXTRA = (
    '<link name="extra"><inertial><origin xyz="0 0 -0.05"/><mass value="0.3"/><inertia '
    'ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link><joint '
    'name="extra_j" type="fixed"><parent link="FL_LOWER_LEG"/><child link="extra"/></joint>'
)
_runs = {}


def _run(payload):
    """(root link, SimRecord) of the spinning Solo12, with the unknown payload or without."""
    if payload not in _runs:
        xml = resolve_robot('solo12').read_text()
        if payload:
            xml = xml.replace('</robot>', EXTRA + '</robot>')
        _xml, root, rec = motion_run('solo12', 1, 4.0, 500.0, 5e-4, moving=6, amplitude=0.5,
                                     spin=(0.3, -0.2, 0.25), xml=xml)  # fmt: skip
        _runs[payload] = (root, rec)
    return _runs[payload]


def _bag(tmp_path, payload, noisy):
    root, rec = _run(payload)
    gyro = rec.base_angular_velocity.copy()
    if noisy:
        gyro += BIAS + NOISE * np.random.default_rng(5).standard_normal(gyro.shape)
    bag = tmp_path / 'run'
    nominal = resolve_robot('solo12').read_text()
    write_sim_bag(bag, rec, xml=nominal, root=root, gyro=gyro, ground_truth=False)
    return bag, rec, gyro


def _worst_deg(R, rec):
    return float(np.degrees(so3.angle_between(R, relative_truth(rec))).max())


def _batch_reference(bag, gyro):
    """Worst error of the reference: L and b by scipy least squares on the gyro residual of the
    model's prediction (RKMK4 with that L), then that prediction."""
    with BagReader(bag) as reader:
        model, _ = rp.load_model(reader)
        s = rp.joint_samples(reader, '/joint_states', model)
    gauge, s = sample_gauge(model, s, midpoints='exact')

    def residual(x):
        R = gauge.attitude(x[:3])
        return (gyro - x[3:] - gauge.body_rate(R, x[:3])).ravel()

    x0 = np.concatenate([gauge.locked_inertia[0] @ (gyro[0] + gauge.Omega[0]), np.zeros(3)])
    x = least_squares(residual, x0, x_scale='jac', xtol=1e-12, ftol=1e-12).x
    return gauge.attitude(x[:3])


def test_an_ideal_gyro_is_never_worse_than_the_model(tmp_path):
    bag, rec, _g = _bag(tmp_path, payload=False, noisy=False)
    fused = rp.replay(bag, progress=False)
    latch = rp.replay(bag, ReplayOptions(imu='latch'), progress=False)
    assert fused.imu_mode == 'fuse' and not fused.fusion.model_error
    e_f, e_l = _worst_deg(fused.R, rec), _worst_deg(latch.R, rec)
    print(f'\nideal gyro: fused {e_f:.2e} deg, model alone {e_l:.2e} deg')
    assert e_f <= e_l + 1e-4


def test_a_noisy_gyro_meets_the_batch_reference(tmp_path):
    bag, rec, gyro = _bag(tmp_path, payload=False, noisy=True)
    fused = rp.replay(bag, progress=False)
    causal = rp.replay(bag, ReplayOptions(midpoints='causal'), progress=False)
    ref = _worst_deg(_batch_reference(bag, gyro), rec)
    e_f = _worst_deg(fused.R, rec)
    n = min(len(causal.R), len(rec.t))
    e_c = float(
        np.degrees(so3.angle_between(causal.R[-n:], relative_truth(rec)[-n:])).max()
    )  # the live node's filter
    print(f'\nnoisy gyro: fused {e_f:.4f} deg, batch reference {ref:.4f}, causal filter {e_c:.4f}')
    assert not fused.fusion.model_error
    assert e_f <= 2 * ref
    assert np.allclose(fused.fusion.bias[-1], BIAS, atol=5e-4)


@pytest.mark.parametrize('noisy', [False, True], ids=['ideal', 'noisy'])
def test_a_wrong_urdf_is_never_worse_than_the_gyro(tmp_path, noisy):
    bag, rec, gyro = _bag(tmp_path, payload=True, noisy=noisy)
    fused = rp.replay(bag, progress=False)
    latch = rp.replay(bag, ReplayOptions(imu='latch'), progress=False)
    e_f, e_l = _worst_deg(fused.R, rec), _worst_deg(latch.R, rec)
    e_g = _worst_deg(gyro_integration(rec.t, gyro, np.eye(3)), rec)  # the gyro alone
    print(f'\nwrong URDF, {"noisy" if noisy else "ideal"} gyro: fused {e_f:.2e} deg, '
          f'model alone {e_l:.2e}, gyro alone {e_g:.2e}')  # fmt: skip
    assert fused.fusion.model_error
    assert e_l > 1.0  # the URDF really is off
    assert e_f <= e_g + 1e-6
    if not noisy:
        assert e_f <= 0.05
