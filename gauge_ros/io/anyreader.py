"""Bags in other formats, through ``rosbags``: rosbag2 sqlite3 (``.db3``, Humble's default),
compressed rosbag2 (zstd, file or message mode; sqlite3 or MCAP storage) and ROS 1 ``.bag``.

:class:`RosbagsReader` gives the same interface the replay uses from
:class:`~gauge_ros.io.reader.BagReader` -- ``topics`` (name -> :class:`TopicInfo`),
``warnings``, ``start_ns``/``end_ns``/``message_count``, :meth:`~RosbagsReader.batches`,
:meth:`~RosbagsReader.messages`, :meth:`~RosbagsReader.read_topic` -- with CDR bytes as data
(a ROS 1 message is converted to CDR, ``rosbags``' ``ros1_to_cdr``, so the CDR decoders and
rclpy read it unchanged).  :func:`open_bag` picks the reader: our fast MCAP reader for MCAP
bags, this one otherwise.  Any failure of ``rosbags`` (a truncated or corrupt ``.db3`` or
``.bag``, an unknown type) is a one-line :class:`~gauge_ros.errors.BagError`.

A ROS 1 bag is read with the message definitions of its connection headers, as Noetic's
``rosbag`` writes them: there ``std_msgs/Header`` starts with ``uint32 seq``, which ROS 2's
Header lacks.  ``rosbags`` 0.11.9's ``ros1_to_cdr`` skips the 4 ``seq`` bytes of every Header
itself and then converts the Header's fields, ``seq`` among them, so with the ROS 1 definition
it skips them twice and misreads what follows ("Invalid sequence length ..."), where its
``deserialize_ros1`` reads the same bytes.  :func:`ros1_conversion_typestore` works around it:
the conversion uses the bag's definitions with ``seq`` taken out of the Header
(``test/test_io_ros1_rosbags.py`` pins the upstream behaviour, so a change there shows).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gauge_ros.errors import BagError
from gauge_ros.io import metadata as md
from gauge_ros.io import qos as qosmod
from gauge_ros.io import ros1scan
from gauge_ros.io.metadata import TopicInfo
from gauge_ros.io.reader import BagReader, Record

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

ROSBAGS_SUFFIXES = ('.db3', '.bag')
"""Single files :func:`open_bag` gives to :class:`RosbagsReader` (a ``.db3`` through its bag
directory's metadata.yaml)."""

HEADER = 'std_msgs/msg/Header'
_BATCH = 4096  # records per batch when batches() is asked for size 0


def ros1_conversion_typestore(store: Typestore) -> Typestore:
    """The typestore to convert ROS 1 messages to CDR with (see module doc).

    Args:
        store: the types of a ROS 1 bag (its connection headers' definitions, as
            ``rosbags.highlevel.AnyReader`` registers them).

    Returns:
        ``store`` itself when its ``std_msgs/msg/Header`` has no ``seq`` field (a bag written
        with ROS 2 field layouts), else a new typestore with the same types and the Header
        without ``seq`` (whose 4 bytes ``ros1_to_cdr`` skips by itself).
    """
    from rosbags.interfaces import Nodetype  # noqa: PLC0415 - rosbags: only for .db3/.bag
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415 - rosbags: only for .db3/.bag

    seq = ('seq', (Nodetype.BASE, ('uint32', 0)))  # ROS 1 Header's first field, as parsed
    header = store.fielddefs.get(HEADER)
    if header is None or not header[1] or tuple(header[1][0]) != seq:
        return store
    fielddefs = dict(store.fielddefs)
    fielddefs[HEADER] = (header[0], header[1][1:])
    out = get_typestore(Stores.EMPTY)
    out.register(fielddefs)
    return out


def _one_line(exc: BaseException) -> str:
    text = ' '.join(str(exc).split()) or type(exc).__name__
    return text[:300]


def _offers(qos_list: Any) -> list[qosmod.Profile]:
    """The ``Qos`` tuples of rosbags -> version-9 profile dicts (enum values are the rmw ones)."""
    out = []
    for q in qos_list or ():
        out.append(
            qosmod.normalize(
                {
                    'history': q.history.value,
                    'depth': q.depth,
                    'reliability': q.reliability.value,
                    'durability': q.durability.value,
                    'deadline': {'sec': q.deadline.sec, 'nsec': q.deadline.nsec},
                    'lifespan': {'sec': q.lifespan.sec, 'nsec': q.lifespan.nsec},
                    'liveliness': q.liveliness.value,
                    'liveliness_lease_duration': {
                        'sec': q.liveliness_lease_duration.sec,
                        'nsec': q.liveliness_lease_duration.nsec,
                    },
                    'avoid_ros_namespace_conventions': q.avoid_ros_namespace_conventions,
                }
            )
        )
    return out


class RosbagsReader(BagReader):
    """A rosbag2 directory (any storage or compression ``rosbags`` reads) or ROS 1 ``.bag``
    file, read through ``rosbags.highlevel.AnyReader`` (see module doc).  Bags without message
    definitions are read with the Humble (rosbag2) or Noetic (ROS 1) typestore."""

    def __init__(self, path: str | Path) -> None:
        from rosbags.highlevel import AnyReader  # noqa: PLC0415 - rosbags: only for .db3/.bag
        from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415 - rosbags: only for .db3/.bag

        self.path = Path(path)
        self.warnings: list[str] = []
        self.metadata: md.BagMetadata | None = None
        self._files = []
        self._cache = {}
        self._any: Any = None
        self._scanned: list[tuple[str, str, int, bytes]] | None = None
        self._closed = False
        self._converted: set[str] = set()  # ROS 1 topics with a message converted to CDR
        self._damaged: dict[str, int] = {}  # ROS 1 topic -> messages that did not convert
        if not self.path.exists():
            raise BagError(f'{self.path}: no such file or directory')
        src = self.path
        if src.is_file() and src.suffix == '.db3':
            if not (src.parent / md.METADATA_FILE).is_file():
                raise BagError(
                    f'{src}: a loose .db3 file needs its bag directory (metadata.yaml); '
                    f'open the directory {src.parent}'
                )
            src = src.parent
        self._ros1 = src.is_file() and is_ros1_name(src)
        store = get_typestore(Stores.ROS1_NOETIC if self._ros1 else Stores.ROS2_HUMBLE)
        try:
            reader = AnyReader([src], default_typestore=store)
            reader.open()
        except Exception as exc:  # rosbags, sqlite3, lz4/zstd: all one line
            if self._ros1:
                self._open_scan(_one_line(exc))
                return
            raise BagError(f'{self.path}: cannot read the bag ({_one_line(exc)})') from None
        self._any = reader
        self._convert: Typestore = (
            ros1_conversion_typestore(reader.typestore) if self._ros1 else reader.typestore
        )
        self._index_connections(reader)

    def _index_connections(self, reader: Any) -> None:
        """``topics``, counts and times from the connections of the open ``reader``."""
        from rosbags.interfaces import ConnectionExtRosbag2  # noqa: PLC0415 - rosbags: only for .db3/.bag

        topics: dict[str, TopicInfo] = {}
        self._conns: dict[str, list] = {}
        for c in reader.connections:
            self._conns.setdefault(c.topic, []).append(c)
            info = topics.get(c.topic)
            if info is None:
                offers: list[dict] = []
                fmt = 'cdr'
                ext = c.ext
                if isinstance(ext, ConnectionExtRosbag2):
                    fmt = ext.serialization_format or 'cdr'
                    try:
                        offers = _offers(ext.offered_qos_profiles)
                    except (BagError, AttributeError) as exc:
                        self.warnings.append(f'{self.path}: topic {c.topic}: {exc}')
                elif getattr(ext, 'latching', 0):  # ROS 1 latched topic: transient_local
                    offers = [qosmod.default_profile(durability='transient_local')]
                info = topics[c.topic] = TopicInfo(
                    name=c.topic,
                    type=c.msgtype,
                    serialization_format=fmt,
                    offered_qos_profiles=offers,
                    type_description_hash='' if self._ros1 else (c.digest or ''),
                    message_definition='' if self._ros1 else (c.msgdef.data or ''),
                )
            info.message_count += int(c.msgcount)
        self.topics = topics
        self.message_count = sum(t.message_count for t in topics.values())
        self.start_ns = int(reader.start_time) if self.message_count else 0
        self.end_ns = int(reader.end_time) if self.message_count else 0

    def _open_scan(self, why: str) -> None:
        """A ROS 1 bag ``rosbags`` cannot open (no index, cut short): every whole message,
        read from the front (:mod:`~gauge_ros.io.ros1scan`), with a warning; BagError (one
        line) when there is none."""
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: PLC0415 - rosbags: only for .db3/.bag

        cannot = f'{self.path}: cannot read the bag ({why})'
        try:
            found = ros1scan.scan(self.path)
        except (BagError, OSError):
            raise BagError(cannot) from None
        typs: dict[str, Any] = {}
        try:
            for c in found.connections.values():
                typs.update(get_types_from_msg(c.msgdef, c.msgtype))
            store = get_typestore(Stores.EMPTY)
            store.register(typs)
        except Exception as exc:  # rosbags' message-definition parser
            raise BagError(
                f'{cannot[:-1]}; a definition does not parse: {_one_line(exc)})'
            ) from None
        conns = found.connections
        records = sorted(
            (
                (conns[c].topic, conns[c].msgtype, t, raw)
                for c, t, raw in found.messages
                if c in conns
            ),
            key=lambda r: r[2],
        )
        if not records:
            raise BagError(f'{cannot[:-1]}; no whole message in it)')
        self._convert = ros1_conversion_typestore(store)
        self._scanned = records
        topics: dict[str, TopicInfo] = {}
        for c in conns.values():
            if c.topic not in topics:
                latched = [qosmod.default_profile(durability='transient_local')]
                topics[c.topic] = TopicInfo(
                    name=c.topic,
                    type=c.msgtype,
                    serialization_format='cdr',
                    offered_qos_profiles=latched if c.latching else [],
                )
        for topic, _type, _t, _raw in records:
            topics[topic].message_count += 1
        self.topics = topics
        self.message_count = len(records)
        self.start_ns, self.end_ns = records[0][2], records[-1][2]
        lost = len(found.messages) - len(records)
        self.warnings.append(
            f'{self.path}: ROS 1 bag without a usable index ({why}); read {len(records)} '
            f'messages of {found.chunks} whole chunk(s) from the front'
            + (f'; {found.stopped}' if found.stopped else '')
            + (f'; {lost} message(s) of unknown connections dropped' if lost else '')
            + (f'; {found.skipped} damaged record(s) skipped' if found.skipped else '')
        )

    def close(self) -> None:
        """Close the rosbags reader."""
        self._closed = True
        reader, self._any = getattr(self, '_any', None), None
        if reader is not None and reader.stack is not None:
            reader.close()

    # ------------------------------------------------------------------ reading
    def _raw(self, topics: str | Iterable[str] | None) -> Iterator[tuple[str, str, int, bytes]]:
        """``(topic, type, log time ns, CDR bytes)`` in log-time order."""
        if self._closed:
            raise BagError(f'{self.path}: the bag is closed')
        wanted = self._select(topics)
        if self._scanned is not None:
            yield from self._raw_scanned(wanted)
            return
        conns = [
            c for name, cs in self._conns.items() if wanted is None or name in wanted for c in cs
        ]
        if not conns:
            return
        try:
            for c, t, raw in self._any.messages(connections=conns):
                data = self._to_cdr(c.topic, c.msgtype, raw) if self._ros1 else bytes(raw)
                yield c.topic, c.msgtype, int(t), data
        except BagError:
            raise
        except Exception as exc:  # a torn .db3/.bag shows here, mid-iteration
            raise BagError(f'{self.path}: cannot read the bag ({_one_line(exc)})') from None

    def _raw_scanned(self, wanted: set[str] | None) -> Iterator[tuple[str, str, int, bytes]]:
        """:meth:`_raw` of a bag read by :meth:`_open_scan`."""
        for topic, msgtype, t, raw in self._scanned or ():
            if wanted is None or topic in wanted:
                yield topic, msgtype, t, self._to_cdr(topic, msgtype, raw)

    def _to_cdr(self, topic: str, msgtype: str, raw: Any) -> bytes:
        """One ROS 1 message as CDR.  One that does not convert after others of its topic did
        (a damaged message) is passed on as empty bytes, which no CDR parser reads (the
        replay counts it ``undecodable``), with one warning per topic; one that fails before
        any of its topic converted (a definition ``rosbags`` cannot convert) is a BagError."""
        try:
            data = bytes(self._convert.ros1_to_cdr(raw, msgtype))
        except Exception as exc:  # rosbags' SerdeError, struct.error
            if topic not in self._converted:
                raise BagError(f'{self.path}: cannot read the bag ({_one_line(exc)})') from None
            if topic not in self._damaged:
                self.warnings.append(
                    f'{self.path}: topic {topic}: a message does not convert from ROS 1 '
                    f'({_one_line(exc)}); passed on as empty bytes'
                )
            self._damaged[topic] = self._damaged.get(topic, 0) + 1
            return b''
        self._converted.add(topic)
        return data

    def batches(
        self, topics: str | Iterable[str] | None = None, size: int = 0
    ) -> Iterator[list[Record]]:
        """Lists of about ``size`` :class:`Record` (``_BATCH`` when 0) in log-time order."""
        n = size if size > 0 else _BATCH
        batch: list[Record] = []
        for topic, msgtype, t, data in self._raw(topics):
            batch.append(Record(topic, msgtype, t, data, t))
            if len(batch) >= n:
                yield batch
                batch = []
        if batch:
            yield batch

    def messages(self, topics: str | Iterable[str] | None = None) -> Iterator[Record]:
        """Every :class:`Record` in time order (publish time = log time)."""
        for batch in self.batches(topics):
            yield from batch

    def read_topic(self, topic: str) -> tuple[np.ndarray, list[Any]]:
        """All messages of one topic: (log times ns as int64 array, list of CDR bytes)."""
        times: list[int] = []
        datas: list[Any] = []
        for _topic, _type, t, data in self._raw(topic):
            times.append(t)
            datas.append(data)
        return np.asarray(times, dtype=np.int64), datas

    def summary(self) -> str:
        """A few lines like ``ros2 bag info``."""
        kind = 'ROS 1 bag' if self._ros1 else 'rosbag2 (rosbags)'
        lines = [
            f'Bag: {self.path} [{kind}]',
            f'Duration: {self.duration_ns / 1e9:.3f} s',
            f'Messages: {self.message_count}',
        ]
        for name, t in sorted(self.topics.items()):
            lines.append(f'  {name} [{t.type}] {t.message_count}')
        return '\n'.join(lines)


def is_ros1_name(path: Path) -> bool:
    """``path`` is named as a ROS 1 bag: ``.bag``, or ``.bag.active`` (a recording in progress
    or a recorder that died, which ``rosbag reindex`` would repair)."""
    return path.suffix == '.bag' or path.name.endswith('.bag.active')


def _needs_rosbags(path: Path) -> bool:
    if path.is_file():
        return path.suffix in ROSBAGS_SUFFIXES or is_ros1_name(path)
    if path.is_dir() and (path / md.METADATA_FILE).is_file():
        try:
            meta = md.read_metadata(path)
        except BagError:
            return False  # BagReader says what is wrong with it
        compressed = meta.compression_mode.lower() not in ('', 'none')
        return compressed or meta.storage_identifier not in ('mcap', '')
    return False


def open_bag(path: str | Path) -> BagReader:
    """The reader for the bag at ``path``: :class:`~gauge_ros.io.reader.BagReader` (MCAP, our
    fast reader) or :class:`RosbagsReader` (sqlite3 / compressed rosbag2, ROS 1 ``.bag``)."""
    p = Path(path)
    if _needs_rosbags(p):
        return RosbagsReader(p)
    return BagReader(p)
