"""Offline replay: re-run the gauge estimation on a recorded bag (pure; no ROS node).

From the joint-state samples of a bag and a robot model, predict the attitude ``R(t)`` of the
reference frame (relative to its attitude at the first sample), the gauge potential
``Omega = (I^S)^-1 L^S = A(q) qdot`` (paper eq. (15)) and the body angular velocity
``omega = (I^S)^-1 R^T L - Omega`` (eq. (31); ``omega = -Omega`` at L = 0, eq. (35)), by
integrating ``dR/dt = R [omega]x`` with the gauge core's RKMK4 scheme (4th order on SO(3):
:func:`gauge_ros.gauge.attitude.rkmk4_increments` at L = 0, ``integrate_shape_path``
otherwise), Omega evaluated exactly at every sample and every mid-step.

Pipeline, batched for speed: the bag's JointState CDR bytes are decoded as numpy arrays
(:func:`gauge_ros.io.cdr.decode_joint_states`), mapped to the model's joint order with one
gather per message layout, cleaned (NaN, mismatched lengths, unknown joints, duplicate and
out-of-order stamps are counted and skipped or sorted; joints split over several messages are
merged), the mid-step shapes come from the cubic Hermite interpolant of (q, qdot) -- or a
quintic spline when the messages carry no velocities -- then one centroidal evaluation per
sample and mid-step (one ``pinocchio.ccrba`` each, checked against
:meth:`FreeFloatingModel.gauge_terms`) and one integration.  The first IMU sample, if any,
sets the angular momentum ``L = R I^S (omega_imu + Omega)``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field

import numpy as np

from gauge_ros.errors import BadInputError, DegenerateInertiaError, GaugeRosError, ModelError
from gauge_ros.io import BagReader
from gauge_ros.io.cdr import decode_joint_states, decode_odometry_orientation

JOINT_STATE = 'sensor_msgs/msg/JointState'
IMU = 'sensor_msgs/msg/Imu'
STRING = 'std_msgs/msg/String'
ODOMETRY = 'nav_msgs/msg/Odometry'
CSV_HEADER = ['t', 'qw', 'qx', 'qy', 'qz', 'omega_x', 'omega_y', 'omega_z', 'wx', 'wy', 'wz']


@dataclass
class ReplayResult:
    """Everything ``gauge-ros replay`` writes (arrays: first axis = joint-state sample)."""

    stamp_ns: np.ndarray  # (N,) header stamps, int ns
    log_ns: np.ndarray  # (N,) log (receive) times of the same messages
    quaternion: np.ndarray  # (N, 4) wxyz: reference frame relative to the first sample
    R: np.ndarray  # (N, 3, 3)
    Omega: np.ndarray  # (N, 3) gauge potential, reference frame
    omega: np.ndarray  # (N, 3) predicted body angular velocity, reference frame
    locked_inertia: np.ndarray  # (N, 3, 3)
    angular_momentum: np.ndarray  # (3,) inertial (= first-sample reference frame)
    joint_names: list
    reference_frame: str
    joint_states_topic: str
    velocity_source: str  # 'measured' or 'differentiated positions'
    skipped: dict = field(default_factory=dict)  # kind -> count
    warnings: list = field(default_factory=list)  # one line each
    imu_topic: str = ''
    gt_quaternion: np.ndarray | None = None  # (N, 4) ground truth, same relative frame
    gt_topic: str = ''

    @property
    def t(self) -> np.ndarray:
        """Header stamps in seconds."""
        return self.stamp_ns * 1e-9

    @property
    def n_samples(self) -> int:
        return int(self.stamp_ns.size)

    @property
    def error_deg(self) -> np.ndarray | None:
        """Angle between predicted and ground-truth attitude (deg), when there is ground truth."""
        if self.gt_quaternion is None:
            return None
        return quaternion_angle_deg(self.quaternion, self.gt_quaternion)


def quaternion_angle_deg(qa, qb) -> np.ndarray:
    """Rotation angle (deg) of qb^-1 qa for rows of wxyz quaternions, accurate near zero
    (2 atan2(|vec|, |w|) of the relative quaternion, not arccos of a dot product)."""
    wa, va = qa[:, 0], qa[:, 1:]
    wb, vb = qb[:, 0], -qb[:, 1:]  # conjugate of qb
    w = wb * wa - np.sum(vb * va, axis=1)
    v = wb[:, None] * va + wa[:, None] * vb + np.cross(vb, va)
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w)))


class Progress:
    """A one-line progress bar on stderr when it is a terminal (silent otherwise)."""

    def __init__(self, total: int, label: str, stream=None, enabled=None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.total = max(1, int(total))
        self.label = label
        self._last = -1

    def update(self, done: int):
        if not self.enabled:
            return
        pct = int(100 * done / self.total)
        if pct != self._last:
            self._last = pct
            bar = '#' * (pct // 4)
            self.stream.write(f'\r{self.label} [{bar:<25}] {pct:3d}%')
            self.stream.flush()

    def close(self):
        if self.enabled:
            self.update(self.total)
            self.stream.write('\n')
            self.stream.flush()


# ---------------------------------------------------------------------------------- inputs
def _pick_topic(reader, explicit, msgtype, prefer, what, required=True):
    if explicit:
        cands = [explicit, '/' + explicit.lstrip('/')]
        for c in cands:
            if c in reader.topics:
                t = reader.topics[c]
                if t.type != msgtype:
                    raise BadInputError(f'topic {c} is {t.type}, not {msgtype}')
                return c
        raise BadInputError(
            f'no topic {explicit} in the bag (topics: {", ".join(sorted(reader.topics))})'
        )
    found = [n for n, t in reader.topics.items() if t.type == msgtype and t.message_count > 0]
    if not found:
        if required:
            have = ', '.join(f'{n} [{t.type}]' for n, t in sorted(reader.topics.items())) or 'none'
            raise BadInputError(f'no {what} ({msgtype}) topic in the bag (topics: {have})')
        return ''
    found.sort(key=lambda n: (not n.rstrip('/').endswith(prefer), n))
    return found[0]


def load_model(reader, urdf=None, reference_frame=None):
    """The robot model: ``urdf`` (file or robot name) or the bag's robot_description."""
    from gauge_ros.model import FreeFloatingModel

    if urdf:
        from gauge_ros.model.robots import resolve_robot

        path = resolve_robot(urdf)
        return FreeFloatingModel.from_urdf_file(path, reference_frame), f'{path}'
    topic = ''
    for n, t in reader.topics.items():
        if t.type == STRING and n.rstrip('/').endswith('robot_description') and t.message_count:
            topic = n
            break
    if not topic:
        raise BadInputError('the bag has no robot_description; pass the model with --urdf FILE')
    from gauge_ros.io.serde import deserialize

    xml = None
    for rec in reader.messages(topic):
        xml = deserialize(rec.data, rec.msgtype).data  # the last description wins (as live)
    try:
        model = FreeFloatingModel.from_urdf_string(xml)
    except ModelError as exc:
        raise ModelError(
            f'robot_description in the bag is not usable ({exc}); pass --urdf FILE'
        ) from None
    if reference_frame:
        model = model.with_reference_frame(reference_frame)  # ModelError names the links
    return model, f'{topic} in the bag'


