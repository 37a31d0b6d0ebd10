"""The runner's ear on the cell: motor state, ErrorState and the latched result, and the stop request."""

from __future__ import annotations

import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from calib_rig.core.parameters import PARAMETER_NAMES
from calib_rig.core.spec import SensorSpec
from calib_rig.nodes.common import (
    LATCHED_QOS,
    MOTOR_STATE_QOS,
    NEWEST_ONLY_QOS,
    RELIABLE_QOS,
    PolledInputs,
    PublisherGuard,
)
from calib_rig.topics import (
    TOPIC_ERROR_STATE,
    TOPIC_IMU,
    TOPIC_MOTOR,
    TOPIC_REFERENCE,
    TOPIC_RESULT,
    TOPIC_TABLE,
    sensor_topic,
)
from calib_rig_msgs.msg import CalibrationResult, ErrorState, MotorState, TableState

STATE_NAMES = {MotorState.STATE_IDLE: 'idle', MotorState.STATE_RUNNING: 'running',
               MotorState.STATE_REMOUNT: 'remount', MotorState.STATE_DONE: 'done',
               MotorState.STATE_FAULT: 'FAULT'}


# The streams the runner follows are read by a thread every POLL_PERIOD_S (nodes.common.PolledInputs), the
# last message of each batch kept: the executor woken by each of the encoder's 1 kHz messages cost the
# runner 18 % of a core at 819.2 Hz. What the runner sees is at most that much older.
POLL_PERIOD_S = 0.02


