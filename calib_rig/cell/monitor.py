"""The runner's ear on the cell: motor state, ErrorState and the latched result, and the stop request."""

from __future__ import annotations

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from calib_rig.core.parameters import PARAMETER_NAMES
from calib_rig.core.spec import SensorSpec
from calib_rig.nodes.common import LATCHED_QOS, RELIABLE_QOS
from calib_rig.topics import TOPIC_ERROR_STATE, TOPIC_MOTOR, TOPIC_RESULT
from calib_rig_msgs.msg import CalibrationResult, ErrorState, MotorState

STATE_NAMES = {MotorState.STATE_IDLE: 'idle', MotorState.STATE_RUNNING: 'running',
               MotorState.STATE_REMOUNT: 'remount', MotorState.STATE_DONE: 'done',
               MotorState.STATE_FAULT: 'FAULT'}


class CellMonitor(Node):
    """Listens to the cell for the progress line and for the end of the run."""

    def __init__(self, namespace: str, *, spec: SensorSpec, progress: bool = True):
        super().__init__('cell_monitor', namespace=namespace)
        self.motor: MotorState | None = None
        self.error_state: ErrorState | None = None
        self.result: CalibrationResult | None = None
        # σ of different units on one scale: as a fraction of each parameter's spec tolerance.
        self._tolerances = spec.limits()
        self.create_subscription(MotorState, TOPIC_MOTOR, self._on_motor, RELIABLE_QOS)
        # Only the progress line reads ErrorState, a few times a second, while it comes with every
        # n-th update (819 Hz with n = 1): bytes only, deserialised when shown, and none with --quiet.
        self._error_state_cdr: bytes | None = None
        if progress:
            self.create_subscription(ErrorState, TOPIC_ERROR_STATE, self._on_error_state, RELIABLE_QOS, raw=True)
        self.create_subscription(CalibrationResult, TOPIC_RESULT, self._on_result, LATCHED_QOS)
        self.stop_client = self.create_client(Trigger, 'motor/stop')

    def _on_motor(self, msg: MotorState) -> None:
        self.motor = msg

    def _on_error_state(self, data: bytes) -> None:
        self._error_state_cdr = data

    def _on_result(self, msg: CalibrationResult) -> None:
        self.result = msg

    def request_stop(self, timeout_s: float = 2.0) -> bool:
        """Ask the motor node to stop the table; True when it answered."""
        if not self.stop_client.wait_for_service(timeout_sec=min(timeout_s, 0.5)):
            return False
        future = self.stop_client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(self, future, timeout_sec=timeout_s)
        return future.done() and future.result() is not None

    def progress_line(self, n_legs: int) -> str:
        motor = self.motor
        if motor is None:
            return 'waiting for the motor command node...'
        text = (f'leg {motor.leg_index + 1}/{n_legs} {motor.leg_name:<12.12} {STATE_NAMES.get(motor.state, "?"):<7} '
                f't={motor.plan_time_s:6.1f} s  ω={motor.omega_reported_rad_s:+7.3f} rad/s')
        if self._error_state_cdr is not None:
            self.error_state = deserialize_message(self._error_state_cdr, ErrorState)
            self._error_state_cdr = None
        est = self.error_state
        if est is not None:
            relative = np.asarray(est.sigma, dtype=float) / self._tolerances
            worst = int(np.argmax(relative))
            undetermined = '' if est.information_rank == 12 else f' ({12 - est.information_rank} not observable)'
            text += (f'  n={est.samples_used:<7d} rank {est.information_rank:2d}{undetermined}  '
                     f'largest σ {relative[worst]:.2g}×tol ({PARAMETER_NAMES[worst]})')
        return text
