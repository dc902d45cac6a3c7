"""The servo-aware aim (issue 23 item 4): plans aimed through a known servo law land open loop.

The servo model the tests state: the gauge_ros sim's PD with velocity feed-forward and no
torque feed-forward (``FreeFloatingSim(feedforward='none')``: ``kp_i = m_i wn^2``,
``kd_i = 2 zeta m_i wn``, ``m_i = 1/(M^-1)_ii``, 20 Hz, zeta 1, rescheduled at the reference,
effort clamped at the URDF limits, URDF damping and Coulomb friction).  The planner predicts
the execution on its own Pinocchio model (:mod:`gauge_ros.planning.tracking`); MuJoCo is the
independent oracle that executes the plans here.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from gauge_ros.errors import BadInputError
from gauge_ros.gauge import so3
from gauge_ros.model import FreeFloatingModel
from gauge_ros.model.robots import resolve_robot
from gauge_ros.planning import plan_attitude
from gauge_ros.planning.servo_model import ServoModel
from gauge_ros.sim.mujoco_sim import FreeFloatingSim
from gauge_ros.trajectory import JointTrajectory

PD_VFF = ServoModel()  # the sim's law with feedforward='none'


def executed_error(m: FreeFloatingModel, plan, R, settle: float = 0.5, **sim_kw) -> float:
    """deg: where MuJoCo's PD + velocity feed-forward servos leave the base, from the target."""
    traj = plan.trajectory
    sim = FreeFloatingSim(
        m.urdf_xml, initial_positions=traj.positions[0], feedforward='none', **sim_kw
    )
    sim.set_trajectory(traj)
    sim.run_until(float(traj.times[-1]) + settle)
    return math.degrees(so3.angle_between(so3.matrix_from_quat(sim.base_pose()[1]), R))


@pytest.fixture(scope='module')
def g1_plans():
    m = FreeFloatingModel.from_urdf_file(resolve_robot('g1'))
    R = so3.exp(np.array([0.0, math.radians(45.0), 0.0]))
    ideal = plan_attitude(m, R, 4.0)
    aimed = plan_attitude(m, R, 4.0, servo=PD_VFF)
    return m, R, ideal, aimed


def test_g1_45_deg_pitch_in_4_s_lands_within_half_a_degree(g1_plans):
    """Without the aim the servo lag leaves G1 4.3 deg off; aimed it lands <= 0.5 deg (about
    0.001 deg), and the predicted executed error the plan reports agrees with MuJoCo's."""
    m, R, ideal, aimed = g1_plans
    before = executed_error(m, ideal, R)
    after = executed_error(m, aimed, R)
    assert before > 3.0, before
    assert after <= 0.5, after
    assert after < 0.1 * before
    assert aimed.aim_converged and aimed.aim_iterations >= 1
    assert math.degrees(aimed.executed_error) <= 0.01
    assert abs(math.degrees(aimed.unaimed_executed_error) - before) < 0.05
    assert aimed.target_rotation is not None
    np.testing.assert_allclose(aimed.target_rotation, R, atol=1e-12)
    d = aimed.to_dict()
    assert d['aim_converged'] is True and d['executed_error_deg'] <= 0.01
    assert 'executed through the servo' in aimed.summary()
    # the trajectory is a plan within the limits, like any other
    assert aimed.peak_effort_ratio <= 1.0 and aimed.peak_velocity_ratio <= 1.0


def test_g1_unknown_payload_is_not_worse(g1_plans):
    """A 0.5 kg payload on a hand that only MuJoCo has: the aim cannot know it, but the aimed
    plan still lands no worse than the unaimed one (here much better: the servo lag dominates)."""
    m, R, ideal, aimed = g1_plans
    payload = ('left_wrist_yaw_link', 0.5, (0.05, 0.0, 0.0))
    before = executed_error(m, ideal, R, payload=payload)
    after = executed_error(m, aimed, R, payload=payload)
    assert after <= before, (before, after)


@pytest.mark.slow
def test_hextilt_not_tuned_on_improves():
    """A robot the aim was not tuned on: the hextilt (0.3 N m wrist servos, 0.1 N m friction),
    10 deg of yaw in 8 s through PD + velocity feed-forward.  Unaimed 0.18 deg, aimed about
    0.08 deg: what is left is the smooth friction of the prediction against MuJoCo's
    frictionloss (without friction and damping the prediction matches MuJoCo to 1e-6 deg)."""
    m = FreeFloatingModel.from_urdf_file(resolve_robot('hextilt'))
    R = so3.exp(np.array([0.0, 0.0, math.radians(10.0)]))
    before = executed_error(m, plan_attitude(m, R, 8.0), R)
    aimed = plan_attitude(m, R, 8.0, servo=PD_VFF)
    after = executed_error(m, aimed, R)
    assert after < 0.7 * before, (before, after)
    assert after <= 0.15, after


