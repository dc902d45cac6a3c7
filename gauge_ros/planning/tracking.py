"""The executed motion of a trajectory through a known servo law, predicted on the planner's model.

:func:`predict_tracking` simulates the servo-tracked joints of a
:class:`~gauge_ros.trajectory.JointTrajectory` with the free-floating forward dynamics of the
planner's own Pinocchio model (``pinocchio.aba`` with the base free, zero gravity, starting at
rest with zero momentum, so that the momentum stays zero: the servos, damping and friction are
all joint torques, internal to the robot), and then integrates the base rotation along the
executed joints with the gauge core (:func:`~gauge_ros.planning.holonomy.base_rotations`,
connection integration ``omega = -A(q) qdot``), as the planner predicts the rotation of a path.
No MuJoCo: the sim is the independent check of this prediction.

The servo (:class:`~gauge_ros.planning.servo_model.ServoModel`): per joint
``clamp(kp (q_ref - q) + kd (qdot_ref - qdot) [+ tau_ff], +-effort)`` minus the URDF damping
``b qdot`` and Coulomb friction.  The reference is the trajectory's own interpolation
(:meth:`~gauge_ros.trajectory.JointTrajectory.evaluate`, what the sim tracks), the torque
feed-forward its efforts interpolated linearly between the points.  Scheduled gains are
recomputed from ``M^-1`` at the reference every ``GAIN_PERIOD`` and held in between (the sim's
blocks of 10 steps of 0.2 ms).

**Friction** is smooth, so that the fixed-step integration has no events:
``f tanh(qdot / v_s)`` with ``v_s = f / (s kd)`` at the start shape (``s`` =
``ServoModel.friction_slope``, default 1: friction acts as at most the servo's own damping
again near rest) and as Coulomb's ``f sign(qdot)`` beyond ``v_s``.  A
real joint sticks below its breakaway torque instead (a deadband of ``f / kp`` in position);
the smooth law lets it creep there.  The effort clamp is evaluated per stage (continuous, no
events either).

**Integration**: classical RK4 on ``(q, v)`` with a fixed step set from the stiffest servo mode
(the eigenvalues of the linearised servo ``[[0, I], [-M_red^-1 K, -M_red^-1 D]]`` at a few
reference shapes), ``dt = STABILITY / max |lambda|``, at most ``MAX_STEP``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError
from gauge_ros.planning.holonomy import base_rotations
from gauge_ros.planning.servo_model import (
    ServoModel,
    check_servo,
    explicit_gains,
    scheduled_gains,
)
from gauge_ros.trajectory import JointTrajectory

#: s: scheduled gains are recomputed at the reference this often and held in between
GAIN_PERIOD = 2e-3
#: RK4 step: this over the largest servo eigenvalue (RK4 is stable to ~2.8 on the real axis,
#: ~2.6 for the critically damped modes)
STABILITY = 2.4
#: s: the largest RK4 step
MAX_STEP = 2e-3
#: s: the executed joints are handed to the gauge core at this spacing (or every step)
SAMPLE_PERIOD = 2e-3


class Tracking(NamedTuple):
    """The predicted executed motion (:func:`predict_tracking`)."""

    t: FloatArray  # (K,) s, from the trajectory's start to its end plus the settle time
    Q: FloatArray  # (K, n) executed joint positions
    V: FloatArray  # (K, n) executed joint velocities
    rotation: FloatArray  # 3x3 base rotation at t[-1] (start base frame)
    peak_tracking_error: float  # max |q_ref - q| over joints and time (rad or m)
    peak_tracking_joint: str
    saturation: float  # share of RK4 stages with some joint at its effort clamp
    step: float  # the RK4 step (s)


class _Robot:
    """The planner's model as the forward dynamics needs it: Pinocchio model and data with
    zero gravity, the configuration of a shape, the joint-space inverse inertia."""

    def __init__(self, model: Any) -> None:
        import pinocchio as pin  # noqa: PLC0415 - heavy; loaded by the servo-aware aim only

        self.pin = pin
        self.model = model
        pm = pin.Model(model.pin_model)
        pm.gravity.linear = np.zeros(3)
        self.pm, self.data = pm, pm.createData()
        self.n = int(model.n)
        if pm.nv != 6 + self.n:
            raise BadInputError(
                f'servo prediction: {pm.nv - 6} velocity coordinates for {self.n} joints '
                '(a joint with more than one coordinate)'
            )
        self.fast = bool(getattr(model, '_ref_plain', False) and getattr(model, '_q_tail', False))
        self._qp = np.zeros(pm.nq)
        self._qp[6] = 1.0

    def configuration(self, q: FloatArray) -> FloatArray:
        """Pinocchio configuration of shape q, base at the identity."""
        if self.fast:
            self._qp[7:] = q
            return self._qp
        out: FloatArray = self.model.pin_configuration(q)
        return out

    def inverse_inertia(self, q: FloatArray) -> FloatArray:
        """The joint block of ``M^-1`` at shape q."""
        Minv = np.array(self.pin.computeMinverse(self.pm, self.data, self.configuration(q)))
        Minv = np.triu(Minv) + np.triu(Minv, 1).T
        out: FloatArray = Minv[6:, 6:]
        return out

    def apparent_inertia(self, q: FloatArray) -> FloatArray:
        """``1 / (M^-1)_ii`` at shape q (the sim's gain basis; Pinocchio fills the upper
        triangle of M^-1, the diagonal included)."""
        Minv = self.pin.computeMinverse(self.pm, self.data, self.configuration(q))
        out: FloatArray = 1.0 / np.diagonal(Minv)[6:]
        return out


def _reference(traj: JointTrajectory, names: list[str], q0: FloatArray, t: Any) -> Any:
    """``(q_ref, qdot_ref, tau_ff or None)`` (len(t), n): the trajectory's joints from its
    interpolation, the others held at ``q0``; tau_ff linear between the points."""
    cols = [names.index(j) for j in traj.joint_names]
    Q = np.tile(q0, (len(t), 1))
    V = np.zeros_like(Q)
    tq, tqd, _ = traj.evaluate(t)
    Q[:, cols], V[:, cols] = tq, tqd
    E = None
    if traj.efforts is not None:
        E = np.zeros_like(Q)
        for c, e in zip(cols, np.asarray(traj.efforts).T, strict=True):
            E[:, c] = np.interp(t, traj.times, e)
    return Q, V, E


def _step_size(
    robot: _Robot,
    servo: ServoModel,
    Qr: FloatArray,
    damping: FloatArray,
    friction: FloatArray,
    fixed: Any,
) -> float:
    """The RK4 step from the stiffest linearised servo mode at a few reference shapes."""
    n = robot.n
    lam = 0.0
    for q in Qr[np.linspace(0, len(Qr) - 1, 6).astype(int)]:
        Mj = robot.inverse_inertia(q)
        m = 1.0 / np.diag(Mj)
        kp, kd = fixed if fixed is not None else scheduled_gains(servo, m)
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -Mj * kp[None, :]
        slope = np.where(friction > 0, servo.friction_slope * kd, 0.0)  # friction's slope at rest
        A[n:, n:] = -Mj * (kd + slope + damping)[None, :]
        lam = max(lam, float(np.max(np.abs(np.linalg.eigvals(A)))))
    return min(MAX_STEP, STABILITY / lam) if lam > 0 else MAX_STEP


def predict_tracking(model: Any, trajectory: JointTrajectory, servo: ServoModel) -> Tracking:
    """The joints and base rotation that ``trajectory`` executes through ``servo``.

    Args:
        model: a :class:`~gauge_ros.model.FreeFloatingModel` (Pinocchio model, URDF effort
            limits, damping and friction, ``connection``).
        trajectory: the plan's trajectory (its first point is the start, at rest).
        servo: the servo law.

    Returns:
        The executed motion from the first point to the last plus ``servo.settle_time``, and
        the base rotation it ends with (module docstring).

    Raises:
        BadInputError: a bad servo law, a model without Pinocchio dynamics, or a prediction
            that diverges.
    """
    if getattr(model, 'pin_model', None) is None:
        raise BadInputError('servo-aware aim needs a FreeFloatingModel (Pinocchio dynamics)')
    names = list(model.joint_names)
    check_servo(servo, len(names))
    robot = _Robot(model)
    pin, pm, data, n = robot.pin, robot.pm, robot.data, robot.n
    eff = np.asarray(model.effort_limit, dtype=float).reshape(n)
    if not servo.effort_clamp:
        eff = np.full(n, np.inf)
    damp = np.asarray(model.joint_damping, dtype=float).reshape(n)
    fric = np.asarray(model.joint_friction, dtype=float).reshape(n)
    if not servo.friction:
        damp, fric = np.zeros(n), np.zeros(n)
    t0 = float(trajectory.times[0])
    t_end = float(trajectory.times[-1]) + float(servo.settle_time)
    q_start = np.asarray(model.neutral(), dtype=float).reshape(n)
    q_start = _reference(trajectory, names, q_start, np.array([t0]))[0][0]

    m0 = robot.apparent_inertia(q_start)
    fixed = explicit_gains(servo, m0)
    if fixed is None and not servo.gain_schedule:
        fixed = scheduled_gains(servo, m0)
    probe = _reference(trajectory, names, q_start, np.linspace(t0, t_end, 6, dtype=float))[0]
    kd0 = fixed[1] if fixed is not None else scheduled_gains(servo, m0)[1]
    dt = _step_size(robot, servo, probe, damp, fric, fixed)
    N = max(1, int(np.ceil((t_end - t0) / dt)))
    dt = (t_end - t0) / N
    # the reference on the half-step grid, the gains on the GAIN_PERIOD grid (block end values)
    th = t0 + 0.5 * dt * np.arange(2 * N + 1)
    Qr, Vr, Er = _reference(trajectory, names, q_start, th)
    if not servo.torque_feedforward:
        Er = None
    every = max(1, int(round(GAIN_PERIOD / dt)))
    if fixed is None:
        blocks = np.arange(0, N + every, every)
        Kp, Kd = np.empty((len(blocks), n)), np.empty((len(blocks), n))
        for b, kb in enumerate(blocks.tolist()):
            kk = min(2 * (kb + every), 2 * N)  # the block's end
            Kp[b], Kd[b] = scheduled_gains(servo, robot.apparent_inertia(Qr[kk]))
    vs = np.where(fric > 0, fric / np.maximum(servo.friction_slope * kd0, 1e-12), 1.0)

    tau = np.zeros(6 + n)
    sat_count = 0
    has_friction = bool(np.any(fric > 0))

    def accel(i: int, q: FloatArray, v: FloatArray, kp: FloatArray, kd: FloatArray) -> FloatArray:
        nonlocal sat_count
        vj = v[6:]
        u = kp * (Qr[i] - q) + kd * (Vr[i] - vj)
        if Er is not None:
            u = u + Er[i]
        uc = np.minimum(np.maximum(u, -eff), eff)
        if not np.array_equal(uc, u):
            sat_count += 1
        tau[6:] = uc - damp * vj
        if has_friction:
            tau[6:] -= fric * np.tanh(vj / vs)
        return np.asarray(pin.aba(pm, data, robot.configuration(q), v, tau))

    q = q_start.copy()
    v = np.zeros(6 + n)
    sample = max(1, int(round(SAMPLE_PERIOD / dt)))
    ks = list(range(0, N + 1, sample))
    if ks[-1] != N:
        ks.append(N)
    Qs, Vs = np.empty((len(ks), n)), np.empty((len(ks), n))
    Qs[0], Vs[0] = q, 0.0
    j = 1
    peak = np.zeros(n)
    for k in range(N):
        if fixed is None:
            kp, kd = Kp[k // every], Kd[k // every]
        else:
            kp, kd = fixed
        i0 = 2 * k
        a1 = accel(i0, q, v, kp, kd)
        v2 = v + 0.5 * dt * a1
        a2 = accel(i0 + 1, q + 0.5 * dt * v[6:], v2, kp, kd)
        v3 = v + 0.5 * dt * a2
        a3 = accel(i0 + 1, q + 0.5 * dt * v2[6:], v3, kp, kd)
        v4 = v + dt * a3
        a4 = accel(i0 + 2, q + dt * v3[6:], v4, kp, kd)
        q = q + dt / 6.0 * (v[6:] + 2.0 * v2[6:] + 2.0 * v3[6:] + v4[6:])
        v = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        np.maximum(peak, np.abs(Qr[i0 + 2] - q), out=peak)
        if j < len(ks) and k + 1 == ks[j]:
            Qs[j], Vs[j] = q, v[6:]
            j += 1
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
        raise BadInputError('servo prediction diverged (NaN state): check the servo gains')
    ts = t0 + dt * np.asarray(ks, dtype=float)
    R = base_rotations(model, ts - t0, Qs, Vs, np.zeros(3))[-1]
    worst = int(np.argmax(peak))
    return Tracking(
        ts, Qs, Vs, np.asarray(R, dtype=float), float(peak[worst]), names[worst],
        sat_count / (4.0 * N), dt,
    )  # fmt: skip
