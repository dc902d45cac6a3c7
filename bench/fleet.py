#!/usr/bin/env python3
"""Benchmark fleet replay: bags per second for ``--jobs 1``, ``--jobs 2`` and ``--dask`` on a
two-worker LocalCluster (127.0.0.1 only), on copies of one G1 log (29 joints, 1 kHz).

Builds one ``--seconds`` long bag (bench/replay.py's generator) and ``--bags`` copies of it in
one directory, then times ``gauge-ros replay DIR --summary S --jobs N`` as a fresh process
(best of ``--rounds``, interleaved), and the same command with ``--dask`` against a
LocalCluster started once (its start-up time is printed apart).  Checks that the three
summaries are identical.  Prints the machine load (``os.getloadavg``) before and after: the
figures are only as good as the idle cores.  No asserts on timings.

    .venv/bin/python bench/fleet.py [--bags 16] [--seconds 30] [--rounds 2] [--no-dask]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gauge_ros.rosenv import ensure_local_discovery


def build_fleet(work: Path, n_bags: int, seconds: float, rate: float) -> tuple[Path, int]:
    """``work/fleet`` with ``n_bags`` copies of one G1 bag; returns it and samples per bag."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from replay import build_bag  # noqa: PLC0415 - bench/replay.py, once sys.path has it

    one = work / 'one'
    N, _ = build_bag(one, seconds, rate)
    fleet = work / 'fleet'
    fleet.mkdir()
    for i in range(n_bags):
        shutil.copytree(one, fleet / f'run{i:03d}')  # metadata.yaml names one_0.mcap: fine
    return fleet, N


def timed(cmd: list[str], env: dict[str, str]) -> float:
    """Wall seconds of one child process (SystemExit with its stderr when it fails)."""
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f'command failed: {" ".join(cmd)}\n{r.stderr[-2000:]}')
    return dt


def main(argv: list[str] | None = None) -> int:
    """Build the fleet, time each way of running it, print the table; returns 0."""
    ap = argparse.ArgumentParser(description=(__doc__ or '').splitlines()[0])
    ap.add_argument('--bags', type=int, default=16)
    ap.add_argument('--seconds', type=float, default=30.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--rounds', type=int, default=2)
    ap.add_argument('--no-dask', action='store_true')
    args = ap.parse_args(argv)

    ensure_local_discovery()
    env = dict(os.environ)
    env.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='gauge_ros_bench_log_'))
    work = Path(tempfile.mkdtemp(prefix='gauge_ros_bench_fleet_'))
    try:
        t = time.perf_counter()
        fleet, N = build_fleet(work, args.bags, args.seconds, args.rate)
        print(
            f'fleet: {args.bags} copies of a {args.seconds:g} s G1 bag ({N} joint states each), '
            f'built in {time.perf_counter() - t:.1f} s; {os.cpu_count()} cores'
        )
        print(f'load average before: {" ".join(f"{x:.2f}" for x in os.getloadavg())}')
        base = [sys.executable, '-m', 'gauge_ros.cli', 'replay', str(fleet), '--no-progress']
        runs = {
            f'--jobs {j}': base + ['--jobs', str(j), '--summary', str(work / f'jobs{j}.csv')]
            for j in (1, 2)
        }
        best = {k: float('inf') for k in runs}
        cluster = None
        if not args.no_dask:
            from distributed import LocalCluster  # noqa: PLC0415 - optional heavy dependency

            t = time.perf_counter()
            cluster = LocalCluster(
                host='127.0.0.1',
                n_workers=2,
                processes=True,
                threads_per_worker=1,
                dashboard_address=None,
            )
            started = time.perf_counter() - t
            runs['--dask LocalCluster(2 workers)'] = base + [
                '--dask',
                cluster.scheduler_address,
                '--summary',
                str(work / 'dask.csv'),
            ]
            best[list(runs)[-1]] = float('inf')
        try:
            for _ in range(max(1, args.rounds)):
                for name, cmd in runs.items():
                    best[name] = min(best[name], timed(cmd, env))
        finally:
            if cluster is not None:
                cluster.close()
        print(f'load average after:  {" ".join(f"{x:.2f}" for x in os.getloadavg())}')
        print(f'{"(best of " + str(args.rounds) + ", whole command)":40s} {"wall":>8s}  bags/s')
        for name, sec in best.items():
            print(f'{name:40s} {sec:6.2f} s  {args.bags / sec:6.2f}')
        if cluster is not None:
            print(f'(LocalCluster start-up, not in the figure above: {started:.2f} s)')
        print(f'speed-up --jobs 2 / --jobs 1: {best["--jobs 1"] / best["--jobs 2"]:.2f}x')
        texts = {p.name: p.read_text() for p in work.glob('*.csv')}
        same = len(set(texts.values())) == 1
        print(f'summaries identical ({", ".join(sorted(texts))}): {same}')
        return 0 if same else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    sys.exit(main())
