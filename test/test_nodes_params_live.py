"""Parameters of the nodes: ranges and read-only in the descriptors, a value out of range is
rejected with a reason (also through the parameter service, as ``ros2 param set`` does), and
every parameter that is not read-only takes effect when set at run time (one case each; a
live parameter without a case here fails ``test_every_live_parameter_has_a_case``)."""

import math
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Quaternion, QuaternionStamped, Vector3Stamped
from helpers.ros import joint_state
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from gauge_ros.errors import GaugeRosError
from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos, tf_qos, tf_static_qos
from gauge_ros.model.robots import resolve_robot
from gauge_ros.nodes.convert import quat_msg_to_wxyz
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.logger import LoggerNode
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.params import registry
from gauge_ros.nodes.planner import PlannerNode
from gauge_ros.nodes.shape_estimator import ShapeEstimatorNode
from gauge_ros.nodes.sim_node import SimNode
from gauge_ros_interfaces.msg import GaugeState, ShapeState

pytestmark = pytest.mark.ros

CAT = Path(resolve_robot('falling_cat')).read_text()
PLANAR = Path(resolve_robot('planar_three_link')).read_text()

# --- observing the behaviour: the messages a node publishes for samples fed to it ---------------
_OUT: dict = {}  # id(node) -> _Outputs
_NEXT_S: dict = {}  # id(node) -> the next block of stamps (s)


class _Outputs:
    """A probe node in the node's context recording what it publishes, by topic."""

    def __init__(self, node):
        self.node = rclpy.create_node(f'probe_{id(node)}', context=node.context)
        self.msgs: dict[str, list] = {}
        topics = [
            ('gauge/attitude', QuaternionStamped, sensor_qos()),
            ('gauge/omega', Vector3Stamped, sensor_qos()),
            ('gauge_state', GaugeState, sensor_qos()),
            ('shape_state', ShapeState, sensor_qos()),
            ('sim/ground_truth', Odometry, sensor_qos()),
            ('/tf', TFMessage, tf_qos()),
            ('/tf_static', TFMessage, tf_static_qos()),
            ('/clock', Clock, 10),
        ]
        for topic, cls, qos in topics:
            self.msgs[topic] = []
            self.node.create_subscription(cls, topic, self.msgs[topic].append, qos)
        self.ex = SingleThreadedExecutor(context=node.context)
        self.ex.add_node(self.node)
        self.spin = BackgroundSpin(self.ex)

    def close(self):
        self.spin.stop(3.0)
        self.ex.remove_node(self.node)
        self.node.destroy_node()


def _outputs(node):
    out = _OUT.get(id(node))
    if out is None:
        out = _OUT[id(node)] = _Outputs(node)
        topics = {'gauge/attitude', 'shape_state', '/tf', 'sim/ground_truth', '/clock'}
        pubs = [
            p
            for p in node.publishers
            if p.topic_name.lstrip('/') in {t.lstrip('/') for t in topics}
        ]
        assert Observer.wait(lambda: all(p.get_subscription_count() > 0 for p in pubs), 10)
    return out


def _stamp_ns(m):
    if hasattr(m, 'clock'):
        st = m.clock
    else:
        st = m.header.stamp if hasattr(m, 'header') else m.transforms[0].header.stamp
    return st.sec * 1_000_000_000 + st.nanosec


def _feed(node, n, dt, topic, moving=True):
    """Feed ``n`` joint samples ``dt`` s apart (a fresh block of stamps) to the node's
    joint_states callback; wait until ``topic`` has the last one; the messages of ``topic``
    stamped in the block."""
    out = _outputs(node)
    t0 = _NEXT_S.get(id(node), 10.0)
    _NEXT_S[id(node)] = t0 + 10.0
    names = list(node.models.model.joint_names)
    stamps = [int(round((t0 + k * dt) * 1e9)) for k in range(n)]
    for k, ns in enumerate(stamps):
        q = [0.01 * k if moving else 0.0] * len(names)
        node._on_joint_states(joint_state(names, q, [0.0] * len(names), t=ns * 1e-9))
    got = out.msgs[topic]
    Observer.wait(lambda: any(_stamp_ns(m) == stamps[-1] for m in list(got)), 5.0)
    return [m for m in list(got) if stamps[0] <= _stamp_ns(m) <= stamps[-1]]


