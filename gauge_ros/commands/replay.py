"""``gauge-ros replay``: re-run the gauge estimation offline on a recorded bag, or a fleet.

Examples::

    gauge-ros replay bags/run1 --csv attitude.csv --plot attitude.png
    gauge-ros replay robot_log.mcap --urdf g1 --reference-frame pelvis --out bags/run1_replayed
    gauge-ros replay bags/ --jobs 2 --summary summary.csv --out-dir replayed/
    gauge-ros replay bags/ --dask tcp://10.0.0.5:8786 --summary summary.csv
    gauge-ros replay bags/two_robots --namespace r1 --csv r1.csv   # one robot of several

One bag (a bag directory or a ``.mcap`` file, or a directory without bags in it, and none of
the fleet options): the single-bag
replay (warnings, ``--csv/--out/--plot``, one summary line).  Several bags, a directory that
holds bags, or any of ``--jobs/--summary/--out-dir/--dask``: a fleet replay
(:mod:`gauge_ros.replay.fleet`), one summary row per bag and robot (a bag of several robots,
one namespace each, gives a row per namespace).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from gauge_ros.commands._progress import Progress
from gauge_ros.errors import BadInputError

if TYPE_CHECKING:
    from gauge_ros.replay import ReplayResult
    from gauge_ros.replay.options import ReplayOptions

NAME = 'replay'
HELP = 'predict attitude offline from a bag (CSV, plot, or a bag with recomputed topics)'


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The subcommand's arguments on ``p``."""
    from gauge_ros.replay.imu import (  # noqa: PLC0415 - CLI start-up time
        GYRO_BIAS_RANDOM_WALK,
        GYRO_NOISE_DENSITY,
    )

    p.add_argument(
        'bag',
        metavar='BAG',
        nargs='+',
        help='rosbag2 directory or .mcap file; several, or a directory searched for bags',
    )
    p.add_argument(
        '--urdf',
        metavar='FILE',
        help="robot model (file or robot name); default: the bag's robot_description",
    )
    p.add_argument(
        '--namespace',
        metavar='NS',
        help='the robot of a multi-robot bag: its topics under /NS (joint_states, '
        'robot_description, imu, sim/ground_truth); default: the bag\'s only robot (a fleet '
        'replay: every robot, one row each)',
    )
    p.add_argument(
        '--joint-states-topic', metavar='T', help='default: the JointState topic of the bag'
    )
    p.add_argument(
        '--imu-topic',
        metavar='T',
        help="default: the bag's Imu topic if any; '' for none (then L = 0)",
    )
    p.add_argument(
        '--reference-frame',
        metavar='LINK',
        help='link whose attitude is predicted (default: the URDF root link)',
    )
    p.add_argument(
        '--imu',
        choices=('fuse', 'latch', 'off'),
        help='fuse: every gyro sample corrects attitude, L and gyro bias (Kalman filter); '
        'latch: L from the first IMU sample; off: L = 0 (default: fuse when the bag has an '
        'IMU topic)',
    )
    p.add_argument(
        '--gyro-noise-density',
        metavar='RAD_S_RTHZ',
        type=float,
        default=GYRO_NOISE_DENSITY,
        help=f'--imu fuse: white gyro noise, rad/s/sqrt(Hz) (default {GYRO_NOISE_DENSITY:g})',
    )
    p.add_argument(
        '--gyro-bias-random-walk',
        metavar='RAD_S_RTS',
        type=float,
        default=GYRO_BIAS_RANDOM_WALK,
        help='--imu fuse: gyro bias random walk, rad/s/sqrt(s) '
        f'(default {GYRO_BIAS_RANDOM_WALK:g})',
    )
    p.add_argument(
        '--imu-link',
        metavar='LINK',
        help="--imu fuse: the IMU's link, rigidly attached to the reference frame (default: "
        "the Imu frame_id if it is a link, else the reference frame's axes)",
    )
    p.add_argument(
        '--midpoints',
        choices=('connection', 'exact', 'spline', 'causal'),
        default='connection',
        help='RKMK4 mid-step gauge potential: connection (default: the local cubic of the '
        'connection A(q) times the interpolated joint velocity; one centroidal map per sample, '
        'as accurate as exact), exact (one more map at the interpolated mid-step shape), '
        'spline (the local cubic through the sample values of Omega: blind to the joint '
        'increment between samples) or causal (what the live gauge node computes: the '
        'messages in log order through its streaming joint path, the cubic through the '
        'last four samples, out-of-order samples dropped and counted as the node does; '
        'with an IMU topic also the node\'s imu latch or filter over joint_states and imu in '
        'log order, with the node\'s parameter defaults)',
    )
    p.add_argument(
        '--strict-joints',
        action='store_true',
        help='refuse joint states naming joints not in the model (default: ignore those names '
        'with a warning, as robot_state_publisher does)',
    )
    p.add_argument('--csv', metavar='OUT.csv', help='write t,qw,qx,qy,qz,omega_*,w* per sample')
    p.add_argument('--out', metavar='OUT_BAG', help='write the input plus /replay/gauge/* topics')
    p.add_argument('--plot', metavar='OUT.png', help='plot attitude (and ground truth) and Omega')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    _add_fleet_arguments(p)


