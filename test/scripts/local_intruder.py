"""A local process gone wrong inside the cell's domain: it writes on a control topic, or tries parameters.

    local_intruder.py publish NS/imu/data_raw SECONDS      # copies of an IMU sample at 200 Hz
    local_intruder.py parameters NS/motor_command          # try use_sim_time and stale_timeout_s

Prints one JSON line: what it did and what the node answered.
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu


def publish(topic: str, seconds: float) -> dict:
    node = rclpy.create_node('intruder')
    publisher = node.create_publisher(Imu, topic, qos_profile_sensor_data)
    msg = Imu()
    msg.linear_acceleration.z = 9.80665 * 1.01
    sent, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        msg.header.stamp = node.get_clock().now().to_msg()
        publisher.publish(msg)
        sent += 1
        rclpy.spin_once(node, timeout_sec=0.005)
    return {'sent': sent}


def parameters(node_name: str) -> dict:
    node = rclpy.create_node('intruder')
    client = node.create_client(SetParameters, f'{node_name}/set_parameters')
    if not client.wait_for_service(timeout_sec=20.0):
        return {'error': 'no set_parameters service'}
    request = SetParameters.Request()
    request.parameters = [
        ParameterMsg(name='use_sim_time', value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True)),
        ParameterMsg(name='stale_timeout_s',
                     value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=10.0))]
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=20.0)
    results = future.result().results if future.result() is not None else []
    return {'results': [{'successful': r.successful, 'reason': r.reason} for r in results]}


def main() -> int:
    rclpy.init()
    try:
        if sys.argv[1] == 'publish':
            out = publish(sys.argv[2], float(sys.argv[3]))
        else:
            out = parameters(sys.argv[2])
        print(json.dumps(out), flush=True)
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
