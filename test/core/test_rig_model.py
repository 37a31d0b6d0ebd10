"""core.rig_model: the rig terms' Jacobians against the exact physics, the rig file, the extended solve."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from calib_rig.core.error_model import measurement_matrices
from calib_rig.core.errors import ParameterFileError
from calib_rig.core.estimator import PriorSigma
from calib_rig.core.kinematics import mounting_transform, rotation_1, rotation_2, rotation_3
from calib_rig.core.parameters import N_PARAMETERS, nominal_state
from calib_rig.core.plan import load_plan
from calib_rig.core.rig_model import (
    COLUMN_NAMES,
    LEVER_ARM_TERMS,
    RIG_INDEX,
    RIG_TERMS,
    TILT_TERMS,
    TURNED_180,
    ExtendedSums,
    estimate_extended,
    load_rig_description,
    parse_rig_description,
    reference_rate_mps3,
    rig_jacobians,
)

REPO = Path(__file__).resolve().parents[2]
RADIUS_M = 0.45
G_MPS2 = 9.80665


def _exact_input(*, omega, alpha, transform, radius_m, lever_m=None, block_rad=(0.0, 0.0, 0.0),
                 gravity_mps2=G_MPS2, encoder_rate=0.0):
    """Each axis's specific force by the simulator's definition (docs/rig_imperfections.md), with np.cross."""
    lever_m = np.zeros((3, 3)) if lever_m is None else lever_m
    omega, alpha = omega * (1 + encoder_rate), alpha * (1 + encoder_rate)   # encoder reads ω/(1+ε)
    t_true = rotation_3(block_rad[2]) @ rotation_2(block_rad[1]) @ rotation_1(block_rad[0]) @ transform
    w, al = np.array([0.0, 0.0, omega]), np.array([0.0, 0.0, alpha])
    out = np.empty(3)
    for i in range(3):
        p = np.array([0.0, -radius_m, 0.0]) + t_true.T @ lever_m[i]
        f = np.cross(al, p) + np.cross(w, np.cross(w, p)) + np.array([0.0, 0.0, gravity_mps2])
        out[i] = (t_true @ f)[i]
    return out


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_each_jacobian_column_is_the_first_order_change_of_the_exact_input(seed):
    rng = np.random.default_rng(seed)
    transform = mounting_transform(phi_rad=rng.uniform(-3, 3), psi_rad=rng.uniform(-3, 3), theta_rad=rng.uniform(-3, 3))
    omega, alpha = rng.uniform(-14, 14), rng.uniform(-1, 1)
    a_ref = _exact_input(omega=omega, alpha=alpha, transform=transform, radius_m=RADIUS_M)
    j = rig_jacobians(reference_mps2=a_ref[None], transforms=transform[None], radius_m=RADIUS_M,
                      reference_rate_mps3=np.zeros((1, 3)), elapsed_s=np.zeros(1))[0]
    h = 1e-6
    cases = {'radius_error_m': dict(radius_m=RADIUS_M + h), 'gravity_mps2': dict(gravity_mps2=G_MPS2 + h),
             'encoder_rate': dict(encoder_rate=h)}
    for i, axis in enumerate('xyz'):
        for c, comp in enumerate('xyz'):
            lever = np.zeros((3, 3))
            lever[i, c] = h
            cases[f'lever_arm_{axis}{comp}_m'] = dict(lever_m=lever)
        block = np.zeros(3)
        block[i] = h
        cases[f'block_angle_{axis}_rad'] = dict(block_rad=block)
    for name, change in cases.items():
        kwargs = dict(omega=omega, alpha=alpha, transform=transform, radius_m=RADIUS_M) | change
        numeric = (_exact_input(**kwargs) - a_ref) / h
        np.testing.assert_allclose(j[:, RIG_INDEX[name]], numeric, atol=1e-4 * max(1.0, np.abs(numeric).max()),
                                   err_msg=name)


def test_time_offset_and_clock_columns_follow_the_reference_rate():
    """On a ramp a_ref(t) = T (α r, (ω0 + α t)² r, g): ȧ by the difference is the analytic 2 ω α r on the radial."""
    transform = mounting_transform(phi_rad=0.3, psi_rad=-0.6, theta_rad=1.1)
    t = np.arange(0.0, 2.0, 0.005)
    omega, alpha = 3.0 + 1.0 * t, 1.0
    force = np.stack([np.full_like(t, alpha * RADIUS_M), omega ** 2 * RADIUS_M, np.full_like(t, G_MPS2)], axis=1)
    a = force @ transform.T
    rate = reference_rate_mps3(t, a, np.zeros(len(t), dtype=int))
    analytic = np.stack([np.zeros_like(t), 2 * omega * alpha * RADIUS_M, np.zeros_like(t)], axis=1) @ transform.T
    np.testing.assert_allclose(rate[1:-1], analytic[1:-1], atol=1e-9)
    j = rig_jacobians(reference_mps2=a, transforms=np.repeat(transform[None], len(t), 0), radius_m=RADIUS_M,
                      reference_rate_mps3=rate, elapsed_s=t - t[0])
    np.testing.assert_allclose(j[:, :, RIG_INDEX['time_offset_s']], rate)
    np.testing.assert_allclose(j[:, :, RIG_INDEX['clock_error_ppm']], -1e-6 * (t - t[0])[:, None] * rate)
    # A leg change or a gap restarts the difference: no ȧ across a remount.
    legs = (t > 1.0).astype(int)
    split = reference_rate_mps3(t, a, legs)
    k = int(np.argmax(legs))
    np.testing.assert_allclose(split[k], (a[k + 1] - a[k]) / (t[k + 1] - t[k]))


def test_turning_the_sensor_in_the_block_flips_the_block_angle_columns_about_x_and_y():
    transform = mounting_transform(phi_rad=0.7, psi_rad=0.2, theta_rad=-0.4)
    a = np.array([[1.0, -2.0, 9.0]])
    kw = dict(reference_mps2=a, transforms=transform[None], radius_m=RADIUS_M, reference_rate_mps3=np.zeros((1, 3)),
              elapsed_s=np.zeros(1))
    way_a, way_b = rig_jacobians(**kw)[0], rig_jacobians(**kw, turned=[True])[0]
    for k, axis in enumerate('xyz'):
        col = RIG_INDEX[f'block_angle_{axis}_rad']
        np.testing.assert_allclose(way_b[:, col], TURNED_180[k, k] * way_a[:, col])


def _write(tmp_path, text):
    path = tmp_path / 'rig.yaml'
    path.write_text(text)
    return path


GOOD = """tolerances:
  radius_error_m: 0.001
  lever_arm_m: 0.001
  time_offset_s: 0.005
  clock_error_ppm: 100.0
  block_angle_rad: 0.0005
  tilt_rad: 0.0015
  encoder_rate: 1.0e-4
