"""Dropped joint samples: count the gaps in a stamp stream and warn past a threshold.

The attitude integral ``dR/dt = R [omega]x`` (``omega = -Omega`` at L = 0, paper eq. (35)) is
integrated across a gap with the real stamps (the RKMK4 step of
:class:`gauge_ros.gauge.attitude.AttitudeIntegrator` takes any step length; the velocity fit of
:mod:`.velocity` uses the real stamps).  What a gap costs is the shape motion missed inside it,
so this module only has to count: an interval longer than ``gap_factor`` nominal periods is a
gap of ``round(dt / period) - 1`` missed samples.  The nominal period is given, or learnt as the
median of the first intervals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gauge_ros.errors import BadInputError

__all__ = ['GapMonitor', 'GapReport']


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
        total = self.samples + self.missing
        return self.missing / total if total else 0.0

    def line(self) -> str:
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
        return GapReport(
            self.samples, self.gaps, self.missing, self.longest, self.period or math.nan
        )

    def warning(self) -> str | None:
        r = self.report()
        bad = r.missing_fraction > self.warn_fraction or r.longest > self.warn_gap
        if not bad or r.missing <= self._warned_at:
            return None
        if self._warned_at and r.missing < 2 * self._warned_at:
            return None
        self._warned_at = r.missing
        return r.line()
