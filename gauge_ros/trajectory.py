"""Joint trajectories: the shape path q(t) that the planner emits, the simulator tracks and the
gauge core integrates along.

A :class:`JointTrajectory` is a list of knots ``(t_k, q_k, qdot_k, qddot_k)`` for ``n`` named
joints, optionally with the joint torque ``tau_k`` each knot needs (the planner's effort
feed-forward: free-floating inverse dynamics plus the URDF damping, trajectory_msgs'
``effort``; it does not enter the interpolation).  Between knots it is interpolated piecewise
by polynomials in the normalised segment time ``u = (t - t_k) / h_k`` (``h_k = t_{k+1} - t_k``):

* positions only: linear (``qdot`` is the segment slope);
* positions + velocities: cubic Hermite (C1), the interpolation ros2_control's
  joint_trajectory_controller uses when velocities are given;
* positions + velocities + accelerations: quintic Hermite (C2).

Before the first knot the trajectory holds the first point, after the last knot it holds the
last point; a held point has zero velocity (q is constant there).

The shape path enters the paper's holonomy integral ``Omega = A(q) qdot`` (paper eq. (1)
``x = R s`` with ``s = s(q)``): only the path and its parametrisation matter, so the sampled
velocities ``qdot(t)`` are as important as the positions.

Serialised form (``to_dict``/``from_dict``), the plan.json layout::

    {"joint_names": ["j1", ...],
     "points": [{"t": 0.0, "positions": [...], "velocities": [...], "accelerations": [...],
                 "effort": [...]}, ...]}

``velocities``/``accelerations``/``effort`` are optional but must then be given for every point
or for none.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError, UnknownJointError

__all__ = ['JointTrajectory', 'minimum_jerk']


def minimum_jerk(u: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Minimum-jerk rest-to-rest profile ``s(u) = 10 u^3 - 15 u^4 + 6 u^5`` and its first two
    derivatives ``(s, ds/du, d2s/du2)``, u clipped into [0, 1]: s' and s'' vanish at both ends,
    so a path traversed with it starts and stops at rest with zero acceleration."""
    x = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    s = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
    ds = 30.0 * x * x * (1.0 - x) ** 2
    dds = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return s, ds, dds


def _as_matrix(name: str, value: ArrayLike, K: int, n: int) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BadInputError(f'trajectory {name}: not numeric ({exc})') from None
    if arr.ndim == 1 and n == 1 and arr.shape[0] == K:
        arr = arr.reshape(K, 1)
    if arr.shape != (K, n):
        raise BadInputError(
            f'trajectory {name}: shape {arr.shape}, expected ({K}, {n}) ({K} points x {n} joints)'
        )
    if not np.all(np.isfinite(arr)):
        k = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise BadInputError(f'trajectory {name}: NaN or infinite value at point {k}')
    return arr