"""


def test_the_shipped_rig_file_loads_and_gives_u_as_a_over_root_3():
    rig = load_rig_description()
    assert set(rig.half_width) == set(RIG_TERMS) - {'gravity_mps2'}
    assert rig.standard_uncertainty('radius_error_m') == pytest.approx(0.001 / math.sqrt(3))
    assert rig.half_width['lever_arm_zy_m'] == rig.half_width['lever_arm_xx_m']


@pytest.mark.parametrize('edit, message', [
    (('radius_error_m: 0.001', 'radius_eror_m: 0.001'), 'unknown key tolerances.radius_eror_m'),
    (('lever_arm_m: 0.001', 'lever_arm_m: -0.001'), 'tolerances.lever_arm_m is -0.001'),
    (('time_offset_s: 0.005', 'time_offset_s: .nan'), 'tolerances.time_offset_s is nan'),
    (('encoder_rate: 1.0e-4', 'encoder_rate: 0'), 'tolerances.encoder_rate is 0'),
    (('  clock_error_ppm: 100.0\n', ''), 'missing key tolerances.clock_error_ppm'),
    (('tolerances:', 'tolerance:'), 'unknown key tolerance'),
])
def test_a_bad_rig_file_is_refused_in_one_line_naming_file_and_key(tmp_path, edit, message):
    path = _write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(ParameterFileError) as caught:
        load_rig_description(path)
    text = str(caught.value)
    assert '\n' not in text and str(path) in text and message in text, text
    parse_rig_description(GOOD, source='ok.yaml')


def _synthetic_sums(plan, *, rho, sigma_mps2=0.11, seed=5, rate_hz=100.0):
    """Pairs of the plan's idealised trajectory with z = H x + J ρ + noise: the linear model exactly."""
    from calib_rig.core.crb import plan_reference_mps2
    from calib_rig.core.plan import sample_trajectory

    a, legs = plan_reference_mps2(plan, rate_hz=rate_hz)
    trajectory = sample_trajectory(plan, rate_hz=rate_hz)
    t = trajectory.time_s[trajectory.leg_index >= 0]
    stamps = np.rint(t * 1e9).astype(np.int64)
    transforms = np.array([leg.transform() for leg in plan.legs])[legs]
    turned = np.array([leg.sensor_turned_180 for leg in plan.legs])[legs]
    omega = np.abs(trajectory.omega_rad_s[trajectory.leg_index >= 0])
    # The table's angle as the sums integrate it (|ω| signed by ∫α): the tilt's columns depend on it.
    theta = ExtendedSums(plan=plan, noise_sigma_mps2=sigma_mps2)._table_angle_rad(stamps, a, omega, legs)
    j = rig_jacobians(reference_mps2=a, transforms=transforms, radius_m=plan.radius_m,
                      reference_rate_mps3=reference_rate_mps3(t, a, legs), elapsed_s=t - t[0], turned=turned,
                      table_angle_rad=theta)
    x = nominal_state() + np.r_[np.full(6, 1e-3), np.full(3, 2e-3), np.full(3, 0.1)]
    rng = np.random.default_rng(seed)
    z = measurement_matrices(a) @ x + j @ rho + rng.normal(0.0, sigma_mps2, a.shape)
    sums = ExtendedSums(plan=plan, noise_sigma_mps2=sigma_mps2)
    for start in range(0, len(a), 5000):       # in pieces, as calibrate feeds it
        sl = slice(start, start + 5000)
        sums.add(stamp_ns=stamps[sl], measured_mps2=z[sl], reference_mps2=a[sl], leg_index=legs[sl],
                 table_omega_rad_s=omega[sl])
    return sums, x, (a, z, j, legs)


