"""``--midpoints causal``: what the live gauge node computes, run over a bag's joint states.

The live node (:class:`gauge_ros.nodes.gauge_node.GaugeNode`) sees one JointState at a time and
cannot look ahead: qdot, when a message has none, is a backward difference, and the RKMK4
mid-step Omega of ``dR/dt = R [omega]x`` (``omega = -Omega`` at L = 0, paper eq. (35); Omega =
(I^S)^-1 L^S, eq. (15)) is the cubic through the last four samples.  :func:`causal_replay` feeds
the bag's joint-state messages, in log (arrival) order, through the node's own joint path,
:class:`gauge_ros.estimation.stream.JointStateStream`, so a bag played into the gauge node and
replayed this way gives the same attitude at every stamp (to the last bit) and the same
bad-input counts, kind by kind (the node's ``bad.*`` on ``/diagnostics``): ``nan``,
``stamp_backwards``, ``stamp_repeated``, ``length_mismatch``, ``unknown_joint``,
``degenerate_inertia``, ... (``undecodable``: bytes no JointState parser reads, which the node
never receives).  A message stamped 0 takes its log time (the node: its clock at arrival).
The model is known from the start (``--urdf`` or the bag's last robot_description); a node
that gets joint states before its robot model drops them as ``no_robot_description``.

Unlike the whole-bag modes (``spline``, ``exact``) nothing is sorted, merged or interpolated:
an out-of-order sample is dropped (``stamp_backwards``), not sorted in, and a repeated stamp is
``stamp_repeated``.

With an imu topic (``imu='fuse'`` or ``'latch'``) the joint_states and imu messages are merged
in log order (at one log time: joint_states first) and run through the node's imu stage,
:class:`gauge_ros.estimation.imu_stream.ImuStage`, with "an imu publisher exists" true from
the start (a player makes its publishers before the first message) and the node's parameter
defaults unless ``--gyro-noise-density``, ``--gyro-bias-random-walk`` or ``--imu-link`` is
given (``gyro_noise_density`` 1e-4, ``imu_rate`` 500, ``imu_outlier_nis`` 0,
``shape_rate_noise`` 0.3, ``imu_max_offset`` 5 ms, ``imu_wait`` 500): fuse, the error-state
Kalman filter with the gauge prediction of eq. (31) as process model; latch, L = R I^S
(omega_imu + Omega) from the imu sample nearest a joint sample.  The samples kept are those the
node publishes (the latch skips, the filter holds, joint samples while it waits for the first
imu sample); a non-finite gyro counts as ``imu_nan``, an imu message no Imu parser reads as
``imu_undecodable``.  It equals the node given the messages in the same order -- what a node
that keeps up with the player gets.  ``imu='off'`` runs at L = 0, or at a known inertial L
given to :func:`causal_replay` (the node's ``angular_momentum`` parameter).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray, StampArray
from gauge_ros.errors import BadInputError, GaugeRosError
from gauge_ros.estimation.imu_stream import PUBLISH, ImuStage
from gauge_ros.estimation.joints import JointStateMapper
from gauge_ros.estimation.stream import JointSample, JointStateStream
from gauge_ros.io.cdr import JointStateBatch, decode_joint_states
from gauge_ros.io.serde import deserialize

from .aliases import ProgressCallback
from .joint_samples import ignored_joints_line

if TYPE_CHECKING:
    from gauge_ros.io import BagReader
    from gauge_ros.model import FreeFloatingModel

PROGRESS_EVERY = 256
"""Messages between two ``progress`` calls."""


@dataclass
class CausalRun:
    """The samples the live node would have used (stamp order = log order) and what it made
    of them: attitude ``quaternion`` (wxyz, the integrator's own, continuous sign) and ``R``,
    Omega, I^S and the body rate ``omega`` at each; bad messages per kind (``skipped``)."""

    stamp_ns: StampArray
    log_ns: StampArray
    q: FloatArray
    quaternion: FloatArray
    R: FloatArray
    Omega: FloatArray
    omega: FloatArray
    locked_inertia: FloatArray
    skipped: dict[str, int]
    warnings: list[str]
    ignored_joints: dict[str, int]
    velocity_source: str  # 'measured', or 'differentiated positions' (any sample without)
    imu_mode: str = 'off'
    angular_momentum: FloatArray | None = None  # (N, 3) inertial L at each sample (imu on)
    gyro_bias: FloatArray | None = None  # (N, 3) fuse: the filter's bias (imu axes)
    stage: ImuStage | None = None  # the imu stage at the end (counts, filter, latch)


def _sign_continuous(quat: FloatArray) -> FloatArray:
    """The integrator gives w >= 0; each row takes the sign closer to its predecessor."""
    if len(quat) > 1:
        flip = np.sum(quat[1:] * quat[:-1], axis=1) < 0
        quat[1:] *= np.cumprod(np.where(flip, -1.0, 1.0))[:, None]
    return quat


@dataclass
class _Messages:
    """A bag's joint-state (and imu) messages in the order the node gets them."""

    log_ns: StampArray  # (n_msg,) joint-state log times
    batch: JointStateBatch  # the joint states, decoded in groups of one layout
    imu_log: StampArray  # imu log times
    imu_datas: list[bytes]  # imu CDR bytes
    order: StampArray  # merged log order: index < n_msg a joint message, else imu j - n_msg
    group: StampArray  # (n_msg,) the batch group of each joint message (-1: undecodable)
    row: StampArray  # (n_msg,) its row in that group

    @property
    def n_msg(self) -> int:
        """The number of joint-state messages."""
        return len(self.group)


def _messages(reader: BagReader, topic: str, imu_topic: str) -> _Messages:
    """The joint states of ``topic`` decoded, merged with those of ``imu_topic`` ('' for none)
    in log order (at one log time: joint_states first)."""
    log_ns, datas = reader.read_topic(topic)
    batch = decode_joint_states(datas)
    n_msg = len(datas)
    imu_log, imu_datas = reader.read_topic(imu_topic) if imu_topic else (log_ns[:0], [])
    order = np.lexsort((np.r_[np.zeros(n_msg), np.ones(len(imu_datas))], np.r_[log_ns, imu_log]))
    group = np.full(n_msg, -1, dtype=np.intp)
    row = np.zeros(n_msg, dtype=np.intp)
    for gi, g in enumerate(batch.groups):
        group[g.index] = gi
        row[g.index] = np.arange(len(g.index))
    return _Messages(log_ns, batch, imu_log, imu_datas, order, group, row)


@dataclass
class _Published:
    """What the node publishes, sample by sample (the rows of :class:`CausalRun`)."""

    stamps: list[int] = field(default_factory=list)
    logs: list[int] = field(default_factory=list)
    qs: list[FloatArray] = field(default_factory=list)
    Oms: list[FloatArray] = field(default_factory=list)
    Is: list[FloatArray] = field(default_factory=list)
    quats: list[FloatArray] = field(default_factory=list)
    omegas: list[FloatArray] = field(default_factory=list)
    Rs: list[FloatArray] = field(default_factory=list)
    Ls: list[FloatArray] = field(default_factory=list)
    biases: list[FloatArray] = field(default_factory=list)
    measured: bool = True

    def add(self, s: JointSample, stage: ImuStage, log_ns: int, has_velocity: bool) -> None:
        """One published sample ``s`` (the stream's) and the stage's attitude after it."""
        self.measured = self.measured and has_velocity
        self.stamps.append(s.t_ns)
        self.logs.append(log_ns)
        self.qs.append(s.q)
        self.Oms.append(s.terms.Omega)
        self.Is.append(s.terms.locked_inertia)
        self.quats.append(stage.quaternion)
        self.omegas.append(stage.body_rate)
        self.Rs.append(stage.attitude)
        self.Ls.append(np.array(stage.angular_momentum, dtype=float))
        if stage.fusion is not None:
            self.biases.append(stage.fusion.bias)


def causal_replay(
    reader: BagReader,
    topic: str,
    model: FreeFloatingModel,
    strict_joints: bool = False,
    progress: ProgressCallback | None = None,
    angular_momentum: ArrayLike | None = None,
    imu_topic: str = '',
    imu_mode: str = 'off',
    fusion: dict[str, Any] | None = None,
) -> CausalRun:
    """The joint-state messages of ``topic`` through :class:`JointStateStream`, in log order,
    with those of ``imu_topic`` merged in when ``imu_mode`` is 'fuse' or 'latch' (module
    docstring).

    Args:
        reader: the open bag.
        topic: the JointState topic.
        model: the robot model (known from the start).
        strict_joints: refuse joint states naming joints the model lacks.
        progress: ``progress(done, total)``, counting messages.
        angular_momentum: a known inertial L (the node's parameter ``angular_momentum``;
            default 0).
        imu_topic: the Imu topic ('' for none).
        imu_mode: 'fuse', 'latch' or 'off'.
        fusion: keyword arguments of :class:`ImuStage` (the node's parameters:
            ``gyro_noise_density``, ``gyro_bias_random_walk``, ``imu_link``, ...; default the
            node's defaults).

    Returns:
        The samples the node publishes and what it made of them.

    Raises:
        BadInputError: fewer than two messages are usable (one line).
    """
    if imu_mode == 'off':
        imu_topic = ''
    msgs = _messages(reader, topic, imu_topic)
    batch, log_ns = msgs.batch, msgs.log_ns
    now = [0]

    def log_time() -> int:  # the stream's clock (for a message stamped 0): its log time
        return now[0]

    stream = JointStateStream(log_time, angular_momentum)
    mapper = JointStateMapper(model, strict=strict_joints)
    stream.set_model(model, mapper)
    mode = imu_mode if imu_topic else 'off'
    stage = ImuStage(
        stream.integrator,
        mode,
        lambda: bool(imu_topic),
        angular_momentum=angular_momentum,
        **(fusion or {}),
    )
    stage.set_model(model)
    skipped: dict[str, int] = {}
    if batch.bad:
        skipped['undecodable'] = len(batch.bad)
    ignored: dict[str, int] = {}
    out = _Published()
    n_all = len(msgs.order)
    for done, j in enumerate(msgs.order.tolist()):
        if progress is not None and done % PROGRESS_EVERY == 0:
            progress(done, n_all)
        if j >= msgs.n_msg:
            now[0] = int(msgs.imu_log[j - msgs.n_msg])
            _imu_message(stage, msgs.imu_datas[j - msgs.n_msg], log_time)
            continue
        gi = int(msgs.group[j])
        if gi < 0:
            continue  # undecodable, counted above
        g, r = batch.groups[gi], int(msgs.row[j])
        now[0] = int(log_ns[j])
        n_ignored = mapper.ignored
        pushed = stream.push_imu_stage(
            stage, int(g.stamp_ns[r]), g.names, g.position[r], g.velocity[r]
        )
        if mapper.ignored != n_ignored:  # mapped with names the model lacks (as the node counts)
            for name in g.names:
                if name not in mapper.index and name not in mapper.ignore:
                    ignored[name] = ignored.get(name, 0) + 1
        if pushed is None or pushed[1] != PUBLISH:
            continue  # bad (counted), or not published (the latch or the filter waits)
        out.add(pushed[0], stage, now[0], g.velocity.shape[1] > 0)
    if progress is not None:
        progress(n_all, n_all)
    for counts in (stream.counts, stage.events.counts):
        for kind, c in counts.items():
            skipped[kind] = skipped.get(kind, 0) + c
    return _run(out, topic, skipped, ignored, mode, stage)


def _run(
    out: _Published,
    topic: str,
    skipped: dict[str, int],
    ignored: dict[str, int],
    mode: str,
    stage: ImuStage,
) -> CausalRun:
    """The :class:`CausalRun` of the published samples; BadInputError for fewer than two."""
    if len(out.stamps) < 2:
        detail = ', '.join(f'{v} {k}' for k, v in sorted(skipped.items())) or 'no messages'
        raise BadInputError(
            f'only {len(out.stamps)} usable joint-state sample on {topic} ({detail}): '
            'need at least 2'
        )
    warnings = [ignored_joints_line(ignored)] if ignored else []
    biases = out.biases
    return CausalRun(
        stamp_ns=np.array(out.stamps, dtype=np.int64),
        log_ns=np.array(out.logs, dtype=np.int64),
        q=np.array(out.qs),
        quaternion=_sign_continuous(np.array(out.quats)),
        R=np.array(out.Rs),
        Omega=np.array(out.Oms),
        omega=np.array(out.omegas),
        locked_inertia=np.array(out.Is),
        skipped=skipped,
        warnings=warnings,
        ignored_joints=ignored,
        velocity_source='measured' if out.measured else 'differentiated positions',
        imu_mode=mode,
        angular_momentum=np.array(out.Ls) if mode != 'off' else None,
        gyro_bias=np.array(biases) if biases and len(biases) == len(out.stamps) else None,
        stage=stage if mode != 'off' else None,
    )


def _imu_message(stage: ImuStage, data: bytes, clock_ns: Callable[[], int]) -> None:
    """One imu message into the stage, as the node's ``_on_imu`` (stamp 0: ``clock_ns()``);
    bytes no Imu parser reads are counted (``imu_undecodable``)."""
    try:
        m = deserialize(data, 'sensor_msgs/msg/Imu')
    except GaugeRosError:
        stage.events.bad('imu_undecodable', 'an imu message no Imu parser reads')
        return
    st, av = m.header.stamp, m.angular_velocity
    stamp = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    stage.imu(stamp, [av.x, av.y, av.z], m.header.frame_id, clock_ns)
