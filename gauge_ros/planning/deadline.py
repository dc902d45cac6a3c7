"""The planning-time cap: a deadline that the planner's iterations check.

:func:`gauge_ros.planning.plan_attitude` runs its solver inside :func:`deadline` with
:attr:`~gauge_ros.planning.request.PlanOptions.max_planning_time`; the loops that can run long
(the duration search's designs and re-timings, the Newton / SQP steps of the refinement, the
effort objective's continuation, descent and Newton corrections) call :func:`check_deadline`, one
monotonic-clock read each, which raises :class:`PlanningTimeout` once the cap has passed.  The
deadline is held in a context variable, so concurrent plans in other threads keep their own.
A check changes nothing else: a plan that finishes under the cap is bit for bit the same.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar

from gauge_ros.errors import PlanningError

#: (monotonic end, the cap in s, monotonic start) of the plan running in this context
_DEADLINE: ContextVar[tuple[float, float, float] | None] = ContextVar(
    'gauge_ros_planning_deadline', default=None
)


class PlanningTimeout(PlanningError):
    """The planner ran past ``max_planning_time`` (not caught by the search's retries)."""


@contextmanager
def deadline(seconds: float) -> Iterator[None]:
    """Within the block, :func:`check_deadline` raises :class:`PlanningTimeout` once ``seconds`` of
    monotonic time have passed (0, a negative value or inf: no cap).  A deadline already
    running in this context keeps the earlier end."""
    cap = float(seconds)
    if not (cap > 0 and math.isfinite(cap)):
        yield
        return
    now = time.monotonic()
    outer = _DEADLINE.get()
    mine = (now + cap, cap, now)
    token = _DEADLINE.set(mine if outer is None or mine[0] < outer[0] else outer)
    try:
        yield
    finally:
        _DEADLINE.reset(token)


def check_deadline() -> None:
    """Raise :class:`PlanningTimeout` (one line, naming the cap) when the running plan's
    deadline has passed; nothing outside :func:`deadline`."""
    d = _DEADLINE.get()
    if d is None:
        return
    now = time.monotonic()
    if now > d[0]:
        raise PlanningTimeout(
            f'planning stopped after {now - d[2]:.3g} s, over max_planning_time {d[1]:g} s '
            f'(raise the cap, or ask for a simpler plan)'
        )
