"""The three input topics' messages as the collector's inputs: their few fields read at their CDR offsets.

Each topic's first message is checked against rosbags' deserializer, so the
fast readers never guess; a topic recorded with another definition of its
type is decoded with the definition embedded in the bag, as long as the
fields the replay reads are still there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from calib_rig.bag.errors import MessageDefinitionError
from calib_rig.bag.fields import CDR_LE, imu_fields, motor_fields
from calib_rig.bag.reader import BagReader
from calib_rig.topics import IMU_TYPE, MOTOR_TYPE, TOPIC_IMU, TOPIC_MOTOR, TOPIC_REFERENCE

# The topics the pairs are made of, with the type the fast readers below are written for.
EXPECTED_TYPES = {TOPIC_IMU: IMU_TYPE, TOPIC_REFERENCE: IMU_TYPE, TOPIC_MOTOR: MOTOR_TYPE}

def stamp_ns(msg) -> int:
    """A deserialized message's header stamp, ns."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _imu_from_msg(msg):
    a, w = msg.linear_acceleration, msg.angular_velocity
    return stamp_ns(msg), (a.x, a.y, a.z), (w.x, w.y, w.z)


def _motor_from_msg(msg):
    return stamp_ns(msg), msg.state, msg.leg_index


_FAST = {IMU_TYPE: (imu_fields, _imu_from_msg), MOTOR_TYPE: (motor_fields, _motor_from_msg)}


@dataclass
class TopicDecoder:
    """How one topic's messages become the collector's inputs; ``note`` says if not the usual way."""

    topic: str
    decode: Callable[[bytes], tuple]
    note: str = ''


def _bag_typestore(bag: BagReader, topic: str) -> Typestore:
    """A typestore of the definition embedded in the bag for this topic (the one it was recorded with)."""
    info = bag.topics[topic]
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(get_types_from_msg(info.msgdef, info.msgtype))
    except Exception as exc:  # rosbags' parser raises several types; an unparsable definition ends here
        raise MessageDefinitionError(f'{bag.where}: topic {topic} was recorded with a definition of {info.msgtype} '
                                     f'that changed since and does not parse ({" ".join(str(exc).split())})') from None
    return store


def make_decoder(bag: BagReader, topic: str, relative: str) -> TopicDecoder:
    """The decoder for ``topic`` (recorded name of the cell's ``relative`` topic)."""
    info = bag.topics[topic]
    expected = EXPECTED_TYPES[relative]
    if info.msgtype != expected:
        bag.check_types([topic])   # a type unknown to the typestore: the reader's own one-line error
        raise MessageDefinitionError(f'{bag.where}: topic {topic} has type {info.msgtype}, not the cell\'s {expected}')
    fast, from_msg = _FAST[expected]
    try:
        bag.check_types([topic])
    except MessageDefinitionError as exc:
        # Recorded before a change of the definition: decode with the bag's own, if it still has our fields.
        store = _bag_typestore(bag, topic)

        def decode(data: bytes, store=store, msgtype=info.msgtype) -> tuple:
            return from_msg(store.deserialize_cdr(data, msgtype))
        first = next(iter(bag.records([topic])), None)
        if first is not None:
            try:
                decode(first[2])
            except AttributeError as missing:
                raise MessageDefinitionError(f'{exc}; the replay needs a field it no longer has ({missing})') from None
            except Exception as bad:  # the recorded bytes do not match the recorded definition
                raise MessageDefinitionError(f'{exc}; its messages do not decode with the recorded '
                                             f'definition either ({" ".join(str(bad).split())})') from None
        return TopicDecoder(topic, decode, note=f'{str(exc).split(": ", 1)[-1]}; decoded with the definition '
                                                 'embedded in the bag')
    first = next(iter(bag.records([topic])), None)
    if first is None or first[2][:2] != CDR_LE:
        return TopicDecoder(topic, lambda data: from_msg(bag.typestore.deserialize_cdr(data, info.msgtype)))
    reference = from_msg(bag.typestore.deserialize_cdr(first[2], info.msgtype))
    if fast(first[2]) != reference:   # the offsets above no longer fit the definition: never guess
        raise MessageDefinitionError(f'{bag.where}: topic {topic}: the fast {info.msgtype} reader disagrees with '
                                     'rosbags on its first message')
    return TopicDecoder(topic, fast)
