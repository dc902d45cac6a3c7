#!/usr/bin/env python3
"""Fingerprint of the attitude planner: one sha256 per request over the exact plan arrays.

Plans a fixed set of requests (falling_cat, planar_three_link, satellite_arm, solo12, g1, the
hextilt and panda from its ready pose; the velocity and the effort objective; a final shape,
a joint subset, angular momentum, and a refusal per robot family) and prints, per case, the
sha256 of the bytes of every plan array (trajectory times, positions, velocities,
accelerations, path coefficients, target and predicted rotation), the ``repr`` of every
report field (errors, ratios, durations, loops, iterations, clock, limiting limit) and, for a
refusal, the error class and its message.  The planning time is the only field left out.

It runs against the API before the split of ``planning/planner.py`` (``planning.effort.
plan_attitude`` with ``objective=``) and after it (``planning.plan_attitude`` with
``objective=``), whichever it finds.  Compare the outputs byte for byte::

    cd /work/base && PYTHONPATH=/work/base .venv/bin/python bench/fingerprint_plans.py > a.txt
    cd WT && PYTHONPATH=WT .venv/bin/python bench/fingerprint_plans.py > b.txt
    diff a.txt b.txt   # no output: every plan is bit for bit the same

About 2-3 minutes on one core.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import gauge_ros.planning as planning
from gauge_ros.gauge import so3
from gauge_ros.model import PANDA_READY, FreeFloatingModel, resolve_robot


def _entry() -> Callable[..., Any]:
    """The planner entry that takes ``objective=`` (new API first, then the old one)."""
    if 'objective' in inspect.signature(planning.plan_attitude).parameters:
        return planning.plan_attitude
    from gauge_ros.planning import effort  # noqa: PLC0415 - the API before the split only

    return effort.plan_attitude


def rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), degrees (computed here, independent of the API)."""
    r, p, y = (math.radians(a) for a in (roll, pitch, yaw))
    return so3.exp([0, 0, y]) @ so3.exp([0, p, 0]) @ so3.exp([r, 0, 0])


def skew(deg: float) -> np.ndarray:
    """``deg`` about the skew axis of test_planning_retime's weak-servo target."""
    axis = np.array([0.4559393266627619, 0.8729870494850291, -0.17324243658448926])
    return so3.exp(axis / np.linalg.norm(axis) * math.radians(deg))


PLANAR_START = {'left_joint': 0.6, 'right_joint': -0.6}
SAT_START = {'arm_joint2': 0.8, 'arm_joint4': 1.2, 'arm_joint6': 0.6}
_V, _E = 'velocity', 'effort'
#: (name, robot, target, duration, objective, keyword arguments)
CASES: list[tuple[str, str, Any, float, str, dict[str, Any]]] = [
    ('cat roll 23', 'falling_cat', so3.exp([0.4, 0, 0]), 2.0, _V, {}),
    ('cat quat', 'falling_cat', np.array([0.98, 0.199, 0.0, 0.0]), 2.0, _V, {}),
    ('cat refusal', 'falling_cat', rpy(170, 0, 0), 0.3, _V, {}),
    ('cat L', 'falling_cat', so3.exp([0.3, 0, 0]), 2.0, _V, {'angular_momentum': [5e-4, 0, 0]}),
    ('cat L refusal', 'falling_cat', so3.exp([0.3, 0, 0]), 2.0, _V,
     {'angular_momentum': [0.01, 0, 0]}),
    ('cat 1 joint refusal', 'falling_cat', so3.exp([0.3, 0, 0]), 2.0, _V,
     {'joints': ['spine_pitch']}),
    ('cat rate 20', 'falling_cat', so3.exp([0.3, 0, 0]), 2.0, _V, {'rate_hz': 20.0}),
    ('cat off-axis refusal', 'falling_cat', so3.exp([0, 0.2, 0.1]), 2.0, _V, {}),
    ('cat times', 'falling_cat', so3.exp([0.2, 0, 0]), 2.0, _V,
     {'trajectory_times': np.linspace(0.0, 2.0, 7)}),
    ('planar yaw', 'planar_three_link', rpy(0, 0, 17), 3.0, _V, {'start': PLANAR_START}),
    ('planar yaw effort', 'planar_three_link', rpy(0, 0, 17), 3.0, _E, {'start': PLANAR_START}),
    ('planar roll refusal', 'planar_three_link', rpy(20, 0, 0), 3.0, _V, {}),
    ('satellite 3-axis', 'satellite_arm', rpy(10, -8, 15), 9.0, _V, {'start': SAT_START}),
    ('satellite effort', 'satellite_arm', rpy(0, 0, 15), 9.0, _E, {'start': SAT_START}),
    ('solo yaw 30', 'solo12', rpy(0, 0, 30), 6.0, _V, {}),
    ('solo yaw 30 effort', 'solo12', rpy(0, 0, 30), 6.0, _E, {}),
    ('solo final', 'solo12', rpy(0, 0, 20), 4.0, _V,
     {'final': {'FL_HFE': 0.3}, 'return_to_start': False}),
    ('solo free end', 'solo12', rpy(0, 0, 10), 4.0, _V, {'return_to_start': False}),
    ('solo acc limit', 'solo12', rpy(0, 10, 0), 6.0, _V, {'acceleration_limit': 2.0}),
    ('solo yaw 90 in 0.5 s', 'solo12', rpy(0, 0, 90), 0.5, _V, {}),
    ('g1 3-axis', 'g1', rpy(10, 10, 10), 9.0, _V, {}),
    ('g1 pitch 45 in 1 s', 'g1', rpy(0, 45, 0), 1.0, _V, {}),
    ('g1 refusal', 'g1', rpy(0, 45, 0), 0.3, _V, {}),
    ('hextilt yaw 10', 'hextilt', rpy(0, 0, 10), 8.0, _V, {}),
    ('hextilt yaw 10 effort', 'hextilt', rpy(0, 0, 10), 8.0, _E, {}),
    ('hextilt skew 20 (replan clock)', 'hextilt', skew(20), 6.0, _V, {}),
    ('hextilt refusal', 'hextilt', rpy(0, 0, 10), 1.5, _V, {}),
    ('hextilt effort L refusal', 'hextilt', rpy(0, 0, 10), 8.0, _E,
     {'angular_momentum': [0, 0, 0.1]}),
    ('panda 1.5 s', 'panda', rpy(0, 0, 20), 1.5, _V, {'start': PANDA_READY}),
    ('panda 3 s', 'panda', rpy(0, 0, 20), 3.0, _V, {'start': PANDA_READY}),
    ('panda refusal', 'panda', rpy(0, 0, 20), 1.0, _V, {'start': PANDA_READY}),
]  # fmt: skip

