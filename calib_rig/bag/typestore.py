"""The rosbags typestore of the cell: ROS 2 Jazzy's types plus calib_rig_msgs from msg_defs/.

The .msg files in msg_defs/msg are the one source of truth: the CMake build
generates the rclpy types from them, and this module registers the same text
with rosbags, so a message serialized by rclpy deserializes here unchanged.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from calib_rig.bag.errors import MessageDefinitionError

MSG_PACKAGE = 'calib_rig_msgs'
_REPO_MSG_DIR = Path(__file__).resolve().parents[2] / 'msg_defs' / 'msg'


def find_msg_dir() -> Path:
    """The msg/ folder of calib_rig_msgs: the source tree's, else the installed share/ one."""
    if _REPO_MSG_DIR.is_dir():
        return _REPO_MSG_DIR
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        candidate = Path(prefix) / 'share' / MSG_PACKAGE / 'msg'
        if prefix and candidate.is_dir():
            return candidate
    raise MessageDefinitionError(f'no msg/ folder of {MSG_PACKAGE} found in {_REPO_MSG_DIR} '
                                 'or under AMENT_PREFIX_PATH')


def cell_message_definitions(msg_dir: Path | None = None) -> dict[str, str]:
    """Type name (``calib_rig_msgs/msg/ErrorState``) → .msg text, for every custom type."""
    msg_dir = find_msg_dir() if msg_dir is None else Path(msg_dir)
    definitions = {f'{MSG_PACKAGE}/msg/{path.stem}': path.read_text()
                   for path in sorted(msg_dir.glob('*.msg'))}
    if not definitions:
        raise MessageDefinitionError(f'{msg_dir}: no .msg files')
    return definitions


@lru_cache(maxsize=4)
def _cached_typestore(msg_dir: str) -> Typestore:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in cell_message_definitions(Path(msg_dir)).items():
        try:
            types.update(get_types_from_msg(text, name))
        except Exception as exc:  # rosbags raises its own parser errors; name the file instead
            raise MessageDefinitionError(f'{msg_dir}/{name.rsplit("/", 1)[-1]}.msg: cannot parse ({exc})') from exc
    typestore.register(types)
    return typestore


def cell_typestore(msg_dir: Path | None = None) -> Typestore:
    """A Jazzy typestore with calib_rig_msgs registered (cached per msg folder)."""
    return _cached_typestore(str(find_msg_dir() if msg_dir is None else Path(msg_dir).resolve()))
