"""gauge: the predicted base attitude of a free-floating robot from its shape motion, live.

Per sample (paper eqs. (15), (31), (35)): ``Omega = (I^S)^-1 L^S = A(q) qdot`` (the gauge
potential), ``omega = (I^S)^-1 R^T L - Omega`` (``omega = -Omega`` at zero angular momentum)
and ``dR/dt = R [omega]x`` integrated sample by sample on SO(3)
(:class:`gauge_ros.gauge.attitude.AttitudeIntegrator`, RKMK4, no lag).

Input (parameter ``input``):
  ``joint_states`` (default): sensor_msgs/JointState; the node evaluates the robot model itself
  (one centroidal map per sample, the cheapest path; what the composed launcher uses);
  ``shape_state``: gauge_ros_interfaces/ShapeState from shape_estimator (I^S, L^S).
Optional ``imu`` (sensor_msgs/Imu), parameter ``imu_mode``:
  ``fuse`` (default): :class:`gauge_ros.estimation.fusion.GyroFusion`, an error-state Kalman
  filter on (R, L, gyro bias) with the gauge prediction (eq. (31)) fed by every joint sample
  and the gyro by every IMU sample (IMU axes: ``imu_link``, else the message's ``frame_id``
  when it names a link, else the reference frame); ``gauge/odometry`` then carries the
  filter's covariance and ``gauge_state`` the bias and the covariance of L;
  ``latch``: the first sample sets ``L = R I^S (omega_imu + Omega)`` (eq. (31)), then L is held
  in the inertial frame; ``off``: no IMU.  ``use_imu: false`` is ``off``.
These rules are :class:`gauge_ros.estimation.imu_stream.ImuStage` (pure), which the callbacks
feed in arrival order with "an imu publisher exists" (a graph query, at most once a second);
``gauge-ros replay --midpoints causal --imu fuse|latch`` runs the same stage over a bag.
Subscriptions to ``joint_states`` and ``imu`` are :class:`gauge_ros.io.qos.SensorSubscription`:
reliable, made best-effort when a best-effort (SensorDataQoS, REP 2003) publisher appears.

Publishes ``gauge/attitude`` (QuaternionStamped, first, for latency), ``gauge/omega``
(Vector3Stamped: Omega), ``gauge/odometry`` (nav_msgs/Odometry: orientation and predicted body
angular velocity), ``gauge_state`` (GaugeState) and ``/diagnostics``.  Services
``gauge/reset`` (std_srvs/Trigger) and ``gauge/set_angular_momentum``
(gauge_ros_interfaces/SetAngularMomentum).  Bad messages are counted per kind on
``/diagnostics``; the node never dies of one.

TF (:class:`gauge_ros.nodes.tf.WorldTF`, at ``tf_rate`` by stamp): ``odom_frame`` -> the URDF
root link on ``/tf``, the estimated attitude with the total CoM at the origin (eq. (1)
``x^j = R s^j + c`` with c = 0), stamped like ``gauge/attitude``.  In a namespace ``/r1`` the
frames default to the robot's own: ``odom_frame`` ``r1/world``, ``frame_prefix`` ``r1/``;
``world_offset`` [x, y, z] adds ``/tf_static`` ``world_parent`` (default ``world``) ->
``odom_frame`` at that offset, so several robots share one world frame, each at its place.
The links' transforms are the shape estimator's (or an existing robot_state_publisher's).
Every parameter but ``input`` and ``use_imu`` takes effect when set at run time.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import QuaternionStamped, Transform, Vector3Stamped
from nav_msgs.msg import Odometry
from numpy.typing import ArrayLike
from rclpy.publisher import Publisher
from rclpy.serialization import serialize_message
from rclpy.service import Service
from rclpy.subscription import Subscription
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from gauge_ros.estimation import imu_stream
from gauge_ros.estimation.cleaning import BadSample, error_kind, one_line
from gauge_ros.estimation.imu_stream import HOLD, SKIP, ImuEvents, ImuStage
from gauge_ros.estimation.joints import JointStateMapper
from gauge_ros.estimation.stream import JointStateStream, describe, warm_up
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import AttitudeIntegrator
from gauge_ros.gauge.monitor import condition_number
from gauge_ros.io.qos import SensorSubscription, sensor_qos
from gauge_ros.nodes.convert import fill_transform, ns_to_stamp, stamp_to_ns, vector3_to_array
from gauge_ros.nodes.diagnostics import Diagnostics
from gauge_ros.nodes.lifecycle import spin_node_main
from gauge_ros.nodes.managed import ManagedNode, output_publisher
from gauge_ros.nodes.model_source import RobotModelSource
from gauge_ros.nodes.params import (
    ParamSpec,
    declare_shape_params,
    declare_table,
    finite_vector,
    with_defaults,
)
from gauge_ros.nodes.shape_estimator import STRICT_JOINTS, make_mapper, report_ignored
from gauge_ros.nodes.tf import LinkTree, WorldTF, namespace_prefix, world_to_root
from gauge_ros_interfaces.msg import GaugeState, ShapeState
from gauge_ros_interfaces.srv import SetAngularMomentum

if TYPE_CHECKING:
    from gauge_ros.estimation.fusion import GyroFusion
    from gauge_ros.model import FreeFloatingModel
    from gauge_ros.model.robot import GaugeTerms

_POS_VAR = 1e6  # position / linear velocity are not estimated: huge variance in Odometry


def _frame_name(value: str) -> str | None:
    return None if value.strip() else 'a frame name cannot be empty'


class _NodeImuEvents(ImuEvents):
    """The imu stage's reports onto the node: /diagnostics counts and waiting, the log."""

    def __init__(self, node: GaugeNode) -> None:
        super().__init__()
        self.node = node

    def bad(self, kind: str, detail: str) -> None:
        self.node.diag.bad(kind, detail)

    def info(self, text: str) -> None:
        self.node.get_logger().info(text)

    def warning(self, text: str) -> None:
        self.node.get_logger().warning(text)

    def waiting(self, text: str | None) -> None:
        self.node.diag.waiting = text

    def momentum(self) -> None:
        self.node._update_L_diag()


