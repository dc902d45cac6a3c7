#!/usr/bin/env python3
"""Attitude planner vs a naive baseline, same run, same machine.

Baseline: scipy ``least_squares`` (trf, bounds) over Fourier loop coefficients
``q_j(s) = q0_j + sum_k a_jk sin(2 pi k s) + b_jk (1 - cos(2 pi k s))`` on the same
minimum-jerk time warp, finite-difference Jacobian ('2-point'), midpoint-rule holonomy with
200 steps (omega dt = -A(q) dq, paper eq. (cat_equation)), a generic deterministic start.
Ours: :func:`gauge_ros.planning.plan_attitude` (curvature guess + SQP with the exact discrete
holonomy Jacobian + high-order report).

Both plans are scored with the same reference: the gauge core's RKMK4
``integrate_shape_path`` along the final trajectory on 4000 steps.  Prints planning time
(median of --repeat runs), error, peak joint velocity (fraction of the URDF limit) and ratios.

Optimal-control peer (``--peer crocoddyl``, docs/planning.md; ../shared/notes/crocoddyl-peer.md):
a Crocoddyl free-flyer OCP with zero gravity, ``ActuationModelFloatingBase``,
``DifferentialActionModelFreeFwdDynamics`` + RK4 at dt = 0.05 s, ``SolverBoxFDDP`` with the URDF
effort limits as torque bounds, running cost 1/2 |tau|^2 + 0.1 |qdot|^2 + a quadratic barrier
at 95 % of the position limits (with a joint-velocity weight of 1e-3, Solo12's light legs ran
at 7 rad/s and the plan exploited the RK4 discretisation: 0.0007 deg in Crocoddyl's own
integration, 27 deg executed), terminal costs on the base orientation (a state residual on
the free-flyer rotation: Crocoddyl's frame residuals crash with this Pinocchio) and on the
return to the start shape at rest, the terminal weight raised x10 until the error is below
0.01 deg; flush-to-zero / denormals-are-zero in MXCSR for the solve (subnormal floats made it
5-25x slower).  Ours runs twice, with the default (velocity) objective and with
``objective='effort'`` (:mod:`gauge_ros.planning.effort`: least int |tau|^2 dt among exact
plans).  All plans are scored the same way: int |tau|^2 dt of the servo torque (our
free-floating inverse dynamics + URDF damping along the trajectory), the peak effort ratio
(+ friction, against the URDF effort limit) and the base error executed in the honest
simulator (servos clamped at the URDF effort limits, URDF damping and friction).  Planning
times are wall time (ours: median of --repeat) and process CPU time, which a machine loaded by
other work spoils less; the last lines say, for each objective, whether the goal (issue 11:
within 1.2x of Crocoddyl's int tau^2 dt at >= 50x less planning time, wall and CPU) is met.

    .venv/bin/python bench/plan.py            # all cases, naive baseline
    .venv/bin/python bench/plan.py --case solo12
    .venv/bin/python bench/plan.py --peer crocoddyl   # Solo12, G1, hextilt against Crocoddyl
    .venv/bin/python bench/plan.py --servo            # the servo-aware aim (issue 23 item 4)

``--servo``: each of :data:`SERVO_CASES` planned for ideal tracking and aimed through the sim's
PD + velocity feed-forward servo law (``ServoModel()``: 20 Hz, zeta 1, scheduled gains, effort
clamp, URDF damping and friction; :mod:`gauge_ros.planning.servo_aim`), both executed in MuJoCo
with that law (``FreeFloatingSim(feedforward='none')``) and measured 0.5 s after the end.

Runs with one BLAS thread (OPENBLAS_NUM_THREADS=1, unless set): see ``_single_blas_thread``.
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import integrate_shape_path
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.planning import plan_attitude
from gauge_ros.planning.path import LoopBasis, ShapePath
from gauge_ros.trajectory import JointTrajectory

CASES = {
    'solo12': dict(robot='solo12', rpy=(0, 0, 30), T=6.0, start=None),
    'g1': dict(robot='g1', rpy=(0, 45, 0), T=4.0, start=None),
    'satellite_arm': dict(
        robot='satellite_arm',
        rpy=(10, -10, 15),
        T=16.0,
        start={'arm_joint2': 0.8, 'arm_joint4': 1.2, 'arm_joint6': 0.6},
    ),
}


#: the servo-aware aim's cases (``--servo``): (robot, rpy deg, duration s)
SERVO_CASES = {
    'g1': ('g1', (0, 45, 0), 4.0),
    'solo12': ('solo12', (0, 0, 30), 6.0),
    'hextilt': ('hextilt', (0, 0, 10), 8.0),
}


def run_servo_case(name):
    """Ideal-tracking and servo-aimed plans of a :data:`SERVO_CASES` case, executed in MuJoCo
    through PD + velocity feed-forward: a dict of times (s), errors (deg) and the aim."""
    from gauge_ros.planning.servo_model import ServoModel  # noqa: PLC0415 - --servo only
    from gauge_ros.sim.mujoco_sim import FreeFloatingSim  # noqa: PLC0415 - --servo only

    robot, rpy, T = SERVO_CASES[name]
    m = FreeFloatingModel.from_urdf_file(resolve_robot(robot))
    R = so3.from_rpy(*np.radians(rpy))
    out = {'case': name}
    for key, servo in (('ideal', None), ('aimed', ServoModel())):
        t0 = time.perf_counter()
        plan = plan_attitude(m, R, T, servo=servo)
        out[key + '_t'] = time.perf_counter() - t0
        traj = plan.trajectory
        sim = FreeFloatingSim(m.urdf_xml, initial_positions=traj.positions[0], feedforward='none')
        sim.set_trajectory(traj)
        sim.run_until(T + 0.5)
        Rs = so3.matrix_from_quat(sim.base_pose()[1])
        out[key + '_err'] = math.degrees(so3.angle_between(Rs, R))
        if servo is not None:
            out['predicted'] = math.degrees(plan.executed_error)
            out['iterations'] = plan.aim_iterations
            out['converged'] = plan.aim_converged
    return out


def reference_rotation(model, path, T, N=4000):
    """The base rotation along ``path`` by the gauge core's integrator on N steps."""
    t = np.linspace(0.0, T, N + 1)
    Q, V, _ = path.in_time(t, T)
    return integrate_shape_path(model.connection, t, Q, V)[-1]


