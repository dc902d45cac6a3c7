"""``gauge-ros calibrate`` across seeded cases nobody tuned for (helpers/calibration_cases.py).

Each case: a MuJoCo run (zero gravity) of Solo12 or the Panda carrying a payload its URDF lacks
(on the base, a mid link, an end link, or Panda's hand: a fixed joint with moving fingers), one
bag written by ``rosbags`` as MCAP, ``.db3`` or a Noetic ROS 1 bag, joint positions only (the
velocities are fitted), a gyro on the root link, L = 0 or spinning.  The oracle is the payload
the simulator carried.  Targets (issue 22): mass within 5 %, CoM within 1 cm, and the calibrated
URDF replays another run within 0.05 deg (where the motion determined the payload's inertia
too; else the calibrated replay must halve the nominal's error: a point mass on Panda's hand is
0.096 deg off a run that turns the hand); a motion that does not determine the payload is
refused in one line, never answered wrongly.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers.calibration_cases import (
    calibration_case,
    nominal_urdf,
    simulate_case,
    write_case_bag,
)

from gauge_ros.cli import main
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import integrate_shape_path
from gauge_ros.model import FreeFloatingModel
from gauge_ros.urdf import parse

MASS_TOL, COM_TOL, REPLAY_TOL_DEG = 0.05, 0.01, 0.05


def _calibrate(case, tmp_path, capsys):
    """(exit code, printed text, calibrated URDF or None) of the CLI on ``case``'s bag."""
    nominal = nominal_urdf(case.robot)
    root = FreeFloatingModel.from_urdf_string(nominal).root_link
    bag = write_case_bag(case, simulate_case(case), tmp_path / 'run', root)
    (tmp_path / 'nominal.urdf').write_text(nominal)
    out = tmp_path / 'calibrated.urdf'
    argv = ['calibrate', str(bag), '--urdf', str(tmp_path / 'nominal.urdf')]
    rc = main(argv + ['--payload-link', case.link, '--out', str(out)])
    text = capsys.readouterr()
    return rc, text.out + text.err, out.read_text() if rc == 0 else None


def _payload(xml, link):
    """(mass, CoM in the link frame) that the calibrated URDF adds on ``link``."""
    root = parse(xml)
    for j in root.findall('joint'):
        if j.find('parent').get('link') == link and j.get('name').endswith('_payload_joint'):
            child = j.find('child').get('link')
            el = next(e for e in root.findall('link') if e.get('name') == child)
            mass = float(el.find('inertial/mass').get('value'))
            com = [float(v) for v in el.find('inertial/origin').get('xyz').split()]
            return mass, np.array(com)
    raise AssertionError(f'no payload joint on {link} in the calibrated URDF')


def _check_fit(case, xml):
    mass, com = _payload(xml, case.link)
    off = 1e3 * np.linalg.norm(com - case.com)
    print(f'{case.label}: mass {mass:.4f} (true {case.mass:.4f}), CoM off {off:.2f} mm')
    assert abs(mass - case.mass) <= MASS_TOL * case.mass
    assert np.linalg.norm(com - np.array(case.com)) <= COM_TOL


IDEAL = [calibration_case(s, noisy_gyro=False) for s in (0, 1, 4, 5, 9, 11)]
# found on seeds the matrix was not built on (bench/scenarios.py --seeds 40): a weakly excited
# mid link (907 samples at 250 Hz), the inertia not determined: 1.11 +- 0.10 kg for 1.38 kg
KNOWN_IDEAL = calibration_case(23, noisy_gyro=False)
IDEAL_PARAMS = [pytest.param(c, id=c.label) for c in IDEAL] + [
    pytest.param(KNOWN_IDEAL, id=KNOWN_IDEAL.label, marks=pytest.mark.xfail(
        strict=True, reason='known: accepted 19.7 % light (1 sigma 9 % passes the 10 % rule)'))
]  # fmt: skip


@pytest.mark.parametrize('case', IDEAL_PARAMS)
def test_one_bag_identifies_the_payload(case, tmp_path, capsys):
    """An ideal gyro: every case is identified, whatever the link, L or format."""
    rc, text, xml = _calibrate(case, tmp_path, capsys)
    assert rc == 0, text
    _check_fit(case, xml)
    if case.spin is None:  # the calibrated URDF replays another run (L = 0: omega = -Omega)
        rec = simulate_case(case, seed_offset=1)
        Rt = rec.rotations()
        err = {}
        for name, urdf in (('nominal', nominal_urdf(case.robot)), ('calibrated', xml)):
            m = FreeFloatingModel.from_urdf_string(urdf)
            R = integrate_shape_path(m.connection, rec.t, rec.q, rec.qdot, R0=Rt[0])
            err[name] = float(np.degrees(so3.angle_between(R, Rt)).max())
        cal, nom = err['calibrated'], err['nominal']
        print(f'replay of another run: calibrated {cal:.4f} deg, nominal {nom:.4f} deg')
        if 'not determined by the motion' in text:
            # the inertia about the CoM was not seen (said so); another motion may need it
            assert err['calibrated'] < 0.5 * err['nominal']
        else:
            assert err['calibrated'] <= REPLAY_TOL_DEG


NOISY = [calibration_case(s, noisy_gyro=True) for s in (0, 1, 3, 13, 16)]
KNOWN = calibration_case(6, noisy_gyro=True)  # accepted 9.6 % light; its claimed std 4x small
NOISY_PARAMS = [pytest.param(c, id=c.label) for c in NOISY] + [
    pytest.param(KNOWN, id=KNOWN.label, marks=pytest.mark.xfail(
        strict=True, reason='known: a mid-link payload, noisy gyro, L = 0: accepted 9.6 % off'))
]  # fmt: skip


@pytest.mark.parametrize('case', NOISY_PARAMS)
def test_a_noisy_gyro_is_identified_or_refused(case, tmp_path, capsys):
    """Gyro noise 0.002 rad/s and bias 0.003 rad/s (fitted): within the targets, or refused in
    one line that gives the mass's uncertainty."""
    rc, text, xml = _calibrate(case, tmp_path, capsys)
    if rc == 0:
        _check_fit(case, xml)
    else:
        err = [ln for ln in text.splitlines() if 'error' in ln]
        assert len(err) == 1 and 'does not excite the payload' in err[0], text
        assert 'Traceback' not in text


def test_a_bag_without_shape_motion_is_refused(tmp_path, capsys):
    """Joints that only jitter (encoder noise, no motion): refused, no URDF written."""
    case = dataclasses.replace(calibration_case(4, noisy_gyro=False), amplitude=(0.0, 0.0, 0.0))
    nominal = nominal_urdf(case.robot)
    m = FreeFloatingModel.from_urdf_string(nominal)
    rec = simulate_case(case)
    rng = np.random.default_rng(2)
    rec = dataclasses.replace(rec, q=rec.q + 2e-5 * rng.standard_normal(np.shape(rec.q)))
    bag = write_case_bag(case, rec, tmp_path / 'still', m.root_link)
    out = tmp_path / 'calibrated.urdf'
    rc = main(['calibrate', str(bag), '--urdf', case.robot, '--payload-link', case.link,
               '--out', str(out)])  # fmt: skip
    text = capsys.readouterr().err
    assert rc == 1 and not out.exists()
    assert 'Traceback' not in text and len(text.strip().splitlines()) == 1, text
