"""CDR (de)serialization through rclpy, and message classes from their type names."""

from __future__ import annotations

import functools
import importlib
from typing import Any

from gauge_ros.errors import BagError
from gauge_ros.io.cdr import cdr_size
from gauge_ros.io.msgdefs import split_type


@functools.cache
def message_class(msgtype: str) -> type[Any]:
    """``'sensor_msgs/msg/JointState'`` -> the generated Python class (BagError if missing)."""
    pkg, name = split_type(msgtype)
    try:
        module = importlib.import_module(f'{pkg}.msg')
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise BagError(
            f'message type {msgtype} is not installed (no Python module {pkg}.msg.{name})'
        ) from None


def type_name_of(msg_or_cls: Any) -> str:
    """The ROS type name ``pkg/msg/Type`` of a message instance or class."""
    cls = msg_or_cls if isinstance(msg_or_cls, type) else type(msg_or_cls)
    pkg = cls.__module__.split('.')[0]
    return f'{pkg}/msg/{cls.__name__}'


def deserialize(data: bytes, msgtype: str) -> Any:
    """CDR bytes -> message object (BagError on bytes that do not decode)."""
    from rclpy.serialization import deserialize_message  # noqa: PLC0415 - io imports without ROS

    try:
        return deserialize_message(bytes(data), message_class(msgtype))
    except BagError:
        raise
    except Exception as exc:  # rclpy raises plain exceptions on malformed CDR
        raise BagError(f'cannot deserialize a {msgtype} message: {exc}'.splitlines()[0]) from None


def serialize(msg: Any, exact: bool = True) -> bytes:
    """Message object -> CDR bytes.

    rclpy may return a buffer with trailing bytes past the CDR data (its size estimate); with
    ``exact`` the bytes are cut to the data, as a subscriber would receive them (strict readers
    such as ``rosbags`` reject the longer form).
    """
    from rclpy.serialization import serialize_message  # noqa: PLC0415 - io imports without ROS

    data = serialize_message(msg)
    if exact:
        try:
            n = cdr_size(data, type_name_of(msg))
        except Exception:  # no type description available: keep rclpy's bytes
            return data
        if n < len(data):
            data = data[:n]
    return data
