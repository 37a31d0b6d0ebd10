"""Hand-worked values for the physics of chapters 2–3 and the error model of eq. 2.57."""

import math

import numpy as np
import pytest

from calib_rig.core import kinematics as kin
from calib_rig.core.error_model import (
    apply_errors,
    correct_reading,
    measurement_matrices,
    measurement_matrix,
    scale_misalignment_matrix,
)
from calib_rig.core.errors import SpeedLimitError
from calib_rig.core.parameters import PARAMETER_NAMES, nominal_state

G = 9.80665


def test_transform_equals_the_matrix_printed_under_eq_2_34():
    phi, psi, theta = math.radians(45), math.radians(30), math.radians(10)
    s, c = math.sin, math.cos
    printed = np.array([
        [s(psi) * s(phi) * s(theta) + c(theta) * c(phi), c(psi) * s(phi),
         s(psi) * c(theta) * s(phi) - s(theta) * c(phi)],
        [s(psi) * s(theta) * c(phi) - c(theta) * s(phi), c(psi) * c(phi),
         s(psi) * c(theta) * c(phi) + s(theta) * s(phi)],
        [c(psi) * s(theta), -s(psi), c(psi) * c(theta)],
    ])
    transform = kin.mounting_transform(phi_rad=phi, psi_rad=psi, theta_rad=theta)
    assert transform == pytest.approx(printed)
    assert transform @ transform.T == pytest.approx(np.eye(3))
    # eq. 2.34's written order R1 R2 R3 is a different matrix: eq. 3.7's order is the one used.
    assert not np.allclose(kin.rotation_1(psi) @ kin.rotation_2(theta) @ kin.rotation_3(phi), printed)


def test_specific_force_by_hand():
    # r = 0.45 m, ω = 10 rad/s, α = 2 rad/s²: a_t = 0.9, a_n = 45 m/s², +g up.
    assert kin.specific_force_table_frame_mps2(10.0, 2.0, radius_m=0.45) == pytest.approx([0.9, 45.0, G])
    # Tilt 0.01 rad, table angle 90° from the tilt azimuth: gravity leans onto the inward normal.
    f = kin.specific_force_table_frame_mps2(0.0, 0.0, radius_m=0.45, table_angle_rad=math.pi / 2, tilt_rad=0.01)
    assert f == pytest.approx([0.0, -G * math.sin(0.01), G * math.cos(0.01)], abs=1e-12)


def test_eq_2_35_to_2_37_with_physical_gravity_sign():
    phi, psi, a_n = math.radians(45), math.radians(35), 20.0
    transform = kin.mounting_transform(phi_rad=phi, psi_rad=psi, theta_rad=0.0)
    a = kin.sensor_frame_input_mps2(transform, [0.0, a_n, G])
    # The thesis writes −g; a sensor at rest reads +g upward, so the gravity terms flip sign.
    assert a == pytest.approx([a_n * math.sin(phi) * math.cos(psi) + G * math.sin(phi) * math.sin(psi),
                               a_n * math.cos(phi) * math.cos(psi) + G * math.sin(psi) * math.cos(phi),
                               -a_n * math.sin(psi) + G * math.cos(psi)])


def test_m_method_by_hand():
    # 524 288 counts/rev, T_s = 2 ms: one count per period is Q_v = 2π/1048.576 = 5.992e-3 rad/s.
    assert kin.velocity_resolution_rad_s(sample_period_s=0.002) == pytest.approx(5.99211e-3, rel=1e-5)
    # 1000 counts in 2 ms → 2π·1000/(524288·0.002) = 5.99211 rad/s
    assert kin.m_method_omega_rad_s(1000, sample_period_s=0.002) == pytest.approx(5.99211, rel=1e-5)
    assert kin.wrapped_count_difference(10, 524_280) == 18
    assert kin.wrapped_count_difference(524_280, 10) == -18
    assert kin.alpha_from_omega_rad_s2([1.0, 1.5, 2.5], sample_period_s=0.5) == pytest.approx([1.0, 2.0])


