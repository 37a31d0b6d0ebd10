"""The cell's only door to the factory network: a read-only republisher between two DDS domains.

Two domains
-----------
* The private domain (the process's ``ROS_DOMAIN_ID``, or ``--private-domain``) carries the cell:
  drivers, motor interlock, estimator, recorder and the runner's monitor. Every rclpy node on it
  serves parameter services (``set_parameters`` on ``use_sim_time`` and the rest) and some take
  commands, none asks who is calling, and the wheels have no SROS2 (no DDS Security plugins in
  this Fast DDS build) to ask for them. So nothing off this host may even discover it.
* The factory domain (``--factory-domain``, default 0: ROS's default, so an integrator's
  untouched setup hears the cell) is where other hosts subscribe. Discovery there is SUBNET, over
  Fast DDS's default transports (``--factory-transports``; ``ROS_STATIC_PEERS`` as the process has it).

The gateway is one process with one rclpy Context per domain. On the private one it subscribes
(raw CDR bytes, no deserialization) to the fixed list ``calib_rig.topics.GATEWAY_TOPICS`` under
the cell's namespace, and reads them every 10 ms in one batch per topic (``nodes.common.PolledInputs``:
no executor wakeup per message; a message crosses at most that much later; every 50 ms while no stream
is read, below); on the factory one it
publishes the same bytes under the same names, types and QoS (sensor data best effort for the
streams, reliable for states and diagnostics, reliable and transient local for ``calibration/result``
so a late integrator still gets the last result, and for ``/tf_static``, tf2's static QoS, so a late
tf2 listener still gets ``table`` → ``imu_link``). The streams (QoS kind ``sensor``: the IMU, the
reference, the encoder) are read on the private side only while the factory side has a subscriber to
them, checked every 0.5 s (``DEMAND_CHECK_PERIOD_S``): a private reader of an 819.2 Hz stream costs
Fast DDS's delivery on both ends whether or not anyone hears the result (topic_tools' lazy relay).
A topic of ``GATEWAY_OPTIONAL_TOPICS`` whose type is not importable here (``/tf_static`` without
``tf2_msgs``: scripts/setup.sh builds it where no real one is installed) is left out, said on the
startup line and in the diagnostics; any other topic's type missing is a startup error.

What the factory side exposes, and what it does not
---------------------------------------------------
Exposed: one node, ``<namespace>/gateway``, with exactly the publishers of ``GATEWAY_TOPICS``
(``/diagnostics`` stays global, REP-107; its statuses carry the cell's namespace, and one of them
is the gateway's own with a count per forwarded topic; ``/tf_static`` stays global, as tf2 has it).
Anyone on the factory network can read them: that is the point, and there is no confidentiality.

Not exposed: no subscription (nothing published on the factory domain can reach the cell), no
service and no client: the node is made with ``start_parameter_services=False`` (no
``~/set_parameters`` and friends), ``start_type_description_service=False`` (no
``~/get_type_description``), ``enable_rosout=False`` (no ``/rosout`` publisher), and its
``/parameter_events`` publisher, which rclpy always makes, is destroyed. Besides DDS's own discovery
endpoints, the one reader the factory participant has is rmw's hidden ``ros_discovery_info`` (every
ROS participant has it); what arrives there only feeds that context's graph cache, which the gateway
never reads and which no path links to the private context. The test
``test/graph/test_gateway.py`` checks this surface from a third participant with the graph API.

Giving each context its own domain and discovery range (rclpy 7.1 / rcl 9.2 / rmw_fastrtps 8.4 /
Fast DDS 2.14, as installed from the wheels; each point below was checked on this machine)
------------------------------------------------------------------------------------------
* Domain: ``rclpy.init(context=ctx, domain_id=N)``; ``ctx.get_domain_id()`` reports it.
* Discovery range: rclpy exposes no InitOptions / discovery options to Python. rcl reads
  ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (and ``ROS_STATIC_PEERS``) from the environment in rcl_init,
  i.e. at each ``rclpy.init(context=...)``; changing the variable afterwards does not change that
  context (seen with ``ss -ulpn``: a LOCALHOST context opens no socket on its domain's multicast
  port 7400+250*d, a SUBNET one in the same process does).
* Transports: Fast DDS reads ``FASTDDS_BUILTIN_TRANSPORTS`` when the participant is made, which
  is at the first Node of a context (rmw_create_node), not at rclpy.init.
So the gateway sets those variables around each context's init and first node and restores the
process's environment afterwards (``_environment``).

Why shared memory, not only LOCALHOST, on the private side
----------------------------------------------------------
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` in rmw_fastrtps only stops a participant listening on
multicast and sends its announcements to 127.0.0.1. Its sockets stay bound to every interface and
its announced locators carry the host's addresses, so a participant on another host told the cell
host's address (``ROS_STATIC_PEERS=<address>``) and the domain id discovers the private nodes, calls
their services and publishes into them, and the gateway forwards the forgeries. test_gateway.py
shows it across two network namespaces (``test_across_hosts_localhost_discovery_alone_lets_...``).
Hence the default ``--private-transport shm``: the private participant uses Fast DDS's
shared-memory transport only (``FASTDDS_BUILTIN_TRANSPORTS=SHM``), has no UDP socket at all
(verified: ``ss`` lists none for it) and discovers over shared memory, which does not leave the
host. Its range is SYSTEM_DEFAULT, because rmw's LOCALHOST setting adds a UDP locator and a
127.0.0.1 peer that bring the UDP transport back (verified), and SYSTEM_DEFAULT also ignores
``ROS_STATIC_PEERS``. Such a participant does not discover one started with only
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (verified), so every process of the cell on the private
domain (nodes, recorder, the runner's monitor) needs the same environment,
``calib_rig.process.private_environment("shm")``. ``--private-transport localhost`` (LOCALHOST, default transports)
works with such LOCALHOST-only nodes, with the weakness above.

How a hostile participant is kept out (no SROS2 here: no authentication, no encryption)
---------------------------------------------------------------------------------------
1. Domain: the cell is on a domain of its own, never the factory domain (the gateway refuses to
   start with both the same).
2. Transport: the private domain exists only in this host's shared memory; no packet from the
   network reaches a private participant, whatever domain id or address an attacker tries.
3. One-way process: the gateway is the only participant on both domains, and on the factory one
   it only publishes; it takes no input there at all.
What remains: anyone on the factory network can read the forwarded topics, can publish look-alike
messages on the same names on the factory domain (integrators cannot authenticate the gateway),
and can load the gateway's factory participant with discovery traffic. Anyone who can run a
process on the cell host can join the private domain: the host's own access control is that line.

The private domain id
---------------------
The runner should claim a free one on this host with ``calib_rig.process.claim_ros_domain()``
(1..100, an exclusive lock per id, never 0, so never the default factory domain), hold it for
the run, and give it as ``ROS_DOMAIN_ID`` to every cell process and to the gateway. With the
shared-memory transport the id only has to be unique on this host, which is exactly the scope of
that claim.

Usage: ``calib_rig_gateway --namespace /cell --factory-domain 0`` (private domain from
ROS_DOMAIN_ID). Exit status: 0 after a clean stop (Ctrl-C, SIGINT or SIGTERM), 2 on a startup error.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.exceptions import InvalidNamespaceException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer

from calib_rig.nodes.common import (
    LATCHED_QOS,
    OK,
    RELIABLE_QOS,
    SENSOR_INPUT_QOS,
    SENSOR_QOS,
    WARN,
    Diagnostics,
    PolledInputs,
    StartupError,
    key_values,
    message_class,
)
from calib_rig.process import DDS_PROFILES_ENV, PRIVATE_ENVIRONMENTS, end_with_runner, stop_on_signals
from calib_rig.topics import GATEWAY_OPTIONAL_TOPICS, GATEWAY_TOPICS, gateway_topics

NODE_NAME = 'gateway'
DEFAULT_NAMESPACE = '/cell'
DEFAULT_FACTORY_DOMAIN = 0
MAX_DOMAIN_ID = 232     # the largest id Fast DDS's default port mapping allows (ports < 65536)

QOS_BY_KIND = {'sensor': SENSOR_QOS, 'reliable': RELIABLE_QOS, 'latched': LATCHED_QOS}
# What the private side requests: the same, but a sensor stream's reader queue is PolledInputs' deeper one
# (it is read in batches; only the depth differs, which matching ignores).
REQUEST_QOS_BY_KIND = QOS_BY_KIND | {'sensor': SENSOR_INPUT_QOS}
# The private side's subscriptions are read every POLL_PERIOD_S in one batch per topic (PolledInputs), not
# woken per message by the executor (~0.1-0.3 ms of Python each: at 819.2 Hz on three streams that was most
# of the gateway's CPU). A forwarded message is that much later at most: 10 ms, about 8 IMU samples.
POLL_PERIOD_S = 0.01
# While no stream is read (nobody on the factory side wants one), the states, the result and the diagnostics
# are read this often: each executor timer wakeup costs ~0.7 ms of Python (a 100 Hz timer alone is 7 % of a
# core, bench/RESULTS.md), and 50 ms is 4 ErrorStates at 819.2 Hz in a reader queue of 50 (RELIABLE_QOS).
STATES_POLL_PERIOD_S = 0.05
# A stream (QoS kind 'sensor': the IMU, the reference, the encoder) is read on the private side only while
# someone on the factory domain subscribes to it, checked this often: each private reader of an 819.2 Hz
# stream costs its writer and the gateway ~4.5 % of a core in Fast DDS's delivery alone, whether or not
# its messages go anywhere (bench/RESULTS.md). A new factory subscriber hears the stream from at most this
# much after it matched (a best-effort stream has no history to give it anyway); the states, the result,
# the diagnostics and /tf_static are always forwarded, the latched ones need it.
DEMAND_CHECK_PERIOD_S = 0.5
ON_DEMAND_KINDS = frozenset({'sensor'})

PRIVATE_TRANSPORTS = tuple(PRIVATE_ENVIRONMENTS)
# The factory side: discovery across the subnet, over --factory-transports; static peers as the process has them.
FACTORY_TRANSPORTS = ('DEFAULT', 'UDPv4', 'SHM', 'LARGE_DATA')   # Fast DDS's names (SHM: a test on one host)


@contextmanager
def _environment(overrides: Mapping[str, str | None]) -> Iterator[None]:
    """The process's environment with ``overrides`` while rcl and Fast DDS read it; restored after."""
    saved = {key: os.environ.get(key) for key in overrides}
    try:
        for key, value in overrides.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _check_domain(domain: int, what: str) -> int:
    if not 0 <= domain <= MAX_DOMAIN_ID:
        raise StartupError(f'gateway: {what} domain {domain} is outside 0..{MAX_DOMAIN_ID}')
    return domain


