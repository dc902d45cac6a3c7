"""``--plot``: predicted attitude (and ground truth) and Omega over time, as a PNG."""

from __future__ import annotations

from pathlib import Path

from gauge_ros.errors import BadInputError

from .result import ReplayResult


def write_plot(result: ReplayResult, path: str | Path) -> None:
    """Predicted attitude (and ground truth when the bag has it) plus Omega over time."""
    import matplotlib  # noqa: PLC0415 - matplotlib in a leaf path

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415 - matplotlib in a leaf path

    t = (result.stamp_ns - result.stamp_ns[0]) * 1e-9
    step = max(1, len(t) // 4000)
    ts = t[::step]
    gt, err = result.gt_quaternion, result.error_deg
    nrow = 3 if gt is not None else 2
    fig, axes = plt.subplots(nrow, 1, figsize=(10, 3.0 * nrow), sharex=True)
    ax = axes[0]
    for i, (lab, c) in enumerate(zip(('qw', 'qx', 'qy', 'qz'), ('k', 'r', 'g', 'b'))):
        ax.plot(ts, result.quaternion[::step, i], c, label=f'{lab} predicted')
        if gt is not None:
            ax.plot(ts, gt[::step, i], c + '--', lw=1, label=f'{lab} ground truth')
    ax.set_ylabel('attitude (quaternion)')
    ax.set_title(f'{result.reference_frame}: predicted attitude relative to the first sample')
    ax.legend(ncol=4, fontsize=7)
    ax = axes[1]
    for i, (lab, c) in enumerate(zip(('x', 'y', 'z'), ('r', 'g', 'b'))):
        ax.plot(ts, result.Omega[::step, i], c, label=f'Omega_{lab}')
    ax.set_ylabel('Omega (rad/s)')
    ax.legend(fontsize=7)
    if err is not None:
        ax = axes[2]
        ax.plot(ts, err[::step], 'k')
        ax.set_ylabel('error (deg)')
    axes[-1].set_xlabel('t (s) from the first sample')
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise BadInputError(f'cannot write {path}: {exc.strerror}') from None
    finally:
        plt.close(fig)
