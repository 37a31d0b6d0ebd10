"""A stand-in for the cell's nodes: a latched CalibrationResult at start, then N Imu samples (sensor-data QoS).

Prints 'latched' once the result is published, 'done N' after the last sample,
then 'diag {json}' for every recorder status (``<namespace>/recorder``) on /diagnostics after that.
Spins until ended by its pid. Usage: publish_cell_topics.py COUNT RATE_HZ SEED [--ros-args ...]
"""

import json
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu

from calib_rig_msgs.msg import CalibrationResult


def imu_sample(i, rng):
    msg = Imu()
    msg.header.frame_id = 'imu_link'
    msg.header.stamp.sec = i
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = map(float, rng.normal(0, 1, 3))
    return msg


def main():
    count, rate_hz, seed = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('cell_publisher')
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    result_pub = node.create_publisher(CalibrationResult, 'calibration_result', latched)
    imu_pub = node.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
    result = CalibrationResult()
    result.run_id = 'run-recorder-test'
    result.summary = 'published before the recorder started'
    result_pub.publish(result)
    print('latched', flush=True)
    state = {'done': False}
    recorder_status = node.get_namespace().strip('/') + '/recorder'   # nodes.common.Diagnostics

    def on_diagnostics(msg):
        for status in msg.status:
            if state['done'] and status.name == recorder_status:
                print('diag ' + json.dumps({kv.key: kv.value for kv in status.values}), flush=True)

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    try:
        while rclpy.ok() and imu_pub.get_subscription_count() < 1:
            rclpy.spin_once(node, timeout_sec=0.05)
        deadline = time.monotonic() + 0.5  # let the match settle on the recorder's side too
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        rng = np.random.default_rng(seed)
        start = time.monotonic()
        for i in range(count):
            imu_pub.publish(imu_sample(i, rng))
            delay = start + (i + 1) / rate_hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        print(f'done {count}', flush=True)
        state['done'] = True
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
