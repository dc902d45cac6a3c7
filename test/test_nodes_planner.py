"""The planner node end to end, across processes: ``gauge-ros launch sim --robot solo12`` runs the
MuJoCo sim, the estimator, the gauge node and the planner in a child process; this test process
is the client.  Ground truth: the simulator's ``sim/ground_truth`` base attitude."""

import math

import numpy as np
import pytest
from control_msgs.action import FollowJointTrajectory as FJT
from geometry_msgs.msg import Quaternion
from helpers.planner_client import (
    set_planner_params,
    truth_after_rest,
    truth_at_least,
    warm_up_planner,
)
from helpers.ros import angle_deg, launch_sim
from rclpy.action import ActionClient
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes.convert import wxyz_to_quat_msg
from gauge_ros.nodes.observer import Observer
from gauge_ros_interfaces.action import Reorient
from gauge_ros_interfaces.srv import PlanAttitude, SetAngularMomentum

pytestmark = pytest.mark.ros


def _R(wxyz):
    return so3.matrix_from_quat(wxyz)


def _quat_msg(axis, deg):
    """geometry_msgs/Quaternion of a rotation by ``deg`` about ``axis``."""
    return wxyz_to_quat_msg(so3.quat_from_matrix(so3.rotation_about(axis, math.radians(deg))))


@pytest.fixture(scope='module')
def solo_launch():
    launch = launch_sim(['--robot', 'solo12', '--no-record', '--set', 'sim.publish_rate=250.0'])
    yield launch
    rc = launch.stop()
    assert rc == 0, f'launcher exit code {rc}:\n{launch.output(40)}'


def test_service_45deg_yaw_executes_on_the_running_sim(ros_context, solo_launch):
    probe = Observer(ros_context, name='plan_client')
    try:
        cli = probe.node.create_client(PlanAttitude, 'plan_attitude')
        assert cli.wait_for_service(timeout_sec=60.0), (
            f'no plan_attitude service:\n{solo_launch.output()}'
        )
        assert probe.wait(lambda: len(probe.truth) > 20, timeout=60), solo_launch.output()
        warm_up_planner(probe, plan_client=cli)

        # bad requests first: success=false with a reason, the node keeps serving
        def call(req):
            fut = cli.call_async(req)
            assert probe.wait(fut.done, timeout=60)
            return fut.result()

        def request(q=None, duration=3.0, **kw):
            req = PlanAttitude.Request(duration=duration, return_to_start=True, **kw)
            req.target_rotation = _quat_msg([0, 0, 1], 45.0) if q is None else q
            return req

        bad = {
            'zero quaternion': request(Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)),
            'NaN': request(Quaternion(x=float('nan'), y=0.0, z=0.0, w=1.0)),
            'duration': request(duration=-1.0),
            'no_such_joint': request(joints=['no_such_joint']),
            'outside the joint limits': request(start=JointState(name=['FL_HAA'], position=[20.0])),
            'does not fit in': request(duration=0.005),
        }
        for needle, req in bad.items():
            res = call(req)
            assert not res.success and needle in res.message, (needle, res.message)
            assert '\n' not in res.message

        req = PlanAttitude.Request(duration=4.0, return_to_start=True, execute=True)
        req.target_rotation = _quat_msg([0, 0, 1], 45.0)
        R_before = _R(probe.truth[probe.latest_stamp('truth')])
        t_call = probe.latest_stamp('truth')
        fut = cli.call_async(req)
        assert probe.wait(fut.done, timeout=60)
        res = fut.result()
        assert res.success, res.message
        assert res.predicted_error < math.radians(0.01)
        # launch sim hands the planner the sim's servo law: the plan is aimed through it
        assert 'executed through the servo' in res.message, res.message
        assert len(res.trajectory.points) > 10 and len(res.trajectory.joint_names) == 12
        m = FreeFloatingModel.from_robot('solo12')
        assert list(res.trajectory.joint_names) == m.joint_names
        P = np.array([p.positions for p in res.trajectory.points])
        V = np.array([p.velocities for p in res.trajectory.points])
        assert np.all(P >= m.lower) and np.all(P <= m.upper)
        assert np.all(np.abs(V) <= m.velocity_limit)
        assert np.max(np.abs(P[-1] - P[0])) < 1e-6
        # the motion runs on the sim clock; wait until it has ended (+ 1 s)
        end = t_call + int((4.0 + 1.5) * 1e9)
        q_end = truth_at_least(probe, end, timeout=120)
        err = angle_deg(
            R_before.T @ _R(q_end),
            _R([math.cos(math.radians(22.5)), 0, 0, math.sin(math.radians(22.5))]),
        )
        print(f'service 45 deg yaw: sim ground truth ends {err:.4f} deg from the target')
        assert err <= 0.5, f'{err:.3f} deg\n{solo_launch.output()}'
    finally:
        probe.close()


