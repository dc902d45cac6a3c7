"""IMU fusion: an error-state Kalman filter on SO(3) with the gauge prediction as process model.

State ``x = (R, L, b)``: the attitude ``R`` (reference frame -> world, paper eq. (1) x = R s),
the inertial angular momentum ``L`` (constant without external torque, paper eq. (22)
dL/dt = 0; modelled as a slow random walk for robustness) and the gyro bias ``b`` (IMU axes,
a random walk).

* Process model (paper eq. (31) ``R^-1 L = I^S (omega + Omega)``): the body rate is predicted
  from the shape motion, ``omega = (I^S)^-1 R^T L - Omega``, and ``dR/dt = R [omega]x``;
  ``Omega`` and ``I^S`` come from the joint data (``FreeFloatingModel.gauge_terms``).
* Measurement: the gyro, ``z = R_ri^T omega + b + n``, ``R_ri`` the fixed rotation that maps
  IMU-frame coordinates into the reference frame (:func:`imu_rotation` reads it from the URDF's
  fixed-joint chain), ``n`` white with density ``gyro_noise_density``.
* Error state ``dx = (dtheta, dL, db)`` (9,): ``R = R_hat exp([dtheta]x)`` (right, i.e.
  reference-frame perturbation), ``L = L_hat + dL``, ``b = b_hat + db``.  Linearised:
  ``d(dtheta)/dt = (-[omega]x + (I^S)^-1 [R^T L]x) dtheta + (I^S)^-1 R^T dL`` and
  ``dz = R_ri^T (I^S)^-1 ([R^T L]x dtheta + R^T dL) + db``.

Observability (docs/estimation.md): with ``I^S`` constant and the robot spinning steadily about
a principal axis, ``R^T L`` is constant in the body and the bias along it cannot be told from
|L|.  Shape motion changes ``(I^S)^-1 R^T L`` while ``b`` stays, which separates them.  The
rotation about ``L`` itself (``R -> exp([L]x a) R``) never shows in the gyro: that component of
the attitude covariance only grows (as for any gyro-only attitude).

Model error (a URDF that is off, e.g. a payload it does not know).  With one hypothesis, "the
URDF is right", such a filter fails far worse than the gyro alone (20-40 deg after a few
seconds of motion, test/test_estimation_fusion_model_error.py).  The mechanism: at rest with a
frozen shape the bias and L are not separable (above); the first shape motion separates them,
with the wrong model wrongly and confidently (within a tenth of a second), and from then on
the wrong L turns the predicted attitude (eq. (31): omega = (I^S)^-1 R^T L - Omega) while the
wrong bias hides that from the gyro.  So the filter carries a second hypothesis, "the URDF is
off": the predicted body rate is off by a model-error rate ``d = |Omega| e`` (reference axes),
``omega = (I^S)^-1 R^T L - Omega + |Omega| e``, the relative error ``e`` a first-order
Gauss-Markov process (correlation time ``model_error_time``, standard deviation
``shape_rate_noise``): an error of the shape term, zero at rest (the model cannot be wrong
about a shape that does not move) and back to zero the moment the shape stops.  Under it the
gyro sets the rate: L is taken as given (the gyro's word on L comes through the URDF's I^S),
``|Omega| e`` takes up the difference while the shape moves and the bias at rest (the bias is
a consider state, Schmidt-Kalman, while the model error may exceed the gyro noise).

Both hypotheses run on every sample.  The URDF hypothesis is on trial: while the mean
normalised innovation squared of its gyro updates (chi^2 with 3 dof, 3 expected; Bar-Shalom,
Li and Kirubarajan 2001, sec. 5.4) over ``MODEL_NIS_WINDOW`` stays under ``MODEL_NIS_LIMIT``,
and its gyro bias within the bias prior (``MODEL_BIAS_LIMIT``: a URDF that is off can fit the
gyro with a bias no gyro has, which hides its drift), after it has passed over
``MODEL_HOLD_ANGLE`` of shape motion (the integral of ``|Omega|`` plus the relative change of
I^S), its estimate is reported, bit for bit that of the one-hypothesis filter; from the first
shape motion until then, and once it fails, the other hypothesis' is (before any shape motion
the two predict alike and the URDF's is reported).
:attr:`GyroFusion.model_error` says which is reported.  The second hypothesis costs 2x per
sample (0.043 against 0.021 ms of CPU per joint and gyro sample, G1 at 1 kHz on the shared
2-core machine); ``shape_rate_noise=0`` drops it.

Cost (issue 22 item 6): each hypothesis' per-sample steps (predicted rate, propagation,
innovation, Joseph update) run compiled (:mod:`gauge_ros.estimation._fusion_kernel`, numba,
the same formulas as loops over the 3x3 and 12x12 arrays): 0.04 ms per joint and gyro sample
where numpy's small-array overhead made it 0.44-0.58 ms.  The kernels sum in another order
than numpy did (last digits); the live node and ``replay --midpoints causal`` run the same
kernels, bit for bit.

What the fallback can promise: the gyro's rate with the bias it learnt at rest, i.e. gyro
integration corrected by the bias of the rests; with L given as known (a robot at rest has
L = 0), or from the first gyro sample (then about raw gyro integration when that sample's L
is off by the bias, 1.1-1.2x its final error in the tests).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError, DegenerateInertiaError, ModelError
from gauge_ros.gauge import so3

if TYPE_CHECKING:
    from gauge_ros.model import FreeFloatingModel


__all__ = ['GyroFusion', 'imu_rotation', 'run_fusion']

_I3 = np.eye(3)
_ZERO3 = np.zeros(3)  # L before it is known (never changed: the kernels return new arrays)


_KERNEL: list[Any] = []  # the kernel module, once imported


def _kernel() -> Any:
    """The compiled filter steps (:mod:`gauge_ros.estimation._fusion_kernel`; numba, cached on
    disk after the first compilation; imported at the first filter step: a node's warm-up,
    :func:`gauge_ros.estimation.stream.warm_up`, runs the filter before its first sample)."""
    if not _KERNEL:
        from gauge_ros.estimation import _fusion_kernel  # noqa: PLC0415 - numba: slow import

        _KERNEL.append(_fusion_kernel)
    return _KERNEL[0]


SHAPE_RATE_NOISE = 0.3
"""Default relative model error of the gauge prediction's shape term under the hypothesis
"the URDF is off" (``GyroFusion(shape_rate_noise=...)``)."""

MODEL_ERROR_TIME = 0.2
"""Default correlation time (s) of that model-error rate."""

MODEL_NIS_WINDOW = 0.1
"""s: the window of the URDF hypothesis' mean NIS (an exponential average)."""