def _forward_fill(a, default):
    """Rows in time order; NaN entries take the last finite value above them (else ``default``)."""
    bad = ~np.isfinite(a)
    if not bad.any():
        return a
    idx = np.where(bad, 0, np.arange(a.shape[0])[:, None])
    np.maximum.accumulate(idx, axis=0, out=idx)
    filled = a[idx, np.arange(a.shape[1])]
    first_ok = np.isfinite(a).argmax(axis=0)
    never = ~np.isfinite(a).any(axis=0)
    rows = np.arange(a.shape[0])[:, None]
    before = (rows < first_ok[None, :]) | never[None, :]
    return np.where(before, np.broadcast_to(default, a.shape), filled)


@dataclass
class JointSamples:
    stamp_ns: np.ndarray
    log_ns: np.ndarray
    q: np.ndarray
    qdot: np.ndarray | None
    skipped: dict
    warnings: list


def _count(skipped, kind, n=1):
    if n:
        skipped[kind] = skipped.get(kind, 0) + int(n)


def joint_samples(reader, topic, model) -> JointSamples:
    """Decode, map, clean and sort the joint states of ``topic`` for ``model``."""
    from gauge_ros.model.joints import match_joint_names

    log_ns, datas = reader.read_topic(topic)
    batch = decode_joint_states(datas)
    skipped: dict = {}
    warnings: list = []
    _count(skipped, 'undecodable', len(batch.bad))
    names_model = list(model.joint_names)
    index = {n: i for i, n in enumerate(names_model)}
    ignore = set(getattr(model, 'ignore_joints', ()) or ())
    neutral = np.asarray(model.neutral(), dtype=float)
    n = len(names_model)
    parts = []
    unknown_seen = set()
    missing_seen = set()
    for g in batch.groups:
        k = len(g.index)
        names = list(g.names)
        if len(set(names)) != len(names):
            _count(skipped, 'duplicate_joint_names', k)
            continue
        if g.position.shape[1] != len(names) or g.velocity.shape[1] not in (0, len(names)):
            _count(skipped, 'length_mismatch', k)
            continue
        src, dst, unknown = match_joint_names(index, names, ignore)
        if unknown:
            _count(skipped, 'unknown_joint', k)
            unknown_seen.update(unknown)
            continue
        if not dst:
            _count(skipped, 'no_model_joint', k)
            continue
        # joints a message does not name are NaN here and filled below from earlier messages
        # (robots that split joint_states over several publishers), else held at neutral
        q = np.full((k, n), np.nan)
        q[:, dst] = g.position[:, src]
        qd = None
        if g.velocity.shape[1]:
            qd = np.full((k, n), np.nan)
            qd[:, dst] = g.velocity[:, src]
        # a NaN/inf among the values a message does carry: the sample is skipped
        bad = ~np.isfinite(g.position[:, src]).all(axis=1)
        if g.velocity.shape[1]:
            bad |= ~np.isfinite(g.velocity[:, src]).all(axis=1)
        _count(skipped, 'nan', int(bad.sum()))
        good = ~bad
        if good.any():
            parts.append(
                (
                    g.stamp_ns[good],
                    log_ns[g.index][good],
                    q[good],
                    None if qd is None else qd[good],
                    np.full(int(good.sum()), len(parts)),
                )
            )
    if unknown_seen:
        u = sorted(unknown_seen)
        warnings.append(
            f'joint names not in the model: {", ".join(u[:6])}'
            + (f' (+{len(u) - 6} more)' if len(u) > 6 else '')
        )
    if not parts:
        detail = ', '.join(f'{v} {k}' for k, v in sorted(skipped.items())) or 'no messages'
        raise BadInputError(
            f'no usable joint-state sample on {topic} ({detail})'
            + (f'; unknown joints: {", ".join(sorted(unknown_seen)[:6])}' if unknown_seen else '')
        )
    stamp = np.concatenate([p[0] for p in parts])
    logt = np.concatenate([p[1] for p in parts])
    q = np.concatenate([p[2] for p in parts])
    with_vel = all(p[3] is not None for p in parts)
    qd = np.concatenate([p[3] for p in parts]) if with_vel else None
    grp = np.concatenate([p[4] for p in parts])
    if not with_vel and any(p[3] is not None for p in parts):
        warnings.append('some joint states carry no velocities: differentiating positions for all')
    # arrival order, then fill the joints a message did not name from the previous messages
    order = np.argsort(logt, kind='stable')
    stamp, logt, q, grp = stamp[order], logt[order], q[order], grp[order]
    qd = qd[order] if qd is not None else None
    never = ~np.isfinite(q).any(axis=0)
    if never.any():
        m = [names_model[i] for i in np.flatnonzero(never)]
        warnings.append(
            f'model joints never in {topic} (held at neutral): {", ".join(m[:6])}'
            + (f' (+{len(m) - 6} more)' if len(m) > 6 else '')
        )
    q = _forward_fill(q, neutral)
    if qd is not None:
        qd = _forward_fill(qd, np.zeros(n))
    # unset stamps: the receive time
    zero = stamp == 0
    if zero.any():
        stamp = np.where(zero, logt, stamp)
        warnings.append(
            f'{int(zero.sum())} joint states without a header stamp: using their log time'
        )
    # stamp order: arrival order first, then sort by stamp; count what was out of order
    backwards = int((np.diff(stamp) < 0).sum()) if stamp.size > 1 else 0
    order = np.argsort(stamp, kind='stable')
    stamp, logt, q, grp = stamp[order], logt[order], q[order], grp[order]
    qd = qd[order] if qd is not None else None
    if backwards:
        warnings.append(f'{backwards} joint states arrived out of stamp order (sorted by stamp)')
    # repeated stamps: keep the last message of a stamp (with split publishers it carries the
    # joints of all parts, filled above); the others are counted as skipped
    dup = np.zeros(stamp.size, dtype=bool)
    merged = np.zeros(stamp.size, dtype=bool)
    if stamp.size > 1:
        dup[:-1] = stamp[:-1] == stamp[1:]
        merged[:-1] = dup[:-1] & (grp[:-1] != grp[1:])
    _count(skipped, 'duplicate_stamp', int((dup & ~merged).sum()))
    if merged.any():
        warnings.append(
            f'{int(merged.sum())} partial joint states merged with the next one of '
            f'the same stamp (joints split over messages)'
        )
    keep = ~dup
    stamp, logt, q = stamp[keep], logt[keep], q[keep]
    qd = qd[keep] if qd is not None else None
    if stamp.size < 2:
        raise BadInputError(
            f'only {stamp.size} usable joint-state sample on {topic}: need at least 2'
        )
    return JointSamples(stamp, logt, q, qd, skipped, warnings)


