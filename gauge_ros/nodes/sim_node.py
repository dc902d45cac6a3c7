"""sim: a free-floating robot in MuJoCo (:class:`gauge_ros.sim.FreeFloatingSim`) as a ROS robot.

The independent physics the gauge node is checked against: no external forces (gravity zero
by default), joint servos only, so the total angular momentum L is conserved and the base turns
only by the shape motion (paper eq. (35) ``omega = -Omega`` when L = 0).

Publishes (all stamped with the simulation time): ``joint_states`` (sensor_msgs/JointState,
``publish_rate`` Hz, default 500), ``imu`` (sensor_msgs/Imu: base angular velocity in the root
link, specific force), ``sim/ground_truth`` (nav_msgs/Odometry of the root link in ``world``),
``robot_description`` (std_msgs/String, transient_local) and ``/clock`` (``publish_clock``).
Subscribes ``joint_trajectory`` (trajectory_msgs/JointTrajectory) the way ros2_control's
joint_trajectory_controller does: cubic where velocities are given (quintic with
accelerations, linear with positions only), the last point held; a header stamp of 0 starts
now, otherwise at that (simulation) time; a first point after 0 is reached from the current
position.  Service ``sim/reset`` (std_srvs/Trigger): base back to the identity pose, joints to
their initial positions.

The simulation runs in its own thread, ``real_time_factor`` times the wall clock (0: as fast
as possible).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from rclpy.node import Node

from gauge_ros.errors import GaugeRosError
from gauge_ros.nodes.common import (
    Diagnostics,
    create_quiet_publisher,
    declare,
    declare_list,
    latched_qos,
    one_line,
    sensor_qos,
    spin_node_main,
)


def trajectory_from_msg(msg, joint_names, current_q):
    """trajectory_msgs/JointTrajectory -> (gauge_ros.trajectory.JointTrajectory, start stamp ns).

    Like joint_trajectory_controller: a trajectory whose first point lies after t = 0 starts
    from the current position (prepended at t = 0 with zero velocity).
    """
    from gauge_ros.errors import BadInputError, UnknownJointError
    from gauge_ros.trajectory import JointTrajectory

    names = list(msg.joint_names)
    if not names:
        raise BadInputError('joint_trajectory without joint_names')
    index = {n: i for i, n in enumerate(joint_names)}
    unknown = [n for n in names if n not in index]
    if unknown:
        raise UnknownJointError(f'joint_trajectory names joints the robot does not have: {unknown}')
    pts = list(msg.points)
    if not pts:
        raise BadInputError('joint_trajectory without points')
    n = len(names)
    times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in pts]
    pos = [list(p.positions) for p in pts]
    if any(len(p) != n for p in pos):
        raise BadInputError(f'joint_trajectory: every point needs {n} positions')
    has_v = all(len(p.velocities) == n for p in pts)
    has_a = has_v and all(len(p.accelerations) == n for p in pts)
    if not has_v and any(len(p.velocities) for p in pts):
        raise BadInputError(
            f'joint_trajectory: velocities must be given for every point ({n} each) or none'
        )
    vel = [list(p.velocities) for p in pts] if has_v else None
    acc = [list(p.accelerations) for p in pts] if has_a else None
    if times[0] > 0.0:
        q0 = [float(current_q[index[nm]]) for nm in names]
        times.insert(0, 0.0)
        pos.insert(0, q0)
        if vel is not None:
            vel.insert(0, [0.0] * n)
        if acc is not None:
            acc.insert(0, [0.0] * n)
    traj = JointTrajectory(
        names,
        np.array(times),
        np.array(pos, dtype=float),
        None if vel is None else np.array(vel, dtype=float),
        None if acc is None else np.array(acc, dtype=float),
    )
    start_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return traj, start_ns


class SimNode(Node):
    """MuJoCo free-floating robot; see the module docstring."""

    def __init__(self, **node_kwargs):
        node_kwargs.setdefault('node_name', 'sim')
        super().__init__(**node_kwargs)
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, JointState
        from std_msgs.msg import String
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

        from gauge_ros.model.robots import resolve_robot
        from gauge_ros.sim import FreeFloatingSim

        self.diag = Diagnostics(self)
        robot = str(
            declare(self, 'robot', '', 'URDF file, bundled robot or example-robot-data name')
        )
        timestep = float(declare(self, 'timestep', 2e-4, 'RK4 step (s)'))
        gravity = declare_list(self, 'gravity', 'double', 'world gravity (m/s^2), [] = zero') or [
            0.0,
            0.0,
            0.0,
        ]
        self.rate = float(
            declare(self, 'publish_rate', 500.0, 'joint_states / imu / ground truth rate (Hz)')
        )
        w0 = declare_list(
            self,
            'base_angular_velocity',
            'double',
            'initial base angular velocity (rad/s, root link)',
        )
        q0 = declare_list(
            self,
            'initial_positions',
            'double',
            'initial joint positions (joint order); [] = neutral',
        )
        self.rtf = float(
            declare(
                self, 'real_time_factor', 1.0, 'sim speed / wall clock; 0 = as fast as possible'
            )
        )
        self.publish_clock = bool(
            declare(self, 'publish_clock', True, 'publish /clock (rosgraph_msgs/Clock)')
        )
        clock_rate = float(
            declare(
                self,
                'clock_rate',
                100.0,
                'Hz of /clock (at most publish_rate; 0 = every joint_states sample)',
            )
        )
        servo_hz = float(
            declare(self, 'servo_frequency', 20.0, 'joint servo natural frequency (Hz)')
        )
        self.world_frame = str(
            declare(self, 'world_frame', 'world', 'frame_id of sim/ground_truth')
        )
        if not robot:
            raise GaugeRosError(
                'sim: parameter robot is not set (URDF file, bundled name or example-robot-data name)'
            )
        if not (self.rate > 0 and math.isfinite(self.rate)):
            raise GaugeRosError(f'sim: publish_rate must be > 0, got {self.rate}')
        if not (self.rtf >= 0 and math.isfinite(self.rtf)):
            raise GaugeRosError(f'sim: real_time_factor must be >= 0, got {self.rtf}')
        path = resolve_robot(robot)
        self.urdf_xml = path.read_text(encoding='utf-8')
        self.sim = FreeFloatingSim(
            self.urdf_xml,
            timestep=timestep,
            gravity=tuple(gravity),
            base_angular_velocity=w0 if w0 and any(w0) else None,
            initial_positions=q0 or None,
            servo_frequency=servo_hz,
        )
        self.steps_per_pub = max(1, int(round(1.0 / (self.rate * timestep))))
        self.period = self.steps_per_pub * timestep
        if abs(self.period - 1.0 / self.rate) > 1e-9:
            self.get_logger().warning(
                f'publish period rounded to {self.period:g} s '
                f'({self.steps_per_pub} steps of {timestep:g} s)'
            )
        # /clock costs every use_sim_time node of the graph one callback per message: publish it
        # at clock_rate (every clock_every-th sample), not at the joint_states rate
        self.clock_every = (
            1 if not (clock_rate > 0) else max(1, int(round(1.0 / (clock_rate * self.period))))
        )
        self._n_pub = 0
        self.lock = threading.Lock()
        self.names = list(self.sim.joint_names)

        self.pub_js = create_quiet_publisher(self, JointState, 'joint_states', sensor_qos())
        self.pub_imu = create_quiet_publisher(self, Imu, 'imu', sensor_qos())
        self.pub_gt = create_quiet_publisher(self, Odometry, 'sim/ground_truth', sensor_qos())
        self.pub_desc = create_quiet_publisher(self, String, 'robot_description', latched_qos())
        self.pub_clock = (
            create_quiet_publisher(self, Clock, '/clock', 10) if self.publish_clock else None
        )
        self.pub_desc.publish(String(data=self.urdf_xml))
        self.create_subscription(JointTrajectoryMsg, 'joint_trajectory', self._on_trajectory, 10)
        self.create_service(Trigger, 'sim/reset', self._on_reset)

        self.m_js = JointState(name=self.names)
        self.m_imu = Imu()
        self.m_imu.header.frame_id = self.sim.root_link
        self.m_imu.orientation_covariance[0] = -1.0  # no orientation estimate
        self.m_gt = Odometry()
        self.m_gt.header.frame_id = self.world_frame
        self.m_gt.child_frame_id = self.sim.root_link
        self.m_clock = Clock()
        self._Clock = Clock
        self.diag.set('robot', f'{path} ({len(self.names)} joints, {self.sim.total_mass:.4g} kg)')
        self.get_logger().info(
            f'simulating {path.name}: {len(self.names)} joints, timestep {timestep:g} s, '
            f'publishing at {1.0 / self.period:g} Hz, real time factor '
            f'{self.rtf:g}' + (' (as fast as possible)' if self.rtf == 0 else '')
        )
        self._running = True
        self.thread = threading.Thread(target=self._loop, name='gauge_ros_sim', daemon=True)
        # start the simulation when an executor first spins this node (a one-shot wall-clock
        # timer), not in the constructor: composed, the other nodes are still being built
        # (seconds) and would find a backlog of samples they can never catch up with
        self._start_timer = self.create_timer(0.0, self._start_loop)

    def _start_loop(self) -> None:
        timer, self._start_timer = self._start_timer, None
        if timer is not None:
            timer.cancel()
            self.destroy_timer(timer)
        if self._running and not self.thread.is_alive() and self.thread.ident is None:
            self.thread.start()

    # loop --------------------------------------------------------------------------------------
    def _loop(self) -> None:
        wall0, sim0 = time.monotonic(), self.sim.time
        started = wall0
        behind_logged = False
        while self._running:
            if not self.context.ok():
                return
            try:
                with self.lock:
                    self.sim.step(self.steps_per_pub)
                self._publish()
            except Exception as exc:
                if self._running and self.context.ok():
                    self.get_logger().error(f'simulation stopped: {one_line(exc)}')
                self._running = False
                return
            if self.rtf > 0:
                target = wall0 + (self.sim.time - sim0) / self.rtf
                lag = target - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
                elif lag < -0.25:  # cannot keep up: do not try to catch up in a burst
                    if not behind_logged and time.monotonic() - started > 3.0:
                        behind_logged = True
                        self.get_logger().warning(
                            f'simulation runs slower than real_time_factor {self.rtf:g}'
                        )
                    wall0, sim0 = time.monotonic(), self.sim.time

    def _publish(self) -> None:
        with self.lock:
            sim = self.sim
            t = sim.time
            q = sim.joint_positions()
            qd = sim.joint_velocities()
            p, quat = sim.base_pose()
            w = sim.base_angular_velocity()
            v = sim.base_linear_velocity()
            gyro, acc = sim.imu()
        ns = int(round(t * 1e9))
        sec, nsec = divmod(ns, 1_000_000_000)
        self._n_pub += 1
        if self.pub_clock is not None and (self._n_pub - 1) % self.clock_every == 0:
            c = self.m_clock
            c.clock.sec, c.clock.nanosec = sec, nsec
            self.pub_clock.publish(c)
        imu = self.m_imu
        imu.header.stamp.sec, imu.header.stamp.nanosec = sec, nsec
        av, la = imu.angular_velocity, imu.linear_acceleration
        av.x, av.y, av.z = gyro.tolist()
        la.x, la.y, la.z = acc.tolist()
        self.pub_imu.publish(imu)
        js = self.m_js
        js.header.stamp.sec, js.header.stamp.nanosec = sec, nsec
        js.position = q.tolist()
        js.velocity = qd.tolist()
        self.pub_js.publish(js)
        gt = self.m_gt
        gt.header.stamp.sec, gt.header.stamp.nanosec = sec, nsec
        pp, po = gt.pose.pose.position, gt.pose.pose.orientation
        pp.x, pp.y, pp.z = p.tolist()
        po.w, po.x, po.y, po.z = quat.tolist()
        R = _rot(quat)
        tl, ta = gt.twist.twist.linear, gt.twist.twist.angular
        tl.x, tl.y, tl.z = (R.T @ v).tolist()  # Odometry twist: child (root link) frame
        ta.x, ta.y, ta.z = w.tolist()
        self.pub_gt.publish(gt)
        self.diag.tick()

    # inputs ------------------------------------------------------------------------------------
    def _on_trajectory(self, msg) -> None:
        try:
            with self.lock:
                q_now, _ = self.sim.targets_at(self.sim.time)
                traj, start_ns = trajectory_from_msg(msg, self.names, q_now)
                start = None if start_ns == 0 else start_ns * 1e-9
                self.sim.set_trajectory(traj, start_time=start)
                now = self.sim.time
        except Exception as exc:
            self.diag.bad('bad_trajectory', one_line(exc))
            return
        self.get_logger().info(
            f'tracking a trajectory of {len(traj.joint_names)} joints, '
            f'{traj.num_points} points, {traj.duration:g} s, from sim time '
            f'{now if start is None else start:.3f} s'
        )

    def _on_reset(self, request, response):
        with self.lock:
            self.sim.reset()
        response.success = True
        response.message = 'base at the identity pose, joints at their initial positions'
        return response

    def stop(self) -> None:
        """Stop the simulation thread (before any node of the process is destroyed)."""
        self._running = False
        th = getattr(self, 'thread', None)
        if th is not None and th.is_alive() and th is not threading.current_thread():
            th.join(5.0)

    def destroy_node(self):
        self.stop()
        return super().destroy_node()


def _rot(q) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def main(args=None) -> int:
    return spin_node_main(SimNode, args, 'sim')


if __name__ == '__main__':
    raise SystemExit(main())
