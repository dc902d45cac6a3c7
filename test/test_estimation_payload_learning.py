"""The closed loop's learning, pure part (gauge_ros/estimation/payload_learning.py): recorded
joint samples and gyro samples of one motion plus the nominal model -> the payload the URDF
lacks, on a link the learner is not told, or a refusal.

The cases are helpers/calibration_cases.py's seeded MuJoCo runs (zero gravity, a payload the
URDF lacks on a Solo12 foot, lower leg or base, a gyro with white noise 0.002 rad/s and a bias
of 0.003 rad/s per axis, 250 Hz to 1 kHz).  The oracle is the payload the simulator carried:
the chosen link is on its rigid body and the mass within the issue's 20 % (printed: the
actual error).  A run of the nominal robot (no payload) and a run whose joints do not move are
refused with the reason, and the model stays nominal."""

import dataclasses
import math
import time

import numpy as np
import pinocchio as pin
import pytest
from helpers.calibration_cases import (
    GYRO_BIAS,
    calibration_case,
    gyro_samples,
    nominal_urdf,
    simulate_case,
)

from gauge_ros.errors import ModelError
from gauge_ros.estimation import payload_learning
from gauge_ros.estimation.payload_learning import (
    calibration_run,
    candidate_links,
    learn_payload,
    robot_reach,
)
from gauge_ros.model import FreeFloatingModel
from gauge_ros.sim import FreeFloatingSim

MASS_TOL = 0.2  # the target for the learnt mass


@pytest.fixture(scope='module')
def solo12():
    return FreeFloatingModel.from_urdf_string(nominal_urdf('solo12'))


def _body(model, link):
    pm = model.pin_model
    return pm.frames[pm.getFrameId(link, pin.FrameType.BODY)].parentJoint


def test_candidates_are_the_root_and_one_link_per_leaf_body(solo12):
    assert candidate_links(solo12) == ['base_link', 'FL_FOOT', 'FR_FOOT', 'HL_FOOT', 'HR_FOOT']
    # a link welded to the same body as one before it adds no fit of its own
    assert candidate_links(solo12, ['FL_FOOT', 'FL_LOWER_LEG', 'base_link']) == [
        'FL_FOOT',
        'base_link',
    ]
    with pytest.raises(ModelError, match="'nose' is not a link"):
        candidate_links(solo12, ['nose'])


def test_the_gyro_is_averaged_over_each_grid_interval():
    # 1 kHz samples of w(t) = a + b cos(2 pi f t), resampled at 100 Hz: each value is the
    # mean of w over its interval (closed form), so the integral of the gyro is kept
    t = np.arange(0.0, 2.0, 1e-3)
    a, b, f = np.array([0.1, -0.2, 0.05]), 0.3, 1.5
    w = a + b * np.cos(2 * np.pi * f * t)[:, None]
    q = np.stack([np.sin(t), np.cos(t)], axis=1)
    run = calibration_run(t, q, None, t, w, rate_hz=100.0)
    h = 0.01
    tg = run.t + 0.5 * h  # the grid on the input's clock: from half an interval in
    mean = a + b * (np.sin(2 * np.pi * f * (tg + h / 2)) - np.sin(2 * np.pi * f * (tg - h / 2)))[
        :, None
    ] / (2 * np.pi * f * h)
    assert run.t.size == 199 and np.allclose(np.diff(run.t), h)
    np.testing.assert_allclose(run.gyro, mean, atol=1e-5)
    # positions interpolated, velocities from them (none were given)
    np.testing.assert_allclose(run.q[:, 0], np.sin(tg), atol=1e-6)
    np.testing.assert_allclose(run.qdot[:, 0], np.cos(tg), atol=1e-4)


CASES = [calibration_case(s, noisy_gyro=True) for s in (4, 7, 10, 20)]


