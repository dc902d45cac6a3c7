"""Assemblies of point masses in any dimension D, and extended rigid bodies in 3D.

Paper objects (see :mod:`gauge_ros.gauge` for conventions and equation numbers):

* ``locked_inertia_tilde``: ``Itilde^S_ab = sum_j m^j s^j_a s^j_b`` (eq. (8)).
* ``locked_inertia``: the pair form ``I^S_{A;B}`` (P x P, P = D(D-1)/2).  Eq. (7) defines the
  four-index ``I^S_{ab;ce}`` with a factor 1/2; ``M^S_ab = sum over *all ordered* (c, e) of
  I^S_{ab;ce} omega_ce`` (eq. (6)).  Each unordered pair appears twice in that sum, so the
  symmetric P x P matrix with ``M^S_A = I^S_{A;B} omega_B`` (eqs. (9), (10)) is
  ``I^S_{A;B} = 2 I^S_{ab;ce} = Itilde_ac d_be - Itilde_ae d_bc - Itilde_bc d_ae + Itilde_be d_ac``.
  In D = 3 (Hodge pair order) it equals ``sum m (|s|^2 1 - s s^T)`` (eq. (27)).
* ``shape_momentum``: ``L^S_ab = sum m (s_a sdot_b - s_b sdot_a)`` (eq. (4));
  3D: sum m s x sdot (eq. (44)).
* ``rotational_momentum``: ``M^S = I^S omega`` (eq. (10)).
* ``gauge_potential``: ``Omega = (I^S)^-1 L^S`` (eq. (15)).

The shape ``s^j`` is taken relative to the total centre of mass (the functions subtract the
mass-weighted mean unless ``centered=True``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import overload

import numpy as np

from gauge_ros._typing import ArrayLike, FloatArray

from ..errors import DegenerateInertiaError
from . import lie

__all__ = [
    "center",
    "locked_inertia_tilde",
    "locked_inertia",
    "shape_momentum",
    "rotational_momentum",
    "gauge_potential",
    "gauge_potential_matrix",
    "check_invertible",
    "inertia_tensor",
    "angular_momentum",
    "kinetic_energy",
    "shape_kinetic_energy",
    "connection_from_shape",
    "RigidBodies",
]

#: relative eigenvalue threshold below which I^S counts as singular
DEGENERACY_RTOL = 1e-10


def _ms(m: ArrayLike, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
    ma = np.asarray(m, dtype=float).reshape(-1)
    sa = np.asarray(s, dtype=float)
    if sa.ndim != 2 or sa.shape[0] != ma.shape[0]:
        raise ValueError(
            f"masses {ma.shape} and positions {sa.shape} do not match (want (N,), (N, D))"
        )
    if sa.shape[1] < 2:
        raise ValueError("positions must have D >= 2 columns")
    return ma, sa


@overload
def center(m: ArrayLike, s: ArrayLike, sdot: None = None) -> FloatArray: ...
@overload
def center(m: ArrayLike, s: ArrayLike, sdot: ArrayLike) -> tuple[FloatArray, FloatArray]: ...
def center(
    m: ArrayLike, s: ArrayLike, sdot: ArrayLike | None = None
) -> FloatArray | tuple[FloatArray, FloatArray]:
    """Subtract the centre of mass (and its velocity): returns s (and sdot) about the CoM."""
    ma, sa = _ms(m, s)
    M = ma.sum()
    c = ma @ sa / M
    if sdot is None:
        return sa - c
    sd = np.asarray(sdot, dtype=float)
    return sa - c, sd - ma @ sd / M


def locked_inertia_tilde(m: ArrayLike, s: ArrayLike, centered: bool = False) -> FloatArray:
    """Itilde^S = sum_j m^j s^j s^j^T, D x D (paper eq. (8))."""
    ma, sa = _ms(m, s)
    if not centered:
        sa = center(ma, sa)
    out: FloatArray = (sa * ma[:, None]).T @ sa
    return out


def _pair_form(It: FloatArray) -> FloatArray:
    """Pair-form I_{A;B} = 2 I_{ab;ce} from Itilde (see module docstring), for A = (a, b),
    B = (c, e) in lie.pairs(D):
    Itilde_ac d_be - Itilde_ae d_bc - Itilde_bc d_ae + Itilde_be d_ac."""
    D = It.shape[-1]
    p = lie.pairs(D)
    a = np.array([x for x, _ in p])[:, None]
    b = np.array([y for _, y in p])[:, None]
    c, e = a.T, b.T
    d = np.eye(D)
    out: FloatArray = (
        It[..., a, c] * d[b, e] - It[..., a, e] * d[b, c] - It[..., b, c] * d[a, e]
    ) + It[..., b, e] * d[a, c]
    return out


def locked_inertia(m: ArrayLike, s: ArrayLike, centered: bool = False) -> FloatArray:
    """Pair-form locked inertia I^S_{A;B} (P x P) of a point-mass assembly (paper eq. (7), x2)."""
    return _pair_form(locked_inertia_tilde(m, s, centered))


def inertia_tensor(m: ArrayLike, s: ArrayLike, centered: bool = False) -> FloatArray:
    """3D only: sum m (|s|^2 1 - s s^T) computed directly (paper eq. (27), right-hand side)."""
    ma, sa = _ms(m, s)
    if sa.shape[1] != 3:
        raise ValueError("inertia_tensor is the 3D form; use locked_inertia for any D")
    if not centered:
        sa = center(ma, sa)
    r2 = np.sum(sa * sa, axis=1)
    out: FloatArray = np.eye(3) * (ma @ r2) - (sa * ma[:, None]).T @ sa
    return out


def shape_momentum(
    m: ArrayLike, s: ArrayLike, sdot: ArrayLike, centered: bool = False
) -> FloatArray:
    """L^S (pair vector) = pair of sum m (s sdot^T - sdot s^T) (paper eq. (4));
    3D: sum m s x sdot (eq. (44))."""
    ma, sa = _ms(m, s)
    sd = np.asarray(sdot, dtype=float)
    if sd.shape != sa.shape:
        raise ValueError(f"velocities {sd.shape} do not match positions {sa.shape}")
    if not centered:
        sa, sd = center(ma, sa, sd)
    X = (sa * ma[:, None]).T @ sd
    return lie.matrix_to_pair(X - X.T)


def rotational_momentum(
    m: ArrayLike, s: ArrayLike, omega: ArrayLike, centered: bool = False
) -> FloatArray:
    """M^S = I^S omega (paper eq. (10)); equals the pair form of sum m (s xdot_rot^T - ...)."""
    out: FloatArray = locked_inertia(m, s, centered) @ np.asarray(omega, dtype=float)
    return out


def check_invertible(
    I_in: ArrayLike, m: ArrayLike | None = None, s: ArrayLike | None = None, what: str = "I^S"
) -> None:
    """Raise DegenerateInertiaError (one line, with the reason) if the pair-form inertia I is
    singular.  Paper eq. (11): zeta.I.zeta = 2 sum m |zeta s|^2 vanishes exactly for rotations
    zeta that annihilate every s^j, i.e. when the masses span a subspace of dimension
    k <= D - 2 (3D: all on a line through the CoM; 2D: all at the CoM)."""
    I = np.asarray(I_in, dtype=float)
    if not np.all(np.isfinite(I)):
        raise DegenerateInertiaError(f"{what} has non-finite entries")
    try:  # fast path: Cholesky pivots bound the smallest eigenvalue from above and below
        C = np.linalg.cholesky(I)
        piv = np.diagonal(C) ** 2
        if piv.min() > 1e3 * DEGENERACY_RTOL * np.trace(I) and piv.min() > 1e-6 * piv.max():
            return
    except np.linalg.LinAlgError:
        pass
    ev = np.linalg.eigvalsh(0.5 * (I + I.T))
    top = max(abs(ev[-1]), 1e-300)
    if ev[0] > DEGENERACY_RTOL * top:
        return
    P = I.shape[0]
    D = lie.dimension_from_pairs(P)
    why = ""
    if m is not None and s is not None:
        It = locked_inertia_tilde(m, s)
        evt, vec = np.linalg.eigh(It)
        k = int(np.sum(evt > DEGENERACY_RTOL * max(evt[-1], 1e-300)))
        if k == 0:
            why = "all masses at the centre of mass"
        elif k == 1 and D == 3:
            axis = vec[:, -1]
            why = (
                f"all masses on a line (axis {np.array2string(axis, precision=3)}): "
                f"I^S singular about that axis"
            )
        elif k == 1:
            why = "all masses on a line through the centre of mass"
        else:
            why = f"masses span only a {k}-dimensional subspace of R^{D}"
        rank = int(np.sum(ev > DEGENERACY_RTOL * top))
        why += f"; rank(Itilde^S) = {k}, rank({what}) = {rank} of {P}"
    else:
        why = f"rank {int(np.sum(ev > DEGENERACY_RTOL * top))} of {P}"
    raise DegenerateInertiaError(
        f"locked inertia {what} is singular ({why}; smallest/largest eigenvalue "
        f"{ev[0]:.3g}/{ev[-1]:.3g}): the gauge potential Omega = (I^S)^-1 L^S is undefined"
    )


def gauge_potential(
    m: ArrayLike, s: ArrayLike, sdot: ArrayLike, centered: bool = False
) -> FloatArray:
    """Omega = (I^S)^-1 L^S (pair vector; paper eq. (15)).  Raises DegenerateInertiaError."""
    ma, sa = _ms(m, s)
    sd = np.asarray(sdot, dtype=float)
    if not centered:
        sa, sd = center(ma, sa, sd)
    I = locked_inertia(ma, sa, True)
    check_invertible(I, ma, sa)
    out: FloatArray = np.asarray(np.linalg.solve(I, shape_momentum(ma, sa, sd, True)), float)
    return out


def gauge_potential_matrix(
    m: ArrayLike, s: ArrayLike, sdot: ArrayLike, centered: bool = False
) -> FloatArray:
    """Omega as an element of so(D) (generator form, D x D antisymmetric): ``lie.hat(Omega)``
    (3D: [Omega]x).  At L = 0 the attitude obeys R^-1 dR/dt = -gauge_potential_matrix (eq. (35))."""
    Om = gauge_potential(m, s, sdot, centered)
    return lie.hat(Om, np.asarray(s).shape[1])


def angular_momentum(
    m: ArrayLike, s: ArrayLike, sdot: ArrayLike, omega: ArrayLike, centered: bool = False
) -> FloatArray:
    """Body-frame angular momentum R^-1 L = I^S (omega + Omega) = M^S + L^S
    (pair vector, eq. (20))."""
    return rotational_momentum(m, s, omega, centered) + shape_momentum(m, s, sdot, centered)


def kinetic_energy(
    m: ArrayLike, s: ArrayLike, sdot: ArrayLike, omega: ArrayLike, centered: bool = False
) -> float:
    """1/2 sum m |xdot|^2 with x = R s about the CoM (eq. (37)): |xdot| = |hat(omega) s + sdot|."""
    ma, sa = _ms(m, s)
    sd = np.asarray(sdot, dtype=float)
    if not centered:
        sa, sd = center(ma, sa, sd)
    v = sa @ lie.hat(omega, sa.shape[1]).T + sd
    return 0.5 * float(ma @ np.sum(v * v, axis=1))


def shape_kinetic_energy(
    m: ArrayLike, s: ArrayLike, sdot: ArrayLike, centered: bool = False
) -> float:
    """E^S_kin = 1/2 sum m |sdot|^2 about the CoM (eq. (39))."""
    ma, sa = _ms(m, s)
    sd = np.asarray(sdot, dtype=float)
    if not centered:
        sa, sd = center(ma, sa, sd)
    return 0.5 * float(ma @ np.sum(sd * sd, axis=1))


def connection_from_shape(
    m: ArrayLike,
    shape: Callable[[FloatArray], ArrayLike],
    jacobian: Callable[[FloatArray], ArrayLike] | None = None,
    h: float = 1e-6,
) -> Callable[[ArrayLike], FloatArray]:
    """Build ``connection(q) -> (P, n)`` for a point-mass assembly with shape map
    ``shape(q) -> (N, D)``: column a is Omega for sdot = ds/dq_a (so Omega = A(q) qdot).
    ``jacobian(q) -> (n, N, D)`` if known; else 4th-order central differences with step h."""
    ma = np.asarray(m, dtype=float)

    def sh(q: FloatArray) -> FloatArray:
        return np.asarray(shape(q), dtype=float)

    def _jac(q: FloatArray) -> FloatArray:
        if jacobian is not None:
            return np.asarray(jacobian(q), dtype=float)
        out = []
        for a in range(q.size):
            e = np.zeros_like(q)
            e[a] = h
            out.append((-sh(q + 2 * e) + 8 * sh(q + e) - 8 * sh(q - e) + sh(q - 2 * e)) / (12 * h))
        return np.array(out)

    def connection(q_in: ArrayLike) -> FloatArray:
        q = np.asarray(q_in, dtype=float)
        s = center(ma, sh(q))
        I = locked_inertia(ma, s, True)
        check_invertible(I, ma, s)
        J = _jac(q)
        Ls = np.stack([shape_momentum(ma, s, Ja, False) for Ja in J], axis=-1)
        A: FloatArray = np.asarray(np.linalg.solve(I, Ls), float)
        return A

    return connection


class RigidBodies:
    """Extended rigid bodies (3D) seen from the reference frame.

    ``masses (N,)``; ``positions (N,3)``: body CoMs in the reference frame (any origin; the
    total CoM is subtracted internally); ``velocities (N,3)``: their time derivatives in the
    reference frame (None = at rest); ``inertias (N,3,3)``: each body's rotational inertia about
    its own CoM in reference-frame axes (None = point masses); ``spins (N,3)``: each body's
    angular velocity relative to the reference frame, in reference-frame axes (None = 0).

    Locked inertia and shape momentum about the total CoM (paper eqs. (27), (44), each body's
    own inertia added, as in the continuum limit of Sec. 3.1):
    ``I^S = sum_j [I_j + m_j (|s_j|^2 1 - s_j s_j^T)]``,
    ``L^S = sum_j [m_j s_j x sdot_j + I_j nu_j]``.
    """

    def __init__(
        self,
        masses: ArrayLike,
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
        inertias: ArrayLike | None = None,
        spins: ArrayLike | None = None,
        names: Sequence[str] | None = None,
    ) -> None:
        self.masses = np.asarray(masses, dtype=float).reshape(-1)
        N = self.masses.size
        self.positions = np.asarray(positions, dtype=float).reshape(N, 3)
        self.velocities = (
            np.zeros((N, 3))
            if velocities is None
            else np.asarray(velocities, dtype=float).reshape(N, 3)
        )
        self.inertias = (
            np.zeros((N, 3, 3))
            if inertias is None
            else np.asarray(inertias, dtype=float).reshape(N, 3, 3)
        )
        self.spins = (
            np.zeros((N, 3)) if spins is None else np.asarray(spins, dtype=float).reshape(N, 3)
        )
        self.names = list(names) if names is not None else [f"body{j}" for j in range(N)]
        if len(self.names) != N:
            raise ValueError(f"{len(self.names)} names for {N} bodies")
        if np.any(self.masses < 0) or self.masses.sum() <= 0:
            raise ValueError("masses must be non-negative with a positive total")

    def __len__(self) -> int:
        return self.masses.size

    @property
    def total_mass(self) -> float:
        """Sum of the masses."""
        return float(self.masses.sum())

    @property
    def com(self) -> FloatArray:
        """Total CoM in the reference frame."""
        return self.masses @ self.positions / self.total_mass

    @property
    def com_velocity(self) -> FloatArray:
        """Velocity of the total CoM (mass-weighted mean of the CoM velocities)."""
        return self.masses @ self.velocities / self.total_mass

    @property
    def shape(self) -> FloatArray:
        """s^j: body CoMs relative to the total CoM (paper eq. (1) with c subtracted)."""
        return self.positions - self.com

    @property
    def shape_velocity(self) -> FloatArray:
        """sdot: the CoM velocities relative to the total CoM's."""
        return self.velocities - self.com_velocity

    def locked_inertia(self) -> FloatArray:
        """I^S about the total CoM, reference-frame axes (3x3)."""
        s = self.shape
        ms = s * self.masses[:, None]
        return np.eye(3) * float(np.sum(ms * s)) - ms.T @ s + self.inertias.sum(axis=0)

    def shape_momentum(self) -> FloatArray:
        """L^S = sum m s x sdot + sum I_j nu_j (reference frame)."""
        ms = self.shape * self.masses[:, None]
        sd = self.shape_velocity
        orbital = (ms[:, [1, 2, 0]] * sd[:, [2, 0, 1]] - ms[:, [2, 0, 1]] * sd[:, [1, 2, 0]]).sum(
            axis=0
        )
        return orbital + (self.inertias @ self.spins[:, :, None]).sum(axis=0)[:, 0]

    def check_invertible(self) -> None:
        """DegenerateInertiaError (one line) where I^S is singular (see
        :func:`check_invertible`)."""
        I = self.locked_inertia()
        try:
            check_invertible(I, self.masses, self.shape)
        except DegenerateInertiaError:
            if np.any(self.inertias):  # point-mass diagnosis does not apply; plain message
                check_invertible(I)
            raise

    def gauge_potential(self) -> FloatArray:
        """Omega = (I^S)^-1 L^S (3,)."""
        I = self.locked_inertia()
        self.check_invertible()
        return np.asarray(np.linalg.solve(I, self.shape_momentum()), float)

    def angular_momentum_body(self, omega: ArrayLike) -> FloatArray:
        """R^-1 L = I^S (omega + Omega) = I^S omega + L^S (paper eq. (31))."""
        return self.locked_inertia() @ np.asarray(omega, dtype=float) + self.shape_momentum()

    def shape_kinetic_energy(self) -> float:
        """E^S_kin = 1/2 sum m |sdot|^2 + 1/2 sum nu.I.nu (eq. (39), extended bodies)."""
        sd = self.shape_velocity
        return 0.5 * float(
            self.masses @ np.sum(sd * sd, axis=1)
            + np.einsum("ja,jab,jb->", self.spins, self.inertias, self.spins)
        )

    def kinetic_energy(self, omega: ArrayLike) -> float:
        """Kinetic energy about the CoM for body angular velocity omega of the reference frame:
        1/2 sum m |omega x s + sdot|^2 + 1/2 sum (omega + nu).I_j.(omega + nu)."""
        w = np.asarray(omega, dtype=float)
        v = np.cross(w, self.shape) + self.shape_velocity
        wj = w + self.spins
        return 0.5 * float(
            self.masses @ np.sum(v * v, axis=1) + np.einsum("ja,jab,jb->", wj, self.inertias, wj)
        )

    def __repr__(self) -> str:
        return f"RigidBodies(N={len(self)}, total_mass={self.total_mass:.6g})"
