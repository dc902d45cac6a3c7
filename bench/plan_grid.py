#!/usr/bin/env python3
"""Attitude planner on a grid of 3-axis targets: success rate, planning time, peak ratios.

For each robot, ``--targets`` (default 30) targets: a random axis (seeded, uniform on the
sphere), an angle from ``--angles`` (default 10, 20, 30 deg) and a duration from
``--durations`` (default 6, 9, 12 s), cycling through angle x duration.  Every plan is checked
by the planner itself (positions, velocities, accelerations, efforts through the free-floating
inverse dynamics + URDF damping and friction, against the URDF limits); a refusal counts as a
failure.  Prints, per robot: planned %, median / 90th percentile / max planning time, the
median and max peak effort and velocity ratios of the plans, and the refusals in two kinds:

* **over limits**: the planner found an exact path, and the same path time-scaled (exact at
  zero momentum) fits only at a longer duration, which it reports; the median of those
  durations is printed;
* **no exact path**: the curvature guess says the target needs more than fits, or the
  refinement did not converge: a solver failure or an infeasible target, it cannot tell.

``--sim`` executes every plan open loop in the honest simulator (:class:`~gauge_ros.sim.
FreeFloatingSim`: PD servos with inverse-dynamics feed-forward, clamped at the URDF effort
limits, URDF damping and friction; 0.5 s to settle) and prints the base's error at the end, as
a share of the target angle (median / max), and how many plans run on a plateau clock (planner
step 7).

``--longer`` re-plans every refused target at longer durations and prints the shortest that
plans.  ``--exhaustive`` then re-plans every refused target with every subset of at least 3 moved
joints (robots with at most 7 joints): a subset that plans at the duration makes the refusal
a **solver failure**; otherwise it is counted **infeasible within limits (by exhaustive
attempts)**, with the shortest duration any attempt found.  That is evidence, not a proof: the
planner's path family (loops on a minimum-jerk clock) is not every path.

Robots: G1 (29 joints), Solo12, the hextilt drone arm, Panda from its ready pose, and the
bundled drone_arm and satellite_arm (bent start).  The bundled falling_cat (2 joints) and
planar_three_link (planar) cannot turn about 3 axes and are left out.

    .venv/bin/python bench/plan_grid.py                    # the whole grid
    .venv/bin/python bench/plan_grid.py --robots hextilt panda --targets 30
    .venv/bin/python bench/plan_grid.py --robots hextilt --exhaustive
    .venv/bin/python bench/plan_grid.py --sim              # + open-loop error in the sim
"""

from __future__ import annotations

import argparse
import itertools
import math
import re
import statistics
import sys
import time
from collections import Counter

import numpy as np

from gauge_ros.errors import PlanningError
from gauge_ros.gauge import so3
from gauge_ros.model import PANDA_READY, FreeFloatingModel, resolve_robot
from gauge_ros.planning import plan_attitude

SAT_START = {'arm_joint2': 0.8, 'arm_joint4': 1.2, 'arm_joint6': 0.6}
ROBOTS = {
    'g1': None,
    'solo12': None,
    'hextilt': None,
    'panda': PANDA_READY,
    'drone_arm': None,
    'satellite_arm': SAT_START,
}


def targets(n: int, angles: list[float], durations: list[float], seed: int) -> list[tuple]:
    """(axis, angle deg, T) triples: seeded axes, angle x duration cycled."""
    rng = np.random.default_rng(seed)
    combos = [(a, T) for a in angles for T in durations]
    out = []
    for i in range(n):
        ax = rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        a, T = combos[i % len(combos)]
        out.append((ax, a, T))
    return out


def reason(msg: str) -> str:
    """The kind of a refusal, from its message."""
    if re.search(r'needs \d+ loop\(s\)', msg):
        return 'guess: needs more loops than fit'
    for key in ('effort limit', 'velocity limit', 'acceleration limit', 'did not converge',
                'position limits', 'curvature'):  # fmt: skip
        if key in msg:
            return key
    return msg[:40]


_FITS = re.compile(r'shortest duration that fits: ([0-9.]+) s')


