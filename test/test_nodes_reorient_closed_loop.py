"""Closed-loop ``reorient`` in the MuJoCo sim with a 0.4 kg payload on the base at (0.12, 0.06,
0.04) m that no other node knows of (sim parameter ``payload``), on Solo12 (30 deg of yaw) and on
the hextilt drone arm (10 deg of yaw, with its URDF joint friction and effort limits kept by the
honest sim): the plan of the nominal model misses, the corrections bring the base within the
tolerance.  Judged by the simulator's ``sim/ground_truth``, not by the estimate.  Two closed
loops: on the gauge node's fused estimate (planner ``measure: attitude``; the gauge node runs
``imu_mode: fuse`` with ``imu_rate`` = the sim's 250 Hz, and its filter falls back from the
URDF's gauge prediction to the gyro where the URDF is off, gauge_ros.estimation.fusion) and on
the planner's own integration of the ``imu`` gyro (``measure: imu``).  The fused estimate's
error against the truth over each goal is printed and must stay within 0.1 deg (20+ deg before
the fallback existed).  The corrections are least-effort loops (planner
``correction_objective: effort``, the default), whose area shrinks with the residual, so each
leaves a fixed fraction of it on the hextilt (its URDF friction and effort limits cost 0.13 deg
of the 4.17 deg open-loop miss; the payload the rest); the velocity objective's loops stalled
there near 1 deg (2.67 deg after 3 corrections).  With the planner's ``learn`` (the default) the
first correction is planned on the payload learnt from the first motion
(test/test_nodes_reorient_learning.py): 1 correction each here (2026-12-25: Solo12 3.24 ->
0.001 deg, the hextilt 4.17 -> 0.18 deg by the truth); the bounds below are today's rule's."""

import math

import pytest
from helpers.planner_client import set_planner_params, truth_after_rest
from helpers.ros import angle_deg, attitude_error_deg, launch_sim
from rclpy.action import ActionClient

from gauge_ros.gauge import so3
from gauge_ros.model.robots import resolve_robot
from gauge_ros.nodes.convert import wxyz_to_quat_msg
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.planner import CORRECTION_PARAMS
from gauge_ros_interfaces.action import Reorient
from gauge_ros_interfaces.srv import SetAngularMomentum

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: the planner's default max_corrections (what a user gets)
DEFAULT_MAX_CORRECTIONS = next(p.default for p in CORRECTION_PARAMS if p.name == 'max_corrections')

# robot: (sim payload the nodes do not know, yaw target deg, duration s, correction duration s,
#         the most corrections the default closed loop may need)
CASES = {
    'solo12': ('base_link,0.4,0.12,0.06,0.04', 30.0, 3.0, 2.0, 3),
    # the hextilt's URDF joint friction (0.1 N m) and effort limits (0.3-1 N m) are kept; each
    # correction leaves a share of the residual (4.17 deg open loop)
    'hextilt': ('hextilt__base_link,0.4,0.12,0.06,0.04', 10.0, 6.0, 4.0, 10),
}


def _errors(predicted, truth, t0_ns):
    """[(stamp ns, deg)]: the angle between the estimate and the truth at every common stamp
    >= t0, both relative to their value at the first of them."""
    common = sorted(s for s in predicted.keys() & truth.keys() if s >= t0_ns)
    if not common:
        return []
    P0, T0 = (so3.matrix_from_quat(d[common[0]]) for d in (predicted, truth))
    return [
        (
            s,
            angle_deg(
                P0.T @ so3.matrix_from_quat(predicted[s]), T0.T @ so3.matrix_from_quat(truth[s])
            ),
        )
        for s in common
    ]


def _error_profile(predicted, truth, t0_ns, every_ns=500_000_000):
    """The error (deg, 2 decimals) every ``every_ns`` (:func:`_errors`)."""
    out, next_ns = [], None
    for s, err in _errors(predicted, truth, t0_ns):
        if next_ns is None or s >= next_ns:
            out.append(round(err, 2))
            next_ns = s + every_ns
    return out


def _samples_off(predicted, truth, t0_ns, limit_deg):
    """[(stamp s, deg)] of the samples more than ``limit_deg`` off the truth (:func:`_errors`)."""
    errors = _errors(predicted, truth, t0_ns)
    return [(round(s * 1e-9, 3), round(e, 1)) for s, e in errors if e > limit_deg]