def shape_midpoints(t, q, qdot=None):
    """(qdot at the samples, q and qdot at the mid-steps) from the shape interpolant.

    Measured velocities: the cubic Hermite interpolant of (q, qdot) at the mid-step, in closed
    form, q_m = (q0 + q1)/2 + h (v0 - v1)/8, qdot_m = 3 (q1 - q0)/(2h) - (v0 + v1)/4.
    Positions only ("differentiate them properly"): the interpolating quintic spline (cubic
    below 6 samples) and its derivative, O(h^5) on smooth motion, any sampling.  These are the
    interpolants of :func:`gauge_ros.gauge.attitude.integrate_shape_path`.
    """
    if qdot is not None:
        h = np.diff(t)[:, None]
        q0, q1, v0, v1 = q[:-1], q[1:], qdot[:-1], qdot[1:]
        qm = 0.5 * (q0 + q1) + 0.125 * h * (v0 - v1)
        qdm = 1.5 * (q1 - q0) / h - 0.25 * (v0 + v1)
        return qdot, qm, qdm
    from scipy.interpolate import make_interp_spline

    k = 5 if t.size >= 6 else (3 if t.size >= 4 else 1)
    spl = make_interp_spline(t, q, k=k)
    der = spl.derivative()
    tm = 0.5 * (t[1:] + t[:-1])
    return der(t), spl(tm), der(tm)


