"""ROS 2 parameters of the gauge_ros nodes: declared once, typed, ranged, live.

* :func:`declare` -- a scalar parameter typed like its default (an integer given where a
  float is expected is taken as that float: ``rate: 100``), with an optional ``range``
  (``(lo, hi)``, inclusive, in the descriptor: rclpy rejects a value outside it with the reason
  ``Parameter X out of range ...``), ``choices``, a ``check`` (value -> reason or None) and
  ``read_only``;
* :func:`declare_list` -- a list parameter that may be empty (ROS YAML ``[]`` has no type);
* :func:`declare_table` -- a node's parameters from a module-level table of
  :class:`ParamSpec` (name, default, description, range or choices, read-only, and the
  attribute or method that takes a new value at run time);
* :func:`with_defaults` -- a table with some defaults set when the node is made (a frame
  name from the node's namespace);
* :func:`declare_shape_params` -- ``ignore_joints`` / ``fixed_joints`` of a node that maps
  joint states onto the shape coordinates q (paper eq. (1) ``x = R s``), as model keyword
  arguments; :func:`parse_fixed_joints` reads ``NAME`` / ``NAME=VALUE`` entries.

The contract: a parameter is either ``read_only`` (it is fixed when the node starts) or it has
an ``on_change(value)`` that applies a new value at run time.  A value that fails the range,
the choices or the check is rejected (``SetParametersResult.successful = False`` with a
reason), at start-up as a one-line :class:`GaugeRosError`.  :func:`registry` lists a node's
parameters (tests check that every live one is exercised).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.cleaning import one_line


@dataclass
class ParamSpec:
    """One parameter: how it is declared, checked, kept and applied at run time.

    A node's parameters are a module-level table of these, declared by :func:`declare_table`:
    ``default`` (its type is the parameter's; ``list_kind`` instead for a list parameter),
    ``description``, ``range`` (inclusive) or ``choices``, ``check`` (value -> reason or None),
    ``read_only``; ``attr`` names the target's attribute (dotted: ``'imu.wait'``) that holds
    the value from the start; ``on_change`` applies a new value at run time: the name of a
    method of the target, else the value is written to ``attr``.  In a node's registry
    (:func:`registry`) ``kind`` is the value type and ``on_change`` the bound callable.
    """

    name: str
    default: Any = None
    description: str = ''
    range: tuple | None = None
    choices: tuple | None = None
    check: Callable[[Any], str | None] | None = None
    read_only: bool = False
    attr: str = ''
    on_change: Callable[[Any], None] | str | None = None
    list_kind: str = ''  # 'string', 'double', 'integer', 'bool': a list parameter
    kind: str = ''  # 'bool', 'int', 'float', 'str', 'list' (set when declared)


class ParamRegistry:
    """The gauge_ros parameters of one node and the three rclpy callbacks that serve them:
    pre-set (an integer for a float parameter becomes a float), on-set (choices and checks;
    range and read_only are the descriptor's) and post-set (``on_change``)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.specs: dict[str, ParamSpec] = {}
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def _pre_set(self, params: list[Parameter]) -> list[Parameter]:
        out = []
        for p in params:
            spec = self.specs.get(p.name)
            if spec is not None:
                if spec.kind == 'float' and p.type_ == Parameter.Type.INTEGER:
                    p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
                elif (
                    spec.kind == 'int'
                    and p.type_ == Parameter.Type.DOUBLE
                    and float(p.value).is_integer()
                ):
                    p = Parameter(p.name, Parameter.Type.INTEGER, int(p.value))
            out.append(p)
        return out

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            reason = reject_reason(spec, p.value)
            if reason:
                return SetParametersResult(successful=False, reason=f'{p.name}: {reason}')
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        for p in params:
            spec = self.specs.get(p.name)
            apply = None if spec is None else spec.on_change
            if spec is None or apply is None or isinstance(apply, str):
                continue
            try:
                apply(_coerce(spec, p.value))
            except Exception as exc:  # never out of the parameter service
                self.node.get_logger().error(f'parameter {p.name}: {one_line(exc)}')


def registry(node: Node) -> ParamRegistry:
    """The node's :class:`ParamRegistry` (created, and its callbacks installed, on first use)."""
    reg = getattr(node, '_gauge_ros_params', None)
    if reg is None:
        reg = ParamRegistry(node)
        setattr(node, '_gauge_ros_params', reg)  # noqa: B010 - an attribute rclpy does not have
    return reg


def _kind(default: Any) -> str:
    if isinstance(default, bool):
        return 'bool'
    if isinstance(default, int):
        return 'int'
    if isinstance(default, float):
        return 'float'
    return 'str'


def _coerce(spec: ParamSpec, value: Any) -> Any:
    if spec.kind == 'float':
        return float(value)
    if spec.kind == 'int':
        return int(value)
    if spec.kind == 'str':
        return '' if value is None else str(value)
    if spec.kind == 'list':
        return list(value) if value is not None else []
    return value


def reject_reason(spec: ParamSpec, value: Any) -> str | None:
    """Why ``value`` is not acceptable for ``spec`` (None: it is)."""
    if spec.kind in ('float', 'int') and value is not None:
        try:
            v = float(value)
        except (TypeError, ValueError):
            return f'expected a number, got {value!r}'
        if math.isnan(v):
            return 'NaN is not allowed'
        if spec.range is not None:
            lo, hi = spec.range
            if not lo <= v <= hi:
                return f'{value!r} is out of range [{lo:g}, {hi:g}]'
    if spec.choices is not None and value not in spec.choices:
        return f'{value!r} is not one of {", ".join(map(repr, spec.choices))}'
    if spec.check is not None:
        try:
            return spec.check(_coerce(spec, value))
        except Exception as exc:
            return one_line(exc)
    return None


def _descriptor(
    description: str, spec: ParamSpec, dynamic_typing: bool = False
) -> ParameterDescriptor:
    d = ParameterDescriptor(
        description=description, read_only=spec.read_only, dynamic_typing=dynamic_typing
    )
    if spec.range is not None:
        lo, hi = spec.range
        if spec.kind == 'float':
            d.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
            ]
        elif spec.kind == 'int':
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
    if spec.choices is not None:
        d.additional_constraints = 'one of: ' + ', '.join(map(str, spec.choices))
    return d


def _coerce_override(node: Node, name: str, kind: str) -> None:
    """An integer override (YAML ``rate: 100``, ``-p rate:=100``) of a float parameter is that
    float, as at run time (rclpy would refuse the type at declaration)."""
    overrides = getattr(node, '_parameter_overrides', None)
    if not overrides or name not in overrides:
        return
    p = overrides[name]
    if kind == 'float' and p.type_ == Parameter.Type.INTEGER:
        overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(p.value))
    elif kind == 'int' and p.type_ == Parameter.Type.DOUBLE and float(p.value).is_integer():
        overrides[name] = Parameter(name, Parameter.Type.INTEGER, int(p.value))


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str = '',
    *,
    range: tuple | None = None,
    choices: Iterable | None = None,
    check: Callable[[Any], str | None] | None = None,
    read_only: bool = False,
    on_change: Callable[[Any], None] | None = None,
) -> Any:
    """Declare a parameter (idempotent) and return its value, coerced to the default's type.

    ``read_only=False`` needs ``on_change`` (the value takes effect at run time); a start-up
    value that fails the type, ``range``, ``choices`` or ``check`` raises a one-line
    :class:`GaugeRosError`.
    """
    if not read_only and on_change is None:
        raise ValueError(f'parameter {name}: a live parameter needs on_change (or read_only)')
    kind = _kind(default)
    spec = ParamSpec(
        name,
        default,
        description,
        range=tuple(range) if range is not None else None,
        choices=tuple(choices) if choices is not None else None,
        check=check,
        read_only=read_only,
        on_change=on_change,
        kind=kind,
    )
    reg = registry(node)
    if not node.has_parameter(name):
        _coerce_override(node, name, kind)
        override = (getattr(node, '_parameter_overrides', None) or {}).get(name)
        reason = None if override is None else reject_reason(spec, override.value)
        if reason:
            raise GaugeRosError(f'{node.get_name()}: parameter {name}: {reason}')
        try:
            node.declare_parameter(name, default, _descriptor(description, spec))
        except Exception as exc:
            raise GaugeRosError(f'{node.get_name()}: parameter {name}: {one_line(exc)}') from None
    reg.specs[name] = spec
    value = node.get_parameter(name).value
    try:
        if kind == 'bool' and not isinstance(value, bool):
            raise ValueError
        value = _coerce(spec, value)
    except (TypeError, ValueError):
        raise GaugeRosError(
            f'{node.get_name()}: parameter {name}={value!r}: expected {type(default).__name__}'
        ) from None
    reason = reject_reason(spec, value)
    if reason:
        raise GaugeRosError(f'{node.get_name()}: parameter {name}: {reason}')
    return value


