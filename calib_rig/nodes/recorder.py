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
- Messages are stamped with the receive time (node clock, ns).
- Status on ``/diagnostics`` (absolute: one aggregator for all cells) once a second.
- SIGINT/SIGTERM close the bag cleanly (last chunk, MCAP summary, metadata.yaml).
  A harder death loses at most the open chunk; see calib_rig.bag.writer for the
  bound, and calib_rig.bag.recover to make such a bag readable.
"""

from __future__ import annotations

import importlib
import sys
import time
from functools import partial

import rclpy
import rclpy.logging
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from calib_rig.bag.errors import BagError, MessageDefinitionError
from calib_rig.bag.qos import Durability, History, Liveliness, QosProfile, Reliability, adapt_request_to_offers
from calib_rig.nodes.common import create_batched_subscription
from calib_rig.bag.writer import (DEFAULT_CHUNK_SIZE_BYTES, DEFAULT_FLUSH_PERIOD_S, MAX_CHUNK_SIZE_BYTES,
                                  MIN_CHUNK_SIZE_BYTES, STORAGES, BagWriter)

# Deep enough to ride out a GIL pause at 819 Hz (≈ 1.2 s) without the middleware dropping samples.
SUBSCRIPTION_DEPTH = 1000
_GRAPH_TOPICS = ('/rosout', '/parameter_events')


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


def message_class(msgtype: str):
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class Recorder(Node):

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        text = ParameterType.PARAMETER_STRING
        self.declare_parameter('output_dir', '', ParameterDescriptor(
            type=text, read_only=True,
            description='bag folder to create; refused if it exists (default: rosbag2_<date>-<time>)'))
        self.declare_parameter('storage', 'mcap', ParameterDescriptor(
            type=text, read_only=True, description='storage plugin', additional_constraints=' or '.join(STORAGES)))
        self.declare_parameter('bag_version', 9, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            description='rosbag2 metadata version: 9 (Jazzy) or 8 (older consumers)',
            integer_range=[IntegerRange(from_value=8, to_value=9, step=1)]))
        # Typed but without a default: an empty list default would make rclpy infer BYTE_ARRAY.
        self.declare_parameter('topics', Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
            description='topic names to record, relative to the namespace; empty: all under the namespace'))
        self.declare_parameter('extra_topics', Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            name='extra_topics', type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
            description='absolute topics outside the namespace to record too, e.g. /diagnostics'))
        self.declare_parameter('discovery_period_s', 1.0, ParameterDescriptor(
            type=ParameterType.PARAMETER_DOUBLE, read_only=True, description='graph poll period for new topics (s)',
            floating_point_range=[FloatingPointRange(from_value=0.05, to_value=60.0, step=0.0)]))
        self.declare_parameter('chunk_size_bytes', DEFAULT_CHUNK_SIZE_BYTES, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            description='MCAP chunk size: a crash loses at most one open chunk (bytes)',
            integer_range=[IntegerRange(from_value=MIN_CHUNK_SIZE_BYTES, to_value=MAX_CHUNK_SIZE_BYTES, step=1)]))
        self.declare_parameter('flush_period_s', DEFAULT_FLUSH_PERIOD_S, ParameterDescriptor(
            type=ParameterType.PARAMETER_DOUBLE, read_only=True,
            description='the open chunk goes to disk when its first message is this old (s)',
            floating_point_range=[FloatingPointRange(from_value=0.05, to_value=60.0, step=0.0)]))

        value = lambda name: self.get_parameter(name).value  # noqa: E731
        output_dir = value('output_dir') or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
        storage = value('storage')
        if storage not in STORAGES:
            raise BagError(f'{output_dir}: storage {storage!r} not supported ({" or ".join(STORAGES)})')
        self._writer = BagWriter(output_dir, version=value('bag_version'), storage=storage,
                                 chunk_size_bytes=value('chunk_size_bytes'), flush_period_s=value('flush_period_s'))
        namespace = self.get_namespace()
        self._prefix = namespace.rstrip('/') + '/'
        try:
            topics = value('topics')
        except ParameterUninitializedException:  # not given, or given as [] (which rclpy leaves unset)
            topics = []
        self._explicit = {self.resolve_topic_name(t) for t in topics}
        try:
            self._extra = set(value('extra_topics'))
        except ParameterUninitializedException:
            self._extra = set()
        self._subscriptions_by_topic = {}
        self._ignored: set[str] = set()

        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(value('discovery_period_s'), self._discover)
        self.create_timer(value('flush_period_s') / 2, self._writer.flush_if_due)
        self.create_timer(1.0, self._publish_diagnostics)
        what = ', '.join(sorted(self._explicit)) if self._explicit else f'every topic under {namespace}'
        self.get_logger().info(f'recording {what} into {self._writer.path}')
        self._discover()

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
            self._subscriptions_by_topic[topic] = create_batched_subscription(
                self, cls, topic, partial(self._on_message, topic), request_profile(request), raw=True)
            self.get_logger().info(f'recording {topic} [{msgtype}] ({request.reliability.name.lower()}, '
                                   f'{request.durability.name.lower()}; {len(offers)} publisher(s))')

    def _ignore(self, topic: str, why: str) -> None:
        self._ignored.add(topic)
        self.get_logger().warning(f'not recording {topic}: {why}')

    def _on_message(self, topic: str, data: bytes) -> None:
        self._writer.write(topic, self.get_clock().now().nanoseconds, data)

    def _publish_diagnostics(self) -> None:
        counts = self._writer.counts
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK, name=f'{self.get_fully_qualified_name()}: bag recorder',
            message=f'recording {len(counts)} topics', hardware_id='')
        status.values = [KeyValue(key='topics', value=str(len(counts))),
                         KeyValue(key='messages written', value=str(sum(counts.values()))),
                         KeyValue(key='bytes', value=str(self._writer.bytes_written)),
                         KeyValue(key='bag path', value=str(self._writer.path))]
        status.values += [KeyValue(key=f'count {topic}', value=str(n)) for topic, n in sorted(counts.items())]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def close(self) -> None:
        """Close the bag (metadata.yaml written); called once spinning has stopped."""
        self._writer.close()
        counts = self._writer.counts
        # Not the node's logger: after a signal the context is gone and /rosout with it.
        rclpy.logging.get_logger('calib_rig_recorder').info(
            f'closed {self._writer.path}: {sum(counts.values())} messages on {len(counts)} topics')


def main(args=None) -> int:
    rclpy.init(args=args)
    recorder = None
    code = 0
    try:
        recorder = Recorder()
        rclpy.spin(recorder)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # rclpy's SIGINT/SIGTERM handler shuts the context down; an executor caught between two
        # waits then fails to build its wait set. That is a shutdown too; anything else is not.
        if rclpy.ok():
            raise
    except (BagError, InvalidParameterValueException, InvalidParameterTypeException) as exc:
        print(f'recorder: {" ".join(str(exc).split())}', file=sys.stderr)
        code = 2 if recorder is None else 1  # 2: could not start (bad parameter, existing bag), as the other nodes
    finally:
        if recorder is not None:
            recorder.close()
            recorder.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