def peak_velocity_ratio(model, path, T):
    """The peak |qdot| / velocity limit along ``path`` at duration T (4001 samples)."""
    t = np.linspace(0.0, T, 4001)
    _, V, _ = path.in_time(t, T)
    return float(np.max(np.abs(V) / np.asarray(model.velocity_limit)[None, :]))


def baseline(model, R_target, T, q0, K=2, N=200):
    """The naive baseline of the module docstring: (its path, the least-squares result)."""
    n = len(model.joint_names)
    idx = np.arange(n)
    basis = LoopBasis(K)
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    room = np.minimum(q0 - lo, hi - q0)
    room = np.where(np.isfinite(room), room, math.pi) * 0.95
    ub = np.tile(room / (2 * K), (basis.size, 1))  # |q - q0| <= room
    s = (np.arange(N) + 0.5) / N
    h = 1.0 / N

    def path_of(x):
        return ShapePath(q0, idx, basis, x.reshape(basis.size, n))

    def residual(x):
        p = path_of(x)
        Q = p.full(s)
        dq = p.allowed(s, 1) * h
        H = np.eye(3)
        for qi, dqi in zip(Q, dq):  # midpoint rule
            H = H @ so3.exp(-(model.connection(qi) @ dqi))
        return so3.log(R_target.T @ H)

    j = np.arange(n)
    x0 = np.zeros((basis.size, n))
    x0[0] = 0.3 * ub[0] * np.cos(j)
    x0[1] = 0.3 * ub[1] * np.sin(j + 1.0)
    sol = least_squares(
        residual,
        x0.ravel(),
        jac='2-point',
        method='trf',
        bounds=(-ub.ravel(), ub.ravel()),
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=200,
    )
    return path_of(sol.x), sol


