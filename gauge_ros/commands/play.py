"""``gauge-ros play``: publish a bag's messages with their original timing and QoS.

Like ``ros2 bag play``: one publisher per recorded topic, offering the recorded QoS (a latched
``robot_description`` stays transient_local, so late subscribers still get it), messages
published as the recorded CDR bytes (no Python objects), spaced by their log times divided by
``--rate``.  ``--clock`` also publishes ``/clock`` (bag time) so nodes with
``use_sim_time`` follow the bag.  ``/rosout`` and ``/parameter_events`` are not replayed unless
named in ``--topics``.

Examples::

    gauge-ros play bags/run1
    gauge-ros play bags/run1 --rate 2 --topics joint_states robot_description --clock
"""

from __future__ import annotations

import signal
import sys
import time

from gauge_ros.errors import BadInputError, BagError, GaugeRosError

NAME = 'play'
HELP = 'publish a recorded bag with its original timing and QoS (like ros2 bag play)'
SYSTEM_TOPICS = ('/rosout', '/parameter_events')


def add_arguments(p):
    """The subcommand's arguments on ``p``."""
    p.add_argument('bag', metavar='BAG', help='bag directory or .mcap file')
    p.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default 1.0)')
    p.add_argument('--topics', nargs='+', default=[], metavar='TOPIC', help='only these topics')
    p.add_argument('--loop', action='store_true', help='play again from the start when done')
    p.add_argument(
        '--clock',
        nargs='?',
        type=float,
        const=40.0,
        default=0.0,
        metavar='HZ',
        help='publish /clock with the bag time (default 40 Hz when given)',
    )
    p.add_argument(
        '--delay',
        type=float,
        default=0.5,
        metavar='SECONDS',
        help='wait this long after creating publishers, for subscribers to connect (default 0.5)',
    )
    p.add_argument(
        '--wait-for-subscribers',
        nargs='?',
        type=int,
        const=1,
        default=0,
        metavar='N',
        help='before playing, wait (up to 60 s) until every volatile topic played has '
        'N subscribers (default 1; e.g. 2: a node and a recorder), so nothing is published '
        'into the void',
    )
    p.add_argument(
        '--queue-depth', type=int, default=1000, help='publisher queue depth (default 1000)'
    )


def _topic_filter(reader, wanted):
    if not wanted:
        return [t for t in reader.topics if t not in SYSTEM_TOPICS]
    out = []
    for w in wanted:
        name = w if w.startswith('/') else '/' + w
        if name in reader.topics:
            out.append(name)
        elif w in reader.topics:
            out.append(w)
    return out


