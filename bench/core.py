#!/usr/bin/env python3
"""Benchmark the live hot path of the gauge estimator on the G1 humanoid (29 joints).

Per joint-state sample: Omega = (I^S)^-1 L^S from FreeFloatingModel.gauge_terms (one Pinocchio
ccrba call) plus the attitude update AttitudeIntegrator.push (RKMK4 on SO(3)), against a bare
``pinocchio.computeCentroidalMap`` call on the same configurations, in the same run.
Prints microseconds per sample and the ratio (aim: <= 1.5x).  No timing asserts anywhere.

    .venv/bin/python bench/core.py [--robot g1] [--samples 5000] [--rounds 7]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import pinocchio as pin

from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import AttitudeIntegrator
from gauge_ros.model import FreeFloatingModel


def main(argv=None) -> int:
    """Run the benchmark (``argv``: the command line, default ``sys.argv[1:]``); returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--robot', default='g1')
    ap.add_argument('--samples', type=int, default=5000)
    ap.add_argument('--rounds', type=int, default=7)
    ap.add_argument('--reference-frame', default=None)
    args = ap.parse_args(argv)
    model = FreeFloatingModel.from_robot(args.robot, args.reference_frame)
    n, N = model.n, args.samples
    rng = np.random.default_rng(0)
    # a smooth 1 kHz joint motion inside the limits: q(t) = mid + amp sin(w t + phase)
    t = np.arange(N) * 1e-3
    lo = np.where(np.isfinite(model.lower), model.lower, -1.0)
    hi = np.where(np.isfinite(model.upper), model.upper, 1.0)
    mid, amp = 0.5 * (lo + hi), 0.3 * (hi - lo)
    w, ph = rng.uniform(1.0, 4.0, n), rng.uniform(0, 2 * np.pi, n)
    q = mid + amp * np.sin(np.outer(t, w) + ph)
    qd = amp * w * np.cos(np.outer(t, w) + ph)
    qpin = [model.pin_configuration(qk) for qk in q]
    pm = model.pin_model
    data = pm.createData()
    cmap = pin.computeCentroidalMap

    def bare():
        for k in range(N):
            cmap(pm, data, qpin[k])

    def ours():
        integ = AttitudeIntegrator()
        gauge_terms, push = model.gauge_terms, integ.push
        for k in range(N):
            push(t[k], gauge_terms(q[k], qd[k]).Omega)
        return integ

    def terms_only():
        gauge_terms = model.gauge_terms
        for k in range(N):
            gauge_terms(q[k], qd[k])

    def push_only():
        Om = np.array([0.1, -0.2, 0.3])
        integ = AttitudeIntegrator()
        push = integ.push
        for k in range(N):
            push(t[k], Om)

    def timed(fn):
        t0 = time.perf_counter()
        fn()
        return (time.perf_counter() - t0) / N * 1e6

    res = {
        'bare computeCentroidalMap': [],
        'gauge_terms + push': [],
        'gauge_terms only': [],
        'push only': [],
    }
    fns = {
        'bare computeCentroidalMap': bare,
        'gauge_terms + push': ours,
        'gauge_terms only': terms_only,
        'push only': push_only,
    }
    for fn in fns.values():  # warm-up
        fn()
    for _ in range(args.rounds):  # interleaved, so machine load hits all alike
        for name, fn in fns.items():
            res[name].append(timed(fn))
    R = ours().R
    print(
        f'robot {args.robot}: {n} joints, nv = {pm.nv}, {N} samples x {args.rounds} rounds '
        f'(reference frame {model.reference_frame}); '
        f'python {sys.version.split()[0]}, pin {pin.__version__}'
    )
    for name, v in res.items():
        print(f'  {name:28s} min {min(v):7.2f} us   median {statistics.median(v):7.2f} us / sample')
    b, o = min(res['bare computeCentroidalMap']), min(res['gauge_terms + push'])
    bm, om = (
        statistics.median(res['bare computeCentroidalMap']),
        statistics.median(res['gauge_terms + push']),
    )
    print(
        f'ratio (Omega + attitude update) / bare computeCentroidalMap: {o / b:.2f}x (min), '
        f'{om / bm:.2f}x (median); target <= 1.5x'
    )
    print(
        f'  final attitude angle after {N / 1000:.1f} s: '
        f'{np.degrees(np.linalg.norm(so3.log(R))):.3f} deg'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
