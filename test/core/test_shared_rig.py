"""core.shared_rig: N blocks on one table, the tilt shared, g and the encoder common type-B terms."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calib_rig.core.crb import plan_extended_sums, plan_reference_mps2, predict_extended, shortest_plan
from calib_rig.core.estimator import PriorSigma
from calib_rig.core.kinematics import mounting_transform, sensor_frame_input_mps2, specific_force_table_frame_mps2
from calib_rig.core.parameters import N_PARAMETERS, PARAMETER_NAMES
from calib_rig.core.plan import load_plan, reference_input_mps2, sample_trajectory
from calib_rig.core.rig_model import (
    COLUMN_NAMES,
    RIG_INDEX,
    TILT_TERMS,
    ExtendedSums,
    estimate_extended,
    load_rig_description,
    rig_jacobians,
)
from calib_rig.core.shared_rig import (
    BlockPlacement,
    estimate_shared,
    evenly_spaced,
    predict_shared,
    shortest_shared_plan,
    tilt_rotation,
    worst_ratio,
)
from calib_rig.core.spec import load_spec

REPO = Path(__file__).resolve().parents[2]
RATE_HZ = 100.0            # the tests' rate: the algebra does not depend on it, the run time does
RADIUS_M = 0.45
SITE_U_MPS2 = 5e-4         # a surveyed site (config/site_sim.yaml)
G_MPS2 = 9.80665
SPEC = load_spec(REPO / 'config/sensors/adis16400.yaml')
NOISE = SPEC.noise_sigma_mps2
RIG = load_rig_description()
PRIOR = np.sqrt(np.diag(PriorSigma().covariance()))


def _plan(name: str):
    return load_plan(REPO / f'config/plans/{name}.yaml')


@pytest.fixture(scope='module')
def rig_fast():
    return _plan('rig_fast')


@pytest.fixture(scope='module')
def rig_fast_sums(rig_fast):
    return plan_extended_sums(rig_fast, rate_hz=RATE_HZ, noise_sigma_mps2=NOISE)


def _shared(sums, azimuths):
    return estimate_shared([sums] * len(azimuths), azimuths_rad=azimuths, rig=RIG,
                           gravity_uncertainty_mps2=SITE_U_MPS2, sensor_prior_sigma=PRIOR)


def _rotation(angle_rad):
    """The active rotation of a 2-vector by ``angle_rad``, written out."""
    return np.array([[math.cos(angle_rad), -math.sin(angle_rad)], [math.sin(angle_rad), math.cos(angle_rad)]])


@pytest.mark.parametrize('plan_name', ['rig_fast', 'short'])
def test_one_block_at_azimuth_zero_is_predict_extended(plan_name):
    plan = _plan(plan_name)
    alone = predict_extended(plan, rate_hz=RATE_HZ, noise_sigma_mps2=NOISE, rig=RIG,
                             gravity_uncertainty_mps2=SITE_U_MPS2)
    shared = predict_shared(plan, blocks=[BlockPlacement(radius_m=plan.radius_m)], rate_hz=RATE_HZ,
                            noise_sigma_mps2=NOISE, rig=RIG, gravity_uncertainty_mps2=SITE_U_MPS2)
    assert shared.tilt_estimated == ('tilt_x_rad' in alone.names)
    np.testing.assert_allclose(shared.sensor_sigma(0), alone.statistical_sigma[:N_PARAMETERS], rtol=1e-10)
    np.testing.assert_allclose(shared.sensor_combined(0), alone.combined_sigma[:N_PARAMETERS], rtol=1e-10)
    # The whole state, the tilt moved to the front: the same covariance, the same sensitivities.
    order = [shared.names.index(n if n in TILT_TERMS else f's0.{n}') for n in alone.names]
    np.testing.assert_allclose(shared.covariance[np.ix_(order, order)], alone.covariance, rtol=1e-9,
                               atol=1e-12 * np.max(np.abs(alone.covariance)))
    assert sorted(t.name for t in shared.type_b) == sorted(t.name for t in alone.type_b)
    np.testing.assert_allclose(shared.combined_sigma[order], alone.combined_sigma, rtol=1e-10)


def _sensed_mps2(transform, *, omega, alpha, table_angle_rad, tilt_rad, tilt_azimuth_rad):
    """A perfect sensor's input by core.kinematics (the simulator's gravity under a tilted spin axis)."""
    f = specific_force_table_frame_mps2(omega, alpha, radius_m=RADIUS_M, table_angle_rad=table_angle_rad,
                                        tilt_rad=tilt_rad, tilt_azimuth_rad=tilt_azimuth_rad, gravity_mps2=G_MPS2)
    return sensor_frame_input_mps2(transform, f)


def _tilt_columns(a_ref, transform, table_angle_rad):
    j = rig_jacobians(reference_mps2=a_ref[None], transforms=transform[None], radius_m=RADIUS_M,
                      reference_rate_mps3=np.zeros((1, 3)), elapsed_s=np.zeros(1),
                      table_angle_rad=np.array([table_angle_rad]))[0]
    return j[:, [RIG_INDEX[t] for t in TILT_TERMS]]


@pytest.mark.parametrize('seed', [1, 2, 3, 4, 5])
def test_the_tilt_of_a_block_at_azimuth_is_the_common_tilt_turned(seed):
    """Block i's table angle is θ + az (the simulator's convention): the exact tilted gravity at θ + az is the
    rig_jacobians tilt columns at θ + az applied to the common t, which are the columns at θ applied to
    Q(az) t, Q(az) = R(−az), the common vector turned by −az (its components in axes turned by +az)."""
    rng = np.random.default_rng(seed)
    transform = mounting_transform(phi_rad=rng.uniform(-3, 3), psi_rad=rng.uniform(-3, 3), theta_rad=rng.uniform(-3, 3))
    omega, alpha = rng.uniform(-10, 10), rng.uniform(-1, 1)
    theta, az = rng.uniform(-10, 10), rng.uniform(-math.pi, math.pi)
    lam, psi = 1e-3, rng.uniform(-math.pi, math.pi)           # the common tilt: λ towards ψ (encoder angle)
    t_common = lam * np.array([math.cos(psi), math.sin(psi)])
    kwargs = dict(omega=omega, alpha=alpha, table_angle_rad=theta + az, tilt_azimuth_rad=psi)
    a_ref = _sensed_mps2(transform, tilt_rad=0.0, **kwargs)
    exact = _sensed_mps2(transform, tilt_rad=lam, **kwargs) - a_ref
    np.testing.assert_allclose(_tilt_columns(a_ref, transform, theta + az) @ t_common, exact, atol=G_MPS2 * lam ** 2)
    np.testing.assert_allclose(_tilt_columns(a_ref, transform, theta + az),
                               _tilt_columns(a_ref, transform, theta) @ tilt_rotation(az), atol=1e-12)
    np.testing.assert_allclose(tilt_rotation(az), _rotation(-az), atol=1e-15)


def test_one_block_turned_by_az_gives_its_tilt_turned_by_az(rig_fast_sums):
    """The same block at azimuth az: its 12 are unchanged, the common tilt's covariance is R(az) C R(az)ᵀ."""
    at_zero = _shared(rig_fast_sums, [0.0])
    for az in (0.4, 2.0, -2.5):
        turned = _shared(rig_fast_sums, [az])
        np.testing.assert_allclose(turned.sensor_combined(0), at_zero.sensor_combined(0), rtol=1e-10)
        rot = _rotation(az)
        for combined in (False, True):
            expected = rot @ at_zero.tilt_covariance(combined=combined) @ rot.T
            np.testing.assert_allclose(turned.tilt_covariance(combined=combined), expected, rtol=1e-9,
                                       atol=1e-9 * np.max(expected))
            np.testing.assert_allclose(turned.alone_tilt_covariance(0, combined=combined), expected, rtol=1e-9,
                                       atol=1e-9 * np.max(expected))


