"""The cell's configuration, read and validated once, then handed to every node as one document.

What one run depends on, each fact from one source:

- the test plan (``--plan``): legs, mountings, radius, speed profile;
- the sensor spec (``--sensor-spec``): range, noise, resolution, tolerances,
  so a ±8 g spec lowers the speed limit of the same run;
- the node parameters (``--params``, ROS params-file format): each node's own
  settings and the table's limits, checked against core.node_params;
- the site (``--site``, core.site): local gravity, measured or from latitude and height;
- the rig's tolerances (core.rig_model, ``config/rig/cell_rig.yaml``): what the extended estimate
  may estimate and the type-B terms of the rest;
- in simulation the truth file; on hardware nothing else;
- the devices: their ports and their sample rates, announced by the simulator
  or stated in the hardware ports file, and verified by each driver against
  what the device really delivers (devices.framing.RateCheck).

``build_cell_config`` reads the files once and refuses, before anything starts,
anything wrong with one line naming file and key; an unsafe plan included
(check_plan_limits with the limit from plan radius, spec range and the table).
The runner adds the devices (``with_devices``) and writes the result as
``cell_config.yaml`` in the run folder, with the *texts* of the files, so each
node parses the very same document (``load_cell_config``) and nobody re-reads
a file another process has read, or restates a limit another process holds::

    format: calib_rig.cell_config/1
    run_id: 20261213-173012
    simulated: true
    sampling: {imu_rate_hz: 200.0, encoder_sample_period_s: 0.002}
    ports: {motor: /dev/pts/3, encoder: /dev/pts/4, imu: /dev/pts/5, control: /dev/pts/6}
    files:
      plan: {path: /abs/config/plans/default.yaml, text: "name: default ..."}
      sensor_spec: {path: ..., text: ...}
      params: {path: ..., text: ...}
      truth: {path: ..., text: ...}        # simulation only

Several sensors on one table (``with_sensors``): the table's document lists them,
``sensors: [{id, radius_m, azimuth_rad}, ...]``, its ports ``imu`` a list in that order, and its
speed limit follows from the outermost block. Each sensor's nodes read a document of their own
(``for_sensor``, in ``sensors/<id>/cell_config.yaml``) with ``sensor: {id, radius_m, azimuth_rad}``:
the single-sensor document of that sensor, its plan at its block's radius, its IMU port, its truth.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from calib_rig.core.errors import ParameterFileError, PlanError
from calib_rig.core.kinematics import max_safe_omega_rad_s
from calib_rig.core.node_params import NODE_PARAMETERS, parse_params_document
from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2, SensorTruth, parse_truth
from calib_rig.core.plan import Plan, check_plan_limits, parse_plan
from calib_rig.core.rig_model import DEFAULT_RIG_DESCRIPTION, RigDescription, parse_rig_description
from calib_rig.core.site import Site, parse_site
from calib_rig.core.spec import SensorSpec, parse_spec
from calib_rig.core.yaml_files import parse_yaml_text, read_text_file
from calib_rig.devices.imu_protocol import IMU_INTERNAL_SAMPLE_RATE_HZ

FORMAT = 'calib_rig.cell_config/1'
REQUIRED_FILES = ('plan', 'sensor_spec', 'params')
FILE_WHAT = {'plan': 'plan file', 'sensor_spec': 'sensor spec file', 'params': 'cell parameter file',
             'truth': 'truth file', 'site': 'site file', 'rig_tolerances': 'rig file'}
# The default site: on hardware unsurveyed until the operator gives the site's own; in simulation the
# simulated lab, surveyed (the runner chooses by mode).
DEFAULT_SITE_FILE = Path(__file__).resolve().parents[2] / 'config' / 'site.yaml'
SIMULATED_SITE_FILE = Path(__file__).resolve().parents[2] / 'config' / 'site_sim.yaml'
# A cell configuration recorded before sites existed: the standard value, the Earth's spread as its uncertainty.
_UNSURVEYED_SITE = Site(gravity_mps2=STANDARD_GRAVITY_MPS2, gravity_uncertainty_mps2=0.026,
                        how='not given: standard gravity', source='<default>')
DEVICE_PORTS = ('motor', 'encoder', 'imu')
MAX_SENSORS = 4   # the blocks one table carries (the simulator's limit too)
SENSORS_DIR = 'sensors'   # of a run folder with several sensors: each one's result in sensors/<id>/


def is_sensor_id(name: object) -> bool:
    """A sensor's id is a ROS name token (its namespace, its result's folder): letters, digits, _; a letter first."""
    return (isinstance(name, str) and name.isascii() and name[:1].isalpha()
            and name.replace('_', 'a').isalnum())


@dataclass(frozen=True, kw_only=True)
class SensorPlace:
    """One of several sensors on the table: its name (a ROS name token, its namespace) and its block's place."""

    sensor_id: str
    radius_m: float
    azimuth_rad: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {'id': self.sensor_id, 'radius_m': float(self.radius_m), 'azimuth_rad': float(self.azimuth_rad)}


