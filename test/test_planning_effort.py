"""Least-effort plans (gauge_ros.planning.effort, objective='effort').

Each effort plan is checked against references it does not use itself: the holonomy by the
gauge core's ``integrate_shape_path`` on a fine grid, the limits and int |tau|^2 dt by the
model's free-floating inverse dynamics (:mod:`gauge_ros.model.dynamics`) plus the URDF damping
and friction, densely along the trajectory a controller is sent, and the execution by the
independent MuJoCo simulator with honest servos (effort clamp, URDF damping and friction).
The comparison with an optimal-control peer (Crocoddyl, not a dependency of the package) is
``bench/plan.py --peer crocoddyl``, which prints each objective's int |tau|^2 dt as a ratio to
Crocoddyl's measured in the same run (issue 11's goal: within 1.2x).
"""

import json
import math

import numpy as np
import pytest
from geometry_msgs.msg import Quaternion
from helpers.honest_sim import model
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from gauge_ros.cli import main
from gauge_ros.errors import BadInputError, PlanningError
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import integrate_shape_path
from gauge_ros.nodes.planner import PlannerNode
from gauge_ros.planning import api, plan_attitude
from gauge_ros.planning import plan_attitude as plan_default
from gauge_ros.planning.effort_problem import EffortProblem
from gauge_ros.planning.feasibility import EFFORT_MARGIN, VELOCITY_MARGIN, acceleration_limits
from gauge_ros.planning.holonomy import holonomy_jacobian
from gauge_ros.planning.path import LoopBasis, ShapePath
from gauge_ros.planning.servo import ServoDynamics
from gauge_ros.sim import FreeFloatingSim

_PLANS: dict = {}


def effort_plan(name, rpy, T):
    """The effort-objective plan of a case (shared by the tests of this file)."""
    key = (name, rpy, T)
    if key not in _PLANS:
        _PLANS[key] = plan_attitude(
            model(name), so3.from_rpy(*np.radians(rpy)), T, objective='effort'
        )
    return _PLANS[key]


def servo_load(m, traj, N=1601):
    """(int |tau + b qdot|^2 dt, peak (|tau + b qdot| + friction) / effort limit) along the
    trajectory (cubic Hermite samples, accelerations by central differences of the velocity),
    from the model's inverse dynamics."""
    t = np.linspace(0.0, traj.duration, N)
    Q, V = traj.sample(t)
    A = np.gradient(V, t, axis=0)
    tau = m.inverse_dynamics(Q, V, A) + m.joint_damping * V
    sq = np.sum(tau * tau, axis=1)
    integral = float(np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(t)))
    need = np.abs(tau) + np.where(np.abs(V).max(axis=0) > 0, m.joint_friction, 0.0)
    return integral, float(np.max(need / m.effort_limit))


def holonomy_error(m, plan, N=4000):
    """Angle (rad) between the target and the base rotation of the plan's path, by the gauge
    core on N steps (not the planner's integrators)."""
    t = np.linspace(0.0, plan.duration, N + 1)
    Q, V, _ = plan.path.in_time(t, plan.duration)
    R = integrate_shape_path(m.connection, t, Q, V)[-1]
    return float(so3.angle_between(R, plan.target_rotation))


def sim_error_deg(m, plan, settle=0.5):
    traj = plan.trajectory
    sim = FreeFloatingSim(m.urdf_xml, initial_positions=traj.positions[0])
    sim.set_trajectory(traj)
    sim.run_until(traj.duration + settle)
    R = so3.matrix_from_quat(sim.base_pose()[1])
    return math.degrees(so3.angle_between(R, plan.target_rotation))


CASES = [
    # robot, roll/pitch/yaw deg, duration s (the Crocoddyl peer cases of bench/plan.py)
    ('hextilt', (0, 0, 10), 8.0),
    ('solo12', (0, 0, 30), 6.0),
    ('g1', (0, 45, 0), 10.0),
]


