"""bag.fields: the CDR offsets read and write what rclpy's (de)serializer does, for every frame_id length."""

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from calib_rig.bag.fields import (
    ERROR_STATE_FLOATS,
    ErrorStatePacker,
    ImuPacker,
    TableStatePacker,
    frame_id,
    imu_fields,
    motor_fields,
    table_fields,
    table_omega_rad_s,
)
from calib_rig_msgs.msg import ErrorState, MotorState, TableState

# Lengths 0..9 cover every alignment of the first float64 after the header's string.
FRAMES = ['', 'a', 'ab', 'abc', 'imu', 'imu_', 'imu_l', 'imu_li', 'imu_lin', 'imu_link']


@pytest.mark.parametrize('frame', FRAMES)
def test_imu_fields_and_packer_agree_with_rclpy(frame):
    msg = Imu()
    msg.header.stamp = Time(sec=1_797_341_013, nanosec=102_028_131)
    msg.header.frame_id = frame
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = 0.25, -1.5, 7.125
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = -4.004, 3.5, 9.80665
    msg.linear_acceleration_covariance[4] = 0.0127
    data = serialize_message(msg)
    assert imu_fields(data) == (1_797_341_013_102_028_131, (-4.004, 3.5, 9.80665), (0.25, -1.5, 7.125))
    assert frame_id(data) == frame
    template = Imu()
    template.header.frame_id = frame
    template.orientation_covariance[0] = -1.0
    template.linear_acceleration_covariance[4] = 0.0127
    packed = deserialize_message(ImuPacker(serialize_message(template)).pack(
        1_797_341_013_102_028_131, (0.25, -1.5, 7.125), (-4.004, 3.5, 9.80665)), Imu)
    msg.orientation_covariance[0] = -1.0
    assert packed == msg


@pytest.mark.parametrize('frame', FRAMES)
def test_table_state_fields_and_packer_agree_with_rclpy(frame):
    msg = TableState()
    msg.header.stamp = Time(sec=12, nanosec=999_999_999)
    msg.header.frame_id = frame
    msg.sample_counter, msg.angle_rad, msg.omega_rad_s = 2**40 + 3, 6.25, -3.75
    msg.alpha_rad_s2, msg.omega_resolution_rad_s = 1.2, 0.006
    data = serialize_message(msg)
    assert table_fields(data) == (12_999_999_999, 6.25) and table_omega_rad_s(data) == -3.75
    template = TableState()
    template.header.frame_id = frame
    packed = TableStatePacker(serialize_message(template)).pack(
        12_999_999_999, sample_counter=2**40 + 3, angle_rad=6.25, omega_rad_s=-3.75, alpha_rad_s2=1.2,
        omega_resolution_rad_s=0.006)
    assert deserialize_message(packed, TableState) == msg


def test_motor_fields_agree_with_rclpy():
    msg = MotorState()
    msg.header.stamp = Time(sec=5, nanosec=7)
    msg.header.frame_id = 'x'
    msg.state, msg.leg_index = MotorState.STATE_REMOUNT, 3
    assert motor_fields(serialize_message(msg)) == (5_000_000_007, MotorState.STATE_REMOUNT, 3)


def test_a_template_that_is_not_little_endian_cdr_is_refused():
    with pytest.raises(ValueError, match='little-endian'):
        ImuPacker(b'\x00\x00\x00\x00' + bytes(400))


@pytest.mark.parametrize('frame', FRAMES)
@pytest.mark.parametrize('leg_name', ['', 'a', 'leg_b_turned', 'ä'])
def test_error_state_packer_agrees_with_rclpy(frame, leg_name):
    msg = ErrorState()
    msg.header.stamp = Time(sec=1_797_341_013, nanosec=102_028_131)
    msg.header.frame_id = frame
    floats = np.arange(ERROR_STATE_FLOATS, dtype=np.float64) * 1.25e-3 - 0.1
    msg.state, msg.sigma, msg.covariance = floats[:12], floats[12:24], floats[24:168]
    msg.innovation, msg.innovation_covariance = floats[168:171], floats[171:]
    msg.samples_used, msg.samples_rejected, msg.information_rank = 2**33 + 5, 17, 12
    msg.leg_index, msg.leg_name = 4, leg_name
    template = ErrorState()
    template.header.frame_id = frame
    packed = ErrorStatePacker(serialize_message(template)).pack(
        1_797_341_013_102_028_131, floats, samples_used=2**33 + 5, samples_rejected=17, information_rank=12,
        leg_index=4, leg_name=leg_name)
    # Byte for byte only in length: the serializer leaves its alignment padding as it finds it.
    assert len(packed) == len(serialize_message(msg))
    assert deserialize_message(packed, ErrorState) == msg


def test_error_state_packer_refuses_the_wrong_number_of_floats():
    packer = ErrorStatePacker(serialize_message(ErrorState()))
    with pytest.raises(ValueError, match='180 float64'):
        packer.pack(0, np.zeros(179), samples_used=0, samples_rejected=0, information_rank=0, leg_index=0,
                    leg_name='')