def _sensor_place(item: Any, *, where: str) -> SensorPlace:
    if not isinstance(item, Mapping) or set(item) != {'id', 'radius_m', 'azimuth_rad'}:
        raise ParameterFileError(f'{where} must be a mapping of id, radius_m, azimuth_rad, got {item!r}')
    sensor_id = item['id']
    if not is_sensor_id(sensor_id):
        raise ParameterFileError(f'{where}.id is {sensor_id!r}; expected a name of letters, digits and _')
    azimuth = item['azimuth_rad']
    if isinstance(azimuth, bool) or not isinstance(azimuth, (int, float)) or not math.isfinite(azimuth):
        raise ParameterFileError(f'{where}.azimuth_rad is {azimuth!r}; expected a finite number')
    return SensorPlace(sensor_id=sensor_id, radius_m=_positive(item['radius_m'], where=f'{where}.radius_m'),
                       azimuth_rad=float(azimuth))


@dataclass(frozen=True)
class RecordedFile:
    """A configuration file as the run read it: where from, and its whole text."""

    path: str
    text: str


@dataclass(frozen=True, kw_only=True)
class TableLimits:
    """What the table may do, whatever the plan asks (the motor_command section of the params file)."""

    range_margin: float
    table_rating_rad_s: float
    max_alpha_rad_s2: float
    overspeed_margin: float


@dataclass(frozen=True, kw_only=True)
class Sampling:
    """The devices' sample rates: announced by the simulator, or stated for the hardware and verified."""

    imu_rate_hz: float
    encoder_sample_period_s: float


@dataclass(frozen=True, kw_only=True)
class Ports:
    """pyserial URLs of the devices; ``control`` is the simulator's remount port (empty on hardware).

    ``imus``: one IMU port per sensor, in the sensors' order (``imu`` alone: the one sensor's).
    """

    motor: str
    encoder: str
    imu: str
    control: str = ''
    imus: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.imus:
            object.__setattr__(self, 'imus', (self.imu,))
        elif self.imus[0] != self.imu:
            raise ValueError(f'Ports: imu {self.imu} is not the first of imus {self.imus}')


