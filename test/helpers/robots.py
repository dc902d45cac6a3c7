"""Robots of the tests: URDF text by name, the telescope URDF, models built once per session.

``model(name, ref)`` is cached for the whole test session: a :class:`FreeFloatingModel` is not
changed by the calls the tests make on it (gauge terms, connection, curvature, holonomy), so
one instance serves every test that reads it.  A test that edits a model builds its own.
"""

from __future__ import annotations

from gauge_ros.model import FreeFloatingModel, resolve_robot

__all__ = ['TELESCOPE', 'model', 'urdf_text']

TELESCOPE = '''<robot name="telescope">
  <link name="base"><inertial><origin xyz="0.01 -0.02 0.03" rpy="0.1 0.2 0.3"/><mass value="5"/>
    <inertia ixx="0.3" ixy="0.01" ixz="-0.02" iyy="0.25" iyz="0.015" izz="0.2"/></inertial></link>
  <link name="boom"><inertial><origin xyz="0 0 0.2"/><mass value="1.5"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.002"/></inertial></link>
  <link name="turret"><inertial><origin xyz="0.05 0 0"/><mass value="0.8"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/></inertial></link>
  <link name="tip"><inertial><origin xyz="0.1 0.02 0"/><mass value="0.6"/>
    <inertia ixx="0.001" ixy="0.0002" ixz="0" iyy="0.003" iyz="0" izz="0.003"/></inertial></link>
  <joint name="extend" type="prismatic"><parent link="base"/><child link="boom"/>
    <origin xyz="0.1 0 0.15" rpy="0 0.3 0"/><axis xyz="0 0 1"/>
      <limit lower="0" upper="0.4" velocity="0.5" effort="50"/></joint>
  <joint name="spin" type="continuous"><parent link="boom"/><child link="turret"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 0 1"/><limit velocity="3" effort="5"/></joint>
  <joint name="tilt" type="revolute"><parent link="turret"/><child link="tip"/>
    <origin xyz="0.1 0 0" rpy="0.4 0 0"/><axis xyz="0.6 0.8 0"/>
      <limit lower="-1.5" upper="1.5" velocity="2" effort="5"/></joint>
</robot>'''
"""A robot with a prismatic joint, a continuous joint and an off-axis revolute joint, and a
link with a full (non-diagonal, rotated) inertia tensor."""

_MODELS: dict[tuple[str, str | None], FreeFloatingModel] = {}


def urdf_text(name: str) -> str:
    """The URDF text of the bundled (or example-robot-data) robot ``name``."""
    return resolve_robot(name).read_text()


def model(name: str, ref: str | None = None) -> FreeFloatingModel:
    """The model of robot ``name`` (``'telescope'``: :data:`TELESCOPE`) with reference link
    ``ref`` (None: the root), built once per test session."""
    key = (name, ref)
    if key not in _MODELS:
        if (name, None) not in _MODELS:
            _MODELS[(name, None)] = (
                FreeFloatingModel.from_urdf_string(TELESCOPE)
                if name == 'telescope'
                else FreeFloatingModel.from_robot(name)
            )
        root = _MODELS[(name, None)]
        _MODELS[key] = root.with_reference_frame(ref) if ref else root
    return _MODELS[key]
