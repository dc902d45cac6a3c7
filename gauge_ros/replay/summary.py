"""The one-line summary ``gauge-ros replay`` prints."""

from __future__ import annotations

import math

import numpy as np

from .result import ReplayResult


def summary_line(result: ReplayResult, n_samples: int | None = None) -> str:
    """Samples and topic, velocity source, reference frame, net rotation, |L| (with an IMU;
    the filter's final L with ``--imu fuse``, then its gyro count, final bias, rejections) and
    the largest error against the ground truth (when the bag has it).  ``n_samples``: the count
    to print when ``result`` is the last chunk of a chunked replay."""
    ang = math.degrees(2 * math.acos(min(1.0, abs(float(result.quaternion[-1, 0])))))
    n = result.n_samples if n_samples is None else n_samples
    parts = [
        f'{n} samples from {result.joint_states_topic}',
        f'{result.velocity_source} velocities',
        f'reference {result.reference_frame}',
        f'net rotation {ang:.4f} deg',
    ]
    if result.imu_topic:
        parts.append(f'|L| {np.linalg.norm(result.angular_momentum):.4g} from {result.imu_topic}')
    fu = result.fusion
    if fu is not None:
        b = ', '.join(f'{x:.3g}' for x in fu.bias[-1])
        if fu.method == 'smoother':
            verdict = (
                'the URDF disagrees with the gyro: the gyro attitude, bias unknown'
                if fu.model_error
                else 'the URDF agrees with the gyro'
            )
            parts.append(
                f'fused {fu.updates} gyro samples (whole-bag fit of L and bias [{b}] rad/s; '
                f'{verdict})'
            )
        else:
            parts.append(
                f'fused {fu.updates} gyro samples (final bias [{b}] rad/s, {fu.rejected} '
                'rejected by the innovation gate)'
            )
    err = result.error_deg
    if err is not None:
        parts.append(f'max error vs {result.gt_topic} {err.max():.3g} deg')
    return ', '.join(parts)
