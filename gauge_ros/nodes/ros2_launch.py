"""``ros2 launch gauge_ros sim.launch.py`` / ``estimator.launch.py``: the launch descriptions.

Built from :mod:`gauge_ros.nodes.launch_table` (the table ``gauge-ros launch`` uses too): one
``launch_ros.actions.Node`` per node of the target, executable from ``lib/gauge_ros``,
parameters ``config/<robot>.yaml`` then the table's overrides.  Launch arguments: robot,
namespace, use_sim_time, record, planner, autostart.  Needs the ``launch`` and ``launch_ros``
packages of a full ROS 2 install (they are not wheels).
"""

from __future__ import annotations

import tempfile
from typing import TYPE_CHECKING, Any

from gauge_ros.errors import GaugeRosError
from gauge_ros.nodes.composition import namespaced_params_file
from gauge_ros.nodes.launch_table import (
    LAUNCH_ARGUMENTS,
    default_params_file,
    entry,
    launch_overrides,
    launch_remaps,
    node_names,
    parse_bool,
    resolve_robot,
)

if TYPE_CHECKING:
    from launch_ros.actions import Node

    from launch import LaunchContext, LaunchDescription


def node_specs(target: str, config: dict[str, str]) -> list[dict]:
    """What each launch_ros Node of ``target`` gets, from the launch arguments ``config``
    (pure: the test checks it without launch_ros): dicts of ``executable``, ``name``,
    ``namespace``, ``parameters`` (files, then the overrides dict) and, for a sim in a
    namespace, ``remappings`` (:func:`~gauge_ros.nodes.launch_table.launch_remaps`)."""
    robot = config.get('robot', '')
    if target == 'sim' and not robot:
        raise GaugeRosError('sim.launch.py: robot:=NAME is required (e.g. robot:=falling_cat)')
    names = node_names(
        target,
        planner=parse_bool(config.get('planner', 'true'), 'planner'),
        record=parse_bool(config.get('record', 'false'), 'record'),
    )
    resolved = resolve_robot(robot) if robot else ''
    overrides = launch_overrides(
        target,
        names,
        robot=resolved,
        composed=False,  # one process per node
        use_sim_time=parse_bool(config.get('use_sim_time', 'false'), 'use_sim_time'),
        autostart=parse_bool(config.get('autostart', 'true'), 'autostart'),
    )
    namespace = config.get('namespace', '')
    files = [str(f) for f in [default_params_file(robot)] if robot and f is not None]
    if namespace.strip('/') and files:  # rcl applies a plain 'sim:' section to /sim only
        folder = tempfile.mkdtemp(prefix='gauge_ros_launch_')
        files = [namespaced_params_file(f, namespace, folder, i) for i, f in enumerate(files)]
    remaps = [tuple(r.split(':=', 1)) for r in launch_remaps(target, namespace)]
    return [
        {
            'executable': entry(name).executable,
            'name': name,
            'namespace': namespace,
            'parameters': [*files, overrides.get(name, {})],
            **({'remappings': remaps} if remaps else {}),
        }
        for name in names
    ]


def generate(target: str) -> LaunchDescription:
    """The LaunchDescription of ``target`` ('sim' or 'estimator')."""
    # launch / launch_ros: only under ros2 launch (not in the wheels' venv)
    from launch.actions import (  # noqa: PLC0415 - ros2 launch only
        DeclareLaunchArgument,
        OpaqueFunction,
    )
    from launch.substitutions import LaunchConfiguration  # noqa: PLC0415 - ros2 launch only
    from launch_ros.actions import Node  # noqa: PLC0415 - ros2 launch only

    from launch import LaunchDescription  # noqa: PLC0415 - ros2 launch only

    args = LAUNCH_ARGUMENTS[target]

    def nodes(context: LaunchContext, *_a: Any, **_k: Any) -> list[Node]:
        config = {name: LaunchConfiguration(name).perform(context) for name, _, _ in args}
        return [
            Node(package='gauge_ros', output='screen', emulate_tty=True, **spec)
            for spec in node_specs(target, config)
        ]

    return LaunchDescription(
        [DeclareLaunchArgument(n, default_value=d, description=h) for n, d, h in args]
        + [OpaqueFunction(function=nodes)]
    )
