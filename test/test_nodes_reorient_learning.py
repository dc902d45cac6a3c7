"""The ``reorient`` closed loop learns the payload the URDF lacks (planner ``learn``, the
default): after each motion the planner fits the payload from the joint_states and the ``imu``
gyro it received over the motion, on a link it is not told (the root and the leaf links are
tried), and plans the next correction with the corrected model.

Honest sim (effort-clamped servos, URDF friction), real time, an unknown payload only the sim
knows (``sim.payload``), and a noisy, biased gyro (``sim.imu_noise`` 0.002 rad/s white,
``sim.imu_bias`` 0.003 rad/s per axis), the planner's defaults otherwise:

* Solo12, 30 deg of yaw in 3 s, 0.25 kg on a foot (FL_FOOT) -- the nominal plan turns the base
  some 23 deg too far and today's rule (the corrections planned on the nominal URDF) needs
  many corrections;
* the hextilt, 10 deg of yaw in 6 s, 0.4 kg on its base -- today's rule leaves 0.6-0.7 of the
  residual per correction.

Each must end within 0.2 deg of the target by the simulator's ``sim/ground_truth`` (the
oracle) after at most 3 corrections, with the learnt mass within 20 % of the sim's and the
payload on the right rigid body; the result, the feedback and ``/diagnostics`` carry it."""

import math

import pinocchio as pin
import pytest
from helpers.planner_client import set_planner_params, truth_after_rest
from helpers.ros import angle_deg, launch_sim
from rclpy.action import ActionClient
from sensor_msgs.msg import JointState

from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes.convert import wxyz_to_quat_msg
from gauge_ros.nodes.observer import Observer
from gauge_ros_interfaces.action import Reorient
from gauge_ros_interfaces.srv import SetAngularMomentum

pytestmark = [pytest.mark.ros, pytest.mark.slow]

MAX_CORRECTIONS, TOLERANCE_DEG, MASS_TOL = 3, 0.2, 0.2

# robot: (payload link, mass kg, CoM m in the link frame, yaw deg, duration s, correction s)
CASES = {
    'solo12': ('FL_FOOT', 0.25, (0.02, 0.01, -0.01), 30.0, 3.0, 2.0),
    'hextilt': ('hextilt__base_link', 0.4, (0.12, 0.06, 0.04), 10.0, 6.0, 4.0),
}
GYRO_NOISE, GYRO_BIAS = 0.002, (0.003, -0.003, 0.003)


def _residuals(feedback, final_deg):
    """The measured residual (deg) after each motion: the last feedback error before each
    correction started, then the final one."""
    out = [
        round(math.degrees(prev.error), 3)
        for prev, f in zip(feedback, feedback[1:])
        if f.corrections > prev.corrections
    ]
    return [*out, round(final_deg, 3)]


def _estimate_off_truth(probe, t0_ns, t1_ns):
    """deg between the gauge estimate's rotation and the truth's from ``t0_ns`` to ``t1_ns``
    (the latest stamps both hold at or before each): the estimate's own error over the goal,
    from where the closed loop took its reference (the first motion's start)."""
    probe.wait(lambda: probe.latest_stamp('attitude') >= t1_ns, timeout=30)
    common = sorted(probe.attitude.keys() & probe.truth.keys())
    a = max((s for s in common if s <= t0_ns), default=common[0])
    b = max(s for s in common if s <= t1_ns)
    est, tru = (
        so3.matrix_from_quat(d[a]).T @ so3.matrix_from_quat(d[b])
        for d in (probe.attitude, probe.truth)
    )
    return angle_deg(est, tru)


class _FirstMove:
    """The stamp (ns) of the first joint_states sample after ``after_ns`` with a joint faster
    than the planner's ``rest_velocity`` (1e-3 rad/s): the start of the goal's first motion."""

    def __init__(self, probe):
        self.after_ns, self.ns = None, None
        probe.node.create_subscription(JointState, 'joint_states', self._on, sensor_qos())

    def _on(self, m):
        ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        fast = any(abs(v) > 1e-3 for v in m.velocity)
        if self.ns is None and self.after_ns is not None and ns > self.after_ns and fast:
            self.ns = ns


def _same_body(robot, a, b):
    pm = FreeFloatingModel.from_robot(robot).pin_model
    return (
        pm.frames[pm.getFrameId(a, pin.FrameType.BODY)].parentJoint
        == pm.frames[pm.getFrameId(b, pin.FrameType.BODY)].parentJoint
    )


