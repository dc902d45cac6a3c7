#!/usr/bin/env python3
"""Fingerprint of the offline replay, the bag io and the MuJoCo simulator: one sha256 per case.

Proves a refactor of ``gauge_ros/replay``, ``gauge_ros/io`` and ``gauge_ros/sim`` changed no
bit: run it against the old tree and the new one and compare the two outputs line by line
(``diff``).  It works with the old replay API (``replay(bag, **options)``, options with
``out_dir``) and the new one (``replay(bag, options, *, progress)``), told apart by feature
detection.

The input bags are made ONCE (MuJoCo runs written by the test helpers ``test/helpers/
sim_bags.py`` and ``imu_bags.py``: the falling cat clean and with bad messages, its 1 kHz run
with a noisy biased gyro, clean and with bad messages, and solo12 running one leg circle) into
``--bags`` (default ``/work/fp/bags``) the first time, so both trees replay the very same
files.  Each run also simulates and writes those bags afresh into a temporary directory and
hashes the simulator's arrays and the written bag files (the sim and the writer are
fingerprinted too).

Cases: ``replay()`` with default options, each ``--midpoints`` rule (spline, exact, causal),
``--imu`` fuse / latch / off (whole-bag and causal), a non-default gyro noise density,
``replay_chunks()`` (64-sample chunks, spline and exact; streaming and fallback bags), the fleet
replay with jobs 1 (summary text and every per-bag CSV), the bytes of ``write_csv`` and
``write_bag``, and the other formats: the shared cat, cat_bad and imu bags copied with
``rosbags``' writers to rosbag2 sqlite3 (``.db3``, Humble typestore) and to a ROS 1 bag with
ROS 2 field layouts (no ``Header.seq``, the formats test's old fixture), each read back
(every record's CDR bytes) and replayed.  A hash covers the exact bytes
(``ndarray.tobytes()``, ``repr`` of floats and dicts), never a tolerance.

    cd /work/base && PYTHONPATH=/work/base .venv/bin/python \
        /work/wt/replay/bench/fingerprint_replay.py > /work/fp/replay_base.txt
    # or an older commit of this tree, checked out beside it:
    git worktree add --detach /work/wt/ros1-base START_COMMIT
    cd /work/wt/ros1-base && PYTHONPATH=/work/wt/ros1-base .venv/bin/python \
        /work/wt/ros1/bench/fingerprint_replay.py > /work/fp/ros1_base.txt
    cd WT && PYTHONPATH=WT .venv/bin/python bench/fingerprint_replay.py > /tmp/new.txt
    diff /work/fp/replay_base.txt /tmp/new.txt && echo identical

The tree is the one ``gauge_ros`` is imported from (its ``test/helpers`` make the bags).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import inspect
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

import gauge_ros

TREE = Path(gauge_ros.__file__).resolve().parent.parent
sys.path.insert(0, str(TREE / 'test'))

# the tree's test helpers and what they need, after sys.path names the tree's test/
from helpers.imu_bags import sim_imu_bag  # noqa: E402
from helpers.sim_bags import T0_NS, sim_joint_bag  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from gauge_ros.io import BagWriter, open_bag  # noqa: E402
from gauge_ros.io import qos as qosmod  # noqa: E402
from gauge_ros.io.serde import deserialize  # noqa: E402
from gauge_ros.model import resolve_robot  # noqa: E402
from gauge_ros.nodes.convert import ns_to_stamp  # noqa: E402
from gauge_ros.replay import fleet, replay, write_bag, write_csv  # noqa: E402
from gauge_ros.replay.csv_writer import write_csv_chunks  # noqa: E402
from gauge_ros.replay.result import ReplayResult, Restart  # noqa: E402
from gauge_ros.replay.stream import replay_chunks  # noqa: E402
from gauge_ros.sim import FreeFloatingSim, circle_loop  # noqa: E402

NEW_API = 'options' in inspect.signature(replay).parameters
try:
    from gauge_ros.replay.options import ReplayOptions  # new home
except ImportError:
    ReplayOptions = fleet.ReplayOptions
FLEET_OUT_DIR_FIELD = 'out_dir' in {f.name for f in dataclasses.fields(ReplayOptions)}


def _h(*parts: Any) -> str:
    """sha256 over the exact bytes of arrays, bytes and the repr of anything else."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(repr((p.dtype.str, p.shape)).encode())
            h.update(np.ascontiguousarray(p).tobytes())
        elif isinstance(p, bytes):
            h.update(p)
        else:
            h.update(repr(p).encode())
        h.update(b'|')
    return h.hexdigest()


