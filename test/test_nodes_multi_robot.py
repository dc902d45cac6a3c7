"""Two robots in one graph: two ``gauge-ros launch sim`` of the falling cat in one ROS domain,
``--namespace r1`` and ``--namespace r2`` (every link name repeats), each with its sim,
estimator, gauge node and planner; one logger (``gauge-ros record --namespaces r1 r2``, its
own process) records both.

* ``/tf`` (and ``/tf_static``) hold both trees without a clash: every frame has one parent,
  and the edges are the URDF's joints under ``r1/`` and ``r2/`` (estimate) and
  ``r1/truth/``, ``r2/truth/`` (the sims' truth), each under its robot's ``rN/world``; the
  truth TF of each tree carries its own robot's ``sim/ground_truth``.
* ``reorient`` sent to ``/r1/reorient`` turns r1 by the goal and leaves r2 where it was
  (both judged by the sims' ground truth); then a joint loop turns r2 only.
* The one bag replays each robot (``namespace``: r1, r2) within 1e-3 deg of that robot's live
  ``gauge/attitude`` in the bag (read with rosbags, a third-party reader); a fleet replay of
  the bag gives one row per robot, and without a namespace the replay names both robots.
"""

import csv
import math
import subprocess
import sys
import threading

import numpy as np
import pytest
import rclpy
from helpers.planner_client import truth_after_rest, warm_up_planner
from helpers.ros import ChildProcess, angle_deg, attitude_error_deg, launch_sim
from helpers.trajectories import loop_trajectory
from rclpy.action import ActionClient
from rosbags.highlevel import AnyReader
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from gauge_ros.errors import BadInputError
from gauge_ros.gauge import so3
from gauge_ros.io.qos import latched_qos, tf_qos, tf_static_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes.convert import wxyz_to_quat_msg
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.tf import urdf_joint_tree
from gauge_ros.replay import replay
from gauge_ros.replay.options import ReplayOptions
from gauge_ros_interfaces.action import Reorient

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROBOTS = ('r1', 'r2')
GOAL_ROLL_DEG = 20.0
#: both sims at the bundled 250 Hz (config/falling_cat.yaml, which reaches /rN/sim); the IMU
#: off so that the replay is the gauge path alone; the logger is the third process
COMMON = ['--robot', 'falling_cat', '--no-record', '--set', 'gauge.use_imu=false']


class TFProbe:
    """Every (parent, child) seen on /tf and /tf_static, and the latest transform of each."""

    def __init__(self, node):
        self.lock = threading.Lock()
        self.parents: dict[str, set[str]] = {}
        self.latest: dict[tuple[str, str], np.ndarray] = {}
        node.create_subscription(TFMessage, '/tf', self._on, tf_qos())
        node.create_subscription(TFMessage, '/tf_static', self._on, tf_static_qos())

    def _on(self, msg):
        with self.lock:
            for t in msg.transforms:
                self.parents.setdefault(t.child_frame_id, set()).add(t.header.frame_id)
                r = t.transform.rotation
                self.latest[(t.header.frame_id, t.child_frame_id)] = np.array([r.w, r.x, r.y, r.z])

    def edges(self):
        with self.lock:
            return {(p, c) for c, ps in self.parents.items() for p in ps}


def expected_edges(ns, model):
    """The tree of robot ``ns`` from the URDF: its links under ``ns/`` (the estimator) and
    ``ns/truth/`` (the sim), each root under ``ns/world`` (gauge node and sim)."""
    joints = [(p, c) for _j, _kind, p, c in urdf_joint_tree(model.urdf_xml)]
    out = {
        (f'{ns}/world', f'{ns}/{model.root_link}'),
        (f'{ns}/world', f'{ns}/truth/{model.root_link}'),
    }
    for prefix in (f'{ns}/', f'{ns}/truth/'):
        out |= {(prefix + p, prefix + c) for p, c in joints}
    return out


def live_attitude(bag, ns):
    """{stamp ns: wxyz} of ``/<ns>/gauge/attitude`` in the bag, read with rosbags."""
    out = {}
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == f'/{ns}/gauge/attitude']
        assert conns, f'no /{ns}/gauge/attitude in the bag'
        for conn, _t, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            q = m.quaternion
            out[stamp] = np.array([q.w, q.x, q.y, q.z])
    return out


