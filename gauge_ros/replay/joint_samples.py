"""The joint-state samples of a bag in the model's shape coordinates q (and qdot), cleaned.

:func:`joint_samples` runs four steps, each a function here:

1. :func:`decode` -- the topic's CDR bytes as numpy arrays, one group per message layout
   (:func:`gauge_ros.io.cdr.decode_joint_states`); unparsable messages are counted;
2. :func:`match_layouts` -- each layout's names mapped onto the model's joint order
   (:func:`gauge_ros.model.joints.match_joint_names`), one gather per layout; joint names not
   in the model are ignored with a warning (as robot_state_publisher does; refused with
   ``strict_joints``); layouts with repeated names, mismatched array lengths, no model joints
   (or a model joint renamed) are counted and skipped, and so are samples with a NaN/inf among
   the values they carry;
3. :func:`merge_layouts` -- the layouts in arrival order, joints a message does not name filled
   from the previous messages (robots that split joint states over several publishers), else
   held at neutral (positions) or zero (velocities);
4. :func:`clean_stamps` -- unset stamps replaced by the log time, sorted by stamp, repeated
   stamps reduced to the last message (merged parts are reported, true duplicates counted).

Every skipped sample is counted under its kind in ``skipped``; everything else worth telling
is one line in ``warnings``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gauge_ros._typing import FloatArray, StampArray
from gauge_ros.errors import BadInputError
from gauge_ros.io.cdr import JointStateBatch, JointStateGroup, decode_joint_states
from gauge_ros.model.joints import match_joint_names

if TYPE_CHECKING:
    from gauge_ros.io import BagReader
    from gauge_ros.model import FreeFloatingModel


@dataclass
class JointSamples:
    """Joint-state samples in stamp order, model joint order (q (N, n), qdot (N, n) or None
    when the messages carry no velocities)."""

    stamp_ns: StampArray
    log_ns: StampArray
    q: FloatArray
    qdot: FloatArray | None
    skipped: dict[str, int]
    warnings: list[str]
    ignored_joints: dict[str, int] = field(default_factory=dict)  # name -> samples naming it


@dataclass
class _Layout:
    """The usable samples of one message layout, already in the model's joint order (NaN where
    the layout does not name a joint)."""

    stamp_ns: StampArray
    log_ns: StampArray
    q: FloatArray
    qdot: FloatArray | None
    complete: bool = False  # every model joint named, every value finite: nothing to fill


@dataclass
class _Series:
    """All samples in one time order; ``layout`` = index of the layout each came from."""

    stamp_ns: StampArray
    log_ns: StampArray
    q: FloatArray
    qdot: FloatArray | None
    layout: StampArray

    def take(self, sel: StampArray | np.ndarray) -> _Series:
        """The samples at ``sel`` (an index order or a boolean mask); itself for a mask that
        keeps every sample (no copy of the (N, n) arrays)."""
        if sel.dtype == bool and sel.all():
            return self
        return _Series(
            self.stamp_ns[sel],
            self.log_ns[sel],
            self.q[sel],
            None if self.qdot is None else self.qdot[sel],
            self.layout[sel],
        )


def count(skipped: dict[str, int], kind: str, n: int = 1) -> None:
    """Add ``n`` skipped samples of ``kind`` (nothing when n is 0)."""
    if n:
        skipped[kind] = skipped.get(kind, 0) + int(n)


def _names_line(names: list[str]) -> str:
    """The first six names, and how many more."""
    return ', '.join(names[:6]) + (f' (+{len(names) - 6} more)' if len(names) > 6 else '')


def forward_fill(a: FloatArray, default: FloatArray) -> FloatArray:
    """Rows in time order; NaN entries take the last finite value above them (else ``default``)."""
    bad = ~np.isfinite(a)
    if not bad.any():
        return a
    idx = np.where(bad, 0, np.arange(a.shape[0])[:, None])
    np.maximum.accumulate(idx, axis=0, out=idx)
    filled = a[idx, np.arange(a.shape[1])]
    first_ok = np.isfinite(a).argmax(axis=0)
    never = ~np.asarray(np.isfinite(a).any(axis=0))
    rows = np.arange(a.shape[0])[:, None]
    before = (rows < first_ok[None, :]) | never[None, :]
    return np.asarray(np.where(before, np.broadcast_to(default, a.shape), filled), dtype=float)


def decode(
    reader: BagReader, topic: str, skipped: dict[str, int]
) -> tuple[StampArray, JointStateBatch]:
    """Step 1: log times and the decoded messages of ``topic``; unparsable ones counted."""
    log_ns, datas = reader.read_topic(topic)
    batch = decode_joint_states(datas)
    count(skipped, 'undecodable', len(batch.bad))
    return log_ns, batch


def _gather(
    g: JointStateGroup, log_ns: StampArray, n: int, src: list[int], dst: list[int]
) -> tuple[_Layout | None, int]:
    """One layout's samples in model order, and how many carried a NaN/inf (skipped)."""
    k = len(g.index)
    identity = src == dst == list(range(n)) and g.position.shape[1] == n

    def in_model_order(a: FloatArray) -> FloatArray:
        # joints a message does not name stay NaN here (filled in merge_layouts); in model
        # order already: the decoded array itself (nothing below writes into it)
        if identity:
            return np.asarray(a, dtype=float)
        out = np.full((k, n), np.nan)
        out[:, dst] = a[:, src]
        return out

    cols = slice(None) if identity else dst
    q = in_model_order(g.position)
    qd = None
    bad = ~np.isfinite(q[:, cols]).all(axis=1)
    if g.velocity.shape[1]:
        qd = in_model_order(g.velocity)
        bad |= ~np.isfinite(qd[:, cols]).all(axis=1)
    n_bad = int(bad.sum())
    if n_bad == k:
        return None, n_bad
    if n_bad == 0:  # every sample usable: no copy of the (k, n) arrays
        return _Layout(g.stamp_ns, log_ns[g.index], q, qd, complete=identity), 0
    good = ~bad
    return (
        _Layout(g.stamp_ns[good], log_ns[g.index][good], q[good], None if qd is None else qd[good]),
        n_bad,
    )