def _result_hash(r: ReplayResult) -> str:
    parts: list[Any] = []
    for f in dataclasses.fields(r):
        v = getattr(r, f.name)
        if f.name == 'fusion':
            if v is not None:
                parts += [(k, getattr(v, k)) for k in sorted(vars(v))]
            continue
        parts.append((f.name, v))
    flat: list[Any] = []
    for name, v in parts:
        flat.append(name)
        if isinstance(v, np.ndarray):
            flat.append(v)
        elif isinstance(v, dict):
            flat.append(sorted(v.items(), key=repr))
        else:
            flat.append(v)
    return _h(*flat)


def _replay(bag: Path, **kw: Any) -> ReplayResult:
    if NEW_API:
        return replay(bag, ReplayOptions(**kw), progress=False)
    return replay(bag, progress=False, **kw)


def _chunks(bag: Path, chunk_steps: int, **kw: Any) -> list[ReplayResult | Restart]:
    if NEW_API:
        return list(replay_chunks(bag, ReplayOptions(**kw), chunk_steps=chunk_steps))
    return list(replay_chunks(bag, chunk_steps=chunk_steps, **kw))


def _files_hash(root: Path) -> str:
    files = sorted(p for p in root.rglob('*') if p.is_file())
    return _h(*[x for p in files for x in (str(p.relative_to(root)), p.read_bytes())])


def _bag_hash(root: Path) -> str:
    """A written bag: every record (topic, type, times) with the ``repr`` of its decoded
    message (rclpy's serializer leaves CDR padding bytes uninitialised, so the file bytes of
    a bag written from message objects differ run to run), and metadata.yaml with the bag's
    own name masked."""
    parts: list[Any] = []
    with open_bag(root) as reader:
        parts.append(sorted((k, repr(v)) for k, v in reader.topics.items()))
        for r in reader.messages():
            msg = deserialize(r.data, r.msgtype)
            parts.append((r.topic, r.msgtype, r.log_time, r.publish_time, repr(msg)))
    meta = root / 'metadata.yaml'
    if meta.is_file():
        parts.append(meta.read_text().replace(root.name, 'BAG'))
    return _h(*parts)


def _solo12_bag(path: Path) -> Any:
    """solo12, zero gravity, one circle of the front-left hip and knee, 500 Hz joint_states."""
    xml = resolve_robot('solo12').read_text()
    sim = FreeFloatingSim(xml, timestep=2e-4, gravity=(0, 0, 0))
    traj = circle_loop(
        sim.joint_names, 'FL_HFE', 'FL_KFE', amplitude=0.5, period=0.6, loops=1,
        q0=sim.joint_positions(), rate_hz=50.0,
    )  # fmt: skip
    sim.set_trajectory(traj)
    rec = sim.record(traj.duration + 0.05, rate_hz=500.0)
    with BagWriter(path) as w:
        w.add_topic(
            '/robot_description',
            'std_msgs/msg/String',
            qos_profiles=[qosmod.default_profile(durability='transient_local')],
        )
        w.add_topic(
            '/joint_states', 'sensor_msgs/msg/JointState', qos_profiles=[qosmod.default_profile()]
        )
        w.write_message('/robot_description', String(data=xml), T0_NS - 1_000_000_000)
        js = JointState(name=list(rec.joint_names))
        for k in range(len(rec.t)):
            ns = T0_NS + int(round(rec.t[k] * 1e9))
            ns_to_stamp(ns, js.header.stamp)
            js.position = rec.q[k].tolist()
            js.velocity = rec.qdot[k].tolist()
            w.write_message('/joint_states', js, ns + 100_000)
    return rec


