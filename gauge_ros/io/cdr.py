"""Batch decoding of recorded CDR messages with numpy (no Python object per message).

ROS 2 CDR (XCDR1, what rmw_fastrtps writes): a 4-byte encapsulation header (``00 01`` little
endian), then the fields, each primitive aligned to its size relative to the end of that
header; strings are ``uint32 length (with NUL)`` + bytes, sequences ``uint32 count`` + items.

A stream of JointState messages from one publisher has the same joint names and array lengths
in every message, hence the same byte layout: the float64 arrays sit at the same offsets.  The
decoder parses one message in Python to find the layout, stacks all messages of that layout
into one ``(N, L)`` byte matrix and reads stamps, positions and velocities as strided views.
Messages with another layout (other names, another length) are parsed one by one.  The result
is checked against rclpy's deserializer in ``test/test_io_cdr.py``.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np

from gauge_ros.errors import BagError
from gauge_ros.io import msgdefs

BytesLike: TypeAlias = bytes | bytearray | memoryview
"""The bytes of one serialized message (a slice of a mapped file, or a copy)."""


class CdrError(BagError):
    """A message whose bytes do not parse as the expected type."""


class _Cursor:
    __slots__ = ('buf', 'off', 'end', 'fmt', 'spans')

    def __init__(self, buf: BytesLike) -> None:
        if len(buf) < 4:
            raise CdrError('message shorter than its CDR header')
        kind = buf[1]
        if buf[0] != 0 or kind not in (0, 1):
            raise CdrError(f'unsupported CDR encapsulation {bytes(buf[:2]).hex()}')
        self.fmt = '<' if kind == 1 else '>'
        self.buf = buf
        self.off = 4
        self.end = len(buf)
        self.spans: list[tuple[int, int]] = []  # byte ranges holding data (not alignment padding)

    def align(self, n: int) -> None:
        r = (self.off - 4) % n
        if r:
            self.off += n - r

    def take(self, code: str, size: int) -> Any:
        self.align(size)
        if self.off + size > self.end:
            raise CdrError('message truncated')
        (v,) = struct.unpack_from(self.fmt + code, self.buf, self.off)
        self.spans.append((self.off, self.off + size))
        self.off += size
        return v

    def u32(self) -> int:
        return int(self.take('I', 4))

    def string(self) -> str:
        n = self.u32()
        if n > self.end - self.off:
            raise CdrError('string runs past the message')
        s = bytes(self.buf[self.off : self.off + max(0, n - 1)]).decode('utf-8', 'replace')
        self.spans.append((self.off, self.off + n))
        self.off += n
        return s

    def f64_seq(self) -> tuple[int, int]:
        n = self.u32()
        if n == 0:
            return self.off, 0
        self.align(8)
        if self.off + 8 * n > self.end:
            raise CdrError('float64 sequence runs past the message')
        start = self.off
        self.off += 8 * n
        return start, n


@dataclass
class JointStateLayout:
    """Byte layout of one JointState message."""

    length: int
    stamp_off: int
    names: tuple[str, ...]
    names_span: tuple[int, int]  # (start, end) byte range of frame_id + names
    key_columns: np.ndarray  # data bytes (no padding) from the header to the last count
    frame_id: str
    position: tuple[int, int]  # (offset, count)
    velocity: tuple[int, int]
    effort: tuple[int, int]
    little_endian: bool


def jointstate_layout(buf: BytesLike) -> JointStateLayout:
    """Parse one JointState CDR message (CdrError if it does not parse)."""
    c = _Cursor(buf)
    stamp_off = c.off
    c.take('i', 4)
    c.take('I', 4)
    span0 = c.off
    frame_id = c.string()
    n = c.u32()
    if n > (c.end - c.off) // 4:
        raise CdrError('name sequence longer than the message')
    names = tuple(c.string() for _ in range(n))
    span1 = c.off
    nspans = len(c.spans)
    pos = c.f64_seq()
    vel = c.f64_seq()
    eff = c.f64_seq()
    # bytes that define the layout: encapsulation, frame_id, names, the three counts (the
    # alignment padding is uninitialised in rclpy's output and must not be compared)
    count_spans = [sp for sp in c.spans[nspans:] if sp[1] - sp[0] == 4]
    cols = [np.arange(0, 4)] + [np.arange(a, b) for a, b in c.spans[2:nspans] + count_spans]
    return JointStateLayout(
        len(buf),
        stamp_off,
        names,
        (span0, span1),
        np.concatenate(cols),
        frame_id,
        pos,
        vel,
        eff,
        c.fmt == '<',
    )


@dataclass
class JointStateGroup:
    """Messages that share joint names and array lengths (one row each)."""

    names: tuple[str, ...]
    index: np.ndarray  # positions of these messages in the input list
    stamp_ns: np.ndarray  # header stamps (int64 ns)
    position: np.ndarray  # (N, len(position))
    velocity: np.ndarray  # (N, len(velocity)), may have 0 columns
    effort: np.ndarray


@dataclass
class JointStateBatch:
    """Many JointState messages decoded: groups of one layout each, and the bad ones."""

    groups: list[JointStateGroup]
    bad: list[tuple[int, str]]  # (index, reason) of the messages that did not parse


def _f64_block(mat: np.ndarray, off: int, n: int, le: bool) -> np.ndarray:
    if n == 0:
        return np.zeros((mat.shape[0], 0))
    block = np.ascontiguousarray(mat[:, off : off + 8 * n])
    return (
        block.view('<f8' if le else '>f8').astype(np.float64, copy=False).reshape(mat.shape[0], n)
    )


def _extract(
    lay: JointStateLayout, mat: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stamps (ns), positions, velocities and efforts of messages of one layout (the rows
    of ``mat``, one message each)."""
    le = lay.little_endian
    so = lay.stamp_off
    sec = (
        np.ascontiguousarray(mat[:, so : so + 4])
        .view('<i4' if le else '>i4')
        .astype(np.int64)
        .ravel()
    )
    nsec = (
        np.ascontiguousarray(mat[:, so + 4 : so + 8])
        .view('<u4' if le else '>u4')
        .astype(np.int64)
        .ravel()
    )
    return (
        sec * 1_000_000_000 + nsec,
        _f64_block(mat, lay.position[0], lay.position[1], le),
        _f64_block(mat, lay.velocity[0], lay.velocity[1], le),
        _f64_block(mat, lay.effort[0], lay.effort[1], le),
    )


