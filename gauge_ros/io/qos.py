"""QoS profiles: rosbag2's format, and the profiles the live nodes use.

The live nodes' profiles (:func:`sensor_qos`, :func:`latched_qos`) and
:func:`create_quiet_publisher` import rclpy when called, never at import time: this module
(like all of :mod:`gauge_ros.io`) imports without ROS.

A profile in rosbag2's format is a dict ``{history, depth, reliability, durability,
deadline{sec,nsec}, lifespan{sec,nsec}, liveliness, liveliness_lease_duration{sec,nsec},
avoid_ros_namespace_conventions}``.  metadata.yaml version 9 stores a list of them with the
policies as lower-case names (``reliable``, ``transient_local``...), the MCAP channel metadata
key ``offered_qos_profiles`` the same list dumped as a YAML string; version <= 8 used the rmw
enum integers.  Both are read here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeAlias

import yaml

from gauge_ros.errors import BagError

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.publisher import Publisher
    from rclpy.qos import QoSProfile
    from rclpy.subscription import Subscription

Profile: TypeAlias = dict[str, Any]
"""A QoS profile in rosbag2's format (module docstring)."""

INFINITE = {'sec': 9223372036, 'nsec': 854775807}  # RMW_DURATION_INFINITE as rosbag2 writes it
_FASTDDS_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF), (9223372036, 854775807)}

# rmw enum values (rmw/types.h) <-> the names rmw_qos_*_policy_to_str gives
HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
RELIABILITY = {
    0: 'system_default',
    1: 'reliable',
    2: 'best_effort',
    3: 'unknown',
    4: 'best_available',
}
DURABILITY = {
    0: 'system_default',
    1: 'transient_local',
    2: 'volatile',
    3: 'unknown',
    4: 'best_available',
}
LIVELINESS = {
    0: 'system_default',
    1: 'automatic',
    2: 'manual_by_node',
    3: 'manual_by_topic',
    4: 'unknown',
    5: 'best_available',
}
_POLICIES = {
    'history': HISTORY,
    'reliability': RELIABILITY,
    'durability': DURABILITY,
    'liveliness': LIVELINESS,
}


def default_profile(
    reliability: str = 'reliable',
    durability: str = 'volatile',
    depth: int = 0,
    history: str = 'unknown',
) -> Profile:
    """A profile as rosbag2 records a publisher discovered through DDS (history not sent)."""
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': dict(INFINITE),
        'lifespan': dict(INFINITE),
        'liveliness': 'automatic',
        'liveliness_lease_duration': dict(INFINITE),
        'avoid_ros_namespace_conventions': False,
    }


def _policy_name(kind: str, value: Any) -> str:
    table = _POLICIES[kind]
    if isinstance(value, bool):
        raise BagError(f'bad QoS {kind} {value!r}')
    if isinstance(value, int):
        return table.get(value, 'unknown')
    name = str(getattr(value, 'name', value)).lower()
    return name if name in table.values() else 'unknown'


def _time(value: Any) -> dict[str, int]:
    if isinstance(value, dict):
        sec, nsec = int(value.get('sec', 0)), int(value.get('nsec', 0))
    elif hasattr(value, 'nanoseconds'):  # rclpy Duration
        ns = int(value.nanoseconds)
        sec, nsec = divmod(ns, 1_000_000_000)
    else:
        raise BagError(f'bad QoS duration {value!r}')
    if (sec, nsec) in _FASTDDS_INFINITE or sec >= INFINITE['sec']:
        return dict(INFINITE)
    return {'sec': sec, 'nsec': nsec}


def normalize(profile: Profile) -> Profile:
    """Any version's dict -> the version-9 dict (names, normalized infinities)."""
    try:
        out = {
            'history': _policy_name('history', profile.get('history', 'unknown')),
            'depth': int(profile.get('depth', 0)),
            'reliability': _policy_name('reliability', profile.get('reliability', 'unknown')),
            'durability': _policy_name('durability', profile.get('durability', 'unknown')),
            'deadline': _time(profile.get('deadline', INFINITE)),
            'lifespan': _time(profile.get('lifespan', INFINITE)),
            'liveliness': _policy_name('liveliness', profile.get('liveliness', 'unknown')),
            'liveliness_lease_duration': _time(profile.get('liveliness_lease_duration', INFINITE)),
            'avoid_ros_namespace_conventions': bool(
                profile.get('avoid_ros_namespace_conventions', False)
            ),
        }
    except (AttributeError, TypeError, ValueError) as exc:
        raise BagError(f'bad QoS profile {profile!r}: {exc}') from None
    return out


def from_rclpy(qos: QoSProfile) -> Profile:
    """An rclpy ``QoSProfile`` (e.g. ``TopicEndpointInfo.qos_profile``) -> profile dict."""
    return normalize(
        {
            'history': int(qos.history),
            'depth': int(qos.depth),
            'reliability': int(qos.reliability),
            'durability': int(qos.durability),
            'deadline': qos.deadline,
            'lifespan': qos.lifespan,
            'liveliness': int(qos.liveliness),
            'liveliness_lease_duration': qos.liveliness_lease_duration,
            'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
        }
    )


