"""``--csv``: one row per joint-state sample."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gauge_ros.errors import BadInputError

from .result import ReplayResult

CSV_HEADER = ['t', 'qw', 'qx', 'qy', 'qz', 'omega_x', 'omega_y', 'omega_z', 'wx', 'wy', 'wz']
GROUND_TRUTH_HEADER = ['gt_qw', 'gt_qx', 'gt_qy', 'gt_qz', 'err_deg']


def write_csv(result: ReplayResult, path: str | Path) -> int:
    """One row per sample in stamp order: CSV_HEADER, then gt_q*/err_deg with ground truth
    (``t`` exact to the nanosecond, the rest ``%.12g``).  Returns the number of rows."""
    cols = [result.quaternion, result.Omega, result.omega]
    header = list(CSV_HEADER)
    err = result.error_deg
    if result.gt_quaternion is not None and err is not None:
        cols += [result.gt_quaternion, err[:, None]]
        header += GROUND_TRUTH_HEADER
    data = np.concatenate(cols, axis=1) + 0.0  # + 0.0: no '-0' in the file
    sec = result.stamp_ns // 1_000_000_000
    nsec = result.stamp_ns % 1_000_000_000
    ncol = data.shape[1]
    fmt = '%d.%09d' + ',%.12g' * ncol + '\n'
    rows = np.empty((data.shape[0], ncol + 2), dtype=object)
    rows[:, 0] = sec
    rows[:, 1] = nsec
    rows[:, 2:] = data
    try:
        with open(path, 'w', encoding='ascii', newline='') as fh:
            fh.write(','.join(header) + '\n')
            fh.write(''.join(fmt % tuple(r) for r in rows.tolist()))
    except OSError as exc:
        raise BadInputError(f'cannot write {path}: {exc.strerror}') from None
    return int(data.shape[0])