def _is_renamed(known: frozenset[int], clean: list[frozenset[int]]) -> bool:
    """Whether a layout naming unknown joints beside the model joints ``known`` looks like a
    misnamed joint rather than an extra one: some layout without unknown names carries every
    joint of ``known`` and more (the unknown name stands in place of a model joint)."""
    return any(known < c for c in clean)


def match_layouts(
    batch: JointStateBatch,
    log_ns: StampArray,
    model: FreeFloatingModel,
    skipped: dict[str, int],
    strict: bool = False,
    ignored: dict[str, int] | None = None,
) -> tuple[list[_Layout], list[str]]:
    """Step 2: every usable layout in the model's joint order, and the unknown joint names
    seen (sorted).  Skipped kinds: duplicate_joint_names, length_mismatch, unknown_joint,
    no_model_joint (whole layouts), nan (single samples).

    Joint names not in the model: as robot_state_publisher does, they are ignored and the
    layout is used for the model joints it names (``ignored[name]`` += its samples), unless
    ``strict`` (then the layout is skipped as ``unknown_joint``, as it is when it names no model
    joint, or when the unknown name stands in place of a model joint that another layout of
    the topic carries: :func:`_is_renamed`)."""
    index = {name: i for i, name in enumerate(model.joint_names)}
    ignore = set(getattr(model, 'ignore_joints', ()) or ())
    n = len(index)
    layouts: list[_Layout] = []
    unknown_seen: set[str] = set()
    matched: list[tuple[JointStateGroup, list[int], list[int], list[str]]] = []
    for g in batch.groups:
        k = len(g.index)
        names = list(g.names)
        if len(set(names)) != len(names):
            count(skipped, 'duplicate_joint_names', k)
            continue
        if g.position.shape[1] != len(names) or g.velocity.shape[1] not in (0, len(names)):
            count(skipped, 'length_mismatch', k)
            continue
        matched.append((g, *match_joint_names(index, names, ignore)))
    clean = [frozenset(dst) for _g, _src, dst, unknown in matched if not unknown]
    for g, src, dst, unknown in matched:
        k = len(g.index)
        if unknown and (strict or not dst or _is_renamed(frozenset(dst), clean)):
            count(skipped, 'unknown_joint', k)
            unknown_seen.update(unknown)
            continue
        if not dst:
            count(skipped, 'no_model_joint', k)
            continue
        layout, n_nan = _gather(g, log_ns, n, src, dst)
        count(skipped, 'nan', n_nan)
        if layout is not None:
            layouts.append(layout)
            if ignored is not None:
                for name in unknown:
                    ignored[name] = ignored.get(name, 0) + int(layout.stamp_ns.size)
    return layouts, sorted(unknown_seen)


def ignored_joints_line(ignored: dict[str, int]) -> str:
    """The one-line warning for joints not in the model that were ignored (names, how many
    joints and samples)."""
    names = sorted(ignored)
    samples = max(ignored.values())
    return (
        f'ignoring {len(names)} joint{"s" * (len(names) != 1)} not in the robot model '
        f'(in {samples} samples; --strict-joints refuses them): {_names_line(names)}'
    )


