#!/usr/bin/env python3
"""Launcher: same as `gauge-ros launch sim ...` (ros2 launch is not available from wheels).

Run with the venv interpreter: python share/gauge_ros/launch_scripts/sim.py --help
"""

import sys

from gauge_ros.commands.launch import main_script
from gauge_ros.nodes.ros2_launch import generate


def generate_launch_description():
    """`ros2 launch gauge_ros sim.py` finds this file too: the same as launch/sim.launch.py."""
    return generate('sim')


if __name__ == '__main__':
    sys.exit(main_script('sim'))
