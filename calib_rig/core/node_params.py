"""Every node's parameters: name, type, default, range, meaning. One table, read by all.

The runner validates ``config/cell.yaml`` (ROS params-file format, a section
``/**/<node>: ros__parameters:`` per node) against this table before anything
starts; each node declares its ROS parameters from the same table, with the
values the runner validated. So a range, a default or a type is written here
and nowhere else, and a misspelled key (``stale_timout_s``) is refused with
the file and the key named instead of silently leaving the default in force.

What is not a node's own setting has no parameter here: the sensor's range
and noise come from the sensor spec, the sample rates from the devices, the
plan and the run folder from the runner (core.cell_config).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calib_rig.bag.writer import (
    DEFAULT_CHUNK_SIZE_BYTES,
    DEFAULT_FLUSH_PERIOD_S,
    MAX_CHUNK_SIZE_BYTES,
    MIN_CHUNK_SIZE_BYTES,
    STORAGES,
)
from calib_rig.core.calibration import NOISE_MODELS
from calib_rig.core.errors import ParameterFileError
from calib_rig.core.yaml_files import load_yaml_file
from calib_rig.devices.encoder_protocol import ENCODER_DEFAULT_BAUDRATE
from calib_rig.devices.imu_protocol import IMU_DEFAULT_BAUDRATE
from calib_rig.devices.motor_protocol import MOTOR_DEFAULT_BAUDRATE


@dataclass(frozen=True, kw_only=True)
class NodeParameter:
    """One ROS parameter of a node. ``kind`` is float, int, str, bool or list (of str)."""

    name: str
    kind: type
    default: Any
    description: str
    low: float | None = None          # inclusive range for float and int
    high: float | None = None
    choices: tuple[str, ...] | None = None

    def check(self, value: Any, *, where: str) -> Any:
        """The value as its kind, or ParameterFileError naming ``where`` (file and key)."""
        if self.kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterFileError(f'{where} is {value!r} ({type(value).__name__}); expected a number')
            if not math.isfinite(value):
                raise ParameterFileError(f'{where} is {value!r}; expected a finite number')
            value = float(value)
        elif self.kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterFileError(f'{where} is {value!r} ({type(value).__name__}); expected an integer')
        elif self.kind is bool:
            if not isinstance(value, bool):
                raise ParameterFileError(f'{where} is {value!r} ({type(value).__name__}); expected true or false')
        elif self.kind is str:
            if not isinstance(value, str):
                raise ParameterFileError(f'{where} is {value!r} ({type(value).__name__}); expected a string')
            if self.choices is not None and value not in self.choices:
                raise ParameterFileError(f'{where} is {value!r}; expected one of {list(self.choices)}')
        elif self.kind is list:
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise ParameterFileError(f'{where} is {value!r}; expected a list of strings')
            value = list(value)
        if self.low is not None and self.high is not None and not self.low <= value <= self.high:
            raise ParameterFileError(f'{where} = {value!r} is outside [{self.low:g}, {self.high:g}]')
        return value


def _p(name: str, kind: type, default: Any, description: str, **limits: Any) -> NodeParameter:
    return NodeParameter(name=name, kind=kind, default=default, description=description, **limits)


# The cell's nodes and their own settings (the defaults are the shipped config/cell.yaml's values).
NODE_PARAMETERS: dict[str, tuple[NodeParameter, ...]] = {
    'imu_driver': (
        _p('frame_id', str, 'imu_link', 'frame of the sensor axes (REP-145)'),
        _p('baudrate', int, IMU_DEFAULT_BAUDRATE, 'serial baud rate (ignored on a pty)', low=9600, high=12_000_000),
    ),
    'encoder': (
        _p('frame_id', str, 'table', 'frame of the table angle'),
        _p('baudrate', int, ENCODER_DEFAULT_BAUDRATE, 'serial baud rate (ignored on a pty)', low=9600, high=12_000_000),
    ),
    'reference_model': (
        _p('half_window_s', float, 0.02, 'half width of the encoder fit window, s (also the latency floor)',
           low=0.002, high=0.5),
        _p('pending_timeout_s', float, 5.0, 'an IMU sample waiting longer for encoder data is dropped, s',
           low=0.05, high=10.0),
    ),
    'motor_command': (
        _p('baudrate', int, MOTOR_DEFAULT_BAUDRATE, 'serial baud rate (ignored on a pty)', low=9600, high=12_000_000),
        _p('range_margin', float, 0.9, 'fraction of the sensor range the plan may use', low=0.1, high=1.0),
        _p('table_rating_rad_s', float, 36.6, "the table's rated speed, rad/s", low=0.1, high=500.0),
        _p('max_alpha_rad_s2', float, 1.2, 'largest ramp rate a plan may ask, rad/s²', low=0.01, high=100.0),
        _p('stale_timeout_s', float, 0.5, 'stop the table when encoder or IMU is silent this long, s',
           low=0.05, high=10.0),
        _p('overspeed_margin', float, 0.05, 'fault when |ω| exceeds the limit by this fraction', low=0.0, high=0.5),
        _p('speed_disagreement_rad_s', float, 0.5, 'fault when the encoder\'s and the controller\'s ω differ by '
                                                   'more than this, rad/s', low=0.05, high=10.0),
        _p('remount_settle_s', float, 0.5, 'wait after a remount before the leg starts, s', low=0.0, high=60.0),
        _p('start_delay_s', float, 2.0, 'wait for the other nodes before the first leg, s', low=0.0, high=600.0),
        _p('startup_timeout_s', float, 15.0, 'after the start delay, fault if encoder or IMU are still silent '
                                              'this long, s', low=0.1, high=600.0),
    ),
    'estimator': (
        _p('noise_model', str, 'static', 'R from the rest holds (static) or from the spec (appendix_c)',
           choices=NOISE_MODELS),
        _p('error_state_every_n', int, 10, 'publish ErrorState after every n-th update', low=1, high=100_000),
        _p('pair_memory_s', float, 60.0, 'memory bound: a stream waits for the other at most this many seconds '
                                         'of samples (not a timeout: within it nothing is dropped), s',
           low=1.0, high=600.0),
        _p('leg_end_guard_s', float, 0.25, 'pairs stamped this close before the end of their leg (the REMOUNT, '
                                           'DONE or FAULT that follows) are left out of the result, s',
           low=0.0, high=5.0),
        _p('finish_grace_s', float, 2.0, 'after the plan completes: finish once no reference came for this long, s',
           low=0.1, high=60.0),
        _p('finish_timeout_s', float, 60.0, 'after the plan completes: finish at the latest this long after, s',
           low=1.0, high=600.0),
        _p('estimate_rig_terms', bool, True, 'the final result estimates the rig terms with the 12 and states '
                                             'the GUM budget (core.rig_model; rig file and site of the run); '
                                             'false: the 12-state sigma, right only on a perfect rig'),
    ),
    'recorder': (
        _p('storage', str, 'mcap', 'storage plugin', choices=tuple(STORAGES)),
        _p('bag_version', int, 9, 'rosbag2 metadata version: 9 (Jazzy) or 8 (older consumers)', low=8, high=9),
        _p('topics', list, [], 'topic names to record, relative to the namespace; empty: all under the namespace'),
        _p('extra_topics', list, [], 'absolute topics outside the namespace to record too, e.g. /diagnostics'),
        _p('discovery_period_s', float, 1.0, 'graph poll period for new topics, s', low=0.05, high=60.0),
        _p('chunk_size_bytes', int, DEFAULT_CHUNK_SIZE_BYTES,
           'MCAP chunk size: a crash loses at most one open chunk, bytes',
           low=MIN_CHUNK_SIZE_BYTES, high=MAX_CHUNK_SIZE_BYTES),
        _p('flush_period_s', float, DEFAULT_FLUSH_PERIOD_S,
           'the open chunk goes to disk when its first message is this old, s',
           low=0.05, high=60.0),
    ),
}

# The cell's shipped settings: what the runner uses unless told otherwise (--params).
DEFAULT_PARAMS_FILE = Path(__file__).resolve().parents[2] / 'config' / 'cell.yaml'

# A params-file section key: the node's name, optionally behind a namespace or the /** wildcard.
_SECTION_KEY = re.compile(r'^(?:/\*\*/|/(?:[A-Za-z0-9_]+/)*)?([A-Za-z_][A-Za-z0-9_]*)$')


def parameter_table(node: str) -> dict[str, NodeParameter]:
    return {p.name: p for p in NODE_PARAMETERS[node]}


def defaults(node: str) -> dict[str, Any]:
    return {p.name: p.default for p in NODE_PARAMETERS[node]}


def parse_params_document(document: Any, *, source: str) -> dict[str, dict[str, Any]]:
    """Every node's validated parameters (defaults filled in) from a parsed ROS params file.

    Refused, with one line naming the file and the key: a document or section that is
    not a mapping, a section for a node the cell does not have, a key other than
    ``ros__parameters``, an unknown parameter, a wrong type, NaN or ∞, a value out of range.
    """
    if document is None:
        document = {}
    if not isinstance(document, Mapping):
        raise ParameterFileError(f'{source}: the document is {type(document).__name__}; expected a mapping '
                                 'of node sections (/**/<node>: ros__parameters: ...)')
    out = {node: defaults(node) for node in NODE_PARAMETERS}
    for key, section in document.items():
        match = _SECTION_KEY.match(str(key))
        node = match.group(1) if match else None
        if node not in NODE_PARAMETERS:
            raise ParameterFileError(f'{source}: unknown node section {key!r}; the cell has '
                                     f'{sorted(NODE_PARAMETERS)} (written /**/<node>)')
        if not isinstance(section, Mapping):
            raise ParameterFileError(f'{source}: {key} is {type(section).__name__}; expected a mapping '
                                     'with ros__parameters')
        extra = sorted(set(section) - {'ros__parameters'}, key=str)
        if extra:
            raise ParameterFileError(f'{source}: unknown key {key}.{extra[0]}; expected ros__parameters')
        params = section.get('ros__parameters') or {}
        if not isinstance(params, Mapping):
            raise ParameterFileError(f'{source}: {key}.ros__parameters is {type(params).__name__}; '
                                     'expected a mapping')
        table = parameter_table(node)
        for name, value in params.items():
            where = f'{source}: {key}.ros__parameters.{name}'
            if name not in table:
                raise ParameterFileError(f'{source}: unknown parameter {key}.ros__parameters.{name}; '
                                         f'{node} has {sorted(table)}')
            out[node][name] = table[name].check(value, where=where)
    return out


def load_node_params(path: str | Path = DEFAULT_PARAMS_FILE) -> dict[str, dict[str, Any]]:
    """parse_params_document of a file: the cell's settings for tools that run the cell's code offline."""
    return parse_params_document(load_yaml_file(path, what='cell parameter file'), source=str(path))