def test_the_tilt_sigma_falls_as_one_over_root_n_for_evenly_spaced_blocks(rig_fast_sums):
    """Identical blocks at 2πk/N: the tilt's information adds, N times one block's, so σ_N = σ_1/√N to the
    prior's share (σ ~ 40 µrad against u = 0.87 mrad: 0.2 % of the information) and the blocks' anisotropy."""
    sigma = []
    for n in (1, 2, 3, 4):
        shared = _shared(rig_fast_sums, [2 * math.pi * k / n for k in range(n)])
        cov = shared.tilt_covariance(combined=False)
        sigma.append(np.sqrt(np.diag(cov)))
        # alone: each block its own tilt, the same σ whatever its azimuth (to the blocks' small anisotropy)
        np.testing.assert_allclose(np.sqrt(np.diag(shared.alone_tilt_covariance(n - 1, combined=False))), sigma[0],
                                   rtol=0.01)
    ratio = np.array(sigma) / sigma[0]
    assert np.all(np.diff(ratio, axis=0) < 0)
    np.testing.assert_allclose(ratio * np.sqrt([1, 2, 3, 4])[:, None], 1.0, atol=0.01)
    assert np.all(ratio * np.sqrt([1, 2, 3, 4])[:, None] >= 1.0 - 1e-3)   # the prior only adds to N = 1's


