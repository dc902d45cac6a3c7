"""What a plan returns: :class:`AttitudePlan` and the loops of its guess, :class:`LoopSpec`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gauge_ros._typing import FloatArray
from gauge_ros.gauge import so3
from gauge_ros.planning.path import ShapePath
from gauge_ros.trajectory import JointTrajectory


@dataclass
class LoopSpec:
    """A loop of the curvature guess: pair of joints, how many loops, signed area each."""

    joints: tuple[str, str]
    loops: int
    area: float  # signed area per loop in (q_a, q_b), rad^2 (CCW > 0)
    curvature: tuple[float, ...]  # F_ab at the start shape (3,)
    achieved_area: float = float('nan')  # signed area enclosed by the final plan (all loops)

    def describe(self) -> str:
        """One line: the pair, the loops, their area and the curvature."""
        a, b = self.joints
        return (
            f'{self.loops} loop(s) in ({a}, {b}), area {self.area:+.4g} rad^2 each '
            f'(final path {self.achieved_area:+.4g} rad^2 total), '
            f'|F| = {np.linalg.norm(self.curvature):.3g}'
        )


@dataclass
class AttitudePlan:
    """Result of :func:`gauge_ros.planning.plan_attitude`."""

    trajectory: JointTrajectory  # all model joints
    target_rotation: FloatArray  # 3x3
    predicted_rotation: FloatArray  # 3x3, gauge core along the trajectory
    predicted_error: float  # rad
    planning_time: float  # s
    moved_joints: list[str]
    loops: list[LoopSpec] = field(default_factory=list)
    iterations: int = 0
    integrator: str = ''
    internal_error: float = float('nan')
    peak_velocity_ratio: float = 0.0  # max |qdot| / velocity limit over moved joints
    loop_closure: float = 0.0  # max |q(T) - q(0)| (return to start) or |q(T) - q_final|
    path: ShapePath | None = None
    duration: float = 0.0
    peak_acceleration_ratio: float = 0.0  # max |qddot| / acceleration limit (0: no limit)
    peak_effort_ratio: float = 0.0  # max servo torque / URDF effort limit over moved joints
    peak_effort: float = 0.0  # N m (N): the servo torque of that peak
    peak_effort_joint: str = ''
    effort_integral: float = 0.0  # int |tau|^2 dt of the servo torques, N^2 m^2 s
    shortest_duration: float = 0.0  # s: this path meets every limit at any duration >= this
    design_duration: float = 0.0  # s: the duration the path was refined at (time scaling)
    limiting: str = ''  # the limit that fixes shortest_duration
    # the servo-aware aim (gauge_ros.planning.servo_aim; empty / nan without a servo law)
    servo: str = ''  # the servo law the execution was predicted through
    executed_rotation: FloatArray | None = None  # 3x3, predicted through the servo
    executed_error: float = float('nan')  # rad, executed_rotation against target_rotation
    unaimed_executed_error: float = float('nan')  # rad, the same for the unaimed plan
    aim_iterations: int = 0  # replans at an aimed target
    aim_converged: bool = False  # executed_error within PlanOptions.aim_tolerance
    aim_note: str = ''  # why the aim stopped
    peak_tracking_error: float = 0.0  # max |q_ref - q| of the predicted execution (rad or m)
    peak_tracking_joint: str = ''

    @property
    def predicted_quaternion(self) -> FloatArray:
        """The predicted rotation as a (w, x, y, z) quaternion."""
        return np.asarray(so3.quat_from_matrix(self.predicted_rotation), dtype=float)

    @property
    def predicted_error_deg(self) -> float:
        """The predicted error in degrees."""
        return math.degrees(self.predicted_error)

    def to_dict(self) -> dict[str, Any]:
        """plan.json layout."""
        d = self.trajectory.to_dict()
        d['predicted_rotation_wxyz'] = [float(x) for x in self.predicted_quaternion]
        d['predicted_error_deg'] = float(self.predicted_error_deg)
        d['planning_time_s'] = float(self.planning_time)
        d['duration_s'] = float(self.duration)
        d['peak_velocity_ratio'] = float(self.peak_velocity_ratio)
        d['peak_acceleration_ratio'] = float(self.peak_acceleration_ratio)
        d['peak_effort_ratio'] = float(self.peak_effort_ratio)
        d['peak_effort_joint'] = self.peak_effort_joint
        d['effort_integral'] = float(self.effort_integral)
        d['shortest_duration_s'] = float(self.shortest_duration)
        d['clock'] = self.clock
        if self.servo:
            assert self.executed_rotation is not None  # set with the servo
            d['servo'] = self.servo
            d['executed_rotation_wxyz'] = [
                float(x) for x in so3.quat_from_matrix(self.executed_rotation)
            ]
            d['executed_error_deg'] = math.degrees(self.executed_error)
            d['unaimed_executed_error_deg'] = math.degrees(self.unaimed_executed_error)
            d['aim_iterations'] = int(self.aim_iterations)
            d['aim_converged'] = bool(self.aim_converged)
            d['aim_note'] = self.aim_note
        return d

    def servo_line(self) -> str:
        """One line on the servo-aware aim ('' without a servo law)."""
        if not self.servo:
            return ''
        state = 'converged' if self.aim_converged else 'NOT converged'
        return (
            f'executed through the servo ({self.servo}): error '
            f'{math.degrees(self.executed_error):.3g} deg predicted (unaimed plan '
            f'{math.degrees(self.unaimed_executed_error):.3g} deg), {self.aim_iterations} aim '
            f'iteration(s), {state}: {self.aim_note}; peak tracking error '
            f'{math.degrees(self.peak_tracking_error):.3g} deg ({self.peak_tracking_joint})'
        )

    @property
    def clock(self) -> str:
        """The clock the path runs on: ``minimum jerk``, or ``plateau (ramp r)`` where the
        planner re-timed the path or refined it for that clock (:mod:`gauge_ros.planning.
        planner`, step 5)."""
        return self.path.clock_name if self.path is not None else 'minimum jerk'

    def summary(self) -> str:
        """The plan in a few lines (what ``gauge-ros plan`` prints)."""
        lines = [f'moved joints: {", ".join(self.moved_joints)}']
        lines += ['  ' + lp.describe() for lp in self.loops]
        rv = so3.log(self.predicted_rotation)
        lines.append(
            f'predicted rotation (wxyz): {np.array2string(self.predicted_quaternion, precision=6)} '
            f'= {math.degrees(np.linalg.norm(rv)):.4f} deg about '
            f'{np.array2string(rv / max(float(np.linalg.norm(rv)), 1e-300), precision=4)}'
        )
        aimed = ', ideal tracking of the aimed plan' if self.servo else ''
        lines.append(
            f'predicted error: {self.predicted_error_deg:.3g} deg ({self.integrator}{aimed})'
        )
        lines.append(
            f'peak joint velocity: {100 * self.peak_velocity_ratio:.1f} % of the limit, '
            f'loop closure {self.loop_closure:.1e}'
        )
        if self.peak_effort_joint:
            lines.append(
                f'peak effort: {100 * self.peak_effort_ratio:.1f} % of the limit '
                f'({self.peak_effort_joint}, {self.peak_effort:.3g} N m incl. damping, friction); '
                f'int tau^2 dt = {self.effort_integral:.4g} N^2 m^2 s'
            )
        if self.peak_acceleration_ratio > 0:
            lines.append(
                f'peak acceleration: {100 * self.peak_acceleration_ratio:.1f} % of the limit'
            )
        if self.shortest_duration > 0 and math.isfinite(self.shortest_duration):
            scaled = (
                f'; refined at {self.design_duration:.3g} s and time-scaled'
                if abs(self.design_duration - self.duration) > 1e-12
                else ''
            )
            lines.append(
                f'shortest duration of this path: {self.shortest_duration:.3g} s '
                f'(limit: {self.limiting}){scaled}; clock: {self.clock}'
            )
        if self.servo:
            lines.append(self.servo_line())
        lines.append(f'planning time: {self.planning_time:.3f} s ({self.iterations} iterations)')
        return '\n'.join(lines)