@dataclass(frozen=True, kw_only=True)
class CellConfig:
    run_id: str
    simulated: bool
    plan: Plan
    spec: SensorSpec
    truth: SensorTruth | None
    site: Site
    nodes: Mapping[str, Mapping[str, Any]]       # node → validated parameters (core.node_params)
    files: Mapping[str, RecordedFile]            # kind (FILE_WHAT) → the file as read
    sampling: Sampling | None = None
    ports: Ports | None = None
    # The rig's tolerances (core.rig_model); None in a configuration recorded before they existed.
    rig_tolerances: RigDescription | None = None
    # Node parameters the runner's command line set over the params file (--bag-version): recorded
    # as such, so the document says where each value came from.
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    source: str = '<memory>'
    # Several sensors: the table's document lists them all; each sensor's own document names its one.
    sensors: tuple[SensorPlace, ...] = ()
    sensor: SensorPlace | None = None

    @property
    def sensor_ids(self) -> tuple[str, ...]:
        return tuple(place.sensor_id for place in self.sensors)

    @property
    def limits(self) -> TableLimits:
        motor = self.nodes['motor_command']
        return TableLimits(range_margin=motor['range_margin'], table_rating_rad_s=motor['table_rating_rad_s'],
                           max_alpha_rad_s2=motor['max_alpha_rad_s2'], overspeed_margin=motor['overspeed_margin'])

    @property
    def radius_m(self) -> float:
        """The radius the speed limit follows from: the outermost block's (a = ω² r), else the plan's."""
        return max(place.radius_m for place in self.sensors) if self.sensors else self.plan.radius_m

    @property
    def omega_limit_rad_s(self) -> float:
        """The largest safe table speed of this plan and sensor (kinematics.max_safe_omega_rad_s)."""
        return safe_omega_limit_rad_s(self.plan, self.spec, self.limits, gravity_mps2=self.site.gravity_mps2,
                                      radius_m=self.radius_m)

    def node(self, name: str) -> Mapping[str, Any]:
        return self.nodes[name]

    def require_devices(self) -> tuple[Sampling, Ports]:
        """Sampling and ports, or ParameterFileError: a node cannot start without them."""
        if self.sampling is None or self.ports is None:
            raise ParameterFileError(f'{self.source}: no sampling/ports: the runner adds them once the devices '
                                     'are known (CellConfig.with_devices)')
        return self.sampling, self.ports

    def with_devices(self, *, sampling: Sampling, ports: Ports) -> CellConfig:
        expected = max(len(self.sensors), 1)
        if len(ports.imus) != expected:
            raise ParameterFileError(f'{len(ports.imus)} IMU port{"s" if len(ports.imus) != 1 else ""} for '
                                     f'{expected} sensor{"s" if expected != 1 else ""}: one port per sensor')
        return replace(self, sampling=sampling, ports=ports)

    def with_sensors(self, places: tuple[SensorPlace, ...]) -> CellConfig:
        """The table's configuration for several sensors, its plan checked at the outermost block."""
        if not 2 <= len(places) <= MAX_SENSORS:
            raise ParameterFileError(f'{len(places)} sensors: a cell with several carries 2..{MAX_SENSORS}')
        ids = [place.sensor_id for place in places]
        if len(set(ids)) != len(ids):
            raise ParameterFileError(f'two sensors named {next(i for k, i in enumerate(ids) if i in ids[:k])!r}')
        return _checked(replace(self, sensors=tuple(places)))

    def sensor_frame_id(self, index: int) -> str:
        """Sensor ``index``'s axes, a frame of their own (REP-145, tf2): ``<id>/imu_link``, not one for all."""
        return f'{self.sensors[index].sensor_id}/{self.nodes["imu_driver"]["frame_id"]}'

    def for_sensor(self, index: int, *, truth: RecordedFile | None = None) -> CellConfig:
        """Sensor ``index``'s own document: its block's radius in the plan, its IMU port, its truth, its frame."""
        place = self.sensors[index]
        files = dict(self.files)
        if truth is not None:
            files['truth'] = truth
        ports = self.ports
        if ports is not None:
            ports = replace(ports, imu=ports.imus[index], imus=(ports.imus[index],))
        overrides = {n: dict(v) for n, v in self.overrides.items()}
        overrides.setdefault('imu_driver', {})['frame_id'] = self.sensor_frame_id(index)
        return _config_from_files(files, run_id=self.run_id, simulated=self.simulated, sampling=self.sampling,
                                  ports=ports, source=f'{self.source} (sensor {place.sensor_id})',
                                  overrides=overrides, sensor=place)

    def with_override(self, node: str, name: str, value: Any) -> CellConfig:
        """This configuration with one node parameter set from the command line (checked like the file)."""
        overrides = {n: dict(v) for n, v in self.overrides.items()}
        overrides.setdefault(node, {})[name] = value
        nodes = _apply_overrides(self.nodes, overrides, source='the command line')
        return replace(self, nodes=nodes, overrides=overrides)

    def to_yaml(self) -> str:
        document: dict[str, Any] = {'format': FORMAT, 'run_id': self.run_id, 'simulated': self.simulated}
        if self.sampling is not None:
            document['sampling'] = {'imu_rate_hz': float(self.sampling.imu_rate_hz),
                                    'encoder_sample_period_s': float(self.sampling.encoder_sample_period_s)}
        if self.ports is not None:
            imu: str | list[str] = self.ports.imu if len(self.ports.imus) == 1 else list(self.ports.imus)
            document['ports'] = {'motor': self.ports.motor, 'encoder': self.ports.encoder, 'imu': imu,
                                 'control': self.ports.control}
        if self.sensors:
            document['sensors'] = [place.as_dict() for place in self.sensors]
        if self.sensor is not None:
            document['sensor'] = self.sensor.as_dict()
        if self.overrides:
            document['overrides'] = {node: dict(values) for node, values in self.overrides.items()}
        document['files'] = {kind: {'path': f.path, 'text': f.text} for kind, f in self.files.items()}
        return yaml.safe_dump(document, sort_keys=False, width=100, allow_unicode=True)


