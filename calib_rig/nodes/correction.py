"""Correction node: ``imu/data_raw`` → ``imu/data`` with the run's calibration applied (core.correction).

    calib_rig_correction --ros-args -p calibration_file:=runs/<run>/calibration.yaml [-r __ns:=/cell]

- ``calibration_file`` (read-only): a calibration.yaml that determines all 12
  parameters. One with any ``observable: false`` (or a malformed one) is refused
  at start with one line naming them, exit status 2.
- Subscribes ``imu/data_raw`` (sensor_msgs/Imu, sensor-data QoS), publishes
  ``imu/data`` (same QoS): ``linear_acceleration`` = M⁻¹ (z + β) and
  ``linear_acceleration_covariance`` = J_z Σ_z J_zᵀ + J_θ Σ_θ J_θᵀ (Σ_z: the
  calibration's measured noise, else the incoming message's covariance; Σ_θ:
  diag(σ²) of the file's sigmas, or its full covariance). Header, angular
  velocity and its covariance are copied through; orientation is not estimated,
  so ``orientation_covariance[0] = -1`` (REP-145).
- ``/diagnostics``: the file, how the covariance is formed, samples in and out,
  non-finite inputs, and whether the input stream is alive.
"""

from __future__ import annotations

import math
import time

from rclpy.node import Node
from sensor_msgs.msg import Imu

from calib_rig.core.correction import (
    COVARIANCE_DIAGONAL,
    NOISE_FROM_CALIBRATION,
    correct_with_covariance,
    load_correction,
)
from calib_rig.core.errors import CalibRigError
from calib_rig.nodes.common import (
    OK,
    SENSOR_QOS,
    WARN,
    Diagnostics,
    StartupError,
    create_batched_subscription,
    declare_str,
    key_values,
    run_node,
)
from calib_rig.topics import TOPIC_IMU, TOPIC_IMU_CORRECTED

NODE_NAME = 'imu_correction'
STALE_S = 1.0


class CorrectionNode(Node):

    def __init__(self):
        super().__init__(NODE_NAME)
        path = declare_str(self, 'calibration_file', '', read_only=True,
                           description='calibration.yaml of a run that determined all 12 parameters')
        if not path:
            raise StartupError(f'{NODE_NAME}: parameter calibration_file is empty: give a run\'s calibration.yaml '
                               '(-p calibration_file:=runs/<run>/calibration.yaml)')
        try:
            self.correction = load_correction(path)
        except CalibRigError as exc:
            raise StartupError(f'{NODE_NAME}: {exc}') from None
        self.calibration_file = path
        self.received = 0
        self.published = 0
        self.non_finite = 0
        self.noise_source = (NOISE_FROM_CALIBRATION if self.correction.noise_sigma_mps2 is not None
                             else 'waiting for the first message')
        self._last_input_monotonic_s: float | None = None
        self.publisher = self.create_publisher(Imu, TOPIC_IMU_CORRECTED, SENSOR_QOS)
        self.subscription = create_batched_subscription(self, Imu, TOPIC_IMU, self._on_raw, SENSOR_QOS)
        self.diagnostics = Diagnostics(self, hardware_id=f'{self.correction.sensor or "accelerometer"} correction',
                                       collect=self._diagnose)
        covariance = ('diag(sigma^2), correlations not in the file' if
                      self.correction.covariance_source == COVARIANCE_DIAGONAL else 'the file\'s full covariance')
        self.get_logger().info(f'applying {path} ({self.correction.sensor}; parameter covariance: {covariance}; '
                               f'measurement noise: {self.correction.measurement_noise_source}) to '
                               f'{self.subscription.topic_name} -> {self.publisher.topic_name}')

    def _on_raw(self, msg: Imu) -> None:
        self.received += 1
        self._last_input_monotonic_s = time.monotonic()
        acc = msg.linear_acceleration
        z = (acc.x, acc.y, acc.z)
        if not all(math.isfinite(v) for v in z):
            self.non_finite += 1
        a, covariance, self.noise_source = correct_with_covariance(self.correction, z,
                                                                   msg.linear_acceleration_covariance)
        # The message goes on as it came (header, angular velocity and its covariance), corrected in place.
        acc.x, acc.y, acc.z = (float(v) for v in a)
        msg.linear_acceleration_covariance = [float(v) for v in covariance.reshape(9)]
        msg.orientation_covariance[0] = -1.0   # REP-145: no orientation estimate
        self.publisher.publish(msg)
        self.published += 1

    def _diagnose(self):
        age = (time.monotonic() - self._last_input_monotonic_s) if self._last_input_monotonic_s is not None else None
        values = key_values(calibration_file=self.calibration_file, sensor=self.correction.sensor,
                            parameter_covariance=self.correction.covariance_source,
                            measurement_noise=self.noise_source, received=self.received, published=self.published,
                            non_finite_inputs=self.non_finite,
                            input_age_s=age if age is not None else 'no input yet')
        if age is None:
            return WARN, f'waiting for {self.subscription.topic_name}', values
        if age > STALE_S:
            return WARN, f'no input on {self.subscription.topic_name} for {age:.1f} s', values
        if self.non_finite:
            return WARN, f'{self.non_finite} non-finite input samples (published as NaN)', values
        return OK, 'correcting', values


def main(args=None) -> int:
    return run_node(CorrectionNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