def _count(node, n, dt, topic):
    return len(_feed(node, n, dt, topic))


def _sim_publish(node, n, topic):
    """``n`` publish periods of the sim (one step and one publish each, as its loop); the
    messages of ``topic`` stamped in them."""
    out = _outputs(node)
    first = int(round((node.sim.time + node.period) * 1e9))
    for _ in range(n):
        with node.lock:
            node.sim.step(node.steps_per_pub)
        node._publish()
    last = int(round(node.sim.time * 1e9))
    truth = out.msgs['sim/ground_truth']
    Observer.wait(lambda: any(_stamp_ns(m) == last for m in list(truth)), 5.0)
    return [m for m in list(out.msgs[topic]) if first - 1000 <= _stamp_ns(m) <= last]


def _with(node, **params):
    """Set parameters of ``node`` (True when all were accepted)."""
    res = node.set_parameters([Parameter(k, value=v) for k, v in params.items()])
    return all(r.successful for r in res)


def _anchored(node, parent, offset):
    """``/tf_static`` brings ``parent`` -> the gauge node's ``odom_frame`` at ``offset``."""

    def seen():
        for m in list(_outputs(node).msgs['/tf_static']):
            for t in m.transforms:
                tr = t.transform.translation
                if (t.header.frame_id, t.child_frame_id) == (parent, node.odom_frame) and [
                    tr.x,
                    tr.y,
                    tr.z,
                ] == list(offset):
                    return True
        return False

    return Observer.wait(seen, 5.0)


def _in_block(node, topic):
    """Messages of ``topic`` stamped in the block :func:`_feed` fed last."""
    t0 = _NEXT_S[id(node)] - 10.0
    lo, hi = int(t0 * 1e9), int((t0 + 10.0) * 1e9)
    return [m for m in list(_outputs(node).msgs[topic]) if lo <= _stamp_ns(m) < hi]


def _turns_with(node, L):
    """A frozen shape turns the base at omega = (I^S)^-1 L (eq. (31) with zero shape rate):
    the published attitudes of two samples 10 ms apart are about |omega| 10 ms apart."""
    got = _feed(node, 2, 0.01, 'gauge/attitude', moving=False)
    R0, R1 = (so3.matrix_from_quat(quat_msg_to_wxyz(m.quaternion)) for m in got[-2:])
    model = node.models.model
    w = np.linalg.solve(model.locked_inertia(np.zeros(len(model.joint_names))), L)
    return (
        abs(so3.angle_between(R0, R1) - np.linalg.norm(w) * 0.01) < 0.01 * np.linalg.norm(w) * 0.01
    )


def _point_spacing(node):
    """Seconds between the points of a plan the node makes (PlanAttitude's planner call)."""
    c, s = math.cos(0.1), math.sin(0.1)
    names = list(node.model.joint_names)
    start = JointState(name=names, position=[0.0] * len(names))
    plan = node.plan(Quaternion(w=c, x=s, y=0.0, z=0.0), 3.0, [], start, True, 'velocity')
    return float(np.median(np.diff(plan.trajectory.times)))


def _refusal(node, duration):
    """The one-line reason the node refuses a plan of ``duration`` s (PlanAttitude's planner
    call), or '' when it plans."""
    c, s = math.cos(0.1), math.sin(0.1)
    names = list(node.model.joint_names)
    start = JointState(name=names, position=[0.0] * len(names))
    try:
        node.plan(Quaternion(w=c, x=s, y=0.0, z=0.0), duration, [], start, True, 'velocity')
    except GaugeRosError as exc:
        return str(exc)
    return ''


class _Motion:
    """A reorient motion, as the closed loop sees it after the motion ended."""

    R_target = np.eye(3)
    corrections = 0


def _next_correction_stop(node, spent):
    """Why the planner's closed loop would not correct again ("" when it would), after a
    motion that halved a 0.02 rad residual, ``spent`` s after the goal started."""
    Rs = so3.rotation_about([1.0, 0.0, 0.0], 0.01)
    stop = node._correction_stop(_Motion(), Rs, 0.02, node.now_s() - spent)
    return '' if stop is None else stop[1]


