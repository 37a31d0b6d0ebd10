"""core.frames: the sensor's pose in the table frame as a tf2 transform (rotation Tᵀ, translation (0, −r, 0))."""

import math

import numpy as np
import pytest

from calib_rig.core.frames import quaternion_from_rotation, rotation_from_quaternion, sensor_pose_in_table
from calib_rig.core.kinematics import mounting_transform, rotation_1, rotation_2, rotation_3


def _rotate(q, v):
    """v rotated by the unit quaternion q = (x, y, z, w): q v q*, written out."""
    x, y, z, w = q
    u = np.array([x, y, z])
    v = np.asarray(v, dtype=float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def test_identity_is_the_unit_quaternion():
    assert quaternion_from_rotation(np.eye(3)) == pytest.approx((0.0, 0.0, 0.0, 1.0))


@pytest.mark.parametrize('angle_deg', [30.0, 90.0, 179.0, 180.0, -120.0])
def test_a_rotation_about_each_axis(angle_deg):
    a = math.radians(angle_deg)
    # kinematics' R_i are frame rotations (components in the turned frame): the frame's own
    # rotation, the one tf2 wants, is the transpose, by +angle about axis i.
    for i, frame_rotation in enumerate((rotation_1, rotation_2, rotation_3)):
        q = quaternion_from_rotation(frame_rotation(a).T)
        expected = [0.0, 0.0, 0.0, math.cos(a / 2)]
        expected[i] = math.sin(a / 2)
        if expected[3] < 0 or (expected[3] == pytest.approx(0.0) and expected[i] < 0):
            expected = [-e for e in expected]
        assert q == pytest.approx(expected, abs=1e-12)
        assert q[3] >= 0


def test_round_trip_and_rotating_vectors_on_random_rotations():
    rng = np.random.default_rng(3)
    for _ in range(200):
        t = mounting_transform(phi_rad=rng.uniform(-math.pi, math.pi), psi_rad=rng.uniform(-math.pi, math.pi),
                               theta_rad=rng.uniform(-math.pi, math.pi))
        q = quaternion_from_rotation(t.T)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12) and q[3] >= 0
        assert rotation_from_quaternion(q) == pytest.approx(t.T, abs=1e-12)
        v = rng.standard_normal(3)
        assert _rotate(q, v) == pytest.approx(t.T @ v, abs=1e-12)


def test_the_default_plan_legs(default_plan):
    radius = default_plan.radius_m
    for leg in default_plan.legs:
        t = leg.transform()
        pose = sensor_pose_in_table(t, radius_m=radius)
        assert pose.translation_m == (0.0, -radius, 0.0)
        r = rotation_from_quaternion(pose.rotation_xyzw)
        # imu_link's axis i in table components is row i of T; gravity (table +3) read in the sensor
        # frame is T (0, 0, g), the same as Rᵀ applied to it.
        for i in range(3):
            assert r[:, i] == pytest.approx(t[i], abs=1e-12)
        assert r.T @ np.array([0.0, 0.0, 9.8]) == pytest.approx(t @ np.array([0.0, 0.0, 9.8]), abs=1e-12)
    # Leg 1 (upright): at rest the sensor reads g (−1, −1, 2)/√6, the README's (−4.00, −4.00, 8.01) m/s².
    upright = rotation_from_quaternion(sensor_pose_in_table(default_plan.legs[0].transform(),
                                                            radius_m=radius).rotation_xyzw)
    assert upright.T @ np.array([0.0, 0.0, 1.0]) == pytest.approx(np.array([-1.0, -1.0, 2.0]) / math.sqrt(6),
                                                                  abs=1e-9)


def test_refuses_what_is_not_a_rotation():
    with pytest.raises(ValueError, match='reflection'):
        quaternion_from_rotation(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match='orthonormal'):
        quaternion_from_rotation(2.0 * np.eye(3))
    with pytest.raises(ValueError, match='3×3'):
        quaternion_from_rotation(np.eye(4))
    with pytest.raises(ValueError, match='radius'):
        sensor_pose_in_table(np.eye(3), radius_m=-1.0)
    with pytest.raises(ValueError, match='quaternion'):
        rotation_from_quaternion([0.0, 0.0, 0.0, 0.0])


def test_a_block_at_an_azimuth_stands_turned_about_the_spin_axis_as_the_tilt_sees_it():
    # Block at az: its own table angle is the encoder's + az (sim.config). The pose's rotation R maps the
    # sensor's components to the table frame's, so a fixed (tilted) gravity g_table(θ) must read, in the
    # sensor's axes, what the block's own frame gives at θ + az: Rᵀ g(θ) = T g(θ + az).
    from calib_rig.core.kinematics import specific_force_table_frame_mps2
    t = mounting_transform(phi_rad=0.7, psi_rad=0.4, theta_rad=-0.3)
    for azimuth in (0.0, 1.0, math.pi, -2.5):
        pose = sensor_pose_in_table(t, radius_m=0.4, azimuth_rad=azimuth)
        r = rotation_from_quaternion(pose.rotation_xyzw)
        assert math.hypot(*pose.translation_m[:2]) == pytest.approx(0.4) and pose.translation_m[2] == 0.0
        for theta in (0.0, 0.8, 2.0):
            def gravity(angle):
                return np.asarray(specific_force_table_frame_mps2(0.0, 0.0, radius_m=0.4, table_angle_rad=angle,
                                                                  tilt_rad=0.01, tilt_azimuth_rad=0.3)).reshape(3)
            assert np.allclose(r.T @ gravity(theta), t @ gravity(theta + azimuth), atol=1e-12), (azimuth, theta)
    at_zero = sensor_pose_in_table(t, radius_m=0.4)
    assert at_zero == sensor_pose_in_table(t, radius_m=0.4, azimuth_rad=0.0)
    assert at_zero.translation_m == (0.0, -0.4, 0.0)
    with pytest.raises(ValueError, match='azimuth must be finite'):
        sensor_pose_in_table(t, radius_m=0.4, azimuth_rad=math.nan)
