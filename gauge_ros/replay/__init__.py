"""Offline replay: re-run the gauge estimation on a recorded bag (pure; no ROS node).

``replay(bag, options) -> ReplayResult`` computes; the writers turn a result into files.

Computation (what is read, then what is computed):

* :mod:`.inputs`        -- topic choice, the robot model (``--urdf`` or ``robot_description``)
* :mod:`.joint_samples` -- joint states -> cleaned (q, qdot) in model order (:func:`joint_samples`)
* :mod:`.imu`           -- ``--imu latch``: L from the first IMU sample (paper eq. (31));
  ``--imu fuse``: every gyro sample through :class:`gauge_ros.estimation.fusion.GyroFusion`
* :mod:`.ground_truth`  -- recorded ``sim/ground_truth`` relative to the first sample
* :mod:`.shape`         -- (q, qdot) at the RKMK4 mid-steps from the shape interpolant
* :mod:`.centroidal`    -- Omega = (I^S)^-1 L^S (eq. (15)) and I^S, one evaluation per sample
* :mod:`.integration`   -- RKMK4 attitude from Omega at the samples and mid-steps (the
  mid-steps exact or from a local cubic of the samples: ``--midpoints``)
* :mod:`.causal`        -- ``--midpoints causal``: the live node's streaming estimate over the bag
  in log order (:class:`gauge_ros.estimation.stream.JointStateStream`)
* :mod:`.quaternions`   -- wxyz rows (continuous sign), angle between attitudes
* :mod:`.pipeline`      -- :func:`replay`, the entry point
* :mod:`.options`       -- :class:`ReplayOptions`, what :func:`replay` reads and how
* :mod:`.result`        -- :class:`ReplayResult`

Outputs: :mod:`.csv_writer` (``write_csv``, ``write_csv_chunks``), :mod:`.bag_writer`
(``write_bag``), :mod:`.plot` (``write_plot``), :mod:`.summary` (``summary_line``).

Many bags: :mod:`.stream` (``replay_chunks``: the same replay in chunks, bounded memory) and
:mod:`.fleet` (find bags, one summary row each, on a local pool or a Dask cluster).
"""

from __future__ import annotations

from .aliases import ProgressCallback
from .bag_writer import REPLAY_PREFIX, write_bag
from .centroidal import gauge_series, pinocchio_series
from .csv_writer import CSV_HEADER, write_csv
from .inputs import IMU, JOINT_STATE, ODOMETRY, STRING, load_model, pick_topic
from .joint_samples import JointSamples, joint_samples
from .options import ReplayOptions
from .pipeline import replay
from .plot import write_plot
from .quaternions import continuous_quaternions, quaternion_angle_deg
from .result import ReplayResult
from .shape import shape_midpoints
from .summary import summary_line

__all__ = [
    'CSV_HEADER',
    'IMU',
    'JOINT_STATE',
    'ODOMETRY',
    'REPLAY_PREFIX',
    'STRING',
    'JointSamples',
    'ProgressCallback',
    'ReplayOptions',
    'ReplayResult',
    'continuous_quaternions',
    'gauge_series',
    'joint_samples',
    'load_model',
    'pick_topic',
    'pinocchio_series',
    'quaternion_angle_deg',
    'replay',
    'shape_midpoints',
    'summary_line',
    'write_bag',
    'write_csv',
    'write_plot',
]