PEER_CASES = {
    'solo12': dict(robot='solo12', rpy=(0, 0, 30), T=6.0, start=None),
    'g1': dict(robot='g1', rpy=(0, 45, 0), T=10.0, start=None),
    'hextilt': dict(robot='hextilt', rpy=(0, 0, 10), T=8.0, start=None),
}


def _mxcsr():
    """(get, set) of the SSE control register through a tiny compiled helper, or None."""
    d = Path(tempfile.mkdtemp(prefix='gauge_ros_mxcsr_'))
    (d / 'm.c').write_text(
        '#include <xmmintrin.h>\nunsigned get(void){return _mm_getcsr();}\n'
        'void set(unsigned v){_mm_setcsr(v);}\n'
    )
    try:
        subprocess.run(
            ['gcc', '-shared', '-fPIC', '-O2', str(d / 'm.c'), '-o', str(d / 'm.so')],
            check=True,
            capture_output=True,
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    lib = ctypes.CDLL(str(d / 'm.so'))
    lib.get.restype = ctypes.c_uint
    lib.set.argtypes = [ctypes.c_uint]
    return lib


def crocoddyl_plan(m, R_target, T, q0, dt=0.05, w_term=1e3, maxiter=200, w_qdot=0.1):
    """The Crocoddyl OCP of the module docstring; returns (JointTrajectory, base error deg of
    its own integration, terminal weight)."""
    import crocoddyl  # noqa: PLC0415 - optional peer, installed for --peer crocoddyl only
    import pinocchio as pin  # noqa: PLC0415 - heavy, loaded with the peer

    pm = pin.Model(m.pin_model)
    pm.gravity.linear = np.zeros(3)
    state = crocoddyl.StateMultibody(pm)
    act = crocoddyl.ActuationModelFloatingBase(state)
    nu, nv = act.nu, pm.nv
    x0 = np.concatenate([m.pin_configuration(q0), np.zeros(nv)])
    eff = np.where(np.isfinite(m.effort_limit), m.effort_limit, 1e6)
    res = crocoddyl.CostModelResidual

    def running():
        costs = crocoddyl.CostModelSum(state, nu)
        costs.addCost('tau', res(state, crocoddyl.ResidualModelControl(state, nu)), 1.0)
        wv = np.zeros(2 * nv)
        wv[nv + 6 :] = 1.0
        to_x0 = crocoddyl.ResidualModelState(state, x0, nu)
        costs.addCost('qdot', res(state, crocoddyl.ActivationModelWeightedQuad(wv), to_x0), w_qdot)
        lo, hi = np.full(2 * nv, -1e20), np.full(2 * nv, 1e20)
        lo[6:nv] = np.where(np.isfinite(m.lower), m.lower - q0, -1e20)
        hi[6:nv] = np.where(np.isfinite(m.upper), m.upper - q0, 1e20)
        barrier = crocoddyl.ActivationModelQuadraticBarrier(
            crocoddyl.ActivationBounds(lo, hi, 0.95)
        )
        costs.addCost('limits', res(state, barrier, to_x0), 1e3)
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, costs)
        dam.u_lb, dam.u_ub = -eff, eff
        return crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.four, dt)

    xT = x0.copy()
    qw = so3.quat_from_matrix(R_target)
    xT[3:7] = [qw[1], qw[2], qw[3], qw[0]]

    def terminal(w):
        costs = crocoddyl.CostModelSum(state, nu)
        wt = np.zeros(2 * nv)
        wt[3:6] = 1.0  # the free-flyer rotation part of the state difference
        att = crocoddyl.ActivationModelWeightedQuad(wt)
        costs.addCost('att', res(state, att, crocoddyl.ResidualModelState(state, xT, nu)), w)
        ws = np.zeros(2 * nv)
        ws[6:nv] = 1.0
        ws[nv + 6 :] = 1.0
        back = crocoddyl.ActivationModelWeightedQuad(ws)
        costs.addCost('shape', res(state, back, crocoddyl.ResidualModelState(state, x0, nu)), w)
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, costs)
        return crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.four, 0.0)

    N = int(round(T / dt))
    run = [running() for _ in range(N)]
    xs = us = None
    w = w_term
    for _ in range(6):
        solver = crocoddyl.SolverBoxFDDP(crocoddyl.ShootingProblem(x0, run, terminal(w)))
        if xs is None:
            solver.solve([x0] * (N + 1), [np.zeros(nu)] * N, maxiter)
        else:
            solver.solve(xs, us, maxiter)
        xs, us = list(solver.xs), list(solver.us)
        qe = xs[-1][3:7]
        err = math.degrees(so3.angle_between(so3.matrix_from_quat([qe[3], *qe[:3]]), R_target))
        if err < 0.01:
            break
        w *= 10
    X = np.array(xs)
    t = np.arange(N + 1) * dt
    Q = np.array([m.q_from_pin_configuration(x[: pm.nq]) for x in X])
    V = X[:, pm.nq + 6 :]
    Acc = np.gradient(V, dt, axis=0)
    Acc[0] = Acc[-1] = 0.0
    return JointTrajectory(m.joint_names, t, Q, V, Acc), err, w