_MODELS: dict[str, FreeFloatingModel] = {}


def model(name: str) -> FreeFloatingModel:
    """The robot model, loaded once."""
    if name not in _MODELS:
        _MODELS[name] = FreeFloatingModel.from_urdf_file(resolve_robot(name))
    return _MODELS[name]


def digest(plan: Any) -> str:
    """sha256 over the exact bytes of a plan (all but its planning time)."""
    h = hashlib.sha256()
    tr = plan.trajectory
    arrays = [tr.times, tr.positions, tr.velocities, tr.accelerations,
              plan.target_rotation, plan.predicted_rotation]  # fmt: skip
    if plan.path is not None:
        arrays += [plan.path.C, plan.path.q0_full, plan.path.idx]
        h.update(repr((plan.path.basis.K, plan.path.basis.linear, plan.path.clock_name)).encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(repr((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    h.update(repr(list(tr.joint_names)).encode())
    fields = ['predicted_error', 'moved_joints', 'iterations', 'integrator', 'internal_error',
              'peak_velocity_ratio', 'loop_closure', 'duration', 'peak_acceleration_ratio',
              'peak_effort_ratio', 'peak_effort', 'peak_effort_joint', 'effort_integral',
              'shortest_duration', 'design_duration', 'limiting', 'clock']  # fmt: skip
    for f in fields:
        h.update(f'{f}={getattr(plan, f)!r};'.encode())
    for lp in plan.loops:
        h.update(repr((lp.joints, lp.loops, lp.area, lp.curvature, lp.achieved_area)).encode())
    return h.hexdigest()


def main() -> int:
    """Print one line per case: name, sha256 (or the refusal's class and sha256 of it)."""
    plan_attitude = _entry()
    t_all = time.perf_counter()
    for name, robot, target, T, objective, kw in CASES:
        m = model(robot)
        t0 = time.perf_counter()
        try:
            plan = plan_attitude(m, target, T, objective=objective, **kw)
        except Exception as exc:  # a crash is behaviour to fingerprint too
            msg = f'{type(exc).__name__}: {exc}'
            line = f'refused {hashlib.sha256(msg.encode()).hexdigest()}  {msg}'
        else:
            line = f'plan {digest(plan)}'
        print(f'{name:34s} {line}', flush=True)
        print(f'  ({time.perf_counter() - t0:.1f} s)', file=sys.stderr)
    print(f'total {time.perf_counter() - t_all:.0f} s', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