def test_safe_speed_refuses_the_thesis_speeds():
    limit = kin.max_safe_omega_rad_s(radius_m=0.45, sensor_range_mps2=18 * G, table_rating_rad_s=100.0,
                                     range_margin=1.0)
    # sqrt(sqrt((18 g)² − g²)/0.45) = 19.78 rad/s = 188.9 RPM
    assert limit == pytest.approx(math.sqrt(math.sqrt(323) * G / 0.45), rel=1e-12)
    assert kin.rpm_from_rad_s(limit) == pytest.approx(188.9, abs=0.1)
    assert kin.rad_s_from_rpm(304) > limit  # the thesis's 304 RPM is ~46 g: refused
    assert kin.max_safe_omega_rad_s(radius_m=0.45, sensor_range_mps2=18 * G, table_rating_rad_s=5.0) == 5.0
    with pytest.raises(SpeedLimitError):
        kin.max_safe_omega_rad_s(radius_m=0.45, sensor_range_mps2=0.5 * G, table_rating_rad_s=5.0)


def test_error_model_h_block_and_correction_by_hand():
    state = nominal_state()
    named = dict(zip(PARAMETER_NAMES, range(12)))
    state[named['misalign_xy']], state[named['misalign_zx']] = 0.002, -0.003
    state[named['scale_y']], state[named['bias_z']] = 1.01, 0.5
    a = np.array([1.0, 2.0, 3.0])
    # z_x = 1·1 + 0.002·2 = 1.004; z_y = 1.01·2 = 2.02; z_z = −0.003·1 + 3 − 0.5 = 2.497
    assert apply_errors(state, a) == pytest.approx([1.004, 2.02, 2.497])
    h = measurement_matrix(a)
    assert h[0].tolist() == [2, 3, 0, 0, 0, 0, 1, 0, 0, -1, 0, 0]
    assert h[1].tolist() == [0, 0, 1, 3, 0, 0, 0, 2, 0, 0, -1, 0]
    assert h[2].tolist() == [0, 0, 0, 0, 1, 2, 0, 0, 3, 0, 0, -1]
    assert h @ state == pytest.approx(apply_errors(state, a))
    assert measurement_matrices(np.stack([a, 2 * a]))[1] == pytest.approx(measurement_matrix(2 * a))
    assert correct_reading(state, apply_errors(state, a)) == pytest.approx(a)
    assert scale_misalignment_matrix(state)[2, 0] == -0.003


def test_scalar_encoder_steps_are_the_array_functions_bit_for_bit():
    """The encoder node and the reference model step per sample with plain ints and floats
    (wrapped_count_step, m_method_omega_step_rad_s): the array functions' results, across the wrap too."""
    from calib_rig.core.kinematics import (
        ENCODER_COUNTS_PER_REV,
        m_method_omega_rad_s,
        m_method_omega_step_rad_s,
        wrapped_count_difference,
        wrapped_count_step,
    )
    rng = np.random.default_rng(8)
    later = rng.integers(0, ENCODER_COUNTS_PER_REV, 5000)
    earlier = (later - rng.integers(-40_000, 40_000, 5000)) % ENCODER_COUNTS_PER_REV
    for a, b in zip(later.tolist(), earlier.tolist()):
        step = wrapped_count_step(a, b)
        assert step == int(wrapped_count_difference(a, b))
        for period_s in (0.001, 0.001 * 3, 1.0 / 819.2):
            assert m_method_omega_step_rad_s(step, sample_period_s=period_s) == float(
                m_method_omega_rad_s(step, sample_period_s=period_s))
    assert wrapped_count_step(5, ENCODER_COUNTS_PER_REV - 5) == 10
    assert wrapped_count_step(ENCODER_COUNTS_PER_REV - 5, 5) == -10
