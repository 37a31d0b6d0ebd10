"""IMU driver node: the ADIS16400 bridge → ``imu/data_raw`` (sensor_msgs/Imu, REP-145).

REP-145: linear acceleration in m/s² (specific force: +g on an axis pointing
up at rest), angular velocity in rad/s, both in ``frame_id``'s axes, with
covariance from the configured noise; orientation is not measured, so
``orientation_covariance[0] = -1``. No filtering: the estimator wants raw data.
"""

from __future__ import annotations

import math

from rclpy.node import Node
from sensor_msgs.msg import Imu

from calib_rig.devices.errors import DeviceError
from calib_rig.devices.imu_driver import ImuDriver
from calib_rig.devices.imu_protocol import ACCEL_RANGE_MPS2, IMU_DEFAULT_BAUDRATE
from calib_rig.nodes.common import (ERROR, OK, SENSOR_QOS, TOPIC_IMU, WARN, Diagnostics, StartupError,
                                    StreamReader, declare_float, declare_int, declare_str, key_values,
                                    run_node, stamp_from_seconds, stats_key_values)

ADIS16400_MAX_RATE_HZ = 819.2


class ImuDriverNode(Node):

    def __init__(self):
        super().__init__('imu_driver')
        port = declare_str(self, 'port', '', description='pyserial URL of the IMU bridge (device path, pty, socket://)')
        self.sample_rate_hz = declare_float(self, 'sample_rate_hz', 200.0, low=1.0, high=ADIS16400_MAX_RATE_HZ,
                                            description='the bridge\'s burst rate, Hz (ADIS16400: up to 819.2)')
        baudrate = declare_int(self, 'baudrate', IMU_DEFAULT_BAUDRATE, low=9600, high=12_000_000,
                               description='serial baud rate (ignored on a pty)')
        self.frame_id = declare_str(self, 'frame_id', 'imu_link', description='frame of the sensor axes')
        accel_density = declare_float(self, 'accel_noise_density_mps2_per_sqrt_hz', 0.5e-3 * 9.80665,
                                      low=0.0, high=1.0, description='accelerometer noise density, m/s²/√Hz')
        gyro_density = declare_float(self, 'gyro_noise_density_rad_s_per_sqrt_hz', math.radians(0.05),
                                     low=0.0, high=1.0, description='gyro noise density, rad/s/√Hz')
        bandwidth_hz = declare_float(self, 'bandwidth_hz', 330.0, low=1.0, high=1000.0,
                                     description='sensor bandwidth, Hz (Appendix C: σ = density·√(1.6·BW))')
        if not port:
            raise StartupError('imu_driver: parameter port is empty: name the IMU bridge\'s serial port')
        # Appendix C: σ = noise density · √(1.6 · bandwidth), the per-sample 1σ.
        accel_var = (accel_density * math.sqrt(1.6 * bandwidth_hz)) ** 2
        gyro_var = (gyro_density * math.sqrt(1.6 * bandwidth_hz)) ** 2
        self._accel_cov = [accel_var, 0.0, 0.0, 0.0, accel_var, 0.0, 0.0, 0.0, accel_var]
        self._gyro_cov = [gyro_var, 0.0, 0.0, 0.0, gyro_var, 0.0, 0.0, 0.0, gyro_var]
        try:
            self.driver = ImuDriver(port, sample_rate_hz=self.sample_rate_hz, baudrate=baudrate)
        except DeviceError as exc:
            raise StartupError(f'imu_driver: {exc}') from None
        self.publisher = self.create_publisher(Imu, TOPIC_IMU, SENSOR_QOS)
        self.published = 0
        self.saturated = 0
        self.alarms = 0
        self.diagnostics = Diagnostics(self, hardware_id=f'ADIS16400 bridge on {port}', collect=self._diagnose)
        self.reader = StreamReader(read=self.driver.read_samples, on_samples=self._publish, name='imu-reader')
        self.create_timer(0.1, self.reader.raise_if_failed)
        self.get_logger().info(f'reading {port} at {self.sample_rate_hz:g} Hz, publishing {self.publisher.topic_name}')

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
                            sample_rate_hz=self.sample_rate_hz, published=self.published,
                            saturated_samples=self.saturated, error_alarms=self.alarms,
                            accel_range_mps2=ACCEL_RANGE_MPS2) + stats_key_values(stats)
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