@dataclass
class _OnDemandStream:
    """A stream forwarded only while the factory side wants it: its private subscription while it is read."""

    factory_publisher: Any
    msg_class: Any
    qos: Any
    subscription: Any = None


class Gateway:
    """One private context that subscribes, one factory context that publishes, the bytes passed on unchanged."""

    def __init__(self, *, namespace: str = DEFAULT_NAMESPACE, private_domain: int,
                 factory_domain: int = DEFAULT_FACTORY_DOMAIN, private_transport: str = 'shm',
                 factory_transports: str = 'DEFAULT', topics: Iterable[tuple[str, str, str]] = GATEWAY_TOPICS,
                 optional: Iterable[str] = GATEWAY_OPTIONAL_TOPICS):
        _check_domain(private_domain, 'private')
        _check_domain(factory_domain, 'factory')
        if private_domain == factory_domain:
            raise StartupError(f'gateway: the private domain and the factory domain are both {factory_domain}: '
                               'the cell must be on a domain of its own (ROS_DOMAIN_ID or --private-domain)')
        if private_transport not in PRIVATE_ENVIRONMENTS:
            raise StartupError(f'gateway: private transport {private_transport!r} is not one of {PRIVATE_TRANSPORTS}')
        if factory_transports not in FACTORY_TRANSPORTS:
            raise StartupError(f'gateway: factory transports {factory_transports!r} are not one of '
                               f'{FACTORY_TRANSPORTS}')
        self.namespace = '/' + namespace.strip('/')
        self.private_domain = private_domain
        self.factory_domain = factory_domain
        self.private_transport = private_transport
        topics, optional = tuple(topics), frozenset(optional)
        classes = {}
        # Topic -> why it is not forwarded: an optional topic whose type is not importable here.
        self.not_forwarded: dict[str, str] = {}
        for topic, msgtype, kind in topics:
            if kind not in QOS_BY_KIND:
                raise StartupError(f'gateway: {topic}: QoS kind {kind!r} is not one of {sorted(QOS_BY_KIND)}')
            try:
                classes[topic] = message_class(msgtype)
            except (ImportError, AttributeError, ValueError) as exc:
                if topic not in optional:
                    raise StartupError(f'gateway: {topic}: message type {msgtype} is not importable here: '
                                       f'{exc}') from None
                self.not_forwarded[topic] = f'{msgtype} is not importable here ({exc})'
        topics = tuple(item for item in topics if item[0] in classes)
        self.forwarded = {topic: 0 for topic, _, _ in topics}
        # The streams forwarded on demand (_follow_demand), by topic.
        self._on_demand: dict[str, _OnDemandStream] = {}
        self.private_context = Context()
        self.factory_context = Context()
        self.private_node: Node | None = None
        self.factory_node: Node | None = None
        no_type_description = [Parameter('start_type_description_service', value=False)]
        try:
            # Without the private domain's profile file: Fast DDS would make the factory participant by it
            # too (one default profile per process), shared memory only. The private side then has the
            # builtin queues: a stall of the gateway may cost the factory a few best-effort samples, never
            # the cell's record (the recorder has its own).
            with _environment({**PRIVATE_ENVIRONMENTS[private_transport], DDS_PROFILES_ENV: None}):
                rclpy.init(args=[], context=self.private_context, domain_id=private_domain)
                self.private_node = Node(NODE_NAME, namespace=self.namespace, context=self.private_context,
                                         start_parameter_services=False, parameter_overrides=no_type_description)
            factory_side = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'FASTDDS_BUILTIN_TRANSPORTS': factory_transports}
            with _environment(factory_side):
                rclpy.init(args=[], context=self.factory_context, domain_id=factory_domain)
                self.factory_node = Node(NODE_NAME, namespace=self.namespace, context=self.factory_context,
                                         start_parameter_services=False, enable_rosout=False,
                                         parameter_overrides=no_type_description)
        except InvalidNamespaceException as exc:
            self.close()
            raise StartupError(f'gateway: namespace {namespace!r} is not valid: {exc}') from None
        except BaseException:
            self.close()
            raise
        # rclpy makes a /parameter_events publisher for every node; the factory side publishes only the list.
        self.factory_node.destroy_publisher(self.factory_node._parameter_event_publisher)
        # Every topic is polled, the latched and reliable ones too (their rates are low, a poll that finds
        # nothing costs one take per topic; and the executor then waits on two timers only). The timer is
        # the private node's, which the executor below spins; the factory node is never spun (it only publishes).
        # Polled by the private executor's timer (PolledInputs without a thread of its own): with the poll on
        # a thread the two-host tests' factory listener sometimes did not end within 30 s of SIGINT (4 runs
        # of 6; not understood yet), so the gateway keeps the executor's timer: ~7 % of a core at 10 ms, ~1.5 % at
        # STATES_POLL_PERIOD_S, which is what it runs at while no factory subscriber wants a stream (_follow_demand).
        self.inputs = PolledInputs(self.private_node, period_s=None)
        self._poll_timer: Timer | None = None
        for topic, _msgtype, kind in topics:
            publisher = self.factory_node.create_publisher(classes[topic], topic, QOS_BY_KIND[kind])
            if kind in ON_DEMAND_KINDS:
                self._on_demand[topic] = _OnDemandStream(publisher, classes[topic], REQUEST_QOS_BY_KIND[kind])
            else:
                self.inputs.add(classes[topic], topic, self._forwarder(topic, publisher.publish),
                                qos=REQUEST_QOS_BY_KIND[kind])
        # On the executor's thread, as the poll: a subscription is never added or destroyed mid-poll.
        self.private_node.create_timer(DEMAND_CHECK_PERIOD_S, self._follow_demand,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._follow_demand()
        self.diagnostics = Diagnostics(self.private_node, hardware_id='gateway', collect=self._status)
        self.executor = SingleThreadedExecutor(context=self.private_context)
        self.executor.add_node(self.private_node)

    def _forwarder(self, topic: str, publish: Callable[[bytes], None]) -> Callable[[list[bytes]], None]:
        forwarded = self.forwarded

        def forward(batch: list[bytes]) -> None:
            for data in batch:
                publish(data)
                forwarded[topic] += 1   # per message: a publish that raises leaves the count of those that went
        return forward

    def _follow_demand(self) -> None:
        """Each on-demand stream read on the private side exactly while the factory side has a subscriber."""
        for topic, stream in self._on_demand.items():
            wanted = stream.factory_publisher.get_subscription_count() > 0
            if wanted and stream.subscription is None:
                stream.subscription = self.inputs.add(stream.msg_class, topic,
                                                      self._forwarder(topic, stream.factory_publisher.publish),
                                                      qos=stream.qos)
            elif not wanted and stream.subscription is not None:
                self.inputs.remove(stream.subscription)
                stream.subscription = None
        period_s = POLL_PERIOD_S if any(self.on_demand_topics().values()) else STATES_POLL_PERIOD_S
        node = self.private_node
        assert node is not None, 'the private node exists from __init__ on'
        if self._poll_timer is None or self._poll_timer.timer_period_ns != round(period_s * 1e9):
            if self._poll_timer is not None:
                node.destroy_timer(self._poll_timer)
            self._poll_timer = node.create_timer(period_s, self.inputs.poll,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def poll_period_s(self) -> float:
        """How often the private side is read now: POLL_PERIOD_S while a stream is, else STATES_POLL_PERIOD_S."""
        assert self._poll_timer is not None
        return self._poll_timer.timer_period_ns * 1e-9

    def on_demand_topics(self) -> dict[str, bool]:
        """Each on-demand stream: whether it is being read (a factory subscriber wants it) now."""
        return {topic: stream.subscription is not None for topic, stream in self._on_demand.items()}

    def _status(self):
        # A topic nobody in the cell offers (imu/data without the correction node) is not a fault, nor is an
        # on-demand stream nobody on the factory side wants; one that is offered and wanted but never arrives is.
        reading = self.on_demand_topics()
        idle = [topic for topic, count in self.forwarded.items()
                if count == 0 and reading.get(topic, True) and self.private_node.count_publishers(topic) > 0]
        level, message = (OK, 'forwarding') if not idle else (WARN, f'nothing yet on {len(idle)} offered topic(s): '
                                                                     f'{", ".join(sorted(idle))}')
        counts = {f'forwarded {topic}': count for topic, count in self.forwarded.items()}
        counts |= {f'on demand {topic}': 'read: a factory subscriber' if read else 'not read: no factory subscriber'
                   for topic, read in reading.items()}
        counts |= {f'not forwarded {topic}': why for topic, why in self.not_forwarded.items()}
        return level, message, key_values(private_domain=self.private_domain, factory_domain=self.factory_domain,
                                          private_transport=self.private_transport, poll_period_s=self.poll_period_s,
                                          **counts)

    def spin(self, stop: threading.Event | None = None) -> None:
        """Forward until the private context shuts down or ``stop`` is set (process.stop_on_signals)."""
        while self.private_context.ok() and not (stop is not None and stop.is_set()):
            self.executor.spin_once(timeout_sec=0.2)

    def close(self) -> None:
        inputs = getattr(self, 'inputs', None)
        if inputs is not None:
            inputs.stop()
        executor = getattr(self, 'executor', None)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in (self.factory_node, self.private_node):
            if node is not None:
                node.destroy_node()
        self.factory_node = self.private_node = None
        for context in (self.factory_context, self.private_context):
            context.try_shutdown()


def _parse_args(argv):
    parser = argparse.ArgumentParser(
        prog='calib_rig_gateway',
        description='Republish the cell\'s read-only topics from its private domain onto the factory domain.')
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE, help='the cell\'s namespace (default: /cell)')
    parser.add_argument('--factory-domain', type=int, default=DEFAULT_FACTORY_DOMAIN,
                        help='ROS domain id of the factory network (default: 0)')
    parser.add_argument('--private-domain', type=int, default=None,
                        help='ROS domain id of the cell (default: ROS_DOMAIN_ID)')
    parser.add_argument('--private-transport', choices=PRIVATE_TRANSPORTS, default='shm',
                        help='shm (default): shared memory only, unreachable from the network; '
                             'localhost: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST over the default transports')
    parser.add_argument('--factory-transports', choices=FACTORY_TRANSPORTS, default='DEFAULT',
                        help='Fast DDS builtin transports of the factory side (default: DEFAULT, UDP and shared '
                             'memory); whatever FASTDDS_BUILTIN_TRANSPORTS the process has is not used')
    parser.add_argument('--sensors', default='',
                        help='a cell with several sensors: their ids, comma separated (each one\'s streams and '
                             'result are forwarded under <namespace>/<id>/)')
    return parser.parse_args(argv)


def main(argv=None) -> int:
    end_with_runner()
    args = _parse_args(sys.argv[1:] if argv is None else argv)
    gateway = None
    try:
        private_domain = args.private_domain
        if private_domain is None:
            value = os.environ.get('ROS_DOMAIN_ID', '')
            if not value.strip().isdigit():
                raise StartupError('gateway: no private domain: set ROS_DOMAIN_ID (the runner claims a free one) '
                                   'or give --private-domain')
            private_domain = int(value)
        # A custom context gets no rclpy signal handler: SIGINT and SIGTERM end the spin loop (SIGINT set
        # explicitly: a shell starts a background job with it ignored).
        stop = stop_on_signals()
        sensor_ids = tuple(s for s in args.sensors.split(',') if s)
        gateway = Gateway(namespace=args.namespace, private_domain=private_domain,
                          factory_domain=args.factory_domain, private_transport=args.private_transport,
                          factory_transports=args.factory_transports, topics=gateway_topics(sensor_ids))
        left_out = ''.join(f'; not forwarded: {topic}, {why}' for topic, why in gateway.not_forwarded.items())
        print(f'gateway: {gateway.namespace} private domain {private_domain} ({args.private_transport}) '
              f'-> factory domain {args.factory_domain}: {len(gateway.forwarded)} topics, '
              f'{len(gateway.on_demand_topics())} of them read while a factory subscriber wants them{left_out}',
              flush=True)
        gateway.spin(stop)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except StartupError as exc:
        print(f'error: {exc}', file=sys.stderr, flush=True)
        return 2
    finally:
        if gateway is not None:
            gateway.close()


if __name__ == '__main__':
    raise SystemExit(main())
