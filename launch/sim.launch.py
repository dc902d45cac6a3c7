"""The simulator and the gauge nodes under ros2 launch.

ros2 launch gauge_ros sim.launch.py [robot:=R] [namespace:=NS] [use_sim_time:=B] [record:=B]

The nodes and parameters come from gauge_ros.nodes.launch_table, the table that
`gauge-ros launch sim` uses too (see `ros2 launch gauge_ros sim.launch.py --show-args`).
"""

from gauge_ros.nodes.ros2_launch import generate


def generate_launch_description():
    """The LaunchDescription of ``sim`` (:func:`gauge_ros.nodes.ros2_launch.generate`)."""
    return generate('sim')
