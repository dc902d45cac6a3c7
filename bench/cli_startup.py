#!/usr/bin/env python3
"""Start-up of ``gauge-ros plan`` (issue 23 item 7): where the time around the planning goes.

Every number is wall time of fresh interpreters (median of ``--repeat``), run the way a user
runs the console script (``python -m gauge_ros.cli``, byte code cached: the runs drop
PYTHONDONTWRITEBYTECODE; one warm-up run first fills the byte-code and numba caches):

* baselines: ``python -c pass`` and the bare planning call in-process
  (:func:`gauge_ros.planning.plan_attitude` with the CLI's arguments, modules imported and
  the numba kernel loaded);
* ``plan --help``, ``replay --help``, ``inspect --help``, a ``plan`` run and an ``inspect``
  run, and their ratio to ``python -c pass`` + bare planning;
* the plan run split into phases in one process (parser with numpy, the import of
  gauge_ros.planning with what it loads (scipy), the model with pinocchio, numba's import,
  the first kernel dispatch (numba's cache load, its registries and scipy.linalg), the
  planning, the summary and plan.json), and whether scipy.interpolate got loaded;
* ``-X importtime`` of the plan run: import self-time summed by top-level package.

``--against DIR`` (a checkout of another commit, e.g. ``git worktree add /tmp/base 329e381``)
runs the same commands from DIR in the same loop, alternating with this tree, and prints
after/before ratios.  No asserts: numbers only (other load on the machine moves them).

    .venv/bin/python bench/cli_startup.py
    .venv/bin/python bench/cli_startup.py --against /tmp/base --repeat 7 --robot solo12
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

# (rotation rpy in degrees, duration s, extra arguments) per robot: the README examples
REQUESTS = {
    'falling_cat': (['90', '0', '0'], '6', []),
    'solo12': (['0', '0', '30'], '6', ['--joints', 'FL_HAA', 'FL_HFE', 'FR_HAA', 'FR_HFE']),
    'satellite_arm': (
        ['0', '0', '30'],
        '10',
        ['--start', 'arm_joint2=0.8', 'arm_joint4=-1.1'],
    ),
}

# One plan run cut into phases, in one process; prints one JSON line of milliseconds.
_PHASES = r"""
import json, sys, time
t = [time.perf_counter()]
out = {}
def lap(name):
    now = time.perf_counter(); out[name] = (now - t[0]) * 1e3; t[0] = now
import gauge_ros.cli as cli
try:
    parser = cli.build_parser(only=('plan',))
except TypeError:  # before the parser took only=
    parser = cli.build_parser()
args = parser.parse_args(sys.argv[1:])
lap('cli import + parser')
import gauge_ros.planning as planning
import numpy as np
from gauge_ros.gauge import so3
lap('import gauge_ros.planning')
from gauge_ros.commands._common import load_model
model, _ = load_model(args.urdf, args.reference_frame)
lap('model build (+ pinocchio)')
import numba
lap('numba import')
model.connection_batch(np.tile(model.neutral(), (2, 1)))
lap('first kernel dispatch')
start = dict((k, float(v)) for k, v in (s.split('=') for s in args.start)) or None
plan = planning.plan_attitude(
    model, so3.from_rpy(*np.radians(args.rotation_rpy)), args.duration, start=start,
    joints=args.joints, return_to_start=True, rate_hz=args.rate,
)
lap('planning')
plan.summary(); json.dumps(plan.to_dict(), indent=1)
lap('summary + plan.json')
out['scipy.interpolate loaded (1/0)'] = float('scipy.interpolate' in sys.modules)
print('PHASES ' + json.dumps(out))
"""


def _env(tree: Path) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.pop('PYTHONDONTWRITEBYTECODE', None)
    return env


def _wall(tree: Path, argv: list[str]) -> tuple[float, float]:
    """(wall s, CPU s: user + system) of one ``python ARGV`` from ``tree`` (its gauge_ros first
    on the path).  CPU time moves less than wall time when other work loads the machine."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, *argv], cwd=tree, env=_env(tree), capture_output=True, check=False
    )
    dt = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        sys.exit(f'{argv}: exit {r.returncode}: {r.stderr.decode()[-500:]}')
    cpu = r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime
    return dt, cpu


def _phases(tree: Path, plan_args: list[str]) -> dict[str, float]:
    r = subprocess.run(
        [sys.executable, '-c', _PHASES, *plan_args],
        cwd=tree,
        env=_env(tree),
        capture_output=True,
        text=True,
        check=False,
    )
    if 'PHASES ' not in r.stdout:
        sys.exit(f'phases: {r.stderr[-800:]}')
    return dict(json.loads(r.stdout.split('PHASES ', 1)[1]))


