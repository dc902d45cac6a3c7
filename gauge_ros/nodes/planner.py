"""Planner node (``planner``): torque-free reorientation as a service and as an action.

Serves ``plan_attitude`` (gauge_ros_interfaces/srv/PlanAttitude) and the ``reorient`` action
(gauge_ros_interfaces/action/Reorient) with :func:`gauge_ros.planning.plan_attitude`.

* Start shape: the request's ``start`` JointState, or (empty) the latest ``joint_states``;
  joints a non-empty start leaves out take their latest measured (else neutral) value.
* ``return_to_start``: true = closed loop back to the start shape; false = the final shape is
  left free (the planner may end elsewhere; usually fewer loops).
* ``execute`` (service) publishes the trajectory on ``joint_trajectory``
  (trajectory_msgs/JointTrajectory, header stamp 0 = start now, as joint_trajectory_controller).
* ``reorient``: plans, publishes, then reports feedback from ``gauge/attitude``
  (geometry_msgs/QuaternionStamped, the gauge node's estimate): rotation since the goal started,
  progress (0..1 of the duration, node clock) and error.  The result carries the achieved error
  as the gauge node estimated it after the motion (plus ``settle_time``).  Cancel holds the current
  joint positions (a one-point trajectory).  **A second goal while one executes is rejected**.
* Bad requests (zero/NaN quaternion, unknown joints, duration <= 0, start outside the limits, a
  target that does not fit) answer ``success=false`` with a one-line message; the node keeps
  running.

Parameters: ``urdf_path`` / ``robot_description`` / ``reference_frame`` (or the
``robot_description`` topic, see :class:`~gauge_ros.nodes.model_source.RobotModelSource`),
``trajectory_rate`` (points per second, 50), ``settle_time`` (s, 0.5),
``feedback_rate`` (Hz, 10), ``use_angular_momentum`` (default false = L is zero; true: plan
with the angular momentum L of the latest ``gauge_state``, expressed in the current base frame,
when it would turn the base by more than ``angular_momentum_min_drift`` (0.005 rad) over the
duration; the target is then the attitude at the end, drift included).  The rotation so far
is measured from the gauge estimate stamped at the start of the motion (the estimate may lag
the clock on a busy machine).

Execution (``execution``): ``topic`` publishes ``joint_trajectory``; ``action`` sends one
control_msgs/action/FollowJointTrajectory goal per controller (``controllers``,
``controller_joints.<name>``) to ``<name>/follow_joint_trajectory`` with ``path_tolerance`` /
``goal_tolerance`` / ``goal_time_tolerance``, as MoveIt does; a controller's error code ends the
``reorient`` goal (``error_code``, ``success=false``) and a cancel is forwarded to the
controllers.  Closed loop (``max_corrections`` > 0): at rest after the plan, the residual
``R_s^T R_target`` of the gauge estimate is corrected by a loop plan from the current shape
back to it (``correction_duration``), until the error is within ``tolerance`` (deg); the
corrections are least-effort loops (``correction_objective: effort``, the default; velocity
where none plans), whose area shrinks with the residual, so an unknown model error leaves a
fixed share of each residual (:meth:`PlannerNode.plan_correction`).
``measure: attitude`` (default) measures the rotation so far (feedback, corrections, result)
from ``gauge/attitude``: with the gauge node's ``imu_mode: fuse`` that is the IMU-fused
estimate, which falls back from the URDF's gauge prediction to the gyro where the URDF is off
(a payload it lacks; :mod:`gauge_ros.estimation.fusion`), so the loop closes on it
(test/test_reorient_closed_loop.py: Solo12 with an unknown 0.4 kg payload ends 0.03 deg
from a 30 deg target by the sim's truth, open loop 3.25 deg; the hextilt with its URDF
friction and effort limits 0.195 deg from 10 deg after 8 corrections, open loop 3.89 deg).
``measure: imu`` integrates the ``imu`` gyro since the goal started instead (its axes taken
as the reference frame's, as the sim's; no bias correction): for a gauge node that does not
fuse the imu.
"""

from __future__ import annotations

import math
import time

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node

from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.cleaning import one_line
from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos
from gauge_ros.nodes.convert import (
    quat_msg_to_wxyz,
    stamp_to_ns,
    trajectory_to_msg,
    vector3_to_array,
    wxyz_to_quat_msg,
)
from gauge_ros.nodes.diagnostics import Diagnostics
from gauge_ros.nodes.lifecycle import spin_node_main
from gauge_ros.nodes.model_source import RobotModelSource
from gauge_ros.nodes.params import declare, declare_list


class PlannerNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__('planner', **node_kwargs)
        from geometry_msgs.msg import QuaternionStamped
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory as JT

        from gauge_ros_interfaces.action import Reorient
        from gauge_ros_interfaces.srv import PlanAttitude

        def live(attr):
            return lambda v: setattr(self, attr, v)

        self.rate_hz = declare(
            self,
            'trajectory_rate',
            50.0,
            'trajectory points per second',
            range=(0.1, 1e4),
            on_change=live('rate_hz'),
        )
        self.settle_time = declare(
            self,
            'settle_time',
            0.5,
            's after the motion before the result',
            range=(0.0, 3600.0),
            on_change=live('settle_time'),
        )
        self.feedback_rate = declare(
            self,
            'feedback_rate',
            10.0,
            'Hz of reorient feedback (from the next goal on)',
            range=(0.1, 1e3),
            on_change=live('feedback_rate'),
        )
        self.use_L = False
        self._gauge_state_sub = None
        use_L = declare(
            self,
            'use_angular_momentum',
            False,
            'plan with the angular momentum L of gauge_state (dynamic start)',
            on_change=self._set_use_L,
        )
        self.min_drift = declare(
            self,
            'angular_momentum_min_drift',
            0.005,
            'rad: ignore an L that would turn the base by less over the duration',
            range=(0.0, 100.0),
            on_change=live('min_drift'),
        )
        self.last_L = None  # L in the current base frame (from gauge_state)
        from collections import deque

        self.att_hist = deque(maxlen=20000)  # (stamp ns, wxyz) of gauge/attitude
        self.diag = Diagnostics(self)
        self.model = None
        self.last_js = None  # (names, positions)
        self.last_att = None  # wxyz from gauge/attitude
        self.last_att_ns = 0  # its header stamp
        self.busy = False
        self._motion = None  # _MotionMonitor while a reorient goal executes
        self.rest_velocity = declare(
            self,
            'rest_velocity',
            1e-3,
            'rad/s (m/s): joints slower than this are at rest (end of a reorient; next goal on)',
            range=(0.0, 1e3),
            on_change=live('rest_velocity'),
        )
        self._declare_execution()
        self.models = RobotModelSource(self, self._on_model, self.diag)
        # joint_states and gauge/attitude arrive at the robot's rate (up to 1 kHz) but are needed
        # only as "the latest" between goals: take them raw (CDR bytes, no Python message) and
        # deserialise the latest one on demand; every sample only while a reorient executes
        self._JointState, self._QuaternionStamped = JointState, QuaternionStamped
        self._js_raw = None
        self._att_raw = None
        self.create_subscription(
            JointState, 'joint_states', self._on_js_raw, sensor_qos(), raw=True
        )
        self.create_subscription(
            QuaternionStamped, 'gauge/attitude', self._on_att_raw, sensor_qos(), raw=True
        )
        from sensor_msgs.msg import Imu

        self._Imu = Imu
        self.gyro = None  # _GyroRotation while a reorient goal executes (measure: imu)
        self.create_subscription(Imu, 'imu', self._on_imu_raw, sensor_qos(), raw=True)
        self._set_use_L(use_L)
        self.pub_traj = self.create_publisher(JT, 'joint_trajectory', 10)
        self.create_service(PlanAttitude, 'plan_attitude', self._on_plan)
        self._action = ActionServer(
            self,
            Reorient,
            'reorient',
            execute_callback=self._execute,
            goal_callback=self._on_goal,
            cancel_callback=self._on_cancel,
        )
        # import the planner and the core's integrator now, not on the first request
        import gauge_ros.planning

        try:
            import scipy.interpolate  # noqa: F401

            import gauge_ros.gauge.attitude  # noqa: F401
        except ImportError:
            pass

    def _declare_execution(self) -> None:
        """``execution`` (topic | action), the controllers and their joints, the tolerances
        sent with FollowJointTrajectory goals, and the closed-loop corrections."""

        def live(attr):
            return lambda v: setattr(self, attr, v)

        self.execution = declare(
            self,
            'execution',
            'topic',
            'topic: publish joint_trajectory; action: one FollowJointTrajectory goal per '
            'controller (<controller>/follow_joint_trajectory)',
            choices=('topic', 'action'),
            on_change=live('execution'),
        )
        names = declare_list(
            self,
            'controllers',
            'string',
            'joint_trajectory_controller names (execution=action)',
            read_only=True,
        ) or ['joint_trajectory_controller']
        if len(set(names)) != len(names) or not all(n.strip() for n in names):
            raise GaugeRosError(f'controllers: names must be distinct and non-empty: {names}')
        self.controllers = {}
        for n in names:
            self.controllers[n] = declare_list(
                self,
                f'controller_joints.{n}',
                'string',
                f'joints of controller {n} ([] = the joints no other controller lists)',
                read_only=True,
            )
        if sum(1 for j in self.controllers.values() if not j) > 1:
            raise GaugeRosError('controller_joints: at most one controller may leave them empty')
        tol = {'range': (0.0, 1e6)}
        self.path_tolerance = declare(
            self,
            'path_tolerance',
            0.0,
            'FollowJointTrajectory path tolerance per joint (rad or m; 0 = the controller default)',
            on_change=live('path_tolerance'),
            **tol,
        )
        self.goal_tolerance = declare(
            self,
            'goal_tolerance',
            0.0,
            'FollowJointTrajectory goal tolerance per joint (rad or m; 0 = the controller default)',
            on_change=live('goal_tolerance'),
            **tol,
        )
        self.goal_time_tolerance = declare(
            self,
            'goal_time_tolerance',
            0.0,
            's after the end to reach the goal tolerance (0 = the controller default)',
            on_change=live('goal_time_tolerance'),
            **tol,
        )
        self.server_timeout = declare(
            self,
            'server_timeout',
            5.0,
            's to wait for a follow_joint_trajectory server before failing a goal',
            on_change=live('server_timeout'),
            **tol,
        )
        self._fjt_clients = {}
        self.tolerance_rad = math.radians(
            declare(
                self,
                'tolerance',
                0.2,
                'deg: reorient corrects while the estimated error exceeds this',
                range=(0.0, 180.0),
                on_change=lambda v: setattr(self, 'tolerance_rad', math.radians(v)),
            )
        )
        self.max_corrections = declare(
            self,
            'max_corrections',
            0,
            'closed loop: correction plans after the first (0 = open loop)',
            range=(0, 100),
            on_change=live('max_corrections'),
        )
        self.correction_duration = declare(
            self,
            'correction_duration',
            2.0,
            's of each correction plan',
            range=(1e-3, 3600.0),
            on_change=live('correction_duration'),
        )
        self.measure = declare(
            self,
            'measure',
            'attitude',
            'reorient: rotation so far from gauge/attitude (attitude: the gauge estimate, '
            'imu-fused with imu_mode fuse) or the imu gyro integrated from the start of the '
            'goal (imu; its axes: the reference frame)',
            choices=('attitude', 'imu'),
            on_change=live('measure'),
        )
        self.objective = declare(
            self,
            'objective',
            'velocity',
            'plans: velocity (short, slow loops; tenths of a second) or effort (the least '
            'int tau^2 dt among exact plans within the limits; seconds; zero angular momentum '
            'only, velocity otherwise)',
            choices=('velocity', 'effort'),
            on_change=live('objective'),
        )
        self.correction_objective = declare(
            self,
            'correction_objective',
            'effort',
            'closed-loop corrections: effort (least-effort loops, whose area shrinks with the '
            'residual; the velocity objective where that does not plan) or velocity',
            choices=('velocity', 'effort'),
            on_change=live('correction_objective'),
        )

    def controller_map(self):
        """{controller: [joints]} with the model's joints (an empty list: the joints no other
        controller lists)."""
        listed = {j for js in self.controllers.values() for j in js}
        rest = [j for j in self.model.joint_names if j not in listed]
        return {c: (list(js) if js else rest) for c, js in self.controllers.items()}

    def fjt_client(self, controller: str):
        from control_msgs.action import FollowJointTrajectory
        from rclpy.action import ActionClient

        cli = self._fjt_clients.get(controller)
        if cli is None:
            cli = ActionClient(self, FollowJointTrajectory, f'{controller}/follow_joint_trajectory')
            self._fjt_clients[controller] = cli
        return cli

    def send_trajectory(self, traj):
        """Execute ``traj`` as ``execution`` says: publish it (-> None) or send one
        FollowJointTrajectory goal per controller (-> :class:`_ControllerGoals`)."""
        if self.execution != 'action':
            self.pub_traj.publish(trajectory_to_msg(traj))
            return None
        return _ControllerGoals(self, traj)

    def _set_use_L(self, value: bool) -> None:
        self.use_L = bool(value)
        if self.use_L and self._gauge_state_sub is None:
            from gauge_ros_interfaces.msg import GaugeState

            self._gauge_state_sub = self.create_subscription(
                GaugeState, 'gauge_state', self._on_gauge_state, sensor_qos()
            )

    # ------------------------------------------------------------------ inputs
    def _on_model(self, model):
        self.model = model
        model.warm_up()  # the compiled batch kernel loads now, not on the first request
        self.get_logger().info(f'planner: model with {len(model.joint_names)} joints')

    def _on_js_raw(self, data):
        if self._motion is None:
            self._js_raw = data
            return
        self._js_raw = None
        from rclpy.serialization import deserialize_message

        self._on_js(deserialize_message(data, self._JointState))

    def _on_att_raw(self, data):
        if self._motion is None:
            self._att_raw = data
            return
        self._att_raw = None
        from rclpy.serialization import deserialize_message

        self._on_att(deserialize_message(data, self._QuaternionStamped))

    def _on_imu_raw(self, data):
        gyro = self.gyro
        if gyro is None:
            return
        from rclpy.serialization import deserialize_message

        msg = deserialize_message(data, self._Imu)
        gyro.update(stamp_to_ns(msg.header.stamp), vector3_to_array(msg.angular_velocity))

    def _latest_js(self):
        """(names, positions) of the latest joint_states, or None."""
        data, self._js_raw = self._js_raw, None
        if data is not None:
            from rclpy.serialization import deserialize_message

            self._on_js(deserialize_message(data, self._JointState))
        return self.last_js

    def _on_js(self, msg):
        if len(msg.name) == len(msg.position) and all(math.isfinite(p) for p in msg.position):
            self.last_js = (list(msg.name), list(msg.position))
            mon = self._motion
            if mon is not None:
                ns = stamp_to_ns(msg.header.stamp)
                if ns == 0:
                    ns = self.get_clock().now().nanoseconds
                mon.update(ns, msg.position, msg.velocity)
        else:
            self.diag.bad('bad_joint_state', 'names/positions mismatch or NaN')

    def _on_att(self, msg):
        q = quat_msg_to_wxyz(msg.quaternion)
        if np.all(np.isfinite(q)) and np.linalg.norm(q) > 0.5:
            self.last_att = q / np.linalg.norm(q)
            self.last_att_ns = stamp_to_ns(msg.header.stamp)
            self.att_hist.append((self.last_att_ns, self.last_att))

    def _on_gauge_state(self, msg):
        L = vector3_to_array(msg.angular_momentum)
        q = quat_msg_to_wxyz(msg.attitude)
        if np.all(np.isfinite(L)) and np.all(np.isfinite(q)) and np.linalg.norm(q) > 0.5:
            self.last_L = so3.matrix_from_quat(q).T @ L  # inertial -> current base frame

    def _angular_momentum(self, q0, duration):
        """L for the plan (start base frame), or None when it would turn the base by less than
        ``angular_momentum_min_drift`` over the duration."""
        if not self.use_L or self.last_L is None:
            return None
        try:
            drift = float(
                np.linalg.norm(np.linalg.solve(self.model.locked_inertia(q0), self.last_L))
            ) * float(duration)
        except Exception:
            return None
        return self.last_L if drift > self.min_drift else None

    # ------------------------------------------------------------------ planning
    def _start_shape(self, start_msg):
        m = self.model
        q_default = m.neutral()
        js = self._latest_js()
        if js is not None:
            q_default, _ = m.joint_state_to_q(js[0], js[1], q_default=q_default)
        if len(start_msg.name) == 0:
            if self.last_js is None:
                raise GaugeRosError(
                    'no start shape: the request has none and no joint_states arrived yet'
                )
            return q_default
        if len(start_msg.position) != len(start_msg.name):
            raise GaugeRosError(
                f'start: {len(start_msg.name)} names but {len(start_msg.position)} positions'
            )
        q, _ = m.joint_state_to_q(
            list(start_msg.name), list(start_msg.position), q_default=q_default
        )
        return q

    def plan(self, target_msg, duration, joints, start_msg, return_to_start, objective=None):
        """-> AttitudePlan with ``objective`` (default: the ``objective`` parameter; velocity
        whenever the plan has angular momentum); raises GaugeRosError with a one-line reason."""
        from gauge_ros.planning import plan_attitude

        if self.model is None:
            raise GaugeRosError('no robot model yet (robot_description / urdf_path)')
        q = quat_msg_to_wxyz(target_msg)
        q0 = self._start_shape(start_msg)
        L = None
        try:
            if float(duration) > 0:
                L = self._angular_momentum(q0, duration)
        except (TypeError, ValueError):
            L = None
        if L is not None:
            self.get_logger().info(
                f'planning with angular momentum L = {np.array2string(L, precision=4)} '
                f'(base frame, from gauge_state)'
            )
        return plan_attitude(
            self.model,
            q,
            duration,
            start=q0,
            joints=list(joints) or None,
            return_to_start=bool(return_to_start),
            rate_hz=self.rate_hz,
            angular_momentum=L,
            objective=(objective or self.objective) if L is None else 'velocity',
        )

    def plan_correction(self, residual_msg, joints):
        """The correction loop for the residual rotation, from the current shape back to it,
        over ``correction_duration``, with ``correction_objective`` (effort: where no least-
        effort plan is found, the velocity objective's).

        Why least effort: the residual comes from a model error (a payload the URDF lacks), and
        a correction executes with the same relative error of its loops' holonomy.  The
        least-effort loop is small and its area shrinks with the residual (the holonomy of a
        small loop is the field strength of Omega times its area, paper Sec. "Gauge Symmetry
        and Gauge Field"), so each correction leaves a fixed fraction of the residual: the
        hextilt with an unknown 0.4 kg payload, 10 deg of yaw, 4 s corrections, offline in
        the honest sim: 3.89 -> 2.65 -> 1.53 -> 1.04 -> 0.76 -> 0.45 -> 0.33 -> 0.22 -> 0.16
        deg.  The velocity objective's loops are as large for a 1 deg residual as for 10 deg
        (about 100 deg of joint travel), their URDF error does not shrink with the residual and
        the loop stalls near 1 deg (3.89, 2.45, 2.94, 0.71, 0.81, 0.99, 0.70, 0.97, 1.11 deg).
        Friction and tracking are not the cause: the same plan misses by 0.13 deg without the
        payload, 3.82 deg with it and ideal servos (no friction, no clamp), 3.89 deg honest."""
        args = (residual_msg, self.correction_duration, joints, _empty_joint_state(), True)
        if self.correction_objective != 'effort':
            return self.plan(*args, objective='velocity')
        try:
            return self.plan(*args, objective='effort')
        except GaugeRosError as exc:
            self.get_logger().info(
                f'reorient: no least-effort correction ({one_line(exc)}); velocity objective'
            )
            return self.plan(*args, objective='velocity')

    def _on_plan(self, req, res):
        t0 = time.perf_counter()
        try:
            plan = self.plan(
                req.target_rotation, req.duration, req.joints, req.start, req.return_to_start
            )
        except GaugeRosError as exc:
            res.success = False
            res.message = one_line(exc)
            res.planning_time = time.perf_counter() - t0
            self.get_logger().warning(f'plan_attitude: {res.message}')
            return res
        except Exception as exc:
            res.success = False
            res.message = f'internal error: {one_line(exc)}'
            self.get_logger().error(f'plan_attitude: {res.message}')
            return res
        trajectory_to_msg(plan.trajectory, res.trajectory)
        wxyz_to_quat_msg(plan.predicted_quaternion, res.predicted_rotation)
        res.predicted_error = float(plan.predicted_error)
        res.planning_time = float(plan.planning_time)
        res.success = True
        res.message = (
            f'{len(plan.loops)} loop pair(s), predicted error {plan.predicted_error_deg:.2g} deg, '
            f'peak speed {100 * plan.peak_velocity_ratio:.0f} % of the limit'
        )
        if req.execute:
            if self.busy:
                res.success = False
                res.message = 'a reorient goal is executing; not executing this plan'
                return res
            if self.execution == 'action':
                for c in self.controller_map():
                    if not self.fjt_client(c).server_is_ready():
                        res.success = False
                        res.message = f'no action server {c}/follow_joint_trajectory'
                        return res
            self.send_trajectory(plan.trajectory)
            res.message += '; executing'
        return res

    # ------------------------------------------------------------------ action
    def _on_goal(self, goal):
        if self.busy:
            self.get_logger().warning('reorient: rejected, a goal is executing')
            return GoalResponse.REJECT
        self.busy = True  # reserved until the goal's execution ends
        return GoalResponse.ACCEPT

    def _on_cancel(self, goal_handle):
        return CancelResponse.ACCEPT

    def hold_current_joints(self):
        from gauge_ros.trajectory import JointTrajectory

        js = self._latest_js()
        if self.model is None or js is None:
            return
        q, _ = self.model.joint_state_to_q(js[0], js[1], q_default=self.model.neutral())
        self.pub_traj.publish(
            trajectory_to_msg(JointTrajectory(self.model.joint_names, [0.0], q[None, :]))
        )

    async def _follow(self, run):
        """Feedback ticks until ``run`` ends; its outcome."""
        timer = self.create_timer(1.0 / max(self.feedback_rate, 0.1), run.tick)
        try:
            return await run.done
        finally:
            timer.cancel()
            self.destroy_timer(timer)

    async def _wait_for_controllers(self):
        """Wait (``server_timeout``) for every controller's action server; the first missing
        controller's name, or None."""
        from rclpy.task import Future

        t_end = time.monotonic() + self.server_timeout
        while True:
            missing = [c for c in self.controller_map() if not self.fjt_client(c).server_is_ready()]
            if not missing or time.monotonic() > t_end:
                return missing[0] if missing else None
            fut = Future()
            timer = self.create_timer(0.1, lambda f=fut: f.done() or f.set_result(True))
            try:
                await fut
            finally:
                timer.cancel()
                self.destroy_timer(timer)

    def now_s(self) -> float:
        """The node clock in seconds."""
        return self.get_clock().now().nanoseconds * 1e-9

    async def _execute(self, goal_handle):
        """The ``reorient`` action: plan, publish, follow the motion, report the result."""
        from gauge_ros_interfaces.action import Reorient

        g = goal_handle.request
        result = Reorient.Result()
        try:
            try:
                plan = self.plan(
                    g.target_rotation, g.duration, g.joints, g.start, g.return_to_start
                )
            except GaugeRosError as exc:
                result.success = False
                result.message = one_line(exc)
                goal_handle.abort()
                return result
            if self.execution == 'action':
                missing = await self._wait_for_controllers()
                if missing:
                    result.success = False
                    result.message = f'no action server {missing}/follow_joint_trajectory'
                    goal_handle.abort()
                    return result
            run = _ReorientRun(self, goal_handle, plan)
            if self.measure == 'imu':
                self.gyro = _GyroRotation(run.t_start_ns)
            self._motion = run.monitor
            run.controller_goals = self.send_trajectory(plan.trajectory)
            outcome = await self._follow(run)
            # closed loop: from rest, correct the residual rotation R_s^T R_target the gauge
            # estimate measures with a loop plan from the current shape, back to it
            while outcome == 'done' and run.corrections < self.max_corrections:
                Rs = run.rotation_so_far()
                if Rs is None or so3.angle_between(Rs, run.R_target) <= self.tolerance_rad:
                    break
                residual = wxyz_to_quat_msg(so3.quat_from_matrix(Rs.T @ run.R_target))
                try:
                    fix = self.plan_correction(residual, g.joints)
                except GaugeRosError as exc:
                    self.get_logger().warning(f'reorient: no correction plan: {one_line(exc)}')
                    break
                run = run.correction(fix)
                self.get_logger().info(
                    f'reorient: correction {run.corrections}: residual '
                    f'{math.degrees(so3.angle_between(Rs, run.R_target)):.3g} deg'
                )
                self._motion = run.monitor
                run.controller_goals = self.send_trajectory(fix.trajectory)
                outcome = await self._follow(run)
            result.corrections = run.corrections
            return run.finish(outcome, result)
        except Exception as exc:
            result.success = False
            result.message = f'internal error: {one_line(exc)}'
            try:
                goal_handle.abort()
            except Exception:
                pass
            return result
        finally:
            self._motion = None
            self.gyro = None
            self.busy = False


