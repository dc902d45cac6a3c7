"""Ground truth from the bag (a simulator's ``sim/ground_truth`` Odometry of the root link),
as the reference frame's attitude relative to the first joint-state sample."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gauge_ros._typing import FloatArray, StampArray
from gauge_ros.io.cdr import decode_odometry_orientation

from .quaternions import continuous_quaternions

if TYPE_CHECKING:
    from gauge_ros.io import BagReader
    from gauge_ros.model import FreeFloatingModel


def ground_truth(
    reader: BagReader, topic: str, model: FreeFloatingModel, stamp_ns: StampArray, q: FloatArray
) -> FloatArray | None:
    """Quaternions wxyz (N, 4) at the joint stamps: the root link's recorded orientation,
    slerped to the stamps (held at the ends), composed with the root -> reference-frame
    rotation at q, then taken relative to the first sample.  None when fewer than two usable
    poses."""
    from scipy.spatial.transform import Rotation, Slerp  # noqa: PLC0415 - scipy: start-up time

    _, datas = reader.read_topic(topic)
    gst, gq = decode_odometry_orientation(datas)
    ok = np.isfinite(gq).all(axis=1) & (np.linalg.norm(gq, axis=1) > 0.5)
    gst, gq = gst[ok], gq[ok]
    if gst.size < 2:
        return None
    order = np.argsort(gst, kind='stable')
    gst, gq = gst[order], gq[order]
    keep = np.concatenate([[True], np.diff(gst) > 0])
    gst, gq = gst[keep], gq[keep]
    rot = Rotation.from_quat(gq[:, [1, 2, 3, 0]])
    t_rel = (gst - gst[0]) * 1e-9
    ts = np.clip((stamp_ns - gst[0]) * 1e-9, t_rel[0], t_rel[-1])
    R_root = Slerp(t_rel, rot)(ts).as_matrix()
    if model.reference_frame != model.root_link:
        U = np.array([model.reference_rotation(qk) for qk in q])
        R_root = R_root @ U
    R_rel = np.einsum('ji,njk->nik', R_root[0], R_root)
    return continuous_quaternions(R_rel)
