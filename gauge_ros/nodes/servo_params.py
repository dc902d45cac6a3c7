"""The planner node's servo parameters: the servo law its plans are aimed through.

``servo_model`` picks the law (:class:`~gauge_ros.planning.servo_model.ServoModel`) that the
planner predicts the executed rotation with (:mod:`gauge_ros.planning.servo_aim`):

* ``none`` (the default of a bare planner): ideal tracking, the plan as without a servo law;
* ``sim``: the gauge_ros sim's gain rule, ``kp_i = m_i wn^2``, ``kd_i = 2 zeta m_i wn`` with
  ``m_i = 1/(M^-1)_ii``, ``wn = 2 pi servo_frequency``, ``zeta = servo_damping_ratio``,
  rescheduled at the reference (``servo_gain_schedule``).  ``gauge-ros launch sim`` sets this
  with the sim's frequency and its inverse-dynamics torque feed-forward;
* ``pid``: a joint_trajectory_controller PID with velocity feed-forward: ``servo_kp`` and
  ``servo_kd`` per joint (its ``gains.<joint>.p`` and ``.d``; in the model's joint order, or
  one value for every joint; ``servo_kd`` [] = critical damping at the start shape).

``servo_torque_feedforward``: the servo adds the trajectory's effort (true where the
controller has an effort interface and ``send_effort`` is on, and in our sim).  The aim stops
after ``aim_iterations`` replans or at ``aim_tolerance`` deg of predicted executed error.  All
live: the next plan uses the new values.
"""

from __future__ import annotations

import math
from typing import Any

from gauge_ros.errors import BadInputError
from gauge_ros.nodes.params import ParamSpec
from gauge_ros.planning.servo_model import SIM_SERVO_DAMPING_RATIO, SIM_SERVO_FREQUENCY, ServoModel


def _finite_list(value: list) -> str | None:
    if not all(math.isfinite(float(v)) and float(v) >= 0 for v in value):
        return f'need finite numbers >= 0 (or []), got {list(value)}'
    return None


#: the servo parameters (:class:`ServoParams` holds their values)
SERVO_PARAMS = (
    ParamSpec(
        'servo_model',
        'none',
        'the servo law plans are aimed through: none (ideal tracking), sim (the gauge_ros '
        "sim's gain rule) or pid (servo_kp / servo_kd, a joint_trajectory_controller PID with "
        'velocity feed-forward)',
        choices=('none', 'sim', 'pid'),
        attr='kind',
    ),
    ParamSpec(
        'servo_frequency',
        SIM_SERVO_FREQUENCY,
        'Hz: servo_model sim, the natural frequency wn / 2 pi of the gain rule',
        range=(1e-3, 1e4),
        attr='frequency',
    ),
    ParamSpec(
        'servo_damping_ratio',
        SIM_SERVO_DAMPING_RATIO,
        'servo_model sim: zeta of the gain rule (pid: of the kd that servo_kd [] implies)',
        range=(1e-3, 100.0),
        attr='damping_ratio',
    ),
    ParamSpec(
        'servo_gain_schedule',
        True,
        'servo_model sim: gains rescheduled at the reference (false: fixed at the start shape)',
        attr='gain_schedule',
    ),
    ParamSpec(
        'servo_kp',
        description='servo_model pid: p gain per joint (model joint order) or one for all',
        check=_finite_list,
        list_kind='double',
        attr='kp',
    ),
    ParamSpec(
        'servo_kd',
        description='servo_model pid: d gain per joint or one for all; [] = critical damping',
        check=_finite_list,
        list_kind='double',
        attr='kd',
    ),
    ParamSpec(
        'servo_torque_feedforward',
        False,
        "the servo adds the trajectory's effort (inverse dynamics + damping) to its PD",
        attr='torque_feedforward',
    ),
    ParamSpec(
        'aim_iterations',
        5,
        'servo-aware aim: replans at an aimed target at most',
        range=(1, 50),
        attr='iterations',
    ),
    ParamSpec(
        'aim_tolerance',
        0.005,
        'deg: the servo-aware aim stops at this predicted executed error',
        range=(1e-9, 10.0),
        attr='tolerance_deg',
    ),
)


class ServoParams:
    """The values of :data:`SERVO_PARAMS` (set by ``declare_table(node, SERVO_PARAMS, this)``)."""

    kind: str = 'none'
    frequency: float = SIM_SERVO_FREQUENCY
    damping_ratio: float = SIM_SERVO_DAMPING_RATIO
    gain_schedule: bool = True
    kp: list[float]
    kd: list[float]
    torque_feedforward: bool = False
    iterations: int = 5
    tolerance_deg: float = 0.005

    def __init__(self) -> None:
        self.kp, self.kd = [], []

    def options(self, n: int) -> dict[str, Any]:
        """``PlanOptions`` overrides for a model of ``n`` joints: ``servo`` (None for
        ``none``) and ``aim_tolerance``; a bad pid gain list is refused by the planner in one
        line.

        Raises:
            BadInputError: ``pid`` without ``servo_kp``.
        """
        if self.kind == 'none':
            return {'servo': None}
        kp = kd = None
        if self.kind == 'pid':
            kp = [float(v) for v in self.kp] * (n if len(self.kp) == 1 else 1)
            kd = [float(v) for v in self.kd] * (n if len(self.kd) == 1 else 1) or None
            if not kp:
                raise BadInputError('servo_model pid needs servo_kp (one gain per joint)')
        servo = ServoModel(
            frequency=self.frequency,
            damping_ratio=self.damping_ratio,
            gain_schedule=self.gain_schedule,
            kp=kp,
            kd=kd,
            torque_feedforward=self.torque_feedforward,
            max_iterations=self.iterations,
        )
        return {'servo': servo, 'aim_tolerance': math.radians(self.tolerance_deg)}