class Player:
    """Publishes a :class:`~gauge_ros.io.BagReader`'s messages on ``node`` (see module doc)."""

    def __init__(self, node, reader, topics, rate=1.0, clock_hz=0.0, queue_depth=1000, log=print):
        from gauge_ros.io import qos as qosmod  # noqa: PLC0415 - CLI start-up time
        from gauge_ros.io.serde import message_class  # noqa: PLC0415 - CLI start-up time

        self.node, self.reader, self.rate = node, reader, float(rate)
        self.log = log
        self.publishers = {}
        for name in topics:
            info = reader.topics[name]
            try:
                cls = message_class(info.type)
            except GaugeRosError as exc:
                log(f'gauge-ros play: skipping {name}: {exc}')
                continue
            offers = info.offered_qos_profiles
            profile = offers[0] if offers else qosmod.default_profile()
            if offers and any(
                o['durability'] != profile['durability']
                or o['reliability'] != profile['reliability']
                for o in offers
            ):
                profile = (
                    qosmod.default_profile()
                )  # mixed offers: rosbag2 falls back to the default
            self.publishers[name] = node.create_publisher(
                cls, name, qosmod.to_rclpy(profile, depth=queue_depth)
            )
        self.clock_pub = None
        self.clock_period = 0.0
        if clock_hz and clock_hz > 0:
            from rclpy.qos import QoSProfile  # noqa: PLC0415 - rclpy: CLI start-up time
            from rosgraph_msgs.msg import Clock  # noqa: PLC0415 - rclpy: CLI start-up time

            self.clock_pub = node.create_publisher(Clock, '/clock', QoSProfile(depth=10))
            self.clock_period = 1.0 / clock_hz
        self.published = 0

    def wait_for_subscribers(
        self, timeout: float, should_stop=lambda: False, count: int = 1
    ) -> bool:
        """Wait until every volatile publisher has ``count`` subscribers (latched ones need
        none)."""
        from rclpy.qos import DurabilityPolicy  # noqa: PLC0415 - rclpy: CLI start-up time

        volatile = [
            p
            for p in self.publishers.values()
            if p.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL
        ]
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not should_stop():
            if all(p.get_subscription_count() >= count for p in volatile):
                return True
            time.sleep(0.02)
        self.log(
            f'gauge-ros play: warning: not every topic has {count} subscriber(s); playing anyway'
        )
        return False

    def _clock(self, bag_ns):
        from rosgraph_msgs.msg import Clock  # noqa: PLC0415 - rclpy: CLI start-up time

        from gauge_ros.nodes.convert import ns_to_stamp  # noqa: PLC0415 - CLI start-up time

        msg = Clock()
        ns_to_stamp(bag_ns, msg.clock)
        self.clock_pub.publish(msg)

    def play_once(self, should_stop=lambda: False) -> int:
        """Publish every selected message once, in time order.  Returns the number published."""
        reader, rate = self.reader, self.rate
        t_bag0 = None
        t_wall0 = time.monotonic()
        next_clock = 0.0
        n = 0
        pubs = self.publishers
        for batch in reader.batches(list(pubs)):
            for rec in batch:
                if t_bag0 is None:
                    t_bag0 = rec.log_time
                    if self.clock_pub is not None:
                        self._clock(t_bag0)
                target = t_wall0 + (rec.log_time - t_bag0) / 1e9 / rate
                while True:
                    now = time.monotonic()
                    if self.clock_pub is not None and now >= next_clock:
                        self._clock(t_bag0 + int((now - t_wall0) * rate * 1e9))
                        next_clock = now + self.clock_period
                    wait = target - now
                    if wait <= 0:
                        break
                    if should_stop():
                        return n
                    time.sleep(min(wait, 0.05, self.clock_period or 0.05))
                pubs[rec.topic].publish(rec.data)
                n += 1
            if should_stop():
                break
        self.published += n
        return n


def _say_stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def run(args) -> int:
    """Run the subcommand; returns the exit code."""
    import rclpy  # noqa: PLC0415 - rclpy: CLI start-up time
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415 - rclpy: CLI start-up time

    from gauge_ros.io import open_bag  # noqa: PLC0415 - CLI start-up time
    from gauge_ros.rosenv import ensure_local_discovery  # noqa: PLC0415 - CLI start-up time

    if not args.rate > 0:
        raise BadInputError('--rate must be > 0')
    say = _say_stderr
    reader = open_bag(args.bag)
    for w in reader.warnings:
        say(f'gauge-ros play: warning: {w}')
    topics = _topic_filter(reader, args.topics)
    if not topics:
        have = ', '.join(sorted(reader.topics)) or 'none'
        raise BagError(f'{args.bag}: nothing to play (topics in the bag: {have})')
    ensure_local_discovery(announce=say)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = {'flag': False}

    def _stop(signum, frame):
        stop['flag'] = True

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        node = rclpy.create_node('player')
        player = Player(
            node,
            reader,
            topics,
            rate=args.rate,
            clock_hz=args.clock,
            queue_depth=args.queue_depth,
            log=say,
        )
        say(
            f'gauge-ros play: {args.bag}: {len(player.publishers)} topics, '
            f'{reader.duration_ns / 1e9:.3f} s at rate {args.rate:g}'
        )
        if args.wait_for_subscribers > 0:
            player.wait_for_subscribers(60.0, lambda: stop['flag'], args.wait_for_subscribers)
        t_end = time.monotonic() + max(0.0, args.delay)
        while time.monotonic() < t_end and not stop['flag']:
            time.sleep(0.01)
        while not stop['flag']:
            player.play_once(lambda: stop['flag'])
            if not args.loop:
                break
        # give reliable subscribers a moment to receive the tail before the publishers go
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end and not stop['flag']:
            time.sleep(0.01)
        say(f'gauge-ros play: published {player.published} messages')
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if node is not None:
            try:
                node.destroy_node()
            except Exception:
                pass
        reader.close()
        if rclpy.ok():
            rclpy.try_shutdown()
    return 0
