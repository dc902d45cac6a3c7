"""Monitoring quantities (paper Sec. 2.6, eqs. (36)-(41)).

* :func:`conserved_quantity`: (M^S + L^S).(M^S + L^S) = |I^S (omega + Omega)|^2 = |L|^2, constant
  without torque in any gauge (eq. (36)).  The paper's left side sums over *all ordered*
  index pairs (alpha, beta): pass ``full_index_sum=True`` for that (= 2 |L|^2).
* :func:`kinetic_energy_split`: eq. (37) in a chosen gauge:
  ``E = 1/2 omega.I.omega (rotational) + omega.L^S (cross) + 1/2 sum m |sdot|^2 (shape)``;
  also the covariant form 1/2 (omega+Omega).I.(omega+Omega) (eq. (38)) and the gauge-invariant
  remainder ``E_vib = 1/2 sum m |sdot|^2 - 1/2 Omega.I.Omega >= 0`` (the part the covariant
  rigid-body form misses; E = covariant + E_vib exactly).
* :func:`adiabatic_residual`: ``int E_vib dt`` (and ``int E^S dt``) along a sampled path.  Both
  are second order in the shape rate; slowing the same path by T scales them as 1/T
  (eqs. (40), (41)), while the net rotation -int A dq is T independent.
"""

from __future__ import annotations

import numpy as np

from .assembly import RigidBodies, center, locked_inertia, shape_momentum

__all__ = [
    "condition_number",
    "conserved_quantity",
    "kinetic_energy_split",
    "kinetic_energy_split_bodies",
    "vibrational_energy",
    "adiabatic_residual",
]


def condition_number(locked_inertia) -> float:
    """Condition number of the (symmetric positive) locked inertia I^S: max/min eigenvalue;
    inf when I^S is singular or indefinite, nan when it is not a finite matrix."""
    I = np.asarray(locked_inertia, dtype=float)
    if not np.all(np.isfinite(I)):
        return float("nan")
    ev = np.linalg.eigvalsh(0.5 * (I + np.swapaxes(I, -1, -2)))
    return float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")


def conserved_quantity(locked_inertia, omega, Omega, full_index_sum=False):
    """(M^S + L^S).(M^S + L^S) = |I^S (omega + Omega)|^2 (eq. (36))."""
    v = np.asarray(locked_inertia, float) @ (np.asarray(omega, float) + np.asarray(Omega, float))
    q = float(v @ v)
    return 2.0 * q if full_index_sum else q


def kinetic_energy_split(m, s, sdot, omega):
    """Kinetic energy about the CoM of a point-mass assembly (any D) split as in eq. (37)."""
    m = np.asarray(m, dtype=float)
    s, sd = center(m, s, sdot)
    w = np.asarray(omega, dtype=float)
    I = locked_inertia(m, s, True)
    Ls = shape_momentum(m, s, sd, True)
    Om = np.linalg.solve(I, Ls)
    shape = 0.5 * float(m @ np.sum(sd * sd, axis=1))
    return _split(I, Ls, Om, w, shape)


def _split(I, Ls, Om, w, shape):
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


def kinetic_energy_split_bodies(bodies: RigidBodies, omega):
    """Same split for extended rigid bodies (3D); 'shape' includes the bodies' own spins."""
    I = bodies.locked_inertia()
    Ls = bodies.shape_momentum()
    Om = np.linalg.solve(I, Ls)
    return _split(I, Ls, Om, np.asarray(omega, float), bodies.shape_kinetic_energy())


def vibrational_energy(locked_inertia, Omega, shape_energy):
    """E_vib = E^S_kin - 1/2 Omega.I^S.Omega (gauge invariant, >= 0)."""
    Om = np.asarray(Omega, dtype=float)
    return shape_energy - 0.5 * float(Om @ np.asarray(locked_inertia, float) @ Om)


def adiabatic_residual(t, shape_energy, Omega=None, locked_inertia=None):
    """int E_vib dt (Simpson) along samples: shape_energy (N,), Omega (N, P), I^S (N, P, P).
    Without Omega/I^S returns int E^S_kin dt.  Scales as 1/T for a path slowed by T."""
    from scipy.integrate import simpson

    t = np.asarray(t, dtype=float)
    e = np.asarray(shape_energy, dtype=float).copy()
    if Omega is not None:
        Om = np.asarray(Omega, dtype=float)
        I = np.asarray(locked_inertia, dtype=float)
        e = e - 0.5 * np.einsum("ka,kab,kb->k", Om, I, Om)
    return float(simpson(e, x=t))
