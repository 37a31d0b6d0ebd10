"""The rig config file: its values are the built-in defaults, and typos are refused by name."""

import dataclasses
import math
from pathlib import Path

import pytest

from calib_rig.core.parameters import load_truth
from calib_rig.sim.config import RigConfig, config_from_mapping, load_rig_config
from calib_rig.sim.errors import SimConfigError

REPO = Path(__file__).resolve().parents[2]
TRUTH_FILES = sorted((REPO / 'config' / 'truth').glob('*.yaml'))


def _leaves(obj, prefix=''):
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from _leaves(value, f'{prefix}{f.name}.')
        elif isinstance(value, tuple):   # a 3-vector: one leaf per component
            for i, component in enumerate(value):
                yield f'{prefix}{f.name}[{i}]', component
        else:
            yield f'{prefix}{f.name}', value


def test_the_shipped_yaml_holds_the_defaults():
    loaded = dict(_leaves(load_rig_config(REPO / 'config' / 'rig' / 'sim_rig.yaml')))
    defaults = dict(_leaves(RigConfig()))
    assert loaded.keys() == defaults.keys()
    for key, value in defaults.items():
        assert math.isclose(loaded[key], value, rel_tol=1e-4), key  # the YAML rounds 2.03373 to 2.0337


def test_unknown_keys_are_refused_naming_file_and_key(tmp_path):
    path = tmp_path / 'rig.yaml'
    path.write_text('geometry:\n  mount:\n    phi_deg: 45\n')
    with pytest.raises(SimConfigError, match=r'rig\.yaml: unknown key geometry\.mount\.phi_deg'):
        load_rig_config(path)
    with pytest.raises(SimConfigError, match=r'unknown key motors'):
        config_from_mapping({'motors': {}})


def test_bad_values_are_refused():
    with pytest.raises(SimConfigError, match=r'imu\.sample_rate_hz is .fast., not a number'):
        config_from_mapping({'imu': {'sample_rate_hz': 'fast'}})
    with pytest.raises(SimConfigError, match=r'outside 1\.0\.\.819\.2'):
        config_from_mapping({'imu': {'sample_rate_hz': 1000}})
    for bad in (float('nan'), float('inf')):   # a key without a range check of its own too
        with pytest.raises(SimConfigError, match=r'geometry\.tilt_azimuth_rad is .*; expected a finite number'):
            config_from_mapping({'geometry': {'tilt_azimuth_rad': bad}})
    with pytest.raises(SimConfigError, match='top level must be a mapping'):
        config_from_mapping([1, 2])
    with pytest.raises(SimConfigError, match='not found'):
        load_rig_config(REPO / 'nope.yaml')
    partial = config_from_mapping({'geometry': {'radius_m': 0.3}})
    assert partial.geometry.radius_m == 0.3 and partial.motor == RigConfig().motor


@pytest.mark.parametrize('path', TRUTH_FILES, ids=lambda p: p.name)
def test_truth_files_load(path):
    truth = load_truth(path)
    assert truth.bandwidth_hz > 0


def test_truth_files_span_inside_and_outside_the_adis16400_spec():
    # Spec: |bias| ≤ 0.05 g, |scale − 1| ≤ 0.01, |misalignment| ≤ 0.0034 rad.
    def inside(name):
        s = load_truth(REPO / 'config' / 'truth' / name).state
        return bool((abs(s[:6]) <= 0.0034).all() and (abs(s[6:9] - 1) <= 0.01).all()
                    and (abs(s[9:]) <= 0.05 * 9.80665).all())

    assert inside('default.yaml') and inside('spec_edge.yaml') and inside('noiseless.yaml')
    assert not inside('out_of_spec.yaml')
    assert load_truth(REPO / 'config' / 'truth' / 'noiseless.yaml').noise_density_mps2_per_sqrt_hz == 0.0
