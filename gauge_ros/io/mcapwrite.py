"""A lean MCAP stream writer (records per https://mcap.dev/spec), for the recorder's hot path.

Same file layout as the ``mcap`` library's writer (schemas and channels inside chunks, zstd
chunks with CRCs, message indexes after each chunk, a summary with schemas, channels,
statistics, chunk and metadata indexes, summary offsets, footer), but a message costs one
``struct.pack`` and two ``bytearray`` appends (~2 us instead of ~10 us): what lets one Python
process record every topic of a 1 kHz robot.  The files are checked against the ``mcap``
library's reader and ``mcap-ros2-support`` in ``test/test_io_bag.py``.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Sequence
from typing import BinaryIO

import lz4.frame
import zstandard

MAGIC = b'\x89MCAP0\r\n'
_MSG_HEAD = struct.Struct('<BQHIQQ')  # opcode, record length, channel, sequence, log, publish
_REC_HEAD = struct.Struct('<BQ')
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')


def _s(text: str) -> bytes:
    b = text.encode('utf-8')
    return _U32.pack(len(b)) + b


def _map_ss(d: dict[str, str]) -> bytes:
    body = b''.join(_s(k) + _s(v) for k, v in d.items())
    return _U32.pack(len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return _REC_HEAD.pack(op, len(body)) + body


def _no_compression(raw: bytes) -> bytes:
    """Chunk compression '' (none): the bytes as they are."""
    return raw


class McapStream:
    """Write one MCAP file to a binary stream: ``start``, ``add_schema``, ``add_channel``,
    ``add_message``, ``flush`` (close the chunk), ``add_metadata``, ``finish``."""

    def __init__(
        self, stream: BinaryIO, chunk_size: int = 768 * 1024, compression: str = 'zstd'
    ) -> None:
        self.stream = stream
        self.chunk_size = int(chunk_size)
        self._compress: Callable[[bytes], bytes]
        if compression == 'zstd':
            self._compress = zstandard.ZstdCompressor().compress
        elif compression == 'lz4':
            self._compress = lz4.frame.compress
        else:
            compression = ''
            self._compress = _no_compression
        self.compression = compression
        self._schemas: dict[int, bytes] = {}
        self._channels: dict[int, bytes] = {}
        self._chunk = bytearray()
        self._chunk_index: dict[int, list[int]] = {}
        self._chunk_t0: int | None = None
        self._chunk_t1 = 0
        self._chunk_msgs = 0
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._t0: int | None = None
        self._t1 = 0
        self._n = 0
        self._pos = 0

    def _write(self, b: bytes) -> None:
        self.stream.write(b)
        self._pos += len(b)

    def start(self, profile: str, library: str) -> None:
        """The magic and the header record."""
        self._write(MAGIC)
        self._write(_record(0x01, _s(profile) + _s(library)))

    def add_schema(self, sid: int, name: str, encoding: str, data: bytes) -> None:
        """A schema record (into the chunk; repeated in the summary)."""
        rec = _record(0x03, _U16.pack(sid) + _s(name) + _s(encoding) + _U32.pack(len(data)) + data)
        self._schemas[sid] = rec
        self._chunk += rec

    def add_channel(
        self, cid: int, schema_id: int, topic: str, encoding: str, metadata: dict[str, str]
    ) -> None:
        """A channel record (into the chunk; repeated in the summary)."""
        rec = _record(
            0x04, struct.pack('<HH', cid, schema_id) + _s(topic) + _s(encoding) + _map_ss(metadata)
        )
        self._channels[cid] = rec
        self._counts.setdefault(cid, 0)
        self._chunk += rec

    def add_message(
        self, cid: int, log_time: int, publish_time: int, data: bytes | bytearray | memoryview
    ) -> None:
        """A message record into the open chunk (closed when it reaches ``chunk_size``)."""
        chunk = self._chunk
        idx = self._chunk_index.get(cid)
        if idx is None:
            idx = self._chunk_index[cid] = []
        idx.append(log_time)
        idx.append(len(chunk))
        chunk += _MSG_HEAD.pack(0x05, 22 + len(data), cid, 0, log_time, publish_time)
        chunk += data
        self._counts[cid] += 1
        self._chunk_msgs += 1
        if self._chunk_t0 is None or log_time < self._chunk_t0:
            self._chunk_t0 = log_time
        if log_time > self._chunk_t1:
            self._chunk_t1 = log_time
        if len(chunk) >= self.chunk_size:
            self.flush_chunk()

    @property
    def position(self) -> int:
        """Bytes written so far plus the open chunk (for size-based splitting)."""
        return self._pos + len(self._chunk)

    def flush_chunk(self) -> None:
        """Close the open chunk (if it holds a message): chunk record + message indexes."""
        if self._chunk_msgs == 0:
            return
        raw = bytes(self._chunk)
        data = self._compress(raw)
        t0, t1 = self._chunk_t0, self._chunk_t1
        assert t0 is not None  # set by the chunk's first message
        body = (
            struct.pack('<QQQI', t0, t1, len(raw), zlib.crc32(raw))
            + _s(self.compression)
            + _U64.pack(len(data))
        )
        start = self._pos
        self._write(_REC_HEAD.pack(0x06, len(body) + len(data)) + body)
        self._write(data)
        chunk_len = self._pos - start
        offsets = []
        idx_start = self._pos
        for cid, entries in self._chunk_index.items():
            n = len(entries) // 2
            recs = struct.pack(f'<{len(entries)}Q', *entries)
            offsets.append((cid, self._pos))
            self._write(_record(0x07, _U16.pack(cid) + _U32.pack(16 * n) + recs))
        idx_len = self._pos - idx_start
        offs = b''.join(struct.pack('<HQ', c, o) for c, o in offsets)
        self._chunk_indexes.append(
            _record(
                0x08,
                struct.pack('<QQQQ', t0, t1, start, chunk_len)
                + _U32.pack(len(offs))
                + offs
                + _U64.pack(idx_len)
                + _s(self.compression)
                + struct.pack('<QQ', len(data), len(raw)),
            )
        )
        self._t0 = t0 if self._t0 is None else min(self._t0, t0)
        self._t1 = max(self._t1, t1)
        self._n += self._chunk_msgs
        self._chunk = bytearray()
        self._chunk_index = {}
        self._chunk_t0, self._chunk_t1, self._chunk_msgs = None, 0, 0

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (after closing the open chunk), indexed in the summary."""
        self.flush_chunk()
        rec = _record(0x0C, _s(name) + _map_ss(data))
        start = self._pos
        self._write(rec)
        self._metadata_indexes.append(_record(0x0D, struct.pack('<QQ', start, len(rec)) + _s(name)))

    def finish(self) -> None:
        """Close the chunk, then DataEnd, the summary section, the footer and the magic."""
        self.flush_chunk()
        self._write(_record(0x0F, _U32.pack(0)))
        summary_start = self._pos
        parts, offsets = [], []
        pos = summary_start

        def group(op: int, recs: Sequence[bytes]) -> None:
            nonlocal pos
            if not recs:
                return
            blob = b''.join(recs)
            offsets.append(_record(0x0E, struct.pack('<BQQ', op, pos, len(blob))))
            parts.append(blob)
            pos += len(blob)

        group(0x03, list(self._schemas.values()))
        group(0x04, list(self._channels.values()))
        counts = b''.join(struct.pack('<HQ', c, n) for c, n in sorted(self._counts.items()))
        stats = _record(
            0x0B,
            struct.pack(
                '<QHIIII',
                self._n,
                len(self._schemas),
                len(self._channels),
                0,
                len(self._metadata_indexes),
                len(self._chunk_indexes),
            )
            + struct.pack('<QQ', self._t0 or 0, self._t1)
            + _U32.pack(len(counts))
            + counts,
        )
        group(0x0B, [stats])
        group(0x08, self._chunk_indexes)
        group(0x0D, self._metadata_indexes)
        summary_offset_start = pos
        summary = b''.join(parts) + b''.join(offsets)
        footer_head = struct.pack('<BQQQ', 0x02, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._write(summary)
        self._write(footer_head + _U32.pack(crc))
        self._write(MAGIC)
