"""so(D) in pair labels (any D >= 2).

An antisymmetric D x D matrix has P = D(D-1)/2 independent entries, labelled by ordered
pairs A = (alpha, beta) (paper, text after eq. (8): "simple labels A for the antisymmetric
pairings").  Label order, :func:`pairs`:

* D == 3: ``((1, 2), (2, 0), (0, 1))`` -- the Hodge order, so that the pair vector of the
  "angular-momentum" matrix ``X_ab = eps_abc x_c`` is the ordinary 3-vector ``x``
  (paper eqs. (27)-(29): ``x_a = 1/2 eps_abc X_bc``).  With it, the pair-form locked inertia
  *is* the 3x3 inertia tensor and the pair-form L^S *is* sum m s x sdot.
* any other D: lexicographic ``(0,1), (0,2), ..., (D-2, D-1)``.

Two matrix maps, both linear and both invertible on antisymmetric matrices:

* :func:`pair_to_matrix` / :func:`matrix_to_pair`: ``X[a, b] = v_A``, ``X[b, a] = -v_A``.
  Angular momenta live here: ``L_ab = sum m (x_a xdot_b - x_b xdot_a)`` (paper eq. (3)).
* :func:`hat` / :func:`vee`: ``hat(v, D) = -pair_to_matrix(v, D)``; generators of rotations,
  ``R^-1 dR/dt = hat(omega)``.  For D == 3 this is the usual ``[w]x`` of :mod:`.so3`.

The bracket ``bracket(u, v) = vee([hat u, hat v])`` is ``u x v`` in 3D.

:func:`hat` is the one implementation of the generator map; :func:`gauge_ros.gauge.so3.hat`
is the same function for D = 3 (it delegates here), and so is :func:`rodrigues` for
:func:`gauge_ros.gauge.so3.exp`: :mod:`.so3` builds on this module, never the other way.
:func:`dexp_inv` is the any-D inverse right-trivialised differential of exp used by every any-D
Runge-Kutta-Munthe-Kaas step (:mod:`.attitude_nd`, :func:`.attitude.holonomy`); the 3D fast
path sums the series in closed form (:func:`gauge_ros.gauge.so3.dexp_inv`).
"""

from __future__ import annotations

from functools import cache

import numpy as np

from gauge_ros._typing import ArrayLike, FloatArray

__all__ = [
    "pairs",
    "n_pairs",
    "pair_to_matrix",
    "matrix_to_pair",
    "hat",
    "vee",
    "bracket",
    "expm",
    "rodrigues",
    "dexp_inv",
    "project",
    "rotate_pair",
    "adjoint",
    "dimension_from_pairs",
]


@cache
def pairs(D: int) -> tuple[tuple[int, int], ...]:
    """Antisymmetric pair labels for so(D), see the module docstring for the order."""
    D = int(D)
    if D < 2:
        raise ValueError(f"so(D) needs D >= 2, got D={D}")
    if D == 3:
        return ((1, 2), (2, 0), (0, 1))
    return tuple((a, b) for a in range(D) for b in range(a + 1, D))


def n_pairs(D: int) -> int:
    """P = D(D-1)/2, the dimension of so(D)."""
    return D * (D - 1) // 2


def dimension_from_pairs(P: int) -> int:
    """D with D(D-1)/2 == P."""
    D = int(round((1 + np.sqrt(1 + 8 * P)) / 2))
    if D * (D - 1) // 2 != P:
        raise ValueError(f"{P} is not D(D-1)/2 for any D")
    return D


@cache
def _index(D: int) -> tuple[np.ndarray, np.ndarray]:
    p = pairs(D)
    return np.array([a for a, _ in p]), np.array([b for _, b in p])


def _antisymmetric(v: ArrayLike, D: int | None, sign: float) -> FloatArray:
    """X (..., D, D) with X[a, b] = sign v_(a,b), X[b, a] = -sign v_(a,b)."""
    v = np.asarray(v, dtype=float)
    if D is None:
        D = dimension_from_pairs(v.shape[-1])
    ia, ib = _index(D)
    X = np.zeros(v.shape[:-1] + (D, D))
    X[..., ia, ib] = sign * v
    X[..., ib, ia] = -sign * v
    return X


def pair_to_matrix(v: ArrayLike, D: int | None = None) -> FloatArray:
    """Pair vector (..., P) -> antisymmetric matrix (..., D, D) with X[a,b] = v_(a,b)."""
    return _antisymmetric(v, D, 1.0)


def matrix_to_pair(X: ArrayLike) -> FloatArray:
    """Antisymmetric part of X (..., D, D) -> pair vector (..., P)."""
    X = np.asarray(X, dtype=float)
    D = X.shape[-1]
    ia, ib = _index(D)
    return 0.5 * (X[..., ia, ib] - X[..., ib, ia])


def hat(v: ArrayLike, D: int | None = None) -> FloatArray:
    """Rotation generator of the pair vector v: minus :func:`pair_to_matrix` (so3.hat in D = 3:
    ``[w]x``)."""
    return _antisymmetric(v, D, -1.0)


def vee(W: ArrayLike) -> FloatArray:
    """Inverse of :func:`hat` (antisymmetric part only)."""
    return -matrix_to_pair(W)


def bracket(u: ArrayLike, v: ArrayLike, D: int | None = None) -> FloatArray:
    """Lie bracket in pair labels: vee(hat(u) hat(v) - hat(v) hat(u)); u x v in 3D."""
    U = hat(u, D)
    V = hat(v, D)
    return vee(U @ V - V @ U)