def test_the_batch_solution_equals_the_sequential_kalman_filter_over_the_extended_state():
    plan = load_plan(REPO / 'config/plans/default.yaml')
    rho = np.zeros(len(RIG_TERMS))
    rho[RIG_INDEX['time_offset_s']], rho[RIG_INDEX['clock_error_ppm']] = 0.003, 40.0
    sums, x_true, (a, z, j, _) = _synthetic_sums(plan, rho=rho, rate_hz=200.0)
    rig = load_rig_description()
    prior = np.sqrt(np.diag(PriorSigma().covariance()))
    result = estimate_extended(sums, rig=rig, gravity_uncertainty_mps2=1e-4, sensor_prior_sigma=prior)
    # The ramps determine the timing, the turning table the tilt; the lever arms, separable but barely
    # informed on two mountings, are estimated too, from their tolerance as prior.
    assert set(result.estimated_rig_terms) == {'time_offset_s', 'clock_error_ppm', *TILT_TERMS, *LEVER_ARM_TERMS}
    assert [n for n in result.estimated_rig_terms if result.determined[n]] == ['time_offset_s', 'clock_error_ppm',
                                                                                *TILT_TERMS]
    # filterpy, one pair at a time (Q = 0, Joseph form), over the same state and prior.
    cols = [COLUMN_NAMES.index(n) for n in result.names]
    kf = KalmanFilter(dim_x=len(cols), dim_z=3)
    kf.x = np.r_[nominal_state(), np.zeros(len(cols) - N_PARAMETERS)].reshape(-1, 1)
    kf.P = result.prior_covariance.copy()
    kf.R = np.eye(3) * 0.11 ** 2
    full = np.concatenate([measurement_matrices(a), j], axis=2)[:, :, cols]
    for k in range(len(a)):
        kf.update(z[k].reshape(3, 1), H=full[k])
    sigma_kf = np.sqrt(np.diag(kf.P))
    np.testing.assert_allclose(sigma_kf, result.statistical_sigma, rtol=1e-6)
    # 26 401 sequential updates round at ~1e-5 σ; the two paths agree far inside the noise
    assert np.all(np.abs(kf.x[:, 0] - result.state) <= 1e-4 * result.statistical_sigma)
    # and both find the truth
    truth = np.r_[x_true, [rho[RIG_INDEX[n]] for n in result.estimated_rig_terms]]
    assert np.all(np.abs(result.state - truth) <= 4 * result.statistical_sigma)


