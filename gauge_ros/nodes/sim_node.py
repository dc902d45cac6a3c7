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
position.  The same as an action: ``<controller_name>/follow_joint_trajectory``
(control_msgs/action/FollowJointTrajectory, :class:`FollowJointTrajectoryServer`).  ``payload``
welds a point mass to a link that only the sim knows of.  Service ``sim/reset``
(std_srvs/Trigger): base back to the identity pose, joints to their initial positions.

The simulation runs in its own thread, ``real_time_factor`` times the wall clock (0: as fast
as possible).

The truth as TF (:class:`gauge_ros.nodes.tf.LinkTF`, at ``tf_rate``): ``world_frame`` ->
``<frame_prefix><root>`` from MuJoCo's base pose and the links under ``frame_prefix`` (default
``truth/``; in a namespace ``/r1``: ``r1/truth/`` under ``r1/world``), so Foxglove and RViz
show it beside the estimate; ``sim/attitude_error`` (:class:`AttitudeError`) compares
``gauge/attitude`` with the truth stamp by stamp.
``real_time_factor``, ``clock_rate``, ``world_frame`` and the TF parameters take effect when set
at run time; the others are read-only.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from control_msgs.action import FollowJointTrajectory
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from gauge_ros import rosdistro
from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.cleaning import one_line
from gauge_ros.gauge import so3
from gauge_ros.io.qos import create_quiet_publisher, latched_qos, sensor_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.model.robots import resolve_robot
from gauge_ros.nodes.convert import (
    TrajectoryGoalError,
    array_to_point,
    array_to_vector3,
    duration_to_seconds,
    joint_tolerances,
    ns_to_stamp,
    quat_msg_to_wxyz,
    seconds_to_duration,
    stamp_to_ns,
    trajectory_from_msg,
    validate_trajectory_goal,
    wxyz_to_quat_msg,
)
from gauge_ros.nodes.diagnostics import Diagnostics
from gauge_ros.nodes.lifecycle import spin_node_main
from gauge_ros.nodes.params import ParamSpec, declare_table, finite_vector, with_defaults
from gauge_ros.nodes.tf import LinkTF, namespace_prefix

if TYPE_CHECKING:
    from gauge_ros.sim import FreeFloatingSim
    from gauge_ros.trajectory import JointTrajectory


def _parse_payload(text: str) -> tuple[str, float, tuple[float, ...]] | None:
    """'LINK,MASS,X,Y,Z' -> (link, mass, (x, y, z)) for FreeFloatingSim, '' -> None."""
    if not text.strip():
        return None
    parts = [p.strip() for p in text.split(',')]
    if len(parts) != 5:
        raise GaugeRosError(f"payload: expected 'LINK,MASS,X,Y,Z', got {text!r}")
    try:
        mass, *xyz = (float(v) for v in parts[1:])
    except ValueError:
        raise GaugeRosError(f'payload: MASS, X, Y, Z must be numbers, got {text!r}') from None
    if not (mass > 0 and all(math.isfinite(v) for v in xyz)):
        raise GaugeRosError(f'payload: MASS > 0 and finite X, Y, Z needed, got {text!r}')
    return parts[0], mass, tuple(xyz)


def _payload_error(text: str) -> str | None:
    try:
        _parse_payload(text)
    except GaugeRosError as exc:
        return str(exc)
    return None