def declare_list(
    node: Node,
    name: str,
    kind: str = 'string',
    description: str = '',
    *,
    check: Callable[[list], str | None] | None = None,
    read_only: bool = False,
    on_change: Callable[[list], None] | None = None,
) -> list:
    """Declare a list parameter that may be empty (ROS YAML ``[]`` has no type) and return it.

    ``kind``: 'string', 'double', 'integer' or 'bool'.  Unset or ``[]`` -> ``[]``.  ``check``
    and ``read_only`` / ``on_change`` as in :func:`declare`.
    """
    if not read_only and on_change is None:
        raise ValueError(f'parameter {name}: a live parameter needs on_change (or read_only)')
    ptype = {
        'string': Parameter.Type.STRING_ARRAY,
        'double': Parameter.Type.DOUBLE_ARRAY,
        'integer': Parameter.Type.INTEGER_ARRAY,
        'bool': Parameter.Type.BOOL_ARRAY,
    }[kind]
    spec = ParamSpec(
        name,
        description=description,
        check=check,
        read_only=read_only,
        on_change=on_change,
        list_kind=kind,
        kind='list',
    )
    reg = registry(node)
    if not node.has_parameter(name):
        if kind == 'double':
            overrides = getattr(node, '_parameter_overrides', None) or {}
            p = overrides.get(name)
            if p is not None and p.type_ == Parameter.Type.INTEGER_ARRAY:
                overrides[name] = Parameter(name, ptype, [float(v) for v in p.value])
        try:
            node.declare_parameter(
                name, ptype, ParameterDescriptor(description=description, read_only=read_only)
            )
        except ParameterUninitializedException:
            pass
        except Exception as exc:
            raise GaugeRosError(f'{node.get_name()}: parameter {name}: {one_line(exc)}') from None
    reg.specs[name] = spec
    try:
        value = node.get_parameter(name).value
    except ParameterUninitializedException:
        return []
    value = list(value) if value is not None else []
    reason = reject_reason(spec, value)
    if reason:
        raise GaugeRosError(f'{node.get_name()}: parameter {name}: {reason}')
    return value


