"""Two Imu streams (sensor-data QoS) at one rate, each sample stamped with the wall time just before its publish.

``imu/data_raw`` and ``imu/reference`` alternate, N samples each; a sample's ``header.stamp`` is
``time.time_ns()`` taken right before it is published, so a test can compare the recorder's stamp (the
time it received the sample) with the time it was sent. Waits for a subscriber on both, prints
'done N' after the last sample and spins until ended by its pid.
Usage: publish_two_streams.py COUNT RATE_HZ [--ros-args ...]
"""

import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu


def main():
    count, rate_hz = int(sys.argv[1]), float(sys.argv[2])
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('two_streams')
    publishers = [node.create_publisher(Imu, topic, qos_profile_sensor_data)
                  for topic in ('imu/data_raw', 'imu/reference')]
    try:
        while rclpy.ok() and min(p.get_subscription_count() for p in publishers) < 1:
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(0.5)   # let the match settle on the recorder's side too
        msg = Imu()
        start = time.monotonic()
        for i in range(count):
            for k, publisher in enumerate(publishers):
                now = time.time_ns()
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
                msg.header.frame_id = f'{k}:{i}'
                publisher.publish(msg)
            delay = start + (i + 1) / rate_hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        print(f'done {count}', flush=True)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
