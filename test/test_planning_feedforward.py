"""Plans a servo can follow (issue 23 item 4): the effort margin and the feed-forward.

Every trajectory point carries the plan's accelerations and the joint torques the servos must
give (free-floating inverse dynamics along the plan, base free, no external wrench, plus the
URDF damping; :func:`gauge_ros.planning.request.servo_torques`).  The oracle is Pinocchio on a
model built here from the URDF, by another route than the planner's ``crba`` +
``nonLinearEffects`` elimination: the base twist from the centroidal momentum map (zero linear
momentum, angular momentum ``R^T L``), the torques by inverting the articulated-body algorithm
(ABA is affine in the joint torques, base unactuated).  The accelerations are checked as the
time derivative of the velocities (central differences), the velocities as that of the
positions.  The effort margin bounds the planned servo torque, and a request that does not fit
within it is refused in one line naming it.
"""

import math

import numpy as np
import pinocchio as pin
import pytest
from helpers.honest_sim import model

from gauge_ros.errors import BadInputError, PlanningError
from gauge_ros.gauge import so3
from gauge_ros.planning import plan_attitude
from gauge_ros.planning.holonomy import base_rotations


def _oracle_torques(m, Q, V, A, Lb=None):
    """(N, n) joint torques + URDF damping by ABA inversion on a Pinocchio model of m's URDF."""
    pm = pin.buildModelFromXML(m.urdf_xml, pin.JointModelFreeFlyer())
    pm.gravity.linear = np.zeros(3)
    d = pm.createData()
    joints = [pm.joints[pm.getJointId(name)] for name in m.joint_names]
    iv = np.array([j.idx_v for j in joints])
    damping = np.asarray(pm.damping, dtype=float)[iv]
    out = np.empty_like(Q)
    for k in range(len(Q)):
        qp = pin.neutral(pm)  # the base at the identity
        v = np.zeros(pm.nv)
        for i, j in enumerate(joints):
            if j.nq == 2:  # continuous joint: (cos, sin)
                qp[j.idx_q : j.idx_q + 2] = math.cos(Q[k, i]), math.sin(Q[k, i])
            else:
                qp[j.idx_q] = Q[k, i]
        v[iv] = V[k]
        Ag = pin.computeCentroidalMap(pm, d, qp)  # (6, nv): linear, angular about the CoM
        h = np.zeros(6)
        if Lb is not None:
            h[3:] = Lb[k]  # base axes = world axes with the base at the identity
        v[:6] = np.linalg.solve(Ag[:, :6], h - Ag[:, iv] @ V[k])
        b = pin.aba(pm, d, qp, v, np.zeros(pm.nv))[iv]
        cols = []
        for i in iv:
            e = np.zeros(pm.nv)
            e[i] = 1.0
            cols.append(pin.aba(pm, d, qp, v, e)[iv] - b)
        out[k] = np.linalg.solve(np.array(cols).T, A[k] - b) + damping * V[k]
    return out


@pytest.fixture(scope='module')
def hextilt_plan():
    """The hextilt's 10 deg yaw in 8 s (URDF damping 0.1 N m s), 250 points per second."""
    m = model('hextilt')
    R = so3.rotation_about([0, 0, 1], math.radians(10.0))
    plan = plan_attitude(m, R, 8.0, start=m.neutral(), rate_hz=250.0)
    return m, plan


def test_effort_is_free_floating_inverse_dynamics_plus_damping(hextilt_plan):
    m, plan = hextilt_plan
    tr = plan.trajectory
    assert tr.efforts is not None and tr.efforts.shape == tr.positions.shape
    k = np.arange(0, tr.num_points, 20)
    want = _oracle_torques(m, tr.positions[k], tr.velocities[k], tr.accelerations[k])
    scale = float(np.max(np.abs(want)))
    err = float(np.max(np.abs(tr.efforts[k] - want)))
    print(f'hextilt feed-forward: max |tau| {scale:.3g} N m, max error {err:.2e} N m')
    assert scale > 1e-3  # a real load
    assert err <= 1e-9 * scale
    # the damping term is in: without it the torques differ by b qdot (0.1 N m s here)
    damp = np.asarray(m.joint_damping)[None, :] * tr.velocities[k]
    assert np.max(np.abs(damp)) > 1e3 * err
    # and the plan's reported peak is this torque (plus friction) over the URDF effort limit
    ratio = (np.abs(tr.efforts) + np.asarray(m.joint_friction)) / np.asarray(m.effort_limit)
    assert np.max(ratio) == pytest.approx(plan.peak_effort_ratio, rel=0.02)