def servo_effort(m, traj):
    """(int |tau|^2 dt, peak effort ratio) of the servo torque along ``traj``: free-floating
    inverse dynamics + URDF damping (+ friction in the peak), URDF effort limits."""
    t = np.linspace(0.0, traj.duration, 1601)
    Q, V, A = traj.evaluate(t)
    tau = m.inverse_dynamics(Q, V, A) + m.joint_damping * V
    sq = np.sum(tau * tau, axis=1)
    integral = float(np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(t)))
    need = np.abs(tau) + np.where(np.abs(V).max(axis=0) > 0, m.joint_friction, 0.0)
    return integral, float(np.max(need / m.effort_limit))


def sim_error(m, traj, R_target, settle=0.5):
    """The base's error (deg) at rest after ``traj`` in the honest sim (``settle`` s more)."""
    from gauge_ros.sim import FreeFloatingSim  # noqa: PLC0415 - mujoco, loaded where run

    sim = FreeFloatingSim(m.urdf_xml, initial_positions=traj.positions[0])
    sim.set_trajectory(traj)
    sim.run_until(traj.duration + settle)
    return math.degrees(so3.angle_between(so3.matrix_from_quat(sim.base_pose()[1]), R_target))


def time_ours(model, R, T, q0, repeat, objective='velocity', cpu=False):
    """(plan, median planning time of ``repeat`` warm runs) of :func:`plan_attitude` with
    ``objective`` (velocity: the default planner; effort: :mod:`gauge_ros.planning.effort`);
    with ``cpu``: (plan, median wall time, median process CPU time)."""
    plan_attitude(model, R, T, start=q0, objective=objective)  # warm-up (imports, caches)
    times, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        plan = plan_attitude(model, R, T, start=q0, objective=objective)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    if cpu:
        return plan, statistics.median(times), statistics.median(cpus)
    return plan, statistics.median(times)


