"""The ``reorient`` closed loop's decisions, against a scripted robot (test/helpers/
scripted_robot.py) whose base ends each motion where the test says: the planner node (falling cat
model, in process) corrects by default until the estimate is within ``tolerance`` and only then
reports ``success``; it stops, aborts with the error code and holds the joints when a motion
leaves a larger residual, when the joints do not settle, or when the estimate's rotation is off
the gyro's; it aborts with GOAL_TOLERANCE_VIOLATED when the budget runs out and with
NO_MEASUREMENT (open loop) without any gauge/attitude.  The oracle is the script: the residual
after each motion is known exactly.  The learning (``learn``, the default) finds no payload in a
scripted base motion that turns in proportion to the joint path, which physics does not
explain: the corrections stay on the nominal model and the result says why; without an ``imu``
nothing is learnt and the result says so.  The guards against a growing residual run with
``learn`` false: a motion away from the target is no physics either, and its fit is refused or
accepted by chance."""

import itertools
import math

import pytest
from action_msgs.msg import GoalStatus
from helpers.planner_client import warm_up_planner
from helpers.scripted_robot import ScriptedRobot
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from gauge_ros.gauge import so3
from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes import planner as planner_mod
from gauge_ros.nodes import reorient as reorient_mod
from gauge_ros.nodes.convert import wxyz_to_quat_msg
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.planner import PlannerNode
from gauge_ros_interfaces.action import Reorient

pytestmark = pytest.mark.ros

R = Reorient.Result
_RUNS = itertools.count()
TARGET = math.radians(10.0)
DEG = math.radians(1.0)
NOMINAL = [('learn', False)]  # the corrections on the nominal model, whatever a fit says


def _run(ctx, residuals, truth=None, params=(), hold=False, late_robot=0.0, **robot):
    """One 10 deg roll goal (1.5 s) against the scripted robot; (result, robot).  ``hold``:
    also wait (5 s) for the planner's hold of the joints, which follows the result.
    ``late_robot``: the robot starts (its first joint_states) that many s after the goal."""
    names = FreeFloatingModel.from_robot('falling_cat').joint_names
    # a namespace of its own: the suite's other nodes share the domain (an imu, a sim)
    ns = f'guards_{next(_RUNS)}'
    bot = ScriptedRobot(ctx, names, TARGET, residuals, truth, namespace=ns, **robot)
    planner = PlannerNode(
        context=ctx,
        namespace=ns,
        parameter_overrides=[
            Parameter('urdf_path', value='falling_cat'),
            Parameter('settle_time', value=0.1),
            Parameter('correction_duration', value=1.5),
            Parameter('correction_objective', value='velocity'),
            Parameter('feedback_rate', value=20.0),
            *[Parameter(k, value=v) for k, v in params],
        ],
    )
    # one executor each, as in the launcher (the planner in its own process): a shared
    # MultiThreadedExecutor busy-waits on the ready entities of a group that is running
    executors = [SingleThreadedExecutor(context=ctx) for _ in range(2)]
    executors[0].add_node(bot)
    executors[1].add_node(planner)
    spins = [BackgroundSpin(ex) for ex in executors[1 if late_robot else 0 :]]
    probe = Observer(ctx, name=f'{ns}_client', diagnostics=False)
    try:
        ac = ActionClient(probe.node, Reorient, f'/{ns}/reorient')
        assert ac.wait_for_server(timeout_sec=20)
        assert probe.wait(lambda: planner.model is not None, timeout=20)
        warm_up_planner(probe, action_client=ac)  # DDS drops a new server's first answers
        if not late_robot:
            assert probe.wait(lambda: planner._latest_js() is not None, timeout=20)
        goal = Reorient.Goal(duration=1.5, return_to_start=True)
        goal.target_rotation = wxyz_to_quat_msg(
            so3.quat_from_matrix(so3.rotation_about([1, 0, 0], TARGET))
        )
        fut = ac.send_goal_async(goal)
        assert probe.wait(fut.done, timeout=20)
        gh = fut.result()
        assert gh.accepted
        if late_robot:
            probe.wait(lambda: False, timeout=late_robot)
            spins.append(BackgroundSpin(executors[0]))
        rf = gh.get_result_async()
        assert probe.wait(rf.done, timeout=90)
        res = rf.result()
        if hold:
            probe.wait(lambda: bot.holds >= 1, timeout=5)
        print(
            f'{residuals}: status {res.status}, code {res.result.error_code}: {res.result.message}'
        )
        return res, bot
    finally:
        probe.close()
        for spin in spins:
            spin.stop(3.0)
        planner.destroy_node()
        bot.destroy_node()


