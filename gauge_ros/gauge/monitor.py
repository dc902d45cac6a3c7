"""Monitoring quantities (paper Sec. 2.6, eqs. (36)-(41)).

* :func:`conserved_quantity`: (M^S + L^S).(M^S + L^S) = |I^S (omega + Omega)|^2 = |L|^2, constant
  without torque in any gauge (eq. (36)).  The paper's left side sums over *all ordered*
  index pairs (alpha, beta): pass ``full_index_sum=True`` for that (= 2 |L|^2).
* :func:`kinetic_energy_split`: eq. (37) in a chosen gauge:
  ``E = 1/2 omega.I.omega (rotational) + omega.L^S (cross) + 1/2 sum m |sdot|^2 (shape)``;
  also the covariant form 1/2 (omega+Omega).I.(omega+Omega) (eq. (38)) and the gauge-invariant
  remainder ``E_vib = 1/2 sum m |sdot|^2 - 1/2 Omega.I.Omega >= 0``: the paper's *discrepant
  terms*, the third terms of eqs. (37) and (38), which differ (E = covariant + E_vib exactly).

Adiabatic limit (eqs. (40), (41)): slowing a shape path by T (s(t) = s(t/T)) between fixed
shapes, a time integral of a term *linear* in sdot is T independent (eq. (40), int dt sdot ~
int ds) -- that part survives the limit and is the paper's **adiabatic residual** -- while a term
*quadratic* in sdot integrates to O(1/T) (eq. (41)) and drops out.

* :func:`adiabatic_residual`: ``int omega.L^S dt``, the time integral of the term of eq. (37)
  (the middle term of eq. (38)) that is linear in sdot: T independent for a given
  omega(t/T) path (with L = 0, omega = -Omega, the T-independent net rotation -int A dq is the
  same kind of term).
* :func:`discrepant_action`: ``int E_vib dt`` (or ``int E^S_kin dt``), the integral of the
  discrepant terms, second order in sdot: falls as 1/T, negligible in the adiabatic limit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gauge_ros._typing import ArrayLike

from .assembly import RigidBodies, center, locked_inertia, shape_momentum

__all__ = [
    "condition_number",
    "conserved_quantity",
    "kinetic_energy_split",
    "kinetic_energy_split_bodies",
    "vibrational_energy",
    "adiabatic_residual",
    "discrepant_action",
]


def condition_number(locked_inertia: ArrayLike) -> float:
    """Condition number of the (symmetric positive) locked inertia I^S: max/min eigenvalue;
    inf when I^S is singular or indefinite, nan when it is not a finite matrix."""
    I = np.asarray(locked_inertia, dtype=float)
    if not np.all(np.isfinite(I)):
        return float("nan")
    ev = np.linalg.eigvalsh(0.5 * (I + np.swapaxes(I, -1, -2)))
    return float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")


def conserved_quantity(
    locked_inertia: ArrayLike, omega: ArrayLike, Omega: ArrayLike, full_index_sum: bool = False
) -> float:
    """(M^S + L^S).(M^S + L^S) = |I^S (omega + Omega)|^2 (eq. (36))."""
    v = np.asarray(locked_inertia, float) @ (np.asarray(omega, float) + np.asarray(Omega, float))
    q = float(v @ v)
    return 2.0 * q if full_index_sum else q


def kinetic_energy_split(
    m: ArrayLike, s: ArrayLike, sdot: ArrayLike, omega: ArrayLike
) -> dict[str, float]:
    """Kinetic energy about the CoM of a point-mass assembly (any D) split as in eq. (37)."""
    ma = np.asarray(m, dtype=float)
    sc, sd = center(ma, s, sdot)
    w = np.asarray(omega, dtype=float)
    I = locked_inertia(ma, sc, True)
    Ls = shape_momentum(ma, sc, sd, True)
    Om = np.linalg.solve(I, Ls)
    shape = 0.5 * float(ma @ np.sum(sd * sd, axis=1))
    return _split(I, Ls, Om, w, shape)


def _split(I: Any, Ls: Any, Om: Any, w: Any, shape: float) -> dict[str, float]:
    rot = 0.5 * float(w @ I @ w)
    cross = float(w @ Ls)
    cov = 0.5 * float((w + Om) @ I @ (w + Om))
    return {
        "rotational": rot,
        "cross": cross,
        "shape": shape,
        "total": rot + cross + shape,
        "covariant": cov,
        "vibrational": shape - 0.5 * float(Om @ I @ Om),
    }


def kinetic_energy_split_bodies(bodies: RigidBodies, omega: ArrayLike) -> dict[str, float]:
    """Same split for extended rigid bodies (3D); 'shape' includes the bodies' own spins."""
    I = bodies.locked_inertia()
    Ls = bodies.shape_momentum()
    Om = np.linalg.solve(I, Ls)
    return _split(I, Ls, Om, np.asarray(omega, float), bodies.shape_kinetic_energy())


def vibrational_energy(locked_inertia: ArrayLike, Omega: ArrayLike, shape_energy: float) -> float:
    """E_vib = E^S_kin - 1/2 Omega.I^S.Omega (gauge invariant, >= 0): the discrepant terms."""
    Om = np.asarray(Omega, dtype=float)
    return shape_energy - 0.5 * float(Om @ np.asarray(locked_inertia, float) @ Om)


def adiabatic_residual(t: ArrayLike, omega: ArrayLike, shape_momentum: ArrayLike) -> float:
    """The adiabatic residual (paper Sec. 2.6, after eq. (39); eq. (40)): int omega_A L^S_A dt
    (Simpson) along samples ``omega`` (N, P), ``shape_momentum`` L^S (N, P) at times t (N,):
    the integral of the one kinetic-energy term linear in sdot (eq. (37), middle term of
    eq. (38)).  For the same omega path run T times slower it does not change with T."""
    from scipy.integrate import simpson  # noqa: PLC0415 - scipy.integrate: ~0.9 s import, kept off the live path

    w = np.asarray(omega, dtype=float)
    Ls = np.asarray(shape_momentum, dtype=float)
    if w.shape != Ls.shape:
        raise ValueError(f"omega {w.shape} and shape_momentum {Ls.shape} differ in shape")
    return float(simpson(np.einsum("ka,ka->k", w, Ls), x=np.asarray(t, dtype=float)))


def discrepant_action(
    t: ArrayLike,
    shape_energy: ArrayLike,
    Omega: ArrayLike | None = None,
    locked_inertia: ArrayLike | None = None,
) -> float:
    """The integral int E_vib dt (Simpson) of the discrepant, second-order terms (eqs.
    (37)-(39), (41)): shape_energy E^S_kin (N,), Omega (N, P), I^S (N, P, P) at times t (N,).
    Without Omega/I^S returns int E^S_kin dt.  Scales as 1/T for a path slowed by T (eq.
    (41))."""
    from scipy.integrate import simpson  # noqa: PLC0415 - scipy.integrate: ~0.9 s import, kept off the live path

    tt = np.asarray(t, dtype=float)
    e = np.asarray(shape_energy, dtype=float).copy()
    if Omega is not None:
        if locked_inertia is None:
            raise ValueError("discrepant_action: Omega needs locked_inertia")
        Om = np.asarray(Omega, dtype=float)
        I = np.asarray(locked_inertia, dtype=float)
        e = e - 0.5 * np.einsum("ka,kab,kb->k", Om, I, Om)
    return float(simpson(e, x=tt))