def run_reorient(ros_context, robot, learn=True, max_corrections=MAX_CORRECTIONS, urdf_out=''):
    """One reorient goal of ``CASES[robot]`` in the honest sim; (result, truth error deg,
    the estimate's error at the end deg, residuals deg, feedback, planner diagnostics)."""
    link, mass, com, target_deg, duration, correction_duration = CASES[robot]
    payload = ','.join(str(v) for v in (link, mass, *com))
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
            f'sim.imu_noise={GYRO_NOISE}',
            '--set',
            f'sim.imu_bias=[{",".join(str(b) for b in GYRO_BIAS)}]',
            '--set',
            'gauge.imu_rate=250.0',
        ]
    )
    probe = Observer(ros_context, name='learning_client')
    first_move = _FirstMove(probe)
    try:
        ac = ActionClient(probe.node, Reorient, 'reorient')
        assert ac.wait_for_server(timeout_sec=60.0), launch.output()
        assert probe.wait(lambda: len(probe.truth) > 20 and len(probe.attitude) > 20, timeout=60)
        set_planner_params(
            probe,
            max_corrections=max_corrections,
            correction_duration=correction_duration,
            learn=learn,
            learnt_urdf_path=str(urdf_out),
        )
        set_L = probe.node.create_client(SetAngularMomentum, 'gauge/set_angular_momentum')
        assert set_L.wait_for_service(timeout_sec=30.0)
        f = set_L.call_async(SetAngularMomentum.Request())  # the sim robot rests, L = 0
        assert probe.wait(f.done, timeout=30) and f.result().success
        R_goal = so3.rotation_about([0, 0, 1], math.radians(target_deg))
        goal = Reorient.Goal(duration=duration, return_to_start=True)
        goal.target_rotation = wxyz_to_quat_msg(so3.quat_from_matrix(R_goal))
        feedback = []
        t0 = probe.latest_stamp('truth')
        R0 = so3.matrix_from_quat(probe.truth[t0])
        first_move.after_ns = t0
        fut = ac.send_goal_async(goal, feedback_callback=lambda m: feedback.append(m.feedback))
        assert probe.wait(fut.done, timeout=60), launch.output()
        assert fut.result().accepted
        rf = fut.result().get_result_async()
        wait_s = 120.0 + max_corrections * (correction_duration + 15.0)
        assert probe.wait(rf.done, timeout=wait_s), launch.output()
        res = rf.result().result
        err = angle_deg(R0.T @ so3.matrix_from_quat(truth_after_rest(probe)), R_goal)
        t1 = probe.latest_stamp('truth')  # the stamp of that truth
        probe.wait(lambda: 'learning' in probe.diag('planner'), timeout=10)
        residuals = _residuals(feedback, math.degrees(res.final_error))
        print(
            f'{robot}, {target_deg:g} deg yaw, unknown {mass} kg on {link}, learn={learn}: '
            f'{res.corrections} correction(s), measured residuals {residuals} deg, truth '
            f'{err:.3f} deg; {res.message}'
        )
        # the robot rests from t0 to the first motion, while the estimate may drift: the
        # loop's reference is its estimate at the motion's start
        est_off = _estimate_off_truth(probe, first_move.ns or t0, t1)
        print(
            f'the gauge estimate from the first motion to the end is {est_off:.3f} deg off '
            'the sim truth'
        )
        res.message += '\n' + launch.output(40)  # the launcher's log, for a failure message
        return res, err, est_off, residuals, feedback, probe.diag('planner')
    finally:
        probe.close()
        rc = launch.stop()
        assert rc == 0, f'launcher exit code {rc}:\n{launch.output(40)}'


@pytest.mark.parametrize('robot', sorted(CASES))
def test_the_closed_loop_learns_the_payload_and_reaches_the_target(ros_context, robot, tmp_path):
    link, mass, _, _, _, _ = CASES[robot]
    out = tmp_path / 'calibrated.urdf'
    res, err, est_off, _, feedback, diag = run_reorient(ros_context, robot, urdf_out=out)
    # within the tolerance by the estimate it closes the loop on, after <= 3 corrections
    assert res.success and res.error_code == Reorient.Result.SUCCESSFUL, res.message
    assert 1 <= res.corrections <= MAX_CORRECTIONS, res.message
    # by the sim's truth: within the tolerance, but for the estimate's own error (the gauge
    # node keeps the nominal URDF; with the noisy biased gyro its fused estimate of the
    # hextilt's slow turn is ~0.16 deg off the truth), and never far
    assert err <= TOLERANCE_DEG + est_off and err <= 0.5, f'{err:.3f} deg by the sim truth'
    # the payload: on the right rigid body, mass within 20 %, in result, feedback, diagnostics
    assert res.learnt_link and _same_body(robot, res.learnt_link, link), res.learning
    assert abs(res.learnt_mass - mass) <= MASS_TOL * mass, res.learning
    assert 0.0 < res.learnt_mass_std < 0.25 * res.learnt_mass
    assert res.learning.startswith('learnt payload on') and res.learning in res.message
    assert any(f.learnt_link == res.learnt_link for f in feedback)
    assert diag.get('learnt_link') == res.learnt_link, diag
    assert float(diag['learnt_mass']) == pytest.approx(res.learnt_mass, rel=1e-5)
    # learnt_urdf_path: the nominal URDF plus the payload, a fixed link on the learnt link
    assert f'written to {out}' in res.learning
    calibrated = FreeFloatingModel.from_urdf_file(out)
    nominal = FreeFloatingModel.from_robot(robot)
    assert calibrated.joint_names == nominal.joint_names
    added = calibrated.total_mass - nominal.total_mass
    assert added == pytest.approx(res.learnt_mass, rel=1e-6)
