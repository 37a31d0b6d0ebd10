"""Publish one ErrorState and one CalibrationResult (reliable, transient-local) until killed."""

import math
import sys

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from calib_rig_msgs.msg import CalibrationResult, ErrorState


def build_messages():
    error_state = ErrorState()
    error_state.header.frame_id = 'imu_link'
    error_state.header.stamp.sec = 1234
    error_state.header.stamp.nanosec = 5678
    error_state.state = [0.001 * i for i in range(12)]
    error_state.sigma = [1e-4 * (i + 1) for i in range(12)]
    error_state.covariance = [float(i) for i in range(144)]
    error_state.innovation = [0.1, -0.2, 0.3]
    error_state.samples_used = 4321
    error_state.samples_rejected = 7
    error_state.information_rank = 9
    error_state.leg_index = 1
    error_state.leg_name = 'inverted'
    result = CalibrationResult()
    result.run_id = 'run-42'
    result.plan_name = 'default'
    result.parameter_names = ['misalign_xy', 'misalign_xz', 'misalign_yx', 'misalign_yz', 'misalign_zx',
                              'misalign_zy', 'scale_x', 'scale_y', 'scale_z', 'bias_x', 'bias_y', 'bias_z']
    result.value = [math.nan] * 6 + [1.001, 0.999, 1.0, 0.1, -0.2, 0.3]
    result.sigma = [math.nan] * 6 + [1e-4] * 6
    result.observable = [False] * 6 + [True] * 6
    result.verdict = [CalibrationResult.VERDICT_NOT_OBSERVABLE] * 6 + [CalibrationResult.VERDICT_PASS] * 6
    result.overall_verdict = CalibrationResult.VERDICT_NOT_OBSERVABLE
    result.information_rank = 9
    result.condition_number = 1e3
    result.summary = 'hello from another process'
    return error_state, result


def main():
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('custom_message_publisher')
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    error_pub = node.create_publisher(ErrorState, 'error_state', 10)
    result_pub = node.create_publisher(CalibrationResult, 'calibration_result', latched)
    error_state, result = build_messages()
    result_pub.publish(result)
    node.create_timer(0.05, lambda: error_pub.publish(error_state))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
