"""nodes.common.PolledInputs: the inputs read by a thread of their own, not by the executor (real rclpy, real DDS)."""

from __future__ import annotations

import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Int64

from calib_rig.nodes.common import PolledInputs, stop_polled_inputs

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


@pytest.fixture
def context(ros_domain_id):
    context = Context()
    rclpy.init(args=[], context=context, domain_id=ros_domain_id)
    yield context
    context.try_shutdown()


def _publish_until_matched(node: Node, topic: str, values: range, *, timeout_s: float = 10.0) -> None:
    publisher = node.create_publisher(Int64, topic, RELIABLE)
    deadline = time.monotonic() + timeout_s
    while publisher.get_subscription_count() == 0:
        assert time.monotonic() < deadline, 'the polled subscription never matched'
        time.sleep(0.01)
    for value in values:
        publisher.publish(Int64(data=value))


def test_every_message_reaches_the_poll_thread_in_order_and_after_poll_runs_once_per_poll(context):
    node = Node('polled_inputs_test', context=context)
    batches: list[tuple[str, list[int]]] = []
    after: list[int] = []
    lock_held_in_callback: list[bool] = []

    def on_batch(batch: list[bytes]) -> None:
        lock_held_in_callback.append(inputs.lock._is_owned())    # RLock: held by this thread
        batches.append((threading.current_thread().name, [deserialize_message(b, Int64).data for b in batch]))

    inputs = PolledInputs(node, period_s=0.005, after_poll=lambda: after.append(len(batches)))
    inputs.add(Int64, 'numbers', on_batch, qos=RELIABLE)
    inputs.start()
    try:
        _publish_until_matched(node, 'numbers', range(2000))
        deadline = time.monotonic() + 20.0
        while sum(len(b) for _, b in batches) < 2000 and time.monotonic() < deadline:
            time.sleep(0.01)
        values = [v for _, b in batches for v in b]
        assert values == list(range(2000))
        assert {name for name, _ in batches} == {'polled_inputs_test-poll'}     # not the test's thread
        assert all(lock_held_in_callback)
        # after_poll: once after each poll that took something, after its batches.
        assert after == list(range(1, len(batches) + 1))
        assert inputs.taken == 2000 and inputs.polls >= len(batches)
    finally:
        stop_polled_inputs(node)
        node.destroy_node()


def test_a_failing_batch_callback_ends_spin_with_its_error_and_polling_stops(context):
    node = Node('polled_inputs_fail', context=context)

    def on_batch(batch: list[bytes]) -> None:
        raise ValueError(f'bad batch of {len(batch)}')

    inputs = PolledInputs(node, period_s=0.005)
    inputs.add(Int64, 'numbers', on_batch, qos=RELIABLE)
    inputs.start()
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        _publish_until_matched(node, 'numbers', range(3))
        started = time.monotonic()
        with pytest.raises(ValueError, match='bad batch'):
            while time.monotonic() - started < 10.0:
                executor.spin_once(timeout_sec=0.1)
        assert time.monotonic() - started < 5.0
        polls = inputs.polls
        time.sleep(0.1)
        assert inputs.polls == polls          # the thread ended with the error
        assert isinstance(inputs.error, ValueError)
    finally:
        executor.shutdown()
        stop_polled_inputs(node)
        node.destroy_node()


def test_locked_executor_callbacks_never_run_during_a_poll(context):
    node = Node('polled_inputs_lock', context=context)
    inside = threading.Event()
    overlaps: list[bool] = []

    def slow_batch(batch: list[bytes]) -> None:
        inside.set()
        time.sleep(0.02)
        inside.clear()

    inputs = PolledInputs(node, period_s=0.001)
    inputs.add(Int64, 'numbers', slow_batch, qos=RELIABLE)
    check = inputs.locked(lambda: overlaps.append(inside.is_set()))
    inputs.start()
    try:
        _publish_until_matched(node, 'numbers', range(1))
        publisher = node.create_publisher(Int64, 'numbers', RELIABLE)
        for k in range(200):
            publisher.publish(Int64(data=k))
            check()
            time.sleep(0.001)
        assert len(overlaps) == 200 and not any(overlaps)
    finally:
        stop_polled_inputs(node)
        node.destroy_node()


def test_period_none_has_no_thread_and_refuses_start(context):
    node = Node('polled_inputs_manual', context=context)
    inputs = PolledInputs(node, period_s=None)
    with pytest.raises(RuntimeError):
        inputs.start()
    inputs.poll()            # the owner's call: nothing queued, nothing happens
    assert inputs.polls == 1 and inputs.taken == 0
    node.destroy_node()


def test_a_motor_state_reader_that_matches_late_still_gets_the_states_sent_before(context):
    # The reference model and the estimator read motor/state with MOTOR_STATE_QOS: matched 0.3 s into
    # the first leg (discovery on a loaded machine), a volatile reader lost that leg's RUNNING transition
    # and with it the samples before the next state. The writer's 5 s of history reach a late reader.
    from calib_rig.nodes.common import MOTOR_STATE_QOS
    from calib_rig_msgs.msg import MotorState
    writer_node = Node('motor_state_writer', context=context)
    reader_node = Node('motor_state_late_reader', context=context)
    publisher = writer_node.create_publisher(MotorState, 'motor/state', MOTOR_STATE_QOS)
    sent = [(MotorState.STATE_IDLE, 0), (MotorState.STATE_REMOUNT, 0), (MotorState.STATE_RUNNING, 0)]
    for state, leg in sent:
        publisher.publish(MotorState(state=state, leg_index=leg))
    received: list[tuple[int, int]] = []
    inputs = PolledInputs(reader_node, period_s=0.005)
    inputs.add(MotorState, 'motor/state',
               lambda batch: received.extend((m.state, m.leg_index) for m in
                                             (deserialize_message(b, MotorState) for b in batch)),
               qos=MOTOR_STATE_QOS)
    inputs.start()
    try:
        deadline = time.monotonic() + 20.0
        while len(received) < len(sent) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert received == sent
    finally:
        stop_polled_inputs(reader_node)
        reader_node.destroy_node()
        writer_node.destroy_node()
