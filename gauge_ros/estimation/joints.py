"""sensor_msgs/JointState -> shape coordinates ``q`` at the sensor rate (pure, no rclpy).

``q`` has one entry per movable joint in the model's ``joint_names`` order (DESIGN.md); it
parametrises the shape ``s^j`` of paper eq. (1) ``x^j = R s^j + c``.  The name matching is the
model's own (:func:`gauge_ros.model.joints.match_joint_names`, also behind
``FreeFloatingModel.joint_state_to_q`` and replay), so the live nodes and replay read a message
the same way; this class adds what a 1 kHz stream needs: the gather plan of a message layout is
computed once and cached, joints a message leaves out keep their last value, and every problem
is a :class:`~gauge_ros.estimation.cleaning.BadSample` of a named kind.

Joint names the model lacks (a gripper, a wheel the URDF leaves out) are, by default, skipped
and the rest of the message is used, as robot_state_publisher does; each new such name is
reported once (:func:`unknown_joint_warning`, one line, the same words live and in replay).
``strict=True`` refuses such a message (``BadSample`` kind ``unknown_joint``) instead.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray, IndexArray
from gauge_ros.estimation.cleaning import BadSample
from gauge_ros.model.joints import match_joint_names

_Plan = tuple[IndexArray, IndexArray, int]


def unknown_joint_warning(name: str) -> str:
    """The one-line warning for a joint name the robot model lacks (logged once per name)."""
    return (
        f"joint '{name}' in joint_states is not in the robot model: ignored "
        '(list it in ignore_joints to silence this, or set strict_joints to refuse such messages)'
    )


class ShapeModel(Protocol):
    """What the mapper needs of :class:`gauge_ros.model.FreeFloatingModel`."""

    @property
    def joint_names(self) -> Sequence[str]:
        """The model's joints, in the order of q."""
        ...

    def neutral(self) -> ArrayLike:
        """The q of joints that no message has given yet."""
        ...


class JointStateMapper:
    """sensor_msgs/JointState -> ``(q, qdot)`` in the model's joint order, fast and strict.

    * joints in ``ignore_joints`` or in the model's own ``ignore_joints`` (held joints, fixed
      URDF joints) are skipped wherever they appear (a name the model moves is never skipped,
      as in ``FreeFloatingModel.joint_state_to_q``);
    * joints missing from a message keep their last value (robots that split joint_states),
      velocity 0;
    * names the model lacks: skipped, the sample used (``ignored`` counts such samples,
      ``last_ignored`` is the number of names skipped in the latest one, ``unknown_names`` the
      names seen so far); ``on_unknown(name)`` is called once per new name (e.g. to log
      :func:`unknown_joint_warning`).  A message with no model joint at all, or with ``strict``
      any unknown name, is a :class:`BadSample` of kind ``unknown_joint``;
    * raises :class:`BadSample` with kind ``length_mismatch``, ``nan`` or ``unknown_joint``.
    ``qdot`` is None when the message carries no velocities.  The name -> index plan of a
    message layout is computed once and cached (the hot path is two numpy gathers).
    """

    #: message layouts remembered (a robot sends one or a few)
    MAX_LAYOUTS = 64

    def __init__(
        self,
        model: ShapeModel,
        ignore_joints: Iterable[str] = (),
        strict: bool = False,
        on_unknown: Callable[[str], None] | None = None,
    ) -> None:
        self.strict = bool(strict)
        self.on_unknown = on_unknown
        self.unknown_names: set[str] = set()
        self.ignored = 0
        self.last_ignored = 0
        self.names = list(model.joint_names)
        self.index = {n: i for i, n in enumerate(self.names)}
        model_ignore: Iterable[str] = getattr(model, 'ignore_joints', ()) or ()
        self.ignore = frozenset(ignore_joints or ()) | frozenset(model_ignore)
        self.q: FloatArray = np.array(model.neutral(), dtype=float)
        self._cache: dict[tuple[str, ...], _Plan] = {}

    def _plan(self, names: tuple[str, ...]) -> _Plan:
        plan = self._cache.get(names)
        if plan is None:
            src, dst, unknown = match_joint_names(self.index, names, self.ignore)
            if unknown and (self.strict or not src):
                raise BadSample(
                    'unknown_joint',
                    f'joints not in the robot model: {unknown[:5]}'
                    + (f' (+{len(unknown) - 5} more)' if len(unknown) > 5 else '')
                    + (
                        ' (list them in parameter ignore_joints to skip them)'
                        if self.strict
                        else ' and no joint of the model in the message'
                    ),
                )
            if len(set(names)) != len(names):
                raise BadSample('length_mismatch', 'joint names repeat in one message')
            for nm in unknown:
                if nm not in self.unknown_names:
                    self.unknown_names.add(nm)
                    if self.on_unknown is not None:
                        self.on_unknown(nm)
            plan = (np.array(src, dtype=np.intp), np.array(dst, dtype=np.intp), len(unknown))
            if len(self._cache) > self.MAX_LAYOUTS:
                self._cache.clear()
            self._cache[names] = plan
        return plan

    def map(
        self,
        names: Sequence[str],
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
    ) -> tuple[FloatArray, FloatArray | None]:
        """``(q, qdot)`` of one message; ``qdot`` None when it has no velocities."""
        layout = tuple(names)
        n = len(layout)
        pos = np.asarray(positions, dtype=float)
        if pos.shape != (n,):
            raise BadSample('length_mismatch', f'{n} names but {pos.size} positions')
        vel = None
        if velocities is not None:
            vel = np.asarray(velocities, dtype=float)
            if vel.size == 0:
                vel = None  # ROS sends an empty list for "no velocities"
            elif vel.shape != (n,):
                raise BadSample('length_mismatch', f'{n} names but {vel.size} velocities')
        msg_idx, model_idx, n_unknown = self._plan(layout)
        p = pos[msg_idx]
        if not np.isfinite(p).all():
            bad = [layout[k] for k in msg_idx[~np.isfinite(p)]]
            raise BadSample('nan', f'non-finite positions for {bad[:5]}')
        q = self.q.copy()
        q[model_idx] = p
        qdot = None
        if vel is not None:
            v = vel[msg_idx]
            if not np.isfinite(v).all():
                bad = [layout[k] for k in msg_idx[~np.isfinite(v)]]
                raise BadSample('nan', f'non-finite velocities for {bad[:5]}')
            qdot = np.zeros_like(q)
            qdot[model_idx] = v
        self.q = q
        self.last_ignored = n_unknown
        if n_unknown:
            self.ignored += 1
        return q, qdot
