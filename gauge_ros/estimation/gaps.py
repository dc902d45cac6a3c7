"""Rough joint streams: integrate the attitude across gaps, count the gaps, warn past a threshold.

* :class:`ShapePathIntegrator` -- the streaming attitude integral ``dR/dt = R [omega]x``
  (``omega = (I^S)^-1 R^T L - Omega``, paper eq. (31); ``-Omega`` at L = 0, eq. (35)) along
  the *shape path*: between two joint samples q(t) is the cubic Hermite of (q, qdot) at both
  ends, and the RKMK4 step evaluates Omega = A(q) qdot at its start, midpoint and end (like
  the batch :func:`gauge_ros.gauge.attitude.integrate_shape_path`).  The integral of the
  interpolant's qdot over a step is exactly ``q_{k+1} - q_k`` whatever the step length, so
  jittered stamps, gaps and velocity noise do not accumulate into the attitude the way they do
  when only sampled Omega values are integrated: the rotation is a function of the path in
  shape space (the gauge-potential picture, eq. (15)).
* :class:`GapMonitor` -- an interval longer than ``gap_factor`` nominal periods is a gap of
  ``round(dt / period) - 1`` missed samples; counted, and one-line warnings past a threshold.
  The nominal period is given, or learnt as the median of the first intervals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import RateAt, rkmk4_increment

__all__ = ['GapMonitor', 'GapReport', 'ShapePathIntegrator']


class GaugeModel(Protocol):
    """What the integrator needs of :class:`gauge_ros.model.FreeFloatingModel`."""

    def gauge_terms(self, q: ArrayLike, qdot: ArrayLike) -> Any: ...


class ShapePathIntegrator:
    """Streaming attitude along the shape path (see the module docstring).

    ``push(t, q, qdot) -> R``: joint sample at ``t`` (float s, increasing; BadInputError
    otherwise), ``q``, ``qdot`` (n,) (e.g. from
    :class:`gauge_ros.estimation.velocity.LocalPolynomialVelocity`).  The first push sets the
    time (R stays ``R0``).  ``angular_momentum`` (inertial L) may be set at any time
    (:meth:`set_angular_momentum`); with L != 0 the locked inertia of each evaluation is used.
    Two ``gauge_terms`` evaluations per sample (midpoint and end)."""

    def __init__(
        self,
        model: GaugeModel,
        R0: ArrayLike | None = None,
        angular_momentum: ArrayLike | None = None,
    ) -> None:
        self.model = model
        self._R = np.eye(3) if R0 is None else np.asarray(R0, dtype=float).reshape(3, 3)
        self._L = np.zeros(3)
        if angular_momentum is not None:
            self.set_angular_momentum(angular_momentum)
        self._prev: tuple[float, FloatArray, FloatArray, Any] | None = None
        self.steps = 0

    @property
    def R(self) -> FloatArray:
        """Attitude after the latest sample (a copy)."""
        return self._R.copy()

    @property
    def t(self) -> float | None:
        """Stamp (s) of the latest sample; None before the first."""
        return None if self._prev is None else self._prev[0]

    def set_angular_momentum(self, L: ArrayLike) -> None:
        """Set the inertial angular momentum L (3,) from now; BadInputError unless 3 finite
        numbers."""
        La = np.asarray(L, dtype=float).reshape(-1)
        if La.shape != (3,) or not np.isfinite(La).all():
            raise BadInputError('angular momentum must be 3 finite numbers')
        self._L = La

    def reset(self, R0: ArrayLike | None = None) -> None:
        """Forget the samples; attitude back to ``R0`` (identity by default).  L is kept."""
        self._R = np.eye(3) if R0 is None else np.asarray(R0, dtype=float).reshape(3, 3)
        self._prev = None

    def _rate(self, g: Any) -> RateAt:
        Om = np.asarray(g.Omega, dtype=float)
        if not self._L.any():
            w = -Om
            return lambda u: w
        Iinv = np.linalg.inv(np.asarray(g.locked_inertia, dtype=float))
        R, L = self._R, self._L

        def f(u: Any) -> Any:
            Ru = R @ so3.exp(u)
            return Iinv @ (Ru.T @ L) - Om

        return f

    def push(self, t: float, q: ArrayLike, qdot: ArrayLike) -> FloatArray:
        """Advance to the joint sample (t, q, qdot) with one RKMK4 step; returns R.

        Raises:
            BadInputError: NaN/inf, or a stamp that does not increase."""
        t = float(t)
        q1 = np.asarray(q, dtype=float).reshape(-1)
        v1 = np.asarray(qdot, dtype=float).reshape(-1)
        if not (np.isfinite(t) and np.isfinite(q1).all() and np.isfinite(v1).all()):
            raise BadInputError('joint sample with NaN/inf')
        prev = self._prev
        if prev is not None and t <= prev[0]:
            raise BadInputError(f'stamp {t:.9f} s does not increase (last {prev[0]:.9f} s)')
        g1 = self.model.gauge_terms(q1, v1)
        if prev is None or prev[1].shape != q1.shape:
            self._prev = (t, q1, v1, g1)
            return self.R
        t0, q0, v0, g0 = prev
        h = t - t0
        # cubic Hermite of (q, qdot) at the step's midpoint
        qm = 0.5 * (q0 + q1) + 0.125 * h * (v0 - v1)
        vm = 1.5 * (q1 - q0) / h - 0.25 * (v0 + v1)
        gm = self.model.gauge_terms(qm, vm)
        u = rkmk4_increment(h, self._rate(g0), self._rate(gm), self._rate(g1), 3)
        R = self._R @ so3.exp(u)
        self.steps += 1
        if self.steps % 64 == 0:
            R = np.asarray(so3.project_to_so3(R), dtype=float)
        self._R = R
        self._prev = (t, q1, v1, g1)
        return self.R


@dataclass
class GapReport:
    """Totals so far: ``samples`` seen, ``gaps`` (intervals judged to be gaps),
    ``missing`` (samples estimated lost in them), ``longest`` (s), ``period`` (s, nominal)."""

    samples: int
    gaps: int
    missing: int
    longest: float
    period: float

    @property
    def missing_fraction(self) -> float:
        """Samples judged lost over the samples expected (received + lost); 0 with none."""
        total = self.samples + self.missing
        return self.missing / total if total else 0.0

    def line(self) -> str:
        """The report as one line (missing samples, gaps, longest gap, nominal period)."""
        return (
            f'{self.missing} joint samples missing in {self.gaps} gaps '
            f'({100.0 * self.missing_fraction:.1f} %, longest {1e3 * self.longest:.1f} ms, '
            f'nominal period {1e3 * self.period:.2f} ms)'
        )


class GapMonitor:
    """Counts gaps in a stream of stamps (float s, increasing).

    ``push(t) -> missed`` (samples judged lost before this one; 0 for a normal interval, and
    for the first ``learn`` intervals while the period is learnt).  ``warning()`` returns a
    one-line message once the missing fraction passes ``warn_fraction`` or a gap is longer than
    ``warn_gap`` s, and then only again when the count has doubled (so a log is not flooded);
    None otherwise.  ``report()`` gives the totals.
    """

    def __init__(
        self,
        period: float | None = None,
        *,
        gap_factor: float = 1.5,
        warn_fraction: float = 0.05,
        warn_gap: float = 0.1,
        learn: int = 20,
    ) -> None:
        if period is not None and not (math.isfinite(period) and period > 0):
            raise BadInputError(f'nominal period must be > 0 s, got {period!r}')
        if not gap_factor > 1.0:
            raise BadInputError(f'gap_factor must be > 1, got {gap_factor!r}')
        self.period = None if period is None else float(period)
        self.gap_factor = float(gap_factor)
        self.warn_fraction = float(warn_fraction)
        self.warn_gap = float(warn_gap)
        self.learn = max(3, int(learn))
        self._intervals: list[float] = []
        self._last: float | None = None
        self.samples = 0
        self.gaps = 0
        self.missing = 0
        self.longest = 0.0
        self._warned_at = 0

    def push(self, t: float) -> int:
        """The stamp ``t`` (s) of the next sample; returns the samples judged lost before it.

        Raises:
            BadInputError: a stamp that is not finite or does not increase."""
        t = float(t)
        if not math.isfinite(t):
            raise BadInputError('stamp is not finite')
        last = self._last
        if last is not None and t <= last:
            raise BadInputError(f'stamp {t:.9f} s does not increase (last {last:.9f} s)')
        self._last = t
        self.samples += 1
        if last is None:
            return 0
        dt = t - last
        if self.period is None:
            self._intervals.append(dt)
            if len(self._intervals) < self.learn:
                return 0
            self.period = float(np.median(self._intervals))
            self._intervals = []
        if dt > self.gap_factor * self.period:
            missed = max(1, int(round(dt / self.period)) - 1)
            self.gaps += 1
            self.missing += missed
            self.longest = max(self.longest, dt)
            return missed
        return 0

    def report(self) -> GapReport:
        """The totals so far."""
        return GapReport(
            self.samples, self.gaps, self.missing, self.longest, self.period or math.nan
        )

    def warning(self) -> str | None:
        """A one-line warning when the gaps are many or long (see the class docstring), else
        None."""
        r = self.report()
        bad = r.missing_fraction > self.warn_fraction or r.longest > self.warn_gap
        if not bad or r.missing <= self._warned_at:
            return None
        if self._warned_at and r.missing < 2 * self._warned_at:
            return None
        self._warned_at = r.missing
        return r.line()
