"""Planner requests: determinism, joint subsets, final shapes, bad requests, CLI (no simulator)."""

import json
import math
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest

import gauge_ros.planning.deadline as deadline_clock
from gauge_ros.errors import BadInputError, PlanningError, UnknownJointError
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import integrate_shape_path
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.planning import plan_attitude


@pytest.fixture(scope='module')
def cat():
    return FreeFloatingModel.from_urdf_file(resolve_robot('falling_cat'))


@pytest.fixture(scope='module')
def solo():
    return FreeFloatingModel.from_urdf_file(resolve_robot('solo12'))


def test_deterministic(cat):
    R = so3.from_rpy(math.radians(40), 0, 0)
    a = plan_attitude(cat, R, 2.0)
    b = plan_attitude(cat, R, 2.0)
    assert np.array_equal(a.trajectory.positions, b.trajectory.positions)
    assert np.array_equal(a.trajectory.velocities, b.trajectory.velocities)
    assert np.array_equal(a.predicted_rotation, b.predicted_rotation)


def test_prediction_matches_an_independent_integration_of_the_knots(solo):
    """The reported prediction equals the gauge core integrated along the emitted knots."""
    R = so3.from_rpy(0, 0, math.radians(30))
    plan = plan_attitude(solo, R, 6.0)
    tr = plan.trajectory
    t = np.linspace(0, tr.duration, 2001)
    q, qd = tr.sample(t)
    R_ind = integrate_shape_path(solo.connection, t, q, qd)[-1]
    assert math.degrees(so3.angle_between(R_ind, R)) < 1e-3
    assert math.degrees(so3.angle_between(R_ind, plan.predicted_rotation)) < 1e-3


def test_joint_subset_moves_only_those_joints(solo):
    joints = ['FL_HAA', 'FL_HFE', 'FR_HAA', 'FR_HFE']
    start = {'FL_KFE': 0.4, 'HR_KFE': -0.3}
    plan = plan_attitude(
        solo, so3.from_rpy(0, 0, math.radians(15)), 4.0, joints=joints, start=start
    )
    P = plan.trajectory.positions
    for i, nm in enumerate(solo.joint_names):
        if nm not in joints:
            assert np.all(P[:, i] == P[0, i]), nm
    assert P[0, solo.joint_names.index('FL_KFE')] == 0.4
    assert set(plan.moved_joints) == set(joints)
    assert plan.predicted_error < math.radians(1e-3)


def test_given_final_shape_is_reached(solo):
    final = {'FL_KFE': 0.3, 'HR_HFE': -0.2}
    plan = plan_attitude(
        solo, so3.from_rpy(0, 0, math.radians(20)), 4.0, final=final, return_to_start=False
    )
    qf = np.zeros(12)
    qf[solo.joint_names.index('FL_KFE')] = 0.3
    qf[solo.joint_names.index('HR_HFE')] = -0.2
    assert np.allclose(plan.trajectory.positions[-1], qf, atol=1e-9)
    assert np.all(plan.trajectory.velocities[-1] == 0)
    assert plan.predicted_error < math.radians(1e-3)


def test_not_quite_unit_quaternion_is_normalised(cat):
    q = np.array([math.cos(0.2), math.sin(0.2), 0, 0]) * 1.01
    plan = plan_attitude(cat, q, 2.0)
    assert math.degrees(so3.angle_between(plan.predicted_rotation, so3.exp([0.4, 0, 0]))) < 1e-3


@pytest.mark.parametrize('target', [np.zeros(4), np.array([np.nan, 0, 0, 1.0]), np.ones(3)])
def test_bad_target(cat, target):
    with pytest.raises(BadInputError):
        plan_attitude(cat, target, 2.0)


