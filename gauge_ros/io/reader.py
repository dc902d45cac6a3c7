"""Bag reader: a rosbag2 bag directory (metadata.yaml + MCAP files) or a single ``.mcap``.

``BagReader(path)`` gives ``topics`` (name -> :class:`TopicInfo` with type, QoS offers, type
hash, schema text and count), ``start_ns``/``end_ns``/``message_count``, and iterates
``(topic, msgtype, log_time_ns, data)`` records in log-time order, one by one
(:meth:`messages`) or in lists (:meth:`batches`, faster).  A bag without metadata.yaml (a
recorder that was killed) is read from its MCAP files; a torn MCAP is read up to the damage and
:attr:`warnings` says, in one line per file, what was recovered.  Anything that is not a bag
raises :class:`~gauge_ros.errors.BagError` with a one-line message.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from gauge_ros.errors import BagError
from gauge_ros.io import metadata as md
from gauge_ros.io import qos as qosmod
from gauge_ros.io.mcapfile import ChunkRow, McapFile
from gauge_ros.io.metadata import TopicInfo
from gauge_ros.io.serde import deserialize


class Record(NamedTuple):
    """One message as recorded: topic, type, log time, CDR bytes, publish time."""

    topic: str
    msgtype: str
    log_time: int  # ns (receive time)
    data: bytes  # CDR bytes as recorded
    publish_time: int  # ns


def _norm_type(name: str) -> str:
    parts = name.split('/')
    return f'{parts[0]}/msg/{parts[1]}' if len(parts) == 2 else name


_Pending = tuple[int, int, int, int, Any, int]
"""A record waiting to be ordered: (log_time, seq, channel id, publish time, data, file)."""


class BagReader:
    """Read a bag directory or one MCAP file (see module doc)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.warnings: list[str] = []
        self.metadata: md.BagMetadata | None = None
        if not self.path.exists():
            raise BagError(f'{self.path}: no such file or directory')
        if self.path.is_dir():
            files = self._bag_files()
        else:
            files = [self.path]
        self._files: list[McapFile] = []
        self._cache: dict[int, list[list[ChunkRow]]] = {}
        try:
            for p in files:
                self._files.append(McapFile(p))
            self._index()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ opening
    def _bag_files(self) -> list[Path]:
        meta_path = self.path / md.METADATA_FILE
        if meta_path.exists():
            self.metadata = md.read_metadata(self.path)
            if self.metadata.storage_identifier not in ('mcap', ''):
                raise BagError(
                    f'{self.path}: storage {self.metadata.storage_identifier!r} is not '
                    f'supported (only mcap)'
                )
            if self.metadata.compression_mode not in ('', 'none'):
                raise BagError(
                    f'{self.path}: compression mode {self.metadata.compression_mode!r} '
                    f'is not supported'
                )
            files = [self.path / p for p in self.metadata.relative_file_paths]
            missing = [str(p) for p in files if not p.is_file()]
            if missing:
                present = sorted(self.path.glob('*.mcap'))
                if not present:
                    raise BagError(
                        f'{self.path}: metadata.yaml lists {missing[0]}, which is missing'
                    )
                self.warnings.append(
                    f'{self.path}: {len(missing)} file(s) listed in metadata.yaml '
                    f'missing; reading the {len(present)} .mcap file(s) present'
                )
                files = present
            return files
        files = sorted(self.path.glob('*.mcap'), key=_split_index)
        if not files:
            raise BagError(f'{self.path}: not a bag (no metadata.yaml and no .mcap file)')
        self.warnings.append(
            f'{self.path}: no metadata.yaml (recorder did not close the bag); '
            f'reading {len(files)} .mcap file(s) directly'
        )
        return files

    def _index(self) -> None:
        topics: dict[str, TopicInfo] = {}
        counts: dict[str, int] = {}
        t0, t1 = None, None
        for i, f in enumerate(self._files):
            if f.profile and f.profile != 'ros2':
                self.warnings.append(f'{f.path}: MCAP profile {f.profile!r}, not ros2')
            if f.read_summary():
                file_counts = f.stats_counts
                rng = f.stats_range
                if file_counts is None:
                    file_counts, rng = self._scan_counts(i)
            else:
                file_counts, rng = self._scan_counts(i)
                total = sum(file_counts.values())
                where = (
                    f'{f.damage} at byte {f.damage_offset} of {f.size}'
                    if f.damage
                    else 'no summary section'
                )
                self.warnings.append(
                    f'{f.path}: recovered {total} message(s) from a damaged MCAP ({where})'
                )
            if rng is not None:
                t0 = rng[0] if t0 is None else min(t0, rng[0])
                t1 = rng[1] if t1 is None else max(t1, rng[1])
            for cid, ch in f.channels.items():
                schema = f.schemas.get(ch.schema_id)
                name = ch.topic
                if name not in topics:
                    msgtype = _norm_type(schema.name) if schema else ''
                    try:
                        offers = qosmod.parse(ch.metadata.get('offered_qos_profiles', ''))
                    except BagError as exc:
                        self.warnings.append(f'{f.path}: topic {name}: {exc}')
                        offers = []
                    topics[name] = TopicInfo(
                        name=name,
                        type=msgtype,
                        serialization_format=ch.message_encoding,
                        offered_qos_profiles=offers,
                        type_description_hash=ch.metadata.get('topic_type_hash', ''),
                        message_definition=schema.data.decode('utf-8', 'replace') if schema else '',
                    )
                counts[name] = counts.get(name, 0) + int(file_counts.get(cid, 0))
        if self.metadata is not None:  # metadata.yaml's offers/hashes win where the MCAP lacks them
            for t in self.metadata.topics:
                info = topics.get(t.name)
                if info is None:
                    continue
                if not info.offered_qos_profiles:
                    info.offered_qos_profiles = t.offered_qos_profiles
                if not info.type_description_hash:
                    info.type_description_hash = t.type_description_hash
                if not info.type:
                    info.type = t.type
        for name, info in topics.items():
            info.message_count = counts.get(name, 0)
        self.topics: dict[str, TopicInfo] = topics
        self.start_ns = int(t0 or 0)
        self.end_ns = int(t1 or 0)
        self.message_count = sum(counts.values())

    def _scan_counts(self, i: int) -> tuple[dict[int, int], tuple[int, int] | None]:
        f = self._files[i]
        chunks = list(f.chunks())
        self._cache[i] = chunks
        counts: dict[int, int] = {}
        t0: int | None = None
        t1: int | None = None
        for ch in chunks:
            for lt, cid, _pt, _d in ch:
                counts[cid] = counts.get(cid, 0) + 1
                t0 = lt if t0 is None or lt < t0 else t0
                t1 = lt if t1 is None or lt > t1 else t1
        return counts, (None if t0 is None or t1 is None else (t0, t1))

    def close(self) -> None:
        """Close every file (also when the reader was not fully opened)."""
        for f in getattr(self, '_files', []):
            f.close()
        self._files = []
        self._cache = {}

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False

    # ------------------------------------------------------------------ reading
    @property
    def duration_ns(self) -> int:
        """Last minus first log time (ns)."""
        return max(0, self.end_ns - self.start_ns)

    def _select(self, topics: str | Iterable[str] | None) -> set[str] | None:
        if topics is None:
            return None
        topics = [topics] if isinstance(topics, str) else list(topics)
        return set(topics)

    def _file_chunks(self, i: int, wanted: set[str] | None) -> Iterator[list[ChunkRow]]:
        f = self._files[i]
        ids = None
        if wanted is not None:
            ids = [cid for cid, ch in f.channels.items() if ch.topic in wanted]
        if i in self._cache:
            for chunk in self._cache[i]:
                if ids is None:
                    yield chunk
                else:
                    sel = [m for m in chunk if m[1] in ids]
                    if sel:
                        yield sel
            return
        yield from f.chunks(ids)

    def batches(
        self, topics: str | Iterable[str] | None = None, size: int = 0
    ) -> Iterator[list[Record]]:
        """Lists of :class:`Record` in log-time order (one list per MCAP chunk when ``size`` is
        0; about ``size`` records otherwise).  ``topics``: a name or names; None = all."""
        wanted = self._select(topics)
        pending: list[_Pending] = []
        pending_max: int | None = None
        batch: list[Record] = []
        seq = 0
        for i, _f in enumerate(self._files):
            for chunk in self._file_chunks(i, wanted):
                # chunks are normally in time order; merge whatever overlaps the previous ones
                cmin = min(m[0] for m in chunk)
                if pending and pending_max is not None and cmin >= pending_max:
                    out = self._emit(pending)
                    pending, pending_max = [], None
                    if size <= 0:
                        yield out
                    else:
                        batch.extend(out)
                        if len(batch) >= size:
                            yield batch
                            batch = []
                rows = [(m[0], seq + k, m[1], m[2], m[3], i) for k, m in enumerate(chunk)]
                seq += len(chunk)
                pending.extend(rows)
                cmax = max(m[0] for m in chunk)
                pending_max = cmax if pending_max is None else max(pending_max, cmax)
        if pending:
            out = self._emit(pending)
            if size <= 0:
                yield out
            else:
                batch.extend(out)
        if size > 0 and batch:
            yield batch

    def _emit(self, pending: list[_Pending]) -> list[Record]:
        pending.sort(key=lambda r: (r[0], r[1]))
        out = []
        files = self._files
        types = {name: info.type for name, info in self.topics.items()}
        chan_cache: dict[tuple[int, int], str] = {}
        for lt, _s, cid, pt, data, i in pending:
            key = (i, cid)
            topic = chan_cache.get(key)
            if topic is None:
                ch = files[i].channels.get(cid)
                topic = ch.topic if ch else f'<channel {cid}>'
                chan_cache[key] = topic
            out.append(Record(topic, types.get(topic, ''), lt, data, pt))
        return out

    def messages(self, topics: str | Iterable[str] | None = None) -> Iterator[Record]:
        """Every :class:`Record` in time order.

        Fields: ``topic, msgtype, log_time, data, publish_time``.
        """
        for batch in self.batches(topics):
            yield from batch

    def read_topic(self, topic: str) -> tuple[np.ndarray, list[Any]]:
        """All messages of one topic: (log times ns as int64 array, list of CDR bytes), in
        log-time order (the fast path: no Record per message)."""
        times: list[int] = []
        datas: list[Any] = []
        for i in range(len(self._files)):
            for chunk in self._file_chunks(i, {topic}):
                times.extend([m[0] for m in chunk])
                datas.extend([m[3] for m in chunk])
        t = np.asarray(times, dtype=np.int64)
        if t.size > 1 and np.any(np.diff(t) < 0):
            order = np.argsort(t, kind='stable')
            t = t[order]
            datas = [datas[k] for k in order]
        return t, datas

    def topic_batches(self, topic: str) -> Iterator[tuple[np.ndarray, list[Any]]]:
        """The messages of one topic as :meth:`batches` orders them -- log-time order, equal
        times in file order, one batch per MCAP chunk (chunks that overlap in time merged) --
        as (log times ns int64 array, list of CDR bytes) pairs: no :class:`Record` per message
        (the chunked replay's reader).  Readers that override :meth:`batches` get it from
        theirs."""
        if type(self).batches is not BagReader.batches:
            for batch in self.batches(topic):
                times = np.fromiter((r.log_time for r in batch), dtype=np.int64, count=len(batch))
                yield times, [r.data for r in batch]
            return
        pend_t: list[np.ndarray] = []
        pend_d: list[Any] = []
        pend_max = 0
        for i in range(len(self._files)):
            for chunk in self._file_chunks(i, {topic}):
                t = np.fromiter((m[0] for m in chunk), dtype=np.int64, count=len(chunk))
                if pend_d and int(t.min()) >= pend_max:
                    yield _in_time_order(pend_t, pend_d)
                    pend_t, pend_d = [], []
                pend_max = int(t.max()) if not pend_d else max(pend_max, int(t.max()))
                pend_t.append(t)
                pend_d.extend([m[3] for m in chunk])
        if pend_d:
            yield _in_time_order(pend_t, pend_d)

    def deserialized(
        self, topics: str | Iterable[str] | None = None
    ) -> Iterator[tuple[str, Any, int]]:
        """``(topic, message object, log_time_ns)`` in time order (rclpy deserializer)."""
        for r in self.messages(topics):
            yield r.topic, deserialize(r.data, r.msgtype), r.log_time

    def summary(self) -> str:
        """A few lines like ``ros2 bag info``."""
        lines = [
            f'Bag: {self.path}',
            f'Files: {len(self._files)}',
            f'Duration: {self.duration_ns / 1e9:.3f} s',
            f'Messages: {self.message_count}',
        ]
        for name, t in sorted(self.topics.items()):
            lines.append(f'  {name} [{t.type}] {t.message_count}')
        return '\n'.join(lines)


def _in_time_order(times: list[np.ndarray], datas: list[Any]) -> tuple[np.ndarray, list[Any]]:
    """Chunks' (times, datas) joined, stably sorted by time (arrival order among equal times)."""
    t = times[0] if len(times) == 1 else np.concatenate(times)
    if t.size > 1 and np.any(np.diff(t) < 0):
        order = np.argsort(t, kind='stable')
        t = t[order]
        datas = [datas[k] for k in order]
    return t, datas


def _split_index(p: Path) -> tuple[int, str]:
    stem = p.stem
    tail = stem.rsplit('_', 1)[-1]
    return (int(tail) if tail.isdigit() else 0, stem)
