"""core.cell_config and core.node_params: the cell's configuration read once, every file refused cleanly."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from calib_rig.core.cell_config import (
    Ports,
    Sampling,
    build_cell_config,
    load_cell_config,
    parse_cell_config,
    parse_devices,
)
from calib_rig.core.errors import CalibRigError, ParameterFileError, PlanError
from calib_rig.core.node_params import NODE_PARAMETERS, load_node_params

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
PLAN = CONFIG / 'plans' / 'default.yaml'
SPEC = CONFIG / 'sensors' / 'adis16400.yaml'
PARAMS = CONFIG / 'cell.yaml'
TRUTH = CONFIG / 'truth' / 'default.yaml'


def _build(**changes):
    kwargs = dict(plan_file=PLAN, sensor_spec_file=SPEC, params_file=PARAMS, truth_file=TRUTH, simulated=True)
    kwargs.update(changes)
    return build_cell_config(**kwargs)


def test_the_shipped_configuration_loads_and_round_trips_through_its_document():
    config = _build(run_id='r1').with_override('recorder', 'bag_version', 8)
    config = config.with_devices(sampling=Sampling(imu_rate_hz=819.2, encoder_sample_period_s=0.002),
                                 ports=Ports(motor='/dev/a', encoder='/dev/b', imu='/dev/c', control='/dev/d'))
    again = parse_cell_config(config.to_yaml(), source='cell_config.yaml')
    assert again.plan == config.plan and again.spec == config.spec and again.nodes == config.nodes
    assert again.sampling == config.sampling and again.ports == config.ports and again.run_id == 'r1'
    assert again.nodes['recorder']['bag_version'] == 8 and again.overrides == {'recorder': {'bag_version': 8}}
    assert again.omega_limit_rad_s == pytest.approx(18.77, abs=0.01)   # 0.9 · 18 g at 0.45 m
    # Every section of the shipped cell.yaml is a node the table knows, and every node has one.
    assert set(load_node_params(PARAMS)) == set(NODE_PARAMETERS)


def test_a_spec_for_a_smaller_range_lowers_the_speed_limit_and_refuses_the_plan(tmp_path):
    spec = yaml.safe_load(SPEC.read_text())
    spec['range_mps2'] = 8 * 9.80665
    small = tmp_path / 'adxl_8g.yaml'
    small.write_text(yaml.safe_dump(spec))
    with pytest.raises(PlanError) as info:
        _build(sensor_spec_file=small)
    message = str(info.value)
    assert str(small) in message and 'exceeds the safe speed limit 12.47 rad/s' in message and '8 g' in message
    slow = _build(sensor_spec_file=small, plan_file=CONFIG / 'plans' / 'short.yaml')   # 7 rad/s at most
    assert slow.omega_limit_rad_s == pytest.approx(12.47, abs=0.01)


@pytest.mark.parametrize('text, words', [
    ('/**/motor_command:\n  ros__parameters:\n    stale_timout_s: 0.5\n',
     ['unknown parameter /**/motor_command.ros__parameters.stale_timout_s']),
    ('/**/motor_command:\n  ros__parameters:\n    stale_timeout_s: .nan\n', ['stale_timeout_s is nan', 'finite']),
    ('/**/motor_command:\n  ros__parameters:\n    stale_timeout_s: .inf\n', ['stale_timeout_s is inf']),
    ('/**/motor_command:\n  ros__parameters:\n    stale_timeout_s: "0.5"\n', ["'0.5' (str)", 'expected a number']),
    ('/**/motor_command:\n  ros__parameters:\n    stale_timeout_s: true\n', ['expected a number']),
    ('/**/motor_command:\n  ros__parameters:\n    stale_timeout_s: 100.0\n', ['outside [0.05, 10]']),
    ('/**/estimator:\n  ros__parameters:\n    noise_model: magic\n', ["'magic'", 'static']),
    ('/**/estimator:\n  ros__parameters:\n    error_state_every_n: 2.5\n', ['expected an integer']),
    ('/**/motor_comand:\n  ros__parameters: {}\n', ["unknown node section '/**/motor_comand'"]),
    ('/**/motor_command:\n  parameters: {}\n', ['unknown key /**/motor_command.parameters']),
    ('/**/motor_command: 3\n', ['/**/motor_command is int']),
    ('- a\n- b\n', ['the document is list']),
    ('/**/imu_driver:\n  ros__parameters:\n    sample_rate_hz: 200.0\n',
     ['unknown parameter /**/imu_driver.ros__parameters.sample_rate_hz']),   # the rate is the device's
])
def test_a_bad_params_file_is_one_line_naming_file_and_key(tmp_path, text, words):
    path = tmp_path / 'cell.yaml'
    path.write_text(text)
    with pytest.raises(ParameterFileError) as info:
        _build(params_file=path)
    message = str(info.value)
    assert str(path) in message and '\n' not in message
    for word in words:
        assert word in message


@pytest.mark.parametrize('document, words', [
    ({'motor': '/dev/a', 'encoder': '/dev/b', 'imu': '/dev/c', 'encoder_sample_period_s': 0.002},
     ['missing key imu_sample_rate_hz', 'verifies']),
    ({'motor': '/dev/a', 'encoder': '/dev/a', 'imu': '/dev/c', 'imu_sample_rate_hz': 200.0,
      'encoder_sample_period_s': 0.002}, ['two devices on one port']),
    ({'motor': '/dev/a', 'encoder': '/dev/b', 'imu': '/dev/c', 'imu_sample_rate_hz': 900.0,
      'encoder_sample_period_s': 0.002}, ['above the IMU']),
    ({'motor': '/dev/a', 'encoder': '/dev/b', 'imu': '/dev/c', 'imu_sample_rate_hz': float('nan'),
      'encoder_sample_period_s': 0.002}, ['imu_sample_rate_hz is nan']),
    ({'motor': '/dev/a', 'encoder': '/dev/b', 'imu': '/dev/c', 'imu_sample_rate_hz': 200.0,
      'encoder_sample_period_s': 0.002, 'control': '/dev/d'}, ['unknown key control']),   # hardware has none
    (['/dev/a'], ['expected a mapping']),
])
def test_a_bad_hardware_ports_file_is_refused(document, words):
    with pytest.raises(ParameterFileError) as info:
        parse_devices(document, source='ports.yaml', simulated=False)
    for word in words:
        assert word in str(info.value)


def test_bad_documents_and_files(tmp_path):
    with pytest.raises(ParameterFileError, match='not found'):
        load_cell_config(tmp_path / 'none.yaml')
    for text in ('format: other/1\n', '[1, 2]\n', 'format: calib_rig.cell_config/1\nfiles: 3\n'):
        with pytest.raises(ParameterFileError):
            parse_cell_config(text, source='x')
    with pytest.raises(CalibRigError, match='truth'):
        bad = tmp_path / 'truth.yaml'
        bad.write_text('parameters: {scale_x: .nan}\n')
        _build(truth_file=bad)


def test_the_site_gives_local_gravity_measured_or_from_latitude_and_height(tmp_path):
    from calib_rig.core.site import normal_gravity_mps2
    # WGS 84 normal gravity: 9.7803 m/s² on the equator, 9.8322 at the pole, 9.80620 at 45° (sea level).
    assert normal_gravity_mps2(latitude_deg=0.0, height_m=0.0) == pytest.approx(9.7803253, abs=1e-7)
    assert normal_gravity_mps2(latitude_deg=90.0, height_m=0.0) == pytest.approx(9.8321849, abs=1e-7)
    assert normal_gravity_mps2(latitude_deg=45.0, height_m=1000.0) == pytest.approx(9.806199 - 0.003086, abs=1e-5)
    located = tmp_path / 'located.yaml'
    located.write_text('latitude_deg: 0.0\nheight_m: 0.0\n')
    config = _build(site_file=located)
    assert config.site.gravity_mps2 == pytest.approx(9.7803253) and config.site.gravity_uncertainty_mps2 == 5e-4
    # Less g leaves a little more of the range for the centripetal term: a higher speed limit.
    assert config.omega_limit_rad_s > _build().omega_limit_rad_s
    again = parse_cell_config(config.with_devices(
        sampling=Sampling(imu_rate_hz=200.0, encoder_sample_period_s=0.002),
        ports=Ports(motor='/a', encoder='/b', imu='/c')).to_yaml(), source='x')
    assert again.site == config.site
    shipped = _build().site
    assert shipped.gravity_mps2 == 9.80665 and shipped.gravity_uncertainty_mps2 == 0.026 and shipped.how == 'measured'


@pytest.mark.parametrize('text, words', [
    ('description: nowhere\n', ['no local gravity', 'gravity_mps2', 'latitude_deg']),
    ('gravity_mps2: 9.81\n', ['missing key gravity_uncertainty_mps2']),
    ('latitude_deg: 48.0\n', ['missing key height_m']),
    ('gravity_mps2: 9.81\ngravity_uncertainty_mps2: -1\n', ['negative']),
    ('gravity_mps2: 1.62\ngravity_uncertainty_mps2: 0.01\n', ['not a value on the Earth']),
    ('latitude_deg: 91\nheight_m: 0\n', ['outside']),
    ('gravity: 9.81\n', ['unknown key gravity']),
])
def test_a_bad_site_is_one_line_naming_file_and_key(tmp_path, text, words):
    path = tmp_path / 'site.yaml'
    path.write_text(text)
    with pytest.raises(ParameterFileError) as info:
        _build(site_file=path)
    for word in [str(path), *words]:
        assert word in str(info.value)


def _two_sensors(radii=(0.45, 0.40)):
    from calib_rig.core.cell_config import SensorPlace
    return _build(run_id='r2').with_sensors(tuple(
        SensorPlace(sensor_id=f'sensor_{k + 1}', radius_m=r, azimuth_rad=3.0 * k) for k, r in enumerate(radii)))


def test_several_sensors_the_tables_document_lists_them_and_each_has_its_own():
    sampling = Sampling(imu_rate_hz=819.2, encoder_sample_period_s=0.002)
    table = _two_sensors().with_devices(sampling=sampling, ports=Ports(
        motor='/m', encoder='/e', imu='/i1', imus=('/i1', '/i2'), control='/c'))
    again = parse_cell_config(table.to_yaml(), source='cell_config.yaml')
    assert again.sensors == table.sensors and again.ports == table.ports
    assert again.sensor_ids == ('sensor_1', 'sensor_2')
    assert yaml.safe_load(table.to_yaml())['ports']['imu'] == ['/i1', '/i2']
    # The speed limit follows from the outermost block (a = ω² r): here the plan's own radius.
    assert table.radius_m == 0.45 and table.omega_limit_rad_s == _build().omega_limit_rad_s
    wider = _two_sensors(radii=(0.45, 0.5))
    assert wider.radius_m == 0.5 and wider.omega_limit_rad_s < table.omega_limit_rad_s
    truth = CONFIG / 'truth' / 'out_of_spec.yaml'
    from calib_rig.core.cell_config import RecordedFile
    second = table.for_sensor(1, truth=RecordedFile(str(truth), truth.read_text()))
    assert second.sensor is not None and second.sensor.sensor_id == 'sensor_2' and not second.sensors
    assert second.plan.radius_m == 0.40 and second.ports is not None and second.ports.imus == ('/i2',)
    assert second.nodes['imu_driver']['frame_id'] == 'sensor_2/imu_link'
    assert second.truth is not None and second.files['truth'].path == str(truth)
    # What a sensor's nodes read back is that document: its radius, its port, its frame.
    read = parse_cell_config(second.to_yaml(), source='sensors/sensor_2/cell_config.yaml')
    assert read.plan.radius_m == 0.40 and read.sensor == second.sensor and read.ports == second.ports
    assert read.nodes['imu_driver']['frame_id'] == 'sensor_2/imu_link'


def test_several_sensors_bad_input_is_refused_naming_it():
    from calib_rig.core.cell_config import SensorPlace
    sampling = Sampling(imu_rate_hz=819.2, encoder_sample_period_s=0.002)
    with pytest.raises(ParameterFileError, match='1 IMU port for 2 sensors: one port per sensor'):
        _two_sensors().with_devices(sampling=sampling, ports=Ports(motor='/m', encoder='/e', imu='/i1'))
    with pytest.raises(ParameterFileError, match="two sensors named 'a'"):
        _build().with_sensors((SensorPlace(sensor_id='a', radius_m=0.4), SensorPlace(sensor_id='a', radius_m=0.3)))
    with pytest.raises(PlanError, match='radius 0.9 m'):   # the outermost block lowers the limit below the plan
        _two_sensors(radii=(0.45, 0.9))
    ports = {'motor': '/dev/a', 'encoder': '/dev/b', 'imu_sample_rate_hz': 819.2, 'encoder_sample_period_s': 0.002}
    with pytest.raises(ParameterFileError, match=r'two devices on one port: imu\[0\] and imu\[1\] are both /dev/c'):
        parse_devices({**ports, 'imu': ['/dev/c', '/dev/c']}, source='ports.yaml', simulated=False)
    with pytest.raises(ParameterFileError, match=r'two devices on one port: encoder and imu\[1\] are both /dev/b'):
        parse_devices({**ports, 'imu': ['/dev/c', '/dev/b']}, source='ports.yaml', simulated=False)
    with pytest.raises(ParameterFileError, match=r'imu lists 5 ports; expected 1\.\.4'):
        parse_devices({**ports, 'imu': [f'/dev/i{k}' for k in range(5)]}, source='ports.yaml', simulated=False)
    with pytest.raises(ParameterFileError, match=r'imu\[1\] is 3; expected a port'):
        parse_devices({**ports, 'imu': ['/dev/c', 3]}, source='ports.yaml', simulated=False)
    _, listed = parse_devices({**ports, 'imu': ['/dev/c', '/dev/d']}, source='ports.yaml', simulated=False)
    assert listed.imus == ('/dev/c', '/dev/d') and listed.imu == '/dev/c'
    with pytest.raises(ParameterFileError, match=r'sensors\[0\]\.radius_m is -1'):
        parse_cell_config(_build().to_yaml() + 'sensors: [{id: a, radius_m: -1, azimuth_rad: 0}]\n', source='x')
