"""Helpers for integration tests and benchmarks of the live nodes (not used by the nodes).

* :func:`loop_trajectory`: a closed joint loop (a circle in the plane of two joints), the shape
  motion whose holonomy turns the base (paper: the rotation is the path-ordered exponential of
  the gauge potential around the loop);
* :class:`Probe`: a node spun in a background thread that sends trajectories / joint states and
  records ``gauge/attitude``, ``sim/ground_truth`` and ``/diagnostics``;
* :func:`attitude_error_deg`: the largest angle between the predicted and the true base
  rotation since a start stamp, both relative to their value at that stamp.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from gauge_ros.nodes.common import BackgroundSpin, parse_diagnostics, sensor_qos


def loop_trajectory(
    joint_names,
    a: str,
    b: str,
    amplitude: float,
    duration: float,
    dt: float = 0.05,
    center=None,
    turns: int = 1,
):
    """trajectory_msgs/JointTrajectory: ``q_a = c_a + r (1 - cos phi)``, ``q_b = c_b + r sin phi``,
    ``phi = 2 pi turns t / T``, other joints at ``center`` (default 0); positions + velocities
    (cubic), first point at t = 0 (the loop starts and ends at ``center``)."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    names = list(joint_names)
    n = len(names)
    c = np.zeros(n) if center is None else np.asarray(center, dtype=float)
    ia, ib = names.index(a), names.index(b)
    msg = JointTrajectory()
    msg.joint_names = names
    K = int(round(duration / dt))
    w = 2.0 * math.pi * turns / duration
    for k in range(K + 1):
        t = k * dt
        q, qd = c.copy(), np.zeros(n)
        q[ia] += amplitude * (1.0 - math.cos(w * t))
        q[ib] += amplitude * math.sin(w * t)
        qd[ia] = amplitude * w * math.sin(w * t)
        qd[ib] = amplitude * w * math.cos(w * t)
        if k == K:
            qd[:] = 0.0  # end at rest so the held last point is smooth
        p = JointTrajectoryPoint()
        p.positions = q.tolist()
        p.velocities = qd.tolist()
        sec, nsec = divmod(int(round(t * 1e9)), 1_000_000_000)
        p.time_from_start = Duration(sec=sec, nanosec=nsec)
        msg.points.append(p)
    return msg


def _quat_wxyz(q) -> np.ndarray:
    return np.array([q.w, q.x, q.y, q.z], dtype=float)


def _mat(q) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def angle_deg(R1, R2) -> float:
    c = (np.trace(R1.T @ R2) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def attitude_error_deg(
    predicted: dict[int, np.ndarray],
    truth: dict[int, np.ndarray],
    t0_ns: int,
    t1_ns: int | None = None,
):
    """(max error deg, matched samples, net true rotation deg) over stamps in [t0, t1].

    Both attitudes are taken relative to their value at the first common stamp >= t0, so the
    comparison does not depend on when the gauge node started integrating.
    """
    common = sorted(
        s for s in predicted.keys() & truth.keys() if s >= t0_ns and (t1_ns is None or s <= t1_ns)
    )
    if not common:
        return math.inf, 0, 0.0
    P0, T0 = _mat(predicted[common[0]]), _mat(truth[common[0]])
    worst, net = 0.0, 0.0
    for s in common:
        P = P0.T @ _mat(predicted[s])
        T = T0.T @ _mat(truth[s])
        worst = max(worst, angle_deg(P, T))
        net = max(net, angle_deg(np.eye(3), T))
    return worst, len(common), net


class Probe:
    """A test-side node: records attitude / ground truth / diagnostics, publishes commands."""

    def __init__(
        self,
        context,
        namespace: str = '',
        name: str = 'gauge_ros_probe',
        count_joint_states: bool = False,
    ):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import QuaternionStamped
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory

        from gauge_ros.nodes.common import latched_qos

        self.node = rclpy.create_node(name, context=context, namespace=namespace or None)
        self.attitude: dict[int, np.ndarray] = {}
        self.truth: dict[int, np.ndarray] = {}
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.n_js = 0
        self.lock = threading.Lock()
        n = self.node
        n.create_subscription(QuaternionStamped, 'gauge/attitude', self._on_att, sensor_qos())
        n.create_subscription(Odometry, 'sim/ground_truth', self._on_gt, sensor_qos())
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        if count_joint_states:
            n.create_subscription(JointState, 'joint_states', self._on_js, sensor_qos())
        self.pub_traj = n.create_publisher(JointTrajectory, 'joint_trajectory', 10)
        self.pub_js = n.create_publisher(JointState, 'joint_states', sensor_qos())
        self.pub_desc = n.create_publisher(String, 'robot_description', latched_qos())
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(n)
        self.spinner = BackgroundSpin(self.executor)

    def _on_att(self, m):
        s = int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)
        self.attitude[s] = _quat_wxyz(m.quaternion)

    def _on_gt(self, m):
        s = int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)
        self.truth[s] = _quat_wxyz(m.pose.pose.orientation)

    def _on_js(self, m):
        self.n_js += 1

    def _on_diag(self, m):
        with self.lock:
            self.diagnostics.update(parse_diagnostics(m))

    def diag(self, node_name: str) -> dict[str, str]:
        with self.lock:
            for k, v in self.diagnostics.items():
                if k.endswith('/' + node_name) or k.endswith(' ' + node_name):
                    return dict(v)
        return {}

    @staticmethod
    def wait(pred, timeout: float = 20.0, poll: float = 0.02) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if pred():
                    return True
            except Exception:
                pass
            time.sleep(poll)
        return False

    def latest_stamp(self, which='truth') -> int:
        d = self.truth if which == 'truth' else self.attitude
        return max(d) if d else 0

    def close(self):
        self.spinner.stop(2.0)
        try:
            self.executor.remove_node(self.node)
            self.node.destroy_node()
        except Exception:
            pass
