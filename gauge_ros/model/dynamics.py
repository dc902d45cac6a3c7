"""Free-floating inverse dynamics: the joint torques a shape trajectory needs, base free.

With no external wrench (zero gravity, no contacts) the equations of motion of the free-floating
robot are ``M(q) [a_b; qdd] + h(q, v) = [0; tau]`` (paper Sec. 2: the base is unactuated, only
the joints are driven).  The first six rows fix the base acceleration,
``a_b = -M_bb^-1 (h_b + M_bj qdd)``, and the joint rows give ``tau = M_jb a_b + M_jj qdd + h_j``.
The base twist comes from the momentum (paper eq. ``R^-1 L = I^S (omega + Omega)`` in its
spatial form): the first six rows of ``M v`` are the spatial momentum about the base origin in
base axes, ``[0; R^T L]`` with zero linear momentum, so ``v_b = M_bb^-1 ([0; R^T L] - M_bj qd)``.
With zero gravity ``M`` and ``h`` do not depend on the base pose (Pinocchio's free-flyer twist is
in the base frame), so the base is put at the identity.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError

__all__ = ['FreeFloatingDynamics', 'PinocchioRobot', 'actuator_limits']


class PinocchioRobot(Protocol):
    """What the dynamics reads of a robot (a :class:`~gauge_ros.model.FreeFloatingModel`,
    which builds on this module: the dependency goes one way)."""

    #: Pinocchio model with a free-flyer root joint
    pin_model: Any
    #: number of shape coordinates (movable joints)
    n: int

    def pin_configuration(self, q: ArrayLike) -> FloatArray:
        """Pinocchio configuration (nq,) for the shape q (n,), base at the identity."""
        ...


class FreeFloatingDynamics:
    """Inverse dynamics of a :class:`~gauge_ros.model.FreeFloatingModel` with the base free and
    zero gravity (its own Pinocchio model copy and data: the model's are left alone)."""

    def __init__(self, model: PinocchioRobot) -> None:
        import pinocchio as pin  # noqa: PLC0415 - pinocchio: ~0.5 s import, paid when a model is built

        self._pin = pin
        self._model = model
        pm = pin.Model(model.pin_model)
        pm.gravity.linear = np.zeros(3)
        self._pm = pm
        self._data = pm.createData()
        self.n = model.n

    def _configuration(self, q: FloatArray) -> FloatArray:
        return self._model.pin_configuration(q)

    def joint_torques(
        self,
        Q: ArrayLike,
        V: ArrayLike,
        A: ArrayLike,
        body_angular_momentum: ArrayLike | None = None,
    ) -> FloatArray:
        """(N, n) joint torques for the joint motion at N samples, base free, zero gravity.

        The linear momentum is zero (the CoM at rest); the angular momentum is given in base axes.

        Args:
            Q: joint positions (N, n).
            V: joint velocities (N, n).
            A: joint accelerations (N, n).
            body_angular_momentum: ``R^T L`` at each sample (N, 3), base axes; default zero.

        Returns:
            tau (N, n).

        Raises:
            BadInputError: shapes other than (N, n).
        """
        Qa = np.atleast_2d(np.asarray(Q, dtype=float))
        Va = np.atleast_2d(np.asarray(V, dtype=float))
        Aa = np.atleast_2d(np.asarray(A, dtype=float))
        n = self.n
        if Qa.shape[1] != n or Va.shape != Qa.shape or Aa.shape != Qa.shape:
            raise BadInputError(
                f'inverse dynamics: expected (N, {n}) positions, velocities and accelerations'
            )
        Lb = (
            np.zeros((Qa.shape[0], 3))
            if body_angular_momentum is None
            else np.asarray(body_angular_momentum, dtype=float).reshape(Qa.shape[0], 3)
        )
        pin, pm, data = self._pin, self._pm, self._data
        N, nv = Qa.shape[0], 6 + n
        # Pinocchio per sample (crba, then nonLinearEffects at the base twist), the small
        # solves and products in numpy batches (the same operations per sample)
        QP = [self._configuration(q) for q in Qa]
        M = np.empty((N, nv, nv))
        for k in range(N):
            M[k] = pin.crba(pm, data, QP[k])
        iu = np.triu_indices(nv, 1)
        M[:, iu[1], iu[0]] = M[:, iu[0], iu[1]]  # crba fills the upper triangle
        Mbb, Mbj = M[:, :6, :6], M[:, :6, 6:]
        hb = np.zeros((N, 6))
        hb[:, 3:] = Lb
        v = np.empty((N, nv))
        v[:, 6:] = Va
        v[:, :6] = _solve(Mbb, hb - _mv(Mbj, Va))
        h = np.empty((N, nv))
        for k in range(N):
            h[k] = pin.nonLinearEffects(pm, data, QP[k], v[k])
        a_b = -_solve(Mbb, h[:, :6] + _mv(Mbj, Aa))
        out: FloatArray = _mv(M[:, 6:, :6], a_b) + _mv(M[:, 6:, 6:], Aa) + h[:, 6:]
        return out


def _mv(M: FloatArray, x: FloatArray) -> FloatArray:
    """Row-wise matrix-vector products: (N, a, b) @ (N, b) -> (N, a)."""
    out: FloatArray = (M @ x[:, :, None])[..., 0]
    return out


def _solve(M: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise solves: M (N, a, a) x = b (N, a)."""
    out: FloatArray = np.asarray(np.linalg.solve(M, b[:, :, None]), dtype=float)[..., 0]
    return out


def actuator_limits(model: PinocchioRobot) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(effort limit, viscous damping, Coulomb friction) per joint from the URDF (Pinocchio
    reads ``<limit effort>`` and ``<dynamics damping friction>``); an effort <= 0 or missing
    counts as unlimited (inf)."""
    pm = model.pin_model
    iv = 6 + np.arange(model.n)
    eff = np.asarray(pm.effortLimit, dtype=float)[iv]
    eff = np.where((eff > 0) & (eff < 1e300), eff, np.inf)
    damp = np.asarray(pm.damping, dtype=float)[iv].copy()
    fric = np.asarray(pm.friction, dtype=float)[iv].copy()
    return eff, damp, fric