class _ReorientRun:
    """One executing ``reorient`` goal: feedback ticks, the end of the motion, the result.

    The rotation so far is ``R0^T R`` with ``R0`` the gauge estimate stamped at the start of
    the motion (its stamps may lag the node clock) and ``R`` the latest ``gauge/attitude``;
    the error is its geodesic distance to the plan's target rotation.
    """

    def __init__(self, node: PlannerNode, goal_handle, plan):
        from rclpy.task import Future

        from gauge_ros_interfaces.action import Reorient

        self.node = node
        self.goal_handle = goal_handle
        self.duration = plan.duration
        self.R_target = plan.target_rotation
        self.t_start = node.now_s()
        self.t_start_ns = int(self.t_start * 1e9)
        self.monitor = _MotionMonitor(self.t_start_ns, node.rest_velocity)
        self.done = Future()
        self.feedback = Reorient.Feedback()
        self._R0 = None
        self.controller_goals = None  # _ControllerGoals with execution=action
        self._cancel_t = None  # monotonic time the cancel was forwarded to the controllers
        self.corrections = 0

    def correction(self, plan):
        """The run of correction ``plan``: same goal, reference attitude R0 and target."""
        nxt = _ReorientRun(self.node, self.goal_handle, plan)
        nxt._R0, nxt.R_target = self.reference_attitude(), self.R_target
        nxt.feedback, nxt.corrections = self.feedback, self.corrections + 1
        return nxt

    # the attitude ------------------------------------------------------------------------------
    def reference_attitude(self):
        """R0: the first gauge estimate stamped at or after the start (None before it came)."""
        if self._R0 is None:
            for ns, q in self.node.att_hist:
                if ns >= self.t_start_ns:
                    self._R0 = so3.matrix_from_quat(q)
                    break
        return self._R0

    def rotation_so_far(self):
        """R0^T R of the gauge estimate (``measure: imu``: of the integrated gyro), or None
        while there is none."""
        gyro = self.node.gyro
        if gyro is not None:
            return gyro.rotation()
        R0 = self.reference_attitude()
        if R0 is None or self.node.last_att is None:
            return None
        return R0.T @ so3.matrix_from_quat(self.node.last_att)

    # feedback ticks ----------------------------------------------------------------------------
    def tick(self) -> None:
        """Timer callback (``feedback_rate``): cancel, feedback, and the end of the motion."""
        if self.done.done():
            return
        cg = self.controller_goals
        if self.goal_handle.is_cancel_requested:
            if cg is None:
                self.node.hold_current_joints()
                self.done.set_result('canceled')
            elif self._cancel_t is None:
                cg.cancel()  # forwarded: the controllers hold where the joints are
                self._cancel_t = time.monotonic()
            elif cg.settled() or time.monotonic() - self._cancel_t > 5.0:
                self.done.set_result('canceled')
            return
        self._publish_feedback()
        if cg is not None and cg.failure() is not None:
            self.done.set_result('controller')
            return
        if self._motion_finished():
            self.done.set_result('done')

    def _publish_feedback(self) -> None:
        # progress in the simulator's (robot's) time: from the first joint sample that moves,
        # by the joint_states stamps
        mon, fb = self.monitor, self.feedback
        if mon.first_move_ns is not None:
            el_robot = (mon.last_ns - mon.first_move_ns) * 1e-9
        else:
            el_robot = 0.0
        fb.progress = float(min(max(el_robot / self.duration, 0.0), 1.0))
        fb.corrections = self.corrections
        Rs = self.rotation_so_far()
        if Rs is not None:
            wxyz_to_quat_msg(so3.quat_from_matrix(Rs), fb.rotation_so_far)
            fb.error = float(so3.angle_between(Rs, self.R_target))
        self.goal_handle.publish_feedback(fb)

    def _motion_finished(self) -> bool:
        """Done once the robot has executed the trajectory in ITS time (joint_states stamps:
        the sim may start late and run slower than the clock we read), the joints have been
        at rest for settle_time, and the gauge node's estimate covers that instant.  Gives up
        waiting 10 s (node clock) after the nominal end."""
        node, T = self.node, self.duration
        el = node.now_s() - self.t_start
        if el < T + node.settle_time:
            return False
        if el >= T + node.settle_time + 10.0:
            node.get_logger().warning(
                'reorient: no settled end of the motion seen in '
                'joint_states / gauge/attitude within 10 s'
            )
            return True
        end_ns = self.monitor.end_ns(int(T * 1e9))
        if end_ns is None:
            return False
        settle_ns = int(node.settle_time * 1e9)
        cg = self.controller_goals
        if cg is not None and not cg.settled():
            return False  # execution=action: the controllers' results too
        return self.monitor.last_ns >= end_ns + settle_ns and node.last_att_ns >= end_ns + settle_ns

    # the result --------------------------------------------------------------------------------
    def finish(self, outcome: str, result):
        """Fill ``result`` (final rotation and error), end the goal as ``outcome`` says."""
        Rs = self.rotation_so_far()
        if Rs is not None:
            wxyz_to_quat_msg(so3.quat_from_matrix(Rs), result.final_rotation)
            result.final_error = float(so3.angle_between(Rs, self.R_target))
        else:
            result.final_error = float('nan')
        if outcome == 'canceled':
            result.success = False
            result.message = 'canceled: holding the current joint positions'
            self.goal_handle.canceled()
            return result
        cg = self.controller_goals
        failure = None if cg is None else cg.failure()
        if failure is not None:
            result.success = False
            result.error_code, result.message = failure
            self.goal_handle.abort()
            return result
        result.success = Rs is not None
        result.tolerance_met = bool(
            Rs is not None and result.final_error <= self.node.tolerance_rad
        )
        result.message = (
            f'done, error {math.degrees(result.final_error):.3g} deg '
            + ('(imu gyro)' if self.node.gyro is not None else '(gauge/attitude estimate)')
            + (f' after {self.corrections} correction(s)' if self.corrections else '')
            if Rs is not None
            else 'done, but no gauge/attitude arrived: error unknown'
        )
        self.goal_handle.succeed()
        return result