def run_peer_case(name, repeat):
    """Ours (both objectives) and Crocoddyl on one case of ``PEER_CASES``; prints the rows."""
    c = PEER_CASES[name]
    m = FreeFloatingModel.from_urdf_file(resolve_robot(c['robot']))
    R = so3.from_rpy(*np.radians(c['rpy']))
    q0 = m.neutral()
    T = c['T']
    rows, cpu = {}, {}
    for objective in ('velocity', 'effort'):
        plan, t_plan, cpu[objective] = time_ours(m, R, T, q0, repeat, objective, cpu=True)
        integral, peak = servo_effort(m, plan.trajectory)
        rows[objective] = (t_plan, integral, peak, sim_error(m, plan.trajectory, R))
    lib = _mxcsr()
    old = lib.get() if lib else None
    if lib:
        lib.set(old | 0x8040)  # FTZ | DAZ for the solve only
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        traj, croc_err, w = crocoddyl_plan(m, R, T, q0)
    finally:
        if lib:
            lib.set(old)
    croc_t = time.perf_counter() - t0
    cpu['crocoddyl'] = time.process_time() - c0
    croc_int, croc_peak = servo_effort(m, traj)
    rows['crocoddyl'] = (croc_t, croc_int, croc_peak, sim_error(m, traj, R))
    print(f'\n{c["robot"]} rpy={c["rpy"]} deg in {T:g} s ({m.n} joints)')
    print(
        f'  {"":16s} {"time [s]":>9s} {"int tau^2 dt":>13s} {"peak effort":>12s} '
        f'{"sim error":>10s} {"effort/croc":>12s} {"croc time/ours":>15s} {"cpu [s]":>8s} '
        f'{"croc cpu/ours":>14s}'
    )
    labels = {'velocity': 'ours (velocity)', 'effort': 'ours (effort)', 'crocoddyl': 'crocoddyl'}
    for key, (t_plan, integral, peak, err) in rows.items():
        line = (
            f'  {labels[key]:16s} {t_plan:9.3f} {integral:13.4g} {peak:12.3f} {err:9.3f}° '
            f'{integral / max(croc_int, 1e-300):12.3g} {croc_t / t_plan:14.1f}x '
            f'{cpu[key]:8.3f} {cpu["crocoddyl"] / max(cpu[key], 1e-9):13.1f}x'
        )
        if key == 'crocoddyl':
            line += (
                f'   (own error {croc_err:.2g}°, terminal weight {w:g}, '
                f'FTZ {"on" if lib else "off"})'
            )
        print(line)
    return dict(case=name, rows=rows, croc_int=croc_int, croc_t=croc_t, cpu=cpu)


def run_case(name, repeat):
    """Ours and the naive baseline on one case of ``CASES``; prints the row."""
    c = CASES[name]
    model = FreeFloatingModel.from_urdf_file(resolve_robot(c['robot']))
    R = so3.from_rpy(*np.radians(c['rpy']))
    q0 = model.neutral()
    for k, v in (c['start'] or {}).items():
        q0[model.joint_names.index(k)] = v
    T = c['T']
    plan, ours_t = time_ours(model, R, T, q0, repeat)
    ours_err = math.degrees(so3.angle_between(reference_rotation(model, plan.path, T), R))
    ours_v = peak_velocity_ratio(model, plan.path, T)

    t0 = time.perf_counter()
    bpath, sol = baseline(model, R, T, q0)
    base_t = time.perf_counter() - t0
    base_err = math.degrees(so3.angle_between(reference_rotation(model, bpath, T), R))
    base_v = peak_velocity_ratio(model, bpath, T)
    label = f'{c["robot"]} rpy={c["rpy"]} deg, {T:g} s ({len(model.joint_names)} joints)'
    print(f'\n{label}')
    print(f'  {"":10s} {"time [s]":>10s} {"error [deg]":>12s} {"peak |qdot|/limit":>18s}')
    print(
        f'  {"ours":10s} {ours_t:10.3f} {ours_err:12.2e} {ours_v:18.3f}   '
        f'({plan.iterations} iterations, median of {repeat})'
    )
    print(
        f'  {"baseline":10s} {base_t:10.3f} {base_err:12.2e} {base_v:18.3f}   '
        f'({sol.nfev} residual evals, '
        f'status {sol.status})'
    )
    print(
        f'  speed-up {base_t / ours_t:.1f}x; '
        f'error ratio baseline/ours {base_err / max(ours_err, 1e-12):.3g}'
    )
    return dict(
        case=name,
        ours_t=ours_t,
        ours_err=ours_err,
        ours_v=ours_v,
        base_t=base_t,
        base_err=base_err,
        base_v=base_v,
    )


