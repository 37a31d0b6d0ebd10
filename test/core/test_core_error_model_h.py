import numpy as np

from calib_rig.core.error_model import apply_errors, measurement_matrices, measurement_matrix


def test_h_by_hand():
    # Eq. 2.57 for a = (1, 2, 3):
    #   row x: a_y a_z  0   0   0   0  a_x  0   0  −1  0  0
    #   row y:  0   0  a_x a_z  0   0   0  a_y  0   0 −1  0
    #   row z:  0   0   0   0  a_x a_y  0   0  a_z  0  0 −1
    expected = np.array([
        [2, 3, 0, 0, 0, 0, 1, 0, 0, -1, 0, 0],
        [0, 0, 1, 3, 0, 0, 0, 2, 0, 0, -1, 0],
        [0, 0, 0, 0, 1, 2, 0, 0, 3, 0, 0, -1],
    ], dtype=float)
    np.testing.assert_array_equal(measurement_matrix(np.array([1.0, 2.0, 3.0])), expected)


def test_h_x_is_the_error_model():
    rng = np.random.default_rng(0)
    state = np.r_[rng.normal(0, 3e-3, 6), 1 + rng.normal(0, 1e-2, 3), rng.normal(0, 0.3, 3)]
    a = rng.normal(0, 50, (20, 3))
    # z_x = SFx a_x + θxy a_y + θxz a_z − βx, by hand for the first sample
    z0 = state[6] * a[0, 0] + state[0] * a[0, 1] + state[1] * a[0, 2] - state[9]
    assert np.isclose((measurement_matrix(a[0]) @ state)[0], z0)
    np.testing.assert_allclose(measurement_matrices(a) @ state, apply_errors(state, a), rtol=1e-12)
