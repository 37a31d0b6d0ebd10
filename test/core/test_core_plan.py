import math

import numpy as np
import pytest
import yaml

from calib_rig.core.errors import PlanError
from calib_rig.core.kinematics import mounting_transform
from calib_rig.core.plan import (
    EQUAL_SHARE_PSI_DEG,
    Hold,
    Mounting,
    Ramp,
    check_plan_limits,
    dump_plan,
    leg_start_times_s,
    load_plan,
    mounting_from_transform,
    parse_plan,
    plan_duration_s,
    reference_input_mps2,
    sample_trajectory,
    scale_holds,
    setpoint_at,
)
from core_synthetic import MAX_ALPHA_RAD_S2, PLANS, SPEED_LIMIT_RAD_S

GOOD = {
    'name': 'p', 'description': 'd', 'radius_m': 0.45,
    'legs': [
        {'name': 'a', 'mounting': {'phi_deg': 45.0, 'psi_deg': -35.26, 'theta_deg': 0.0},
         'profile': [{'hold_s': 2.0, 'omega_rad_s': 0.0}, {'ramp_to_rad_s': 4.0, 'alpha_rad_s2': 1.0},
                     {'hold_s': 1.0, 'omega_rad_s': 4.0}, {'ramp_to_rad_s': -2.0, 'alpha_rad_s2': 0.5},
                     {'ramp_to_rad_s': 0.0, 'alpha_rad_s2': 1.0}, {'hold_s': 1.0, 'omega_rad_s': 0.0}]},
        {'name': 'b', 'mounting': {'phi_deg': 135.0, 'psi_deg': 0.0, 'theta_deg': 144.7},
         'profile': [{'hold_s': 1.0, 'omega_rad_s': 0.0}]},
    ],
}


