"""IMU driver node: the ADIS16400 bridge → ``imu/data_raw`` (sensor_msgs/Imu, REP-145).

REP-145: linear acceleration in m/s² (specific force: +g on an axis pointing
up at rest), angular velocity in rad/s, both in ``frame_id``'s axes, with
covariance from the sensor spec's noise; orientation is not measured, so
``orientation_covariance[0] = -1``. No filtering: the estimator wants raw data.

Saturated samples are published as read, and flagged within REP-145: a saturated axis's
diagonal covariance entry is the square of that sensor's range (σ = the whole range: the
reading says nothing at the sample's noise level), the rest of the matrix as usual. An
accelerometer axis is saturated beyond the spec's range (the 14 bits reach further), a gyro
axis at its 14-bit full scale, ±409.55 °/s = ±7.148 rad/s. The gyro's is a property of this
table, which spins faster than that (its z gyro sees T (0, 0, ω)), and it is not what the cell
calibrates: counted, OK. An accelerometer beyond its range is a warning; the estimator rejects
such readings by value.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time as TimeMsg
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from calib_rig.bag.fields import ImuPacker
from calib_rig.devices.errors import DeviceError
from calib_rig.devices.imu_driver import ImuDriver
from calib_rig.devices.imu_protocol import GYRO_RAD_S_PER_LSB, INT14_MAX, DiagStat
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
    stamp_ns_from_seconds,
    stats_key_values,
)
from calib_rig.topics import TOPIC_IMU

GYRO_RANGE_RAD_S = INT14_MAX * GYRO_RAD_S_PER_LSB      # 14-bit full scale, 7.148 rad/s
_GYRO_SATURATED_RAD_S = (INT14_MAX - 0.5) * GYRO_RAD_S_PER_LSB


def saturated_axes(values, limit: float) -> tuple[bool, bool, bool]:
    """Which of three readings are at or beyond ``limit`` in magnitude."""
    x, y, z = (abs(v) >= limit for v in values)
    return x, y, z


def flagged_covariance(nominal: list[float], saturated: tuple[bool, bool, bool], range_: float) -> list[float]:
    """The 3×3 row-major covariance with each saturated axis's diagonal entry set to range²."""
    out = list(nominal)
    for axis, flag in enumerate(saturated):
        if flag:
            out[4 * axis] = range_ * range_
    return out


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
        # An unsaturated sample goes out as bytes packed into a template that holds the frame and the
        # nominal covariances (bag.fields.ImuPacker: ~4 µs instead of ~40 µs for a message object).
        self.packer = self._make_packer()
        self.published = 0
        self.saturated = 0          # accelerometer beyond the spec's range (ImuSample.saturated)
        self.gyro_saturated = 0     # a gyro axis at its 14-bit full scale: expected above 7.1 rad/s
        self.alarms = 0             # EA bit set
        self.unexplained_alarms = 0  # EA bit with DIAG_STAT other than an over-range seen in the sample
        self.alarm_flags = 0        # the DIAG_STAT bits of those, or-ed
        self.diagnostics = Diagnostics(self, hardware_id=f'{self.spec.name} bridge on {ports.imu}',
                                       collect=self._diagnose)
        self.reader = StreamReader(read=self.driver.read_samples, on_samples=self._publish, name='imu-reader')
        self.create_timer(0.1, self.reader.raise_if_failed)
        self.get_logger().info(f'reading {ports.imu} at {self.sample_rate_hz:g} Hz, publishing '
                               f'{self.publisher.topic_name}')

    def _message(self) -> Imu:
        msg = Imu()
        msg.header.frame_id = self.frame_id
        msg.orientation_covariance[0] = -1.0  # REP-145: orientation not measured
        msg.angular_velocity_covariance = self._gyro_cov
        msg.linear_acceleration_covariance = self._accel_cov
        return msg

    def _flagged_message(self, sample, gyro_flags: tuple[bool, bool, bool]) -> Imu:
        """A saturated sample, its axes flagged in the covariance (module doc)."""
        msg = self._message()
        msg.header.stamp = stamp_from_seconds(sample.stamp_s)
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = sample.gyro_rad_s
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = sample.accel_mps2
        if any(gyro_flags):
            msg.angular_velocity_covariance = flagged_covariance(self._gyro_cov, gyro_flags, GYRO_RANGE_RAD_S)
        if sample.saturated:
            accel_flags = saturated_axes(sample.accel_mps2, self.spec.range_mps2 * (1.0 + 1e-12))
            msg.linear_acceleration_covariance = flagged_covariance(self._accel_cov, accel_flags,
                                                                    self.spec.range_mps2)
        return msg

    def _make_packer(self) -> ImuPacker:
        packer = ImuPacker(serialize_message(self._message()))
        check = deserialize_message(packer.pack(1_234_567_890_123_456_789, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0)), Imu)
        expected = self._message()
        expected.header.stamp = TimeMsg(sec=1_234_567_890, nanosec=123_456_789)
        expected.angular_velocity.x, expected.angular_velocity.y, expected.angular_velocity.z = 1.0, 2.0, 3.0
        expected.linear_acceleration.x, expected.linear_acceleration.y, expected.linear_acceleration.z = 4.0, 5.0, 6.0
        if check != expected:
            raise StartupError('imu_driver: the packed sensor_msgs/Imu does not read back as written')
        return packer

    def _publish(self, samples) -> None:
        pack, publish = self.packer.pack, self.publisher.publish
        for sample in samples:
            gyro_flags = saturated_axes(sample.gyro_rad_s, _GYRO_SATURATED_RAD_S)
            gyro_saturated = any(gyro_flags)
            if gyro_saturated or sample.saturated:
                publish(self._flagged_message(sample, gyro_flags))
            else:
                publish(pack(stamp_ns_from_seconds(sample.stamp_s), tuple(sample.gyro_rad_s),
                             tuple(sample.accel_mps2)))
            self.published += 1
            self.saturated += sample.saturated
            self.gyro_saturated += gyro_saturated
            if sample.error_alarm:
                self.alarms += 1
                over_range_seen = sample.saturated or gyro_saturated
                other = sample.diag_stat & ~int(DiagStat.OVERRANGE)
                if other or not over_range_seen:
                    self.unexplained_alarms += 1
                    self.alarm_flags |= other or sample.diag_stat

    def _diagnose(self):
        stats = self.driver.stats
        values = key_values(port=self.driver.port, connected=self.driver.connected,
                            sample_rate_hz=self.sample_rate_hz,
                            measured_rate_hz=(1.0 / self.driver.measured_period_s
                                              if self.driver.measured_period_s else 'not yet'),
                            published=self.published, accel_saturated_samples=self.saturated,
                            gyro_saturated_samples=self.gyro_saturated, error_alarms=self.alarms,
                            unexplained_alarms=self.unexplained_alarms,
                            alarm_diag_stat=f'0x{self.alarm_flags:04x}',
                            accel_range_mps2=self.spec.range_mps2,
                            gyro_range_rad_s=GYRO_RANGE_RAD_S) + stats_key_values(stats)
        if self.reader.error is not None:
            return ERROR, f'device error: {self.reader.error}', values
        bad = stats.bad_checksum + stats.bad_header + stats.bad_payload + stats.truncated
        problems = []
        if self.saturated:
            problems.append(f'{self.saturated} accelerometer samples beyond ±{self.spec.range_mps2:.4g} m/s²')
        if self.unexplained_alarms:
            problems.append(f'{self.unexplained_alarms} sensor alarms (DIAG_STAT '
                            f'{_flag_names(self.alarm_flags)})')
        if bad or stats.lost_frames:
            problems.append(f'{bad} bad frames, {stats.lost_frames} lost')
        if problems:
            return WARN, '; '.join(problems), values
        if self.gyro_saturated:
            return OK, (f'streaming; {self.gyro_saturated} samples with a gyro at its ±{GYRO_RANGE_RAD_S:.3g} rad/s '
                        'range (the table spins faster; the gyro is not calibrated)'), values
        return OK, 'streaming', values

    def close(self) -> None:
        self.reader.stop()
        self.driver.close()


def _flag_names(flags: int) -> str:
    names = [f.name for f in DiagStat if f.value and flags & f.value and f.name]
    return ', '.join(names) if names else f'0x{flags:04x}'


def main(args=None) -> int:
    return run_node(ImuDriverNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
