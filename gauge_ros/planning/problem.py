"""One planning request on its moved joints: effective limits, joint scales and the checks.

:class:`Problem` is what the guesses (:mod:`gauge_ros.planning.guess`), the refinement
(:mod:`gauge_ros.planning.refine`) and the duration search (:mod:`gauge_ros.planning.search`)
share: the limits with their margins (never excluding the start or final shape), the room and
the speed and acceleration amplitudes each joint may use, the servo-torque proxy, the internal
integrators' end rotation and the dense position check of a path.
"""

from __future__ import annotations

import math

import numpy as np

from gauge_ros._typing import FloatArray, IndexArray
from gauge_ros.errors import PlanningError
from gauge_ros.planning.feasibility import EFFORT_MARGIN
from gauge_ros.planning.holonomy import ShapeModel, attitude_in_time, holonomy_sigma
from gauge_ros.planning.path import TWO_PI, WARP_PEAK_RATE, Clock, ShapePath, clock_peaks, warp

#: the refinement keeps the sampled speeds (and the servo-torque proxy) within this share of
#: the limit, so that the dense checks have room
VEL_INTERNAL = 0.90
#: joint scale used when a joint has no finite limit
UNBOUNDED_SCALE = math.pi
#: the most loops (frequency k) a guess uses
MAX_LOOPS = 12


def acc_peak(k: int, peaks: tuple[float, float] = (WARP_PEAK_RATE, 10.0 / math.sqrt(3.0))) -> float:
    """Bound on max |d^2/du^2 sin(2 pi k s(u))| for a clock s (u = t/T) with the peaks
    ``(s'_max, s''_max)`` (default: the minimum-jerk warp, 1.875 and 10/sqrt(3)):
    ``(2 pi k s'_max)^2 + 2 pi k s''_max``."""
    w = TWO_PI * k
    return (w * peaks[0]) ** 2 + w * peaks[1]