def _two_way(plan):
    """The plan's legs, then each again with the sensor turned 180° about the block's normal: the sensor's
    own orientation is then C T (C = diag(−1, −1, 1) in sensor axes)."""
    from calib_rig.core.plan import Leg, mounting_from_transform, with_extra_leg

    for leg in plan.legs:
        plan = with_extra_leg(plan, leg=Leg(name=f'{leg.name}, sensor turned', profile=leg.profile,
                                            mounting=mounting_from_transform(TURNED_180 @ leg.transform()),
                                            sensor_turned_180=True))
    return plan


def test_only_the_two_way_placement_separates_the_block_angles_from_misalignment():
    from calib_rig.core.crb import predict_extended

    plan = load_plan(REPO / 'config/plans/default.yaml')
    rig = load_rig_description()
    one_way = predict_extended(plan, rate_hz=100.0, noise_sigma_mps2=0.11, rig=rig, gravity_uncertainty_mps2=2e-5)
    two_way = predict_extended(_two_way(plan), rate_hz=100.0, noise_sigma_mps2=0.11, rig=rig,
                               gravity_uncertainty_mps2=2e-5)
    blocks = ('block_angle_x_rad', 'block_angle_y_rad', 'block_angle_z_rad')
    assert [one_way.separable[b] for b in blocks] == [False, False, False]
    # Turned about z: x and y change sign in the sensor frame, z (about the normal itself) does not.
    assert [two_way.separable[b] for b in blocks] == [True, True, False]
    # Two mountings with gravity along one line cannot separate the radius; the turned legs add directions.
    assert not one_way.separable['radius_error_m'] and two_way.separable['radius_error_m']


def _exact_two_way_data(plan, *, block_rad, rate_hz=100.0, sigma_mps2=0.11, seed=9):
    """z from the exact physics: the block's rotation R_err on the block side, C R_err Cᵀ for a turned sensor."""
    from calib_rig.core.crb import plan_reference_mps2
    from calib_rig.core.plan import sample_trajectory

    a, legs = plan_reference_mps2(plan, rate_hz=rate_hz)
    trajectory = sample_trajectory(plan, rate_hz=rate_hz)
    t = trajectory.time_s[trajectory.leg_index >= 0]
    r_err = rotation_3(block_rad[2]) @ rotation_2(block_rad[1]) @ rotation_1(block_rad[0])
    true_input = np.empty_like(a)
    for k, leg in enumerate(plan.legs):
        rotation = TURNED_180 @ r_err @ TURNED_180.T if leg.sensor_turned_180 else r_err
        true_input[legs == k] = a[legs == k] @ rotation.T
    x = nominal_state() + np.r_[np.array([1.2, -2.0, 0.8, 1.5, -1.0, 2.5]) * 1e-3, 4e-3, -3e-3, 6e-3, 0.2, -0.1, 0.3]
    rng = np.random.default_rng(seed)
    z = measurement_matrices(true_input) @ x + rng.normal(0.0, sigma_mps2, a.shape)
    sums = ExtendedSums(plan=plan, noise_sigma_mps2=sigma_mps2)
    sums.add(stamp_ns=np.rint(t * 1e9).astype(np.int64), measured_mps2=z, reference_mps2=a, leg_index=legs,
             table_omega_rad_s=np.abs(trajectory.omega_rad_s[trajectory.leg_index >= 0]))
    return sums, x


