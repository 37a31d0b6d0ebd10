"""An integrator's subscriber: receive calib_rig_msgs/ErrorState with whatever calib_rig_msgs this process finds.

Started by test/test_integrator_workspace.py in a shell that sourced only the integrator's colcon
workspace (and the venv): prints one JSON line with the first ErrorState received and where
calib_rig_msgs came from (its Python module and every shared library of it mapped into this
process), so the test can show that the workspace's build, not the repository's .install/, did
the work. Exits 1 with one line if nothing arrives within the timeout.

Usage: workspace_message_listener.py TOPIC TIMEOUT_S [--ros-args ...]
"""

import json
import os
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

import calib_rig_msgs
from calib_rig_msgs.msg import ErrorState


def mapped_message_libraries() -> list[str]:
    """The files of calib_rig_msgs mapped into this process (its typesupport and generator libraries)."""
    with open('/proc/self/maps') as maps:
        paths = {line.split(None, 5)[5].strip() for line in maps if len(line.split(None, 5)) == 6}
    return sorted(p for p in paths if 'calib_rig_msgs' in os.path.basename(p))


def main():
    topic, timeout_s = sys.argv[1], float(sys.argv[2])
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('integrator_workspace_listener')
    received = []
    node.create_subscription(ErrorState, topic, received.append,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + timeout_s
    try:
        while rclpy.ok() and not received and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        if not received:
            print(f'workspace_message_listener: no ErrorState on {node.resolve_topic_name(topic)} '
                  f'within {timeout_s:g} s', file=sys.stderr)
            sys.exit(1)
        msg = received[0]
        print(json.dumps({
            'topic': node.resolve_topic_name(topic),
            'error_state': {
                'state': list(msg.state), 'sigma_len': len(msg.sigma), 'covariance_len': len(msg.covariance),
                'covariance_sum': float(sum(msg.covariance)), 'innovation': list(msg.innovation),
                'samples_used': int(msg.samples_used), 'information_rank': int(msg.information_rank),
                'leg_name': msg.leg_name, 'frame_id': msg.header.frame_id,
                'stamp': [msg.header.stamp.sec, msg.header.stamp.nanosec]},
            'module': os.path.realpath(calib_rig_msgs.__file__),
            'libraries': [os.path.realpath(p) for p in mapped_message_libraries()],
            'sys_path': sys.path,
            'env': {name: os.environ.get(name, '') for name in
                    ('AMENT_PREFIX_PATH', 'PYTHONPATH', 'LD_LIBRARY_PATH', 'CMAKE_PREFIX_PATH')},
        }), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
