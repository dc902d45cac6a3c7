"""What a replay takes from the bag besides the joint states: which topic is which, and the
robot model (``--urdf`` or the bag's ``robot_description``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from gauge_ros.errors import BadInputError, ModelError
from gauge_ros.io.cdr import CdrError, decode_string
from gauge_ros.io.serde import deserialize
from gauge_ros.model import FreeFloatingModel  # pinocchio: imported when a model is built
from gauge_ros.model.robots import resolve_robot

if TYPE_CHECKING:
    from gauge_ros.io import BagReader

JOINT_STATE = 'sensor_msgs/msg/JointState'
IMU = 'sensor_msgs/msg/Imu'
STRING = 'std_msgs/msg/String'
ODOMETRY = 'nav_msgs/msg/Odometry'


def pick_topic(
    reader: BagReader,
    explicit: str | None,
    msgtype: str,
    prefer: str,
    what: str,
    required: bool = True,
) -> str:
    """The topic of type ``msgtype``: ``explicit`` (with or without the leading '/'), else the
    non-empty one whose name ends with ``prefer`` (then alphabetical); '' when there is none
    and it is not ``required``."""
    if explicit:
        for c in (explicit, '/' + explicit.lstrip('/')):
            if c in reader.topics:
                t = reader.topics[c]
                if t.type != msgtype:
                    raise BadInputError(f'topic {c} is {t.type}, not {msgtype}')
                return c
        raise BadInputError(
            f'no topic {explicit} in the bag (topics: {", ".join(sorted(reader.topics))})'
        )
    found = [n for n, t in reader.topics.items() if t.type == msgtype and t.message_count > 0]
    if not found:
        if required:
            have = ', '.join(f'{n} [{t.type}]' for n, t in sorted(reader.topics.items())) or 'none'
            raise BadInputError(f'no {what} ({msgtype}) topic in the bag (topics: {have})')
        return ''
    found.sort(key=lambda n: (not n.rstrip('/').endswith(prefer), n))
    return found[0]


def load_model(
    reader: BagReader, urdf: str | None = None, reference_frame: str | None = None
) -> tuple[FreeFloatingModel, str]:
    """The robot model and where it came from: ``urdf`` (file or robot name) or the bag's
    robot_description (the last one recorded wins, as it would live)."""
    if urdf:
        path = resolve_robot(urdf)
        return FreeFloatingModel.from_urdf_file(path, reference_frame), f'{path}'
    topic = ''
    for n, t in reader.topics.items():
        if t.type == STRING and n.rstrip('/').endswith('robot_description') and t.message_count:
            topic = n
            break
    if not topic:
        raise BadInputError('the bag has no robot_description; pass the model with --urdf FILE')
    xml: str | None = None
    for rec in reader.messages(topic):
        try:  # std_msgs/String without rclpy (its import and type support: ~0.1 s at start-up)
            xml = decode_string(rec.data)
        except CdrError:
            xml = deserialize(rec.data, rec.msgtype).data
    if xml is None:  # counted in the summary, but none of its messages could be read
        raise ModelError(
            f'robot_description in the bag is not readable ({topic}); pass --urdf FILE'
        )
    try:
        model = FreeFloatingModel.from_urdf_string(xml)
    except ModelError as exc:
        raise ModelError(
            f'robot_description in the bag is not usable ({exc}); pass --urdf FILE'
        ) from None
    if reference_frame:
        model = model.with_reference_frame(reference_frame)  # ModelError names the links
    return model, f'{topic} in the bag'
