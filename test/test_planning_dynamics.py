"""Dynamically feasible plans: effort limits through the free-floating inverse dynamics, the
exact shortest duration by time scaling, refusals that name the limit and a duration that then
plans, monotonicity in the duration, and 3-axis targets executed in the honest simulator
(servo torques clamped at the URDF effort limits, URDF damping and friction kept)."""

import math
import re

import numpy as np
import pytest
from helpers.honest_sim import model, run_in_honest_sim

from gauge_ros.errors import BadInputError, PlanningError
from gauge_ros.gauge import so3
from gauge_ros.planning import plan_attitude
from gauge_ros.planning.request import make_trajectory
from gauge_ros.planning.search import SUBSET


def servo_torque(m, traj):
    """What the servos must give along the trajectory, computed independently of the planner's
    time scaling: inverse dynamics at the knots + URDF damping + friction (moving joints)."""
    t = np.linspace(0.0, traj.duration, 801)
    Q, V, A = traj.evaluate(t)
    tau = m.inverse_dynamics(Q, V, A) + m.joint_damping * V
    moving = np.abs(V).max(axis=0) > 0
    return np.abs(tau) + np.where(moving, m.joint_friction, 0.0)


def test_effort_refusal_names_the_limit_and_a_duration_that_plans():
    """hextilt, 10 deg yaw in 1.5 s: a wrist servo (0.3 N m, friction 0.1 N m) cannot; the
    refusal says so and gives the shortest duration; planned at that duration, the servo
    torque stays within 90 % of every limit and the honest sim ends within 0.5 deg.  (The
    planner used to refuse this target at 4 s; the effort-aware loops fit it in 2.90 s, and
    loops refined for a plateau clock in 1.99 s.)"""
    m = model('hextilt')
    R = so3.from_rpy(0.0, 0.0, math.radians(10))
    with pytest.raises(PlanningError) as info:
        plan_attitude(m, R, 1.5)
    msg = str(info.value)
    assert re.search(
        r'flying_arm_5__j_link_\d_link_\d: effort margin 0.9 of the effort limit 0.3', msg
    ), msg
    T_fit = float(re.search(r'shortest duration that fits: ([0-9.]+) s', msg)[1])
    assert 1.5 < T_fit <= 1.99  # the loops refined for a plateau clock (docstring)
    plan = plan_attitude(m, R, T_fit)
    assert plan.peak_effort_ratio <= 0.9 + 1e-9
    need = servo_torque(m, plan.trajectory)
    assert np.all(need <= 0.9 * m.effort_limit + 1e-6)
    assert run_in_honest_sim(m, plan) <= 0.5


def test_g1_refusal_duration_plans_and_is_the_same_path():
    """G1, 45 deg of pitch in 0.6 s (the issue's case, which once needed 3.9x the waist
    effort at 4 s): refused on a waist effort limit; the stated shortest duration then plans,
    with a path the refusal measured (the retries and the profile are taken at the design
    duration, not the request's, so they do not change with T; here designed at 1 s and
    run faster), within every limit.
    (Refused at 1.5 s with 1.61 s before re-timing; 1.20 s on a plateau clock; 0.82 s since
    the guess's start no longer depends on rounding.)"""
    m = model('g1')
    R = so3.from_rpy(0.0, math.radians(45), 0.0)
    with pytest.raises(PlanningError) as info:
        plan_attitude(m, R, 0.6)
    msg = str(info.value)
    assert 'effort limit 35' in msg and 'waist_' in msg, msg
    T_fit = float(re.search(r'shortest duration that fits: ([0-9.]+) s', msg)[1])
    assert 0.6 < T_fit <= 0.82
    plan = plan_attitude(m, R, T_fit)
    # the path the refusal measured: refined at the design duration 1 s and run faster
    assert plan.design_duration == 1.0 and plan.duration == T_fit
    assert plan.shortest_duration <= T_fit
    assert plan.peak_effort_ratio <= 0.9 + 1e-9
    need = servo_torque(m, plan.trajectory)
    assert np.all(need <= 0.9 * m.effort_limit + 1e-6)


def test_shortest_duration_is_exact_by_time_scaling():
    """The same path at the reported shortest duration touches the effort margin exactly
    (independent evaluation of the scaled trajectory), and 2 % faster breaks it."""
    m = model('hextilt')
    plan = plan_attitude(m, so3.from_rpy(0.0, 0.0, math.radians(10)), 8.0)
    Ts = plan.shortest_duration
    # 2.5 s does not fit this target (the refusal test above); the path found at 8 s fits at
    # every duration from Ts on (5.92 s before the effort-aware guesses, 3.98 s now; 6.53 s and
    # 7.37 s while the search returned the all-joint plan without comparing the pair guess's)
    assert 2.5 < Ts < 4.0

    for T, inside in ((Ts, True), (0.98 * Ts, False)):
        traj = make_trajectory(m.joint_names, plan.path, T, 100.0)
        ratio = float(np.max(servo_torque(m, traj) / m.effort_limit))
        if inside:
            assert ratio == pytest.approx(0.9, rel=2e-3)
        else:
            assert ratio > 0.9 * 1.01