def _add_fleet_arguments(p: argparse.ArgumentParser) -> None:
    """The options of a fleet replay (several bags), in their own group."""
    fleet = p.add_argument_group('fleet replay (several bags)')
    fleet.add_argument(
        '--jobs',
        metavar='N',
        type=int,
        help=f'local worker processes (default: the number of cores, here {os.cpu_count()})',
    )
    fleet.add_argument(
        '--summary',
        metavar='SUMMARY.csv',
        help='one row per bag (default: OUT_DIR/summary.csv with --out-dir, else stdout)',
    )
    fleet.add_argument('--out-dir', metavar='D', help='write D/<bag name>.csv for every bag')
    fleet.add_argument(
        '--dask',
        metavar='ADDRESS',
        help='run on this dask.distributed scheduler (tcp://host:8786) instead of locally',
    )


def _options(args: argparse.Namespace) -> ReplayOptions:
    """The replay options the command line gives (the same for every bag of a fleet)."""
    from gauge_ros.replay.options import ReplayOptions  # noqa: PLC0415 - CLI start-up time

    return ReplayOptions(
        urdf=args.urdf,
        joint_states_topic=args.joint_states_topic,
        imu_topic=args.imu_topic,
        reference_frame=args.reference_frame,
        strict_joints=args.strict_joints,
        imu=args.imu,
        gyro_noise_density=args.gyro_noise_density,
        gyro_bias_random_walk=args.gyro_bias_random_walk,
        imu_link=args.imu_link,
        midpoints=args.midpoints,
        namespace=args.namespace,
    )


def _is_fleet(args: argparse.Namespace) -> bool:
    from gauge_ros.replay.fleet import is_bag_dir, search_bags  # noqa: PLC0415 - CLI start-up time

    if len(args.bag) > 1 or any(
        getattr(args, k) is not None for k in ('jobs', 'summary', 'out_dir', 'dask')
    ):
        return True
    p = Path(args.bag[0])  # a directory of bags; one without any stays a (bad) single bag
    return p.is_dir() and not is_bag_dir(p) and next(search_bags(p), None) is not None


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    if _is_fleet(args):
        return run_fleet(args)
    return run_single(args, args.bag[0])


def run_fleet(args: argparse.Namespace) -> int:
    """Many bags: one summary row each (exit code 1 when any bag failed)."""
    from gauge_ros.replay import fleet  # noqa: PLC0415 - CLI start-up time

    def say(s: str) -> None:
        print(s, file=sys.stderr, flush=True)

    if args.csv or args.out or args.plot:
        raise BadInputError('--csv, --out and --plot are for one bag; with several use --out-dir D')
    if args.jobs is not None and args.jobs < 1:
        raise BadInputError(f'--jobs must be at least 1, not {args.jobs}')
    bags = fleet.find_bags(args.bag)
    if not args.namespace:  # a bag of several robots: one row each
        bags = fleet.split_robots(bags)
    summary_path = args.summary
    if args.out_dir:
        try:
            Path(args.out_dir).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BadInputError(f'cannot create {args.out_dir}: {exc.strerror}') from None
        if summary_path is None:
            summary_path = str(Path(args.out_dir) / 'summary.csv')
    options = _options(args)
    bar = Progress('gauge-ros replay', enabled=False if args.no_progress else None)
    done = [0, 0]  # bags, samples

    def on_row(i: int, row: fleet.Row) -> None:
        done[0] += 1
        done[1] += int(row['samples'] or 0)
        bar(done[0], len(bags), f'{done[0]}/{len(bags)} bags, {done[1]} samples')

    try:
        if args.dask:
            summary = fleet.run_dask(bags, options, args.dask, on_row, out_dir=args.out_dir)
        else:
            jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
            summary = fleet.run_pool(bags, options, jobs, on_row, out_dir=args.out_dir)
    finally:
        bar.close()
    text = fleet.write_summary(summary, summary_path)
    for row in summary.rows:
        if row['status'] != 'ok':
            say(f'gauge-ros replay: error: {row["bag"]}: {row["message"]}')
    if summary_path is None:
        sys.stdout.write(text)
        sys.stdout.flush()
    where = f'; summary in {summary_path}' if summary_path else ''
    say(
        f'gauge-ros replay: {len(summary.rows)} bags, {summary.samples} samples: '
        f'{len(summary.rows) - summary.failed} ok, {summary.failed} failed{where}'
    )
    return 1 if summary.failed else 0