def test_bad_servo_parameters_are_one_line_errors():
    m = FreeFloatingModel.from_urdf_file(resolve_robot('falling_cat'))
    R = so3.exp(np.array([0.0, 0.0, 0.3]))
    bad = [
        (ServoModel(frequency=-1.0), 'frequency'),
        (ServoModel(damping_ratio=float('nan')), 'damping_ratio'),
        (ServoModel(kp=[1.0] * (m.n + 1)), 'kp'),
        (ServoModel(kp=[-1.0] * m.n), 'kp'),
        (ServoModel(kd=[1.0] * m.n), 'kd'),
        (ServoModel(max_iterations=0), 'max_iterations'),
    ]
    for servo, word in bad:
        with pytest.raises(BadInputError) as info:
            plan_attitude(m, R, 3.0, servo=servo)
        msg = str(info.value)
        assert word in msg and '\n' not in msg, msg
    with pytest.raises(BadInputError, match='angular momentum'):
        plan_attitude(m, R, 3.0, servo=PD_VFF, angular_momentum=[0.0, 0.0, 0.01])
    with pytest.raises(BadInputError, match='aim_tolerance'):
        plan_attitude(m, R, 3.0, servo=PD_VFF, aim_tolerance=0.0)


def test_explicit_pid_gains_predict_what_mujoco_executes():
    """Explicit per-joint kp/kd (a joint_trajectory_controller PID with velocity feed-forward):
    the planner's prediction of the executed rotation matches MuJoCo's servos with the same
    fixed gains (``set_servo_gains``), and the aimed plan lands there."""
    m = FreeFloatingModel.from_urdf_file(resolve_robot('solo12'))
    R = so3.exp(np.array([0.0, 0.0, math.radians(30.0)]))
    kp, kd = [3.0] * m.n, [0.05] * m.n
    servo = ServoModel(kp=kp, kd=kd)
    ideal = plan_attitude(m, R, 6.0)
    aimed = plan_attitude(m, R, 6.0, servo=servo)

    def run(plan) -> float:
        traj = plan.trajectory
        sim = FreeFloatingSim(m.urdf_xml, initial_positions=traj.positions[0], feedforward='none')
        sim.set_servo_gains(kp, kd)
        sim.set_trajectory(traj)
        sim.run_until(6.5)
        return math.degrees(so3.angle_between(so3.matrix_from_quat(sim.base_pose()[1]), R))

    before, after = run(ideal), run(aimed)
    assert abs(math.degrees(aimed.unaimed_executed_error) - before) < 0.02 * before + 1e-3
    assert after < 0.2 * before, (before, after)


def _cli(*argv):
    return subprocess.run(
        [sys.executable, '-m', 'gauge_ros.cli', 'plan', '--urdf', 'falling_cat', *argv],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    'argv,needle',
    [
        (['--servo', 'pid'], '--servo pid needs --servo-kp'),
        (['--servo', 'sim', '--servo-frequency', '-2'], 'servo frequency must be'),
        (['--servo', 'pid', '--servo-kp', '1', '2', '3'], 'servo kp: 3 values for 2 joints'),
    ],
)
def test_cli_bad_servo_is_one_line(argv, needle):
    r = _cli('--rotation-rpy', '20', '0', '0', '--duration', '3', *argv)
    assert r.returncode == 1
    assert needle in r.stderr and r.stderr.count('\n') == 1 and 'Traceback' not in r.stderr


def test_cli_servo_aim_writes_the_executed_error(tmp_path):
    """``gauge-ros plan --servo pid``: the plan.json carries the executed error predicted
    through the servo, and MuJoCo with the same fixed gains agrees with it."""
    out = tmp_path / 'plan.json'
    r = _cli(
        '--rotation-rpy', '20', '0', '0', '--duration', '3', '--servo', 'pid',
        '--servo-kp', '0.5', '--out', str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert 'executed through the servo' in r.stdout
    d = json.loads(out.read_text())
    assert d['aim_converged'] is True and d['executed_error_deg'] <= 0.01
    assert d['unaimed_executed_error_deg'] > 1.0
    traj = JointTrajectory.from_dict(d)
    m = FreeFloatingModel.from_urdf_file(resolve_robot('falling_cat'))
    sim = FreeFloatingSim(m.urdf_xml, initial_positions=traj.positions[0], feedforward='none')
    # kd left out: critical damping at the start shape, 2 sqrt(kp m_i) (MuJoCo's own m_i)
    sim.set_servo_gains([0.5] * m.n, 2.0 * np.sqrt(0.5 * sim.apparent_inertia))
    sim.set_trajectory(traj)
    sim.run_until(3.5)
    R = so3.exp(np.array([math.radians(20.0), 0.0, 0.0]))
    err = math.degrees(so3.angle_between(so3.matrix_from_quat(sim.base_pose()[1]), R))
    assert err < 0.1 * d['unaimed_executed_error_deg'], err
