"""IMU driver node: the ADIS16400 bridge → ``imu/data_raw`` (sensor_msgs/Imu, REP-145).

REP-145: linear acceleration in m/s² (specific force: +g on an axis pointing
up at rest), angular velocity in rad/s, both in ``frame_id``'s axes, with
covariance from the sensor spec's noise; orientation is not measured, so
``orientation_covariance[0] = -1``. No filtering: the estimator wants raw data.
"""

from __future__ import annotations

from rclpy.node import Node
from sensor_msgs.msg import Imu

from calib_rig.devices.errors import DeviceError
from calib_rig.devices.imu_driver import ImuDriver
from calib_rig.nodes.common import (
    ERROR,
    OK,
    SENSOR_QOS,
    WARN,
    Diagnostics,
    StartupError,
    StreamReader,
    device_configuration,
    key_values,
    node_configuration,
    run_node,
    stamp_from_seconds,
    stats_key_values,
)
from calib_rig.topics import TOPIC_IMU


class ImuDriverNode(Node):

    def __init__(self):
        super().__init__('imu_driver')
        config, params = node_configuration(self)
        sampling, ports = device_configuration(config)
        # The rate is the device's (announced by the simulator, or stated for the hardware and
        # verified by the driver against the bursts' arrival); range and noise are the spec's.
        self.sample_rate_hz = sampling.imu_rate_hz
        self.frame_id = params['frame_id']
        self.spec = config.spec
        accel_var = self.spec.noise_sigma_mps2 ** 2          # Appendix C: σ = density · √(1.6 · BW)
        gyro_var = self.spec.gyro_noise_sigma_rad_s ** 2
        self._accel_cov = [accel_var, 0.0, 0.0, 0.0, accel_var, 0.0, 0.0, 0.0, accel_var]
        self._gyro_cov = [gyro_var, 0.0, 0.0, 0.0, gyro_var, 0.0, 0.0, 0.0, gyro_var]
        try:
            self.driver = ImuDriver(ports.imu, sample_rate_hz=self.sample_rate_hz, range_mps2=self.spec.range_mps2,
                                    baudrate=params['baudrate'])
        except DeviceError as exc:
            raise StartupError(f'imu_driver: {exc}') from None
        self.publisher = self.create_publisher(Imu, TOPIC_IMU, SENSOR_QOS)
        self.published = 0
        self.saturated = 0
        self.alarms = 0
        self.diagnostics = Diagnostics(self, hardware_id=f'{self.spec.name} bridge on {ports.imu}',
                                       collect=self._diagnose)
        self.reader = StreamReader(read=self.driver.read_samples, on_samples=self._publish, name='imu-reader')
        self.create_timer(0.1, self.reader.raise_if_failed)
        self.get_logger().info(f'reading {ports.imu} at {self.sample_rate_hz:g} Hz, publishing '
                               f'{self.publisher.topic_name}')

    def _publish(self, samples) -> None:
        for sample in samples:
            msg = Imu()
            msg.header.stamp = stamp_from_seconds(sample.stamp_s)
            msg.header.frame_id = self.frame_id
            msg.orientation_covariance[0] = -1.0  # REP-145: orientation not measured
            msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = sample.gyro_rad_s
            msg.angular_velocity_covariance = self._gyro_cov
            msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = sample.accel_mps2
            msg.linear_acceleration_covariance = self._accel_cov
            self.publisher.publish(msg)
            self.published += 1
            self.saturated += sample.saturated
            self.alarms += sample.error_alarm

    def _diagnose(self):
        stats = self.driver.stats
        values = key_values(port=self.driver.port, connected=self.driver.connected,
                            sample_rate_hz=self.sample_rate_hz,
                            measured_rate_hz=(1.0 / self.driver.measured_period_s
                                              if self.driver.measured_period_s else 'not yet'),
                            published=self.published, saturated_samples=self.saturated, error_alarms=self.alarms,
                            accel_range_mps2=self.spec.range_mps2) + stats_key_values(stats)
        if self.reader.error is not None:
            return ERROR, f'device error: {self.reader.error}', values
        bad = stats.bad_checksum + stats.bad_header + stats.bad_payload + stats.truncated
        if self.saturated or self.alarms or bad or stats.lost_frames:
            return WARN, (f'{self.saturated} saturated, {self.alarms} alarms, {bad} bad frames, '
                          f'{stats.lost_frames} lost'), values
        return OK, 'streaming', values

    def close(self) -> None:
        self.reader.stop()
        self.driver.close()


def main(args=None) -> int:
    return run_node(ImuDriverNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
