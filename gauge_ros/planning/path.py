"""Shape-path parametrisation used by the attitude planner.

A plan is the joint path

    q(t) = q0 + d * sigma(t) + sum_b  C[b] * basis_b(sigma(t)),        sigma(t) = s(t / T)

with ``s`` the minimum-jerk warp ``10 u^3 - 15 u^4 + 6 u^5``
(:func:`gauge_ros.trajectory.minimum_jerk`; s' and s'' are zero at both ends), so the joints
start and stop at rest with zero acceleration.  Its peak rate is 1.875 times the mean: a path
held back by its speed (a velocity limit, or damping against a weak servo) fits in a shorter
time on a :class:`PlateauClock`, which runs most of the way at a constant rate.  The loop
basis ``sin(2 pi k sigma)`` and ``1 - cos(2 pi k sigma)`` (k = 1..K) vanishes at sigma = 0
and 1, so a path with ``d = 0`` closes *exactly* (return to the start shape); ``d = q_final -
q0`` ends exactly at a given final shape.

With zero angular momentum the base rotation depends on the geometric path only (paper
eq. (cat_equation) ``omega dt = -Omega dt = -A(q) dq``), so the planner integrates in sigma.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gauge_ros.trajectory import minimum_jerk

__all__ = [
    'TWO_PI',
    'WARP_PEAK_RATE',
    'Clock',
    'LoopBasis',
    'PlateauClock',
    'ShapePath',
    'clock_peaks',
    'warp',
]

TWO_PI = 2.0 * np.pi
#: peak of d sigma / d u for the minimum-jerk warp (at u = 1/2)
WARP_PEAK_RATE = 1.875

#: a clock sigma(u), u = t/T in [0, 1]: (sigma, dsigma/du, d2sigma/du2), sigma(0) = 0, sigma(1) = 1
Clock = Callable[[ArrayLike], tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]

#: the planner's time warp sigma(u), u = t/T: (sigma, dsigma/du, d2sigma/du2)
warp = minimum_jerk


class PlateauClock:
    """A rest-to-rest clock that runs most of the way at a constant rate.

    The rate ``dsigma/du`` rises from 0 to ``c = 1 / (1 - ramp)`` over the first ``ramp`` of
    the time along the quintic smoothstep ``S(x) = 10 x^3 - 15 x^4 + 6 x^5`` (x = u / ramp),
    stays at c, and falls back symmetrically over the last ``ramp``:

        sigma(u) = c ramp (5/2 x^4 - 3 x^5 + x^6)      u <= ramp
                 = c (u - ramp / 2)                    ramp <= u <= 1 - ramp
                 = 1 - sigma(1 - u)                    u >= 1 - ramp

    (each ramp covers c ramp / 2 of sigma, so sigma(1) = 1).  The rate and its derivative
    vanish at both ends (rest and zero acceleration, as with minimum jerk) and the third
    derivative of sigma is continuous.  Peak rate ``1 / (1 - ramp)`` (minimum jerk: 1.875), so
    a speed-bound path fits in ``1.875 (1 - ramp)`` times less time; the price is the peak of
    d2sigma/du2, ``1.875 c / ramp`` (minimum jerk: 5.77), spent at low speed near the ends."""

    def __init__(self, ramp: float) -> None:
        if not 0.0 < ramp <= 0.5:
            raise ValueError(f'PlateauClock: ramp must be in (0, 0.5], got {ramp!r}')
        self.ramp = float(ramp)
        self.rate = 1.0 / (1.0 - self.ramp)
        self.name = f'plateau (ramp {self.ramp:g})'
        #: (max dsigma/du, max |d2sigma/du2|): S' peaks at 15/8
        self.peaks = (self.rate, 1.875 * self.rate / self.ramp)

    @staticmethod
    def _rise(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """(integral of S from 0, S, dS/dx) at x in [0, 1]."""
        x2 = x * x
        return (
            x2 * x2 * (2.5 + x * (-3.0 + x)),
            x2 * x * (10.0 + x * (-15.0 + 6.0 * x)),
            30.0 * x2 * (1.0 - x) ** 2,
        )

    def __call__(
        self, u: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(s, ds/du, d2s/du2) at the times u = t/T (clipped to [0, 1])."""
        uu = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        e, c = self.ramp, self.rate
        s = c * (uu - 0.5 * e)
        ds = np.full_like(uu, c)
        dds = np.zeros_like(uu)
        head, tail = uu < e, uu > 1.0 - e
        i0, r0, d0 = self._rise(uu[head] / e)
        s[head], ds[head], dds[head] = c * e * i0, c * r0, c * d0 / e
        i1, r1, d1 = self._rise((1.0 - uu[tail]) / e)
        s[tail], ds[tail], dds[tail] = 1.0 - c * e * i1, c * r1, -c * d1 / e
        return s, ds, dds


def clock_peaks(clock: Clock) -> tuple[float, float]:
    """(max dsigma/du, max |d2sigma/du2|) of a clock: 1.875 and 10/sqrt(3) for minimum jerk,
    :attr:`PlateauClock.peaks`, else sampled."""
    if clock is warp:
        return WARP_PEAK_RATE, 10.0 / float(np.sqrt(3.0))
    peaks = getattr(clock, 'peaks', None)
    if peaks is not None:
        return float(peaks[0]), float(peaks[1])
    _, ds, dds = clock(np.linspace(0.0, 1.0, 20001))
    return float(np.max(np.abs(ds))), float(np.max(np.abs(dds)))


