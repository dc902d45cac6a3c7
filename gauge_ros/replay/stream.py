"""Replay in chunks of samples, in bounded memory: :func:`replay_chunks`.

The same computation as :func:`gauge_ros.replay.replay` -- the shape interpolant at the RKMK4
mid-steps, one centroidal evaluation per sample and mid-step (paper eq. (15), Omega =
(I^S)^-1 L^S), the RKMK4 attitude on SO(3) at L = 0 (eq. (35), omega = -Omega) -- done
``chunk_steps`` samples at a time, carrying across chunks what a step needs from the one
before: the previous sample (for the mid-step between chunks), its attitude R (the product
of step exponentials goes on from it; chunks hold a multiple of 64 steps, the blocks of
:func:`gauge_ros.replay.integration.compose_blocked`, so every block and re-projection falls on
the same steps) and its quaternion sign.  Each chunk comes
out as a :class:`ReplayResult` for its samples, equal, value for value, to those rows of the
whole-bag result; writers consume chunks (:func:`gauge_ros.replay.csv_writer.write_csv_chunks`,
the fleet summary row).

What streams: a bag whose joint states need no whole-bag step -- one message layout per chunk
naming every model joint with positions and velocities, every value finite, header stamps set
and strictly increasing in arrival order, I^S regular everywhere -- and no IMU (L = 0; or
``imu='off'``) and no ground truth; ``midpoints='connection'`` (the default) and ``'spline'``
stream too (their local cubic reaches one sample into the next chunk, read ahead).  Anything
else (skipped samples, out-of-order or repeated stamps, positions only: a global spline, an
IMU: L couples the whole integration, ground truth: a slerp over the whole topic) falls back
to the whole-bag :func:`replay`: the generator then yields :data:`RESTART` -- forget the
chunks so far -- and one whole-bag result.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from gauge_ros._typing import FloatArray, StampArray
from gauge_ros.errors import GaugeRosError
from gauge_ros.io import BagReader, open_bag
from gauge_ros.io.cdr import decode_joint_states

from .aliases import ProgressCallback
from .centroidal import connection_series, gauge_series
from .inputs import IMU, ODOMETRY, joint_states_and_model, pick_topic
from .integration import MIDPOINTS, cubic_midpoints, free_attitude
from .joint_samples import match_layouts
from .options import ReplayOptions
from .pipeline import replay
from .quaternions import continuous_quaternions
from .result import RESTART, ReplayResult, Restart
from .shape import shape_midpoints

if TYPE_CHECKING:
    from gauge_ros.model import FreeFloatingModel

CHUNK_STEPS = 64 * 256
"""Samples per chunk (a multiple of 64: the SO(3) re-projection period of the composition)."""


class _NotStreamable(Exception):
    """The bag needs a whole-bag step (see the module docstring)."""


@dataclass
class _Carry:
    """What the next chunk needs from the last sample of the previous one."""

    t0_ns: int  # first stamp of the bag: t = (stamp - t0) * 1e-9 as in the whole-bag replay
    stamp_ns: int
    q: FloatArray
    qdot: FloatArray
    Omega: FloatArray
    R: FloatArray
    sign: float  # sign the continuous quaternion series gave the last row
    hist_ns: StampArray  # the last (up to 3) stamps so far, ending with stamp_ns ...
    hist_Omega: FloatArray  # ... and their Omega: the local cubic of --midpoints spline
    hist_A: FloatArray  # ... and their connection A: the local cubic of --midpoints connection


Sample = tuple[StampArray, StampArray, FloatArray, FloatArray]
"""(stamp_ns, log_ns, q, qdot) of consecutive samples."""


def _with_next(chunks: Iterator[Sample]) -> Iterator[tuple[Sample, Sample | None]]:
    """Each chunk with the one after it (None for the last): the mid-step cubic of a chunk's
    last step reaches one sample into the next chunk."""
    prev: Sample | None = None
    for c in chunks:
        if prev is not None:
            yield prev, c
        prev = c
    if prev is not None:
        yield prev, None


def _samples(
    reader: BagReader, topic: str, model: FreeFloatingModel, size: int, strict: bool = False
) -> Iterator[tuple[StampArray, StampArray, FloatArray, FloatArray]]:
    """(stamp_ns, log_ns, q, qdot) of ``size`` samples at a time (the last chunk shorter), in
    arrival order, checked to need no whole-bag cleaning.  The messages come from
    :meth:`gauge_ros.io.BagReader.topic_batches` (no Python object per message)."""

    def flush(log_ns: StampArray, datas: list[bytes]) -> Sample:
        batch = decode_joint_states(datas)
        skipped: dict[str, int] = {}
        if batch.bad:
            raise _NotStreamable
        ignored: dict[str, int] = {}
        layouts, unknown = match_layouts(batch, log_ns, model, skipped, strict, ignored)
        if skipped or unknown or ignored or len(layouts) != 1:
            raise _NotStreamable
        lay = layouts[0]
        if lay.qdot is None or lay.stamp_ns.size != len(datas) or not np.isfinite(lay.q).all():
            raise _NotStreamable
        return lay.stamp_ns, lay.log_ns, lay.q, lay.qdot

    times: list[StampArray] = []
    datas: list[bytes] = []
    first = True
    for t, d in reader.topic_batches(topic):
        times.append(t)
        datas.extend(d)
        while len(datas) >= size + first:  # the first chunk: one sample more (no step before it)
            n = size + first
            log_ns = times[0] if len(times) == 1 else np.concatenate(times)
            yield flush(log_ns[:n], datas[:n])
            times = [log_ns[n:]]
            del datas[:n]
            first = False
    if datas:
        yield flush(times[0] if len(times) == 1 else np.concatenate(times), datas)


def _cubic_mid(
    model: FreeFloatingModel,
    t0: int,
    stamp: StampArray,
    Y: FloatArray,
    carry: _Carry | None,
    lookahead: Sample | None,
    which: str,
) -> FloatArray:
    """The chunk's mid-step values of ``Y`` (``which``: 'Omega' or the connection 'A') from
    the local cubic (:func:`.integration.cubic_midpoints`) over the carried last samples, the
    chunk and the next chunk's first sample: the rows the whole-bag series has around these
    steps, so the same bits."""
    rows_ns, rows_Y = [stamp], [Y]
    first = 0
    if carry is not None:
        rows_ns.insert(0, carry.hist_ns)
        rows_Y.insert(0, carry.hist_Omega if which == 'Omega' else carry.hist_A)
        first = carry.hist_ns.size - 1  # the step from the carried sample
    if lookahead is not None:
        la_stamp, _la_log, la_q, la_qd = lookahead
        la_Om, _la_I, la_ok, la_A = connection_series(model, la_q[:1], la_qd[:1])
        if not la_ok.all() or la_stamp[0] <= stamp[-1]:
            raise _NotStreamable
        rows_ns.append(la_stamp[:1])
        rows_Y.append(la_Om if which == 'Omega' else la_A)
    T = np.concatenate(rows_ns)
    last = first + stamp.size - (carry is None)
    return cubic_midpoints(np.asarray((T - t0) * 1e-9, float), np.concatenate(rows_Y), first, last)


def _chunk_result(
    model: FreeFloatingModel,
    topic: str,
    warnings: list[str],
    stamp: StampArray,
    log_ns: StampArray,
    q: FloatArray,
    qdot: FloatArray,
    carry: _Carry | None,
    lookahead: Sample | None = None,
    midpoints: str = 'connection',
) -> tuple[ReplayResult, _Carry]:
    """One chunk: Omega, I^S at its samples and mid-steps (exact, or with ``midpoints=
    'spline'`` from the local cubic, which reaches into ``lookahead``, the next chunk), the
    RKMK4 attitude from the carried R, quaternions continuing the carried sign."""
    if stamp.size == 0 or np.any(stamp == 0) or np.any(np.diff(stamp) <= 0):
        raise _NotStreamable
    if carry is not None and stamp[0] <= carry.stamp_ns:
        raise _NotStreamable
    t0 = int(stamp[0]) if carry is None else carry.t0_ns
    Om, I, ok, A = connection_series(model, q, qdot)
    if carry is not None:  # the previous sample opens this chunk's first step
        st_all = np.concatenate([[carry.stamp_ns], stamp])
        q_all = np.concatenate([carry.q[None], q])
        qd_all = np.concatenate([carry.qdot[None], qdot])
        Om_all = np.concatenate([carry.Omega[None], Om])
        R0, sign = carry.R, carry.sign
    else:
        st_all, q_all, qd_all, Om_all = stamp, q, qdot, Om
        R0, sign = np.eye(3), 1.0
    t = (st_all - t0) * 1e-9
    if midpoints == 'spline':
        if not ok.all():
            raise _NotStreamable
        Omm = _cubic_mid(model, t0, stamp, Om, carry, lookahead, 'Omega')
        okm = np.ones(Omm.shape[0], dtype=bool)
    elif midpoints == 'connection':
        if not ok.all():
            raise _NotStreamable
        _qd, _qm, qdm = shape_midpoints(t, q_all, qd_all)
        A_mid = _cubic_mid(model, t0, stamp, A, carry, lookahead, 'A')
        Omm = np.einsum('kij,kj->ki', A_mid, qdm)
        okm = np.ones(Omm.shape[0], dtype=bool)
    else:
        _qd, qm, qdm = shape_midpoints(t, q_all, qd_all)
        Omm, _Im, okm = gauge_series(model, qm, qdm)
    if not ok.all() or not okm.all():
        raise _NotStreamable
    if not (np.isfinite(Om).all() and np.isfinite(Omm).all()):
        raise _NotStreamable
    R_all = free_attitude(t, Om_all, Omm, R0)
    quat_all = continuous_quaternions(R_all)
    if carry is not None:  # row 0 is the carried sample: drop it, continue its sign
        R, quat = R_all[1:], sign * quat_all[1:]
    else:
        R, quat = R_all, quat_all
    if not np.isfinite(quat).all():
        raise _NotStreamable
    local_last = float(np.sign(quat_all[-1] @ continuous_quaternions(R_all[-1:])[0]))
    result = ReplayResult(
        stamp_ns=stamp,
        log_ns=log_ns,
        quaternion=quat,
        R=R,
        Omega=Om,
        omega=-Om,
        locked_inertia=I,
        angular_momentum=np.zeros(3),
        joint_names=list(model.joint_names),
        reference_frame=model.reference_frame,
        joint_states_topic=topic,
        velocity_source='measured',
        skipped={},
        warnings=list(warnings),
    )
    last = (q[-1].copy(), qdot[-1].copy(), Om[-1].copy(), R[-1].copy())
    hist_ns = stamp[-3:] if carry is None else np.concatenate([carry.hist_ns, stamp])[-3:]
    hist_Om = Om[-3:] if carry is None else np.concatenate([carry.hist_Omega, Om])[-3:]
    hist_A = A[-3:] if carry is None else np.concatenate([carry.hist_A, A])[-3:]
    nxt = _Carry(
        t0, int(stamp[-1]), *last, sign * local_last, hist_ns.copy(), hist_Om.copy(), hist_A.copy()
    )
    return result, nxt


def replay_chunks(
    bag: str | Path,
    options: ReplayOptions | None = None,
    *,
    chunk_steps: int = CHUNK_STEPS,
    progress: ProgressCallback | Literal[False] | None = None,
) -> Iterator[ReplayResult | Restart]:
    """:func:`gauge_ros.replay.replay` of ``bag`` as a stream of per-chunk results.

    Memory is bounded by the chunk where the bag streams (module docstring), else
    :data:`RESTART` and the whole-bag result follow.

    Args:
        bag: a rosbag2 directory or a single .mcap file.
        options: the replay's options (:class:`.options.ReplayOptions`; None: the defaults).
        chunk_steps: samples per chunk (rounded down to a multiple of 64, at least 64).
        progress: ``progress(done, total)``: samples done of the topic's message count, after
            every chunk (the whole-bag replay's own calls after a fallback); None or False:
            not called.

    Yields:
        One :class:`ReplayResult` per chunk, or :data:`RESTART` and the whole-bag result.

    Raises:
        GaugeRosError: what :func:`gauge_ros.replay.replay` raises.
    """
    opts = ReplayOptions() if options is None else options
    on_progress = progress if callable(progress) else None
    size = max(64, int(chunk_steps) // 64 * 64)
    streamed = 0
    try:
        with open_bag(bag) as reader:
            for chunk in _stream(reader, opts, size, on_progress):
                streamed += 1
                yield chunk
            return
    except (_NotStreamable, GaugeRosError):
        pass  # the whole-bag replay decides (and raises the same one-line error)
    if streamed:
        yield RESTART
    yield replay(bag, opts, progress=progress)


def _stream(
    reader: BagReader,
    opts: ReplayOptions,
    size: int,
    on_progress: ProgressCallback | None,
) -> Iterator[ReplayResult]:
    """The chunks of :func:`replay_chunks` while the bag streams; raises _NotStreamable
    where it needs a whole-bag step."""
    warnings = list(reader.warnings)
    topic, model = joint_states_and_model(reader, opts)
    if opts.midpoints not in MIDPOINTS:
        raise _NotStreamable  # the whole-bag replay names the choices
    if (
        opts.imu != 'off'
        and opts.imu_topic != ''
        and pick_topic(reader, opts.imu_topic, IMU, 'imu', 'IMU', False, opts.namespace)
    ):
        raise _NotStreamable
    gt = pick_topic(reader, None, ODOMETRY, 'ground_truth', 'ground truth', False, opts.namespace)
    if gt and 'ground_truth' in gt:
        raise _NotStreamable
    carry: _Carry | None = None
    total = max(1, reader.topics[topic].message_count)
    done = 0
    for (stamp, log_ns, q, qdot), nxt in _with_next(
        _samples(reader, topic, model, size, opts.strict_joints)
    ):
        if carry is None and stamp.size < 2:
            raise _NotStreamable
        chunk, carry = _chunk_result(
            model, topic, warnings, stamp, log_ns, q, qdot, carry, nxt, opts.midpoints
        )
        done += chunk.n_samples
        if on_progress is not None:
            on_progress(min(done, total - 1), total)
        yield chunk
    if on_progress is not None:
        on_progress(total, total)
    if carry is None:
        raise _NotStreamable
