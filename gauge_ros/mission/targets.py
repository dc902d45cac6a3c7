"""The demo mission's default reorientation per bundled robot (data only: ``gauge-ros demo``
reads it to build its help without loading ROS)."""

from __future__ import annotations

#: default reorientation per bundled robot: (roll, pitch, yaw) in degrees, duration in s
TARGETS = {
    'falling_cat': ((90.0, 0.0, 0.0), 6.0),
    'satellite_arm': ((0.0, 0.0, 20.0), 8.0),
    'drone_arm': ((15.0, 0.0, 0.0), 8.0),
    'planar_three_link': ((0.0, 0.0, 30.0), 6.0),
}
#: the reorientation of any other robot
DEFAULT_TARGET = ((0.0, 0.0, 20.0), 6.0)

__all__ = ['DEFAULT_TARGET', 'TARGETS']
