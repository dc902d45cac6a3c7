"""``gauge-ros play``: every message arrives, in order, as recorded bytes, with the recorded QoS
(a late subscriber still gets the latched robot_description); /clock carries bag time."""

import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from helpers.play import attitude_probe, play, quat_rows, spin_while
from helpers.sim_bags import sim_joint_bag as _sim_bag
from helpers.sim_truth import relative_truth_quat
from rcl_interfaces.msg import Log
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gauge_ros.gauge import so3
from gauge_ros.io import BagReader, BagWriter, open_bag
from gauge_ros.io import qos as qosmod
from gauge_ros.io.serde import deserialize
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.logger import LoggerNode
from gauge_ros.replay import ReplayOptions, load_model, replay
from gauge_ros.replay.causal import causal_replay

pytestmark = pytest.mark.ros


def _bag(path, n=200, dt_ns=5_000_000):
    t0 = 1_700_000_000_000_000_000
    with BagWriter(path) as w:
        w.add_topic(
            '/robot_description',
            'std_msgs/msg/String',
            qos_profiles=[qosmod.default_profile(durability='transient_local')],
        )
        w.add_topic(
            '/joint_states', 'sensor_msgs/msg/JointState', qos_profiles=[qosmod.default_profile()]
        )

        w.add_topic('/rosout', 'rcl_interfaces/msg/Log', qos_profiles=[qosmod.default_profile()])
        w.write_message('/robot_description', String(data='<robot name="played"/>'), t0)
        w.write_message('/rosout', Log(msg='not replayed'), t0)
        for i in range(n):
            m = JointState(name=['a', 'b'], position=[float(i), -float(i)])
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t0 + i * dt_ns, 1_000_000_000)
            w.write_message('/joint_states', m, t0 + i * dt_ns)
    return t0, t0 + (n - 1) * dt_ns


def test_play_publishes_everything_in_order_with_qos(ros_context, tmp_path):
    bag = tmp_path / 'b'
    t0, t1 = _bag(bag)
    node = rclpy.create_node('play_listener', context=ros_context)
    got, clocks, rosout = [], [], []
    node.create_subscription(
        JointState,
        'joint_states',
        got.append,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
    )
    node.create_subscription(Clock, '/clock', clocks.append, 10)

    node.create_subscription(Log, '/rosout', rosout.append, 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'gauge_ros.cli',
            'play',
            str(bag),
            '--rate',
            '2',
            '--clock',
            '100',
            '--wait-for-subscribers',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    latched = []
    late_sub = None
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.02)
        if late_sub is None and len(got) > 100:  # subscribe late: transient_local still delivers
            late_sub = node.create_subscription(
                String,
                'robot_description',
                latched.append,
                QoSProfile(
                    depth=1,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL,
                ),
            )
    for _ in range(20):
        ex.spin_once(timeout_sec=0.02)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert [m.position[0] for m in got] == [float(i) for i in range(200)]
    assert [m.data for m in latched] == ['<robot name="played"/>']
    assert all(m.msg != 'not replayed' for m in rosout)
    stamps = [c.clock.sec * 10**9 + c.clock.nanosec for c in clocks]
    assert stamps and all(t0 <= s <= t1 + 10**9 for s in stamps)
    assert stamps == sorted(stamps)
    node.destroy_node()