#: ``input``: declared first (the diagnostics name the input topic after it)
INPUT = ParamSpec(
    'input',
    'joint_states',
    'joint_states (evaluate the model here) or shape_state (from shape_estimator)',
    choices=('joint_states', 'shape_state'),
    read_only=True,
    attr='input',
)

#: the gauge node's own parameters, declared in this order after ``diagnostics_*``
PARAMS = (
    ParamSpec(
        'use_imu',
        True,
        'use the imu (see imu_mode); false = imu_mode off',
        read_only=True,
        attr='use_imu',
    ),
    ParamSpec(
        'imu_mode',
        'fuse',
        'fuse (Kalman filter on attitude, L and gyro bias), latch (first imu sample sets L) or off',
        choices=('fuse', 'latch', 'off'),
        read_only=True,
    ),
    ParamSpec(
        'gyro_noise_density',
        imu_stream.GYRO_NOISE_DENSITY,
        'fuse: white gyro noise (rad/s/sqrt(Hz))',
        range=(0.0, 10.0),
        read_only=True,
        attr='gyro_noise_density',
    ),
    ParamSpec(
        'gyro_bias_random_walk',
        imu_stream.GYRO_BIAS_RANDOM_WALK,
        'fuse: gyro bias random walk (rad/s/sqrt(s))',
        range=(0.0, 10.0),
        read_only=True,
        attr='gyro_bias_random_walk',
    ),
    ParamSpec(
        'gyro_bias_std',
        imu_stream.GYRO_BIAS_STD,
        'fuse: standard deviation of the gyro bias prior (rad/s; the URDF hypothesis is '
        'not reported while its bias is far outside it)',
        range=(0.0, 10.0),
        read_only=True,
        attr='gyro_bias_std',
    ),
    ParamSpec(
        'imu_rate',
        imu_stream.IMU_RATE,
        'fuse: nominal imu rate (Hz; per-sample gyro noise)',
        range=(1e-3, 1e6),
        read_only=True,
        attr='imu_rate',
    ),
    ParamSpec(
        'imu_link',
        '',
        "fuse: link the imu is fixed to ('' = the imu frame_id if it is a link, else the "
        'reference frame)',
        read_only=True,
        attr='imu_link',
    ),
    ParamSpec(
        'shape_rate_noise',
        imu_stream.SHAPE_RATE_NOISE,
        'fuse: relative error of the gauge prediction under the filter\'s "URDF is off" '
        'hypothesis (a payload the URDF lacks; 0 = trust the URDF, half the cost)',
        range=(0.0, 10.0),
        read_only=True,
        attr='shape_rate_noise',
    ),
    ParamSpec(
        'imu_outlier_nis',
        0.0,
        'fuse: reject gyro samples with normalised innovation squared above this '
        '(chi^2, 3 dof, e.g. 30; 0 = accept all)',
        range=(0.0, 1e12),
        read_only=True,
        attr='imu_outlier_nis',
    ),
    ParamSpec(
        'imu_max_offset',
        imu_stream.IMU_MAX_OFFSET,
        's: the imu sample that sets L must lie this close to a joint sample',
        range=(0.0, 10.0),
        on_change='_set_imu_max_offset',
    ),
    ParamSpec(
        'angular_momentum',
        description='angular momentum L, inertial frame (kg m^2/s); [] = 0; set at run time: '
        'L from now',
        check=finite_vector(3),
        on_change='_set_L_param',
        list_kind='double',
    ),
    ParamSpec(
        'odom_frame',
        'world',
        'frame_id of gauge/attitude, gauge/odometry and the parent of the TF world -> root '
        '(default: world, in a namespace /r1: r1/world)',
        check=_frame_name,
        attr='odom_frame',
        on_change='_set_odom_frame',
    ),
    ParamSpec(
        'world_offset',
        description="the odom_frame's origin in world_parent (m); set: /tf_static "
        'world_parent -> odom_frame (robots in one shared world frame); [] = none',
        check=finite_vector(3),
        on_change='_set_world_offset',
        list_kind='double',
    ),
    ParamSpec(
        'world_parent',
        'world',
        'the shared frame world_offset places odom_frame in',
        check=_frame_name,
        on_change='_set_world_parent',
    ),
    ParamSpec(
        'publish_gauge_state',
        True,
        'publish gauge_state',
        attr='publish_state',
        on_change='_set_publish_state',
    ),
    ParamSpec(
        'monitor_rate',
        1.0,
        'Hz of the body-sum kinetic energy monitor in gauge_state (forward kinematics; 0 = off)',
        range=(0.0, 1e6),
        attr='monitor_rate',
    ),
    ParamSpec(
        'aux_rate',
        0.0,
        'most gauge/omega, gauge/odometry, gauge_state messages per second '
        '(by stamp); 0 = every sample. gauge/attitude is always every sample',
        range=(0.0, 1e6),
        on_change='_set_aux_rate',
    ),
)