class JointTrajectory:
    """Piecewise-polynomial joint trajectory (see module docstring).

    Parameters
    ----------
    joint_names : sequence of str, unique, n names.
    times : (K,) strictly increasing seconds (any origin), K >= 1.
    positions : (K, n) rad (revolute/continuous) or m (prismatic).
    velocities : (K, n) or None.
    accelerations : (K, n) or None (needs velocities).
    efforts : (K, n) joint torques (N m or N) or None: a feed-forward carried along, not
        interpolated.

    Raises :class:`gauge_ros.errors.BadInputError` for malformed input.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        times: ArrayLike,
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
        accelerations: ArrayLike | None = None,
        efforts: ArrayLike | None = None,
    ) -> None:
        if isinstance(joint_names, str):
            raise BadInputError('trajectory joint_names: expected a list of names, got a string')
        names = [str(j) for j in joint_names]
        if len(set(names)) != len(names):
            dup = sorted({j for j in names if names.count(j) > 1})
            raise BadInputError(f'trajectory joint_names: duplicate names {dup}')
        try:
            t = np.asarray(times, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise BadInputError(f'trajectory times: not numeric ({exc})') from None
        K, n = t.shape[0], len(names)
        if K == 0:
            raise BadInputError('trajectory: no points')
        if not np.all(np.isfinite(t)):
            raise BadInputError('trajectory times: NaN or infinite time')
        if K > 1:
            dt = np.diff(t)
            if np.any(dt <= 0.0):
                k = int(np.argmax(dt <= 0.0))
                raise BadInputError(
                    f'trajectory times: not strictly increasing at point {k + 1} '
                    f'(t={t[k + 1]!r} after t={t[k]!r})'
                )
        self._names = names
        self._index = {j: i for i, j in enumerate(names)}
        self._t = t
        self._q = _as_matrix('positions', positions, K, n)
        self._v = None if velocities is None else _as_matrix('velocities', velocities, K, n)
        if accelerations is not None and velocities is None:
            raise BadInputError('trajectory: accelerations given without velocities')
        self._a = (
            None if accelerations is None else _as_matrix('accelerations', accelerations, K, n)
        )
        self._e = None if efforts is None else _as_matrix('effort', efforts, K, n)
        for arr in (self._t, self._q, self._v, self._a, self._e):
            if arr is not None:
                arr.setflags(write=False)
        self._coef = self._coefficients()

    # ------------------------------------------------------------------ properties
    @property
    def joint_names(self) -> list[str]:
        """The joint names, in column order (a copy)."""
        return list(self._names)

    @property
    def times(self) -> FloatArray:
        """Point times (K,), s, increasing."""
        return self._t

    @property
    def positions(self) -> FloatArray:
        """Positions (K, n) at the points."""
        return self._q

    @property
    def velocities(self) -> FloatArray | None:
        """Velocities (K, n) at the points, or None."""
        return self._v

    @property
    def accelerations(self) -> FloatArray | None:
        """Accelerations (K, n) at the points, or None."""
        return self._a

    @property
    def efforts(self) -> FloatArray | None:
        """Joint torques (K, n) at the points (the effort feed-forward), or None."""
        return self._e

    @property
    def num_points(self) -> int:
        """K, the number of points."""
        return self._t.shape[0]

    @property
    def num_joints(self) -> int:
        """n, the number of joints."""
        return len(self._names)

    @property
    def start_time(self) -> float:
        """Time of the first point, s."""
        return float(self._t[0])

    @property
    def end_time(self) -> float:
        """Time of the last point, s."""
        return float(self._t[-1])

    @property
    def duration(self) -> float:
        """``t_last - t_first`` in seconds."""
        return float(self._t[-1] - self._t[0])

    @property
    def interpolation(self) -> str:
        """'linear', 'cubic' or 'quintic'."""
        if self._v is None:
            return 'linear'
        return 'cubic' if self._a is None else 'quintic'

    def __len__(self) -> int:
        return self.num_points

    def __repr__(self) -> str:
        return (
            f'JointTrajectory({self.num_joints} joints, {self.num_points} points, '
            f't=[{self.start_time:g}, {self.end_time:g}] s, {self.interpolation})'
        )

    # ------------------------------------------------------------------ interpolation
    def _coefficients(self) -> FloatArray | None:
        """Per-segment polynomial coefficients in u in [0, 1]: (K-1, deg+1, n), low order first."""
        K = self.num_points
        if K < 2:
            return None
        h = np.diff(self._t)[:, None]
        p0, p1 = self._q[:-1], self._q[1:]
        dp = p1 - p0
        if self._v is None:
            return np.stack([p0, dp], axis=1)
        v0, v1 = self._v[:-1] * h, self._v[1:] * h  # d/du = h d/dt
        if self._a is None:
            c2 = 3.0 * dp - 2.0 * v0 - v1
            c3 = -2.0 * dp + v0 + v1
            return np.stack([p0, v0, c2, c3], axis=1)
        a0, a1 = self._a[:-1] * h * h, self._a[1:] * h * h
        c2 = 0.5 * a0
        c3 = 10.0 * dp - 6.0 * v0 - 4.0 * v1 - 1.5 * a0 + 0.5 * a1
        c4 = -15.0 * dp + 8.0 * v0 + 7.0 * v1 + 1.5 * a0 - a1
        c5 = 6.0 * dp - 3.0 * v0 - 3.0 * v1 - 0.5 * a0 + 0.5 * a1
        return np.stack([p0, v0, c2, c3, c4, c5], axis=1)

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(q, qdot, qddot)`` at time(s) ``t``: scalar -> (n,) each, array (M,) -> (M, n).

        Outside ``[t_first, t_last]`` the end point is held (qdot = qddot = 0).  The
        acceleration of the linear interpolation is zero inside segments.
        """
        t_arr = np.asarray(t, dtype=float)
        scalar = t_arr.ndim == 0
        tt = t_arr.reshape(-1)
        if not np.all(np.isfinite(tt)):
            raise BadInputError('trajectory sample time is NaN or infinite')
        M, n = tt.shape[0], self.num_joints
        q = np.empty((M, n))
        qd = np.zeros((M, n))
        qdd = np.zeros((M, n))
        before = tt <= self._t[0]
        after = tt >= self._t[-1]
        q[before] = self._q[0]
        q[after] = self._q[-1]
        inside = ~(before | after)
        if np.any(inside) and self._coef is not None:
            ti = tt[inside]
            k = np.clip(np.searchsorted(self._t, ti, side='right') - 1, 0, self.num_points - 2)
            h = (self._t[k + 1] - self._t[k])[:, None]
            u = ((ti - self._t[k]) / h[:, 0])[:, None]
            c = self._coef[k]  # (m, deg+1, n)
            deg = c.shape[1] - 1
            p = c[:, deg].copy()
            dp = np.zeros_like(p)
            ddp = np.zeros_like(p)
            for j in range(deg - 1, -1, -1):  # Horner with derivatives
                ddp = ddp * u + 2.0 * dp
                dp = dp * u + p
                p = p * u + c[:, j]
            q[inside] = p
            qd[inside] = dp / h
            qdd[inside] = ddp / (h * h)
        if scalar:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(q, qdot)`` at time(s) ``t`` (see :meth:`evaluate`)."""
        q, qd, _ = self.evaluate(t)
        return q, qd

    def resample(
        self, rate_hz: float, t_start: float | None = None, t_end: float | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Uniform samples ``(t, q, qdot)`` at ``rate_hz`` from ``t_start`` to ``t_end``
        (defaults: the trajectory's own span, end included when it falls on the grid)."""
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise BadInputError(f'resample rate must be a positive number, got {rate_hz!r}')
        t0 = self.start_time if t_start is None else float(t_start)
        t1 = self.end_time if t_end is None else float(t_end)
        if t1 < t0:
            raise BadInputError(f'resample: t_end {t1} before t_start {t0}')
        m = int(math.floor((t1 - t0) * rate_hz + 1e-9)) + 1
        ts = t0 + np.arange(m) / rate_hz
        q, qd = self.sample(ts)
        return ts, q, qd

    # ------------------------------------------------------------------ joint selection
    def index(self, joint_name: str) -> int:
        """Column of ``joint_name``; UnknownJointError (one line) if it has none."""
        try:
            return self._index[joint_name]
        except KeyError:
            raise UnknownJointError(
                f'trajectory has no joint {joint_name!r} (it has {self._names})'
            ) from None

    def subset(self, joint_names: Iterable[str]) -> JointTrajectory:
        """The trajectory of the named joints only, in the given order."""
        names = list(joint_names)
        idx = [self.index(j) for j in names]
        v = None if self._v is None else self._v[:, idx]
        a = None if self._a is None else self._a[:, idx]
        e = None if self._e is None else self._e[:, idx]
        return JointTrajectory(names, self._t, self._q[:, idx], v, a, e)

    def reorder(self, joint_names: Iterable[str]) -> JointTrajectory:
        """The same joints in another order (e.g. the model's ``joint_names``)."""
        names = list(joint_names)
        if sorted(names) != sorted(self._names):
            missing = sorted(set(self._names) - set(names))
            extra = sorted(set(names) - set(self._names))
            raise BadInputError(f'reorder: joint sets differ (missing {missing}, extra {extra})')
        return self.subset(names)

    def expand(
        self, joint_names: Sequence[str], default_positions: ArrayLike | None = None
    ) -> JointTrajectory:
        """Embed into a larger joint set (e.g. the model's ``joint_names``): joints this
        trajectory lacks hold ``default_positions[i]`` (default 0) with zero velocity (and zero
        effort, where the trajectory carries efforts).

        Raises :class:`UnknownJointError` if this trajectory has a joint not in ``joint_names``.
        """
        names = list(joint_names)
        unknown = [j for j in self._names if j not in names]
        if unknown:
            raise UnknownJointError(f'trajectory joints {unknown} are not among {names}')
        N, K = len(names), self.num_points
        d = np.zeros(N) if default_positions is None else np.asarray(default_positions, float)
        if d.shape != (N,):
            raise BadInputError(f'expand: default_positions has shape {d.shape}, expected ({N},)')
        q = np.tile(d, (K, 1))
        v = None if self._v is None else np.zeros((K, N))
        a = None if self._a is None else np.zeros((K, N))
        e = None if self._e is None else np.zeros((K, N))
        cols = [names.index(j) for j in self._names]
        q[:, cols] = self._q
        if v is not None:
            v[:, cols] = self._v
        if a is not None:
            a[:, cols] = self._a
        if e is not None:
            e[:, cols] = self._e
        return JointTrajectory(names, self._t, q, v, a, e)

    def shifted(self, dt: float) -> JointTrajectory:
        """The same trajectory with every time shifted by ``dt`` seconds."""
        return JointTrajectory(self._names, self._t + float(dt), self._q, self._v, self._a, self._e)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """plan.json layout (plain Python floats, JSON-serialisable)."""
        points = []
        for k in range(self.num_points):
            p = {'t': float(self._t[k]), 'positions': [float(x) for x in self._q[k]]}
            if self._v is not None:
                p['velocities'] = [float(x) for x in self._v[k]]
            if self._a is not None:
                p['accelerations'] = [float(x) for x in self._a[k]]
            if self._e is not None:
                p['effort'] = [float(x) for x in self._e[k]]
            points.append(p)
        return {'joint_names': list(self._names), 'points': points}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> JointTrajectory:
        """Inverse of :meth:`to_dict`; raises :class:`BadInputError` on a malformed dict."""
        if not isinstance(data, Mapping):
            raise BadInputError(f'trajectory: expected a mapping, got {type(data).__name__}')
        if 'joint_names' not in data or 'points' not in data:
            raise BadInputError('trajectory: needs "joint_names" and "points"')
        names = data['joint_names']
        points = data['points']
        if isinstance(names, str) or not isinstance(names, Sequence):
            raise BadInputError('trajectory "joint_names" must be a list of names')
        if isinstance(points, (str, Mapping)) or not isinstance(points, Sequence) or not points:
            raise BadInputError('trajectory "points" must be a non-empty list')
        t, q, v, a, e = [], [], [], [], []
        for k, p in enumerate(points):
            if not isinstance(p, Mapping) or 't' not in p or 'positions' not in p:
                raise BadInputError(f'trajectory point {k}: needs "t" and "positions"')
            t.append(p['t'])
            q.append(p['positions'])
            v.append(p.get('velocities'))
            a.append(p.get('accelerations'))
            e.append(p.get('effort'))

        def column(vals: list[Any], what: str) -> list[Any] | None:
            present = [x is not None for x in vals]
            if not any(present):
                return None
            if not all(present):
                k = present.index(False)
                raise BadInputError(
                    f'trajectory point {k}: "{what}" missing (give it for every point or for none)'
                )
            return vals

        try:
            qv = [list(map(float, row)) for row in q]
            vv = column(v, 'velocities')
            av = column(a, 'accelerations')
            ev = column(e, 'effort')
            vv = None if vv is None else [list(map(float, row)) for row in vv]
            av = None if av is None else [list(map(float, row)) for row in av]
            ev = None if ev is None else [list(map(float, row)) for row in ev]
            tv = [float(x) for x in t]
        except (TypeError, ValueError) as exc:
            raise BadInputError(f'trajectory: non-numeric value ({exc})') from None
        n = len(names)
        fields = (('positions', qv), ('velocities', vv), ('accelerations', av), ('effort', ev))
        for what, rows in fields:
            if rows is None:
                continue
            for k, row in enumerate(rows):
                if len(row) != n:
                    raise BadInputError(f'trajectory point {k}: {len(row)} {what} for {n} joints')
        return cls(names, tv, qv, vv, av, ev)

    @classmethod
    def from_samples(
        cls,
        joint_names: Sequence[str],
        times: ArrayLike,
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
    ) -> JointTrajectory:
        """Alias of the constructor for sampled (measured) data."""
        return cls(joint_names, times, positions, velocities)
