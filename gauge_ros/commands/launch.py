"""``gauge-ros launch``: run the simulator and our nodes, or our nodes beside an existing robot.

  gauge-ros launch sim --robot falling_cat      # MuJoCo sim + estimator, gauge, planner, logger
  gauge-ros launch estimator --urdf robot.urdf  # our nodes only, on the robot's joint_states

``--composed`` (default) runs every node in this process on one executor, except the planner,
which runs in its own process beside them (``--compose planner`` keeps it in: its solves then
stall the estimate), ``--separate NODE`` moves the logger or the estimator out too;
``--processes`` runs each node in its own process under a supervisor (``--respawn`` restarts
nodes that die).  The managed nodes (shape_estimator, gauge, planner, logger) come up active;
with ``--no-autostart`` they wait unconfigured for ``ros2 lifecycle set`` or a lifecycle
manager.  Parameters: ``config/<robot>.yaml`` when it exists, then each ``--params FILE`` (ROS 2
parameter YAML), then ``--set NODE.PARAM=VALUE``.  DDS discovery is kept on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless you set a range yourself.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from gauge_ros.errors import GaugeRosError

#: nodes a composed launch can run as their own processes (gauge_ros.nodes.composition.SEPARABLE,
#: repeated here: the CLI parser is built without importing the launcher's modules; a test
#: checks they agree)
SEPARABLE = ('logger', 'shape_estimator', 'planner', 'foxglove')

if TYPE_CHECKING:
    from gauge_ros.nodes.composition import LaunchPlan, NodeLaunch

NAME = 'launch'
HELP = 'run the simulator and the gauge nodes (sim), or the gauge nodes beside a robot (estimator)'


def _common(p: argparse.ArgumentParser) -> None:
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        '--composed',
        dest='mode',
        action='store_const',
        const='composed',
        help='all nodes in one process on one executor (default)',
    )
    mode.add_argument(
        '--processes',
        dest='mode',
        action='store_const',
        const='processes',
        help='each node in its own process under a supervisor',
    )
    p.set_defaults(mode='composed')
    p.add_argument(
        '--executor',
        choices=('single', 'multi', 'events'),
        default='events',
        help='executor of --composed: events (rclpy.experimental.EventsExecutor, '
        'default: ~10 us a callback), single (SingleThreadedExecutor, ~150 us) or '
        'multi (MultiThreadedExecutor, 2 threads)',
    )
    p.add_argument(
        '--separate',
        action='append',
        default=[],
        choices=SEPARABLE,
        help='--composed: run this node in its own process beside the composed ones '
        '(uses the second core), repeatable; the planner always does unless --compose planner',
    )
    p.add_argument(
        '--compose',
        action='append',
        default=[],
        choices=SEPARABLE,
        metavar='NODE',
        help='--composed: keep this node in the launcher process although it runs in its own '
        'process by default (planner: its solves then stall the gauge node and the estimator '
        'for their whole length), repeatable',
    )
    p.add_argument('--respawn', action='store_true', help='--processes: restart a node that dies')
    p.add_argument(
        '--no-autostart',
        action='store_true',
        help='leave the managed nodes (shape_estimator, gauge, planner, logger) unconfigured '
        '(the logger records nothing, no bag is made): bring '
        'them up with "ros2 lifecycle set /gauge configure" then "activate", or a lifecycle '
        'manager (default: configured and active at start)',
    )
    p.add_argument(
        '--params',
        action='append',
        default=[],
        metavar='FILE',
        help='ROS 2 parameter YAML (<node>: ros__parameters: ... or /**:), repeatable',
    )
    p.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NODE.PARAM=VALUE',
        help='override one parameter, e.g. gauge.use_imu=false (value parsed as YAML)',
    )
    p.add_argument(
        '--namespace',
        default='',
        help='ROS namespace for all nodes (one per robot): frames r1/<link> under r1/world, '
        'sim clock on /r1/clock',
    )
    p.add_argument('--no-planner', action='store_true', help='do not start the planner node')
    p.add_argument(
        '--no-parameter-services',
        action='store_true',
        help='--composed: nodes without the parameter services (less executor work per '
        'message at 1 kHz; parameters then cannot be changed at run time)',
    )
    p.add_argument(
        '--remap',
        action='append',
        default=[],
        metavar='FROM:=TO',
        help='ROS remapping rule for every node, repeatable, e.g. '
        'joint_states:=/robot/joint_states (attach to a Gazebo or Isaac robot whose topics '
        'have other names)',
    )
    p.add_argument(
        '--foxglove',
        default=None,
        metavar='[HOST:]PORT',
        help='serve the run live to the Foxglove app over its WebSocket protocol '
        '(foxglove-sdk; HOST defaults to 127.0.0.1), in its own process unless '
        '--compose foxglove',
    )
    p.add_argument(
        '--reference-frame',
        default=None,
        help="link whose attitude is tracked (default: the URDF root link)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``sim`` and ``estimator`` subcommands and their options."""
    sub = parser.add_subparsers(dest='target', metavar='TARGET')
    sim = sub.add_parser(
        'sim',
        help='MuJoCo simulator + shape_estimator + gauge + planner + logger',
        description='Simulate a free-floating robot (MuJoCo) and run all gauge_ros nodes on it.',
    )
    sim.add_argument(
        '--robot',
        required=True,
        help='URDF file, bundled robot (falling_cat, planar_three_link, satellite_arm, '
        'drone_arm) or example-robot-data name (solo12, g1, ...)',
    )
    _common(sim)
    sim.add_argument('--no-record', action='store_true', help='do not start the logger node')
    sim.add_argument(
        '--real-time-factor',
        type=float,
        default=None,
        help='simulation speed relative to the wall clock (default 1; 0 = as fast as possible)',
    )
    clock = sim.add_mutually_exclusive_group()
    clock.add_argument(
        '--no-sim-time',
        action='store_true',
        help='do not set use_sim_time on our nodes (the sim still publishes /clock)',
    )
    clock.add_argument(
        '--use-sim-time',
        action='store_true',
        help='our nodes follow the simulator /clock (the default)',
    )
    est = sub.add_parser(
        'estimator',
        help='shape_estimator + gauge (+ planner) beside an existing robot',
        description="Attach gauge_ros to a running robot: reads its joint_states "
        "(and robot_description unless --urdf is given).",
    )
    est.add_argument(
        '--urdf',
        default=None,
        help='robot URDF (file, bundled or example-robot-data name); default: the '
        'robot_description topic',
    )
    _common(est)
    est.add_argument('--record', action='store_true', help='also start the logger node')
    est.add_argument(
        '--use-sim-time',
        action='store_true',
        help='set use_sim_time on our nodes: they follow /clock (a Gazebo or Isaac robot)',
    )
    parser.set_defaults(target=None)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def build_plan(
    args: argparse.Namespace, log: Callable[[str], None] = _say
) -> tuple[LaunchPlan, str]:
    """(plan, mode) for parsed ``args`` of ``gauge-ros launch``: the nodes and parameters of
    :mod:`gauge_ros.nodes.launch_table` (the same table as the ros2 launch files)."""
    # CLI subcommand: the launcher's modules load when it runs, not for every gauge-ros command
    from gauge_ros.nodes.composition import make_plan, merge, parse_set  # noqa: PLC0415 - CLI
    from gauge_ros.nodes.launch_table import (  # noqa: PLC0415 - CLI subcommand
        check_remap,
        default_params_file,
        launch_overrides,
        launch_remaps,
        mirror_sim_servo,
        node_names,
    )

    if args.target not in ('sim', 'estimator'):
        raise GaugeRosError(
            'launch what? use "gauge-ros launch sim --robot NAME" or '
            '"gauge-ros launch estimator --urdf FILE"'
        )
    files = []
    if args.target == 'sim':
        spec = args.robot
        robot = _resolve(spec)
        names = node_names('sim', planner=not args.no_planner, record=not args.no_record)
        use_sim_time = not args.no_sim_time
    else:
        spec = args.urdf or ''
        robot = _resolve(spec) if spec else ''
        names = node_names('estimator', planner=not args.no_planner, record=args.record)
        use_sim_time = bool(args.use_sim_time)
    if spec:
        files.append(default_params_file(spec))
    overrides = launch_overrides(
        args.target,
        names,
        robot=robot,
        composed=args.mode == 'composed',
        use_sim_time=use_sim_time,
        reference_frame=args.reference_frame or '',
        autostart=not args.no_autostart,
    )
    if args.target == 'sim' and args.real_time_factor is not None:
        if args.real_time_factor < 0:
            raise GaugeRosError('--real-time-factor must be >= 0')
        overrides['sim']['real_time_factor'] = float(args.real_time_factor)
    user = parse_set(args.set)
    overrides = merge(overrides, user)
    mirror_sim_servo(overrides, user)
    files += list(args.params)
    plan = make_plan(names, files, args.namespace, overrides, log=log)
    plan.parameter_services = not args.no_parameter_services
    # the user's rules first (rcl applies the first that matches), then the namespace's clock
    plan.remaps = [check_remap(r) for r in args.remap] + launch_remaps(args.target, args.namespace)
    if getattr(args, 'foxglove', None):
        plan.nodes.append(_foxglove_node(args.foxglove, use_sim_time, log))
    return plan, args.mode


