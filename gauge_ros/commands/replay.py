"""``gauge-ros replay``: re-run the gauge estimation offline on a recorded bag.

Examples::

    gauge-ros replay bags/run1 --csv attitude.csv --plot attitude.png
    gauge-ros replay robot_log.mcap --urdf g1 --reference-frame pelvis --out bags/run1_replayed
"""

from __future__ import annotations

import argparse
import sys

NAME = 'replay'
HELP = 'predict attitude offline from a bag (CSV, plot, or a bag with recomputed topics)'


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('bag', metavar='BAG', help='rosbag2 directory or .mcap file')
    p.add_argument(
        '--urdf',
        metavar='FILE',
        help="robot model (file or robot name); default: the bag's robot_description",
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
    p.add_argument('--csv', metavar='OUT.csv', help='write t,qw,qx,qy,qz,omega_*,w* per sample')
    p.add_argument('--out', metavar='OUT_BAG', help='write the input plus /replay/gauge/* topics')
    p.add_argument('--plot', metavar='OUT.png', help='plot attitude (and ground truth) and Omega')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')


def run(args: argparse.Namespace) -> int:
    from gauge_ros import replay as rp
    from gauge_ros.commands._progress import Progress

    def say(s: str) -> None:
        print(s, file=sys.stderr, flush=True)

    bar = Progress('gauge-ros replay', enabled=False if args.no_progress else None)
    try:
        result = rp.replay(
            args.bag,
            urdf=args.urdf,
            joint_states_topic=args.joint_states_topic,
            imu_topic=args.imu_topic,
            reference_frame=args.reference_frame,
            progress=bar,
        )
    finally:
        bar.close()
    for w in result.warnings:
        say(f'gauge-ros replay: warning: {w}')
    if result.skipped:
        total = sum(result.skipped.values())
        kinds = ', '.join(f'{k}={v}' for k, v in sorted(result.skipped.items()))
        say(f'gauge-ros replay: warning: skipped {total} joint-state samples ({kinds})')
    if args.csv:
        rp.write_csv(result, args.csv)
    if args.out:
        rp.write_bag(result, args.bag, args.out)
    if args.plot:
        rp.write_plot(result, args.plot)
    say(f'gauge-ros replay: {rp.summary_line(result)}')
    if not (args.csv or args.out or args.plot):
        say('gauge-ros replay: nothing written (give --csv, --out or --plot)')
    return 0
