"""Free-floating inverse dynamics (gauge_ros.model.dynamics) against MuJoCo's forward dynamics
of the same URDF: the torques Pinocchio says give the joint accelerations qdd (base free, zero
gravity, the momentum given) must give exactly qdd in MuJoCo, with another parser and another
rigid-body library."""

import mujoco
import numpy as np
import pytest

from gauge_ros.errors import BadInputError
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.sim import FreeFloatingSim


def _mujoco_joint_accelerations(sim, q, qd, tau, base_angular_velocity=None):
    sim.reset(q, qd, base_angular_velocity=base_angular_velocity)
    sim.set_servo_enabled(False)
    d = sim.data
    d.qfrc_applied[:] = 0.0
    d.qfrc_applied[sim._vadr] = tau
    mujoco.mj_forward(sim.model, d)
    return np.array(d.qacc[sim._vadr])


@pytest.mark.parametrize('robot', ['hextilt', 'g1', 'satellite_arm'])
def test_inverse_dynamics_matches_mujoco(robot):
    m = FreeFloatingModel.from_urdf_file(resolve_robot(robot))
    sim = FreeFloatingSim(m.urdf_xml, joint_damping=0.0, joint_friction=0.0, joint_limits=False)
    rng = np.random.default_rng(3)
    lo = np.where(np.isfinite(m.lower), m.lower, -1.0)
    hi = np.where(np.isfinite(m.upper), m.upper, 1.0)
    for spin in (None, np.array([0.2, -0.1, 0.3])):
        q = lo + (hi - lo) * rng.uniform(0.3, 0.7, m.n)
        qd, qdd = rng.normal(size=m.n), rng.normal(size=m.n)
        sim.reset(q, qd, base_angular_velocity=spin)
        L_body = sim.base_rotation().T @ sim.angular_momentum()
        tau = m.inverse_dynamics(q[None], qd[None], qdd[None], L_body[None])[0]
        acc = _mujoco_joint_accelerations(sim, q, qd, tau, spin)
        np.testing.assert_allclose(acc, qdd, atol=1e-5 * (1 + np.abs(qdd).max()))
        # and the torques are not trivially small (the check has teeth)
        assert np.abs(tau).max() > 1e-3


def test_urdf_effort_limits_and_bad_input():
    m = FreeFloatingModel.from_urdf_file(resolve_robot('g1'))
    i = m.joint_names.index('waist_pitch_joint')
    assert m.effort_limit[i] == 35.0  # URDF <limit effort="35">
    assert np.all(m.joint_damping == 0.0) and np.all(m.joint_friction == 0.0)
    with pytest.raises(BadInputError, match='inverse dynamics'):
        m.inverse_dynamics(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
