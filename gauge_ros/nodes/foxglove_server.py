"""The ``foxglove`` node: serve the run live over Foxglove's WebSocket protocol (foxglove-sdk).

What foxglove_bridge does on a ROS install, from wheels: every topic of the graph (polled every
``discovery_period``) is subscribed ``raw=True`` and its CDR bytes are forwarded, untouched, to
a foxglove-sdk channel of the same name with the ``ros2msg`` schema rosbag2 writes
(:func:`gauge_ros.io.msgdefs.message_definition`, the text our MCAP bags carry) and the ``cdr``
encoding.  The Foxglove app decodes them as it decodes a bag, so a layout works on both
(docs/foxglove.md says why not Foxglove's own schemas).  No message is ever deserialized here.

* QoS: as the logger's (rosbag2's rule): reliable if every publisher is, transient_local if
  every publisher is.  A topic without a publisher yet is tried again at the next poll.
* Latched topics (``/tf_static``, ``robot_description``: transient_local): the last distinct
  messages (:data:`LATCHED_KEEP`) are kept and sent again, oldest first, to each client that
  subscribes later (``ServerListener.on_subscribe``, logged to that client's sink only).
* Namespace: under ``/ns`` the topics of ``/ns`` are served without it (``/ns/gauge/omega`` as
  ``/gauge/omega``: the one layout fits every robot), global one-segment topics (``/tf``,
  ``/tf_static``, ``/diagnostics``, ``/clock``) as they are, other namespaces not at all.
* Log time: the node clock (sim time with ``use_sim_time``; then the server also advertises the
  ``time`` capability and broadcasts it, so the app's clock follows the simulation).

It runs in its own process beside the composed nodes by default (``gauge-ros launch ...
--foxglove [HOST:]PORT``; ``--compose foxglove`` keeps it in), so forwarding never takes the
estimator's executor or core.

Parameters (read-only): host (``127.0.0.1``), port (8765; 0 = any free port),
discovery_period (s, 0.5).
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import foxglove
from foxglove.websocket import Capability, ChannelView, Client, ServerListener
from rclpy.node import Node
from rclpy.subscription import Subscription

from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.cleaning import one_line
from gauge_ros.io import qos as qosmod
from gauge_ros.io.msgdefs import message_definition
from gauge_ros.io.serde import message_class
from gauge_ros.nodes.foxglove_address import DEFAULT_HOST, foxglove_url, warning
from gauge_ros.nodes.lifecycle import spin_node_main
from gauge_ros.nodes.params import ParamSpec, declare_table

#: the node's parameters, in declaration order
PARAMS = (
    ParamSpec('host', DEFAULT_HOST, 'address the WebSocket server binds', read_only=True),
    ParamSpec('port', 8765, 'TCP port (0 = any free port)', range=(0, 65535), read_only=True),
    ParamSpec(
        'discovery_period',
        0.5,
        'seconds between topic discovery polls',
        range=(0.05, 3600.0),
        read_only=True,
    ),
)
#: subscription depth: a burst is queued, not dropped (the sink drops for a slow client)
QUEUE_DEPTH = 100
#: distinct latched messages kept per topic, the newest last (/tf_static has a publisher per
#: frame prefix; rclpy's EventsExecutor gives no publisher id, so messages are told apart by
#: their bytes: one a publisher replaced is replayed too, before the newer one)
LATCHED_KEEP = 16
#: at most this often (ns of the node clock) the server broadcasts the time under sim time
TIME_PERIOD_NS = 20_000_000


def served_name(topic: str, namespace: str) -> str | None:
    """The channel name of ROS ``topic`` for a server in ``namespace`` (module docstring), or
    None for a topic it does not serve (another namespace, a hidden topic).

    Args:
        topic: the fully qualified ROS topic name.
        namespace: the server node's namespace (``/`` or ``/ns``).

    Returns:
        The channel name, or None.
    """
    if any(part.startswith('_') for part in topic.split('/')):
        return None
    ns = namespace.rstrip('/')
    if not ns:
        return topic
    if topic.startswith(ns + '/'):
        return topic[len(ns) :]
    return topic if topic.count('/') == 1 else None


@dataclass
class _Forward:
    """One served topic: its channel, subscription and (latched topics) the kept messages."""

    topic: str
    channel: foxglove.Channel
    latched: bool
    subscription: Subscription | None = None
    kept: dict[bytes, int] = field(default_factory=dict)  # latched message -> log time
    count: int = 0


class _Listener(ServerListener):
    """foxglove-sdk server callbacks: a late subscriber of a latched topic gets its messages."""

    def __init__(self, server_node: FoxgloveServerNode) -> None:
        self.server_node = server_node

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        """Send the kept latched messages of ``channel`` to ``client`` alone."""
        self.server_node.replay_latched(client.id, channel.id)


class FoxgloveServerNode(Node):
    """Forward every served topic's CDR bytes to a Foxglove WebSocket server."""

    def __init__(self, **node_kwargs: Any) -> None:
        node_kwargs.setdefault('node_name', 'foxglove')
        super().__init__(**node_kwargs)
        p = declare_table(self, PARAMS)
        self._lock = threading.Lock()
        self._by_topic: dict[str, _Forward] = {}  # ROS topic -> forward
        self._by_channel: dict[int, _Forward] = {}  # channel id -> forward
        self._served: set[str] = set()  # channel names taken
        self._skipped: set[str] = set()
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._last_time = -TIME_PERIOD_NS
        self._fox_context = foxglove.Context()
        host, port = str(p['host']), int(p['port'])
        try:
            self.server = foxglove.start_server(
                name=f'gauge_ros {self.get_fully_qualified_name()}',
                host=host,
                port=port,
                capabilities=[Capability.Time] if self._sim_time else [],
                server_listener=_Listener(self),
                supported_encodings=['cdr'],
                context=self._fox_context,
            )
        except Exception as exc:  # the SDK's bind error: one line
            raise GaugeRosError(
                f'cannot start the Foxglove server on {host}:{port}: {one_line(exc)}'
            ) from None
        self.url = foxglove_url(host, self.server.port)
        note = warning(host)
        if note:
            self.get_logger().warning(note)
        self.get_logger().info(
            f'Foxglove server on {self.url}: in the Foxglove app, Open connection > '
            f'Foxglove WebSocket > {self.url}'
        )
        self._discover()
        self.create_timer(float(p['discovery_period']), self._discover)

    # ------------------------------------------------------------------ discovery
    def _discover(self) -> None:
        try:
            topics = self.get_topic_names_and_types()
        except Exception:
            return
        ns = self.get_namespace()
        # the namespace's own topics first: they win a name over a global one
        ordered = sorted(topics, key=lambda nt: served_name(nt[0], ns) != nt[0])
        for name, types in ordered:
            if name in self._by_topic or name in self._skipped:
                continue
            channel_name = served_name(name, ns)
            if channel_name is None or channel_name in self._served:
                continue
            try:
                self._subscribe(name, channel_name, types)
            except GaugeRosError as exc:
                self._skip(name, str(exc))
            except Exception as exc:
                self._skip(name, one_line(exc))

    def _skip(self, name: str, why: str) -> None:
        self._skipped.add(name)
        self.get_logger().warning(f'not served: {name}: {why}')

    def _subscribe(self, name: str, channel_name: str, types: list[str]) -> None:
        if len(types) != 1:
            raise GaugeRosError(f'{len(types)} types on one topic ({", ".join(types)})')
        msgtype = types[0]
        infos = self.get_publishers_info_by_topic(name)
        if not infos:
            return  # its publishers' offer decides the QoS: try again at the next poll
        offers = [qosmod.from_rclpy(i.qos_profile) for i in infos]
        request = qosmod.recorder_request(offers, QUEUE_DEPTH)
        cls = message_class(msgtype)
        schema = foxglove.Schema(
            name=msgtype, encoding='ros2msg', data=message_definition(msgtype).encode()
        )
        channel = foxglove.Channel(
            channel_name, schema=schema, message_encoding='cdr', context=self._fox_context
        )
        fwd = _Forward(channel_name, channel, offers[0]['durability'] == 'transient_local')
        with self._lock:
            self._by_topic[name] = fwd
            self._by_channel[channel.id()] = fwd
            self._served.add(channel_name)

        def on_message(data: bytes, _fwd: _Forward = fwd) -> None:
            self._forward(_fwd, data)

        fwd.subscription = self.create_subscription(
            cls,
            name,
            on_message,
            request,
            raw=True,
        )
        self.get_logger().info(
            f'serving {name} as {channel_name} [{msgtype}]' + (' (latched)' if fwd.latched else '')
        )

    # ------------------------------------------------------------------ forwarding
    def _now(self) -> int:
        if self._sim_time:
            return int(self.get_clock().now().nanoseconds)
        return time.time_ns()

    def _forward(self, fwd: _Forward, data: bytes) -> None:
        now = self._now()
        fwd.count += 1
        data = bytes(data)
        if fwd.latched:
            with self._lock:
                fwd.kept.pop(data, None)  # a repeated message moves to the end
                fwd.kept[data] = now
                while len(fwd.kept) > LATCHED_KEEP:
                    fwd.kept.pop(next(iter(fwd.kept)))
        fwd.channel.log(data, log_time=now)
        if self._sim_time and now - self._last_time >= TIME_PERIOD_NS:
            self._last_time = now
            self.server.broadcast_time(now)

    def replay_latched(self, sink_id: int, channel_id: int) -> None:
        """Log the kept messages of a latched channel to one client (its sink id) only.

        Args:
            sink_id: the subscribing client's id (its sink in foxglove-sdk).
            channel_id: the channel it subscribed to.
        """
        with self._lock:
            fwd = self._by_channel.get(channel_id)
            kept = list(fwd.kept.items()) if fwd is not None and fwd.latched else []
        if fwd is None:
            return
        for data, t in kept:
            fwd.channel.log(data, log_time=t, sink_id=sink_id)

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages forwarded per channel name."""
        with self._lock:
            return {f.topic: f.count for f in self._by_topic.values()}

    def destroy_node(self) -> None:
        """Stop the WebSocket server (clients see it close), then destroy the node."""
        try:
            self.server.stop()
        except Exception:
            pass
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``python -m gauge_ros.nodes.foxglove_server``: serve until Ctrl-C / SIGTERM."""
    return spin_node_main(FoxgloveServerNode, args, name='foxglove')


if __name__ == '__main__':
    sys.exit(main())
