"""Attitude plans executed in the independent MuJoCo simulator (gauge_ros.sim.FreeFloatingSim).

Each plan is checked on its own terms (limits, at rest at both ends, closed loop) and then run
in MuJoCo with zero gravity: the simulated base attitude must end within 0.5 deg of the target.
"""

import math

import numpy as np
import pytest
from helpers.honest_sim import model

from gauge_ros.gauge import so3
from gauge_ros.planning import plan_attitude
from gauge_ros.sim import FreeFloatingSim

SAT_START = {
    'arm_joint2': 0.8,
    'arm_joint4': 1.2,
    'arm_joint6': 0.6,
}  # bent arm (straight = no curvature)


def check_plan_limits(m, plan):
    traj = plan.trajectory
    assert traj.joint_names == m.joint_names
    lo, hi, vmax = np.asarray(m.lower), np.asarray(m.upper), np.asarray(m.velocity_limit)
    # dense resampling of what a controller would command (quintic Hermite between knots)
    t = np.linspace(0.0, traj.duration, 4001)
    q, qd = traj.sample(t)
    for arr in (traj.positions, q):
        assert np.all(arr >= lo - 1e-9) and np.all(arr <= hi + 1e-9), 'position limit exceeded'
    for arr in (traj.velocities, qd):
        assert np.all(np.abs(arr) <= vmax + 1e-9), 'velocity limit exceeded'
    # at rest at both ends
    assert np.all(traj.velocities[0] == 0) and np.all(traj.velocities[-1] == 0)
    assert np.all(traj.accelerations[0] == 0) and np.all(traj.accelerations[-1] == 0)
    # closed loop
    assert np.max(np.abs(traj.positions[-1] - traj.positions[0])) < 1e-6
    assert plan.loop_closure < 1e-6


def run_in_sim(m, plan, settle=0.3, base_angular_velocity=None):
    traj = plan.trajectory
    sim = FreeFloatingSim(
        m.urdf_xml, initial_positions=traj.positions[0], base_angular_velocity=base_angular_velocity
    )
    assert sim.joint_names == m.joint_names
    sim.set_trajectory(traj)
    sim.run_until(traj.duration + settle if base_angular_velocity is None else traj.duration)
    return so3.matrix_from_quat(sim.base_pose()[1]), sim


# The 2-joint falling cat's curvature at the neutral shape points along its long axis only, so
# its cases are roll targets (3-axis targets near the neutral shape are refused, see docs).
CASES = [
    # robot, roll/pitch/yaw deg, duration s, start
    ('falling_cat', (15, 0, 0), 2.0, None),
    ('falling_cat', (90, 0, 0), 3.0, None),
    ('drone_arm', (45, 0, 0), 4.0, None),
    ('drone_arm', (30, 5, 5), 4.0, None),  # 3-axis
    ('satellite_arm', (0, 0, 30), 10.0, SAT_START),
    ('satellite_arm', (10, -10, 15), 16.0, SAT_START),  # 3-axis
    ('solo12', (0, 0, 30), 4.0, None),
    ('solo12', (0, 0, 90), 4.0, None),
    ('solo12', (10, 20, 30), 4.0, None),  # 3-axis
]


@pytest.mark.parametrize('name,rpy,T,start', CASES, ids=[f'{c[0]}-{c[1]}' for c in CASES])
def test_plan_executes_in_mujoco(name, rpy, T, start):
    m = model(name)
    R_target = so3.from_rpy(*np.radians(rpy))
    plan = plan_attitude(m, R_target, T, start=start)
    assert plan.predicted_error < math.radians(1e-3)
    check_plan_limits(m, plan)
    R_sim, sim = run_in_sim(m, plan)
    err_deg = math.degrees(so3.angle_between(R_sim, R_target))
    assert err_deg <= 0.5, f'{name} {rpy}: simulator ends {err_deg:.3f} deg from the target'
    # and the joints came back to the start shape
    assert np.max(np.abs(sim.joint_positions() - plan.trajectory.positions[0])) < 2e-3


def test_dynamic_start_plans_for_the_attitude_at_the_end():
    """A slowly tumbling satellite: the plan includes the drift of the angular momentum."""
    m = model('satellite_arm')
    q0 = m.neutral()
    for k, v in SAT_START.items():
        q0[m.joint_names.index(k)] = v
    w0 = np.array([0.0, 0.005, 0.01])
    sim0 = FreeFloatingSim(m.urdf_xml, initial_positions=q0, base_angular_velocity=w0)
    L = sim0.angular_momentum()  # world = start base frame (identity attitude)
    R_target = so3.from_rpy(0.0, 0.0, math.radians(30))
    T = 12.0
    plan = plan_attitude(m, R_target, T, start=q0, angular_momentum=L)
    check_plan_limits(m, plan)
    static = plan_attitude(m, R_target, T, start=q0)
    R_sim, _ = run_in_sim(m, plan, base_angular_velocity=w0)
    err = math.degrees(so3.angle_between(R_sim, R_target))
    assert err <= 0.5, f'dynamic start: simulator ends {err:.3f} deg from the target'
    # the drift matters: the plan made for L = 0 would miss by several degrees
    R_sim0, _ = run_in_sim(m, static, base_angular_velocity=w0)
    assert math.degrees(so3.angle_between(R_sim0, R_target)) > 3.0
