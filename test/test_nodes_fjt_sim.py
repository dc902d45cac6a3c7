"""The sim node's ``joint_trajectory_controller/follow_joint_trajectory`` action
(control_msgs/action/FollowJointTrajectory), in process: validation with
joint_trajectory_controller's error codes, execution checked against the sim's measured
``joint_states``, path / goal tolerances, cancel holding the joints."""

import math

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Time
from control_msgs.action import FollowJointTrajectory
from control_msgs.action import FollowJointTrajectory as FJT
from control_msgs.msg import JointTolerance
from helpers.distro import venv_distro
from rclpy.action import ActionClient
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectoryPoint

from gauge_ros.io.qos import sensor_qos
from gauge_ros.nodes.convert import (
    TrajectoryGoalError,
    joint_tolerances,
    seconds_to_duration,
    trajectory_from_msg,
    trajectory_goals,
    trajectory_to_msg,
    validate_trajectory_goal,
)
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.sim_node import SimNode
from gauge_ros.trajectory import JointTrajectory

pytestmark = pytest.mark.ros

JOINTS = ['spine_pitch', 'spine_yaw']


def _goal(points, names=JOINTS, velocities=True, **tol):
    """FollowJointTrajectory.Goal through ``points`` [(t, [q...])], velocities zero or none."""
    g = FollowJointTrajectory.Goal()
    g.trajectory.joint_names = list(names)
    for t, q in points:
        p = JointTrajectoryPoint(positions=[float(v) for v in q])
        if velocities:
            p.velocities = [0.0] * len(q)
        seconds_to_duration(t, p.time_from_start)
        g.trajectory.points.append(p)
    for k, v in tol.items():
        setattr(g, k, v)
    return g


@pytest.fixture
def sim(ros_context):
    node = SimNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('robot', value='falling_cat'),
            Parameter('publish_rate', value=200.0),
            Parameter('timestep', value=5e-4),
            Parameter('real_time_factor', value=2.0),
            Parameter('tf_rate', value=5.0),
        ],
    )
    ex = MultiThreadedExecutor(num_threads=2, context=ros_context)
    ex.add_node(node)
    probe = Observer(ros_context, name='fjt_client', diagnostics=False)
    js = []
    probe.node.create_subscription(
        JointState, 'joint_states', lambda m: js.append(np.array(m.position)), sensor_qos()
    )
    probe.js = js
    spin = BackgroundSpin(ex)
    try:
        assert probe.wait(lambda: len(js) > 5, timeout=20)
        yield node, probe
    finally:
        spin.stop(3.0)
        node.stop()
        probe.close()


def _run(probe, ac, goal, feedback=None, timeout=40.0, cancel_after=None):
    fut = ac.send_goal_async(goal, feedback_callback=feedback)
    assert probe.wait(fut.done, timeout=20)
    gh = fut.result()
    assert gh.accepted
    if cancel_after is not None:
        assert probe.wait(lambda: False, timeout=cancel_after) is False
        cf = gh.cancel_goal_async()
        assert probe.wait(cf.done, timeout=20)
    rf = gh.get_result_async()
    assert probe.wait(rf.done, timeout=timeout)
    return rf.result()