class CellMonitor(Node):
    """Listens to the cell for the progress line and for the end of the run.

    ``sensor_ids``: a cell with several sensors, each one's streams and result under ``<id>/``.
    """

    def __init__(self, namespace: str, *, spec: SensorSpec, progress: bool = True,
                 sensor_ids: tuple[str, ...] = ()):
        super().__init__('cell_monitor', namespace=namespace)
        self.sensor_ids = sensor_ids
        self._keys = sensor_ids or ('',)      # '' the one sensor's streams, at the cell's own names
        self.motor: MotorState | None = None
        self.error_states: dict[str, ErrorState] = {}
        self.results: dict[str, CalibrationResult] = {}    # by sensor id ('' for the one sensor)
        # σ of different units on one scale: as a fraction of each parameter's spec tolerance.
        self._tolerances = spec.limits()
        # The encoder's speed: whether the table is at rest before the runner ends anything.
        self.encoder_omega_rad_s: float | None = None
        self.encoder_heard_s: float | None = None
        self.motor_heard_s: float | None = None
        self.inputs = PolledInputs(self, period_s=POLL_PERIOD_S)
        self.inputs.add(MotorState, TOPIC_MOTOR, self._on_motor, qos=MOTOR_STATE_QOS)
        # Only the progress line reads ErrorState, a few times a second, while it comes with every
        # n-th update: bytes only, deserialised when shown, and none with --quiet.
        self._error_state_cdr: dict[str, bytes] = {}
        if progress:
            for key in self._keys:
                self.inputs.add(ErrorState, sensor_topic(TOPIC_ERROR_STATE, key),
                                lambda batch, key=key: self._on_error_state(key, batch), qos=RELIABLE_QOS)
        # Of the encoder only the newest ω matters (newest-only: one take a poll), and only once the runner
        # asks whether the table is at rest, before it ends the cell or when it answers the operator:
        # listen_to_encoder. Read all run long, its 500 messages a second woke the runner 500 times a
        # second for nothing (bench/RESULTS.md, "the runner's encoder on demand").
        self._table_input = None
        self.encoder_asked_s: float | None = None
        for key in self._keys:
            self.create_subscription(CalibrationResult, sensor_topic(TOPIC_RESULT, key),
                                     lambda msg, key=key: self._on_result(key, msg), LATCHED_QOS)
        # Every control-relevant stream has one writer; a second one ends the run (runner: ABORTED).
        streams = [sensor_topic(topic, key) for key in self._keys for topic in (TOPIC_IMU, TOPIC_REFERENCE)]
        self.guard = PublisherGuard(self, (*streams, TOPIC_TABLE, TOPIC_MOTOR), on_foreign=lambda topic, names: None)
        self.stop_client = self.create_client(Trigger, 'motor/stop')
        self.estop_client = self.create_client(Trigger, 'motor/estop')
        self.inputs.start()

    def destroy_node(self) -> None:
        self.inputs.stop()
        super().destroy_node()

    def _on_motor(self, batch: list[bytes]) -> None:
        self.motor = deserialize_message(batch[-1], MotorState)
        self.motor_heard_s = time.monotonic()

    def _on_table(self, batch: list[bytes]) -> None:
        self.encoder_omega_rad_s = deserialize_message(batch[-1], TableState).omega_rad_s
        self.encoder_heard_s = time.monotonic()

    def listen_to_encoder(self) -> None:
        """Read table/state from now on (once asked, for the rest of the run)."""
        if self._table_input is None:
            self.encoder_asked_s = time.monotonic()
            self._table_input = self.inputs.add(TableState, TOPIC_TABLE, self._on_table, qos=NEWEST_ONLY_QOS)

    def encoder_joining(self, *, join_s: float) -> bool:
        """The encoder was asked for less than ``join_s`` ago and not heard yet (its reader still matching)."""
        return (self.encoder_heard_s is None and self.encoder_asked_s is not None
                and time.monotonic() - self.encoder_asked_s < join_s)

    def table_speeds_rad_s(self, *, fresh_s: float = 0.5) -> list[float]:
        """|ω| from each channel heard within ``fresh_s``: the encoder's, the controller's (motor state).
        The first call begins reading the encoder (listen_to_encoder): its channel is empty until it is heard."""
        self.listen_to_encoder()
        now = time.monotonic()
        speeds = []
        if self.encoder_heard_s is not None and now - self.encoder_heard_s <= fresh_s:
            speeds.append(abs(float(self.encoder_omega_rad_s or 0.0)))
        if self.motor is not None and self.motor_heard_s is not None and now - self.motor_heard_s <= fresh_s:
            speeds.append(abs(float(self.motor.omega_reported_rad_s)))
        return speeds

    @property
    def result(self) -> CalibrationResult | None:
        """The one sensor's result (a cell without several sensors)."""
        return self.results.get('')

    @property
    def error_state(self) -> ErrorState | None:
        return self.error_states.get('')

    @property
    def all_results(self) -> bool:
        """Every sensor's result is in."""
        return all(key in self.results for key in self._keys)

    def _on_error_state(self, key: str, batch: list[bytes]) -> None:
        self._error_state_cdr[key] = batch[-1]

    def _on_result(self, key: str, msg: CalibrationResult) -> None:
        self.results[key] = msg

    def request_stop(self, timeout_s: float = 2.0, *, emergency: bool = False) -> bool:
        """Ask the motor node to stop the table (ESTOP: brake); True when it answered."""
        client = self.estop_client if emergency else self.stop_client
        if not client.wait_for_service(timeout_sec=timeout_s):
            return False
        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(self, future, timeout_sec=timeout_s)
        return future.done() and future.result() is not None

    def progress_line(self, n_legs: int) -> str:
        motor = self.motor
        if motor is None:
            return 'waiting for the motor command node...'
        text = (f'leg {motor.leg_index + 1}/{n_legs} {motor.leg_name:<12.12} {STATE_NAMES.get(motor.state, "?"):<7} '
                f't={motor.plan_time_s:6.1f} s  ω={motor.omega_reported_rad_s:+7.3f} rad/s')
        for key, cdr in self._error_state_cdr.items():
            self.error_states[key] = deserialize_message(cdr, ErrorState)
        self._error_state_cdr.clear()
        if not self.sensor_ids:
            est = self.error_state
            if est is not None:
                relative = np.asarray(est.sigma, dtype=float) / self._tolerances
                worst = int(np.argmax(relative))
                undetermined = '' if est.information_rank == 12 else f' ({12 - est.information_rank} not observable)'
                text += (f'  n={est.samples_used:<7d} rank {est.information_rank:2d}{undetermined}  '
                         f'largest σ {relative[worst]:.2g}×tol ({PARAMETER_NAMES[worst]})')
        for sensor_id in self.sensor_ids:    # several sensors: each one's pairs, rank and largest σ, short
            est = self.error_states.get(sensor_id)
            if sensor_id in self.results:
                text += f' | {sensor_id}: result in'
            elif est is None:
                text += f' | {sensor_id}: -'
            else:
                relative = np.asarray(est.sigma, dtype=float) / self._tolerances
                text += (f' | {sensor_id}: n={est.samples_used} r{est.information_rank} '
                         f'σ {float(np.max(relative)):.2g}×tol')
        if motor.state == MotorState.STATE_DONE and not self.all_results:
            # The estimator waits its finish grace for the last pairs, then solves and writes the report.
            text = 'plan complete, table at rest: waiting for the estimator\'s final result and report  ' + text
        return text
