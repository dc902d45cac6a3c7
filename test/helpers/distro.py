"""The ROS 2 distribution of the venv the tests run in, told independently of gauge_ros.rosdistro.

``make`` exports ``ROS_DISTRO`` (kilted for ``.venv``, jazzy for ``.venv-jazzy``); without make
(pytest run by hand) the venv's installed distributions tell: the jazzy venv holds the
``ros-jazzy-rclpy`` metapackage, the kilted one the plain ``ros-rclpy`` wheel only.
"""

import importlib.metadata
import os


def _installed(dist: str) -> bool:
    try:
        importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


def venv_distro() -> str:
    """``kilted`` or ``jazzy``: what make built this venv for, else what its wheels are."""
    return os.environ.get('ROS_DISTRO') or wheels_distro()


def wheels_distro() -> str:
    """``kilted`` or ``jazzy`` from the installed ``ros-*`` distributions alone."""
    return 'jazzy' if _installed('ros-jazzy-rclpy') else 'kilted'