@pytest.mark.parametrize('name,rpy,T', CASES)
def test_effort_plan_is_exact_within_limits_and_cheaper(name, rpy, T):
    m = model(name)
    R = so3.from_rpy(*np.radians(rpy))
    base = plan_attitude(m, R, T)  # the default (velocity) objective
    plan = effort_plan(name, rpy, T)
    assert plan.path is not base.path
    # exact: the gauge core's holonomy of the path hits the target to the planner's tolerance
    assert holonomy_error(m, plan) < 1e-7
    assert plan.predicted_error < 1e-7
    traj = plan.trajectory
    # within every limit, densely along what a controller is sent
    t = np.linspace(0.0, traj.duration, 4001)
    Q, V = traj.sample(t)
    assert np.all(Q >= m.lower - 1e-9) and np.all(Q <= m.upper + 1e-9)
    assert np.all(np.abs(V) <= VELOCITY_MARGIN * m.velocity_limit + 1e-9)
    e_plan, peak_plan = servo_load(m, traj)
    e_base, _ = servo_load(m, base.trajectory)
    assert peak_plan <= EFFORT_MARGIN * 1.01, f'peak effort {peak_plan:.3f} of the limit'
    # at rest at both ends (the path itself, not only the knots sent), back at the start shape
    assert np.all(traj.velocities[0] == 0) and np.all(traj.velocities[-1] == 0)
    _, V_end, A_end = plan.path.in_time(np.array([0.0, T]), T)
    assert np.abs(V_end).max() < 1e-9 and np.abs(A_end).max() < 1e-7
    assert np.max(np.abs(traj.positions[-1] - traj.positions[0])) < 1e-9
    # cheaper than the default plan (by the model's inverse dynamics, not the optimiser's)
    assert e_plan < 0.95 * e_base, f'int tau^2 dt {e_plan:.4g} vs default {e_base:.4g}'
    assert plan.effort_integral == pytest.approx(e_plan, rel=0.02)
    print(f'{name}: int tau^2 dt {e_plan:.4g} (default {e_base:.4g}), peak {peak_plan:.3f}')


@pytest.mark.parametrize('name,rpy,T', CASES)
def test_effort_plan_executes_in_the_honest_sim(name, rpy, T):
    m = model(name)
    plan = effort_plan(name, rpy, T)
    err = sim_error_deg(m, plan)
    print(f'{name}: executed error {err:.3f} deg')
    assert err < 0.5


@pytest.mark.parametrize('name', ['hextilt', 'g1'])
def test_servo_torque_derivatives_match_finite_differences(name):
    m = model(name)
    dyn = ServoDynamics(m)
    rng = np.random.default_rng(3)
    n = m.n
    q = np.clip(m.neutral() + 0.2 * rng.standard_normal(n), m.lower, m.upper)
    qd, qdd = rng.standard_normal(n), rng.standard_normal(n)
    tau, Dq, Dqd, Dqdd = dyn.linearise(q, qd, qdd)
    ref = m.inverse_dynamics(q[None], qd[None], qdd[None])[0] + m.joint_damping * qd
    np.testing.assert_allclose(tau, ref, atol=1e-10 * max(1.0, np.abs(ref).max()))
    h = 1e-6
    for D, which in ((Dq, 0), (Dqd, 1), (Dqdd, 2)):
        num = np.empty((n, n))
        for j in range(n):
            plus = [q.copy(), qd.copy(), qdd.copy()]
            minus = [q.copy(), qd.copy(), qdd.copy()]
            plus[which][j] += h
            minus[which][j] -= h
            tp = m.inverse_dynamics(*(x[None] for x in plus))[0] + m.joint_damping * plus[1]
            tm = m.inverse_dynamics(*(x[None] for x in minus))[0] + m.joint_damping * minus[1]
            num[:, j] = (tp - tm) / (2 * h)
        np.testing.assert_allclose(D, num, atol=1e-6 * max(1.0, np.abs(num).max()))


def test_velocity_objective_is_the_default_planner():
    m = model('hextilt')
    R = so3.from_rpy(0, 0, math.radians(10))
    a = plan_attitude(m, R, 8.0, objective='velocity')
    b = plan_default(m, R, 8.0)
    np.testing.assert_array_equal(a.trajectory.positions, b.trajectory.positions)


def test_bad_objective_and_angular_momentum_are_one_line_errors():
    m = model('hextilt')
    R = so3.from_rpy(0, 0, math.radians(10))
    with pytest.raises(BadInputError, match='objective must be one of velocity, effort'):
        plan_attitude(m, R, 8.0, objective='fast')
    with pytest.raises(BadInputError, match='zero angular momentum'):
        plan_attitude(m, R, 8.0, objective='effort', angular_momentum=[0.0, 0.0, 0.1])