# ---------------------------------------------------------------------------------- compute
def _pinocchio_series(model, q, qdot, progress=None, offset=0):
    """The batch fast path when the reference frame is the root link and q maps onto
    Pinocchio's q[7:] (no continuous joint): one ``pinocchio.ccrba`` per sample with the base
    held at the identity, I^S = Ig's rotational inertia about the CoM and L^S = hg's angular
    part, then Omega = (I^S)^-1 L^S solved for all samples at once -- what
    :meth:`FreeFloatingModel.gauge_terms` does, without its per-call Python.  Checked against
    ``gauge_terms`` at the first, middle and last sample; None when it does not apply."""
    import pinocchio as pin

    pm = model.pin_model
    N, n = q.shape
    if N == 0 or model.reference_frame != model.root_link or pm.nv != 6 + n or pm.nq != 7 + n:
        return None
    qp = np.array(model.pin_configuration(q[0]), dtype=float)
    if not np.array_equal(qp[7:], q[0]):
        return None
    data = pm.createData()
    v = np.zeros(pm.nv)
    Is = np.empty((N, 3, 3))
    Ls = np.empty((N, 3))
    ccrba, Ig, hg = pin.ccrba, data.Ig, data.hg
    step = max(1, N // 50)
    for k in range(N):
        qp[7:] = q[k]
        v[6:] = qdot[k]
        ccrba(pm, data, qp, v)
        Is[k] = Ig.inertia
        Ls[k] = hg.angular
        if progress is not None and k % step == 0:
            progress.update(offset + k)
    tr = np.trace(Is, axis1=1, axis2=2)
    ok = np.linalg.det(Is) > 1e-12 * tr**3
    Om = np.zeros((N, 3))
    Om[ok] = np.linalg.solve(Is[ok], Ls[ok][..., None])[..., 0]
    for k in sorted({0, N // 2, N - 1}):
        if not ok[k]:
            continue
        g = model.gauge_terms(q[k], qdot[k])
        scale = max(1.0, float(np.abs(g.Omega).max()))
        if np.abs(g.Omega - Om[k]).max() > 1e-9 * scale or np.abs(
            g.locked_inertia - Is[k]
        ).max() > 1e-9 * float(np.abs(Is[k]).max()):
            return None
    return Om, Is, ok


def gauge_series(model, q, qdot, progress=None, offset=0):
    """Omega (N,3), I^S (N,3,3) and a keep-mask, one centroidal evaluation per sample."""
    fast = _pinocchio_series(model, q, qdot, progress, offset)
    if fast is not None:
        return fast
    N = q.shape[0]
    Om = np.empty((N, 3))
    I = np.empty((N, 3, 3))
    ok = np.ones(N, dtype=bool)
    terms = model.gauge_terms
    step = max(1, N // 100)
    for k in range(N):
        try:
            g = terms(q[k], qdot[k])
        except DegenerateInertiaError:
            ok[k] = False
            continue
        Om[k] = g.Omega
        I[k] = g.locked_inertia
        if progress is not None and k % step == 0:
            progress.update(offset + k)
    return Om, I, ok


class _TimeLookup:
    """Precomputed Omega / I^S at the samples and mid-steps, looked up by time: fed to
    :func:`integrate_shape_path` on the 1-D "shape" q = t (qdot = 1, interpolated exactly), so
    its connection A(q = t) is the 3x1 column Omega(t) and A qdot = Omega exactly."""

    def __init__(self, t, tm, Om, Omm, I, Im):
        times = np.concatenate([t, tm])
        order = np.argsort(times)
        self.times = times[order]
        self.Om = np.concatenate([Om, Omm])[order]
        self.I = np.concatenate([I, Im])[order]

    def _k(self, q):
        x = float(np.asarray(q).reshape(-1)[0])
        k = int(np.searchsorted(self.times, x))
        if k >= self.times.size or (k > 0 and x - self.times[k - 1] < self.times[k] - x):
            k -= 1
        return k

    def connection(self, q):
        return self.Om[self._k(q)][:, None]

    def inertia(self, q):
        return self.I[self._k(q)]


def _integrate(t, Om, Omm, I, Im, L=None):
    """R (N, 3, 3) from Omega at the samples and mid-steps (RKMK4 of the gauge core).

    L = 0: omega = -Omega does not depend on R: :func:`rkmk4_increments` (vectorised), then the
    product of the step exponentials.  L != 0: omega = (I^S)^-1 R^T L - Omega (eq. (31)) through
    :func:`integrate_shape_path`, fed with the precomputed values (q = the sample index,
    qdot = 1, A = Omega as a 3x1 column, so A qdot = Omega exactly).
    """
    from gauge_ros.gauge.attitude import _accumulate, integrate_shape_path, rkmk4_increments

    if L is None:
        u = rkmk4_increments(np.diff(t), -Om[:-1], -Omm, -Om[1:])
        # the core's product of step exponentials (re-projected onto SO(3) every 64 steps),
        # the same one integrate_attitude / integrate_shape_path use at L = 0
        return _accumulate(np.eye(3), u)
    tm = 0.5 * (t[1:] + t[:-1])
    look = _TimeLookup(t, tm, Om, Omm, I, Im)
    return integrate_shape_path(
        look.connection,
        t,
        t[:, None],
        np.ones((t.size, 1)),
        inertia=look.inertia,
        angular_momentum=L,
    )


def _imu_momentum(reader, topic, model, stamp_ns, t, q, Om, I, Omm, Im, warnings):
    """L from the first IMU sample: L = R(t_imu) I^S (omega_imu + Omega) (eq. (31))."""
    from gauge_ros.io.serde import deserialize

    first = None
    for rec in reader.messages(topic):
        try:
            m = deserialize(rec.data, rec.msgtype)
        except GaugeRosError:
            continue
        w = np.array([m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z])
        if np.isfinite(w).all():
            st = (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec) or rec.log_time
            first = (st, w, m.header.frame_id)
            break
    if first is None:
        warnings.append(f'{topic}: no usable IMU sample; assuming zero angular momentum')
        return None
    st, w, frame = first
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
    body_L = I[k] @ (w + Om[k])
    if k == 0:
        return body_L
    L = body_L
    for _ in range(4):  # R(t_k) depends on L: fixed point, converges fast for small t_k - t_0
        R = _integrate(t[: k + 1], Om[: k + 1], Omm[:k], I[: k + 1], Im[:k], L)[-1]
        L = R @ body_L
    return L


def _quaternions(R) -> np.ndarray:
    """Rotation matrices (N,3,3) -> wxyz quaternions (vectorised Shepperd), one continuous
    hemisphere starting with w >= 0."""
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    cand = np.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=1
    )
    pick = np.argmax(cand, axis=1)
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(len(R)), pick], 1e-300))
    d21, d02, d10 = R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]
    a01, a02, a12 = R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1]
    q = np.empty((len(R), 4))
    rows = [
        np.stack([0.25 * s, d21 / s, d02 / s, d10 / s], 1),
        np.stack([d21 / s, 0.25 * s, a01 / s, a02 / s], 1),
        np.stack([d02 / s, a01 / s, 0.25 * s, a12 / s], 1),
        np.stack([d10 / s, a02 / s, a12 / s, 0.25 * s], 1),
    ]
    for i in range(4):
        sel = pick == i
        q[sel] = rows[i][sel]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    if q[0, 0] < 0:
        q[0] = -q[0]
    if len(q) > 1:
        flip = np.sum(q[1:] * q[:-1], axis=1) < 0
        sign = np.cumprod(np.where(flip, -1.0, 1.0))
        q[1:] *= sign[:, None]
    return q


