"""The ``logger`` node: record topics into a rosbag2 MCAP bag, like ``ros2 bag record -s mcap``.

Subscriptions are ``raw=True``: the CDR bytes are stored as received, never turned into Python
objects.  A periodic graph poll (``discovery_period``) picks up topics that appear later; each
topic is subscribed with the QoS adapted to what its publishers offer (rosbag2's rule: reliable
if every publisher is reliable, transient_local if every publisher is, so a latched
``robot_description`` is received), with a deep queue so a burst is buffered, not dropped.
The offered profiles go to the bag (channel metadata and metadata.yaml).  The bag is closed
properly -- MCAP summary and ``metadata.yaml`` -- when the node is destroyed, on SIGINT and on
SIGTERM; while it runs, chunks are flushed every ~0.5 s so a SIGKILL loses at most that much.
rosbag2's recorder services -- ``~/pause``, ``~/resume``, ``~/is_paused``, ``~/split_bagfile``
-- and its ``events/write_split`` topic come from :mod:`gauge_ros.nodes.recorder_services`.

Parameters:
  bag_path (string, '' = ``bags/gauge_ros_<YYYY_MM_DD-HH_MM_SS>``), topics (string list,
  empty = all but hidden ones), namespaces (string list: also record every topic under these
  namespaces and the root-level ones, ``/tf``, ``/tf_static``, ...: one logger for several
  robots, ``['/r1', '/r2']``, absolute; empty with no topics = all), max_bag_size (bytes,
  0 = no split), max_bag_duration (s, 0 = no split), discovery_period (s, 0.5), queue_depth (10000).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.expand_topic_name import expand_topic_name
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.cleaning import one_line
from gauge_ros.io import qos as qosmod
from gauge_ros.io.msgdefs import message_definition, type_hash
from gauge_ros.io.serde import message_class
from gauge_ros.io.writer import BagWriter
from gauge_ros.nodes.diagnostics import Diagnostics
from gauge_ros.nodes.params import ParamSpec, declare_table
from gauge_ros.nodes.recorder_services import RecorderServices
from gauge_ros.rosenv import ensure_local_discovery


def default_bag_path() -> str:
    """``bags/gauge_ros_<local time>`` (rosbag2's default naming)."""
    return time.strftime('bags/gauge_ros_%Y_%m_%d-%H_%M_%S')


#: the logger's parameters, in declaration order
PARAMS = (
    ParamSpec('bag_path', '', "bag directory ('' = bags/gauge_ros_<timestamp>)", read_only=True),
    ParamSpec(
        'topics', description='topics to record (empty = all)', read_only=True, list_kind='string'
    ),
    ParamSpec(
        'namespaces',
        description='also record the topics under these namespaces and the root-level ones '
        '(/tf, /tf_static, ...), e.g. [/r1, /r2] (empty = as topics says)',
        read_only=True,
        list_kind='string',
    ),
    ParamSpec(
        'max_bag_size',
        0,
        'split files above this many bytes (0 = off)',
        range=(0, 2**62),
        read_only=True,
    ),
    ParamSpec(
        'max_bag_duration',
        0.0,
        'split files after this many seconds (0 = off)',
        range=(0.0, 1e9),
        read_only=True,
    ),
    ParamSpec(
        'queue_depth',
        10000,
        'subscription queue depth',
        range=(1, 10**7),
        read_only=True,
        attr='queue_depth',
    ),
    ParamSpec(
        'discovery_period',
        0.5,
        'seconds between topic discovery polls (at least 0.05)',
        range=(0.05, 3600.0),
        on_change='_set_discovery_period',
    ),
)


class LoggerNode(Node):
    """Record topics (all or chosen) into a bag directory; see the module docstring."""

    queue_depth: int  # set from PARAMS

    def __init__(self, **node_kwargs: Any) -> None:
        node_kwargs.setdefault('node_name', 'logger')
        super().__init__(**node_kwargs)
        self._lock = threading.RLock()
        self._discovery_timer: Timer | None = None
        p = declare_table(self, PARAMS)
        path = p['bag_path'] or default_bag_path()
        self.selected = [self._expand(t) for t in p['topics']]
        # absolute: 'r2' is /r2 whatever the logger's own namespace
        self.namespaces = [f'/{n.strip("/")}/' for n in p['namespaces'] if n.strip('/')]
        # receive time: the node clock (sim time with use_sim_time), the cheap system clock
        # otherwise (rclpy's Clock.now() costs ~10 us a call, a tenth of the budget at 6 kHz)
        if self.get_parameter('use_sim_time').value:
            self._now = self._node_clock_ns
        else:
            self._now = time.time_ns
        self.writer = BagWriter(
            path,
            max_bag_size=p['max_bag_size'],
            max_bag_duration=p['max_bag_duration'],
            custom_data={'recorder': 'gauge_ros logger'},
        )
        self.bag_path = str(self.writer.path)
        self.recorder = RecorderServices(self, self.writer, self._lock)
        self.diagnostics = Diagnostics(self, hardware_id='logger')
        self.diagnostics.set('bag_path', self.bag_path)
        self._subs: dict[str, Subscription] = {}
        self._skipped: set = set()
        self.closed = False
        self.get_logger().info(f'recording to {self.bag_path} ({self._describe_selection()})')
        self._discover()
        self._set_discovery_period(p['discovery_period'])
        self.create_timer(0.25, self._flush)

    def _set_discovery_period(self, period: float) -> None:
        if self._discovery_timer is not None:
            self._discovery_timer.cancel()
            self.destroy_timer(self._discovery_timer)
        self.discovery_period = max(0.05, float(period))
        self._discovery_timer = self.create_timer(self.discovery_period, self._discover)

    def _node_clock_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # ------------------------------------------------------------------ discovery
    def _expand(self, name: str) -> str:
        try:
            return expand_topic_name(name, self.get_name(), self.get_namespace())
        except Exception:
            return name

    def _describe_selection(self) -> str:
        parts = [f'topics {", ".join(self.selected)}'] if self.selected else []
        if self.namespaces:
            parts.append(f'namespaces {", ".join(self.namespaces)} and the root-level topics')
        return '; '.join(parts) or 'all topics'

    def _wanted(self, name: str) -> bool:
        if name in self.selected:
            return True
        hidden = any(part.startswith('_') for part in name.split('/'))
        if self.namespaces:  # under one of them, or a root-level topic (/tf)
            root_level = name.count('/') == 1
            return not hidden and (root_level or name.startswith(tuple(self.namespaces)))
        return not self.selected and not hidden

    def _discover(self) -> None:
        if self.closed:
            return
        try:
            topics = self.get_topic_names_and_types()
        except Exception:
            return
        for name, types in topics:
            if name in self._subs or name in self._skipped or not self._wanted(name):
                continue
            try:
                self._subscribe(name, types)
            except GaugeRosError as exc:
                self._skip(name, str(exc))
            except Exception as exc:
                self._skip(name, one_line(exc))

    def _skip(self, name: str, why: str) -> None:
        self._skipped.add(name)
        self.diagnostics.bad('topic_skipped', f'{name}: {why}')

    def _subscribe(self, name: str, types: list[str]) -> None:
        if len(types) != 1:
            raise GaugeRosError(
                f'{len(types)} types on one topic ({", ".join(types)}); not recorded'
            )
        msgtype = types[0]
        infos = self.get_publishers_info_by_topic(name)
        if not infos:
            return  # no publisher yet: its offer decides the QoS; try again at the next poll
        offers = [qosmod.from_rclpy(i.qos_profile) for i in infos]
        request = qosmod.to_rclpy(qosmod.adapt_request(offers), depth=self.queue_depth)
        request.history = HistoryPolicy.KEEP_LAST
        cls = message_class(msgtype)
        try:
            msgdef = message_definition(msgtype)
        except GaugeRosError as exc:
            self.get_logger().warning(
                f'{name}: no message definition for {msgtype} ({exc}); '
                f'recording with an empty schema'
            )
            msgdef = ''
        with self._lock:
            if self.closed:
                return
            self.writer.add_topic(
                name,
                msgtype,
                qos_profiles=offers,
                message_definition=msgdef,
                type_hash=type_hash(msgtype),
            )

        def on_message(data: bytes, info: Any = None, _name: str = name) -> None:
            self._record(_name, data, info)

        self._subs[name] = self.create_subscription(
            cls,
            name,
            on_message,
            QoSProfile(
                history=request.history,
                depth=request.depth,
                reliability=request.reliability,
                durability=request.durability,
            ),
            raw=True,
        )
        self.diagnostics.set('topics', len(self._subs))
        self.get_logger().info(
            f'recording {name} [{msgtype}] ({offers[0]["reliability"]}, {offers[0]["durability"]})'
        )

    # ------------------------------------------------------------------ recording
    def _record(self, name: str, data: bytes, info: Any) -> None:
        if self.recorder.paused:
            self.recorder.not_written += 1
            return
        now = self._now()
        pub: int | None = None
        if info is not None:
            try:
                pub = int(info['source_timestamp']) or None
            except (KeyError, TypeError, ValueError):
                pub = None
        with self._lock:
            if self.closed:
                return
            try:
                self.writer.write(name, data, now, pub)
            except GaugeRosError as exc:
                self.diagnostics.bad('write_failed', f'{name}: {exc}')
                return
        self.diagnostics.tick()

    def _flush(self) -> None:
        with self._lock:
            if not self.closed:
                try:
                    self.writer.maybe_flush()
                except Exception as exc:
                    self.diagnostics.bad('flush_failed', one_line(exc))
        self.diagnostics.set('messages_recorded', self.writer.message_count)
        self.diagnostics.set('paused', self.recorder.paused)
        self.diagnostics.set('messages_not_written_paused', self.recorder.not_written)

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages recorded per topic."""
        return {n: self.writer.topic_count(n) for n in self.writer.topics}

    def close(self) -> str:
        """Close the bag (MCAP summary + metadata.yaml).  Idempotent; returns the bag path."""
        with self._lock:
            if not self.closed:
                self.closed = True
                self.writer.close()
                try:
                    if self.context.ok():
                        self.get_logger().info(
                            f'bag closed: {self.bag_path} ({self.writer.message_count} messages)'
                        )
                except Exception:
                    pass
        return self.bag_path

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        self.close()
        return super().destroy_node()


def make_executor(context: Context | None = None) -> Executor:
    """The recording executor: rclpy's EventsExecutor when available.

    ~10 us of CPU per recorded message against ~150 us for the SingleThreadedExecutor
    (measured here on a 29-joint JointState), which is what lets one Python process record
    1 kHz joint_states plus every gauge topic."""
    try:
        from rclpy.experimental import EventsExecutor  # noqa: PLC0415 - optional in rclpy

        return EventsExecutor(context=context)
    except Exception:
        return SingleThreadedExecutor(context=context)


def run_logger(
    node_kwargs: dict[str, Any] | None = None,
    args: list[str] | None = None,
    announce: Callable[[str], None] = print,
) -> int:
    """Run a LoggerNode until SIGINT/SIGTERM and close its bag cleanly (``gauge-ros record``)."""
    ensure_local_discovery(announce=announce)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: LoggerNode | None = None
    stop = threading.Event()
    executor: Executor | None = None

    def _stop(signum: int, frame: FrameType | None) -> None:
        stop.set()
        if executor is not None:
            executor.wake() if hasattr(executor, 'wake') else None

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        node = LoggerNode(**(node_kwargs or {}))
        announce(f'gauge-ros record: writing {node.bag_path} (Ctrl-C to stop)')
        executor = make_executor()
        executor.add_node(node)
        while not stop.is_set():
            try:
                executor.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:
                break
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if node is not None:
            path = node.close()
            counts = node.message_counts
            announce(
                f'gauge-ros record: closed {path}: {sum(counts.values())} messages on '
                f'{len(counts)} topics'
            )
            try:
                if executor is not None:
                    executor.remove_node(node)
                node.destroy_node()
            except Exception:
                pass
        if rclpy.ok():
            rclpy.try_shutdown()
    return 0


def main(args: list[str] | None = None) -> int:
    """``logger`` executable: record until Ctrl-C / SIGTERM (``gauge-ros record``'s node)."""
    return run_logger(
        args=args if args is not None else sys.argv,
        announce=lambda s: print(s, file=sys.stderr, flush=True),  # noqa: T201 - the launcher's output on stderr
    )


if __name__ == '__main__':
    sys.exit(main())
