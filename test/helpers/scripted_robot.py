"""A scripted robot for the planner's ``reorient`` loop: a node that executes every
``joint_trajectory`` it gets (positions and velocities interpolated from the points, in the
node clock) and publishes ``joint_states``, the ``gauge/attitude`` estimate and the ``imu`` gyro
on a fixed grid of ``rate`` Hz, with the base attitude a script chooses instead of physics.

Each motion (a trajectory of more than one point) turns the base about ``axis``: after motion
``k`` the estimate is ``residuals[k]`` rad short of ``target`` (rad about ``axis``, from the
attitude at the first motion's start), turned in proportion to the joint path traversed, and the
true attitude the gyro measures is ``truth_residuals[k]`` short of it (default: the estimate's).
One-point trajectories (the planner's hold) are recorded in ``holds``.  ``unsettled_after``: from
that motion on the joints never come to rest (a 0.05 rad/s wobble after the trajectory's end).
``attitude=False``: no ``gauge/attitude`` at all; ``imu=False``: no ``imu``.
``attitude_lag`` (s): each estimate is published that long after its stamp (a gauge node
working through a backlog; the joints and the gyro come on time).  ``attitude_stops``: no
estimate from the middle of that motion on (a gauge node that stopped).  ``namespace``: its
topics' (a test's own, so that nothing else on the domain publishes there).
"""

from __future__ import annotations

import math
import threading

import numpy as np
from geometry_msgs.msg import QuaternionStamped
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from gauge_ros.io.qos import sensor_qos
from gauge_ros.nodes.convert import ns_to_stamp

__all__ = ['ScriptedRobot']


class ScriptedRobot(Node):
    """See the module docstring."""

    def __init__(
        self,
        context,
        joint_names,
        target,
        residuals,
        truth_residuals=None,
        *,
        axis=(1.0, 0.0, 0.0),
        unsettled_after=None,
        attitude=True,
        imu=True,
        attitude_lag=0.0,
        attitude_stops=None,
        rate=100.0,
        namespace='',
    ):
        super().__init__('scripted_robot', context=context, namespace=namespace)
        self.names = list(joint_names)
        self.q = np.zeros(len(self.names))
        self.axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
        self.target = float(target)
        self.residuals = list(residuals)
        self.truth_residuals = list(truth_residuals or residuals)
        self.unsettled_after = unsettled_after
        self.attitude = attitude
        self.imu = imu
        self.attitude_lag = float(attitude_lag)
        self.attitude_stops = attitude_stops
        self._att_queue: list[tuple[float, QuaternionStamped]] = []  # (stamp s, message)
        self.lock = threading.Lock()
        self.motions: list[float] = []  # durations (s) of the trajectories executed
        self.holds = 0
        self._traj = None  # (t0 s, times, positions, velocities)
        self._angles = (0.0, 0.0)  # (estimate, truth) at the start of the current motion
        self._ends = (0.0, 0.0)  # ... at its end
        # (t0 s, point times, share of the joint path at each point) of the current motion
        self._motion_t = (0.0, np.array([0.0, 1.0]), np.array([0.0, 1.0]))
        self.pub_js = self.create_publisher(JointState, 'joint_states', sensor_qos())
        self.pub_att = self.create_publisher(QuaternionStamped, 'gauge/attitude', sensor_qos())
        self.pub_imu = self.create_publisher(Imu, 'imu', sensor_qos())
        self.create_subscription(JointTrajectory, 'joint_trajectory', self._on_traj, 10)
        self.period = 1.0 / rate
        self._next: float | None = None  # the next grid time to publish (s)
        self.create_timer(self.period, self._tick)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_traj(self, msg: JointTrajectory) -> None:
        with self.lock:
            if len(msg.points) <= 1:
                self.holds += 1
                self._traj = None
                return
            idx = [list(msg.joint_names).index(n) for n in self.names]
            t = np.array(
                [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
            )
            P = np.array([[p.positions[i] for i in idx] for p in msg.points])
            V = np.array(
                [
                    [p.velocities[i] for i in idx] if p.velocities else [0.0] * len(idx)
                    for p in msg.points
                ]
            )
            k = len(self.motions)
            now = self._now()
            est, tru = self._angles_at(now)
            self._angles = (est, tru)
            res = self.residuals[min(k, len(self.residuals) - 1)]
            tres = self.truth_residuals[min(k, len(self.truth_residuals) - 1)]
            self._ends = (self.target - res, self.target - tres)
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
            self._motion_t = (now, t, arc / arc[-1] if arc[-1] > 0 else np.linspace(0, 1, len(t)))
            self._traj = (now, t, P, V)
            self.motions.append(float(t[-1]))

    def _angles_at(self, now: float) -> tuple[float, float]:
        """(estimate, truth) rad about the axis at ``now``: the base turns in proportion to the
        joint path traversed (at rest, it does not turn)."""
        if not self.motions:
            return 0.0, 0.0
        t0, t, share = self._motion_t
        s = float(np.interp(now - t0, t, share))
        a0, a1 = self._angles, self._ends
        return a0[0] + s * (a1[0] - a0[0]), a0[1] + s * (a1[1] - a0[1])

    def _tick(self) -> None:
        """Publish the samples of the fixed grid (``rate`` Hz) up to now, each stamped at its
        grid time, as a sensor's come (late under load, never with gaps)."""
        now = self._now()
        if self._next is None:
            self._next = now
        while self._next <= now:
            self._sample(self._next)
            self._next += self.period
        while self._att_queue and self._att_queue[0][0] <= now - self.attitude_lag:
            self.pub_att.publish(self._att_queue.pop(0)[1])

    def _sample(self, now: float) -> None:
        with self.lock:
            v = np.zeros(len(self.names))
            if self._traj is not None:
                t0, t, P, V = self._traj
                el = now - t0
                self.q = np.array([np.interp(el, t, P[:, j]) for j in range(len(self.names))])
                if el <= t[-1]:
                    v = np.array([np.interp(el, t, V[:, j]) for j in range(len(self.names))])
            k = len(self.motions) - 1
            if self.unsettled_after is not None and k >= self.unsettled_after:
                v = v + 0.05 * math.sin(7.0 * now)
            est, _ = self._angles_at(now)
            stopped = self.attitude_stops is not None and (
                k > self.attitude_stops
                or (k == self.attitude_stops and now - self._motion_t[0] > 0.5 * self.motions[k])
            )
            dt = 1e-4
            rate = (self._angles_at(now + dt)[1] - self._angles_at(now - dt)[1]) / (2 * dt)
        ns = int(round(now * 1e9))
        js = JointState(name=self.names, position=self.q.tolist(), velocity=v.tolist())
        ns_to_stamp(ns, js.header.stamp)
        self.pub_js.publish(js)
        if self.attitude and not stopped:
            att = QuaternionStamped()
            ns_to_stamp(ns, att.header.stamp)
            c, s = math.cos(est / 2), math.sin(est / 2)
            att.quaternion.w, att.quaternion.x = c, s * self.axis[0]
            att.quaternion.y, att.quaternion.z = s * self.axis[1], s * self.axis[2]
            self._att_queue.append((now, att))
        if not self.imu:
            return
        imu = Imu()
        ns_to_stamp(ns, imu.header.stamp)
        w = rate * self.axis
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = (
            float(x) for x in w
        )
        imu.orientation_covariance[0] = -1.0
        self.pub_imu.publish(imu)
