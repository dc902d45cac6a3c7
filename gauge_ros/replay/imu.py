"""The angular momentum from the first IMU sample: L = R I^S (omega_imu + Omega) (eq. (31))."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gauge_ros._typing import FloatArray, StampArray
from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.fusion import SHAPE_RATE_NOISE, GyroFusion, imu_rotation
from gauge_ros.io.serde import deserialize

from .integration import SampledGauge

if TYPE_CHECKING:
    from gauge_ros.io import BagReader
    from gauge_ros.model import FreeFloatingModel


@dataclass
class ImuSample:
    """One IMU body rate: stamp (int ns; the log time when unset), omega (3,) in the axes of
    ``frame_id``."""

    stamp_ns: int
    omega: FloatArray
    frame_id: str


def first_imu_sample(reader: BagReader, topic: str) -> ImuSample | None:
    """The first message of ``topic`` that deserializes and has a finite angular velocity."""
    for rec in reader.messages(topic):
        try:
            m = deserialize(rec.data, rec.msgtype)
        except GaugeRosError:
            continue
        w = np.array([m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z])
        if np.isfinite(w).all():
            st = (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec) or rec.log_time
            return ImuSample(int(st), w, m.header.frame_id)
    return None


def imu_angular_momentum(
    reader: BagReader,
    topic: str,
    model: FreeFloatingModel,
    stamp_ns: StampArray,
    q: FloatArray,
    gauge: SampledGauge,
    warnings: list[str],
) -> FloatArray | None:
    """Inertial L from the first IMU sample of ``topic`` (None, with a warning, when there is
    no usable one): the body rate is taken at the nearest joint-state sample k, rotated from
    the IMU's frame into the reference frame, then L = R(t_k) I^S (omega_imu + Omega); R(t_k)
    itself depends on L, so it is solved by a few fixed-point rounds of the integration."""
    first = first_imu_sample(reader, topic)
    if first is None:
        warnings.append(f'{topic}: no usable IMU sample; assuming zero angular momentum')
        return None
    st, w, frame = first.stamp_ns, first.omega, first.frame_id
    k = int(np.argmin(np.abs(stamp_ns - st)))
    if abs(int(stamp_ns[k]) - st) > 50_000_000:
        warnings.append(
            f'{topic}: first IMU sample is {abs(int(stamp_ns[k]) - st) * 1e-9:.3f} s away '
            f'from the nearest joint state'
        )
    if frame and frame != model.reference_frame and frame in getattr(model, 'body_names', ()):
        try:
            U_imu = model.with_reference_frame(frame).reference_rotation(q[k])
            U_ref = model.reference_rotation(q[k])
            w = U_ref.T @ U_imu @ w  # IMU axes -> reference-frame axes
        except GaugeRosError:
            warnings.append(f'{topic}: cannot place IMU frame {frame!r}; using its rate as is')
    body_L: FloatArray = gauge.locked_inertia[k] @ (w + gauge.Omega[k])
    if k == 0:
        return body_L
    L = body_L
    head = gauge.head(k)
    for _ in range(4):  # R(t_k) depends on L: fixed point, converges fast for small t_k - t_0
        L = head.attitude(L)[-1] @ body_L
    return L


# ------------------------------------------------------------------------------ --imu fuse
IMU_MODES = ('fuse', 'latch', 'off')
"""``--imu``: fuse every gyro sample (:func:`fuse_imu`), latch L from the first one
(:func:`imu_angular_momentum`), or off (L = 0)."""

GYRO_NOISE_DENSITY = 9e-5
"""Default white gyro noise, rad/s/sqrt(Hz) (0.002 rad/s per sample at 500 Hz)."""

GYRO_BIAS_RANDOM_WALK = 1e-5
"""Default gyro bias random walk, rad/s/sqrt(s)."""

OUTLIER_NIS = 30.0
"""Gyro samples whose normalised innovation squared (chi^2, 3 dof) exceeds this are rejected."""


@dataclass
class ImuSeries:
    """Every usable IMU sample of a topic in stamp order: stamps (int ns; log time when unset),
    body rates (M, 3) in the axes of ``frame_id`` (the first sample's), and how many messages
    were unusable (undeserialisable or non-finite)."""

    stamp_ns: StampArray
    omega: FloatArray
    frame_id: str
    bad: int


def read_imu(reader: BagReader, topic: str) -> ImuSeries:
    """All IMU samples of ``topic`` with a finite angular velocity, sorted by stamp."""
    stamps: list[int] = []
    rates: list[list[float]] = []
    frame = ''
    bad = 0
    for rec in reader.messages(topic):
        try:
            m = deserialize(rec.data, rec.msgtype)
        except GaugeRosError:
            bad += 1
            continue
        av = m.angular_velocity
        w = [av.x, av.y, av.z]
        if not np.isfinite(w).all():
            bad += 1
            continue
        st = (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec) or rec.log_time
        if not stamps:
            frame = m.header.frame_id
        stamps.append(int(st))
        rates.append(w)
    stamp = np.asarray(stamps, dtype=np.int64)
    omega = np.asarray(rates, dtype=float).reshape(-1, 3)
    order = np.argsort(stamp, kind='stable')
    return ImuSeries(stamp[order], omega[order], frame, bad)


@dataclass
class FusedImu:
    """What :func:`fuse_imu` gives: R (N, 3, 3), omega (N, 3), the filter's L (N, 3, inertial)
    and gyro bias (N, 3, IMU axes) at every joint sample, and the counts: gyro samples used
    (``updates``), rejected by the innovation gate (``rejected``), used a little late
    (``late``), dropped (before the first joint sample, or unusable: ``dropped``); and whether
    the filter ended on its fallback for a URDF that is off (``model_error``, see
    :attr:`gauge_ros.estimation.fusion.GyroFusion.model_error`; the smoother: the gyro's
    attitude was kept), and which ran (``method``: 'filter' or 'smoother',
    :mod:`.smoother`)."""

    R: FloatArray
    omega: FloatArray
    angular_momentum: FloatArray
    bias: FloatArray
    updates: int
    rejected: int
    late: int
    dropped: int
    imu_link: str
    model_error: bool = False
    method: str = 'filter'  # 'filter' (causal, GyroFusion) or 'smoother' (whole-bag fit)

    @property
    def final(self) -> dict[str, float]:
        """The figures of a summary: |L|, final bias (x, y, z), rejected and used counts."""
        b = self.bias[-1]
        return {
            'L_norm': float(np.linalg.norm(self.angular_momentum[-1])),
            'bias_x': float(b[0]),
            'bias_y': float(b[1]),
            'bias_z': float(b[2]),
            'gyro_used': float(self.updates),
            'gyro_rejected': float(self.rejected),
        }


def imu_link_rotation(
    model: FreeFloatingModel, imu_link: str | None, frame_id: str
) -> tuple[FloatArray, str]:
    """``R_ri`` (IMU axes -> reference axes) and the link it is for: ``imu_link`` if given,
    else the IMU's ``frame_id`` when that is a link, else identity ('' : the reference
    frame).  Raises ModelError when the link is not rigidly attached to the reference frame
    (:func:`gauge_ros.estimation.fusion.imu_rotation`)."""
    link = imu_link or (frame_id if frame_id in getattr(model, 'body_names', ()) else '')
    if not link or link == model.reference_frame:
        return np.eye(3), link
    return imu_rotation(model, link), link


def fuse_imu(
    imu: ImuSeries,
    t0_ns: int,
    stamp_ns: StampArray,
    gauge: SampledGauge,
    R_ri: FloatArray,
    imu_link: str,
    gyro_noise_density: float = GYRO_NOISE_DENSITY,
    gyro_bias_random_walk: float = GYRO_BIAS_RANDOM_WALK,
    outlier_nis: float | None = OUTLIER_NIS,
    shape_rate_noise: float | None = None,
) -> FusedImu:
    """The error-state Kalman filter :class:`gauge_ros.estimation.fusion.GyroFusion` over the
    bag: every joint sample is a gauge prediction (Omega, I^S, paper eq. (31)), every gyro
    sample a correction of R, L and the bias, in stamp order (a gyro sample at the stamp of a
    joint sample comes after it).  R starts at I at the first joint sample; L comes from the
    first gyro sample (eq. (31)).  The IMU rate for the per-sample noise is the median of the
    stamp steps.  Gyro samples before the first joint sample are dropped (counted).
    ``shape_rate_noise``: the filter's model-error hypothesis (None: its default; 0: none)."""
    t_js = (stamp_ns - t0_ns) * 1e-9
    keep = imu.stamp_ns >= stamp_ns[0]
    t_imu = (imu.stamp_ns[keep] - t0_ns) * 1e-9
    z = imu.omega[keep]
    steps = np.diff(imu.stamp_ns)
    steps = steps[steps > 0]
    rate = 1e9 / float(np.median(steps)) if steps.size else 1.0
    fu = GyroFusion(
        gyro_noise_density,
        gyro_bias_random_walk,
        imu_rate=rate,
        imu_rotation=R_ri,
        outlier_nis=outlier_nis,
        shape_rate_noise=SHAPE_RATE_NOISE if shape_rate_noise is None else shape_rate_noise,
    )
    N = t_js.size
    R = np.empty((N, 3, 3))
    omega = np.empty((N, 3))
    L = np.zeros((N, 3))
    b = np.zeros((N, 3))
    # time order: the gyro samples before t_k, the joint sample at t_k, those at t_k
    before = np.searchsorted(t_imu, t_js, side='left')
    upto = np.searchsorted(t_imu, t_js, side='right')
    used = 0  # gyro samples applied so far

    def gyro_until(stop: int) -> None:
        nonlocal used
        for i in range(used, stop):
            fu.gyro(float(t_imu[i]), z[i])
        used = max(used, stop)

    Om, I = gauge.Omega, gauge.locked_inertia
    for k in range(N):
        gyro_until(int(before[k]))
        fu.gauge(float(t_js[k]), Om[k], I[k])
        gyro_until(int(upto[k]))
        R[k] = fu.R
        omega[k] = fu.omega
        L[k] = fu.angular_momentum
        b[k] = fu.bias
    return FusedImu(
        R,
        omega,
        L,
        b,
        fu.updates,
        fu.rejected,
        fu.late,
        int((~keep).sum()) + imu.bad + (t_imu.size - used),
        imu_link,
        fu.model_error,
    )