def decode_joint_states(datas: Sequence[BytesLike]) -> JointStateBatch:
    """CDR bytes of many JointState messages -> groups of numpy arrays (see module doc)."""
    bad = []
    lengths = np.fromiter((len(d) for d in datas), dtype=np.int64, count=len(datas))
    parts: dict = {}  # (names, npos, nvel, neff) -> [(index array, stamps, pos, vel, eff)]
    for length in np.unique(lengths):
        idx = np.flatnonzero(lengths == length)
        mat = np.frombuffer(b''.join([datas[i] for i in idx.tolist()]), dtype=np.uint8).reshape(
            len(idx), int(length)
        )
        rows = np.arange(len(idx))
        # messages with the first one's layout bytes (names, counts) share its layout
        while rows.size:
            first = rows[0]
            try:
                lay = jointstate_layout(datas[idx[first]])
            except CdrError as exc:
                bad.append((int(idx[first]), str(exc)))
                rows = rows[1:]
                continue
            cols = lay.key_columns
            a, b = int(cols.min()), int(cols.max()) + 1
            mask = np.zeros(b - a, dtype=bool)
            mask[cols - a] = True
            sub = mat if rows.size == mat.shape[0] else mat[rows]
            # compare the layout bytes (a strided view, padding masked out) with the first row's
            same = ((sub[:, a:b] == mat[first, a:b]) | ~mask).all(axis=1)
            key = (lay.names, lay.position[1], lay.velocity[1], lay.effort[1])
            if same.all():
                parts.setdefault(key, []).append((idx[rows],) + _extract(lay, sub))
                break
            parts.setdefault(key, []).append((idx[rows[same]],) + _extract(lay, sub[same]))
            rows = rows[~same]
    groups = []
    for (names, _np, _nv, _ne), chunks in parts.items():
        index = np.concatenate([c[0] for c in chunks])
        order = np.argsort(index, kind='stable')
        cat = [np.concatenate([c[k] for c in chunks])[order] for k in range(1, 5)]
        groups.append(
            JointStateGroup(
                names=names,
                index=index[order],
                stamp_ns=cat[0],
                position=cat[1],
                velocity=cat[2],
                effort=cat[3],
            )
        )
    groups.sort(key=lambda g: -len(g.index))
    bad.sort()
    return JointStateBatch(groups=groups, bad=bad)


def decode_string(buf: BytesLike) -> str:
    """``std_msgs/msg/String`` CDR bytes -> its ``data`` (a robot_description without rclpy's
    type support): the encapsulation header, then ``uint32 length (with NUL)`` + UTF-8 bytes.
    CdrError if it does not parse."""
    c = _Cursor(buf)
    n = c.u32()
    if n == 0 or n > c.end - c.off:
        raise CdrError('string runs past the message')
    raw = bytes(buf[c.off : c.off + n])
    if raw[-1:] != b'\x00':
        raise CdrError('string without its terminating NUL')
    try:
        return raw[:-1].decode('utf-8')
    except UnicodeDecodeError as exc:
        raise CdrError(f'string is not UTF-8 ({exc.reason})') from None


