"""TF of a free-floating robot: robot_state_publisher's transforms from our own kinematics.

Pure (numpy + Pinocchio); the message side (:class:`TFMessages`) imports ROS when used.

* :class:`LinkTree` -- for every URDF joint, the transform parent link -> child link from
  Pinocchio forward kinematics on ``FreeFloatingModel.pin_model`` (base at the identity):
  constant for fixed joints (and joints held by ``fixed_joints``: ``/tf_static``), a function
  of q for movable ones (``/tf``), as robot_state_publisher publishes them; and the root link's
  placement in the reference frame.
* :func:`world_to_root` -- the transform world -> root link from the attitude R of the
  reference frame and its CoM: paper eq. (1) ``x^j = R s^j + c`` with the total CoM c at the
  world origin, so the reference frame's origin sits at ``-R com_ref``.
* :func:`namespace_prefix` -- ``r1/`` for a node in the namespace ``/r1``: the default
  ``frame_prefix`` (and world frame ``r1/world``), so robots in their own namespaces keep
  their frames apart on the one global ``/tf``.

A transform is ``(parent, child, translation (3,), quaternion wxyz (4,))``: the child frame's
pose in the parent frame (TF's convention: ``p_parent = R p_child + t``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from numpy.typing import ArrayLike
from rclpy.node import Node
from tf2_msgs.msg import TFMessage

from gauge_ros.errors import ModelError
from gauge_ros.gauge import so3
from gauge_ros.io.qos import tf_qos, tf_static_qos
from gauge_ros.nodes.convert import fill_transform
from gauge_ros.nodes.managed import output_publisher
from gauge_ros.nodes.params import ParamSpec, declare_table

if TYPE_CHECKING:
    from gauge_ros.model import FreeFloatingModel


class Transform(NamedTuple):
    """One parent -> child transform of the link tree."""

    parent: str
    child: str
    translation: np.ndarray  # (3,) child origin in the parent frame
    rotation: np.ndarray  # (4,) wxyz: child axes in the parent frame


def urdf_joint_tree(urdf_xml: str) -> list[tuple[str, str, str | None, str | None]]:
    """(joint, type, parent link, child link) of every joint of a URDF, in file order."""
    try:
        root = ET.fromstring(urdf_xml)
    except ET.ParseError as exc:
        raise ModelError(f'robot_description is not XML: {exc}') from None
    out = []
    for j in root.iter('joint'):
        parent, child = j.find('parent'), j.find('child')
        if parent is None or child is None:
            continue  # a transmission's <joint> or a malformed one: not a tree edge
        out.append((j.get('name', ''), j.get('type', ''), parent.get('link'), child.get('link')))
    return out


class LinkTree:
    """The URDF's joint tree of ``model`` (a :class:`gauge_ros.model.FreeFloatingModel`).

    ``fixed``: (joint, parent, child) of the fixed joints; ``movable``: the same for the
    movable ones, from the URDF's joint elements (a joint held by ``fixed_joints`` is fixed);
    the link placements from Pinocchio's BODY frames.  The root link has no parent here
    (world -> root is :func:`world_to_root`'s).
    """

    def __init__(self, model: FreeFloatingModel) -> None:
        import pinocchio as pin  # noqa: PLC0415 - pinocchio in the leaf path (link FK)

        self.pin = pin
        self.model = model
        pm = model.pin_model
        self.pm = pm
        self.data = pm.createData()
        self.root = model.root_link
        self.reference = model.reference_frame
        FT = pin.FrameType
        self.fixed: list[tuple[str, str, str]] = []
        self.movable: list[tuple[str, str, str]] = []
        self._fixed_ids: list[tuple[int, int]] = []
        self._movable_ids: list[tuple[int, int]] = []
        held = set(model.locked_joints)
        for name, kind, parent, child in urdf_joint_tree(model.urdf_xml):
            assert parent is not None and child is not None  # urdf_joint_tree skips them
            ids = (pm.getFrameId(parent, FT.BODY), pm.getFrameId(child, FT.BODY))
            if kind == 'fixed' or name in held:
                self.fixed.append((name, parent, child))
                self._fixed_ids.append(ids)
            else:
                self.movable.append((name, parent, child))
                self._movable_ids.append(ids)
        self._root_id = pm.getFrameId(self.root, FT.BODY)
        self._ref_id = pm.getFrameId(self.reference, FT.BODY)
        self._ref_is_root = self._ref_id == self._root_id
        self._static = self._relative(self._fixed_ids, model.neutral(), self.fixed)

    def _fk(self, q: ArrayLike) -> None:
        self.pin.framesForwardKinematics(self.pm, self.data, self.model.pin_configuration(q))

    def _relative(
        self, ids: list[tuple[int, int]], q: ArrayLike, edges: list[tuple[str, str, str]]
    ) -> list[Transform]:
        self._fk(q)
        return self._from_fk(ids, edges)

    def _from_fk(
        self, ids: list[tuple[int, int]], edges: list[tuple[str, str, str]]
    ) -> list[Transform]:
        oMf = self.data.oMf
        out = []
        for (pid, cid), (_j, parent, child) in zip(ids, edges):
            M = oMf[pid].actInv(oMf[cid])
            out.append(
                Transform(
                    parent,
                    child,
                    np.array(M.translation),
                    so3.quat_from_matrix(np.array(M.rotation)),
                )
            )
        return out

    def static_transforms(self) -> list[Transform]:
        """Fixed joints (``/tf_static``): parent -> child, independent of q."""
        return list(self._static)

    def moving_transforms(self, q: ArrayLike) -> list[Transform]:
        """Movable joints (``/tf``) at the joint positions q (model order), one FK."""
        self._fk(q)
        return self._from_fk(self._movable_ids, self.movable)

    def root_in_reference(self, q: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(R, p): the root link's pose in the reference frame at q (identity when the
        reference frame is the root link).  ``q=None``: from the last :meth:`moving_transforms`
        call's kinematics."""
        if self._ref_is_root:
            return np.eye(3), np.zeros(3)
        if q is not None:
            self._fk(q)
        oMf = self.data.oMf
        M = oMf[self._ref_id].actInv(oMf[self._root_id])
        return np.array(M.rotation), np.array(M.translation)


def world_to_root(
    R_ref: ArrayLike,
    com_ref: ArrayLike,
    R_ref_root: np.ndarray | None = None,
    p_ref_root: ArrayLike | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of the root link in the world, CoM at the origin (paper eq. (1) with c = 0).

    ``R_ref``: attitude of the reference frame (gauge estimate), ``com_ref``: total CoM in the
    reference frame (relative to its origin), ``(R_ref_root, p_ref_root)``: the root link's
    pose in the reference frame (None: the reference frame is the root link).
    """
    R_ref = np.asarray(R_ref, dtype=float)
    p_ref = -R_ref @ np.asarray(com_ref, dtype=float)
    if R_ref_root is None:
        return R_ref, p_ref
    return R_ref @ R_ref_root, p_ref + R_ref @ np.asarray(p_ref_root, dtype=float)


def namespace_prefix(node: Node) -> str:
    """The frame prefix of ``node``'s namespace: ``'r1/'`` for ``/r1``, ``'a/b/'`` for
    ``/a/b``, ``''`` in the root namespace (the default ``frame_prefix`` of our TF and the
    prefix of the default world frame, one TF tree per robot on the global ``/tf``)."""
    ns = node.get_namespace().strip('/')
    return f'{ns}/' if ns else ''


class TFMessages:
    """tf2_msgs/TFMessage built once and refilled (the nodes' side of :class:`LinkTree`).

    ``frame_prefix`` is put before every link name (robot_state_publisher's ``frame_prefix``);
    the world frame is not prefixed.
    """

    def __init__(self, edges: list[tuple[str, str]], frame_prefix: str = '') -> None:
        self.msg = TFMessage()
        self.msg.transforms = []
        for parent, child in edges:
            t = TransformStamped()
            t.header.frame_id = parent
            t.child_frame_id = child
            self.msg.transforms.append(t)
        self.set_prefix(frame_prefix, edges)

    def set_prefix(
        self, frame_prefix: str, edges: list[tuple[str, str]], world: str | None = None
    ) -> None:
        """Name the frames ``frame_prefix + link`` (the ``world`` frame keeps its name)."""
        for t, (parent, child) in zip(self.msg.transforms, edges):
            t.header.frame_id = parent if parent == world else frame_prefix + parent
            t.child_frame_id = frame_prefix + child

    def fill(self, stamp: Time, transforms: list[Transform]) -> TFMessage:
        """Stamp every transform and copy the numbers of ``transforms`` (same order)."""
        for t, tr in zip(self.msg.transforms, transforms):
            t.header.stamp = stamp
            fill_transform(t.transform, tr.translation, tr.rotation)
        return self.msg


def tf_params(what: str, default_prefix: str = '') -> tuple[ParamSpec, ...]:
    """``publish_tf`` (described by ``what``), ``tf_rate`` and ``frame_prefix`` (live;
    ``default_prefix`` is its default, which :class:`TFOutput` puts after the node's
    :func:`namespace_prefix`)."""
    return (
        ParamSpec('publish_tf', True, what, attr='enabled', on_change='_set_enabled'),
        ParamSpec(
            'tf_rate',
            50.0,
            'Hz of /tf (by stamp; 0 = every sample)',
            range=(0.0, 1e6),
            on_change='_set_rate',
        ),
        ParamSpec(
            'frame_prefix',
            default_prefix,
            'put before every link frame name (robot_state_publisher frame_prefix; default: '
            'the node namespace, r1/ in /r1)',
            attr='prefix',
            on_change='_set_prefix',
        ),
    )


class TFOutput:
    """``/tf`` (and ``/tf_static``) of a node with tf2_ros's QoS, rate-limited by stamp.

    Parameters (live): ``publish_tf`` (bool), ``tf_rate`` (Hz by stamp, 0 = every sample),
    ``frame_prefix`` (put before the link frame names; default: the node's
    :func:`namespace_prefix` then ``default_prefix``).  Subclasses fill the messages."""

    enabled: bool  # set from tf_params
    prefix: str

    def __init__(
        self, node: Node, what: str, default_prefix: str = '', static: bool = True
    ) -> None:
        self.node = node
        self.msgs: TFMessages | None = None
        self.last_ns: int | None = None
        self.dt_ns = 0
        prefix = namespace_prefix(node) + default_prefix
        p = declare_table(node, tf_params(what, prefix), target=self)
        self._set_rate(p['tf_rate'])
        # on a managed node lifecycle publishers: silent unless the node is active
        self.pub = output_publisher(node, TFMessage, '/tf', tf_qos())
        self.pub_static = (
            output_publisher(node, TFMessage, '/tf_static', tf_static_qos()) if static else None
        )

    def _set_enabled(self, value: bool) -> None:
        self.enabled = bool(value)
        if self.enabled:
            self.publish_static()

    def _set_rate(self, rate: float) -> None:
        self.dt_ns = int(1e9 / rate) if rate > 0 else 0
        self.last_ns = None

    def _set_prefix(self, prefix: str) -> None:
        self.prefix = str(prefix)
        self.rename()
        self.publish_static()

    def due(self, t_ns: int) -> bool:
        """True (and remembered) when a sample stamped ``t_ns`` is to be published."""
        if not self.enabled or self.msgs is None:
            return False
        last = self.last_ns
        if self.dt_ns and last is not None and 0 <= t_ns - last < self.dt_ns:
            return False
        self.last_ns = t_ns
        return True

    def rename(self) -> None:
        """The frame names changed (subclasses rename their messages)."""

    def publish_static(self) -> None:
        """Publish ``/tf_static`` (subclasses with fixed joints)."""


class LinkTF(TFOutput):
    """robot_state_publisher from our kinematics: ``/tf_static`` for the fixed joints, ``/tf``
    for the movable ones, and with ``world`` set also world -> root link on ``/tf``."""

    def __init__(self, node: Node, default_prefix: str = '', world: str | None = None) -> None:
        super().__init__(
            node,
            'publish the links\' TF (/tf_static: fixed joints, /tf: movable joints); false '
            'leaves them to an existing robot_state_publisher',
            default_prefix,
        )
        self.world = world
        self.tree: LinkTree | None = None
        self.static_msgs: TFMessages | None = None

    def _edges(self) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
        tree = self.tree
        assert tree is not None
        moving = [(p, c) for _, p, c in tree.movable]
        if self.world is not None:
            moving.insert(0, (self.world, tree.root))
        return moving, [(p, c) for _, p, c in tree.fixed]

    def set_model(self, model: FreeFloatingModel) -> None:
        """A new robot model: its link tree, messages and ``/tf_static``."""
        self.tree = LinkTree(model)
        moving, fixed = self._edges()
        self.msgs = TFMessages(moving, self.prefix)
        self.static_msgs = TFMessages(fixed, self.prefix)
        self.rename()
        self.last_ns = None
        self.publish_static()

    def set_world(self, world: str) -> None:
        """The parent frame of the root link (``world_frame``)."""
        self.world = world
        self.rename()

    def rename(self) -> None:
        """Apply ``frame_prefix`` and ``world`` to both messages."""
        if self.tree is None or self.msgs is None or self.static_msgs is None:
            return
        moving, fixed = self._edges()
        self.msgs.set_prefix(self.prefix, moving, world=self.world)
        self.static_msgs.set_prefix(self.prefix, fixed)

    def publish_static(self) -> None:
        """``/tf_static``: the fixed joints, stamped now."""
        if not self.enabled or self.static_msgs is None or self.tree is None:
            return
        if not self.static_msgs.msg.transforms or self.pub_static is None:
            return
        stamp = self.node.get_clock().now().to_msg()
        self.pub_static.publish(self.static_msgs.fill(stamp, self.tree.static_transforms()))

    def publish(
        self,
        stamp: Time,
        q: ArrayLike,
        world_pose: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """/tf at joint positions q; ``world_pose`` (R, p): the root link in the world."""
        assert self.tree is not None and self.msgs is not None
        transforms = self.tree.moving_transforms(q)
        if self.world is not None:
            assert world_pose is not None
            R, p = world_pose
            transforms.insert(0, Transform(self.world, self.tree.root, p, so3.quat_from_matrix(R)))
        self.pub.publish(self.msgs.fill(stamp, transforms))


class WorldTF(TFOutput):
    """world -> the robot's root link (or reference frame) on ``/tf``: the gauge estimate.

    With an anchor (:meth:`set_anchor`) also ``/tf_static``: a shared parent frame ->
    the robot's world frame, translated by an offset (one frame for several robots, each
    at its own place)."""

    def __init__(self, node: Node, world: str) -> None:
        super().__init__(
            node,
            'publish world -> root link on /tf (the estimated attitude, CoM at the origin)',
        )
        self.world = world
        self.child = ''
        self.tree: LinkTree | None = None
        self.anchor: tuple[str, np.ndarray] | None = None

    def set_frames(self, world: str, child: str) -> None:
        """Parent (``odom_frame``) and child (root link or reference frame) of the transform."""
        self.world, self.child = world, child
        if self.msgs is None:
            self.msgs = TFMessages([(world, child)])
        self.rename()
        self.publish_static()

    def set_anchor(self, parent: str, offset: ArrayLike | None) -> None:
        """``/tf_static`` ``parent`` -> the world frame at ``offset`` (m, in ``parent``'s
        axes); ``offset`` None: no such transform."""
        if offset is None or not parent or parent == self.world:
            self.anchor = None
            return
        self.anchor = (parent, np.asarray(offset, dtype=float).reshape(3))
        self.publish_static()

    def rename(self) -> None:
        """Apply ``frame_prefix`` to the child frame."""
        if self.msgs is not None:
            self.msgs.set_prefix(self.prefix, [(self.world, self.child)], world=self.world)

    def publish_static(self) -> None:
        """``/tf_static``: the anchor (shared parent -> world frame), stamped now."""
        anchor = getattr(self, 'anchor', None)  # None while the base class declares
        if not self.enabled or anchor is None or self.pub_static is None:
            return
        parent, offset = anchor
        t = TransformStamped()
        t.header.stamp = self.node.get_clock().now().to_msg()
        t.header.frame_id = parent
        t.child_frame_id = self.world
        fill_transform(t.transform, offset, np.array([1.0, 0.0, 0.0, 0.0]))
        self.pub_static.publish(TFMessage(transforms=[t]))

    def publish(self, stamp: Time, R: np.ndarray, p: np.ndarray) -> None:
        """``/tf``: world -> root with attitude ``R`` and position ``p``."""
        assert self.msgs is not None
        t = self.msgs.msg.transforms[0]
        t.header.stamp = stamp
        fill_transform(t.transform, p, so3.quat_from_matrix(R))
        self.pub.publish(self.msgs.msg)
