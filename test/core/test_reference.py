"""The windowed quadratic fit recovers ω and α from a quantised 19-bit angle stream."""

import math

import numpy as np
import pytest

from calib_rig.core.kinematics import ENCODER_COUNTS_PER_REV, mounting_transform
from calib_rig.core.reference import (
    EncoderHistory,
    NoCoverage,
    NotReady,
    TableMotion,
    reference_accel_sensor_mps2,
    unwrap_counts,
)

COUNT_RAD = 2 * math.pi / ENCODER_COUNTS_PER_REV


def _quantised_ramp(times_s, omega0_rad_s, alpha_rad_s2):
    angle = omega0_rad_s * times_s + 0.5 * alpha_rad_s2 * times_s ** 2
    return np.floor(angle / COUNT_RAD) * COUNT_RAD


def test_fit_recovers_omega_and_alpha_within_quantisation():
    period_s = 0.002
    times_s = np.arange(0, 1.0, period_s)
    history = EncoderHistory(half_window_s=0.02, sample_period_s=period_s)
    for t, a in zip(times_s, _quantised_ramp(times_s, 5.0, 0.8)):
        history.append(float(t), float(a))
    motion = history.motion_at(0.5003)
    assert motion.omega_rad_s == pytest.approx(5.0 + 0.8 * 0.5003, abs=2e-4)
    assert motion.alpha_rad_s2 == pytest.approx(0.8, abs=0.05)


def test_not_ready_until_the_window_is_covered_and_gap_is_no_coverage():
    history = EncoderHistory(half_window_s=0.01, sample_period_s=0.002)
    for k in range(10):
        history.append(k * 0.002, 0.0)
    with pytest.raises(NotReady):
        history.motion_at(0.012)
    for k in range(30, 40):  # a 40 ms hole in the stream
        history.append(k * 0.002, 0.0)
    with pytest.raises(NoCoverage):
        history.motion_at(0.04)
    with pytest.raises(NoCoverage):
        history.motion_at(-0.5)


def test_the_window_is_complete_at_its_last_sample_with_the_fit_of_a_later_one():
    # t + w = 0.5203 s; the grid's last sample inside is 0.520 s (within T_s/2 of the edge), the next
    # one (0.522 s) is outside: the fit is decided at 0.520 and is what waiting for 0.522 gives.
    period_s = 0.002
    times_s = np.arange(0, 0.5205, period_s)
    angles = _quantised_ramp(np.arange(0, 0.6, period_s), 5.0, 0.8)
    history = EncoderHistory(half_window_s=0.02, sample_period_s=period_s)
    for t, a in zip(times_s[:-1], angles):
        history.append(float(t), float(a))
    assert history.latest_stamp_s == pytest.approx(0.518)
    assert not history.complete(0.5003)
    with pytest.raises(NotReady):
        history.motion_at(0.5003)
    history.append(float(times_s[-1]), float(angles[len(times_s) - 1]))
    assert history.complete(0.5003) and not history.complete(0.5013)
    early = history.motion_at(0.5003)
    history.append(0.522, float(angles[len(times_s)]))
    assert history.motion_at(0.5003) == early


def test_reference_at_rest_is_gravity_through_the_mounting():
    transform = mounting_transform(phi_rad=math.radians(45), psi_rad=0.0, theta_rad=0.0)
    rest = TableMotion(stamp_s=0.0, angle_rad=0.0, omega_rad_s=0.0, alpha_rad_s2=0.0)
    accel = reference_accel_sensor_mps2(rest, transform=transform, radius_m=0.45)
    assert accel == pytest.approx([0.0, 0.0, 9.80665])
    spinning = TableMotion(stamp_s=0.0, angle_rad=0.0, omega_rad_s=10.0, alpha_rad_s2=0.0)
    accel = reference_accel_sensor_mps2(spinning, transform=transform, radius_m=0.45)
    # 45 m/s² inward, split equally between x and y by φ = 45° (first row of T: cos ψ sin φ).
    assert accel == pytest.approx([45 / math.sqrt(2), 45 / math.sqrt(2), 9.80665])


def test_unwrap_counts_across_the_wrap():
    assert unwrap_counts(None, 5, counts_per_rev=100) == 5
    assert unwrap_counts(98, 3, counts_per_rev=100) == 103
    assert unwrap_counts(103, 97, counts_per_rev=100) == 97
    assert unwrap_counts(1003, 1, counts_per_rev=100) == 1001


def test_motions_at_with_no_encoder_sample_yet_or_no_stamps_is_empty_not_an_error():
    """A poll's drain can ask for no stamps before the first encoder sample (fresh-clone CI of a4cb404: the
    reference model died with IndexError in the not-observable run)."""
    import numpy as np

    from calib_rig.core.reference import EncoderHistory
    history = EncoderHistory(half_window_s=0.02, sample_period_s=0.001)
    covered, angle, omega, alpha = history.motions_at(np.array([]))
    assert covered.shape == angle.shape == omega.shape == alpha.shape == (0,)
    covered, _, omega, _ = history.motions_at(np.array([1.0, 2.0]))
    assert not covered.any() and np.isnan(omega).all()
    history.append(0.0, 0.0)
    assert history.motions_at(np.array([])).__getitem__(0).shape == (0,)
