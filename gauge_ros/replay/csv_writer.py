"""``--csv``: one row per joint-state sample."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TextIO

import numpy as np

from gauge_ros.errors import BadInputError

from .result import ReplayResult, Restart

CSV_HEADER = ['t', 'qw', 'qx', 'qy', 'qz', 'omega_x', 'omega_y', 'omega_z', 'wx', 'wy', 'wz']
GROUND_TRUTH_HEADER = ['gt_qw', 'gt_qx', 'gt_qy', 'gt_qz', 'err_deg']
FUSION_HEADER = ['bias_x', 'bias_y', 'bias_z', 'L_x', 'L_y', 'L_z']
"""``--imu fuse``: the filter's gyro bias (rad/s, IMU axes) and inertial L (N m s) per row."""


def _header(result: ReplayResult) -> list[str]:
    head = list(CSV_HEADER)
    if result.gt_quaternion is not None and result.error_deg is not None:
        head += GROUND_TRUTH_HEADER
    if result.fusion is not None:
        head += FUSION_HEADER
    return head


def _rows(result: ReplayResult) -> str:
    """The rows of ``result`` as CSV text (``t`` exact to the nanosecond, the rest ``%.12g``)."""
    cols = [result.quaternion, result.Omega, result.omega]
    err = result.error_deg
    if result.gt_quaternion is not None and err is not None:
        cols += [result.gt_quaternion, err[:, None]]
    if result.fusion is not None:
        cols += [result.fusion.bias, result.fusion.angular_momentum]
    data = np.concatenate(cols, axis=1) + 0.0  # + 0.0: no '-0' in the file
    sec = result.stamp_ns // 1_000_000_000
    nsec = result.stamp_ns % 1_000_000_000
    ncol = data.shape[1]
    fmt = '%d.%09d' + ',%.12g' * ncol + '\n'
    rows = np.empty((data.shape[0], ncol + 2), dtype=object)
    rows[:, 0] = sec
    rows[:, 1] = nsec
    rows[:, 2:] = data
    return ''.join(fmt % tuple(r) for r in rows.tolist())


def write_csv(result: ReplayResult, path: str | Path) -> int:
    """One row per sample in stamp order: CSV_HEADER, then gt_q*/err_deg with ground truth,
    then bias_*/L_* with ``--imu fuse`` (``t`` exact to the nanosecond, the rest ``%.12g``).
    Returns the number of rows."""
    return write_csv_chunks([result], path)


def write_csv_chunks(chunks: Iterable[ReplayResult | Restart], path: str | Path) -> int:
    """:func:`write_csv` of a chunked replay (:func:`gauge_ros.replay.stream.replay_chunks`),
    written as the chunks arrive: the file is created with the first chunk (header from it),
    starts over on RESTART, and is removed when the replay fails.  Returns the number of rows."""
    n, header = 0, False
    fh: TextIO | None = None
    try:
        for chunk in chunks:
            if isinstance(chunk, Restart):
                if fh is not None:
                    fh.seek(0)
                    fh.truncate()
                n, header = 0, False
                continue
            if fh is None:
                fh = open(path, 'w', encoding='ascii', newline='')
            if not header:
                fh.write(','.join(_header(chunk)) + '\n')
                header = True
            fh.write(_rows(chunk))
            n += chunk.n_samples
    except OSError as exc:
        _discard(fh, path)
        raise BadInputError(f'cannot write {path}: {exc.strerror}') from None
    except BaseException:
        _discard(fh, path)
        raise
    if fh is not None:
        fh.close()
    return n


def _discard(fh: TextIO | None, path: str | Path) -> None:
    """Close and remove a CSV this writer created (a replay that failed leaves no file)."""
    if fh is not None:
        fh.close()
        Path(path).unlink(missing_ok=True)