def test_accelerations_are_the_derivative_of_the_velocities(hextilt_plan):
    _, plan = hextilt_plan
    tr = plan.trajectory
    t, Q, V, A = tr.times, tr.positions, tr.velocities, tr.accelerations
    h = np.diff(t)
    assert np.allclose(h, h[0], rtol=1e-9)
    dV = (V[2:] - V[:-2]) / (2.0 * h[0])
    dQ = (Q[2:] - Q[:-2]) / (2.0 * h[0])
    a_scale, v_scale = float(np.max(np.abs(A))), float(np.max(np.abs(V)))
    print(
        f'central differences at {1 / h[0]:g} Hz: |dV/dt - A| {np.max(np.abs(dV - A[1:-1])):.2e}'
        f' of {a_scale:.3g}, |dQ/dt - V| {np.max(np.abs(dQ - V[1:-1])):.2e} of {v_scale:.3g}'
    )
    assert a_scale > 1e-3
    assert np.max(np.abs(dV - A[1:-1])) < 1e-3 * a_scale
    assert np.max(np.abs(dQ - V[1:-1])) < 1e-3 * v_scale
    assert not np.any(A[0]) and not np.any(A[-1]) and not np.any(V[0]) and not np.any(V[-1])


def test_effort_with_angular_momentum_carries_it():
    """The drone arm (a continuous joint) planned with L != 0: the torques are those of the
    base twist that carries ``R(t)^T L`` (R along the plan), not of zero momentum."""
    m = model('drone_arm')
    L = np.array([0.0, 0.0, 0.001])
    R = so3.rotation_about([1, 0, 0], math.radians(10.0))
    plan = plan_attitude(m, R, 6.0, angular_momentum=L, rate_hz=10.0)
    tr = plan.trajectory
    Rs = base_rotations(m, tr.times, tr.positions, tr.velocities, L)
    Lb = np.einsum('nji,j->ni', Rs, L)
    want = _oracle_torques(m, tr.positions, tr.velocities, tr.accelerations, Lb)
    zero_L = _oracle_torques(m, tr.positions, tr.velocities, tr.accelerations)
    scale = float(np.max(np.abs(want)))
    err = float(np.max(np.abs(tr.efforts - want)))
    print(f'drone arm with L: max |tau| {scale:.3g}, error {err:.2e}, L term '
          f'{np.max(np.abs(want - zero_L)):.3g}')  # fmt: skip
    assert err <= 1e-9 * scale
    assert np.max(np.abs(want - zero_L)) > 1e3 * err


def test_effort_margin_bounds_the_plan_and_a_refusal_names_it():
    m = model('hextilt')
    R = so3.rotation_about([0, 0, 1], math.radians(10.0))
    plan = plan_attitude(m, R, 8.0, start=m.neutral(), effort_margin=0.5)
    assert plan.peak_effort_ratio <= 0.5 * (1 + 1e-6)
    cat = model('falling_cat')
    q = so3.rotation_about([1, 0, 0], 0.2)
    with pytest.raises(PlanningError) as info:
        plan_attitude(cat, q, 0.5, start=np.zeros(cat.n), effort_margin=0.01)
    msg = str(info.value)
    assert '\n' not in msg and 'effort margin 0.01' in msg, msg
    ok = plan_attitude(cat, q, 0.5, start=np.zeros(cat.n), effort_margin=0.9)
    assert 0.01 < ok.peak_effort_ratio <= 0.9


@pytest.mark.parametrize('bad', [0.0, -0.2, 1.5, float('nan'), 'x'])
def test_effort_margin_outside_0_1_is_bad_input(bad):
    cat = model('falling_cat')
    with pytest.raises(BadInputError, match=r'effort_margin must be in \(0, 1\]|not a number'):
        plan_attitude(cat, so3.rotation_about([1, 0, 0], 0.2), 3.0, effort_margin=bad)
