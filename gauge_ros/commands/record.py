"""``gauge-ros record``: record topics into a rosbag2 MCAP bag (the ``logger`` node).

Examples::

    gauge-ros record --all -o bags/run1
    gauge-ros record --topics joint_states /imu --max-bag-duration 60
    gauge-ros record --namespaces r1 r2 -o bags/two_robots   # two robots, /tf and /tf_static
"""

from __future__ import annotations

import sys

from gauge_ros.errors import BadInputError

NAME = 'record'
HELP = 'record topics into a rosbag2 MCAP bag (like ros2 bag record -s mcap)'


def add_arguments(p):
    """The subcommand's arguments on ``p``."""
    p.add_argument(
        '-o',
        '--output',
        metavar='BAG',
        default='',
        help='bag directory to create (default: bags/gauge_ros_<timestamp>)',
    )
    p.add_argument('--topics', nargs='+', default=[], metavar='TOPIC', help='topics to record')
    p.add_argument(
        '--namespaces',
        nargs='+',
        default=[],
        metavar='NS',
        help='record every topic under these namespaces (one per robot) and the root-level '
        'ones (/tf, /tf_static, ...)',
    )
    p.add_argument(
        '--all', action='store_true', help='record every topic (the default without --topics)'
    )
    p.add_argument(
        '--max-bag-size',
        type=int,
        default=0,
        metavar='BYTES',
        help='split into a new .mcap file above this size (0 = never)',
    )
    p.add_argument(
        '--max-bag-duration',
        type=float,
        default=0.0,
        metavar='SECONDS',
        help='split into a new .mcap file after this duration (0 = never)',
    )
    p.add_argument(
        '--discovery-period',
        type=float,
        default=0.5,
        metavar='SECONDS',
        help='how often to look for new topics (default 0.5)',
    )


def run(args) -> int:
    """Run the subcommand; returns the exit code."""
    from rclpy.parameter import Parameter  # noqa: PLC0415 - rclpy: CLI start-up time

    from gauge_ros.nodes.logger import run_logger  # noqa: PLC0415 - CLI start-up time

    if args.all and (args.topics or args.namespaces):
        raise BadInputError('give either --all or --topics/--namespaces, not both')
    if args.max_bag_size < 0 or args.max_bag_duration < 0:
        raise BadInputError('--max-bag-size and --max-bag-duration must be >= 0')
    if args.discovery_period <= 0:
        raise BadInputError('--discovery-period must be > 0')
    overrides = [
        Parameter('bag_path', value=str(args.output)),
        Parameter('max_bag_size', value=int(args.max_bag_size)),
        Parameter('max_bag_duration', value=float(args.max_bag_duration)),
        Parameter('discovery_period', value=float(args.discovery_period)),
    ]
    if args.topics:
        overrides.append(Parameter('topics', value=list(args.topics)))
    if args.namespaces:
        overrides.append(Parameter('namespaces', value=list(args.namespaces)))
    return run_logger(
        {'parameter_overrides': overrides},
        args=None,
        announce=lambda s: print(s, file=sys.stderr, flush=True),
    )
