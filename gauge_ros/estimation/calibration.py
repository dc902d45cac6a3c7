"""Inertial calibration from momentum conservation: an unknown payload, or every link's params.

Without external torque the inertial angular momentum about the CoM is constant (paper eq. (22)
dL/dt = 0), and in the reference frame it is ``R^-1 L = I^S (omega + Omega)`` (eq. (31)): the
locked-inertia term plus the shape momentum ``L^S`` (eq. (44)).  With the attitude ``R`` from
the IMU's body rates and the joint data, this holds at every sample for the *true* inertial
parameters, so the momentum residual ``R_k k_G,k - L`` measures how wrong the URDF is.

Linear form.  Each body's spatial momentum at its own frame origin is linear in its ten
dynamic parameters ``pi = (m, m c, I_O)`` (Pinocchio's ``Inertia.toDynamicParameters`` order,
``I_O = (Ixx, Ixy, Iyy, Ixz, Iyz, Izz)`` about the frame origin): ``h = Y(v) pi`` with
``p = m v + w x (m c)``, ``k_O = (m c) x v + I_O w`` (:func:`momentum_regressor`).  Summed in
the root frame (free flyer at the identity, base linear velocity 0, base angular velocity the
measured ``omega``) this gives the momentum ``(P, k_0)`` about the root origin; about the total
CoM ``c``, ``k_G = k_0 - c x P`` (a uniform translation of all velocities, i.e. the unknown base
linear velocity, drops out of ``k_G``).  ``c = (S_nom + m_p x_p) / (M_nom + m_p)`` depends on
the payload, so the least-squares problem in ``(pi, L)`` is solved with ``c`` from the previous
solution until it settles (a few rounds; the first uses the nominal CoM).

The parameter covariance is ``s^2 (A^T A)^-1`` with ``s^2`` the residual variance (this assumes
white residuals; the gyro-integrated attitude drifts, so read it as a lower bound).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gauge_ros import urdf
from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError, ModelError
from gauge_ros.gauge import so3

if TYPE_CHECKING:
    from gauge_ros.model import FreeFloatingModel


__all__ = [
    'CalibrationData',
    'PayloadFit',
    'LinkFit',
    'NotExcitedError',
    'momentum_regressor',
    'gyro_attitude',
    'momentum_residual',
    'identify_payload',
    'identify_links',
    'urdf_with_payload',
    'urdf_with_link_corrections',
]


class NotExcitedError(BadInputError):
    """The motion does not determine the parameters asked for."""


@dataclass
class CalibrationData:
    """One run: stamps ``t`` (N,) s, joint ``q``/``qdot`` (N, n) in the model's order, the gyro
    ``gyro`` (N, 3) in IMU axes at the same stamps, ``imu_rotation`` (IMU -> reference frame,
    see :func:`gauge_ros.estimation.fusion.imu_rotation`) and a known ``gyro_bias`` (IMU axes,
    e.g. :attr:`GyroFusion.bias`)."""

    t: FloatArray
    q: FloatArray
    qdot: FloatArray
    gyro: FloatArray
    imu_rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    gyro_bias: FloatArray = field(default_factory=lambda: np.zeros(3))

    def check(self, n: int) -> None:
        """Raise unless the run has at least 20 samples of ``n`` joints, finite, with increasing
        stamps.

        Raises:
            NotExcitedError: fewer than 20 samples.
            BadInputError: a wrong shape, NaN/inf, or stamps that do not increase."""
        N = np.asarray(self.t).size
        if N < 20:
            raise NotExcitedError(f'only {N} samples: need at least 20 for a calibration')
        for name, a, shape in (
            ('q', self.q, (N, n)),
            ('qdot', self.qdot, (N, n)),
            ('gyro', self.gyro, (N, 3)),
        ):
            if np.shape(a) != shape:
                raise BadInputError(f'{name} must have shape {shape}, got {np.shape(a)}')
            if not np.isfinite(a).all():
                raise BadInputError(f'{name} contains NaN/inf')
        if np.any(np.diff(self.t) <= 0):
            raise BadInputError('stamps must increase strictly')

    def body_rate(self) -> FloatArray:
        """Body rate omega (N, 3) in the reference frame: ``R_ri (z - b)``."""
        return np.asarray((self.gyro - self.gyro_bias) @ np.asarray(self.imu_rotation).T)


def gyro_attitude(t: FloatArray, omega: FloatArray) -> FloatArray:
    """R (N, 3, 3) from R_0 = I by integrating ``dR/dt = R [omega]x`` with the trapezoidal
    body rate per step (second order; L is expressed in this frame, so R_0 does not matter)."""
    N = t.size
    R = np.empty((N, 3, 3))
    R[0] = np.eye(3)
    steps = so3.exp(0.5 * np.diff(t)[:, None] * (omega[1:] + omega[:-1]))
    for k in range(N - 1):
        R[k + 1] = R[k] @ steps[k]
        if k % 64 == 63:
            R[k + 1] = so3.project_to_so3(R[k + 1])
    return R


def momentum_regressor(v: ArrayLike, w: ArrayLike) -> FloatArray:
    """Y (6, 10): spatial momentum ``[p; k_O] = Y(v, w) pi`` of a body whose frame origin moves
    with ``v`` and turns with ``w`` (both in its own axes), ``pi = (m, mcx, mcy, mcz, Ixx, Ixy,
    Iyy, Ixz, Iyz, Izz)`` (Pinocchio's dynamic parameters, I about the frame origin):
    ``p = m v + w x (m c)``, ``k_O = (m c) x v + I_O w``."""
    vx, vy, vz = np.asarray(v, dtype=float)
    wx, wy, wz = np.asarray(w, dtype=float)
    Y = np.zeros((6, 10))
    Y[0:3, 0] = (vx, vy, vz)
    Y[0:3, 1:4] = so3.hat((wx, wy, wz))
    Y[3:6, 1:4] = so3.hat((-vx, -vy, -vz))
    Y[3, 4], Y[3, 5], Y[3, 7] = wx, wy, wz
    Y[4, 5], Y[4, 6], Y[4, 8] = wx, wy, wz
    Y[5, 7], Y[5, 8], Y[5, 9] = wx, wy, wz
    return Y


@dataclass
class _Series:
    """Per sample, root frame: the nominal P, k_0, first moment S = sum m x, and for each
    parameter group (a Pinocchio joint) the regressors of P, k_0 and S."""

    R: FloatArray  # (N, 3, 3) attitude from the gyro
    P: FloatArray  # (N, 3)
    k0: FloatArray  # (N, 3)
    S: FloatArray  # (N, 3)
    YP: FloatArray  # (N, G, 3, 10)
    Yk: FloatArray  # (N, G, 3, 10)
    YS: FloatArray  # (N, G, 3, 10)
    mass: float
    J: FloatArray  # (N, 3, 3) d(attitude error)/d(body-rate error), accumulated
    Inom: FloatArray  # (N, 3, 3) nominal I^S (about the nominal CoM)
    Rri: FloatArray  # (N, 3, 3) IMU -> reference frame


def _series(model: FreeFloatingModel, data: CalibrationData, joints: list[int]) -> _Series:
    import pinocchio as pin  # noqa: PLC0415 - pinocchio: ~0.5 s import, paid when a model is built

    pm = model.pin_model
    pd = pm.createData()
    data.check(model.n)
    t = np.asarray(data.t, dtype=float)
    omega = data.body_rate()
    R = gyro_attitude(t, omega)
    N, G = t.size, len(joints)
    P = np.zeros((N, 3))
    k0 = np.zeros((N, 3))
    S = np.zeros((N, 3))
    YP = np.zeros((N, G, 3, 10))
    Yk = np.zeros((N, G, 3, 10))
    YS = np.zeros((N, G, 3, 10))
    v = np.zeros(pm.nv)
    for i in range(N):
        qp = model.pin_configuration(data.q[i])
        v[:] = 0.0
        v[3:6] = omega[i]
        v[6:] = data.qdot[i]
        pin.forwardKinematics(pm, pd, qp, v)
        for j in range(1, pm.njoints):
            M = pd.oMi[j]
            Rj, pj = np.asarray(M.rotation), np.asarray(M.translation)
            Yj = pm.inertias[j]
            if Yj.mass > 0:
                f = M.act(Yj * pd.v[j])
                P[i] += np.asarray(f.linear)
                k0[i] += np.asarray(f.angular)
                S[i] += Yj.mass * (Rj @ np.asarray(Yj.lever) + pj)
        for g, j in enumerate(joints):
            M = pd.oMi[j]
            Rj, pj = np.asarray(M.rotation), np.asarray(M.translation)
            vj = pd.v[j]
            Y = momentum_regressor(np.asarray(vj.linear), np.asarray(vj.angular))
            Pl = Rj @ Y[0:3]
            YP[i, g] = Pl
            Yk[i, g] = Rj @ Y[3:6] + so3.hat(pj) @ Pl
            YS[i, g, :, 0] = pj
            YS[i, g, :, 1:4] = Rj
    # R_k exp(dtheta_k) for a body-rate error dw: dtheta_{k+1} = E_k^T dtheta_k + h dw
    J = np.zeros((N, 3, 3))
    steps = so3.exp(0.5 * np.diff(t)[:, None] * (omega[1:] + omega[:-1]))
    for k in range(N - 1):
        J[k + 1] = steps[k].T @ J[k] + (t[k + 1] - t[k]) * np.eye(3)
    Inom = np.array([model.gauge_terms(qk, np.zeros(model.n)).locked_inertia for qk in data.q])
    Rri = np.broadcast_to(np.asarray(data.imu_rotation, dtype=float), (N, 3, 3)).copy()
    return _Series(R, P, k0, S, YP, Yk, YS, float(model.total_mass), J, Inom, Rri)


def _solve(
    s: _Series,
    cols: list[tuple[int, int]],
    run: NDArray[np.intp] | None = None,
    prior: FloatArray | None = None,
    equality: tuple[FloatArray, float] | None = None,
    extra: FloatArray | None = None,
    rounds: int = 12,
    prior_rows: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Least squares for x = (selected params, extra, L per run): R_k (k_0 - c x P) = L_run(k)
    at every sample, c re-evaluated from the current x.  ``cols``: (group, param index) pairs;
    ``run`` (N,) the run of each sample (default all 0); ``prior`` (p,) Tikhonov sigmas pulling the
    params to 0; ``equality`` (row (p,), value): one linear constraint on the params, held by
    a heavily weighted row (the total mass: momentum alone fixes the parameters only up to a
    common scale); ``extra`` (N, 3, E): more columns, after the params and before the L's (the
    gyro-bias corrections); ``prior_rows`` (G (k, p), g (k,)): more prior residuals ``G th - g``
    (a linearised nonlinear prior).  Returns (x, cov, residuals (N, 3))."""
    N = s.R.shape[0]
    p = len(cols)
    run_ = np.zeros(N, dtype=np.intp) if run is None else run
    nr = int(run_.max()) + 1
    gi = np.array([c[0] for c in cols], dtype=int)
    pi_ = np.array([c[1] for c in cols], dtype=int)
    if p:
        YP = s.YP[:, gi, :, pi_].transpose(1, 2, 0)
        Yk = s.Yk[:, gi, :, pi_].transpose(1, 2, 0)
        YS = s.YS[:, gi, :, pi_].transpose(1, 2, 0)
    else:
        YP = Yk = YS = np.zeros((N, 3, 0))
    mass_cols = pi_ == 0
    E = 0 if extra is None else extra.shape[2]
    nx = p + E + 3 * nr
    x = np.zeros(nx)
    A = np.zeros((N, 3, nx))
    if extra is not None:
        A[:, :, p : p + E] = extra
    for r in range(nr):
        A[run_ == r, :, p + E + 3 * r : p + E + 3 * r + 3] = -np.eye(3)
    b = np.zeros((N, 3))
    scale = np.ones(nx)
    for _ in range(rounds):
        th = x[:p]
        M = s.mass + float(th[mass_cols].sum())
        c = (s.S + YS @ th) / M
        C = so3.hat(c)
        A[:, :, :p] = np.einsum('nij,njk->nik', s.R, Yk - C @ YP)
        b = -np.einsum('nij,nj->ni', s.R, s.k0 - np.cross(c, s.P))
        if p:  # Gauss-Newton: the CoM's own dependence on the params, dc/dth
            dc = (YS - c[:, :, None] * mass_cols[None, None, :]) / M
            Jc = np.einsum('nij,njk->nik', s.R, so3.hat(s.P + YP @ th) @ dc)
            A[:, :, :p] += Jc
            b = b + Jc @ th
        A2, b2 = A.reshape(3 * N, nx), b.reshape(3 * N)
        scale = np.linalg.norm(A2, axis=0)
        scale[scale == 0] = 1.0
        As = A2 / scale
        if prior is not None:
            Pr = np.zeros((p, nx))
            Pr[np.arange(p), np.arange(p)] = 1.0 / prior
            As = np.vstack([As, Pr / scale])
            b2 = np.concatenate([b2, np.zeros(p)])
        if prior_rows is not None:
            Gr = np.zeros((prior_rows[0].shape[0], nx))
            Gr[:, :p] = prior_rows[0]
            As = np.vstack([As, Gr / scale])
            b2 = np.concatenate([b2, prior_rows[1]])
        if equality is not None:
            row = np.zeros(nx)
            row[:p] = equality[0]
            W = 1e6 / max(float(np.linalg.norm(row / scale)), 1e-300)
            As = np.vstack([As, W * row / scale])
            b2 = np.concatenate([b2, [W * equality[1]]])
        xs = _least_squares(As, b2, normal=equality is None)
        x_new = xs / scale
        if p:  # damped: a step that takes the total mass to <= 5 % of the nominal is halved
            for _halve in range(60):
                if s.mass + float(x_new[:p][mass_cols].sum()) > 0.05 * s.mass:
                    break
                x_new = 0.5 * (x + x_new)
        step = float(np.abs((x_new - x) * scale).max())
        done = step <= 1e-10 * max(float(np.abs(xs).max()), 1e-300)
        x = x_new
        if done:
            break
    A2 = A.reshape(3 * N, nx)
    res = (A2 @ x - b.reshape(3 * N)).reshape(N, 3)
    s2 = float((res**2).sum() / max(3 * N - nx, 1))
    As = A2 / scale
    H = As.T @ As
    if prior is not None:
        H[np.arange(p), np.arange(p)] += (1.0 / prior / scale[:p]) ** 2
    if prior_rows is not None:
        Gs = prior_rows[0] / scale[:p]
        H[:p, :p] += Gs.T @ Gs
    Hinv = np.linalg.pinv(H)
    if equality is not None:  # covariance on the constraint surface
        g = np.zeros(nx)
        g[:p] = equality[0]
        g = g / scale
        Hg = Hinv @ g
        Hinv = Hinv - np.outer(Hg, Hg) / float(g @ Hg)
    cov = s2 * _correlation_inflation(res) * Hinv / np.outer(scale, scale)
    return x, cov, res


def _correlation_inflation(res: FloatArray, max_lag: int = 2000) -> float:
    """The factor by which correlated residuals widen a least-squares covariance that assumed
    white ones: ``1 + 2 sum_k rho_k`` (the residuals' autocorrelation, summed up to its first
    drop below 0.05), at least 1.  The gyro-integrated attitude and the fitted velocities make
    neighbouring residuals alike, so ``s^2 (A^T A)^-1`` alone claims several times too little."""
    r = res - res.mean(axis=0)
    var = float((r**2).sum())
    if not var > 0:
        return 1.0
    total = 1.0
    for k in range(1, min(max_lag, r.shape[0] - 1)):
        rho = float((r[k:] * r[:-k]).sum()) / var
        if rho < 0.05:
            break
        total += 2.0 * rho
    return total


def _least_squares(A: FloatArray, b: FloatArray, normal: bool) -> FloatArray:
    """Minimise |A x - b| for column-scaled A: normal equations (fast; fine for unit columns) unless
    they are singular or ``normal`` is False (a heavily weighted constraint row), then SVD."""
    if normal:
        H = A.T @ A
        try:
            x = np.linalg.solve(H, A.T @ b)
            if np.isfinite(x).all() and np.linalg.cond(H) < 1e12:
                return np.asarray(x, dtype=float)
        except np.linalg.LinAlgError:
            pass
    return np.asarray(np.linalg.lstsq(A, b, rcond=None)[0], dtype=float)


def _rms(res: FloatArray) -> float:
    return float(np.sqrt((res**2).sum(axis=1).mean()))


def momentum_residual(model: FreeFloatingModel, data: CalibrationData) -> float:
    """RMS (N m s) of ``R_k k_G,k - L`` with the model as it is (L fitted)."""
    return _rms(_solve(_series(model, data, []), [])[2])


def _bias_columns(s: _Series, run: NDArray[np.intp], L: FloatArray) -> FloatArray:
    """(N, 3, 3 runs) d(residual)/d(gyro bias) of each run: a bias error db (IMU axes) changes
    the body rate by -R_ri db, so k_G by -I^S R_ri db and the attitude by
    R_k exp(-[J_k R_ri db]x); with k_G ~ R_k^T L:  R_k ([R_k^T L]x J_k - I^S) R_ri."""
    N = s.R.shape[0]
    nr = int(run.max()) + 1
    kG = np.einsum('nji,nj->ni', s.R, L[run])
    C = so3.hat(kG)
    B = np.einsum('nij,njk->nik', s.R, np.einsum('nij,njk->nik', C, s.J) - s.Inom)
    B = np.einsum('nij,njk->nik', B, s.Rri)
    out = np.zeros((N, 3, 3 * nr))
    for r in range(nr):
        sel = run == r
        out[sel, :, 3 * r : 3 * r + 3] = B[sel]
    return out


@dataclass
class _BiasFit:
    series: _Series
    run: NDArray[np.intp]
    extra: FloatArray | None
    bias: FloatArray  # (runs, 3)


def _fit_with_bias(
    model: FreeFloatingModel,
    runs: list[CalibrationData],
    joints: list[int],
    cols: list[tuple[int, int]],
    estimate_bias: bool,
    prior: FloatArray | None = None,
    equality: tuple[FloatArray, float] | None = None,
    rounds: int = 2,
) -> _BiasFit:
    """Series of all runs at the gyro bias that the fit of ``cols`` (plus one bias and one L
    per run) settles on: the attitude is re-integrated with each new bias (a few rounds)."""
    run = np.concatenate(
        [np.full(np.asarray(d.t).size, i, dtype=np.intp) for i, d in enumerate(runs)]
    )
    bias = np.array([np.asarray(d.gyro_bias, dtype=float).reshape(3) for d in runs])
    p = len(cols)
    big = _stack([_series(model, d, joints) for d in runs])
    if not estimate_bias:
        return _BiasFit(big, run, None, bias)
    x = _solve(big, cols, run, prior=prior, equality=equality)[0]
    L = x[p:].reshape(-1, 3)
    extra = _bias_columns(big, run, L)
    for _ in range(rounds):
        x = _solve(big, cols, run, prior=prior, equality=equality, extra=extra)[0]
        db = x[p : p + 3 * len(runs)].reshape(-1, 3)
        L = x[p + 3 * len(runs) :].reshape(-1, 3)
        bias = bias + db
        runs = [replace(d, gyro_bias=b) for d, b in zip(runs, bias)]
        big = _stack([_series(model, d, joints) for d in runs])
        extra = _bias_columns(big, run, L)
        if float(np.abs(db).max()) < 1e-5:
            break
    return _BiasFit(big, run, extra, bias)


# ------------------------------------------------------------------------------ payload
def _link_placement(model: FreeFloatingModel, link: str) -> tuple[int, FloatArray, FloatArray]:
    """(Pinocchio joint id, rotation, translation) of ``link``'s frame in its joint's frame."""
    import pinocchio as pin  # noqa: PLC0415 - pinocchio: ~0.5 s import, paid when a model is built

    pm = model.pin_model
    if not pm.existFrame(link, pin.FrameType.BODY):
        links = [f.name for f in pm.frames if f.type == pin.FrameType.BODY]
        raise ModelError(f'payload link {link!r} is not a link of the model ({", ".join(links)})')
    f = pm.frames[pm.getFrameId(link, pin.FrameType.BODY)]
    return int(f.parentJoint), np.asarray(f.placement.rotation), np.asarray(f.placement.translation)


def _to_link(theta: FloatArray, Rf: FloatArray, pf: FloatArray) -> FloatArray:
    """Dynamic params in the joint frame -> (m, c (3), I_C (6)) in the link frame (c the CoM,
    I_C about it, link axes, order Ixx Ixy Iyy Ixz Iyz Izz)."""
    m = theta[0]
    h = theta[1:4]
    Ixx, Ixy, Iyy, Ixz, Iyz, Izz = theta[4:10]
    IO = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    c = h / m if m != 0 else np.zeros(3)
    Ic = IO - m * (c @ c * np.eye(3) - np.outer(c, c))
    cl = Rf.T @ (c - pf)
    Il = Rf.T @ Ic @ Rf
    return np.array([m, *cl, Il[0, 0], Il[0, 1], Il[1, 1], Il[0, 2], Il[1, 2], Il[2, 2]])


@dataclass
class PayloadFit:
    """A rigid payload on ``link``: ``mass`` (kg), ``com`` (3,, m, link frame), ``inertia``
    (3x3 about the CoM, link axes), their 1-sigma (``mass_std``, ``com_std``, ``inertia_std``
    (6,) Ixx Ixy Iyy Ixz Iyz Izz), ``point_mass`` (the motion does not determine the inertia:
    it is the estimate under the prior of :data:`PAYLOAD_RADIUS`, close to a point mass),
    ``angular_momentum`` L (fit frame, one row per run), the momentum residual RMS (N m s)
    before (nominal, its own L and bias fitted) and after, and ``gyro_bias`` (runs, 3) with
    ``gyro_bias_std``."""

    link: str
    mass: float
    com: FloatArray
    inertia: FloatArray
    mass_std: float
    com_std: FloatArray
    inertia_std: FloatArray
    point_mass: bool
    angular_momentum: FloatArray
    residual_before: float
    residual_after: float
    samples: int
    gyro_bias: FloatArray  # (runs, 3) IMU axes, rad/s
    gyro_bias_std: FloatArray

    def lines(self) -> list[str]:
        """The fit as printable lines (mass, CoM, inertia with their 1-sigma, gyro bias,
        residuals)."""
        out = [
            f'payload on {self.link}: mass {self.mass:.4f} +- {self.mass_std:.4f} kg',
            'CoM (link frame) [m]: '
            + ', '.join(f'{c:.4f} +- {s:.4f}' for c, s in zip(self.com, self.com_std)),
        ]
        names = ('Ixx', 'Ixy', 'Iyy', 'Ixz', 'Iyz', 'Izz')
        I = self.inertia
        vals = (I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2])
        if self.point_mass:
            out.append(
                'inertia about the CoM [kg m^2]: not determined by the motion; with the prior '
                f'0 +- m ({PAYLOAD_RADIUS} m)^2: '
                + ', '.join(f'{n} {v:.2e}' for n, v in zip(names, vals))
            )
        else:
            out.append(
                'inertia about the CoM [kg m^2]: '
                + ', '.join(
                    f'{n} {v:.2e} +- {s:.1e}' for n, v, s in zip(names, vals, self.inertia_std)
                )
            )
        for k, (b, sb) in enumerate(zip(self.gyro_bias, self.gyro_bias_std)):
            if sb.any():
                out.append(
                    f'gyro bias (run {k + 1}, IMU axes) [rad/s]: '
                    + ', '.join(f'{v:.2e} +- {e:.1e}' for v, e in zip(b, sb))
                )
        out.append(
            f'momentum residual RMS: {self.residual_before:.3e} N m s (nominal) -> '
            f'{self.residual_after:.3e} N m s (calibrated), {self.samples} samples'
        )
        return out


