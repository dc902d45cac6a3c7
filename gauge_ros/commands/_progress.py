"""A terminal progress bar for long subcommands (not a subcommand: the name starts with ``_``).

The computation reports through a callback, ``progress(done, total)``
(:data:`gauge_ros.replay.ProgressCallback`); :class:`Progress` is such a callback that draws
one line on stderr when it is a terminal and nothing otherwise.  A fleet replay counts bags
with it and shows the samples done as its ``detail``.
"""

from __future__ import annotations

import sys
from typing import TextIO


class Progress:
    """``label [#####...] NN%`` redrawn in place when the percentage changes.

    Call it as ``bar(done, total)``; a pass ends when ``done >= total`` (the line is finished
    with a newline, and a later call starts a new line).  :meth:`close` finishes a line left
    open (drawn at 100 %).  ``enabled`` None: only when ``stream`` is a terminal."""

    def __init__(
        self, label: str, stream: TextIO | None = None, enabled: bool | None = None
    ) -> None:
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.label = label
        self._last = -1  # percentage on screen; -1: no open line
        self._total = 1
        self._detail = ''

    def __call__(self, done: int, total: int, detail: str = '') -> None:
        """Draw ``done`` of ``total``; ``detail`` (e.g. ``12/20 bags, 240000 samples``) follows
        the percentage, and the line is redrawn when it changes too."""
        if not self.enabled:
            return
        self._total = max(1, int(total))
        pct = int(100 * done / self._total)
        if pct != self._last or detail != self._detail:
            self._last = pct
            self._detail = detail
            bar = '#' * (pct // 4)
            tail = f'  {detail}\x1b[K' if detail else ''  # ESC[K: clear a longer old tail
            self.stream.write(f'\r{self.label} [{bar:<25}] {pct:3d}%{tail}')
            self.stream.flush()
        if done >= self._total:
            self._end_line()

    def _end_line(self) -> None:
        self.stream.write('\n')
        self.stream.flush()
        self._last = -1

    def close(self) -> None:
        """Finish an open line at 100 % (nothing when no line is open)."""
        if self.enabled and self._last >= 0:
            self(self._total, self._total, self._detail)
