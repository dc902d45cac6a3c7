"""/diagnostics by diagnostic_updater's conventions: ``<node>: <task>`` names, a hardware_id,
and the input topic status of the gauge node: the frequency check warns when the joint_states
publisher slows below ``expected_rate``, the stamp-lag check when stamps fall behind the clock,
the gap check when two stamps are further apart than ``max_gap``."""

import time

import pytest
from helpers.ros import joint_state as js
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.observer import Observer

pytestmark = pytest.mark.ros

TASK = 'joint_states topic status'
NAMES = ['spine_pitch', 'spine_yaw']


@pytest.fixture
def gauge(ros_context):
    params = [
        Parameter('urdf_path', value='falling_cat'),
        Parameter('use_imu', value=False),
        Parameter('diagnostics_period', value=0.5),
        Parameter('expected_rate', value=40.0),
        Parameter('max_gap', value=0.2),
        Parameter('max_stamp_lag', value=1.0),
        Parameter('use_sim_time', value=True),  # the test drives the clock: rates by stamps
    ]
    node = GaugeNode(context=ros_context, parameter_overrides=params)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    spin = BackgroundSpin(ex)
    probe = Observer(ros_context)
    probe.pub_clock = probe.node.create_publisher(Clock, '/clock', 10)
    probe.sim_ns = 10_000_000_000  # stamps of 10 s on (3 s lagging ones stay positive)
    assert probe.wait(
        lambda: (
            probe.pub_js.get_subscription_count() > 0
            and probe.pub_clock.get_subscription_count() > 0
        ),
        timeout=10,
    )
    _advance(probe, 1.2)  # the first reports (the diagnostics timer runs on this clock)
    yield node, probe
    probe.close()
    spin.stop(3.0)
    ex.remove_node(node)
    node.destroy_node()


def _publish(node, probe, rate, seconds, lag=0.0, jump_at=None):
    """joint_states at ``rate`` Hz of the node's (simulated) clock for ``seconds``, stamped
    now - ``lag``: the test advances /clock by 1/rate before each sample, so the rates the
    node measures are the stamps' and do not depend on how fast this machine runs."""
    n = int(rate * (seconds + 0.6))  # 0.6 s more: a diagnostics period reports the last window
    dt_ns = int(round(1e9 / rate))
    for k in range(n):
        probe.sim_ns += dt_ns
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(probe.sim_ns, 1_000_000_000)
        probe.pub_clock.publish(clock)
        t = probe.sim_ns * 1e-9 - lag
        if jump_at is not None and k >= jump_at:
            t += 1.0
        probe.pub_js.publish(js(NAMES, [0.01 * k, 0.0], [0.0, 0.0], t=t))
        time.sleep(0.002)  # let the node keep up (the checks do not depend on it)


def _advance(probe, seconds, step=0.3):
    """Advance the simulated clock by ``seconds`` without samples (reports come by it)."""
    for _ in range(int(round(seconds / step))):
        probe.sim_ns += int(step * 1e9)
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(probe.sim_ns, 1_000_000_000)
        probe.pub_clock.publish(clock)
        time.sleep(0.2)


def _reports_since(probe, count):
    return probe.diag_reports('gauge', TASK)[count:]


def test_names_hardware_id_and_frequency_warning_when_the_publisher_slows(gauge):
    node, probe = gauge
    assert probe.wait(lambda: probe.diag('gauge').get('hardware_id') == 'falling_cat')
    # fast: 100 Hz against an expected 40 Hz -> the frequency is met (level OK)
    mark = len(probe.diag_reports('gauge', TASK))
    _publish(node, probe, 100.0, 2.5)
    fast = _reports_since(probe, mark)
    assert any(
        r['level'] == 0 and r['message'].startswith('Desired frequency met') for r in fast
    ), fast
    assert all(r['hardware_id'] == 'falling_cat' for r in fast)
    assert all('Actual frequency (Hz)' in r for r in fast if 'Events in window' in r)
    # slow: 5 Hz -> WARN "Frequency too low."
    mark = len(probe.diag_reports('gauge', TASK))
    _publish(node, probe, 5.0, 2.5)
    slow = _reports_since(probe, mark)
    low = [r for r in slow if 'Frequency too low.' in r['message']]
    assert low and all(r['level'] == 1 for r in low), slow
    assert float(low[-1]['Actual frequency (Hz)']) < 36.0
    assert low[-1]['Minimum acceptable frequency (Hz)'] == '36.000000'
    # the node's own status stays OK: slow input is not a bad message
    assert probe.diag('gauge')['level'] == 0


def test_stamp_lag_and_gap_warnings(gauge):
    node, probe = gauge
    mark = len(probe.diag_reports('gauge', TASK))
    _publish(node, probe, 100.0, 1.5, lag=3.0)
    late = _reports_since(probe, mark)
    assert any('Timestamps too late.' in r['message'] and r['level'] == 1 for r in late), late
    lagged = [r for r in late if 'Latest timestamp delay:' in r]
    assert lagged and float(lagged[-1]['Latest timestamp delay:']) > 2.5
    # a 1 s jump in the stamps (over max_gap 0.2 s): the gap check warns, with the gap size
    # (still 3 s behind before the jump, so the jump is the only gap)
    mark = len(probe.diag_reports('gauge', TASK))
    _publish(node, probe, 100.0, 1.5, lag=3.0, jump_at=50)
    gap = [r for r in _reports_since(probe, mark) if r.get('Gaps over max_gap') not in (None, '0')]
    assert gap and 'stamp gaps over 0.2 s' in gap[0]['message'] and gap[0]['level'] == 1
    assert 0.9 < float(gap[0]['Largest stamp gap (s)']) < 1.1
    # in time, no gap: back to OK (after the report that saw the step back to no lag)
    mark = len(probe.diag_reports('gauge', TASK))
    _publish(node, probe, 100.0, 1.5)
    ok = _reports_since(probe, mark)
    assert any(r['level'] == 0 and 'Timestamps are reasonable.' in r['message'] for r in ok), ok
