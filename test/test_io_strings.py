"""cdr.decode_string (std_msgs/String without rclpy's type support) against rclpy's
serializer and deserializer; broken bytes give a one-line CdrError."""

import pytest
from std_msgs.msg import String

from gauge_ros.io.cdr import CdrError, decode_string
from gauge_ros.io.serde import deserialize, serialize


@pytest.mark.parametrize('text', ['', 'x', 'robot <urdf/> ü ∮ 🤖', '<robot>' + 'a' * 100_003])
def test_decode_string_equals_rclpy(text):
    raw = serialize(String(data=text))
    assert decode_string(raw) == deserialize(raw, 'std_msgs/msg/String').data == text
    assert decode_string(memoryview(raw)) == text


@pytest.mark.parametrize(
    'raw',
    [
        b'\x00\x01\x00',  # shorter than the header
        b'\x00\x01\x00\x00\x10\x00\x00\x00abc\x00',  # length past the end
        b'\x00\x01\x00\x00\x00\x00\x00\x00',  # length 0: not even the NUL
        b'\x00\x01\x00\x00\x03\x00\x00\x00abc',  # no NUL
        b'\x00\x01\x00\x00\x03\x00\x00\x00\xff\xfe\x00',  # not UTF-8
        b'\x02\x01\x00\x00\x02\x00\x00\x00a\x00',  # unknown encapsulation
    ],
)
def test_decode_string_broken(raw):
    with pytest.raises(CdrError) as exc:
        decode_string(raw)
    assert '\n' not in str(exc.value)
