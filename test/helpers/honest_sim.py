"""Bundled robot models cached per process, and a plan executed in the honest simulator
(servo torques clamped at the URDF effort limits, URDF damping and friction kept); shared by
the planning tests."""

from __future__ import annotations

import math

import numpy as np

from gauge_ros.gauge import so3
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.sim import FreeFloatingSim

__all__ = ["model", "run_in_honest_sim"]

_MODELS: dict[str, FreeFloatingModel] = {}


def model(name: str) -> FreeFloatingModel:
    """The bundled robot ``name`` read from its URDF, built once per process."""
    if name not in _MODELS:
        _MODELS[name] = FreeFloatingModel.from_urdf_file(resolve_robot(name))
    return _MODELS[name]


def run_in_honest_sim(m: FreeFloatingModel, plan, settle: float = 0.5) -> float:
    """Execute ``plan`` in the honest sim and measure where the base ends.

    Checks first that the sim is the honest one: its effort limits and joint friction are the
    model's (URDF) values.

    Args:
        m: the model the plan was made for.
        plan: an ``AttitudePlan`` (its ``trajectory`` and ``target_rotation`` are used).
        settle: seconds simulated after the trajectory's end.

    Returns:
        The angle (deg) between the sim's base attitude at ``duration + settle`` and the
        plan's target rotation.
    """
    traj = plan.trajectory
    sim = FreeFloatingSim(m.urdf_xml, initial_positions=traj.positions[0])
    # the sim is the honest one: clamped servos, URDF damping and friction
    np.testing.assert_array_equal(
        sim.effort_limit, np.where(np.isinf(m.effort_limit), np.inf, m.effort_limit)
    )
    np.testing.assert_array_equal(sim.joint_friction, m.joint_friction)
    sim.set_trajectory(traj)
    sim.run_until(traj.duration + settle)
    R_sim = so3.matrix_from_quat(sim.base_pose()[1])
    return math.degrees(so3.angle_between(R_sim, plan.target_rotation))