def test_reorient_action_feedback_result_reject_and_cancel(ros_context, solo_launch):
    probe = Observer(ros_context, name='reorient_client')
    held = []
    probe.node.create_subscription(
        JointTrajectory, 'joint_trajectory', lambda m: held.append(len(m.points)), 10
    )
    try:
        ac = ActionClient(probe.node, Reorient, 'reorient')
        assert ac.wait_for_server(timeout_sec=60.0), solo_launch.output()
        warm_up_planner(probe, action_client=ac)
        assert probe.wait(lambda: len(probe.truth) > 20 and len(probe.attitude) > 20, timeout=60)
        # the sim robot is at rest with L = 0: tell the gauge node (it latches L from one imu
        # sample, which on a loaded machine can come from inside the previous motion)
        setL = probe.node.create_client(SetAngularMomentum, 'gauge/set_angular_momentum')
        assert setL.wait_for_service(timeout_sec=30.0)
        f = setL.call_async(SetAngularMomentum.Request())
        assert probe.wait(f.done, timeout=30) and f.result().success
        feedback = []
        goal = Reorient.Goal(duration=3.0, return_to_start=True)
        goal.target_rotation = _quat_msg([1, 0, 0], 20.0)
        R_before = _R(probe.truth[probe.latest_stamp('truth')])
        fut = ac.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback))
        assert probe.wait(fut.done, timeout=60)
        gh = fut.result()
        assert gh.accepted
        # a second goal while one executes is rejected
        fut2 = ac.send_goal_async(goal)
        assert probe.wait(fut2.done, timeout=30)
        assert not fut2.result().accepted
        rfut = gh.get_result_async()
        assert probe.wait(rfut.done, timeout=120), solo_launch.output()
        result = rfut.result().result
        truth_err = angle_deg(
            R_before.T @ _R(probe.truth[probe.latest_stamp('truth')]),
            _R([math.cos(math.radians(10)), math.sin(math.radians(10)), 0, 0]),
        )
        print(
            'reorient 20 deg roll: gauge estimate error '
            f'{math.degrees(result.final_error):.4f} deg, '
            f'ground truth error {truth_err:.4f} deg; {result.message}'
        )
        assert result.success, result.message
        assert math.degrees(result.final_error) < 0.5, result.message + '\n' + solo_launch.output()
        assert truth_err < 0.5
        assert len(feedback) >= 5
        assert feedback[-1].progress == pytest.approx(1.0)
        assert max(f.progress for f in feedback[:3]) < 0.9

        # cancel: the node publishes a one-point trajectory holding the joints
        n_before = len(held)
        fut = ac.send_goal_async(goal)
        assert probe.wait(fut.done, timeout=60)
        gh = fut.result()
        assert gh.accepted
        assert probe.wait(lambda: len(held) > n_before, timeout=30)
        cfut = gh.cancel_goal_async()
        assert probe.wait(cfut.done, timeout=30)
        rfut = gh.get_result_async()
        assert probe.wait(rfut.done, timeout=60)
        assert 'canceled' in rfut.result().result.message
        assert probe.wait(lambda: held and held[-1] == 1, timeout=10), held
    finally:
        probe.close()


def test_reorient_execution_action_follow_joint_trajectory(ros_context, solo_launch):
    """execution=action: the planner sends the plan as a FollowJointTrajectory goal to the
    sim's joint_trajectory_controller (nothing on joint_trajectory) and forwards a cancel
    (the joints hold).  The controller's error code: test_nodes_fjt_planner.py."""
    probe = Observer(ros_context, name='reorient_action_client')
    topic = []
    js = []
    probe.node.create_subscription(JointTrajectory, 'joint_trajectory', topic.append, 10)
    probe.node.create_subscription(
        JointState, 'joint_states', lambda m: js.append(np.array(m.position)), sensor_qos()
    )
    try:
        ac = ActionClient(probe.node, Reorient, 'reorient')
        assert ac.wait_for_server(timeout_sec=60.0), solo_launch.output()
        warm_up_planner(probe, action_client=ac)
        assert probe.wait(lambda: len(probe.truth) > 20 and len(probe.attitude) > 20, timeout=60)
        set_planner_params(probe, execution='action')

        def run(goal, cancel_after=None):
            fut = ac.send_goal_async(goal)
            assert probe.wait(fut.done, timeout=60)
            gh = fut.result()
            assert gh.accepted
            if cancel_after is not None:
                probe.wait(lambda: False, timeout=cancel_after)
                cf = gh.cancel_goal_async()
                assert probe.wait(cf.done, timeout=30)
            rf = gh.get_result_async()
            assert probe.wait(rf.done, timeout=120), solo_launch.output()
            return rf.result().result

        goal = Reorient.Goal(duration=3.0, return_to_start=True)
        goal.target_rotation = _quat_msg([0, 1, 0], 20.0)
        R_before = _R(probe.truth[probe.latest_stamp('truth')])
        n_topic = len(topic)
        result = run(goal)
        truth_err = angle_deg(
            R_before.T @ _R(truth_after_rest(probe)),
            _R([math.cos(math.radians(10)), 0, math.sin(math.radians(10)), 0]),
        )
        print(f'execution=action 20 deg pitch: ground truth error {truth_err:.4f} deg')
        assert result.success, result.message
        assert result.error_code == FJT.Result.SUCCESSFUL
        assert len(topic) == n_topic  # the trajectory went through the action only
        assert truth_err < 0.5

        # cancel is forwarded to the controller: the joints hold short of the plan's end
        result = run(goal, cancel_after=1.0)
        assert 'canceled' in result.message
        probe.wait(lambda: False, timeout=0.3)  # the servos' transient (20 Hz)
        q0 = js[-1]
        probe.wait(lambda: False, timeout=1.0)
        assert np.max(np.abs(js[-1] - q0)) < 0.01
        assert len(topic) == n_topic
    finally:
        set_planner_params(probe, execution='topic')
        probe.close()