def test_bad_duration_joints_start(cat):
    R = so3.from_rpy(0.3, 0, 0)
    for T in (0.0, -1.0, float('nan')):
        with pytest.raises(BadInputError, match='duration'):
            plan_attitude(cat, R, T)
    with pytest.raises(UnknownJointError, match='tail'):
        plan_attitude(cat, R, 2.0, joints=['tail'])
    with pytest.raises(BadInputError, match='outside the joint limits'):
        plan_attitude(cat, R, 2.0, start={'spine_pitch': 2.0})
    with pytest.raises(PlanningError, match='at least 2'):
        plan_attitude(cat, R, 2.0, joints=['spine_pitch'])


def test_unreachable_in_time_says_why(cat):
    with pytest.raises(
        PlanningError, match=r'needs \d+ loop\(s\).*does not fit in 0.3 s at the velocity limit'
    ):
        plan_attitude(cat, so3.from_rpy(math.radians(170), 0, 0), 0.3)


def test_trajectory_over_the_cap_is_refused_before_planning(cat):
    """Issue 23 item 6: a duration of 1e9 s asked for 373 GiB.  The count, from the definition
    (ceil(T rate) + 1 points, every model joint): 2 s at 50 Hz is 101 x 2 = 202 values."""
    R = so3.from_rpy(0.3, 0, 0)
    tracemalloc.start()
    try:
        texts = []
        for T, rate in ((1e9, 50.0), (1e300, 1e4), (1e6, 50.0)):
            with pytest.raises(BadInputError) as err:
                plan_attitude(cat, R, T, rate_hz=rate)
            texts.append(str(err.value))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10e6, f'{peak / 1e6:.0f} MB allocated before the refusal'
    for text in texts:
        assert 'over max_trajectory_values 1e+07' in text and '\n' not in text, text
    assert 'duration 1e+09 s at 50 Hz is 5e+10 points x 2 joints = 1e+11 ' in texts[0], texts[0]
    plan = plan_attitude(cat, R, 2.0, max_trajectory_values=202)
    assert plan.trajectory.positions.size == 202 == 101 * len(cat.joint_names)
    with pytest.raises(
        BadInputError, match=r'= 202 trajectory values, over max_trajectory_values 201'
    ):
        plan_attitude(cat, R, 2.0, max_trajectory_values=201)
    with pytest.raises(BadInputError, match=r'7 trajectory times x 2 joints = 14 .* over'):
        plan_attitude(cat, R, 2.0, trajectory_times=np.linspace(0, 2, 7), max_trajectory_values=13)


class _Ticks:
    """A monotonic clock for :mod:`gauge_ros.planning.deadline` that advances 1 s per read:
    a cap of k + 0.5 s then stops the plan at its (k + 1)-th check, wherever that is."""

    def __init__(self):
        self.reads = 0

    def monotonic(self):
        self.reads += 1
        return float(self.reads)


