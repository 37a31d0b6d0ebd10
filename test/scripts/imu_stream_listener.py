"""An integrator's subscriber that keeps every sensor_msgs/Imu it hears: knows only the topic and the standard type.

Usage: imu_stream_listener.py TOPIC OUT_JSON [IDLE_S]

Prints ``ready`` once a publisher of TOPIC is discovered (a test starts its data source then), keeps
every message's stamp, frame, linear acceleration, angular velocity and the three covariances (and
every /diagnostics status it hears, diagnostic_msgs/DiagnosticArray), and when no message came for
IDLE_S seconds (default 3) after the first one, or on Ctrl-C, writes
``{"messages": [...], "diagnostics": [...]}`` to OUT_JSON and prints a one-line summary.
"""

import json
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu


def _row(msg: Imu) -> dict:
    a, w = msg.linear_acceleration, msg.angular_velocity
    return {'stamp_ns': msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
            'frame_id': msg.header.frame_id, 'accel': [a.x, a.y, a.z], 'gyro': [w.x, w.y, w.z],
            'accel_covariance': list(msg.linear_acceleration_covariance),
            'gyro_covariance': list(msg.angular_velocity_covariance),
            'orientation_covariance': list(msg.orientation_covariance)}


def main():
    topic, out = sys.argv[1], sys.argv[2]
    idle_s = float(sys.argv[3]) if len(sys.argv) > 3 else 3.0
    rclpy.init()
    node = rclpy.create_node('imu_stream_listener')
    rows = []
    last = [None]

    def on_message(msg):
        rows.append(_row(msg))
        last[0] = time.monotonic()

    def on_diagnostics(array):
        for status in array.status:
            statuses.append({'name': status.name, 'level': int.from_bytes(status.level, 'little'),
                             'message': status.message, 'hardware_id': status.hardware_id,
                             'values': {kv.key: kv.value for kv in status.values}})

    statuses = []
    node.create_subscription(Imu, topic, on_message, qos_profile_sensor_data)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics,
                             QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    ready = False
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.05)
            if not ready and node.count_publishers(topic) > 0:
                print('ready', flush=True)
                ready = True
            if last[0] is not None and time.monotonic() - last[0] > idle_s:
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        with open(out, 'w') as f:
            json.dump({'messages': rows, 'diagnostics': statuses}, f)
        print(json.dumps({'count': len(rows), 'diagnostics': len(statuses), 'out': out}), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