@pytest.mark.parametrize('robot', sorted(CASES))
def test_closed_loop_reorient_beats_open_loop_with_an_unknown_payload(ros_context, robot):
    resolve_robot(robot)  # solo12 is example-robot-data's (pinned): missing, this fails
    payload, target_deg, duration, correction_duration, max_corrections = CASES[robot]
    measures = ('attitude', 'imu') if robot == 'solo12' else ('attitude',)
    launch = launch_sim(
        [
            '--robot',
            robot,
            '--no-record',
            '--set',
            'sim.publish_rate=250.0',
            '--set',
            f'sim.payload={payload}',
            '--set',
            'gauge.imu_rate=250.0',
        ]
    )
    probe = Observer(ros_context, name='closed_loop_client')
    try:
        ac = ActionClient(probe.node, Reorient, 'reorient')
        assert ac.wait_for_server(timeout_sec=60.0), launch.output()
        assert probe.wait(lambda: len(probe.truth) > 20 and len(probe.attitude) > 20, timeout=60)
        R_goal = so3.rotation_about([0, 0, 1], math.radians(target_deg))

        set_L = probe.node.create_client(SetAngularMomentum, 'gauge/set_angular_momentum')
        assert set_L.wait_for_service(timeout_sec=30.0)

        def reorient(max_corrections, measure='attitude'):
            set_planner_params(
                probe,
                max_corrections=max_corrections,
                measure=measure,
                correction_duration=correction_duration,
            )
            # the sim robot is at rest with L = 0 (as test_nodes_planner tells the gauge node)
            f = set_L.call_async(SetAngularMomentum.Request())
            assert probe.wait(f.done, timeout=30) and f.result().success
            goal = Reorient.Goal(duration=duration, return_to_start=True)
            goal.target_rotation = wxyz_to_quat_msg(so3.quat_from_matrix(R_goal))
            feedback = []
            t0 = probe.latest_stamp('truth')
            R0 = so3.matrix_from_quat(probe.truth[t0])
            fut = ac.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback))
            assert probe.wait(fut.done, timeout=60), launch.output()
            assert fut.result().accepted
            rf = fut.result().get_result_async()
            # the sim runs in real time: the plan, then each correction and its settling
            wait_s = 120.0 + max_corrections * (correction_duration + 10.0)
            assert probe.wait(rf.done, timeout=wait_s), launch.output()
            R1 = so3.matrix_from_quat(truth_after_rest(probe))
            # the gauge node's (fused) estimate against the truth over the goal, both from t0
            est_err, n, _ = attitude_error_deg(probe.attitude, probe.truth, t0)
            profile = _error_profile(probe.attitude, probe.truth, t0)
            print(f'estimate error every 0.5 s from the goal start, deg: {profile}')
            # a burst of a few samples falls between the profile's points: count them all
            off = _samples_off(probe.attitude, probe.truth, t0, 1.0)
            print(f'samples more than 1 deg off the truth: {len(off)} {off[:10]}')
            print(
                f'gauge/attitude (imu_mode fuse) vs sim/ground_truth over the goal '
                f'(max_corrections={max_corrections}, measure={measure}): max {est_err:.2f} deg '
                f'({n} samples)'
            )
            # the fused estimate follows the truth although the URDF misses the payload
            assert est_err <= 0.1, f'fused estimate {est_err:.3f} deg off the truth'
            return rf.result().result, angle_deg(R0.T @ R1, R_goal), feedback

        open_res, open_err, _ = reorient(0)
        print(f'open loop: {open_res.message}')
        # open loop misses: not a success, with the code and the measured error
        assert not open_res.success and open_res.corrections == 0
        assert open_res.error_code == Reorient.Result.GOAL_TOLERANCE_VIOLATED, open_res.message
        assert 'max_corrections 0' in open_res.message
        for measure in measures:
            # the planner's default max_corrections (10) and correction_budget: closed loop
            closed_res, closed_err, feedback = reorient(DEFAULT_MAX_CORRECTIONS, measure=measure)
            print(
                f'{robot}, {target_deg:g} deg yaw, unknown 0.4 kg payload: open loop ends '
                f'{open_err:.3f} deg '
                f'from the target (sim ground truth), closed loop (measure={measure}) '
                f'{closed_err:.3f} deg after {closed_res.corrections} correction(s) '
                f'({closed_res.message})'
            )
            errs = [round(math.degrees(f.error), 1) for f in feedback]
            print(f'closed-loop feedback error, deg: {errs}')
            assert closed_res.success, closed_res.message
            assert closed_res.error_code == Reorient.Result.SUCCESSFUL
            assert closed_res.tolerance_met and 1 <= closed_res.corrections <= max_corrections
            # feedback and result travel apart: the last correction's feedback may come after
            n = closed_res.corrections
            probe.wait(lambda fb=feedback, n=n: max(f.corrections for f in fb) >= n, 5)
            assert max(f.corrections for f in feedback) == closed_res.corrections
            assert closed_err <= 0.5, launch.output()
            assert open_err > closed_err
    finally:
        probe.close()
        rc = launch.stop()
        assert rc == 0, f'launcher exit code {rc}:\n{launch.output(40)}'