def test_sharing_never_makes_a_sensor_worse(rig_fast):
    """u_A and u_c of every block's 12 with the tilt shared never above its own alone (blocks at random
    azimuths and two radii)."""
    rng = np.random.default_rng(7)
    for n in (2, 3):
        blocks = [BlockPlacement(radius_m=float(rng.choice([0.3, RADIUS_M])), azimuth_rad=float(a))
                  for a in rng.uniform(-math.pi, math.pi, n)]
        shared = predict_shared(rig_fast, blocks=blocks, rate_hz=RATE_HZ, noise_sigma_mps2=NOISE, rig=RIG,
                                gravity_uncertainty_mps2=SITE_U_MPS2)
        for k in range(n):
            alone = shared.alone[k]
            assert np.all(shared.sensor_sigma(k) <= alone.statistical_sigma[:N_PARAMETERS] * (1 + 1e-9))
            assert np.all(shared.sensor_combined(k) <= alone.combined_sigma[:N_PARAMETERS] * (1 + 1e-9))
            tilt_shared = np.trace(shared.tilt_covariance(combined=False))
            assert tilt_shared < np.trace(shared.alone_tilt_covariance(k, combined=False))


def _sums_with_tilt(plan, *, azimuth_rad, tilt_rad, tilt_azimuth_rad):
    """Noiseless readings of a perfect sensor on a block at ``azimuth_rad`` under a tilted spin axis."""
    trajectory = sample_trajectory(plan, rate_hz=RATE_HZ)
    in_leg = trajectory.leg_index >= 0
    reference, legs = plan_reference_mps2(plan, rate_hz=RATE_HZ)
    # the block's own angle is the encoder's + az: kinematics takes (angle − tilt azimuth)
    measured = reference_input_mps2(plan, trajectory, tilt_rad=tilt_rad,
                                    tilt_azimuth_rad=tilt_azimuth_rad - azimuth_rad)[in_leg]
    sums = ExtendedSums(plan=plan, noise_sigma_mps2=NOISE)
    sums.add(stamp_ns=np.rint(trajectory.time_s[in_leg] * 1e9).astype(np.int64), measured_mps2=measured,
             reference_mps2=reference, leg_index=legs, table_omega_rad_s=np.abs(trajectory.omega_rad_s[in_leg]))
    return sums


