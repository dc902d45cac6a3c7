"""The planner's FollowJointTrajectory goals (``execution: action``) and a cancel that comes
before a controller has answered its goal: the goal is canceled as soon as its response comes,
so the joints hold instead of running the whole plan (seen: with the servo-aware aim the plan
took about 1 s, a client's cancel 1 s after acceptance reached the planner while the goal was
in flight, and the joints went on to the plan's end).

The controllers are fakes that record what they were asked: no ROS graph, no timing."""

from __future__ import annotations

import numpy as np
from rclpy.task import Future

from gauge_ros.nodes.reorient import ControllerGoals
from gauge_ros.trajectory import JointTrajectory


class _Handle:
    """A goal handle as rclpy's ClientGoalHandle offers it to ControllerGoals."""

    def __init__(self) -> None:
        self.accepted = True
        self.cancels = 0
        self.result = Future()

    def cancel_goal_async(self) -> Future:
        self.cancels += 1
        return Future()

    def get_result_async(self) -> Future:
        return self.result


class _Client:
    def __init__(self) -> None:
        self.sent: list[Future] = []

    def send_goal_async(self, goal, goal_uuid=None) -> Future:
        fut = Future()
        self.sent.append(fut)
        return fut


class _Node:
    path_tolerance = goal_tolerance = goal_time_tolerance = 0.0
    send_effort = False

    def __init__(self) -> None:
        self.clients = {'arm': _Client(), 'legs': _Client()}

    def controller_map(self):
        return {'arm': ['a'], 'legs': ['b']}

    def fjt_client(self, controller):
        return self.clients[controller]

    def fjt_goal_status(self, controller, uid):
        return None


def _trajectory() -> JointTrajectory:
    t = np.array([0.0, 1.0])
    return JointTrajectory(['a', 'b'], t, np.array([[0.0, 0.0], [0.1, 0.2]]))


def test_a_cancel_before_the_goal_response_cancels_the_goal_when_it_comes():
    node = _Node()
    goals = ControllerGoals(node, _trajectory())  # type: ignore[arg-type]
    arm, legs = _Handle(), _Handle()
    node.clients['arm'].sent[0].set_result(arm)  # the arm answered before the cancel
    goals.cancel()
    assert arm.cancels == 1
    node.clients['legs'].sent[0].set_result(legs)  # the legs' answer comes after it
    assert legs.cancels == 1
    assert not goals.settled()  # neither has its result yet


def test_without_a_cancel_an_answered_goal_runs():
    node = _Node()
    ControllerGoals(node, _trajectory())  # type: ignore[arg-type]
    arm = _Handle()
    node.clients['arm'].sent[0].set_result(arm)
    assert arm.cancels == 0
