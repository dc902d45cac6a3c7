"""shape_estimator: joint_states -> shape_state (gauge_ros_interfaces/ShapeState).

The robot is a deformable body (paper Sec. 2): its shape is the set of body CoMs ``s^j`` in the
reference frame relative to the total CoM (paper eq. (1) ``x^j = R s^j + c``).  For every
sensor_msgs/JointState this node evaluates, with Pinocchio,

* the locked inertia ``I^S`` about the total CoM and the shape angular momentum ``L^S``
  (one centroidal map, ``FreeFloatingModel.gauge_terms``), so that the gauge potential is
  ``Omega = (I^S)^-1 L^S`` (paper: ``Omega = A(q) qdot``);
* the body masses and positions ``s^j`` (forward kinematics), unless ``publish_bodies`` is off,

and publishes them as ``shape_state``: only while someone subscribes (the message, with the
forward kinematics of every body, is most of the node's cost per sample; composed, nobody in the
process reads it).  The samples are checked, mapped and counted on ``/diagnostics`` either way.

Topics: sub ``joint_states`` (sensor_msgs/JointState), ``robot_description`` (std_msgs/String,
transient_local); pub ``shape_state``, ``/diagnostics``.
It is also the robot's robot_state_publisher (:class:`gauge_ros.nodes.tf.LinkTF`): ``/tf_static``
for the fixed joints, ``/tf`` for the movable ones at ``tf_rate`` while ``/tf`` has a subscriber
(``publish_tf`` off leaves them to an existing robot_state_publisher).

Joint names the URDF lacks are skipped with one warning per name (robot_state_publisher's
policy) and counted as ``ignored.unknown_joint`` on ``/diagnostics``; ``strict_joints`` refuses
such messages instead (``bad.unknown_joint``).  ``joint_states`` is a
:class:`gauge_ros.io.qos.SensorSubscription`: reliable, made best-effort when a best-effort
(SensorDataQoS, REP 2003) publisher appears, so both kinds of publisher are heard.

Parameters: ``reference_frame``, ``ignore_joints``, ``fixed_joints``, ``strict_joints``,
``robot_description``,
``urdf_path``, ``publish_bodies``, ``max_rate``, ``publish_tf``, ``tf_rate``, ``frame_prefix``,
``diagnostics_period``, ``expected_rate``, ``rate_tolerance``, ``max_stamp_lag``, ``max_gap``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Transform
from numpy.typing import ArrayLike
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from gauge_ros.estimation.cleaning import (
    BadSample,
    StampGuard,
    VelocityFallback,
    error_kind,
    one_line,
)
from gauge_ros.estimation.joints import JointStateMapper, unknown_joint_warning
from gauge_ros.estimation.stream import warm_up
from gauge_ros.gauge.monitor import condition_number
from gauge_ros.io.qos import SensorSubscription, sensor_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes.convert import (
    array_to_point,
    array_to_vector3,
    fill_transform,
    ns_to_stamp,
    stamp_to_ns,
)
from gauge_ros.nodes.diagnostics import Diagnostics
from gauge_ros.nodes.lifecycle import spin_node_main
from gauge_ros.nodes.managed import ManagedNode, output_publisher
from gauge_ros.nodes.model_source import RobotModelSource
from gauge_ros.nodes.params import ParamSpec, declare_shape_params, declare_table
from gauge_ros.nodes.tf import LinkTF
from gauge_ros_interfaces.msg import BodyState, ShapeState

if TYPE_CHECKING:
    from gauge_ros.model.robot import GaugeTerms


class BodyPositions:
    """Body CoMs ``s^j`` in the reference frame relative to the total CoM (paper eq. (1)).

    Pinocchio forward kinematics with the base at the identity; about 80 us for a 30-body robot.
    """

    def __init__(self, model: FreeFloatingModel) -> None:
        import pinocchio as pin  # noqa: PLC0415 - pinocchio in the leaf path (publish_bodies)

        self.pin = pin
        self.model = model
        pm = model.pin_model
        self.pm = pm
        self.data = pm.createData()
        self.joints = [j for j in range(1, pm.njoints) if pm.inertias[j].mass > 0.0]
        self.levers = [np.array(pm.inertias[j].lever) for j in self.joints]
        self.masses = np.array([pm.inertias[j].mass for j in self.joints])
        self.names = list(model.body_names)
        if len(self.names) != len(self.joints):  # defensive: name by joint
            self.names = [pm.names[j] for j in self.joints]
        self.ref_fid = pm.getFrameId(model.reference_frame, pin.FrameType.BODY)

    def __call__(self, q: ArrayLike) -> np.ndarray:
        """The body CoMs s^j (n_bodies, 3) at joint positions q."""
        pin, pm, d = self.pin, self.pm, self.data
        pin.forwardKinematics(pm, d, self.model.pin_configuration(q))
        ref = pin.updateFramePlacement(pm, d, self.ref_fid)
        oMi = d.oMi
        X = np.array([oMi[j].act(lv) for j, lv in zip(self.joints, self.levers)])
        S = (X - ref.translation) @ ref.rotation  # reference-frame coordinates
        return S - self.masses @ S / self.masses.sum()  # relative to the total CoM


#: ``strict_joints`` (read-only): refuse joint_states naming joints the URDF lacks
#: (``bad.unknown_joint``) instead of skipping those names
STRICT_JOINTS = ParamSpec(
    'strict_joints',
    False,
    'refuse joint_states with joints not in the robot model (default: skip those names, '
    'warn once per name)',
    read_only=True,
    attr='strict_joints',
)

#: the shape estimator's own parameters (``ignore_joints`` / ``fixed_joints`` follow them)
PARAMS = (
    ParamSpec(
        'publish_bodies',
        True,
        'fill ShapeState.bodies (forward kinematics per sample)',
        attr='publish_bodies',
        on_change='_set_publish_bodies',
    ),
    ParamSpec(
        'max_rate',
        0.0,
        'most shape_state messages per second (by stamp); 0 = one per joint_states',
        range=(0.0, 1e6),
        on_change='_set_max_rate',
    ),
)


def make_mapper(
    node: Node,
    model: FreeFloatingModel,
    strict: bool,
    previous: JointStateMapper | None = None,
) -> JointStateMapper:
    """The node's :class:`JointStateMapper`: unknown names warned once each on the node's log;
    the count of samples with ignored names carries over from ``previous`` (a model rebuild).
    The names skipped are the model's ``ignore_joints`` (built with the node's
    ``ignore_joints`` / ``fixed_joints``)."""
    log = node.get_logger()

    def warn(name: str) -> None:
        log.warning(unknown_joint_warning(name))

    mapper = JointStateMapper(model, strict=strict, on_unknown=warn)
    if previous is not None:
        mapper.ignored = previous.ignored
        mapper.unknown_names = set(previous.unknown_names)
    return mapper


def report_ignored(diag: Diagnostics, mapper: JointStateMapper) -> None:
    """``ignored.unknown_joint`` on /diagnostics: samples used with unknown names skipped."""
    diag.set('ignored.unknown_joint', mapper.ignored)
    diag.set('ignored_joints', ' '.join(sorted(mapper.unknown_names)))


class ShapeEstimatorNode(ManagedNode):
    """joint_states -> shape_state; see the module docstring."""

    publish_bodies: bool  # set from PARAMS
    strict_joints: bool  # set from STRICT_JOINTS

    def __init__(self, **node_kwargs: Any) -> None:
        node_kwargs.setdefault('node_name', 'shape_estimator')
        super().__init__(**node_kwargs)
        self.diag = Diagnostics(self, input_topic='joint_states')
        self.models: RobotModelSource | None = None
        self.min_dt_ns = 0
        p = declare_table(self, PARAMS)
        self._set_max_rate(p['max_rate'])
        self._last_pub_ns: int | None = None
        model_kwargs = declare_shape_params(self)
        declare_table(self, (STRICT_JOINTS,))
        self.mapper: JointStateMapper | None = None
        self.bodies: BodyPositions | None = None
        self.guard = StampGuard(self._clock_ns)
        self.velocity = VelocityFallback()
        self.msg: ShapeState | None = None
        self.tf = LinkTF(self)
        self.pub = output_publisher(self, ShapeState, 'shape_state', sensor_qos())
        self.models = RobotModelSource(
            self, self._on_model, self.diag, model_kwargs=model_kwargs, start=False
        )
        self.sub: SensorSubscription | None = None
        self.start_lifecycle()  # autostart: configure + activate (gauge_ros.nodes.managed)

    # lifecycle (gauge_ros.nodes.managed) -------------------------------------------------------
    def configure(self) -> None:
        """The robot model (built and warmed now from a parameter, else when robot_description
        arrives) and the joint_states input."""
        assert self.models is not None  # made in __init__
        self.models.start()
        self.sub = SensorSubscription(self, JointState, 'joint_states', self._on_joint_states)

    def activate(self) -> None:
        """/tf_static again (a model built while inactive published nothing)."""
        self.tf.publish_static()

    def cleanup(self) -> None:
        """The input and the model released."""
        if self.sub is not None:
            self.sub.destroy()
            self.sub = None
        if self.models is not None:
            self.models.stop()
        self.mapper = self.bodies = self.msg = None
        self.guard.reset()
        self.velocity = VelocityFallback()

    def _set_max_rate(self, rate: float) -> None:
        self.min_dt_ns = int(1e9 / rate) if rate > 0 else 0

    def _set_publish_bodies(self, value: bool) -> None:
        self.publish_bodies = bool(value)
        if self.models is not None and self.models.model is not None:
            self._on_model(self.models.model)

    def _clock_ns(self) -> int:
        """The node clock: the stamp of a joint sample that has none."""
        return self.get_clock().now().nanoseconds

    # model -------------------------------------------------------------------------------------
    def _on_model(self, model: FreeFloatingModel) -> None:
        self.mapper = make_mapper(self, model, self.strict_joints, self.mapper)
        self.bodies = BodyPositions(model) if self.publish_bodies else None
        self.guard.reset()
        self.velocity = VelocityFallback()
        msg = ShapeState()
        msg.header.frame_id = model.reference_frame
        msg.joint_names = list(model.joint_names)
        msg.total_mass = float(model.total_mass)
        if self.bodies is not None:
            msg.bodies = [
                BodyState(name=n, mass=float(m))
                for n, m in zip(self.bodies.names, self.bodies.masses)
            ]
        self.msg = msg  # reused: only numbers change from sample to sample
        self.tf.set_model(model)
        self._warm_up(model)

    def _warm_up(self, model: FreeFloatingModel) -> None:
        """The per-sample path's one-time work now, not at the first joint sample (issue 22
        item 7): mapper plan, velocity fallback and centroidal map on throwaway state
        (:func:`gauge_ros.estimation.stream.warm_up`), the body positions and the links' TF
        (forward kinematics, into throwaway values), and the messages' conversion to C (each
        serialised once; nothing is published).  Nothing the node publishes changes."""
        s = warm_up(model)
        if s is None:
            return  # refused: the real samples are reported as they come
        try:
            condition_number(s.terms.locked_inertia)
            if self.bodies is not None:
                self.bodies(s.q).tolist()
            msgs = [self.msg]
            tree = self.tf.tree
            if tree is not None:
                for tr in tree.moving_transforms(s.q)[:1]:
                    fill_transform(Transform(), tr.translation, tr.rotation)
                if self.tf.msgs is not None:
                    msgs.append(self.tf.msgs.msg)
            for m in msgs:
                serialize_message(m)
            self.pub.get_subscription_count()  # the per-sample graph query
            self.tf.pub.get_subscription_count()
        except Exception:
            return  # a warm-up never stops a model: the samples report what is wrong

    # hot path ----------------------------------------------------------------------------------
    def _on_joint_states(self, js: JointState) -> None:
        model = None if self.models is None else self.models.model
        if model is None:
            self.diag.bad('no_robot_description', 'joint_states before any robot model: dropped')
            return
        try:
            stamp_ns = stamp_to_ns(js.header.stamp)
            t_ns = self.guard.check(stamp_ns)
            skip = (
                self.min_dt_ns
                and self._last_pub_ns is not None
                and 0 <= t_ns - self._last_pub_ns < self.min_dt_ns
            )
            # /tf only when someone listens: the links' FK and one quaternion per link cost
            # ~2 ms a message for a 30-link robot, a pause of the 1 kHz path at every tf tick
            tf_due = (
                self.is_active and self.tf.due(t_ns) and self.tf.pub.get_subscription_count() > 0
            )
            if skip and not tf_due:
                self.guard.accept(t_ns)  # rate limit: skip this sample (not a bad message)
                self.diag.sample(t_ns)
                return
            mapper = self.mapper
            assert mapper is not None  # made with the model
            q, qdot = mapper.map(js.name, js.position, js.velocity)
            if mapper.last_ignored:
                report_ignored(self.diag, mapper)
            if tf_due:
                self.tf.publish(js.header.stamp if t_ns == stamp_ns else ns_to_stamp(t_ns), q)
            if skip:
                self.guard.accept(t_ns)
                self.diag.sample(t_ns)
                return
            qdot = self.velocity(t_ns, q, qdot)
            if not self.is_active:  # managed, inactive: checked and counted, no output
                self.guard.accept(t_ns)
                self.diag.sample(t_ns)
                return
            terms = model.gauge_terms(q, qdot)
        except BadSample as exc:
            self.diag.bad(exc.kind, str(exc))
            return
        except Exception as exc:
            self.diag.bad(error_kind(exc), one_line(exc))
            return
        self.guard.accept(t_ns)
        self._last_pub_ns = t_ns
        if self.pub.get_subscription_count() > 0:
            self._publish(
                js.header.stamp if t_ns == stamp_ns else ns_to_stamp(t_ns), q, qdot, terms
            )
        self.diag.sample(t_ns)
        if self.diag.good % 100 == 1:
            self.diag.set('inertia_condition', condition_number(terms.locked_inertia))

    def _publish(self, stamp: Time, q: np.ndarray, qdot: np.ndarray, terms: GaugeTerms) -> None:
        """shape_state of one sample.  Only when someone subscribes (composed, nobody in the
        process reads it): the body positions (FK of every body) and the message's 30 nested
        bodies are most of this node's cost per sample, and an unheard message changes nothing."""
        msg = self.msg
        assert msg is not None  # made with the model
        msg.header.stamp = stamp
        msg.positions = q.tolist()
        msg.velocities = qdot.tolist()
        array_to_point(terms.com, msg.center_of_mass)
        msg.locked_inertia = np.asarray(terms.locked_inertia, dtype=float).ravel().tolist()
        array_to_vector3(terms.shape_momentum, msg.shape_angular_momentum)
        if self.bodies is not None:
            # inline, not convert.array_to_point: up to 30 bodies per sample on the 1 kHz path
            for b, s in zip(msg.bodies, self.bodies(q).tolist()):
                p = b.position
                p.x, p.y, p.z = s
        self.pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    """``shape_estimator`` executable: spin a ShapeEstimatorNode until Ctrl-C / SIGTERM."""
    return spin_node_main(ShapeEstimatorNode, args, 'shape_estimator')


if __name__ == '__main__':
    raise SystemExit(main())