class AttitudeError:
    """``sim/attitude_error`` (geometry_msgs/Vector3Stamped): the rotation vector, in degrees,
    of the gauge node's ``gauge/attitude`` against the true root-link attitude of the same stamp,
    both relative to the first stamp they share: ``log((Rt0^T Rt)^T (Re0^T Re))`` (its norm is
    the error angle; Foxglove plots it).  At most ``tf_rate`` per second of stamps; meaningful
    when the gauge node tracks the root link (the default reference frame)."""

    def __init__(self, node: SimNode) -> None:
        self.node = node
        self.lock = threading.Lock()
        self.truths: dict[int, np.ndarray] = {}
        self.ref: tuple[np.ndarray, np.ndarray] | None = None  # (Rt0, Re0)
        self.last_ns: int | None = None
        self.msg = Vector3Stamped()
        self.msg.header.frame_id = node.sim.root_link
        self.pub = create_quiet_publisher(node, Vector3Stamped, 'sim/attitude_error', sensor_qos())
        node.create_subscription(
            QuaternionStamped, 'gauge/attitude', self._on_estimate, sensor_qos(), raw=True
        )

    def restart(self) -> None:
        """Forget the truths and the reference pair (``sim/reset``)."""
        with self.lock:
            self.truths.clear()
            self.ref = None

    def truth(self, ns: int, quat_wxyz: np.ndarray) -> None:
        """Remember the truth of stamp ``ns`` (the last ~2 s; sim thread)."""
        with self.lock:
            self.truths[ns] = quat_wxyz
            if len(self.truths) > 4096:
                for k in sorted(self.truths)[:1024]:
                    del self.truths[k]

    def _on_estimate(self, data: bytes) -> None:
        dt = self.node.tf.dt_ns
        m = deserialize_message(data, QuaternionStamped)
        ns = stamp_to_ns(m.header.stamp)
        last = self.last_ns
        if dt and last is not None and 0 <= ns - last < dt:
            return
        with self.lock:
            qt = self.truths.get(ns)
        if qt is None:
            return
        self.last_ns = ns
        Rt = so3.matrix_from_quat(qt)
        Re = so3.matrix_from_quat(quat_msg_to_wxyz(m.quaternion))
        if self.ref is None:
            self.ref = (Rt, Re)
        Rt0, Re0 = self.ref
        err = so3.log((Rt0.T @ Rt).T @ (Re0.T @ Re))
        self.msg.header.stamp = m.header.stamp
        array_to_vector3(err * (180.0 / math.pi), self.msg.vector)
        self.pub.publish(self.msg)


def _frame_name(value: str) -> str | None:
    return None if value.strip() else 'a frame name cannot be empty'


#: the sim's parameters, in declaration order (after ``diagnostics_period``)
PARAMS = (
    ParamSpec('robot', '', 'URDF file, bundled robot or example-robot-data name', read_only=True),
    ParamSpec('timestep', 2e-4, 'RK4 step (s)', range=(1e-7, 1.0), read_only=True),
    ParamSpec(
        'gravity',
        description='world gravity (m/s^2), [] = zero',
        check=finite_vector(3),
        read_only=True,
        list_kind='double',
    ),
    ParamSpec(
        'publish_rate',
        500.0,
        'joint_states / imu / ground truth rate (Hz)',
        range=(1e-3, 1e6),
        read_only=True,
        attr='rate',
    ),
    ParamSpec(
        'base_angular_velocity',
        description='initial base angular velocity (rad/s, root link)',
        check=finite_vector(3),
        read_only=True,
        list_kind='double',
    ),
    ParamSpec(
        'initial_positions',
        description='initial joint positions (joint order); [] = neutral',
        read_only=True,
        list_kind='double',
    ),
    ParamSpec(
        'real_time_factor',
        1.0,
        'sim speed / wall clock; 0 = as fast as possible',
        range=(0.0, 1e6),
        attr='rtf',
        on_change='_set_rtf',
    ),
    ParamSpec(
        'publish_clock',
        True,
        'publish /clock (rosgraph_msgs/Clock)',
        read_only=True,
        attr='publish_clock',
    ),
    ParamSpec(
        'clock_rate',
        100.0,
        'Hz of /clock (at most publish_rate; 0 = every joint_states sample)',
        range=(0.0, 1e6),
        attr='clock_rate',
        on_change='_set_clock_rate',
    ),
    ParamSpec(
        'servo_frequency',
        20.0,
        'joint servo natural frequency (Hz)',
        range=(1e-3, 1e4),
        read_only=True,
    ),
    ParamSpec(
        'world_frame',
        'world',
        'frame_id of sim/ground_truth and the parent of the truth TF (default: world, in '
        'a namespace /r1: r1/world)',
        check=_frame_name,
        attr='world_frame',
        on_change='_set_world_frame',
    ),
    ParamSpec(
        'imu_noise',
        0.0,
        'rad/s: standard deviation of white noise added to each imu gyro sample per axis',
        range=(0.0, 100.0),
        read_only=True,
    ),
    ParamSpec(
        'imu_bias',
        description='rad/s: constant bias added to the imu gyro (IMU axes), [] = none',
        check=finite_vector(3),
        read_only=True,
        list_kind='double',
    ),
    ParamSpec('imu_seed', 0, 'seed of the imu noise', range=(0, 2**31 - 1), read_only=True),
    ParamSpec(
        'payload',
        '',
        "'LINK,MASS,X,Y,Z': a point mass (kg) welded to LINK at (X, Y, Z) m in its frame, "
        'unknown to the other nodes ("" = none)',
        check=_payload_error,
        read_only=True,
    ),
)