def _streams(args: argparse.Namespace) -> bool:
    """Whether the single-bag replay can run in chunks (bounded memory): no --out or --plot
    (they need the whole result) and a --csv that can be created (so a write error still
    comes after the warnings, as from the whole-bag replay)."""
    if args.out or args.plot:
        return False
    if not args.csv:
        return True
    csv = Path(args.csv)
    return not csv.is_dir() and os.access(csv.parent, os.W_OK | os.X_OK)


def run_single(args: argparse.Namespace, bag: str) -> int:
    """One bag, as it has always been: warnings, files, one summary line.  With at most --csv
    it runs in chunks (:func:`gauge_ros.replay.stream.replay_chunks`, the same numbers, memory
    bounded by the chunk where the bag allows it) and writes the CSV as they come."""
    from gauge_ros import replay as rp  # noqa: PLC0415 - CLI start-up time

    def say(s: str) -> None:
        print(s, file=sys.stderr, flush=True)

    options = _options(args)
    bar = Progress('gauge-ros replay', enabled=False if args.no_progress else None)
    streamed = _streams(args)
    try:
        if streamed:
            result, n = _replay_in_chunks(bag, options, args.csv, bar)
        else:
            result = rp.replay(bag, options, progress=bar)
            n = result.n_samples
    finally:
        bar.close()
    for w in result.warnings:
        say(f'gauge-ros replay: warning: {w}')
    if result.skipped:
        total = sum(result.skipped.values())
        kinds = ', '.join(f'{k}={v}' for k, v in sorted(result.skipped.items()))
        say(f'gauge-ros replay: warning: skipped {total} joint-state samples ({kinds})')
    if args.csv and not streamed:
        rp.write_csv(result, args.csv)
    if args.out:
        rp.write_bag(result, bag, args.out)
    if args.plot:
        rp.write_plot(result, args.plot)
    say(f'gauge-ros replay: {rp.summary_line(result, n_samples=n)}')
    if not (args.csv or args.out or args.plot):
        say('gauge-ros replay: nothing written (give --csv, --out or --plot)')
    return 0


def _replay_in_chunks(
    bag: str, options: ReplayOptions, csv: str | None, bar: Progress
) -> tuple[ReplayResult, int]:
    """The last chunk's result (the whole result after a fallback) and the sample count; the
    CSV written as the chunks come.  The bar counts samples of the joint-state topic."""
    from gauge_ros.replay.csv_writer import write_csv_chunks  # noqa: PLC0415 - CLI start-up time
    from gauge_ros.replay.result import Restart  # noqa: PLC0415 - CLI start-up time
    from gauge_ros.replay.stream import replay_chunks  # noqa: PLC0415 - CLI start-up time

    last: list[ReplayResult] = []
    n = 0

    def chunks() -> Iterator[ReplayResult | Restart]:
        nonlocal n
        for c in replay_chunks(bag, options, progress=bar):
            if isinstance(c, Restart):
                last.clear()
                n = 0
            else:
                last[:] = [c]
                n += c.n_samples
            yield c

    if csv:
        write_csv_chunks(chunks(), csv)
    else:
        for _c in chunks():
            pass
    return last[0], n
