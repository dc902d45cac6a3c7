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
* ``plan_attitude`` and ``reorient`` are offered once the node has its first robot model (a
  client waiting for them never meets "no robot model yet").
* Bad requests (zero/NaN quaternion, unknown joints, duration <= 0, start outside the limits, a
  target that does not fit, a trajectory or planning time over the caps) answer
  ``success=false`` (``reorient``: aborted) with a one-line message; the node keeps running.

Parameters: ``urdf_path`` / ``robot_description`` / ``reference_frame`` (or the
``robot_description`` topic, see :class:`~gauge_ros.nodes.model_source.RobotModelSource`),
``trajectory_rate`` (points per second, 50), ``settle_time`` (s, 0.5),
``feedback_rate`` (Hz, 10), ``max_trajectory_values`` (10^7: the most points x joints of a
plan's trajectory, refused before planning), ``max_planning_time`` (60 s of solver wall
time, 0 = no cap), ``effort_margin`` (:attr:`~gauge_ros.planning.PlanOptions.effort_margin`:
the share of each joint's URDF effort limit a plan may use, the rest is the servo's authority
for feedback; a request that does not fit within it is refused in one line naming it),
``use_angular_momentum`` (default false = L is zero; true: plan
with the angular momentum L of the latest ``gauge_state``, expressed in the current base frame,
when it would turn the base by more than ``angular_momentum_min_drift`` (0.005 rad) over the
duration; the target is then the attitude at the end, drift included).  The rotation so far
is measured from the gauge estimate stamped at the start of the motion (the estimate may lag
the clock on a busy machine).

