"""gauge_ros: gauge theory of shape dynamics for free-floating robots.

Layers, data flowing one way:

* :mod:`gauge_ros.gauge`    - the paper's mathematics (numpy only).
* :mod:`gauge_ros.model`    - URDF -> free-floating Pinocchio model -> shape, connection A(q).
* :mod:`gauge_ros.planning` - torque-free attitude planning over the model and the core.
* :mod:`gauge_ros.io`       - rosbag2/MCAP reading and writing.
* :mod:`gauge_ros.sim`      - MuJoCo free-floating simulator.
* :mod:`gauge_ros.nodes`    - thin rclpy nodes over the above.
"""

__version__ = '0.1.0'
