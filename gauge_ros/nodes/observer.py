"""The observer: a client-side node that watches the robot and talks to our nodes.

It records the gauge node's predicted base attitude (``gauge/attitude``) and the simulator's
true one (``sim/ground_truth``), both by stamp, so the two can be compared sample by sample
(the prediction integrates ``dR/dt = R [omega]x`` with ``omega = -Omega`` from the shape
motion alone, paper eq. (35); the truth is independent MuJoCo physics).  It also keeps the
latest ``/diagnostics`` of every node, counts ``joint_states``, and offers publishers for
commands (``joint_trajectory``, ``joint_states``, ``robot_description``) and clients of the
planner (``plan_attitude``, ``reorient``).  It spins in a background thread.

Used by the demo mission (:mod:`gauge_ros.mission.mission`) and by the ROS tests.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from nav_msgs.msg import Odometry
from rclpy.action import ActionClient
from rclpy.client import Client
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from gauge_ros.gauge import so3
from gauge_ros.io.qos import latched_qos, sensor_qos
from gauge_ros.nodes.convert import quat_msg_to_wxyz, stamp_to_ns
from gauge_ros.nodes.diagnostics import parse_diagnostics
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros_interfaces.action import Reorient
from gauge_ros_interfaces.srv import PlanAttitude


class Observer:
    """A node in ``context`` (spun in a thread) that records attitude, truth and diagnostics.

    ``attitude`` / ``truth``: {stamp ns: quaternion wxyz} of ``gauge/attitude`` and
    ``sim/ground_truth``; ``latest_estimate`` / ``latest_truth``: the last (stamp ns, wxyz)
    received; ``diagnostics``: {status name: values} (latest), ``diagnostic_reports``: the
    last 1000 (status name, values) in arrival order; ``n_js``: joint_states received (with
    ``count_joint_states``).

    ``qos``: subscription profile of the sensor topics (default: reliable, deep queue;
    the demo takes ``qos_profile_sensor_data``).  ``commands``: create ``pub_traj``,
    ``pub_js``, ``pub_desc``.  ``planner_clients``: create ``plan`` (PlanAttitude client)
    and ``reorient`` (Reorient action client).
    """

    def __init__(
        self,
        context: Context | None,
        namespace: str = '',
        name: str = 'gauge_ros_observer',
        *,
        qos: QoSProfile | None = None,
        count_joint_states: bool = False,
        commands: bool = True,
        diagnostics: bool = True,
        planner_clients: bool = False,
    ) -> None:
        self.node = rclpy.create_node(name, context=context, namespace=namespace or None)
        self.lock = threading.Lock()
        self.attitude: dict[int, np.ndarray] = {}
        self.truth: dict[int, np.ndarray] = {}
        self.latest_estimate: tuple[int, np.ndarray] | None = None
        self.latest_truth: tuple[int, np.ndarray] | None = None
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.diagnostic_reports: deque = deque(maxlen=1000)
        self.n_js = 0
        qos = sensor_qos() if qos is None else qos
        n = self.node
        n.create_subscription(QuaternionStamped, 'gauge/attitude', self._on_attitude, qos)
        n.create_subscription(Odometry, 'sim/ground_truth', self._on_truth, qos)
        if diagnostics:
            n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)
        if count_joint_states:
            n.create_subscription(JointState, 'joint_states', self._on_joint_states, qos)
        if commands:
            self._create_command_publishers()
        self.plan: Client | None = None
        self.reorient: ActionClient | None = None
        if planner_clients:
            self._create_planner_clients()
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(n)
        self.spinner = BackgroundSpin(self.executor)

    def _create_command_publishers(self) -> None:
        n = self.node
        self.pub_traj = n.create_publisher(JointTrajectory, 'joint_trajectory', 10)
        self.pub_js = n.create_publisher(JointState, 'joint_states', sensor_qos())
        self.pub_desc = n.create_publisher(String, 'robot_description', latched_qos())

    def _create_planner_clients(self) -> None:
        self.plan = self.node.create_client(PlanAttitude, 'plan_attitude')
        self.reorient = ActionClient(self.node, Reorient, 'reorient')

    # callbacks ---------------------------------------------------------------------------------
    def _on_attitude(self, m: QuaternionStamped) -> None:
        s, q = stamp_to_ns(m.header.stamp), quat_msg_to_wxyz(m.quaternion)
        with self.lock:
            self.attitude[s] = q
            self.latest_estimate = (s, q)

    def _on_truth(self, m: Odometry) -> None:
        s, q = stamp_to_ns(m.header.stamp), quat_msg_to_wxyz(m.pose.pose.orientation)
        with self.lock:
            self.truth[s] = q
            self.latest_truth = (s, q)

    def _on_joint_states(self, _m: JointState) -> None:
        with self.lock:
            self.n_js += 1

    def _on_diagnostics(self, m: DiagnosticArray) -> None:
        parsed = parse_diagnostics(m)
        with self.lock:
            self.diagnostics.update(parsed)
            self.diagnostic_reports.extend(parsed.items())

    # queries -----------------------------------------------------------------------------------
    @staticmethod
    def _is_node(status_name: str, node_name: str, task: str = 'status') -> bool:
        """diagnostic_updater's naming: ``<node>: <task>``."""
        return status_name == f'{node_name}: {task}'

    def diag(self, node_name: str, task: str = 'status') -> dict[str, str]:
        """The latest ``/diagnostics`` values of task ``task`` of node ``node_name`` ({} before
        the first); ``task`` e.g. ``'joint_states topic status'``."""
        with self.lock:
            for k, v in self.diagnostics.items():
                if self._is_node(k, node_name, task):
                    return dict(v)
        return {}

    def diag_reports(self, node_name: str, task: str = 'status') -> list[dict[str, str]]:
        """Every kept ``/diagnostics`` report of that task, oldest first."""
        with self.lock:
            return [
                dict(v) for k, v in self.diagnostic_reports if self._is_node(k, node_name, task)
            ]

    def snapshot(
        self,
    ) -> tuple[tuple[int, np.ndarray] | None, tuple[int, np.ndarray] | None]:
        """(truth, estimate): the latest ``(stamp ns, R)`` of each, or None before the first."""
        with self.lock:
            truth, est = self.latest_truth, self.latest_estimate
        return (
            None if truth is None else (truth[0], so3.matrix_from_quat(truth[1])),
            None if est is None else (est[0], so3.matrix_from_quat(est[1])),
        )

    def latest_stamp(self, which: str = 'truth') -> int:
        """Largest stamp (ns) of ``sim/ground_truth`` (or ``'attitude'``) so far; 0 if none."""
        with self.lock:
            d = self.truth if which == 'truth' else self.attitude
            return max(d) if d else 0

    @staticmethod
    def wait(pred: Callable[[], Any], timeout: float = 20.0, poll: float = 0.02) -> bool:
        """Poll ``pred()`` until it is true (True) or ``timeout`` s passed (False); an exception
        in ``pred`` counts as false."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if pred():
                    return True
            except Exception:
                pass
            time.sleep(poll)
        return False

    @staticmethod
    def wait_future(fut: Future, timeout: float) -> Any:
        """``fut.result()`` once done, or None after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not fut.done():
            if time.monotonic() > deadline:
                return None
            time.sleep(0.01)
        return fut.result()

    def close(self) -> None:
        """Stop spinning and destroy the node (and the reorient client)."""
        self.spinner.stop(2.0)
        try:
            self.executor.remove_node(self.node)
            if self.reorient is not None:
                self.reorient.destroy()
            self.node.destroy_node()
        except Exception:
            pass
