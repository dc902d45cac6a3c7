"""URDF text -> ElementTree, and the few structural facts both the model and the simulator need.

Pure (ElementTree and :mod:`gauge_ros.errors` only): :mod:`gauge_ros.model` (Pinocchio) and
:mod:`gauge_ros.sim` (MuJoCo) parse a ``robot_description`` here, so neither imports the other.
Only the tree structure is read: links, joints (type, parent, child, ``<limit>``) and the root
link, the link no joint has as child (the reference frame of paper eq. (1) ``x = R s + c`` by
default).  The messages of :class:`~gauge_ros.errors.ModelError` are one line.  Two wordings
exist for the same faults, kept as the callers have always reported them: with a ``source``
(the model: ``'<source>: not valid XML (...)'``) and without one (the simulator:
``'robot description is not valid XML: ...'``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass

from gauge_ros.errors import ModelError

__all__ = [
    'UrdfJoint',
    'joints',
    'link_names',
    'numeric_limits',
    'one_line',
    'parse',
    'remove_elements',
    'root_links',
    'to_string',
]


def one_line(msg: object, limit: int | None = 300) -> str:
    """``msg`` as one line (white space runs collapsed), cut to ``limit`` characters (None: no
    cut); for the texts of Pinocchio, MuJoCo and XML errors inside a ModelError."""
    s = ' '.join(str(msg).split())
    return s if limit is None or len(s) <= limit else s[: limit - 3] + '...'


def parse(xml: object, source: str | None = None) -> ET.Element:
    """The ``<robot>`` element of URDF text (leading white space and an ``<?xml ...?>``
    declaration accepted).  Raises ModelError for empty text, text that is not XML, or a root
    element other than ``<robot>``; with ``source`` the message starts with ``'<source>: '``."""
    if not isinstance(xml, str) or not xml.strip():
        raise ModelError(
            f'{source}: empty robot description'
            if source is not None
            else 'empty robot description (expected URDF XML text)'
        )
    text = xml.strip()
    try:
        # ElementTree refuses a str that carries an encoding declaration: give it bytes then
        root = ET.fromstring(text.encode('utf-8') if text.startswith('<?xml') else text)
    except (ET.ParseError, ValueError) as exc:
        raise ModelError(
            f'{source}: not valid XML ({one_line(exc)})'
            if source is not None
            else f'robot description is not valid XML: {exc}'
        ) from None
    if root.tag != 'robot':
        raise ModelError(
            f'{source}: not a URDF (root element is <{root.tag}>, expected <robot>)'
            if source is not None
            else f'robot description root element is <{root.tag}>, expected <robot>'
        )
    return root


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>``: attributes as written (None where absent), ``limit`` the attributes of
    its ``<limit>`` element (empty when it has none)."""

    name: str | None
    type: str | None
    parent: str | None  # the link of <parent link=...>; None without a <parent>
    child: str | None  # the link of <child link=...>; None without a <child>
    has_parent: bool
    has_child: bool
    limit: dict[str, str]


def link_names(root: ET.Element) -> list[str | None]:
    """Names of the ``<link>`` elements, document order."""
    return [lk.get('name') for lk in root.findall('link')]


def joints(root: ET.Element) -> list[UrdfJoint]:
    """The ``<joint>`` elements, document order."""
    out = []
    for j in root.findall('joint'):
        p, c, lim = j.find('parent'), j.find('child'), j.find('limit')
        out.append(
            UrdfJoint(
                name=j.get('name'),
                type=j.get('type'),
                parent=None if p is None else p.get('link'),
                child=None if c is None else c.get('link'),
                has_parent=p is not None,
                has_child=c is not None,
                limit={} if lim is None else dict(lim.attrib),
            )
        )
    return out


def root_links(links: Iterable[str | None], urdf_joints: Iterable[UrdfJoint]) -> list[str | None]:
    """The links that are no joint's child (document order): a tree has exactly one."""
    children = {j.child for j in urdf_joints if j.has_child}
    return [lk for lk in links if lk not in children]


def numeric_limits(urdf_joints: Iterable[UrdfJoint], source: str) -> dict:
    """``{joint: {'lower', 'upper', 'velocity'}}`` as floats, keys only where the URDF gives
    them; a non-numeric value raises ModelError naming the joint."""
    limits = {}
    for j in urdf_joints:
        d = {}
        for key in ('lower', 'upper', 'velocity'):
            if key in j.limit:
                try:
                    d[key] = float(j.limit[key])
                except ValueError:
                    raise ModelError(
                        f'{source}: joint {j.name!r} has a non-numeric limit {key}={j.limit[key]!r}'
                    ) from None
        limits[j.name] = d
    return limits


def remove_elements(root: ET.Element, tags: Iterable[str], parent_tag: str | None = None) -> None:
    """Delete every element whose tag is in ``tags``, at any depth, or only the direct children
    of ``<parent_tag>`` elements directly under the root when ``parent_tag`` is given."""
    drop = frozenset(tags)
    parents = list(root.iter()) if parent_tag is None else root.findall(parent_tag)
    for parent in parents:
        for child in list(parent):
            if child.tag in drop:
                parent.remove(child)


def to_string(root: ET.Element) -> str:
    """The (edited) tree back to URDF text."""
    return ET.tostring(root, encoding='unicode')
