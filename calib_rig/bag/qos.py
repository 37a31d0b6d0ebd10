"""QoS profiles as a bag records them: pure data, no rclpy.

The enums are rosbags' (``rosbags.interfaces``), whose values are rmw's
(``rmw_qos_*_policy_t``), so an rclpy ``QoSProfile`` converts field by field
and a profile serializes the way rosbag2 Jazzy writes ``offered_qos_profiles``
(``rosbag2_storage/qos.cpp``):

- metadata version 9: a YAML *list* of mappings, enums by lower-case rmw name
  (``reliability: best_effort``), durations as ``{sec, nsec}``;
- metadata version 8: one YAML *string* holding that list with the enums as
  integers (``reliability: 2``).

An infinite duration is rmw's ``RMW_DURATION_INFINITE`` = {sec 9223372036,
nsec 854775807} (int64 max ns split), what the graph reports for "unset".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, TypeAlias, cast

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

from calib_rig.bag.errors import BagError

if TYPE_CHECKING:
    from rosbags.rosbag2.metadata import QosDict

History = QosHistory
Reliability = QosReliability
Durability = QosDurability
Liveliness = QosLiveliness

INFINITE_NS = 2**63 - 1


def _split_ns(ns: int) -> QosTime:
    sec, nsec = divmod(min(int(ns), INFINITE_NS), 1_000_000_000)
    return QosTime(sec, nsec)


@dataclass(frozen=True)
class QosProfile:
    """One QoS profile; durations in ns (``INFINITE_NS`` = unset, as the rmw graph reports it)."""

    reliability: Reliability = Reliability.RELIABLE
    durability: Durability = Durability.VOLATILE
    history: History = History.KEEP_LAST
    depth: int = 10
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: Liveliness = Liveliness.AUTOMATIC
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def to_rosbags(self) -> Qos:
        return Qos(self.history, int(self.depth), self.reliability, self.durability,
                   _split_ns(self.deadline_ns), _split_ns(self.lifespan_ns), self.liveliness,
                   _split_ns(self.liveliness_lease_duration_ns), bool(self.avoid_ros_namespace_conventions))

    @classmethod
    def from_rosbags(cls, qos: Qos) -> QosProfile:
        def ns(t: QosTime) -> int:
            return min(t.sec * 1_000_000_000 + t.nsec, INFINITE_NS)
        return cls(reliability=qos.reliability, durability=qos.durability, history=qos.history,
                   depth=qos.depth, deadline_ns=ns(qos.deadline), lifespan_ns=ns(qos.lifespan),
                   liveliness=qos.liveliness, liveliness_lease_duration_ns=ns(qos.liveliness_lease_duration),
                   avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)

    def to_dict(self) -> QosDict:
        """The rosbag2 version-9 mapping of this profile."""
        return dump_qos_v9([self.to_rosbags()])[0]

    @classmethod
    def from_dict(cls, item: Mapping[str, object]) -> QosProfile:
        """A mapping in the rosbag2 v8 (integer enums) or v9 (names) form; missing keys take defaults."""
        full = {**DEFAULT.to_dict(), **dict(item)}
        try:
            # parse_qos checks every key and value: the cast is what it verifies.
            return cls.from_rosbags(parse_qos([cast('QosDict', full)])[0])
        except (KeyError, TypeError, ValueError) as exc:
            raise BagError(f'QoS profile {dict(item)!r} is malformed ({exc})') from exc


# The rclpy presets the cell uses (rclpy.qos.qos_profile_sensor_data and a latched result).
DEFAULT = QosProfile()
SENSOR_DATA = QosProfile(reliability=Reliability.BEST_EFFORT, depth=5)
LATCHED = QosProfile(durability=Durability.TRANSIENT_LOCAL, depth=1)

QosLike: TypeAlias = QosProfile | Qos | Mapping[str, object]


def as_profile(qos: QosLike) -> QosProfile:
    """Accept a QosProfile, a rosbags Qos, or a rosbag2-style mapping."""
    if isinstance(qos, QosProfile):
        return qos
    if isinstance(qos, Qos):
        return QosProfile.from_rosbags(qos)
    if isinstance(qos, Mapping):
        return QosProfile.from_dict(qos)
    raise BagError(f'not a QoS profile: {qos!r} (give a QosProfile, a rosbags Qos or a mapping)')


def adapt_request_to_offers(offers: Sequence[QosLike], *, depth: int = 1000) -> QosProfile:
    """The subscription QoS that connects to every offer, as rosbag2's ``adapt_request_to_offers``.

    Reliable only if every publisher is reliable (a reliable reader does not
    match a best-effort writer); transient-local only if every publisher is,
    so latched samples published before the subscription are still delivered.
    Deadline and liveliness stay unset, which matches any offer.
    """
    profiles = [as_profile(q) for q in offers]
    reliable = bool(profiles) and all(p.reliability == Reliability.RELIABLE for p in profiles)
    transient = bool(profiles) and all(p.durability == Durability.TRANSIENT_LOCAL for p in profiles)
    return replace(DEFAULT, depth=depth,
                   reliability=Reliability.RELIABLE if reliable or not profiles else Reliability.BEST_EFFORT,
                   durability=Durability.TRANSIENT_LOCAL if transient else Durability.VOLATILE)
