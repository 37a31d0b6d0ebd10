"""Subscribe to error_state and calibration_result; print both as one JSON line, then exit."""

import json
import math
import sys

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from calib_rig_msgs.msg import CalibrationResult, ErrorState


def main():
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('custom_message_receiver')
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    received = {}

    def on_error_state(msg):
        received['error_state'] = {
            'state': list(msg.state), 'covariance_sum': float(sum(msg.covariance)),
            'innovation': list(msg.innovation), 'samples_used': int(msg.samples_used),
            'leg_name': msg.leg_name, 'stamp': [msg.header.stamp.sec, msg.header.stamp.nanosec]}

    def on_result(msg):
        received['result'] = {
            'run_id': msg.run_id, 'names': list(msg.parameter_names),
            'value': [None if math.isnan(v) else v for v in msg.value],
            'observable': [bool(o) for o in msg.observable], 'verdict': [int(v) for v in msg.verdict],
            'summary': msg.summary}

    node.create_subscription(ErrorState, 'error_state', on_error_state, 10)
    node.create_subscription(CalibrationResult, 'calibration_result', on_result, latched)
    try:
        while rclpy.ok() and len(received) < 2:
            rclpy.spin_once(node, timeout_sec=0.1)
        print(json.dumps(received), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