def test_play_bad_input_one_line(tmp_path):
    r = subprocess.run(
        [sys.executable, '-m', 'gauge_ros.cli', 'play', str(tmp_path / 'nope')],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1 and 'Traceback' not in r.stderr
    assert r.stderr.strip().count('\n') == 0 and 'no such file' in r.stderr
    bag = tmp_path / 'b'
    _bag(bag, n=3)
    r = subprocess.run(
        [sys.executable, '-m', 'gauge_ros.cli', 'play', str(bag), '--topics', 'missing'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1 and 'nothing to play' in r.stderr and 'Traceback' not in r.stderr


def _angle_deg(qa, qb):
    """Rotation angle (deg) between rows of wxyz quaternions."""
    return np.degrees(so3.quat_angle(qa, qb))


def test_recorded_run_played_into_a_fresh_gauge_node_matches(ros_context, tmp_path):
    """Run 1: a sim log played into a gauge node while the logger records joint_states and the
    node's gauge/attitude.  Run 2: that recording played into a fresh gauge node: its attitude
    equals the recorded one, stamp by stamp (and MuJoCo's within the streaming tolerance)."""
    sim_log, recorded = tmp_path / 'sim_log', tmp_path / 'recorded_run'
    rec = _sim_bag(sim_log)
    no_imu = [Parameter('use_imu', value=False)]

    # run 1: gauge node + logger
    ex = SingleThreadedExecutor(context=ros_context)
    gauge1 = GaugeNode(context=ros_context, parameter_overrides=no_imu)
    logger = LoggerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('bag_path', value=str(recorded)),
            Parameter('discovery_period', value=0.1),
            Parameter('topics', value=['robot_description', 'joint_states', 'gauge/attitude']),
        ],
    )
    ex.add_node(gauge1)
    ex.add_node(logger)
    spin_while(ex, play(sim_log, '--wait-for-subscribers', '2'))  # the gauge node and the logger
    ex.remove_node(gauge1)
    ex.remove_node(logger)
    logger.destroy_node()
    gauge1.destroy_node()
    with BagReader(recorded) as r:
        assert r.warnings == []
        assert r.topics['/joint_states'].message_count == len(rec.t)
        att1 = quat_rows(deserialize(x.data, x.msgtype) for x in r.messages('/gauge/attitude'))
    assert len(att1) == len(rec.t)

    # run 2: the recording into a fresh gauge node
    att2, _bad, _ignored = _play_into_gauge_node(ros_context, recorded, *no_imu)
    assert sorted(att2) == sorted(att1)
    stamps = sorted(att1)
    qa = np.array([att1[s] for s in stamps])
    qb = np.array([att2[s] for s in stamps])
    assert _angle_deg(qa, qb).max() < 1e-9
    # and the live (streaming) estimate follows MuJoCo: the run really rotated the robot
    ref = relative_truth_quat(rec)
    assert _angle_deg(ref[-1:], np.array([[1.0, 0, 0, 0]]))[0] > 10.0
    assert _angle_deg(qb, ref).max() < 0.05


def _play_into_gauge_node(ros_context, bag, *params):
    """``bag`` (robot_description, joint_states) played into a fresh gauge node with
    ``params``: its gauge/attitude {stamp ns: wxyz}, bad-input counts and the count of samples
    with ignored joints."""
    gauge = GaugeNode(context=ros_context, parameter_overrides=list(params))
    with attitude_probe(ros_context, gauge) as (ex, got):
        spin_while(ex, play(bag, '--topics', 'robot_description', 'joint_states'))
        bad, ignored = dict(gauge.diag.counts), gauge.mapper.ignored
    return quat_rows(got), bad, ignored


@pytest.fixture(scope='module')
def bad_run(tmp_path_factory):
    """A sim log with bad samples (``sim_joint_bag(bad=True)``), written once for the module
    (the tests only play and replay it): (bag path, SimRecord)."""
    bag = tmp_path_factory.mktemp('play') / 'bad_run'
    return bag, _sim_bag(bag, bad=True)


def test_live_equals_offline_at_zero_momentum(ros_context, bad_run):
    """Issue 12, "live equals offline", L = 0, no IMU: one bag played into the gauge node and
    replayed offline with ``midpoints='causal'`` (the node's own streaming joint path,
    :class:`gauge_ros.estimation.stream.JointStateStream`, over the messages in log order)
    gives the same attitude at every stamp (1e-9 deg) and the same bad-input counts (a NaN
    sample, a stamp going backwards; an extra joint the URDF lacks is ignored by both and the
    sample used).  The whole-bag modes (exact, spline) agree to the streaming tolerance."""
    bag, rec = bad_run
    live, live_bad, live_ignored = _play_into_gauge_node(
        ros_context, bag, Parameter('use_imu', value=False)
    )
    off = {}
    for midpoints in ('exact', 'spline', 'causal'):
        off[midpoints] = replay(bag, ReplayOptions(imu='off', midpoints=midpoints), progress=False)
    causal = off['causal']
    # the same samples used: every stamp of the recording, the bad ones out
    stamps = sorted(live)
    assert len(live) == len(rec.t)
    for r in off.values():
        assert [int(s) for s in r.stamp_ns] == stamps
    ql = np.array([live[s] for s in stamps])
    diffs = {m: float(_angle_deg(ql, r.quaternion).max()) for m, r in off.items()}
    print(f'live vs offline max attitude difference (deg): {diffs}')
    print(
        f'live bad {live_bad}, ignored {live_ignored}; offline skipped '
        f'{ {m: r.skipped for m, r in off.items()} }, ignored {causal.ignored_joints}'
    )
    # bad-input counts: the same kinds and numbers
    assert live_bad == {'nan': 1, 'stamp_backwards': 1}, live_bad
    assert causal.skipped == live_bad
    assert live_ignored == 1 and causal.ignored_joints == off['exact'].ignored_joints == {'tail': 1}
    # the streaming integrator and replay's batch RKMK4 agree to the streaming tolerance ...
    assert max(diffs['exact'], diffs['spline']) < 1e-3
    # ... and the causal replay is the live node's computation, to rounding
    assert diffs['causal'] < 1e-9


def test_live_equals_offline_at_a_known_momentum(ros_context, bad_run):
    """L != 0 given to both (the node's ``angular_momentum`` parameter, no IMU):
    ``omega = (I^S)^-1 R^T L - Omega`` (eq. (31)) couples R into every RKMK4 stage; the causal
    replay (:func:`gauge_ros.replay.causal.causal_replay`) still equals the node to rounding,
    with the same counts, and L really turns the result away from the L = 0 one."""
    bag, _rec = bad_run
    L = [0.002, -0.001, 0.0015]
    live, live_bad, _ignored = _play_into_gauge_node(
        ros_context,
        bag,
        Parameter('use_imu', value=False),
        Parameter('angular_momentum', value=L),
    )
    with open_bag(bag) as reader:
        model, _src = load_model(reader)
        run = causal_replay(reader, '/joint_states', model, angular_momentum=L)
        free = causal_replay(reader, '/joint_states', model)
    stamps = sorted(live)
    assert run.stamp_ns.tolist() == stamps
    ql = np.array([live[s] for s in stamps])
    diff = float(_angle_deg(ql, run.quaternion).max())
    turn = float(_angle_deg(run.quaternion, free.quaternion).max())
    print(f'L = {L}: live vs causal replay {diff:.3g} deg; L turns it by {turn:.3g} deg')
    assert live_bad == run.skipped == {'nan': 1, 'stamp_backwards': 1}
    assert turn > 1.0
    assert diff < 1e-9