MODEL_NIS_LIMIT = 6.0
"""That mean NIS (3 expected: chi^2 with 3 dof) above which the URDF is taken to be off."""

MODEL_NIS_CAP = 100.0
"""Each sample's NIS is capped at this in the mean (a lone outlier is not a model error), and
the model-error hypothesis skips a sample whose NIS exceeds it (but not two in a row): that
hypothesis fits any smooth rate, so such a lone sample is a gyro outlier (it would turn its
attitude, which only the gyro observes, for good)."""

MODEL_HOLD_ANGLE = 0.2
"""The shape motion (the integral of ``|Omega|``, rad, plus the relative change of I^S) over
which the URDF hypothesis must pass before it is reported (again)."""

MODEL_MOTION_ONSET = 1e-6
"""rad: the shape motion (as for ``MODEL_HOLD_ANGLE``) after which the shape counts as moving
and the trial of the URDF hypothesis opens.  A robot at rest still reports joint rates of
round-off size (1e-16 rad/s in MuJoCo), a motion of 1e-19 rad per sample; 1e-6 rad is passed
within a few milliseconds of a real motion and never by round-off (1e10 samples at rest)."""

MODEL_BIAS_LIMIT = 16.27
"""chi^2 (3 dof, 0.999 quantile) of the URDF hypothesis' gyro bias against the bias prior
(``bias`` and ``bias_std``; the random walk, 1e-5 rad/s/sqrt(s), adds 3e-3 rad/s in a day)
above which that hypothesis is not reported, whatever its NIS.  With a wrong URDF it learns,
at the first shape motion, a bias no gyro has (0.1-0.3 rad/s against the 0.01 prior on the
hextilt with an unknown payload) and a wrong L; at rest that bias hides from the gyro the rate
at which the wrong L turns its attitude (its NIS stays near 3), so its NIS test alone passed
it again, 100-160 deg off, after a later shape motion it happened to fit."""


def _vec3(name: str, v: ArrayLike) -> FloatArray:
    a = np.array(v, dtype=float, order='C').reshape(-1)  # a C-contiguous copy: the kernels
    if a.shape != (3,) or not _kernel().all_finite(a):
        raise BadInputError(f'{name} must be 3 finite numbers, got {np.asarray(v).tolist()}')
    return a


def _mat3(name: str, M: ArrayLike) -> FloatArray:
    a = np.array(M, dtype=float, order='C')  # a C-contiguous copy: the kernels
    if a.shape != (3, 3) or not _kernel().all_finite(a.reshape(-1)):
        raise BadInputError(f'{name} must be a finite 3x3 matrix')
    return a


def _rotation(name: str, M: ArrayLike | None) -> FloatArray:
    if M is None:
        return _I3.copy()
    R = _mat3(name, M)
    if not np.allclose(R.T @ R, _I3, atol=1e-6) or np.linalg.det(R) <= 0:
        raise BadInputError(f'{name} must be a rotation matrix (orthonormal, det +1)')
    return R