def _aborted(res):
    return res.status == GoalStatus.STATUS_ABORTED


def test_default_closes_the_loop_until_within_tolerance(ros_context):
    res, bot = _run(ros_context, [1.0 * DEG, 0.5 * DEG, 0.1 * DEG])
    r = res.result
    assert r.success and r.tolerance_met and r.error_code == R.SUCCESSFUL, r.message
    assert r.corrections == 2 and len(bot.motions) == 3
    assert math.degrees(r.final_error) == pytest.approx(0.1, abs=0.02)
    assert not _aborted(res) and bot.holds == 0


def test_a_goal_before_the_first_joint_states_waits_for_them(ros_context):
    """A robot launched beside its planner: the goal came 1 s before any joint_states (seen
    in the two-robot test under load).  The goal waits for them and runs."""
    res, bot = _run(ros_context, [1.0 * DEG, 0.1 * DEG], late_robot=1.0)
    r = res.result
    assert r.success and r.error_code == R.SUCCESSFUL, r.message
    assert len(bot.motions) == 2


def test_a_goal_without_any_joint_states_is_refused_in_one_line(ros_context, monkeypatch):
    monkeypatch.setattr(planner_mod, 'FIRST_JOINT_STATE_WAIT', 0.5)
    res, bot = _run(ros_context, [1.0 * DEG], late_robot=2.0)
    r = res.result
    assert not r.success and r.error_code == R.INVALID_GOAL
    assert r.message.endswith(
        'no start shape: the request has none and no joint_states arrived yet'
    )
    assert len(bot.motions) == 0


def test_a_refused_fit_leaves_the_model_nominal_and_says_so(ros_context):
    # the scripted base turns in proportion to the joint path, which no payload explains
    res, bot = _run(ros_context, [1.0 * DEG, 0.1 * DEG])
    r = res.result
    assert r.success and r.corrections == 1, r.message
    assert r.learnt_link == '' and r.learnt_mass == 0.0
    assert r.learning.startswith('learning: no payload learnt ('), r.learning
    assert r.learning.endswith('planning on the nominal model') and r.learning in r.message


def test_without_a_gyro_nothing_is_learnt_and_the_loop_still_runs(ros_context):
    res, bot = _run(ros_context, [1.0 * DEG, 0.1 * DEG], imu=False)
    r = res.result
    assert r.success and r.corrections == 1 and len(bot.motions) == 2, r.message
    assert r.learnt_link == ''
    assert r.learning.startswith('no learning: no imu gyro samples'), r.learning
    assert 'from the joints alone' in r.message


def test_budget_runs_out_outside_tolerance_aborts(ros_context):
    res, bot = _run(
        ros_context, [2.0 * DEG, 1.5 * DEG, 1.2 * DEG, 1.0 * DEG], params=[('max_corrections', 2)]
    )
    r = res.result
    assert _aborted(res) and not r.success and not r.tolerance_met
    assert r.error_code == R.GOAL_TOLERANCE_VIOLATED and 'max_corrections' in r.message
    assert r.corrections == 2 and len(bot.motions) == 3
    assert math.degrees(r.final_error) == pytest.approx(1.2, abs=0.02)
    assert f'{math.degrees(r.final_error):.3g} deg' in r.message


def test_open_loop_outside_tolerance_is_not_success(ros_context):
    res, bot = _run(ros_context, [2.0 * DEG], params=[('max_corrections', 0)])
    r = res.result
    assert _aborted(res) and not r.success and r.error_code == R.GOAL_TOLERANCE_VIOLATED
    assert r.corrections == 0 and len(bot.motions) == 1


def test_a_growing_residual_stops_and_holds(ros_context):
    # the guard on the nominal model (a payload learnt from the motion earns one correction:
    # test_nodes_reorient_learning.py); a scripted base motion is no physics, and a fit of it
    # is refused or accepted by chance
    res, bot = _run(ros_context, [2.0 * DEG, 3.0 * DEG, 0.0], params=NOMINAL, hold=True)
    r = res.result
    assert _aborted(res) and not r.success
    assert r.error_code == R.RESIDUAL_GREW and 'grew from 2 to 3 deg' in r.message, r.message
    assert r.corrections == 1 and len(bot.motions) == 2  # no third motion
    assert bot.holds >= 1