def _foxglove_node(address: str, use_sim_time: bool, log: Callable[[str], None]) -> NodeLaunch:
    """The plan's ``foxglove`` node (:mod:`gauge_ros.nodes.foxglove_server`) serving
    ``address``; a bad or busy address is a one-line error before anything starts."""
    from gauge_ros.nodes.composition import (  # noqa: PLC0415 - CLI subcommand
        NodeLaunch,
        module_available,
    )
    from gauge_ros.nodes.foxglove_address import (  # noqa: PLC0415 - CLI subcommand
        check_free,
        parse_address,
        warning,
    )

    host, port = parse_address(address)
    if not module_available('foxglove'):
        raise GaugeRosError('--foxglove needs foxglove-sdk: pip install foxglove-sdk==0.30.3')
    check_free(host, port)
    note = warning(host)
    if note:
        log(f'gauge_ros launch: {note}')
    overrides: dict[str, object] = {'host': host, 'port': port}
    if use_sim_time:
        overrides['use_sim_time'] = True
    return NodeLaunch(
        'foxglove', 'gauge_ros.nodes.foxglove_server', 'FoxgloveServerNode', overrides
    )


def _resolve(spec: str) -> str:
    from gauge_ros.nodes.launch_table import resolve_robot  # noqa: PLC0415 - CLI subcommand

    return resolve_robot(spec)