@pytest.mark.parametrize('case', CASES, ids=[c.label for c in CASES])
def test_a_payload_on_an_unnamed_link_is_learnt(solo12, case):
    rec = simulate_case(case)
    run = calibration_run(rec.t, rec.q, rec.qdot, rec.t, gyro_samples(case, rec))
    t0 = time.perf_counter()
    out = learn_payload(solo12, [run])
    dt = time.perf_counter() - t0
    fit = out.fit
    assert fit is not None, out.summary
    err = abs(fit.mass - case.mass) / case.mass
    print(
        f'{case.label}: {rec.t.size} samples at {case.rate_hz:g} Hz -> {run.t.size}; '
        f'{out.summary} (true {case.mass:.4f} kg on {case.link}, {100 * err:.1f} % off), '
        f'{len(out.tried)} candidates in {dt:.2f} s'
    )
    assert _body(solo12, fit.link) == _body(solo12, case.link)
    assert err <= MASS_TOL
    print(f'gyro bias fitted {fit.gyro_bias[0]} (a nuisance parameter), added {GYRO_BIAS}')


def test_no_payload_and_no_motion_leave_the_model_nominal(solo12):
    case = calibration_case(7, noisy_gyro=True)
    # the robot the URDF describes (no payload): nothing to learn
    sim = FreeFloatingSim(nominal_urdf('solo12'), timestep=1e-3)
    nominal_case = dataclasses.replace(case, mass=1e-6, inertia=(1e-12, 1e-12, 1e-12))
    rec = simulate_case(nominal_case)
    run = calibration_run(rec.t, rec.q, rec.qdot, rec.t, gyro_samples(case, rec))
    out = learn_payload(solo12, [run])
    print(out.summary)
    assert out.fit is None and out.summary.startswith('no payload learnt')
    assert set(out.tried) == set(candidate_links(solo12))
    assert all(isinstance(v, str) for v in out.tried.values())
    # joints at rest: every candidate refused as not excited
    sim.record(0.2, rate_hz=250.0)
    still = sim.record(1.0, rate_hz=250.0)
    run = calibration_run(still.t, still.q, still.qdot, still.t, gyro_samples(case, still))
    out = learn_payload(solo12, [run])
    assert out.fit is None and 'do not move' in out.summary, out.summary


def test_the_robot_reach_of_the_falling_cat_is_its_far_cylinder_end():
    # the URDF's numbers: two 1.6 kg cylinders (radius 0.06 m, length 0.22 m), the rear's CoM
    # 0.22 m behind the front's origin; sqrt(3) r of a body with r^2 = tr(I_c) / 2m reaches
    # past the rod's end (0.11 m) by the radius' share
    cat = FreeFloatingModel.from_robot('falling_cat')
    r = math.sqrt((0.00288 + 2 * 0.007893333333333334) / (2 * 1.6))
    assert robot_reach(cat, 'front') == pytest.approx(0.22 + math.sqrt(3) * r, rel=1e-12)
    assert robot_reach(cat, 'front') > 0.33  # the rear cylinder's end
    assert robot_reach(cat, 'rear') == pytest.approx(0.11 + math.sqrt(3) * r, rel=1e-12)


def test_a_fit_whose_com_lies_off_the_robot_is_refused(solo12, monkeypatch):
    """A scripted base motion once fitted 2.68 kg on the falling cat's front, 0.44 m off it
    (beyond the rear's end): the fit explains the momentum, the place is no payload's."""
    case = CASES[0]
    rec = simulate_case(case)
    run = calibration_run(rec.t, rec.q, rec.qdot, rec.t, gyro_samples(case, rec))
    real = payload_learning.identify_payload

    def far(model, runs, link, **kw):
        fit = real(model, runs, link, **kw)
        return dataclasses.replace(fit, com=np.array([0.0, 0.0, 1.05 * robot_reach(model, link)]))

    monkeypatch.setattr(payload_learning, 'identify_payload', far)
    out = learn_payload(solo12, [run])
    assert out.fit is None, out.summary
    assert 'off the robot' in out.summary and 'beyond the robot' in out.summary, out.summary