def test_a_two_way_plan_estimates_the_block_angles_and_the_misalignment_apart():
    """A poor block (±5 mrad): turned two ways its x and y errors are estimated; z stays a type-B term."""
    plan = _two_way(load_plan(REPO / 'config/plans/default.yaml'))
    rig = load_rig_description()
    poor = type(rig)(half_width={**rig.half_width, 'block_angle_x_rad': 0.005, 'block_angle_y_rad': 0.005,
                                 'block_angle_z_rad': 0.005})
    block = np.array([0.003, -0.002, 0.001])
    sums, x_true = _exact_two_way_data(plan, block_rad=block)
    prior = np.sqrt(np.diag(PriorSigma().covariance()))
    result = estimate_extended(sums, rig=poor, gravity_uncertainty_mps2=2e-5, sensor_prior_sigma=prior)
    assert {'block_angle_x_rad', 'block_angle_y_rad'} <= set(result.estimated_rig_terms)
    assert 'block_angle_z_rad' in [t.name for t in result.type_b]
    for k, name in enumerate(('block_angle_x_rad', 'block_angle_y_rad')):
        i = result.names.index(name)
        assert abs(result.state[i] - block[k]) <= 3 * result.statistical_sigma[i], (name, result.state[i])
    error = result.sensor_state - x_true
    assert np.all(np.abs(error / result.combined_sigma[:N_PARAMETERS]) <= 3.0)
    # The same block on the one-way plan: its error lands in the misalignments, covered only by the budget.
    one_way = load_plan(REPO / 'config/plans/default.yaml')
    sums, x_true = _exact_two_way_data(one_way, block_rad=block)
    result = estimate_extended(sums, rig=poor, gravity_uncertainty_mps2=2e-5, sensor_prior_sigma=prior)
    assert not any(n.startswith('block_angle') for n in result.estimated_rig_terms)
    error = result.sensor_state - x_true
    assert np.max(np.abs(error[:6] / result.statistical_sigma[:6])) > 10.0
    assert np.all(np.abs(error / result.combined_sigma[:N_PARAMETERS]) <= 3.0)


def test_a_plan_leg_can_say_the_sensor_is_turned_in_the_block(tmp_path):
    from calib_rig.core.errors import PlanError
    from calib_rig.core.plan import dump_plan

    plan = _two_way(load_plan(REPO / 'config/plans/short.yaml'))
    path = tmp_path / 'two_way.yaml'
    dump_plan(plan, path)
    again = load_plan(path)
    assert [leg.sensor_turned_180 for leg in again.legs] == [False, False, True, True]
    path.write_text(path.read_text().replace('sensor_turned_180: true', 'sensor_turned_180: 1', 1))
    with pytest.raises(PlanError, match=r'legs\[2\]\.sensor_turned_180 is 1 .*expected bool'):
        load_plan(path)


def test_the_extended_estimate_needs_the_plan_and_the_site():
    from calib_rig.core.calibration import PairedSamples, calibrate
    from calib_rig.core.spec import load_spec

    spec = load_spec(REPO / 'config/sensors/adis16400.yaml')
    samples = PairedSamples.from_lists(stamp_ns=[0, 1], measured_mps2=[[0, 0, 9.8]] * 2,
                                       reference_mps2=[[0, 0, 9.8]] * 2, table_omega_rad_s=[0, 0], leg_index=[0, 0])
    with pytest.raises(ValueError, match='needs the plan .* and the site'):
        calibrate(samples, spec=spec, plan=load_plan(REPO / 'config/plans/short.yaml'), rig=load_rig_description())


