"""Parameters of the nodes: ranges and read-only in the descriptors, a value out of range is
rejected with a reason (also through the parameter service, as ``ros2 param set`` does), and
every parameter that is not read-only takes effect when set at run time (one case each; a
live parameter without a case here fails ``test_every_live_parameter_has_a_case``)."""

from pathlib import Path

import numpy as np
import pytest

from gauge_ros.errors import GaugeRosError
from gauge_ros.model.robots import resolve_robot
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.params import registry

pytestmark = pytest.mark.ros

CAT = Path(resolve_robot('falling_cat')).read_text()
PLANAR = Path(resolve_robot('planar_three_link')).read_text()


def _classes():
    from gauge_ros.nodes.gauge_node import GaugeNode
    from gauge_ros.nodes.logger import LoggerNode
    from gauge_ros.nodes.planner import PlannerNode
    from gauge_ros.nodes.shape_estimator import ShapeEstimatorNode
    from gauge_ros.nodes.sim_node import SimNode

    return {
        'shape_estimator': ShapeEstimatorNode,
        'gauge': GaugeNode,
        'sim': SimNode,
        'planner': PlannerNode,
        'logger': LoggerNode,
    }


def _overrides(name, tmp_path):
    from rclpy.parameter import Parameter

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
                'expected_rate': (123.0, lambda n: n.diag.input.expected_rate == 123.0),
                'rate_tolerance': (0.3, lambda n: n.diag.input.rate_tolerance == 0.3),
                'max_stamp_lag': (2.5, lambda n: n.diag.input.max_stamp_lag == 2.5),
                'max_gap': (0.02, lambda n: n.diag.input.max_gap_ns == 20_000_000),
            }
        )
    return out


def _tf_cases(prefix_check):
    return {
        'publish_tf': (False, lambda n: n.tf.enabled is False and not n.tf.due(10**12)),
        'tf_rate': (10.0, lambda n: n.tf.dt_ns == 100_000_000),
        'frame_prefix': ('x/', prefix_check),
    }