def test_acceleration_limit_is_a_parameter():
    m = model('falling_cat')
    R = so3.from_rpy(math.radians(15), 0.0, 0.0)
    free = plan_attitude(m, R, 2.0)
    a_peak = free.peak_acceleration_ratio  # 0: no limit given
    assert a_peak == 0.0
    _, _, A = free.trajectory.evaluate(np.linspace(0, 2.0, 2001))
    # (half the peak would fit: re-timed on a plateau clock, whose rate peaks lower)
    limit = 0.3 * float(np.abs(A).max())
    with pytest.raises(PlanningError, match='acceleration limit'):
        plan_attitude(m, R, 2.0, acceleration_limit=limit)
    slow = plan_attitude(m, R, 4.0, acceleration_limit=limit)
    _, _, A = slow.trajectory.evaluate(np.linspace(0, 4.0, 4001))
    assert float(np.abs(A).max()) <= limit * (1 + 1e-3)
    with pytest.raises(BadInputError, match='acceleration_limit'):
        plan_attitude(m, R, 2.0, acceleration_limit=-1.0)


MONOTONE = [
    ('hextilt', (0, 0, 10), [4.0, 5.0, 6.0, 7.0, 9.0, 12.0]),
    ('falling_cat', (90, 0, 0), [0.5, 1.0, 2.0, 3.0, 5.0]),
    ('drone_arm', (30, 5, 5), [1.0, 2.0, 4.0, 6.0]),
]


@pytest.mark.parametrize('name,rpy,durations', MONOTONE, ids=[c[0] for c in MONOTONE])
def test_monotone_in_duration(name, rpy, durations):
    """Whatever plans at T plans at every longer T (and within every limit)."""
    m = model(name)
    R = so3.from_rpy(*np.radians(rpy))
    planned = []
    for T in durations:
        try:
            p = plan_attitude(m, R, T)
        except PlanningError:
            planned.append(False)
            continue
        planned.append(True)
        assert p.peak_effort_ratio <= 0.9 + 1e-9 and p.peak_velocity_ratio <= 0.95 + 1e-9
        assert p.predicted_error < math.radians(1e-3)
    assert any(planned), planned
    first = planned.index(True)
    assert all(planned[first:]), f'{name}: planned {planned} at {durations}'


THREE_AXIS = [
    ('hextilt', (0, 5, 5), 9.0),
    ('g1', (10, 10, 10), 9.0),
]


@pytest.mark.parametrize('name,rpy,T', THREE_AXIS, ids=[c[0] for c in THREE_AXIS])
def test_three_axis_target_in_the_honest_sim(name, rpy, T):
    m = model(name)
    plan = plan_attitude(m, so3.from_rpy(*np.radians(rpy)), T)
    assert plan.peak_effort_ratio <= 0.9 + 1e-9
    err = run_in_honest_sim(m, plan)
    assert err <= 0.5, f'{name} {rpy}: honest sim ends {err:.3f} deg from the target'


def test_g1_three_axis_target_on_the_joints_that_carry_it():
    """G1 (29 joints), 25 deg about a skew axis in 6 s: the all-joint curvature guess refines
    on the SUBSET joints that carry the rotation (the holonomy Jacobian then has 8 joint
    columns, not 29: the fast path), the other joints stay still, the plan is exact and
    within every limit, and the honest sim ends within 0.5 deg."""
    m = model('g1')
    axis = np.array([0.5, -0.7, 0.5]) / np.linalg.norm([0.5, -0.7, 0.5])
    R = so3.exp(axis * math.radians(25.0))
    plan = plan_attitude(m, R, 6.0)
    assert len(plan.moved_joints) == SUBSET < len(m.joint_names)
    P = plan.trajectory.positions
    for i, nm in enumerate(m.joint_names):
        if nm not in plan.moved_joints:
            assert np.all(P[:, i] == P[0, i]), nm
    assert plan.predicted_error < math.radians(1e-3)
    assert plan.peak_effort_ratio <= 0.9 + 1e-9 and plan.peak_velocity_ratio <= 0.95 + 1e-9
    assert np.all(servo_torque(m, plan.trajectory) <= 0.9 * m.effort_limit + 1e-6)
    err = run_in_honest_sim(m, plan)
    assert err <= 0.5, f'G1 25 deg: honest sim ends {err:.3f} deg from the target'