def _report(node, **feed):
    """The input topic status report after samples: ``gaps`` (s between two samples) and a
    stamp ``lag`` (s behind the node clock)."""
    inp = node.diag.input
    now = node.get_clock().now().nanoseconds
    if 'lag' in feed:
        inp.lag(now - int(feed['lag'] * 1e9))
    for k, gap in enumerate(feed.get('gaps', ())):
        node.diag.sample(now + k * int(gap * 1e9))
        node.diag.sample(now + (k + 1) * int(gap * 1e9))
    return {kv.key: kv.value for kv in inp.status().values}


def _classes():
    return {
        'shape_estimator': ShapeEstimatorNode,
        'gauge': GaugeNode,
        'sim': SimNode,
        'planner': PlannerNode,
        'logger': LoggerNode,
    }


def _overrides(name, tmp_path):
    if name == 'sim':
        return [Parameter('robot', value='falling_cat')]
    if name == 'logger':
        return [Parameter('bag_path', value=str(tmp_path / 'bag'))]
    return [Parameter('urdf_path', value='falling_cat')]


def _frames(tf):
    return [(t.header.frame_id, t.child_frame_id) for t in tf.msgs.msg.transforms]


def _model_cases():
    return {
        'robot_description': (PLANAR, lambda n: n.models.model.joint_names[0] == 'left_joint'),
        'urdf_path': (
            'planar_three_link',
            lambda n: n.models.model.joint_names == ['left_joint', 'right_joint'],
        ),
        'reference_frame': ('rear', lambda n: n.models.model.reference_frame == 'rear'),
    }


def _shape_cases():
    return {
        'ignore_joints': (['tail'], lambda n: 'tail' in n.models.model.ignore_joints),
        'fixed_joints': (
            ['spine_yaw=0.2'],
            lambda n: n.models.model.joint_names == ['spine_pitch'],
        ),
    }


def _diag_cases(inputs=True):
    out = {
        'diagnostics_period': (0.25, lambda n: n.diag.timer.timer_period_ns == 250_000_000),
    }
    if inputs:
        out.update(
            {
                # observed in the topic status report (diagnostic_updater's keys)
                'expected_rate': (
                    123.0,
                    lambda n: _report(n).get('Target frequency (Hz)') == '123.000000',
                ),
                'rate_tolerance': (
                    0.3,
                    lambda n: (
                        _with(n, expected_rate=100.0)
                        and _report(n).get('Minimum acceptable frequency (Hz)') == '70.000000'
                    ),
                ),
                'max_stamp_lag': (
                    2.5,
                    lambda n: (
                        _report(n, lag=1.0).get('Latest acceptable timestamp delay:') == '2.500000'
                    ),
                ),
                'max_gap': (
                    0.02,
                    lambda n: int(_report(n, gaps=[0.05]).get('Gaps over max_gap', 0)) >= 1,
                ),
            }
        )
    return out


def _tf_cases(prefix_check):
    """Observed on the node's /tf for joint samples fed to it (``prefix_check``: on the last
    published TFMessage)."""
    return {
        'publish_tf': (
            False,
            lambda n: (
                _feed(n, 3, 0.02, 'gauge/attitude' if hasattr(n, 'pub_att') else 'shape_state')
                is not None
                and not _in_block(n, '/tf')
            ),
        ),
        'tf_rate': (10.0, lambda n: _count(n, 11, 0.02, '/tf') == 3),  # 0, 0.1, 0.2 s
        'frame_prefix': ('x/', lambda n: prefix_check(_feed(n, 1, 0.02, '/tf')[-1])),
    }


def _sim_tf_cases():
    """The sim's truth TF (its stamps continue from call to call: the checks read the state
    its publishing reads)."""
    return {
        'publish_tf': (False, lambda n: n.tf.enabled is False and not n.tf.due(10**12)),
        'tf_rate': (10.0, lambda n: n.tf.dt_ns == 100_000_000),
        'frame_prefix': ('x/', lambda n: _frames(n.tf)[0] == ('world', 'x/front')),
    }


