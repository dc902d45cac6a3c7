"""Sequential reading of a ROS 1 bag (format 2.0) whose index is missing or cut off.

``rosbag record`` writes the index (connections and chunk infos) when it closes the bag; a
recorder that was killed leaves a bag without one (``index_pos`` 0, "reindex before
reading"), and a file cut short loses it.  ``rosbags`` then reads nothing.  :func:`scan` reads
such a bag from the front, record by record, as ``rosbag reindex`` does: every chunk
(uncompressed, bz2 or lz4) yields its connection and message-data records, up to the first
record that is not all there.  A chunk cut off yields the whole records of what decompresses.

Record layout (``http://wiki.ros.org/Bags/Format/2.0``): ``uint32 header_len``, the header
(fields ``uint32 len`` + ``name=value``), ``uint32 data_len``, the data.  ``op`` 0x02 message
data (``conn``, ``time``), 0x03 bag header, 0x04 index data, 0x05 chunk (``compression``,
``size``), 0x06 chunk info, 0x07 connection (``conn``, ``topic``; data: a header with ``type``,
``md5sum``, ``message_definition``, ``callerid``, ``latching``).
"""

from __future__ import annotations

import bz2
import dataclasses
import mmap
import struct
from collections.abc import Iterator
from pathlib import Path

from gauge_ros.errors import BagError

MAGIC = b'#ROSBAG V2.0\n'
OP_MSG, OP_BAG_HEADER, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
_U32 = struct.Struct('<I')
Buffer = bytes | mmap.mmap  # the bag's bytes: a mapped file, or a decompressed chunk


@dataclasses.dataclass
class Connection:
    """One connection record: ``msgtype`` in the ROS 2 form ``pkg/msg/Type``."""

    id: int
    topic: str
    msgtype: str
    msgdef: str
    md5sum: str
    latching: bool


@dataclasses.dataclass
class Scan:
    """What :func:`scan` read: connections by id, ``(conn id, log time ns, ROS 1 bytes)`` in
    file order, the chunks read whole, where the readable data end (None: at the end) and
    how many records lacked their header fields."""

    connections: dict[int, Connection]
    messages: list[tuple[int, int, bytes]]
    chunks: int = 0
    stopped: str | None = None
    skipped: int = 0


def _fields(header: bytes) -> dict[str, bytes]:
    """A record header -> {name: value}; ValueError when it does not parse."""
    out: dict[str, bytes] = {}
    pos = 0
    while pos < len(header):
        if pos + 4 > len(header):
            raise ValueError('a header field is cut short')
        (size,) = _U32.unpack_from(header, pos)
        pos += 4
        name, sep, value = header[pos : pos + size].partition(b'=')
        if not sep or pos + size > len(header):
            raise ValueError('a header field does not parse')
        out[name.decode('ascii', 'replace')] = value
        pos += size
    return out


def _records(buf: Buffer, pos: int) -> Iterator[tuple[dict[str, bytes], int, int]]:
    """``(header fields, data start, data end)`` of each whole record of ``buf`` from
    ``pos``; stops at the first one that is cut short or does not parse."""
    n = len(buf)
    while pos + 4 <= n:
        (hlen,) = _U32.unpack_from(buf, pos)
        if pos + 8 + hlen > n:
            return
        try:
            header = _fields(buf[pos + 4 : pos + 4 + hlen])
        except ValueError:
            return
        (dlen,) = _U32.unpack_from(buf, pos + 4 + hlen)
        start = pos + 8 + hlen
        if start + dlen > n or 'op' not in header:
            return
        yield header, start, start + dlen
        pos = start + dlen


def _connection(header: dict[str, bytes], data: bytes) -> Connection:
    info = _fields(data)
    pkg, _sep, name = info.get('type', b'').decode().partition('/')
    return Connection(
        id=_U32.unpack(header['conn'])[0],
        topic=header.get('topic', info.get('topic', b'')).decode(),
        msgtype=f'{pkg}/msg/{name}',
        msgdef=info.get('message_definition', b'').decode(),
        md5sum=info.get('md5sum', b'').decode(),
        latching=info.get('latching', b'0') not in (b'', b'0'),
    )


def _decompress(kind: bytes, data: bytes, whole: bool) -> bytes:
    """The records of one chunk; of a chunk cut off, what its decompressor gives."""
    if kind == b'none':
        return data
    if kind == b'bz2':
        return bz2.decompress(data) if whole else bz2.BZ2Decompressor().decompress(data)
    if kind == b'lz4':
        import lz4.frame  # noqa: PLC0415 - rosbags' dependency, only for lz4 chunks

        if whole:
            return bytes(lz4.frame.decompress(data))
        return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data))
    raise ValueError(f'chunk compression {kind.decode(errors="replace")!r} is not supported')


def _inner(scan_: Scan, buf: bytes) -> None:
    """The connection and message records of one decompressed chunk."""
    for header, start, end in _records(buf, 0):
        op = header['op'][:1]
        try:
            if op == bytes([OP_CONNECTION]):
                conn = _connection(header, buf[start:end])
                scan_.connections.setdefault(conn.id, conn)
            elif op == bytes([OP_MSG]):
                conn_id = _U32.unpack(header['conn'])[0]
                sec, nsec = struct.unpack('<II', header['time'])
                scan_.messages.append((conn_id, sec * 10**9 + nsec, buf[start:end]))
        except (KeyError, ValueError, struct.error):  # a record without its fields: skipped
            scan_.skipped += 1


def scan(path: Path) -> Scan:
    """Read ``path`` from the front (see module doc); the file is mapped, not read whole.

    Raises:
        BagError: not a ROS 1 bag of format 2.0 (one line).
    """
    with path.open('rb') as f:
        try:
            buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:  # an empty file
            raise BagError(f'{path}: not a ROS 1 bag of format 2.0') from None
        with buf:
            return _scan(path, buf)


def _scan(path: Path, buf: Buffer) -> Scan:
    if buf[: len(MAGIC)] != MAGIC:
        raise BagError(f'{path}: not a ROS 1 bag of format 2.0')
    out = Scan({}, [])
    pos = len(MAGIC)
    for header, start, end in _records(buf, pos):
        op = header['op'][:1]
        pos = end
        if op == bytes([OP_CONNECTION]):
            try:
                conn = _connection(header, buf[start:end])
            except (KeyError, ValueError, struct.error):
                out.skipped += 1
                continue
            out.connections.setdefault(conn.id, conn)
        elif op == bytes([OP_CHUNK]):
            try:
                _inner(out, _decompress(header.get('compression', b'none'), buf[start:end], True))
            except (ValueError, OSError, EOFError, RuntimeError) as exc:
                out.stopped = f'chunk at byte {start} does not decompress ({exc})'
                return out
            out.chunks += 1
    if pos < len(buf):
        out.stopped = f'no whole record at byte {pos} of {len(buf)} (cut short or damaged)'
        _tail(out, buf, pos)
    return out


def _tail(out: Scan, buf: Buffer, pos: int) -> None:
    """The whole records in a chunk cut off at the end of the file."""
    if pos + 4 > len(buf):
        return
    (hlen,) = _U32.unpack_from(buf, pos)
    try:
        header = _fields(buf[pos + 4 : pos + 4 + hlen])
    except ValueError:
        return
    if header.get('op', b'')[:1] != bytes([OP_CHUNK]) or pos + 8 + hlen > len(buf):
        return
    data = buf[pos + 8 + hlen :]
    try:
        _inner(out, _decompress(header.get('compression', b'none'), data, False))
    except (ValueError, OSError, EOFError, RuntimeError):
        return