def test_a_common_tilt_is_found_from_blocks_at_different_azimuths(rig_fast):
    lam, psi = 1.2e-3, 0.7
    t_common = lam * np.array([math.cos(psi), math.sin(psi)])
    azimuths = [0.0, 2.0]
    sums = [_sums_with_tilt(rig_fast, azimuth_rad=az, tilt_rad=lam, tilt_azimuth_rad=psi) for az in azimuths]
    shared = estimate_shared(sums, azimuths_rad=azimuths, rig=RIG, gravity_uncertainty_mps2=SITE_U_MPS2,
                             sensor_prior_sigma=PRIOR)
    # Noiseless, linear to O(λ²): x̂ = P F x_true = x_true − P P0⁻¹ x_true (the prior's pull towards 0, here
    # σ²/u² ≈ 0.5 %), x_true the tilt, the sensor at nominal, every other rig term 0. What is left (0.004 σ)
    # is θ's trapezoid integral over the ramps' corners at 100 Hz (~1e-5 rad a corner): a wrong sign or
    # azimuth would be off by ~λ, 20 σ.
    tilt_rows = [shared.index(t) for t in TILT_TERMS]
    truth = shared.state * 0.0
    truth[tilt_rows] = t_common
    expected = truth - shared.covariance @ np.linalg.solve(shared.prior_covariance, truth)
    tilt = shared.state[tilt_rows]
    sigma = np.sqrt(np.diag(shared.tilt_covariance(combined=False)))
    assert np.all(np.abs(tilt - expected[tilt_rows]) < 0.01 * sigma), (tilt, expected[tilt_rows], sigma)
    assert np.all(np.abs(tilt - t_common) < 0.1 * sigma)
    for k, az in enumerate(azimuths):
        alone = shared.alone[k]            # each alone finds the common tilt in its own axes, Q(az) t
        rows = [alone.names.index(t) for t in TILT_TERMS]
        own_truth = alone.state * 0.0
        own_truth[rows] = tilt_rotation(az) @ t_common
        own_expected = own_truth - alone.covariance @ np.linalg.solve(alone.prior_covariance, own_truth)
        np.testing.assert_allclose(alone.state[rows], own_expected[rows], atol=0.01 * float(np.max(sigma)))
        assert np.all(np.abs(shared.state[shared.sensor_rows(k)] - alone.state[:N_PARAMETERS])
                      < 0.02 * shared.sensor_sigma(k))
    # one block: the shared state is estimate_extended's, to numerical precision
    one = estimate_shared(sums[1:], azimuths_rad=[0.0], rig=RIG, gravity_uncertainty_mps2=SITE_U_MPS2,
                          sensor_prior_sigma=PRIOR)
    own = estimate_extended(sums[1], rig=RIG, gravity_uncertainty_mps2=SITE_U_MPS2, sensor_prior_sigma=PRIOR)
    order = [one.names.index(n if n in TILT_TERMS else f's0.{n}') for n in own.names]
    np.testing.assert_allclose(one.state[order], own.state, rtol=1e-9, atol=1e-12)


def test_g_and_the_encoder_are_one_input_for_every_block(rig_fast_sums):
    """The common type-B terms correlate the blocks: g their scale_z (g-limited once the radius is free), the
    encoder's scale their radius estimates (it looks like 2 ε r there), not their 12."""
    shared = _shared(rig_fast_sums, [0.0, math.pi / 2])
    names = shared.type_b_names
    assert names.count('gravity_mps2') == 1 and names.count('encoder_rate') == 1
    assert 's0.block_angle_z_rad' in names and 's1.block_angle_z_rad' in names
    z = PARAMETER_NAMES.index('scale_z')
    # identical blocks: g's part of the correlation is its share of u_c², (c u_g / u_c)²
    g_share = (shared.sensitivity[shared.index('scale_z', 0), names.index('gravity_mps2')] * SITE_U_MPS2
               / shared.sensor_combined(0)[z]) ** 2
    assert shared.correlation(0, 1, only='gravity_mps2')[z] == pytest.approx(g_share, rel=1e-4)
    assert g_share > 0.05
    np.testing.assert_allclose(shared.correlation(0, 1)[z], g_share, atol=0.02)
    assert np.max(np.abs(shared.correlation(0, 1, only='encoder_rate'))) < 0.01
    radius = shared.correlation(0, 1, names=['radius_error_m'], only='encoder_rate')[0]
    assert radius > 0.0
    c = shared.sensitivity[shared.index('radius_error_m', 0), names.index('encoder_rate')]
    assert c == pytest.approx(2 * RADIUS_M, rel=0.1)         # ε moves the radius by ≈ 2 ε r
    # A block's own type-B terms (its block_angle_z) reach the other block only through the common tilt they
    # bias: the cross covariance is P's and the common terms' to 1 % of its largest element.
    rows0, rows1 = shared.sensor_rows(0), shared.sensor_rows(1)
    cross = shared.combined_covariance()[np.ix_(rows0, rows1)]
    common = sum(shared.combined_covariance(only=n)[np.ix_(rows0, rows1)] for n in ('gravity_mps2', 'encoder_rate'))
    own = cross - shared.covariance[np.ix_(rows0, rows1)] - common
    assert 0.0 < np.max(np.abs(own)) < 0.01 * np.max(np.abs(cross))


