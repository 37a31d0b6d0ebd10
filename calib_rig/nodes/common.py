"""What every node of the cell shares: QoS, parameters with ranges, diagnostics, stamps, main().

Kept small on purpose: it stands in for the parts of diagnostic_updater and
launch that the pip wheels do not ship.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import weakref
from collections.abc import Callable, Iterable
from dataclasses import fields, is_dataclass
from typing import Any

import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import (
    InvalidHandle,
    InvalidParameterValueException,
    ParameterException,
    ParameterUninitializedException,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from calib_rig.core.cell_config import CellConfig, load_cell_config
from calib_rig.core.errors import CalibRigError
from calib_rig.core.node_params import NODE_PARAMETERS, NodeParameter
from calib_rig.core.poll_phase import poll_shift_s
from calib_rig.process import end_with_runner
from calib_rig.topics import TOPIC_DIAGNOSTICS

# Sensor streams: best effort, keep last (REP-2003 sensor data); the IMU at 819.2 Hz
# needs a deeper queue than rclpy's 5 to ride out a scheduling hiccup.
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                        reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
# Results and state others must not miss: reliable; latched for late joiners.
RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                          reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# The motor state: reliable and transient-local with 5 s of history (50 Hz), so a subscriber that joins
# late (the recorder discovers topics once a second) still gets the leg transitions of the start. The
# readers ask for the same: a volatile reader gets nothing sent before it matched, and under load the
# reference model once matched 0.3 s into the first leg and lost those samples (not running, it thought).
MOTOR_STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=250,
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
assert qos_profile_sensor_data.reliability == SENSOR_QOS.reliability
# A node that reads a sensor stream in batches (PolledInputs): its own queue holds 5 s at 819.2 Hz, so a
# loaded machine that leaves it unscheduled for seconds loses nothing. Only the reader's depth differs.
SENSOR_INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=4096,
                              reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

# A reader that wants only the newest sample of a stream and whether one came (the interlock, the runner): the
# middleware keeps one, so each poll takes one message, not the hundreds that came since the last.
NEWEST_ONLY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

class StartupError(CalibRigError):
    """A node cannot start: a parameter, file or port is wrong. One line names it."""


def stamp_ns_from_seconds(stamp_s: float) -> int:
    """A stamp in seconds as header nanoseconds: whole seconds, then the fraction rounded to 1 ns."""
    sec = math.floor(stamp_s)
    return int(sec) * 1_000_000_000 + int(round((stamp_s - sec) * 1e9))


def stamp_from_seconds(stamp_s: float) -> TimeMsg:
    stamp = stamp_ns_from_seconds(stamp_s)
    return TimeMsg(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)


def stamp_ns(stamp: TimeMsg) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def declare_float(node: Node, name: str, default: float, *, low: float, high: float, description: str) -> float:
    descriptor = ParameterDescriptor(
        name=name, type=ParameterType.PARAMETER_DOUBLE, description=description,
        floating_point_range=[FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)])
    return float(_declare(node, name, float(default), descriptor, f'[{low}, {high}]'))


def declare_int(node: Node, name: str, default: int, *, low: int, high: int, description: str) -> int:
    descriptor = ParameterDescriptor(
        name=name, type=ParameterType.PARAMETER_INTEGER, description=description,
        integer_range=[IntegerRange(from_value=int(low), to_value=int(high), step=1)])
    return int(_declare(node, name, int(default), descriptor, f'[{low}, {high}]'))


def declare_str(node: Node, name: str, default: str, *, description: str,
                choices: Iterable[str] | None = None, read_only: bool = False) -> str:
    descriptor = ParameterDescriptor(name=name, type=ParameterType.PARAMETER_STRING, description=description,
                                     read_only=read_only)
    value = str(_declare(node, name, default, descriptor, 'a string'))
    if choices is not None and value not in choices:
        raise StartupError(f'{node.get_name()}: parameter {name} = {value!r} is not one of {sorted(choices)}')
    return value


def declare_bool(node: Node, name: str, default: bool, *, description: str) -> bool:
    descriptor = ParameterDescriptor(name=name, type=ParameterType.PARAMETER_BOOL, description=description)
    return bool(_declare(node, name, default, descriptor, 'true or false'))


def _declare(node: Node, name: str, default, descriptor: ParameterDescriptor, expected: str):
    try:
        return node.declare_parameter(name, default, descriptor).value
    except InvalidParameterValueException as exc:
        raise StartupError(f'{node.get_name()}: parameter {name} out of range {expected}: {exc}') from None
    except ParameterException as exc:  # wrong type in the params file, and friends
        raise StartupError(f'{node.get_name()}: parameter {name} is not {expected}: {exc}') from None


_PARAMETER_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
                    str: ParameterType.PARAMETER_STRING, bool: ParameterType.PARAMETER_BOOL,
                    list: ParameterType.PARAMETER_STRING_ARRAY}


def _descriptor(parameter: NodeParameter) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(name=parameter.name, type=_PARAMETER_TYPES[parameter.kind], read_only=True,
                                     description=parameter.description)
    if parameter.kind is float and parameter.low is not None and parameter.high is not None:
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(parameter.low),
                                                              to_value=float(parameter.high), step=0.0)]
    if parameter.kind is int and parameter.low is not None and parameter.high is not None:
        descriptor.integer_range = [IntegerRange(from_value=int(parameter.low), to_value=int(parameter.high), step=1)]
    if parameter.choices is not None:
        descriptor.additional_constraints = 'one of ' + ', '.join(parameter.choices)
    return descriptor


def declare_node_parameters(node: Node, parameters: Iterable[NodeParameter], values: dict, *,
                            overridable: bool = False) -> dict:
    """Declare each parameter (read-only, typed, ranged: core.node_params) with its validated value.

    The value is the cell configuration's; a different one given on the node's command line
    (``-p name:=value``) is refused: the params file is where the runner checks it, so two
    sources for one setting would let them disagree. ``overridable``: a tool run on its own
    (the recorder outside the cell), where the command line is the only source: the given
    value is checked against the table instead.
    """
    out = {}
    for parameter in parameters:
        wanted = values[parameter.name]
        initial = Parameter.Type.STRING_ARRAY if parameter.kind is list and not wanted else wanted
        try:
            node.declare_parameter(parameter.name, initial, _descriptor(parameter))
            value = node.get_parameter(parameter.name).value
        except ParameterUninitializedException:
            value = []
        except (InvalidParameterValueException, ParameterException) as exc:
            raise StartupError(f'{node.get_name()}: parameter {parameter.name}: {exc}') from None
        value = list(value) if parameter.kind is list else value
        if overridable:
            try:
                value = parameter.check(value, where=f'{node.get_name()}: parameter {parameter.name}')
            except CalibRigError as exc:
                raise StartupError(str(exc)) from None
        elif value != wanted:
            raise StartupError(f'{node.get_name()}: parameter {parameter.name} = {value!r} on the command line, but '
                               f'the cell configuration says {wanted!r}: set it in the params file (--params)')
        out[parameter.name] = value
    return out


def node_configuration(node: Node) -> tuple[CellConfig, dict]:
    """The run's cell configuration (parameter ``cell_config_file``) and this node's own parameters."""
    name = node.get_name()
    path = declare_str(node, 'cell_config_file', '', read_only=True,
                       description='the run\'s cell_config.yaml, written by the runner (core.cell_config)')
    if not path:
        raise StartupError(f'{name}: parameter cell_config_file is empty: the runner writes the run\'s '
                           'cell_config.yaml and passes it (scripts/run_cell.sh)')
    try:
        config = load_cell_config(path)
    except CalibRigError as exc:
        raise StartupError(f'{name}: {exc}') from None
    params = declare_node_parameters(node, NODE_PARAMETERS[name], dict(config.nodes[name]))
    refuse_parameter_changes(node)
    return config, params


def refuse_parameter_changes(node: Node) -> None:
    """Every parameter of a running cell node stays as it started, ``use_sim_time`` included.

    Read-only descriptors cover the node's own parameters; this callback also refuses the ones
    rclpy declares (use_sim_time: switched on, it stops every timer of the node until /clock
    comes, the interlock's included). A value given at start (``-p use_sim_time:=true`` for a
    played bag) is set before this, so it still works.
    """
    from rcl_interfaces.msg import SetParametersResult

    def refuse(parameters):
        # Declaring a new one (a run-specific parameter after this) passes; changing one never does.
        changed = [p.name for p in parameters if node.has_parameter(p.name)]
        if not changed:
            return SetParametersResult(successful=True)
        return SetParametersResult(successful=False, reason=f'{node.get_name()}: parameters are fixed while the '
                                                            f'cell runs ({", ".join(changed)})')

    node.add_on_set_parameters_callback(refuse)


def device_configuration(config: CellConfig):
    """(Sampling, Ports) of the run, or StartupError: a driver needs both."""
    try:
        return config.require_devices()
    except CalibRigError as exc:
        raise StartupError(str(exc)) from None


def key_values(**items) -> list[KeyValue]:
    return [KeyValue(key=key, value=_format_value(value)) for key, value in items.items()]


def _format_value(value) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def stats_key_values(stats) -> list[KeyValue]:
    """Every field of a stats dataclass as diagnostics key/values."""
    if not is_dataclass(stats):
        return []
    return key_values(**{f.name: getattr(stats, f.name) for f in fields(stats)})


class Diagnostics:
    """A one-status diagnostic_updater: ``update(level, message, kv)``; published by a timer."""

    def __init__(self, node: Node, *, hardware_id: str, period_s: float = 1.0,
                 collect: Callable[[], tuple[int, str, list[KeyValue]]]):
        self._node = node
        self._hardware_id = hardware_id
        self._collect = collect
        self._publisher = node.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, RELIABLE_QOS)
        self._timer = node.create_timer(period_s, self.publish)
        namespace = node.get_namespace().rstrip('/')
        self.name = f'{namespace}/{node.get_name()}'.lstrip('/') if namespace else node.get_name()

    def force_update(self) -> None:
        """Publish now, not at the next period (diagnostic_updater's force_update): for a fault that the
        bag must hold even when the run is ended within the period (a foreign publisher)."""
        self.publish()

    def publish(self) -> None:
        level, message, values = self._collect()
        status = DiagnosticStatus(level=bytes([level]), name=self.name, message=message,
                                  hardware_id=self._hardware_id, values=values)
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(array)


OK, WARN, ERROR, STALE = (int.from_bytes(level, 'little') for level in (
    DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE))


def create_batched_subscription(node: Node, msg_type, topic: str, callback: Callable, qos, *,
                                raw: bool = False, batch: int = 100):
    """``node.create_subscription``, whose callback also takes what is already queued (up to ``batch``).

    rclpy's executor takes one message per subscription per wait and rebuilds its wait set in
    Python each time (~0.1-0.3 ms on this machine): a node that fell behind a 819.2 Hz stream
    paid that per message and did not catch up. Taking the queued messages in the same callback,
    as the executor's own take does (Subscription.handle.take_message), costs less than half per
    message when there is a backlog and changes nothing when there is none (bench/RESULTS.md).
    """
    subscription = None

    def on_message(msg) -> None:
        callback(msg)
        for _ in range(batch - 1):
            try:
                with subscription.handle:
                    taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            except InvalidHandle:  # destroyed meanwhile (shutdown)
                return
            if taken is None:
                return
            callback(taken[0])

    subscription = node.create_subscription(msg_type, topic, on_message, qos, raw=raw)
    return subscription


class NotByTheExecutor(CallbackGroup):
    """A callback group no executor serves: its subscriptions are read by a poll of their owner's alone
    (PolledInputs; the recorder's own poll, which needs each message's receive time).

    rclpy's executor leaves out of its wait set what ``can_execute`` refuses, so these
    subscriptions cost it nothing; their messages wait in the DDS reader's queue.
    """

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def holding(lock: Any, callback: Callable[..., Any]) -> Callable[..., Any]:
    """``callback`` run with ``lock`` held."""
    def run_locked(*args, **kwargs):
        with lock:
            return callback(*args, **kwargs)
    return run_locked


class SteadyLoop:
    """``work()`` every ``period_s`` of steady time on a thread of its own, holding ``lock``.

    What the polls off the executor (PolledInputs, the recorder) and the motor command's interlock
    share. The first call is at once; the calls keep a grid (time.monotonic: under use_sim_time
    it keeps going when /clock stops), and one that falls behind (a loaded machine) runs at once
    without a burst of catch-up calls. ``work`` returning False ends the loop. An exception ends
    it too: ``on_error(exc)`` is called (the interlock's emergency stop), and unless the node is
    shutting down (a publisher or handle gone under the call) the exception is re-raised on the
    executor's thread by a guard condition, where it ends spin() and the node exits saying why.
    """

    def __init__(self, node: Node, *, name: str, period_s: float, work: Callable[[], bool | None],
                 lock: Any = None, on_error: Callable[[BaseException], None] | None = None) -> None:
        self._node = node
        self.period_s = period_s
        self._work = work
        self._on_error = on_error
        self.lock = threading.RLock() if lock is None else lock
        self.error: BaseException | None = None
        # What ``work`` moves the next call by (s, negative: earlier), once: a poll's phase lock.
        self.shift_s = 0.0
        self._stop = threading.Event()
        self._failed = node.create_guard_condition(self._raise_if_failed)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def locked(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        """``callback`` holding ``lock``: for the node's executor callbacks that share state with ``work``."""
        return holding(self.lock, callback)

    def stop(self, timeout_s: float = 2.0) -> None:
        """End the loop and join it (not from the loop's own thread); idempotent."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def _run(self) -> None:
        next_s = time.monotonic()
        while not self._stop.is_set():
            try:
                with self.lock:
                    if self._work() is False:
                        return
            except BaseException as exc:  # noqa: BLE001 - re-raised on the executor's thread
                if self._on_error is not None:
                    self._on_error(exc)
                if self._stop.is_set() or not self._node.context.ok():
                    return
                self.error = exc
                self._failed.trigger()
                return
            next_s += self.period_s + self.shift_s
            self.shift_s = 0.0
            delay_s = next_s - time.monotonic()
            if delay_s < 0.0:
                next_s, delay_s = time.monotonic(), 0.0
            # time.sleep, not self._stop.wait: a timed Condition wait costs this VM ~1.5 times the CPU a
            # wakeup (bench/wakeup_costs.py: ~107 against ~66 µs); stop() waits at most one period more.
            time.sleep(delay_s)

    def _raise_if_failed(self) -> None:
        if self.error is not None:
            raise self.error


class PolledInputs:
    """Raw subscriptions read by a thread of their own: everything queued at once, handed over as a list of bytes.

    rclpy's executor wakes once per message or timer and rebuilds its wait set in Python each
    time: a node with a 5 ms poll timer and nothing to read costs 20 % of a core on this machine,
    the same poll from a thread that sleeps costs 3 % (bench/RESULTS.md, "Polls off the executor").
    So the poll is not the executor's: ``start()`` begins a thread that reads every topic every
    ``period_s`` (steady time: under use_sim_time it keeps going when /clock stops) and calls each
    ``on_batch`` there, which lets the node decode (core CDR offsets, bag.fields) and filter in bulk.
    The delay it adds is at most ``period_s``. Within a poll, topics are read in the order added.

    The callbacks run on the poll thread, the node's timers and services on the executor's: a node
    whose executor callbacks touch what the batches change wraps them in ``locked(callback)``, which
    holds ``lock`` as each poll does. An exception in a batch callback stops the polling and is
    re-raised on the executor's thread (a guard condition), where it ends spin() and the node exits
    saying why, as it did when the executor ran the poll.

    ``after_poll``: called at the end of each poll that took anything, under the lock: a node whose
    work depends on all its inputs together (the reference model's drain, the estimator's filter
    update) does it there once per poll, not once per input.

    ``period_s`` None: no thread, the owner calls poll() (the motor command's interlock loop; the
    gateway's executor timer, see nodes.gateway).

    ``add(..., phase_lock=True)`` on the input whose arrival makes the node's work decidable (the
    reference model's encoder stream, the estimator's references): each poll that took from it
    moves the next one towards ``core.poll_phase.TARGET_LAG_S`` after that stream's newest
    message (its DDS reception stamp), so a stream that comes in bursts is read just after each
    burst instead of up to a period later. The poll's rate stays within ±25 % of ``period_s``.
    """

    # A poll takes at most this many messages per topic (what is left waits for the next poll).
    MAX_BATCH = 4096

    def __init__(self, node: Node, *, period_s: float | None,
                 after_poll: Callable[[], None] | None = None) -> None:
        self._node = node
        self._after_poll = after_poll
        self._group = NotByTheExecutor()
        self._inputs: list[tuple[Any, Callable[[list[bytes]], None]]] = []
        self.period_s = period_s
        self.polls = 0
        self.taken = 0
        self._phase_source: Any = None
        self.phase_lag_s: float | None = None   # the newest lock-stream message's age at the last poll that saw one
        self._loop = (SteadyLoop(node, name=f'{node.get_name()}-poll', period_s=period_s, work=self.poll)
                      if period_s is not None else None)
        self.lock = self._loop.lock if self._loop is not None else threading.RLock()
        self._started = False
        _POLLED_INPUTS.setdefault(node, []).append(self)

    @property
    def error(self) -> BaseException | None:
        """What ended the poll thread, re-raised on the executor's thread."""
        return None if self._loop is None else self._loop.error

    def add(self, msg_type, topic: str, on_batch: Callable[[list[bytes]], None], qos=SENSOR_INPUT_QOS, *,
            phase_lock: bool = False):
        if phase_lock and (self._loop is None or self._phase_source is not None):
            raise ValueError('PolledInputs.add(phase_lock=True): needs a poll period and one input only')
        subscription = self._node.create_subscription(msg_type, topic, _never_called, qos, raw=True,
                                                      callback_group=self._group)
        if phase_lock:
            self._phase_source = subscription
        with self.lock:   # a new list, never changed in place: a running poll keeps the one it has
            self._inputs = [*self._inputs, (subscription, on_batch)]
        return subscription

    def remove(self, subscription) -> None:
        """Stop reading ``subscription`` and destroy it (what it still holds is dropped)."""
        with self.lock:
            self._inputs = [item for item in self._inputs if item[0] is not subscription]
        self._node.destroy_subscription(subscription)

    def start(self) -> None:
        """Begin polling; call it once the node has everything its batch callbacks use."""
        if self._loop is None or self._started:
            raise RuntimeError('PolledInputs.start(): no period, or started already')
        self._started = True
        self._loop.start()

    @property
    def phase_lag_value(self) -> str | float:
        """phase_lag_s for the diagnostics: s, or 'not yet' before the lock stream's first message."""
        return 'not yet' if self.phase_lag_s is None else round(self.phase_lag_s, 6)

    def locked(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        """``callback`` holding ``lock``: for the node's executor callbacks that share state with the batches."""
        return holding(self.lock, callback)

    def stop(self, timeout_s: float = 2.0) -> None:
        if self._loop is not None:
            self._loop.stop(timeout_s)

    def poll(self) -> None:
        self.polls += 1
        taken_before = self.taken
        began_ns = time.time_ns() if self._phase_source is not None else 0   # the reception stamps' clock
        newest_ns = 0
        for subscription, on_batch in self._inputs:
            batch: list[bytes] = []
            try:
                with subscription.handle:
                    take = subscription.handle.take_message
                    while len(batch) < self.MAX_BATCH:
                        taken = take(subscription.msg_type, True)
                        if taken is None:
                            break
                        batch.append(taken[0])
                        info = taken[1]
            except InvalidHandle:   # destroyed meanwhile (shutdown)
                return
            if batch and subscription is self._phase_source:
                newest_ns = info['received_timestamp']
            if batch:
                self.taken += len(batch)
                on_batch(batch)
        if self._after_poll is not None and self.taken > taken_before:
            self._after_poll()
        if newest_ns > 0 and self._loop is not None:   # 0: the middleware gave no reception stamp
            self.phase_lag_s = (began_ns - newest_ns) * 1e-9
            self._loop.shift_s = poll_shift_s(self.phase_lag_s, period_s=self._loop.period_s)


# Each node's PolledInputs, so that run_node stops their threads before the node is destroyed.
_POLLED_INPUTS: weakref.WeakKeyDictionary[Node, list[PolledInputs]] = weakref.WeakKeyDictionary()


def stop_polled_inputs(node: Node) -> None:
    for inputs in _POLLED_INPUTS.get(node, ()):
        inputs.stop()


def _never_called(_msg) -> None:
    raise AssertionError('a PolledInputs subscription was served by an executor')


def run_node(node_factory: Callable[[], Node], args=None, *, spin: Callable[[Node], None] | None = None) -> int:
    """main() of every node: init, build, spin, clean shutdown in finally; one line on a startup error.

    Exit status: 0 after a clean stop (Ctrl-C, SIGTERM, or the node asking to finish),
    2 on a startup error (bad parameter, file, port), 1 when the node failed while running.
    """
    end_with_runner()
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        node = node_factory()
        if spin is None:
            rclpy.spin(node)
        else:
            spin(node)
        status = getattr(node, 'exit_status', 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        status = getattr(node, 'exit_status', 0) if node is not None else 0
    except StartupError as exc:
        print(f'error: {exc}', file=sys.stderr, flush=True)
        status = 2
    except CalibRigError as exc:
        print(f'error: {type(exc).__name__}: {exc}', file=sys.stderr, flush=True)
        status = 2 if node is None else 1
    finally:
        if node is not None:
            stop_polled_inputs(node)
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status


class PublisherGuard:
    """Each control-relevant topic has one publisher; a second one is a foreign participant, named.

    Inside the cell's private domain every stream has exactly one writer (the driver, the model,
    the motor node, or a player replaying a bag). A second writer on the same topic (a local
    process gone wrong, a copy of the samples 1 ms later) is found from the graph every
    ``period_s`` and reported once per topic to ``on_foreign(topic, ['/ns/node', ...])``.
    """

    def __init__(self, node: Node, topics: Iterable[str], *, on_foreign: Callable[[str, list[str]], None],
                 period_s: float = 0.5) -> None:
        self._node = node
        self._topics = [node.resolve_topic_name(t) for t in topics]
        self._on_foreign = on_foreign
        self.foreign: dict[str, list[str]] = {}
        self._unnamed: dict[str, int] = {}
        node.create_timer(period_s, self.check)

    # A writer's node name reaches the graph a little after the writer itself: wait this many checks for it.
    NAME_WAIT_CHECKS = 3

    def check(self) -> None:
        for topic in self._topics:
            if topic in self.foreign:
                continue
            writers = self._node.get_publishers_info_by_topic(topic)
            if len(writers) <= 1:
                self._unnamed.pop(topic, None)
                continue
            unknown = [w for w in writers if w.node_name == '_NODE_NAME_UNKNOWN_']
            if unknown:
                self._unnamed[topic] = self._unnamed.get(topic, 0) + 1
                if self._unnamed[topic] < self.NAME_WAIT_CHECKS:
                    continue
            names = sorted(f'{w.node_namespace.rstrip("/")}/{w.node_name}' if w.node_name != '_NODE_NAME_UNKNOWN_'
                           else f'an unnamed participant (writer {bytes(w.endpoint_gid[:8]).hex()})'
                           for w in writers)
            self.foreign[topic] = names
            self._on_foreign(topic, names)

    @property
    def summary(self) -> str:
        return '; '.join(f'{len(names)} publishers on {topic} ({", ".join(names)})'
                         for topic, names in self.foreign.items())


class StreamReader:
    """Reads a stream driver on a thread of its own and hands each batch of samples on, from another.

    The reading thread only reads: it keeps the serial port drained (a pty holds ~4 KiB, 0.15 s at
    819.2 Hz) even while a publish blocks, which a DDS writer does for up to a second when a peer is
    killed mid-write. A second thread takes the batches in order and publishes them (rclpy's publish
    is thread-safe). A device error stops the reading and is kept; ``raise_if_failed`` re-raises it
    on the executor's thread, where it ends spin() and the node exits saying why.
    """

    def __init__(self, *, read: Callable[[float], list], on_samples: Callable[[list], None],
                 name: str, poll_s: float = 0.05):
        import queue
        self._read = read
        self._on_samples = on_samples
        self._poll_s = poll_s
        self._stop = threading.Event()
        self._batches: queue.SimpleQueue[list | None] = queue.SimpleQueue()
        self.error: BaseException | None = None
        self.last_sample_monotonic_s: float | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._publisher = threading.Thread(target=self._publish, name=f'{name}-publish', daemon=True)
        self._publisher.start()
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    samples = self._read(self._poll_s)
                except BaseException as exc:  # noqa: BLE001 - kept and re-raised on the node's thread
                    self.error = exc
                    return
                if samples:
                    self.last_sample_monotonic_s = time.monotonic()
                    self._batches.put(samples)
        finally:
            self._batches.put(None)   # the publisher ends after the last batch

    def _publish(self) -> None:
        while True:
            samples = self._batches.get()
            if samples is None:
                return
            try:
                self._on_samples(samples)
            except BaseException as exc:  # noqa: BLE001
                if rclpy.ok() and self.error is None:
                    self.error = exc
                self._stop.set()
                return   # else: shutting down (Ctrl-C reached rclpy first); nothing to report

    def raise_if_failed(self) -> None:
        if self.error is not None:
            raise self.error

    def stop(self, timeout_s: float = 1.0) -> None:
        self._stop.set()
        self._thread.join(timeout_s)
        self._publisher.join(timeout_s)

def message_class(msgtype: str):
    """The Python class of a ROS message type name (``sensor_msgs/msg/Imu`` → ``sensor_msgs.msg.Imu``).

    For the nodes that move serialized bytes of any type (the recorder subscribes raw, the player
    publishes raw) but still need the class for the middleware's type support. ImportError,
    AttributeError or ValueError (not ``package/kind/Name``) when it is not importable here.
    """
    import importlib
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)