class Problem:
    """One planning request on the moved joints ``idx``: effective limits (margins, never
    excluding the start/final shape), joint scales, the internal integrators' end rotation and
    the dense limit check (the guesses and the refinement are :mod:`gauge_ros.planning.guess`
    and :mod:`gauge_ros.planning.refine`)."""

    def __init__(
        self,
        model: ShapeModel,
        names: list[str],
        idx: IndexArray,
        q0: FloatArray,
        T: float,
        lower: FloatArray,
        upper: FloatArray,
        vlim: FloatArray,
        margin: float,
        d_fixed: FloatArray | None,
        free_end: bool,
        L: FloatArray | None,
        acc_capability: FloatArray | None = None,
        servo: tuple[FloatArray, FloatArray, FloatArray] | None = None,
        tighten: FloatArray | None = None,
        clock: Clock | None = None,
        effort_margin: float = EFFORT_MARGIN,
    ) -> None:
        self.model, self.names, self.idx, self.q0, self.T = model, names, idx, q0, T
        self.clock: Clock = warp if clock is None else clock
        self.peaks = clock_peaks(self.clock)
        self.L = L
        #: the share of the URDF effort limit the servo torque may use (``servo``'s room)
        self.effort_margin = float(effort_margin)
        self.free_end = free_end
        self.d_fixed = d_fixed
        nj = len(idx)
        lo, hi = lower[idx], upper[idx]
        rng = hi - lo
        m = np.where(np.isfinite(rng), np.minimum(margin, 0.05 * rng), margin)
        q0a = q0[idx]
        qfa = q0a + (d_fixed if d_fixed is not None else 0.0)
        # effective bounds: limits with margin, but never excluding the start/final shape
        self.lo_eff = np.minimum(lo + m, np.minimum(q0a, qfa))
        self.hi_eff = np.maximum(hi - m, np.maximum(q0a, qfa))
        v = np.where((vlim[idx] > 0) & np.isfinite(vlim[idx]), vlim[idx], np.inf)
        self.vlim = v
        self.v_int = VEL_INTERNAL * v
        # servo-torque proxy |I_j qddot_j + b_j qdot_j| <= room_j (feasibility.servo_model);
        # the damping alone caps the speed at room_j / b_j
        none = (np.full(nj, np.inf), np.zeros(nj), np.zeros(nj))
        self.servo = servo if servo is not None else none
        room, damp, _ = self.servo
        with np.errstate(divide='ignore', invalid='ignore'):
            v_damp = np.where(damp > 0, room / np.where(damp > 0, damp, 1.0), np.inf)
        self.v_int = np.minimum(self.v_int, VEL_INTERNAL * v_damp)
        #: per-joint factor (<= 1) on the loop amplitudes: a retry after an effort refusal
        self.tighten = np.ones(nj) if tighten is None else np.asarray(tighten, dtype=float)
        half = 0.5 * (self.hi_eff - self.lo_eff)
        half = np.where(np.isfinite(half), half, UNBOUNDED_SCALE)
        self.room_up = np.where(np.isfinite(self.hi_eff), self.hi_eff - q0a, UNBOUNDED_SCALE)
        self.room_dn = np.where(np.isfinite(self.lo_eff), q0a - self.lo_eff, UNBOUNDED_SCALE)
        # amplitude a joint may use at frequency 1 without exceeding the speed limit
        self.vel_amp = self.v_int * T / (TWO_PI * self.peaks[0])
        # amplitude a joint may use at frequency 1 within its acceleration capability (effort
        # limits through the inverse dynamics at the start shape, and acceleration limits)
        cap = np.full(nj, np.inf) if acc_capability is None else acc_capability
        self.acc_amp = cap * T * T / acc_peak(1, self.peaks)
        self.scale = np.maximum(np.minimum(np.minimum(half, self.vel_amp), self.acc_amp), 1e-6)
        self.scale = np.maximum(self.scale * self.tighten, 1e-6)
        self.nj = nj

    def end_rotation(self, path: ShapePath) -> FloatArray:
        """The internal integrators' base rotation at the end of ``path``."""
        if self.L is None:
            return holonomy_sigma(self.model, path, self.n_res(path.basis.K))
        return attitude_in_time(self.model, path, self.T, self.L, max(200, 40 * path.basis.K))

    @staticmethod
    def n_res(K: int) -> int:
        """Steps of the internal holonomy (zero momentum) of a path with K harmonics."""
        return max(64, 24 * K)

    @staticmethod
    def n_jac(K: int) -> int:
        """Steps of the holonomy Jacobian of a path with K harmonics."""
        return max(40, 14 * K)

    def joint_name(self, j: int) -> str:
        """Name of moved joint j (index into ``idx``)."""
        return self.names[self.idx[j]]

    def enclosed_area(self, path: ShapePath, pair: tuple[str, str]) -> float:
        """Signed area the path encloses in the plane of the named pair (all loops)."""
        a, b = (self.names.index(j) for j in pair)
        ia, ib = (int(np.where(self.idx == a)[0][0]), int(np.where(self.idx == b)[0][0]))
        s = (np.arange(2000) + 0.5) / 2000
        q = path.allowed(s, 0)
        qp = path.allowed(s, 1)
        return float(np.mean((q[:, ia] - self.q0[a]) * qp[:, ib]))

    def loop_amplitude(self, k: int, tscale: float = 1.0) -> FloatArray:
        """(nj,) the amplitude each joint may use in k loops of ``tscale * T`` on this clock:
        its speed limit (amplitude ~ T / k) and its acceleration capability (~ T^2 / k^2)."""
        out: FloatArray = np.minimum(
            self.vel_amp * tscale / k,
            self.acc_amp * tscale * tscale * acc_peak(1, self.peaks) / acc_peak(k, self.peaks),
        )
        return out

    def verify(self, path: ShapePath) -> float:
        """Dense check of the position limits (with margin); returns the loop closure.  Speed,
        acceleration and effort limits are checked at the requested duration by
        :class:`~gauge_ros.planning.feasibility.DynamicLimits`."""
        M = max(2000, 200 * path.basis.K)
        t = np.linspace(0.0, self.T, M + 1)
        Q, _, _ = path.in_time(t, self.T)
        qa = Q[:, self.idx]
        tol = 1e-9
        over = np.max(qa - self.hi_eff[None, :], axis=0)
        under = np.max(self.lo_eff[None, :] - qa, axis=0)
        bad = [
            f'{self.joint_name(j)} reaches {qa[:, j].max() if over[j] > 0 else qa[:, j].min():.4g}'
            for j in range(self.nj)
            if over[j] > tol or under[j] > tol
        ]
        if bad:
            raise PlanningError(
                'no plan inside the position limits (with margin) found: '
                + '; '.join(bad)
                + '; try a longer duration, other joints or a smaller rotation'
            )
        qend = path.allowed(np.array([1.0]), 0)[0]
        qaim = self.q0[self.idx] + (self.d_fixed if self.d_fixed is not None else 0.0)
        return 0.0 if self.free_end else float(np.max(np.abs(qend - qaim)))
