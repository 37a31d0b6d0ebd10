"""Listens on the gateway's topics for a while, then prints one JSON line: what it heard and the graph it saw.

The integrator on the factory domain, or the watcher on the private domain. Its node serves nothing
(no parameter services, no type description service, no rosout), so a hostile participant that
lists services finds none of its own. Each message is counted as ``source`` (``header.frame_id``, or a
TFMessage's first transform's, is cell_topics_source.MARKER), ``foreign`` (equal to a default-constructed message: what
hostile_participant.py publishes) or ``other`` (e.g. the gateway's own diagnostics). Messages are taken
raw and deserialized here: one rclpy cannot turn into Python (seen once on the factory side under a full
CI load: rclpy's take raised "Unable to convert call argument '0' to Python object" and ended the
listener) is counted in ``undecodable`` with its first bytes, not allowed to end the count.

Listens for DURATION_S, or until SIGINT / SIGTERM (a test ends it when what it watches is over);
the graph stays readable to the end, since rclpy's own signal handler (which shuts the context down) is
not installed. ``nodes`` is every node it saw at any time (looked at every 0.5 s), not only at the end.

Usage: gateway_listener.py NAMESPACE DURATION_S [--gateway NODE] [--extra TOPIC=TYPE ...]
  --gateway NODE: also report the services, clients, subscriptions and publishers of NODE (in NAMESPACE)
  --extra: more topics to count (absolute names), e.g. /rosout=rcl_interfaces/msg/Log
Output: {"source": {topic: n}, "foreign": {...}, "other": {...}, "undecodable": {topic: [n, [hex, ...]]},
         "nodes": [...], "gateway": {...} or null}
"""

import argparse
import json
import time

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions

from calib_rig.nodes.common import RELIABLE_QOS, message_class
from calib_rig.nodes.gateway import QOS_BY_KIND
from calib_rig.process import stop_on_signals
from calib_rig.topics import GATEWAY_TOPICS
from cell_topics_source import MARKER


def _full(namespace: str, topic: str) -> str:
    return topic if topic.startswith('/') else namespace.rstrip('/') + '/' + topic


def _by_node(call, name, namespace):
    try:
        return sorted(topic for topic, _types in call(name, namespace))
    except Exception as exc:  # noqa: BLE001 - NodeNameNonExistentError and friends: reported, not raised
        return f'error: {type(exc).__name__}: {exc}'


def _node_names(node: Node) -> set[str]:
    return {f'{ns.rstrip("/")}/{name}' for name, ns in node.get_node_names_and_namespaces()}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('namespace')
    parser.add_argument('duration_s', type=float)
    parser.add_argument('--gateway', default=None)
    parser.add_argument('--extra', nargs='*', default=[])
    args = parser.parse_args()
    stop = stop_on_signals()   # not KeyboardInterrupt inside rclpy: see calib_rig.process.stop_on_signals
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = Node('gateway_listener', start_parameter_services=False, enable_rosout=False,
                parameter_overrides=[Parameter('start_type_description_service', value=False)])
    wanted = [(_full(args.namespace, topic), msgtype, QOS_BY_KIND[kind]) for topic, msgtype, kind in GATEWAY_TOPICS]
    wanted += [(topic, msgtype, RELIABLE_QOS) for topic, msgtype in (item.split('=', 1) for item in args.extra)]
    counts = {kind: {topic: 0 for topic, _, _ in wanted} for kind in ('source', 'foreign', 'other')}

    undecodable: dict[str, list] = {}

    def counter(topic, cls):
        default = cls()

        def on_message(data: bytes):
            try:
                msg = deserialize_message(data, cls)
            except Exception:  # noqa: BLE001 - counted and shown, the listening goes on
                entry = undecodable.setdefault(topic, [0, []])
                entry[0] += 1
                if len(entry[1]) < 3:
                    entry[1].append(data[:160].hex())
                return
            header = getattr(msg, 'header', None)
            if header is None and getattr(msg, 'transforms', None):   # tf2_msgs/TFMessage
                header = msg.transforms[0].header
            if msg == default:
                counts['foreign'][topic] += 1
            elif header is not None and header.frame_id == MARKER:
                counts['source'][topic] += 1
            else:
                counts['other'][topic] += 1
        return on_message

    for topic, msgtype, qos in wanted:
        cls = message_class(msgtype)
        # The gateway's reliability and durability, a deep queue: a latched result (depth 1) is not pushed
        # out by a hostile participant's look-alike before it is counted.
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=qos.reliability,
                          durability=qos.durability)
        node.create_subscription(cls, topic, counter(topic, cls), deep, raw=True)
    deadline = time.monotonic() + args.duration_s
    nodes: set[str] = set()
    next_look = 0.0
    try:
        while time.monotonic() < deadline and not stop.is_set():
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() >= next_look:
                next_look = time.monotonic() + 0.5
                nodes |= _node_names(node)
        report = {**counts, 'undecodable': undecodable, 'nodes': sorted(nodes | _node_names(node)), 'gateway': None}
        if args.gateway:
            ns = '/' + args.namespace.strip('/')
            report['gateway'] = {
                'services': _by_node(node.get_service_names_and_types_by_node, args.gateway, ns),
                'clients': _by_node(node.get_client_names_and_types_by_node, args.gateway, ns),
                'subscriptions': _by_node(node.get_subscriber_names_and_types_by_node, args.gateway, ns),
                'publishers': _by_node(node.get_publisher_names_and_types_by_node, args.gateway, ns),
            }
        print(json.dumps(report), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