def test_cli_objective_effort(tmp_path, capsys):
    out = tmp_path / 'plan.json'
    rc = main(
        [
            'plan', '--urdf', 'hextilt', '--rotation-rpy', '0', '0', '10', '--duration', '8',
            '--objective', 'effort', '--out', str(out),
        ]
    )  # fmt: skip
    text = capsys.readouterr().out
    assert rc == 0
    assert 'objective effort' in text
    d = json.loads(out.read_text())
    assert d['predicted_error_deg'] < 1e-5
    base = plan_attitude(model('hextilt'), so3.from_rpy(0, 0, math.radians(10)), 8.0)
    assert d['effort_integral'] < base.effort_integral


def test_planner_node_objective_effort(ros_context):
    """The planner node's ``objective`` parameter: the service's plans come from the effort
    objective (the same plan as the Python call), and back to the default when set to
    velocity."""
    m = model('hextilt')
    node = PlannerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('urdf_path', value='hextilt'),
            Parameter('objective', value='effort'),
        ],
    )
    try:
        w, x, y, z = so3.quat_from_matrix(so3.from_rpy(0, 0, math.radians(10)))
        target = Quaternion(w=float(w), x=float(x), y=float(y), z=float(z))
        start = JointState(name=list(m.joint_names), position=[float(v) for v in m.neutral()])
        got = node.plan(target, 8.0, [], start, True)
        want = effort_plan('hextilt', (0, 0, 10), 8.0)
        assert got.effort_integral == pytest.approx(want.effort_integral, rel=1e-9)
        node.set_parameters([Parameter('objective', value='velocity')])
        base = node.plan(target, 8.0, [], start, True)
        assert base.effort_integral > 1.5 * got.effort_integral
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name', ['hextilt', 'g1'])
def test_analytic_holonomy_jacobian_matches_the_planners_differences(name):
    """The effort stage's midpoint-holonomy Jacobian (connection derivative from Pinocchio's
    centroidal momentum derivative) against the planner's (A differenced joint by joint)."""
    m = model(name)
    basis = LoopBasis(3)
    C = 0.05 * np.random.default_rng(1).standard_normal((basis.size, m.n))
    path = ShapePath(m.neutral(), np.arange(m.n), basis, C)
    acc = acceleration_limits(None, m.n)
    prob = EffortProblem(m, path, basis, 8.0, np.eye(3), 0.05, EFFORT_MARGIN, acc, True)
    assert prob.dyn.analytic_connection
    J = prob._midpoint_holonomy_jacobian(path)
    _, J_fd = holonomy_jacobian(m, path, prob.N_jac)
    np.testing.assert_allclose(J, J_fd, atol=1e-5 * np.abs(J_fd).max())


def test_planner_node_correction_objective_and_its_fallback(ros_context):
    """Closed-loop corrections (``correction_objective``): effort gives the least-effort loop
    for the residual from the current shape; velocity the default planner's; and where no
    least-effort plan exists (here: the effort stage made to refuse) the velocity plan."""
    m = model('hextilt')
    node = PlannerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('urdf_path', value='hextilt'),
            Parameter('correction_duration', value=8.0),
        ],
    )
    try:
        node._on_js(JointState(name=list(m.joint_names), position=[float(v) for v in m.neutral()]))
        w, x, y, z = so3.quat_from_matrix(so3.from_rpy(0, 0, math.radians(10)))
        residual = Quaternion(w=float(w), x=float(x), y=float(y), z=float(z))
        least = node.plan_correction(residual, [])
        assert least.effort_integral == pytest.approx(
            effort_plan('hextilt', (0, 0, 10), 8.0).effort_integral, rel=1e-9
        )
        node.set_parameters([Parameter('correction_objective', value='velocity')])
        fast = node.plan_correction(residual, [])
        assert fast.effort_integral > 1.5 * least.effort_integral
        node.set_parameters([Parameter('correction_objective', value='effort')])
        real = api.plan_least_effort

        def refuse_effort(*args, **kwargs):
            raise PlanningError('no least-effort plan (test)')

        api.plan_least_effort = refuse_effort
        try:
            fallback = node.plan_correction(residual, [])
        finally:
            api.plan_least_effort = real
        assert fallback.effort_integral == pytest.approx(fast.effort_integral, rel=1e-12)
    finally:
        node.destroy_node()