@pytest.mark.parametrize('objective', ['velocity', 'effort'])
def test_planning_time_cap_stops_the_plan_at_any_check(cat, monkeypatch, objective):
    """A plan that runs past max_planning_time is refused in one line naming the cap, at
    whichever check it passes the cap (the duration search, Newton, effort descent: none of
    their retries swallows it); under the cap the plan is bit for bit the uncapped one."""
    R = so3.from_rpy(math.radians(40), 0, 0)
    free = plan_attitude(cat, R, 2.0, objective=objective, max_planning_time=0.0)
    ticks = _Ticks()
    monkeypatch.setattr(deadline_clock, 'time', ticks)
    capped = plan_attitude(cat, R, 2.0, objective=objective, max_planning_time=1e9)
    checks = ticks.reads - 1  # the first read starts the deadline
    assert checks >= 3, checks
    assert np.array_equal(capped.trajectory.positions, free.trajectory.positions)
    assert np.array_equal(capped.predicted_rotation, free.predicted_rotation)
    for k in sorted({0, 1, checks // 2, checks - 1}):
        ticks.reads = 0
        with pytest.raises(PlanningError) as err:
            plan_attitude(cat, R, 2.0, objective=objective, max_planning_time=k + 0.5)
        text = str(err.value)
        assert f'over max_planning_time {k + 0.5:g} s' in text and '\n' not in text, (k, text)
        assert ticks.reads == k + 2, (k, ticks.reads)  # stopped at the (k + 1)-th check
    ticks.reads = 0
    again = plan_attitude(cat, R, 2.0, objective=objective, max_planning_time=checks + 0.5)
    assert np.array_equal(again.trajectory.positions, free.trajectory.positions)


def test_cli_writes_plan_json(tmp_path):
    out = tmp_path / 'plan.json'
    r = subprocess.run(
        [
            sys.executable,
            '-m',
            'gauge_ros.cli',
            'plan',
            '--urdf',
            'falling_cat',
            '--rotation-rpy',
            '20',
            '0',
            '0',
            '--duration',
            '2',
            '--out',
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert 'predicted error' in r.stdout and 'loop(s)' in r.stdout and 'planning time' in r.stdout
    d = json.loads(out.read_text())
    assert d['joint_names'] == ['spine_pitch', 'spine_yaw']
    assert set(d['points'][0]) == {'t', 'positions', 'velocities', 'accelerations', 'effort'}
    assert d['predicted_error_deg'] < 1e-3 and d['planning_time_s'] > 0
    qw = np.array(d['predicted_rotation_wxyz'])
    assert abs(2 * math.degrees(math.acos(min(1.0, abs(qw[0])))) - 20.0) < 1e-3
    # dynamic feasibility: the ratios and the shortest duration of the path
    assert 'peak effort' in r.stdout and 'shortest duration of this path' in r.stdout
    assert 0 < d['peak_effort_ratio'] <= 0.9 and 0 < d['peak_velocity_ratio'] <= 0.95
    assert 0 < d['shortest_duration_s'] <= d['duration_s'] == 2.0
    assert d['effort_integral'] > 0 and d['peak_effort_joint'] in d['joint_names']


@pytest.mark.parametrize(
    'argv,needle',
    [
        (['--rotation-rpy', '10', '0', '0', '--duration', '0'], 'duration must be > 0'),
        (['--rotation-rpy', '10', '0', '0', '--joints', 'tail'], 'unknown joint'),
        (
            ['--rotation-rpy', '10', '0', '0', '--start', 'spine_pitch=9'],
            'outside the joint limits',
        ),
        (['--rotation-rpy', '170', '0', '0', '--duration', '0.3'], 'does not fit in'),
        (['--rotation-rpy', '10', '0', '0', '--acceleration-limit', '-1'], 'acceleration-limit'),
        (
            ['--rotation-rpy', '10', '0', '0', '--duration', '1e9'],
            'duration 1e+09 s at 50 Hz is 5e+10 points x 2 joints = 1e+11 trajectory values, '
            'over max_trajectory_values 1e+07',
        ),
        (
            ['--rotation-rpy', '10', '0', '0', '--max-trajectory-values', '200'],
            'over max_trajectory_values 200',
        ),
        (['--rotation-rpy', '10', '0', '0', '--max-planning-time', '1e-6'], 'max_planning_time'),
        (['--rotation-rpy', '10', '0', '0', '--max-planning-time', '-1'], 'max-planning-time'),
        (['--rotation-rpy', '10', '0', '0', '--effort-margin', '1.5'], 'effort_margin must be'),
        (
            ['--rotation-rpy', '11.5', '0', '0', '--duration', '0.5', '--effort-margin', '0.01'],
            'effort margin 0.01 of the effort limit',
        ),
    ],
)
def test_cli_errors_are_one_line(argv, needle):
    r = subprocess.run(
        [sys.executable, '-m', 'gauge_ros.cli', 'plan', '--urdf', 'falling_cat'] + argv,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1
    assert needle in r.stderr and r.stderr.count('\n') == 1 and 'Traceback' not in r.stderr