def fit_duration(msg: str) -> float | None:
    """The exact shortest duration a refusal reports for the path it found (None: no path)."""
    m = _FITS.search(msg)
    return float(m[1]) if m else None


def plans_at(m, R, T: float, start, exact_fit: float | None) -> float:
    """The shortest duration, of T * 1.5^i (i = 1..5, up to 7.6 T) or the exact duration a
    refusal reported, at which the planner plans (inf: none).  The planner is monotone in the
    duration, so the first success is the answer on that grid."""
    tries = sorted({round(T * 1.5**i, 2) for i in range(1, 6)} | ({exact_fit} - {None}))
    for Tl in tries:
        try:
            plan_attitude(m, R, Tl, start=start)
        except PlanningError:
            continue
        return Tl
    return math.inf


def exhaustive(m, R, T: float, start) -> tuple[bool, float]:
    """Re-plan with every subset of >= 3 moved joints: (some subset plans at T, shortest exact
    duration any attempt found)."""
    names = [nm for i, nm in enumerate(m.joint_names) if m.upper[i] - m.lower[i] > 1e-9]
    best = math.inf
    for r in range(len(names), 2, -1):
        for sub in itertools.combinations(names, r):
            try:
                plan_attitude(m, R, T, start=start, joints=list(sub))
            except PlanningError as exc:
                t_fit = fit_duration(str(exc))
                if t_fit is not None:
                    best = min(best, t_fit)
                continue
            return True, T
    return False, best


def sim_error_share(m, plan, angle_deg: float) -> float:
    """The honest sim's base error at the end of ``plan`` (0.5 s to settle; bench/plan.py's
    ``sim_error``), as a share of the target angle."""
    from plan import sim_error  # noqa: PLC0415 - bench/plan.py (mujoco) only with --sim

    return sim_error(m, plan.trajectory, plan.target_rotation) / angle_deg


def run_robot(
    name: str,
    start,
    grid: list[tuple],
    deep: bool = False,
    longer: bool = False,
    sim: bool = False,
) -> dict:
    """Plan every target of ``grid`` on robot ``name`` from ``start``; the statistics."""
    m = FreeFloatingModel.from_urdf_file(resolve_robot(name))
    m.warm_up()  # the compiled kernel loads before the clock runs, as in the planner node
    times, eff, vel, ok, why, sim_err, plateau = [], [], [], 0, Counter(), [], 0
    plan_times: list[float] = []
    over, nopath, fits = 0, 0, []
    infeasible, solver, deep_fits, later = 0, 0, [], []
    for ax, ang, T in grid:
        R = so3.exp(np.asarray(ax) * math.radians(ang))
        t0 = time.perf_counter()
        try:
            p = plan_attitude(m, R, T, start=start)
        except PlanningError as exc:
            times.append(time.perf_counter() - t0)
            why[reason(str(exc))] += 1
            t_fit = fit_duration(str(exc))
            if t_fit is None:
                nopath += 1
            else:
                over += 1
                fits.append(t_fit)
            if longer:
                later.append((ang, T, plans_at(m, R, T, start, t_fit)))
            if deep and len(m.joint_names) <= 7:
                planned, t_best = exhaustive(m, R, T, start)
                if planned:
                    solver += 1
                else:
                    infeasible += 1
                    if math.isfinite(t_best):
                        deep_fits.append(t_best)
            continue
        times.append(time.perf_counter() - t0)
        plan_times.append(times[-1])
        ok += 1
        eff.append(p.peak_effort_ratio)
        vel.append(p.peak_velocity_ratio)
        plateau += p.clock != 'minimum jerk'
        if sim:
            sim_err.append(sim_error_share(m, p, ang))
    return dict(name=name, n=len(grid), ok=ok, times=times, plan_times=plan_times, eff=eff,
                vel=vel, why=why, over=over,
                sim_err=sim_err, plateau=plateau, nopath=nopath, fits=fits,
                infeasible=infeasible, solver=solver,
                deep_fits=deep_fits, deep=deep and len(m.joint_names) <= 7,
                later=later)  # fmt: skip