def test_a_first_motion_away_from_the_target_stops(ros_context):
    # the estimate ends farther from the target than the start was: nothing is corrected
    # (on the nominal model, as above: once a scripted motion fitted 2.68 kg off the robot)
    res, bot = _run(ros_context, [12.0 * DEG, 0.0], params=NOMINAL)
    assert _aborted(res) and res.result.error_code == R.RESIDUAL_GREW
    assert res.result.corrections == 0 and len(bot.motions) == 1


def test_a_motion_that_does_not_settle_stops_and_holds(ros_context, monkeypatch):
    monkeypatch.setattr(reorient_mod, 'SETTLE_TIMEOUT', 1.0)
    res, bot = _run(ros_context, [2.0 * DEG, 1.0 * DEG, 0.0], unsettled_after=0, hold=True)
    r = res.result
    assert _aborted(res) and not r.success
    assert r.error_code == R.MOTION_NOT_SETTLED and 'did not settle' in r.message
    assert r.corrections == 0 and len(bot.motions) == 1
    assert bot.holds >= 1


def test_an_estimate_off_the_gyro_stops_and_holds(ros_context):
    # the estimate says 9 of 10 deg, the gyro 3: 6 deg apart, over the 3 deg consistency_limit
    res, bot = _run(ros_context, [1.0 * DEG, 0.0], truth=[7.0 * DEG, 0.0], hold=True)
    r = res.result
    assert _aborted(res) and r.error_code == R.ESTIMATE_INCONSISTENT, r.message
    assert 'off the imu gyro' in r.message and r.corrections == 0 and len(bot.motions) == 1
    assert bot.holds >= 1
    # within the limit (1 deg apart) the loop goes on and reaches the target
    res, _ = _run(ros_context, [1.0 * DEG, 0.1 * DEG], truth=[2.0 * DEG, 0.1 * DEG])
    assert res.result.success and res.result.corrections == 1, res.result.message


def test_a_lagging_estimate_is_waited_for(ros_context, monkeypatch):
    # a gauge node working through a backlog: each estimate comes 2.5 s after its stamp, past
    # the settle timeout.  The loop judges each motion on the estimate of the motion's end (1,
    # then 0.05 deg short), not on the latest one to arrive, which is from mid-motion
    monkeypatch.setattr(reorient_mod, 'SETTLE_TIMEOUT', 1.0)
    res, bot = _run(ros_context, [1.0 * DEG, 0.05 * DEG], attitude_lag=2.5)
    r = res.result
    assert res.status == GoalStatus.STATUS_SUCCEEDED and r.success, r.message
    assert r.corrections == 1 and len(bot.motions) == 2
    assert abs(math.degrees(r.final_error) - 0.05) < 1e-3, r.final_error


def test_an_estimate_that_stops_mid_motion_stops_the_loop(ros_context, monkeypatch):
    # the estimate stops in the middle of the first motion: no residual is judged on its
    # mid-motion value; the loop stops, holds the joints and says why
    monkeypatch.setattr(reorient_mod, 'ESTIMATE_STALL', 1.0)
    res, bot = _run(ros_context, [1.0 * DEG, 0.0], attitude_stops=0, hold=True)
    r = res.result
    assert _aborted(res) and r.error_code == R.NO_MEASUREMENT, r.message
    assert 'no gauge/attitude after the motion' in r.message, r.message
    assert r.corrections == 0 and len(bot.motions) == 1
    assert bot.holds >= 1


def test_no_attitude_measurement_is_open_loop_and_says_so(ros_context, monkeypatch):
    monkeypatch.setattr(reorient_mod, 'ESTIMATE_STALL', 1.0)
    res, bot = _run(ros_context, [0.0], attitude=False)
    r = res.result
    assert _aborted(res) and not r.success and r.error_code == R.NO_MEASUREMENT
    assert 'open loop' in r.message and 'gauge/attitude' in r.message
    assert math.isnan(r.final_error) and len(bot.motions) == 1