class SimNode(Node):
    """MuJoCo free-floating robot; see the module docstring."""

    # set from PARAMS
    rate: float
    rtf: float
    publish_clock: bool
    clock_rate: float
    world_frame: str

    def __init__(self, **node_kwargs: Any) -> None:
        node_kwargs.setdefault('node_name', 'sim')
        super().__init__(**node_kwargs)
        self.diag = Diagnostics(self)
        self._repace = False
        # in a namespace (/r1) the robot's own world frame, r1/world, unless one is given
        p = declare_table(self, with_defaults(PARAMS, world_frame=namespace_prefix(self) + 'world'))
        if not p['robot']:
            raise GaugeRosError(
                'sim: parameter robot is not set '
                '(URDF file, bundled name or example-robot-data name)'
            )
        path = resolve_robot(p['robot'])
        self.urdf_xml = path.read_text(encoding='utf-8')
        self.sim = self._make_sim(p)
        timestep = p['timestep']
        self.steps_per_pub = max(1, int(round(1.0 / (self.rate * timestep))))
        self.period = self.steps_per_pub * timestep
        if abs(self.period - 1.0 / self.rate) > 1e-9:
            self.get_logger().warning(
                f'publish period rounded to {self.period:g} s '
                f'({self.steps_per_pub} steps of {timestep:g} s)'
            )
        # /clock costs every use_sim_time node of the graph one callback per message: publish it
        # at clock_rate (every clock_every-th sample), not at the joint_states rate
        self._set_clock_rate(self.clock_rate)
        self._n_pub = 0
        self.lock = threading.Lock()
        self.names = list(self.sim.joint_names)
        # a real gyro: bias and white noise (none by default: the ideal sensor, bit for bit)
        self._gyro_noise = float(p['imu_noise'])
        self._gyro_bias = np.array(p['imu_bias'], dtype=float) if p['imu_bias'] else None
        self._gyro_rng = np.random.default_rng(int(p['imu_seed']))
        self._make_io()
        self._make_messages()
        # the truth as TF, under frame_prefix (default truth/): world -> truth/<root>, the links
        self.tf = LinkTF(self, default_prefix='truth/', world=self.world_frame)
        self.tf.set_model(FreeFloatingModel.from_urdf_string(self.urdf_xml, source=str(path)))
        tree = self.tf.tree
        assert tree is not None  # set_model made it
        self.diag.hardware_id = tree.pm.name or self.sim.root_link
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
        self._start_timer: Timer | None = self.create_timer(0.0, self._start_loop)

    def _make_sim(self, p: dict[str, Any]) -> FreeFloatingSim:
        """The MuJoCo model of ``urdf_xml`` with the parameters' start state and payload."""
        from gauge_ros.sim import FreeFloatingSim  # noqa: PLC0415 - mujoco: only the sim needs it

        w0, q0 = p['base_angular_velocity'], p['initial_positions']
        return FreeFloatingSim(
            self.urdf_xml,
            timestep=p['timestep'],
            gravity=tuple(p['gravity'] or [0.0, 0.0, 0.0]),
            base_angular_velocity=w0 if w0 and any(w0) else None,
            initial_positions=q0 or None,
            servo_frequency=p['servo_frequency'],
            payload=_parse_payload(p['payload']),
        )

    def _make_io(self) -> None:
        """Publishers (robot_description sent at once), trajectory input, services, action."""
        self.pub_js = create_quiet_publisher(self, JointState, 'joint_states', sensor_qos())
        self.pub_imu = create_quiet_publisher(self, Imu, 'imu', sensor_qos())
        self.pub_gt = create_quiet_publisher(self, Odometry, 'sim/ground_truth', sensor_qos())
        self.pub_desc = create_quiet_publisher(self, String, 'robot_description', latched_qos())
        self.pub_clock = (
            create_quiet_publisher(self, Clock, '/clock', 10) if self.publish_clock else None
        )
        self.pub_desc.publish(String(data=self.urdf_xml))
        self.create_subscription(JointTrajectoryMsg, 'joint_trajectory', self._on_trajectory, 10)
        self.error = AttitudeError(self)
        self.create_service(Trigger, 'sim/reset', self._on_reset)
        self.fjt = FollowJointTrajectoryServer(self)

    def _make_messages(self) -> None:
        """The output messages, reused sample to sample."""
        self.m_js = JointState(name=self.names)
        self.m_imu = Imu()
        self.m_imu.header.frame_id = self.sim.root_link
        self.m_imu.orientation_covariance[0] = -1.0  # no orientation estimate
        self.m_gt = Odometry()
        self.m_gt.header.frame_id = self.world_frame
        self.m_gt.child_frame_id = self.sim.root_link
        self.m_clock = Clock()

    # parameters set at run time ------------------------------------------------------------------
    def _set_rtf(self, value: float) -> None:
        self.rtf = float(value)
        self._repace = True  # the loop takes a new (wall, sim) time reference

    def _set_clock_rate(self, rate: float) -> None:
        self.clock_rate = float(rate)
        self.clock_every = 1 if not (rate > 0) else max(1, int(round(1.0 / (rate * self.period))))

    def _set_world_frame(self, frame: str) -> None:
        self.world_frame = frame
        self.m_gt.header.frame_id = frame
        self.tf.set_world(frame)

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
            if self._repace:
                self._repace = False
                wall0, sim0 = time.monotonic(), self.sim.time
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
        if self._gyro_bias is not None:
            gyro = gyro + self._gyro_bias
        if self._gyro_noise > 0.0:
            gyro = gyro + self._gyro_noise * self._gyro_rng.standard_normal(3)
        ns = int(round(t * 1e9))
        self._n_pub += 1
        if self.pub_clock is not None and (self._n_pub - 1) % self.clock_every == 0:
            c = self.m_clock
            ns_to_stamp(ns, c.clock)
            self.pub_clock.publish(c)
        imu = self.m_imu
        ns_to_stamp(ns, imu.header.stamp)
        array_to_vector3(gyro, imu.angular_velocity)
        array_to_vector3(acc, imu.linear_acceleration)
        self.pub_imu.publish(imu)
        js = self.m_js
        ns_to_stamp(ns, js.header.stamp)
        js.position = q.tolist()
        js.velocity = qd.tolist()
        self.pub_js.publish(js)
        gt = self.m_gt
        ns_to_stamp(ns, gt.header.stamp)
        array_to_point(p, gt.pose.pose.position)
        wxyz_to_quat_msg(quat, gt.pose.pose.orientation)
        R = so3.matrix_from_quat(quat)
        # Odometry twist: child (root link) frame
        array_to_vector3(R.T @ v, gt.twist.twist.linear)
        array_to_vector3(w, gt.twist.twist.angular)
        self.pub_gt.publish(gt)
        self.error.truth(ns, quat)
        if self.tf.due(ns):
            self.tf.publish(ns_to_stamp(ns), q, (R, p))
        self.diag.tick()

    # inputs ------------------------------------------------------------------------------------
    def _on_trajectory(self, msg: JointTrajectoryMsg) -> None:
        try:
            with self.lock:
                q_now, _ = self.sim.targets_at(self.sim.time)
                traj, start_ns = trajectory_from_msg(msg, self.names, q_now)
                start = None if start_ns == 0 else start_ns * 1e-9
                self.fjt.preempt()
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

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        with self.lock:
            self.sim.reset()
        self.error.restart()
        response.success = True
        response.message = 'base at the identity pose, joints at their initial positions'
        return response

    def stop(self) -> None:
        """Stop the simulation thread (before any node of the process is destroyed)."""
        self._running = False
        th = getattr(self, 'thread', None)
        if th is not None and th.is_alive() and th is not threading.current_thread():
            th.join(5.0)

    def destroy_node(self) -> None:
        """Stop the simulation thread, then destroy the node."""
        self.stop()
        return super().destroy_node()