def _ground_truth(reader, topic, model, stamp_ns, q):
    """Ground truth of the reference frame relative to the first sample, at the joint stamps."""
    from scipy.spatial.transform import Rotation, Slerp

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
    return _quaternions(R_rel)


def replay(
    bag,
    urdf=None,
    joint_states_topic=None,
    imu_topic=None,
    reference_frame=None,
    progress: bool | None = None,
    reader=None,
) -> ReplayResult:
    """Run the offline pipeline on ``bag`` (directory or .mcap); see the module docstring."""
    own = reader is None
    reader = BagReader(bag) if own else reader
    try:
        warnings = list(reader.warnings)
        js_topic = _pick_topic(
            reader, joint_states_topic, JOINT_STATE, 'joint_states', 'joint-state'
        )
        model, _source = load_model(reader, urdf, reference_frame)
        s = joint_samples(reader, js_topic, model)
        warnings += s.warnings
        skipped = dict(s.skipped)
        vsrc = 'measured' if s.qdot is not None else 'differentiated positions'
        # RKMK4 (paper eq. (31) integrated on SO(3)) needs the body rate at every sample and at
        # every mid-step: Omega is evaluated exactly there (one centroidal map each), with the
        # mid-step (q, qdot) from the shape interpolant, so each step sees the measured joint
        # increment (splining Omega samples instead loses it: ~1e-3 deg worse on MuJoCo data).
        stamp, logt, q, qdot = s.stamp_ns, s.log_ns, s.q, s.qdot
        for _attempt in range(4):
            t = (stamp - stamp[0]) * 1e-9
            qd, qm, qdm = shape_midpoints(t, q, qdot)
            bar = Progress(2 * len(t) - 1, 'gauge-ros replay', enabled=progress)
            Om, I, ok = gauge_series(model, q, qd, bar)
            Omm, Im, okm = gauge_series(model, qm, qdm, bar, offset=len(t))
            bar.close()
            bad = ~ok
            bad[1:] |= ~okm  # a singular mid-step: drop the step's end sample
            if not bad.any():
                break
            _count(skipped, 'degenerate_inertia', int(bad.sum()))
            keep = ~bad
            if keep.sum() < 2:
                raise BadInputError('the locked inertia is singular at (almost) every sample')
            stamp, logt, q = stamp[keep], logt[keep], q[keep]
            qdot = qdot[keep] if qdot is not None else None
        else:
            raise BadInputError('the locked inertia is singular at too many samples')
        imu = ''
        L = np.zeros(3)
        if imu_topic != '':
            imu = _pick_topic(reader, imu_topic, IMU, 'imu', 'IMU', required=bool(imu_topic))
            if imu:
                Lm = _imu_momentum(reader, imu, model, stamp, t, q, Om, I, Omm, Im, warnings)
                if Lm is not None:
                    L = Lm
        use_L = bool(np.any(L != 0))
        R = _integrate(t, Om, Omm, I, Im, L if use_L else None)
        if use_L:
            omega = np.linalg.solve(I, np.einsum('nji,j->ni', R, L)[..., None])[..., 0] - Om
        else:
            omega = -Om
        s = JointSamples(stamp, logt, q, qdot, skipped, warnings)
        quat = _quaternions(R)
        gt, gt_topic = None, ''
        gt_topic = _pick_topic(
            reader, None, ODOMETRY, 'ground_truth', 'ground truth', required=False
        )
        if gt_topic and 'ground_truth' in gt_topic:
            gt = _ground_truth(reader, gt_topic, model, s.stamp_ns, s.q)
        else:
            gt_topic = ''
        for name, a in (('attitude', quat), ('Omega', Om), ('omega', omega)):
            if not np.isfinite(a).all():
                raise BadInputError(f'non-finite {name} computed; the input is unusable')
        return ReplayResult(
            stamp_ns=s.stamp_ns,
            log_ns=s.log_ns,
            quaternion=quat,
            R=R,
            Omega=Om,
            omega=omega,
            locked_inertia=I,
            angular_momentum=L,
            joint_names=list(model.joint_names),
            reference_frame=model.reference_frame,
            joint_states_topic=js_topic,
            velocity_source=vsrc,
            skipped=skipped,
            warnings=warnings,
            imu_topic=imu,
            gt_quaternion=gt,
            gt_topic=gt_topic if gt is not None else '',
        )
    finally:
        if own:
            reader.close()


