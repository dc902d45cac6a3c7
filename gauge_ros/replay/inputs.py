"""What a replay takes from the bag besides the joint states: which topic is which, and the
robot model (``--urdf`` or the bag's ``robot_description``).

A bag of several robots (one namespace each, ``/r1/joint_states``, ``/r2/joint_states``) is
replayed one robot at a time: ``namespace`` restricts every pick to the topics under it
(:func:`bag_robots` lists them); without one, such a bag is refused with the list."""

from __future__ import annotations

from typing import TYPE_CHECKING

from gauge_ros.errors import BadInputError, ModelError
from gauge_ros.io.cdr import CdrError, decode_string
from gauge_ros.io.serde import deserialize
from gauge_ros.model import FreeFloatingModel  # pinocchio: imported when a model is built
from gauge_ros.model.robots import resolve_robot

if TYPE_CHECKING:
    from gauge_ros.io import BagReader

    from .options import ReplayOptions

JOINT_STATE = 'sensor_msgs/msg/JointState'
IMU = 'sensor_msgs/msg/Imu'
STRING = 'std_msgs/msg/String'
ODOMETRY = 'nav_msgs/msg/Odometry'


def _ns(namespace: str | None) -> str:
    """``'/r1/'`` for ``r1``, ``/r1`` or ``/r1/``; ``'/'`` for none."""
    inner = (namespace or '').strip('/')
    return f'/{inner}/' if inner else '/'


def topic_namespace(topic: str) -> str:
    """The namespace of a topic name: ``/r1`` for ``/r1/joint_states``, ``/`` for
    ``/joint_states``."""
    return topic.rstrip('/').rsplit('/', 1)[0] or '/'


def bag_robots(reader: BagReader) -> list[str]:
    """The namespaces of the bag's non-empty JointState topics named ``*joint_states`` (one
    per robot: ``['/r1', '/r2']``, ``['/']`` for a one-robot bag), sorted."""
    return sorted(
        {
            topic_namespace(n)
            for n, t in reader.topics.items()
            if t.type == JOINT_STATE and t.message_count > 0 and n.endswith('joint_states')
        }
    )


def pick_topic(
    reader: BagReader,
    explicit: str | None,
    msgtype: str,
    prefer: str,
    what: str,
    required: bool = True,
    namespace: str | None = None,
) -> str:
    """The topic of type ``msgtype``: ``explicit`` (with or without the leading '/'; a
    relative name under ``namespace`` first), else the non-empty one under ``namespace`` (None
    or '': anywhere) whose name ends with ``prefer`` (then alphabetical); '' when there is
    none and it is not ``required``.  Without a namespace, joint states of several robots
    (:func:`bag_robots`) are refused with a one-line error that names them."""
    ns = _ns(namespace)
    if explicit:
        names = [explicit, '/' + explicit.lstrip('/')]
        if ns != '/' and not explicit.startswith('/'):
            names.insert(0, ns + explicit)
        for c in names:
            if c in reader.topics:
                t = reader.topics[c]
                if t.type != msgtype:
                    raise BadInputError(f'topic {c} is {t.type}, not {msgtype}')
                return c
        raise BadInputError(
            f'no topic {explicit} in the bag (topics: {", ".join(sorted(reader.topics))})'
        )
    found = [
        n
        for n, t in reader.topics.items()
        if t.type == msgtype and t.message_count > 0 and n.startswith(ns)
    ]
    if not found:
        if required:
            have = ', '.join(f'{n} [{t.type}]' for n, t in sorted(reader.topics.items())) or 'none'
            where = '' if ns == '/' else f' under {ns.rstrip("/")}'
            raise BadInputError(f'no {what} ({msgtype}) topic{where} in the bag (topics: {have})')
        return ''
    if ns == '/' and msgtype == JOINT_STATE:
        robots = bag_robots(reader)
        if len(robots) > 1:
            raise BadInputError(
                f'the bag holds {len(robots)} robots ({", ".join(robots)}): pick one with '
                f'--namespace NS (or --joint-states-topic)'
            )
    found.sort(key=lambda n: (not n.rstrip('/').endswith(prefer), n))
    return found[0]


def load_model(
    reader: BagReader,
    urdf: str | None = None,
    reference_frame: str | None = None,
    namespace: str | None = None,
) -> tuple[FreeFloatingModel, str]:
    """The robot model and where it came from: ``urdf`` (file or robot name) or the bag's
    robot_description (under ``namespace`` when one is given; the last one recorded wins, as
    it would live)."""
    if urdf:
        path = resolve_robot(urdf)
        return FreeFloatingModel.from_urdf_file(path, reference_frame), f'{path}'
    topic = ''
    ns = _ns(namespace)
    for n, t in sorted(reader.topics.items()):
        if (
            t.type == STRING
            and n.rstrip('/').endswith('robot_description')
            and t.message_count
            and n.startswith(ns)
        ):
            topic = n
            break
    if not topic:
        where = '' if ns == '/' else f' under {ns.rstrip("/")}'
        raise BadInputError(
            f'the bag has no robot_description{where}; pass the model with --urdf FILE'
        )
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


def joint_states_and_model(reader: BagReader, opts: ReplayOptions) -> tuple[str, FreeFloatingModel]:
    """The joint-state topic and the model a replay with ``opts`` uses (``--joint-states-topic``,
    ``--urdf``, ``--reference-frame``, ``--namespace``): what the whole-bag and the chunked
    replay both start from.

    Raises:
        BadInputError: no such topic, or several robots and no namespace.
        ModelError: the model cannot be built.
    """
    topic = pick_topic(
        reader,
        opts.joint_states_topic,
        JOINT_STATE,
        'joint_states',
        'joint-state',
        namespace=opts.namespace,
    )
    model, _source = load_model(reader, opts.urdf, opts.reference_frame, opts.namespace)
    return topic, model
