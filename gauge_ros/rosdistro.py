"""Which ROS 2 distribution gauge_ros runs on, and the one place where the code branches on it.

gauge_ros supports **kilted** (``.venv``, requirements.txt) and **jazzy** (``.venv-jazzy``,
requirements-jazzy.txt; ``make ... ROS_DISTRO=jazzy``), from the PyPI wheels or from a ROS 2
install (colcon).  The distribution is the one of the rclpy that Python imports: its
``share/rclpy/package.xml`` (the same layout in a venv of ``ros-*`` wheels and under
``/opt/ros/<distro>``) gives rclpy's version, and each distribution releases one major
version (:data:`RCLPY_MAJOR`).  ``ROS_DISTRO`` (set by a ROS install's ``setup.bash``) is only a
fallback, where rclpy's package.xml is not found: it can be stale in a shell that sourced one
distro and then runs another's venv.

What differs between the two, as far as gauge_ros uses it, is kept in :class:`DistroFacts`:
the ``ros_distro`` field rosbag2 writes into ``metadata.yaml``, the releases of the upstream
interface packages built into the venv (``interfaces/``; control_msgs and rosbag2_interfaces
differ, tf2_msgs is the same files) and what that changes for our code: jazzy's control_msgs
5.9.0 has no ``FollowJointTrajectory.Feedback.index`` (kilted's 6.10.0 added it).  The rclpy
APIs gauge_ros uses (executors including ``rclpy.experimental.EventsExecutor``,
``rclpy.lifecycle``, QoS, parameter descriptors, type hashes) behave the same on both: the
whole test suite runs on each (``make test ROS_DISTRO=jazzy``).
"""

from __future__ import annotations

import functools
import importlib.util
import os
import re
from dataclasses import dataclass
from pathlib import Path

SUPPORTED = ('kilted', 'jazzy')
# rclpy major version -> the distribution that releases it (jazzy 7.1.x, kilted 9.1.x)
RCLPY_MAJOR = {7: 'jazzy', 9: 'kilted'}


@dataclass(frozen=True)
class DistroFacts:
    """What gauge_ros needs to know about one ROS 2 distribution.

    Attributes:
        name: the distribution (``kilted``, ``jazzy``).
        rclpy_major: rclpy's major version in that distribution.
        interfaces: {package: (version, folder under ``interfaces/``)} of the upstream interface
            packages without a PyPI wheel, as ``make venv`` builds them.
        fjt_feedback_index: control_msgs' FollowJointTrajectory Feedback has ``index`` (the
            trajectory point in use; control_msgs >= 6.0).
    """

    name: str
    rclpy_major: int
    interfaces: dict[str, tuple[str, str]]
    fjt_feedback_index: bool


FACTS = {
    'kilted': DistroFacts(
        name='kilted',
        rclpy_major=9,
        interfaces={
            'tf2_msgs': ('0.41.7', 'tf2_msgs'),
            'control_msgs': ('6.10.0', 'control_msgs'),
            'rosbag2_interfaces': ('0.32.0', 'rosbag2_interfaces'),
        },
        fjt_feedback_index=True,
    ),
    'jazzy': DistroFacts(
        name='jazzy',
        rclpy_major=7,
        interfaces={
            # jazzy's tf2_msgs 0.36.20 has the same interface files (git blobs) as kilted's
            # 0.41.7: the kilted folder is built, and its package.xml says 0.41.7
            'tf2_msgs': ('0.41.7', 'tf2_msgs'),
            'control_msgs': ('5.9.0', 'jazzy/control_msgs'),
            'rosbag2_interfaces': ('0.26.10', 'jazzy/rosbag2_interfaces'),
        },
        fjt_feedback_index=False,
    ),
}


def rclpy_version(prefix: Path | None = None) -> str | None:
    """Rclpy's version from ``<prefix>/share/rclpy/package.xml``.

    Args:
        prefix: the install prefix; default: the one of the rclpy Python would import (found
            without importing it).

    Returns:
        The version string, or None when rclpy or its package.xml is not found.
    """
    if prefix is None:
        spec = importlib.util.find_spec('rclpy')
        if spec is None or spec.origin is None:
            return None
        # <prefix>/lib/pythonX.Y/site-packages/rclpy/__init__.py
        prefix = Path(spec.origin).resolve().parents[4]
    xml = prefix / 'share' / 'rclpy' / 'package.xml'
    try:
        m = re.search(r'<version>\s*([^<\s]+)\s*</version>', xml.read_text(encoding='utf-8'))
    except OSError:
        return None
    return m[1] if m else None


def distro_of(rclpy_ver: str | None, environ: dict[str, str] | None = None) -> str:
    """The distribution of an rclpy version (``ROS_DISTRO`` when the version is unknown).

    Args:
        rclpy_ver: rclpy's version (e.g. ``7.1.5``), or None.
        environ: where to read the fallback ``ROS_DISTRO`` (default ``os.environ``).

    Returns:
        One of :data:`SUPPORTED`.

    Raises:
        RuntimeError: the rclpy version or ``ROS_DISTRO`` is not a supported distribution
            (a one-line message).
    """
    if rclpy_ver is not None:
        major = int(rclpy_ver.split('.')[0])
        if major in RCLPY_MAJOR:
            return RCLPY_MAJOR[major]
        raise RuntimeError(
            f'rclpy {rclpy_ver} is from none of the ROS 2 distributions gauge_ros supports '
            f'({", ".join(SUPPORTED)}: rclpy 9.x, 7.x)'
        )
    env = os.environ if environ is None else environ
    name = env.get('ROS_DISTRO', '')
    if name in SUPPORTED:
        return name
    raise RuntimeError(
        f'cannot tell the ROS 2 distribution: no rclpy package.xml found and ROS_DISTRO='
        f'{name!r} (gauge_ros supports {", ".join(SUPPORTED)})'
    )


@functools.cache
def current() -> DistroFacts:
    """The facts of the distribution this process runs on (detected once).

    Returns:
        The :class:`DistroFacts` of the rclpy Python imports.
    """
    return FACTS[distro_of(rclpy_version())]


def name() -> str:
    """The name of the distribution this process runs on (``kilted`` or ``jazzy``).

    Returns:
        The name, as rosbag2 writes it into ``metadata.yaml`` (``ros_distro``).
    """
    return current().name