def recorder_request(offers: list[Profile], depth: int) -> QoSProfile:
    """The QoS a recording subscription asks for, given the publishers' ``offers``: the
    adapted request (:func:`adapt_request`: reliable only if every offer is, transient_local
    likewise), keep_last ``depth``, and only history, depth, reliability and durability set
    (the logger and the Foxglove server)."""
    from rclpy.qos import HistoryPolicy  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS
    from rclpy.qos import QoSProfile as RclpyQoS  # noqa: PLC0415 - rclpy: as above

    request = to_rclpy(adapt_request(offers), depth=depth)
    return RclpyQoS(
        history=HistoryPolicy.KEEP_LAST,
        depth=request.depth,
        reliability=request.reliability,
        durability=request.durability,
    )


def to_rclpy(profile: Profile, depth: int | None = None) -> QoSProfile:
    """Profile dict -> rclpy ``QoSProfile`` for a publisher replaying the recorded offer.

    As ``ros2 bag play`` does, history is keep_last (depth ``depth`` or the recorded one, at
    least 1); reliability/durability/liveliness/deadline/lifespan as offered.
    """
    from rclpy.duration import Duration  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS
    from rclpy.qos import (  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    p = normalize(profile)

    def dur(t: dict[str, int]) -> Duration:
        return Duration() if t == INFINITE else Duration(seconds=t['sec'], nanoseconds=t['nsec'])

    def pol(enum: Any, name: str, fallback: Any) -> Any:
        try:
            return enum[name.upper()]
        except KeyError:
            return fallback

    reliability = pol(ReliabilityPolicy, p['reliability'], ReliabilityPolicy.RELIABLE)
    if reliability in (ReliabilityPolicy.UNKNOWN, ReliabilityPolicy.SYSTEM_DEFAULT):
        reliability = ReliabilityPolicy.RELIABLE
    durability = pol(DurabilityPolicy, p['durability'], DurabilityPolicy.VOLATILE)
    if durability in (DurabilityPolicy.UNKNOWN, DurabilityPolicy.SYSTEM_DEFAULT):
        durability = DurabilityPolicy.VOLATILE
    liveliness = pol(LivelinessPolicy, p['liveliness'], LivelinessPolicy.AUTOMATIC)
    if liveliness in (LivelinessPolicy.UNKNOWN,):
        liveliness = LivelinessPolicy.AUTOMATIC
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(1, int(depth if depth is not None else p['depth'] or 10)),
        reliability=reliability,
        durability=durability,
        liveliness=liveliness,
    )
    if p['deadline'] != INFINITE:
        qos.deadline = dur(p['deadline'])
    if p['lifespan'] != INFINITE:
        qos.lifespan = dur(p['lifespan'])
    if p['liveliness_lease_duration'] != INFINITE:
        qos.liveliness_lease_duration = dur(p['liveliness_lease_duration'])
    return qos


def dump_yaml(profiles: list[Profile]) -> str:
    """Profiles -> the YAML string of the MCAP channel metadata ``offered_qos_profiles``."""
    if not profiles:
        return ''
    return yaml.safe_dump(
        [normalize(p) for p in profiles], sort_keys=False, default_flow_style=False
    ).strip()


def parse(value: Any) -> list[Profile]:
    """A YAML string (any version), a list of dicts, or None -> list of version-9 dicts."""
    if value is None or value == '':
        return []
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise BagError(
                f'offered_qos_profiles is not YAML: {str(exc).splitlines()[0]}'
            ) from None
        if value is None:
            return []
    if isinstance(value, dict):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise BagError(f'offered_qos_profiles is not a list of profiles: {value!r}'[:200])
    return [normalize(v) for v in value]


def adapt_request(profiles: list[Profile]) -> Profile:
    """rosbag2's ``adapt_request_to_offers``: reliable only if every publisher offers it,
    transient_local only if every publisher offers it."""
    if not profiles:
        return default_profile()
    rel = 'reliable' if all(p['reliability'] == 'reliable' for p in profiles) else 'best_effort'
    dur = (
        'transient_local'
        if all(p['durability'] == 'transient_local' for p in profiles)
        else 'volatile'
    )
    return default_profile(reliability=rel, durability=dur)


# --------------------------------------------------------------------------------------------
# the live nodes' profiles
# --------------------------------------------------------------------------------------------
#: QoS depth of high-rate subscriptions (joint_states, shape_state, imu): large enough that a
#: burst (faster than real time simulation, a GC pause) is queued rather than dropped.
SENSOR_DEPTH = 1000


