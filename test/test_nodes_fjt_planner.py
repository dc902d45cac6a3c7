"""The planner's execution=action route in process against the sim node's
FollowJointTrajectory server, misconfigured on purpose: the planner's controller claims both
joints of the falling cat, the sim's controller only one, so the sim answers INVALID_JOINTS
(joint_trajectory_controller's code) and the planner carries it into the Reorient result."""

import math

import pytest
from control_msgs.action import FollowJointTrajectory as FJT
from rclpy.action import ActionClient
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter

from gauge_ros.gauge import so3
from gauge_ros.nodes.convert import wxyz_to_quat_msg
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.planner import PlannerNode
from gauge_ros.nodes.sim_node import SimNode
from gauge_ros_interfaces.action import Reorient

pytestmark = pytest.mark.ros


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
        ac = ActionClient(probe.node, Reorient, 'reorient')
        assert ac.wait_for_server(timeout_sec=20)
        assert probe.wait(lambda: planner.model is not None, timeout=20)
        assert probe.wait(lambda: planner._latest_js() is not None, timeout=20)
        goal = Reorient.Goal(duration=3.0, return_to_start=True)
        goal.target_rotation = wxyz_to_quat_msg(
            so3.quat_from_matrix(so3.rotation_about([1, 0, 0], math.radians(10.0)))
        )
        fut = ac.send_goal_async(goal)
        assert probe.wait(fut.done, timeout=20)
        gh = fut.result()
        assert gh.accepted
        rf = gh.get_result_async()
        assert probe.wait(rf.done, timeout=40)
        result = rf.result().result
        print(f'misconfigured controller: {result.message}')
        assert not result.success
        assert result.error_code == FJT.Result.INVALID_JOINTS
        assert 'spine_controller' in result.message and 'spine_yaw' in result.message
    finally:
        spin.stop(3.0)
        sim.stop()
        probe.close()