class LoopBasis:
    """The basis functions of sigma: [sin(2 pi k s), 1 - cos(2 pi k s)] for k = 1..K (+ ``s``).

    ``freq`` (nb,) gives each function's frequency k (0 for the linear term), used to weight
    the regulariser (a k-loop term of amplitude c has speed ~ 2 pi k c).
    """

    def __init__(self, K: int, linear: bool = False) -> None:
        self.K = int(K)
        self.linear = bool(linear)
        kinds: list[tuple[str, int]] = []
        freq: list[int] = []
        for k in range(1, self.K + 1):
            kinds += [('sin', k), ('cos', k)]
            freq += [k, k]
        if self.linear:
            kinds.append(('lin', 0))
            freq.append(0)
        self.kinds = kinds
        self.freq = np.array(freq, dtype=float)

    @property
    def size(self) -> int:
        """The number of basis functions."""
        return len(self.kinds)

    def eval(self, sigma: ArrayLike, order: int = 0) -> NDArray[np.float64]:
        """(N, nb) values of d^order basis / d sigma^order at sigma (N,)."""
        if order not in (0, 1, 2):
            raise ValueError(f'basis derivative order must be 0, 1 or 2, got {order!r}')
        s = np.asarray(sigma, dtype=float).reshape(-1)
        out = np.empty((s.shape[0], self.size))
        for b, (kind, k) in enumerate(self.kinds):
            if kind == 'lin':
                out[:, b] = s if order == 0 else (1.0 if order == 1 else 0.0)
                continue
            w = TWO_PI * k
            ph = w * s
            if kind == 'sin':  # sin, w cos, -w^2 sin
                if order == 0:
                    out[:, b] = np.sin(ph)
                elif order == 1:
                    out[:, b] = w * np.cos(ph)
                else:
                    out[:, b] = -w * w * np.sin(ph)
            elif order == 0:  # 1 - cos, w sin, w^2 cos
                out[:, b] = 1.0 - np.cos(ph)
            elif order == 1:
                out[:, b] = w * np.sin(ph)
            else:
                out[:, b] = w * w * np.cos(ph)
        return out


class ShapePath:
    """q(sigma) for the allowed joints; other joints are held at their start values.  In time
    (:meth:`in_time`) the path runs on ``clock`` (default: the minimum-jerk :data:`warp`)."""

    def __init__(
        self,
        q0_full: ArrayLike,
        joint_idx: ArrayLike,
        basis: LoopBasis,
        C: ArrayLike,
        d_fixed: ArrayLike | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.clock: Clock = warp if clock is None else clock
        self.q0_full = np.asarray(q0_full, dtype=float)
        self.idx = np.asarray(joint_idx, dtype=int)
        self.basis = basis
        self.C = np.asarray(C, dtype=float).reshape(basis.size, len(self.idx))
        nj = len(self.idx)
        self.d = np.zeros(nj) if d_fixed is None else np.asarray(d_fixed, dtype=float)

    @property
    def clock_name(self) -> str:
        """The clock's name (``minimum jerk`` for the default)."""
        return str(getattr(self.clock, 'name', 'minimum jerk'))

    def with_clock(self, clock: Clock) -> ShapePath:
        """The same geometric path on another clock (at zero momentum: the same holonomy)."""
        return ShapePath(self.q0_full, self.idx, self.basis, self.C, self.d, clock)

    def allowed(self, sigma: ArrayLike, order: int = 0) -> NDArray[np.float64]:
        """(N, nj) d^order q_allowed / d sigma^order."""
        s = np.asarray(sigma, dtype=float).reshape(-1)
        B = self.basis.eval(s, order)
        out = B @ self.C
        if order == 0:
            out = out + self.q0_full[self.idx] + s[:, None] * self.d
        elif order == 1:
            out = out + self.d
        return out

    def full(self, sigma: ArrayLike) -> NDArray[np.float64]:
        """(N, n) all joints at sigma (N,)."""
        s = np.asarray(sigma, dtype=float).reshape(-1)
        Q = np.tile(self.q0_full, (s.shape[0], 1))
        Q[:, self.idx] = self.allowed(s, 0)
        return Q

    def in_time(
        self, t: ArrayLike, T: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Full-joint (q, qdot, qddot) at times t (N,) for duration T."""
        tt = np.asarray(t, dtype=float).reshape(-1)
        s, ds, dds = self.clock(tt / T)
        ds, dds = ds / T, dds / (T * T)
        n = self.q0_full.shape[0]
        Q = np.tile(self.q0_full, (tt.shape[0], 1))
        V = np.zeros((tt.shape[0], n))
        Acc = np.zeros((tt.shape[0], n))
        q1 = self.allowed(s, 1)
        Q[:, self.idx] = self.allowed(s, 0)
        V[:, self.idx] = q1 * ds[:, None]
        Acc[:, self.idx] = self.allowed(s, 2) * (ds * ds)[:, None] + q1 * dds[:, None]
        return Q, V, Acc
