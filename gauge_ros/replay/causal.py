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
``stamp_repeated``.  The node's imu latch and fusion are not part of the stream, so this mode
runs at L = 0 (``--imu off``), or at a known inertial L given to :func:`causal_replay` (the
node's ``angular_momentum`` parameter).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros.errors import BadInputError
from gauge_ros.estimation.joints import JointStateMapper
from gauge_ros.estimation.stream import JointStateStream
from gauge_ros.io.cdr import decode_joint_states

from .aliases import FloatArray, IntArray, ProgressCallback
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

    stamp_ns: IntArray
    log_ns: IntArray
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


def _sign_continuous(quat: FloatArray) -> FloatArray:
    """The integrator gives w >= 0; each row takes the sign closer to its predecessor."""
    if len(quat) > 1:
        flip = np.sum(quat[1:] * quat[:-1], axis=1) < 0
        quat[1:] *= np.cumprod(np.where(flip, -1.0, 1.0))[:, None]
    return quat


def causal_replay(
    reader: BagReader,
    topic: str,
    model: FreeFloatingModel,
    strict_joints: bool = False,
    progress: ProgressCallback | None = None,
    angular_momentum: ArrayLike | None = None,
) -> CausalRun:
    """The joint-state messages of ``topic`` through :class:`JointStateStream`, in log order
    (module docstring).  ``progress(done, total)`` counts messages.  ``angular_momentum``: a
    known inertial L (the node's parameter ``angular_momentum``; default 0).  Raises
    BadInputError (one line) when fewer than two messages are usable."""
    log_ns, datas = reader.read_topic(topic)
    batch = decode_joint_states(datas)
    n_msg = len(datas)
    group = np.full(n_msg, -1, dtype=np.intp)
    row = np.zeros(n_msg, dtype=np.intp)
    for gi, g in enumerate(batch.groups):
        group[g.index] = gi
        row[g.index] = np.arange(len(g.index))
    now = [0]

    def log_time() -> int:  # the stream's clock (for a message stamped 0): its log time
        return now[0]

    stream = JointStateStream(log_time, angular_momentum)
    mapper = JointStateMapper(model, strict=strict_joints)
    stream.set_model(model, mapper)
    integ = stream.integrator
    skipped: dict[str, int] = {}
    if batch.bad:
        skipped['undecodable'] = len(batch.bad)
    ignored: dict[str, int] = {}
    stamps: list[int] = []
    logs: list[int] = []
    qs: list[FloatArray] = []
    Oms: list[FloatArray] = []
    Is: list[FloatArray] = []
    quats: list[FloatArray] = []
    omegas: list[FloatArray] = []
    Rs: list[FloatArray] = []
    measured = True
    for k in range(n_msg):
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k, n_msg)
        gi = int(group[k])
        if gi < 0:
            continue  # undecodable, counted above
        g, r = batch.groups[gi], int(row[k])
        now[0] = int(log_ns[k])
        n_ignored = mapper.ignored
        s = stream.push(int(g.stamp_ns[r]), g.names, g.position[r], g.velocity[r])
        if mapper.ignored != n_ignored:  # mapped with names the model lacks (as the node counts)
            for name in g.names:
                if name not in mapper.index and name not in mapper.ignore:
                    ignored[name] = ignored.get(name, 0) + 1
        if s is None:
            continue
        measured = measured and g.velocity.shape[1] > 0
        stamps.append(s.t_ns)
        logs.append(now[0])
        qs.append(s.q)
        Oms.append(s.terms.Omega)
        Is.append(s.terms.locked_inertia)
        quats.append(integ.quaternion)
        omegas.append(integ.omega)
        Rs.append(integ.R)
    if progress is not None:
        progress(n_msg, n_msg)
    for kind, c in stream.counts.items():
        skipped[kind] = skipped.get(kind, 0) + c
    if len(stamps) < 2:
        detail = ', '.join(f'{v} {k}' for k, v in sorted(skipped.items())) or 'no messages'
        raise BadInputError(
            f'only {len(stamps)} usable joint-state sample on {topic} ({detail}): need at least 2'
        )
    warnings = [ignored_joints_line(ignored)] if ignored else []
    return CausalRun(
        stamp_ns=np.array(stamps, dtype=np.int64),
        log_ns=np.array(logs, dtype=np.int64),
        q=np.array(qs),
        quaternion=_sign_continuous(np.array(quats)),
        R=np.array(Rs),
        Omega=np.array(Oms),
        omega=np.array(omegas),
        locked_inertia=np.array(Is),
        skipped=skipped,
        warnings=warnings,
        ignored_joints=ignored,
        velocity_source='measured' if measured else 'differentiated positions',
    )
