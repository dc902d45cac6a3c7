"""The one table of gauge_ros nodes and their launch parameters.

``gauge-ros launch`` (:mod:`gauge_ros.commands.launch`, composed or one process per node) and
the ``ros2 launch`` files (``launch/{sim,estimator}.launch.py``, through
:mod:`gauge_ros.nodes.ros2_launch`) are both built from :data:`NODES` and
:func:`launch_overrides`, so they start the same nodes with the same parameters.  No ROS
import here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from gauge_ros.errors import GaugeRosError
from gauge_ros.paths import config_dir

TARGETS = ('sim', 'estimator')

#: the planner's servo parameters beside our sim (gauge_ros.nodes.servo_params): the sim's
#: PD + velocity feed-forward with its inverse-dynamics torque feed-forward, at the sim's
#: servo_frequency (``mirror_sim_servo`` copies a ``sim.servo_frequency`` that is set)
SIM_SERVO: dict[str, object] = {
    'servo_model': 'sim',
    'servo_frequency': 20.0,
    'servo_torque_feedforward': True,
}


def mirror_sim_servo(
    overrides: dict[str, dict[str, object]], user: dict[str, dict[str, object]]
) -> None:
    """A user's ``sim.servo_frequency`` (``--set``) also goes to the planner, unless the user
    set ``planner.servo_frequency`` too.

    Args:
        overrides: the launch's per-node parameters (changed in place).
        user: the user's ``--set`` overrides.
    """
    f = user.get('sim', {}).get('servo_frequency')
    if f is not None and 'planner' in overrides and 'sim' in overrides:
        if 'servo_frequency' not in user.get('planner', {}):
            overrides['planner']['servo_frequency'] = f


@dataclass(frozen=True)
class NodeEntry:
    """A node: its default name (DESIGN.md, ROS names), class, and console script (installed
    to ``lib/gauge_ros``, so ``ros2 run gauge_ros <executable>`` runs it)."""

    name: str
    module: str
    cls: str
    executable: str
    optional: bool  # skipped (with a note) when the module is not installed
    targets: tuple[str, ...]
    #: a managed (lifecycle) node (gauge_ros.nodes.managed): ``autostart`` applies to it
    managed: bool = False


NODES: tuple[NodeEntry, ...] = (
    NodeEntry('sim', 'gauge_ros.nodes.sim_node', 'SimNode', 'sim_node', False, ('sim',)),
    NodeEntry(
        'shape_estimator',
        'gauge_ros.nodes.shape_estimator',
        'ShapeEstimatorNode',
        'shape_estimator',
        False,
        TARGETS,
        managed=True,
    ),
    NodeEntry(
        'gauge', 'gauge_ros.nodes.gauge_node', 'GaugeNode', 'gauge_node', False, TARGETS, True
    ),
    NodeEntry('planner', 'gauge_ros.nodes.planner', 'PlannerNode', 'planner', True, TARGETS, True),
    NodeEntry('logger', 'gauge_ros.nodes.logger', 'LoggerNode', 'logger', True, TARGETS, True),
)

#: the ``autostart`` launch argument (``gauge-ros launch --no-autostart``)
AUTOSTART = (
    'autostart',
    'true',
    'bring the managed nodes to active; false: unconfigured (ros2 lifecycle set / a manager)',
)

#: launch arguments of the ros2 launch files: target -> ((name, default, description), ...)
LAUNCH_ARGUMENTS: dict[str, tuple[tuple[str, str, str], ...]] = {
    'sim': (
        ('robot', 'falling_cat', 'URDF file, bundled robot or example-robot-data name'),
        ('namespace', '', 'namespace of every node (one per robot)'),
        ('use_sim_time', 'true', 'our nodes follow the simulator /clock'),
        ('record', 'true', 'start the logger node (bags/ under the working directory)'),
        ('planner', 'true', 'start the planner node'),
        AUTOSTART,
    ),
    'estimator': (
        ('robot', '', "the robot's URDF (file, bundled or example-robot-data name); '' = topic"),
        ('namespace', '', 'namespace of every node (one per robot)'),
        ('use_sim_time', 'false', 'our nodes follow /clock (a Gazebo or Isaac robot)'),
        ('record', 'false', 'start the logger node'),
        ('planner', 'true', 'start the planner node'),
        AUTOSTART,
    ),
}


def entry(name: str) -> NodeEntry:
    """The table's node ``name`` (KeyError if there is none)."""
    for e in NODES:
        if e.name == name:
            return e
    raise KeyError(name)


def node_names(target: str, planner: bool = True, record: bool | None = None) -> list[str]:
    """The nodes a launch of ``target`` starts (record: default on for sim, off otherwise)."""
    if target not in TARGETS:
        raise KeyError(target)
    record = (target == 'sim') if record is None else record
    out = []
    for e in NODES:
        if target not in e.targets:
            continue
        if (e.name == 'planner' and not planner) or (e.name == 'logger' and not record):
            continue
        out.append(e.name)
    return out


