"""A test process as the client of a running planner node: its parameters set over the
``planner/set_parameters`` service, and the simulator's true attitude once the robot rests."""

from __future__ import annotations

from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

__all__ = ["set_planner_params", "truth_after_rest", "truth_at_least", "warm_up_planner"]


def truth_at_least(probe, stamp_ns, timeout):
    """The first ``sim/ground_truth`` attitude (w, x, y, z) the probe holds at or after
    ``stamp_ns`` (waits up to ``timeout`` s, asserts it came)."""
    assert probe.wait(lambda: probe.latest_stamp('truth') >= stamp_ns, timeout=timeout)
    return probe.truth[probe.latest_stamp('truth')]


def truth_after_rest(probe, seconds=1.0):
    """The true attitude ``seconds`` of sim time after the latest one received now (the robot
    is at rest by then, and a probe lagging behind the sim has caught up past the result)."""
    return truth_at_least(probe, probe.latest_stamp('truth') + int(seconds * 1e9), timeout=60)


def set_planner_params(probe, **values):
    """Set the planner node's parameters ``values`` (name=value) and assert each succeeded."""
    cli = probe.node.create_client(SetParameters, 'planner/set_parameters')
    assert cli.wait_for_service(timeout_sec=30.0)
    req = SetParameters.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    )
    fut = cli.call_async(req)
    assert probe.wait(fut.done, timeout=30)
    assert all(r.successful for r in fut.result().results), fut.result().results


def warm_up_planner(probe, plan_client=None, action_client=None, timeout=60.0):
    """Send bad requests (a zero quaternion: refused at once) until one is answered, on the
    ``plan_attitude`` client and/or the ``reorient`` action client: a server that appeared just
    now (the planner's own process offers them once it has its model) may have matched the
    request but not yet the response readers, and DDS drops the first answers then."""
    from geometry_msgs.msg import Quaternion  # noqa: PLC0415 - test helper, ROS only here

    from gauge_ros_interfaces.action import Reorient  # noqa: PLC0415 - as above
    from gauge_ros_interfaces.srv import PlanAttitude  # noqa: PLC0415 - as above

    zero = Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)
    # every request sent stays awaited: on a loaded machine an answer may come after the next
    # request went out, and any answer shows the server's answers now reach this client
    if plan_client is not None:
        req = PlanAttitude.Request(duration=1.0, target_rotation=zero)
        calls = []

        def replied():
            calls.append(plan_client.call_async(req))
            return probe.wait(lambda: any(f.done() for f in calls), 3.0)

        assert probe.wait(replied, timeout), f'plan_attitude: none of {len(calls)} answered'
    if action_client is not None:
        goal = Reorient.Goal(duration=1.0, target_rotation=zero)
        sent, results = [], []

        def answered():
            sent.append(action_client.send_goal_async(goal))
            if not probe.wait(lambda: any(f.done() for f in sent), 3.0):
                return False
            for f in [f for f in sent if f.done()]:
                sent.remove(f)
                gh = f.result()
                if not gh.accepted:
                    return True
                results.append(gh.get_result_async())
            return probe.wait(lambda: any(f.done() for f in results), 10.0)

        assert probe.wait(answered, timeout), f'reorient: no answer ({len(sent)} goals pending)'
