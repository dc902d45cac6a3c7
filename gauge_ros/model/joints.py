"""JointState names -> the model's shape coordinates q (one per movable joint).

Conventions (docs/DESIGN.md): q has one entry per movable joint in the model's ``joint_names``
order: revolute and continuous joints an angle in rad, prismatic joints a length in m.
Pinocchio stores a continuous joint as (cos, sin); :class:`JointMap` hides that.  Fixed joints
are not coordinates (Pinocchio merges their links); joints held fixed by the user are removed
from the model (their values are baked in) and are ignored when they appear in a message.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gauge_ros.errors import BadInputError, ModelError, UnknownJointError

_SCALAR = {
    'JointModelRX',
    'JointModelRY',
    'JointModelRZ',
    'JointModelRevoluteUnaligned',
    'JointModelPX',
    'JointModelPY',
    'JointModelPZ',
    'JointModelPrismaticUnaligned',
    'JointModelHelicalUnaligned',
    'JointModelHX',
    'JointModelHY',
    'JointModelHZ',
}
_CONTINUOUS = {
    'JointModelRUBX',
    'JointModelRUBY',
    'JointModelRUBZ',
    'JointModelRevoluteUnboundedUnaligned',
}


def _kind(shortname: str) -> str:
    if shortname in _CONTINUOUS:
        return 'continuous'
    if shortname.startswith('JointModelP'):
        return 'prismatic'
    if shortname in _SCALAR:
        return 'revolute'
    return 'unsupported'


def match_joint_names(
    index: Mapping[str, int], names: Iterable[str], ignore: Collection[str] = frozenset()
) -> tuple[list[int], list[int], list[str]]:
    """Gather lists mapping a JointState's ``names`` onto model joints.

    ``index`` maps model joint name -> q index.  Returns ``(src, dst, unknown)``: message
    positions ``src[k]`` go to q index ``dst[k]``; names neither in the model nor in ``ignore``
    are listed in ``unknown`` (message order); ignored names are skipped.
    """
    src: list[int] = []
    dst: list[int] = []
    unknown: list[str] = []
    for k, nm in enumerate(names):
        i = index.get(nm)
        if i is None:
            if nm not in ignore:
                unknown.append(nm)
            continue
        src.append(k)
        dst.append(i)
    return src, dst, unknown


class JointMap:
    """Index bookkeeping between q (n,), Pinocchio's configuration (nq,) and velocity (nv,).

    Joint 1 of the Pinocchio model must be the free flyer (q_pin[0:7], v[0:6]); every other
    joint must have one velocity coordinate.
    """

    def __init__(
        self, pin_model: Any, urdf_limits: Mapping[str | None, Mapping[str, float]] | None = None
    ) -> None:
        m = pin_model
        if m.njoints < 2 or m.joints[1].shortname() != 'JointModelFreeFlyer':
            raise ModelError('internal: the model has no free-flyer root joint')
        names: list[str] = []
        kinds: list[str] = []
        iq_list: list[int] = []
        iv_list: list[int] = []
        for j in range(2, m.njoints):
            jm = m.joints[j]
            k = _kind(jm.shortname())
            if k == 'unsupported' or jm.nv != 1:
                raise ModelError(
                    f'joint {m.names[j]!r} has {jm.nv} degrees of freedom '
                    f'({jm.shortname()}): only revolute, continuous and prismatic '
                    'joints are supported (hold it fixed or edit the URDF)'
                )
            names.append(m.names[j])
            kinds.append(k)
            iq_list.append(jm.idx_q)
            iv_list.append(jm.idx_v)
        self.names = names
        self.kinds = kinds
        self.n = len(names)
        self.index = {nm: i for i, nm in enumerate(names)}
        iq = np.asarray(iq_list, dtype=np.intp)
        iv = np.asarray(iv_list, dtype=np.intp)
        if not np.array_equal(iv, 6 + np.arange(self.n)):
            raise ModelError('internal: joint velocity indices are not contiguous after the base')
        cont = np.array([k == 'continuous' for k in kinds], dtype=bool)
        self.continuous = cont
        self.has_continuous = bool(cont.any())
        self._sc = np.flatnonzero(~cont)  # q indices of scalar joints
        self._sc_q = iq[~cont]  # their Pinocchio q index
        self._ct = np.flatnonzero(cont)
        self._ct_q = iq[cont]  # cos index; sin is the next one
        self.nq_pin = m.nq
        self.nv_pin = m.nv

        lower = np.full(self.n, -np.inf)
        upper = np.full(self.n, np.inf)
        vel = np.full(self.n, np.inf)
        for i, nm in enumerate(names):
            lim = (urdf_limits or {}).get(nm, {})
            if kinds[i] != 'continuous':
                lo, up = lim.get('lower'), lim.get('upper')
                if lo is None or up is None:  # fall back to Pinocchio's (URDF) limits
                    lo = float(m.lowerPositionLimit[iq[i]])
                    up = float(m.upperPositionLimit[iq[i]])
                if lo < up:
                    lower[i], upper[i] = lo, up
            v = lim.get('velocity')
            if v is None:
                v = float(m.velocityLimit[iv[i]])
            if v and v > 0 and math.isfinite(v):
                vel[i] = v
        self.lower, self.upper, self.velocity_limit = lower, upper, vel

    # -- q <-> Pinocchio configuration -------------------------------------------------------
    def base_identity_config(self) -> np.ndarray:
        """A Pinocchio configuration with the free flyer at the identity pose, joints at 0."""
        qp = np.zeros(self.nq_pin)
        qp[6] = 1.0
        if self.has_continuous:
            qp[self._ct_q] = 1.0
        return qp

    def fill_pin_q(self, q: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write the joint part of ``out`` (a Pinocchio configuration) from q; returns out."""
        out[self._sc_q] = q[self._sc]
        if self.has_continuous:
            a = q[self._ct]
            out[self._ct_q] = np.cos(a)
            out[self._ct_q + 1] = np.sin(a)
        return out

    def from_pin_q(self, qp: np.ndarray) -> np.ndarray:
        """The shape q (n,) of a Pinocchio configuration (nq,) (continuous joints: the angle
        of (cos, sin))."""
        q = np.zeros(self.n)
        q[self._sc] = qp[self._sc_q]
        if self.has_continuous:
            q[self._ct] = np.arctan2(qp[self._ct_q + 1], qp[self._ct_q])
        return q

    def neutral(self) -> np.ndarray:
        """All joints at 0, clipped into their position limits."""
        return np.clip(np.zeros(self.n), self.lower, self.upper)

    # -- JointState -> (q, qdot) --------------------------------------------------------------
    def joint_state_to_q(
        self,
        names: Sequence[str],
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
        q_default: ArrayLike | None = None,
        ignore: Collection[str] = frozenset(),
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Map a JointState (names, positions[, velocities]) onto (q, qdot).

        Joints of the model that the message does not name keep ``q_default`` (neutral if None)
        and zero velocity.  Names in ``ignore`` are skipped.  Unknown names raise
        UnknownJointError (naming all of them); NaN/inf, duplicate names and length mismatches
        raise BadInputError.  An empty ``velocities`` (as ROS sends it) means "not given".
        """
        names = list(names)
        pos = np.asarray(positions, dtype=float).reshape(-1)
        if len(pos) != len(names):
            raise BadInputError(f'joint state has {len(names)} names but {len(pos)} positions')
        vel = None if velocities is None else np.asarray(velocities, dtype=float).reshape(-1)
        if vel is not None:
            if vel.size == 0:
                vel = None
            elif len(vel) != len(names):
                raise BadInputError(f'joint state has {len(names)} names but {len(vel)} velocities')
        if q_default is None:
            q = self.neutral()
        else:
            q = np.array(q_default, dtype=float).reshape(-1)
            if q.shape != (self.n,):
                raise BadInputError(
                    f'q_default has {q.size} entries, the model has {self.n} joints'
                )
        qdot = np.zeros(self.n)
        seen: set[str] = set()
        for nm in names:
            if nm in seen:
                raise BadInputError(f'joint {nm!r} appears twice in the joint state')
            seen.add(nm)
        src, idx, unknown = match_joint_names(self.index, names, ignore)
        if unknown:
            raise UnknownJointError(
                f'unknown joint name(s) {", ".join(map(repr, unknown))}; the model has: '
                f'{", ".join(self.names)}'
            )
        if idx:
            p = pos[src]
            if not np.all(np.isfinite(p)):
                bad = [names[k] for k in src if not math.isfinite(pos[k])]
                raise BadInputError(f'non-finite position for joint(s) {", ".join(bad)}')
            q[idx] = p
            if vel is not None:
                v = vel[src]
                if not np.all(np.isfinite(v)):
                    bad = [names[k] for k in src if not math.isfinite(vel[k])]
                    raise BadInputError(f'non-finite velocity for joint(s) {", ".join(bad)}')
                qdot[idx] = v
        return q, qdot