def test_the_shortest_shared_plan_of_one_block_is_crb_shortest_plan(rig_fast):
    target = SPEC.limits() / 10.0
    limit_rad_s = 9.0
    one = shortest_plan(rig_fast, rate_hz=RATE_HZ, noise_sigma_mps2=NOISE, target_sigma=target, knob='speed',
                        max_speed_rad_s=limit_rad_s, rig=RIG, gravity_uncertainty_mps2=SITE_U_MPS2,
                        rel_tol=0.01)
    shared_one = shortest_shared_plan(rig_fast, blocks=evenly_spaced(1, radius_m=RADIUS_M), rate_hz=RATE_HZ,
                                      noise_sigma_mps2=NOISE, target_sigma=target, rig=RIG,
                                      gravity_uncertainty_mps2=SITE_U_MPS2, max_speed_rad_s=limit_rad_s, rel_tol=0.01)
    assert one.reached and shared_one.reached
    assert shared_one.factor == one.factor
    assert shared_one.worst[0] <= 1.0 and shared_one.worst == worst_ratio(shared_one.shared, target)
    two = shortest_shared_plan(rig_fast, blocks=evenly_spaced(2, radius_m=RADIUS_M), rate_hz=RATE_HZ,
                               noise_sigma_mps2=NOISE, target_sigma=target, rig=RIG,
                               gravity_uncertainty_mps2=SITE_U_MPS2, max_speed_rad_s=limit_rad_s, rel_tol=0.01)
    assert two.reached and two.factor <= one.factor
    assert two.plan.max_abs_omega_rad_s <= limit_rad_s
    slow = shortest_shared_plan(rig_fast, blocks=evenly_spaced(2, radius_m=RADIUS_M), rate_hz=RATE_HZ,
                                noise_sigma_mps2=NOISE, target_sigma=target, rig=RIG,
                                gravity_uncertainty_mps2=SITE_U_MPS2, max_speed_rad_s=2.0)
    assert not slow.reached and slow.worst[0] > 1.0


def test_bad_arguments():
    with pytest.raises(ValueError, match='one azimuth per block'):
        estimate_shared([], azimuths_rad=[], rig=RIG, gravity_uncertainty_mps2=SITE_U_MPS2, sensor_prior_sigma=PRIOR)
    with pytest.raises(ValueError, match='n_blocks'):
        evenly_spaced(0, radius_m=RADIUS_M)
    assert [round(b.azimuth_rad, 12) for b in evenly_spaced(4, radius_m=RADIUS_M)] == \
        [0.0, round(math.pi / 2, 12), round(math.pi, 12), round(3 * math.pi / 2, 12)]
    assert len(COLUMN_NAMES) == N_PARAMETERS + len(RIG_INDEX)
    assert replace(BlockPlacement(radius_m=0.3), azimuth_rad=1.0).azimuth_rad == 1.0