Every trajectory point carries the plan's accelerations and its effort feed-forward (free-
floating inverse dynamics along the plan plus the URDF damping,
:func:`~gauge_ros.planning.request.servo_torques`) in the ``plan_attitude`` response;
what is executed carries the effort only with ``send_effort`` true (default false:
joint_trajectory_controller rejects ``effort`` unless it has an effort command interface,
and adds it to its PID's command there).
Execution (``execution``): ``topic`` publishes ``joint_trajectory``; ``action`` sends one
control_msgs/action/FollowJointTrajectory goal per controller (``controllers``,
``controller_joints.<name>``) to ``<name>/follow_joint_trajectory`` with ``path_tolerance`` /
``goal_tolerance`` / ``goal_time_tolerance``, as MoveIt does; a controller's error code ends the
``reorient`` goal (``error_code``, ``success=false``) and a cancel is forwarded to the
controllers.  Closed loop (the default; ``max_corrections: 0`` is open loop): at rest after
the plan, the residual ``R_s^T R_target`` of the gauge estimate is corrected by a loop plan
from the current shape back to it (``correction_duration``), until the error is within
``tolerance`` (deg); the corrections are least-effort loops (``correction_objective: effort``,
the default; velocity where none plans), whose area shrinks with the residual, so an unknown
model error leaves a fixed share of each residual (:meth:`PlannerNode.plan_correction`).
The result follows FollowJointTrajectory's convention: ``success`` only within ``tolerance``;
otherwise the goal is aborted with an ``error_code`` (the constants of Reorient.Result) and a
message with the measured error and why it stopped.  The loop cannot run away: it stops, and
holds the joints, when a motion leaves a residual larger by ``tolerance`` than before it
(``RESIDUAL_GREW``), when a motion does not settle (``MOTION_NOT_SETTLED``), or when the
estimate's rotation over a motion is more than ``consistency_limit`` deg off the ``imu``
gyro's (``ESTIMATE_INCONSISTENT``); it ends at ``max_corrections`` corrections or
``correction_budget`` s (``GOAL_TOLERANCE_VIOLATED``).  Without ``gauge/attitude`` (nor, for
``measure: imu``, the gyro) the run is open loop and aborts with ``NO_MEASUREMENT``; so does
a run whose estimate stops before the end of a motion (a gauge node that lags is waited for
while its stamps advance: a residual is never judged on an estimate from mid-motion).
``measure: attitude`` (default) measures the rotation so far (feedback, corrections, result)
from ``gauge/attitude``: with the gauge node's ``imu_mode: fuse`` that is the IMU-fused
estimate, which falls back from the URDF's gauge prediction to the gyro where the URDF is off
(a payload it lacks; :mod:`gauge_ros.estimation.fusion`), so the loop closes on it
(test/test_nodes_reorient_closed_loop.py: Solo12 with an unknown 0.4 kg payload on the base
ends 0.001 deg from a 30 deg target by the sim's truth after 1 correction, open loop 3.24 deg;
the hextilt with its URDF friction and effort limits 0.18 deg from 10 deg after 1 correction,
open loop 4.17 deg; without ``learn`` 0.195 deg after 8 corrections).
``measure: imu`` integrates the ``imu`` gyro since the goal started instead (its axes taken
as the reference frame's, as the sim's; no bias correction): for a gauge node that does not
fuse the imu.
``learn`` (default true): after each motion the closed loop identifies the payload the URDF
lacks from the joint_states and ``imu`` samples received over it (momentum conservation, on
the candidate links ``learn_links``, default the root and leaf links;
:mod:`gauge_ros.nodes.payload_learner`) and plans the next correction with the corrected model
(this goal only; ``learnt_urdf_path`` writes it).  A refused fit keeps the model and says why;
without a gyro nothing is learnt.  The payload is in the feedback, the result (``learnt_*``,
``learning``) and ``/diagnostics``.  A residual that grew on a motion planned without the
payload just learnt from it does not stop the loop: one correction on the learnt model is tried
(test/test_nodes_reorient_learning.py: Solo12 with an unknown 0.25 kg on a foot, 31.1 deg
off a 30 deg target open loop, 0.12 deg by the sim's truth after one correction).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from action_msgs.msg import GoalStatusArray
from control_msgs.action import FollowJointTrajectory
from geometry_msgs.msg import Quaternion, QuaternionStamped
from rclpy.action import ActionClient, ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.clock import Clock, ClockType
from rclpy.qos import qos_profile_action_status_default
from rclpy.serialization import deserialize_message
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.task import Future
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory as JT

from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.cleaning import one_line
from gauge_ros.estimation.payload_learning import LEARN_RATE_HZ
from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes.convert import (
    quat_msg_to_wxyz,
    stamp_to_ns,
    trajectory_to_msg,
    vector3_to_array,
    wxyz_to_quat_msg,
)
from gauge_ros.nodes.diagnostics import Diagnostics
from gauge_ros.nodes.lifecycle import spin_node_main
from gauge_ros.nodes.managed import ManagedNode, output_publisher
from gauge_ros.nodes.model_source import RobotModelSource
from gauge_ros.nodes.params import ParamSpec, declare_list, declare_table
from gauge_ros.nodes.payload_learner import GoalLearner
from gauge_ros.nodes.reorient import ControllerGoals, GyroRotation, MotionMonitor, ReorientRun
from gauge_ros.nodes.servo_params import SERVO_PARAMS, ServoParams
from gauge_ros.planning import plan_attitude  # the planner (scipy) loads with the node
from gauge_ros.planning.feasibility import EFFORT_MARGIN
from gauge_ros.planning.request import MAX_PLANNING_TIME, MAX_TRAJECTORY_VALUES
from gauge_ros.trajectory import JointTrajectory
from gauge_ros_interfaces.action import Reorient
from gauge_ros_interfaces.msg import GaugeState
from gauge_ros_interfaces.srv import PlanAttitude

if TYPE_CHECKING:
    from gauge_ros.planning import AttitudePlan

#: the planner's parameters before ``diagnostics_period``
PARAMS = (
    ParamSpec(
        'trajectory_rate',
        50.0,
        'trajectory points per second',
        range=(0.1, 1e4),
        attr='rate_hz',
    ),
    ParamSpec(
        'settle_time',
        0.5,
        's after the motion before the result',
        range=(0.0, 3600.0),
        attr='settle_time',
    ),
    ParamSpec(
        'feedback_rate',
        10.0,
        'Hz of reorient feedback (from the next goal on)',
        range=(0.1, 1e3),
        attr='feedback_rate',
    ),
    ParamSpec(
        'use_angular_momentum',
        False,
        'plan with the angular momentum L of gauge_state (dynamic start)',
        on_change='_set_use_L',
    ),
    ParamSpec(
        'angular_momentum_min_drift',
        0.005,
        'rad: ignore an L that would turn the base by less over the duration',
        range=(0.0, 100.0),
        attr='min_drift',
    ),
    ParamSpec(
        'max_trajectory_values',
        MAX_TRAJECTORY_VALUES,
        'most trajectory points x joints a request may ask for (duration x trajectory_rate); '
        'more is refused before planning',
        range=(1000, 10**12),
        attr='max_trajectory_values',
    ),
    ParamSpec(
        'effort_margin',
        EFFORT_MARGIN,
        'share of each joint\'s URDF effort limit a plan may use (inverse dynamics + damping + '
        'friction); the rest is left to the servo\'s feedback',
        range=(0.01, 1.0),
        attr='effort_margin',
    ),
    ParamSpec(
        'max_planning_time',
        MAX_PLANNING_TIME,
        's of planner wall time per plan; a plan still running then is refused (0 = no cap)',
        range=(0.0, 1e6),
        attr='max_planning_time',
    ),
)

#: execution: the motion's end, ``execution`` and the controllers (``controller_joints.<name>``
#: follow, one per controller)
EXECUTION_PARAMS = (
    ParamSpec(
        'rest_velocity',
        1e-3,
        'rad/s (m/s): joints slower than this are at rest (end of a reorient; next goal on)',
        range=(0.0, 1e3),
        attr='rest_velocity',
    ),
    ParamSpec(
        'execution',
        'topic',
        'topic: publish joint_trajectory; action: one FollowJointTrajectory goal per '
        'controller (<controller>/follow_joint_trajectory)',
        choices=('topic', 'action'),
        attr='execution',
    ),
    ParamSpec(
        'send_effort',
        False,
        'send the effort feed-forward with what is executed (joint_trajectory, '
        'FollowJointTrajectory goals): only for controllers with an effort command interface',
        attr='send_effort',
    ),
    ParamSpec(
        'controllers',
        description='joint_trajectory_controller names (execution=action)',
        read_only=True,
        list_kind='string',
    ),
)

#: the tolerances sent with FollowJointTrajectory goals and the closed-loop corrections
CORRECTION_PARAMS = (
    ParamSpec(
        'path_tolerance',
        0.0,
        'FollowJointTrajectory path tolerance per joint (rad or m; 0 = the controller default)',
        range=(0.0, 1e6),
        attr='path_tolerance',
    ),
    ParamSpec(
        'goal_tolerance',
        0.0,
        'FollowJointTrajectory goal tolerance per joint (rad or m; 0 = the controller default)',
        range=(0.0, 1e6),
        attr='goal_tolerance',
    ),
    ParamSpec(
        'goal_time_tolerance',
        0.0,
        's after the end to reach the goal tolerance (0 = the controller default)',
        range=(0.0, 1e6),
        attr='goal_time_tolerance',
    ),
    ParamSpec(
        'server_timeout',
        5.0,
        's to wait for a follow_joint_trajectory server before failing a goal',
        range=(0.0, 1e6),
        attr='server_timeout',
    ),
    ParamSpec(
        'tolerance',
        0.2,
        'deg: reorient corrects while the estimated error exceeds this',
        range=(0.0, 180.0),
        on_change='_set_tolerance',
    ),
    ParamSpec(
        'max_corrections',
        10,
        'closed loop: at most this many correction plans after the first (0 = open loop)',
        range=(0, 100),
        attr='max_corrections',
    ),
    ParamSpec(
        'correction_budget',
        120.0,
        's (node clock) from the goal after which no further correction starts',
        range=(0.0, 1e6),
        attr='correction_budget',
    ),
    ParamSpec(
        'consistency_limit',
        3.0,
        'deg: the closed loop stops when the estimate rotated this much more or less than '
        'the imu gyro over a motion (0 = no check)',
        range=(0.0, 180.0),
        attr='consistency_limit',
    ),
    ParamSpec(
        'correction_duration',
        2.0,
        's of each correction plan',
        range=(1e-3, 3600.0),
        attr='correction_duration',
    ),
    ParamSpec(
        'measure',
        'attitude',
        'reorient: rotation so far from gauge/attitude (attitude: the gauge estimate, '
        'imu-fused with imu_mode fuse) or the imu gyro integrated from the start of the '
        'goal (imu; its axes: the reference frame)',
        choices=('attitude', 'imu'),
        attr='measure',
    ),
    ParamSpec(
        'objective',
        'velocity',
        'plans: velocity (short, slow loops; tenths of a second) or effort (the least '
        'int tau^2 dt among exact plans within the limits; seconds; zero angular momentum '
        'only, velocity otherwise)',
        choices=('velocity', 'effort'),
        attr='objective',
    ),
    ParamSpec(
        'correction_objective',
        'effort',
        'closed-loop corrections: effort (least-effort loops, whose area shrinks with the '
        'residual; the velocity objective where that does not plan) or velocity',
        choices=('velocity', 'effort'),
        attr='correction_objective',
    ),
)


#: the closed loop's learning (:mod:`gauge_ros.nodes.payload_learner`)
LEARN_PARAMS = (
    ParamSpec(
        'learn',
        True,
        'closed loop: after each motion, identify the payload the URDF lacks (momentum '
        'conservation, joint_states and the imu gyro) and plan the next correction with it '
        '(this goal only; the next goal starts from the nominal URDF)',
        attr='learn',
    ),
    ParamSpec(
        'learn_links',
        description='links the payload may be fixed to, each fitted, the best kept ([] = the '
        'root link and the leaf links)',
        list_kind='string',
        attr='learn_links',
    ),
    ParamSpec(
        'learn_rate',
        LEARN_RATE_HZ,
        'Hz: the joint and gyro samples of a motion are resampled at this rate for the fit',
        range=(1.0, 1e4),
        attr='learn_rate',
    ),
    ParamSpec(
        'learnt_urdf_path',
        '',
        'write the URDF with the learnt payload here after each accepted fit (\'\' = do not)',
        attr='learnt_urdf_path',
    ),
)


#: the closed loop's consistency check integrates the gyro only where no step between two
#: samples is longer (ns; a busy subscriber drops samples, and the midpoint rule over a gap
#: misses what the base did in it)
GYRO_MAX_GAP_NS = 50_000_000


#: s (wall) a reorient goal without a start shape waits for the first joint_states
FIRST_JOINT_STATE_WAIT = 5.0


class PlannerNode(ManagedNode):
    """Torque-free reorientation planning as a service and an action; see the module docstring."""

    # set from PARAMS, EXECUTION_PARAMS and CORRECTION_PARAMS
    rate_hz: float
    settle_time: float
    feedback_rate: float
    min_drift: float
    max_trajectory_values: int
    max_planning_time: float
    effort_margin: float
    rest_velocity: float
    execution: str
    send_effort: bool
    path_tolerance: float
    goal_tolerance: float
    goal_time_tolerance: float
    server_timeout: float
    max_corrections: int
    correction_budget: float
    consistency_limit: float
    correction_duration: float
    measure: str
    objective: str
    correction_objective: str
    learn: bool
    learn_links: list[str]
    learn_rate: float
    learnt_urdf_path: str

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__('planner', **node_kwargs)
        self._action: ActionServer | None = None
        self._plan_srv: Service | None = None
        self.use_L = False
        self._gauge_state_sub: Subscription | None = None
        self._inputs: list[Subscription] = []
        p = declare_table(self, PARAMS)
        self.servo = ServoParams()
        declare_table(self, SERVO_PARAMS, self.servo)
        self.last_L: np.ndarray | None = None  # L in the current base frame (from gauge_state)
        self.att_hist: deque = deque(maxlen=20000)  # (stamp ns, wxyz) of gauge/attitude
        self.diag = Diagnostics(self)
        self.model: FreeFloatingModel | None = None
        self.last_js: tuple[list[str], list[float]] | None = None  # (names, positions)
        self.last_att: np.ndarray | None = None  # wxyz from gauge/attitude
        self.last_att_ns = 0  # its header stamp
        self.busy = False
        self._motion: MotionMonitor | None = None  # while a reorient goal executes
        self._declare_execution()
        self.models = RobotModelSource(self, self._on_model, self.diag, start=False)
        self._js_raw: bytes | None = None
        self._att_raw: bytes | None = None
        self.gyro: GyroRotation | None = None  # while a reorient goal executes (measure: imu)
        self.motion_gyro: GyroRotation | None = None  # the gyro over each motion (a check)
        self.learner: GoalLearner | None = None  # while a reorient goal executes (learn)
        self._set_use_L(p['use_angular_momentum'])
        self.pub_traj = output_publisher(self, JT, 'joint_trajectory', 10)
        self.start_lifecycle()  # autostart: configure + activate (gauge_ros.nodes.managed)

    # lifecycle (gauge_ros.nodes.managed) -------------------------------------------------------
    def configure(self) -> None:
        """The inputs, then the robot model (from a parameter now, else when robot_description
        arrives), which offers ``plan_attitude`` and ``reorient``."""
        # joint_states and gauge/attitude arrive at the robot's rate (up to 1 kHz) but are needed
        # only as "the latest" between goals: take them raw (CDR bytes, no Python message) and
        # deserialise the latest one on demand; every sample only while a reorient executes
        self._inputs = [
            self.create_subscription(
                JointState, 'joint_states', self._on_js_raw, sensor_qos(), raw=True
            ),
            self.create_subscription(
                QuaternionStamped, 'gauge/attitude', self._on_att_raw, sensor_qos(), raw=True
            ),
            self.create_subscription(Imu, 'imu', self._on_imu_raw, sensor_qos(), raw=True),
        ]
        self._set_use_L(self.use_L)
        self.models.start()

    def deactivate(self) -> None:
        """Refused while a reorient goal executes (cancel it first): deactivating would stop
        the trajectory output in mid-motion."""
        if self.busy:
            raise GaugeRosError('a reorient goal is executing: cancel it first')

    def cleanup(self) -> None:
        """The inputs, the servers and the model released."""
        for sub in self._inputs:
            self.destroy_subscription(sub)
        if self._gauge_state_sub is not None:
            self.destroy_subscription(self._gauge_state_sub)
        self._inputs, self._gauge_state_sub = [], None
        if self._action is not None:
            self._action.destroy()
            self._action = None
        if self._plan_srv is not None:
            self.destroy_service(self._plan_srv)
            self._plan_srv = None
        self.models.stop()
        self.model = None
        self.last_js = self.last_att = self.last_L = None
        self._js_raw = self._att_raw = None
        self.att_hist.clear()

    def _refusal(self) -> str | None:
        """Why a plan or goal is refused now: the node is not active (lifecycle), else None."""
        if self.is_active:
            return None
        return (
            f'the planner is {self.lifecycle_state} (lifecycle): '
            f'ros2 lifecycle set {self.get_fully_qualified_name()} activate'
        )

    def _offer(self) -> None:
        """Create ``plan_attitude`` and ``reorient`` once the node has a robot model, so a client
        that waits for them (``wait_for_service`` / ``wait_for_server``) never meets "no robot
        model yet": in its own process (the launcher's default) the planner builds its model
        after the composed nodes already estimate."""
        if self._action is not None:
            return
        self._plan_srv = self.create_service(PlanAttitude, 'plan_attitude', self._on_plan)
        self._action = ActionServer(
            self,
            Reorient,
            'reorient',
            execute_callback=self._execute,
            goal_callback=self._on_goal,
            cancel_callback=self._on_cancel,
        )

    def _declare_execution(self) -> None:
        """``execution`` (topic | action), the controllers and their joints, the tolerances
        sent with FollowJointTrajectory goals, and the closed-loop corrections."""
        names = declare_table(self, EXECUTION_PARAMS)['controllers'] or [
            'joint_trajectory_controller'
        ]
        if len(set(names)) != len(names) or not all(n.strip() for n in names):
            raise GaugeRosError(f'controllers: names must be distinct and non-empty: {names}')
        self.controllers: dict[str, list[str]] = {}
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
        self._fjt_clients: dict[str, ActionClient] = {}
        self._fjt_status: dict[str, dict[bytes, int]] = {}  # controller -> goal id -> status
        p = declare_table(self, CORRECTION_PARAMS)
        self._set_tolerance(p['tolerance'])
        declare_table(self, LEARN_PARAMS)

    def _set_tolerance(self, deg: float) -> None:
        self.tolerance_rad = math.radians(deg)

    def controller_map(self) -> dict[str, list[str]]:
        """{controller: [joints]} with the model's joints (an empty list: the joints no other
        controller lists)."""
        model = self.model
        assert model is not None  # called with a plan, made from the model
        listed = {j for js in self.controllers.values() for j in js}
        rest = [j for j in model.joint_names if j not in listed]
        return {c: (list(js) if js else rest) for c, js in self.controllers.items()}

    def fjt_client(self, controller: str) -> ActionClient:
        """The FollowJointTrajectory client of ``controller`` (made on first use), and a
        subscription to its action's status topic (:meth:`fjt_goal_status`)."""
        cli = self._fjt_clients.get(controller)
        if cli is None:
            name = f'{controller}/follow_joint_trajectory'
            cli = ActionClient(self, FollowJointTrajectory, name)
            self._fjt_clients[controller] = cli
            self._fjt_status[controller] = {}
            self.create_subscription(
                GoalStatusArray,
                f'{name}/_action/status',
                lambda msg, c=controller: self._on_fjt_status(c, msg),
                qos_profile_action_status_default,
            )
        return cli

    def _on_fjt_status(self, controller: str, msg: GoalStatusArray) -> None:
        table = self._fjt_status[controller]
        for st in msg.status_list:
            table[bytes(st.goal_info.goal_id.uuid)] = int(st.status)

    def fjt_goal_status(self, controller: str, goal_id: bytes) -> int | None:
        """The status (action_msgs/GoalStatus) that ``controller``'s action server last
        published for the goal ``goal_id`` (16 bytes), or None before any.  The status topic is
        how a goal whose goal or result response was lost (DDS drops a response until the
        response reader has matched) is still seen to end."""
        return self._fjt_status.get(controller, {}).get(goal_id)

    def send_trajectory(self, traj: JointTrajectory) -> ControllerGoals | None:
        """Execute ``traj`` as ``execution`` says: publish it (-> None) or send one
        FollowJointTrajectory goal per controller (-> :class:`ControllerGoals`)."""
        if self.execution != 'action':
            self.pub_traj.publish(trajectory_to_msg(traj, effort=self.send_effort))
            return None
        return ControllerGoals(self, traj)

    def _set_use_L(self, value: bool) -> None:
        self.use_L = bool(value)
        if self.use_L and self._gauge_state_sub is None and self.is_configured:
            self._gauge_state_sub = self.create_subscription(
                GaugeState, 'gauge_state', self._on_gauge_state, sensor_qos()
            )

    # ------------------------------------------------------------------ inputs
    def _on_model(self, model: FreeFloatingModel) -> None:
        self.model = model
        model.warm_up()  # the compiled batch kernel loads now, not on the first request
        self.get_logger().info(f'planner: model with {len(model.joint_names)} joints')
        self._offer()

    def _on_js_raw(self, data: bytes) -> None:
        if self._motion is None:
            self._js_raw = data
            return
        self._js_raw = None
        self._on_js(deserialize_message(data, JointState))

    def _on_att_raw(self, data: bytes) -> None:
        if self._motion is None:
            self._att_raw = data
            return
        self._att_raw = None
        self._on_att(deserialize_message(data, QuaternionStamped))

    def _on_imu_raw(self, data: bytes) -> None:
        gyros = [g for g in (self.gyro, self.motion_gyro) if g is not None]
        learner = self.learner if self._motion is not None else None
        if not gyros and learner is None:
            return
        msg = deserialize_message(data, Imu)
        ns, w = stamp_to_ns(msg.header.stamp), vector3_to_array(msg.angular_velocity)
        for g in gyros:
            g.update(ns, w)
        if learner is not None:
            learner.gyro_sample(ns, w, str(msg.header.frame_id))

    def _latest_js(self) -> tuple[list[str], list[float]] | None:
        """(names, positions) of the latest joint_states, or None."""
        data, self._js_raw = self._js_raw, None
        if data is not None:
            self._on_js(deserialize_message(data, JointState))
        return self.last_js

    def _on_js(self, msg: JointState) -> None:
        if len(msg.name) == len(msg.position) and all(math.isfinite(p) for p in msg.position):
            self.last_js = (list(msg.name), list(msg.position))
            mon = self._motion
            if mon is not None:
                ns = stamp_to_ns(msg.header.stamp)
                if ns == 0:
                    ns = self.get_clock().now().nanoseconds
                mon.update(ns, msg.position, msg.velocity)
                if self.learner is not None:
                    self.learner.joint_sample(ns, msg.name, msg.position, msg.velocity)
        else:
            self.diag.bad('bad_joint_state', 'names/positions mismatch or NaN')

    def _on_att(self, msg: QuaternionStamped) -> None:
        q = quat_msg_to_wxyz(msg.quaternion)
        if np.all(np.isfinite(q)) and np.linalg.norm(q) > 0.5:
            self.last_att = q / np.linalg.norm(q)
            self.last_att_ns = stamp_to_ns(msg.header.stamp)
            self.att_hist.append((self.last_att_ns, self.last_att))

    def _on_gauge_state(self, msg: GaugeState) -> None:
        L = vector3_to_array(msg.angular_momentum)
        q = quat_msg_to_wxyz(msg.attitude)
        if np.all(np.isfinite(L)) and np.all(np.isfinite(q)) and np.linalg.norm(q) > 0.5:
            self.last_L = so3.matrix_from_quat(q).T @ L  # inertial -> current base frame

    def _angular_momentum(self, q0: np.ndarray, duration: float) -> np.ndarray | None:
        """L for the plan (start base frame), or None when it would turn the base by less than
        ``angular_momentum_min_drift`` over the duration."""
        model = self.model
        if not self.use_L or self.last_L is None or model is None:
            return None
        try:
            drift = float(
                np.linalg.norm(np.linalg.solve(model.locked_inertia(q0), self.last_L))
            ) * float(duration)
        except Exception:
            return None
        return self.last_L if drift > self.min_drift else None

    # ------------------------------------------------------------------ planning
    def _start_shape(self, start_msg: JointState) -> np.ndarray:
        m = self.model
        assert m is not None  # plan() checked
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

    def plan(
        self,
        target_msg: Quaternion,
        duration: float,
        joints: Sequence[str],
        start_msg: JointState,
        return_to_start: bool,
        objective: str | None = None,
        aim: bool = True,
        model: FreeFloatingModel | None = None,
    ) -> AttitudePlan:
        """-> AttitudePlan with ``objective`` (default: the ``objective`` parameter; velocity
        whenever the plan has angular momentum) on ``model`` (default the node's; the same
        joints: a learnt model), aimed through the servo law of the servo parameters
        (:mod:`gauge_ros.nodes.servo_params`) where ``aim`` and L is zero; raises
        GaugeRosError with a one-line reason."""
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
            model or self.model,
            q,
            duration,
            start=q0,
            joints=list(joints) or None,
            return_to_start=bool(return_to_start),
            rate_hz=self.rate_hz,
            max_trajectory_values=self.max_trajectory_values,
            max_planning_time=self.max_planning_time,
            effort_margin=self.effort_margin,
            angular_momentum=L,
            objective=(objective or self.objective) if L is None else 'velocity',
            **(self.servo.options(self.model.n) if aim and L is None else {}),
        )

    def plan_correction(
        self,
        residual_msg: Quaternion,
        joints: Sequence[str],
        model: FreeFloatingModel | None = None,
    ) -> AttitudePlan:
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
        # corrections are planned for ideal tracking (aim=False): the measured residual closes
        # the loop, and each aim iteration would cost a plan and a servo prediction more
        if self.correction_objective != 'effort':
            return self.plan(*args, objective='velocity', aim=False, model=model)
        try:
            return self.plan(*args, objective='effort', aim=False, model=model)
        except GaugeRosError as exc:
            self.get_logger().info(
                f'reorient: no least-effort correction ({one_line(exc)}); velocity objective'
            )
            return self.plan(*args, objective='velocity', aim=False, model=model)

    def _on_plan(self, req: PlanAttitude.Request, res: PlanAttitude.Response) -> Any:
        t0 = time.perf_counter()
        refusal = self._refusal()
        if refusal is not None:
            res.success, res.message = False, refusal
            return res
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
        res.planning_time = float(plan.planning_time)
        res.success = True
        res.message = (
            f'{len(plan.loops)} loop pair(s), predicted error {plan.predicted_error_deg:.2g} deg, '
            f'peak speed {100 * plan.peak_velocity_ratio:.0f} % of the limit'
        )
        if plan.executed_rotation is not None:
            # the rotation predicted through the servo law is the one the robot will end at
            wxyz_to_quat_msg(so3.quat_from_matrix(plan.executed_rotation), res.predicted_rotation)
            res.predicted_error = float(plan.executed_error)
            res.message = f'{plan.servo_line()}; ideal tracking: {res.message}'
        else:
            wxyz_to_quat_msg(plan.predicted_quaternion, res.predicted_rotation)
            res.predicted_error = float(plan.predicted_error)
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
    def _on_goal(self, goal: Reorient.Goal) -> GoalResponse:
        refusal = self._refusal()
        if refusal is not None:
            self.get_logger().warning(f'reorient: rejected, {refusal}')
            return GoalResponse.REJECT
        if self.busy:
            self.get_logger().warning('reorient: rejected, a goal is executing')
            return GoalResponse.REJECT
        self.busy = True  # reserved until the goal's execution ends
        return GoalResponse.ACCEPT

    def _on_cancel(self, goal_handle: ServerGoalHandle) -> CancelResponse:
        return CancelResponse.ACCEPT

    def hold_current_joints(self) -> None:
        """Publish a one-point trajectory at the latest measured joint positions."""
        js = self._latest_js()
        if self.model is None or js is None:
            return
        q, _ = self.model.joint_state_to_q(js[0], js[1], q_default=self.model.neutral())
        self.pub_traj.publish(
            trajectory_to_msg(JointTrajectory(self.model.joint_names, [0.0], q[None, :]))
        )

    async def _follow(self, run: ReorientRun) -> str | None:
        """Feedback ticks until ``run`` ends; its outcome."""
        timer = self.create_timer(1.0 / max(self.feedback_rate, 0.1), run.tick)
        try:
            return await run.done
        finally:
            timer.cancel()
            self.destroy_timer(timer)

    async def _wait_for_controllers(self) -> str | None:
        """Wait (``server_timeout``) for every controller's action server; the first missing
        controller's name, or None."""
        t_end = time.monotonic() + self.server_timeout
        while True:
            missing = [c for c in self.controller_map() if not self.fjt_client(c).server_is_ready()]
            if not missing or time.monotonic() > t_end:
                return missing[0] if missing else None
            await self._sleep(0.1)

    async def _first_joint_state(self) -> None:
        """A goal without a start shape that came before any joint_states (a robot just
        launched beside its planner): wait up to :data:`FIRST_JOINT_STATE_WAIT` s of wall time
        for one, the executor serving the subscription meanwhile; then plan() refuses as
        before."""
        deadline = time.monotonic() + FIRST_JOINT_STATE_WAIT
        while self._latest_js() is None and time.monotonic() < deadline:
            await self._sleep(0.05, steady=True)  # sim time may not run yet

    async def _clock_after_solve(self) -> None:
        """Let the node clock catch up after a solve.  With ``use_sim_time`` the clock is the
        latest ``/clock`` the executor has taken, and a solve holds the executor: after a plan
        of 20 s (the hextilt's servo-aware aim on a busy machine) the clock lagged the robot
        by 20 s, a motion then started "20 s ago" and was judged unsettled at once.  A timer
        on the node clock fires once ``/clock`` has advanced again (at once on a wall clock)."""
        await self._sleep(1e-3)

    async def _sleep(self, period: float, steady: bool = False) -> None:
        """Wait ``period`` s of the node clock (``steady``: of wall time), the executor
        serving the other callbacks."""
        fut: Future[bool] = Future()

        def fire() -> None:  # no parameter: an rclpy executor passes its TimerInfo to one
            if not fut.done():
                fut.set_result(True)

        clock = Clock(clock_type=ClockType.STEADY_TIME) if steady else None
        timer = self.create_timer(period, fire, clock=clock)
        try:
            await fut
        finally:
            timer.cancel()
            self.destroy_timer(timer)

    def now_s(self) -> float:
        """The node clock in seconds."""
        return self.get_clock().now().nanoseconds * 1e-9

    async def _move(self, run: ReorientRun, plan: AttitudePlan) -> str | None:
        """Execute ``plan`` as ``run`` and follow it to its end; the outcome (``done``,
        ``unsettled``, ``canceled``, ``controller``)."""
        self._motion = run.monitor
        self.motion_gyro = GyroRotation(run.t_start_ns, history=True)
        if self.learner is not None:
            self.learner.start_motion(run.t_start_ns)
        run.controller_goals = self.send_trajectory(plan.trajectory)
        return await self._follow(run)

    def _correction_stop(
        self,
        run: ReorientRun,
        Rs: np.ndarray,
        before: float,
        t_goal: float,
        explained: bool = False,
    ) -> tuple[int, str] | None:
        """Why the closed loop must not plan another correction after the motion of ``run``
        (residual ``Rs^T R_target``, ``before`` rad before that motion), as (error code, one
        line), or None: the budget (``max_corrections``, ``correction_budget`` s since the goal
        started at ``t_goal``) has run out; the motion left a residual larger by ``tolerance`` than
        before (unless ``explained``: the motion was planned on the nominal model and a payload
        has just been learnt from it, which the next correction is planned with); or the
        estimate's rotation over the motion disagrees with the gyro's by more
        than ``consistency_limit`` (:meth:`_estimate_disagreement`)."""
        R = Reorient.Result
        after = float(so3.angle_between(Rs, run.R_target))
        # grew, by more than the tolerance (a residual near it wanders by noise)
        if after >= before + self.tolerance_rad and explained:
            self.get_logger().info(
                f'reorient: the residual grew from {math.degrees(before):.3g} to '
                f'{math.degrees(after):.3g} deg on the nominal model; correcting with the '
                'learnt payload'
            )
        elif after >= before + self.tolerance_rad:
            return (
                R.RESIDUAL_GREW,
                f'stopped: the residual grew from {math.degrees(before):.3g} to '
                f'{math.degrees(after):.3g} deg',
            )
        off = self._estimate_disagreement(run)
        if off is not None and off > math.radians(self.consistency_limit) > 0.0:
            return (
                R.ESTIMATE_INCONSISTENT,
                f'stopped: over the last motion the estimate turned {math.degrees(off):.3g} deg '
                f'off the imu gyro ({self.motion_gyro.samples if self.motion_gyro else 0} '
                f'samples; consistency_limit {self.consistency_limit:g} deg)',
            )
        if run.corrections >= self.max_corrections:
            return (
                R.GOAL_TOLERANCE_VIOLATED,
                f'correction budget ran out ({run.corrections} of max_corrections '
                f'{self.max_corrections})',
            )
        spent = self.now_s() - t_goal
        if spent >= self.correction_budget:
            return (
                R.GOAL_TOLERANCE_VIOLATED,
                f'correction budget ran out ({spent:.3g} s of correction_budget '
                f'{self.correction_budget:g} s)',
            )
        return None

    def _estimate_disagreement(self, run: ReorientRun) -> float | None:
        """The difference (rad) of the rotation angles of ``gauge/attitude`` and of the ``imu``
        gyro over the motion of ``run`` (from its start to the latest estimate's stamp), or None
        without gyro samples over it or with a gap of more than :data:`GYRO_MAX_GAP_NS` between
        two of them.  The angles of the two increments are compared, which does not
        depend on the IMU's mounting on the reference link."""
        gyro = self.motion_gyro
        if gyro is None or gyro.samples < 10 or self.last_att is None:
            return None  # no imu (or no estimate): nothing to check against
        log = self.get_logger()
        if gyro.max_gap_ns > GYRO_MAX_GAP_NS:  # samples were dropped: the integral is no judge
            log.info(f'reorient: no consistency check: imu gap {gyro.max_gap_ns * 1e-6:.3g} ms')
            return None
        # both up to the latest estimate's stamp: the window is the motion, not the wait for
        # the estimate (a gyro bias turns the integral by bias x time)
        G = gyro.rotation_at(self.last_att_ns)
        E0 = run.motion_start_attitude()
        if E0 is None or G is None:
            log.info('reorient: no consistency check: no estimate or imu sample over the motion')
            return None
        E = E0.T @ so3.matrix_from_quat(self.last_att)
        e, g = (float(so3.angle_between(np.eye(3), X)) for X in (E, G))
        log.info(
            f'reorient: over the motion the estimate turned {math.degrees(e):.3g} deg, '
            f'the imu gyro {math.degrees(g):.3g} deg ({gyro.samples} samples)'
        )
        return abs(e - g)

    async def _learn(self, run: ReorientRun) -> FreeFloatingModel | None:
        """After a motion (``learn``): fit the payload from the motions so far, report it in
        the feedback and ``/diagnostics``; the model to plan the next correction with (None:
        the nominal).  The fit runs in a thread of the planner's process between the motion's
        end and the next correction, awaited, so the executor goes on meanwhile (the clock,
        the inputs, other requests): under load a fit blocked it for 20 s of wall time."""
        learner = self.learner
        if learner is None:
            return None
        mon = run.monitor
        self._motion = None  # no more samples into this motion's record
        window = None
        end = mon.end_ns(int(run.duration * 1e9))
        if mon.first_move_ns is not None and end is not None:
            pad = int(max(self.settle_time, 0.2) * 1e9)
            window = (mon.first_move_ns - pad, end + pad)
        worker = threading.Thread(target=learner.learn, args=(window,), daemon=True)
        worker.start()
        ended: Future[bool] = Future()

        def poll() -> None:
            if not ended.done() and not worker.is_alive():
                ended.set_result(True)

        timer = self.create_timer(0.05, poll)
        try:
            await ended
        finally:
            timer.cancel()
            self.destroy_timer(timer)
        line = learner.line
        self.get_logger().info(f'reorient: {line}')
        learner.fill(run.feedback)
        learner.diagnostics(self.diag)
        self.diag.publish()
        return learner.model

    def hold_joints(self, run: ReorientRun) -> None:
        """Hold the joints where they are: cancel the controllers' goals (execution=action, as
        FollowJointTrajectory's cancel holds) or publish the one-point trajectory."""
        cg = run.controller_goals
        if cg is not None:
            cg.cancel()
        else:
            self.hold_current_joints()

    async def _execute(self, goal_handle: ServerGoalHandle) -> Any:
        """The ``reorient`` action: plan, publish, follow the motion, report the result."""
        g = goal_handle.request
        result = Reorient.Result()
        try:
            if len(g.start.name) == 0:
                await self._first_joint_state()
            try:
                plan = self.plan(
                    g.target_rotation, g.duration, g.joints, g.start, g.return_to_start
                )
            except GaugeRosError as exc:
                result.success = False
                result.error_code = Reorient.Result.INVALID_GOAL
                result.message = one_line(exc)
                goal_handle.abort()
                return result
            if self.execution == 'action':
                missing = await self._wait_for_controllers()
                if missing:
                    result.success = False
                    result.error_code = Reorient.Result.NO_ACTION_SERVER
                    result.message = f'no action server {missing}/follow_joint_trajectory'
                    goal_handle.abort()
                    return result
            await self._clock_after_solve()
            run = ReorientRun(self, goal_handle, plan)
            if self.learn and self.max_corrections > 0 and self.model is not None:
                self.learner = GoalLearner(
                    self.model, self.learn_links, self.learn_rate, self.learnt_urdf_path
                )
                self.learner.fill(run.feedback)
            if self.measure == 'imu':
                self.gyro = GyroRotation(run.t_start_ns)
            t_goal = self.now_s()
            before = float(so3.angle_between(np.eye(3), run.R_target))  # residual before a motion
            outcome = await self._move(run, plan)
            stop = None
            planned_learnt = False  # the latest motion was planned on a learnt model
            # closed loop: from rest, correct the residual rotation R_s^T R_target the gauge
            # estimate measures with a loop plan from the current shape, back to it
            while outcome == 'done':
                Rs = run.rotation_so_far()
                if Rs is None or so3.angle_between(Rs, run.R_target) <= self.tolerance_rad:
                    break
                learnt = await self._learn(run)
                # a residual that grew on a motion planned without the model just learnt is
                # explained by it: one more correction, on the learnt model, is tried
                explained = learnt is not None and not planned_learnt
                stop = self._correction_stop(run, Rs, before, t_goal, explained)
                if stop is not None:
                    break
                before = float(so3.angle_between(Rs, run.R_target))
                residual = wxyz_to_quat_msg(so3.quat_from_matrix(Rs.T @ run.R_target))
                planned_learnt = learnt is not None
                try:
                    fix = self.plan_correction(residual, g.joints, model=learnt)
                except GaugeRosError as exc:
                    stop = (Reorient.Result.INVALID_GOAL, f'no correction plan: {one_line(exc)}')
                    break
                await self._clock_after_solve()
                run = run.correction(fix)
                self.get_logger().info(
                    f'reorient: correction {run.corrections}: '
                    f'residual {math.degrees(before):.3g} deg'
                )
                outcome = await self._move(run, fix)
            if outcome == 'stale' and stop is None:
                # no estimate after the motion: the residual is not judged on one from before
                source = 'imu' if self.measure == 'imu' else 'gauge/attitude'
                stop = (
                    Reorient.Result.NO_MEASUREMENT,
                    f'stopped: no {source} after the motion (the latest is stamped '
                    f'{run.estimate_lag:.3g} s before its end)',
                )
            if stop is not None and stop[0] != Reorient.Result.GOAL_TOLERANCE_VIOLATED:
                self.get_logger().warning(f'reorient: {stop[1]}; holding the joints')
                self.hold_joints(run)
            elif outcome == 'unsettled':
                self.hold_joints(run)
            result.corrections = run.corrections
            if self.learner is not None:
                self.learner.fill(result)
            res = run.finish(outcome, result, stop)
            if self.learner is not None and self.learner.attempts:
                res.message += f'; {self.learner.line}'
            return res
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
            self.gyro = self.motion_gyro = None
            self.learner = None
            self.busy = False


def _empty_joint_state() -> JointState:
    """An empty sensor_msgs/JointState: start from the latest measured shape."""
    return JointState()


def main(args: list[str] | None = None) -> int:
    """``planner`` executable: spin a PlannerNode until Ctrl-C / SIGTERM."""
    return spin_node_main(PlannerNode, args, name='planner')


if __name__ == '__main__':
    sys.exit(main())
