import dataclasses

import numpy as np
import pytest

from calib_rig.core.crb import information_matrix_for_plan, information_matrix_for_reference, plan_reference_mps2
from calib_rig.core.error_model import measurement_matrices
from calib_rig.core.estimator import ErrorStateEstimator, PriorSigma
from calib_rig.core.observability import analyse, analyse_information
from calib_rig.core.parameters import PARAMETER_NAMES
from calib_rig.core.plan import Hold, Leg, Mounting, Plan, Ramp, reference_input_mps2, sample_trajectory
from core_synthetic import NOISE_SIGMA_MPS2, plan_by_name, synthetic_run

P0 = PriorSigma().covariance()


def test_single_mounting_is_rank_9_with_three_named_directions(thesis_plan):
    # The information matrix the filter accumulates on data, not only the planned one.
    run = synthetic_run(thesis_plan, seed=1)
    est = ErrorStateEstimator(noise_sigma_mps2=NOISE_SIGMA_MPS2)
    est.update_batch(measured_mps2=run.measured_mps2, reference_mps2=run.reference_mps2)
    report = analyse(est.information_matrix, prior_covariance=P0, plan=thesis_plan, rate_hz=200.0,
                     noise_sigma_mps2=NOISE_SIGMA_MPS2)
    assert report.rank == 9
    assert len(report.directions) == 3
    assert not report.all_observable and np.isinf(report.condition_number)
    # One direction per sensor axis, each mixing only that axis's misalignments, scale and bias.
    axes = [('misalign_xy', 'misalign_xz', 'scale_x', 'bias_x'), ('misalign_yx', 'misalign_yz', 'scale_y', 'bias_y'),
            ('misalign_zx', 'misalign_zy', 'scale_z', 'bias_z')]
    for direction, names in zip(report.directions, axes):
        involved = {n for n, v in zip(PARAMETER_NAMES, direction.vector) if abs(v) > 1e-9}
        assert involved == set(names), direction.text
        # It really is a null direction: H v = 0 for every sample.
        h = measurement_matrices(run.reference_mps2)
        assert np.max(np.abs(h @ direction.vector)) < 1e-9 * np.max(np.abs(run.reference_mps2))
    # Hand check for axis x (module docs of design.md): c ∝ (1, −2, 1, −24.0 m/s²) for (θxy, θxz, SFx, βx).
    v = report.directions[0].vector
    assert v[[0, 1, 6]] / v[9] == pytest.approx(np.array([1.0, -2.0, 1.0]) / -(6 * 9.80665 / 6 ** 0.5), rel=1e-6)
    # Every parameter enters one of the three directions: none is determined.
    assert len(report.undetermined_names) == 12
    # The advice finds second mountings that make it rank 12.
    full = [c for c in report.candidates if c.rank == 12 and c.all_determined]
    assert full and 'gravity reversed' in full[0].name
    assert any('rank 12' in line for line in report.advice)


def test_default_and_short_plans_are_rank_12(default_plan, short_plan):
    for plan in (default_plan, short_plan):
        information = information_matrix_for_plan(plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2)
        report = analyse_information(information, prior_covariance=P0)
        assert report.rank == 12 and report.all_observable and not report.directions
        assert report.condition_number < 100
        assert all(p.sigma_ratio < 1e-2 for p in report.parameters)


def _two_legs(second: Mounting, *, ramps: bool) -> Plan:
    profile = (Hold(hold_s=2.0, omega_rad_s=0.0), Ramp(ramp_to_rad_s=10.0, alpha_rad_s2=1.0),
               Hold(hold_s=5.0, omega_rad_s=10.0), Ramp(ramp_to_rad_s=0.0, alpha_rad_s2=1.0),
               Hold(hold_s=2.0, omega_rad_s=0.0))
    base = plan_by_name('thesis_single_mounting').legs[0].mounting
    plan = Plan(name='t', description='', radius_m=0.45, remount_s=5.0,
                legs=(Leg(name='a', mounting=base, profile=profile), Leg(name='b', mounting=second, profile=profile)))
    return plan, ramps


def _rank(plan: Plan, *, ramps: bool) -> int:
    trajectory = sample_trajectory(plan, rate_hz=100.0)
    if not ramps:   # the same speeds without tangential input
        trajectory = dataclasses.replace(trajectory, alpha_rad_s2=np.zeros_like(trajectory.alpha_rad_s2))
    reference = reference_input_mps2(plan, trajectory)[trajectory.leg_index >= 0]
    information = information_matrix_for_reference(reference, noise_sigma_mps2=NOISE_SIGMA_MPS2)
    return analyse_information(information, prior_covariance=P0).rank


def test_design_findings_on_second_mountings(thesis_plan):
    base = thesis_plan.legs[0].mounting
    inverted = Mounting(phi_deg=base.phi_deg, psi_deg=base.psi_deg + 180.0, theta_deg=base.theta_deg)
    turned = Mounting(phi_deg=base.phi_deg + 90.0, psi_deg=base.psi_deg, theta_deg=base.theta_deg)
    default_second = plan_by_name('default').legs[1].mounting
    # The block inverted (sensor-frame centripetal and gravity both flipped): rank 12 only with ramps.
    assert _rank(_two_legs(inverted, ramps=True)[0], ramps=True) == 12
    assert _rank(_two_legs(inverted, ramps=False)[0], ramps=False) == 9
    # Turning the block about the table axis: the same plane, no help without ramps.
    assert _rank(_two_legs(turned, ramps=False)[0], ramps=False) == 9
    # The default plan's second mounting: rank 12 from the centripetal and gravity directions alone.
    assert _rank(_two_legs(default_second, ramps=False)[0], ramps=False) == 12


def test_weak_extra_input_is_not_mistaken_for_observability(thesis_plan):
    # A table tilted by 1.5 mrad turns gravity with the table angle: numerically more than rank 9,
    # but the data hardly constrain those directions, and the report says so.
    reference, _ = plan_reference_mps2(thesis_plan, rate_hz=200.0, tilt_rad=0.0015)
    report = analyse_information(information_matrix_for_reference(reference, noise_sigma_mps2=NOISE_SIGMA_MPS2),
                                 prior_covariance=P0)
    assert len(report.directions) == 3 and len(report.undetermined_names) == 12
