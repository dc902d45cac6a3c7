"""Why the hextilt's open-loop reorient misses (test_nodes_reorient_closed_loop.py): its URDF joint
friction (0.1 N m) and effort limits (0.3-1 N m) against a 0.4 kg payload the URDF lacks.

The planner's 10 deg yaw plan (default objective, nominal URDF, 6 s) executed in the honest
MuJoCo sim (effort clamp, URDF damping and friction kept): without the payload it ends 0.13 deg
from the target (friction and servo lag cost that little; the servo torques stay below the
clamp), with it 4.17 deg, and 4.08 deg with the payload and ideal servos (no friction, no
clamp, 100 Hz).  So the miss is the model error in the holonomy (paper Sec. "Gauge Symmetry
and Gauge Field": the payload changes I^S and the gauge potential Omega), which only measuring
closes; friction compensation in the servos could win at most the 0.09 deg between the last
two.  (While the search returned the all-joint plan whenever it fitted, without comparing the
pair guess's: 0.36, 6.58 and 6.27 deg.)  The test asserts 0.3 deg for each of those two."""

import math

import numpy as np
import pytest

from gauge_ros.gauge import so3
from gauge_ros.model.robot import FreeFloatingModel
from gauge_ros.model.robots import resolve_robot
from gauge_ros.planning import plan_attitude
from gauge_ros.sim import FreeFloatingSim

PAYLOAD = ('hextilt__base_link', 0.4, (0.12, 0.06, 0.04))


@pytest.fixture(scope='module')
def hextilt():
    xml = resolve_robot('hextilt').read_text(encoding='utf-8')  # a pinned dependency: no skip

    model = FreeFloatingModel.from_urdf_string(xml)
    R_goal = so3.rotation_about([0, 0, 1], math.radians(10.0))
    plan = plan_attitude(model, so3.quat_from_matrix(R_goal), 6.0, start=model.neutral())
    return xml, plan, R_goal


def _execute(xml, plan, R_goal, **sim_kwargs):
    """(error deg from the goal at rest, peak |servo torque| / URDF effort) of the plan."""
    sim = FreeFloatingSim(xml, **sim_kwargs)
    R0 = sim.base_rotation()
    sim.set_trajectory(plan.trajectory)
    peak = 0.0
    while sim.time < plan.duration + 0.5:
        sim.step(50)
        peak = max(peak, float(np.max(np.abs(sim.joint_efforts()) / sim.effort_limit)))
    return math.degrees(so3.angle_between(R0.T @ sim.base_rotation(), R_goal)), peak


def test_hextilt_open_loop_miss_is_the_payload_not_the_friction(hextilt):
    xml, plan, R_goal = hextilt
    err_nominal, peak = _execute(xml, plan, R_goal)
    err_payload, _ = _execute(xml, plan, R_goal, payload=PAYLOAD)
    err_ideal, _ = _execute(
        xml,
        plan,
        R_goal,
        payload=PAYLOAD,
        effort_limits=False,
        joint_friction=0.0,
        joint_damping=0.0,
        servo_frequency=100.0,
    )
    print(
        f'hextilt 10 deg yaw open loop: honest sim {err_nominal:.3f} deg (peak servo torque '
        f'{100 * peak:.0f} % of the URDF effort), with the unknown payload {err_payload:.3f} deg, '
        f'payload and ideal servos {err_ideal:.3f} deg'
    )
    # the clamp is not reached: the friction is overcome by the PD servo
    assert peak < 1.0
    assert err_payload > 3.0
    assert err_nominal < 0.3
    # friction, damping, clamp and servo lag together change the payload case by little
    assert abs(err_payload - err_ideal) < 0.3