def write(tmp_path, document, name='plan.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def load(path):
    """Parse, then check against the limits: what the cell runner does (core.cell_config)."""
    plan = load_plan(path)
    check_plan_limits(plan, max_safe_omega_rad_s=SPEED_LIMIT_RAD_S, max_alpha_rad_s2=MAX_ALPHA_RAD_S2)
    return plan


def test_parsing_needs_no_limit_and_reads_text_as_the_file(tmp_path):
    path = write(tmp_path, GOOD)
    from_text = parse_plan(path.read_text(), source='recorded copy')
    assert from_text.legs == load_plan(path).legs and from_text.source == 'recorded copy'
    fast = parse_plan(yaml.safe_dump(mutated(lambda d: d['legs'][0]['profile'][1].update(ramp_to_rad_s=4.0))),
                      source='x')   # parsing alone never judges a speed
    with pytest.raises(PlanError, match='exceeds the safe speed limit 3'):
        check_plan_limits(fast, max_safe_omega_rad_s=3.0, max_alpha_rad_s2=1.0)


def mutated(change):
    document = yaml.safe_load(yaml.safe_dump(GOOD))
    change(document)
    return document


def test_good_plan_loads_with_timing(tmp_path):
    plan = load(write(tmp_path, GOOD))
    assert plan.remount_s == 5.0   # default
    # leg a: 2 + 4 (0→4 at 1) + 1 + 12 (4→−2 at 0.5) + 2 (−2→0 at 1) + 1 = 22 s; leg b: 1 s
    assert plan.legs[0].duration_s == pytest.approx(22.0)
    assert plan_duration_s(plan) == pytest.approx(22.0 + 5.0 + 1.0)
    assert leg_start_times_s(plan) == pytest.approx((0.0, 27.0))
    assert plan.legs[0].static_hold_s == 3.0
    s = setpoint_at(plan, time_s=4.0)          # halfway up the first ramp
    assert (s.omega_rad_s, s.alpha_rad_s2, s.leg_index, s.segment_index) == (pytest.approx(2.0), 1.0, 0, 1)
    s = setpoint_at(plan, time_s=7.0 + 8.0)    # 8 s into the 4 → −2 ramp at 0.5 rad/s²
    assert s.omega_rad_s == pytest.approx(0.0) and s.alpha_rad_s2 == -0.5
    assert setpoint_at(plan, time_s=24.0).leg_index == -1      # remounting
    assert setpoint_at(plan, time_s=27.5).leg_index == 1


def test_trajectory_sampling(tmp_path):
    plan = load(write(tmp_path, GOOD))
    trajectory = sample_trajectory(plan, rate_hz=100.0)
    assert len(trajectory.time_s) == 2801 and trajectory.time_s[-1] == pytest.approx(28.0)
    i = np.searchsorted(trajectory.time_s, 4.0)
    assert trajectory.omega_rad_s[i] == pytest.approx(2.0) and trajectory.alpha_rad_s2[i] == 1.0
    assert trajectory.angle_rad[np.searchsorted(trajectory.time_s, 6.0)] == pytest.approx(8.0)   # ½ α t² at t = 4
    assert set(np.unique(trajectory.leg_index)) == {-1, 0, 1}
    assert np.all(trajectory.omega_rad_s[trajectory.leg_index == -1] == 0.0)
    assert np.max(np.abs(trajectory.omega_rad_s)) == pytest.approx(4.0)
    a = reference_input_mps2(plan, trajectory)
    assert np.all(np.isnan(a[trajectory.leg_index == -1]))
    at_rest = trajectory.static_mask
    assert np.allclose(np.linalg.norm(a[at_rest], axis=1), 9.80665)


def test_mounting_transform_is_kinematics_and_decomposes():
    m = Mounting(phi_deg=45.0, psi_deg=EQUAL_SHARE_PSI_DEG, theta_deg=0.0)
    assert np.array_equal(m.transform(), mounting_transform(phi_rad=math.pi / 4,
                                                            psi_rad=math.radians(EQUAL_SHARE_PSI_DEG), theta_rad=0.0))
    # The equal-share ψ puts the radial (table axis 2) direction on the sensor's (1,1,1)/√3 diagonal.
    assert np.allclose(m.transform()[:, 1], np.ones(3) / math.sqrt(3.0))
    rng = np.random.default_rng(3)
    for _ in range(50):
        m = Mounting(phi_deg=rng.uniform(-180, 180), psi_deg=rng.uniform(-89, 89), theta_deg=rng.uniform(-180, 180))
        assert np.allclose(mounting_from_transform(m.transform()).transform(), m.transform())


@pytest.mark.parametrize('change, words', [
    (lambda d: d.update(colour='red'), ['unknown key colour']),
    (lambda d: d['legs'][1]['mounting'].update(tilt_deg=1.0), ['unknown key legs[1].mounting.tilt_deg']),
    (lambda d: d['legs'][0]['profile'][2].update(extra=1), ['unknown key legs[0].profile[2].extra']),
    (lambda d: d.pop('radius_m'), ['missing key radius_m']),
    (lambda d: d['legs'][0]['mounting'].pop('psi_deg'), ['missing key legs[0].mounting.psi_deg']),
    (lambda d: d['legs'][0]['profile'][2].update(hold_s='long'), ['legs[0].profile[2].hold_s', "'long'", 'number']),
    (lambda d: d['legs'][0]['profile'][1].update(ramp_to_rad_s=True), ['legs[0].profile[1].ramp_to_rad_s', 'number']),
    (lambda d: d['legs'][0].update(profile={'hold_s': 1}), ['legs[0].profile', 'expected list']),
    (lambda d: d.update(name=3), ['name is 3', 'expected str']),
])
def test_malformed_plans_name_file_and_key(tmp_path, change, words):
    path = write(tmp_path, mutated(change))
    with pytest.raises(PlanError) as info:
        load(path)
    message = str(info.value)
    assert str(path) in message
    for word in words:
        assert word in message


def test_over_limit_speed_names_key_value_and_limit(tmp_path):
    def too_fast(d):
        d['legs'][0]['profile'][1]['ramp_to_rad_s'] = 25.0
        d['legs'][0]['profile'][2]['omega_rad_s'] = 25.0
    path = write(tmp_path, mutated(too_fast))
    with pytest.raises(PlanError) as info:
        load(path)
    message = str(info.value)
    assert str(path) in message and 'legs[0].profile[1].ramp_to_rad_s' in message
    assert '25' in message and f'{SPEED_LIMIT_RAD_S:.4g}' in message


def test_clockwise_over_limit_hold_is_refused_too(tmp_path):
    path = write(tmp_path, mutated(lambda d: d['legs'][0]['profile'].__setitem__(
        3, {'ramp_to_rad_s': -30.0, 'alpha_rad_s2': 1.0})))
    with pytest.raises(PlanError, match=r'legs\[0\]\.profile\[3\]\.ramp_to_rad_s = -30'):
        load(path)


@pytest.mark.parametrize('change, pattern', [
    (lambda d: d['legs'][0]['profile'][1].update(alpha_rad_s2=1.4), r'profile\[1\]\.alpha_rad_s2 = 1\.4'),
    (lambda d: d['legs'][0]['profile'][1].update(alpha_rad_s2=0.0), r'profile\[1\]\.alpha_rad_s2'),
    (lambda d: d['legs'][0]['profile'][2].update(omega_rad_s=3.0), r'profile\[2\]\.omega_rad_s = 3 .*needs a ramp'),
    (lambda d: d['legs'][0].update(profile=d['legs'][0]['profile'][:4]), r'legs\[0\]\.profile ends at -2'),
    (lambda d: d['legs'][1].update(profile=[{'ramp_to_rad_s': 1.0, 'alpha_rad_s2': 1.0},
                                            {'ramp_to_rad_s': 0.0, 'alpha_rad_s2': 1.0}]),
     r'legs\[1\]\.profile has no static hold'),
    (lambda d: d['legs'][0]['profile'][0].update(hold_s=-1.0), r'profile\[0\]\.hold_s = -1'),
    (lambda d: d.update(legs=[]), r'legs is empty'),
])
def test_unsafe_or_impossible_profiles(tmp_path, change, pattern):
    with pytest.raises(PlanError, match=pattern):
        load(write(tmp_path, mutated(change)))


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(PlanError, match='not found'):
        load(tmp_path / 'nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('legs: [\n')
    with pytest.raises(PlanError, match='not valid YAML'):
        load(bad)


def test_dump_and_reload_and_scale(tmp_path):
    plan = load(write(tmp_path, GOOD))
    dump_plan(plan, tmp_path / 'again.yaml')
    again = load(tmp_path / 'again.yaml')
    assert again.legs == plan.legs and again.radius_m == plan.radius_m
    doubled = scale_holds(plan, factor=2.0)
    assert doubled.duration_s == pytest.approx(plan.duration_s + 5.0)   # holds total 5 s (2+1+1 and 1)
    assert isinstance(doubled.legs[0].profile[1], Ramp) and isinstance(doubled.legs[0].profile[0], Hold)


def test_repository_plans():
    default, short, thesis = (load(PLANS / f'{name}.yaml') for name in ('default', 'short', 'thesis_single_mounting'))
    assert len(default.legs) >= 2 and default.duration_s < 150.0 and default.remount_s == pytest.approx(5.0)
    assert len(short.legs) == 2 and 30.0 <= short.duration_s <= 40.0
    assert len(thesis.legs) == 1 and thesis.max_abs_omega_rad_s <= SPEED_LIMIT_RAD_S
    for plan in (default, short, thesis):
        assert plan.max_alpha_rad_s2 <= 1.0
        assert all(leg.static_hold_s > 0 for leg in plan.legs)
    # default: both table directions, and gravity reversed in the sensor frame between the legs
    speeds = [s.omega_rad_s for leg in default.legs for s in leg.profile if isinstance(s, Hold)]
    assert max(speeds) > 0 > min(speeds)
    gravity = [leg.transform()[:, 2] for leg in default.legs]
    assert np.allclose(gravity[1], -gravity[0])
