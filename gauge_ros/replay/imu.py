"""The angular momentum from the first IMU sample: L = R I^S (omega_imu + Omega) (eq. (31))."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gauge_ros.errors import GaugeRosError

from .aliases import FloatArray, IntArray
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
    from gauge_ros.io.serde import deserialize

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
    stamp_ns: IntArray,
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