def _rec_hash(rec: Any) -> str:
    parts: list[Any] = []
    for f in dataclasses.fields(rec):
        v = getattr(rec, f.name)
        parts += [f.name, v if isinstance(v, np.ndarray) else repr(v)]
    return _h(*parts, rec.rotations())


def make_bags(root: Path) -> dict[str, Any]:
    """The five bags under ``root``; returns the sim records (or stamps/rotations)."""
    root.mkdir(parents=True, exist_ok=True)
    return {
        'cat': sim_joint_bag(root / 'cat'),
        'cat_bad': sim_joint_bag(root / 'cat_bad', bad=True, more_bad=True),
        'imu': sim_imu_bag(root / 'imu'),
        'imu_bad': sim_imu_bag(root / 'imu_bad', bad=True),
        'solo12': _solo12_bag(root / 'solo12'),
    }


def _copy_bag(src: Path, dst: Path, fmt: str) -> Path:
    """``src`` (MCAP) copied by ``rosbags``: ``fmt`` 'db3' (rosbag2 version 9, sqlite3) or
    'ros1-ros2-layout' (a ``.bag`` with the Humble field layouts, no ``Header.seq``)."""
    from rosbags.rosbag1 import Writer as Ros1Writer  # noqa: PLC0415 - only this section
    from rosbags.rosbag2 import Writer as Rosbag2Writer  # noqa: PLC0415 - only this section
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415 - only this section

    store = get_typestore(Stores.ROS2_HUMBLE)
    with open_bag(src) as reader:
        topics = dict(reader.topics)
        records = list(reader.messages())
    if fmt == 'db3':
        with Rosbag2Writer(dst, version=9) as w:
            conns = {n: w.add_connection(n, t.type, typestore=store) for n, t in topics.items()}
            for r in records:
                w.write(conns[r.topic], r.log_time, r.data)
        return dst
    with Ros1Writer(dst) as w1:
        conns = {n: w1.add_connection(n, t.type, typestore=store) for n, t in topics.items()}
        for r in records:
            w1.write(conns[r.topic], r.log_time, bytes(store.cdr_to_ros1(r.data, r.msgtype)))
    return dst


def _format_cases(bags: Path, tmpd: Path) -> list[tuple[str, str]]:
    """The cat, cat_bad and imu bags as .db3 and ROS 1 (ROS 2 layouts): records and replays."""
    out: list[tuple[str, str]] = []
    for name in ('cat', 'cat_bad', 'imu'):
        for fmt, suffix in (('db3', ''), ('ros1-ros2-layout', '.bag')):
            bag = _copy_bag(bags / name, tmpd / f'{name}-{fmt}{suffix}', fmt)
            with open_bag(bag) as reader:
                recs = [(r.topic, r.msgtype, r.log_time, r.data) for r in reader.messages()]
            out.append((f'format/{fmt}/{name}/records', _h(*recs)))
            kws: list[tuple[str, dict[str, Any]]] = [('default', {})]
            kws += [('midpoints=exact', {'midpoints': 'exact'})]
            kws += [('imu=fuse', {'imu': 'fuse'})] if name == 'imu' else []
            for label, kw in kws:
                out.append((f'format/{fmt}/{name}/{label}', _result_hash(_replay(bag, **kw))))
    return out


def _fleet(bags: list[Path], out: Path) -> str:
    out.mkdir()
    fb = fleet.find_bags([str(b) for b in bags])
    if FLEET_OUT_DIR_FIELD:
        summary = fleet.run_pool(fb, ReplayOptions(out_dir=str(out)), 1)
    else:
        summary = fleet.run_pool(fb, ReplayOptions(), 1, out_dir=str(out))
    text = fleet.write_summary(summary, None)
    return _h(text, _files_hash(out))