#: node -> parameter -> (value set at run time, check on the node that it took effect)
LIVE = {
    'shape_estimator': {
        'publish_bodies': (
            False,
            lambda n: list(_feed(n, 1, 0.01, 'shape_state')[-1].bodies) == [],
        ),
        'max_rate': (20.0, lambda n: _count(n, 11, 0.01, 'shape_state') == 3),  # 0, 50, 100 ms
        **_model_cases(),
        **_shape_cases(),
        **_diag_cases(),
        **_tf_cases(lambda m: all(t.child_frame_id.startswith('x/') for t in m.transforms)),
    },
    'gauge': {
        'imu_max_offset': (0.02, lambda n: n.imu_max_offset_ns == 20_000_000),
        'imu_wait': (7, lambda n: n.imu_wait == 7),
        'imu_reorder_window': (0.03, lambda n: n.imu.reorder_window_ns == 30_000_000),
        'angular_momentum': ([0.0, 0.0, 0.25], lambda n: _turns_with(n, [0.0, 0.0, 0.25])),
        'odom_frame': (
            'odom',
            lambda n: (
                _feed(n, 1, 0.01, 'gauge/attitude')[-1].header.frame_id == 'odom'
                and _feed(n, 1, 0.01, '/tf')[-1].transforms[0].header.frame_id == 'odom'
            ),
        ),
        # (odom_frame world would be world_parent itself: the robot's own world frame first)
        'world_offset': (
            [1.0, 2.0, 3.0],
            lambda n: _with(n, odom_frame='r1/world') and _anchored(n, 'world', [1.0, 2.0, 3.0]),
        ),
        'world_parent': (
            'shared',
            lambda n: (
                _with(n, world_offset=[0.5, 0.0, 0.0]) and _anchored(n, 'shared', [0.5, 0, 0])
            ),
        ),
        'publish_gauge_state': (
            False,
            lambda n: (
                _feed(n, 3, 0.01, 'gauge/attitude') is not None and not _in_block(n, 'gauge_state')
            ),
        ),
        'monitor_rate': (5.0, lambda n: n.monitor_rate == 5.0),
        'aux_rate': (25.0, lambda n: _count(n, 9, 0.01, 'gauge/omega') == 3),  # 0, 40, 80 ms
        **_model_cases(),
        **_shape_cases(),
        **_diag_cases(),
        **_tf_cases(lambda m: m.transforms[0].child_frame_id == 'x/front'),
    },
    'sim': {
        'real_time_factor': (3.0, lambda n: n.rtf == 3.0 and n._repace),
        # 500 Hz publishing: /clock at 10 Hz is every 50th sample, 2 of 100 (100 Hz: 20)
        'clock_rate': (10.0, lambda n: len(_sim_publish(n, 100, '/clock')) == 2),
        'world_frame': (
            'map',
            lambda n: (
                _sim_publish(n, 1, 'sim/ground_truth')[-1].header.frame_id == 'map'
                and _frames(n.tf)[0] == ('map', 'truth/front')
            ),
        ),
        'allow_partial_joints_goal': (True, lambda n: n.fjt.allow_partial is True),
        'action_monitor_rate': (5.0, lambda n: n.fjt.monitor_rate == 5.0),
        'constraints.trajectory': (0.3, lambda n: n.fjt.path_tol == 0.3),
        'constraints.goal': (0.02, lambda n: n.fjt.goal_tol == 0.02),
        'constraints.stopped_velocity_tolerance': (0.5, lambda n: n.fjt.stopped_vel == 0.5),
        'constraints.goal_time': (1.5, lambda n: n.fjt.goal_time == 1.5),
        **_diag_cases(inputs=False),
        **_sim_tf_cases(),
    },
    'planner': {
        'trajectory_rate': (20.0, lambda n: _point_spacing(n) == pytest.approx(0.05, abs=1e-12)),
        'settle_time': (1.5, lambda n: n.settle_time == 1.5),
        'feedback_rate': (4.0, lambda n: n.feedback_rate == 4.0),
        'use_angular_momentum': (True, lambda n: n.use_L and n._gauge_state_sub is not None),
        'angular_momentum_min_drift': (0.01, lambda n: n.min_drift == 0.01),
        # 10 s at 50 Hz: 501 points x 2 joints = 1002 values
        'max_trajectory_values': (
            1000,
            lambda n: (
                '501 points x 2 joints = 1002 trajectory values, over max_trajectory_values 1000'
                in _refusal(n, 10.0)
            ),
        ),
        'max_planning_time': (
            1e-6,
            lambda n: 'over max_planning_time 1e-06 s' in _refusal(n, 3.0),
        ),
        # the falling cat's 11.5 deg in 0.5 s needs 3 % of its effort limit (fits at 0.9)
        'effort_margin': (0.01, lambda n: 'effort margin 0.01 of' in _refusal(n, 0.5)),
        'rest_velocity': (0.01, lambda n: n.rest_velocity == 0.01),
        'execution': ('action', lambda n: n.execution == 'action'),
        'send_effort': (True, lambda n: n.send_effort is True),
        'path_tolerance': (0.3, lambda n: n.path_tolerance == 0.3),
        'goal_tolerance': (0.02, lambda n: n.goal_tolerance == 0.02),
        'goal_time_tolerance': (1.5, lambda n: n.goal_time_tolerance == 1.5),
        'server_timeout': (2.5, lambda n: n.server_timeout == 2.5),
        'tolerance': (0.5, lambda n: abs(n.tolerance_rad - np.radians(0.5)) < 1e-15),
        'max_corrections': (3, lambda n: n.max_corrections == 3),
        # the closed loop's decision after a motion that left 0.57 of 1.15 deg, 31 s in
        'correction_budget': (
            30.0,
            lambda n: 'correction_budget 30 s' in _next_correction_stop(n, spent=31.0),
        ),
        'consistency_limit': (5.0, lambda n: n.consistency_limit == 5.0),
        'correction_duration': (4.0, lambda n: n.correction_duration == 4.0),
        'measure': ('imu', lambda n: n.measure == 'imu'),
        'objective': ('effort', lambda n: n.objective == 'effort'),
        'correction_objective': ('velocity', lambda n: n.correction_objective == 'velocity'),
        # the servo law of the next plan (gauge_ros.nodes.servo_params)
        'servo_model': ('sim', lambda n: n.servo.options(2)['servo'] is not None),
        'servo_frequency': (5.0, lambda n: n.servo.frequency == 5.0),
        'servo_damping_ratio': (0.7, lambda n: n.servo.damping_ratio == 0.7),
        'servo_gain_schedule': (False, lambda n: n.servo.gain_schedule is False),
        'servo_kp': ([3.0], lambda n: n.servo.kp == [3.0]),
        'servo_kd': ([0.1], lambda n: n.servo.kd == [0.1]),
        'servo_torque_feedforward': (True, lambda n: n.servo.torque_feedforward is True),
        'aim_iterations': (2, lambda n: n.servo.iterations == 2),
        'aim_tolerance': (0.01, lambda n: n.servo.tolerance_deg == 0.01),
        # the closed loop's learning (gauge_ros.nodes.payload_learner): the next fit's inputs
        'learn': (False, lambda n: n.learn is False),
        'learn_links': (['base'], lambda n: n.learn_links == ['base']),
        'learn_rate': (25.0, lambda n: n.learn_rate == 25.0),
        'learnt_urdf_path': (
            '/tmp/learnt.urdf',
            lambda n: n.learnt_urdf_path == '/tmp/learnt.urdf',
        ),
        **_model_cases(),
        **_diag_cases(inputs=False),
    },
    'logger': {
        'discovery_period': (
            0.2,
            lambda n: n._discovery_timer.timer_period_ns == 200_000_000,
        ),
        'diagnostics_period': (
            0.25,
            lambda n: n.diagnostics.timer.timer_period_ns == 250_000_000,
        ),
    },
}