# ---------------------------------------------------------------------------------- outputs
def write_csv(result: ReplayResult, path) -> int:
    """One row per sample in stamp order: CSV_HEADER, then gt_q*/err_deg with ground truth."""
    cols = [result.quaternion, result.Omega, result.omega]
    header = list(CSV_HEADER)
    if result.gt_quaternion is not None:
        cols += [result.gt_quaternion, result.error_deg[:, None]]
        header += ['gt_qw', 'gt_qx', 'gt_qy', 'gt_qz', 'err_deg']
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
    return data.shape[0]


def _stamped_cdr(stamp_ns, frame, values):
    """CDR of a std_msgs/Header + n float64 (QuaternionStamped, Vector3Stamped)."""
    import struct

    fb = frame.encode() + b'\x00'
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    head = b'\x00\x01\x00\x00' + struct.pack('<iII', sec, nsec, len(fb)) + fb
    pad = (-(len(head) - 4)) % 8
    return head + b'\x00' * pad + struct.pack('<%dd' % len(values), *values)


REPLAY_PREFIX = '/replay'


def write_bag(result: ReplayResult, bag, out, with_state=True, progress=None) -> int:
    """A new bag: every input message as recorded, plus the recomputed topics
    ``/replay/gauge/attitude`` (QuaternionStamped), ``/replay/gauge/omega`` (Vector3Stamped:
    Omega) and ``/replay/gauge_state`` (GaugeState: attitude, Omega, omega, L, I^S condition),
    each at the log time of its joint-state message."""
    from gauge_ros.io import BagWriter
    from gauge_ros.io import qos as qosmod

    reader = BagReader(bag)
    n = 0
    try:
        with BagWriter(out) as w:
            for name, info in reader.topics.items():
                w.add_topic(
                    name,
                    info.type or 'std_msgs/msg/String',
                    qos_profiles=info.offered_qos_profiles,
                    message_definition=info.message_definition,
                    type_hash=info.type_description_hash,
                    serialization_format=info.serialization_format,
                )
            offer = [qosmod.default_profile()]
            att, om, st = (
                REPLAY_PREFIX + '/gauge/attitude',
                REPLAY_PREFIX + '/gauge/omega',
                REPLAY_PREFIX + '/gauge_state',
            )
            w.add_topic(att, 'geometry_msgs/msg/QuaternionStamped', qos_profiles=offer)
            w.add_topic(om, 'geometry_msgs/msg/Vector3Stamped', qos_profiles=offer)
            if with_state:
                w.add_topic(st, 'gauge_ros_interfaces/msg/GaugeState', qos_profiles=offer)
            # merge the recomputed stream into the recorded one by log time
            k, N = 0, result.n_samples
            logs = result.log_ns
            state = _StateWriter(result) if with_state else None

            def emit(upto):
                nonlocal k, n
                while k < N and logs[k] <= upto:
                    qw, qx, qy, qz = result.quaternion[k]
                    w.write(
                        att,
                        _stamped_cdr(result.stamp_ns[k], 'world', (qx, qy, qz, qw)),
                        int(logs[k]),
                    )
                    w.write(
                        om,
                        _stamped_cdr(result.stamp_ns[k], result.reference_frame, result.Omega[k]),
                        int(logs[k]),
                    )
                    if state is not None:
                        w.write(st, state.cdr(k), int(logs[k]))
                    n += 3 if state is not None else 2
                    k += 1

            for batch in reader.batches():
                for rec in batch:
                    emit(rec.log_time - 1)
                    w.write(rec.topic, rec.data, rec.log_time, rec.publish_time)
                    n += 1
            emit(np.iinfo(np.int64).max)
    finally:
        reader.close()
    return n


