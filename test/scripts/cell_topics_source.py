"""A stand-in for the cell on its private domain: publishes every topic of calib_rig.topics.GATEWAY_TOPICS.

Every message has ``header.frame_id == MARKER`` and a stamp (a TFMessage, which has no header: one
transform with that header), so a listener tells this source's messages from a default-constructed one
(what test/scripts/hostile_participant.py sends). Each topic has the gateway's QoS; the latched ones
(calibration/result, /tf_static) are published once at start, the streams at RATE_HZ, the reliable
states at a tenth of it, /diagnostics at 1 Hz (a status named ``<namespace>/cell_topics_source``).
Prints ``ready`` once the publishers exist, then spins until ended by its pid.

Usage: cell_topics_source.py NAMESPACE [RATE_HZ]   (the domain: ROS_DOMAIN_ID)
"""

import sys

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TransformStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from calib_rig.nodes.common import message_class
from calib_rig.nodes.gateway import QOS_BY_KIND
from calib_rig.topics import GATEWAY_TOPICS, TOPIC_DIAGNOSTICS

MARKER = 'cell_topics_source'


def main():
    namespace = sys.argv[1]
    rate_hz = float(sys.argv[2]) if len(sys.argv) > 2 else 50.0
    rclpy.init(args=[])
    node = Node(MARKER, namespace=namespace, start_parameter_services=False)
    publishers = {topic: (node.create_publisher(message_class(msgtype), topic, QOS_BY_KIND[kind]),
                          message_class(msgtype), kind)
                  for topic, msgtype, kind in GATEWAY_TOPICS}
    tick = {'n': 0}

    def message(topic):
        _, cls, _ = publishers[topic]
        msg = cls()
        if hasattr(msg, 'header'):
            header = msg.header
        else:   # tf2_msgs/TFMessage
            msg.transforms = [TransformStamped(child_frame_id='imu_link')]
            header = msg.transforms[0].header
        header.frame_id = MARKER
        header.stamp = node.get_clock().now().to_msg()
        if topic == TOPIC_DIAGNOSTICS:
            msg.status = [DiagnosticStatus(name=f'{namespace.strip("/")}/{MARKER}', message='ok')]
        return msg

    def publish(topic):
        publishers[topic][0].publish(message(topic))

    def on_timer():
        n = tick['n'] = tick['n'] + 1
        for topic, (_, _, kind) in publishers.items():
            if kind == 'latched':
                continue
            if topic == TOPIC_DIAGNOSTICS:
                if n % max(1, int(rate_hz)) == 1:
                    publish(topic)
            elif kind == 'sensor' or n % 10 == 1:
                publish(topic)

    for topic, (_, _, kind) in publishers.items():
        if kind == 'latched':
            publish(topic)
    node.create_timer(1.0 / rate_hz, on_timer)
    print('ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
