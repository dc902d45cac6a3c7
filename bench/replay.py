#!/usr/bin/env python3
"""Benchmark ``gauge-ros replay --csv`` on a 60 s, 1 kHz G1 log (29 joints, 60,000 samples).

Builds the bag (robot_description + joint_states with positions and velocities, a smooth motion
inside the joint limits) with our writer, then times, in the same run and the same way (each a
fresh ``sys.executable`` process, best of ``--rounds``):

* ``gauge-ros replay BAG --csv OUT`` -- the whole offline pipeline (read, decode, two exact
  centroidal evaluations per sample for the RKMK4 mid-steps, integration, CSV);
* the minimal pipeline: read the bag, deserialize each JointState (rclpy), put the positions
  into a Pinocchio configuration and call ``pinocchio.computeCentroidalMap`` once per sample;
  with the ``mcap`` library's reader and with our reader.

Prints wall-clock seconds, microseconds per sample and the ratios (aim: <= 1.0x).  No asserts.

    .venv/bin/python bench/replay.py [--seconds 60] [--rate 1000] [--rounds 3] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

BASELINE = textwrap.dedent('''
    import sys, time
    import numpy as np
    import pinocchio as pin
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    bag, reader_kind, urdf = sys.argv[1], sys.argv[2], sys.argv[3]
    t0 = time.perf_counter()
    model = pin.buildModelFromUrdf(urdf, pin.JointModelFreeFlyer())
    data = model.createData()
    qp = pin.neutral(model)
    index = {model.names[j]: model.idx_qs[j] for j in range(2, model.njoints)}
    cols = None
    n = 0
    if reader_kind == 'mcap':
        import glob
        from mcap.reader import make_reader
        def messages():
            for f in sorted(glob.glob(bag + '/*.mcap')):
                with open(f, 'rb') as fh:
                    records = make_reader(fh).iter_messages(topics=['/joint_states'])
                    for schema, channel, msg in records:
                        yield msg.data
    else:
        from gauge_ros.io import BagReader
        def messages():
            for rec in BagReader(bag).messages('/joint_states'):
                yield rec.data
    for raw in messages():
        m = deserialize_message(raw, JointState)
        if cols is None:
            cols = np.array([index[nm] for nm in m.name])
        qp[cols] = m.position
        pin.computeCentroidalMap(model, data, qp)
        n += 1
    print(n, time.perf_counter() - t0)
''')


def build_bag(path: Path, seconds: float, rate: float) -> tuple[int, str]:
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from gauge_ros.io import BagWriter
    from gauge_ros.io import qos as qosmod
    from gauge_ros.io.serde import serialize
    from gauge_ros.model import FreeFloatingModel, resolve_robot

    urdf = resolve_robot('g1')
    xml = Path(urdf).read_text()
    model = FreeFloatingModel.from_urdf_string(xml)
    n, N = model.n, int(round(seconds * rate))
    rng = np.random.default_rng(0)
    lo = np.where(np.isfinite(model.lower), model.lower, -1.0)
    hi = np.where(np.isfinite(model.upper), model.upper, 1.0)
    mid, amp = 0.5 * (lo + hi), 0.3 * (hi - lo)
    w, ph = rng.uniform(1.0, 4.0, n), rng.uniform(0, 2 * np.pi, n)
    t0 = 1_700_000_000_000_000_000
    dt = int(round(1e9 / rate))
    with BagWriter(path) as bw:
        bw.add_topic(
            '/robot_description',
            'std_msgs/msg/String',
            qos_profiles=[qosmod.default_profile(durability='transient_local')],
        )
        bw.add_topic(
            '/joint_states', 'sensor_msgs/msg/JointState', qos_profiles=[qosmod.default_profile()]
        )
        bw.write_message('/robot_description', String(data=xml), t0 - 1)
        m = JointState(name=list(model.joint_names))
        for k in range(N):
            tk = k / rate
            m.position = (mid + amp * np.sin(w * tk + ph)).tolist()
            m.velocity = (amp * w * np.cos(w * tk + ph)).tolist()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t0 + k * dt, 1_000_000_000)
            bw.write('/joint_states', serialize(m), t0 + k * dt + 100_000)
    return N, str(urdf)


def timed(cmd, env) -> tuple[float, float]:
    """(wall seconds, CPU seconds user+sys) of one child process."""
    import resource

    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f'command failed: {" ".join(cmd)}\n{r.stderr[-2000:]}')
    return dt, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=60.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--keep', metavar='DIR', help='build the bag in DIR and keep it')
    args = ap.parse_args(argv)

    from gauge_ros.rosenv import ensure_local_discovery

    ensure_local_discovery()
    env = dict(os.environ)
    env.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='gauge_ros_bench_log_'))
    work = (
        Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='gauge_ros_bench_replay_'))
    )
    work.mkdir(parents=True, exist_ok=True)
    bag = work / 'g1_log'
    t = time.perf_counter()
    if bag.exists():
        from gauge_ros.io import BagReader

        with BagReader(bag) as r:
            N = r.topics['/joint_states'].message_count
        from gauge_ros.model import resolve_robot

        urdf = str(resolve_robot('g1'))
    else:
        N, urdf = build_bag(bag, args.seconds, args.rate)
    size = sum(p.stat().st_size for p in bag.glob('*.mcap'))
    built = time.perf_counter() - t
    print(f'bag: {bag} ({N} joint states, {size / 1e6:.1f} MB), built in {built:.1f} s')

    py = sys.executable
    csv_out = work / 'out.csv'
    runs = {
        'gauge-ros replay --csv': [
            py,
            '-m',
            'gauge_ros.cli',
            'replay',
            str(bag),
            '--csv',
            str(csv_out),
            '--no-progress',
        ],
        'minimal: mcap reader + rclpy deserialize + computeCentroidalMap': [
            py,
            '-c',
            BASELINE,
            str(bag),
            'mcap',
            urdf,
        ],
        'minimal: our reader + rclpy deserialize + computeCentroidalMap': [
            py,
            '-c',
            BASELINE,
            str(bag),
            'ours',
            urdf,
        ],
        'python startup + imports only': [
            py,
            '-c',
            'import numpy, pinocchio, rclpy, gauge_ros.replay, sensor_msgs.msg',
        ],
    }
    best = {k: float('inf') for k in runs}
    cpu = {k: float('inf') for k in runs}
    for _ in range(max(1, args.rounds)):
        for name, cmd in runs.items():  # interleaved: the same machine load for all
            wall, c = timed(cmd, env)
            best[name] = min(best[name], wall)
            cpu[name] = min(cpu[name], c)
    rows = list(csv_out.read_text().splitlines())
    print(f'CSV: {len(rows) - 1} rows, header {rows[0]}')
    print(
        f'{"(best of " + str(args.rounds) + ")":66s} {"wall":>9s}  {"us/sample":>9s}  {"CPU":>8s}'
    )
    for name, sec in best.items():
        print(f'{name:66s} {sec:7.3f} s  {sec / N * 1e6:9.2f}  {cpu[name]:6.3f} s')
    for name in list(runs)[1:3]:
        print(
            f'ratio replay / [{name}]: wall {best[list(runs)[0]] / best[name]:.2f}x, '
            f'CPU {cpu[list(runs)[0]] / cpu[name]:.2f}x'
        )
    if not args.keep:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