def _norm(a: FloatArray) -> float:
    """``float(np.linalg.norm(a))`` bit for bit (numpy's 2-norm of a real array is
    ``sqrt(a.ravel() @ a.ravel())``), without its dispatch (a third of a 3-vector's cost)."""
    r = a.ravel()
    return math.sqrt(float(r.dot(r)))


def imu_rotation(model: FreeFloatingModel, imu_link: str) -> FloatArray:
    """``R_ri`` (3x3): IMU-frame coordinates -> reference-frame coordinates, for an IMU link
    joined to the model's reference link by fixed joints only (the URDF's fixed-joint chain;
    Pinocchio merges such links into one body, so both frames hang on the same joint).

    Raises ModelError when ``imu_link`` is not a link or moves relative to the reference frame
    (a movable joint in between: its rate would add to the gyro's)."""
    import pinocchio as pin  # noqa: PLC0415 - pinocchio: ~0.5 s import, paid when a model is built

    pm = model.pin_model
    if not pm.existFrame(imu_link, pin.FrameType.BODY):
        raise ModelError(f'IMU link {imu_link!r} is not a link of the robot model')
    fi = pm.frames[pm.getFrameId(imu_link, pin.FrameType.BODY)]
    fr = pm.frames[pm.getFrameId(model.reference_frame, pin.FrameType.BODY)]
    if fi.parentJoint != fr.parentJoint:
        raise ModelError(
            f'IMU link {imu_link!r} is not rigidly attached to the reference frame '
            f'{model.reference_frame!r} (a movable joint lies between them)'
        )
    R = np.asarray(fr.placement.rotation).T @ np.asarray(fi.placement.rotation)
    return np.asarray(R, dtype=float)