#: the action server's parameters (declared on the sim node, live ones set on the server)
FJT_PARAMS = (
    ParamSpec(
        'controller_name',
        'joint_trajectory_controller',
        'serves <controller_name>/follow_joint_trajectory ("" = no action server)',
        read_only=True,
    ),
    ParamSpec(
        'controller_joints',
        description="the controller's joints ([] = all joints of the robot)",
        read_only=True,
        list_kind='string',
    ),
    ParamSpec(
        'allow_partial_joints_goal',
        False,
        "accept goals naming only some of the controller's joints",
        attr='allow_partial',
    ),
    ParamSpec(
        'action_monitor_rate',
        20.0,
        'Hz of feedback and tolerance checks (from the next goal on)',
        range=(0.1, 1e4),
        attr='monitor_rate',
    ),
    ParamSpec(
        'constraints.trajectory',
        0.0,
        'default path tolerance, |position error| while moving (rad or m, 0 = none)',
        range=(0.0, 1e6),
        attr='path_tol',
    ),
    ParamSpec(
        'constraints.goal',
        0.0,
        'default goal tolerance, |position error| at the end (rad or m, 0 = none)',
        range=(0.0, 1e6),
        attr='goal_tol',
    ),
    ParamSpec(
        'constraints.stopped_velocity_tolerance',
        0.01,
        'default goal velocity tolerance (rad/s or m/s, 0 = none)',
        range=(0.0, 1e6),
        attr='stopped_vel',
    ),
    ParamSpec(
        'constraints.goal_time',
        0.0,
        's after the last point to reach the goal tolerance (0 = wait)',
        range=(0.0, 1e6),
        attr='goal_time',
    ),
)