def test_two_robots_in_one_graph(ros_context, tmp_path):
    model = FreeFloatingModel.from_robot('falling_cat')
    bag = tmp_path / 'two_robots'
    logger = ChildProcess(
        [sys.executable, '-m', 'gauge_ros.cli', 'record', '--namespaces', 'r1', 'r2']
        + ['-o', str(bag)]
    )
    launches = {ns: launch_sim(['--namespace', ns, *COMMON]) for ns in ROBOTS}
    probes = {ns: Observer(ros_context, namespace=ns, name=f'multi_{ns}') for ns in ROBOTS}
    tf = TFProbe(probes['r1'].node)
    # a third namespace the logger is not told of: none of it may reach the bag
    other = rclpy.create_node('other_robot', namespace='/r3', context=ros_context)
    other.create_publisher(String, 'robot_description', latched_qos()).publish(String(data='x'))

    def output():
        out = [f'--- {ns}:\n{launches[ns].output(40)}' for ns in ROBOTS]
        return '\n'.join([*out, f'--- logger:\n{logger.output(20)}'])

    def logger_counts():
        """messages_recorded of the logger's reports on /diagnostics, in arrival order."""
        reports = list(probes['r1'].diagnostic_reports)
        return [v.get('messages_recorded') for k, v in reports if k == 'logger: status']

    def logger_settled():
        """Between its last two reports the logger recorded at most its own report and a log
        line (it records /diagnostics and /rosout too): it has written its backlog."""
        counts = [int(c) for c in logger_counts() if c is not None]
        return len(counts) >= 2 and counts[-1] - counts[-2] <= 2

    try:
        for p in probes.values():
            assert p.wait(lambda p=p: len(p.attitude) > 50 and len(p.truth) > 50, 90), output()
        want = expected_edges('r1', model) | expected_edges('r2', model)
        assert probes['r1'].wait(lambda: want <= tf.edges(), 30), (
            f'missing on /tf: {sorted(want - tf.edges())}\n{output()}'
        )

        # reorient r1 only ------------------------------------------------------------------
        ac = ActionClient(probes['r1'].node, Reorient, 'reorient')
        assert ac.wait_for_server(timeout_sec=60.0), output()
        warm_up_planner(probes['r1'], action_client=ac)
        R_goal = so3.rotation_about([1, 0, 0], math.radians(GOAL_ROLL_DEG))
        before = {ns: so3.matrix_from_quat(truth_after_rest(p, 0.2)) for ns, p in probes.items()}
        goal = Reorient.Goal(duration=3.0, return_to_start=True)
        goal.target_rotation = wxyz_to_quat_msg(so3.quat_from_matrix(R_goal))
        fut = ac.send_goal_async(goal)
        assert probes['r1'].wait(fut.done, 60) and fut.result().accepted, output()
        res = fut.result().get_result_async()
        assert probes['r1'].wait(res.done, 120), output()
        after = {ns: so3.matrix_from_quat(truth_after_rest(p)) for ns, p in probes.items()}
        turned = {ns: angle_deg(np.eye(3), before[ns].T @ after[ns]) for ns in ROBOTS}
        miss = angle_deg(before['r1'].T @ after['r1'], R_goal)
        print(
            f'reorient /r1/reorient {GOAL_ROLL_DEG:g} deg roll: r1 turned {turned["r1"]:.3f} deg '
            f'({miss:.3f} deg from the goal; {res.result().result.message}), '
            f'r2 turned {turned["r2"]:.2e} deg'
        )
        assert res.result().result.success, res.result().result.message
        assert miss <= 0.5 and turned['r1'] > 0.9 * GOAL_ROLL_DEG
        assert turned['r2'] < 1e-3, 'the reorient of r1 turned r2'

        # a joint loop on r2 only -------------------------------------------------------------
        t0 = probes['r2'].latest_stamp('truth')
        assert probes['r2'].wait(lambda: probes['r2'].pub_traj.get_subscription_count() > 0, 20)
        probes['r2'].pub_traj.publish(
            loop_trajectory(model.joint_names, 'spine_pitch', 'spine_yaw', 0.4, duration=2.0)
        )
        final = {ns: so3.matrix_from_quat(truth_after_rest(p, 3.0)) for ns, p in probes.items()}
        r2_loop = angle_deg(after['r2'], final['r2'])
        assert r2_loop > 1.0, 'the loop did not turn r2: the replay of r2 would prove little'
        assert angle_deg(after['r1'], final['r1']) < 1e-3, 'the loop of r2 turned r1'
        assert probes['r2'].latest_stamp('truth') > t0

        # the TF trees: one parent per frame, only the robots' frames, each its own truth
        edges = tf.edges()
        with tf.lock:
            clashes = {c: ps for c, ps in tf.parents.items() if len(ps) > 1}
        assert not clashes, f'frames with two parents on /tf: {clashes}'
        assert all(c.startswith(('r1/', 'r2/')) for _p, c in edges), sorted(edges)
        assert want <= edges
        for ns in ROBOTS:
            q = tf.latest[(f'{ns}/world', f'{ns}/truth/{model.root_link}')]
            assert angle_deg(so3.matrix_from_quat(q), final[ns]) < 0.05, ns
        rcs = {ns: launches[ns].stop() for ns in ROBOTS}
        # the logger has written what it received before it closes the bag
        probes['r1'].diagnostic_reports.clear()
        assert probes['r1'].wait(logger_settled, 60), f'{logger_counts()}\n{output()}'

    finally:
        for p in probes.values():
            p.close()
        other.destroy_node()
        rcs = {ns: launches[ns].stop() for ns in ROBOTS}
        rcs['logger'] = logger.stop()
    assert rcs == {'r1': 0, 'r2': 0, 'logger': 0}, output()

    # one bag, each robot replayed against its live estimate ------------------------------------
    with AnyReader([bag]) as reader:
        topics = {c.topic for c in reader.connections}
    assert {'/r1/joint_states', '/r2/joint_states', '/tf'} <= topics
    assert all(t.startswith(('/r1/', '/r2/')) or t.count('/') == 1 for t in topics), topics
    nets = {}
    for ns in ROBOTS:
        rep = replay(bag, ReplayOptions(namespace=ns, midpoints='causal', imu='off'))
        assert rep.joint_states_topic == f'/{ns}/joint_states'
        offline = dict(zip(rep.stamp_ns.tolist(), rep.quaternion))
        live = live_attitude(bag, ns)
        err, matched, net = attitude_error_deg(offline, live, min(live))
        nets[ns] = net
        print(
            f'{ns}: replay of the two-robot bag vs its live gauge/attitude: max {err:.2e} deg '
            f'over {matched} samples (of {len(live)} live), the base turned up to {net:.2f} deg'
        )
        assert matched >= 0.95 * len(live) and err <= 1e-3
    assert nets['r1'] > 0.9 * GOAL_ROLL_DEG and nets['r2'] > 1.0

    with pytest.raises(BadInputError, match=r'2 robots \(/r1, /r2\)'):
        replay(bag, ReplayOptions(imu='off'))

    # fleet replay: one row per robot
    summary = tmp_path / 'summary.csv'
    cmd = [sys.executable, '-m', 'gauge_ros.cli', 'replay', str(bag), '--jobs', '1']
    run = subprocess.run(
        [*cmd, '--summary', str(summary), '--imu', 'off', '--no-progress'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    rows = list(csv.DictReader(summary.open()))
    assert [(r['namespace'], r['status']) for r in rows] == [('/r1', 'ok'), ('/r2', 'ok')]
    for r in rows:
        # the fleet's final rotation is the robot's own (r1: the reorient returned to start)
        ns = r['namespace'].strip('/')
        rep = replay(bag, ReplayOptions(namespace=ns, imu='off'))
        q = rep.quaternion[-1]
        expect = math.degrees(2 * math.atan2(np.linalg.norm(q[1:]), abs(q[0])))
        assert float(r['final_rotation_deg']) == pytest.approx(expect, abs=1e-9), r