class _StateWriter:
    def __init__(self, result):
        from gauge_ros_interfaces.msg import GaugeState

        self.r = result
        self.msg = GaugeState()
        self.msg.reference_frame = result.reference_frame
        self.msg.joint_names = list(result.joint_names)
        L = result.angular_momentum
        self.msg.angular_momentum.x, self.msg.angular_momentum.y, self.msg.angular_momentum.z = map(
            float, L
        )
        self.msg.conserved_quantity = float(L @ L)
        self.cond = np.linalg.cond(result.locked_inertia)

    def cdr(self, k):
        from gauge_ros.io.serde import serialize

        m, r = self.msg, self.r
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(r.stamp_ns[k]), 1_000_000_000)
        m.omega_gauge.x, m.omega_gauge.y, m.omega_gauge.z = map(float, r.Omega[k])
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, r.omega[k])
        qw, qx, qy, qz = map(float, r.quaternion[k])
        m.attitude.w, m.attitude.x, m.attitude.y, m.attitude.z = qw, qx, qy, qz
        I = r.locked_inertia[k]
        w = r.omega[k]
        m.kinetic_rotational = float(0.5 * w @ I @ w)
        m.kinetic_cross = float(w @ I @ r.Omega[k])
        m.inertia_condition = float(self.cond[k])
        return serialize(m)


