"""Encoder velocity node: the 19-bit absolute encoder's decoder card → ``table/state``.

Per sample: the table angle, ω by the M-method (eq. 3.1, ω = 2π m_e / (P T_s),
with T_s times the counter step when frames were lost) and α from successive ω,
with the velocity resolution Q_v of eq. 3.2. These are the thesis's displayed
quantities; the input-acceleration model fits the angle stream itself.
"""

from __future__ import annotations

from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message

from calib_rig.bag.fields import TableStatePacker
from calib_rig.core.kinematics import m_method_omega_step_rad_s, velocity_resolution_rad_s, wrapped_count_step
from calib_rig.devices.encoder_driver import EncoderDriver
from calib_rig.devices.errors import DeviceError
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
    stamp_ns_from_seconds,
    stats_key_values,
)
from calib_rig.topics import TOPIC_TABLE
from calib_rig_msgs.msg import TableState


class EncoderNode(Node):

    def __init__(self):
        super().__init__('encoder')
        config, params = node_configuration(self)
        sampling, ports = device_configuration(config)
        # T_s is the device's: announced by the simulator or stated for the hardware; the driver
        # checks it against the frames' arrival and stops naming both if they differ.
        self.sample_period_s = sampling.encoder_sample_period_s
        self.frame_id = params['frame_id']
        try:
            self.driver = EncoderDriver(ports.encoder, sample_period_s=self.sample_period_s,
                                        baudrate=params['baudrate'])
        except DeviceError as exc:
            raise StartupError(f'encoder: {exc}') from None
        self.resolution_rad_s = velocity_resolution_rad_s(sample_period_s=self.sample_period_s)
        self.publisher = self.create_publisher(TableState, TOPIC_TABLE, SENSOR_QOS)
        # Each sample goes out as bytes packed into a template holding the frame (bag.fields).
        self.packer = self._make_packer()
        self._previous = None  # (sample_counter, position_counts, omega_rad_s)
        self.published = 0
        self.last_omega_rad_s = 0.0
        self.diagnostics = Diagnostics(self, hardware_id=f'encoder decoder on {ports.encoder}',
                                       collect=self._diagnose)
        self.reader = StreamReader(read=self.driver.read_samples, on_samples=self._publish, name='encoder-reader')
        self.create_timer(0.1, self.reader.raise_if_failed)
        self.get_logger().info(f'reading {ports.encoder}, T_s = {self.sample_period_s * 1e3:g} ms, '
                               f'Q_v = {self.resolution_rad_s:.3g} rad/s')

    def _make_packer(self) -> TableStatePacker:
        template = TableState()
        template.header.frame_id = self.frame_id
        packer = TableStatePacker(serialize_message(template))
        check = deserialize_message(packer.pack(1_234_567_890_123_456_789, sample_counter=7, angle_rad=1.5,
                                                omega_rad_s=-2.5, alpha_rad_s2=0.25, omega_resolution_rad_s=0.125),
                                    TableState)
        if (check.header.frame_id != self.frame_id or check.header.stamp.sec != 1_234_567_890
                or check.header.stamp.nanosec != 123_456_789 or check.sample_counter != 7
                or (check.angle_rad, check.omega_rad_s, check.alpha_rad_s2, check.omega_resolution_rad_s)
                != (1.5, -2.5, 0.25, 0.125)):
            raise StartupError('encoder: the packed TableState does not read back as written')
        return packer

    def _publish(self, samples) -> None:
        for sample in samples:
            omega_rad_s = alpha_rad_s2 = 0.0
            if self._previous is not None:
                counter0, counts0, omega0 = self._previous
                periods = sample.sample_counter - counter0
                if periods > 0:
                    m_e = wrapped_count_step(sample.position_counts, counts0)
                    omega_rad_s = m_method_omega_step_rad_s(m_e, sample_period_s=self.sample_period_s * periods)
                    alpha_rad_s2 = (omega_rad_s - omega0) / (self.sample_period_s * periods)
            self._previous = (sample.sample_counter, sample.position_counts, omega_rad_s)
            self.publisher.publish(self.packer.pack(
                stamp_ns_from_seconds(sample.stamp_s), sample_counter=sample.sample_counter,
                angle_rad=sample.angle_rad, omega_rad_s=omega_rad_s, alpha_rad_s2=alpha_rad_s2,
                omega_resolution_rad_s=self.resolution_rad_s))
            self.published += 1
            self.last_omega_rad_s = omega_rad_s

    def _diagnose(self):
        stats = self.driver.stats
        values = key_values(port=self.driver.port, connected=self.driver.connected,
                            sample_period_s=self.sample_period_s,
                            measured_period_s=self.driver.measured_period_s or 'not yet', published=self.published,
                            omega_rad_s=self.last_omega_rad_s) + stats_key_values(stats)
        if self.reader.error is not None:
            return ERROR, f'device error: {self.reader.error}', values
        bad = stats.bad_checksum + stats.bad_header + stats.bad_payload + stats.truncated
        if bad or stats.lost_frames:
            return WARN, f'{bad} bad frames, {stats.lost_frames} lost', values
        return OK, 'streaming', values

    def close(self) -> None:
        self.reader.stop()
        self.driver.close()


def main(args=None) -> int:
    return run_node(EncoderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
