#!/usr/bin/env python3
"""Launcher: same as `gauge-ros launch sim ...` (ros2 launch is not available from wheels).

Run with the venv interpreter: python share/gauge_ros/launch_scripts/sim.py --help
"""

import sys

from gauge_ros.commands.launch import main_script

if __name__ == '__main__':
    sys.exit(main_script('sim'))