#: node -> parameter -> (value set at run time, check on the node that it took effect)
LIVE = {
    'shape_estimator': {
        'publish_bodies': (False, lambda n: n.bodies is None and n.msg.bodies == []),
        'max_rate': (20.0, lambda n: n.min_dt_ns == 50_000_000),
        **_model_cases(),
        **_shape_cases(),
        **_diag_cases(),
        **_tf_cases(lambda n: all(c.startswith('x/') for _, c in _frames(n.tf))),
    },
    'gauge': {
        'imu_max_offset': (0.02, lambda n: n.imu_max_offset_ns == 20_000_000),
        'imu_wait': (7, lambda n: n.imu_wait == 7),
        'imu_reorder_window': (0.03, lambda n: n.imu.reorder_window_ns == 30_000_000),
        'angular_momentum': (
            [0.0, 0.0, 0.25],
            lambda n: np.allclose(n.integrator.angular_momentum, [0, 0, 0.25]) and n._use_L,
        ),
        'odom_frame': (
            'odom',
            lambda n: (
                n.m_att.header.frame_id == 'odom'
                and n.m_odom.header.frame_id == 'odom'
                and _frames(n.tf)[0][0] == 'odom'
            ),
        ),
        'publish_gauge_state': (False, lambda n: n.publish_state is False),
        'monitor_rate': (5.0, lambda n: n.monitor_rate == 5.0),
        'aux_rate': (25.0, lambda n: n.aux_dt_ns == 40_000_000),
        **_model_cases(),
        **_shape_cases(),
        **_diag_cases(),
        **_tf_cases(lambda n: _frames(n.tf)[0] == ('world', 'x/front')),
    },
    'sim': {
        'real_time_factor': (3.0, lambda n: n.rtf == 3.0 and n._repace),
        'clock_rate': (10.0, lambda n: n.clock_every == round(1 / (10.0 * n.period))),
        'world_frame': (
            'map',
            lambda n: (
                n.m_gt.header.frame_id == 'map' and _frames(n.tf)[0] == ('map', 'truth/front')
            ),
        ),
        'allow_partial_joints_goal': (True, lambda n: n.fjt.allow_partial is True),
        'action_monitor_rate': (5.0, lambda n: n.fjt.monitor_rate == 5.0),
        'constraints.trajectory': (0.3, lambda n: n.fjt.path_tol == 0.3),
        'constraints.goal': (0.02, lambda n: n.fjt.goal_tol == 0.02),
        'constraints.stopped_velocity_tolerance': (0.5, lambda n: n.fjt.stopped_vel == 0.5),
        'constraints.goal_time': (1.5, lambda n: n.fjt.goal_time == 1.5),
        **_diag_cases(inputs=False),
        **_tf_cases(lambda n: _frames(n.tf)[0] == ('world', 'x/front')),
    },
    'planner': {
        'trajectory_rate': (20.0, lambda n: n.rate_hz == 20.0),
        'settle_time': (1.5, lambda n: n.settle_time == 1.5),
        'feedback_rate': (4.0, lambda n: n.feedback_rate == 4.0),
        'use_angular_momentum': (True, lambda n: n.use_L and n._gauge_state_sub is not None),
        'angular_momentum_min_drift': (0.01, lambda n: n.min_drift == 0.01),
        'rest_velocity': (0.01, lambda n: n.rest_velocity == 0.01),
        'execution': ('action', lambda n: n.execution == 'action'),
        'path_tolerance': (0.3, lambda n: n.path_tolerance == 0.3),
        'goal_tolerance': (0.02, lambda n: n.goal_tolerance == 0.02),
        'goal_time_tolerance': (1.5, lambda n: n.goal_time_tolerance == 1.5),
        'server_timeout': (2.5, lambda n: n.server_timeout == 2.5),
        'tolerance': (0.5, lambda n: abs(n.tolerance_rad - np.radians(0.5)) < 1e-15),
        'max_corrections': (3, lambda n: n.max_corrections == 3),
        'correction_duration': (4.0, lambda n: n.correction_duration == 4.0),
        'measure': ('imu', lambda n: n.measure == 'imu'),
        'objective': ('effort', lambda n: n.objective == 'effort'),
        'correction_objective': ('velocity', lambda n: n.correction_objective == 'velocity'),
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
    from rclpy.executors import SingleThreadedExecutor

    made = []

    def make(name, extra=()):
        from rclpy.parameter import Parameter

        params = _overrides(name, tmp_path) + [Parameter(k, value=v) for k, v in extra]
        node = _classes()[name](context=ros_context, parameter_overrides=params)
        ex = SingleThreadedExecutor(context=ros_context)
        if name != 'sim':  # the sim starts its physics thread when spun: not needed here
            ex.add_node(node)
        made.append((node, ex, BackgroundSpin(ex)))
        return node

    yield make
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
    from rclpy.parameter import Parameter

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
    from rclpy.parameter import Parameter

    node = spun(name)
    before = node.get_parameter(param).value
    (res,) = node.set_parameters([Parameter(param, value=value)])
    assert not res.successful and reason in res.reason
    assert node.get_parameter(param).value == before


def test_out_of_range_is_refused_through_the_parameter_service(spun, ros_context):
    """As ``ros2 param set /gauge aux_rate -- -5.0``: rcl_interfaces/srv/SetParameters."""
    import rclpy
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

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
    from rclpy.parameter import Parameter

    params = _overrides(name, tmp_path) + [Parameter(param, value=value)]
    with pytest.raises(GaugeRosError) as err:
        _classes()[name](context=ros_context, parameter_overrides=params)
    text = str(err.value)
    assert words in text and '\n' not in text and param in text, text


def test_integer_start_up_value_for_a_float(spun):
    node = spun('gauge', [('aux_rate', 100)])
    assert node.get_parameter('aux_rate').value == 100.0 and node.aux_dt_ns == 10_000_000
