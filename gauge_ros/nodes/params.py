"""ROS 2 parameters of the gauge_ros nodes: declared once, typed like their defaults.

* :func:`declare` -- a scalar parameter, coerced to the default's type (``rate: 100`` where
  100.0 is expected works); a value that cannot be converted is a one-line error;
* :func:`declare_list` -- a list parameter that may be empty (ROS YAML ``[]`` has no type);
* :func:`declare_shape_params` -- ``ignore_joints`` / ``fixed_joints`` of a node that maps
  joint states onto the shape coordinates q (paper eq. (1) ``x = R s``), as model keyword
  arguments; :func:`parse_fixed_joints` reads ``NAME`` / ``NAME=VALUE`` entries.
"""

from __future__ import annotations

from collections.abc import Iterable

from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.cleaning import one_line


def declare(node, name: str, default, description: str = ''):
    """Declare a parameter (idempotent) and return its value, coerced to the default's type.

    Numbers are declared with dynamic typing so ``rate: 100`` works where 100.0 is expected;
    a value that cannot be converted raises a one-line :class:`GaugeRosError`.
    """
    from rcl_interfaces.msg import ParameterDescriptor

    if not node.has_parameter(name):
        dynamic = isinstance(default, (int, float)) and not isinstance(default, bool)
        try:
            node.declare_parameter(
                name, default, ParameterDescriptor(description=description, dynamic_typing=dynamic)
            )
        except Exception as exc:
            raise GaugeRosError(f'{node.get_name()}: parameter {name}: {one_line(exc)}') from None
    value = node.get_parameter(name).value
    try:
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError
        elif isinstance(default, float):
            value = float(value)
        elif isinstance(default, int):
            value = int(value)
        elif isinstance(default, str):
            value = '' if value is None else str(value)
    except (TypeError, ValueError):
        raise GaugeRosError(
            f'{node.get_name()}: parameter {name}={value!r}: expected {type(default).__name__}'
        ) from None
    return value


def declare_list(node, name: str, kind: str = 'string', description: str = '') -> list:
    """Declare a list parameter that may be empty (ROS YAML ``[]`` has no type) and return it.

    ``kind``: 'string', 'double', 'integer' or 'bool'.  Unset or ``[]`` -> ``[]``.
    """
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.exceptions import ParameterUninitializedException
    from rclpy.parameter import Parameter

    ptype = {
        'string': Parameter.Type.STRING_ARRAY,
        'double': Parameter.Type.DOUBLE_ARRAY,
        'integer': Parameter.Type.INTEGER_ARRAY,
        'bool': Parameter.Type.BOOL_ARRAY,
    }[kind]
    if not node.has_parameter(name):
        try:
            node.declare_parameter(name, ptype, ParameterDescriptor(description=description))
        except ParameterUninitializedException:
            pass
    try:
        value = node.get_parameter(name).value
    except ParameterUninitializedException:
        return []
    return list(value) if value is not None else []


def parse_fixed_joints(items: Iterable[str]) -> dict[str, float]:
    """``['elbow', 'wrist=0.3']`` -> ``{'elbow': 0.0, 'wrist': 0.3}`` (rad or m)."""
    out: dict[str, float] = {}
    for item in items or ():
        item = str(item).strip()
        if not item:
            continue
        name, _, value = item.partition('=')
        try:
            out[name.strip()] = float(value) if value.strip() else 0.0
        except ValueError:
            raise GaugeRosError(
                f'fixed_joints entry {item!r}: expected NAME or NAME=VALUE'
            ) from None
    return out


def declare_shape_params(node):
    """``ignore_joints`` and ``fixed_joints`` of a node that maps joint states to the shape.

    Returns the model keyword arguments: ``ignore_joints`` (names skipped in joint_states) and
    ``locked_joints`` ({name: value}: held rigid, removed from the shape space).
    """
    ignore = declare_list(
        node,
        'ignore_joints',
        'string',
        'joint names in joint_states to skip (e.g. grippers not in the URDF)',
    )
    fixed = declare_list(
        node,
        'fixed_joints',
        'string',
        'joints held rigid: NAME (at 0) or NAME=VALUE; removed from the shape space',
    )
    return {
        'ignore_joints': [str(n) for n in ignore if str(n)],
        'locked_joints': parse_fixed_joints(fixed),
    }
