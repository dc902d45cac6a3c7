"""Low-level, robust MCAP record reader (one file).

The ``mcap`` library's reader needs an intact summary or stops with an exception on a torn
tail; a recorder killed with SIGKILL leaves exactly that.  This reader walks the data section
record by record (``opcode u8, length u64, content``), decompressing chunks (zstd, lz4, none),
and stops at the first damage -- a record running past the end of the file, a chunk that does
not decompress or fails its CRC -- remembering what it recovered.  When the file is intact the
summary section (footer -> schemas, channels, statistics) gives the topics without a scan.
Spec: https://mcap.dev/spec
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeAlias

import lz4.frame
import zstandard

from gauge_ros.errors import BagError

Buffer: TypeAlias = bytes | bytearray | memoryview | mmap.mmap
"""Bytes of the file (a slice of the map, or a decompressed chunk)."""
ChunkRow: TypeAlias = tuple[int, int, int, bytes | memoryview]
"""One message of a chunk: ``(log_time, channel_id, publish_time, data)``."""

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = (
    0x01,
    0x02,
    0x03,
    0x04,
    0x05,
    0x06,
)
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_STATISTICS, OP_METADATA = (
    0x07,
    0x08,
    0x09,
    0x0B,
    0x0C,
)
OP_DATA_END, OP_SUMMARY_OFFSET = 0x0F, 0x0E
_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<HIQQ')
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_CHUNK_HEAD = struct.Struct('<QQQI')


class Damage(Exception):
    """Internal: the file cannot be read past this point."""


@dataclass
class Schema:
    """An MCAP Schema record: id, name, encoding and the schema text."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    """An MCAP Channel record: id, its schema, topic, message encoding and metadata."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str] = field(default_factory=dict)