def launch_overrides(
    target: str,
    names: list[str],
    *,
    robot: str = '',
    composed: bool = False,
    use_sim_time: bool = False,
    reference_frame: str = '',
    autostart: bool = True,
) -> dict[str, dict[str, object]]:
    """Per-node parameters of a launch, after the parameter files (``robot``: the URDF spec,
    resolved by the caller; sim: the simulated robot, estimator: '' = robot_description topic).

    * sim: ``sim.robot``;  estimator with a robot: ``urdf_path`` on every node;
    * ``use_sim_time`` on every node but the sim (the sim publishes /clock);
    * the gauge node reads ``joint_states`` composed (one model evaluation per sample in the
      process), ``shape_state`` from the estimator process otherwise; composed, the
      estimator's shape_state is limited to 100 Hz (nobody in the process reads it);
    * ``reference_frame`` on every node but the sim;
    * ``autostart: false`` on the managed nodes unless ``autostart`` (they then wait
      unconfigured for ``ros2 lifecycle set`` or a lifecycle manager);
    * sim: the planner gets the sim's servo law (:data:`SIM_SERVO`: its gain rule at its
      default frequency, with its inverse-dynamics torque feed-forward), so that its plans are
      aimed through the servos they run on (:mod:`gauge_ros.planning.servo_aim`).
    """
    out: dict[str, dict[str, object]] = {n: {} for n in names}
    if target == 'sim' and 'sim' in out:
        out['sim']['robot'] = robot
    elif target == 'estimator' and robot:
        for n in names:
            out[n]['urdf_path'] = robot
    for n in names:
        if n != 'sim':
            if use_sim_time:
                out[n]['use_sim_time'] = True
            if reference_frame:
                out[n]['reference_frame'] = reference_frame
    if not autostart:
        for n in names:
            if entry(n).managed:
                out[n]['autostart'] = False
    if target == 'sim' and 'planner' in out and 'sim' in out:
        out['planner'].update(SIM_SERVO)
    if 'gauge' in out:
        out['gauge']['input'] = 'joint_states' if composed else 'shape_state'
    if composed and 'shape_estimator' in out:
        out['shape_estimator']['max_rate'] = 100.0
    return {n: p for n, p in out.items() if p}


def launch_remaps(target: str, namespace: str) -> list[str]:
    """Remapping rules a launch of ``target`` in ``namespace`` adds for every node.

    A simulator in a namespace publishes its clock on ``/<namespace>/clock`` and its nodes
    follow that one: two sims in one ROS domain (``r1``, ``r2``) then do not both drive
    ``/clock`` (each robot's nodes would see the other's time jump in).  ``/tf`` stays
    global (the frames carry the namespace instead, ``frame_prefix``).

    Args:
        target: ``'sim'`` or ``'estimator'`` (an estimator follows the robot's ``/clock``).
        namespace: the launch's namespace ('' or '/': none).

    Returns:
        Rules ``FROM:=TO`` (none for the estimator or the root namespace).
    """
    ns = str(namespace).strip('/')
    if target != 'sim' or not ns:
        return []
    return [f'/clock:=/{ns}/clock']


def resolve_robot(spec: str) -> str:
    """A URDF path for ``spec``: a bundled name in :func:`config_dir` (``robots/<name>.urdf``,
    also in an ament install), else :func:`gauge_ros.model.robots.resolve_robot`."""
    bundled = config_dir() / 'robots' / f'{spec}.urdf'
    if '/' not in str(spec) and bundled.is_file():
        return str(bundled)
    try:
        from gauge_ros.model.robots import (  # noqa: PLC0415 - numpy, 0.2 s: only to resolve
            resolve_robot as resolve,
        )
    except ImportError:  # model layer not installed: pass the spec through, the node resolves it
        return str(spec)
    return str(resolve(spec))


def default_params_file(robot: str) -> Path | None:
    """``config/<robot>.yaml`` for a bundled / known robot name or a URDF file's stem."""
    stem = Path(str(robot)).name
    for suffix in ('.urdf', '.xacro', '.xml'):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
    if not stem:
        return None
    path = config_dir() / f'{stem}.yaml'
    return path if path.is_file() else None


def parse_bool(text: str, what: str) -> bool:
    """A launch argument's 'true'/'false' (also 1/0, yes/no)."""
    t = str(text).strip().lower()
    if t in ('true', '1', 'yes', 'on'):
        return True
    if t in ('false', '0', 'no', 'off'):
        return False
    raise GaugeRosError(f'{what}:={text!r}: expected true or false')


def check_remap(rule: str) -> str:
    """``FROM:=TO`` (ROS remapping rule, optionally ``node:FROM:=TO``) or a one-line error."""
    src, sep, dst = str(rule).partition(':=')
    if not sep or not src.strip() or not dst.strip() or ' ' in rule:
        raise GaugeRosError(f'--remap {rule!r}: expected FROM:=TO, e.g. joint_states:=/robot/js')
    return rule