def merge_layouts(
    layouts: list[_Layout], model: FreeFloatingModel, topic: str, warnings: list[str]
) -> _Series:
    """Step 3: all layouts in arrival (log time) order; a joint a message does not name takes
    its value from the last message that did (forward fill), else neutral / zero velocity.
    Velocities are kept only when every layout has them."""
    with_vel = all(p.qdot is not None for p in layouts)
    if not with_vel and any(p.qdot is not None for p in layouts):
        warnings.append('some joint states carry no velocities: differentiating positions for all')
    qdots = [p.qdot for p in layouts if p.qdot is not None]

    def joined(parts: list[np.ndarray]) -> np.ndarray:
        return parts[0] if len(parts) == 1 else np.concatenate(parts)  # one layout: no copy

    s = _Series(
        joined([p.stamp_ns for p in layouts]),
        joined([p.log_ns for p in layouts]),
        joined([p.q for p in layouts]),
        joined(qdots) if with_vel else None,
        np.concatenate([np.full(p.stamp_ns.size, i) for i, p in enumerate(layouts)]),
    )
    if s.log_ns.size > 1 and np.any(np.diff(s.log_ns) < 0):
        s = s.take(np.argsort(s.log_ns, kind='stable'))
    if len(layouts) == 1 and layouts[0].complete:
        return s  # no joint to fill (the checks below would find nothing)
    never = ~np.isfinite(s.q).any(axis=0)
    if never.any():
        names = [model.joint_names[i] for i in np.flatnonzero(never)]
        warnings.append(f'model joints never in {topic} (held at neutral): {_names_line(names)}')
    s.q = forward_fill(s.q, np.asarray(model.neutral(), dtype=float))
    if s.qdot is not None:
        s.qdot = forward_fill(s.qdot, np.zeros(s.q.shape[1]))
    return s


def clean_stamps(s: _Series, skipped: dict[str, int], warnings: list[str]) -> _Series:
    """Step 4: stamp order, one sample per stamp.  Unset stamps (0) take the log time;
    out-of-order stamps are sorted (counted in a warning); of repeated stamps the last message
    is kept (with split publishers it carries the joints of all parts, filled in step 3) and
    the others are counted as ``duplicate_stamp`` (or reported as merged parts)."""
    zero = s.stamp_ns == 0
    if zero.any():
        s.stamp_ns = np.where(zero, s.log_ns, s.stamp_ns)
        warnings.append(
            f'{int(zero.sum())} joint states without a header stamp: using their log time'
        )
    backwards = int((np.diff(s.stamp_ns) < 0).sum()) if s.stamp_ns.size > 1 else 0
    if backwards:
        s = s.take(np.argsort(s.stamp_ns, kind='stable'))
        warnings.append(f'{backwards} joint states arrived out of stamp order (sorted by stamp)')
    stamp, layout = s.stamp_ns, s.layout
    dup = np.zeros(stamp.size, dtype=bool)
    merged = np.zeros(stamp.size, dtype=bool)
    if stamp.size > 1:
        dup[:-1] = stamp[:-1] == stamp[1:]
        merged[:-1] = dup[:-1] & (layout[:-1] != layout[1:])
    count(skipped, 'duplicate_stamp', int((dup & ~merged).sum()))
    if merged.any():
        warnings.append(
            f'{int(merged.sum())} partial joint states merged with the next one of '
            f'the same stamp (joints split over messages)'
        )
    return s.take(~dup)


def joint_samples(
    reader: BagReader, topic: str, model: FreeFloatingModel, strict_joints: bool = False
) -> JointSamples:
    """Decode, map, merge, clean and sort the joint states of ``topic`` for ``model``.
    Joint names not in the model are ignored with a warning unless ``strict_joints``
    (:func:`match_layouts`).

    Raises BadInputError (one line) when no sample is usable or fewer than two remain."""
    skipped: dict[str, int] = {}
    warnings: list[str] = []
    ignored: dict[str, int] = {}
    log_ns, batch = decode(reader, topic, skipped)
    layouts, unknown = match_layouts(batch, log_ns, model, skipped, strict_joints, ignored)
    if ignored:
        warnings.append(ignored_joints_line(ignored))
    if unknown:
        warnings.append(f'joint names not in the model: {_names_line(unknown)}')
    if not layouts:
        detail = ', '.join(f'{v} {k}' for k, v in sorted(skipped.items())) or 'no messages'
        raise BadInputError(
            f'no usable joint-state sample on {topic} ({detail})'
            + (f'; unknown joints: {", ".join(unknown[:6])}' if unknown else '')
        )
    s = clean_stamps(merge_layouts(layouts, model, topic, warnings), skipped, warnings)
    if s.stamp_ns.size < 2:
        raise BadInputError(
            f'only {s.stamp_ns.size} usable joint-state sample on {topic}: need at least 2'
        )
    return JointSamples(s.stamp_ns, s.log_ns, s.q, s.qdot, skipped, warnings, ignored)
