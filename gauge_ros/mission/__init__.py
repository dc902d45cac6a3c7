"""The demo mission (``gauge-ros demo``) and its pictures.

The mission itself is :mod:`gauge_ros.mission.mission` (it loads rclpy and the nodes; the
demo command imports it when it runs), the pictures :mod:`gauge_ros.mission.figures`; this
package exports only the default targets (:mod:`gauge_ros.mission.targets`).
"""

from gauge_ros.mission.targets import DEFAULT_TARGET, TARGETS

__all__ = ['DEFAULT_TARGET', 'TARGETS']