class _GyroRotation:
    """The base rotation since ``t_start_ns`` from the gyro (``measure: imu``): body rates in
    the reference frame integrated on SO(3), ``R0^T R = prod exp([omega_k dt_k]x)`` (paper eq.
    (31) with omega measured instead of predicted from the shape; midpoint of each pair of
    samples).  Samples stamped before the start are dropped."""

    def __init__(self, t_start_ns: int):
        self.t_start_ns = t_start_ns
        self.R = np.eye(3)
        self.last = None  # (stamp ns, omega) of the previous sample
        self.samples = 0

    def update(self, ns: int, omega) -> None:
        if ns < self.t_start_ns or not np.all(np.isfinite(omega)):
            return
        if self.last is not None:
            ns0, w0 = self.last
            if ns <= ns0:
                return
            self.R = self.R @ so3.exp(0.5 * (w0 + omega) * ((ns - ns0) * 1e-9))
        self.last = (ns, np.asarray(omega, dtype=float))
        self.samples += 1

    def rotation(self):
        """R0^T R, or None before the first sample."""
        return self.R.copy() if self.samples else None


def _empty_joint_state():
    """An empty sensor_msgs/JointState: start from the latest measured shape."""
    from sensor_msgs.msg import JointState

    return JointState()


class _ControllerGoals:
    """One FollowJointTrajectory goal per controller for one trajectory (as MoveIt sends a
    plan): sent at once, results collected by callback.  ``failure()``: (error_code, one-line
    message) of the first controller that rejected or failed its goal, else None."""

    def __init__(self, node: PlannerNode, traj):
        from gauge_ros.nodes.convert import trajectory_goals

        self.node = node
        self.handles = {}
        self.results = {}
        self._failure = None
        goals = trajectory_goals(
            traj,
            node.controller_map(),
            node.path_tolerance,
            node.goal_tolerance,
            node.goal_time_tolerance,
        )
        self.n_goals = len(goals)
        for c, g in goals.items():
            fut = node.fjt_client(c).send_goal_async(g)
            fut.add_done_callback(lambda f, c=c: self._on_response(c, f))

    def _on_response(self, controller, fut) -> None:
        from control_msgs.action import FollowJointTrajectory as FJT

        gh = fut.result()
        if gh is None or not gh.accepted:
            self._fail(FJT.Result.INVALID_GOAL, f'controller {controller} rejected the goal')
            return
        self.handles[controller] = gh
        gh.get_result_async().add_done_callback(lambda f: self._on_result(controller, f))

    def _on_result(self, controller, fut) -> None:
        from action_msgs.msg import GoalStatus

        res = fut.result()
        self.results[controller] = res
        if res.status == GoalStatus.STATUS_CANCELED:
            return
        code = int(res.result.error_code)
        if code != 0 or res.status != GoalStatus.STATUS_SUCCEEDED:
            text = ' '.join(str(res.result.error_string).split()) or f'status {res.status}'
            self._fail(code, f'controller {controller}: error_code {code}: {text}')

    def _fail(self, code: int, message: str) -> None:
        if self._failure is None:
            self._failure = (int(code), message)
            self.node.get_logger().warning(f'reorient: {message}')
            self.cancel()  # as MoveIt: one controller failed, the others stop too

    def failure(self):
        return self._failure

    def settled(self) -> bool:
        """Every goal was answered and every accepted one has its result."""
        return len(self.handles) + (self._failure is not None) >= self.n_goals and all(
            c in self.results for c in self.handles
        )

    def cancel(self) -> None:
        """Forward a cancel to every controller's goal."""
        for gh in self.handles.values():
            gh.cancel_goal_async()