def _set_path(target: object, path: str, value: Any) -> None:
    """``target.a.b = value`` for ``path`` 'a.b'."""
    *head, last = path.split('.')
    for part in head:
        target = getattr(target, part)
    setattr(target, last, value)


def _live_setter(spec: ParamSpec, target: object) -> Callable[[Any], None] | None:
    """What applies a new value of ``spec`` on ``target`` (None: read-only)."""
    if spec.read_only:
        return None
    if isinstance(spec.on_change, str):
        return getattr(target, spec.on_change)
    if spec.on_change is not None:
        return spec.on_change
    if not spec.attr:
        raise ValueError(f'parameter {spec.name}: a live parameter needs attr or on_change')
    attr = spec.attr
    return lambda value: _set_path(target, attr, value)


def declare_table(node: Node, table: Iterable[ParamSpec], target: object = None) -> dict[str, Any]:
    """Declare every parameter of ``table`` on ``node`` (:func:`declare`, :func:`declare_list`).

    Args:
        node: the rclpy node the parameters belong to.
        table: the parameters, declared in this order.
        target: the object whose ``attr`` / ``on_change`` the specs name (default: ``node``).

    Returns:
        {name: start-up value}; each spec's ``attr`` is also set to it.
    """
    target = node if target is None else target
    values: dict[str, Any] = {}
    for spec in table:
        on_change = _live_setter(spec, target)
        if spec.list_kind:
            value: Any = declare_list(
                node,
                spec.name,
                spec.list_kind,
                spec.description,
                check=spec.check,
                read_only=spec.read_only,
                on_change=on_change,
            )
        else:
            value = declare(
                node,
                spec.name,
                spec.default,
                spec.description,
                range=spec.range,
                choices=spec.choices,
                check=spec.check,
                read_only=spec.read_only,
                on_change=on_change,
            )
        if spec.attr:
            _set_path(target, spec.attr, value)
        values[spec.name] = value
    return values