class FollowJointTrajectoryServer:
    """``<controller_name>/follow_joint_trajectory`` (control_msgs/action/FollowJointTrajectory)
    served the way ros2_control's joint_trajectory_controller (JTC) does, on the sim's servos.

    * Validation (:func:`~gauge_ros.nodes.convert.validate_trajectory_goal`): a bad goal is
      accepted and aborted at once with the JTC error code (INVALID_JOINTS, INVALID_GOAL,
      OLD_HEADER_TIMESTAMP) and a one-line ``error_string``, so the client learns why (ROS 2's
      JTC rejects it at the goal response, where no result can carry a code).
    * Timing: header stamp 0 starts now, otherwise at that simulation time (a start in the past
      that still ends in the future is joined mid-way, as JTC samples it); a first point after
      0 is reached from the current position.  Interpolation from the fields given: linear
      (positions), cubic (+ velocities), quintic (+ accelerations).
    * Feedback at ``action_monitor_rate``: desired, actual and error (desired - actual).
    * Path tolerance (goal entries, else ``constraints.trajectory``; 0 = not checked) on the
      tracking error while moving: PATH_TOLERANCE_VIOLATED, the joints hold where they are.
      Goal tolerance after the last point (goal entries, else ``constraints.goal``; velocity:
      ``constraints.stopped_velocity_tolerance``): success once within; past
      ``goal_time_tolerance`` (the goal's, else ``constraints.goal_time``; 0 = wait) without:
      GOAL_TOLERANCE_VIOLATED, holding.
    * Cancel: the joints hold at their measured positions.  A new goal (or a
      ``joint_trajectory`` message) preempts the active one: aborted with INVALID_GOAL,
      'Current goal cancelled due to new incoming action.' (JTC's words).
    """

    PREEMPTED = 'Current goal cancelled due to new incoming action.'

    # set from FJT_PARAMS
    allow_partial: bool
    monitor_rate: float
    path_tol: float
    goal_tol: float
    stopped_vel: float
    goal_time: float

    def __init__(self, node: SimNode) -> None:
        self.node = node
        self.FJT = FollowJointTrajectory
        p = declare_table(node, FJT_PARAMS, target=self)
        joints = p['controller_joints']
        unknown = [j for j in joints if j not in node.names]
        if unknown:
            raise GaugeRosError(f'sim: controller_joints {unknown} are not joints of the robot')
        self.joints = list(joints) or list(node.names)
        self.active: _TrajectoryGoal | None = None  # the executing goal
        self.cols = np.array([node.names.index(j) for j in self.joints], dtype=int)
        self.server = None
        if p['controller_name']:
            self.server = ActionServer(
                node,
                FollowJointTrajectory,
                f'{p["controller_name"]}/follow_joint_trajectory',
                execute_callback=self._execute,
                goal_callback=lambda goal: GoalResponse.ACCEPT,
                cancel_callback=lambda gh: CancelResponse.ACCEPT,
            )

    def preempt(self) -> None:
        """The active goal ends (a new goal or a joint_trajectory message took the servos)."""
        run, self.active = self.active, None
        if run is not None:
            run.end('preempted', self.FJT.Result.INVALID_GOAL, self.PREEMPTED)

    def hold(self, joints: Sequence[str], q_all: np.ndarray) -> None:
        """Hold ``joints`` at the positions ``q_all`` (robot joint order) has for them."""
        idx = [self.node.names.index(j) for j in joints]
        self.node.sim.set_joint_targets({j: float(q_all[i]) for j, i in zip(joints, idx)})

    async def _execute(self, goal_handle: ServerGoalHandle) -> Any:
        node, R = self.node, self.FJT.Result
        g = goal_handle.request
        result = R()
        try:
            with node.lock:
                now_ns = int(round(node.sim.time * 1e9))
                start_ns = validate_trajectory_goal(
                    g.trajectory, self.joints, now_ns, self.allow_partial
                )
                names = list(g.trajectory.joint_names)
                path = joint_tolerances(g.path_tolerance, names, (self.path_tol, 0.0, 0.0))
                goal = joint_tolerances(
                    g.goal_tolerance, names, (self.goal_tol, self.stopped_vel, 0.0)
                )
                q_now, _ = node.sim.targets_at(node.sim.time)
                traj, _ = trajectory_from_msg(g.trajectory, node.names, q_now)
                self.preempt()
                start = node.sim.time if start_ns == 0 else start_ns * 1e-9
                node.sim.set_trajectory(traj, start_time=start)
        except TrajectoryGoalError as exc:
            result.error_code, result.error_string = exc.code, ' '.join(str(exc).split())
            node.get_logger().warning(f'follow_joint_trajectory: {result.error_string}')
            goal_handle.abort()
            return result
        except Exception as exc:
            result.error_code = R.INVALID_GOAL
            result.error_string = one_line(exc)
            goal_handle.abort()
            return result
        gtt = duration_to_seconds(g.goal_time_tolerance)
        run = _TrajectoryGoal(self, goal_handle, traj, start, path, goal, gtt or self.goal_time)
        self.active = run
        node.get_logger().info(
            f'follow_joint_trajectory: {len(names)} joints, {traj.num_points} points, '
            f'{traj.duration:g} s from sim time {start:.3f} s'
        )
        timer = node.create_timer(1.0 / self.monitor_rate, run.tick)
        try:
            done = await run.done
            assert done is not None  # end() sets a result
            outcome, code, text = done
        finally:
            timer.cancel()
            node.destroy_timer(timer)
            if self.active is run:
                self.active = None
        result.error_code, result.error_string = code, text
        if outcome == 'succeeded':
            goal_handle.succeed()
        elif outcome == 'canceled':
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return result


