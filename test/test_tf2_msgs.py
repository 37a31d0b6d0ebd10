"""tf2_msgs here is upstream's: TFMessage's definition byte for byte, ROS 2 Jazzy's type hash, its wire format.

The pip wheels have no tf2_msgs, so scripts/setup.sh builds third_party/tf2_msgs/ (TFMessage alone) into
.install/ where no real tf2_msgs is importable. A tf2 listener on a ROS installation matches a publisher
by type name and type hash (RIHS01, announced in discovery) and reads its CDR bytes: all three must be
the real package's. Where a real tf2_msgs is installed instead these tests check that one, and hold too.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENDORED = REPO / 'third_party' / 'tf2_msgs'
TF_TYPE = 'tf2_msgs/msg/TFMessage'

# ros2/geometry2, tf2_msgs/msg/TFMessage.msg on branch jazzy (0.36.4) and on rolling: the same blob.
UPSTREAM_DEFINITION = b'geometry_msgs/TransformStamped[] transforms\n'
UPSTREAM_GIT_BLOB = 'fda1e4d0985406667d26b7b36cbbedc9bb497074'
# ROS 2 Jazzy's RIHS01 of tf2_msgs/msg/TFMessage: what a Jazzy tf2_ros static_transform_publisher
# announces for /tf_static (rmw_zenoh liveliness tokens captured from one, quoted in public code), and what
# rosbags' ros2_jazzy typestore computes (checked below).
JAZZY_TYPE_HASH = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'


def _installed_share() -> Path:
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        share = Path(prefix) / 'share' / 'tf2_msgs'
        if (share / 'msg' / 'TFMessage.json').is_file():
            return share
    pytest.fail('tf2_msgs is not installed under AMENT_PREFIX_PATH: run scripts/setup.sh and source .install/env.sh')


def test_the_vendored_definition_is_upstreams_byte_for_byte():
    data = (VENDORED / 'msg' / 'TFMessage.msg').read_bytes()
    assert data == UPSTREAM_DEFINITION
    assert hashlib.sha1(b'blob %d\0' % len(data) + data).hexdigest() == UPSTREAM_GIT_BLOB
    assert sorted(p.name for p in (VENDORED / 'msg').iterdir()) == ['TFMessage.msg']   # the subset: nothing else


def test_the_installed_tf2_msgs_has_jazzys_type_hash():
    from rosbags.typesys import Stores, get_typestore

    assert get_typestore(Stores.ROS2_JAZZY).hash_rihs01(TF_TYPE) == JAZZY_TYPE_HASH   # the constant's second source
    share = _installed_share()
    hashes = {h['type_name']: h['hash_string']
              for h in json.loads((share / 'msg' / 'TFMessage.json').read_text())['type_hashes']}
    assert hashes[TF_TYPE] == JAZZY_TYPE_HASH, hashes
    if share.resolve().is_relative_to((REPO / '.install').resolve()):   # ours: built from the vendored file
        assert (share / 'msg' / 'TFMessage.msg').read_bytes() == UPSTREAM_DEFINITION


def test_a_tfmessage_publisher_announces_jazzys_type_hash(ros_domain_id, monkeypatch):
    """What a remote tf2 listener matches on: the hash the middleware announces for the importable TFMessage."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from tf2_msgs.msg import TFMessage

    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = Context()
    rclpy.init(args=[], context=context, domain_id=ros_domain_id)
    try:
        node = Node('tf2_msgs_hash_probe', context=context, start_parameter_services=False, enable_rosout=False)
        node.create_publisher(TFMessage, '/tf_static', 1)
        (info,) = node.get_publishers_info_by_topic('/tf_static')
        assert info.topic_type == TF_TYPE
        assert str(info.topic_type_hash) == JAZZY_TYPE_HASH
        node.destroy_node()
    finally:
        context.try_shutdown()


def test_the_wire_format_is_jazzys():
    """rclpy's CDR bytes of a TFMessage are those rosbags writes from Jazzy's definition, and back."""
    from geometry_msgs.msg import TransformStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import Stores, get_typestore
    from tf2_msgs.msg import TFMessage

    typestore = get_typestore(Stores.ROS2_JAZZY)
    transforms = []
    for k in range(2):
        t = TransformStamped(child_frame_id=f'imu_link_{k}')
        t.header.frame_id, t.header.stamp.sec, t.header.stamp.nanosec = 'table', 1234 + k, 5678
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = 0.0, -0.45, 0.01 * k
        t.transform.rotation.x, t.transform.rotation.y = 0.1, -0.2
        t.transform.rotation.z, t.transform.rotation.w = 0.3, 0.9273618495495703
        transforms.append(t)
    data = serialize_message(TFMessage(transforms=transforms))

    decoded = typestore.deserialize_cdr(data, TF_TYPE)
    assert [t.child_frame_id for t in decoded.transforms] == ['imu_link_0', 'imu_link_1']
    assert decoded.transforms[1].header.stamp.sec == 1235 and decoded.transforms[1].header.frame_id == 'table'
    assert decoded.transforms[1].transform.translation.z == 0.01
    assert decoded.transforms[0].transform.rotation.w == 0.9273618495495703
    assert bytes(typestore.serialize_cdr(decoded, TF_TYPE)) == data
    assert deserialize_message(data, TFMessage) == TFMessage(transforms=transforms)