def write_plot(result: ReplayResult, path) -> None:
    """Predicted attitude (and ground truth when the bag has it) plus Omega over time."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t = (result.stamp_ns - result.stamp_ns[0]) * 1e-9
    step = max(1, len(t) // 4000)
    ts = t[::step]
    nrow = 3 if result.gt_quaternion is not None else 2
    fig, axes = plt.subplots(nrow, 1, figsize=(10, 3.0 * nrow), sharex=True)
    ax = axes[0]
    for i, (lab, c) in enumerate(zip(('qw', 'qx', 'qy', 'qz'), ('k', 'r', 'g', 'b'))):
        ax.plot(ts, result.quaternion[::step, i], c, label=f'{lab} predicted')
        if result.gt_quaternion is not None:
            ax.plot(
                ts, result.gt_quaternion[::step, i], c + '--', lw=1, label=f'{lab} ground truth'
            )
    ax.set_ylabel('attitude (quaternion)')
    ax.set_title(f'{result.reference_frame}: predicted attitude relative to the first sample')
    ax.legend(ncol=4, fontsize=7)
    ax = axes[1]
    for i, (lab, c) in enumerate(zip(('x', 'y', 'z'), ('r', 'g', 'b'))):
        ax.plot(ts, result.Omega[::step, i], c, label=f'Omega_{lab}')
    ax.set_ylabel('Omega (rad/s)')
    ax.legend(fontsize=7)
    if result.gt_quaternion is not None:
        ax = axes[2]
        ax.plot(ts, result.error_deg[::step], 'k')
        ax.set_ylabel('error (deg)')
    axes[-1].set_xlabel('t (s) from the first sample')
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise BadInputError(f'cannot write {path}: {exc.strerror}') from None
    finally:
        plt.close(fig)


def summary_line(result: ReplayResult) -> str:
    ang = math.degrees(2 * math.acos(min(1.0, abs(float(result.quaternion[-1, 0])))))
    parts = [
        f'{result.n_samples} samples from {result.joint_states_topic}',
        f'{result.velocity_source} velocities',
        f'reference {result.reference_frame}',
        f'net rotation {ang:.4f} deg',
    ]
    if result.imu_topic:
        parts.append(f'|L| {np.linalg.norm(result.angular_momentum):.4g} from {result.imu_topic}')
    if result.gt_quaternion is not None:
        parts.append(f'max error vs {result.gt_topic} {result.error_deg.max():.3g} deg')
    return ', '.join(parts)
