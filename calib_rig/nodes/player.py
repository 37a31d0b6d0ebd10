"""Play a bag back onto the graph as if the cell were running: what ``ros2 bag play`` does, kept small.

    calib_rig_player BAG [--rate R | --fast] [--topics T ...] [--start-offset S] [--duration S] [--loop] [--no-clock]
                     [--delay S] [--linger S] [--wait-for-subscribers N]
                     [--ros-args -r __ns:=/cell_07 -p rate:=2.0 ...]

- Every message goes out as recorded: its serialized bytes (no deserialization),
  at its recorded time (the recorder's receive time) scaled by ``rate``, or
  back to back with ``fast``; the publisher of each topic offers the QoS the
  bag recorded for it (metadata.yaml ``offered_qos_profiles``: best effort for
  the sensor streams, reliable and transient-local for the latched result),
  a reliable topic transient-local always (playback_profile).
- ``/clock`` (rosgraph_msgs/Clock) follows the bag's time every
  ``clock_period_s`` of it, so ``use_sim_time`` consumers run on the bag's
  clock; the messages' own header stamps are untouched.
- ``topics``: a selection, by recorded or relative name (``imu/data_raw``);
  ``start_offset_s``: skip the bag's first seconds; ``duration_s``: stop that
  much later; ``loop``: start over.
- Under a namespace (``-r __ns:=/x``) the topics of the bag's cell namespace
  are re-rooted there (``/cell/imu/data_raw`` plays on ``/x/imu/data_raw``);
  topics outside it (``/diagnostics``) keep their names. Without one they
  play under their recorded names.
- Reliable topics are flushed at the end (wait for every subscriber's ack),
  then the node lingers ``linger_s`` so latched data stay available, and exits 0.

Best-effort delivery may drop samples when a subscriber cannot keep up with a
high rate; the node logs per-topic counts so a test can compare them.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from calib_rig.bag.errors import BagError
from calib_rig.bag.qos import INFINITE_NS, QosProfile
from calib_rig.bag.reader import BagReader
from calib_rig.core.node_params import NodeParameter
from calib_rig.nodes.common import (
    StartupError,
    declare_bool,
    declare_float,
    declare_int,
    declare_node_parameters,
    declare_str,
    message_class,
    run_node,
)

# Topics that belong to the whole graph, never to one cell's namespace.
GLOBAL_TOPICS = ('/diagnostics', '/rosout', '/parameter_events', '/clock', '/tf', '/tf_static')
_SLEEP_SLICE_S = 0.05
PUBLISHER_DEPTH = 100
# A list of strings: declared as the cell's nodes declare theirs (nodes.common.declare_node_parameters).
TOPICS_PARAMETER = NodeParameter(name='topics', kind=list, default=[],
                                 description='topics to play, recorded or relative names; empty: all')


def rclpy_profile(profile: QosProfile) -> QoSProfile:
    """The bag's pure profile as rclpy's (finite durations only; unset means infinite).

    The graph does not report a remote publisher's history and depth (a bag
    records history "unknown", depth 0, as rosbag2 does): those become keep
    last PUBLISHER_DEPTH, the queue the player's publisher keeps.
    """
    known = profile.history.value in (HistoryPolicy.KEEP_LAST.value, HistoryPolicy.KEEP_ALL.value)
    qos = QoSProfile(history=HistoryPolicy(profile.history.value) if known else HistoryPolicy.KEEP_LAST,
                     depth=int(profile.depth) if known and profile.depth > 0 else PUBLISHER_DEPTH,
                     reliability=ReliabilityPolicy(profile.reliability.value),
                     durability=DurabilityPolicy(profile.durability.value),
                     liveliness=LivelinessPolicy(profile.liveliness.value),
                     avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)
    for name, ns in (('deadline', profile.deadline_ns), ('lifespan', profile.lifespan_ns),
                     ('liveliness_lease_duration', profile.liveliness_lease_duration_ns)):
        if 0 < ns < INFINITE_NS:
            setattr(qos, name, Duration(nanoseconds=ns))
    return qos


def offered_profile(offers: tuple[QosProfile, ...]) -> QosProfile:
    """One profile for a topic several publishers offered: theirs if they agree, else the weakest promise."""
    if not offers:
        return QosProfile()
    if all(o == offers[0] for o in offers):
        return offers[0]
    # Best effort / volatile if any offer was: a subscriber that matched them all still matches.
    weakest = min(offers, key=lambda o: (o.reliability.value == 1, o.durability.value == 1))
    return weakest


def playback_profile(offers: tuple[QosProfile, ...]) -> QoSProfile:
    """What the player's publisher of a topic offers: the recorded offer (offered_profile), and a reliable
    topic transient-local even where it was recorded volatile. A writer that keeps history matches every
    reader the recorded one matched, and also the readers that ask for history: the cell's nodes read the
    motor state transient-local (nodes.common.MOTOR_STATE_QOS), which a volatile offer, as in bags recorded
    before the motor node kept its history, never matches."""
    qos = rclpy_profile(offered_profile(offers))
    if qos.reliability == ReliabilityPolicy.RELIABLE:
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


def cell_namespace(topics) -> str:
    """The namespace the cell's topics were recorded under: the common prefix of the non-global ones."""
    names = [t for t in topics if t not in GLOBAL_TOPICS]
    if not names:
        return '/'
    parts = [t.strip('/').split('/')[:-1] for t in names]
    common = []
    for tokens in zip(*parts):
        if any(tok != tokens[0] for tok in tokens):
            break
        common.append(tokens[0])
    return '/' + '/'.join(common)