def test_follow_joint_trajectory_validates_executes_tolerances_and_cancel(sim):
    node, probe = sim
    R = FJT.Result
    ac = ActionClient(probe.node, FJT, 'joint_trajectory_controller/follow_joint_trajectory')
    assert ac.wait_for_server(timeout_sec=20)

    # bad goals: aborted at once with joint_trajectory_controller's code and a reason
    late = _goal([(0.5, [0.1, 0.1])])
    late.trajectory.header.stamp = Time(sec=0, nanosec=1000)  # ends long before now ...
    # ... once the sim's clock is past it (a loaded machine starts the sim slowly)
    assert probe.wait(lambda: node.get_clock().now().nanoseconds > 1.5e9, timeout=60)
    bad = {
        'not the controller': (R.INVALID_JOINTS, _goal([(1.0, [0.1])], names=['tail'])),
        'more than once': (R.INVALID_JOINTS, _goal([(1.0, [0.1, 0.2])], names=JOINTS[:1] * 2)),
        'missing': (R.INVALID_JOINTS, _goal([(1.0, [0.1])], names=JOINTS[:1])),
        'strictly increasing': (R.INVALID_GOAL, _goal([(1.0, [0.1, 0.1]), (1.0, [0.2, 0.2])])),
        'positions': (R.INVALID_GOAL, _goal([(1.0, [0.1, 0.1, 0.1])], names=JOINTS)),
        'empty trajectory': (R.INVALID_GOAL, _goal([])),
        'in the past': (R.OLD_HEADER_TIMESTAMP, late),
    }
    for needle, (code, goal) in bad.items():
        res = _run(probe, ac, goal)
        assert res.status == GoalStatus.STATUS_ABORTED, needle
        assert res.result.error_code == code, (needle, res.result.error_string)
        assert needle in res.result.error_string and '\n' not in res.result.error_string

    # a cubic goal (positions + zero velocities) executes; the sim's joints end at its last
    # point (measured joint_states); feedback carries desired/actual/error
    feedback = []
    target = [0.5, -0.4]
    tol = [JointTolerance(name=j, position=0.02, velocity=0.05) for j in JOINTS]
    goal = _goal([(0.8, [0.25, -0.2]), (1.6, target)], goal_tolerance=tol)
    goal.goal_time_tolerance = seconds_to_duration(2.0)
    res = _run(probe, ac, goal, feedback=lambda f: feedback.append(f.feedback))
    assert res.status == GoalStatus.STATUS_SUCCEEDED, res.result.error_string
    assert res.result.error_code == R.SUCCESSFUL
    q_end = probe.js[-1]
    print(f'follow_joint_trajectory: measured end {q_end}, goal {target}')
    assert np.max(np.abs(q_end - target)) < 0.02
    assert len(feedback) >= 5
    f = feedback[len(feedback) // 2]
    assert list(f.joint_names) == JOINTS
    err = np.array(f.desired.positions) - np.array(f.actual.positions)
    assert np.allclose(err, f.error.positions)
    assert 0 < np.max(np.abs(f.desired.velocities))
    # the point in use (control_msgs 6, kilted; jazzy's 5.9.0 has no such field) moves on
    # through the trajectory
    if hasattr(f, 'index'):
        index = [x.index for x in feedback]
        assert index == sorted(index) and index[-1] > index[0]
    else:
        assert venv_distro() == 'jazzy'

    # a path through 1.7 rad, beyond the joint limit (1.4 rad) where the sim's joint stops,
    # with a path tolerance of 0.05 rad: PATH_TOLERANCE_VIOLATED
    tight = [JointTolerance(name=j, position=0.05) for j in JOINTS]
    res = _run(probe, ac, _goal([(1.0, [1.7, 0.0]), (2.0, [0.0, 0.0])], path_tolerance=tight))
    assert res.status == GoalStatus.STATUS_ABORTED
    assert res.result.error_code == R.PATH_TOLERANCE_VIOLATED, res.result.error_string

    # a goal beyond the joint limit (1.4 rad): the sim's joint stops it short of the goal
    # tolerance, GOAL_TOLERANCE_VIOLATED once goal_time_tolerance has passed
    far = [JointTolerance(name=j, position=0.01) for j in JOINTS]
    goal = _goal([(1.0, [1.6, 0.0])], goal_tolerance=far)
    goal.goal_time_tolerance = seconds_to_duration(0.5)
    res = _run(probe, ac, goal)
    assert res.result.error_code == R.GOAL_TOLERANCE_VIOLATED, res.result.error_string

    # cancel mid-way: the joints hold near where they were, short of the goal
    res = _run(probe, ac, _goal([(4.0, [-1.0, 1.0])]), cancel_after=1.0)
    assert res.status == GoalStatus.STATUS_CANCELED
    q_cancel = probe.js[-1]
    probe.wait(lambda: False, timeout=1.0)
    q_later = probe.js[-1]
    print(f'cancel: at {q_cancel}, 1 s later {q_later}')
    assert np.max(np.abs(q_later - q_cancel)) < 0.02
    assert math.dist(q_later, [-1.0, 1.0]) > 0.3


def test_trajectory_goals_split_per_controller_and_tolerance_rules():
    """One goal per controller with its joints' columns (as MoveIt splits a plan); each passes
    its controller's validation; JTC's tolerance rule: 0 = default, negative = not checked."""
    t = np.array([0.0, 0.5, 1.0])
    q = np.array([[0.0, 1.0, 2.0], [0.1, 1.1, 2.1], [0.2, 1.2, 2.2]])
    traj = JointTrajectory(['a', 'b', 'c'], t, q, np.zeros_like(q))
    ctrl = {'arm': ['c', 'a'], 'wrist': ['b'], 'idle': ['z']}
    goals = trajectory_goals(traj, ctrl, path_tolerance=0.1, goal_tolerance=0.01, goal_time=0.5)
    assert sorted(goals) == ['arm', 'wrist']  # no goal for a controller without joints of it
    arm = goals['arm'].trajectory
    assert list(arm.joint_names) == ['c', 'a']
    assert [list(p.positions) for p in arm.points] == [[2.0, 0.0], [2.1, 0.1], [2.2, 0.2]]
    assert [e.position for e in goals['wrist'].path_tolerance] == [0.1]
    assert goals['arm'].goal_time_tolerance.nanosec == 500_000_000
    for name, g in goals.items():
        assert validate_trajectory_goal(g.trajectory, ctrl[name], now_ns=10**9) == 0
        back, _ = trajectory_from_msg(g.trajectory, ['a', 'b', 'c'], np.zeros(3))
        cols = [['a', 'b', 'c'].index(j) for j in ctrl[name] if j in 'abc']
        assert np.allclose(back.positions, q[:, cols])
    # the effort feed-forward goes only to effort-capable controllers (JTC rejects it elsewhere)
    assert all(not p.effort for g in goals.values() for p in g.trajectory.points)
    tol = joint_tolerances(
        [JointTolerance(name='a', position=-1.0, velocity=0.3), JointTolerance(name='b')],
        ['a', 'b'],
        (0.05, 0.01, 0.0),
    )
    assert np.allclose(tol, [[0.0, 0.3, 0.0], [0.05, 0.01, 0.0]])


def test_trajectory_messages_carry_accelerations_and_effort():
    """trajectory_to_msg writes every field the trajectory has; a goal with the effort
    feed-forward passes JTC's validation only for an effort command interface."""
    t = np.array([0.0, 0.5, 1.0])
    q = np.array([[0.0, 1.0], [0.1, 1.1], [0.2, 1.2]])
    acc = np.array([[0.0, 0.0], [0.3, -0.3], [0.0, 0.0]])
    eff = np.array([[0.0, 0.0], [1.5, -2.5], [0.0, 0.0]])
    traj = JointTrajectory(['a', 'b'], t, q, np.zeros_like(q), acc, eff)
    msg = trajectory_to_msg(traj)
    assert [list(p.accelerations) for p in msg.points] == acc.tolist()
    assert [list(p.effort) for p in msg.points] == eff.tolist()
    assert all(not p.effort for p in trajectory_to_msg(traj, effort=False).points)
    back, _ = trajectory_from_msg(msg, ['a', 'b'], np.zeros(2))
    np.testing.assert_array_equal(back.efforts, eff)
    np.testing.assert_array_equal(back.accelerations, acc)
    g = trajectory_goals(traj, {'arm': ['a', 'b']}, effort=True)['arm'].trajectory
    assert [list(p.effort) for p in g.points] == eff.tolist()
    with pytest.raises(TrajectoryGoalError, match='effort command interface') as info:
        validate_trajectory_goal(g, ['a', 'b'], now_ns=0)
    assert info.value.code == FJT.Result.INVALID_GOAL
    assert validate_trajectory_goal(g, ['a', 'b'], now_ns=0, effort_interface=True) == 0
    g.points[1].effort = [1.0]
    with pytest.raises(TrajectoryGoalError, match='1 effort for 2 joints'):
        validate_trajectory_goal(g, ['a', 'b'], now_ns=0, effort_interface=True)
    g.points[1].effort = []
    with pytest.raises(TrajectoryGoalError, match='effort given for some points'):
        validate_trajectory_goal(g, ['a', 'b'], now_ns=0, effort_interface=True)