class _Hypothesis:
    """One hypothesis about the gauge prediction and its error-state Kalman filter.

    ``rel = 0``: the URDF is right; the error state is ``(dtheta, dL, db)`` (9,).  ``rel > 0``:
    the prediction is off by a model-error rate ``d = |Omega| e`` (reference axes, rad/s),
    ``omega = (I^S)^-1 R^T L - Omega + |Omega| e``, with the relative error ``e`` (3,) a
    first-order Gauss-Markov process of correlation time ``tau`` and stationary standard
    deviation ``rel``; the error state is ``(dtheta, dL, db, de)`` (12,).  L is then taken as
    given (given, or from the first gyro sample; no variance, never corrected): the gyro's
    word on L comes through the URDF's I^S, which this hypothesis does not trust, and an
    uncertain L that the gyro may not resolve would keep it from pinning the rate.  So the
    gyro sets the rate, ``|Omega| e`` taking up the difference while the shape moves and the
    bias at rest.  The bias is a consider state (Schmidt-Kalman: in the covariance, not
    corrected) while the model error ``rel |Omega|`` may exceed the gyro's per-sample
    noise."""

    def __init__(self, rel: float, tau: float, R: FloatArray, b: FloatArray, P9: FloatArray):
        self.rel = rel
        self.tau = tau
        n = 12 if rel > 0 else 9
        self.R = R.copy()
        self.b = b.copy()
        self.L: FloatArray | None = None
        self.e = np.zeros(3)
        self.P = np.zeros((n, n))
        self.P[0:9, 0:9] = P9
        if n == 12:
            self.P[9:12, 9:12] = _I3 * rel * rel  # stationary
            self._given_momentum()
        self.omega = np.zeros(3)
        self.nis = 0.0
        self.skipped = False  # the latest gyro sample was skipped as an outlier

    @property
    def n(self) -> int:
        return int(self.P.shape[0])

    def rate(self, R: FloatArray, Iinv: FloatArray, Om: FloatArray) -> FloatArray:
        """Body rate of eq. (31): ``omega = (I^S)^-1 R^T L - Omega`` (+ ``|Omega| e``)."""
        L = _ZERO3 if self.L is None else self.L
        return _kernel().rate(R, Iinv, Om, L, self.e, self.n == 12)

    def propagate(
        self,
        h: float,
        Om0: FloatArray,
        Iinv0: FloatArray,
        Om1: FloatArray,
        Iinv1: FloatArray,
        q: tuple[float, float, float],
    ) -> None:
        """Heun step of dR/dt = R [omega]x over ``h`` s; covariance with Phi = exp(F h) to
        second order (``q``: the step's process noise variances of attitude, L and bias;
        :func:`gauge_ros.estimation._fusion_kernel.propagate`)."""
        L = _ZERO3 if self.L is None else self.L
        self.R, self.e, self.P = _kernel().propagate(
            self.R, L, self.e, self.P, h, Om0, Iinv0, Om1, Iinv1, *q, self.rel, self.tau
        )

    def innovation(
        self, z: FloatArray, R_ri: FloatArray, Iinv: FloatArray, Om: FloatArray, var: float
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(y, H, S)`` of a gyro sample ``z = R_ri^T omega + b + n``; sets :attr:`nis`."""
        assert self.L is not None
        y, H, S, self.nis = _kernel().innovation(
            self.R, self.L, self.b, self.e, self.P, z, R_ri, Iinv, Om, var
        )
        return y, H, S

    def correct(
        self,
        y: FloatArray,
        H: FloatArray,
        S: FloatArray,
        var: float,
        Iinv: FloatArray,
        Om: FloatArray,
    ) -> None:
        """Joseph-form Kalman update; the error injected into R (right), L, b and e."""
        assert self.L is not None
        self.R, self.L, self.b, self.e, self.P, self.omega = _kernel().correct(
            self.R, self.L, self.b, self.e, self.P, y, H, S, var, Iinv, Om, self.rel
        )

    def init_momentum(
        self, z: FloatArray, var: float, R_ri: FloatArray, I: FloatArray, Om: FloatArray
    ) -> None:
        """L from one gyro sample (eq. (31)); its covariance from the sample's noise and the
        bias prior, correlated with the bias (dL = R I R_ri (n - db))."""
        G = self.R @ I @ R_ri
        self.L = self.R @ I @ (R_ri @ (z - self.b) + Om)
        Pb = self.P[6:9, 6:9]
        self.P[3:6, 3:6] = G @ (Pb + _I3 * var) @ G.T
        self.P[3:6, 6:9] = -G @ Pb
        self.P[6:9, 3:6] = self.P[3:6, 6:9].T
        self.P[0:3, 3:6] = 0.0
        self.P[3:6, 0:3] = 0.0
        if self.n == 12:
            self._given_momentum()

    def snapshot(self) -> tuple[Any, ...]:
        """Everything a sample changes (``P`` copied: some steps change it in place)."""
        return (self.R, self.b, self.L, self.e, self.P.copy(), self.omega, self.nis, self.skipped)

    def restore(self, snap: tuple[Any, ...]) -> None:
        """Back to a :meth:`snapshot` (which stays usable: ``P`` is copied again)."""
        self.R, self.b, self.L, self.e, P, self.omega, self.nis, self.skipped = snap
        self.P = P.copy()

    def _given_momentum(self) -> None:
        """Under the model-error hypothesis L is taken as given: no variance, no correlation."""
        self.P[3:6, :] = 0.0
        self.P[:, 3:6] = 0.0


class GyroFusion:
    """Error-state Kalman filter on SO(3): attitude, inertial angular momentum and gyro bias
    from every IMU sample, with the gauge prediction (paper eq. (31)) between samples, and a
    second hypothesis for a URDF that is wrong (see the module docstring, *Model error*).

    Parameters
    ----------
    gyro_noise_density : white gyro noise, rad/s/sqrt(Hz); the per-sample standard deviation is
        ``gyro_noise_density * sqrt(imu_rate)``.
    gyro_bias_random_walk : bias random walk, rad/s/sqrt(s).
    imu_rate : nominal IMU rate in Hz (per-sample noise above).
    imu_rotation : ``R_ri``, IMU frame -> reference frame (default identity; see
        :func:`imu_rotation`).
    R0 : initial attitude (default identity); ``attitude_std`` its standard deviation (rad).
    angular_momentum : initial inertial L (default: from the first gyro sample, eq. (31)
        ``L = R I^S (R_ri (z - b) + Omega)``, with that sample's noise and the bias prior as
        its covariance); ``momentum_std`` its standard deviation (N m s) when given.
    bias : initial gyro bias (IMU axes, default 0); ``bias_std`` its standard deviation.
    momentum_random_walk : N m s/sqrt(s) (small: L is conserved; lets the filter follow slow
        external torques).
    gauge_noise : rad/s/sqrt(Hz) on the predicted body rate (errors of Omega from the joint
        data and the model).
    shape_rate_noise : relative model error of the gauge prediction's shape term: under the
        second hypothesis the predicted body rate is off by a rate ``d = |Omega| e``, ``e`` of
        standard deviation ``shape_rate_noise`` (default 0.3: a URDF off by tens of per cent,
        e.g. a payload it does not know).  0: one hypothesis, the URDF is right (the filter before
        this parameter existed; half the cost per sample).
    model_error_time : s, correlation time of ``e`` (default 0.2 s: it follows the shape
        motion).
    outlier_nis : reject a gyro sample whose normalised innovation squared (chi^2, 3 dof)
        exceeds this under every hypothesis (e.g. 30; default None: accept all); counted in
        ``rejected``.
    max_lag : s; a sample stamped up to this much before the filter's time (IMU and joint
        streams interleave) is used at the filter's time and counted in ``late``; older ones
        raise BadInputError.

    Streaming use: ``gauge(t, Omega, locked_inertia)`` for each joint sample (propagates),
    ``gyro(t, z)`` for each IMU sample (propagates with the latest gauge sample held, then
    corrects).  ``step(t, Omega, I, z)`` does both at one stamp.  Times are float seconds; a
    sample up to ``max_lag`` late is used at the filter's time, an older one raises
    BadInputError.
    """

    def __init__(
        self,
        gyro_noise_density: float,
        gyro_bias_random_walk: float,
        *,
        imu_rate: float,
        imu_rotation: ArrayLike | None = None,
        R0: ArrayLike | None = None,
        attitude_std: float = 1e-3,
        angular_momentum: ArrayLike | None = None,
        momentum_std: float = 1.0,
        bias: ArrayLike | None = None,
        bias_std: float = 0.01,
        momentum_random_walk: float = 1e-5,
        gauge_noise: float = 1e-5,
        shape_rate_noise: float = SHAPE_RATE_NOISE,
        model_error_time: float = MODEL_ERROR_TIME,
        outlier_nis: float | None = None,
        max_lag: float = 0.01,
    ) -> None:
        vals = dict(
            gyro_noise_density=gyro_noise_density,
            gyro_bias_random_walk=gyro_bias_random_walk,
            imu_rate=imu_rate,
            attitude_std=attitude_std,
            momentum_std=momentum_std,
            bias_std=bias_std,
            momentum_random_walk=momentum_random_walk,
            gauge_noise=gauge_noise,
            shape_rate_noise=shape_rate_noise,
            model_error_time=model_error_time,
            max_lag=max_lag,
        )
        for k, v in vals.items():
            if not (math.isfinite(float(v)) and float(v) >= 0):
                raise BadInputError(f'{k} must be a finite number >= 0, got {v!r}')
        if not float(imu_rate) > 0:
            raise BadInputError(f'imu_rate must be > 0 Hz, got {imu_rate!r}')
        if float(shape_rate_noise) > 0 and not float(model_error_time) > 0:
            raise BadInputError(f'model_error_time must be > 0 s, got {model_error_time!r}')
        self.gyro_noise_density = float(gyro_noise_density)
        self.gyro_bias_random_walk = float(gyro_bias_random_walk)
        self.imu_rate = float(imu_rate)
        self.R_ri = _rotation('imu_rotation', imu_rotation)
        self.momentum_random_walk = float(momentum_random_walk)
        self.gauge_noise = float(gauge_noise)
        self.shape_rate_noise = float(shape_rate_noise)
        self.model_error_time = float(model_error_time)
        R = _rotation('R0', R0)
        b = np.zeros(3) if bias is None else _vec3('bias', bias)
        P9 = np.zeros((9, 9))
        P9[0:3, 0:3] = _I3 * float(attitude_std) ** 2
        P9[6:9, 6:9] = _I3 * float(bias_std) ** 2
        L = None
        if angular_momentum is not None:
            L = _vec3('angular_momentum', angular_momentum)
            P9[3:6, 3:6] = _I3 * float(momentum_std) ** 2
        rels = [0.0] + ([self.shape_rate_noise] if self.shape_rate_noise > 0 else [])
        self._hyp = [_Hypothesis(r, self.model_error_time, R, b, P9) for r in rels]
        for hy in self._hyp:
            hy.L = None if L is None else L.copy()
        self._sel = self._hyp[0]  # the other from the first shape motion on (see _weigh)
        self._bias0 = b.copy()  # the bias prior (see _bias_implausible)
        self._bias_var0 = float(bias_std) ** 2
        self._moved = False
        self._rest_motion = 0.0  # shape motion before the trial opens (MODEL_MOTION_ONSET)
        #: mean NIS of the hypothesis "the URDF is right" over the last MODEL_NIS_WINDOW s
        self.model_nis = 3.0
        self._passed_angle = 0.0
        self._I_trial: FloatArray | None = None
        self._t_gyro: float | None = None
        self._t: float | None = None
        self._Omega: FloatArray | None = None
        self._I: FloatArray | None = None
        self._Iinv: FloatArray | None = None
        self.outlier_nis = None if outlier_nis is None else float(outlier_nis)
        self.updates = 0
        self.rejected = 0
        self.late = 0
        self.max_lag = float(max_lag)

    # -- state ----------------------------------------------------------------------------
    @property
    def t(self) -> float | None:
        """Filter time (s) of the latest sample; None before the first."""
        return self._t

    @property
    def initialized(self) -> bool:
        """True once L is known (given, or from the first gyro sample with a gauge sample)."""
        return self._sel.L is not None

    @property
    def model_error(self) -> bool:
        """True while the hypothesis "the URDF is off" (``shape_rate_noise``) is the one
        reported: the gyro has refused the URDF's prediction (:meth:`_weigh`)."""
        return self._sel is not self._hyp[0]

    @property
    def model_error_rate(self) -> FloatArray:
        """``d`` (rad/s, reference axes): the reported hypothesis' estimate of how far the
        gauge prediction is off (zeros when that is "the URDF is right")."""
        hy = self._sel
        if hy.n == 9 or self._Omega is None:
            return np.zeros(3)
        return np.asarray(np.linalg.norm(self._Omega) * hy.e)

    @property
    def P(self) -> FloatArray:
        """The reported hypothesis' error-state covariance (9x9 or 12x12 with ``dd``)."""
        return self._sel.P

    @property
    def nis(self) -> float:
        """Normalised innovation squared of the latest gyro update (chi^2 with 3 dof), of the
        reported hypothesis."""
        return self._sel.nis

    @property
    def R(self) -> FloatArray:
        """Attitude R (3x3) of the reported hypothesis (reference frame -> inertial)."""
        return self._sel.R.copy()

    @property
    def quaternion(self) -> FloatArray:
        """Attitude as a unit quaternion (w, x, y, z), w >= 0."""
        q = np.asarray(so3.quat_from_matrix(self._sel.R), dtype=float)
        return q if q[0] >= 0 else -q

    @property
    def angular_momentum(self) -> FloatArray:
        """Inertial L (N m s); zeros until initialised."""
        L = self._sel.L
        return np.zeros(3) if L is None else L.copy()

    @property
    def bias(self) -> FloatArray:
        """Gyro bias in IMU axes (rad/s)."""
        return self._sel.b.copy()

    @property
    def omega(self) -> FloatArray:
        """Body angular velocity (reference frame) predicted at the latest sample, eq. (31)
        (plus ``d`` under the model-error hypothesis)."""
        return self._sel.omega.copy()

    @property
    def covariance(self) -> FloatArray:
        """9x9 covariance of the error state (dtheta [rad, reference axes], dL [N m s, world],
        db [rad/s, IMU axes])."""
        return self._sel.P[0:9, 0:9].copy()

    @property
    def attitude_covariance(self) -> FloatArray:
        """3x3, rad^2, rotation-vector error in reference-frame (body) axes."""
        return self._sel.P[0:3, 0:3].copy()

    @property
    def attitude_covariance_world(self) -> FloatArray:
        """3x3, rad^2, the same error in world axes (``R P R^T``; what nav_msgs/Odometry's pose
        covariance wants when the pose is given in the world frame)."""
        R = self._sel.R
        return np.asarray(R @ self._sel.P[0:3, 0:3] @ R.T)

    @property
    def angular_momentum_covariance(self) -> FloatArray:
        """3x3 covariance of the inertial angular momentum L (N^2 m^2 s^2)."""
        return self._sel.P[3:6, 3:6].copy()

    @property
    def bias_covariance(self) -> FloatArray:
        """3x3 covariance of the gyro bias (IMU axes, rad^2/s^2)."""
        return self._sel.P[6:9, 6:9].copy()

    @property
    def omega_covariance(self) -> FloatArray:
        """3x3 covariance of :attr:`omega` (reference axes): from dtheta and dL (and de)
        through ``omega = (I^S)^-1 R^T L - Omega (+ |Omega| e)`` (Odometry twist covariance,
        angular block)."""
        hy = self._sel
        if self._Iinv is None or self._Omega is None or hy.L is None:
            return np.zeros((3, 3))
        J = np.zeros((3, hy.n))
        J[:, 0:3] = self._Iinv @ so3.hat(hy.R.T @ hy.L)
        J[:, 3:6] = self._Iinv @ hy.R.T
        if hy.n == 12:
            J[:, 9:12] = _I3 * np.linalg.norm(self._Omega)
        return np.asarray(J @ hy.P @ J.T)

    # -- filter ---------------------------------------------------------------------------
    _STATE = (
        '_moved',
        '_rest_motion',
        'model_nis',
        '_passed_angle',
        '_I_trial',
        '_t_gyro',
        '_t',
        '_Omega',
        '_I',
        '_Iinv',
        'updates',
        'rejected',
        'late',
    )
    """What a sample changes besides the hypotheses (all replaced, never changed in place)."""

    def snapshot(self) -> tuple[Any, ...]:
        """The filter's state as it is now, for :meth:`restore` (e.g. to fuse a sample that
        arrives late in stamp order: restore the state before it, then run the samples again;
        :class:`gauge_ros.estimation.imu_stream.ImuStage` does).  The same samples from a
        restored state give the same numbers bit for bit."""
        hyps = tuple(hy.snapshot() for hy in self._hyp)
        return (hyps, self._hyp.index(self._sel), *_STATE_OF(self))

    def restore(self, snap: tuple[Any, ...]) -> None:
        """Back to the state of a :meth:`snapshot` of this filter (parameters unchanged)."""
        for hy, hs in zip(self._hyp, snap[0]):
            hy.restore(hs)
        self._sel = self._hyp[snap[1]]
        for k, v in zip(self._STATE, snap[2:]):
            setattr(self, k, v)

    def _check_time(self, t: float) -> float:
        t = float(t)
        if not math.isfinite(t):
            raise BadInputError(f'time must be finite, got {t!r}')
        if self._t is not None and t < self._t:
            if self._t - t > self.max_lag:
                raise BadInputError(
                    f'time {t:.9f} s is {self._t - t:.6f} s before the filter time '
                    f'{self._t:.9f} s (more than max_lag {self.max_lag} s)'
                )
            self.late += 1
            return self._t  # a little late (IMU and joints interleave): used at the filter time
        return t

    def _propagate(self, t: float, Om1: FloatArray, Iinv1: FloatArray) -> None:
        """Every hypothesis from the last gauge sample to (t, Om1, I1)."""
        if self._t is None or self._Omega is None or self._Iinv is None:
            self._t = t
            return
        h = t - self._t
        if h <= 0.0:
            return
        q = (
            self.gauge_noise**2 * h,
            self.momentum_random_walk**2 * h,
            self.gyro_bias_random_walk**2 * h,
        )
        for hy in self._hyp:
            hy.propagate(h, self._Omega, self._Iinv, Om1, Iinv1, q)
        self._t = t

    def gauge(self, t: float, Omega: ArrayLike, locked_inertia: ArrayLike) -> FloatArray:
        """A joint sample at ``t``: Omega (3,) and I^S (3x3) in the reference frame (from
        ``FreeFloatingModel.gauge_terms``).  Propagates to ``t``; returns R."""
        t = self._check_time(t)
        Om = _vec3('Omega', Omega)
        I = _mat3('locked_inertia', locked_inertia)
        try:
            Iinv = _kernel().inverse3(I)
        except np.linalg.LinAlgError:
            raise DegenerateInertiaError('locked inertia I^S is singular') from None
        self._propagate(t, Om, Iinv)
        self._Omega, self._I, self._Iinv = Om, I, Iinv
        for hy in self._hyp:
            hy.omega = hy.rate(hy.R, Iinv, Om)
        return self.R

    def gyro(self, t: float, angular_velocity: ArrayLike) -> FloatArray:
        """An IMU sample at ``t``: body rate (rad/s) in IMU axes.  Needs one gauge sample
        first (BadInputError otherwise).  Propagates to ``t`` with the latest gauge sample
        held, then corrects R, L and b under every hypothesis and weighs them; returns R."""
        t = self._check_time(t)
        z = _vec3('angular_velocity', angular_velocity)
        if self._Omega is None or self._I is None or self._Iinv is None:
            raise BadInputError('gyro sample before any joint sample: no gauge prediction yet')
        var = self.gyro_noise_density**2 * self.imu_rate
        Om, Iinv = self._Omega, self._Iinv
        if self._sel.L is None:
            for hy in self._hyp:
                hy.init_momentum(z, var, self.R_ri, self._I, Om)
                hy.omega = hy.rate(hy.R, Iinv, Om)
            self._t = t if self._t is None else max(self._t, t)
            return self.R
        h = 0.0 if self._t_gyro is None else max(0.0, t - self._t_gyro)
        self._t_gyro = t
        self._propagate(t, Om, Iinv)
        inn = [hy.innovation(z, self.R_ri, Iinv, Om, var) for hy in self._hyp]
        if self.outlier_nis is not None and min(hy.nis for hy in self._hyp) > self.outlier_nis:
            self.rejected += 1
            return self.R
        for hy, (y, H, S) in zip(self._hyp, inn):
            if hy.n == 12:
                # an outlier to the model-error hypothesis, which fits any smooth rate: one
                # sample is skipped, not two in a row (a model error that outruns e)
                hy.skipped = hy.nis > MODEL_NIS_CAP and not hy.skipped
                if hy.skipped:
                    continue
            hy.correct(y, H, S, var, Iinv, Om)
        if len(self._hyp) == 2:
            self._weigh(h)
        self.updates += 1
        return self.R

    def _weigh(self, h: float) -> None:
        """The URDF hypothesis on trial (a NIS consistency test, Bar-Shalom et al. 2001,
        5.4): the mean normalised innovation squared of its gyro updates (each sample capped
        at ``MODEL_NIS_CAP``, so that a lone outlier is not a model error) over
        ``MODEL_NIS_WINDOW`` s must stay below ``MODEL_NIS_LIMIT`` (3 expected), and its
        gyro bias within the prior (:meth:`_bias_implausible`).  When it fails, the other
        hypothesis is reported, until the URDF hypothesis has passed again over
        ``MODEL_HOLD_ANGLE`` of shape motion (the integral of ``|Omega|`` plus the relative
        change of I^S: at rest the test says nothing about the URDF).  The trial opens at the
        first shape motion (``MODEL_MOTION_ONSET`` of it: round-off at rest does not count):
        the other hypothesis is reported from then until the URDF's has passed (with a wrong
        URDF it drifts within a tenth of a second of the first motion, before its test
        fails); before any shape motion the two predict alike and the URDF's is reported."""
        tight, loose = self._hyp
        g = min(1.0, 1.0 / (self.imu_rate * MODEL_NIS_WINDOW))
        self.model_nis += g * (min(tight.nis, MODEL_NIS_CAP) - self.model_nis)
        assert self._Omega is not None and self._I is not None
        motion = h * _norm(self._Omega)
        if self._I_trial is not None:  # the relative change of I^S counts too
            dI = _norm(self._I - self._I_trial)
            motion += dI / _norm(self._I)
        self._I_trial = self._I
        if not self._moved:
            self._rest_motion += motion
            if self._rest_motion < MODEL_MOTION_ONSET:
                return  # at rest (round-off is not a shape motion)
            self._moved = True  # the trial opens
            self._sel = loose
            self._passed_angle = 0.0
        if self.model_nis > MODEL_NIS_LIMIT or self._bias_implausible(tight):
            self._sel = loose
            self._passed_angle = 0.0
        elif self._sel is loose:
            self._passed_angle += motion
            if self._passed_angle >= MODEL_HOLD_ANGLE:
                self._sel = tight

    def _bias_implausible(self, hy: _Hypothesis) -> bool:
        """``hy``'s gyro bias lies outside the prior: ``|b - b0|^2 / bias_std^2 >
        MODEL_BIAS_LIMIT`` (never with ``bias_std = 0``, a bias given as known)."""
        d = hy.b - self._bias0
        return self._bias_var0 > 0.0 and float(d @ d) > MODEL_BIAS_LIMIT * self._bias_var0

    def step(
        self,
        t: float,
        Omega: ArrayLike,
        locked_inertia: ArrayLike,
        angular_velocity: ArrayLike | None = None,
    ) -> FloatArray:
        """``gauge(t, Omega, I^S)`` then, when given, ``gyro(t, angular_velocity)``."""
        self.gauge(t, Omega, locked_inertia)
        if angular_velocity is not None:
            self.gyro(t, angular_velocity)
        return self.R

    def odometry_covariance(self, unknown: float = 1e6) -> tuple[FloatArray, FloatArray]:
        """``(pose, twist)`` 6x6 covariances in nav_msgs/Odometry order (x, y, z, rotation
        about X, Y, Z): the pose's rotation block in world axes (:attr:`attitude_covariance_world`,
        the message's header frame), the twist's angular block in body axes
        (:attr:`omega_covariance`, the child frame); position and linear velocity are not
        estimated here and get ``unknown`` on the diagonal.  ``.ravel()`` gives the 36 floats."""
        pose = np.zeros((6, 6))
        twist = np.zeros((6, 6))
        pose[0:3, 0:3] = twist[0:3, 0:3] = np.eye(3) * float(unknown)
        pose[3:6, 3:6] = self.attitude_covariance_world
        twist[3:6, 3:6] = self.omega_covariance
        return pose, twist

    def state(self) -> dict[str, Any]:
        """Plain dict for logging: t, quaternion (wxyz), L, bias, omega and 1-sigma of each,
        and which hypothesis is reported (``model_error``, ``model_nis``)."""
        sd = np.sqrt(np.clip(np.diag(self._sel.P), 0.0, None))
        return {
            't': self._t,
            'quaternion': self.quaternion.tolist(),
            'angular_momentum': self.angular_momentum.tolist(),
            'bias': self.bias.tolist(),
            'omega': self.omega.tolist(),
            'attitude_std': sd[0:3].tolist(),
            'angular_momentum_std': sd[3:6].tolist(),
            'bias_std': sd[6:9].tolist(),
            'model_error': self.model_error,
            'model_nis': self.model_nis,
        }


_STATE_OF = operator.attrgetter(*GyroFusion._STATE)


def run_fusion(
    fusion: GyroFusion,
    t: Sequence[float] | FloatArray,
    Omega: FloatArray,
    locked_inertia: FloatArray,
    gyro: FloatArray | None,
) -> FloatArray:
    """Batch helper: ``fusion.step`` at every sample.

    Args:
        fusion: the filter (its state advances).
        t: sample times (N,), s.
        Omega: Omega at the samples (N, 3), reference frame.
        locked_inertia: I^S at the samples (N, 3, 3).
        gyro: gyro samples (N, 3), IMU axes, at the same stamps; None: the gauge prediction only.

    Returns:
        R (N, 3, 3), the filter's attitude after each sample.
    """
    tt = np.asarray(t, dtype=float)
    out = np.empty((tt.size, 3, 3))
    for k in range(tt.size):
        out[k] = fusion.step(
            float(tt[k]), Omega[k], locked_inertia[k], None if gyro is None else gyro[k]
        )
    return out