class PlayerNode(Node):

    def __init__(self, defaults: dict | None = None):
        super().__init__('player')
        d = {'bag': '', 'rate': 1.0, 'fast': False, 'topics': [], 'start_offset_s': 0.0, 'duration_s': 0.0,
             'loop': False,
             'clock': True, 'clock_period_s': 0.01, 'delay_s': 0.5, 'linger_s': 1.0, 'wait_for_subscribers': 0,
             **(defaults or {})}
        bag = declare_str(self, 'bag', d['bag'], description='bag folder or .mcap file to play')
        self.rate = declare_float(self, 'rate', d['rate'], low=0.01, high=1000.0,
                                  description='playback speed: recorded time / rate')
        self.fast = declare_bool(self, 'fast', d['fast'], description='as fast as possible (no timing)')
        selection = declare_node_parameters(self, (TOPICS_PARAMETER,), {'topics': list(d['topics'])},
                                            overridable=True)['topics']
        self.start_offset_s = declare_float(self, 'start_offset_s', d['start_offset_s'], low=0.0, high=1e7,
                                            description='skip this much of the bag from its start, s')
        self.duration_s = declare_float(self, 'duration_s', d['duration_s'], low=0.0, high=1e7,
                                        description='play this much of the bag after the offset, s (0: to its end)')
        self.loop = declare_bool(self, 'loop', d['loop'], description='start over at the end')
        self.publish_clock = declare_bool(self, 'clock', d['clock'], description='publish /clock from the bag')
        self.clock_period_s = declare_float(self, 'clock_period_s', d['clock_period_s'], low=0.001, high=10.0,
                                            description='/clock every this much bag time, s')
        self.delay_s = declare_float(self, 'delay_s', d['delay_s'], low=0.0, high=600.0,
                                     description='wait before playing (discovery), s')
        self.linger_s = declare_float(self, 'linger_s', d['linger_s'], low=0.0, high=600.0,
                                      description='stay up after the end (latched data), s')
        self.wait_for_subscribers = declare_int(self, 'wait_for_subscribers', d['wait_for_subscribers'], low=0,
                                                high=1000, description='before playing, wait (up to 60 s) until '
                                                'every played topic has this many subscribers')
        if not bag:
            raise StartupError('player: no bag given (BAG or -p bag:=PATH)')
        try:
            self.reader = BagReader(bag)
            self.topics = [self.reader.resolve(t) for t in selection] if selection else list(self.reader.topics)
        except BagError as exc:
            raise StartupError(f'player: {exc}') from None
        if self.publish_clock:
            self.topics = [t for t in self.topics if t != '/clock']   # the player's own /clock replaces a recorded one
        recorded_ns = cell_namespace(self.reader.topics)
        here = self.get_namespace()
        self.publishers_by_topic = {}
        for topic in self.topics:
            info = self.reader.topics[topic]
            try:
                cls = message_class(info.msgtype)
            except (ImportError, AttributeError, ValueError):
                raise StartupError(f'player: {self.reader.path}: topic {topic} has type {info.msgtype}, '
                                   'whose Python module is not importable here') from None
            name = topic
            if here != '/' and topic not in GLOBAL_TOPICS and topic.startswith(recorded_ns.rstrip('/') + '/'):
                name = topic[len(recorded_ns.rstrip('/')) + 1:]   # relative: resolves under this node's namespace
            self.publishers_by_topic[topic] = self.create_publisher(cls, name, playback_profile(info.offered_qos))
        self.clock_pub = self.create_publisher(Clock, '/clock', 10) if self.publish_clock else None
        self.counts = dict.fromkeys(self.topics, 0)
        self.exit_status = 0
        self.get_logger().info(
            f'playing {self.reader.path}: {len(self.topics)} topics, '
            f'{sum(self.reader.topics[t].count for t in self.topics)}'
            f' messages, {self.reader.duration_ns / 1e9:.1f} s, '
            + ('as fast as possible' if self.fast else f'at rate {self.rate:g}')
            + (f' from +{self.start_offset_s:g} s' if self.start_offset_s else '')
            + (f' for {self.duration_s:g} s' if self.duration_s else '') + (', looping' if self.loop else '')
            + (f' under {here}' if here != '/' else ''))

    # ------------------------------------------------------------------ playback
    def _wait_until(self, deadline: float) -> None:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            rclpy.spin_once(self, timeout_sec=min(left, _SLEEP_SLICE_S))

    def _publish_time(self, stamp_ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.clock_pub.publish(msg)

    def play_once(self) -> int:
        start_ns = self.reader.start_ns + int(self.start_offset_s * 1e9)
        stop_ns = start_ns + int(self.duration_s * 1e9) if self.duration_s > 0 else None
        publishers, counts = self.publishers_by_topic, self.counts
        t0_ns = wall0 = None
        next_clock_ns = None
        period_ns = int(self.clock_period_s * 1e9)
        played = 0
        for topic, stamp_ns, data in self.reader.records(self.topics):
            if stamp_ns < start_ns:
                continue
            if stop_ns is not None and stamp_ns >= stop_ns:
                break
            if t0_ns is None:
                t0_ns, wall0, next_clock_ns = stamp_ns, time.monotonic(), stamp_ns
            if not self.fast:
                self._wait_until(wall0 + (stamp_ns - t0_ns) * 1e-9 / self.rate)
            if self.clock_pub is not None and stamp_ns >= next_clock_ns:
                self._publish_time(stamp_ns)
                next_clock_ns = stamp_ns + period_ns
            publishers[topic].publish(data)
            counts[topic] += 1
            played += 1
            if self.fast and played % 256 == 0:
                rclpy.spin_once(self, timeout_sec=0.0)
        return played

    def _wait_for_subscribers(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            short = [t for t, p in self.publishers_by_topic.items()
                     if p.get_subscription_count() < self.wait_for_subscribers]
            if not short:
                return
            if time.monotonic() > deadline:
                self.get_logger().warning(f'playing anyway: fewer than {self.wait_for_subscribers} subscribers on '
                                          f'{", ".join(short)} after {timeout_s:.0f} s')
                return
            rclpy.spin_once(self, timeout_sec=0.05)

    def play(self) -> None:
        if self.wait_for_subscribers:
            self._wait_for_subscribers()
        self._wait_until(time.monotonic() + self.delay_s)
        started = time.monotonic()
        rounds = 0
        while True:
            played = self.play_once()
            rounds += 1
            if not self.loop or not played:
                break
        for _topic, publisher in self.publishers_by_topic.items():
            if publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                publisher.wait_for_all_acked(Duration(seconds=2.0))
        elapsed = time.monotonic() - started
        self.get_logger().info(f'played {sum(self.counts.values())} messages in {elapsed:.2f} s'
                               + (f' ({rounds} rounds)' if rounds > 1 else '') + ': '
                               + ', '.join(f'{t} {n}' for t, n in self.counts.items()))
        self._wait_until(time.monotonic() + self.linger_s)

    def close(self) -> None:
        self.reader.close()


def parse_args(argv: list[str]) -> dict:
    parser = argparse.ArgumentParser(prog='calib_rig_player', description=__doc__.split('\n')[0])
    parser.add_argument('bag', nargs='?', default='', help='bag folder or .mcap file (or -p bag:=PATH)')
    parser.add_argument('--rate', type=float, default=1.0, help='playback rate multiplier (default 1)')
    parser.add_argument('--fast', action='store_true', help='as fast as possible')
    parser.add_argument('--topics', nargs='+', default=[], help='only these topics (recorded or relative names)')
    parser.add_argument('--start-offset', type=float, default=0.0, help='skip the first S seconds of the bag')
    parser.add_argument('--duration', type=float, default=0.0, help='play only S seconds (after the offset)')
    parser.add_argument('--loop', action='store_true', help='play again and again')
    parser.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    parser.add_argument('--delay', type=float, default=0.5, help='wait S seconds before playing (discovery)')
    parser.add_argument('--linger', type=float, default=1.0, help='stay up S seconds after the end')
    parser.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                        help='before playing, wait until every played topic has N subscribers')
    args = parser.parse_args(argv)
    bag = str(Path(args.bag).resolve()) if args.bag else ''
    return {'bag': bag, 'rate': args.rate, 'fast': args.fast, 'topics': args.topics,
            'start_offset_s': args.start_offset, 'duration_s': args.duration,
            'loop': args.loop, 'clock': not args.no_clock,
            'delay_s': args.delay, 'linger_s': args.linger, 'wait_for_subscribers': args.wait_for_subscribers}


def main(args=None) -> int:
    argv = sys.argv if args is None else args
    defaults = parse_args(remove_ros_args(argv)[1:])
    return run_node(lambda: PlayerNode(defaults), argv, spin=lambda node: node.play())


if __name__ == '__main__':
    raise SystemExit(main())
