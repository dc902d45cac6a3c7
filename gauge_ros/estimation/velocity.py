"""Joint velocities from encoder positions: a local polynomial fit over non-uniform stamps.

The attitude integral needs ``qdot`` (``Omega = A(q) qdot``, paper eq. (15); ``omega = -Omega``
at L = 0, eq. (35)).  Many drivers send positions only, with jittered stamps and dropped
samples.  The filter here is a Savitzky-Golay-like fit that works on the real stamps: over a
window of ``window`` consecutive samples it fits, by least squares, a polynomial of degree
``order`` in ``t - t_eval`` to each joint's positions and returns its value (smoothed ``q``) and
slope (``qdot``) at ``t_eval``, the stamp of the sample ``lag`` places before the newest one.

Lag / noise trade-off (docs/estimation.md has the table):

* ``lag = (window - 1) // 2`` (centred, the default): output delayed by ``lag`` sample periods;
  for uniform spacing ``h`` the velocity noise is ``sigma_q * sqrt(12 / (W (W^2 - 1))) / h``
  (order 1 or 2, W = window; W = 9: 0.13 sigma_q / h) and the bias of an order-2 fit is
  ``q''' h^2 (3 W^2 - 7) / 120`` (W = 9: 1.97 q''' h^2);
* ``lag = 0`` (causal, no delay): order 2 has about 3.7x that noise (W = 9: 0.47 sigma_q / h)
  and 3x that bias (W = 9: 6.0 q''' h^2); order 1 has the centred noise but a first-order bias
  (4.0 q'' h at W = 9: the fit lags).

Every fit reports its own ``noise_gain``: ``sigma_qdot = noise_gain * sigma_q`` for white
position noise, computed from the actual stamps.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError

__all__ = ['LocalPolynomialVelocity', 'polynomial_velocity', 'fit_weights']


def _check(window: int, order: int, lag: int | None) -> tuple[int, int, int]:
    window, order = int(window), int(order)
    if order < 1:
        raise BadInputError(f'polynomial order must be >= 1, got {order}')
    if window < order + 1:
        raise BadInputError(f'window ({window}) must have more than order ({order}) samples')
    lag = (window - 1) // 2 if lag is None else int(lag)
    if not 0 <= lag < window:
        raise BadInputError(f'lag must be in 0..{window - 1} samples, got {lag}')
    return window, order, lag


def fit_weights(t: ArrayLike, t_eval: float, order: int) -> tuple[FloatArray, FloatArray]:
    """Weights of the least-squares polynomial's value and slope at ``t_eval``.

    Time is scaled by the window's span, so the solve stays well conditioned.

    Args:
        t: the window's stamps (W,).
        t_eval: where to evaluate.
        order: the polynomial's degree.

    Returns:
        ``(w0, w1)``, each (W,), with ``q(t_eval) ~ w0 @ q_i`` and ``qdot(t_eval) ~ w1 @ q_i``.
    """
    tt = np.asarray(t, dtype=float)
    span = float(tt[-1] - tt[0])
    if not span > 0:
        raise BadInputError('the fit window needs increasing stamps')
    x = (tt - t_eval) / span
    V = np.vander(x, order + 1, increasing=True)  # columns 1, x, x^2, ...
    pinv = np.linalg.pinv(V)  # (order+1, W)
    return pinv[0], pinv[1] / span


class LocalPolynomialVelocity:
    """Streaming local polynomial fit (see the module docstring).

    ``push(t, q) -> (t_eval, q_smooth, qdot)`` once ``window`` samples are in (``None`` before),
    where ``t_eval`` is the stamp ``lag`` samples back; ``t`` in float seconds, strictly
    increasing (BadInputError otherwise), ``q`` (n,).  Gaps (dropped samples) are fine: the fit
    uses the real stamps; :class:`gauge_ros.estimation.gaps.GapMonitor` counts them.
    ``noise_gain`` of the latest fit: ``sigma_qdot / sigma_q``.  ``reset()`` forgets the window.
    """

    def __init__(self, window: int = 9, order: int = 2, lag: int | None = None) -> None:
        self.window, self.order, self.lag = _check(window, order, lag)
        self._t: deque[float] = deque(maxlen=self.window)
        self._q: deque[FloatArray] = deque(maxlen=self.window)
        self.noise_gain = math.nan

    @property
    def delay_samples(self) -> int:
        """Output delay in samples (``lag``)."""
        return self.lag

    def reset(self) -> None:
        """Forget the window of samples."""
        self._t.clear()
        self._q.clear()

    def push(self, t: float, q: ArrayLike) -> tuple[float, FloatArray, FloatArray] | None:
        """Add the sample (t, q); once the window is full, the fit at its evaluation point.

        Returns:
            ``(t_eval, q, qdot)`` at ``t_eval``, ``delay_samples`` behind the newest sample; None
            while the window fills."""
        t = float(t)
        qa = np.asarray(q, dtype=float).reshape(-1)
        if not math.isfinite(t) or not np.isfinite(qa).all():
            raise BadInputError('joint sample with NaN/inf')
        if self._t and t <= self._t[-1]:
            raise BadInputError(f'stamp {t:.9f} s does not increase (last {self._t[-1]:.9f} s)')
        if self._q and self._q[-1].shape != qa.shape:
            self.reset()
        self._t.append(t)
        self._q.append(qa)
        if len(self._t) < self.window:
            return None
        ts = np.fromiter(self._t, dtype=float, count=self.window)
        t_eval = float(ts[self.window - 1 - self.lag])
        w0, w1 = fit_weights(ts, t_eval, self.order)
        Q = np.stack(list(self._q))
        self.noise_gain = float(np.sqrt(w1 @ w1))
        return t_eval, np.asarray(w0 @ Q), np.asarray(w1 @ Q)


def polynomial_velocity(
    t: ArrayLike, q: ArrayLike, window: int = 9, order: int = 2
) -> tuple[FloatArray, FloatArray]:
    """Offline (replay) form of the velocity fit: smoothed ``q`` and ``qdot`` at every stamp.

    Each sample's fit uses the window centred on it (shifted inwards at the two ends, so no
    sample is lost and there is no delay).

    Args:
        t: stamps (N,), s, strictly increasing.
        q: positions (N, n) or (N,).
        window: samples per fit (more than ``order``, at most N).
        order: degree of the least-squares polynomial.

    Returns:
        (q, qdot), each (N, n).

    Raises:
        BadInputError: fewer than ``window`` samples, NaN/inf, stamps not increasing.
    """
    tt = np.asarray(t, dtype=float).reshape(-1)
    Q = np.asarray(q, dtype=float)
    if Q.ndim == 1:
        Q = Q[:, None]
    window, order, _ = _check(window, order, None)
    N = tt.size
    if Q.shape[0] != N:
        raise BadInputError(f'{N} stamps but {Q.shape[0]} position samples')
    if N < window:
        raise BadInputError(f'need at least {window} samples for the velocity fit, got {N}')
    if not (np.isfinite(tt).all() and np.isfinite(Q).all()):
        raise BadInputError('joint samples with NaN/inf')
    if np.any(np.diff(tt) <= 0):
        raise BadInputError('stamps must increase strictly')
    half = (window - 1) // 2
    qs = np.empty_like(Q)
    qd = np.empty_like(Q)
    for k in range(N):
        a = min(max(k - half, 0), N - window)
        w0, w1 = fit_weights(tt[a : a + window], float(tt[k]), order)
        qs[k] = w0 @ Q[a : a + window]
        qd[k] = w1 @ Q[a : a + window]
    return qs, qd