def _string(buf: Buffer, off: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    if off + n > len(buf):
        raise Damage('string runs past its record')
    return bytes(buf[off : off + n]).decode('utf-8', errors='replace'), off + n


def _map(buf: Buffer, off: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    end = off + n
    out: dict[str, str] = {}
    while off < end:
        k, off = _string(buf, off)
        v, off = _string(buf, off)
        out[k] = v
    return out, end


def _parse_schema(buf: Buffer) -> Schema:
    (sid,) = _U16.unpack_from(buf, 0)
    name, off = _string(buf, 2)
    enc, off = _string(buf, off)
    (n,) = _U32.unpack_from(buf, off)
    return Schema(sid, name, enc, bytes(buf[off + 4 : off + 4 + n]))


def _parse_channel(buf: Buffer) -> Channel:
    cid, sid = struct.unpack_from('<HH', buf, 0)
    topic, off = _string(buf, 4)
    enc, off = _string(buf, off)
    meta, off = _map(buf, off)
    return Channel(cid, sid, topic, enc, meta)


def _parse_chunk_index(buf: Buffer) -> tuple[int, frozenset[int]]:
    """(chunk record offset, ids of the channels with message indexes) of a ChunkIndex record:
    start/end time, chunk start offset, chunk length (u64 each), then the map of message index
    offsets (u32 byte length, entries of u16 channel id + u64 offset); no ids when the record
    is malformed (the chunk is then read, as without an index)."""
    if len(buf) < 36:
        return 0, frozenset()
    (start,) = _U64.unpack_from(buf, 16)
    (n,) = _U32.unpack_from(buf, 32)
    if 36 + n > len(buf):
        return start, frozenset()
    ids = frozenset(_U16.unpack_from(buf, 36 + 10 * i)[0] for i in range(n // 10))
    return start, ids


def _decompress(compression: str, data: Buffer, size: int) -> bytes:
    if compression == '':
        return bytes(data)
    if compression == 'zstd':
        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
    if compression == 'lz4':
        return lz4.frame.decompress(bytes(data))
    raise Damage(f'unsupported chunk compression {compression!r}')


class McapFile:
    """One MCAP file, memory-mapped.  BagError (one line) when it is not an MCAP at all."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except OSError as exc:
            raise BagError(f'cannot open {self.path}: {exc.strerror}') from None
        try:
            self.size = os.fstat(fd).st_size
            if self.size < len(MAGIC) or os.pread(fd, len(MAGIC), 0) != MAGIC:
                raise BagError(f'{self.path} is not an MCAP file (bad magic)')
            self._mm = mmap.mmap(fd, 0, access=mmap.ACCESS_READ)
        finally:
            os.close(fd)
        self.buf = memoryview(self._mm)
        self.profile = ''
        self.library = ''
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict] = {}
        self.stats_counts: dict[int, int] | None = None  # per channel, from the summary
        self.stats_range: tuple[int, int] | None = None
        # chunk record offset -> ids of the channels with messages in it (summary chunk index)
        self.chunk_channels: dict[int, frozenset[int]] = {}
        self.damage: str | None = None  # one line, when the data section is torn
        self.damage_offset: int | None = None
        self.recovered = 0
        self.intact = False
        self._read_header()

    def close(self) -> None:
        """Unmap the file."""
        try:
            self.buf.release()
            self._mm.close()
        except (BufferError, ValueError):
            pass

    # ------------------------------------------------------------------ header / summary
    def _read_header(self) -> None:
        off = len(MAGIC)
        if off + 9 > self.size:
            self.damage, self.damage_offset = 'no header record', off
            return
        op, n = _REC.unpack_from(self.buf, off)
        if op != OP_HEADER or off + 9 + n > self.size:
            raise BagError(f'{self.path} is not a readable MCAP file (no header record)')
        body = self.buf[off + 9 : off + 9 + n]
        try:
            self.profile, o = _string(body, 0)
            self.library, _ = _string(body, o)
        except (Damage, struct.error):
            raise BagError(f'{self.path} is not a readable MCAP file (bad header record)') from None
        self._data_start = off + 9 + n

    def read_summary(self) -> bool:
        """Schemas, channels and statistics from the summary section; False when absent/torn."""
        buf, size = self.buf, self.size
        if size < len(MAGIC) * 2 + 9 + 20 or bytes(buf[size - 8 :]) != MAGIC:
            return False
        foot = size - 8 - 9 - 20
        try:
            op, n = _REC.unpack_from(buf, foot)
            if op != OP_FOOTER or n != 20:
                return False
            summary_start, _summary_offset_start = struct.unpack_from('<QQ', buf, foot + 9)
            if summary_start == 0:
                return False
            off = summary_start
            schemas, channels = {}, {}
            counts, rng = None, None
            chunk_channels: dict[int, frozenset[int]] = {}
            while off < foot:
                op, n = _REC.unpack_from(buf, off)
                body = buf[off + 9 : off + 9 + n]
                if off + 9 + n > foot:
                    return False
                if op == OP_SCHEMA:
                    s = _parse_schema(body)
                    schemas[s.id] = s
                elif op == OP_CHANNEL:
                    c = _parse_channel(body)
                    channels[c.id] = c
                elif op == OP_STATISTICS:
                    (msg_count, _schemas, _channels, _att, _meta, _chunks, t0, t1) = (
                        struct.unpack_from('<QHIIIIQQ', body, 0)
                    )
                    o = 8 + 2 + 4 * 4 + 16
                    (m,) = _U32.unpack_from(body, o)
                    o += 4
                    counts = {}
                    for i in range(m // 10):
                        cid, cnt = struct.unpack_from('<HQ', body, o + 10 * i)
                        counts[cid] = cnt
                    rng = (t0, t1) if msg_count else None
                elif op == OP_CHUNK_INDEX:
                    start, ids = _parse_chunk_index(body)
                    if ids:  # no message index offsets: the chunk's channels are unknown
                        chunk_channels[start] = ids
                off += 9 + n
        except (struct.error, Damage):
            return False
        if not channels and counts is None:
            return False
        self.schemas.update(schemas)
        self.channels.update(channels)
        self.stats_counts = counts
        self.stats_range = rng
        self.chunk_channels = chunk_channels
        self.intact = True
        return True

    # ------------------------------------------------------------------ data section
    def chunks(self, channel_ids: Iterable[int] | None = None) -> Iterator[list[ChunkRow]]:
        """Yield lists of ``(log_time, channel_id, publish_time, data)``, one list per chunk
        (or per loose message), in file order.  Schemas/channels met on the way are recorded.
        Stops at DataEnd, the footer, or the first damage (then ``damage`` is set).  With
        ``channel_ids`` and an intact summary, a chunk whose index lists none of them is
        skipped without decompressing it (its schemas and channels are in the summary)."""
        buf, size = self.buf, self.size
        off = self._data_start
        self.recovered = 0
        self.damage = None
        want = None if channel_ids is None else set(channel_ids)
        skip = self.chunk_channels if self.intact else {}
        while True:
            if off == size:
                self._set_damage('file ends without a data-end record', off)
                return
            if off + 9 > size:
                self._set_damage('record header cut off', off)
                return
            op, n = _REC.unpack_from(buf, off)
            end = off + 9 + n
            if end > size or n > size:
                self._set_damage(f'record (opcode 0x{op:02x}) cut off', off)
                return
            body = buf[off + 9 : end]
            try:
                if op == OP_CHUNK:
                    ids = skip.get(off)
                    if want is not None and ids is not None and ids.isdisjoint(want):
                        off = end  # none of the wanted channels in this chunk
                        continue
                    out = self._chunk(body, want)
                    if out:
                        self.recovered += len(out)
                        yield out
                elif op == OP_MESSAGE:
                    cid, _seq, lt, pt = _MSG.unpack_from(body, 0)
                    if want is None or cid in want:
                        self.recovered += 1
                        yield [(lt, cid, pt, bytes(body[22:]))]
                elif op == OP_SCHEMA:
                    s = _parse_schema(body)
                    self.schemas.setdefault(s.id, s)
                elif op == OP_CHANNEL:
                    c = _parse_channel(body)
                    self.channels.setdefault(c.id, c)
                elif op == OP_METADATA:
                    name, o = _string(body, 0)
                    self.metadata[name], _ = _map(body, o)
                elif op in (OP_DATA_END, OP_FOOTER):
                    return
                elif op == 0 or op > 0x0F and op < 0x80:
                    self._set_damage(f'invalid opcode 0x{op:02x}', off)
                    return
            except (Damage, struct.error, ValueError, RuntimeError, OSError) as exc:
                self._set_damage(f'{exc}'.splitlines()[0] if str(exc) else type(exc).__name__, off)
                return
            except Exception as exc:  # zstandard.ZstdError, lz4 errors
                self._set_damage(f'{type(exc).__name__}: {exc}'.splitlines()[0], off)
                return
            off = end

    def _set_damage(self, why: str, off: int) -> None:
        self.damage = why
        self.damage_offset = off

    def _chunk(self, body: Buffer, want: set[int] | None) -> list[ChunkRow]:
        t0, t1, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
        comp, o = _string(body, 28)
        (clen,) = _U64.unpack_from(body, o)
        o += 8
        if o + clen > len(body):
            raise Damage('chunk data runs past its record')
        data = _decompress(comp, body[o : o + clen], usize)
        if len(data) != usize:
            raise Damage(f'chunk decompressed to {len(data)} bytes, expected {usize}')
        if crc and zlib.crc32(data) != crc:
            raise Damage('chunk CRC mismatch')
        out: list[ChunkRow] = []
        append = out.append
        off, size = 0, len(data)
        unpack_rec, unpack_msg = _REC.unpack_from, _MSG.unpack_from
        channels = self.channels
        while off < size:
            if off + 9 > size:
                raise Damage('record cut off inside a chunk')
            op, n = unpack_rec(data, off)
            s = off + 9
            e = s + n
            if e > size:
                raise Damage('record runs past its chunk')
            if op == OP_MESSAGE:
                cid, _seq, lt, pt = unpack_msg(data, s)
                if want is None or cid in want:
                    append((lt, cid, pt, data[s + 22 : e]))
            elif op == OP_CHANNEL:
                c = _parse_channel(memoryview(data)[s:e])
                channels.setdefault(c.id, c)
            elif op == OP_SCHEMA:
                sc = _parse_schema(memoryview(data)[s:e])
                self.schemas.setdefault(sc.id, sc)
            off = e
        return out