@pytest.fixture
def spun(ros_context, tmp_path):
    """Build a node of a kind with its start-up parameters, spun in a thread."""
    made = []

    def make(name, extra=()):
        params = _overrides(name, tmp_path) + [Parameter(k, value=v) for k, v in extra]
        node = _classes()[name](context=ros_context, parameter_overrides=params)
        ex = SingleThreadedExecutor(context=ros_context)
        if name != 'sim':  # the sim starts its physics thread when spun: not needed here
            ex.add_node(node)
        made.append((node, ex, BackgroundSpin(ex)))
        return node

    yield make
    for node, _ex, _spin in made:
        out = _OUT.pop(id(node), None)
        if out is not None:
            out.close()
        _NEXT_S.pop(id(node), None)
    for node, ex, spin in made:
        spin.stop(3.0)
        try:
            ex.remove_node(node)
        except Exception:
            pass
        node.destroy_node()


@pytest.mark.parametrize('name', list(LIVE))
def test_every_live_parameter_has_a_case(spun, name):
    node = spun(name)
    specs = registry(node).specs
    live = {n for n, s in specs.items() if not s.read_only}
    assert live == set(LIVE[name]), f'{name}: live parameters without a case or cases too many'
    # read-only ones are read-only in the descriptor too (rclpy refuses them)
    for pname, spec in specs.items():
        assert node.describe_parameter(pname).read_only == spec.read_only, pname


