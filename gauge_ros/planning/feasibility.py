"""Dynamic feasibility of a shape path, and the exact shortest duration by time scaling.

A plan is a geometric path ``q(sigma)`` run on the clock ``sigma = s(t / T)``
(:mod:`gauge_ros.planning.path`).  With zero angular momentum the base rotation depends on the
path only (paper eq. (cat_equation) ``omega dt = -A(q) dq``), so the same path at any duration
``T' = T / r`` turns the base by the same rotation.  Its kinematics scale exactly:
``qdot -> r qdot``, ``qddot -> r^2 qddot``; the free-floating inverse-dynamics torque
(:class:`gauge_ros.model.dynamics.FreeFloatingDynamics`: ``M [a_b; qdd] + h = [0; tau]``, ``h``
quadratic in the velocities, the base twist linear in ``qdot`` at zero momentum) scales as
``r^2``.  The servo must also overcome the URDF joint damping (``b qdot``, scales as ``r``) and
Coulomb friction ``f`` (constant), so joint j needs ``|G r^2 + D r| + f`` with ``G`` the
inverse-dynamics torque and ``D = b qdot`` at duration T.  The largest ``r*`` for which every
limit holds at *every* ``r <= r*`` (first crossing of each limit, solved in closed form) gives
the shortest duration ``T / r*`` of the path: the path fits at every duration at least that
long, which is what makes the planner monotone in the duration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray, IndexArray
from gauge_ros.errors import BadInputError
from gauge_ros.planning.path import ShapePath

#: the plan keeps |qdot| <= VELOCITY_MARGIN * URDF velocity limit
VELOCITY_MARGIN = 0.95
#: the plan keeps the servo torque (inverse dynamics + damping + friction) at or below
#: EFFORT_MARGIN * URDF effort limit: the rest is for the servo's feedback
#: (:attr:`~gauge_ros.planning.PlanOptions.effort_margin`).  A lower margin tracks better where
#: it binds (the hextilt, friction 0.1 N m against 0.3-1 N m limits, 20 deg of yaw in 8 s in
#: the honest sim: 86 % of a wrist joint's limit, 7.2 deg of tracking error and 0.63 deg off
#: open loop at 0.9; 80 %, 3.3 deg and 0.26 deg at 0.85) but refuses more: the hextilt plans 22
#: of bench/plan_grid.py's 30 targets at 0.9, 18 at 0.85, 17 at 0.75 (docs/planning.md)
EFFORT_MARGIN = 0.9


def check_effort_margin(value: float) -> float:
    """``value`` as an effort margin: a share of the URDF effort limit in (0, 1]; a one-line
    :class:`BadInputError` otherwise (above 1 the plan would ask for more than the servo
    can give)."""
    try:
        m = float(value)
    except (TypeError, ValueError):
        raise BadInputError(f'effort_margin: not a number ({value!r})') from None
    if not 0.0 < m <= 1.0:
        raise BadInputError(
            f'effort_margin must be in (0, 1] (the share of the URDF effort limit a plan may '
            f'use), got {value!r}'
        )
    return m


@dataclass
class DynamicProfile:
    """What one path needs at duration ``T``, and how far it can be sped up.

    ``scale``: the largest r with every limit met at every duration >= T / r (``inf``: no
    finite limit binds).  Ratios are peaks over the moved joints at T (effort ratio: servo torque
    incl. damping and friction over the URDF effort limit).  ``effort_integral``: the integral
    of |tau|^2 dt of the servo torques (inverse dynamics + damping), N^2 m^2 s."""

    T: float
    scale: float
    limiting: str
    peak_velocity_ratio: float
    peak_acceleration_ratio: float
    peak_effort_ratio: float
    peak_effort: float
    peak_effort_joint: str
    effort_integral: float
    exact: bool = True
    #: (n,) per joint: the largest r with that joint's limits met at every duration >= T / r
    #: (velocity, acceleration and effort; ``inf``: no finite limit binds)
    joint_scale: FloatArray | None = None

    @property
    def shortest_duration(self) -> float:
        """T / r*: the shortest duration at which this path meets every limit (s)."""
        return self.T / self.scale if self.scale > 0 else math.inf

    @property
    def feasible(self) -> bool:
        """Whether the path meets every limit at this duration (scale >= 1)."""
        return self.scale >= 1.0 - 1e-12


def acceleration_limits(value: ArrayLike | None, n: int) -> FloatArray:
    """(n,) joint acceleration limits (rad/s^2 or m/s^2) from a number, n numbers or None
    (no limit)."""
    if value is None:
        return np.full(n, np.inf)
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.full(n, float(a[0]))
    if a.shape != (n,) or np.any(np.isnan(a)) or np.any(a <= 0):
        raise BadInputError(
            f'acceleration_limit: expected one number > 0 or {n} numbers > 0, got {value!r}'
        )
    return a


def _first_crossing(G: FloatArray, D: FloatArray, c: FloatArray) -> FloatArray:
    """Smallest r > 0 with |G r^2 + D r| = c, elementwise (inf where there is none)."""
    best = np.full(G.shape, np.inf)
    lin = np.abs(G) < 1e-14 * (np.abs(D) + 1e-300)
    Gs = np.where(lin, 1.0, G)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        for sgn in (1.0, -1.0):
            k = -sgn * c  # G r^2 + D r + k = 0
            disc = D * D - 4.0 * Gs * k
            sq = np.sqrt(np.maximum(disc, 0.0))
            quad = (~lin) & (disc >= 0)
            r_lin = np.where(lin & (D != 0), -k / np.where(D != 0, D, 1.0), np.inf)
            for r in ((-D + sq) / (2.0 * Gs), (-D - sq) / (2.0 * Gs)):
                ok = quad & np.isfinite(r) & (r > 0) & (r < best)
                best = np.where(ok, r, best)
            ok = np.isfinite(r_lin) & (r_lin > 0) & (r_lin < best)
            best = np.where(ok, r_lin, best)
    return best


class DynamicLimits:
    """Velocity, acceleration and effort limits of the moved joints ``idx`` of ``model``.

    Effort limits, damping and friction come from the URDF (``model.effort_limit``,
    ``joint_damping``, ``joint_friction``); a model without inverse dynamics (no
    ``inverse_dynamics`` method) is checked for velocity and acceleration only."""

    def __init__(
        self,
        model: Any,
        names: list[str],
        idx: IndexArray,
        vlim: FloatArray,
        acc_limit: FloatArray,
        effort_margin: float = EFFORT_MARGIN,
    ) -> None:
        self.model, self.names, self.idx = model, names, idx
        n = len(names)
        self.vlim = np.where((vlim > 0) & np.isfinite(vlim), vlim, np.inf)[idx]
        self.acc = acc_limit[idx]
        self.has_dynamics = callable(getattr(model, 'inverse_dynamics', None))

        def arr(name: str, default: float) -> FloatArray:
            v = getattr(model, name, None)
            return np.full(n, default) if v is None else np.asarray(v, dtype=float).reshape(n)

        # effort: every joint (held joints carry reaction torques too)
        self.effort = arr('effort_limit', np.inf)
        self.damping = arr('joint_damping', 0.0)
        self.friction = arr('joint_friction', 0.0)
        self.effort_margin = float(effort_margin)

    def _name(self, j: int) -> str:
        return self.names[self.idx[j]]

    def acceleration_capability(self, q0: FloatArray) -> FloatArray:
        """(nj,) the acceleration each moved joint can be given alone at the start shape, at
        rest, with the base free and the other joints held: the column ``M_red[:, j]`` of the
        free-floating inverse dynamics (unit acceleration of joint j) against every joint's
        effort margin (minus its friction), and the acceleration limit.  A guess for the loop
        amplitudes (the refinement does not use it as a constraint)."""
        nj = len(self.idx)
        cap = self.acc.copy()
        if not self.has_dynamics or nj == 0:
            return cap
        n = len(self.names)
        A = np.zeros((nj, n))
        A[np.arange(nj), self.idx] = 1.0
        Q = np.tile(q0, (nj, 1))
        Mred = np.abs(self.model.inverse_dynamics(Q, np.zeros((nj, n)), A))  # (nj, n)
        room = np.maximum(self.effort_margin * self.effort - self.friction, 0.0)
        with np.errstate(divide='ignore', invalid='ignore'):
            per = np.where(Mred > 0, room[None, :] / Mred, np.inf)
        out: FloatArray = np.minimum(cap, np.min(per, axis=1))
        return out

    def servo_model(self, q0: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(room, damping, inertia)`` of the moved joints at the start shape: the torque a
        servo has left for the motion (``effort_margin * effort - friction``, ``inf`` without a
        limit), the URDF damping ``b`` and the diagonal of the free-floating (base free) joint
        inertia ``M_red[j, j]``.  Joint j alone then needs about ``|M_red[j, j] qddot_j + b_j
        qdot_j| <= room_j``: the planner's cheap proxy of the inverse-dynamics torque."""
        nj = len(self.idx)
        room = np.maximum(self.effort_margin * self.effort - self.friction, 0.0)[self.idx]
        damping = self.damping[self.idx].copy()
        inertia = np.zeros(nj)
        if self.has_dynamics and nj:
            n = len(self.names)
            A = np.zeros((nj, n))
            A[np.arange(nj), self.idx] = 1.0
            Mred = self.model.inverse_dynamics(np.tile(q0, (nj, 1)), np.zeros((nj, n)), A)
            inertia = np.abs(np.asarray(Mred, dtype=float)[np.arange(nj), self.idx])
        return room, damping, inertia

    def profile(
        self,
        path: ShapePath,
        T: float,
        angular_momentum: FloatArray | None = None,
        rotations: Any = None,
    ) -> DynamicProfile:
        """:class:`DynamicProfile` of ``path`` at duration T (module docstring).  With
        angular momentum L (inertial frame) the base rotations ``rotations(t) -> (N, 3, 3)``
        give the body momentum ``R^T L``; time scaling is then only approximate."""
        N = max(400, 48 * path.basis.K)
        t = np.linspace(0.0, T, N + 1)
        Q, V, A = path.in_time(t, T)
        Va, Aa = V[:, self.idx], A[:, self.idx]
        ratio_v = np.max(np.abs(Va), axis=0) / self.vlim
        ratio_a = np.max(np.abs(Aa), axis=0) / self.acc
        r_cands: list[tuple[float, str]] = []
        with np.errstate(divide='ignore'):
            r_v = VELOCITY_MARGIN / ratio_v
            r_a = np.sqrt(1.0 / ratio_a)
        joint_scale = np.full(len(self.names), np.inf)
        joint_scale[self.idx] = np.minimum(r_v, r_a)
        for j in range(len(self.idx)):
            r_cands.append(
                (float(r_v[j]), f'{self._name(j)}: velocity limit {self.vlim[j]:g} (URDF)')
            )
            r_cands.append((float(r_a[j]), f'{self._name(j)}: acceleration limit {self.acc[j]:g}'))
        peak_e, peak_ratio_e, peak_joint, integral = 0.0, 0.0, '', 0.0
        exact = angular_momentum is None
        if self.has_dynamics:
            Lb = None
            if angular_momentum is not None and rotations is not None:
                Rs = np.asarray(rotations(t, Q, V), dtype=float)
                Lb = np.einsum('nji,j->ni', Rs, angular_momentum)
            G = self.model.inverse_dynamics(Q, V, A, Lb)
            D = self.damping[None, :] * V
            moving = np.max(np.abs(V), axis=0) > 0
            f = np.where(moving, self.friction, 0.0)
            tau = G + D
            need = np.abs(tau) + f[None, :]
            peak_j = np.max(need, axis=0)
            jr = peak_j / self.effort
            jmax = int(np.argmax(np.where(np.isfinite(jr), jr, -1.0))) if len(jr) else 0
            peak_e = float(peak_j[jmax]) if len(jr) else 0.0
            peak_ratio_e = float(jr[jmax]) if len(jr) and np.isfinite(jr[jmax]) else 0.0
            peak_joint = self.names[jmax] if len(jr) else ''
            sq = np.sum(tau * tau, axis=1)
            integral = float(np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(t)))
            c = self.effort_margin * self.effort - f
            r_e = np.min(_first_crossing(G, D, np.broadcast_to(c, G.shape)), axis=0)
            r_e = np.where(np.isfinite(self.effort) & moving & (c <= 0), 0.0, r_e)
            joint_scale = np.minimum(joint_scale, r_e)
            for j in range(len(self.names)):
                r_cands.append(
                    (
                        float(r_e[j]),
                        f'{self.names[j]}: effort margin {self.effort_margin:g} of the effort '
                        f'limit {self.effort[j]:g} (URDF; friction {self.friction[j]:g}, '
                        f'damping {self.damping[j]:g})',
                    )
                )
        scale, limiting = min(r_cands, key=lambda rc: rc[0]) if r_cands else (math.inf, '')
        return DynamicProfile(
            T=T,
            scale=scale,
            limiting=limiting,
            peak_velocity_ratio=float(np.max(np.where(np.isfinite(ratio_v), ratio_v, 0.0)))
            if len(ratio_v)
            else 0.0,
            peak_acceleration_ratio=float(np.max(np.where(np.isfinite(ratio_a), ratio_a, 0.0)))
            if len(ratio_a)
            else 0.0,
            peak_effort_ratio=peak_ratio_e,
            peak_effort=peak_e,
            peak_effort_joint=peak_joint,
            effort_integral=integral,
            exact=exact,
            joint_scale=joint_scale,
        )
