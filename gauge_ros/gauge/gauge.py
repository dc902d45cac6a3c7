"""Gauge transformations and reference-frame choices (paper eqs. (12)-(18)).

A change of reference shapes ``s -> U(s)^-1 s``, ``R -> R U(s)`` (eqs. (12), (13)) leaves the
inertial angular momentum L unchanged and acts on the rest as follows (vector/pair forms, our
omega, see :mod:`gauge_ros.gauge`; ``K = U^-1 dU/dt = hat(k)``, k = angular velocity of the new
reference frame relative to the old one, in new-frame axes):

* ``omega  -> Ad(U^-1) omega + k``       (eq. (14): the inhomogeneous term)
* ``Omega  -> Ad(U^-1) Omega - k``       (the gauge potential picks up -U^-1 dU/dt)
* ``omega + Omega -> Ad(U^-1) (omega + Omega)`` (covariant)
* ``I^S -> Ad(U^-1) I^S Ad(U^-1)^T``,   ``L^S -> Ad(U^-1) L^S - I'^S k``
* holonomy of a closed loop ``H = R_start^-1 R_end -> U^-1 H U`` (conjugation).

``Ad(U^-1)`` is ``lie.adjoint(U.T)``; in 3D it is just ``U.T``.
"""

from __future__ import annotations

import itertools

import numpy as np

from gauge_ros._typing import ArrayLike, FloatArray

from . import lie
from .assembly import RigidBodies

__all__ = [
    "frame_rate",
    "transform_shape",
    "transform_shape_velocity",
    "transform_attitude",
    "transform_omega",
    "transform_gauge_potential",
    "transform_locked_inertia",
    "transform_bodies",
    "body_frame",
    "principal_axes_frame",
    "principal_axes_path",
    "eckart_frame",
]


def frame_rate(U: ArrayLike, Udot: ArrayLike) -> FloatArray:
    """Angular velocity k = vee(U^-1 dU/dt) (pair vector) of the new frame in its own axes."""
    Um = np.asarray(U, dtype=float)
    return lie.vee(Um.T @ np.asarray(Udot, dtype=float))


def transform_shape(s: ArrayLike, U: ArrayLike) -> FloatArray:
    """s^j -> U^-1 s^j (eq. (12)); s is (N, D)."""
    out: FloatArray = np.asarray(s, dtype=float) @ np.asarray(U, dtype=float)
    return out


def transform_shape_velocity(
    s: ArrayLike, sdot: ArrayLike, U: ArrayLike, Udot: ArrayLike
) -> FloatArray:
    """d/dt (U^-1 s) = U^-1 sdot + (dU^-1/dt) s."""
    out: FloatArray = np.asarray(sdot, dtype=float) @ np.asarray(U, dtype=float) + np.asarray(
        s, dtype=float
    ) @ np.asarray(Udot, dtype=float)
    return out


def transform_attitude(R: ArrayLike, U: ArrayLike) -> FloatArray:
    """R -> R U (eq. (13))."""
    out: FloatArray = np.asarray(R, dtype=float) @ np.asarray(U, dtype=float)
    return out


def transform_omega(omega: ArrayLike, U: ArrayLike, Udot: ArrayLike) -> FloatArray:
    """Body rate in the new frame: omega -> Ad(U^-1) omega + vee(U^-1 dU/dt) (eq. (14) in our
    sign, see module docstring)."""
    Um = np.asarray(U, dtype=float)
    return lie.rotate_pair(Um.T, omega) + frame_rate(Um, Udot)


def transform_gauge_potential(Omega: ArrayLike, U: ArrayLike, Udot: ArrayLike) -> FloatArray:
    """Omega -> Ad(U^-1) Omega - vee(U^-1 dU/dt): the inhomogeneous gauge term."""
    Um = np.asarray(U, dtype=float)
    return lie.rotate_pair(Um.T, Omega) - frame_rate(Um, Udot)


def transform_locked_inertia(I: ArrayLike, U: ArrayLike) -> FloatArray:
    """I^S -> Ad(U^-1) I^S Ad(U^-1)^T (3D: U^T I U)."""
    Ad = lie.adjoint(np.asarray(U, dtype=float).T)
    out: FloatArray = Ad @ np.asarray(I, dtype=float) @ Ad.T
    return out


def transform_bodies(
    bodies: RigidBodies, U: ArrayLike, rate: ArrayLike | None = None
) -> RigidBodies:
    """Re-express RigidBodies in a new reference frame with orientation U (relative to the old
    one) turning at ``rate`` k (new-frame axes; k = vee(U^T dU/dt))."""
    Um = np.asarray(U, dtype=float)
    k = np.zeros(3) if rate is None else np.asarray(rate, dtype=float)
    p = bodies.positions @ Um
    v = bodies.velocities @ Um - np.cross(k, p)
    inert = np.einsum("ai,jab,bk->jik", Um, bodies.inertias, Um)
    nu = bodies.spins @ Um - k
    return RigidBodies(bodies.masses, p, v, inert, nu, bodies.names)