def _excitation(data: CalibrationData) -> None:
    if float(np.abs(np.asarray(data.qdot)).max(initial=0.0)) < 1e-3:
        raise NotExcitedError('the joints do not move: the motion excites no inertial parameter')


def _point_mass(th4: FloatArray, cov4: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The 10 parameters and their covariance of a point mass from the first four (m, m c):
    I_O = m (|c|^2 1 - c c^T) in the joint frame, the inertia's covariance zero."""
    theta = np.concatenate([th4, np.zeros(6)])
    m, h = th4[0], th4[1:4]
    c = h / m if m != 0 else np.zeros(3)
    IO = m * (c @ c * np.eye(3) - np.outer(c, c))
    theta[4:10] = (IO[0, 0], IO[0, 1], IO[1, 1], IO[0, 2], IO[1, 2], IO[2, 2])
    cov = np.zeros((10, 10))
    cov[:4, :4] = cov4
    return theta, cov


def _check_payload_fit(
    link: str,
    mass: float,
    std: FloatArray,
    robot_mass: float,
    max_mass_rel_std: float,
    max_com_std: float,
) -> None:
    """Raise NotExcitedError (one line) unless the mass and CoM are determined and m > 0."""
    if not (std[0] <= max_mass_rel_std * max(abs(mass), 0.01 * robot_mass)) or not np.all(
        std[1:4] <= max_com_std
    ):
        raise NotExcitedError(
            f'the motion does not excite the payload on {link}: mass {mass:.3g} +- '
            f'{std[0]:.2g} kg, CoM std {np.array2string(std[1:4], precision=3)} m '
            '(move the joints between the root and that link more, and faster)'
        )
    if mass <= 0:
        raise NotExcitedError(
            f'the fitted payload mass on {link} is {mass:.3g} kg (not positive): '
            'no payload, or the motion does not excite it'
        )


def identify_payload(
    model: FreeFloatingModel,
    runs: list[CalibrationData],
    link: str,
    *,
    max_mass_rel_std: float = 0.1,
    max_com_std: float = 0.02,
    estimate_bias: bool = True,
) -> PayloadFit:
    """Identify a rigid payload fixed to ``link`` (missing from ``model``) from one or more runs.

    Momentum conservation (eqs. (22), (31)), each run with its own L.  The inertia falls back to
    a point mass when it is not determined (std above its own size).

    Args:
        model: the nominal robot (without the payload).
        runs: the recorded runs.
        link: the link the payload is fixed to.
        max_mass_rel_std: the largest mass std accepted, relative to max(mass, 1 % of the
            robot's).
        max_com_std: the largest CoM std accepted per axis, m.
        estimate_bias: fit one gyro bias per run too (starting from each run's ``gyro_bias``; the
            attitude is re-integrated with it), which momentum conservation determines when the
            base turns or the shape changes.

    Returns:
        The fit (mass, CoM and inertia in the link frame, their 1-sigma, biases, residuals).

    Raises:
        NotExcitedError: (one line) the joints do not move, or the mass or CoM stays
            undetermined, or the fitted mass is not positive.
        BadInputError: no run.
    """
    if not runs:
        raise BadInputError('no run to calibrate from')
    for d in runs:
        _excitation(d)
    jp, Rf, pf = _link_placement(model, link)
    full = [(0, i) for i in range(10)]
    bf = _fit_with_bias(model, runs, [jp], full, estimate_bias)
    big, run, extra = bf.series, bf.run, bf.extra
    nb = 0 if extra is None else extra.shape[2]
    before = _rms(_solve(big, [], run, extra=extra)[2])

    def fit(
        nparam: int, prior_rows: tuple[FloatArray, FloatArray] | None = None
    ) -> tuple[FloatArray, FloatArray, float, FloatArray, FloatArray]:
        x, cov, res = _solve(big, full[:nparam], run, extra=extra, prior_rows=prior_rows)
        db = x[nparam : nparam + nb]
        sd = np.sqrt(np.clip(np.diag(cov)[nparam : nparam + nb], 0, None))
        return x[:nparam], cov[:nparam, :nparam], _rms(res), x[nparam + nb :], np.stack([db, sd])

    theta, cov, after, Ls, bsd = fit(10)
    point = False
    J = _jacobian(lambda th: _to_link(th, Rf, pf), theta)
    covl = J @ cov @ J.T
    std = np.sqrt(np.clip(np.diag(covl), 0, None))
    phys = _to_link(theta, Rf, pf)
    Isize = max(float(np.abs(phys[4:]).max()), 1e-6)
    if not np.all(std[4:] < Isize) or not _physical(phys):
        # The inertia is not determined.  Fitting (m, m c) alone would take I_O = 0 (about the
        # joint's origin, not the CoM) and bias m and c by decimetres; the inertia about the
        # CoM gets a prior instead (mean 0, sigma m rho^2, rho = PAYLOAD_RADIUS).
        th = theta  # Gauss-Newton on the data and the prior I_C(th) / sigma ~ 0 together
        if not th[0] > 0:  # from a small point mass at the joint's origin
            th = np.zeros(10)
            th[0] = 0.01 * float(model.total_mass)
        sig = max(float(th[0]), 1e-3 * float(model.total_mass)) * PAYLOAD_RADIUS**2
        for _ in range(20):
            G = _jacobian(_inertia_about_com, th) / sig
            prior_rows = (G, G @ th - _inertia_about_com(th) / sig)
            th10, cov10, after, Ls, bsd = fit(10, prior_rows)
            # damped: the mass at most halves per step.  Undamped, a weakly excited mass (a
            # payload on the root body, gyro noise 0.002 rad/s: the hextilt's reorient) jumps
            # from the start into a minimum of negative mass with a 10x larger residual
            for _halve in range(30):
                if th10[0] >= 0.5 * th[0]:
                    break
                th10 = 0.5 * (th + th10)
            step = float(np.abs(th10[:4] - th[:4]).max())
            th = th10
            if step <= 1e-9 * max(float(np.abs(th[:4]).max()), 1e-300):
                break
        theta, cov = th, cov10
        phys = _to_link(theta, Rf, pf)
        J = _jacobian(lambda th: _to_link(th, Rf, pf), theta)
        covl = J @ cov @ J.T
        std = np.sqrt(np.clip(np.diag(covl), 0, None))
        point = True
    mass = float(phys[0])
    if not after <= before:  # more parameters, a larger residual: a diverged fit, no payload
        raise NotExcitedError(
            f'the payload fit on {link} ({mass:.3g} kg) leaves a larger momentum residual than '
            f'the nominal model ({after:.3g} against {before:.3g} N m s): the motion does not '
            'excite it'
        )
    _check_payload_fit(link, mass, std, float(model.total_mass), max_mass_rel_std, max_com_std)
    I = phys[4:]
    Im = np.array([[I[0], I[1], I[3]], [I[1], I[2], I[4]], [I[3], I[4], I[5]]])
    return PayloadFit(
        link,
        mass,
        phys[1:4].copy(),
        Im,
        float(std[0]),
        std[1:4].copy(),
        std[4:].copy(),
        point,
        Ls.reshape(-1, 3),
        before,
        after,
        int(run.size),
        bf.bias + bsd[0].reshape(-1, 3) if nb else bf.bias,
        bsd[1].reshape(-1, 3) if nb else np.zeros_like(bf.bias),
    )


PAYLOAD_RADIUS = 0.1
"""m: the size of a payload whose inertia the motion does not determine, for the prior on its
inertia about its CoM (sigma ``m PAYLOAD_RADIUS^2``): a 1 kg, 17 cm cube has 0.005 kg m^2."""


def _inertia_about_com(theta: FloatArray) -> FloatArray:
    """I_C (6,: Ixx Ixy Iyy Ixz Iyz Izz, joint axes) of the dynamic params ``theta``:
    ``I_O - m (|c|^2 1 - c c^T)``, c = h / m (the parallel-axis theorem)."""
    m, h = theta[0], theta[1:4]
    Ixx, Ixy, Iyy, Ixz, Iyz, Izz = theta[4:10]
    IO = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    Ic = IO - (h @ h * np.eye(3) - np.outer(h, h)) / m if m != 0 else IO
    return np.array([Ic[0, 0], Ic[0, 1], Ic[1, 1], Ic[0, 2], Ic[1, 2], Ic[2, 2]])


def _physical(p: FloatArray) -> bool:
    I = p[4:]
    Im = np.array([[I[0], I[1], I[3]], [I[1], I[2], I[4]], [I[3], I[4], I[5]]])
    ev = np.linalg.eigvalsh(Im)
    return bool(p[0] > 0 and ev[0] > 0 and ev[0] + ev[1] >= ev[2])


def _jacobian(f: Any, x: FloatArray) -> FloatArray:
    y0 = f(x)
    J = np.zeros((y0.size, x.size))
    for i in range(x.size):
        h = 1e-7 * max(1.0, abs(x[i]))
        e = np.zeros_like(x)
        e[i] = h
        J[:, i] = (f(x + e) - f(x - e)) / (2 * h)
    return J


def _stack(series: list[_Series]) -> _Series:
    return _Series(
        np.concatenate([s.R for s in series]),
        np.concatenate([s.P for s in series]),
        np.concatenate([s.k0 for s in series]),
        np.concatenate([s.S for s in series]),
        np.concatenate([s.YP for s in series]),
        np.concatenate([s.Yk for s in series]),
        np.concatenate([s.YS for s in series]),
        series[0].mass,
        np.concatenate([s.J for s in series]),
        np.concatenate([s.Inom for s in series]),
        np.concatenate([s.Rri for s in series]),
    )


# ------------------------------------------------------------------------------ every link
@dataclass
class LinkFit:
    """Corrections of every body's dynamic parameters (Pinocchio joint frame = the URDF child
    link frame of that joint), ``delta`` {link: (10,)}, ``std`` {link: (10,)} (1-sigma, with
    the Tikhonov prior of relative size ``prior``), residual RMS before/after, the gyro bias of
    each run (IMU axes)."""

    delta: dict[str, FloatArray]
    std: dict[str, FloatArray]
    prior: float
    residual_before: float
    residual_after: float
    samples: int
    gyro_bias: FloatArray = field(default_factory=lambda: np.zeros((1, 3)))

    def lines(self) -> list[str]:
        """The corrections as printable lines (per link, with their 1-sigma, and the residuals)."""
        out = []
        for link, d in self.delta.items():
            sd = self.std[link]
            out.append(
                f'{link}: dm {d[0]:+.4f} +- {sd[0]:.4f} kg, d(m c) '
                + ', '.join(f'{a:+.4f} +- {b:.4f}' for a, b in zip(d[1:4], sd[1:4]))
                + ' kg m'
            )
        out.append(
            f'momentum residual RMS: {self.residual_before:.3e} N m s (nominal) -> '
            f'{self.residual_after:.3e} N m s (calibrated), {self.samples} samples'
        )
        return out


def identify_links(
    model: FreeFloatingModel,
    runs: list[CalibrationData],
    *,
    prior: float = 0.5,
    total_mass: float | None = None,
    anchor: str | None = None,
    estimate_bias: bool = True,
) -> LinkFit:
    """Corrections of the ten inertial parameters of every moving body but ``anchor``.

    A Tikhonov prior of ``prior`` x the nominal size (mass: prior m; m c: prior m 0.1 m; I_O:
    prior |I_O|): momentum data determine only some combinations (the base parameters), the
    prior keeps the rest at the URDF's values.  Momentum alone cannot fix a common scale: with L
    free, "every body's inertia -> 0" fits any data (k_G = 0 = L).  The anchor body's parameters
    are therefore held at the URDF's, and ``total_mass`` may hold the sum of the masses.

    Args:
        model: the nominal robot.
        runs: the recorded runs.
        prior: the prior's size relative to the nominal parameters.
        total_mass: the weighed total mass to hold, kg (default None: free).
        anchor: the link whose body is held (default: the root link's body).
        estimate_bias: as in :func:`identify_payload`.

    Returns:
        The corrections per link, their 1-sigma, biases and residuals.

    Raises:
        NotExcitedError: no combination is determined better than the prior.
        BadInputError: no run, no body besides the anchor, or a total mass <= 0.
    """
    if not runs:
        raise BadInputError('no run to calibrate from')
    for d in runs:
        _excitation(d)
    pm = model.pin_model
    anchor_joint = _link_placement(model, anchor or model.root_link)[0]
    joints = [j for j in range(1, pm.njoints) if pm.inertias[j].mass > 0 and j != anchor_joint]
    if not joints:
        raise BadInputError('no body to correct besides the anchor')
    cols = [(g, i) for g in range(len(joints)) for i in range(10)]
    sig = np.empty(len(cols))
    for k, (g, i) in enumerate(cols):
        Y = pm.inertias[joints[g]]
        m = float(Y.mass)
        IO = float(np.abs(np.asarray(Y.toDynamicParameters())[4:]).max())
        sig[k] = prior * (m if i == 0 else 0.1 * m if i < 4 else max(IO, 1e-4))
    equality = None
    if total_mass is not None:
        if not (math.isfinite(total_mass) and total_mass > 0):
            raise BadInputError(f'total mass must be > 0 kg, got {total_mass!r}')
        mass_row = np.array([1.0 if i == 0 else 0.0 for _, i in cols])
        equality = (mass_row, float(total_mass) - float(model.total_mass))
    bf = _fit_with_bias(model, runs, joints, cols, estimate_bias, prior=sig, equality=equality)
    big, run, extra = bf.series, bf.run, bf.extra
    before = _rms(_solve(big, [], run, extra=extra)[2])
    x, cov, res = _solve(big, cols, run, prior=sig, equality=equality, extra=extra)
    std = np.sqrt(np.clip(np.diag(cov)[: len(cols)], 0, None))
    if not np.any(std < 0.5 * sig):
        raise NotExcitedError(
            'the motion does not excite any inertial parameter beyond the prior '
            '(move more joints, faster)'
        )
    names = [model._body_name(pm, j) for j in joints]
    delta = {n: x[10 * g : 10 * g + 10].copy() for g, n in enumerate(names)}
    stds = {n: std[10 * g : 10 * g + 10].copy() for g, n in enumerate(names)}
    nb = 0 if extra is None else extra.shape[2]
    bias = bf.bias + x[len(cols) : len(cols) + nb].reshape(-1, 3) if nb else bf.bias
    return LinkFit(delta, stds, prior, before, _rms(res), int(run.size), bias)


# ------------------------------------------------------------------------------ URDF
def _fmt(v: float) -> str:
    return repr(float(v))


def _inertial(parent: ET.Element, mass: float, com: FloatArray, I: FloatArray) -> None:
    for old in parent.findall('inertial'):
        parent.remove(old)
    el = ET.SubElement(parent, 'inertial')
    ET.SubElement(el, 'origin', xyz=' '.join(_fmt(c) for c in com), rpy='0 0 0')
    ET.SubElement(el, 'mass', value=_fmt(mass))
    ET.SubElement(
        el,
        'inertia',
        ixx=_fmt(I[0, 0]),
        ixy=_fmt(I[0, 1]),
        ixz=_fmt(I[0, 2]),
        iyy=_fmt(I[1, 1]),
        iyz=_fmt(I[1, 2]),
        izz=_fmt(I[2, 2]),
    )


def _physical_inertia(I: FloatArray, floor: float = 1e-8) -> FloatArray:
    """Nearest inertia (about the CoM) with positive principal moments that meet the
    triangle inequality (MuJoCo refuses others)."""
    Is = 0.5 * (I + I.T)
    ev, V = np.linalg.eigh(Is)
    ev = np.maximum(ev, floor)
    for _ in range(3):  # each moment at most 0.98 x the sum of the other two
        s = ev.sum()
        ev = np.minimum(ev, 0.98 / 1.98 * s)
    return np.asarray(V @ np.diag(ev) @ V.T)


def urdf_with_payload(urdf_xml: str, fit: PayloadFit, name: str | None = None) -> str:
    """The URDF plus the payload as a new link fixed to ``fit.link`` (so the nominal links
    stay as they were and the payload can be removed again)."""
    root = urdf.parse(urdf_xml)
    link = name or f'{fit.link}_payload'
    if any(el.get('name') == link for el in root.findall('link')):
        raise ModelError(f'the URDF already has a link {link!r}')
    el = ET.SubElement(root, 'link', name=link)
    _inertial(el, fit.mass, fit.com, _physical_inertia(fit.inertia))
    j = ET.SubElement(root, 'joint', name=f'{link}_joint', type='fixed')
    ET.SubElement(j, 'parent', link=fit.link)
    ET.SubElement(j, 'child', link=link)
    ET.SubElement(j, 'origin', xyz='0 0 0', rpy='0 0 0')
    return urdf.to_string(root)


def urdf_with_link_corrections(urdf_xml: str, fit: LinkFit) -> str:
    """The URDF with each link's ``<inertial>`` replaced by nominal + correction (the
    correction is in that link's frame; mass kept > 0 and the inertia physical)."""
    root = urdf.parse(urdf_xml)
    links = {el.get('name'): el for el in root.findall('link')}
    for name, d in fit.delta.items():
        el = links.get(name)
        if el is None:
            raise ModelError(f'no link {name!r} in the URDF')
        nom = _link_params(el)
        m = max(float(nom[0] + d[0]), 1e-6)
        theta = nom + d
        theta[0] = m
        phys = _to_link(theta, np.eye(3), np.zeros(3))
        I = phys[4:]
        Im = np.array([[I[0], I[1], I[3]], [I[1], I[2], I[4]], [I[3], I[4], I[5]]])
        _inertial(el, m, phys[1:4], _physical_inertia(Im))
    return urdf.to_string(root)


def _link_params(el: ET.Element) -> FloatArray:
    """A URDF link's ``<inertial>`` as dynamic params about the link origin, link axes."""
    inert = el.find('inertial')
    if inert is None:
        return np.zeros(10)
    org = inert.find('origin')
    xyz = np.array(
        [float(v) for v in (org.get('xyz', '0 0 0') if org is not None else '0 0 0').split()]
    )
    rpy = [float(v) for v in (org.get('rpy', '0 0 0') if org is not None else '0 0 0').split()]
    ms = inert.find('mass')
    m = float(ms.get('value', '0')) if ms is not None else 0.0
    ie = inert.find('inertia')
    g = (lambda k: float(ie.get(k, '0'))) if ie is not None else (lambda k: 0.0)
    Ic = np.array(
        [
            [g('ixx'), g('ixy'), g('ixz')],
            [g('ixy'), g('iyy'), g('iyz')],
            [g('ixz'), g('iyz'), g('izz')],
        ]
    )
    Rr = so3.from_rpy(*rpy)
    Ic = Rr @ Ic @ Rr.T
    IO = Ic + m * (xyz @ xyz * np.eye(3) - np.outer(xyz, xyz))
    return np.array([m, *(m * xyz), IO[0, 0], IO[0, 1], IO[1, 1], IO[0, 2], IO[1, 2], IO[2, 2]])


def mass_change(fit: LinkFit) -> float:
    return float(sum(d[0] for d in fit.delta.values()))
