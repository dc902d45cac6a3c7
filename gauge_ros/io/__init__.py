"""gauge_ros.io: rosbag2 bags in MCAP (rclpy serialization only; no rosbag2 needed).

* :mod:`~gauge_ros.io.msgdefs`  -- ``ros2msg`` schema text with dependencies, RIHS01 hashes
* :mod:`~gauge_ros.io.qos`      -- QoS profiles in rosbag2's YAML format
* :mod:`~gauge_ros.io.metadata` -- ``metadata.yaml`` version 9
* :mod:`~gauge_ros.io.writer`   -- :class:`BagWriter` (chunked, periodic flush, split)
* :mod:`~gauge_ros.io.mcapwrite`-- lean MCAP record writer (the recorder's hot path)
* :mod:`~gauge_ros.io.mcapfile` -- robust record-level MCAP reading (recovers torn files)
* :mod:`~gauge_ros.io.reader`   -- :class:`BagReader` (directory or .mcap, time ordered)
* :mod:`~gauge_ros.io.anyreader`-- :func:`open_bag`; .db3, compressed, ROS 1 .bag via rosbags
* :mod:`~gauge_ros.io.ros1scan` -- ROS 1 bags without their index (cut short), from the front
* :mod:`~gauge_ros.io.serde`    -- rclpy (de)serialization, message classes by name
* :mod:`~gauge_ros.io.cdr`      -- batch numpy decoding of JointState / Imu CDR
"""

from gauge_ros.io.anyreader import RosbagsReader, open_bag
from gauge_ros.io.reader import BagReader, Record
from gauge_ros.io.writer import BagWriter

__all__ = ['BagReader', 'BagWriter', 'Record', 'RosbagsReader', 'open_bag']
