"""The cell's recorder: every topic of the cell (or a given list) into one bag, without deserializing.

What ``ros2 bag record`` would have done, kept to what the cell needs:

- ``topics`` empty: every topic under the node's namespace (``-r __ns:=/cell_07``),
  discovered every ``discovery_period_s`` like ``ros2 bag record -a`` but
  restricted to that namespace (hidden topics, with a ``_`` token, left out);
  otherwise the listed names, resolved against the namespace.
- Each topic is subscribed raw (CDR bytes straight into the bag) once a
  publisher offers it, with a QoS that matches every offer (best effort if any
  publisher is best effort, transient local if all are, so a latched result
  published before the recorder started is still recorded); the publishers'
  offered QoS goes into metadata.yaml.
- Messages are stamped with the time they were received (ns since the epoch): the receive time the
  DDS layer gives each message (rmw's ``received_timestamp``), not the time the recorder read it.
  The recorder reads its subscriptions every ``POLL_PERIOD_S`` (25 ms) in one batch per topic, on a
  thread of its own, not the executor's (see ``Recorder._poll``; discovery and diagnostics, on the
  executor, hold the same lock); the bag's messages go in receive-time order, per topic and across
  topics, as before.
- Parameters from core.node_params (``NODE_PARAMETERS['recorder']``): in the cell,
  the values of the run's cell configuration (``cell_config_file``, written by the
  runner); run on its own (``cell_config_file`` empty), the table's defaults, which
  ``-p name:=value`` may change within the table's types and ranges. ``output_dir``
  is the run's: the bag folder to create.
- Status ``<namespace>/recorder`` on ``/diagnostics`` (absolute: one aggregator for
  all cells) once a second (nodes.common.Diagnostics): topics, messages written,
  bytes, bag path, count per topic; WARN listing the topics it refused (several
  types, type not importable, no definition: never retried, an operator must act),
  ERROR once a write failed (the recorder then stops writing, keeps reporting, and
  exits 1 when stopped).
- A bad parameter or an existing output folder: one line, exit 2 (nodes.common.run_node).
- SIGINT/SIGTERM close the bag cleanly (last chunk, MCAP summary, metadata.yaml).
  A harder death loses at most the open chunk (plus what the readers hold not yet
  taken: one poll, 25 ms); see calib_rig.bag.writer for the bound, and
  calib_rig.bag.recover to make such a bag readable.
"""

from __future__ import annotations

import time
from bisect import bisect_left
from operator import itemgetter

import rclpy
import rclpy.logging
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from calib_rig.bag.errors import BagError, MessageDefinitionError
from calib_rig.bag.qos import Durability, History, Liveliness, QosProfile, Reliability, adapt_request_to_offers
from calib_rig.bag.writer import BagWriter
from calib_rig.core.cell_config import load_cell_config
from calib_rig.core.errors import CalibRigError
from calib_rig.core.node_params import NODE_PARAMETERS, defaults
from calib_rig.nodes.common import (
    ERROR,
    OK,
    WARN,
    Diagnostics,
    NotByTheExecutor,
    StartupError,
    SteadyLoop,
    declare_node_parameters,
    declare_str,
    key_values,
    message_class,
    run_node,
)

# Deep enough to ride out a stall of 5 s at 819 Hz without the middleware dropping samples (a
# best-effort reader keeps only this many): with 1000 (1.2 s) the bag of an 819.2 Hz run on a machine
# loaded beyond its two cores (two busy loops, the test suite and a second cell) lacked 21 IMU samples
# the estimator had, in stretches of ~0.1 s, and its replay differed from the live result. Memory is
# spent only while a backlog lasts (~1.3 MB a stream at 4096 Imu messages).
SUBSCRIPTION_DEPTH = 4096
_GRAPH_TOPICS = ('/rosout', '/parameter_events')
# Every subscription is read this often, in one batch per topic (Recorder._poll), not woken per message by
# the executor: rclpy's executor costs ~0.1-0.3 ms of Python per wakeup, ~3000 a second at 819.2 Hz, which
# was most of the recorder's CPU. What a poll has not yet taken waits in the DDS reader's queue
# (SUBSCRIPTION_DEPTH deep: over a second at 819.2 Hz).
POLL_PERIOD_S = 0.025
# A poll takes at most this many messages per topic; what is left waits for the next one.
MAX_TAKE = 4096
_BY_TIME = itemgetter(0)