def safe_omega_limit_rad_s(plan: Plan, spec: SensorSpec, limits: TableLimits, *,
                           gravity_mps2: float = STANDARD_GRAVITY_MPS2, radius_m: float | None = None) -> float:
    """The limit at ``radius_m`` (the outermost sensor's), the plan's radius if not given."""
    return max_safe_omega_rad_s(radius_m=plan.radius_m if radius_m is None else radius_m,
                                sensor_range_mps2=spec.range_mps2,
                                table_rating_rad_s=limits.table_rating_rad_s, range_margin=limits.range_margin,
                                max_alpha_rad_s2=limits.max_alpha_rad_s2, gravity_mps2=gravity_mps2)


def _apply_overrides(nodes: Mapping[str, Mapping[str, Any]], overrides: Mapping[str, Mapping[str, Any]], *,
                     source: str) -> dict[str, dict[str, Any]]:
    out = {node: dict(values) for node, values in nodes.items()}
    for node, values in overrides.items():
        if node not in NODE_PARAMETERS:
            raise ParameterFileError(f'{source}: override for unknown node {node!r}')
        table = {p.name: p for p in NODE_PARAMETERS[node]}
        for name, value in values.items():
            if name not in table:
                raise ParameterFileError(f'{source}: override of unknown parameter {node}.{name}')
            out[node][name] = table[name].check(value, where=f'{source}: {node}.{name}')
    return out


def _config_from_files(files: Mapping[str, RecordedFile], *, run_id: str, simulated: bool,
                       sampling: Sampling | None, ports: Ports | None, source: str,
                       overrides: Mapping[str, Mapping[str, Any]] | None = None,
                       sensors: tuple[SensorPlace, ...] = (), sensor: SensorPlace | None = None) -> CellConfig:
    for kind in REQUIRED_FILES:
        if kind not in files:
            raise ParameterFileError(f'{source}: no {FILE_WHAT[kind]} recorded (files.{kind})')
    plan = parse_plan(files['plan'].text, source=files['plan'].path)
    if sensor is not None:   # one of several: its block's radius is its reference's and its estimate's
        plan = replace(plan, radius_m=sensor.radius_m)
    spec = parse_spec(files['sensor_spec'].text, source=files['sensor_spec'].path)
    params = files['params']
    nodes = parse_params_document(parse_yaml_text(params.text, source=params.path, what='cell parameter file'),
                                  source=params.path)
    truth = parse_truth(files['truth'].text, source=files['truth'].path) if 'truth' in files else None
    site = _UNSURVEYED_SITE
    if 'site' in files:
        site = parse_site(files['site'].text, source=files['site'].path)
    rig_tolerances = None
    if 'rig_tolerances' in files:
        rig_tolerances = parse_rig_description(files['rig_tolerances'].text, source=files['rig_tolerances'].path)
    if overrides:
        nodes = _apply_overrides(nodes, overrides, source=f'{source} (overrides)')
    config = CellConfig(run_id=run_id, simulated=simulated, plan=plan, spec=spec, truth=truth, site=site, nodes=nodes,
                        files=dict(files), sampling=sampling, ports=ports, rig_tolerances=rig_tolerances,
                        overrides=dict(overrides or {}), source=source, sensors=sensors, sensor=sensor)
    return _checked(config)


def _checked(config: CellConfig) -> CellConfig:
    """The configuration, once its plan is within the speed limit of its radius, range and table."""
    plan, spec, files, params = config.plan, config.spec, config.files, config.files['params']
    limit = config.omega_limit_rad_s
    try:
        check_plan_limits(plan, max_safe_omega_rad_s=limit, max_alpha_rad_s2=config.limits.max_alpha_rad_s2)
    except PlanError as exc:
        # Say where the limit comes from: a spec for a smaller range lowers it.
        raise PlanError(f'{exc}; the limit follows from the sensor range {spec.range_mps2:g} m/s² '
                        f'({spec.range_mps2 / STANDARD_GRAVITY_MPS2:.3g} g, {files["sensor_spec"].path}), range_margin '
                        f'{config.limits.range_margin:g}, radius {config.radius_m:g} m and the table rating '
                        f'{config.limits.table_rating_rad_s:g} rad/s ({params.path})') from None
    return config


