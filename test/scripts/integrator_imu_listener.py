"""An integrator's subscriber: knows only the topic name and the standard type, nothing of calib_rig.

Usage: integrator_imu_listener.py TOPIC N — receives N sensor_msgs/Imu, prints a JSON summary, exits.
"""

import json
import math
import sys

import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu


def main():
    topic, wanted = sys.argv[1], int(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('integrator_imu_listener')
    received = []
    node.create_subscription(Imu, topic, received.append, qos_profile_sensor_data)
    try:
        while rclpy.ok() and len(received) < wanted:
            rclpy.spin_once(node, timeout_sec=0.1)
        first = received[0]
        norms = [math.sqrt(m.linear_acceleration.x ** 2 + m.linear_acceleration.y ** 2 + m.linear_acceleration.z ** 2)
                 for m in received]
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in received]
        print(json.dumps({'count': len(received), 'frame_id': first.header.frame_id,
                          'orientation_covariance_0': first.orientation_covariance[0],
                          'accel_covariance_diag': [first.linear_acceleration_covariance[i] for i in (0, 4, 8)],
                          'min_norm': min(norms), 'max_norm': max(norms),
                          'stamps_increasing': all(b > a for a, b in zip(stamps, stamps[1:]))}), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
