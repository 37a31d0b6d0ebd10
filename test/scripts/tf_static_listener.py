"""An integrator's tf2 static listener on the factory domain: knows /tf_static and tf2_msgs, nothing of calib_rig.

Subscribes to /tf_static with tf2_ros's static listener QoS (reliable, transient local, keep last 100),
so a transform published before it existed still arrives. Prints ``listening`` with its start time once
subscribed; then, when told to stop (SIGINT / SIGTERM) or after DURATION_S, one JSON line: every message
received (each transform's frames, stamp, translation and rotation, and the wall time it arrived), the
publishers of /tf_static as the graph showed them when the first message arrived (node, type, type hash,
reliability, durability), and its start time. A latched message can arrive before the writer's node name
(rmw's discovery info comes on its own topic): while a publisher's node is still unknown, the graph is
looked at again, for up to NAME_WAIT_S after the first message. Its node serves nothing (no parameter or
type description services, no rosout).

Usage: tf_static_listener.py DURATION_S   (the domain: ROS_DOMAIN_ID)
"""

import json
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from tf2_msgs.msg import TFMessage

from calib_rig.process import stop_on_signals

# tf2_ros's StaticListenerQoS (tf2_ros/qos.hpp, tf2_ros_py's transform_listener.py).
STATIC_LISTENER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)


# How long after the first message an unknown publisher node name is looked up again.
NAME_WAIT_S = 5.0
UNKNOWN = '_NODE_NAME_UNKNOWN_'


def _transform(t) -> dict:
    v, q = t.transform.translation, t.transform.rotation
    return {'parent': t.header.frame_id, 'child': t.child_frame_id,
            'stamp_s': t.header.stamp.sec + t.header.stamp.nanosec * 1e-9,
            'translation': [v.x, v.y, v.z], 'rotation_xyzw': [q.x, q.y, q.z, q.w]}


def _publishers(node: Node) -> list[dict]:
    return [{'node': f'{info.node_namespace.rstrip("/")}/{info.node_name}', 'type': info.topic_type,
             'type_hash': str(info.topic_type_hash), 'reliability': info.qos_profile.reliability.name,
             'durability': info.qos_profile.durability.name}
            for info in node.get_publishers_info_by_topic('/tf_static')]


def main():
    duration_s = float(sys.argv[1])
    stop = stop_on_signals()   # not KeyboardInterrupt inside rclpy: see calib_rig.process.stop_on_signals
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = Node('tf_static_listener', start_parameter_services=False, enable_rosout=False,
                parameter_overrides=[Parameter('start_type_description_service', value=False)])
    messages: list[dict] = []
    seen = {'publishers': None, 'first_s': None}

    def on_message(msg: TFMessage) -> None:
        messages.append({'received_s': time.time(), 'transforms': [_transform(t) for t in msg.transforms]})
        if seen['publishers'] is None:
            seen['publishers'], seen['first_s'] = _publishers(node), time.monotonic()

    def names_pending() -> bool:
        return (seen['publishers'] is not None and any(UNKNOWN in p['node'] for p in seen['publishers'])
                and time.monotonic() - seen['first_s'] < NAME_WAIT_S)

    node.create_subscription(TFMessage, '/tf_static', on_message, STATIC_LISTENER_QOS)
    started_s = time.time()
    print(f'listening {started_s:.6f}', flush=True)
    deadline = time.monotonic() + duration_s
    try:
        while time.monotonic() < deadline and not stop.is_set():
            rclpy.spin_once(node, timeout_sec=0.05)
            if names_pending():
                seen['publishers'] = _publishers(node)
        print(json.dumps({'started_s': started_s, 'messages': messages, 'publishers': seen['publishers']}),
              flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
