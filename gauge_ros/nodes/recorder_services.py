"""rosbag2's recorder services on the logger: ``~/pause``, ``~/resume``, ``~/is_paused``,
``~/split_bagfile``, and the ``events/write_split`` topic.

As rosbag2_transport's ``Recorder`` (kilted, rosbag2 0.32.0), with its types
(``rosbag2_interfaces/srv/{Pause,Resume,IsPaused,SplitBagfile}``, empty requests; IsPaused
answers ``bool paused``):

* ``~/pause``: messages that arrive while paused are not written (subscriptions and topic
  discovery go on); pausing a paused recorder does nothing.
* ``~/resume``: writing goes on in the same file; resuming a recorder that is not paused does
  nothing.
* ``~/split_bagfile``: the open file is finished (MCAP summary and its ``rosbag2`` metadata
  record: complete and readable alone) and the next ``<bag>_<i>.mcap`` is opened in the same bag
  directory; ``metadata.yaml`` lists every file.  The split holds the logger's write lock, so
  each message goes to exactly one file.  Paused or not, it splits.
* ``events/write_split`` (``rosbag2_interfaces/msg/WriteSplitEvent``, depth 1): one message per
  split, requested or by ``max_bag_size`` / ``max_bag_duration``, and one when the bag is closed
  (``opened_file`` empty), with the file paths as the bag path was given and the node's fully
  qualified name.

With the logger's lifecycle (:mod:`gauge_ros.nodes.logger`): the services exist from configure
to cleanup (:meth:`RecorderServices.start` / :meth:`~RecorderServices.stop`), the bag is attached
when activate opens it, and a message is written only while the node is active *and* not paused:
pause and the lifecycle are two independent switches (``~/resume`` does not activate an inactive
logger, activate does not resume a paused one); ``~/split_bagfile`` before the first activate has
no bag to split (logged, nothing done).  A new configure starts unpaused.

rosbag2's ``~/snapshot`` exists only in its snapshot mode (a ring buffer written on request),
which the logger does not have; it is not served.
"""

from __future__ import annotations

import threading
from pathlib import Path

from rclpy.node import Node
from rclpy.service import Service
from rosbag2_interfaces.msg import WriteSplitEvent
from rosbag2_interfaces.srv import IsPaused, Pause, Resume, SplitBagfile

from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.cleaning import one_line
from gauge_ros.io.writer import BagWriter

#: rosbag2's WriteSplitEvent topic (relative: ``/events/write_split`` in the root namespace)
WRITE_SPLIT_TOPIC = 'events/write_split'


class RecorderServices:
    """Serve rosbag2's recorder control on ``node`` for the bag it records.

    Args:
        node: the recording node; the services are its private names (``~/pause``, ...),
            served between :meth:`start` and :meth:`stop`.
        lock: the lock the node holds while it writes, so that a split never falls inside a
            write.
    """

    def __init__(self, node: Node, lock: threading.RLock) -> None:
        self._node = node
        self._writer: BagWriter | None = None
        self._lock = lock
        self._paused = False
        #: messages that arrived while paused (counted by the node, not written)
        self.not_written = 0
        #: the ``events/write_split`` publisher (WriteSplitEvent, depth 1 as rosbag2); it lives
        #: as long as the node, so the close event of a cleanup is not lost with it
        self.event_publisher = node.create_publisher(WriteSplitEvent, WRITE_SPLIT_TOPIC, 1)
        self.services: list[Service] = []

    def start(self) -> None:
        """Serve the four services, unpaused (the logger's configure)."""
        self._paused = False
        self.not_written = 0
        if not self.services:
            node = self._node
            self.services = [
                node.create_service(Pause, '~/pause', self._on_pause),
                node.create_service(Resume, '~/resume', self._on_resume),
                node.create_service(IsPaused, '~/is_paused', self._on_is_paused),
                node.create_service(SplitBagfile, '~/split_bagfile', self._on_split_bagfile),
            ]

    def attach(self, writer: BagWriter) -> None:
        """Control ``writer`` (the bag activate opened): its splits (requested or automatic)
        and its close are published on ``events/write_split``."""
        self._writer = writer
        writer.on_split = self._publish_split

    def stop(self) -> None:
        """Stop serving and let go of the bag (the logger's cleanup, after the bag is closed)."""
        for srv in self.services:
            self._node.destroy_service(srv)
        self.services = []
        self._writer = None
        self._paused = False

    @property
    def paused(self) -> bool:
        """True while messages are not written (between ``~/pause`` and ``~/resume``)."""
        return self._paused

    def pause(self) -> None:
        """Stop writing arriving messages (nothing when already paused)."""
        if self._paused:
            self._node.get_logger().debug('Recorder is already in pause state.')
            return
        self._paused = True
        self._node.get_logger().info('Pausing recording.')

    def resume(self) -> None:
        """Write arriving messages again, in the same file (nothing when not paused)."""
        if not self._paused:
            self._node.get_logger().debug('Already in the recording.')
            return
        self._paused = False
        self._node.get_logger().info('Resuming recording.')

    def split(self) -> bool:
        """Finish the open file and go on in the next one; False (logged) when it cannot."""
        with self._lock:
            if self._writer is None:
                self._node.get_logger().error(
                    'split_bagfile: no bag open yet (the logger opens its bag on activate)'
                )
                return False
            try:
                self._writer.split()
            except GaugeRosError as exc:
                self._node.get_logger().error(f'split_bagfile: {exc}')
                return False
            except OSError as exc:
                self._node.get_logger().error(f'split_bagfile: {one_line(exc)}')
                return False
        return True

    # ------------------------------------------------------------------ callbacks
    def _on_pause(self, request: Pause.Request, response: Pause.Response) -> Pause.Response:
        self.pause()
        return response

    def _on_resume(self, request: Resume.Request, response: Resume.Response) -> Resume.Response:
        self.resume()
        return response

    def _on_is_paused(
        self, request: IsPaused.Request, response: IsPaused.Response
    ) -> IsPaused.Response:
        response.paused = self._paused
        return response

    def _on_split_bagfile(
        self, request: SplitBagfile.Request, response: SplitBagfile.Response
    ) -> SplitBagfile.Response:
        self.split()
        return response

    def _publish_split(self, closed: Path, opened: Path | None) -> None:
        msg = WriteSplitEvent(
            closed_file=str(closed),
            opened_file='' if opened is None else str(opened),
            node_name=self._node.get_fully_qualified_name(),
        )
        try:
            if self._node.context.ok():
                self.event_publisher.publish(msg)
        except Exception as exc:  # as rosbag2: a failed event is logged, recording goes on
            self._node.get_logger().error(
                f"Failed to publish message on '{WRITE_SPLIT_TOPIC}' topic: {one_line(exc)}"
            )
