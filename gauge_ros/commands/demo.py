"""``gauge-ros demo``: the whole mission on a bundled robot (what ``make demo`` runs)."""

from __future__ import annotations

import time

from gauge_ros.mission.targets import TARGETS

NAME = 'demo'
HELP = (
    'the whole mission: sim + nodes, plan_attitude service, reorient action, '
    'report, bag + offline replay, pictures'
)


def add_arguments(p) -> None:
    """Add ``gauge-ros demo``'s arguments to ``p``."""
    p.add_argument(
        '--robot',
        default='falling_cat',
        help=f'bundled robot ({", ".join(TARGETS)}) or example-robot-data name / URDF path '
        '(default falling_cat)',
    )
    p.add_argument(
        '--rotation-rpy',
        nargs=3,
        type=float,
        metavar=('ROLL', 'PITCH', 'YAW'),
        default=None,
        help='target rotation in degrees (default: per robot, e.g. 90 0 0 for the cat)',
    )
    p.add_argument(
        '--duration', type=float, default=None, help='duration of the reorientation in s'
    )
    p.add_argument('--out-dir', default='demo_output', help='where the bag, log and pictures go')
    p.add_argument(
        '--tolerance',
        type=float,
        default=0.5,
        help='exit 1 when the achieved error exceeds this (deg, default 0.5)',
    )
    p.add_argument('--no-pictures', action='store_true', help='skip the PNG pictures')
    p.add_argument(
        '--processes',
        action='store_true',
        help='run each node in its own process (default: composed in one process)',
    )
    p.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NODE.PARAM=VALUE',
        help='parameter override passed to the launcher, e.g. sim.timestep=0.001',
    )
    p.add_argument(
        '--real-time-factor',
        type=float,
        default=None,
        help='simulation speed (default: the robot parameter file, 1 = real time)',
    )
    p.add_argument(
        '--foxglove',
        default=None,
        metavar='PORT',
        help='serve the run live to the Foxglove app on ws://127.0.0.1:PORT while the demo '
        'runs (also [HOST:]PORT)',
    )


def run(args) -> int:
    """Run the mission of ``args``; returns 0 when every step worked and the error is within the
    tolerance, else 1."""
    from gauge_ros.mission.mission import (  # noqa: PLC0415 - CLI start-up: loads rclpy and the nodes
        run_mission,
    )

    foxglove = None
    if args.foxglove:
        from gauge_ros.nodes.foxglove_address import (  # noqa: PLC0415 - CLI start-up time
            check_free,
            foxglove_url,
            parse_address,
            warning,
        )

        host, port = parse_address(args.foxglove)
        check_free(host, port)
        foxglove = f'{host}:{port}'
        note = warning(host)
        if note:
            print(f'gauge_ros demo: {note}')
        print(
            f'gauge_ros demo: Foxglove live on {foxglove_url(host, port)} while the demo runs: '
            'in the Foxglove app, Open connection > Foxglove WebSocket > '
            f'{foxglove_url(host, port)}; Layouts > Import from file > '
            'config/foxglove/gauge_ros_layout.json'
        )
    t0 = time.monotonic()
    res = run_mission(
        robot=args.robot,
        rotation_rpy=args.rotation_rpy,
        duration=args.duration,
        out_dir=args.out_dir,
        tolerance_deg=args.tolerance,
        pictures=not args.no_pictures,
        real_time_factor=args.real_time_factor,
        processes=args.processes,
        sets=args.set,
        foxglove=foxglove,
    )
    print(f'gauge_ros demo finished in {time.monotonic() - t0:.1f} s')
    return 0 if res.ok else 1
