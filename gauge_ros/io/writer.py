"""Bag writer: a rosbag2 bag directory of MCAP files.

``BagWriter(path)`` creates ``path/`` with ``<name>_0.mcap`` (profile ``ros2``; one schema per
type, encoding ``ros2msg`` with the full dependency text; ``cdr`` messages; channel metadata
``offered_qos_profiles`` (YAML string) and ``topic_type_hash``) and, on :meth:`close`,
``metadata.yaml`` version 9.  Messages go into zstd chunks; a chunk is closed and the file
flushed at least every ``flush_interval`` seconds, so after a SIGKILL everything older than
that is in the file (the reader recovers an MCAP without summary).  Files are split when they
exceed ``max_bag_size`` bytes or ``max_bag_duration`` seconds of log time (0 = no limit), or on
:meth:`BagWriter.split`; ``on_split(closed, opened)`` is called after each split and, with
``opened=None``, after :meth:`BagWriter.close` (rosbag2's write-split event).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from time import monotonic as _monotonic
from typing import Any, BinaryIO, Literal

from gauge_ros import __version__
from gauge_ros.errors import BagError
from gauge_ros.io import metadata as md
from gauge_ros.io import msgdefs
from gauge_ros.io import qos as qosmod
from gauge_ros.io.mcapwrite import McapStream
from gauge_ros.io.serde import serialize, type_name_of

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
LIBRARY = f'gauge_ros {__version__}'
DEFAULT_CHUNK_SIZE = 768 * 1024  # as the MCAP C++ writer used by rosbag2


@dataclass
class _Topic:
    info: md.TopicInfo
    channel_id: int = 0


@dataclass
class _File:
    path: Path
    stream: BinaryIO
    writer: McapStream
    schema_ids: dict = field(default_factory=dict)
    channel_ids: dict = field(default_factory=dict)  # topic -> channel id
    start_ns: int | None = None
    end_ns: int = 0
    count: int = 0


class BagWriter:
    """Write a rosbag2 MCAP bag directory.

    ``add_topic(topic, msgtype, qos_profiles=...)`` once per topic, then
    ``write(topic, data, log_time_ns)`` with CDR bytes (``write_message`` serializes an
    object), then ``close()`` (also as a context manager).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        max_bag_size: int = 0,
        max_bag_duration: float = 0.0,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        compression: str = 'zstd',
        flush_interval: float = 0.5,
        custom_data: dict[str, Any] | None = None,
        storage_name: str | None = None,
    ):
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f'{self.path} exists already; not overwriting a bag')
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f'cannot create bag directory {self.path}: {exc}') from None
        self.name = storage_name or self.path.name
        self.max_bag_size = int(max_bag_size or 0)
        self.max_bag_duration_ns = int(float(max_bag_duration or 0.0) * 1e9)
        self.chunk_size = int(chunk_size)
        if compression not in ('zstd', 'lz4', '', 'none'):
            raise BagError(f'unknown chunk compression {compression!r} (zstd, lz4 or none)')
        self.compression = '' if compression == 'none' else compression
        self.flush_interval = float(flush_interval)
        self.custom_data = dict(custom_data or {})
        self.topics: dict[str, _Topic] = {}
        self._counts: dict[str, int] = {}
        self.files: list[md.FileInfo] = []
        self._file: _File | None = None
        self._last_flush = _monotonic()
        self._closed = False
        #: called with (closed file, next file) after a split and (last file, None) after close
        self.on_split: Callable[[Path, Path | None], None] | None = None
        self._open_file()

    # ---------------------------------------------------------------- files
    def _open_file(self) -> None:
        index = len(self.files)
        path = self.path / f'{self.name}_{index}.mcap'
        try:
            stream = open(path, 'xb')
        except OSError as exc:
            raise BagError(f'cannot create {path}: {exc}') from None
        writer = McapStream(stream, chunk_size=self.chunk_size, compression=self.compression)
        writer.start(PROFILE, LIBRARY)
        self._file = _File(path=path, stream=stream, writer=writer)
        for topic in self.topics.values():
            self._register(topic)
        stream.flush()

    @property
    def _current(self) -> _File:
        """The open file (a closed writer refuses with a one-line error)."""
        if self._file is None:
            raise BagError('bag writer is closed')
        return self._file

    def _register(self, topic: _Topic) -> None:
        f = self._current
        info = topic.info
        sid = f.schema_ids.get(info.type)
        if sid is None:
            sid = len(f.schema_ids) + 1
            f.writer.add_schema(
                sid, info.type, SCHEMA_ENCODING, info.message_definition.encode('utf-8')
            )
            f.schema_ids[info.type] = sid
        cid = len(f.channel_ids) + 1
        f.writer.add_channel(
            cid,
            sid,
            info.name,
            info.serialization_format,
            {
                'offered_qos_profiles': qosmod.dump_yaml(info.offered_qos_profiles),
                'topic_type_hash': info.type_description_hash,
            },
        )
        f.channel_ids[info.name] = cid

    def _finish_file(self) -> Path | None:
        f, self._file = self._file, None
        if f is None:
            return None
        info = md.FileInfo(
            path=f.path.name,
            starting_time_ns=f.start_ns or 0,
            duration_ns=max(0, f.end_ns - (f.start_ns or 0)),
            message_count=f.count,
        )
        try:
            # as rosbag2_storage_mcap: a 'rosbag2' metadata record with this file's part
            meta = self._metadata(extra_file=info)
            f.writer.add_metadata('rosbag2', {'serialized_metadata': meta.to_yaml()})
            f.writer.finish()
            f.stream.flush()
            os.fsync(f.stream.fileno())
        finally:
            f.stream.close()
        self.files.append(info)
        return f.path

    def split(self) -> None:
        """Close the current file and continue in the next ``<name>_<i>.mcap``."""
        if self._closed:
            raise BagError('bag writer is closed')
        closed = self._finish_file()
        self._open_file()
        if closed is not None and self.on_split is not None:
            self.on_split(closed, self._current.path)

    # ---------------------------------------------------------------- topics
    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        qos_profiles: list[dict[str, Any]] | None = None,
        message_definition: str | None = None,
        type_hash: str | None = None,
        serialization_format: str = MESSAGE_ENCODING,
    ) -> None:
        """Register a topic (idempotent for the same type; BagError for a different type)."""
        msgtype = msgdefs.normalize_type(msgtype)
        old = self.topics.get(topic)
        if old is not None:
            if old.info.type != msgtype:
                raise BagError(f'topic {topic} already recorded as {old.info.type}, not {msgtype}')
            return
        if message_definition is None:
            message_definition = msgdefs.message_definition(msgtype)
        if type_hash is None:
            type_hash = msgdefs.type_hash(msgtype)
        info = md.TopicInfo(
            name=topic,
            type=msgtype,
            serialization_format=serialization_format,
            offered_qos_profiles=qosmod.parse(list(qos_profiles or [])),
            type_description_hash=type_hash,
            message_definition=message_definition,
        )
        t = _Topic(info=info)
        self.topics[topic] = t
        self._register(t)

    # ---------------------------------------------------------------- messages
    def write(
        self,
        topic: str,
        data: bytes | bytearray | memoryview,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one serialized message (bytes as received) with its receive time."""
        f = self._file
        if f is None:
            raise BagError('bag writer is closed')
        cid = f.channel_ids.get(topic)
        if cid is None:
            raise BagError(f'topic {topic} was not added to the bag')
        if (self.max_bag_duration_ns or self.max_bag_size) and self._should_split(log_time_ns):
            self.split()
            f = self._current
            cid = f.channel_ids[topic]
        f.writer.add_message(
            cid, log_time_ns, log_time_ns if publish_time_ns is None else publish_time_ns, data
        )
        if f.start_ns is None or log_time_ns < f.start_ns:
            f.start_ns = log_time_ns
        if log_time_ns > f.end_ns:
            f.end_ns = log_time_ns
        f.count += 1
        self._counts[topic] = self._counts.get(topic, 0) + 1
        now = _monotonic()
        if now - self._last_flush >= self.flush_interval:
            self.flush()

    def write_message(
        self, topic: str, msg: Any, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Serialize a message object and append it (registers the topic if needed)."""
        if topic not in self.topics:
            self.add_topic(topic, type_name_of(msg))
        self.write(topic, serialize(msg), log_time_ns, publish_time_ns)

    def _should_split(self, log_time_ns: int) -> bool:
        f = self._current
        if f.count == 0:
            return False
        if (
            self.max_bag_duration_ns
            and log_time_ns - (f.start_ns or log_time_ns) >= self.max_bag_duration_ns
        ):
            return True
        if self.max_bag_size and f.writer.position >= self.max_bag_size:
            return True
        return False

    def maybe_flush(self) -> None:
        """Close the chunk and flush when ``flush_interval`` has passed (cheap to call often)."""
        now = _monotonic()
        if now - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        """Close the current chunk and push everything to the OS (survives SIGKILL)."""
        f = self._file
        if f is not None:
            f.writer.flush_chunk()
            f.stream.flush()
        self._last_flush = _monotonic()

    # ---------------------------------------------------------------- close
    def _metadata(self, extra_file: md.FileInfo | None = None) -> md.BagMetadata:
        for name, t in self.topics.items():
            t.info.message_count = self._counts.get(name, 0)
        files = list(self.files) + ([extra_file] if extra_file is not None else [])
        starts = [f.starting_time_ns for f in files if f.message_count]
        ends = [f.starting_time_ns + f.duration_ns for f in files if f.message_count]
        start = min(starts) if starts else 0
        return md.BagMetadata(
            starting_time_ns=start,
            duration_ns=(max(ends) - start) if ends else 0,
            message_count=sum(f.message_count for f in files),
            topics=[t.info for t in self.topics.values()],
            files=files,
            relative_file_paths=[f.path for f in files],
            custom_data=self.custom_data,
        )

    @property
    def message_count(self) -> int:
        """Messages written so far, over all files and topics."""
        return sum(self._counts.values())

    def topic_count(self, topic: str) -> int:
        """Messages written so far on ``topic``."""
        return self._counts.get(topic, 0)

    def close(self) -> Path:
        """Finish the MCAP file (summary, indexes) and write ``metadata.yaml``.  Idempotent."""
        if self._closed:
            return self.path
        self._closed = True
        closed = self._finish_file()
        md.write_metadata(self.path, self._metadata())
        if closed is not None and self.on_split is not None:
            self.on_split(closed, None)
        return self.path

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False