class _MotionMonitor:
    """Watches joint_states during a reorient goal (stamps: the robot's time).

    ``first_move_ns``: the first sample after the goal started with a joint faster than
    ``rest_velocity``; ``last_move_ns``: the latest such sample; ``last_ns``: the latest sample.
    The motion has ended (``end_ns``) once it started, the nominal duration has passed since,
    and the joints are at rest: ``max(first_move + T, last_move)``."""

    def __init__(self, t_start_ns: int, rest_velocity: float):
        self.t_start_ns = int(t_start_ns)
        self.rest = float(rest_velocity)
        self.first_move_ns = None
        self.last_move_ns = None
        self.last_ns = 0
        self._prev = None

    def update(self, ns: int, positions, velocities) -> None:
        if ns < self.t_start_ns:
            return
        if len(velocities) == len(positions) and len(velocities):
            speed = max(abs(v) for v in velocities)
        elif self._prev is not None and ns > self._prev[0]:
            dt = (ns - self._prev[0]) * 1e-9
            speed = max(abs(a - b) for a, b in zip(positions, self._prev[1])) / dt
        else:
            speed = 0.0
        self._prev = (ns, list(positions))
        if not math.isfinite(speed):
            return
        self.last_ns = max(self.last_ns, ns)
        if speed > self.rest:
            if self.first_move_ns is None:
                self.first_move_ns = ns
            self.last_move_ns = ns

    def end_ns(self, duration_ns: int):
        if self.first_move_ns is None:
            return None
        return max(self.first_move_ns + duration_ns, self.last_move_ns)


def main(args=None):
    return spin_node_main(PlannerNode, args, name='planner')


if __name__ == '__main__':
    import sys

    sys.exit(main())