@pytest.mark.parametrize(
    'name,param', [(n, p) for n, params in LIVE.items() for p in params], ids=lambda x: str(x)
)
def test_live_parameter_takes_effect(spun, name, param):
    node = spun(name)
    value, took_effect = LIVE[name][param]
    assert not took_effect(node), f'{name}.{param}: the check passes before the change'
    (res,) = node.set_parameters([Parameter(param, value=value)])
    assert res.successful, res.reason
    assert Observer.wait(lambda: took_effect(node)), f'{name}.{param}={value!r} did not take effect'


@pytest.mark.parametrize(
    'name,param,value,reason',
    [
        ('gauge', 'input', 'shape_state', 'read-only'),
        ('sim', 'timestep', 0.001, 'read-only'),
        ('logger', 'bag_path', '/tmp/x', 'read-only'),
    ],
)
def test_read_only_parameters_are_refused(spun, name, param, value, reason):
    node = spun(name)
    before = node.get_parameter(param).value
    (res,) = node.set_parameters([Parameter(param, value=value)])
    assert not res.successful and reason in res.reason
    assert node.get_parameter(param).value == before


def test_out_of_range_is_refused_through_the_parameter_service(spun, ros_context):
    """As ``ros2 param set /gauge aux_rate -- -5.0``: rcl_interfaces/srv/SetParameters."""
    gauge = spun('gauge')
    client_node = rclpy.create_node('param_client', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(client_node)
    spin = BackgroundSpin(ex)
    try:
        cli = client_node.create_client(SetParameters, '/gauge/set_parameters')
        assert cli.wait_for_service(timeout_sec=10)

        def call(name, value):
            req = SetParameters.Request(
                parameters=[Parameter(name, value=value).to_parameter_msg()]
            )
            fut = cli.call_async(req)
            assert Observer.wait(fut.done, 10)
            return fut.result().results[0]

        r = call('aux_rate', -5.0)
        assert not r.successful and 'out of range' in r.reason, r.reason
        assert gauge.get_parameter('aux_rate').value == 0.0 and gauge.aux_dt_ns == 0
        r = call('tf_rate', 1e9)
        assert not r.successful and 'out of range' in r.reason, r.reason
        r = call('angular_momentum', [1.0, 2.0])
        assert not r.successful and 'need 3 finite numbers' in r.reason, r.reason
        r = call('odom_frame', '')
        assert not r.successful and 'empty' in r.reason, r.reason
        r = call('use_imu', False)
        assert not r.successful and 'read-only' in r.reason, r.reason
        # an integer where a float is expected (ros2 param set /gauge aux_rate 20) is that float
        r = call('aux_rate', 20)
        assert r.successful, r.reason
        assert gauge.get_parameter('aux_rate').value == 20.0 and gauge.aux_dt_ns == 50_000_000
    finally:
        spin.stop(3.0)
        ex.remove_node(client_node)
        client_node.destroy_node()


@pytest.mark.parametrize(
    'name,param,value,words',
    [
        ('gauge', 'aux_rate', -1.0, 'out of range'),
        ('gauge', 'input', 'imu', "is not one of 'joint_states', 'shape_state'"),
        ('gauge', 'angular_momentum', [0.0, 1.0], 'need 3 finite numbers'),
        ('sim', 'publish_rate', 0.0, 'out of range'),
        ('shape_estimator', 'fixed_joints', ['a=b'], 'expected NAME or NAME=VALUE'),
    ],
)
def test_bad_start_up_value_is_one_line_error(ros_context, tmp_path, name, param, value, words):
    params = _overrides(name, tmp_path) + [Parameter(param, value=value)]
    with pytest.raises(GaugeRosError) as err:
        _classes()[name](context=ros_context, parameter_overrides=params)
    text = str(err.value)
    assert words in text and '\n' not in text and param in text, text


def test_integer_start_up_value_for_a_float(spun):
    node = spun('gauge', [('aux_rate', 100)])
    assert node.get_parameter('aux_rate').value == 100.0 and node.aux_dt_ns == 10_000_000