def run(args: argparse.Namespace) -> int:
    """``gauge-ros launch``: build the plan, run it composed or as processes; the exit code."""
    from gauge_ros.nodes.composition import (  # noqa: PLC0415 - CLI
        run_composed,
        run_processes,
        separate_nodes,
    )
    from gauge_ros.rosenv import ensure_local_discovery  # noqa: PLC0415 - CLI subcommand

    ensure_local_discovery(announce=_say)
    plan, mode = build_plan(args)
    separate = separate_nodes(args.separate, args.compose)
    apart = [n.name for n in plan.nodes if n.name in separate]
    used = ', '.join(plan.params_files) or 'none'
    how = mode
    if mode == 'composed' and apart:
        how += f' ({", ".join(apart)} in {"its" if len(apart) == 1 else "their"} own process)'
    _say(
        f'gauge_ros launch {args.target}: {len(plan.nodes)} nodes '
        f'({", ".join(n.name for n in plan.nodes)}), {how}; parameter files: {used}'
    )
    if args.no_autostart:
        managed = [n.name for n in plan.nodes if 'autostart' in n.overrides]
        _say(
            f'gauge_ros launch: --no-autostart: {", ".join(managed)} wait unconfigured '
            f'(ros2 lifecycle set {plan.fq_name(managed[0]) if managed else "/gauge"} configure, '
            'then activate)'
        )
    if mode == 'processes':
        if args.separate or args.compose:
            _say('gauge_ros launch: --separate/--compose apply to --composed only (ignored)')
        return run_processes(plan, respawn=args.respawn)
    if args.respawn:
        _say('gauge_ros launch: --respawn applies to --processes only (ignored)')
    return run_composed(plan, executor=args.executor, separate=separate)


def main_script(target: str, argv: list[str] | None = None) -> int:
    """Entry of ``launch_scripts/<target>.py``: same options as ``gauge-ros launch <target>``."""
    parser = argparse.ArgumentParser(prog=f'{target}.py', description=HELP)
    add_arguments(parser)
    args = parser.parse_args([target, *(sys.argv[1:] if argv is None else argv)])
    try:
        return int(run(args) or 0)
    except GaugeRosError as exc:
        print(f'{target}.py: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
