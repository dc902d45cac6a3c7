"""Checks on incoming samples that keep the attitude integral sound (pure, no rclpy).

The attitude is the time integral of ``dR/dt = R [omega]x`` with ``omega = -Omega`` at zero
angular momentum (paper eq. (35)) and ``Omega = A(q) qdot`` (the gauge potential): a sample
with NaN, a stamp that does not increase or a missing velocity would corrupt that integral.
Such a sample raises :class:`BadSample`, whose ``kind`` names the counter it goes to; the node
counts it on ``/diagnostics`` and goes on with the next one.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gauge_ros._typing import FloatArray
from gauge_ros.errors import (
    BadInputError,
    DegenerateInertiaError,
    GaugeRosError,
    UnknownJointError,
)


class BadSample(GaugeRosError):
    """A message that cannot be used; ``kind`` names the counter it goes to."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.kind = kind


def one_line(exc: BaseException) -> str:
    """``'TypeName: first line of the message'`` (no traceback, never empty)."""
    text = str(exc).strip().splitlines()
    return f'{type(exc).__name__}: {text[0] if text else ""}'.rstrip(': ')


def error_kind(exc: BaseException) -> str:
    """Counter name of an exception met while processing a message."""
    if isinstance(exc, BadSample):
        return exc.kind
    if isinstance(exc, DegenerateInertiaError):
        return 'degenerate_inertia'
    if isinstance(exc, UnknownJointError):
        return 'unknown_joint'
    if isinstance(exc, BadInputError):
        return 'bad_input'
    return 'error'


class StampGuard:
    """Sample stamps (int nanoseconds) must increase; a zero stamp (unset) takes ``clock_ns()``.

    ``check(t_ns) -> t_ns`` raises :class:`BadSample` (``stamp_backwards`` or
    ``stamp_repeated``): a sample stamped at or before the last accepted one would break the
    time integral of ``dR/dt = R [omega]x``.  ``accept(t_ns)`` once the sample was used.
    """

    def __init__(self, clock_ns: Callable[[], int]) -> None:
        self.clock_ns = clock_ns
        self.last_ns: int | None = None

    def check(self, t_ns: int) -> int:
        """The sample's stamp (``clock_ns()`` for 0); raises :class:`BadSample` unless it is after
        the last accepted one."""
        t = int(t_ns)
        if t == 0:
            t = int(self.clock_ns())
        last = self.last_ns
        if last is not None and t <= last:
            if t == last:
                raise BadSample(
                    'stamp_repeated', f'stamp {t * 1e-9:.9f} s repeats the previous one'
                )
            raise BadSample(
                'stamp_backwards',
                f'stamp {t * 1e-9:.9f} s is {(last - t) * 1e-9:.6f} s before the previous one',
            )
        return t

    def accept(self, t_ns: int) -> None:
        """Record ``t_ns`` as the last accepted stamp (the sample was used)."""
        self.last_ns = t_ns

    def reset(self) -> None:
        """Forget the last accepted stamp (any stamp is accepted next)."""
        self.last_ns = None


class VelocityFallback:
    """qdot when a JointState has no velocities: backward difference (q_k - q_{k-1}) / dt."""

    def __init__(self) -> None:
        self.q: FloatArray | None = None
        self.t: int | None = None

    def __call__(self, t_ns: int, q: FloatArray, qdot: FloatArray | None) -> FloatArray:
        """``qdot`` if given, else the backward difference to the previous sample (zeros for the
        first)."""
        if qdot is None:
            if self.q is None or self.t is None or t_ns <= self.t or self.q.shape != q.shape:
                qdot = np.zeros_like(q)
            else:
                qdot = (q - self.q) / ((t_ns - self.t) * 1e-9)
        self.q, self.t = q, t_ns
        return qdot