def _import_self_ms(tree: Path, plan_args: list[str]) -> collections.Counter[str]:
    """``-X importtime`` of the plan run: self time (ms) summed by top-level package."""
    r = subprocess.run(
        [sys.executable, '-X', 'importtime', '-m', 'gauge_ros.cli', *plan_args],
        cwd=tree,
        env=_env(tree),
        capture_output=True,
        text=True,
        check=False,
    )
    c: collections.Counter[str] = collections.Counter()
    for line in r.stderr.splitlines():
        if line.startswith('import time:') and 'self [us]' not in line:
            us, _, name = line[len('import time:') :].split('|')
            c[name.strip().split('.')[0]] += int(us) / 1e3
    return c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--repeat', type=int, default=7)
    ap.add_argument('--robot', choices=sorted(REQUESTS), default='falling_cat')
    ap.add_argument('--against', type=Path, default=None, help='baseline checkout (before)')
    a = ap.parse_args()
    trees = {'after': HERE}
    if a.against is not None:
        trees = {'before': a.against.resolve(), 'after': HERE}
    rpy, duration, extra = REQUESTS[a.robot]
    plan_args = ['plan', '--urdf', a.robot, '--rotation-rpy', *rpy, '--duration', duration]
    plan_args += extra
    out_json = Path(tempfile.mkdtemp(prefix='cli_startup_')) / 'plan.json'
    cmds = {
        'plan --help': ['-m', 'gauge_ros.cli', 'plan', '--help'],
        'replay --help': ['-m', 'gauge_ros.cli', 'replay', '--help'],
        'inspect --help': ['-m', 'gauge_ros.cli', 'inspect', '--help'],
        f'plan {a.robot}': ['-m', 'gauge_ros.cli', *plan_args, '--out', str(out_json)],
        f'inspect {a.robot}': ['-m', 'gauge_ros.cli', 'inspect', '--urdf', a.robot],
    }
    for tree in trees.values():  # warm-up: byte code and numba caches of each tree
        for argv in cmds.values():
            _wall(tree, argv)
    walls: dict[tuple[str, str], list[tuple[float, float]]] = collections.defaultdict(list)
    phases: dict[str, list[dict[str, float]]] = collections.defaultdict(list)
    for rep in range(a.repeat):  # interleaved, order flipped each time: load hits both alike
        walls['', 'python -c pass'].append(_wall(HERE, ['-c', 'pass']))
        order = list(trees.items())
        for label, tree in order[::-1] if rep % 2 else order:
            for name, argv in cmds.items():
                walls[label, name].append(_wall(tree, argv))
            phases[label].append(_phases(tree, plan_args))
    med = {k: statistics.median(w for w, _ in v) for k, v in walls.items()}
    cpu = {k: statistics.median(c for _, c in v) for k, v in walls.items()}
    ph = {
        label: {k: statistics.median(p[k] for p in runs) for k in runs[0]}
        for label, runs in phases.items()
    }
    py = med['', 'python -c pass']
    bare = ph['after']['planning'] / 1e3
    print(f'gauge-ros start-up, {a.robot}, median of {a.repeat} (s; CPU = user + system)')
    print(f'  python -c pass            {py:7.3f} wall {cpu["", "python -c pass"]:7.3f} CPU')
    print(f'  bare planning in-process  {bare:7.3f}   (kernel loaded, modules imported)')
    cols = [f'{lab} {kind}' for kind in ('wall', 'CPU') for lab in trees]
    head = ''.join(f'{c:>12}' for c in cols)
    if len(trees) > 1:
        head += '  after/before: wall   CPU'
    print(f'  {"command":<22}{head}   after wall / (python + bare planning)')
    for name in cmds:
        w = [med[lab, name] for lab in trees]
        c = [cpu[lab, name] for lab in trees]
        row = ''.join(f'{v:12.3f}' for v in w + c)
        if len(trees) > 1:
            row += f'{w[1] / w[0]:20.2f}{c[1] / c[0]:6.2f}'
        print(f'  {name:<22}{row}   {w[-1] / (py + bare):8.2f}')
    print(f'phases of one plan run in-process (ms, median of {a.repeat})')
    print(f'  {"phase":<28}' + ''.join(f'{lab:>9}' for lab in trees))
    flag = 'scipy.interpolate loaded (1/0)'
    steps = [k for k in ph['after'] if k != flag]
    for k in steps:
        print(f'  {k:<28}' + ''.join(f'{ph[lab][k]:9.1f}' for lab in trees))
    total = {lab: sum(ph[lab][k] for k in steps) for lab in trees}
    print(f'  {"total":<28}' + ''.join(f'{total[lab]:9.1f}' for lab in trees))
    print(f'  {flag:<28}' + ''.join(f'{ph[lab][flag]:9.0f}' for lab in trees))
    print('import self-time of the plan run by top-level package (ms, one run)')
    imp = {lab: _import_self_ms(tree, plan_args) for lab, tree in trees.items()}
    top = [k for k, _ in imp['after'].most_common(12)]
    top += [k for k, _ in imp.get('before', imp['after']).most_common(12) if k not in top]
    print(f'  {"package":<28}' + ''.join(f'{lab:>9}' for lab in trees))
    for k in top:
        print(f'  {k:<28}' + ''.join(f'{imp[lab][k]:9.1f}' for lab in trees))
    print(f'  {"all":<28}' + ''.join(f'{sum(imp[lab].values()):9.1f}' for lab in trees))


if __name__ == '__main__':
    main()