def main() -> None:
    """Print ``case sha256`` lines (stdout)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bags', default='/work/fp/bags', help='shared input bags (made once)')
    args = ap.parse_args()
    bags = Path(args.bags)
    if not (bags / 'solo12').exists():
        make_bags(bags)
    out: list[tuple[str, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        tmpd = Path(tmp)
        # the simulator and the bag writer, afresh in this tree
        recs = make_bags(tmpd / 'bags')
        for name, rec in recs.items():
            if isinstance(rec, tuple):
                out.append((f'sim/{name}', _h(*rec)))
            else:
                out.append((f'sim/{name}', _rec_hash(rec)))
            out.append((f'bagfiles/{name}', _bag_hash(tmpd / 'bags' / name)))
        # whole-bag replay
        modes: list[tuple[str, dict[str, Any]]] = [('default', {})]
        modes += [(f'midpoints={m}', {'midpoints': m}) for m in ('spline', 'exact', 'causal')]
        modes += [('midpoints=exact,imu=off', {'midpoints': 'exact', 'imu': 'off'})]
        imu_modes = [(f'imu={i}', {'imu': i}) for i in ('fuse', 'latch', 'off')]
        imu_modes += [(f'causal,imu={i}', {'imu': i, 'midpoints': 'causal'}) for i in
                      ('fuse', 'latch', 'off')]  # fmt: skip
        imu_modes += [
            ('imu=fuse,gnd=2e-4', {'imu': 'fuse', 'gyro_noise_density': 2e-4}),
            ('causal,imu=fuse,gnd=2e-4',
             {'imu': 'fuse', 'midpoints': 'causal', 'gyro_noise_density': 2e-4}),
            ('exact,imu=latch', {'imu': 'latch', 'midpoints': 'exact'}),
            ('imu_topic=none', {'imu_topic': ''}),
        ]  # fmt: skip
        for name in ('cat', 'cat_bad', 'solo12', 'imu', 'imu_bad'):
            cases = modes + (imu_modes if name.startswith('imu') else [])
            for label, kw in cases:
                r = _replay(bags / name, **kw)
                out.append((f'replay/{name}/{label}', _result_hash(r)))
                if label in ('default', 'imu=fuse', 'midpoints=causal'):
                    csv = tmpd / f'{name}-{label}.csv'
                    write_csv(r, csv)
                    out.append((f'csv/{name}/{label}', _h(csv.read_bytes())))
                if label == 'default':
                    ob = tmpd / f'{name}-out'
                    n = write_bag(r, bags / name, ob)
                    out.append((f'bag/{name}/{label}', _h(n, _bag_hash(ob))))
        # chunked replay (streams on the clean bags, falls back on the others)
        for name in ('cat', 'cat_bad', 'solo12', 'imu'):
            for mp in ('spline', 'exact'):
                chunks = _chunks(bags / name, 64, midpoints=mp)
                parts = ['RESTART' if isinstance(c, Restart) else _result_hash(c) for c in chunks]
                out.append((f'chunks/{name}/{mp}', _h(*parts)))
                csv = tmpd / f'chunks-{name}-{mp}.csv'
                if NEW_API:
                    src = replay_chunks(bags / name, ReplayOptions(midpoints=mp), chunk_steps=128)
                else:
                    src = replay_chunks(bags / name, chunk_steps=128, midpoints=mp)
                write_csv_chunks(src, csv)
                out.append((f'chunks-csv/{name}/{mp}', _h(csv.read_bytes())))
        # fleet, jobs 1
        names = ['cat', 'cat_bad', 'imu', 'imu_bad', 'solo12']
        out.append(('fleet/jobs1', _fleet([bags / n for n in names], tmpd / 'fleet')))
        out += _format_cases(bags, tmpd)
    for k, v in out:
        print(k, v)  # the fingerprint is this script's output


if __name__ == '__main__':
    main()