def _q(xs: list[float], f: float) -> float:
    return float(np.quantile(xs, f)) if xs else float('nan')


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--robots', nargs='+', default=list(ROBOTS), choices=list(ROBOTS))
    ap.add_argument('--targets', type=int, default=30, help='targets per robot (default 30)')
    ap.add_argument('--angles', nargs='+', type=float, default=[10.0, 20.0, 30.0])
    ap.add_argument('--durations', nargs='+', type=float, default=[6.0, 9.0, 12.0])
    ap.add_argument('--seed', type=int, default=11)
    ap.add_argument(
        '--longer',
        action='store_true',
        help='re-plan refused targets at longer durations: the shortest that plans',
    )
    ap.add_argument(
        '--sim',
        action='store_true',
        help='execute every plan open loop in the honest sim and print its error',
    )
    ap.add_argument(
        '--exhaustive',
        action='store_true',
        help='re-plan refused targets with every subset of >= 3 joints (robots with <= 7 joints)',
    )
    args = ap.parse_args(argv)
    grid = targets(args.targets, args.angles, args.durations, args.seed)
    print(
        f'{args.targets} targets per robot: random axes (seed {args.seed}), angles '
        f'{args.angles} deg, durations {args.durations} s'
    )
    hdr = (
        '| robot | planned | time median | time p90 | time max | peak effort ratio '
        '(median / max) | peak velocity ratio (median / max) | refused: over limits (median '
        'duration that fits) / no exact path | refusal reasons |'
    )
    print(hdr)
    print('|' + '---|' * 9)
    total, total_ok, all_times, deep_rows, fast = 0, 0, [], [], []
    for name in args.robots:
        r = run_robot(name, ROBOTS[name], grid, args.exhaustive, args.longer, args.sim)
        total += r['n']
        total_ok += r['ok']
        all_times += r['times']
        fast.append(f"{name} {sum(t < 1.0 for t in r['plan_times'])}/{r['ok']}")
        why = ', '.join(f'{k}: {v}' for k, v in r['why'].most_common()) or '-'
        fits = f" ({_q(r['fits'], 0.5):.1f} s)" if r['fits'] else ''
        print(
            f"| {name} | {r['ok']}/{r['n']} ({100 * r['ok'] / r['n']:.0f} %) | "
            f"{statistics.median(r['times']):.2f} s | {_q(r['times'], 0.9):.2f} s | "
            f"{max(r['times']):.2f} s | {_q(r['eff'], 0.5):.2f} / {max(r['eff'], default=0):.2f} | "
            f"{_q(r['vel'], 0.5):.2f} / {max(r['vel'], default=0):.2f} | "
            f"{r['over']}{fits} / {r['nopath']} | {why} |",
            flush=True,
        )
        if r['deep'] or r['later'] or args.sim:
            deep_rows.append(r)
    for r in deep_rows:
        if r['sim_err']:
            se = 100 * np.asarray(r['sim_err'])
            print(
                f"{r['name']}: {r['plateau']}/{r['ok']} plans on a plateau clock; executed open "
                f"loop in the honest sim, error {np.median(se):.2f} % (median) / {se.max():.2f} % "
                f"(max) of the target angle"
            )
        if r['later']:
            print(f"{r['name']} refusals: the shortest duration that plans (deg, asked s -> s):")
            print('  ' + ', '.join(f'{a:g} deg {T:g} -> {Tl:g} s' for a, T, Tl in r['later']))
        if not r['deep']:
            continue
        best = f", best exact duration found: median {_q(r['deep_fits'], 0.5):.1f} s" if r[
            'deep_fits'] else ''  # fmt: skip
        print(
            f"{r['name']} refusals re-planned on every joint subset: {r['solver']} solver "
            f"failure(s) (a subset plans), {r['infeasible']} infeasible within limits by "
            f"exhaustive attempts{best}"
        )
    under_1s = sum(t < 1.0 for t in all_times)
    print('plans answered in < 1 s: ' + ', '.join(fast))
    print(
        f'all: {total_ok}/{total} planned ({100 * total_ok / max(total, 1):.1f} %), '
        f'{under_1s}/{len(all_times)} requests answered in < 1 s'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
