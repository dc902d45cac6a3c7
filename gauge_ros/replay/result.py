"""What one offline replay produces: :class:`ReplayResult`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gauge_ros._typing import FloatArray, StampArray

from .quaternions import quaternion_angle_deg

if TYPE_CHECKING:
    from .imu import FusedImu


@dataclass
class ReplayResult:
    """Everything ``gauge-ros replay`` writes (arrays: first axis = joint-state sample).

    A plain value (no open files): what a fleet replay's per-bag summary row needs -- sample
    count, duration, final attitude, peak rates, largest stamp gap, skipped samples -- is
    derived from these fields.
    """

    stamp_ns: StampArray  # (N,) header stamps, int ns
    log_ns: StampArray  # (N,) log (receive) times of the same messages
    quaternion: FloatArray  # (N, 4) wxyz: reference frame relative to the first sample
    R: FloatArray  # (N, 3, 3)
    Omega: FloatArray  # (N, 3) gauge potential, reference frame
    omega: FloatArray  # (N, 3) predicted body angular velocity, reference frame
    locked_inertia: FloatArray  # (N, 3, 3)
    angular_momentum: FloatArray  # (3,) inertial (= first-sample reference frame)
    joint_names: list[str]
    reference_frame: str
    joint_states_topic: str
    velocity_source: str  # 'measured' or 'differentiated positions'
    skipped: dict[str, int] = field(default_factory=dict)  # kind -> count
    warnings: list[str] = field(default_factory=list)  # one line each
    imu_topic: str = ''
    gt_quaternion: FloatArray | None = None  # (N, 4) ground truth, same relative frame
    gt_topic: str = ''
    ignored_joints: dict[str, int] = field(default_factory=dict)  # not in the model -> samples
    imu_mode: str = 'off'  # 'fuse', 'latch' or 'off' (L = 0)
    fusion: FusedImu | None = None  # --imu fuse: the filter's L and bias per sample, counts

    @property
    def t(self) -> FloatArray:
        """Header stamps in seconds."""
        return np.asarray(self.stamp_ns * 1e-9, dtype=float)

    @property
    def n_samples(self) -> int:
        """N, the number of joint-state samples."""
        return int(self.stamp_ns.size)

    @property
    def error_deg(self) -> FloatArray | None:
        """Angle between predicted and ground-truth attitude (deg), when there is ground truth."""
        if self.gt_quaternion is None:
            return None
        return quaternion_angle_deg(self.quaternion, self.gt_quaternion)


class Restart:
    """Marker in a stream of chunk results (:func:`gauge_ros.replay.stream.replay_chunks`):
    the chunks before it are void, a whole-bag result follows."""


RESTART = Restart()
