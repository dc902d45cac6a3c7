#!/usr/bin/env python3
"""Benchmark ``gauge-ros replay --csv`` on a 60 s, 1 kHz G1 log (29 joints, 60,000 samples).

Builds the bag (robot_description + joint_states with positions and velocities, a smooth motion
inside the joint limits) with our writer, then times, in the same run and the same way (each a
fresh ``sys.executable`` process, best of ``--rounds``):

* ``gauge-ros replay BAG --csv OUT`` -- the whole offline pipeline (read, decode, one
  centroidal evaluation per sample, the RKMK4 mid-steps from the local cubic (the default
  ``--midpoints connection``: the connection's local cubic), integration, CSV);
* the minimal pipeline: read the bag, deserialize each JointState (rclpy), put the positions
  into a Pinocchio configuration and call ``pinocchio.computeCentroidalMap`` once per sample;
  with the ``mcap`` library's reader and with our reader.

Prints wall-clock seconds, microseconds per sample and the ratios (aim: <= 1.0x).

Then, timed inside fresh processes (start-up and imports not counted, best of ``--rounds``;
the modules replay() imports lazily -- pinocchio, gauge_ros.model, rclpy's serialization and
std_msgs with its type support -- are imported before the clock starts, as the limit's are),
the replay against its physical limit -- our reader and batched numpy CDR decoding of every
JointState plus one ``pinocchio.computeCentroidalMap`` per sample (issue 14: target replay <=
1.3x that) -- for the whole-bag ``replay()`` and the chunked ``replay_chunks()`` (the fleet
path), each with ``--midpoints exact`` (two maps per sample), ``spline`` and ``connection``
(one; the default): wall and CPU time (user + system of the child: less sensitive to the load
of a shared machine) and peak RSS; and the peak
RSS of a chunked replay of a synthesised ``--long`` second bag (default one hour at 1 kHz,
3.6 M samples; 0 skips it).  No asserts.

    .venv/bin/python bench/replay.py [--seconds 60] [--rate 1000] [--rounds 3] [--keep DIR]
                                     [--long 3600] [--no-cli]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import struct
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from gauge_ros.io import BagReader, BagWriter
from gauge_ros.io import qos as qosmod
from gauge_ros.io.serde import deserialize, serialize
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.rosenv import ensure_local_discovery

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


def _motion(model, rate: float):
    """q(t) = mid + amp sin(w t + phase) per joint inside the limits, and the function that
    gives (positions, velocities) rows at sample indices ``k`` (t = k / rate)."""
    n = model.n
    rng = np.random.default_rng(0)
    lo = np.where(np.isfinite(model.lower), model.lower, -1.0)
    hi = np.where(np.isfinite(model.upper), model.upper, 1.0)
    mid, amp = 0.5 * (lo + hi), 0.3 * (hi - lo)
    w, ph = rng.uniform(1.0, 4.0, n), rng.uniform(0, 2 * np.pi, n)

    def at(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tk = (k / rate)[:, None]
        return mid + amp * np.sin(w * tk + ph), amp * w * np.cos(w * tk + ph)

    return at


def build_bag(path: Path, seconds: float, rate: float) -> tuple[int, str]:
    """The G1 log: robot_description + ``seconds * rate`` JointStates (positions and
    velocities of the 29 joints, header stamps every 1/rate s, log time 0.1 ms later).

    Fast enough for an hour at 1 kHz (3.6 M messages): one message is serialized by rclpy as
    a template (checked against rclpy for the first message of every block), the others are
    that template with the stamp and the two float64 arrays written in place by numpy (the
    last message of every block is checked by rclpy's deserializer)."""
    urdf = resolve_robot('g1')
    xml = Path(urdf).read_text()
    model = FreeFloatingModel.from_urdf_string(xml)
    n, N = model.n, int(round(seconds * rate))
    at = _motion(model, rate)
    t0 = 1_700_000_000_000_000_000
    dt = int(round(1e9 / rate))
    m = JointState(name=list(model.joint_names))
    marker_p, marker_v = np.arange(1.0, n + 1) * 1.25, np.arange(1.0, n + 1) * -2.5

    def message(k: int, pos, vel) -> bytes:
        m.position, m.velocity = list(map(float, pos)), list(map(float, vel))
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t0 + k * dt, 1_000_000_000)
        return serialize(m)

    template = np.frombuffer(message(0, marker_p, marker_v), dtype=np.uint8).copy()
    raw = template.tobytes()
    off_p = raw.find(struct.pack(f'<{n}d', *marker_p))
    off_v = raw.find(struct.pack(f'<{n}d', *marker_v))
    assert off_p > 0 and off_v > 0 and raw[:4] == b'\x00\x01\x00\x00'  # little-endian CDR
    block = 20_000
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
        for start in range(0, N, block):
            k = np.arange(start, min(N, start + block))
            pos, vel = at(k.astype(float))
            buf = np.tile(template, (k.size, 1))
            stamp = t0 + k * dt
            buf[:, 4:8] = (stamp // 1_000_000_000).astype('<i4').view(np.uint8).reshape(-1, 4)
            buf[:, 8:12] = (stamp % 1_000_000_000).astype('<u4').view(np.uint8).reshape(-1, 4)
            buf[:, off_p : off_p + 8 * n] = pos.astype('<f8').view(np.uint8)
            buf[:, off_v : off_v + 8 * n] = vel.astype('<f8').view(np.uint8)
            got = deserialize(buf[-1].tobytes(), 'sensor_msgs/msg/JointState')  # rclpy
            st = got.header.stamp.sec * 1_000_000_000 + got.header.stamp.nanosec
            if not (
                np.array_equal(got.position, pos[-1])
                and np.array_equal(got.velocity, vel[-1])
                and st == stamp[-1]
                and list(got.name) == list(model.joint_names)
            ):
                raise SystemExit('bench: the patched CDR does not deserialize to the motion')
            write = bw.write
            for i, row in enumerate(buf):
                write('/joint_states', row.tobytes(), int(stamp[i]) + 100_000)
    return N, str(urdf)


LIMIT = textwrap.dedent('''
    import json, resource, sys, time
    import numpy as np
    import pinocchio as pin
    from gauge_ros.io import BagReader
    from gauge_ros.io.cdr import decode_joint_states
    bag, urdf = sys.argv[1], sys.argv[2]
    model = pin.buildModelFromUrdf(urdf, pin.JointModelFreeFlyer())
    data = model.createData()
    index = {model.names[j]: model.idx_qs[j] for j in range(2, model.njoints)}
    t0, c0 = time.perf_counter(), time.process_time()
    with BagReader(bag) as r:
        _log, datas = r.read_topic('/joint_states')
    g = decode_joint_states(datas).groups[0]
    Q = np.tile(pin.neutral(model), (len(g.index), 1))
    Q[:, [index[nm] for nm in g.names]] = g.position
    t1, c1 = time.perf_counter(), time.process_time()
    cmap = pin.computeCentroidalMap
    for k in range(Q.shape[0]):
        cmap(model, data, Q[k])
    t2, c2 = time.perf_counter(), time.process_time()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(dict(n=Q.shape[0], wall=t2 - t0, cpu=c2 - c0, decode_wall=t1 - t0,
                          decode_cpu=c1 - c0, maps_wall=t2 - t1, maps_cpu=c2 - c1, rss=rss)))
''')

INPROCESS = textwrap.dedent('''
    import json, resource, sys, threading, time
    peak = {'RssAnon': 0, 'RssFile': 0}
    def sample():  # peak anonymous memory: ru_maxrss also counts the mmap'ed bag's pages
        while True:
            for line in open('/proc/self/status'):
                k = line.split(':')[0]
                if k in peak:
                    peak[k] = max(peak[k], int(line.split()[1]))
            time.sleep(0.05)
    threading.Thread(target=sample, daemon=True).start()
    from gauge_ros.replay import replay
    from gauge_ros.replay.fleet import RowStats
    from gauge_ros.replay.options import ReplayOptions
    from gauge_ros.replay.stream import replay_chunks
    # modules replay() imports lazily: not timed, as the limit imports pinocchio before its
    # clock starts (std_msgs' type support: rclpy imports it at the first robot_description)
    import pinocchio, rclpy.serialization, std_msgs.msg, gauge_ros.io.serde, gauge_ros.model
    std_msgs.msg.String.__class__.__import_type_support__()
    bag, mode = sys.argv[1], sys.argv[2]
    t0, c0 = time.perf_counter(), time.process_time()
    if mode in ('exact', 'spline', 'connection'):
        n = replay(bag, ReplayOptions(midpoints=mode)).n_samples
        extra = ''
    else:
        stats, n = RowStats(), 0
        mp = {'chunks-exact': 'exact', 'chunks-spline': 'spline'}.get(mode, 'connection')
        for c in replay_chunks(bag, ReplayOptions(midpoints=mp)):
            stats.add(c)
        n = stats.samples
        extra = stats.row(bag)['final_rotation_deg']  # not printed: keeps the work honest
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    anon = f"{peak['RssAnon'] / 1024:.0f}/{peak['RssFile'] / 1024:.0f}"
    print(json.dumps(dict(n=n, wall=dt, cpu=cpu, rss=rss, anon_file=anon)))
''')


def inside(cmd, env) -> dict:
    """What a child reports on its last stdout line (JSON): samples ``n``, ``wall`` and
    ``cpu`` seconds (process time: user + system of the child, less sensitive to the load of
    a shared machine than wall time), peak ``rss`` MB, and child-specific fields."""
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f'command failed: {" ".join(cmd[:3])}\n{r.stderr[-2000:]}')
    return json.loads(r.stdout.strip().splitlines()[-1])


