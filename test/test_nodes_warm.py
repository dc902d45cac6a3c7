"""A warm node (issue 22 item 7): the gauge node and the shape estimator do the one-time work of
their per-sample path when the model arrives, not at the first joint sample, and that warm-up
changes nothing they publish.

No timing is asserted.  The oracles:

* which functions run: every function of the computation (``gauge_ros.model``,
  ``gauge_ros.estimation``, ``gauge_ros.gauge``) that the first joint and imu samples run has
  already run while the nodes were built and their model arrived (``sys.setprofile``);
* what is published: the same samples fed to nodes with the warm-up and to nodes without it
  (``_warm_up`` replaced by a no-op) give the very same messages, field for field (their repr:
  exact floats), and the nodes' state before the first sample is a fresh node's.
"""

from __future__ import annotations

import math
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest
import rclpy.publisher
from helpers.ros import joint_state as js
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

import gauge_ros
from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos
from gauge_ros.model.robots import resolve_robot
from gauge_ros.nodes import gauge_node as gauge_mod
from gauge_ros.nodes.convert import ns_to_stamp
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.shape_estimator import ShapeEstimatorNode
from gauge_ros_interfaces.msg import ShapeState

pytestmark = pytest.mark.ros

CAT = Path(resolve_robot('falling_cat')).read_text()
ROOT = Path(gauge_ros.__file__).parent
#: the computation of the per-sample path (the nodes' callbacks and ROS calls are not in it)
COMPUTATION = tuple(str(ROOT / d) for d in ('model', 'estimation', 'gauge'))
SAMPLES = 30  # 1 kHz: the first 30 ms of a robot

#: (imu_mode, reference_frame): no imu; the filter; the filter with the gauge transformation
CASES = [('off', ''), ('fuse', ''), ('fuse', 'rear')]


def _build(ctx, imu_mode: str, reference: str):
    """The two nodes, their model from a parameter (it arrives while they are built), and an
    imu publisher when the filter should run (the gauge node fuses once one exists)."""
    params = [
        Parameter('robot_description', value=CAT),
        Parameter('reference_frame', value=reference),
        Parameter('diagnostics_period', value=0.0),
    ]
    est = ShapeEstimatorNode(context=ctx, parameter_overrides=params)
    gauge = GaugeNode(
        context=ctx, parameter_overrides=params + [Parameter('imu_mode', value=imu_mode)]
    )
    return est, gauge


def _samples(names):
    """SAMPLES joint states (1 kHz, each joint on a sinusoid; the 20th without velocities)
    and imu samples stamped like them (the body rate of a slow spin)."""
    out = []
    for k in range(SAMPLES):
        t = 1.0 + 1e-3 * k
        q = [0.3 * math.sin(2.0 * t + i) for i in range(len(names))]
        qd = [0.6 * math.cos(2.0 * t + i) for i in range(len(names))]
        imu = Imu()
        ns_to_stamp(int(round(t * 1e9)), imu.header.stamp)
        imu.angular_velocity.x, imu.angular_velocity.y = 0.05, -0.02 * k
        out.append((imu, js(names, q, None if k == 20 else qd, t=t)))
    return out


def _feed(est, gauge, samples, imu_mode):
    for imu, joint in samples:
        if imu_mode != 'off':
            gauge._on_imu(imu)
        est._on_joint_states(joint)
        gauge._on_joint_states(joint)


def _wait(cond, timeout=10.0):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.02)
    return cond()


def _computation_calls(run) -> set:
    """The code objects of COMPUTATION that ``run()`` calls."""
    seen = set()

    def prof(frame, event, arg):
        if event == 'call' and frame.f_code.co_filename.startswith(COMPUTATION):
            seen.add(frame.f_code)

    sys.setprofile(prof)
    try:
        run()
    finally:
        sys.setprofile(None)
    return seen


