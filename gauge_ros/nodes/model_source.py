"""The robot model of a node: :class:`RobotModelSource`.

It turns a URDF (``robot_description`` topic, transient_local as robot_state_publisher serves
it, or the ``robot_description`` / ``urdf_path`` parameters) into a
:class:`gauge_ros.model.FreeFloatingModel` -- the deformable body of paper Sec. 2, whose shape
``s^j`` (eq. (1) ``x^j = R s^j + c``) the nodes evaluate -- and rebuilds it whenever the
description changes.  A broken description is counted and reported; the node keeps its
previous model.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from std_msgs.msg import String

from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.cleaning import one_line
from gauge_ros.io.qos import latched_qos
from gauge_ros.model import FreeFloatingModel
from gauge_ros.model.robots import resolve_robot
from gauge_ros.nodes.diagnostics import Diagnostics
from gauge_ros.nodes.params import ParamSpec, declare_table

#: the model parameters (declared on the node, applied by the model source)
PARAMS = (
    ParamSpec(
        'robot_description',
        '',
        'URDF text; overrides urdf_path and the robot_description topic',
        attr='_description',
        on_change='_set_description',
    ),
    ParamSpec(
        'urdf_path',
        '',
        'URDF file, bundled robot name or example-robot-data robot name',
        attr='_urdf_path',
        on_change='_set_urdf_path',
    ),
    ParamSpec(
        'reference_frame',
        '',
        "link whose attitude is tracked ('' = URDF root link)",
        attr='_reference_frame',
        on_change='_set_reference_frame',
    ),
)


class RobotModelSource:
    """The free-floating robot model of a node, from a parameter or the ``robot_description`` topic.

    Parameters (declared on ``node``):
      ``robot_description`` (URDF text), ``urdf_path`` (file path, bundled robot name or
      example-robot-data name, see :func:`gauge_ros.model.robots.resolve_robot`),
      ``reference_frame`` (link whose attitude R is tracked; '' = URDF root link).
    With neither parameter set it subscribes to ``robot_description`` (std_msgs/String,
    transient_local) and logs once that it waits.  Setting one of the three parameters at run
    time, or new model options (:meth:`set_model_kwargs`: ``ignore_joints`` /
    ``fixed_joints``), rebuilds the model.  ``on_model(model)`` is called on every (re)build;
    a description that cannot be built is counted (``bad_robot_description``) and reported, and
    the previous model stays in use.  ``start=False``: parameters only, until :meth:`start`
    (a managed node's configure; :meth:`stop` is its cleanup).
    """

    _description: str  # set from PARAMS
    _urdf_path: str
    _reference_frame: str

    def __init__(
        self,
        node: Node,
        on_model: Callable[[FreeFloatingModel], None],
        diagnostics: Diagnostics | None = None,
        topic: str = 'robot_description',
        model_kwargs: dict | None = None,
        start: bool = True,
    ) -> None:
        self.node = node
        self.model_kwargs = dict(model_kwargs or {})
        self.on_model = on_model
        self.diagnostics = diagnostics
        self.model: FreeFloatingModel | None = None
        self.source = ''
        self.builds = 0
        self._xml: str | None = None
        self._frame: str | None = None
        self._waiting_logged = False
        self._rebuild_timer: Timer | None = None
        self._topic_xml: str | None = None
        self._kwargs_changed = False
        self.topic = topic
        self.sub: Subscription | None = None
        declare_table(node, PARAMS, target=self)
        if start:
            self.start()

    def start(self) -> None:
        """Build the model from the parameters, else subscribe to ``robot_description`` and
        build it when it arrives (a managed node's configure)."""
        if self.sub is not None:
            return
        self.sub = self.node.create_subscription(String, self.topic, self._on_topic, latched_qos())
        if not self._from_params():
            self._wait_note()

    def stop(self) -> None:
        """Release the model and the subscription (a managed node's cleanup); the parameters
        are kept, and :meth:`start` builds again."""
        if self._rebuild_timer is not None:
            self._rebuild_timer.cancel()
            self.node.destroy_timer(self._rebuild_timer)
            self._rebuild_timer = None
        if self.sub is not None:
            self.node.destroy_subscription(self.sub)
            self.sub = None
        self.model = None
        self._xml = self._frame = self._topic_xml = None
        self._waiting_logged = False

    # sources ---------------------------------------------------------------------------------
    def _from_params(self) -> bool:
        if self._description:
            self._build(self._description, 'parameter robot_description')
            return True
        if self._urdf_path:
            try:
                path = Path(resolve_robot(self._urdf_path))
                xml = path.read_text()
            except Exception as exc:
                self._report_bad(f'urdf_path {self._urdf_path!r}: {one_line(exc)}')
                return True
            self._build(xml, f'urdf_path {path}')
            return True
        return False

    def _on_topic(self, msg: String) -> None:
        self._topic_xml = msg.data
        if self._description or self._urdf_path:
            return  # parameters take precedence
        self._build(msg.data, 'topic robot_description')

    def _changed(self, attr: str, value: Any) -> None:
        """A model parameter changed at run time: rebuild (after rclpy stored the value)."""
        setattr(self, attr, str(value or ''))
        self._schedule_rebuild()

    def _set_description(self, value: str) -> None:
        self._changed('_description', value)

    def _set_urdf_path(self, value: str) -> None:
        self._changed('_urdf_path', value)

    def _set_reference_frame(self, value: str) -> None:
        self._changed('_reference_frame', value)

    def set_model_kwargs(self, model_kwargs: dict) -> None:
        """New model options (``ignore_joints`` / ``fixed_joints`` changed): rebuild."""
        self.model_kwargs = dict(model_kwargs)
        self._kwargs_changed = True
        self._schedule_rebuild()

    def _schedule_rebuild(self) -> None:
        if self._rebuild_timer is None and self.sub is not None:  # started
            self._rebuild_timer = self.node.create_timer(0.0, self._rebuild_once)

    def _rebuild_once(self) -> None:
        timer, self._rebuild_timer = self._rebuild_timer, None
        if timer is not None:
            timer.cancel()
            self.node.destroy_timer(timer)
        if not self._from_params():
            if self._topic_xml is not None:
                self._build(self._topic_xml, 'topic robot_description')
            else:
                self._wait_note()

    # building --------------------------------------------------------------------------------
    def _wait_note(self) -> None:
        text = (
            "waiting for the robot model: topic 'robot_description' (transient_local) "
            "or parameter robot_description / urdf_path"
        )
        if self.diagnostics is not None:
            self.diagnostics.waiting = text
        if not self._waiting_logged:
            self._waiting_logged = True
            self.node.get_logger().info(text)

    def _report_bad(self, text: str) -> None:
        if self.diagnostics is not None:
            self.diagnostics.bad('bad_robot_description', text)
        else:
            self.node.get_logger().error(f'robot_description: {text}')
        if self.model is None:
            self._wait_note()
        else:
            self.node.get_logger().warning(f'keeping the previous robot model ({self.source})')

    def _build(self, xml: str, source: str) -> None:
        frame = self._reference_frame or None
        same = xml == self._xml and frame == self._frame and not self._kwargs_changed
        if same and self.model is not None:
            return  # same description again (transient_local re-delivery)
        self._kwargs_changed = False
        try:
            if not xml or not xml.strip():
                raise GaugeRosError('empty robot_description')
            model = FreeFloatingModel.from_urdf_string(
                xml, reference_frame=frame, **self.model_kwargs
            )
        except Exception as exc:
            self._xml, self._frame = xml, frame  # do not retry the same broken text
            self._report_bad(f'{source}: {one_line(exc)}')
            return
        self._xml, self._frame = xml, frame
        try:
            self.on_model(model)
        except Exception as exc:
            self._report_bad(f'{source}: {one_line(exc)}')
            return
        self.model = model
        self.source = source
        self.builds += 1
        if self.diagnostics is not None:
            self.diagnostics.waiting = None
            self.diagnostics.hardware_id = model.pin_model.name or model.root_link
            self.diagnostics.set(
                'model',
                f'{len(model.joint_names)} joints, {model.total_mass:.4g} kg, '
                f'reference frame {model.reference_frame} ({source})',
            )
            self.diagnostics.set('model_builds', self.builds)
        self.node.get_logger().info(
            f'robot model {"re" if self.builds > 1 else ""}built from {source}: '
            f'{len(model.joint_names)} movable joints, total mass {model.total_mass:.4g} kg, '
            f'reference frame {model.reference_frame}'
        )
