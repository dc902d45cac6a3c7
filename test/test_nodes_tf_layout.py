"""The Foxglove layout (config/foxglove/gauge_ros_layout.json) shows what the nodes publish:
the robot twice (estimate, and the truth under the sim's frame prefix), Omega and the attitude
error; ``sim/attitude_error`` equals the error computed here from gauge/attitude and
sim/ground_truth of the same stamps."""

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from helpers.trajectories import loop_trajectory
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos
from gauge_ros.nodes.convert import stamp_to_ns, vector3_to_array
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.sim_node import SimNode

LAYOUT = Path(__file__).resolve().parents[1] / 'config' / 'foxglove' / 'gauge_ros_layout.json'
PUBLISHED = {
    '/gauge/omega',
    '/gauge/attitude',
    '/sim/ground_truth',
    '/sim/attitude_error',
    '/joint_states',
    '/joint_trajectory',
}


def _panels(tree):
    if isinstance(tree, str):
        return [tree]
    return _panels(tree['first']) + _panels(tree['second'])


def test_layout_panels_and_topics():
    doc = json.loads(LAYOUT.read_text())
    panels = _panels(doc['layout'])
    assert sorted(panels) == sorted(doc['configById'])
    plots = [doc['configById'][p] for p in panels if p.startswith('Plot!')]
    topics = {path['value'].split('.')[0] for p in plots for path in p['paths']}
    assert topics <= PUBLISHED and {'/gauge/omega', '/sim/attitude_error'} <= topics
    (three_d,) = [doc['configById'][p] for p in panels if p.startswith('3D!')]
    urdf = [x for x in three_d['layers'].values() if x['layerId'] == 'foxglove.Urdf']
    assert sorted(x['framePrefix'] for x in urdf) == ['', 'truth/']
    assert all(x['topic'] == '/robot_description' for x in urdf)
    assert three_d['followTf'] == 'world'


@pytest.mark.ros
def test_sim_attitude_error_matches_estimate_against_truth(ros_context):
    sim = SimNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('robot', value='falling_cat'),
            Parameter('publish_rate', value=250.0),
            Parameter('timestep', value=5e-4),
            Parameter('real_time_factor', value=2.0),
            Parameter('tf_rate', value=20.0),
        ],
    )
    assert sim.get_parameter('frame_prefix').value == 'truth/'  # the layout's truth prefix
    gauge = GaugeNode(
        context=ros_context,
        parameter_overrides=[Parameter('use_imu', value=False)],
    )
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(gauge)
    probe = Observer(ros_context)
    errors = {}

    def on_error(m):
        errors[stamp_to_ns(m.header.stamp)] = vector3_to_array(m.vector)

    probe.node.create_subscription(Vector3Stamped, 'sim/attitude_error', on_error, sensor_qos())
    spin = BackgroundSpin(ex)
    try:
        assert probe.wait(lambda: gauge.models.model is not None, timeout=20)
        ex.add_node(sim)  # the simulation starts now
        assert probe.wait(lambda: len(probe.attitude) > 20, timeout=20)
        names = ['spine_pitch', 'spine_yaw']
        probe.pub_traj.publish(loop_trajectory(names, names[0], names[1], 0.6, duration=3.0))
        t_end = probe.latest_stamp('truth') + 4_000_000_000
        assert probe.wait(lambda: probe.latest_stamp('truth') > t_end, timeout=60)
        time.sleep(0.3)
    finally:
        spin.stop(3.0)
        sim.stop()
        for n in (sim, gauge):
            try:
                ex.remove_node(n)
            except Exception:
                pass
            n.destroy_node()
        probe.close()
    stamps = sorted(s for s in errors if s in probe.attitude and s in probe.truth)
    assert len(stamps) > 40
    assert np.all(np.diff(stamps) >= 50_000_000)  # tf_rate 20 by stamp
    s0 = stamps[0]
    Rt0 = so3.matrix_from_quat(probe.truth[s0])
    Re0 = so3.matrix_from_quat(probe.attitude[s0])
    np.testing.assert_allclose(errors[s0], 0.0, atol=1e-12)
    turned = 0.0
    for s in stamps:
        Rt = Rt0.T @ so3.matrix_from_quat(probe.truth[s])
        Re = Re0.T @ so3.matrix_from_quat(probe.attitude[s])
        expect = math.degrees(so3.angle_between(Rt, Re))
        assert abs(np.linalg.norm(errors[s]) - expect) < 1e-9
        turned = max(turned, math.degrees(so3.angle_between(np.eye(3), Rt)))
    assert turned > 5.0  # the base turned: the error is measured on a real motion
    assert max(np.linalg.norm(e) for e in errors.values()) < 0.05  # and the estimate is good