def latched_qos(depth: int = 1) -> QoSProfile:
    """Reliable + transient_local, as robot_state_publisher offers ``robot_description``."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS

    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def sensor_qos(depth: int = SENSOR_DEPTH) -> QoSProfile:
    """Reliable, volatile, deep queue: every joint sample counts for the attitude integral."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def create_quiet_publisher(
    node: Node, msg_type: Any, topic: str, qos: QoSProfile | int
) -> Publisher:
    """A publisher without rclpy's default QoS-event handlers.

    rclpy adds two event handlers (incompatible QoS, incompatible type) to every publisher and
    subscription, and the executor rebuilds them into every wait set: with a dozen publishers
    that is most of the per-message executor cost at 1 kHz.  The subscriber side still warns
    about incompatible QoS, so our publishers go without.
    """
    from rclpy.event_handler import PublisherEventCallbacks  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS

    return node.create_publisher(
        msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(use_default_callbacks=False)
    )


def tf_qos() -> QoSProfile:
    """``/tf`` as tf2_ros's TransformBroadcaster offers it: reliable, volatile, depth 100."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS

    return QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
    )


def tf_static_qos() -> QoSProfile:
    """``/tf_static`` as tf2_ros's StaticTransformBroadcaster: reliable, transient_local, 1."""
    return latched_qos(1)


class SensorSubscription:
    """A high-rate input (``joint_states``, ``imu``) that hears reliable and best-effort
    publishers (REP 2003: drivers often publish SensorDataQoS) and loses nothing from a
    reliable one.

    A best-effort subscription matches both kinds of publisher, but then every pair is best
    effort: nothing is retransmitted, and a DDS reader drops the samples of a writer it has not
    matched yet.  Matching is discovered by each side separately, so a publisher that sees the
    subscription (``get_subscription_count() > 0``) and publishes at once can lose its first
    samples, or a whole short burst (the intermittent cross-process test: 0 of 200 arrived).
    A reliable pair has no such window: the writer keeps its samples and resends them when the
    reader's acknowledgement comes.

    So the subscription is reliable, as rosbag2's ``adapt_request_to_offers`` would choose,
    unless a publisher on the topic offers best effort: then (at start, or when one appears,
    through the ``incompatible_qos`` event) it is made again best-effort, logged once.  It never
    goes back to reliable.  Only that one event handler is attached (no default ones: they are
    part of the executor's per-message cost at 1 kHz).
    """

    def __init__(
        self,
        node: Node,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], None],
        depth: int = SENSOR_DEPTH,
    ) -> None:
        self.node = node
        self.msg_type = msg_type
        self.topic = topic
        self.callback = callback
        self.depth = depth
        self.best_effort = any(_offers_best_effort(i.qos_profile) for i in self._offers())
        self.sub = self._create()
        self._switch_timer: Any = None
        if self.best_effort:
            self._announce()

    def _offers(self) -> list[Any]:
        node = self.node
        return node.get_publishers_info_by_topic(node.resolve_topic_name(self.topic))

    def _create(self) -> Subscription:
        from rclpy.event_handler import SubscriptionEventCallbacks  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS
        from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS

        reliability = (
            ReliabilityPolicy.BEST_EFFORT if self.best_effort else ReliabilityPolicy.RELIABLE
        )
        events = SubscriptionEventCallbacks(
            incompatible_qos=self._on_incompatible, use_default_callbacks=False
        )
        return self.node.create_subscription(
            self.msg_type,
            self.topic,
            self.callback,
            QoSProfile(depth=self.depth, reliability=reliability),
            event_callbacks=events,
        )

    @property
    def reliability(self) -> str:
        """'reliable' or 'best_effort': what the subscription requests now."""
        return 'best_effort' if self.best_effort else 'reliable'

    def get_publisher_count(self) -> int:
        """Publishers matched by the subscription now."""
        return self.sub.get_publisher_count()

    def _on_incompatible(self, info: Any) -> None:
        from rclpy.qos import QoSPolicyKind  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS

        if self.best_effort or info.last_policy_kind != QoSPolicyKind.RELIABILITY:
            self.node.get_logger().warning(
                f"a publisher on '{self.topic}' offers incompatible QoS "
                f'({info.last_policy_kind.name.lower()}): no messages from it'
            )
            return
        # not inside the subscription's own event callback: a one-shot timer switches it
        if self._switch_timer is None:
            self._switch_timer = self.node.create_timer(0.0, self._switch_to_best_effort)

    def _switch_to_best_effort(self) -> None:
        timer, self._switch_timer = self._switch_timer, None
        if timer is not None:
            timer.cancel()
            self.node.destroy_timer(timer)
        if self.best_effort:
            return
        self.best_effort = True
        self.node.destroy_subscription(self.sub)
        self.sub = self._create()
        self._announce()

    def _announce(self) -> None:
        self.node.get_logger().info(
            f"a best-effort publisher on '{self.topic}' (REP 2003 SensorDataQoS): subscribed "
            'best effort (reliable publishers are still heard, without retransmission)'
        )

    def destroy(self) -> None:
        """Destroy the subscription."""
        self.node.destroy_subscription(self.sub)


def _offers_best_effort(qos: QoSProfile) -> bool:
    from rclpy.qos import ReliabilityPolicy  # noqa: PLC0415 - rclpy: gauge_ros.io imports without ROS

    return qos.reliability == ReliabilityPolicy.BEST_EFFORT