#: declared after ``ignore_joints`` / ``fixed_joints``
IMU_STAGE_PARAMS = (
    ParamSpec(
        'imu_wait',
        imu_stream.IMU_WAIT,
        'joint samples to wait for a matching imu sample while an imu publisher exists',
        range=(0, 10**9),
        on_change='_set_imu_wait',
    ),
    ParamSpec(
        'imu_reorder_window',
        imu_stream.IMU_REORDER_WINDOW,
        'fuse: s; an imu sample up to this much older than the latest joint sample is '
        'fused in stamp order (the filter goes back to it); older ones are counted',
        range=(0.0, 10.0),
        on_change='_set_imu_reorder_window',
    ),
    STRICT_JOINTS,
)


class GaugeNode(ManagedNode):
    """Predicted attitude from the shape motion; see the module docstring."""

    # set from the parameter tables (INPUT, PARAMS, IMU_STAGE_PARAMS)
    input: str
    use_imu: bool
    gyro_noise_density: float
    gyro_bias_random_walk: float
    gyro_bias_std: float
    imu_rate: float
    imu_link: str
    shape_rate_noise: float
    imu_outlier_nis: float
    odom_frame: str
    publish_state: bool
    monitor_rate: float
    strict_joints: bool

    def __init__(self, **node_kwargs: Any) -> None:
        node_kwargs.setdefault('node_name', 'gauge')
        super().__init__(**node_kwargs)
        declare_table(self, (INPUT,))
        self.diag = Diagnostics(self, input_topic=self.input)
        self.models: RobotModelSource | None = None
        self.pub_state: Publisher | None = None
        # in a namespace (/r1) the robot's own world frame, r1/world, unless one is given
        p = declare_table(self, with_defaults(PARAMS, odom_frame=namespace_prefix(self) + 'world'))
        self.imu_mode = p['imu_mode'] if self.use_imu else 'off'
        self.use_imu = self.imu_mode != 'off'
        self._set_aux_rate(p['aux_rate'])
        self._last_aux_ns: int | None = None
        model_kwargs = declare_shape_params(self)
        L0 = p['angular_momentum']
        self.L0 = np.array(L0, dtype=float) if L0 else np.zeros(3)
        # the joint_states path is estimation.stream's (what replay --midpoints causal runs); its
        # integrator, stamp guard and velocity fallback are the node's (shape_state too)
        self.joints = JointStateStream(self._clock_ns, angular_momentum=self.L0)
        self.integrator: AttitudeIntegrator = self.joints.integrator
        p.update(declare_table(self, IMU_STAGE_PARAMS))
        self._imu_topic = self.resolve_topic_name('imu')
        self._imu_pub_checked = -1e9
        self._imu_publishers = 0
        self.imu = self._imu_stage(p)
        self.mapper: JointStateMapper | None = None
        self.guard = self.joints.guard
        self.frame = ''
        self.joint_names: list[str] = []
        self._last_monitor = 0.0
        self._kin_shape = math.nan
        self._last_terms = None
        self._make_messages()
        self._make_outputs(model_kwargs)
        self._update_L_diag()
        self._world_anchor = [p['world_parent'], p['world_offset']]
        self._anchor_world()
        self.start_lifecycle()  # autostart: configure + activate (gauge_ros.nodes.managed)

    def _imu_stage(self, p: dict[str, Any]) -> ImuStage:
        """The imu latch / fusion: estimation.imu_stream's (what replay --midpoints causal
        --imu fuse|latch runs); the node gives it the messages and "an imu publisher exists"."""
        return ImuStage(
            self.integrator,
            self.imu_mode,
            lambda: self._imu_publisher_count() > 0,
            _NodeImuEvents(self),
            angular_momentum=self.L0,
            gyro_noise_density=self.gyro_noise_density,
            gyro_bias_random_walk=self.gyro_bias_random_walk,
            gyro_bias_std=self.gyro_bias_std,
            imu_rate=self.imu_rate,
            imu_link=self.imu_link,
            shape_rate_noise=self.shape_rate_noise,
            outlier_nis=self.imu_outlier_nis,
            max_offset_ns=int(1e9 * p['imu_max_offset']),
            wait=p['imu_wait'],
            reorder_window_ns=int(1e9 * p['imu_reorder_window']),
        )

    def _make_messages(self) -> None:
        """The output messages, reused sample to sample."""
        self.m_att = QuaternionStamped()
        self.m_om = Vector3Stamped()
        self.m_odom = Odometry()
        self.m_odom.header.frame_id = self.odom_frame
        cov = [0.0] * 36
        for i in range(3):
            cov[7 * i] = _POS_VAR
        self.m_odom.pose.covariance = list(cov)
        self.m_odom.twist.covariance = list(cov)
        self.m_state = GaugeState()

    def _make_outputs(self, model_kwargs: dict) -> None:
        """Publishers (lifecycle: silent unless active), TF and the robot model source (started
        by configure)."""
        qos = sensor_qos()
        self.pub_att = output_publisher(self, QuaternionStamped, 'gauge/attitude', qos)
        self.pub_om = output_publisher(self, Vector3Stamped, 'gauge/omega', qos)
        self.pub_odom = output_publisher(self, Odometry, 'gauge/odometry', qos)
        self._set_publish_state(self.publish_state)
        self.tf = WorldTF(self, self.odom_frame)
        self.tree: LinkTree | None = None  # the root link's pose in the reference frame, if not it
        self._shape_com: Any = np.zeros(3)
        self._gauge_services: list[Service] = []
        self._inputs: list[SensorSubscription | Subscription] = []
        if self.input == 'joint_states':
            self.models = RobotModelSource(
                self, self._on_model, self.diag, model_kwargs=model_kwargs, start=False
            )

    # lifecycle (gauge_ros.nodes.managed) -------------------------------------------------------
    def configure(self) -> None:
        """The services, the inputs and the robot model (built and warmed now from a parameter,
        else when robot_description arrives).  From here on every sample is integrated, in
        the inactive state too: the attitude stays the robot's while nothing is published."""
        self._gauge_services = [
            self.create_service(Trigger, 'gauge/reset', self._on_reset),
            self.create_service(SetAngularMomentum, 'gauge/set_angular_momentum', self._on_set_L),
        ]
        if self.use_imu:
            self._inputs.append(SensorSubscription(self, Imu, 'imu', self._on_imu))
        if self.models is not None:  # input: joint_states
            self.models.start()
            self._inputs.append(
                SensorSubscription(self, JointState, 'joint_states', self._on_joint_states)
            )
        else:
            qos = sensor_qos()
            self._inputs.append(
                self.create_subscription(ShapeState, 'shape_state', self._on_shape_state, qos)
            )
            self.diag.waiting = 'waiting for shape_state (from shape_estimator)'
            self.get_logger().info("input: shape_state (run shape_estimator beside this node)")

    def activate(self) -> None:
        """Output from the current attitude on (the publishers are enabled by the base), and
        the ``world_offset`` transform on ``/tf_static``."""
        self._last_aux_ns = None
        self.tf.publish_static()

    def cleanup(self) -> None:
        """Inputs, services and the model released; the attitude back to identity."""
        for sub in self._inputs:
            if isinstance(sub, SensorSubscription):
                sub.destroy()
            else:
                self.destroy_subscription(sub)
        for srv in self._gauge_services:
            self.destroy_service(srv)
        self._inputs, self._gauge_services = [], []
        if self.models is not None:
            self.models.stop()
        self.joints.model = self.joints.mapper = self.mapper = None
        self.tree = None
        self.frame = ''
        self._reset_state()

    def _clock_ns(self) -> int:
        """The node clock: the stamp of a sample that has none."""
        return self.get_clock().now().nanoseconds

    # model -------------------------------------------------------------------------------------
    def _on_model(self, model: FreeFloatingModel) -> None:
        self.mapper = make_mapper(self, model, self.strict_joints, self.mapper)
        self.joints.set_model(model, self.mapper)
        self.frame = model.reference_frame
        self.joint_names = list(model.joint_names)
        self.m_state.joint_names = list(model.joint_names)
        if self.models is not None and self.models.model is not None:
            # a new robot model: the old attitude history does not continue
            self.get_logger().info('robot model changed: attitude and sample history reset')
            self._reset_state()
        self._set_frames(self.frame)
        self.tree = None if model.reference_frame == model.root_link else LinkTree(model)
        self.tf.set_frames(self.odom_frame, model.root_link)
        self.imu.set_model(model)
        self._warm_up(model)

    def _warm_up(self, model: FreeFloatingModel) -> None:
        """The per-sample path's one-time work now, not at the first joint sample (issue 22
        item 7): :func:`gauge_ros.estimation.stream.warm_up` on a throwaway copy of the stream
        and the imu stage (mapper plan, centroidal map, integrator, the filter), then what
        ``_step`` adds on throwaway values (TF pose, the kinetic energy monitor's forward
        kinematics, the condition number) and the output messages' conversion to C (each
        serialised once; nothing is published).  Nothing the node publishes changes."""
        s = warm_up(model, self.imu)
        if s is None:
            return  # refused: the real samples are reported as they come
        try:
            terms = s.terms
            condition_number(terms.locked_inertia)
            terms.connection.ravel().tolist()
            pose = () if self.tree is None else self.tree.root_in_reference(s.q)
            R, p = world_to_root(np.eye(3), terms.com, *pose)
            fill_transform(Transform(), p, so3.quat_from_matrix(R))
            if self.monitor_rate > 0:
                model.bodies(s.q, s.qdot).shape_kinetic_energy()
            msgs = [self.m_att, self.m_om, self.m_odom, self.m_state]
            if self.tf.msgs is not None:
                msgs.append(self.tf.msgs.msg)
            for m in msgs:
                serialize_message(m)
            if self.use_imu:  # the graph query (its result is not kept: no clock is read)
                self.count_publishers(self._imu_topic)
        except Exception:
            return  # a warm-up never stops a model: the samples report what is wrong

    # parameters set at run time ------------------------------------------------------------------
    def _set_imu_max_offset(self, value: float) -> None:
        if hasattr(self, 'imu'):  # at run time (at start the stage takes the declared value)
            self.imu.max_offset_ns = int(1e9 * value)

    def _set_imu_wait(self, value: int) -> None:
        self.imu.wait = value

    def _set_imu_reorder_window(self, value: float) -> None:
        self.imu.reorder_window_ns = int(1e9 * value)

    def _set_aux_rate(self, rate: float) -> None:
        self.aux_dt_ns = int(1e9 / rate) if rate > 0 else 0

    def _set_L_param(self, L: list[float]) -> None:
        self.L0 = np.array(L, dtype=float) if L else np.zeros(3)
        self.imu.set_parameter_momentum(L)

    def _set_odom_frame(self, frame: str) -> None:
        self.odom_frame = frame
        self.m_odom.header.frame_id = frame
        self.m_att.header.frame_id = frame
        self.tf.set_frames(frame, self.tf.child)
        if hasattr(self, '_world_anchor'):
            self._anchor_world()

    def _set_world_offset(self, offset: list[float]) -> None:
        self._world_anchor[1] = offset
        self._anchor_world()

    def _set_world_parent(self, parent: str) -> None:
        self._world_anchor[0] = parent
        self._anchor_world()

    def _anchor_world(self) -> None:
        """``/tf_static`` world_parent -> odom_frame at world_offset (none when [] or when
        the two frames are one)."""
        parent, offset = self._world_anchor
        if offset and parent == self.odom_frame:
            self.get_logger().warning(
                f'world_offset ignored: world_parent and odom_frame are both {parent!r}'
            )
        self.tf.set_anchor(parent, offset or None)

    def _set_publish_state(self, value: bool) -> None:
        self.publish_state = bool(value)
        if self.publish_state and self.pub_state is None:
            self.pub_state = output_publisher(self, GaugeState, 'gauge_state', sensor_qos())

    def _set_frames(self, frame: str) -> None:
        self.m_att.header.frame_id = self.odom_frame
        self.m_om.header.frame_id = frame
        self.m_odom.child_frame_id = frame
        self.m_state.reference_frame = frame

    def _reset_state(self) -> None:
        self.imu.reset()  # a new filter at the next joint sample, or latch again
        self.joints.reset()  # attitude, stamp guard and velocity history

    # the imu stage's state, by the names the node had (tests and tools read them) ----------
    fusion = property(lambda self: self.imu.fusion, doc='GyroFusion (fuse), or None')
    imu_omega = property(lambda self: self.imu.omega, doc='latest imu body rate')
    imu_samples = property(lambda self: self.imu.samples, doc='latch: recent (ns, rate)')
    imu_latch = property(lambda self: self.imu.latch, doc='the next imu sample latches L')
    imu_latched = property(lambda self: self.imu.latched, doc='L latched from the imu')
    imu_wait = property(lambda self: self.imu.wait, doc='joint samples to wait for the imu')
    imu_max_offset_ns = property(lambda self: self.imu.max_offset_ns, doc='latch offset (ns)')
    _pending_imu = property(lambda self: self.imu.pending, doc='imu held for a joint sample')
    _imu_skipped = property(lambda self: self.imu.skipped, doc='imu samples not fused')
    _use_L = property(lambda self: self.imu.use_L, doc='I^S passed to the integrator')

    def _imu_publisher_count(self) -> int:
        """Publishers of the imu topic (a graph query at most once a second)."""
        now = time.monotonic()
        if now - self._imu_pub_checked > 1.0:
            self._imu_pub_checked = now
            self._imu_publishers = self.count_publishers(self._imu_topic)
        return self._imu_publishers

    @property
    def attitude(self) -> np.ndarray:
        """The current attitude R (3x3): the filter's (fuse) or the integrator's."""
        return self.imu.attitude

    # inputs ------------------------------------------------------------------------------------
    def _on_imu(self, msg: Imu) -> None:
        self.imu.imu(
            stamp_to_ns(msg.header.stamp),
            vector3_to_array(msg.angular_velocity),
            msg.header.frame_id,
            self._clock_ns,
        )

    def _on_joint_states(self, js: JointState) -> None:
        try:  # guard, mapper, velocity, centroidal map (JointStateStream.sample)
            s = self.joints.sample(stamp_to_ns(js.header.stamp), js.name, js.position, js.velocity)
        except Exception as exc:
            self.diag.bad(*describe(exc))
            return
        terms = s.terms
        self._step(
            js.header.stamp,
            s.t_ns,
            terms.Omega,
            terms.locked_inertia,
            terms.shape_momentum,
            terms,
            s.q,
            s.qdot,
        )

    def _on_shape_state(self, msg: ShapeState) -> None:
        self.diag.waiting = None
        try:
            t_ns = self.guard.check(stamp_to_ns(msg.header.stamp))
            I = np.asarray(msg.locked_inertia, dtype=float).reshape(3, 3)
            Ls = vector3_to_array(msg.shape_angular_momentum)
            if not (np.isfinite(I).all() and np.isfinite(Ls).all()):
                raise BadSample('nan', 'non-finite locked_inertia or shape_angular_momentum')
            Omega = np.linalg.solve(I, Ls)
            if not np.isfinite(Omega).all() or condition_number(I) > 1e12:
                raise BadSample('degenerate_inertia', 'locked inertia I^S is singular')
        except Exception as exc:
            self.diag.bad(
                error_kind(exc), str(exc) if isinstance(exc, BadSample) else one_line(exc)
            )
            return
        if msg.header.frame_id != self.frame:
            self.frame = msg.header.frame_id
            self._set_frames(self.frame)
            # no model here: world -> the reference frame (the root link unless reference_frame)
            self.tf.set_frames(self.odom_frame, self.frame)
        c = msg.center_of_mass
        self._shape_com = (c.x, c.y, c.z)
        if list(msg.joint_names) != self.joint_names:
            self.joint_names = list(msg.joint_names)
            self.m_state.joint_names = list(msg.joint_names)
        self._step(msg.header.stamp, t_ns, Omega, I, Ls, None, msg.positions, msg.velocities)

    # the hot path ------------------------------------------------------------------------------
    def _step(
        self,
        stamp: Time,
        t_ns: int,
        Omega: np.ndarray,
        I: np.ndarray,
        Ls: np.ndarray,
        terms: GaugeTerms | None,
        q: ArrayLike,
        qdot: ArrayLike | None,
    ) -> None:
        if self.mapper is not None and self.mapper.last_ignored:
            report_ignored(self.diag, self.mapper)
        try:  # the imu latch / fusion or the plain integrator (estimation.imu_stream)
            outcome = self.imu.joint(t_ns, Omega, I)
        except Exception as exc:
            self.diag.bad(error_kind(exc), one_line(exc))
            return
        if outcome == SKIP:
            return  # waiting for the imu sample that sets L (latch)
        self.guard.accept(t_ns)
        if outcome == HOLD:
            return  # the filter has the sample; nothing to publish before L is known
        if not self.is_active:  # managed, inactive: integrated and counted, no output
            self.diag.sample(t_ns)
            return
        fu = self.imu.fusion
        if fu is not None:
            w, x, y, z = fu.quaternion.tolist()
            om = fu.omega.tolist()
        else:
            w, x, y, z = self.integrator.quaternion.tolist()
            om = self.integrator.omega.tolist()
        m = self.m_att
        m.header.stamp = stamp if (stamp.sec or stamp.nanosec) else ns_to_stamp(t_ns)
        # the 1 kHz path writes the wxyz -> message fields inline here, in _step and in
        # _publish_state (deliberately not convert.wxyz_to_quat_msg: one call per field set)
        qm = m.quaternion
        qm.x, qm.y, qm.z, qm.w = x, y, z, w
        self.pub_att.publish(m)
        self.diag.sample(t_ns)
        if self.tf.due(t_ns):
            self._publish_tf(m.header.stamp, terms, q)
        if self.diag.good % 200 == 1:
            self.diag.set('inertia_condition', condition_number(I))
            self.diag.set('attitude_wxyz', ' '.join(f'{c:.6f}' for c in (w, x, y, z)))
            if fu is not None:
                self._fusion_diag(fu)
        if self.aux_dt_ns:
            last = self._last_aux_ns
            if last is not None and 0 <= t_ns - last < self.aux_dt_ns:
                return
            self._last_aux_ns = t_ns
        stamp = m.header.stamp
        Ox, Oy, Oz = (float(v) for v in Omega)
        m = self.m_om
        m.header.stamp = stamp
        v = m.vector
        v.x, v.y, v.z = Ox, Oy, Oz
        self.pub_om.publish(m)
        m = self.m_odom
        m.header.stamp = stamp
        qo = m.pose.pose.orientation
        qo.x, qo.y, qo.z, qo.w = x, y, z, w
        a = m.twist.twist.angular
        a.x, a.y, a.z = om
        if fu is not None:  # the filter's covariance (rotation: world axes; rate: body axes)
            pose, twist = fu.odometry_covariance(_POS_VAR)
            m.pose.covariance = pose.ravel().tolist()
            m.twist.covariance = twist.ravel().tolist()
        self.pub_odom.publish(m)
        if self.publish_state and self.pub_state is not None:
            self._publish_state(stamp, Omega, om, (w, x, y, z), I, Ls, terms, q, qdot)

    def _publish_tf(self, stamp: Time, terms: GaugeTerms | None, q: ArrayLike) -> None:
        """Publish world -> root link: the estimated attitude, CoM at the origin (eq. (1))."""
        R = self.attitude
        if terms is None:
            Rw, pw = world_to_root(R, self._shape_com)
        elif self.tree is None:
            Rw, pw = world_to_root(R, terms.com)
        else:
            Rw, pw = world_to_root(R, terms.com, *self.tree.root_in_reference(q))
        self.tf.publish(stamp, Rw, pw)

    def _publish_state(
        self,
        stamp: Time,
        Omega: np.ndarray,
        om: list[float],
        quat: tuple[float, float, float, float],
        I: np.ndarray,
        Ls: np.ndarray,
        terms: GaugeTerms | None,
        q: ArrayLike,
        qdot: ArrayLike | None,
    ) -> None:
        s = self.m_state
        s.header.stamp = stamp
        o = s.omega_gauge
        o.x, o.y, o.z = (float(v) for v in Omega)
        a = s.angular_velocity
        a.x, a.y, a.z = om
        at = s.attitude
        at.w, at.x, at.y, at.z = quat
        Lm = s.angular_momentum
        fu = self.fusion
        if fu is not None:
            Lm.x, Lm.y, Lm.z = fu.angular_momentum.tolist()
            s.gyro_bias = fu.bias.tolist()
            s.angular_momentum_covariance = fu.angular_momentum_covariance.ravel().tolist()
        else:
            Lm.x, Lm.y, Lm.z = self._L_list
        # eq. (36): (M^S + L^S).(M^S + L^S) with M^S = I^S omega (= |L|^2 without torque);
        # 3-vectors as Python floats (numpy costs more than the arithmetic at this size)
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = I.tolist()
        w0, w1, w2 = om
        l0, l1, l2 = (float(v) for v in Ls)
        m0 = i00 * w0 + i01 * w1 + i02 * w2
        m1 = i10 * w0 + i11 * w1 + i12 * w2
        m2 = i20 * w0 + i21 * w1 + i22 * w2
        j0, j1, j2 = m0 + l0, m1 + l1, m2 + l2
        s.conserved_quantity = j0 * j0 + j1 * j1 + j2 * j2
        s.kinetic_rotational = 0.5 * (w0 * m0 + w1 * m1 + w2 * m2)  # eq. (37): 1/2 omega.I^S omega
        s.kinetic_cross = w0 * l0 + w1 * l1 + w2 * l2  # omega . L^S
        now = time.monotonic()
        if (
            self.monitor_rate > 0
            and terms is not None
            and self.models is not None
            and now - self._last_monitor >= 1.0 / self.monitor_rate
        ):
            self._last_monitor = now
            try:
                model = self.models.model
                assert model is not None  # terms come from it
                self._kin_shape = float(model.bodies(q, qdot).shape_kinetic_energy())
            except Exception as exc:
                self._kin_shape = math.nan
                self.diag.set('monitor_error', one_line(exc))
        s.kinetic_shape = self._kin_shape
        s.kinetic_energy = s.kinetic_rotational + s.kinetic_cross + self._kin_shape
        if self.diag.good % 50 == 1:
            s.inertia_condition = condition_number(I)
        if terms is not None:
            s.connection = terms.connection.ravel().tolist()
        if self.pub_state is not None:  # checked by the caller
            self.pub_state.publish(s)

    # services ----------------------------------------------------------------------------------
    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        self._reset_state()
        response.success = True
        response.message = 'attitude reset to identity; angular momentum ' + (
            'estimated again from the imu'
            if self.imu_mode == 'fuse'
            else 're-latched from the next imu sample'
            if self.use_imu
            else f'kept at {self.integrator.angular_momentum.tolist()}'
        )
        self.get_logger().info(response.message)
        return response

    def _on_set_L(
        self, request: SetAngularMomentum.Request, response: SetAngularMomentum.Response
    ) -> Any:
        L = vector3_to_array(request.angular_momentum)
        if not np.isfinite(L).all():
            response.success, response.message = False, 'angular_momentum must be finite'
            return response
        if request.body_frame:
            L = self.attitude @ L
        try:  # fuse: L from now, attitude and bias kept; the gyro still corrects L
            self.imu.set_angular_momentum(L)  # an explicit L wins over the imu latch
        except Exception as exc:
            response.success, response.message = False, one_line(exc)
            return response
        response.success = True
        response.message = f'angular momentum L = {L.tolist()} (inertial frame)'
        self.get_logger().info(response.message)
        return response

    def _fusion_diag(self, fu: GyroFusion) -> None:
        """The filter's state and counts on /diagnostics."""
        d = self.diag
        d.set('imu_mode', 'fuse')
        d.set('imu_latched', fu.initialized)  # L known from the imu (as with latch)
        d.set('imu_updates', fu.updates)
        d.set('imu_rejected', fu.rejected)
        d.set('imu_late', fu.late)
        d.set('imu_reordered', self.imu.reordered)  # fused in stamp order after later joints
        d.set('imu_skipped', self._imu_skipped)
        d.set('angular_momentum', ' '.join(f'{v:.6g}' for v in fu.angular_momentum))
        d.set('gyro_bias', ' '.join(f'{v:.3g}' for v in fu.bias))
        d.set('imu_model_error', fu.model_error)  # the gyro refused the URDF's prediction
        sd = np.sqrt(np.clip(np.diag(fu.covariance), 0.0, None))
        d.set('attitude_std_deg', ' '.join(f'{v:.3g}' for v in np.degrees(sd[0:3])))

    def _update_L_diag(self) -> None:
        if self.fusion is not None:
            self._fusion_diag(self.fusion)
            self._L_list = self.fusion.angular_momentum.tolist()
            return
        L = self.integrator.angular_momentum
        self._L_list = [float(v) for v in L]
        self.diag.set('angular_momentum', ' '.join(f'{v:.6g}' for v in L))
        self.diag.set('imu_latched', self.imu_latched)


def main(args: list[str] | None = None) -> int:
    """``gauge`` executable: spin a GaugeNode until Ctrl-C / SIGTERM."""
    return spin_node_main(GaugeNode, args, 'gauge')


if __name__ == '__main__':
    raise SystemExit(main())