def build_cell_config(*, plan_file: str | Path, sensor_spec_file: str | Path, params_file: str | Path,
                      simulated: bool, truth_file: str | Path | None = None, run_id: str = '',
                      site_file: str | Path | None = DEFAULT_SITE_FILE,
                      rig_tolerances_file: str | Path | None = DEFAULT_RIG_DESCRIPTION) -> CellConfig:
    """Read each file once, validate everything, check the plan against the limits; no devices yet."""
    if simulated != (truth_file is not None):
        raise ValueError('a simulated cell needs a truth file, and only a simulated one has one')
    files = {}
    for kind, path in (('plan', plan_file), ('sensor_spec', sensor_spec_file), ('params', params_file),
                       ('truth', truth_file), ('site', site_file), ('rig_tolerances', rig_tolerances_file)):
        if path is None:
            continue
        resolved = Path(path).resolve()
        files[kind] = RecordedFile(str(resolved), read_text_file(resolved, what=FILE_WHAT[kind],
                                                                 error=PlanError if kind == 'plan'
                                                                 else ParameterFileError))
    return _config_from_files(files, run_id=run_id, simulated=simulated, sampling=None, ports=None,
                              source='<command line>')


def _positive(value: Any, *, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ParameterFileError(f'{where} is {value!r}; expected a finite number > 0')
    return float(value)


def parse_devices(document: Any, *, source: str, simulated: bool) -> tuple[Sampling, Ports]:
    """Ports and sample rates from the simulator's announcement or a hardware ports file.

    A hardware ports file::

        motor: /dev/ttyUSB0           # device paths or pyserial URLs
        encoder: /dev/ttyUSB1
        imu: /dev/ttyUSB2
        imu_sample_rate_hz: 819.2     # what the IMU is configured to (819.2 / (SMPL_PRD + 1))
        encoder_sample_period_s: 0.002

    Several sensors: ``imu`` a list of one port per sensor, and (hardware) ``sensors`` a list as
    long, in the same order, of where each block stands (``hardware_sensor_places``).
    """
    if not isinstance(document, Mapping):
        raise ParameterFileError(f'{source}: expected a mapping of ports and rates, found {type(document).__name__}')
    known = set(DEVICE_PORTS) | {'imu_sample_rate_hz', 'encoder_sample_period_s'}
    if not simulated:
        known.add('sensors')     # where each block stands, when there are several (hardware_sensor_places)
    if simulated:
        # The simulator's announcement; system_time_at_sim_zero_s anchors its true sample times
        # to the host clock for tools (bench/live_stamps.py), nothing in the cell uses it.
        known |= {'control', 'time_scale', 'pid', 'system_time_at_sim_zero_s', 'sensor_ids'}
    unknown = sorted(set(document) - known, key=str)
    if unknown:
        raise ParameterFileError(f'{source}: unknown key {unknown[0]}; expected {sorted(known)}')
    missing = [k for k in (*DEVICE_PORTS, 'imu_sample_rate_hz', 'encoder_sample_period_s') if k not in document]
    if missing:
        raise ParameterFileError(f'{source}: missing key {missing[0]}'
                                 + (' (the rate the device is configured to; the driver verifies it)'
                                    if 'rate' in missing[0] or 'period' in missing[0] else ''))
    # imu: one port, or a list of one per sensor (several sensors), in the sensors' order.
    raw_imu = document['imu']
    imus = tuple(raw_imu) if isinstance(raw_imu, list) else (raw_imu,)
    if not 1 <= len(imus) <= MAX_SENSORS:
        raise ParameterFileError(f'{source}: imu lists {len(imus)} ports; expected 1..{MAX_SENSORS}, one per sensor')
    for key in ('motor', 'encoder') + (('control',) if simulated and 'control' in document else ()):
        if not isinstance(document[key], str) or not document[key]:
            raise ParameterFileError(f'{source}: {key} is {document[key]!r}; expected a port (path or URL)')
    for k, url in enumerate(imus):
        if not isinstance(url, str) or not url:
            where = 'imu' if len(imus) == 1 else f'imu[{k}]'
            raise ParameterFileError(f'{source}: {where} is {url!r}; expected a port (path or URL)')
    named = [('motor', document['motor']), ('encoder', document['encoder'])]
    named += [('imu' if len(imus) == 1 else f'imu[{k}]', url) for k, url in enumerate(imus)]
    for k, (name, url) in enumerate(named):
        other = next((n for n, u in named[:k] if u == url), None)
        if other is not None:
            raise ParameterFileError(f'{source}: two devices on one port: {other} and {name} are both {url}')
    sampling = Sampling(imu_rate_hz=_positive(document['imu_sample_rate_hz'], where=f'{source}: imu_sample_rate_hz'),
                        encoder_sample_period_s=_positive(document['encoder_sample_period_s'],
                                                          where=f'{source}: encoder_sample_period_s'))
    if sampling.imu_rate_hz > IMU_INTERNAL_SAMPLE_RATE_HZ + 1e-9:
        raise ParameterFileError(f'{source}: imu_sample_rate_hz = {sampling.imu_rate_hz:g} Hz is above the '
                                 f'IMU\'s internal rate {IMU_INTERNAL_SAMPLE_RATE_HZ:g} Hz')
    ports = Ports(motor=document['motor'], encoder=document['encoder'], imu=imus[0], imus=imus,
                  control=str(document.get('control', '') or '') if simulated else '')
    return sampling, ports


def hardware_sensor_places(document: Mapping[str, Any], ports: Ports, *, source: str) -> tuple[SensorPlace, ...]:
    """The hardware ports file's ``sensors``: where each block stands, one per IMU port (() for one sensor).

        imu: [/dev/ttyUSB2, /dev/ttyUSB3]
        sensors:                      # measured on the table, in the order of the IMU ports
          - {id: left, radius_m: 0.45, azimuth_rad: 0.0}
          - {id: right, radius_m: 0.40, azimuth_rad: 3.1416}
    """
    raw = document.get('sensors')
    if len(ports.imus) == 1:
        if raw is not None:
            raise ParameterFileError(f'{source}: sensors is for several IMU ports; one sensor stands where the '
                                     'plan says (its radius_m)')
        return ()
    if not isinstance(raw, list) or len(raw) != len(ports.imus):
        raise ParameterFileError(f'{source}: {len(ports.imus)} IMU ports need sensors: a list of as many '
                                 '{id, radius_m, azimuth_rad}, where each block stands, in the same order')
    return tuple(_sensor_place(item, where=f'{source}: sensors[{k}]') for k, item in enumerate(raw))


def parse_cell_config(text: str, *, source: str) -> CellConfig:
    """The document of CellConfig.to_yaml back, validated again from the recorded texts."""
    document = parse_yaml_text(text, source=source, what='cell configuration')
    if not isinstance(document, Mapping) or document.get('format') != FORMAT:
        found = document.get('format') if isinstance(document, Mapping) else type(document).__name__
        raise ParameterFileError(f'{source}: not a cell configuration of format {FORMAT} (found {found!r})')
    raw_files = document.get('files')
    if not isinstance(raw_files, Mapping):
        raise ParameterFileError(f'{source}: files must be a mapping of kind: {{path, text}}')
    files = {}
    for kind, item in raw_files.items():
        if kind not in FILE_WHAT or not isinstance(item, Mapping) or not isinstance(item.get('text'), str):
            raise ParameterFileError(f'{source}: files.{kind} is not a recorded file of a known kind')
        files[str(kind)] = RecordedFile(str(item.get('path', kind)), item['text'])
    simulated = bool(document.get('simulated'))
    sampling = ports = None
    if document.get('sampling') is not None or document.get('ports') is not None:
        raw_sampling, raw_ports = document.get('sampling') or {}, dict(document.get('ports') or {})
        if not isinstance(raw_sampling, Mapping):
            raise ParameterFileError(f'{source}: sampling must be a mapping')
        if not raw_ports.get('control'):
            raw_ports.pop('control', None)
        sampling, ports = parse_devices(
            {**raw_ports, 'imu_sample_rate_hz': raw_sampling.get('imu_rate_hz'),
             'encoder_sample_period_s': raw_sampling.get('encoder_sample_period_s')},
            source=source, simulated=simulated)
    overrides = document.get('overrides') or {}
    if not isinstance(overrides, Mapping) or not all(isinstance(v, Mapping) for v in overrides.values()):
        raise ParameterFileError(f'{source}: overrides must map node: {{parameter: value}}')
    raw_sensors = document.get('sensors') or []
    if not isinstance(raw_sensors, list):
        raise ParameterFileError(f'{source}: sensors must be a list of {{id, radius_m, azimuth_rad}}')
    sensors = tuple(_sensor_place(item, where=f'{source}: sensors[{k}]') for k, item in enumerate(raw_sensors))
    sensor = (_sensor_place(document['sensor'], where=f'{source}: sensor') if document.get('sensor') is not None
              else None)
    return _config_from_files(files, run_id=str(document.get('run_id') or ''), simulated=simulated,
                              sampling=sampling, ports=ports, source=source, overrides=overrides,
                              sensors=sensors, sensor=sensor)


def load_cell_config(path: str | Path) -> CellConfig:
    path = Path(path)
    return parse_cell_config(read_text_file(path, what='cell configuration'), source=str(path))

