"""The planner's execution=action route in process against the sim node's
FollowJointTrajectory server, misconfigured on purpose: the planner's controller claims both
joints of the falling cat, the sim's controller only one, so the sim answers INVALID_JOINTS
(joint_trajectory_controller's code) and the planner carries it into the Reorient result."""

import math

import pytest
from control_msgs.action import FollowJointTrajectory as FJT
from helpers.planner_client import warm_up_planner
from rclpy.action import ActionClient
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.parameter import Parameter

from gauge_ros.gauge import so3
from gauge_ros.nodes import reorient as reorient_mod
from gauge_ros.nodes.convert import wxyz_to_quat_msg
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.planner import PlannerNode
from gauge_ros.nodes.sim_node import SimNode
from gauge_ros_interfaces.action import Reorient

pytestmark = pytest.mark.ros


def _roll_result(probe, planner, duration, timeout, warm_up=False):
    """A ``reorient`` goal of 10 deg about x in ``duration`` s, sent once ``planner`` has its
    model and joint states (``warm_up``: after :func:`warm_up_planner`); its result, within
    ``timeout`` s."""
    ac = ActionClient(probe.node, Reorient, 'reorient')
    assert ac.wait_for_server(timeout_sec=20)
    assert probe.wait(lambda: planner.model is not None, timeout=20)
    assert probe.wait(lambda: planner._latest_js() is not None, timeout=20)
    if warm_up:
        warm_up_planner(probe, action_client=ac)
    goal = Reorient.Goal(duration=duration, return_to_start=True)
    goal.target_rotation = wxyz_to_quat_msg(
        so3.quat_from_matrix(so3.rotation_about([1, 0, 0], math.radians(10.0)))
    )
    fut = ac.send_goal_async(goal)
    assert probe.wait(fut.done, timeout=20)
    gh = fut.result()
    assert gh.accepted
    rf = gh.get_result_async()
    assert probe.wait(rf.done, timeout=timeout)
    return rf.result().result


def test_controller_error_code_reaches_the_reorient_result(ros_context):
    sim = SimNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('robot', value='falling_cat'),
            Parameter('publish_rate', value=200.0),
            Parameter('timestep', value=5e-4),
            Parameter('tf_rate', value=5.0),
            Parameter('controller_name', value='spine_controller'),
            Parameter('controller_joints', value=['spine_pitch']),
        ],
    )
    planner = PlannerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('execution', value='action'),
            Parameter('controllers', value=['spine_controller']),
            Parameter('controller_joints.spine_controller', value=['spine_pitch', 'spine_yaw']),
        ],
    )
    assert planner.controllers == {'spine_controller': ['spine_pitch', 'spine_yaw']}
    ex = MultiThreadedExecutor(num_threads=2, context=ros_context)
    ex.add_node(sim)
    ex.add_node(planner)
    probe = Observer(ros_context, name='fjt_planner_client', diagnostics=False)
    spin = BackgroundSpin(ex)
    try:
        result = _roll_result(probe, planner, duration=3.0, timeout=40)
        print(f'misconfigured controller: {result.message}')
        assert not result.success
        assert result.error_code == FJT.Result.INVALID_JOINTS
        assert 'spine_controller' in result.message and 'spine_yaw' in result.message
    finally:
        spin.stop(3.0)
        sim.stop()
        probe.close()


@pytest.mark.parametrize('lost', ['goal response', 'result'])
def test_a_lost_response_is_seen_ending_on_the_status_topic(ros_context, monkeypatch, lost):
    """DDS drops a service response until its reader has matched (seen under load: the plan
    executed to the target, and the motion "did not settle" because no result came).  Here the
    planner never sees the sim controller's goal response, or its result: the goal's end on the
    action's status topic settles the motion, and the result is judged on the measurement (the
    sim's imu gyro, ``measure: imu``, open loop) instead of MOTION_NOT_SETTLED."""
    dropped = []
    if lost == 'goal response':
        monkeypatch.setattr(
            reorient_mod.ControllerGoals, '_on_response', lambda s, c, f: dropped.append(c)
        )
    else:
        monkeypatch.setattr(
            reorient_mod.ControllerGoals, '_on_result', lambda s, c, f: dropped.append(c)
        )
    monkeypatch.setattr(reorient_mod, 'SETTLE_TIMEOUT', 3.0)
    sim = SimNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('robot', value='falling_cat'),
            Parameter('publish_rate', value=200.0),
            Parameter('timestep', value=5e-4),
            Parameter('tf_rate', value=5.0),
            Parameter('controller_name', value='spine_controller'),
        ],
    )
    planner = PlannerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('execution', value='action'),
            Parameter('controllers', value=['spine_controller']),
            Parameter('use_sim_time', value=True),  # the sim's stamps, as the launcher sets
            Parameter('measure', value='imu'),
            Parameter('max_corrections', value=0),
            Parameter('settle_time', value=0.2),
        ],
    )
    executors = [SingleThreadedExecutor(context=ros_context) for _ in range(2)]
    executors[0].add_node(sim)
    executors[1].add_node(planner)
    spins = [BackgroundSpin(ex) for ex in executors]
    probe = Observer(ros_context, name='fjt_lost_client', diagnostics=False)
    try:
        result = _roll_result(probe, planner, duration=2.0, timeout=60, warm_up=True)
        print(f'lost {lost}: {result.message}')
        assert dropped == ['spine_controller']
        assert result.error_code != Reorient.Result.MOTION_NOT_SETTLED, result.message
        assert result.error_code in (
            Reorient.Result.SUCCESSFUL,
            Reorient.Result.GOAL_TOLERANCE_VIOLATED,
        ), result.message
        # the plan executed: the gyro saw the base turn by about the target
        assert math.degrees(result.final_error) < 2.0, result.message
    finally:
        for spin in spins:
            spin.stop(3.0)
        sim.stop()
        probe.close()
        planner.destroy_node()
        sim.destroy_node()