def with_defaults(table: Iterable[ParamSpec], **defaults: Any) -> tuple[ParamSpec, ...]:
    """``table`` with the defaults of the parameters named in ``defaults`` replaced (the
    others as they are): a default known only when the node exists, e.g. its namespace's
    world frame ``r1/world``.  A value given by a file or ``-p`` still wins."""
    return tuple(
        replace(spec, default=defaults[spec.name]) if spec.name in defaults else spec
        for spec in table
    )


def finite_vector(n: int) -> Callable[[list], str | None]:
    """A ``check`` for a list parameter: empty, or ``n`` finite numbers."""

    def check(value: list) -> str | None:
        if value and (len(value) != n or not all(math.isfinite(float(v)) for v in value)):
            return f'need {n} finite numbers (or []), got {list(value)}'
        return None

    return check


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


def _fixed_joints_reason(items: list) -> str | None:
    try:
        parse_fixed_joints(items)
    except GaugeRosError as exc:
        return str(exc)
    return None


def shape_kwargs(ignore: Iterable, fixed: Iterable) -> dict:
    """Model keyword arguments from the ``ignore_joints`` / ``fixed_joints`` values."""
    return {
        'ignore_joints': [str(n) for n in ignore or () if str(n)],
        'locked_joints': parse_fixed_joints(fixed),
    }


def declare_shape_params(node: Node, live: bool = True) -> dict:
    """``ignore_joints`` and ``fixed_joints`` of a node that maps joint states to the shape.

    Returns the model keyword arguments: ``ignore_joints`` (names skipped in joint_states) and
    ``locked_joints`` ({name: value}: held rigid, removed from the shape space).  ``live``:
    when either changes at run time the node's model source (``node.models``, a
    :class:`~gauge_ros.nodes.model_source.RobotModelSource`, if it has one) rebuilds the model
    with the new keyword arguments; else both are read-only.
    """
    state: dict[str, list] = {'ignore': [], 'fixed': []}

    def changed(key: str) -> Callable[[list], None]:
        def apply(value: list) -> None:
            state[key] = list(value)
            models = getattr(node, 'models', None)
            if models is not None:
                models.set_model_kwargs(shape_kwargs(state['ignore'], state['fixed']))

        return apply

    state['ignore'] = declare_list(
        node,
        'ignore_joints',
        'string',
        'joint names in joint_states to skip (e.g. grippers not in the URDF)',
        read_only=not live,
        on_change=changed('ignore') if live else None,
    )
    state['fixed'] = declare_list(
        node,
        'fixed_joints',
        'string',
        'joints held rigid: NAME (at 0) or NAME=VALUE; removed from the shape space',
        check=_fixed_joints_reason,
        read_only=not live,
        on_change=changed('fixed') if live else None,
    )
    return shape_kwargs(state['ignore'], state['fixed'])
