"""Where gauge_ros's installed data lives: ``config/`` (parameter YAML, bundled URDFs, the
Foxglove layout), found the same way by the model (bundled robots) and the launchers.

Order: the source tree (editable install, a checkout); an ament install
(``<prefix>/lib/python3.X/site-packages/gauge_ros/`` -> ``<prefix>/share/gauge_ros``); the
ament index (a colcon workspace that is sourced); ``<sys.prefix>/share/gauge_ros`` (a wheel).
Pure: no ROS or Pinocchio import.
"""

from __future__ import annotations

import sys
from pathlib import Path

_HERE = Path(__file__).resolve()


def _ament_index_share() -> Path | None:
    try:
        from ament_index_python.packages import (  # noqa: PLC0415 - optional: a ROS install
            get_package_share_directory,
        )

        return Path(get_package_share_directory('gauge_ros'))
    except Exception:  # not installed, or gauge_ros not in the index: try the next place
        return None


def config_dir() -> Path:
    """The first existing ``config/`` of the places above (the last one if none exists)."""
    source = _HERE.parents[1] / 'config'
    if source.is_dir():
        return source
    if len(_HERE.parents) > 4:
        ament = _HERE.parents[4] / 'share' / 'gauge_ros' / 'config'
        if ament.is_dir():
            return ament
    share = _ament_index_share()
    if share is not None and (share / 'config').is_dir():
        return share / 'config'
    return Path(sys.prefix) / 'share' / 'gauge_ros' / 'config'