class _TrajectoryGoal:
    """One executing FollowJointTrajectory goal: feedback and the tolerance checks (sim time)."""

    def __init__(
        self,
        server: FollowJointTrajectoryServer,
        goal_handle: ServerGoalHandle,
        traj: JointTrajectory,
        start: float,
        path_tol: np.ndarray,
        goal_tol: np.ndarray,
        goal_time: float,
    ) -> None:
        self.server, self.goal_handle, self.traj = server, goal_handle, traj
        self.start, self.path_tol, self.goal_tol = float(start), path_tol, goal_tol
        self.goal_time = float(goal_time)
        node = server.node
        self.cols = np.array([node.names.index(j) for j in traj.joint_names], dtype=int)
        self.done: Future[tuple[str, int, str]] = Future()
        fb = server.FJT.Feedback()
        fb.header.frame_id = ''
        fb.joint_names = list(traj.joint_names)
        self.feedback = fb

    def end(self, outcome: str, code: int, text: str) -> None:
        """End the goal (once): ``outcome`` 'succeeded', 'canceled', 'aborted' or 'preempted'."""
        if not self.done.done():
            self.done.set_result((outcome, int(code), text))

    def tick(self) -> None:
        """Timer callback (``action_monitor_rate``): cancel, feedback and the tolerances."""
        if self.done.done():
            return
        node, R = self.server.node, self.server.FJT.Result
        with node.lock:
            t = node.sim.time
            q = node.sim.joint_positions()
            qd = node.sim.joint_velocities()
            if self.goal_handle.is_cancel_requested:
                self.server.hold(self.traj.joint_names, q)
                self.end('canceled', R.SUCCESSFUL, 'canceled: holding the measured positions')
                return
        rel = t - self.start
        qa, qda = q[self.cols], qd[self.cols]
        qr, qdr, qddr = self.traj.evaluate(max(rel, 0.0))
        fb = self.feedback
        ns_to_stamp(int(round(t * 1e9)), fb.header.stamp)
        fb.desired.positions, fb.desired.velocities = qr.tolist(), qdr.tolist()
        fb.desired.accelerations = qddr.tolist()
        fb.actual.positions, fb.actual.velocities = qa.tolist(), qda.tolist()
        fb.error.positions, fb.error.velocities = (qr - qa).tolist(), (qdr - qda).tolist()
        if rosdistro.current().fjt_feedback_index:  # control_msgs 6 (kilted); not jazzy's 5.9
            fb.index = int(np.searchsorted(self.traj.times, rel, side='right')) - 1
        seconds_to_duration(max(rel, 0.0), fb.desired.time_from_start)
        self.goal_handle.publish_feedback(fb)
        err = np.abs(np.stack([qr - qa, qdr - qda]))  # (2, n)
        names = self.traj.joint_names
        if rel < self.traj.times[-1]:
            if rel < 0.0:
                return
            bad = _violations(err, self.path_tol, names)
            if bad:
                with node.lock:
                    self.server.hold(names, node.sim.joint_positions())
                self.end('aborted', R.PATH_TOLERANCE_VIOLATED, f'path tolerance violated: {bad}')
            return
        end_err = np.abs(np.stack([qr - qa, qda]))  # at the goal: the velocity itself
        bad = _violations(end_err, self.goal_tol, names)
        if not bad:
            self.end('succeeded', R.SUCCESSFUL, '')
        elif self.goal_time > 0 and rel > self.traj.times[-1] + self.goal_time:
            with node.lock:
                self.server.hold(names, node.sim.joint_positions())
            self.end('aborted', R.GOAL_TOLERANCE_VIOLATED, f'goal tolerance violated: {bad}')


def _violations(err: np.ndarray, tol: np.ndarray, names: Sequence[str]) -> str:
    """'joint: position err > tol, ...' where |error| exceeds a checked (> 0) tolerance;
    ``err`` (2, n) position and velocity errors, ``tol`` (n, 3)."""
    out = []
    for k, what in enumerate(('position', 'velocity')):
        for i, name in enumerate(names):
            if tol[i, k] > 0 and err[k, i] > tol[i, k]:
                out.append(f'{name} {what} error {err[k, i]:.3g} > {tol[i, k]:.3g}')
    return ', '.join(out[:4]) + (f' (+{len(out) - 4} more)' if len(out) > 4 else '')


def main(args: list[str] | None = None) -> int:
    """``sim`` executable: spin a SimNode until Ctrl-C / SIGTERM."""
    return spin_node_main(SimNode, args, 'sim')


if __name__ == '__main__':
    raise SystemExit(main())