@pytest.mark.parametrize('imu_mode,reference', CASES)
def test_the_first_samples_run_nothing_the_model_arrival_did_not(ros_context, imu_mode, reference):
    probe = rclpy.create_node('warm_probe', context=ros_context)
    if imu_mode != 'off':
        probe.create_publisher(Imu, 'imu', sensor_qos())
    nodes: list = []
    try:
        built = _computation_calls(lambda: nodes.extend(_build(ros_context, imu_mode, reference)))
        est, gauge = nodes
        assert gauge.models.model is not None and est.models.model is not None
        if imu_mode != 'off':
            assert _wait(lambda: gauge.count_publishers('imu') > 0)
        samples = _samples(gauge.joint_names)
        first = _computation_calls(lambda: _feed(est, gauge, samples, imu_mode))
        # the samples were used: the estimate moved, the filter ran (fuse)
        assert gauge.diag.good > 0 and est.diag.good == SAMPLES, (
            gauge.diag.counts,
            est.diag.counts,
        )
        assert (gauge.fusion is not None) == (imu_mode == 'fuse')
        assert so3.angle_between(gauge.attitude, np.eye(3)) > 0.0
        cold = sorted(
            f'{Path(c.co_filename).relative_to(ROOT)}:{c.co_firstlineno} {c.co_name}'
            for c in first - built
        )
        assert not cold, 'first run at the first samples, not when the model arrived:\n' + (
            '\n'.join(cold)
        )
    finally:
        for n in nodes + [probe]:
            n.destroy_node()


def _outputs(ctx, monkeypatch, imu_mode, reference, warm: bool):
    """What the two nodes publish for the same samples, with or without their warm-up; the
    gauge node's monitor clock is a counter (as bench/fingerprint_nodes.py), so the kinetic
    energy monitor runs at the same samples in both."""
    counter = iter(range(10**9))
    monkeypatch.setattr(
        gauge_mod, 'time', types.SimpleNamespace(monotonic=lambda: 1000.0 + 0.3 * next(counter))
    )
    with monkeypatch.context() as m:
        if not warm:
            m.setattr(GaugeNode, '_warm_up', lambda self, model: None)
            m.setattr(ShapeEstimatorNode, '_warm_up', lambda self, model: None)
        est, gauge = _build(ctx, imu_mode, reference)
    probe = rclpy.create_node('warm_probe', context=ctx)
    probe.create_subscription(ShapeState, 'shape_state', lambda msg: None, sensor_qos())
    if imu_mode != 'off':
        probe.create_publisher(Imu, 'imu', sensor_qos())
    try:
        assert _wait(lambda: est.pub.get_subscription_count() > 0)
        if imu_mode != 'off':
            assert _wait(lambda: gauge.count_publishers('imu') > 0)
        # before the first sample: a fresh node's state
        assert gauge.integrator.n_samples == 0 and gauge.imu.fusion is None
        assert gauge.mapper is not None and not gauge.mapper._cache
        assert est.mapper is not None and not est.mapper._cache
        assert gauge.diag.good == est.diag.good == 0 and not gauge.diag.counts
        got: list[tuple[str, str]] = []
        orig = rclpy.publisher.Publisher.publish

        def capture(self, msg):
            if self.topic_name not in ('/diagnostics', '/rosout', '/tf_static'):
                got.append((self.topic_name, repr(msg)))
            return orig(self, msg)

        with monkeypatch.context() as m:
            m.setattr(rclpy.publisher.Publisher, 'publish', capture)
            _feed(est, gauge, _samples(gauge.joint_names), imu_mode)
        return got, gauge.diag.counts, est.diag.counts
    finally:
        for n in (probe, gauge, est):
            n.destroy_node()


@pytest.mark.parametrize('imu_mode,reference', CASES)
def test_the_warm_up_changes_nothing_published(ros_context, monkeypatch, imu_mode, reference):
    warm = _outputs(ros_context, monkeypatch, imu_mode, reference, warm=True)
    cold = _outputs(ros_context, monkeypatch, imu_mode, reference, warm=False)
    topics = {t for t, _ in warm[0]}
    assert {'/gauge/attitude', '/gauge_state', '/shape_state', '/gauge/odometry'} <= topics
    assert sum(t == '/gauge/attitude' for t, _ in warm[0]) > SAMPLES // 2
    assert warm == cold
