"""Our nodes across processes: ``python -m gauge_ros.nodes.shape_estimator`` and
``python -m gauge_ros.nodes.gauge_node`` run as child processes with a bundled URDF; this
process publishes joint_states (a closed loop in the falling cat's two joints) and checks what
comes back over DDS against the model evaluated here, in this process.

* shape_state: the locked inertia ``I^S`` and shape angular momentum ``L^S`` (paper
  ``Omega = (I^S)^-1 L^S``) and the shape coordinates, sample by sample;
* gauge/attitude: the base attitude integrated from ``omega = -Omega`` (paper eq. (35)),
  against the gauge core's :class:`AttitudeIntegrator` fed the same samples here;
* both children stop cleanly (exit status 0) on SIGINT.
"""

import math
import threading
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import QuaternionStamped
from helpers.ros import ChildProcess, joint_state
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from gauge_ros.gauge.attitude import AttitudeIntegrator
from gauge_ros.io.qos import sensor_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes.convert import quat_msg_to_wxyz, stamp_to_ns, vector3_to_array
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.observer import Observer
from gauge_ros_interfaces.msg import ShapeState

pytestmark = pytest.mark.ros

ROBOT = 'falling_cat'
RATE_HZ = 200.0
N_SAMPLES = 200


def _node_process(python, module, *params) -> ChildProcess:
    """``python -m MODULE --ros-args -p urdf_path:=ROBOT -p PARAM...``."""
    args = ['-p', f'urdf_path:={ROBOT}']
    for p in params:
        args += ['-p', p]
    return ChildProcess([python, '-m', module, '--ros-args', *args], new_session=False)


def _handshake(node, pub, names, q0, shapes, attitudes, lock, timeout: float = 30.0) -> bool:
    """Publish probes (``q0`` at rest, stamps 0.5 s + k ms) until a shape_state and a
    gauge/attitude answer one; wait for the answers to the last probe (each child takes its
    joint_states in order: none is left in its queue then); reset the gauge node and forget
    the probes' answers."""
    deadline = time.monotonic() + timeout

    def answered(stamp_ns=None) -> bool:
        with lock:
            if stamp_ns is None:
                return bool(shapes and attitudes)
            return stamp_ns in shapes and stamp_ns in attitudes

    last_ns = None
    k = 0
    while not answered():
        if time.monotonic() > deadline:
            return False
        t = 0.5 + 1e-3 * k
        pub.publish(joint_state(names, q0, np.zeros(len(names)), t=t))
        last_ns = int(round(t * 1e9))
        k += 1
        time.sleep(0.05)
    while not answered(last_ns):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    reset = node.create_client(Trigger, 'gauge/reset')
    try:
        if not reset.wait_for_service(timeout_sec=timeout):
            return False
        future = reset.call_async(Trigger.Request())
        while not future.done() and time.monotonic() < deadline + timeout:
            time.sleep(0.01)
        if not (future.done() and future.result().success):
            return False
    finally:
        node.destroy_client(reset)
    with lock:
        shapes.clear()
        attitudes.clear()
    return True


def _loop_samples(names):
    """(t, q, qdot) of one circle in the (q_0, q_1) plane, N_SAMPLES at RATE_HZ."""
    t = 1.0 + np.arange(N_SAMPLES) / RATE_HZ
    w = 2.0 * math.pi / (N_SAMPLES / RATE_HZ)
    phi = w * (t - t[0])
    q = np.zeros((N_SAMPLES, len(names)))
    qd = np.zeros_like(q)
    q[:, 0], q[:, 1] = 0.4 * (1 - np.cos(phi)), 0.4 * np.sin(phi)
    qd[:, 0], qd[:, 1] = 0.4 * w * np.sin(phi), 0.4 * w * np.cos(phi)
    return t, q, qd


