"""Bad input to the live nodes: each kind is counted on /diagnostics and the node keeps working.

Kinds: NaN positions, unknown joint names, arrays of mismatched length, stamps going
backwards, a missing robot_description (the node waits and says so), a robot_description
that changes while running (the model is rebuilt) and one that is broken (counted, the
previous model kept).  After every bad message a good one must still produce an attitude.
Also the services (gauge/reset, gauge/set_angular_momentum) and the imu latch, against the
closed form of a torque-free rigid rotation about a principal axis, and the planner's refusal
of requests over its caps (``max_trajectory_values``, ``max_planning_time``) on the service
and the action, after which it plans the next request.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from helpers.node_inputs import Nodes, mujoco_locked_inertia, rigid_rotation_check
from helpers.planner_client import set_planner_params
from helpers.ros import joint_state as js
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.model.robots import resolve_robot
from gauge_ros.nodes.convert import array_to_vector3, ns_to_stamp, stamp_to_ns, wxyz_to_quat_msg
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.planner import PlannerNode
from gauge_ros.nodes.shape_estimator import ShapeEstimatorNode
from gauge_ros_interfaces.action import Reorient
from gauge_ros_interfaces.msg import ShapeState
from gauge_ros_interfaces.srv import PlanAttitude, SetAngularMomentum

pytestmark = pytest.mark.ros

CAT = Path(resolve_robot('falling_cat')).read_text()
PLANAR = Path(resolve_robot('planar_three_link')).read_text()


@pytest.fixture
def gauge_alone(ros_context):

    # strict_joints: a name the URDF lacks is a bad message (the default skips it, see
    # test_nodes_unknown_joints.py)
    nodes = Nodes(ros_context, [GaugeNode], [('use_imu', False), ('strict_joints', True)])
    probe = Observer(ros_context)
    probe.wait(lambda: probe.pub_js.get_subscription_count() > 0, timeout=10)
    yield nodes.nodes[0], probe
    probe.close()
    nodes.close()


def _count(probe, kind):
    return int(probe.diag('gauge').get(f'bad.{kind}', 0))


def _attitude_after(probe, msg, timeout=10.0):
    """Publish a good message; True when its attitude comes back (the node is alive)."""
    stamp = stamp_to_ns(msg.header.stamp)
    probe.pub_js.publish(msg)
    return probe.wait(lambda: stamp in probe.attitude, timeout=timeout)


def test_gauge_node_counts_each_bad_message_kind_and_keeps_running(gauge_alone):
    node, probe = gauge_alone
    names = ['spine_pitch', 'spine_yaw']
    # 1. no robot_description yet: it waits, says so, counts joint_states it cannot use
    assert probe.wait(
        lambda: 'waiting for the robot model' in probe.diag('gauge').get('message', '')
    )
    probe.pub_js.publish(js(names, [0.1, 0.2], [0, 0], t=1.0))
    assert probe.wait(lambda: _count(probe, 'no_robot_description') >= 1)
    assert not probe.attitude
    # robot_description arrives (transient_local topic): model built, good samples flow

    probe.pub_desc.publish(String(data=CAT))
    assert probe.wait(lambda: node.models.model is not None, timeout=10)
    assert _attitude_after(probe, js(names, [0.1, 0.2], [0.3, 0.0], t=2.0))
    # the report names the model it built and, with no new bad message, is back to OK
    assert probe.wait(
        lambda: (
            probe.diag('gauge').get('level') == 0
            and probe.diag('gauge')['message'] == 'ok'
            and probe.diag('gauge').get('model', '').startswith('2 joints, ')
        )
    ), probe.diag('gauge')

    cat = FreeFloatingModel.from_urdf_string(CAT)
    assert probe.diag('gauge')['model'] == (
        f'2 joints, {cat.total_mass:.4g} kg, reference frame {cat.reference_frame} '
        '(topic robot_description)'
    )
    assert probe.diag('gauge')['model_builds'] == '1'

    t = [2.0]

    def nxt(dt=0.01):
        t[0] += dt
        return t[0]

    cases = [  # built one at a time: each with a fresh, increasing stamp
        ('nan', lambda: js(names, [math.nan, 0.2], [0, 0], t=nxt())),
        ('nan', lambda: js(names, [0.1, 0.2], [0.0, math.inf], t=nxt())),
        ('unknown_joint', lambda: js(['spine_pitch', 'tail'], [0.1, 0.2], [0, 0], t=nxt())),
        ('length_mismatch', lambda: js(names, [0.1], [0, 0], t=nxt())),
        ('length_mismatch', lambda: js(names, [0.1, 0.2], [0.0], t=nxt())),
    ]
    for kind, make in cases:
        before = _count(probe, kind)
        probe.pub_js.publish(make())
        assert probe.wait(lambda kind=kind, before=before: _count(probe, kind) > before), (
            f'{kind} not counted: {probe.diag("gauge")}'
        )
        assert _attitude_after(probe, js(names, [0.1, 0.2], [0.3, 0.0], t=nxt())), (
            f'dead after {kind}'
        )
    # stamps going backwards (and repeating)
    last = t[0]
    probe.pub_js.publish(js(names, [0.1, 0.2], [0, 0], t=last - 0.5))
    assert probe.wait(lambda: _count(probe, 'stamp_backwards') >= 1)
    probe.pub_js.publish(js(names, [0.1, 0.2], [0, 0], t=last))
    assert probe.wait(lambda: _count(probe, 'stamp_repeated') >= 1)
    assert _attitude_after(probe, js(names, [0.1, 0.2], [0.3, 0.0], t=nxt()))
    d = probe.diag('gauge')
    assert int(d['bad_messages']) == 8  # 1 without model + 5 content + 2 stamps
    # the first bad message of a kind is reported at once, as WARN (level 1) naming the kinds
    warned = [
        r
        for r in probe.diag_reports('gauge')
        if r['level'] == 1 and 'stamp_repeated=1' in r['message']
    ]
    assert warned and 'bad messages since last report' in warned[0]['message'], probe.diag_reports(
        'gauge'
    )[-5:]
    # with only good messages since, the next periodic report is OK (level 0) again
    assert probe.wait(
        lambda: probe.diag('gauge')['level'] == 0 and probe.diag('gauge')['bad_messages'] == '8'
    ), probe.diag('gauge')
    assert probe.diag('gauge')['message'] == 'ok'

    # 2. robot_description changes while running: rebuilt, new joints accepted, old rejected
    probe.pub_desc.publish(String(data=PLANAR))
    assert probe.wait(lambda: node.models.builds == 2, timeout=10)
    assert probe.wait(lambda: probe.diag('gauge').get('model_builds') == '2')
    planar = ['left_joint', 'right_joint']
    assert _attitude_after(probe, js(planar, [0.2, -0.2], [0.1, 0.1], t=nxt()))
    before = _count(probe, 'unknown_joint')
    probe.pub_js.publish(js(names, [0.1, 0.2], [0, 0], t=nxt()))
    assert probe.wait(lambda: _count(probe, 'unknown_joint') > before)

    # 3. a broken robot_description: counted, the previous (planar) model is kept
    probe.pub_desc.publish(String(data='<robot name="broken"><link name='))
    assert probe.wait(lambda: _count(probe, 'bad_robot_description') >= 1, timeout=10)
    assert node.models.model is not None and node.models.model.joint_names == planar
    assert _attitude_after(probe, js(planar, [0.3, -0.2], [0.1, 0.1], t=nxt()))
    assert 'not valid XML' in probe.diag('gauge').get('last.bad_robot_description', ''), probe.diag(
        'gauge'
    )


def test_shape_estimator_counts_bad_messages(ros_context):
    nodes = Nodes(ros_context, [ShapeEstimatorNode], [('robot_description', CAT)])
    probe = Observer(ros_context)
    got = []
    probe.node.create_subscription(ShapeState, 'shape_state', got.append, sensor_qos())
    try:
        assert probe.wait(lambda: probe.pub_js.get_subscription_count() > 0, timeout=10)
        names = ['spine_pitch', 'spine_yaw']
        probe.pub_js.publish(js(names, [math.nan, 0.0], [0, 0], t=1.0))
        probe.pub_js.publish(js(['nope'], [0.0], t=1.1))
        probe.pub_js.publish(js(names, [0.0], t=1.2))
        probe.pub_js.publish(js(names, [0.4, 0.1], [0.5, 0.0], t=1.3))
        probe.pub_js.publish(js(names, [0.4, 0.1], [0.5, 0.0], t=1.0))
        kinds = ('nan', 'unknown_joint', 'length_mismatch', 'stamp_backwards')
        assert probe.wait(
            lambda: all(int(probe.diag('shape_estimator').get(f'bad.{k}', 0)) >= 1 for k in kinds),
            timeout=10,
        ), probe.diag('shape_estimator')
        assert probe.wait(lambda: len(got) == 1)
        m = got[0]
        # the published I^S against MuJoCo's own reading of the URDF (an independent parser and
        # inertia handling): sum over bodies of R_b I_b R_b^T + m_b (|r|^2 1 - r r^T), r = x_b - c
        I, total_mass = mujoco_locked_inertia(CAT, names, [0.4, 0.1])
        assert np.allclose(np.array(m.locked_inertia).reshape(3, 3), I, rtol=1e-9, atol=1e-12)
        mass = np.array([b.mass for b in m.bodies])
        s = np.array([[b.position.x, b.position.y, b.position.z] for b in m.bodies])
        assert mass.sum() == pytest.approx(total_mass, rel=1e-12)
        assert np.allclose(mass @ s, 0.0, atol=1e-12)  # s^j relative to the total CoM
        # I^S >= the point-mass part sum m (|s|^2 1 - s s^T) (eq. (27)); the rest is body inertia
        Ipm = sum(mi * (si @ si * np.eye(3) - np.outer(si, si)) for mi, si in zip(mass, s))
        assert np.all(np.linalg.eigvalsh(I - Ipm) > -1e-12)
    finally:
        probe.close()
        nodes.close()


def test_services_and_imu_set_the_angular_momentum(ros_context):
    """set_angular_momentum / imu latch / reset, checked against a steady rigid rotation."""
    model = FreeFloatingModel.from_urdf_string(CAT)
    I = model.locked_inertia(np.zeros(2))
    evals, evecs = np.linalg.eigh(I)
    axis = evecs[:, 0]  # a principal axis: rotation about it is steady
    nodes = Nodes(
        ros_context,
        [GaugeNode],
        [('robot_description', CAT), ('use_imu', True), ('imu_mode', 'latch')],
    )
    node = nodes.nodes[0]
    probe = Observer(ros_context)
    imu_pub = probe.node.create_publisher(Imu, 'imu', 10)
    try:
        assert probe.wait(
            lambda: (
                probe.pub_js.get_subscription_count() > 0 and imu_pub.get_subscription_count() > 0
            ),
            timeout=10,
        )
        # imu: body rate w0 about the principal axis -> L = I w0, then steady rotation at w0
        w0 = 0.8 * axis
        imu = Imu()
        # stamped as the first joint sample below: the latch pairs them by stamp
        ns_to_stamp(1_000_000_000, imu.header.stamp)
        array_to_vector3(w0, imu.angular_velocity)
        imu_pub.publish(imu)
        assert probe.wait(lambda: node.imu_omega is not None)
        err = rigid_rotation_check(node, probe, 1.0, w0)
        assert err < 1e-6, err
        assert np.allclose(node.integrator.angular_momentum, I @ w0, rtol=1e-9)
        assert probe.wait(lambda: probe.diag('gauge').get('imu_latched') == 'True')

        # service: L along the principal axis in the inertial frame
        cli = probe.node.create_client(SetAngularMomentum, 'gauge/set_angular_momentum')
        assert cli.wait_for_service(timeout_sec=10)
        R_now = node.integrator.R
        L = 0.05 * (R_now @ axis)  # inertial, along the body's principal axis now
        req = SetAngularMomentum.Request(angular_momentum=array_to_vector3(L))
        fut = cli.call_async(req)
        assert probe.wait(lambda: fut.done(), timeout=10) and fut.result().success
        err = rigid_rotation_check(node, probe, 3.0, 0.05 * axis / evals[0])
        assert err < 1e-6, err

        # body_frame=true: the same vector read in the current reference frame
        req = SetAngularMomentum.Request(
            body_frame=True, angular_momentum=array_to_vector3(-0.03 * axis)
        )
        fut = cli.call_async(req)
        assert probe.wait(lambda: fut.done(), timeout=10) and fut.result().success
        err = rigid_rotation_check(node, probe, 5.0, -0.03 * axis / evals[0])
        assert err < 1e-6, err

        # reset: attitude back to the identity at the next sample
        rcli = probe.node.create_client(Trigger, 'gauge/reset')
        assert rcli.wait_for_service(timeout_sec=10)
        fut = rcli.call_async(Trigger.Request())
        assert probe.wait(lambda: fut.done(), timeout=10) and fut.result().success
        # with use_imu the reset re-latches L from the next imu sample (here: at rest)
        imu = Imu()
        ns_to_stamp(7_000_000_000, imu.header.stamp)
        imu_pub.publish(imu)
        assert probe.wait(lambda: node.imu_samples)
        m = js(['spine_pitch', 'spine_yaw'], [0, 0], [0, 0], t=7.0)
        assert _attitude_after(probe, m)
        assert np.allclose(node.integrator.angular_momentum, 0.0)
        q = probe.attitude[7_000_000_000]
        assert abs(abs(q[0]) - 1.0) < 1e-12
    finally:
        probe.close()
        nodes.close()


def test_planner_refuses_requests_over_its_caps_and_keeps_planning(ros_context):
    """Issue 23 item 6: a 1e9 s request asked for 373 GiB.  The service and the action refuse
    it in one line naming max_trajectory_values (5e10 points x 2 joints at 50 Hz), a plan past
    max_planning_time is refused naming that cap, and the next request plans (2 s at 50 Hz:
    ceil(2 x 50) + 1 = 101 points)."""
    nodes = Nodes(ros_context, [PlannerNode], [('urdf_path', 'falling_cat')])
    planner = nodes.nodes[0]
    probe = Observer(ros_context, commands=False, diagnostics=False, planner_clients=True)
    start = JointState(name=['spine_pitch', 'spine_yaw'], position=[0.0, 0.0])
    target = wxyz_to_quat_msg(so3.quat_from_matrix(so3.rotation_about([1, 0, 0], 0.3)))

    def call(duration):
        req = PlanAttitude.Request(
            target_rotation=target, duration=duration, start=start, return_to_start=True
        )
        res = probe.wait_future(probe.plan.call_async(req), 60)
        assert res is not None, 'plan_attitude did not answer'
        assert '\n' not in res.message, res.message
        return res

    try:
        assert probe.plan.wait_for_service(timeout_sec=20)
        assert probe.reorient.wait_for_server(timeout_sec=20)
        assert probe.wait(lambda: planner.model is not None, timeout=20)
        res = call(1e9)
        assert not res.success
        assert (
            'duration 1e+09 s at 50 Hz is 5e+10 points x 2 joints = 1e+11 trajectory values, '
            'over max_trajectory_values 1e+07' in res.message
        ), res.message
        res = call(2.0)
        assert res.success, res.message
        assert len(res.trajectory.points) == 101

        goal = Reorient.Goal(target_rotation=target, duration=1e9, start=start)
        goal.return_to_start = True
        gh = probe.wait_future(probe.reorient.send_goal_async(goal), 20)
        assert gh is not None and gh.accepted
        out = probe.wait_future(gh.get_result_async(), 60)
        assert out is not None and out.status == GoalStatus.STATUS_ABORTED
        assert not out.result.success
        assert 'over max_trajectory_values 1e+07' in out.result.message, out.result.message
        assert '\n' not in out.result.message

        set_planner_params(probe, max_planning_time=1e-6)
        res = call(2.0)
        assert not res.success and 'over max_planning_time 1e-06 s' in res.message, res.message
        set_planner_params(probe, max_planning_time=0.0)  # no cap
        res = call(2.0)
        assert res.success, res.message
    finally:
        probe.close()
        nodes.close()
