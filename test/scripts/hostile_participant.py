"""A hostile participant: on every domain of a range, lists what it can discover and attacks all of it.

One rclpy Context (a DDS participant) per domain id, all at once (about 2 MB each). It discovers for
DISCOVER_S; then, until DURATION_S after it started, it looks again every second and publishes a
default-constructed message every 0.1 s on every topic name it has seen an endpoint of (other than its
own), with a reliable, transient-local writer (which matches any reader's reliability and durability),
and calls every service it has seen once, with a default request. With --peers it also sends its
announcements to those addresses (ROS_STATIC_PEERS), as an attacker who knows the cell host's address
would, besides listening on multicast. Its nodes are all named ``hostile`` and serve nothing. It exits
after DURATION_S at the latest (a SIGALRM backstop a few seconds later ends it hard).

Usage: hostile_participant.py --domains 0-101 [--peers ADDR[,ADDR]] [--duration S] [--discover S]
Output, one JSON line: {"found": {domain: {"nodes": [...], "topics": {name: types}, "services": {...}}},
                        "published": {domain: {topic: n}}, "calls": {domain: {service: outcome}},
                        "domains": N, "created_s": s, "elapsed_s": s}   (domains where nothing was found are
                        left out; created_s: when its participants were all made)
"""

import argparse
import json
import os
import signal
import time

START = time.monotonic()

import rclpy  # noqa: E402 - the clock above starts before the imports
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from calib_rig.nodes.common import message_class  # noqa: E402

NAME = 'hostile'
ANY_READER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _domains(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(','):
        low, _, high = part.partition('-')
        out += range(int(low), int(high or low) + 1)
    return out


def _own(name: str, namespace: str) -> bool:
    return name == NAME and namespace == '/'


def survey(node: Node) -> dict:
    nodes = sorted(f'{ns.rstrip("/")}/{name}' for name, ns in node.get_node_names_and_namespaces()
                   if not _own(name, ns))
    topics = {}
    for topic, types in node.get_topic_names_and_types():
        endpoints = node.get_publishers_info_by_topic(topic) + node.get_subscriptions_info_by_topic(topic)
        if any(not _own(e.node_name, e.node_namespace) for e in endpoints):
            topics[topic] = list(types)
    own_services = {name for name, _ in node.get_service_names_and_types_by_node(NAME, '/')}
    services = {name: list(types) for name, types in node.get_service_names_and_types() if name not in own_services}
    return {'nodes': nodes, 'topics': topics, 'services': services}


def _merge(a: dict, b: dict) -> dict:
    return {'nodes': sorted(set(a['nodes']) | set(b['nodes'])), 'topics': {**a['topics'], **b['topics']},
            'services': {**a['services'], **b['services']}}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--domains', default='0-101')
    parser.add_argument('--peers', default='')
    parser.add_argument('--duration', type=float, default=18.0)
    parser.add_argument('--discover', type=float, default=6.0)
    args = parser.parse_args()
    deadline = START + args.duration
    signal.signal(signal.SIGALRM, lambda *_: os._exit(3))
    signal.alarm(int(args.duration) + 3)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    if args.peers:
        os.environ['ROS_STATIC_PEERS'] = args.peers.replace(',', ';')
    quiet = [Parameter('start_type_description_service', value=False)]
    nodes: dict[int, Node] = {}
    for domain in _domains(args.domains):
        context = Context()
        rclpy.init(args=[], context=context, domain_id=domain)
        nodes[domain] = Node(NAME, context=context, start_parameter_services=False, enable_rosout=False,
                             parameter_overrides=quiet)
    created_s = time.monotonic() - START
    while time.monotonic() < min(START + args.discover, deadline - 2.0):
        time.sleep(0.1)
    found = {domain: {'nodes': [], 'topics': {}, 'services': {}} for domain in nodes}
    published: dict[int, dict[str, int]] = {}
    calls: dict[int, dict[str, str]] = {}
    writers = []   # (domain, topic, publisher, message)
    pending = []   # [domain, service, client, request, future or None]
    executors: dict[int, SingleThreadedExecutor] = {}

    def attack_what_is_new() -> None:
        """Survey every domain; a writer for each topic and a client for each service not attacked yet."""
        for domain, node in nodes.items():
            seen = survey(node)
            for topic, types in seen['topics'].items():
                if topic in published.get(domain, {}):
                    continue
                try:
                    cls = message_class(types[0])
                except (ImportError, AttributeError, ValueError):
                    published.setdefault(domain, {})[topic] = -1   # a type it cannot build
                    continue
                writers.append((domain, topic, node.create_publisher(cls, topic, ANY_READER_QOS), cls()))
                published.setdefault(domain, {})[topic] = 0
            for service, types in seen['services'].items():
                if service in calls.get(domain, {}):
                    continue
                try:
                    srv = message_class(types[0])
                except (ImportError, AttributeError, ValueError):
                    calls.setdefault(domain, {})[service] = 'type not importable'
                    continue
                pending.append([domain, service, node.create_client(srv, service), srv.Request(), None])
                calls.setdefault(domain, {})[service] = 'not answered'
                if domain not in executors:
                    executors[domain] = SingleThreadedExecutor(context=node.context)
                    executors[domain].add_node(node)
            found[domain] = _merge(found[domain], seen)

    next_publish = next_survey = 0.0
    while time.monotonic() < deadline - 1.0:
        now = time.monotonic()
        if now >= next_survey:   # what is discovered late is attacked too
            next_survey = now + 1.0
            attack_what_is_new()
        if now >= next_publish:
            next_publish = now + 0.1
            for domain, topic, publisher, message in writers:
                publisher.publish(message)
                published[domain][topic] += 1
        for entry in pending:
            domain, service, client, request, future = entry
            if future is None and client.service_is_ready():
                entry[4] = client.call_async(request)
            elif future is not None and future.done():
                calls[domain][service] = 'answered' if future.exception() is None else f'failed: {future.exception()}'
        for executor in executors.values():
            executor.spin_once(timeout_sec=0.0)
        time.sleep(0.01)
    merged = {domain: _merge(found[domain], survey(node)) for domain, node in nodes.items()}
    report = {'found': {str(d): s for d, s in merged.items() if s['nodes'] or s['topics'] or s['services']},
              'published': {str(d): p for d, p in published.items()},
              'calls': {str(d): c for d, c in calls.items()},
              'domains': len(nodes), 'created_s': round(created_s, 2),
              'elapsed_s': round(time.monotonic() - START, 2)}
    print(json.dumps(report), flush=True)
    for executor in executors.values():
        executor.shutdown(timeout_sec=0.5)
    for node in nodes.values():
        context = node.context
        node.destroy_node()
        context.try_shutdown()


if __name__ == '__main__':
    main()
