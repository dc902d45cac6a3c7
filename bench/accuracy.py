#!/usr/bin/env python3
"""Accuracy table of the attitude integrators on the closed-form cases (prints; no asserts).

    .venv/bin/python bench/accuracy.py [--hz 500 1000]

Columns: batch with velocities, batch positions only, streaming AttitudeIntegrator (no lag),
streaming with +-10 % stamp jitter, naive (Lie-)Euler; errors in rad (geodesic angle).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import quad

from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import AttitudeIntegrator, integrate_shape_path

# the closed-form cases are test helpers (test/helpers/cases.py)
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from helpers.cases import KaneScherCat, Rotors, Turntable, smoothstep5, timed_polygon


def _c1_rect(t):
    tt = Turntable()
    q, qd = timed_polygon([[0.3, 0], [0.9, 0], [0.9, 1.5], [0.3, 1.5], [0.3, 0]], t, t[-1] / 4)
    return tt.connection, q, qd, so3.exp([0, 0, tt.rectangle_rotation(0.3, 0.9, 1.5)])


def _c1_open(t):
    tt = Turntable()

    def r(x):
        return 0.6 + 0.3 * np.sin(1.3 * x)

    def phd(x):
        return 1.08 * np.cos(0.9 * x + 0.4) + 0.5

    q = np.stack([r(t), 1.2 * np.sin(0.9 * t + 0.4) + 0.5 * t], 1)
    qd = np.stack([0.39 * np.cos(1.3 * t), phd(t)], 1)
    ex = -quad(lambda x: tt.A_phi(r(x)) * phd(x), t[0], t[-1], epsabs=1e-14, epsrel=1e-14)[0]
    return tt.connection, q, qd, so3.exp([0, 0, ex])


def _c3_square(t):
    rot = Rotors()
    q, qd = timed_polygon(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]) * 1.0, t, t[-1] / 4)
    return rot.connection, q, qd, rot.square_rotation(1.0)


def _c7_flip(t):
    alpha, JI = np.radians(30), 0.25
    beta = KaneScherCat.beta_for_flip(alpha, JI)
    cat = KaneScherCat(J_over_I=JI)
    sg, dsg = smoothstep5(t / t[-1])
    th, thd = 2 * np.pi * sg, 2 * np.pi * dsg / t[-1]

    def f(x):
        return KaneScherCat.shape_of_theta(x, alpha, beta)

    h = 1e-5
    dq = (-f(th + 2 * h) + 8 * f(th + h) - 8 * f(th - h) + f(th - 2 * h)) / (12 * h)
    return cat.connection, f(th), dq * thd[:, None], so3.exp([0, np.pi, 0])


CASES = {
    "C1 rectangle (4 s)": (_c1_rect, 4.0),
    "C1 open path (3 s)": (_c1_open, 3.0),
    "C3 square eps=1 (4 s)": (_c3_square, 4.0),
    "C7 cat flip (1.5 s)": (_c7_flip, 1.5),
}


def run(hz_list=(500,)):
    """Print the attitude error of every case at every rate in ``hz_list`` (Hz)."""
    rng = np.random.default_rng(0)
    print(
        f"{'case':24s} {'Hz':>5s} {'with qdot':>10s} {'pos only':>10s} {'stream':>10s} "
        f"{'stream+jit':>10s} {'Euler':>10s}"
    )
    for name, (make, T) in CASES.items():
        for hz in hz_list:
            t = np.arange(0, int(round(T * hz)) + 1) / hz
            conn, q, qd, Rx = make(t)
            e_v = so3.angle_between(integrate_shape_path(conn, t, q, qd)[-1], Rx)
            e_p = so3.angle_between(integrate_shape_path(conn, t, q)[-1], Rx)
            e_e = so3.angle_between(integrate_shape_path(conn, t, q, qd, method="euler")[-1], Rx)
            Om = np.array([conn(a) @ b for a, b in zip(q, qd)])
            it = AttitudeIntegrator()
            for k in range(t.size):
                it.push(t[k], Om[k])
            e_s = so3.angle_between(it.R, Rx)
            # jittered stamps: same path sampled at t_k + U(-0.1, 0.1)/hz (ends fixed)
            tj = t.copy()
            tj[1:-1] += rng.uniform(-0.1, 0.1, t.size - 2) / hz
            _, qj, qdj, _ = make(tj)
            Omj = np.array([conn(a) @ b for a, b in zip(qj, qdj)])
            it.reset()
            for k in range(tj.size):
                it.push(tj[k], Omj[k])
            e_j = so3.angle_between(it.R, Rx)
            print(f"{name:24s} {hz:5d} {e_v:10.2e} {e_p:10.2e} {e_s:10.2e} {e_j:10.2e} {e_e:10.2e}")


def main(argv=None):
    """The command line: ``--hz`` rates; returns 0."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hz", type=int, nargs="+", default=[500])
    a = p.parse_args(argv)
    run(a.hz)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
