"""An integrator on the factory domain listening to a real cell's gateway; one JSON line when told to stop.

Subscribes to every topic of calib_rig.topics.GATEWAY_TOPICS under NAMESPACE with the gateway's
reliability and durability and a deep queue. Each message is counted as ``cell`` or, when it equals a
default-constructed message (what test/scripts/hostile_participant.py publishes), ``foreign``. Also
kept: the status names seen on /diagnostics (cell messages only) and the last cell calibration/result
(values as lists; NaN as null). Its node serves nothing (no parameter or type description services,
no rosout), so a hostile participant finds no service of its own here.

Listens until SIGINT / SIGTERM or DURATION_S, whichever first.

Usage: cell_integrator_listener.py NAMESPACE DURATION_S   (the domain: ROS_DOMAIN_ID)
Output: {"cell": {topic: n}, "foreign": {topic: n}, "statuses": [...], "result": {...} or null,
         "nodes": [...]}
"""

import argparse
import json
import math
import time

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions

from calib_rig.nodes.common import message_class
from calib_rig.nodes.gateway import QOS_BY_KIND
from calib_rig.process import stop_on_signals
from calib_rig.topics import GATEWAY_TOPICS, TOPIC_DIAGNOSTICS, TOPIC_RESULT


def _floats(values) -> list:
    return [None if math.isnan(float(v)) else float(v) for v in values]


def _result(msg) -> dict:
    return {'run_id': msg.run_id, 'value': _floats(msg.value), 'sigma': _floats(msg.sigma),
            'observable': [bool(b) for b in msg.observable], 'overall_verdict': int(msg.overall_verdict),
            'samples_used': int(msg.samples_used)}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('namespace')
    parser.add_argument('duration_s', type=float)
    args = parser.parse_args()
    stop = stop_on_signals()   # not KeyboardInterrupt inside rclpy: see calib_rig.process.stop_on_signals
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = Node('cell_integrator', start_parameter_services=False, enable_rosout=False,
                parameter_overrides=[Parameter('start_type_description_service', value=False)])
    namespace = '/' + args.namespace.strip('/')
    counts = {'cell': {}, 'foreign': {}}
    statuses: set[str] = set()
    last = {'result': None}

    def counter(topic, relative, default):
        def on_message(msg):
            if msg == default:
                counts['foreign'][topic] += 1
                return
            counts['cell'][topic] += 1
            if relative == TOPIC_DIAGNOSTICS:
                statuses.update(status.name for status in msg.status)
            elif relative == TOPIC_RESULT:
                last['result'] = _result(msg)
        return on_message

    for relative, msgtype, kind in GATEWAY_TOPICS:
        topic = relative if relative.startswith('/') else f'{namespace}/{relative}'
        cls = message_class(msgtype)
        qos = QOS_BY_KIND[kind]
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=qos.reliability,
                          durability=qos.durability)
        for kind_counts in counts.values():
            kind_counts[topic] = 0
        node.create_subscription(cls, topic, counter(topic, relative, cls()), deep)
    deadline = time.monotonic() + args.duration_s
    nodes: set[str] = set()
    next_look = 0.0
    try:
        while time.monotonic() < deadline and not stop.is_set():
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() >= next_look:
                next_look = time.monotonic() + 0.5
                nodes |= {f'{ns.rstrip("/")}/{name}' for name, ns in node.get_node_names_and_namespaces()}
        print(json.dumps({**counts, 'statuses': sorted(statuses), 'result': last['result'],
                          'nodes': sorted(nodes)}), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
