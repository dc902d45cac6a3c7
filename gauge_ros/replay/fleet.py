"""Fleet replay: many bags, one summary row each, on a local process pool or a Dask cluster.

Each bag is replayed by :func:`gauge_ros.replay.replay` (the same pure function as a single
replay, so a row equals the single-bag result whatever the pool), and turned into one summary
row (:func:`summary_row`): sample count, duration, final attitude (paper eq. (1) R, as the
wxyz quaternion of the reference frame relative to its first-sample attitude and its angle),
the peak predicted body rate |omega| (eq. (31)), the largest stamp gap and the skipped
samples.  A bag that fails gives an ``error`` row with its one-line reason; the others go on.
A bag of several robots (one namespace each, :func:`gauge_ros.replay.inputs.bag_robots`)
gives one row per robot (:func:`split_robots`; column ``namespace``).

Where the work runs: :func:`run_serial` (this process), :func:`run_pool` (a local process
pool) or :func:`run_dask` (an existing ``dask.distributed`` scheduler: the workers open the
bags from a path they share, and only the rows travel back).  Rows come back in bag order.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import io
import math
import multiprocessing as mp
import os
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError, GaugeRosError
from gauge_ros.io import open_bag

from .csv_writer import write_csv_chunks
from .inputs import bag_robots
from .options import ReplayOptions
from .result import ReplayResult, Restart
from .stream import replay_chunks

SUMMARY_HEADER = [
    'bag',
    'namespace',
    'status',
    'message',
    'samples',
    'duration_s',
    'final_rotation_deg',
    'qw',
    'qx',
    'qy',
    'qz',
    'max_omega',
    'max_gap_s',
    'bad_samples',
    'imu',
    'L_norm',
    'bias_x',
    'bias_y',
    'bias_z',
    'gyro_rejected',
]
"""Columns of the fleet summary (one row per bag; numbers as Python's shortest repr).  The
IMU figures: ``imu`` the mode used (fuse, latch, off), ``L_norm`` |L| (N m s; the filter's
final L with fuse), and with fuse the final gyro bias (rad/s, IMU axes) and the gyro samples
rejected by the innovation gate (empty otherwise).  ``namespace``: the robot's, for a bag of
several robots or a replay with ``--namespace`` (empty otherwise)."""

BAG_SUFFIXES = ('.mcap', '.bag')
"""Loose single-file bags a directory search picks up (more formats join here)."""

_FUSION_COLUMNS = ('bias_x', 'bias_y', 'bias_z')

Row = dict[str, str]
RowCallback = Callable[[int, Row], None]
"""``on_row(index, row)``: called once per bag as its row arrives (any order)."""


@dataclass(frozen=True)
class FleetBag:
    """One bag of a fleet: ``path`` as found (what the row's ``bag`` column shows),
    ``name``, unique in the fleet, for its output files, and ``namespace``: the robot to
    replay in a bag of several ('' = the bag's only robot, or the options' namespace)."""

    path: str
    name: str
    namespace: str = ''


@dataclass
class FleetSummary:
    """The rows in bag order and how many failed."""

    rows: list[Row] = field(default_factory=list)

    @property
    def failed(self) -> int:
        """The bags whose row is not ``ok``."""
        return sum(r['status'] != 'ok' for r in self.rows)

    @property
    def samples(self) -> int:
        """Joint-state samples replayed, over all bags."""
        return sum(int(r['samples'] or 0) for r in self.rows)


# ------------------------------------------------------------------------------- finding bags
def is_bag_dir(d: Path) -> bool:
    """A rosbag2 directory: ``metadata.yaml``, or files laid out as ``<dir name>_<i>.mcap``
    (a bag whose recorder died before writing its metadata)."""
    if (d / 'metadata.yaml').is_file():
        return True
    return any(p.is_file() for p in d.glob(f'{d.name}_*.mcap'))


def search_bags(root: Path) -> Iterator[Path]:
    """Bags under the directory ``root`` (sorted): rosbag2 directories (not searched further)
    and loose single-file bags."""
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        dirnames.sort()
        keep = []
        for name in dirnames:
            sub = here / name
            if is_bag_dir(sub):
                yield sub
            else:
                keep.append(name)
        dirnames[:] = keep
        for name in sorted(filenames):
            if name.endswith(BAG_SUFFIXES):
                yield here / name


def _name(path: Path, root: Path) -> str:
    """Output name of a bag: its path below the search root, parts joined by ``__``, without
    a file suffix."""
    try:
        rel = path.relative_to(root)
    except ValueError:
        rel = Path(path.name)
    parts = list(rel.parts) or [path.name]
    for s in BAG_SUFFIXES:
        if parts[-1].endswith(s):
            parts[-1] = parts[-1][: -len(s)]
    return '__'.join(p for p in parts if p not in ('', '.', '..')) or 'bag'


def find_bags(paths: Sequence[str]) -> list[FleetBag]:
    """The bags named by ``paths``: a bag (rosbag2 directory or single file) as given, and a
    directory that is no bag searched for bags (rosbag2 directories and loose ``.mcap``
    files).  A path that does not exist is kept (its row says so).  Names are made unique
    (``-2``, ``-3``, ... on a clash).  Raises BadInputError when a directory holds no bag."""
    found: list[tuple[str, str]] = []
    for arg in paths:
        p = Path(arg)
        if p.is_dir() and not is_bag_dir(p):
            bags = list(search_bags(p))
            if not bags:
                raise BadInputError(f'no bags in {arg} (rosbag2 directories, .mcap or .bag files)')
            found += [(str(b), _name(b, p)) for b in bags]
        else:
            found.append((arg, _name(p, p.parent)))
    seen: dict[str, int] = {}
    out = []
    for path, name in found:
        k = seen.get(name, 0) + 1
        seen[name] = k
        out.append(FleetBag(path, name if k == 1 else f'{name}-{k}'))
    return out


def split_robots(bags: Sequence[FleetBag]) -> list[FleetBag]:
    """``bags`` with each bag of several robots (:func:`~gauge_ros.replay.inputs.bag_robots`:
    more than one namespace with joint states) replaced by one entry per robot, named
    ``<name>__<namespace>``; a bag that cannot be opened stays as it is (its row says why).

    Args:
        bags: the fleet (:func:`find_bags`).

    Returns:
        The entries to replay, in bag order, the robots of a bag in namespace order.
    """
    out: list[FleetBag] = []
    for b in bags:
        try:
            with open_bag(b.path) as reader:
                robots = bag_robots(reader)
        except Exception:  # the replay reports it, with its one-line reason
            robots = []
        if len(robots) < 2:
            out.append(b)
            continue
        for ns in robots:
            tag = ns.strip('/').replace('/', '__')
            out.append(FleetBag(b.path, f'{b.name}__{tag}', ns))
    return out


# ------------------------------------------------------------------------------- one bag
def _num(x: float) -> str:
    return repr(float(x))


class RowStats:
    """The summary row of a replay fed chunk by chunk (:meth:`add`; a whole-bag result is one
    chunk): sample count, first and last stamp, largest stamp gap, peak |omega|, final
    attitude, skipped samples and warnings -- what :func:`summary_row` prints."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget every chunk so far (a RESTART of the chunked replay)."""
        self.samples = 0
        self.first_ns = self.last_ns = self.max_gap_ns = 0
        self.max_omega = 0.0
        self.quaternion: FloatArray = np.array([1.0, 0.0, 0.0, 0.0])
        self.skipped: dict[str, int] = {}
        self.warnings: list[str] = []
        self.imu_mode = 'off'
        self.L_norm = 0.0
        self.fusion: dict[str, float] = {}

    def add(self, chunk: ReplayResult) -> None:
        """Take in the next chunk's samples (a whole-bag result is one chunk)."""
        stamp = chunk.stamp_ns
        if stamp.size == 0:
            return
        if self.samples == 0:
            self.first_ns = int(stamp[0])
            self.warnings = list(chunk.warnings)
        else:
            self.max_gap_ns = max(self.max_gap_ns, int(stamp[0]) - self.last_ns)
        if stamp.size > 1:
            self.max_gap_ns = max(self.max_gap_ns, int(np.diff(stamp).max()))
        self.last_ns = int(stamp[-1])
        self.samples += int(stamp.size)
        self.max_omega = max(self.max_omega, float(np.linalg.norm(chunk.omega, axis=1).max()))
        self.quaternion = chunk.quaternion[-1]
        self.imu_mode = chunk.imu_mode
        self.L_norm = float(np.linalg.norm(chunk.angular_momentum))
        self.fusion = chunk.fusion.final if chunk.fusion is not None else {}
        for k, v in chunk.skipped.items():
            self.skipped[k] = self.skipped.get(k, 0) + v

    def row(self, bag: str, namespace: str = '') -> Row:
        """``status`` ok; ``message``: the warnings and the skipped samples, '; '-joined.
        ``final_rotation_deg`` = 2 atan2(|q_vec|, |q_w|) of the final attitude (relative to
        the first sample); ``max_omega`` = max |omega| (rad/s) of the predicted body rate;
        ``max_gap_s`` = the largest step between consecutive stamps."""
        q = self.quaternion
        notes = list(self.warnings)
        if self.skipped:
            kinds = ', '.join(f'{k}={v}' for k, v in sorted(self.skipped.items()))
            notes.append(f'skipped {sum(self.skipped.values())} joint-state samples ({kinds})')
        angle = math.degrees(2.0 * math.atan2(float(np.linalg.norm(q[1:])), abs(float(q[0]))))
        return {
            'bag': bag,
            'namespace': namespace,
            'status': 'ok',
            'message': '; '.join(notes),
            'samples': str(self.samples),
            'duration_s': _num((self.last_ns - self.first_ns) * 1e-9),
            'final_rotation_deg': _num(angle),
            'qw': _num(q[0]),
            'qx': _num(q[1]),
            'qy': _num(q[2]),
            'qz': _num(q[3]),
            'max_omega': _num(self.max_omega),
            'max_gap_s': _num(self.max_gap_ns * 1e-9),
            'bad_samples': str(sum(self.skipped.values())),
            'imu': self.imu_mode,
            'L_norm': _num(self.L_norm),
            **{k: _num(self.fusion[k]) if self.fusion else '' for k in _FUSION_COLUMNS},
            'gyro_rejected': str(int(self.fusion['gyro_rejected'])) if self.fusion else '',
        }


def summary_row(bag: str, result: ReplayResult) -> Row:
    """The summary row of one replayed bag (:class:`RowStats` of the whole result)."""
    stats = RowStats()
    stats.add(result)
    return stats.row(bag)


def error_row(bag: str, message: str, namespace: str = '') -> Row:
    """The row of a bag that could not be replayed: status ``error`` and the one-line reason."""
    row = dict.fromkeys(SUMMARY_HEADER, '')
    row.update(bag=bag, namespace=namespace, status='error', message=' '.join(message.split()))
    return row


def replay_row(
    bag: str,
    name: str,
    options: ReplayOptions,
    label: str | None = None,
    out_dir: str | None = None,
    namespace: str = '',
) -> Row:
    """Replay one bag and return its summary row (what travels back from a worker).

    The replay runs in chunks (:func:`gauge_ros.replay.stream.replay_chunks`: bounded memory
    where the bag allows it, the same numbers as the whole-bag replay) and the CSV is written
    as they come.  Never raises for a bad bag: the row says why.

    Args:
        bag: the bag's path.
        name: the bag's output name, unique in the fleet.
        options: the replay's options.
        label: the row's ``bag`` column (default ``bag``).
        out_dir: where the worker writes ``<out_dir>/<name>.csv``; None: no file.
        namespace: the robot of a multi-robot bag ('' = ``options.namespace``).

    Returns:
        The summary row (:func:`summary_row`), or an :func:`error_row`.
    """
    shown = bag if label is None else label
    stats = RowStats()
    if namespace:
        options = replace(options, namespace=namespace)
    ns = options.namespace or ''

    def chunks() -> Iterator[ReplayResult | Restart]:
        for chunk in replay_chunks(bag, options):
            if isinstance(chunk, Restart):
                stats.reset()
            else:
                stats.add(chunk)
            yield chunk

    try:
        if out_dir:
            write_csv_chunks(chunks(), Path(out_dir) / f'{name}.csv')
        else:
            for _chunk in chunks():
                pass
        return stats.row(shown, ns)
    except GaugeRosError as exc:
        return error_row(shown, str(exc), ns)
    except Exception as exc:  # one bag's fault must not stop the fleet
        first = (str(exc).splitlines() or [''])[0]
        return error_row(shown, f'{type(exc).__name__}: {first}', ns)


# ------------------------------------------------------------------------------- where it runs
def _collect(n: int, rows: Iterator[tuple[int, Row]], on_row: RowCallback | None) -> FleetSummary:
    out: list[Row | None] = [None] * n
    for i, row in rows:
        out[i] = row
        if on_row is not None:
            on_row(i, row)
    return FleetSummary([r for r in out if r is not None])


def run_serial(
    bags: Sequence[FleetBag],
    options: ReplayOptions,
    on_row: RowCallback | None = None,
    *,
    out_dir: str | None = None,
) -> FleetSummary:
    """Every bag in this process, one after the other (``out_dir``: as :func:`replay_row`)."""
    return _collect(
        len(bags),
        (
            (i, replay_row(b.path, b.name, options, None, out_dir, b.namespace))
            for i, b in enumerate(bags)
        ),
        on_row,
    )


def run_pool(
    bags: Sequence[FleetBag],
    options: ReplayOptions,
    jobs: int,
    on_row: RowCallback | None = None,
    *,
    out_dir: str | None = None,
) -> FleetSummary:
    """The bags on a local pool of ``jobs`` worker processes (``jobs`` <= 1: :func:`run_serial`).

    Workers are fresh interpreters (``spawn``: nothing of this process, e.g. a ROS context, is
    inherited, and none outlives the pool) and take one bag at a time, in order.

    Args:
        bags: the bags (:func:`find_bags`).
        options: the replay's options, the same for every bag.
        jobs: worker processes (at most one per bag).
        on_row: ``on_row(index, row)`` as each row arrives.
        out_dir: where each worker writes ``<out_dir>/<name>.csv``; None: no files.

    Returns:
        The rows in bag order.
    """
    jobs = min(int(jobs), len(bags))
    if jobs <= 1:
        return run_serial(bags, options, on_row, out_dir=out_dir)
    with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context('spawn')) as pool:
        futures = {
            pool.submit(replay_row, b.path, b.name, options, None, out_dir, b.namespace): i
            for i, b in enumerate(bags)
        }

        def rows() -> Iterator[tuple[int, Row]]:
            for fut in cf.as_completed(futures):
                i = futures[fut]
                try:
                    yield i, fut.result()
                except Exception as exc:  # a dead worker: that bag's row
                    why = f'worker failed: {type(exc).__name__}'
                    yield i, error_row(bags[i].path, why, bags[i].namespace)

        return _collect(len(bags), rows(), on_row)


def run_dask(
    bags: Sequence[FleetBag],
    options: ReplayOptions,
    address: str,
    on_row: RowCallback | None = None,
    timeout_s: float | None = None,
    *,
    out_dir: str | None = None,
) -> FleetSummary:
    """The bags on the ``dask.distributed`` scheduler at ``address``.

    Each task replays one bag from its absolute path -- the workers must see the same files
    (a shared file system) -- and returns only the summary row (and writes its CSV under an
    ``out_dir`` the workers share).

    Args:
        bags: the bags (:func:`find_bags`).
        options: the replay's options, the same for every bag.
        address: the scheduler, ``tcp://host:8786``.
        on_row: ``on_row(index, row)`` as each row arrives.
        timeout_s: how long to try to reach the scheduler (None: Dask's
            ``distributed.comm.timeouts.connect``, 30 s by default).
        out_dir: where each worker writes ``<out_dir>/<name>.csv``; None: no files.

    Returns:
        The rows in bag order.

    Raises:
        BadInputError: dask.distributed is not installed, or the scheduler cannot be reached.
    """
    try:
        from distributed import Client, as_completed  # noqa: PLC0415 - optional heavy dependency
    except ImportError:
        raise BadInputError(
            '--dask needs dask.distributed (pip install "dask[distributed]")'
        ) from None
    shared_out = str(Path(out_dir).resolve()) if out_dir else None
    try:
        extra = {} if timeout_s is None else {'timeout': timeout_s}
        client = Client(address, **extra)  # the default client while it is open (as_completed)
    except (OSError, TimeoutError, ValueError) as exc:
        detail = ' '.join(str(exc).split()) or type(exc).__name__
        raise BadInputError(f'cannot reach the Dask scheduler at {address}: {detail}') from None
    run = uuid.uuid4().hex[:8]  # keys unique to this run: another client may share the cluster
    try:
        futures = [
            client.submit(
                replay_row,
                str(Path(b.path).absolute()),
                b.name,
                options,
                b.path,
                shared_out,
                b.namespace,
                key=f'gauge-ros-replay-{run}-{i}-{b.name}',
                pure=False,
            )
            for i, b in enumerate(bags)
        ]
        index = {f.key: i for i, f in enumerate(futures)}

        def rows() -> Iterator[tuple[int, Row]]:
            for fut in as_completed(futures):
                i = index[fut.key]
                try:
                    yield i, fut.result()
                except Exception as exc:  # a lost worker: that bag's row
                    why = f'worker failed: {type(exc).__name__}'
                    yield i, error_row(bags[i].path, why, bags[i].namespace)

        return _collect(len(bags), rows(), on_row)
    finally:
        client.close()


def write_summary(summary: FleetSummary, path: str | Path | None) -> str:
    """The summary as CSV text (SUMMARY_HEADER, one row per bag), also written to ``path``."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_HEADER, lineterminator='\n')
    w.writeheader()
    w.writerows(summary.rows)
    text = buf.getvalue()
    if path is not None:
        try:
            Path(path).write_text(text, encoding='utf-8')
        except OSError as exc:
            raise BadInputError(f'cannot write {path}: {exc.strerror}') from None
    return text