def decode_header_stamp(buf: BytesLike) -> int:
    """Header stamp (ns) of any message that starts with ``std_msgs/Header``."""
    c = _Cursor(buf)
    sec = c.take('i', 4)
    nsec = c.take('I', 4)
    return int(sec) * 1_000_000_000 + int(nsec)


def decode_odometry_orientation(datas: Sequence[BytesLike]) -> tuple[np.ndarray, np.ndarray]:
    """nav_msgs/Odometry: (stamp_ns (N,), quaternion wxyz (N,4)) from CDR bytes.

    Layout: Header, string child_frame_id, PoseWithCovariance{Pose{Point, Quaternion}, ...}.
    """
    stamps = np.zeros(len(datas), dtype=np.int64)
    quats = np.zeros((len(datas), 4))
    ok = np.zeros(len(datas), dtype=bool)
    for i, d in enumerate(datas):
        try:
            c = _Cursor(d)
            c.take('i', 4)
            c.take('I', 4)
            c.string()
            c.string()
            c.align(8)
            off = c.off + 24
            if off + 32 > len(d):
                raise CdrError('truncated')
            sec, nsec = struct.unpack_from(c.fmt + 'iI', d, 4)
            x, y, z, w = struct.unpack_from(c.fmt + '4d', d, off)
            stamps[i] = sec * 1_000_000_000 + nsec
            quats[i] = (w, x, y, z)
            ok[i] = True
        except (CdrError, struct.error):
            continue
    return stamps[ok], quats[ok]


# ---------------------------------------------------------------------------------------------
# Exact serialized size from the type description (.json next to the .msg).
# rclpy's serialize_message() may return a buffer longer than the CDR data (trailing bytes of
# its size estimate); readers such as rosbags reject that, so bags we write from objects are
# trimmed to the exact size found by walking the data with the type description.
_PRIM_SIZE = {2: 1, 3: 1, 4: 2, 5: 2, 6: 4, 7: 4, 8: 8, 9: 8, 10: 4, 11: 8, 13: 1, 15: 1, 16: 1}
_STRINGS = {17, 19, 21}
_WSTRINGS = {18, 20, 22}


def _load_descriptions(msgtype: str) -> dict[str, Any]:
    pkg, name = msgdefs.split_type(msgtype)
    path = msgdefs._find(pkg, name, '.json')
    doc = json.loads(path.read_text(encoding='utf-8'))['type_description_msg']
    out = {doc['type_description']['type_name']: doc['type_description']['fields']}
    for ref in doc.get('referenced_type_descriptions', []):
        out[ref['type_name']] = ref['fields']
    return out


_DESC_CACHE: dict[str, dict[str, Any]] = {}


def _type_descriptions_cached(msgtype: str) -> dict[str, Any]:
    d = _DESC_CACHE.get(msgtype)
    if d is None:
        d = _DESC_CACHE[msgtype] = _load_descriptions(msgtype)
    return d


def cdr_size(buf: BytesLike, msgtype: str) -> int:
    """Exact length of the CDR data (header included) of one ``msgtype`` message in ``buf``."""
    msgtype = msgdefs.normalize_type(msgtype)
    descs = _type_descriptions_cached(msgtype)
    c = _Cursor(buf)

    def walk(typename: str) -> None:
        for f in descs[typename]:
            t = f['type']
            tid = t['type_id']
            base = tid % 48
            kind = tid // 48  # 0 single, 1 array, 2 bounded seq, 3 unbounded seq
            if kind == 0:
                count = 1
            elif kind == 1:
                count = int(t['capacity'])
            else:
                count = c.u32()
            if base == 1:
                for _ in range(count):
                    walk(t['nested_type_name'])
            elif base in _STRINGS:
                for _ in range(count):
                    n = c.u32()
                    c.off += n
            elif base in _WSTRINGS:
                for _ in range(count):
                    n = c.u32()
                    c.off += 4 * n
            elif base in _PRIM_SIZE:
                if count:
                    size = _PRIM_SIZE[base]
                    c.align(size)
                    c.off += size * count
            else:
                raise CdrError(f'unsupported field type id {tid} in {typename}')
            if c.off > c.end:
                raise CdrError('message truncated')

    walk(msgtype)
    return c.off
