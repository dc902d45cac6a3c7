"""A plan request read and checked, the planner's options, and the trajectory of a path.

:func:`read_request` turns the arguments of :func:`gauge_ros.planning.plan_attitude` into a
:class:`Request` (one-line :class:`~gauge_ros.errors.BadInputError` /
:class:`~gauge_ros.errors.UnknownJointError` / :class:`~gauge_ros.errors.PlanningError` for a
malformed one); :class:`PlanOptions` holds the tuning both objectives share, with their
defaults; :func:`make_trajectory` samples a planned path as the returned
:class:`~gauge_ros.trajectory.JointTrajectory`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray, IndexArray
from gauge_ros.errors import BadInputError, PlanningError, UnknownJointError
from gauge_ros.gauge import so3
from gauge_ros.planning.feasibility import EFFORT_MARGIN
from gauge_ros.planning.holonomy import ShapeModel, base_rotations
from gauge_ros.planning.path import ShapePath
from gauge_ros.planning.servo_model import ServoModel
from gauge_ros.trajectory import JointTrajectory

#: position margin: min(POSITION_MARGIN rad (or m), 5 % of the joint range)
POSITION_MARGIN = 0.05
#: the default cap on a trajectory's points x joints: 80 MB per float array (positions,
#: velocities, accelerations, efforts: 320 MB); G1 (29 joints) 5.7 min at 1 kHz, 1.9 h at 50 Hz; the
#: falling cat (2 joints) 28 h at 50 Hz
MAX_TRAJECTORY_VALUES = 10_000_000
#: the default cap on the solver's wall time (s): 5x the slowest refusal of bench/plan_grid.py
#: (hextilt, 3-10 s; every plan of the other robots < 1 s), so a request never holds a planner
#: for minutes
MAX_PLANNING_TIME = 60.0

#: rad: the default predicted executed error the servo-aware aim stops at
AIM_TOLERANCE = 1e-4

ShapeSpec = ArrayLike | Mapping[str, float] | None


@dataclass(frozen=True)
class PlanOptions:
    """The planner's tuning, shared by both objectives (:func:`gauge_ros.planning.plan_attitude`).

    Attributes:
        position_margin: the plan keeps min(position_margin, 5 % of the range) from each
            position limit (rad or m).
        tolerance: the internal holonomy error the refinement drives to (rad; the effort
            objective's final corrections go to 1e-2 of it).
        rate_hz: trajectory points per second (at least 21 points).
        max_iterations: Newton steps of one refinement (velocity objective).
        acceleration_limit: joint acceleration limit(s), one number or (n,) (None: none).
        effort_margin: the servo torque a plan needs (free-floating inverse dynamics + URDF
            damping and friction) stays at or below this share of the URDF effort limit, in
            (0, 1]; the rest is the servo's authority for feedback.  A request that does not
            fit within it is refused in one line naming it.
        harmonics: harmonics of the effort objective's loops.
        max_effort_steps: descent steps of the effort objective at the full angle (it stops
            earlier below 1 % per step; G1 45 deg of pitch in 10 s takes 45: int tau^2 dt
            0.43, at 25 it stopped at 0.55).
        max_trajectory_values: the most trajectory points x joints a request may ask for
            (duration x ``rate_hz``, or the given times); more is refused before anything is
            allocated (:func:`check_trajectory_size`).
        max_planning_time: s of solver wall time; a plan still running then is refused
            (:mod:`gauge_ros.planning.deadline`).  0 or inf: no cap.
        servo: the servo law the trajectory will be executed through
            (:class:`~gauge_ros.planning.servo_model.ServoModel`), or None (default: ideal
            tracking, the plan as today).  Given, the planner predicts the executed rotation
            through it and aims so that it hits the target
            (:mod:`gauge_ros.planning.servo_aim`; zero angular momentum only).
        aim_tolerance: rad: the servo-aware aim stops at this predicted executed error
            (default 1e-4 rad, 0.0057 deg: well below what the servo prediction itself is
            good for).
    """

    position_margin: float = POSITION_MARGIN
    tolerance: float = 1e-9
    rate_hz: float = 50.0
    max_iterations: int = 40
    acceleration_limit: ArrayLike | None = None
    effort_margin: float = EFFORT_MARGIN
    harmonics: int = 4
    max_effort_steps: int = 50
    max_trajectory_values: int = MAX_TRAJECTORY_VALUES
    max_planning_time: float = MAX_PLANNING_TIME
    servo: ServoModel | None = None
    aim_tolerance: float = AIM_TOLERANCE


class Request(NamedTuple):
    """A plan request as the planner reads it (:func:`read_request`)."""

    R_target: FloatArray  # the target rotation (base frame at the start)
    T: float  # the duration (s)
    q0: FloatArray  # the start shape
    idx: IndexArray  # the moved joints (model indices)
    d_fixed: FloatArray | None  # a given final shape's offset from the start, or None
    free_end: bool  # the final shape is free (return_to_start false, no final)


def read_request(
    model: Any,
    target: ArrayLike,
    duration: Any,
    start: Any = None,
    joints: Sequence[str] | None = None,
    final: Any = None,
    return_to_start: bool = True,
) -> Request:
    """The request of :func:`gauge_ros.planning.plan_attitude` checked and read.

    Raises one-line errors for a bad rotation, duration, start or final shape, and unknown or
    fixed joints (arguments: those of :func:`gauge_ros.planning.plan_attitude`).
    """
    names = list(model.joint_names)
    n = len(names)
    R_target = _as_rotation(target)
    T = _duration(duration)
    lower = np.asarray(model.lower, dtype=float).reshape(n)
    upper = np.asarray(model.upper, dtype=float).reshape(n)
    q0 = _shape_vector(model, start, 'start')
    _check_inside(names, q0, lower, upper, 'start')
    idx = _moving_joints(names, lower, upper, joints, return_to_start)
    d_fixed, free_end = _end_shape(model, names, idx, q0, lower, upper, final, return_to_start)
    return Request(R_target, T, q0, idx, d_fixed, free_end)


def _as_rotation(target: ArrayLike) -> FloatArray:
    """3x3 rotation matrix from a 3x3 matrix or a (w, x, y, z) quaternion (normalised)."""
    arr = np.asarray(target, dtype=float)
    if arr.shape == (3, 3):
        if not np.all(np.isfinite(arr)):
            raise BadInputError('target rotation: NaN or infinite entry')
        U, _, Vt = np.linalg.svd(arr)
        R: FloatArray = U @ Vt
        if np.linalg.det(R) < 0 or np.linalg.norm(R - arr) > 1e-3:
            raise BadInputError('target rotation: not a rotation matrix')
        return R
    if arr.shape == (4,):
        if not np.all(np.isfinite(arr)):
            raise BadInputError('target rotation: quaternion has NaN or infinite components')
        nrm = float(np.linalg.norm(arr))
        if nrm < 1e-6:
            raise BadInputError('target rotation: zero quaternion')
        return np.asarray(so3.matrix_from_quat(arr / nrm), dtype=float)
    raise BadInputError(
        f'target rotation: expected a 3x3 matrix or a (w,x,y,z) quaternion, got shape {arr.shape}'
    )


def _duration(duration: Any) -> float:
    """The plan duration T in s: a finite number > 0 (anything ``float()`` takes)."""
    try:
        T = float(duration)
    except (TypeError, ValueError):
        raise BadInputError(f'duration: not a number ({duration!r})') from None
    if not math.isfinite(T) or T <= 0:
        raise BadInputError(f'duration must be > 0 s, got {duration!r}')
    return T


def _moving_joints(
    names: list[str],
    lower: FloatArray,
    upper: FloatArray,
    joints: Sequence[str] | None,
    return_to_start: bool,
) -> IndexArray:
    """Indices of the joints allowed to move (default: every joint with a range)."""
    n = len(names)
    if joints is None or len(joints) == 0:
        idx = np.array(
            [
                i
                for i in range(n)
                if upper[i] - lower[i] > 1e-9 or not np.isfinite(upper[i] - lower[i])
            ],
            dtype=int,
        )
    else:
        unknown = [j for j in joints if j not in names]
        if unknown:
            raise UnknownJointError(f'unknown joint(s) {unknown}; the model has {names}')
        idx = np.array(sorted({names.index(j) for j in joints}), dtype=int)
    if len(idx) < 2 and return_to_start:
        raise PlanningError(
            f'a closed shape loop needs at least 2 movable joints, got {[names[i] for i in idx]} '
            f'(one joint alone cannot turn the base and come back: the loop encloses no area)'
        )
    if len(idx) == 0:
        raise PlanningError('no joints allowed to move')
    return idx


def _end_shape(
    model: ShapeModel,
    names: list[str],
    idx: IndexArray,
    q0: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    final: ShapeSpec,
    return_to_start: bool,
) -> tuple[FloatArray | None, bool]:
    """``(d_fixed, free_end)``: the moved joints' displacement q_final - q0 (None: back to the
    start, or a free end) and whether the final shape is left free."""
    if return_to_start:
        return None, False
    if final is None:
        return None, True
    qf = _shape_vector(model, final, 'final', default=q0)
    _check_inside(names, qf, lower, upper, 'final')
    moved = set(idx.tolist())
    still = [names[i] for i in range(len(names)) if i not in moved and abs(qf[i] - q0[i]) > 1e-12]
    if still:
        raise BadInputError(f'final shape moves joint(s) {still} that are not allowed to move')
    return (qf - q0)[idx], False


def read_angular_momentum(angular_momentum: ArrayLike | None) -> FloatArray | None:
    """L (3,) in the inertial frame, or None when it is zero (paper: L = R I^S (omega + Omega))."""
    L = (
        np.zeros(3)
        if angular_momentum is None
        else np.asarray(angular_momentum, dtype=float).reshape(3)
    )
    if not np.all(np.isfinite(L)):
        raise BadInputError('angular momentum: NaN or infinite')
    return L if np.any(L) else None


def make_trajectory(
    names: list[str],
    path: ShapePath,
    T: float,
    rate_hz: float,
    times: ArrayLike | None = None,
    model: Any = None,
    angular_momentum: FloatArray | None = None,
) -> JointTrajectory:
    """The trajectory of ``path`` over ``T`` s (all model joints), with the effort feed-forward.

    Args:
        names: the model's joint names.
        path: the planned path.
        T: its duration (s).
        rate_hz: points per second (at least 21 points), where ``times`` is None.
        times: the sample times (s), or None.
        model: the robot; with inverse dynamics, every point gets its servo torque
            (:func:`servo_torques`).
        angular_momentum: (3,) L in the inertial frame = start base frame, or None (zero).

    Returns:
        The trajectory; at rest at both ends, and a closed loop ends exactly where it began.
    """
    t = np.linspace(0.0, T, _points(T, rate_hz)) if times is None else np.asarray(times, float)
    Q, V, Acc = path.in_time(t, T)
    if path.d is not None and not np.any(path.d) and not path.basis.linear:
        Q[-1] = Q[0]  # closed loop: identical to the last bit
    V[0] = V[-1] = 0.0
    Acc[0] = Acc[-1] = 0.0
    tau = None if model is None else servo_torques(model, t, Q, V, Acc, angular_momentum)
    return JointTrajectory(names, t, Q, V, Acc, tau)


def servo_torques(
    model: Any,
    t: FloatArray,
    Q: FloatArray,
    V: FloatArray,
    A: FloatArray,
    angular_momentum: FloatArray | None = None,
) -> FloatArray | None:
    """(N, n) the joint torques the servos must give along samples of a plan: the free-floating
    inverse dynamics (base free, no external wrench, zero gravity, zero linear momentum;
    :class:`~gauge_ros.model.dynamics.FreeFloatingDynamics`: ``M [a_b; qdd] + h = [0; tau]``)
    plus the URDF viscous damping ``b qdot``; Coulomb friction is left to the feedback (its sign
    flips at rest).  With angular momentum L the base twist carries ``R(t)^T L`` (paper eq.
    ``R^-1 L = I^S (omega + Omega)``), R(t) integrated along the samples
    (:func:`~gauge_ros.planning.holonomy.base_rotations`).  None for a model without inverse
    dynamics.  The torque :class:`~gauge_ros.planning.feasibility.DynamicLimits` checks against
    ``effort_margin`` of the URDF effort limit (there plus the friction)."""
    if not callable(getattr(model, 'inverse_dynamics', None)):
        return None
    Lb = None
    if angular_momentum is not None and np.any(angular_momentum):
        L = np.asarray(angular_momentum, dtype=float).reshape(3)
        Lb = np.einsum('nji,j->ni', base_rotations(model, t, Q, V, L), L)
    tau = np.asarray(model.inverse_dynamics(Q, V, A, Lb), dtype=float)
    damping = getattr(model, 'joint_damping', None)
    if damping is not None:
        tau = tau + np.asarray(damping, dtype=float).reshape(1, -1) * V
    out: FloatArray = tau
    return out


def _points(T: float, rate_hz: float) -> int:
    """The number of trajectory points over ``T`` s at ``rate_hz`` (at least 21)."""
    return max(int(math.ceil(T * rate_hz)), 20) + 1


def check_trajectory_size(
    n_joints: int, T: float, rate_hz: float, times: ArrayLike | None, cap: float
) -> None:
    """Refuse a trajectory of more than ``cap`` points x joints before it is allocated.

    Args:
        n_joints: the joints of the trajectory (every model joint).
        T: the duration (s).
        rate_hz: points per second, where ``times`` is None.
        times: the sample times the caller gave, or None.
        cap: :attr:`PlanOptions.max_trajectory_values`.

    Raises:
        BadInputError: one line naming the cap, over it (or for a cap that is not > 0).
    """
    cap = float(cap)
    if not cap > 0:
        raise BadInputError(f'max_trajectory_values must be > 0, got {cap:g}')
    if times is not None:
        points = float(np.size(times))
        what, hint = f'{_count(points)} trajectory times', 'fewer times'
    else:
        rate = float(rate_hz)
        points = T * rate  # a float: 1e300 s at 1e9 Hz is inf here, not an OverflowError
        if math.isfinite(points):
            points = float(_points(T, rate))  # the exact count (at least 21)
        what = f'duration {T:g} s at {rate:g} Hz is {_count(points)} points'
        hint = 'a shorter duration or a lower rate'
    values = points * n_joints
    if not values <= cap:
        raise BadInputError(
            f'{what} x {n_joints} joints = {_count(values, cap)} trajectory values, over '
            f'max_trajectory_values {_count(cap, values)} ({hint})'
        )


def _count(x: float, other: float | None = None) -> str:
    """A count for a message: exact below 10^6, else 3 digits (exact where that would read
    the same as ``other``)."""
    short = f'{x:.3g}'
    if math.isfinite(x) and (x < 1e6 or (other is not None and short == f'{other:.3g}')):
        return f'{x:.0f}'
    return short


def _shape_vector(
    model: ShapeModel, value: ShapeSpec, what: str, default: ArrayLike | None = None
) -> FloatArray:
    """The shape ``value`` (an (n,) vector or {joint: value}; None: ``default``, else neutral)."""
    names = list(model.joint_names)
    n = len(names)
    if default is None:
        default = np.asarray(model.neutral(), dtype=float).reshape(n)
    if value is None:
        q = np.array(default, dtype=float)
    elif isinstance(value, Mapping):
        q = np.array(default, dtype=float)
        for k, v in value.items():
            if k not in names:
                raise UnknownJointError(f'{what} shape: unknown joint {k!r}; the model has {names}')
            q[names.index(k)] = float(v)
    else:
        q = np.asarray(value, dtype=float).reshape(-1)
        if q.shape[0] != n:
            raise BadInputError(f'{what} shape: {q.shape[0]} values for {n} joints')
    if not np.all(np.isfinite(q)):
        raise BadInputError(f'{what} shape: NaN or infinite value')
    return q


def _check_inside(
    names: list[str], q: FloatArray, lower: FloatArray, upper: FloatArray, what: str
) -> None:
    """Raise when the shape ``q`` is outside the joint limits (1e-9 of slack)."""
    bad = [
        f'{names[i]}={q[i]:.4g} not in [{lower[i]:.4g}, {upper[i]:.4g}]'
        for i in range(len(q))
        if q[i] < lower[i] - 1e-9 or q[i] > upper[i] + 1e-9
    ]
    if bad:
        raise BadInputError(f'{what} shape outside the joint limits: ' + '; '.join(bad))
