"""The gauge nodes beside a robot under ros2 launch.

ros2 launch gauge_ros estimator.launch.py [robot:=R] [namespace:=NS] [use_sim_time:=B] ...

Also record:=B and planner:=B.

The nodes and parameters come from gauge_ros.nodes.launch_table, the table that
`gauge-ros launch estimator` uses too (see `ros2 launch gauge_ros estimator.launch.py --show-args`).
"""

from gauge_ros.nodes.ros2_launch import generate


def generate_launch_description():
    """The LaunchDescription of ``estimator`` (:func:`gauge_ros.nodes.ros2_launch.generate`)."""
    return generate('estimator')
