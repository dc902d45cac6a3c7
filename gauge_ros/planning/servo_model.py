"""The servo law a trajectory is executed through, as the planner is told it.

A :class:`ServoModel` is what the servo-aware aim (:mod:`gauge_ros.planning.servo_aim`)
predicts the executed motion with: per joint

``tau_i = clamp(kp_i (q_ref - q) + kd_i (qdot_ref - qdot) [+ tau_ff], +-effort_limit_i)``

(a PD on the reference with velocity feed-forward, optionally the trajectory's effort as torque
feed-forward), with the URDF's viscous damping ``b qdot`` and Coulomb friction acting on the
joint besides it.  The gains are either

* the gauge_ros sim's rule (:class:`~gauge_ros.sim.mujoco_sim.FreeFloatingSim`):
  ``m_i = 1 / (M^-1)_ii`` (M the free-floating joint-space inertia, base included),
  ``kp_i = m_i wn^2``, ``kd_i = 2 zeta m_i wn``, ``wn = 2 pi frequency``, rescheduled at the
  reference as the robot moves (``gain_schedule``) or fixed at the start shape; or
* explicit per-joint ``kp`` / ``kd``, as a joint_trajectory_controller's PID gains ``p`` and
  ``d`` with velocity feed-forward (``ff_velocity_scale`` 1 times ``d``, i.e.
  ``d (qdot_ref - qdot)``).

No ROS and no MuJoCo here: the law is evaluated on the planner's own Pinocchio model.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError

#: the sim's servo natural frequency (Hz) and damping ratio
SIM_SERVO_FREQUENCY = 20.0
SIM_SERVO_DAMPING_RATIO = 1.0


@dataclass(frozen=True)
class ServoModel:
    """A joint servo law (module docstring) and how the aim uses it.

    Attributes:
        frequency: Hz, the natural frequency ``wn / 2 pi`` of the sim's gain rule (ignored
            where ``kp`` is given).
        damping_ratio: zeta of the sim's gain rule (ignored where ``kd`` is given).
        gain_schedule: the sim's rule: recompute the gains at the reference as it moves
            (default, as the sim); False: the gains of the start shape throughout.
        kp: explicit stiffness per joint (N m/rad or N/m), in the model's joint order, or
            None (the sim's rule).
        kd: explicit damping per joint (N m s/rad), or None (the sim's rule; with ``kp`` given
            and ``kd`` not: ``2 zeta sqrt(kp m_i)`` at the start shape).
        torque_feedforward: the servo adds the trajectory's effort (the free-floating inverse
            dynamics plus the URDF damping that every point carries) to its PD; False: PD with
            velocity feed-forward only.
        effort_clamp: the servo torque is clamped at the URDF ``<limit effort>``.
        friction: the URDF ``<dynamics damping friction>`` act on the joints.
        friction_slope: the smooth Coulomb friction ``f tanh(qdot / v_s)`` has the slope
            ``f / v_s = friction_slope * kd`` at rest (:mod:`gauge_ros.planning.tracking`):
            larger is closer to Coulomb's ``f sign(qdot)`` and stiffer to integrate.
        settle_time: s after the trajectory's end that the prediction runs on (the servo
            catches up; the base stops when the joints do).
        max_iterations: aim iterations at most (each replans and predicts once more).
    """

    frequency: float = SIM_SERVO_FREQUENCY
    damping_ratio: float = SIM_SERVO_DAMPING_RATIO
    gain_schedule: bool = True
    kp: Sequence[float] | None = None
    kd: Sequence[float] | None = None
    torque_feedforward: bool = False
    effort_clamp: bool = True
    friction: bool = True
    friction_slope: float = 1.0
    settle_time: float = 0.5
    max_iterations: int = 5

    @property
    def wn(self) -> float:
        """rad/s: ``2 pi frequency``."""
        return 2.0 * math.pi * float(self.frequency)

    def describe(self) -> str:
        """One line: the law as the plan reports it."""
        if self.kp is not None:
            gains = 'explicit kp/kd'
        else:
            sched = 'scheduled' if self.gain_schedule else 'fixed at the start'
            gains = f'{self.frequency:g} Hz, zeta {self.damping_ratio:g} ({sched})'
        ff = ' + torque feed-forward' if self.torque_feedforward else ''
        return f'PD + velocity feed-forward{ff}, {gains}'


def check_servo(servo: ServoModel, n: int) -> None:
    """Refuse a servo law that cannot be simulated, in one line naming the parameter.

    Args:
        servo: the law.
        n: the model's joints.

    Raises:
        BadInputError: a frequency or damping ratio that is not a positive finite number, a
            ``kp`` / ``kd`` of the wrong length or with a negative or non-finite entry, a
            settle time < 0 or an iteration count < 1.
    """
    if not isinstance(servo, ServoModel):
        raise BadInputError(f'servo: expected a ServoModel, got {type(servo).__name__}')
    for name in ('frequency', 'damping_ratio', 'friction_slope'):
        v = getattr(servo, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise BadInputError(f'servo {name} must be a positive number, got {v!r}')
    if not (math.isfinite(servo.settle_time) and servo.settle_time >= 0):
        raise BadInputError(f'servo settle_time must be >= 0 s, got {servo.settle_time!r}')
    if int(servo.max_iterations) < 1:
        raise BadInputError(f'servo max_iterations must be >= 1, got {servo.max_iterations!r}')
    if servo.kd is not None and servo.kp is None:
        raise BadInputError('servo kd given without kp (explicit gains need kp)')
    for name, pos in (('kp', True), ('kd', False)):
        g = getattr(servo, name)
        if g is None:
            continue
        a = _gain_vector(g, name)
        if a.shape != (n,):
            raise BadInputError(f'servo {name}: {a.size} values for {n} joints')
        if not np.all(np.isfinite(a)) or np.any(a < 0) or (pos and np.any(a <= 0)):
            rule = '> 0' if pos else '>= 0'
            raise BadInputError(f'servo {name}: every value must be finite and {rule}')


def _gain_vector(g: Sequence[float], name: str) -> FloatArray:
    try:
        return np.asarray(g, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise BadInputError(f'servo {name}: not a list of numbers') from None


def explicit_gains(servo: ServoModel, m_start: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """``(kp, kd)`` (n,) of explicit gains, or None for the sim's rule.

    Args:
        servo: the law (checked by :func:`check_servo`).
        m_start: ``1 / (M^-1)_ii`` at the start shape (n,), for a ``kd`` left out.

    Returns:
        The gains, or None where ``kp`` is not given.
    """
    if servo.kp is None:
        return None
    kp = _gain_vector(servo.kp, 'kp')
    if servo.kd is not None:
        kd = _gain_vector(servo.kd, 'kd')
    else:
        kd = 2.0 * servo.damping_ratio * np.sqrt(kp * m_start)
    return kp, kd


def scheduled_gains(servo: ServoModel, m_app: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The sim's rule ``kp = m wn^2``, ``kd = 2 zeta m wn`` for apparent inertias ``m_app``.

    Args:
        servo: the law.
        m_app: ``1 / (M^-1)_ii`` (..., n).

    Returns:
        ``(kp, kd)`` of the shape of ``m_app``.
    """
    wn = servo.wn
    return m_app * wn * wn, 2.0 * servo.damping_ratio * m_app * wn
