"""gauge_ros.rosdistro: the distribution is told right in the venv that runs the test (kilted in
.venv, jazzy in .venv-jazzy: each side is asserted where it runs), the branches give each
distribution's facts, and the two pinned requirement sets differ in ros-* pins only.

Oracles: ``ROS_DISTRO`` as make exports it and the installed wheels (test/helpers/distro.py),
rclpy's version from the wheel's metadata, the venv's installed share/ files.
"""

import importlib.metadata
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from helpers.distro import venv_distro, wheels_distro

from gauge_ros import rosdistro
from gauge_ros.io.metadata import BagMetadata

ROOT = Path(__file__).resolve().parents[1]
SHARE = Path(sys.prefix) / 'share'
DISTRO = venv_distro()


def test_the_venv_is_the_distro_make_asked_for():
    """make exports ROS_DISTRO; the venv's wheels agree with it (no stale venv)."""
    assert DISTRO in rosdistro.SUPPORTED
    assert wheels_distro() == DISTRO


def test_detected_distro_is_the_venvs():
    assert rosdistro.name() == DISTRO
    assert rosdistro.current() is rosdistro.FACTS[DISTRO]
    # rclpy's package.xml version (what detection reads) and the wheel's own version agree
    wheel = importlib.metadata.version('ros-rclpy')
    assert rosdistro.rclpy_version().split('.')[0] == wheel.split('.')[0]
    assert int(wheel.split('.')[0]) == rosdistro.FACTS[DISTRO].rclpy_major


@pytest.mark.skipif(DISTRO != 'kilted', reason='the kilted side runs in .venv')
def test_kilted_side():
    """In the kilted venv: rclpy 9, bags say kilted, kilted's control_msgs and rosbag2."""
    assert rosdistro.name() == 'kilted'
    assert importlib.metadata.version('ros-rclpy').startswith('9.')
    assert BagMetadata().to_dict()['rosbag2_bagfile_information']['ros_distro'] == 'kilted'
    assert _installed_version('control_msgs') == '6.10.0'
    assert _installed_version('rosbag2_interfaces') == '0.32.0'
    # kilted's rosbag2 dropped the discovery services jazzy's recorder has
    assert not (SHARE / 'rosbag2_interfaces' / 'srv' / 'StartDiscovery.srv').exists()
    assert rosdistro.current().fjt_feedback_index
    assert 'index' in _fjt_feedback_fields()


@pytest.mark.skipif(DISTRO != 'jazzy', reason='the jazzy side runs in .venv-jazzy')
def test_jazzy_side():
    """In the jazzy venv: rclpy 7, bags say jazzy, jazzy's control_msgs and rosbag2."""
    assert rosdistro.name() == 'jazzy'
    assert importlib.metadata.version('ros-rclpy').startswith('7.')
    assert importlib.metadata.version('ros-jazzy-rclpy').startswith('7.')
    assert BagMetadata().to_dict()['rosbag2_bagfile_information']['ros_distro'] == 'jazzy'
    assert _installed_version('control_msgs') == '5.9.0'
    assert _installed_version('rosbag2_interfaces') == '0.26.10'
    assert (SHARE / 'rosbag2_interfaces' / 'srv' / 'StartDiscovery.srv').is_file()
    assert not rosdistro.current().fjt_feedback_index
    assert 'index' not in _fjt_feedback_fields()


def _fjt_feedback_fields() -> dict[str, str]:
    from control_msgs.action import FollowJointTrajectory  # noqa: PLC0415 - built into the venv

    return FollowJointTrajectory.Feedback.get_fields_and_field_types()


def _installed_version(pkg: str) -> str:
    return ET.parse(SHARE / pkg / 'package.xml').getroot().findtext('version') or ''


def test_distro_of_both_sides_and_unsupported_ones():
    assert rosdistro.distro_of('7.1.5') == 'jazzy'
    assert rosdistro.distro_of('9.1.2') == 'kilted'
    with pytest.raises(RuntimeError, match='rclpy 3.3.16 is from none'):
        rosdistro.distro_of('3.3.16')  # humble
    # no rclpy found: ROS_DISTRO decides, if supported
    assert rosdistro.distro_of(None, {'ROS_DISTRO': 'jazzy'}) == 'jazzy'
    with pytest.raises(RuntimeError, match="ROS_DISTRO='humble'"):
        rosdistro.distro_of(None, {'ROS_DISTRO': 'humble'})
    with pytest.raises(RuntimeError, match="ROS_DISTRO=''"):
        rosdistro.distro_of(None, {})


def test_rclpy_version_from_a_prefix(tmp_path):
    """A ROS install's layout (/opt/ros/jazzy/share/rclpy/package.xml) is read the same way."""
    xml = tmp_path / 'share' / 'rclpy' / 'package.xml'
    xml.parent.mkdir(parents=True)
    xml.write_text('<package format="3">\n  <name>rclpy</name>\n  <version>7.1.4</version>\n')
    assert rosdistro.rclpy_version(tmp_path) == '7.1.4'
    assert rosdistro.rclpy_version(tmp_path / 'none') is None
    assert (
        rosdistro.rclpy_version()
        == (SHARE / 'rclpy' / 'package.xml').read_text().split('<version>')[1].split('<')[0]
    )


def _pins(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        if line.strip() and not line.startswith('#'):
            name, version = line.split('==')
            out[name.lower()] = version
    return out


def test_requirement_sets_differ_in_ros_pins_only():
    """requirements-jazzy.txt is requirements.txt with jazzy's ros-* wheels; the jazzy set holds
    the metapackages of the ROS packages the kilted set has (those jazzy releases)."""
    kilted, jazzy = _pins(ROOT / 'requirements.txt'), _pins(ROOT / 'requirements-jazzy.txt')
    assert {n: v for n, v in kilted.items() if not n.startswith('ros-')} == {
        n: v for n, v in jazzy.items() if not n.startswith('ros-')
    }
    assert jazzy['ros-rclpy'].startswith('7.') and kilted['ros-rclpy'].startswith('9.')
    assert jazzy['ros-jazzy-rclpy'].startswith('7.')
    assert not any(n.startswith('ros-kilted-') for n in kilted | jazzy)
    for pkg in ('rclpy', 'rmw-fastrtps-cpp', 'std-msgs', 'lifecycle-msgs', 'domain-coordinator'):
        assert f'ros-{pkg}' in kilted and f'ros-jazzy-{pkg}' in jazzy, pkg
        assert jazzy[f'ros-jazzy-{pkg}'] == jazzy[f'ros-{pkg}'], pkg