def body_frame(
    orientations: ArrayLike, k: int, spins: ArrayLike | None = None
) -> FloatArray | tuple[FloatArray, FloatArray]:
    """Reference frame attached to body k: U = orientation of body k in the current reference
    frame (``orientations`` (N, 3, 3)).  With ``spins`` (N, 3) (current reference-frame axes)
    also returns the frame rate U^T nu_k for :func:`transform_bodies`."""
    U = np.asarray(orientations, dtype=float)[k]
    if spins is None:
        return U
    return U, U.T @ np.asarray(spins, dtype=float)[k]


def _fix_signs(V_in: ArrayLike) -> FloatArray:
    """Deterministic eigenvector signs: largest-|.| component of each column positive; det +1."""
    V = np.array(V_in, dtype=float)
    for c in range(V.shape[1]):
        i = int(np.argmax(np.abs(V[:, c])))
        if V[i, c] < 0:
            V[:, c] *= -1
    if np.linalg.det(V) < 0:
        V[:, -1] *= -1
    return V


def principal_axes_frame(
    I_in: ArrayLike, previous: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray]:
    """Principal-axes reference frame: U whose columns are the eigenvectors of I^S (3x3, current
    reference-frame axes), eigenvalues ascending, det U = +1; returns (U, eigenvalues).

    Caveat (paper Sec. 2.5, "Specializations"): the frame is defined only while the eigenvalues
    are distinct.  Near a crossing the eigenvectors turn arbitrarily fast (the gauge potential in
    this gauge diverges, Omega ~ dI/(I_i - I_j)) and at the crossing the frame is undefined: patch
    with another gauge there.  With ``previous`` (the frame at the previous sample) the columns
    are re-ordered and sign-flipped to stay continuous (largest overlap), so that a path of
    frames does not jump by 180 degrees or permute axes when eigenvalues are merely close."""
    I = np.asarray(I_in, dtype=float)
    ev, V = np.linalg.eigh(0.5 * (I + I.T))
    if previous is None:
        return _fix_signs(V), ev
    P = np.asarray(previous, dtype=float)
    O = np.abs(P.T @ V)  # overlap[i, j] = |prev_i . new_j|
    best, perm = -1.0, [0, 1, 2]
    for p in itertools.permutations(range(3)):
        sc = O[0, p[0]] + O[1, p[1]] + O[2, p[2]]
        if sc > best:
            best, perm = sc, list(p)
    Vn = V[:, perm]
    evn = ev[perm]
    for c in range(3):
        if P[:, c] @ Vn[:, c] < 0:
            Vn[:, c] *= -1
    if np.linalg.det(Vn) < 0:  # flip the least-constrained column
        c = int(np.argmin(np.abs(np.sum(P * Vn, axis=0))))
        Vn[:, c] *= -1
    return Vn, evn


def principal_axes_path(inertias: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Continuous principal-axes frames along a sequence of I^S (N, 3, 3);
    returns (U (N, 3, 3), eigenvalues (N, 3))."""
    Us, evs = [], []
    prev = None
    for I in np.asarray(inertias, dtype=float):
        U, ev = principal_axes_frame(I, prev)
        Us.append(U)
        evs.append(ev)
        prev = U
    return np.array(Us), np.array(evs)


def eckart_frame(m: ArrayLike, s: ArrayLike, s_ref: ArrayLike) -> FloatArray:
    """Eckart frame about a reference shape (any D): the rotation U minimising the mass-weighted
    distance sum_j m_j |U^-1 s^j - r^j|^2 between the re-referenced shape and the reference
    shape r (both about the CoM).  Kabsch / polar decomposition of C = sum m s r^T:
    C = P S Q^T, U = P diag(1, .., det(P Q^T)) Q^T.  Then the Eckart condition
    sum m r^j wedge (U^-1 s^j) = 0 holds, and Omega vanishes at s = r (paper Sec. 3.2)."""
    ma = np.asarray(m, dtype=float)
    sa = np.asarray(s, dtype=float)
    r = np.asarray(s_ref, dtype=float)
    sa = sa - ma @ sa / ma.sum()
    r = r - ma @ r / ma.sum()
    C = (sa * ma[:, None]).T @ r
    P, _, Qt = np.linalg.svd(C)
    d = np.ones(C.shape[0])
    d[-1] = np.sign(np.linalg.det(P @ Qt)) or 1.0
    return (P * d) @ Qt
