"""Curvature of the shape-space connection (body convention, stated in :mod:`gauge_ros.gauge`).

    F_ab(q) = d_a A_b - d_b A_a - [A_a, A_b]      (3D: - A_a x A_b)

for ``connection(q) -> (P, n)`` (P = 3 in 3D; any so(D) in pair labels).  A small
counter-clockwise loop of area ``a`` in the (q_a, q_b) plane rotates the body by
``R_end = R_start exp(hat(-a F_ab))`` up to O(eps^3) (test-cases C4).

Derivatives: central differences with one Richardson extrapolation (O(h^4));
default step ``h = 1e-3 * max(1, |q_a|)``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gauge_ros._typing import ArrayLike, FloatArray

from . import lie

Connection = Callable[[FloatArray], ArrayLike]

__all__ = ["connection_derivative", "curvature", "curvature_matrix"]


def connection_derivative(
    connection: Connection, q_in: ArrayLike, a: int, h: float | None = None
) -> FloatArray:
    """Derivative d A / d q_a (P, n) by Richardson-extrapolated central differences."""
    q = np.asarray(q_in, dtype=float)
    e = np.zeros_like(q)
    e[a] = 1.0

    def D(hh: float) -> FloatArray:
        return (
            np.asarray(connection(q + hh * e), float) - np.asarray(connection(q - hh * e), float)
        ) / (2 * hh)

    hh = 1e-3 * max(1.0, abs(q[a])) if h is None else h
    out: FloatArray = (4.0 * D(0.5 * hh) - D(hh)) / 3.0
    return out


def _bracket(u: FloatArray, v: FloatArray) -> FloatArray:
    if u.shape[-1] == 3:
        return np.cross(u, v)
    if u.shape[-1] == 1:
        return np.zeros_like(u)
    return lie.bracket(u, v)


def curvature(
    connection: Connection, q_in: ArrayLike, a: int, b: int, h: float | None = None
) -> FloatArray:
    """F_ab(q) (P,) = d_a A_b - d_b A_a - [A_a, A_b]."""
    q = np.asarray(q_in, dtype=float)
    A = np.asarray(connection(q), dtype=float)
    dA_a = connection_derivative(connection, q, a, h)
    dA_b = connection_derivative(connection, q, b, h)
    out: FloatArray = dA_a[:, b] - dA_b[:, a] - _bracket(A[:, a], A[:, b])
    return out


def curvature_matrix(connection: Connection, q_in: ArrayLike, h: float | None = None) -> FloatArray:
    """All pairs: F (n, n, P) with F[a, b] = F_ab (antisymmetric in a, b)."""
    q = np.asarray(q_in, dtype=float)
    A = np.asarray(connection(q), dtype=float)
    n = A.shape[1]
    dA = [connection_derivative(connection, q, a, h) for a in range(n)]
    F = np.zeros((n, n, A.shape[0]))
    for a in range(n):
        for b in range(a + 1, n):
            F[a, b] = dA[a][:, b] - dA[b][:, a] - _bracket(A[:, a], A[:, b])
            F[b, a] = -F[a, b]
    return F
