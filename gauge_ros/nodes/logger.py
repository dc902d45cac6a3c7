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

A managed (lifecycle) node (:mod:`gauge_ros.nodes.managed`, ``autostart`` true: recording from
the start, as before):

* configure: the bag path is chosen and checked (free, its parent creatable) and the recorder
  services are served; no bag yet;
* activate: the first one after configure creates the bag and the subscriptions (so a latched
  topic's sample arrives while active); later ones resume writing in the same bag and file;
* inactive (deactivate): nothing is written -- the subscriptions stay (a latched sample is not
  delivered twice) and each message taken is counted, as while paused; what was written is
  flushed to disk;
* cleanup: the bag is closed (MCAP summary, ``metadata.yaml``, the close event) and the
  subscriptions and services released; the next configure + activate writes a new bag:
  ``<bag_path>_1``, ``_2``, ... (the first free one), or a new timestamped name by default.

A message is written when its callback runs while the node is active and not paused.

Parameters:
  bag_path (string, '' = ``bags/gauge_ros_<YYYY_MM_DD-HH_MM_SS>``), topics (string list,
  empty = all but hidden ones), namespaces (string list: also record every topic under these
  namespaces and the root-level ones, ``/tf``, ``/tf_static``, ...: one logger for several
  robots, ``['/r1', '/r2']``, absolute; empty with no topics = all), max_bag_size (bytes,
  0 = no split), max_bag_duration (s, 0 = no split), discovery_period (s, 0.5), queue_depth (10000).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.expand_topic_name import expand_topic_name
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from gauge_ros.errors import BagError, GaugeRosError
from gauge_ros.estimation.cleaning import one_line
from gauge_ros.io import qos as qosmod
from gauge_ros.io.msgdefs import message_definition, type_hash
from gauge_ros.io.serde import message_class
from gauge_ros.io.writer import BagWriter
from gauge_ros.nodes.diagnostics import Diagnostics
from gauge_ros.nodes.managed import ManagedNode
from gauge_ros.nodes.params import ParamSpec, declare_table
from gauge_ros.nodes.recorder_services import RecorderServices
from gauge_ros.rosenv import ensure_local_discovery


def default_bag_path() -> str:
    """``bags/gauge_ros_<local time>`` (rosbag2's default naming)."""
    return time.strftime('bags/gauge_ros_%Y_%m_%d-%H_%M_%S')


def _free(path: Path) -> bool:
    """No bag there: nothing at ``path``, or an empty directory."""
    return not path.exists() or (path.is_dir() and not any(path.iterdir()))


def check_bag_path(path: Path) -> None:
    """Raise a one-line :class:`BagError` unless a bag can be created at ``path`` (free, and
    its nearest existing parent a writable directory)."""
    if not _free(path):
        raise BagError(f'{path} exists already; not overwriting a bag')
    parent = path.absolute()
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise BagError(f'cannot create bag directory {path}: {parent} is not a writable directory')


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


class LoggerNode(ManagedNode):
    """Record topics (all or chosen) into a bag directory; see the module docstring."""

    queue_depth: int  # set from PARAMS

    def __init__(self, **node_kwargs: Any) -> None:
        node_kwargs.setdefault('node_name', 'logger')
        super().__init__(**node_kwargs)
        self._lock = threading.RLock()
        self._discovery_timer: Timer | None = None
        p = declare_table(self, PARAMS)
        self._bag_param = str(p['bag_path'])
        self._bag_kwargs: dict[str, Any] = {
            'max_bag_size': p['max_bag_size'],
            'max_bag_duration': p['max_bag_duration'],
            'custom_data': {'recorder': 'gauge_ros logger'},
        }
        self.selected = [self._expand(t) for t in p['topics']]
        # absolute: 'r2' is /r2 whatever the logger's own namespace
        self.namespaces = [f'/{n.strip("/")}/' for n in p['namespaces'] if n.strip('/')]
        # receive time: the node clock (sim time with use_sim_time), the cheap system clock
        # otherwise (rclpy's Clock.now() costs ~10 us a call, a tenth of the budget at 6 kHz)
        if self.get_parameter('use_sim_time').value:
            self._now = self._node_clock_ns
        else:
            self._now = time.time_ns
        #: the latest bag (None before the first activate); ``closed`` once it is closed
        self.writer: BagWriter | None = None
        self.closed = True
        #: the bag the next activate creates (chosen by configure), or the open one
        self.bag_path = ''
        self._bags = 0  # bags created by this node
        self._open_on_activate = False
        #: messages taken while inactive (not written)
        self.not_written_inactive = 0
        self.recorder = RecorderServices(self, self._lock)
        self.diagnostics = Diagnostics(self, hardware_id='logger')
        self.diag = self.diagnostics  # where ManagedNode reports lifecycle_state
        self._subs: dict[str, Subscription] = {}
        self._skipped: set = set()
        self._set_discovery_period(p['discovery_period'])
        self.create_timer(0.25, self._flush)
        self.start_lifecycle()  # autostart: configure + activate (gauge_ros.nodes.managed)

    # lifecycle (gauge_ros.nodes.managed) -------------------------------------------------------
    def configure(self) -> None:
        """Choose and check the bag path (nothing is created yet), serve the recorder
        services."""
        path = Path(self._next_bag_path())
        check_bag_path(path)
        self.bag_path = str(path)
        self._open_on_activate = True
        self.not_written_inactive = 0
        self.recorder.start()

    def activate(self) -> None:
        """Create the bag on the first activate after configure, then subscribe (or resume
        writing to the same bag)."""
        if self._open_on_activate:
            writer = BagWriter(self.bag_path, **self._bag_kwargs)
            with self._lock:
                self.writer, self.closed = writer, False
            self._open_on_activate = False
            self._bags += 1
            self.recorder.attach(writer)
            self.diagnostics.set('bag_path', self.bag_path)
            self.get_logger().info(f'recording to {self.bag_path} ({self._describe_selection()})')
        self._discover()

    def deactivate(self) -> None:
        """Stop writing, the bag kept open; what was written goes to disk."""
        with self._lock:
            if self.writer is not None and not self.closed:
                self.writer.flush()

    def cleanup(self) -> None:
        """Release the subscriptions, close the bag, stop serving the recorder services."""
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs.clear()
        self._skipped.clear()
        self.diagnostics.set('topics', 0)
        self._open_on_activate = False
        self.close()
        self.recorder.stop()

    def _next_bag_path(self) -> str:
        """``bag_path`` for the first bag; later: ``<bag_path>_<n>`` (the first free n >= the
        bags made so far), by default a new timestamped name (``_<n>`` if that is taken)."""
        given = self._bag_param
        if given and self._bags == 0:
            return given
        base = given or default_bag_path()
        if not given and _free(Path(base)):
            return base
        n = max(self._bags, 1)
        while not _free(Path(f'{base}_{n}')):
            n += 1
        return f'{base}_{n}'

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
        if self.closed or not self.is_active:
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
        request = qosmod.recorder_request(offers, self.queue_depth)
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
            if self.closed or self.writer is None:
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
            request,
            raw=True,
        )
        self.diagnostics.set('topics', len(self._subs))
        self.get_logger().info(
            f'recording {name} [{msgtype}] ({offers[0]["reliability"]}, {offers[0]["durability"]})'
        )

    # ------------------------------------------------------------------ recording
    def _record(self, name: str, data: bytes, info: Any) -> None:
        if not self.is_active:
            self.not_written_inactive += 1
            return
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
            if self.closed or self.writer is None:
                return
            try:
                self.writer.write(name, data, now, pub)
            except GaugeRosError as exc:
                self.diagnostics.bad('write_failed', f'{name}: {exc}')
                return
        self.diagnostics.tick()

    def _flush(self) -> None:
        with self._lock:
            if not self.closed and self.writer is not None:
                try:
                    self.writer.maybe_flush()
                except Exception as exc:
                    self.diagnostics.bad('flush_failed', one_line(exc))
        self.diagnostics.set('messages_recorded', self.writer.message_count if self.writer else 0)
        self.diagnostics.set('paused', self.recorder.paused)
        self.diagnostics.set('messages_not_written_paused', self.recorder.not_written)
        self.diagnostics.set('messages_not_written_inactive', self.not_written_inactive)

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages recorded per topic (of the latest bag)."""
        w = self.writer
        return {} if w is None else {n: w.topic_count(n) for n in w.topics}

    def close(self) -> str:
        """Close the bag (MCAP summary + metadata.yaml); nothing more is written to it (cleanup
        does this; a later configure + activate makes a new bag).  Idempotent; returns the
        latest bag's path ('' when none was made)."""
        with self._lock:
            w = self.writer
            if w is not None and not self.closed:
                self.closed = True
                w.close()
                try:
                    if self.context.ok():
                        self.get_logger().info(f'bag closed: {w.path} ({w.message_count} messages)')
                except Exception:
                    pass
        return '' if w is None else str(w.path)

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
        if node.writer is not None:
            announce(f'gauge-ros record: writing {node.bag_path} (Ctrl-C to stop)')
        else:
            name = node.get_fully_qualified_name()
            announce(
                f'gauge-ros record: {name} unconfigured (autostart false); it records after '
                f'"ros2 lifecycle set {name} configure" and "... activate" (Ctrl-C to stop)'
            )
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
                if path
                else 'gauge-ros record: no bag was made'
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
