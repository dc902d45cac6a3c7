"""The gauge potential and the locked inertia over a series of shapes: one centroidal
evaluation per sample (paper eq. (15), Omega = (I^S)^-1 L^S = A(q) qdot)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from gauge_ros._typing import BoolArray, FloatArray
from gauge_ros.errors import DegenerateInertiaError

if TYPE_CHECKING:
    from gauge_ros.model import FreeFloatingModel

GaugeSeries = tuple[FloatArray, FloatArray, BoolArray]
"""(Omega (N, 3), I^S (N, 3, 3), ok (N,)): ``ok`` is False where I^S is singular."""


def pinocchio_series(
    model: FreeFloatingModel,
    q: FloatArray,
    qdot: FloatArray,
    on_sample: Callable[[int], None] | None = None,
    momentum_matrix: FloatArray | None = None,
) -> GaugeSeries | None:
    """The batch fast path when the reference frame is the root link and q maps onto
    Pinocchio's q[7:] (no continuous joint): one ``pinocchio.ccrba`` per sample with the base
    held at the identity, I^S = Ig's rotational inertia about the CoM and L^S = hg's angular
    part, then Omega = (I^S)^-1 L^S solved for all samples at once -- what
    :meth:`FreeFloatingModel.gauge_terms` does, without its per-call Python.  Checked against
    ``gauge_terms`` at the first, middle and last sample; None when it does not apply.
    ``on_sample(k)`` is called after samples k = 0, N/50, 2N/50, ... (after each block)."""
    import pinocchio as pin  # noqa: PLC0415 - pinocchio in a leaf path

    pm = model.pin_model
    N, n = q.shape
    if N == 0 or model.reference_frame != model.root_link or pm.nv != 6 + n or pm.nq != 7 + n:
        return None
    qp = np.array(model.pin_configuration(q[0]), dtype=float)
    if not np.array_equal(qp[7:], q[0]):
        return None
    # one tight loop: configurations and velocities laid out beforehand, the results written
    # into preallocated rows through views that stay bound to ``data`` (hg.angular is a view;
    # Ig a live reference); the progress call between blocks of N/50 samples
    Q = np.empty((N, pm.nq))
    Q[:, :7] = qp[:7]
    Q[:, 7:] = q
    V = np.zeros((N, pm.nv))
    V[:, 6:] = qdot
    data = pm.createData()
    Is = np.empty((N, 3, 3))
    Ls = np.empty((N, 3))
    ccrba, Ig, h_angular = pin.ccrba, data.Ig, data.hg.angular
    step = max(1, N // 50)
    if momentum_matrix is None:
        for a in range(0, N, step):
            b = a + step
            for qk, vk, Ik, Lk in zip(Q[a:b], V[a:b], Is[a:b], Ls[a:b]):
                ccrba(pm, data, qk, vk)
                Ik[...] = Ig.inertia
                Lk[...] = h_angular
            if on_sample is not None:
                on_sample(a)
    else:  # also the shape momentum matrix M (3, n), L^S = M qdot: Ag's angular joint block
        # (pinocchio's centroidal map at the base's identity pose, joint columns)
        Ag = data.Ag
        for a in range(0, N, step):
            b = a + step
            for qk, vk, Ik, Lk, Mk in zip(Q[a:b], V[a:b], Is[a:b], Ls[a:b], momentum_matrix[a:b]):
                ccrba(pm, data, qk, vk)
                Ik[...] = Ig.inertia
                Lk[...] = h_angular
                Mk[...] = Ag[3:6, 6:]
            if on_sample is not None:
                on_sample(a)
    tr = np.trace(Is, axis1=1, axis2=2)
    ok = np.linalg.det(Is) > 1e-12 * tr**3
    if ok.all():
        Om = np.asarray(np.linalg.solve(Is, Ls[..., None])[..., 0], float)
    else:
        Om = np.zeros((N, 3))
        Om[ok] = np.linalg.solve(Is[ok], Ls[ok][..., None])[..., 0]
    for k in sorted({0, N // 2, N - 1}):
        if not ok[k]:
            continue
        g = model.gauge_terms(q[k], qdot[k])
        scale = max(1.0, float(np.abs(g.Omega).max()))
        if np.abs(g.Omega - Om[k]).max() > 1e-9 * scale or np.abs(
            g.locked_inertia - Is[k]
        ).max() > 1e-9 * float(np.abs(Is[k]).max()):
            return None
    return Om, Is, ok


def gauge_series(
    model: FreeFloatingModel,
    q: FloatArray,
    qdot: FloatArray,
    on_sample: Callable[[int], None] | None = None,
) -> GaugeSeries:
    """Omega (N,3), I^S (N,3,3) and a keep-mask, one centroidal evaluation per sample
    (:func:`pinocchio_series` where it applies, else :meth:`FreeFloatingModel.gauge_terms`).
    ``on_sample(k)``: called after some samples k (for a progress display)."""
    fast = pinocchio_series(model, q, qdot, on_sample)
    if fast is not None:
        return fast
    Om, I, ok, _A = _terms_series(model, q, qdot, on_sample, connection=False)
    return Om, I, ok


def _terms_series(
    model: FreeFloatingModel,
    q: FloatArray,
    qdot: FloatArray,
    on_sample: Callable[[int], None] | None,
    connection: bool,
) -> ConnectionSeries:
    """The general path: :meth:`FreeFloatingModel.gauge_terms` sample by sample (any reference
    frame, continuous joints); with ``connection`` also A(q) (else A has no columns).  Singular
    rows hold zeros."""
    N, n = q.shape
    Om = np.zeros((N, 3))
    I = np.zeros((N, 3, 3))
    A = np.zeros((N, 3, n if connection else 0))
    ok = np.ones(N, dtype=bool)
    terms = model.gauge_terms
    step = max(1, N // 100)
    for k in range(N):
        try:
            g = terms(q[k], qdot[k])
        except DegenerateInertiaError:
            ok[k] = False
            continue
        Om[k] = g.Omega
        I[k] = g.locked_inertia
        if connection:
            A[k] = g.connection
        if on_sample is not None and k % step == 0:
            on_sample(k)
    return Om, I, ok, A


ConnectionSeries = tuple[FloatArray, FloatArray, BoolArray, FloatArray]
"""(Omega (N, 3), I^S (N, 3, 3), ok (N,), the connection A (N, 3, n), Omega = A qdot)."""


def connection_series(
    model: FreeFloatingModel,
    q: FloatArray,
    qdot: FloatArray,
    on_sample: Callable[[int], None] | None = None,
) -> ConnectionSeries:
    """:func:`gauge_series` and the connection ``A(q)`` (paper eq. (15): Omega = A qdot, A =
    (I^S)^-1 M with ``L^S = M qdot``) at every sample, from the same centroidal evaluation.
    Rows where I^S is singular (``ok`` False) hold zeros."""
    N, n = q.shape
    M = np.empty((N, 3, n))
    fast = pinocchio_series(model, q, qdot, on_sample, M)
    if fast is not None:
        Om, I, ok = fast
        A = np.zeros((N, 3, n))
        if ok.all():
            A[...] = np.linalg.solve(I, M)
        else:
            A[ok] = np.linalg.solve(I[ok], M[ok])
        return Om, I, ok, A
    return _terms_series(model, q, qdot, on_sample, connection=True)
