r"""gauge_ros.gauge -- the gauge core: Wilczek, "Gauge Symmetry in Shape Dynamics" as a library.

Pure numpy/scipy, any dimension D >= 2 where the paper is (3D vector forms where it is not).
No ROS, no Pinocchio.

Paper equation numbers
----------------------
"eq. (N)" is the N-th numbered display of ../shared/paper/gauge-symmetry-in-shape-dynamics.tex
in order (equation: one number; eqnarray: one per line without \nonumber); the LaTeX label
is added where the paper has one.  The ones used here:
(1, shape_to_space) x = R s;  (2, torque_equation);  (3) L_ab = sum m (x_a xdot_b - x_b xdot_a);
(4, shape_angular_momentum) R^-1 L R^-T = M^S + L^S;  (5) omega := R^-1 dR/dt (see sign note);
(6, momentum_velocity) M^S = I^S omega;  (7) I^S_{ab;ce};  (8) Itilde^S = sum m s s^T;
(9), (10) M^S_A = I^S_{A;B} omega_B;  (11, positivity);  (12), (13) s -> U^-1 s, R -> R U;
(14) omega -> U^-1 omega U - U^-1 dU/dt (the law for omega; Omega's law follows from it and is
not numbered);  (15) Omega = (I^S)^-1 L^S;  (20), (21) L = R I^S (omega+Omega);
(22, dynamical_equation) dL/dt = R (D/Dt) I^S (omega + Omega);
(23) R^-1 dL/dt = D/Dt I^S(omega+Omega);  (27) I^S_ab = sum m (|s|^2 d_ab - s_a s_b);
(28), (29) 3D vectors;  (31) R^-1 L = I^S (omega + Omega);
(32, 3D_dynamical);  (33) D/Dt = d/dt + omega x;  (35, cat_equation) omega = -Omega;
(36) conservation law (M^S + L^S).(M^S + L^S) = const;  (37) kinetic energy;
(38) covariant rigid-body energy;  (39) E^S_kin;  (40) int dt sdot ~ int ds: a term linear in
sdot survives the adiabatic limit (the adiabatic residual);  (41) int dt sdot^2 ~ 1/T: the
discrepant second-order terms drop out;
(44) L^S = sum m s x sdot;  (52, R_omega) R^-1 dR/dt = -eps omega;  (64, memorable).

Frames and conventions (the only place they are stated)
-------------------------------------------------------
* Inertial frame: the world.  Reference frame: the frame of the reference shape (a robot link,
  a body of the assembly, principal axes or Eckart frame; see :mod:`.gauge`).
* ``x^j = R s^j + c`` (eq. (1)): ``s^j`` = body/mass j's CoM in reference-frame coordinates,
  **relative to the total CoM** c; ``R`` (D x D, det +1) maps reference-frame coordinates to
  inertial ones.
* Body angular velocity ``omega`` (reference-frame axes): ``dR/dt = R hat(omega)`` with the
  standard 3D hat ``[w]x = [[0,-w3,w2],[w3,0,-w1],[-w2,w1,0]]`` (``[w]x v = w x v``), which is
  the appendix's eq. (52, R_omega) ``(R^-1 dR/dt)_ds = -eps_lds omega_l``.  In any D the
  generator map is ``lie.hat(v) = -lie.pair_to_matrix(v)`` (see :mod:`.lie` for pair labels).
  *Sign note:* eq. (5) writes ``omega := R^-1 dR/dt`` for the *matrix*; with the pair labels
  of eq. (28) (``omega_a = 1/2 eps_abc omega_bc``) and the positive I^S of eq. (11), the
  matrix for which ``M^S = I^S omega`` (eq. (6), right) and eq. (14) hold is
  ``pair_to_matrix(omega) = -R^-1 dR/dt``; eq. (6)'s middle expression holds with the other
  sign.  We follow the physics: ``L_ab`` of eq. (3) is fixed, and
  ``R^T L R = pair_to_matrix(I^S (omega + Omega))`` with ``R^-1 dR/dt = hat(omega)``.
* Pair form: antisymmetric ``X_ab`` <-> pair vector ``X_A`` (A = (a, b) in ``lie.pairs(D)``);
  3D uses the Hodge order so pair vectors are ordinary 3-vectors.  The pair-form inertia is
  ``I^S_{A;B} = 2 I^S_{ab;ce}`` (eq. (7) sums both index orders), which in 3D equals eq. (27).
* ``L`` (inertial) ``= R I^S (omega + Omega)`` (eqs. (21), (31)), ``Omega = (I^S)^-1 L^S``
  (eq. (15)), so ``omega = (I^S)^-1 R^T L - Omega`` and, at L = 0, ``omega = -Omega`` (eq. (35)).
* Connection ``A(q)`` (P x n, P = 3 in 3D): ``Omega = A(q) qdot``.
* Curvature, body convention: ``F_ab = d_a A_b - d_b A_a - [A_a, A_b]`` (3D: ``- A_a x A_b``).
  A small counter-clockwise loop of area ``a`` in the (q_a, q_b) plane gives
  ``R_end = R_start exp(hat(-a F_ab))`` (test-cases C4).  (Spatial convention
  ``dR/dt = [w_s]x R`` flips the sign of the commutator term; not used here.)
* Gauge transformation (eqs. (12)-(14)): ``s -> U^-1 s``, ``R -> R U``; then
  ``omega -> U^-1 omega + vee(U^-1 dU/dt)`` (3D vector form of eq. (14) with our omega),
  ``Omega -> U^-1 Omega - vee(U^-1 dU/dt)`` (the inhomogeneous term), ``omega + Omega ->
  U^-1 (omega + Omega)``, ``I^S -> U^-1 I^S U``, L unchanged, and the holonomy of a closed
  loop ``H = R_start^-1 R_end -> U^-1 H U``.
* Attitude integration: :mod:`.attitude` is the 3-D fast path (quaternions, closed-form
  dexp^-1, streaming :class:`AttitudeIntegrator`); :mod:`.attitude_nd` integrates
  ``R^-1 dR/dt = hat(omega)`` on SO(D) in any D, L != 0 included (RKMK4 with
  :func:`lie.expm` and :func:`lie.dexp_inv`).
* Quaternions: numpy ``(w, x, y, z)``.  Time: float seconds.
* User-fixable errors: ``gauge_ros.errors.DegenerateInertiaError`` (singular I^S),
  ``BadInputError`` (NaN, shapes, stamps going backwards).
"""

from . import assembly, attitude, attitude_nd, curvature, dynamics, gauge, lie, monitor, so3
from .assembly import (
    RigidBodies,
    gauge_potential,
    locked_inertia,
    locked_inertia_tilde,
    shape_momentum,
)
from .attitude import AttitudeIntegrator, holonomy, integrate_attitude, integrate_shape_path
from .attitude_nd import integrate_attitude_nd, integrate_point_masses

__all__ = [
    "so3",
    "lie",
    "assembly",
    "attitude",
    "attitude_nd",
    "gauge",
    "curvature",
    "dynamics",
    "monitor",
    "RigidBodies",
    "AttitudeIntegrator",
    "integrate_attitude",
    "integrate_shape_path",
    "integrate_attitude_nd",
    "integrate_point_masses",
    "holonomy",
    "locked_inertia",
    "locked_inertia_tilde",
    "shape_momentum",
    "gauge_potential",
]
