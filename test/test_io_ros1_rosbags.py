"""Pins the ``rosbags`` behaviour that :mod:`gauge_ros.io.anyreader` works around on ROS 1 bags.

``rosbags`` 0.11.9's ``ros1_to_cdr`` skips the 4 ``seq`` bytes of a ``std_msgs/Header`` by
itself, then converts the Header's fields; with the ROS 1 definition (``uint32 seq`` first,
as every Noetic bag's connection header has it) it skips ``seq`` twice and misreads the rest,
while ``deserialize_ros1`` reads the same bytes.  When a ``rosbags`` release changes that,
:func:`test_rosbags_ros1_to_cdr_fails_on_the_noetic_header` fails: then check whether
:func:`~gauge_ros.io.anyreader.ros1_conversion_typestore` is still needed (and still right).
"""

import numpy as np
import pytest
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import Imu, JointState

from gauge_ros.io.anyreader import HEADER, ros1_conversion_typestore
from gauge_ros.io.serde import deserialize

NOETIC = get_typestore(Stores.ROS1_NOETIC)
HUMBLE = get_typestore(Stores.ROS2_HUMBLE)


def _noetic_joint_state(seq=7, names=('a', 'b', 'c')):
    t = NOETIC.types
    n = len(names)
    return t['sensor_msgs/msg/JointState'](
        header=t[HEADER](
            seq=seq,
            stamp=t['builtin_interfaces/msg/Time'](sec=1_700_000_000, nanosec=123_456_789),
            frame_id='base',
        ),
        name=list(names),
        position=np.arange(n, dtype=np.float64) + 0.5,
        velocity=-np.arange(n, dtype=np.float64),
        effort=np.zeros(0),
    )


def test_noetic_header_has_seq_and_humble_has_not():
    """The two typestores differ in the Header by ``seq`` only."""
    assert [f for f, _ in NOETIC.fielddefs[HEADER][1]] == ['seq', 'stamp', 'frame_id']
    assert [f for f, _ in HUMBLE.fielddefs[HEADER][1]] == ['stamp', 'frame_id']


def test_rosbags_ros1_to_cdr_fails_on_the_noetic_header():
    """The upstream fault: deserialize_ros1 reads the message, ros1_to_cdr does not."""
    msg = _noetic_joint_state()
    raw = bytes(NOETIC.serialize_ros1(msg, 'sensor_msgs/msg/JointState'))
    back = NOETIC.deserialize_ros1(raw, 'sensor_msgs/msg/JointState')
    assert back.header.seq == 7 and back.name == ['a', 'b', 'c']
    # the misread length depends on the bytes: 'Invalid string length ...' here, 'Invalid
    # sequence length 1279655936 at offset 36.' on the bag of issue 22
    with pytest.raises(SerdeError, match=r'Invalid (string|sequence) length \d+ at offset'):
        NOETIC.ros1_to_cdr(raw, 'sensor_msgs/msg/JointState')


@pytest.mark.parametrize('seq', [0, 1, 2**32 - 1])
def test_conversion_typestore_gives_the_ros2_cdr(seq):
    """Header.seq dropped: the CDR is byte for byte rosbags' Humble serialization of the same
    message, and rclpy reads it."""
    msg = _noetic_joint_state(seq=seq)
    raw = bytes(NOETIC.serialize_ros1(msg, 'sensor_msgs/msg/JointState'))
    store = ros1_conversion_typestore(NOETIC)
    assert [f for f, _ in store.fielddefs[HEADER][1]] == ['stamp', 'frame_id']
    cdr = bytes(store.ros1_to_cdr(raw, 'sensor_msgs/msg/JointState'))
    t = HUMBLE.types
    want = t['sensor_msgs/msg/JointState'](
        header=t[HEADER](stamp=msg.header.stamp, frame_id='base'),
        name=msg.name,
        position=msg.position,
        velocity=msg.velocity,
        effort=msg.effort,
    )
    assert cdr == bytes(HUMBLE.serialize_cdr(want, 'sensor_msgs/msg/JointState'))
    js = deserialize(cdr, 'sensor_msgs/msg/JointState')
    assert isinstance(js, JointState)
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert js.position.tolist() == [0.5, 1.5, 2.5] and js.velocity.tolist() == [0.0, -1.0, -2.0]


def test_conversion_typestore_reads_a_noetic_imu():
    """An Imu (a Header, then fixed-size fields) converts and reads back exactly."""
    t = NOETIC.types
    vec = t['geometry_msgs/msg/Vector3']
    msg = t['sensor_msgs/msg/Imu'](
        header=t[HEADER](
            seq=3, stamp=t['builtin_interfaces/msg/Time'](sec=5, nanosec=6), frame_id='imu_link'
        ),  # fmt: skip
        orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.full(9, -1.0),
        angular_velocity=vec(x=0.1, y=-0.2, z=0.3),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vec(x=0.0, y=0.0, z=9.81),
        linear_acceleration_covariance=np.zeros(9),
    )
    raw = bytes(NOETIC.serialize_ros1(msg, 'sensor_msgs/msg/Imu'))
    cdr = bytes(ros1_conversion_typestore(NOETIC).ros1_to_cdr(raw, 'sensor_msgs/msg/Imu'))
    imu = deserialize(cdr, 'sensor_msgs/msg/Imu')
    assert isinstance(imu, Imu) and imu.header.frame_id == 'imu_link'
    av = imu.angular_velocity
    assert (av.x, av.y, av.z) == (0.1, -0.2, 0.3)
    assert imu.linear_acceleration.z == 9.81


def test_conversion_typestore_keeps_a_header_without_seq():
    """A bag written with ROS 2 field layouts: the typestore is used as it is."""
    assert ros1_conversion_typestore(HUMBLE) is HUMBLE