def _never_called(_msg) -> None:
    raise AssertionError('a recorder subscription was served by an executor')


def offered_profile(qos: QoSProfile) -> QosProfile:
    """An rclpy profile (as the graph reports a publisher's offer) as the bag's pure profile."""
    return QosProfile(reliability=Reliability(int(qos.reliability)), durability=Durability(int(qos.durability)),
                      history=History(int(qos.history)), depth=int(qos.depth),
                      deadline_ns=qos.deadline.nanoseconds, lifespan_ns=qos.lifespan.nanoseconds,
                      liveliness=Liveliness(int(qos.liveliness)),
                      liveliness_lease_duration_ns=qos.liveliness_lease_duration.nanoseconds,
                      avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions))


def request_profile(profile: QosProfile) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=profile.depth,
                      reliability=ReliabilityPolicy(profile.reliability.value),
                      durability=DurabilityPolicy(profile.durability.value))


class Recorder(Node):

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        params = self._settings()
        self._explicit = {self._resolve(t) for t in params['topics']}
        self._extra = set(params['extra_topics'])
        output_dir = declare_str(self, 'output_dir', '', read_only=True,
                                 description='bag folder to create; refused if it exists '
                                             '(default: rosbag2_<date>-<time>)')
        output_dir = output_dir or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
        try:
            self._writer = BagWriter(output_dir, version=params['bag_version'], storage=params['storage'],
                                     chunk_size_bytes=params['chunk_size_bytes'],
                                     flush_period_s=params['flush_period_s'])
        except BagError as exc:  # the folder exists already, or cannot be created
            raise StartupError(f'{self.get_name()}: {" ".join(str(exc).split())}') from None
        namespace = self.get_namespace()
        self._prefix = namespace.rstrip('/') + '/'
        self._subscriptions_by_topic = {}
        self._group = NotByTheExecutor()
        self._polled: list[tuple[str, Subscription]] = []      # (topic, subscription), in the order found
        self._held: list[tuple[int, str, bytes]] = []          # (receive time ns, topic, CDR) of the last poll
        self._last_stamp_ns = 0                                # the latest stamp written
        # Under simulated time the bag is stamped in that time, as a node-clock stamp was: the poll's time.
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._ignored: dict[str, str] = {}    # topic → why it is not recorded
        self.failure = ''                     # the first write that failed; nothing is written after it
        self.lost = 0                         # messages received from that failure on
        self.exit_status = 0
        self._closed = False

        # The poll thread and the executor's callbacks (discovery, diagnostics, close) hold its lock.
        # Steady time (time.monotonic), so the chunk's age bound also holds under use_sim_time with no
        # /clock; the poll checks it too (it replaces a timer of its own at flush_period_s / 2). An
        # executor timer this often cost ~4 % of a core with nothing to read; a thread that sleeps does not.
        self._poll_loop = SteadyLoop(self, name='recorder-poll', work=self._poll_unless_closed,
                                     period_s=min(POLL_PERIOD_S, params['flush_period_s'] / 2))
        self._locked = self._poll_loop.locked
        self.create_timer(params['discovery_period_s'], self._locked(self._discover))
        self.diagnostics = Diagnostics(self, hardware_id=f'{params["storage"]} bag writer',
                                       collect=self._locked(self._diagnose))
        what = ', '.join(sorted(self._explicit)) if self._explicit else f'every topic under {namespace}'
        self.get_logger().info(f'recording {what} into {self._writer.path}')
        self._discover()
        self._poll_loop.start()

    def _poll_unless_closed(self) -> bool:
        if self._closed:
            return False
        self._poll()
        return True

    def _settings(self) -> dict:
        """The recorder's settings: the run's cell configuration's, or (run on its own) the command line's."""
        path = declare_str(self, 'cell_config_file', '', read_only=True,
                           description="the run's cell_config.yaml, written by the runner (core.cell_config); "
                                       'empty: a recorder on its own, set by -p within core.node_params')
        table = NODE_PARAMETERS['recorder']
        if not path:
            return declare_node_parameters(self, table, defaults('recorder'), overridable=True)
        try:
            config = load_cell_config(path)
        except CalibRigError as exc:
            raise StartupError(f'{self.get_name()}: {exc}') from None
        return declare_node_parameters(self, table, dict(config.nodes['recorder']))

    def _resolve(self, topic: str) -> str:
        try:
            return self.resolve_topic_name(topic)
        except RuntimeError as exc:  # rclpy's RCLError: not a valid name
            why = str(exc).split(', at ')[0]
            raise StartupError(f'{self.get_name()}: parameter topics: {topic!r} is not a topic name ({why})') from None

    @property
    def bag_path(self) -> str:
        return str(self._writer.path)

    def _wanted(self, topic: str) -> bool:
        if topic in self._extra:
            return True
        if self._explicit:
            return topic in self._explicit
        if topic in _GRAPH_TOPICS or any(token.startswith('_') for token in topic.split('/')):
            return False
        return topic.startswith(self._prefix)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subscriptions_by_topic or topic in self._ignored or not self._wanted(topic):
                continue
            offers = [info for info in self.get_publishers_info_by_topic(topic)]
            if not offers:
                continue  # only subscribers so far: nothing to record, nothing to match
            if len(types) != 1:
                self._ignore(topic, f'carries several types ({", ".join(types)})')
                continue
            msgtype = types[0]
            offered = [offered_profile(info.qos_profile) for info in offers]
            try:
                cls = message_class(msgtype)
                self._writer.add_topic(topic, msgtype, offered_qos=offered)
            except (ImportError, AttributeError, ValueError) as exc:
                self._ignore(topic, f'has type {msgtype} whose Python module is not importable ({exc})')
                continue
            except MessageDefinitionError as exc:
                self._ignore(topic, str(exc))
                continue
            request = adapt_request_to_offers(offered, depth=SUBSCRIPTION_DEPTH)
            subscription = self.create_subscription(cls, topic, _never_called, request_profile(request), raw=True,
                                                    callback_group=self._group)
            self._subscriptions_by_topic[topic] = subscription
            self._polled.append((topic, subscription))
            self.get_logger().info(f'recording {topic} [{msgtype}] ({request.reliability.name.lower()}, '
                                   f'{request.durability.name.lower()}; {len(offers)} publisher(s))')

    def _ignore(self, topic: str, why: str) -> None:
        self._ignored[topic] = why
        self.get_logger().warning(f'not recording {topic}: {why}')

    def _poll(self, *, final: bool = False) -> None:
        """Take what every subscription has queued and write it, in receive-time order; then flush if due.

        The stamp is each message's ``received_timestamp`` (rmw's message info: when the DDS layer took
        it in, CLOCK_REALTIME, the clock a node-clock stamp had), not this poll's time: the poll comes up
        to POLL_PERIOD_S later and would stamp a whole batch alike. ``source_timestamp`` (the publisher's
        write time) is not it either: the bag records when the cell had the message. The DDS time is
        the earlier: it leaves out the executor's scheduling delay a callback's clock read included.

        Order: a message received after this poll began may still be missed on a topic read before it
        arrived, and come in the next poll with an earlier stamp than one written now; so what was
        received from the poll's start on is held back to the next poll, which writes it whatever
        happens. The stamps written never decrease (a stamp earlier than the last one written, a race
        of microseconds, takes that one's): in time order per topic and across topics, so chunks do
        not overlap in time (bag.reader's fast scan). ``final``: write everything (closing).
        """
        sim = self._sim_time
        start_ns = self.get_clock().now().nanoseconds if sim else time.time_ns()
        batch, self._held = self._held, []
        cut = max(start_ns, batch[-1][0] + 1) if batch else start_ns   # what was held goes now
        for topic, subscription in self._polled:
            try:
                with subscription.handle:
                    take, cls = subscription.handle.take_message, subscription.msg_type
                    for _ in range(MAX_TAKE):
                        taken = take(cls, True)
                        if taken is None:
                            break
                        data, info = taken
                        batch.append((start_ns if sim else info['received_timestamp'] or start_ns, topic, data))
            except (InvalidHandle, RuntimeError):   # destroyed, or its context shut down (stopping)
                continue
        if batch:
            if not sim:   # (simulated time: one stamp per poll, nothing to order or hold)
                batch.sort(key=_BY_TIME)   # stable: one topic's messages keep the order DDS gave them
            ready = len(batch) if final or sim else bisect_left(batch, cut, key=_BY_TIME)
            self._held = batch[ready:]
            self._write(batch, ready)
        self._flush_if_due()

    def _write(self, batch: list[tuple[int, str, bytes]], count: int) -> None:
        """Write the first ``count`` of ``batch``; stamps never go back (``_last_stamp_ns``)."""
        if self.failure:
            self.lost += count
            return
        write, last = self._writer.write, self._last_stamp_ns
        for k in range(count):
            stamp, topic, data = batch[k]
            if stamp < last:
                stamp = last
            last = stamp
            try:
                write(topic, stamp, data)
            except (BagError, OSError) as exc:
                self._fail(f'writing {topic} failed: {exc}')
                self.lost += count - k - 1
                break
        self._last_stamp_ns = last

    def _flush_if_due(self) -> None:
        if self.failure:
            return
        try:
            self._writer.flush_if_due()
        except (BagError, OSError) as exc:
            self._fail(f'flushing {self._writer.path} failed: {exc}')

    def _fail(self, why: str) -> None:
        """Stop writing: what reached the file stays readable (calib_rig.bag.recover), nothing is appended."""
        self.failure = ' '.join(why.split())
        self.lost += 1
        self.exit_status = 1
        self.get_logger().error(f'{self.failure}; not writing any more')

    def _diagnose(self):
        counts = self._writer.counts
        values = key_values(**{'topics': len(counts), 'messages written': sum(counts.values()),
                               'bytes': self._writer.bytes_written, 'bag path': self._writer.path})
        values += key_values(**{f'count {topic}': n for topic, n in sorted(counts.items())})
        values += key_values(**{f'not recorded {topic}': why for topic, why in sorted(self._ignored.items())})
        if self.failure:
            values = key_values(**{'messages lost': self.lost}) + values
            return ERROR, f'{self.failure} ({self.lost} messages lost)', values
        if self._ignored:
            return WARN, f'recording {len(counts)} topics; not recording {", ".join(sorted(self._ignored))}', values
        return OK, f'recording {len(counts)} topics', values

    def close(self) -> None:
        """Close the bag (metadata.yaml written) once spinning has stopped; a failure makes the exit status 1."""
        self._poll_loop.stop(5.0)
        with self._poll_loop.lock:
            self._close()

    def _close(self) -> None:
        if self._closed:
            return
        self._closed = True
        # Not the node's logger: after a signal the context is gone and /rosout with it.
        logger = rclpy.logging.get_logger('calib_rig_recorder')
        try:
            self._poll(final=True)    # what was held back, and what the readers still have (if they still give it)
        except (BagError, OSError) as exc:
            self._fail(f'flushing {self._writer.path} failed: {exc}')
        try:
            self._writer.close()
        except BagError as exc:
            self.exit_status = 1
            logger.error(' '.join(str(exc).split()))
            return
        counts = self._writer.counts
        logger.info(f'closed {self._writer.path}: {sum(counts.values())} messages on {len(counts)} topics'
                    + (f'; {self.lost} messages not written ({self.failure})' if self.failure else ''))


def spin(recorder: Recorder) -> None:
    """rclpy.spin, where a failure to wait after SIGINT/SIGTERM is a shutdown too; then close the bag.

    rclpy's signal handler shuts the context down; an executor caught between two waits then
    fails to build its wait set (RCLError, a RuntimeError). Anything else, or with the context
    still up, is a failure. The bag is closed here, before run_node reads the exit status, so
    a bag that could not be closed makes it 1 (run_node's close() is then a no-op).
    """
    try:
        rclpy.spin(recorder)
    except RuntimeError:
        if rclpy.ok():
            raise
    finally:
        recorder.close()


def main(args=None) -> int:
    return run_node(Recorder, args, spin=spin)


if __name__ == '__main__':
    raise SystemExit(main())