def test_estimator_and_gauge_node_processes_match_the_model_here(ros_context, venv_python):
    model = FreeFloatingModel.from_robot(ROBOT)
    names = list(model.joint_names)
    estimator = _node_process(venv_python, 'gauge_ros.nodes.shape_estimator')
    gauge = _node_process(venv_python, 'gauge_ros.nodes.gauge_node', 'use_imu:=false')
    node = rclpy.create_node('crossprocess_client', context=ros_context)
    shapes, attitudes, lock = {}, {}, threading.Lock()

    def on_shape(m):
        with lock:
            shapes[stamp_to_ns(m.header.stamp)] = m

    def on_attitude(m):
        with lock:
            attitudes[stamp_to_ns(m.header.stamp)] = quat_msg_to_wxyz(m.quaternion)

    node.create_subscription(ShapeState, 'shape_state', on_shape, sensor_qos())
    node.create_subscription(QuaternionStamped, 'gauge/attitude', on_attitude, sensor_qos())
    pub = node.create_publisher(JointState, 'joint_states', sensor_qos())
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    spinner = BackgroundSpin(ex)
    wait = Observer.wait
    t, q, qd = _loop_samples(names)
    stamps = [int(round(tk * 1e9)) for tk in t]
    try:
        # both children subscribe to joint_states (the model is built from urdf_path first)
        ready = wait(
            lambda: (
                pub.get_subscription_count() >= 2
                and node.count_publishers('shape_state') >= 1
                and node.count_publishers('gauge/attitude') >= 1
            ),
            timeout=60,
        )
        assert ready, f'children not up:\n{estimator.output()}\n{gauge.output()}'
        # ... and their publishers reach our subscriptions: DDS matching is found by each side
        # separately, so the graph (count_publishers) may show a child's publisher before that
        # publisher has matched our subscription, and what it publishes until then is lost
        # (volatile).  Probes at rest (qdot = 0), stamped before the loop, until one comes back
        # on both topics; then gauge/reset, so the loop starts from the identity as here.
        answered = _handshake(node, pub, names, q[0], shapes, attitudes, lock)
        assert answered, f'no answer to the probes:\n{estimator.output()}\n{gauge.output()}'
        for k in range(N_SAMPLES):
            pub.publish(joint_state(names, q[k], qd[k], t=t[k]))
        got_all = wait(lambda: len(shapes) >= N_SAMPLES and len(attitudes) >= N_SAMPLES, timeout=60)
        assert got_all, (
            f'{len(shapes)} shape_state, {len(attitudes)} gauge/attitude of {N_SAMPLES}:\n'
            f'{estimator.output()}\n{gauge.output()}'
        )
    finally:
        spinner.stop(3.0)
        ex.remove_node(node)
        node.destroy_node()
        rc_estimator, rc_gauge = estimator.stop(timeout=20.0), gauge.stop(timeout=20.0)

    assert sorted(shapes) == stamps and sorted(attitudes) == stamps
    integ = AttitudeIntegrator(angular_momentum=np.zeros(3))
    worst, first_off = 0.0, None
    for k, s in enumerate(stamps):
        terms = model.gauge_terms(q[k], qd[k])
        m = shapes[s]
        assert list(m.joint_names) == names
        assert np.allclose(m.positions, q[k], rtol=0, atol=1e-15)
        assert np.allclose(m.velocities, qd[k], rtol=0, atol=1e-15)
        I = np.array(m.locked_inertia).reshape(3, 3)
        assert np.allclose(I, terms.locked_inertia, rtol=1e-12, atol=1e-15)
        Ls = vector3_to_array(m.shape_angular_momentum)
        assert np.allclose(Ls, terms.shape_momentum, rtol=1e-12, atol=1e-15)
        integ.push(s * 1e-9, terms.Omega)
        err = float(np.max(np.abs(attitudes[s] - integ.quaternion)))
        if err >= 1e-12 and first_off is None:
            first_off = (k, err, attitudes[s].tolist(), integ.quaternion.tolist())
        worst = max(worst, err)
    assert worst < 1e-12, (worst, 'first sample off (k, error, node, here):', first_off)
    # the loop turned the base: the comparison above is not of identities
    assert abs(integ.quaternion[0]) < math.cos(math.radians(0.5))
    assert rc_estimator == 0, estimator.output()
    assert rc_gauge == 0, gauge.output()
