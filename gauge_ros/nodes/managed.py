"""Managed (lifecycle) nodes: the transition plumbing shared by the gauge_ros nodes.

A :class:`ManagedNode` is an rclpy lifecycle node (``rclpy.lifecycle.LifecycleNode``) with the
standard services ``<node>/get_state``, ``<node>/change_state``,
``<node>/get_available_states``, ``<node>/get_available_transitions`` and
``<node>/get_transition_graph`` (what ``ros2 lifecycle`` and nav2's lifecycle manager call).
A node fills four hooks, each run by its transition and raising on failure:

* :meth:`~ManagedNode.configure` (unconfigured -> inactive): the inputs, the services and the
  robot model (built and warmed up now when a parameter gives it, else when
  ``robot_description`` arrives);
* :meth:`~ManagedNode.activate` (inactive -> active): what the outputs need beyond being
  enabled (every publisher made by :func:`output_publisher` is a LifecyclePublisher, enabled
  here and disabled by deactivate);
* :meth:`~ManagedNode.deactivate` (active -> inactive): the outputs stop;
* :meth:`~ManagedNode.cleanup` (inactive -> unconfigured): the inputs, services and model are
  released, and with them the estimate.

Inactive means *no output*: the inputs are still consumed, so a node's state (the gauge
node's attitude integral) stays that of the robot and output resumes from the true current
value on activate.  Parameters and ``/diagnostics`` (which report ``lifecycle_state``) work in
every state.  A hook that raises fails its transition (``FAILURE``: the node stays where it
was, the reason logged in one line), never the process.

``autostart`` (read-only parameter, default true): the node configures and activates itself
at the end of its construction, as a node did before it was managed, and as
``launch_ros.actions.LifecycleNode(autostart=True)`` or nav2's lifecycle manager with
``autostart: true`` bring a managed node up.  ``autostart: false`` (launcher option
``--no-autostart``) leaves it unconfigured for ``ros2 lifecycle set`` or a lifecycle manager.
Every way of starting a node (``ros2 run``, the composed and per-process launchers, the
``ros2 launch`` files) reads the same parameter, so they all behave alike.

A node adopts this in a few lines: derive from :class:`ManagedNode`, call
:meth:`~ManagedNode.start_lifecycle` last in ``__init__``, move the creation of its inputs into
``configure`` (their destruction into ``cleanup``) and make its outputs with
:func:`output_publisher`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from lifecycle_msgs.msg import State
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.publisher import Publisher

from gauge_ros.estimation.cleaning import one_line
from gauge_ros.io.qos import create_quiet_publisher
from gauge_ros.nodes.params import declare

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE

_ACTIVE = LifecycleState('active', State.PRIMARY_STATE_ACTIVE)
_DONE = {
    'configure': 'configured',
    'activate': 'activated',
    'deactivate': 'deactivated',
    'cleanup': 'cleaned up',
}


class ManagedNode(LifecycleNode):
    """A gauge_ros lifecycle node: the rclpy transition callbacks around four hooks.

    Subclasses override :meth:`configure`, :meth:`activate`, :meth:`deactivate` and
    :meth:`cleanup` (not rclpy's ``on_*`` callbacks, which this class implements) and call
    :meth:`start_lifecycle` at the end of their ``__init__``.  ``is_configured`` (inactive or
    active) and ``is_active`` are plain attributes, cheap on a 1 kHz path.
    """

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        """Create the node (unconfigured) and declare ``autostart``.

        Args:
            node_name: the node's default name.
            **kwargs: rclpy ``Node`` keyword arguments (context, cli_args, namespace,
                parameter_overrides, start_parameter_services, ...).
        """
        super().__init__(node_name, **kwargs)
        self.is_configured = False
        self.is_active = False
        #: the one-line reason of the latest failed transition ('' = none)
        self.lifecycle_error = ''
        self._lifecycle_exc: BaseException | None = None
        self._autostarting = False
        self.autostart = bool(
            declare(
                self,
                'autostart',
                True,
                'configure and activate when the node starts (false: stay unconfigured for '
                'ros2 lifecycle set / a lifecycle manager)',
                read_only=True,
            )
        )

    # the hooks -----------------------------------------------------------------------------
    def configure(self) -> None:
        """Unconfigured -> inactive: inputs, services, model (raise to refuse)."""

    def activate(self) -> None:
        """Inactive -> active, after the lifecycle publishers are enabled (raise to refuse)."""

    def deactivate(self) -> None:
        """Active -> inactive, before the lifecycle publishers are disabled (raise to refuse)."""

    def cleanup(self) -> None:
        """Inactive -> unconfigured: release what :meth:`configure` made (raise to refuse)."""

    # start ---------------------------------------------------------------------------------
    def start_lifecycle(self) -> None:
        """The end of construction: configure and activate with ``autostart`` (the error of a
        failed transition is raised, as a node's construction error was), else stay
        unconfigured and say how to bring the node up."""
        if not self.autostart:
            self._report('unconfigured')
            name = self.get_fully_qualified_name()
            self.get_logger().info(
                f'autostart false: {name} is unconfigured; bring it up with '
                f'"ros2 lifecycle set {name} configure" then "... activate"'
            )
            return
        self._autostarting = True
        try:
            for trigger in (self.trigger_configure, self.trigger_activate):
                if trigger() != SUCCESS:
                    exc, self._lifecycle_exc = self._lifecycle_exc, None
                    if exc is not None:
                        raise exc
                    raise RuntimeError(f'{self.get_name()}: {self.lifecycle_error}')
        finally:
            self._autostarting = False

    @property
    def lifecycle_state(self) -> str:
        """The current state's label (``unconfigured``, ``inactive``, ``active``, ...)."""
        return str(self._state_machine.current_state[1])  # rclpy 7 (jazzy) and 9 (kilted)

    # rclpy's transition callbacks ------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Unconfigured -> inactive: :meth:`configure`; on failure what it made is cleaned up."""

        def run() -> None:
            try:
                self.configure()
            except BaseException:
                self._quietly(self.cleanup)
                raise
            self.is_configured = True

        return self._transition('configure', run, 'inactive', state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Inactive -> active: the lifecycle publishers on, then :meth:`activate`."""

        def run() -> None:
            super(ManagedNode, self).on_activate(state)
            self.is_active = True
            try:
                self.activate()
            except BaseException:
                self.is_active = False
                super(ManagedNode, self).on_deactivate(state)
                raise

        return self._transition('activate', run, 'active', state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Active -> inactive: :meth:`deactivate`, then the lifecycle publishers off."""

        def run() -> None:
            self.deactivate()
            self.is_active = False
            super(ManagedNode, self).on_deactivate(state)

        return self._transition('deactivate', run, 'inactive', state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Inactive -> unconfigured: :meth:`cleanup`."""

        def run() -> None:
            self.cleanup()
            self.is_configured = False

        return self._transition('cleanup', run, 'unconfigured', state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Any primary state -> finalized: deactivate and clean up as far as needed (errors
        are logged, the shutdown always completes)."""
        if self.is_active:
            self._quietly(self.deactivate)
            self.is_active = False
            super().on_deactivate(state)
        if self.is_configured:
            self._quietly(self.cleanup)
            self.is_configured = False
        self._report('finalized')
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A callback raised past :meth:`_transition` (it should not): clean up, unconfigured."""
        self.is_active = False
        super().on_deactivate(state)
        if self.is_configured:
            self._quietly(self.cleanup)
            self.is_configured = False
        self._report('unconfigured')
        return SUCCESS

    # plumbing --------------------------------------------------------------------------------
    def _transition(
        self, name: str, run: Callable[[], None], goal: str, state: LifecycleState
    ) -> TransitionCallbackReturn:
        try:
            run()
        except Exception as exc:
            self._lifecycle_exc = exc
            self.lifecycle_error = f'{name} failed: {one_line(exc)}'
            self.get_logger().error(f'lifecycle: {self.lifecycle_error}; still {state.label}')
            self._report(state.label)
            return FAILURE
        self.lifecycle_error = ''
        self._lifecycle_exc = None
        self._report(goal)
        if not self._autostarting:  # autostart is quiet, as the node started before
            self.get_logger().info(f'lifecycle: {_DONE[name]}, now {goal}')
        return SUCCESS

    def _quietly(self, hook: Callable[[], None]) -> None:
        try:
            hook()
        except Exception as exc:
            self.get_logger().error(f'lifecycle: {one_line(exc)}')

    def _report(self, label: str) -> None:
        """``lifecycle_state`` on /diagnostics (nodes with a ``diag``)."""
        diag = getattr(self, 'diag', None)
        if diag is not None:
            diag.set('lifecycle_state', label)
            if self.lifecycle_error:
                diag.set('lifecycle_error', self.lifecycle_error)


def output_publisher(node: Node, msg_type: Any, topic: str, qos: Any) -> Publisher:
    """An output of ``node``: on a :class:`ManagedNode` a LifecyclePublisher (publishes only
    while the node is active; enabled at once when made while it is), else a plain publisher;
    both without rclpy's default QoS-event handlers
    (:func:`gauge_ros.io.qos.create_quiet_publisher`).

    Args:
        node: the node that publishes.
        msg_type: the message class.
        topic: the topic name (relative names resolve in the node's namespace).
        qos: a QoSProfile or a depth.

    Returns:
        The publisher.
    """
    if not isinstance(node, ManagedNode):
        return create_quiet_publisher(node, msg_type, topic, qos)
    pub = node.create_lifecycle_publisher(
        msg_type,
        topic,
        qos,
        event_callbacks=PublisherEventCallbacks(use_default_callbacks=False),
    )
    if node.is_active:
        pub.on_activate(_ACTIVE)
    return pub