def timed(cmd, env) -> tuple[float, float]:
    """(wall seconds, CPU seconds user+sys) of one child process."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f'command failed: {" ".join(cmd)}\n{r.stderr[-2000:]}')
    return dt, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def _bag(args: argparse.Namespace, work: Path) -> tuple[Path, int, str]:
    """The G1 log (built, or the one kept in ``--keep``): path, joint states, URDF path."""
    bag = work / 'g1_log'
    t = time.perf_counter()
    if bag.exists():
        with BagReader(bag) as r:
            N = r.topics['/joint_states'].message_count
        urdf = str(resolve_robot('g1'))
    else:
        N, urdf = build_bag(bag, args.seconds, args.rate)
    size = sum(p.stat().st_size for p in bag.glob('*.mcap'))
    built = time.perf_counter() - t
    print(f'bag: {bag} ({N} joint states, {size / 1e6:.1f} MB), built in {built:.1f} s')
    return bag, N, urdf


def _cli_timings(
    args: argparse.Namespace, env: dict[str, str], work: Path, bag: Path, N: int, urdf: str
) -> None:
    """``gauge-ros replay --csv`` against the minimal pipelines, in fresh processes."""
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
    if args.no_cli:
        runs = {}
    best = {k: float('inf') for k in runs}
    cpu = {k: float('inf') for k in runs}
    for _ in range(max(1, args.rounds) if runs else 0):
        for name, cmd in runs.items():  # interleaved: the same machine load for all
            wall, c = timed(cmd, env)
            best[name] = min(best[name], wall)
            cpu[name] = min(cpu[name], c)
    if runs:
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
    print(f'load average: {" ".join(f"{x:.2f}" for x in os.getloadavg())}')


def _inproc_timings(
    args: argparse.Namespace, env: dict[str, str], bag: Path, urdf: str
) -> tuple[dict[str, dict], list[str]]:
    """replay() and replay_chunks() against the limit, timed inside fresh processes: the
    results by name, and the names in order."""
    py = sys.executable
    inproc = {
        'limit: our reader + numpy decode + computeCentroidalMap x1': [
            py,
            '-c',
            LIMIT,
            str(bag),
            urdf,
        ],
        'replay() whole bag, --midpoints exact (2 centroidal maps / sample)': [
            py,
            '-c',
            INPROCESS,
            str(bag),
            'exact',
        ],
        'replay() whole bag, --midpoints spline (1 centroidal map / sample)': [
            py,
            '-c',
            INPROCESS,
            str(bag),
            'spline',
        ],
        'replay() whole bag, --midpoints connection (1 map / sample, default)': [
            py,
            '-c',
            INPROCESS,
            str(bag),
            'connection',
        ],
        'replay_chunks() in chunks, --midpoints exact': [
            py,
            '-c',
            INPROCESS,
            str(bag),
            'chunks-exact',
        ],
        'replay_chunks() in chunks, --midpoints spline': [
            py,
            '-c',
            INPROCESS,
            str(bag),
            'chunks-spline',
        ],
        'replay_chunks() in chunks, --midpoints connection (fleet path, default)': [
            py,
            '-c',
            INPROCESS,
            str(bag),
            'chunks',
        ],
    }
    got: dict[str, dict] = {}
    for _ in range(max(1, args.rounds)):
        for name, cmd in inproc.items():  # interleaved: the same machine load for all
            r = inside(cmd, env)
            best_r = got.setdefault(name, r)
            for k, v in r.items():  # best of the rounds, each time separately
                if isinstance(v, float) and k != 'rss':
                    best_r[k] = min(best_r[k], v)
            best_r['rss'] = max(best_r['rss'], r['rss'])
    print(
        f'{"in-process, timed inside (best of " + str(args.rounds) + ")":66s} '
        f'{"wall":>9s}  {"us/sample":>9s}  {"CPU":>8s}  {"peak RSS":>9s}  anon/file MB'
    )
    for name, r in got.items():
        print(
            f'{name:66s} {r["wall"]:7.3f} s  {r["wall"] / r["n"] * 1e6:9.2f}  '
            f'{r["cpu"]:6.3f} s  {r["rss"]:6.0f} MB  {r.get("anon_file", "-")}'
        )
    lim = got[list(inproc)[0]]
    print(
        f'  of the limit: decoding {lim["decode_wall"]:.3f} s (CPU {lim["decode_cpu"]:.3f} s), '
        f'computeCentroidalMap {lim["maps_wall"]:.3f} s (CPU {lim["maps_cpu"]:.3f} s)'
    )
    # RKMK4 with exact mid-steps: two maps per sample (spline: one)
    floor = {k: lim[k] + lim[f'maps_{k}'] for k in ('wall', 'cpu')}
    for name in list(inproc)[1:]:
        r = got[name]
        label = name.split(' (')[0]
        print(
            f'ratio {label} / limit: wall {r["wall"] / lim["wall"]:.2f}x, '
            f'CPU {r["cpu"] / lim["cpu"]:.2f}x (target <= 1.3x); / (decode + 2 maps per '
            f'sample): wall {r["wall"] / floor["wall"]:.2f}x, CPU {r["cpu"] / floor["cpu"]:.2f}x'
        )
    print(f'load average: {" ".join(f"{x:.2f}" for x in os.getloadavg())}')
    return got, list(inproc)


def _long_rss(
    args: argparse.Namespace,
    env: dict[str, str],
    work: Path,
    got: dict[str, dict],
    names: list[str],
) -> None:
    """Peak RSS of a chunked replay of the ``--long`` bag, beside the 60 s bag's."""
    py = sys.executable
    long_bag = work / 'g1_long'
    t = time.perf_counter()
    NL, _ = build_bag(long_bag, args.long, args.rate)
    size = sum(p.stat().st_size for p in long_bag.glob('*.mcap'))
    print(
        f'long bag: {args.long:g} s, {NL} joint states, {size / 1e6:.0f} MB, '
        f'built in {time.perf_counter() - t:.0f} s'
    )
    r = inside([py, '-c', INPROCESS, str(long_bag), 'chunks'], env)
    ch, wh = got[names[4]], got[names[2]]
    print(
        f'replay_chunks() of the long bag: {r["wall"]:.1f} s '
        f'({r["wall"] / r["n"] * 1e6:.2f} us/sample, CPU {r["cpu"]:.1f} s), peak RSS '
        f'{r["rss"]:.0f} MB (peak anonymous / file-backed MB: {r["anon_file"]}; the bag is '
        "mmap'ed)"
    )
    print(
        f'  60 s bag: chunked {ch["rss"]:.0f} MB ({ch["anon_file"]}), '
        f'whole {wh["rss"]:.0f} MB ({wh["anon_file"]})'
    )
    shutil.rmtree(long_bag, ignore_errors=True)


def main(argv=None) -> int:
    """Build the bag, time the runs, print the table (no asserts); returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=60.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--keep', metavar='DIR', help='build the bag in DIR and keep it')
    ap.add_argument('--long', type=float, default=3600.0, help='seconds of the RSS bag (0: skip)')
    ap.add_argument(
        '--no-cli', action='store_true', help='skip the CLI-vs-minimal timings (only the limit)'
    )
    args = ap.parse_args(argv)

    ensure_local_discovery()
    env = dict(os.environ)
    env.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='gauge_ros_bench_log_'))
    work = (
        Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='gauge_ros_bench_replay_'))
    )
    work.mkdir(parents=True, exist_ok=True)
    bag, N, urdf = _bag(args, work)
    _cli_timings(args, env, work, bag, N, urdf)
    got, names = _inproc_timings(args, env, bag, urdf)
    if args.long > 0:
        _long_rss(args, env, work, got, names)
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
