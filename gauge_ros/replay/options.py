"""The options of one offline replay, as one value: :class:`ReplayOptions`.

:func:`gauge_ros.replay.replay`, :func:`gauge_ros.replay.stream.replay_chunks` and every bag of
a fleet replay (:mod:`.fleet`) take the same frozen dataclass, so an option is named once and
travels to a worker process as one picklable value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from gauge_ros.errors import BadInputError

from .imu import GYRO_BIAS_RANDOM_WALK, GYRO_NOISE_DENSITY, IMU_MODES
from .integration import MIDPOINTS

REPLAY_MIDPOINTS = (*MIDPOINTS, 'causal')
"""``midpoints`` of :func:`gauge_ros.replay.replay`: the whole-bag modes of
:data:`.integration.MIDPOINTS` and ``causal``, the live node's streaming estimate
(:mod:`.causal`)."""


@dataclass(frozen=True)
class ReplayOptions:
    """How to replay a bag (every field has the CLI's default).

    Attributes:
        urdf: URDF file or robot name; None: the bag's ``robot_description``.
        joint_states_topic: None: the JointState topic (``*joint_states`` preferred).
        imu_topic: None: the Imu topic if any; ``''``: none (L = 0).
        reference_frame: None: the URDF root link.
        strict_joints: refuse joint states naming joints the model lacks (instead of
            ignoring those names with a warning).
        imu: ``'fuse'``: every gyro sample corrects R, L and the gyro bias
            (:func:`.imu.fuse_imu`); ``'latch'``: L from the first IMU sample (paper eq. (31));
            ``'off'``: L = 0; None: ``'fuse'`` when the bag has an IMU topic, ``'latch'`` when
            its IMU link is not rigidly attached to the reference frame, else off.
        gyro_noise_density: gyro white noise (rad/s/sqrt(Hz)) of the fuse filter.
        gyro_bias_random_walk: gyro bias random walk (rad/s^2/sqrt(Hz)) of the fuse filter.
        imu_link: the link the IMU is mounted on; None: from the messages' ``frame_id``.
        midpoints: ``'connection'`` (default): the RKMK4 mid-step Omega = A qdot from the
            local cubic of the connection A(q) and the shape interpolant's joint velocity
            (:func:`.integration.connection_midpoints`: one centroidal map per sample, as
            accurate as ``'exact'``); ``'exact'``: one more centroidal map per mid-step
            (:func:`.pipeline.sample_gauge`); ``'spline'``: Omega from the local cubic
            through the sample values (blind to the joint increment between samples: 5-300x
            less accurate); ``'causal'``: what the live gauge
            node computes, the messages in log order through its streaming joint path
            (:mod:`.causal`), with the node's filter defaults where an option is not given.
        namespace: the robot of a multi-robot bag (``r1``: ``/r1/joint_states``,
            ``/r1/robot_description``, ``/r1/imu``...); None: the bag's only robot.
    """

    urdf: str | None = None
    joint_states_topic: str | None = None
    imu_topic: str | None = None
    reference_frame: str | None = None
    strict_joints: bool = False
    imu: str | None = None
    gyro_noise_density: float = GYRO_NOISE_DENSITY
    gyro_bias_random_walk: float = GYRO_BIAS_RANDOM_WALK
    imu_link: str | None = None
    midpoints: str = 'connection'
    namespace: str | None = None

    def check(self) -> None:
        """Raise BadInputError (one line) for a ``midpoints`` or ``imu`` not in the choices, or
        a gyro noise figure that is not a finite number >= 0."""
        if self.midpoints not in REPLAY_MIDPOINTS:
            choices = ', '.join(REPLAY_MIDPOINTS)
            raise BadInputError(f'--midpoints must be one of {choices}, not {self.midpoints!r}')
        if self.imu is not None and self.imu not in IMU_MODES:
            raise BadInputError(f'--imu must be one of {", ".join(IMU_MODES)}, not {self.imu!r}')
        for name in ('gyro_noise_density', 'gyro_bias_random_walk'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise BadInputError(f'{name} must be a finite number >= 0, got {v!r}')

    def node_fusion(self) -> dict[str, Any]:
        """The filter options given to the causal replay's imu stage: only those that differ
        from replay's defaults, so the node's own defaults apply otherwise (replay's fuse
        defaults differ: 9e-5 against the node's 1e-4 gyro noise density)."""
        given = (
            ('gyro_noise_density', self.gyro_noise_density, GYRO_NOISE_DENSITY),
            ('gyro_bias_random_walk', self.gyro_bias_random_walk, GYRO_BIAS_RANDOM_WALK),
            ('imu_link', self.imu_link or '', ''),
        )
        return {k: v for k, v, default in given if v != default}