def _single_blas_thread():
    """Re-run this script with one BLAS thread unless OPENBLAS_NUM_THREADS is set: the
    planners' matrices are small, and on a loaded machine BLAS threads only contend (the
    effort objective ran 8x slower with them on 2 shared cores)."""
    if 'OPENBLAS_NUM_THREADS' not in os.environ and __name__ == '__main__':
        os.environ['OPENBLAS_NUM_THREADS'] = '1'
        os.execv(sys.executable, [sys.executable, *sys.argv])


def main(argv=None):
    """The command line (module docstring)."""
    _single_blas_thread()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--case', choices=sorted(set(CASES) | set(PEER_CASES)), action='append')
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument(
        '--peer',
        choices=['baseline', 'crocoddyl'],
        default='baseline',
        help='naive least-squares baseline (default) or the Crocoddyl OCP',
    )
    ap.add_argument(
        '--servo', action='store_true', help='the servo-aware aim table (module docstring)'
    )
    args = ap.parse_args(argv)
    if args.servo:
        cases = [c for c in (args.case or list(SERVO_CASES)) if c in SERVO_CASES]
        rows = [run_servo_case(c) for c in cases]
        print(
            '\n| case | executed error, ideal plan | aimed | aimed, predicted | aim iterations '
            '| planning time ideal / aimed |'
        )
        print('|' + '---|' * 6)
        for r in rows:
            print(
                f"| {r['case']} | {r['ideal_err']:.4f}° | {r['aimed_err']:.4f}° | "
                f"{r['predicted']:.4f}° | {r['iterations']}"
                f"{'' if r['converged'] else ' (not converged)'} | "
                f"{r['ideal_t']:.2f} s / {r['aimed_t']:.2f} s |"
            )
        return 0
    if args.peer == 'crocoddyl':
        cases = [c for c in (args.case or list(PEER_CASES)) if c in PEER_CASES]
        rows = [run_peer_case(c, args.repeat) for c in cases]
        print(
            '\n| case | planner | time | int tau^2 dt | peak effort | sim error '
            '| effort / crocoddyl | crocoddyl time / time | cpu | crocoddyl cpu / cpu |'
        )
        print('|' + '---|' * 10)
        for r in rows:
            for key, (t_plan, integral, peak, err) in r['rows'].items():
                print(
                    f"| {r['case']} | {key} | {t_plan:.3f} s | {integral:.4g} | {peak:.3f} | "
                    f"{err:.3f}° | {integral / max(r['croc_int'], 1e-300):.3g} | "
                    f"{r['croc_t'] / t_plan:.1f}x | {r['cpu'][key]:.3f} s | "
                    f"{r['cpu']['crocoddyl'] / max(r['cpu'][key], 1e-9):.1f}x |"
                )
        for r in rows:  # the goal (issue 11): <= 1.2x Crocoddyl's effort, >= 50x less time
            for key in ('velocity', 'effort'):
                t_e, int_e = r['rows'][key][:2]
                ratio, speed = int_e / max(r['croc_int'], 1e-300), r['croc_t'] / t_e
                speed_cpu = r['cpu']['crocoddyl'] / max(r['cpu'][key], 1e-9)
                met = ratio <= 1.2 and min(speed, speed_cpu) >= 50.0
                print(
                    f"{r['case']}, {key} objective: effort {ratio:.3g}x Crocoddyl's in "
                    f"{speed:.1f}x less wall time ({speed_cpu:.1f}x less CPU): goal (<= 1.2x, "
                    f">= 50x) {'met' if met else 'not met'}"
                )
        return 0
    rows = [run_case(c, args.repeat) for c in (args.case or list(CASES))]
    print('\nsummary: case, ours s, baseline s, speed-up, ours err deg, baseline err deg')
    for r in rows:
        print(
            f'  {r["case"]:14s} {r["ours_t"]:.3f} {r["base_t"]:.3f} '
            f'{r["base_t"] / r["ours_t"]:.1f}x '
            f'{r["ours_err"]:.2e} {r["base_err"]:.2e}'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
