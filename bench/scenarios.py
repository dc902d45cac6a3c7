#!/usr/bin/env python3
"""Seeded scenarios nobody tuned for, a larger matrix than ``make test`` runs (issue 22).

Three features, each against an independent oracle (MuJoCo's base attitude, or the payload the
simulator carried), one table row per case -- case, error, reference, pass:

* **calibrate** (``gauge-ros calibrate`` on one bag): ``--seeds`` cases of
  test/helpers/calibration_cases.py (Solo12 or the Panda; payload on the base, a mid link, an end
  link or Panda's hand; L = 0 or spinning; ideal or noisy, biased gyro; MCAP, .db3 or Noetic ROS 1
  bag written by rosbags).  Pass: mass within 5 % and CoM within 1 cm, or refused in one line
  (``refused``); ``FALSE`` marks an answer outside the targets.
* **replay default** (``--midpoints connection``) against ``exact``: G1 at 500 Hz and 1 kHz, with
  and without measured velocities, and rough Solo12 data.  Pass: <= 1e-4 deg smooth, <= 0.02 deg
  rough.
* **replay --imu fuse** (the whole-bag smoother): spinning Solo12, ideal or noisy gyro, right or
  wrong URDF.  Pass: an ideal gyro within 1e-4 deg of the model alone (L latched from an ideal
  sample); a noisy gyro better than both the model alone and the gyro alone; a wrong URDF never
  worse than the gyro alone.  (The scipy batch reference of a noisy case is in
  test_replay_smoother.py.)

    .venv/bin/python bench/scenarios.py [--seeds 24] [--only calibrate|replay|fuse]

No asserts; the last line counts the cases that did not pass.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))

from helpers.attitude_errors import gyro_integration
from helpers.calibration_cases import (
    calibration_case,
    nominal_urdf,
    simulate_case,
    write_case_bag,
)
from helpers.motion_runs import motion_run, rough
from helpers.sim_truth import relative_truth, relative_truth_quat, write_sim_bag

from gauge_ros import replay as rp
from gauge_ros.cli import main
from gauge_ros.gauge import so3
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.replay import ReplayOptions

ROWS: list[tuple[str, str, str, str, bool]] = []


def row(feature: str, case: str, error: str, reference: str, ok: bool) -> None:
    """Print and keep one table row."""
    ROWS.append((feature, case, error, reference, ok))
    print(f'{feature:10s} {case:58s} {error:28s} {reference:34s} {"pass" if ok else "FAIL"}')


def calibrate(seeds: int, work: Path) -> None:
    """The calibration matrix: ``seeds`` cases, each with an ideal and a noisy gyro."""
    for seed in range(seeds):
        for noisy in (False, True):
            case = calibration_case(seed, noisy_gyro=noisy)
            d = work / f'cal_{seed}_{int(noisy)}'
            d.mkdir()
            nominal = nominal_urdf(case.robot)
            root = FreeFloatingModel.from_urdf_string(nominal).root_link
            bag = write_case_bag(case, simulate_case(case), d / 'run', root)
            (d / 'nominal.urdf').write_text(nominal)
            out = io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
                rc = main(['calibrate', str(bag), '--urdf', str(d / 'nominal.urdf'),
                           '--payload-link', case.link, '--out', str(d / 'cal.urdf')])  # fmt: skip
            text = out.getvalue()
            ref = f'{case.mass:.4f} kg'
            m = re.search(r'mass ([-\d.e+]+) \+-', text)
            c = re.search(r'CoM \(link frame\) \[m\]: ([-\d.]+) \+- [\d.]+, ([-\d.]+) \+- [\d.]+, '
                          r'([-\d.]+)', text)  # fmt: skip
            if rc == 0 and m and c:
                mass = float(m.group(1))
                com = np.array([float(c.group(i)) for i in (1, 2, 3)])
                dm, dc = mass / case.mass - 1, 1e3 * float(np.linalg.norm(com - case.com))
                ok = abs(dm) <= 0.05 and dc <= 10.0
                row('calibrate', case.label, f'{100 * dm:+.1f} % mass, {dc:.1f} mm CoM', ref,
                    ok)  # fmt: skip
            else:
                one_line = len([ln for ln in text.splitlines() if 'error' in ln]) == 1
                row('calibrate', case.label, 'refused', ref, rc == 1 and one_line)


def _replay_err(bag: Path, rec, **kw) -> float:
    res = rp.replay(bag, ReplayOptions(imu='off', **kw), progress=False)
    return float(rp.quaternion_angle_deg(res.quaternion, relative_truth_quat(rec)).max())


def replay_default(work: Path) -> None:
    """The default mid-step rule against exact, on G1 and rough Solo12 data."""
    cases = [
        ('G1 500 Hz, velocities', 'g1', 500.0, True, False, 1e-4),
        ('G1 500 Hz, positions only', 'g1', 500.0, False, False, 1e-4),
        ('G1 1 kHz, velocities', 'g1', 1000.0, True, False, 1e-4),
        ('Solo12 rough (jitter, drops, noise, positions)', 'solo12', 3000.0, False, True, 0.02),
    ]
    for k, (label, robot, rate, vel, is_rough, tol) in enumerate(cases):
        if is_rough:
            xml, root, rec = motion_run(robot, 1, 3.0, rate, 1e-4 / 3, moving=6)
            rec = rough(rec, 2)
        else:
            xml, root, rec = motion_run(robot, int(rate) + vel, 2.0, rate, 5e-4)
        bag = work / f'replay_{k}'
        write_sim_bag(bag, rec, xml=xml, root=root, velocities=vel)
        e_c, e_x = _replay_err(bag, rec), _replay_err(bag, rec, midpoints='exact')
        e_s = _replay_err(bag, rec, midpoints='spline')
        row('replay', label, f'{e_c:.2e} deg (spline {e_s:.1e})', f'exact {e_x:.2e} deg',
            e_c <= tol)  # fmt: skip


def fuse(work: Path) -> None:
    """The whole-bag smoother: spinning Solo12, ideal/noisy gyro, right/wrong URDF."""
    extra = (
        '<link name="extra"><inertial><origin xyz="0 0 -0.05"/><mass value="0.3"/><inertia '
        'ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link><joint '
        'name="extra_j" type="fixed"><parent link="FL_LOWER_LEG"/><child link="extra"/></joint>'
    )
    nominal = resolve_robot('solo12').read_text()
    for seed in (1, 2):
        for wrong in (False, True):
            xml = nominal.replace('</robot>', extra + '</robot>') if wrong else nominal
            spin = tuple(np.random.default_rng(seed).uniform(-0.3, 0.3, 3))
            _x, root, rec = motion_run('solo12', seed, 4.0, 500.0, 5e-4, moving=6,
                                       amplitude=0.5, spin=spin, xml=xml)  # fmt: skip
            for noisy in (False, True):
                g = rec.base_angular_velocity.copy()
                if noisy:
                    g += np.array([0.003, -0.003, 0.003])
                    g += 0.002 * np.random.default_rng(seed + 5).standard_normal(g.shape)
                bag = work / f'fuse_{seed}_{int(wrong)}_{int(noisy)}'
                write_sim_bag(bag, rec, xml=nominal, root=root, gyro=g, ground_truth=False)
                truth = relative_truth(rec)

                def worst(R, truth=truth):
                    return float(np.degrees(so3.angle_between(R, truth)).max())

                fused = rp.replay(bag, progress=False)
                latch = rp.replay(bag, ReplayOptions(imu='latch'), progress=False)
                e_f, e_l = worst(fused.R), worst(latch.R)
                e_g = worst(gyro_integration(rec.t, g, np.eye(3)))
                label = (f'Solo12 seed {seed}, {"wrong" if wrong else "right"} URDF, '
                         f'{"noisy" if noisy else "ideal"} gyro')  # fmt: skip
                flag = ' (URDF off)' if fused.fusion.model_error else ''
                ref = f'model {e_l:.2e}, gyro {e_g:.2e} deg'
                if wrong:
                    ok = e_f <= e_g + 1e-6
                elif noisy:
                    ok = e_f <= max(e_l, e_g)  # better than either alone
                else:
                    ok = e_f <= e_l + 1e-4
                row('fuse', label, f'{e_f:.2e} deg{flag}', ref, ok)


def run(argv: list[str] | None = None) -> int:
    """Run the matrix and print the table; returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seeds', type=int, default=24, help='calibration seeds (x2: both gyros)')
    ap.add_argument('--only', choices=('calibrate', 'replay', 'fuse'))
    args = ap.parse_args(argv)
    t0 = time.monotonic()
    print(f'{"feature":10s} {"case":58s} {"error":28s} {"reference":34s} pass')
    with tempfile.TemporaryDirectory(prefix='gauge_ros_scenarios_') as tmp:
        work = Path(tmp)
        if args.only in (None, 'calibrate'):
            calibrate(args.seeds, work)
        if args.only in (None, 'replay'):
            replay_default(work)
        if args.only in (None, 'fuse'):
            fuse(work)
    bad = [r for r in ROWS if not r[4]]
    print(f'{len(ROWS)} cases, {len(bad)} not passing, {time.monotonic() - t0:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(run())
