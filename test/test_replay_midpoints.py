"""The replay's default mid-step rule on the inputs that broke the old default (issue 22):
G1 (29 joints) at 500 Hz and 1 kHz, and rough joint data (Solo12 at ~300 Hz with +-20 % stamp
jitter, 2 % dropped samples, 2e-4 rad encoder noise, no velocities).

Each case is a seeded MuJoCo run (zero gravity; its base attitude is the oracle) of a random
smooth motion of several joints, written as a bag.  The default (``--midpoints connection``:
the connection A(q)'s local cubic times the shape interpolant's joint velocity, one centroidal
map per sample) must meet issue 22's targets -- <= 1e-4 deg on the smooth cases, <= 0.02 deg on
the rough one -- and stay within 1.5x of ``exact`` (two maps per sample); ``spline`` (Omega's
own cubic, the old default) is printed beside them.
"""

from __future__ import annotations

import pytest
from helpers.motion_runs import motion_run, rough
from helpers.sim_truth import relative_truth_quat, write_sim_bag

from gauge_ros import replay as rp
from gauge_ros.replay import ReplayOptions

RULES = ('connection', 'exact', 'spline')


def _errors(tmp_path, xml, root, rec, velocities):
    bag = tmp_path / 'run'
    write_sim_bag(bag, rec, xml=xml, root=root, velocities=velocities)
    ref = relative_truth_quat(rec)
    err = {}
    for rule in RULES:
        res = rp.replay(bag, ReplayOptions(midpoints=rule, imu='off'), progress=False)
        err[rule] = float(rp.quaternion_angle_deg(res.quaternion, ref).max())
    default = rp.replay(bag, ReplayOptions(imu='off'), progress=False)
    err['default'] = float(rp.quaternion_angle_deg(default.quaternion, ref).max())
    print('\nmax error vs MuJoCo: ' + ', '.join(f'{k} {v:.2e} deg' for k, v in err.items()))
    return err


@pytest.mark.parametrize(('rate_hz', 'velocities'), [(500.0, True), (500.0, False), (1000.0, True)])
def test_g1_default_is_as_accurate_as_exact(tmp_path, rate_hz, velocities):
    xml, root, rec = motion_run('g1', seed=int(rate_hz) + velocities, T=2.0, rate_hz=rate_hz,
                                 timestep=5e-4)  # fmt: skip
    err = _errors(tmp_path, xml, root, rec, velocities)
    assert err['default'] == err['connection']
    assert err['connection'] <= 1e-4
    assert err['connection'] <= 1.5 * err['exact'] + 1e-7


def test_rough_joint_data_default_is_as_accurate_as_exact(tmp_path):
    xml, root, fine = motion_run('solo12', seed=1, T=3.0, rate_hz=3000.0, timestep=1e-4 / 3,
                                  moving=6)  # fmt: skip
    rec = rough(fine, seed=2)
    err = _errors(tmp_path, xml, root, rec, velocities=False)
    assert err['connection'] <= 0.02
    assert err['connection'] <= 1.5 * err['exact'] + 1e-7
    assert err['spline'] > 2 * err['connection']  # the case the old default lost
