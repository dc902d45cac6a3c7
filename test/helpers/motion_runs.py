"""Seeded MuJoCo runs of a robot's random smooth shape motion, and rough joint data made from
them (the replay and fusion cases of issue 22: test_replay_midpoints, test_replay_smoother,
bench/scenarios.py)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from gauge_ros.model import resolve_robot
from gauge_ros.sim import FreeFloatingSim
from gauge_ros.trajectory import JointTrajectory

__all__ = ['motion_run', 'rough']


def motion_run(robot, seed, T, rate_hz, timestep, moving=8, amplitude=0.45, spin=None, xml=None):
    """MuJoCo run (zero gravity) of ``robot``: ``moving`` random joints, sines of 0.5-1.5 Hz
    under an envelope that starts and ends at rest, sampled at ``rate_hz``; ``spin``: the
    base's initial angular velocity (L != 0); ``xml``: the URDF the simulator runs (default the
    bundled one).  Returns (the URDF text, the root link, the SimRecord)."""
    xml = resolve_robot(robot).read_text() if xml is None else xml
    sim = FreeFloatingSim(xml, timestep=timestep, base_angular_velocity=spin)
    names = list(sim.joint_names)
    q0 = np.asarray(sim.joint_positions(), dtype=float)
    rng = np.random.default_rng(seed)
    tt = np.linspace(0, T, int(T * 100) + 1)
    env = np.sin(np.pi * tt / T) ** 2
    q = np.tile(q0, (tt.size, 1))
    for j in rng.choice(len(names), size=min(moving, len(names)), replace=False):
        f, ph = rng.uniform(0.5, 1.5), rng.uniform(0, 6)
        q[:, j] += amplitude * env * np.sin(2 * np.pi * f * tt + ph)
    sim.set_trajectory(JointTrajectory(names, tt, q, np.gradient(q, tt, axis=0)))
    return xml, sim.root_link, sim.record(T, rate_hz)


def rough(rec: Any, seed: int, every: int = 10) -> Any:
    """Every ``every``-th sample of a fine record, each moved by up to +-20 % of the period,
    2 % of them dropped, 2e-4 rad of encoder noise added."""
    rng = np.random.default_rng(seed)
    base = np.arange(0, len(rec.t) - every - 2, every)
    idx = np.clip(base + rng.integers(-every // 5, every // 5 + 1, base.size), 0, len(rec.t) - 1)
    idx[0] = 0
    idx = np.unique(idx)
    idx = idx[rng.random(idx.size) > 0.02]
    n = rec.t.size
    fields = {
        f.name: getattr(rec, f.name)[idx]
        for f in dataclasses.fields(rec)
        if isinstance(getattr(rec, f.name), np.ndarray) and getattr(rec, f.name).shape[:1] == (n,)
    }
    out = dataclasses.replace(rec, **fields)
    return dataclasses.replace(out, q=out.q + 2e-4 * rng.standard_normal(out.q.shape))