def test_the_plan_tool_names_what_the_plan_cannot_separate_and_predicts_u_c(tmp_path, capsys):
    from calib_rig.core.plan import dump_plan
    from calib_rig.plan_tool import main

    default = REPO / 'config/plans/default.yaml'
    assert main([str(default)]) == 0
    out = capsys.readouterr().out
    line = next(row for row in out.splitlines() if row.startswith(f'{default}: legs: '))
    assert 'radius_error_m, block_angle_x_rad, block_angle_y_rad, block_angle_z_rad cannot be separated' in line
    assert 'estimated with the 12: time_offset_s, clock_error_ppm' in out
    assert 'U (k=2)' in out
    two_way = tmp_path / 'two_way.yaml'
    dump_plan(_two_way(load_plan(default)), two_way)
    assert main([str(two_way)]) == 0
    out = capsys.readouterr().out
    line = next(row for row in out.splitlines() if row.startswith(f'{two_way}: legs: '))
    assert line.split(': legs: ')[1].startswith('block_angle_z_rad cannot be separated')
    assert 'radius_error_m' in out.split('estimated with the 12: ')[1].splitlines()[0]
    bad = tmp_path / 'rig.yaml'
    bad.write_text(GOOD.replace('block_angle_rad: 0.0005', 'block_angle_rad: -0.0005'))
    assert main([str(default), '--rig-tolerances', str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f'plan_tool: {bad}: tolerances.block_angle_rad is -0.0005; a half-width must be > 0 '
                   '(nothing is known exactly)')


def test_the_cell_configuration_reads_the_rig_file_once_and_refuses_a_bad_one(tmp_path):
    from calib_rig.core.cell_config import build_cell_config, parse_cell_config

    kwargs = dict(plan_file=REPO / 'config/plans/default.yaml', sensor_spec_file=REPO / 'config/sensors/adis16400.yaml',
                  params_file=REPO / 'config/cell.yaml', simulated=False)
    config = build_cell_config(**kwargs)
    assert config.rig_tolerances == load_rig_description()
    again = parse_cell_config(config.to_yaml(), source='cell_config.yaml')
    assert again.rig_tolerances is not None and again.rig_tolerances.half_width == config.rig_tolerances.half_width
    bad = _write(tmp_path, GOOD + 'extra: 1\n')
    with pytest.raises(ParameterFileError, match=f'{bad}: unknown key extra'):
        build_cell_config(**kwargs, rig_tolerances_file=bad)


def test_the_tilt_columns_are_the_first_order_change_of_the_tilted_gravity():
    """Gravity in the table frame g (sin λ cos(θ − ψ), −sin λ sin(θ − ψ), cos λ) at t = λ (cos ψ, sin ψ)."""
    rng = np.random.default_rng(4)
    transform = mounting_transform(phi_rad=0.4, psi_rad=-0.7, theta_rad=1.3)
    theta = rng.uniform(-20.0, 20.0, 5)
    a = np.repeat((transform @ np.array([0.0, 0.0, G_MPS2]))[None], len(theta), 0)
    j = rig_jacobians(reference_mps2=a, transforms=np.repeat(transform[None], len(theta), 0), radius_m=RADIUS_M,
                      reference_rate_mps3=np.zeros_like(a), elapsed_s=np.zeros(len(theta)), table_angle_rad=theta)

    def tilted(tx, ty):
        lam, psi = math.hypot(tx, ty), math.atan2(ty, tx)
        g = G_MPS2 * np.stack([np.sin(lam) * np.cos(theta - psi), -np.sin(lam) * np.sin(theta - psi),
                               np.full_like(theta, np.cos(lam))], axis=1)
        return g @ transform.T

    h = 1e-7
    for name, (tx, ty) in (('tilt_x_rad', (h, 0.0)), ('tilt_y_rad', (0.0, h))):
        numeric = (tilted(tx, ty) - a) / h
        np.testing.assert_allclose(j[:, :, RIG_INDEX[name]], numeric, atol=1e-5, err_msg=name)


def test_the_sums_follow_the_table_angle_through_both_directions_and_a_remount():
    """θ from |ω| signed by ∫α, piece by piece: the idealised trajectory's own angle, to the trapezoid's error."""
    from calib_rig.core.crb import plan_reference_mps2
    from calib_rig.core.plan import sample_trajectory

    plan = load_plan(REPO / 'config/plans/default.yaml')
    a, legs = plan_reference_mps2(plan, rate_hz=200.0)
    trajectory = sample_trajectory(plan, rate_hz=200.0)
    in_leg = trajectory.leg_index >= 0
    stamps = np.rint(trajectory.time_s[in_leg] * 1e9).astype(np.int64)
    omega = np.abs(trajectory.omega_rad_s[in_leg])
    sums = ExtendedSums(plan=plan, noise_sigma_mps2=0.11)
    theta = np.concatenate([sums._table_angle_rad(stamps[k:k + 3000], a[k:k + 3000], omega[k:k + 3000],
                                                  legs[k:k + 3000]) for k in range(0, len(a), 3000)])
    true = trajectory.angle_rad[in_leg] - trajectory.angle_rad[in_leg][0]
    assert np.max(np.abs(theta - true)) < 0.01, np.max(np.abs(theta - true))


def test_the_verdict_names_what_holds_each_parameter_back():
    """verdict.reasons: each parameter that did not pass, and for an inconclusive one its largest contribution."""
    from calib_rig.core.parameters import PARAMETER_NAMES
    from calib_rig.core.results import parameter_reasons
    from calib_rig.core.spec import Verdict, judge, load_spec

    plan = load_plan(REPO / 'config/plans/default.yaml')
    sums, _, _ = _synthetic_sums(plan, rho=np.zeros(len(RIG_TERMS)), rate_hz=50.0)
    prior = np.sqrt(np.diag(PriorSigma().covariance()))
    # The shipped unsurveyed site: g's u of 0.026 m/s² is the largest term of scale_z.
    result = estimate_extended(sums, rig=load_rig_description(), gravity_uncertainty_mps2=0.026,
                               sensor_prior_sigma=prior)
    u_c = result.combined_sigma[:N_PARAMETERS]
    state = result.sensor_state
    k_scale_z, k_xy = PARAMETER_NAMES.index('scale_z'), PARAMETER_NAMES.index('misalign_xy')
    state[k_scale_z] = 1.0 + 0.01 - 0.5 * u_c[k_scale_z]      # the limit inside d ± 2 u_c: inconclusive
    state[k_xy] = 0.0034 + 3.0 * u_c[k_xy]                    # entirely beyond the limit: fail
    verdict = judge(state=state, sigma=u_c, observable=[True] * N_PARAMETERS,
                    spec=load_spec(REPO / 'config/sensors/adis16400.yaml'))
    reasons = parameter_reasons(verdict, extended=result)
    not_passed = [p.name for p in verdict.parameters if p.verdict is not Verdict.PASS]
    assert [r.split(':')[0] for r in reasons] == not_passed and {'scale_z', 'misalign_xy'} <= set(not_passed)
    by_name = dict(zip(not_passed, reasons))
    assert 'straddles the limit ±0.01' in by_name['scale_z'], by_name['scale_z']
    assert 'largest contribution gravity_mps2' in by_name['scale_z'] and '--site' in by_name['scale_z']
    assert 'lies entirely outside the limit ±0.0034' in by_name['misalign_xy'], by_name['misalign_xy']
    # A passing sensor has nothing to say; the 12-state verdict says σ, not u_c.
    clean = judge(state=np.r_[np.zeros(6), np.ones(3), np.zeros(3)], sigma=u_c, observable=[True] * N_PARAMETERS,
                  spec=load_spec(REPO / 'config/sensors/adis16400.yaml'))
    assert parameter_reasons(clean, extended=result) == ()
    assert '(2 sigma)' in parameter_reasons(verdict)[0]


def test_the_reference_is_reread_at_shifted_times_along_its_own_stretch_and_across_piece_cuts():
    from calib_rig.core.rig_model import retimed_reference, true_minus_stamp_s

    period_ns = 1_220_703                                              # 819.2 Hz
    stamps = np.r_[np.arange(0, 400) * period_ns, 400 * period_ns + 10 ** 8 + np.arange(0, 300) * period_ns]
    legs = np.r_[np.zeros(400, dtype=int), np.ones(300, dtype=int)]    # a second leg after a gap
    t = (stamps - stamps[0]) * 1e-9
    series = np.column_stack([3.0 * t + 1.0, -2.0 * t, np.full(len(t), 9.8), 0.5 * t])
    timing = {'time_offset_s': 0.004, 'clock_error_ppm': 100.0}
    shift = true_minus_stamp_s(stamps, first_stamp_ns=int(stamps[0]), timing=timing)
    assert shift[0] == pytest.approx(0.004) and shift[-1] == pytest.approx(0.004 - 1e-4 * t[-1])
    whole = retimed_reference(stamps, series, legs, rows=slice(0, len(t)), shift_s=shift)
    # Inside a stretch a linear series is read exactly at t + shift; past a stretch's end it is held.
    inside = (t + shift <= t[399]) & (legs == 0)
    assert np.allclose(whole[inside, 0], 3.0 * (t + shift)[inside] + 1.0, rtol=0, atol=1e-12)
    assert np.allclose(whole[396:400, 0], series[399, 0]) and np.allclose(whole[:, 2], 9.8)
    # Piece by piece with the neighbours as context, the same numbers as the whole series.
    for lo, hi in ((0, 250), (250, 500), (500, 700)):
        ctx_lo, ctx_hi = max(0, lo - 250), min(len(t), hi + 250)
        piece = retimed_reference(stamps[ctx_lo:ctx_hi], series[ctx_lo:ctx_hi], legs[ctx_lo:ctx_hi],
                                  rows=slice(lo - ctx_lo, hi - ctx_lo), shift_s=shift[lo:hi])
        assert np.array_equal(piece, whole[lo:hi])
    assert np.array_equal(retimed_reference(stamps, series, legs, rows=slice(0, len(t)), shift_s=np.zeros(len(t))),
                          series)
