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

    .venv/bin/python bench/plan.py            # all cases
    .venv/bin/python bench/plan.py --case solo12
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import numpy as np
from scipy.optimize import least_squares

from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import integrate_shape_path
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.planning import plan_attitude, rpy_matrix
from gauge_ros.planning.path import LoopBasis, ShapePath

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


def reference_rotation(model, path, T, N=4000):
    t = np.linspace(0.0, T, N + 1)
    Q, V, _ = path.in_time(t, T)
    return integrate_shape_path(model.connection, t, Q, V)[-1]


def peak_velocity_ratio(model, path, T):
    t = np.linspace(0.0, T, 4001)
    _, V, _ = path.in_time(t, T)
    return float(np.max(np.abs(V) / np.asarray(model.velocity_limit)[None, :]))


def baseline(model, R_target, T, q0, K=2, N=200):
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


def run_case(name, repeat):
    c = CASES[name]
    model = FreeFloatingModel.from_urdf_file(resolve_robot(c['robot']))
    R = rpy_matrix(*np.radians(c['rpy']))
    q0 = model.neutral()
    for k, v in (c['start'] or {}).items():
        q0[model.joint_names.index(k)] = v
    T = c['T']
    plan_attitude(model, R, T, start=q0)  # warm-up (imports, caches)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        plan = plan_attitude(model, R, T, start=q0)
        times.append(time.perf_counter() - t0)
    ours_t = statistics.median(times)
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--case', choices=sorted(CASES), action='append')
    ap.add_argument('--repeat', type=int, default=3)
    args = ap.parse_args(argv)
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
