"""Process lifecycle of the nodes (gauge_ros.nodes.lifecycle) and the sensor subscriptions
(gauge_ros.io.qos.SensorSubscription), on the executor a single-node process uses.

* :func:`node_executor` is rclpy's EventsExecutor, and :func:`spin_until_stopped` on it runs a
  node's timers, services and parameter callbacks, and returns when the StopFlag is set;
* a :class:`SensorSubscription` is reliable until a best-effort publisher appears, then
  best-effort (REP 2003), and hears both kinds; a reliable burst published as soon as the
  publisher sees the subscription arrives whole.
"""

import threading
import time

import pytest
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32
from std_srvs.srv import Trigger

from gauge_ros.io.qos import SensorSubscription
from gauge_ros.nodes.lifecycle import StopFlag, node_executor, spin_until_stopped

pytestmark = pytest.mark.ros


def _wait(cond, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return bool(cond())


class _Spin:
    """``spin_until_stopped(node_executor())`` in a thread, as ``spin_node_main`` spins."""

    def __init__(self, context, *nodes):
        self.executor = node_executor(context)
        for n in nodes:
            self.executor.add_node(n)
        self.stop = StopFlag()
        self.stop.restore()  # the test process keeps its own signal handlers
        self.thread = threading.Thread(
            target=spin_until_stopped, args=(self.executor, self.stop), daemon=True
        )
        self.thread.start()

    def close(self) -> bool:
        self.stop.set()
        self.thread.join(5.0)
        ended = not self.thread.is_alive()
        self.executor.shutdown(timeout_sec=1.0)
        return ended


def test_events_executor_runs_timers_services_parameters_and_stops(ros_context):
    node = rclpy.create_node('lifecycle_node', context=ros_context)
    ticks, calls, params = [], [], []
    node.create_timer(0.01, lambda: ticks.append(1))

    def on_trigger(req, resp):
        calls.append(1)
        resp.success, resp.message = True, 'answered'
        return resp

    node.create_service(Trigger, 'lifecycle/trigger', on_trigger)
    node.declare_parameter('gain', 1.0)

    def on_params(ps):
        params.extend((p.name, p.value) for p in ps)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_params)
    client_node = rclpy.create_node('lifecycle_client', context=ros_context)
    client = client_node.create_client(Trigger, 'lifecycle/trigger')
    spin = _Spin(ros_context, node)
    client_spin = _Spin(ros_context, client_node)
    try:
        assert type(spin.executor).__name__ == 'EventsExecutor'  # rclpy's is a factory
        assert _wait(lambda: len(ticks) >= 5), len(ticks)
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        assert _wait(future.done), 'service not answered'
        assert future.result().message == 'answered' and calls == [1]
        # parameter set from another thread, as the parameter service does from its callback
        node.set_parameters([Parameter('gain', value=2.5)])
        assert params == [('gain', 2.5)]
        assert node.get_parameter('gain').value == 2.5
    finally:
        assert spin.close(), 'spin_until_stopped did not return after the stop flag'
        assert client_spin.close()
        client_node.destroy_node()
        node.destroy_node()


def test_sensor_subscription_hears_reliable_bursts_and_switches_for_best_effort(ros_context):
    node = rclpy.create_node('sensor_sub', context=ros_context)
    other = rclpy.create_node('sensor_pub', context=ros_context)
    got = []
    sub = SensorSubscription(node, Int32, 'lifecycle/x', lambda m: got.append(m.data))
    assert sub.reliability == 'reliable'  # no publisher yet: rosbag2's choice
    spin = _Spin(ros_context, node, other)
    try:
        reliable = other.create_publisher(Int32, 'lifecycle/x', QoSProfile(depth=1000))
        assert _wait(lambda: reliable.get_subscription_count() == 1)
        for i in range(300):  # at once: the reader may not have matched this writer yet
            reliable.publish(Int32(data=i))
        assert _wait(lambda: len(got) == 300), len(got)
        assert got == list(range(300))
        best_effort = other.create_publisher(
            Int32,
            'lifecycle/x',
            QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT),
        )
        assert _wait(lambda: sub.reliability == 'best_effort')
        assert _wait(
            lambda: (
                best_effort.get_subscription_count() == 1 and reliable.get_subscription_count() == 1
            )
        )
        del got[:]
        for i in range(20):
            best_effort.publish(Int32(data=1000 + i))
            reliable.publish(Int32(data=2000 + i))
            time.sleep(0.01)
        # best effort: a sample may be lost under load; both publishers are heard
        assert _wait(lambda: any(v >= 2000 for v in got) and any(1000 <= v < 2000 for v in got))
    finally:
        spin.close()
        other.destroy_node()
        node.destroy_node()