def expm(v: ArrayLike, D: int | None = None) -> FloatArray:
    """exp(hat(v)) in SO(D): Rodrigues for D = 3, closed form for D = 2, otherwise Taylor
    series with scaling and squaring (:func:`_expm_generator`)."""
    v = np.asarray(v, dtype=float)
    if D is None:
        D = dimension_from_pairs(v.shape[-1])
    if D == 3:
        return rodrigues(v)
    if D == 2:
        c, s = np.cos(v[..., 0]), np.sin(v[..., 0])
        # hat((t,)) = -[[0, t], [-t, 0]] = [[0, -t], [t, 0]]: rotation by +t
        R = np.empty(v.shape[:-1] + (2, 2))
        R[..., 0, 0] = c
        R[..., 0, 1] = -s
        R[..., 1, 0] = s
        R[..., 1, 1] = c
        return R
    return _expm_generator(hat(v, D))


def rodrigues(w: ArrayLike) -> FloatArray:
    """exp(hat(w)) in SO(3) in closed form (Rodrigues): ``I + a W + b W^2`` with ``W =
    hat(w)``, ``a = sin(t)/t``, ``b = (1 - cos t)/t^2``, ``t = |w|``, Taylor-expanded for
    ``t < 1e-4`` (no 0/0).  Rows of w (..., 3) give (..., 3, 3); :func:`gauge_ros.gauge.so3.exp`
    is this function."""
    w = np.asarray(w, dtype=float)
    th2 = np.sum(w * w, axis=-1)[..., None, None]
    th = np.sqrt(th2)
    small = th2 < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - np.cos(ths)) / (ths * ths))
    W = hat(w, 3)
    # I + a W + b W^2 summed in place (fewer temporaries; the same sums: addition commutes)
    R: FloatArray = a * W
    R += np.eye(3)
    W2 = W @ W
    W2 *= b
    R += W2
    return R


#: Taylor degree and the norm the argument is scaled to in :func:`_expm_generator`
_EXPM_DEGREE, _EXPM_NORM = 12, 0.25


def _expm_generator(H: FloatArray) -> FloatArray:
    """exp(H) for (a batch of) D x D matrices H: scale by 2^-k so that ||H||_inf <= 1/4, Taylor
    to degree 12 (truncation < 0.25^13 / 13! ~ 2e-18 relative), square k times.  numpy only:
    for the small generators of one integration step this is ~20x faster than scipy's Pade
    expm."""
    nrm = float(np.abs(H).sum(axis=-1).max()) if H.size else 0.0
    k = max(0, int(np.ceil(np.log2(nrm / _EXPM_NORM)))) if nrm > _EXPM_NORM else 0
    X = H / 2.0**k
    eye = np.broadcast_to(np.eye(H.shape[-1]), H.shape)
    E = eye + X / _EXPM_DEGREE
    for j in range(_EXPM_DEGREE - 1, 0, -1):
        E = eye + (X @ E) / j
    for _ in range(k):
        E = E @ E
    return E


def dexp_inv(u: ArrayLike, v: ArrayLike, D: int | None = None) -> FloatArray:
    """Inverse right-trivialised dexp in so(D) (pair vectors): if ``R(t) = R0 exp(hat u(t))``
    and ``R^-1 dR/dt = hat(v)`` then ``du/dt = dexp_inv(u, v)``.

    Bernoulli series ``sum_k B_k/k! ad_{-u}^k v = v + [u, v]/2 + [u, [u, v]]/12 - ad_u^4 v/720
    + O(|u|^6)``, truncated after the fourth bracket: with |u| = O(h) the dropped terms are
    O(h^6) per stage, far below the O(h^5) local error of a fourth-order Runge-Kutta-Munthe-Kaas
    step.  3D: the series summed in closed form is :func:`gauge_ros.gauge.so3.dexp_inv`.
    """
    b1 = bracket(u, v, D)
    b2 = bracket(u, b1, D)
    b4 = bracket(u, bracket(u, b2, D), D)
    return np.asarray(v, dtype=float) + 0.5 * b1 + b2 / 12.0 - b4 / 720.0


def project(M: ArrayLike) -> FloatArray:
    """Nearest rotation in SO(D) to M (..., D, D): polar decomposition via SVD with the last
    singular direction flipped where needed so that det = +1."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    d = np.sign(np.linalg.det(U @ Vt))
    S = np.ones(U.shape[:-2] + (U.shape[-1],))
    S[..., -1] = d
    out: FloatArray = (U * S[..., None, :]) @ Vt
    return out


def rotate_pair(R: ArrayLike, v: ArrayLike) -> FloatArray:
    """Pair vector of R X R^T, X = pair_to_matrix(v): how a pair-form quantity (angular
    momentum, angular velocity) changes frame.  In 3D it is R @ v."""
    R = np.asarray(R, dtype=float)
    X = pair_to_matrix(v, R.shape[-1])
    return matrix_to_pair(R @ X @ np.swapaxes(R, -1, -2))


def adjoint(R: ArrayLike) -> FloatArray:
    """P x P matrix of v -> rotate_pair(R, v) (the adjoint representation; R itself in 3D)."""
    R = np.asarray(R, dtype=float)
    D = R.shape[-1]
    P = n_pairs(D)
    return np.stack([rotate_pair(R, e) for e in np.eye(P)], axis=-1)
